"""Paired bootstrap intervals for MAIL-Bench scores (paper Table 8).

Scenes are resampled with replacement *within each task*; every arm of a comparison sees the
same resampled scenes (the scene index is the frozen scene, identical across arms), so arm
differences are paired. On each resample, H_j, M_{c,j}, S_j and S_MAIL are recomputed exactly
as eq. 2 — a resample with N^H_j = 0 gives S_j = 0 — and intervals are percentile intervals.

Vectorised: per task an index array (B, n_j) is drawn once; it becomes a (B, n_j) matrix of
how often each scene was drawn, and one matrix product with the per-scene indicators of every
arm gives all counts of eq. 2 for all resamples at once.
"""

from __future__ import annotations

import warnings
from typing import Sequence

import numpy as np
from pydantic import Field

from ..types import FrozenModel
from .scores import CELL_NAMES, Outcomes

__all__ = ["Interval", "BootstrapResult", "resample_indices", "resampled_scores",
           "paired_bootstrap"]

N_FEATURES = 2 + 2 * len(CELL_NAMES)


class Interval(FrozenModel):
    """A point estimate and its percentile bootstrap interval."""

    estimate: float
    low: float
    high: float
    level: float = 0.95

    def __contains__(self, x: float) -> bool:
        return self.low <= x <= self.high


def resample_indices(rng: np.random.Generator, n_resamples: int, n_scenes: int) -> np.ndarray:
    """Scene indices (B, n_j) drawn with replacement: one row per bootstrap resample."""
    return rng.integers(0, n_scenes, size=(n_resamples, n_scenes), dtype=np.int64)


def _draw_counts(idx: np.ndarray, n_scenes: int) -> np.ndarray:
    """How often each scene appears in each resample: (B, n_j) from indices (B, n_j)."""
    b = idx.shape[0]
    flat = idx + (np.arange(b, dtype=idx.dtype) * n_scenes)[:, None]
    return np.bincount(flat.ravel(), minlength=b * n_scenes).reshape(b, n_scenes)


def resampled_scores(features: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, ...]:
    """Eq. 2 for one task on each resample.

    Args:
        features: (n_arms, n_j, 20) indicators from ``Outcomes.features``.
        idx: (B, n_j) scene indices per resample (the identity row reproduces the point
            estimate).

    Returns:
        H (A, B), M (A, B, 9) with n/a as 0, S (A, B); NaN marks a ratio (and its S_j) whose
        every rollout was excluded on that resample: unmeasured, left out of the suite means.
    """
    a, n, k = features.shape
    # Counts are small integers, exact in float32: the product is exact and twice as fast;
    # the ratios below are taken in float64, as in the point estimate.
    w = _draw_counts(idx, n).astype(np.float32)
    # Columns feature-major, arms minor, so each count below is one contiguous block per row.
    f = np.ascontiguousarray(features.transpose(1, 2, 0).reshape(n, k * a), dtype=np.float32)
    counts = (w @ f).astype(np.float64).reshape(-1, k, a)           # (B, 20, A)
    nc = len(CELL_NAMES)
    h_den, n_h = counts[:, 0], counts[:, 1]
    den, num = counts[:, 2:2 + nc], counts[:, 2 + nc:]
    with np.errstate(invalid="ignore", divide="ignore"):
        H = n_h / h_den                                             # H_j; NaN: all excluded
        # M_{c,j}; n/a (N^H_j = 0) → 0 as in S_MAIL; NaN where every rollout was excluded.
        M = np.where(n_h[:, None] > 0, num / den, np.where(np.isnan(H), np.nan, 0.0)[:, None])
    S = np.where(n_h > 0, (H + M.sum(axis=1)) / 10, H * 0.0)       # S_j, 0 if N^H_j = 0
    return H.T, M.transpose(2, 0, 1), S.T


class BootstrapResult(FrozenModel):
    """Bootstrap replicates of every arm's scores, on shared (paired) resamples.

    Arrays: ``s_mail`` (A, B), ``h`` (A, B), ``m`` (A, B, 9) (suite means of M_{c,j}),
    ``s_task`` (A, B, J); ``point_*`` hold the estimates on the original scenes.
    """

    arms: tuple[str, ...]
    tasks: tuple[str, ...]
    categories: dict[str, tuple[str, ...]]
    n_resamples: int
    seed: int
    level: float = 0.95
    paired: bool = True
    s_mail: np.ndarray
    h: np.ndarray
    m: np.ndarray
    s_task: np.ndarray
    point_s_mail: np.ndarray
    point_m: np.ndarray
    point_s_task: np.ndarray
    notes: tuple[str, ...] = Field(default=())

    def _i(self, arm: str) -> int:
        try:
            return self.arms.index(arm)
        except ValueError:
            raise ValueError(f"arm {arm!r} was not bootstrapped; arms: {', '.join(self.arms)}") \
                from None

    def _interval(self, estimate: float, samples: np.ndarray) -> Interval:
        q = (1 - self.level) / 2
        lo, hi = np.nanquantile(samples, [q, 1 - q]) if np.isfinite(samples).any() \
            else (np.nan, np.nan)
        return Interval(estimate=float(estimate), low=float(lo), high=float(hi), level=self.level)

    def interval(self, arm: str) -> Interval:
        """S_MAIL of ``arm`` and its percentile interval."""
        i = self._i(arm)
        return self._interval(self.point_s_mail[i], self.s_mail[i])

    def difference(self, arm: str, base: str) -> Interval:
        """ΔS_MAIL = S_MAIL(arm) − S_MAIL(base), paired on the same resampled scenes."""
        i, j = self._i(arm), self._i(base)
        return self._interval(self.point_s_mail[i] - self.point_s_mail[j],
                              self.s_mail[i] - self.s_mail[j])

    def condition_interval(self, arm: str) -> dict[str, Interval]:
        """M_c (suite mean over tasks) of ``arm`` per cell."""
        i = self._i(arm)
        return {c: self._interval(self.point_m[i, k], self.m[i, :, k])
                for k, c in enumerate(CELL_NAMES)}

    def condition_differences(self, arm: str, base: str) -> dict[str, Interval]:
        """ΔM_c = M_c(arm) − M_c(base) per cell, paired."""
        i, j = self._i(arm), self._i(base)
        return {c: self._interval(self.point_m[i, k] - self.point_m[j, k],
                                  self.m[i, :, k] - self.m[j, :, k])
                for k, c in enumerate(CELL_NAMES)}

    def category_interval(self, arm: str, category: str, base: str | None = None) -> Interval:
        """Category score (mean S_j over its tasks), or its paired difference to ``base``."""
        if category not in self.categories:
            raise ValueError(f"unknown category {category!r}; categories: "
                             f"{', '.join(self.categories)}")
        cols = [self.tasks.index(t) for t in self.categories[category]]
        i = self._i(arm)
        est = _task_mean(self.point_s_task[i, cols])
        smp = _task_mean(self.s_task[i][:, cols])
        if base is not None:
            j = self._i(base)
            est = est - _task_mean(self.point_s_task[j, cols])
            smp = smp - _task_mean(self.s_task[j][:, cols])
        return self._interval(est, smp)


def paired_bootstrap(
    outcomes: Outcomes,
    *,
    arms: Sequence[str] | None = None,
    n_resamples: int = 10_000,
    seed: int = 0,
    level: float = 0.95,
    paired: bool = True,
) -> BootstrapResult:
    """Paired bootstrap of S_MAIL, M_c and S_j for ``arms`` (default all arms of ``outcomes``).

    Args:
        outcomes: from ``collect_outcomes``.
        arms: arms to include; the resamples do not depend on this choice, so an arm's
            interval is the same whichever other arms are bootstrapped with it.
        n_resamples: B (the paper uses 10,000).
        seed: seeds the numpy Generator; same outcomes + seed ⇒ same intervals.
        level: interval coverage (0.95 → 2.5 and 97.5 percentiles).
        paired: False draws independent scenes per arm — only to show what pairing buys.

    Raises:
        ValueError: on B < 1, a level outside (0, 1), or an unknown arm.
    """
    if n_resamples < 1:
        raise ValueError(f"n_resamples must be ≥ 1, got {n_resamples}")
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    arms = tuple(arms) if arms is not None else outcomes.arms
    sel = [outcomes.arm_index(a) for a in arms]
    rng = np.random.default_rng(seed)
    tasks = outcomes.tasks
    A, B, J = len(arms), n_resamples, len(tasks)
    h, m = _Mean((A, B)), _Mean((A, B, len(CELL_NAMES)))
    s_task = np.zeros((A, B, J))
    point_m = _Mean((A, len(CELL_NAMES)))
    point_s_task = np.zeros((A, J))
    for t_i, task in enumerate(tasks):
        f = outcomes.features(task)[sel]
        n = f.shape[1]
        if paired:
            # Drawn for every task in suite order, whatever the arms: pairing and seeding hold.
            idx = resample_indices(rng, B, n)
            H, M, S = resampled_scores(f, idx)
        else:
            parts = [resampled_scores(f[a:a + 1], resample_indices(rng, B, n)) for a in range(A)]
            H, M, S = (np.concatenate(p, axis=0) for p in zip(*parts))
        h.add(H)
        m.add(M)
        s_task[:, :, t_i] = S
        H0, M0, S0 = resampled_scores(f, np.arange(n)[None])  # identity resample
        point_m.add(M0[:, 0])
        point_s_task[:, t_i] = S0[:, 0]
    cats: dict[str, list[str]] = {}
    for t, ti in outcomes.info.items():
        cats.setdefault(ti.category, []).append(t)
    return BootstrapResult(
        arms=arms, tasks=tasks, categories={c: tuple(v) for c, v in cats.items()},
        n_resamples=B, seed=seed, level=level, paired=paired,
        s_mail=_task_mean(s_task), h=h.value(), m=m.value(), s_task=s_task,
        point_s_mail=_task_mean(point_s_task), point_m=point_m.value(),
        point_s_task=point_s_task)


def _task_mean(x: np.ndarray) -> np.ndarray:
    """Mean over tasks (last axis) of the measured values: an unmeasured S_j (NaN) is left
    out, as in ``score``; NaN only where no task has a value."""
    if not np.isnan(x).any():
        return x.mean(axis=-1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN slice: stays NaN
        return np.nanmean(x, axis=-1)


class _Mean:
    """Running mean over tasks that leaves NaN (unmeasured) values out."""

    def __init__(self, shape: tuple[int, ...]):
        self.total, self.count = np.zeros(shape), np.zeros(shape)

    def add(self, x: np.ndarray) -> None:
        ok = ~np.isnan(x)
        self.total += np.where(ok, x, 0.0)
        self.count += ok

    def value(self) -> np.ndarray:
        with np.errstate(invalid="ignore"):
            return self.total / self.count
