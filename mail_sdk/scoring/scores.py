"""MAIL-Bench scores (paper eq. 2) from stored rollouts.

For task j with n_j frozen scenes (the suite's number, not the number of rollouts found)::

    H_j     = N^H_j / n_j                     healthy success
    M_{c,j} = N^c_j / N^H_j                   retained success in cell c, on healthy-solved scenes
    S_j     = (H_j + Σ_c M_{c,j}) / 10        nine cells W30 … B60
    S_MAIL  = mean_j S_j                      a task with N^H_j = 0 scores 0; its cells print n/a

Rollouts that errored or failed the pre-onset audit are **excluded**, never counted as task
failures: the scene drops out of that one denominator (an errored healthy rollout leaves n_j,
an errored or audit-failed W30 rollout leaves that cell's N^H_j) and is listed in
``ArmScore.excluded``. Rollouts that are simply **missing** (never run) keep their scene in the
denominator, so an incomplete run is never silently rescored on fewer scenes: its scores are
lower bounds of the complete run's.

A ratio whose every rollout was excluded is **unmeasured** (``None``), never 0: a task whose
healthy rollouts all errored, or a healthy-solved task with a fully excluded cell, has no S_j
(``TaskScore.unmeasured`` names the columns), and S_MAIL is then the mean over the tasks that
have one. Missing, errored or unmeasured rollouts make a task and its arm **incomplete**
(``complete`` False, a warning); reports mark every number computed from an incomplete run.
"""

from __future__ import annotations

import collections
import warnings
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
from pydantic import Field

from ..records import RolloutRecord
from ..types import CELLS, Condition, FrozenModel

__all__ = [
    "CELL_NAMES", "COLUMNS", "SUCCESS", "FAILURE", "EXCLUDED", "MISSING", "NOT_RUN",
    "TaskInfo", "Exclusion", "TaskScore", "CategoryScore", "ArmScore", "Outcomes",
    "CoverageWarning", "task_info_from", "collect_outcomes", "score_outcomes", "score",
]

CELL_NAMES: tuple[str, ...] = tuple(c.name for c in CELLS)
"""W30 … B60 in the paper's column order."""
COLUMNS: tuple[str, ...] = ("H",) + CELL_NAMES
"""Columns of a scene's outcome vector: the healthy rollout, then the nine cells."""

# Outcome codes of one (arm, scene, column).
SUCCESS, FAILURE, EXCLUDED, MISSING, NOT_RUN = 1, 0, -1, -2, -3
# NOT_RUN: a cell of a scene without healthy success — by protocol it has no fault rollout.


class CoverageWarning(UserWarning):
    """Raised (as a warning) when a run lacks rollouts the suite calls for."""


class TaskInfo(FrozenModel):
    """What scoring needs to know about a task of the suite."""

    n_scenes: int = Field(gt=0, description="n_j: the suite's number of frozen scenes")
    category: str = "all"
    horizon: int | None = None


def task_info_from(info: Mapping[str, Any]) -> dict[str, TaskInfo]:
    """Validate ``task → {"n_scenes", "category", ...}`` (e.g. ``ResultsStore.suite_info()``)."""
    if not info:
        raise ValueError("suite task info is empty: scoring needs n_j and a category per task")
    out = {}
    for task, v in info.items():
        if isinstance(v, TaskInfo):
            out[task] = v
            continue
        try:
            out[task] = TaskInfo.model_validate(
                {k: v[k] for k in ("n_scenes", "category", "horizon") if k in v})
        except Exception as e:  # noqa: BLE001 — name the task whose info is bad
            raise ValueError(f"suite info of task {task!r} is invalid: {e}") from None
    return out


class Exclusion(FrozenModel):
    """A rollout left out of the scores (errored or failed the audit), with its reason."""

    arm: str
    task: str
    scene: int
    column: str = Field(description='"H" or a cell name such as "W30"')
    seed: int
    status: str
    reason: str


class TaskScore(FrozenModel):
    """Eq. 2 for one arm and task, with the counts behind every ratio."""

    task: str
    category: str
    n_scenes: int = Field(description="n_j")
    n_healthy: int = Field(description="N^H_j")
    healthy_denominator: int = Field(description="n_j less scenes whose healthy rollout errored")
    H: float | None = Field(description="H_j; None when every healthy rollout was excluded")
    n_success: dict[str, int] = Field(description="N^c_j per cell")
    n_scored: dict[str, int] = Field(
        description="cell denominator: N^H_j less that cell's excluded rollouts")
    M: dict[str, float | None] = Field(
        description="M_{c,j}; None prints n/a (no healthy success) or err (all excluded)")
    S: float | None = Field(description="S_j; None when a column of it is unmeasured")
    n_missing: int = Field(0, description="rollouts the protocol calls for that are absent")
    n_excluded: int = 0
    n_errored: int = Field(0, description="excluded rollouts that errored (not audit failures)")
    missing: dict[str, int] = Field(default_factory=dict,
                                    description='absent rollouts per column ("H", "W30", …)')
    errored: dict[str, int] = Field(default_factory=dict, description="errored per column")
    unmeasured: tuple[str, ...] = Field(
        (), description='columns whose every rollout was excluded ("H" or cells of a '
                        'healthy-solved task): their ratio is undefined, not 0')

    @property
    def has_healthy_success(self) -> bool:
        return self.n_healthy > 0

    @property
    def complete(self) -> bool:
        """No rollout of the task is missing or errored and every ratio is measured."""
        return not (self.n_missing or self.n_errored or self.unmeasured)

    def column_complete(self, column: str) -> bool:
        """``column`` ("H" or a cell) has all its rollouts, none errored, and a value (a cell
        of a task whose healthy rollouts all errored has none: nobody knows its scenes)."""
        return not (self.missing.get(column) or self.errored.get(column)
                    or column in self.unmeasured or (column != "H" and self.H is None))


class CategoryScore(FrozenModel):
    """Means over the tasks of one category (paper Table 2, Appendix C)."""

    category: str
    tasks: tuple[str, ...]
    n_healthy: int
    n_scenes: int
    H: float | None
    M: dict[str, float | None]
    S: float | None


class ArmScore(FrozenModel):
    """An arm's scores over the suite: per task, per category, and S_MAIL."""

    arm: str
    tasks: dict[str, TaskScore]
    categories: dict[str, CategoryScore]
    H: float | None = Field(description="mean of H_j over the tasks that have one")
    M: dict[str, float | None] = Field(
        description="mean of M_{c,j} over tasks, n/a counted as 0 and unmeasured ones left "
                    "out; None when no task has a healthy success (n/a) or a value")
    s_mail: float | None = Field(description="mean of S_j over the tasks that have one")
    n_healthy: int
    n_scenes: int
    excluded: tuple[Exclusion, ...] = ()
    n_missing: int = 0
    privileged: bool = Field(False, description="some rollout used simulator state (expert)")
    warnings: tuple[str, ...] = ()

    @property
    def incomplete_tasks(self) -> tuple[str, ...]:
        """Tasks with missing or errored rollouts or an unmeasured ratio."""
        return tuple(t for t, s in self.tasks.items() if not s.complete)

    @property
    def complete(self) -> bool:
        """Every rollout the protocol calls for is present, none errored, every S_j measured
        (audit-failed rollouts are protocol outcomes: they leave their denominator only)."""
        return not self.incomplete_tasks

    @property
    def unscored_tasks(self) -> tuple[str, ...]:
        """Tasks without S_j (an unmeasured ratio): S_MAIL averages over the others."""
        return tuple(t for t, s in self.tasks.items() if s.S is None)


class Outcomes(FrozenModel):
    """Scene-level outcome codes, the common input of the scores and the bootstrap.

    ``codes[task]`` has shape (n_arms, n_j, 10): column 0 the healthy rollout, columns 1–9 the
    cells W30 … B60, each one of SUCCESS, FAILURE, EXCLUDED, MISSING, NOT_RUN. Scene i is the
    same frozen scene for every arm, which is what pairs the bootstrap.
    """

    arms: tuple[str, ...]
    info: dict[str, TaskInfo]
    codes: dict[str, np.ndarray]
    excluded: dict[str, tuple[Exclusion, ...]] = Field(default_factory=dict)
    privileged: dict[str, bool] = Field(default_factory=dict)
    notes: dict[str, tuple[str, ...]] = Field(default_factory=dict)

    @property
    def tasks(self) -> tuple[str, ...]:
        return tuple(self.info)

    def arm_index(self, arm: str) -> int:
        try:
            return self.arms.index(arm)
        except ValueError:
            raise ValueError(f"arm {arm!r} is not scored here; arms: {', '.join(self.arms)}") \
                from None

    def features(self, task: str) -> np.ndarray:
        """Per-scene 0/1 indicators (n_arms, n_j, 20) whose sums give every count of eq. 2.

        Columns: healthy in denominator, healthy success, then per cell "in the cell's
        denominator" (9) and "success in the cell" (9).
        """
        c = self.codes[task]
        h = c[..., 0]
        solved = h == SUCCESS
        cell = c[..., 1:]
        f = np.concatenate([
            (h != EXCLUDED)[..., None], solved[..., None],
            solved[..., None] & (cell != EXCLUDED), solved[..., None] & (cell == SUCCESS),
        ], axis=-1)
        return f.astype(np.float64)


def _column(rec: RolloutRecord) -> int:
    if rec.condition is Condition.H:
        return 0
    if rec.onset is None:
        raise ValueError(f"rollout {rec.key}: a {rec.condition.value} rollout needs its onset "
                         f"fraction")
    name = rec.cell.name
    if name not in CELL_NAMES or abs(rec.onset - round(rec.onset, 2)) > 1e-9:
        raise ValueError(f"rollout {rec.key}: onset {rec.onset} is not a scored onset; "
                         f"cells are {', '.join(CELL_NAMES)}")
    return 1 + CELL_NAMES.index(name)


def collect_outcomes(
    records: Iterable[RolloutRecord | Mapping[str, Any]],
    task_info: Mapping[str, Any],
    *,
    arms: Sequence[str] | None = None,
    seed: int | None = None,
) -> Outcomes:
    """Arrange rollout records as scene-level outcome codes per arm and task.

    Args:
        records: stored rollouts (``ResultsStore.rollouts()``); dicts are validated.
        task_info: ``task → {"n_scenes": n_j, "category": ...}`` for the run's suite.
        arms: arms to keep, in report order; default all, in order of first appearance.
        seed: keep only rollouts with this policy seed (needed when a store holds several).

    Raises:
        ValueError: a rollout names a task outside the suite, a scene index ≥ n_j, an
            unscored onset, or an arm/scene/cell has two rollouts (e.g. two seeds).
    """
    info = task_info_from(task_info)
    recs = [r if isinstance(r, RolloutRecord) else RolloutRecord.model_validate(r)
            for r in records]
    if seed is not None:
        recs = [r for r in recs if r.seed == seed]
    # Auxiliary fault operators (blackout, freeze, …) are diagnostic, not scored (App. A).
    auxiliary = [r for r in recs if r.stats.get("fault")]
    recs = [r for r in recs if not r.stats.get("fault")]
    found = list(dict.fromkeys(r.arm for r in recs))
    if arms is None:
        arms = found
    else:
        arms = list(dict.fromkeys(arms))
        unknown = [a for a in arms if a not in found]
        if unknown:
            raise ValueError(f"arm(s) {', '.join(map(repr, unknown))} have no rollouts"
                             f"{'' if seed is None else f' with seed {seed}'}; arms found: "
                             f"{', '.join(found) or '(none)'}")
    if not arms:
        raise ValueError("no rollouts to score")
    index = {a: i for i, a in enumerate(arms)}
    codes = {t: np.full((len(arms), ti.n_scenes, len(COLUMNS)), MISSING, np.int8)
             for t, ti in info.items()}
    seen: dict[tuple, RolloutRecord] = {}
    excluded: dict[str, list[Exclusion]] = {a: [] for a in arms}
    privileged = {a: False for a in arms}
    for r in recs:
        if r.arm not in index:
            continue
        if r.task not in info:
            raise ValueError(f"rollout {r.key} is of task {r.task!r}, which is not in the "
                             f"suite's tasks ({', '.join(info)}); is it from another suite?")
        n = info[r.task].n_scenes
        if r.scene >= n:
            raise ValueError(f"rollout {r.key}: scene {r.scene} is out of range for task "
                             f"{r.task!r}, which has n_j = {n} scenes (0 … {n - 1})")
        col = _column(r)
        slot = (r.arm, r.task, r.scene, col)
        if slot in seen:
            other = seen[slot]
            raise ValueError(
                f"arm {r.arm!r}, task {r.task!r}, scene {r.scene}, {COLUMNS[col]}: two rollouts "
                f"(policy seeds {other.seed} and {r.seed}): the records hold several runs; "
                f"score one at a time (seed=…, or `mail report --run-seed N`)")
        seen[slot] = r
        privileged[r.arm] |= r.privileged
        if r.status == "ok":
            code = SUCCESS if r.success else FAILURE
        else:
            code = EXCLUDED
            reason = r.error or (f"pre-onset divergence at step {r.audit_divergence}"
                                 if r.audit_divergence is not None else r.status)
            excluded[r.arm].append(Exclusion(arm=r.arm, task=r.task, scene=r.scene,
                                             column=COLUMNS[col], seed=r.seed,
                                             status=r.status, reason=reason))
        codes[r.task][index[r.arm], r.scene, col] = code
    notes: dict[str, list[str]] = {a: [] for a in arms}
    for t, c in codes.items():
        unsolved = c[:, :, 0] != SUCCESS
        for a in range(len(arms)):
            stray = int(np.sum(c[a][unsolved[a]][:, 1:] != MISSING))
            if stray:
                notes[arms[a]].append(
                    f"task {t}: {stray} fault rollout(s) of scenes without a healthy success "
                    f"were ignored (eq. 2 scores cells on healthy-solved scenes only)")
        c[:, :, 1:][unsolved] = NOT_RUN
    for a in arms:
        n_aux = sum(r.arm == a for r in auxiliary)
        if n_aux:
            notes[a].append(f"{n_aux} auxiliary fault rollout(s) (diagnostic operators) are not "
                            f"part of the score and were left out")
    for c in codes.values():
        c.flags.writeable = False  # scores and bootstrap read these; nothing may edit them
    return Outcomes(arms=tuple(arms), info=info, codes=codes,
                    excluded={a: tuple(v) for a, v in excluded.items()},
                    privileged=privileged, notes={a: tuple(v) for a, v in notes.items()})


def _ratio(num: int, den: int) -> float | None:
    return num / den if den > 0 else None


def _task_score(task: str, ti: TaskInfo, c: np.ndarray,
                errored: Mapping[str, int] | None = None) -> TaskScore:
    """Eq. 2 for one task from its (n_j, 10) outcome codes, written out literally.

    ``errored``: column → errored rollouts among the EXCLUDED codes (the rest failed the audit).
    """
    h = c[:, 0]
    n_h = int(np.sum(h == SUCCESS))                       # N^H_j
    h_den = int(np.sum(h != EXCLUDED))                    # n_j less errored healthy rollouts
    H = _ratio(n_h, h_den)                                # H_j = N^H_j / n_j
    solved = c[h == SUCCESS]
    n_success, n_scored, M = {}, {}, {}
    for k, name in enumerate(CELL_NAMES):
        col = solved[:, 1 + k]
        n_success[name] = int(np.sum(col == SUCCESS))     # N^c_j
        n_scored[name] = int(np.sum(col != EXCLUDED))     # N^H_j less excluded rollouts
        M[name] = _ratio(n_success[name], n_scored[name]) if n_h else None
    # An all-excluded ratio is unmeasured: it has no value, and neither has S_j (never a 0).
    unmeasured = (("H",) if H is None else ()) + tuple(
        name for name in CELL_NAMES if n_h and M[name] is None)
    if unmeasured:
        S = None
    else:  # a task without healthy success scores 0 (§3.2)
        S = (H + sum(M.values())) / 10 if n_h else 0.0
    missing = {col: int(np.sum(c[:, k] == MISSING)) for k, col in enumerate(COLUMNS)}
    errored = {k: v for k, v in (errored or {}).items() if v}
    return TaskScore(
        task=task, category=ti.category, n_scenes=ti.n_scenes, n_healthy=n_h,
        healthy_denominator=h_den, H=H, n_success=n_success, n_scored=n_scored, M=M, S=S,
        n_missing=sum(missing.values()), n_excluded=int(np.sum(c == EXCLUDED)),
        n_errored=sum(errored.values()), missing={k: v for k, v in missing.items() if v},
        errored=errored, unmeasured=unmeasured)


def _mean(xs: Iterable[float | None]) -> float | None:
    """Mean of the values that exist; None when there are none."""
    xs = [x for x in xs if x is not None]
    return float(sum(xs) / len(xs)) if xs else None


def _cell_mean(ts: Sequence[TaskScore], cell: str) -> float | None:
    """Suite mean of M_{c,j}: n/a (no healthy success) counts as 0 as in S_MAIL, an unmeasured
    cell (or a task whose healthy rollouts all errored) is left out; None (n/a) when no task has
    a healthy success."""
    if not any(s.n_healthy for s in ts):
        return None
    return _mean(s.M[cell] if s.n_healthy else 0.0 if s.H is not None else None for s in ts)


def score_outcomes(outcomes: Outcomes, arm: str) -> ArmScore:
    """Eq. 2 for one arm of ``outcomes``: per task, per category and S_MAIL."""
    a = outcomes.arm_index(arm)
    excluded = tuple(outcomes.excluded.get(arm, ()))
    errored: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    for e in excluded:
        if e.status == "errored":
            errored[e.task][e.column] += 1
    tasks = {t: _task_score(t, ti, outcomes.codes[t][a], errored.get(t))
             for t, ti in outcomes.info.items()}

    def means(ts: list[TaskScore]) -> tuple[float | None, dict[str, float | None], float | None]:
        return (_mean(s.H for s in ts), {c: _cell_mean(ts, c) for c in CELL_NAMES},
                _mean(s.S for s in ts))

    cats: dict[str, list[TaskScore]] = {}
    for s in tasks.values():
        cats.setdefault(s.category, []).append(s)
    categories = {}
    for cat, ts in cats.items():
        H, M, S = means(ts)
        categories[cat] = CategoryScore(
            category=cat, tasks=tuple(s.task for s in ts), n_healthy=sum(s.n_healthy for s in ts),
            n_scenes=sum(s.n_scenes for s in ts), H=H, M=M, S=S)
    H, M, S = means(list(tasks.values()))
    n_missing = sum(s.n_missing for s in tasks.values())
    notes = list(outcomes.notes.get(arm, []))
    incomplete = [s for s in tasks.values() if not s.complete]
    if incomplete:
        def why(s: TaskScore) -> str:
            parts = [f"{s.n_missing} missing"] if s.n_missing else []
            parts += [f"{s.n_errored} errored"] if s.n_errored else []
            parts += [f"no value for {', '.join(s.unmeasured)} (every rollout excluded)"] \
                if s.unmeasured else []
            return f"{s.task} ({'; '.join(parts)})"

        unscored = [s.task for s in incomplete if s.S is None]
        notes.insert(0, f"arm {arm!r}: INCOMPLETE run — {', '.join(map(why, incomplete))}; "
                        + (f"S_MAIL averages {len(tasks) - len(unscored)} of {len(tasks)} tasks "
                           f"({', '.join(unscored)} unscored); " if unscored else "")
                        + ("missing rollouts count as not solved (lower bounds); "
                           if n_missing else "") + "rerun the same `mail run`"
                        + (" with --retry-errored" if any(s.n_errored for s in incomplete)
                           else "") + " to complete it")
    if excluded:
        notes.append(f"arm {arm!r}: {len(excluded)} rollout(s) errored or failed the audit and "
                     f"are excluded from their denominators (see the excluded table)")
    return ArmScore(
        arm=arm, tasks=tasks, categories=categories, H=H, M=M, s_mail=S,
        n_healthy=sum(s.n_healthy for s in tasks.values()),
        n_scenes=sum(s.n_scenes for s in tasks.values()), excluded=excluded,
        n_missing=n_missing, privileged=outcomes.privileged.get(arm, False),
        warnings=tuple(notes))


def score(
    records: Iterable[RolloutRecord | Mapping[str, Any]] | Outcomes,
    task_info: Mapping[str, Any] | None = None,
    *,
    arms: Sequence[str] | None = None,
    seed: int | None = None,
    warn: bool = True,
) -> dict[str, ArmScore]:
    """Score every arm (eq. 2). Returns ``arm → ArmScore`` in report order.

    Args:
        records: stored rollouts, or ``Outcomes`` already collected.
        task_info: the suite's ``task → {"n_scenes", "category"}`` (not needed for Outcomes).
        arms, seed: as in ``collect_outcomes``.
        warn: emit a ``CoverageWarning`` for each arm with missing rollouts.
    """
    if isinstance(records, Outcomes):
        outcomes = records
    else:
        if task_info is None:
            raise ValueError("score(records, task_info): task_info (the suite's n_j and "
                             "categories) is required")
        outcomes = collect_outcomes(records, task_info, arms=arms, seed=seed)
    out = {a: score_outcomes(outcomes, a) for a in (arms or outcomes.arms)}
    if warn:
        for s in out.values():
            if not s.complete:
                warnings.warn(s.warnings[0], CoverageWarning, stacklevel=2)
    return out
