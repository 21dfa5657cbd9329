"""The availability curriculum C of missing-view fine-tuning (paper eq. 4, Table 5, App. B).

Framework-agnostic and numpy-only: it answers "which visual roles are available at frame t of
episode e" and nothing else, so the same sampler drives the reference trainer, an openpi
``image_masks`` transform, a GR00T data transform or a LeRobot dataset wrapper
(docs/recipes/).

Per episode, a condition is drawn with the probabilities of Table 5
(healthy / wrist / third-person / all vision = 0.60 / 0.17 / 0.17 / 0.06). A faulted episode is
*persistent* with p = 0.7: the lost roles are available up to an onset drawn from U[0.3, 0.7]
of the episode and missing from there to the end (MAIL's hard missing). Otherwise it has a few
short *intermittent* bursts. Availability is kept per role, not per camera, so the
third-person cameras always share one state.

Patterns are a pure function of ``(seed, epoch, episode)``: a data loader with several
workers, or a resumed run, gets the same pattern for the same episode without shared state.
"""

from __future__ import annotations

import math
from typing import Mapping, Sequence

import numpy as np
from pydantic import Field, model_validator

from .constants import CurriculumConstants
from .types import CameraSpec, Condition, Role, FrozenModel

__all__ = ["CurriculumConfig", "EpisodeAvailability", "AvailabilityCurriculum", "HEALTHY_ONLY"]

_ROLES: tuple[Role, ...] = (Role.WRIST, Role.THIRD_PERSON)
_CONDITIONS: tuple[Condition, ...] = (Condition.H, Condition.W, Condition.T, Condition.B)


class CurriculumConfig(CurriculumConstants):
    """The constants of C: Table 5's (``mail_sdk.constants``) plus the burst shape, our choice.

    The paper says only "short intermittent interruptions"; we use 1–3 bursts of 4–16 frames
    (0.2–0.8 s at 20 Hz, i.e. up to two queries at the query interval of 8).
    """

    bursts: tuple[int, int] = Field((1, 3), description="number of intermittent bursts, inclusive")
    burst_frames: tuple[int, int] = Field((4, 16), description="frames per burst, inclusive")

    @model_validator(mode="after")
    def _check_bursts(self) -> "CurriculumConfig":
        for name, (a, b) in (("bursts", self.bursts), ("burst_frames", self.burst_frames)):
            if not 1 <= a <= b:
                raise ValueError(f"curriculum: {name} must satisfy 1 <= lo <= hi, got {(a, b)}")
        return self

    @property
    def probabilities(self) -> np.ndarray:
        """P(H), P(W), P(T), P(B) in that order."""
        return np.array([self.p_healthy, self.p_wrist, self.p_third_person, self.p_all_vision])


HEALTHY_ONLY = CurriculumConfig(p_healthy=1.0, p_wrist=0.0, p_third_person=0.0, p_all_vision=0.0)
"""All cameras always available: the clean fine-tune of the paper's matched control."""


class EpisodeAvailability(FrozenModel):
    """One episode's sampled pattern: the role availability m_t^r for every frame t."""

    length: int = Field(gt=0)
    condition: Condition
    persistent: bool = Field(description="persistent loss from ``onset`` (else bursts); False when healthy")
    onset: int | None = Field(None, description="first missing frame of a persistent fault")
    wrist: np.ndarray = Field(description="bool (length,): wrist role available")
    third_person: np.ndarray = Field(description="bool (length,): third-person role available")

    def role(self, role: Role) -> np.ndarray:
        return self.wrist if role is Role.WRIST else self.third_person

    def at(self, t: int) -> dict[Role, bool]:
        """Availability of each role at frame ``t``."""
        if not 0 <= t < self.length:
            raise IndexError(f"frame {t} outside the episode of {self.length} frames")
        return {Role.WRIST: bool(self.wrist[t]), Role.THIRD_PERSON: bool(self.third_person[t])}

    def camera_masks(self, cameras: Sequence[CameraSpec]) -> dict[str, np.ndarray]:
        """Per-camera availability (length,) — cameras of one role share one array (App. B)."""
        return {c.name: self.role(c.role) for c in cameras}


class AvailabilityCurriculum:
    """Samples C over episodes; stateless, keyed by ``(seed, epoch, episode)``.

    Args:
        config: the constants (Table 5 defaults).
        seed: the curriculum's seed, recorded with the checkpoint.
    """

    def __init__(self, config: CurriculumConfig | None = None, seed: int = 0):
        self.config = config or CurriculumConfig()
        self.seed = int(seed)

    def _rng(self, episode: int, epoch: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, int(epoch), int(episode)])

    def episode(self, episode: int, length: int, epoch: int = 0) -> EpisodeAvailability:
        """The availability pattern of demonstration ``episode`` (``length`` frames) in ``epoch``."""
        if length <= 0:
            raise ValueError(f"episode {episode}: length must be positive, got {length}")
        return self._sample(self._rng(episode, epoch), length)

    def sample(self, rng: np.random.Generator, length: int) -> EpisodeAvailability:
        """Draw one pattern from an explicit generator (for callers that own their RNG)."""
        return self._sample(rng, length)

    def _sample(self, rng: np.random.Generator, length: int) -> EpisodeAvailability:
        cfg = self.config
        # A fixed number of draws per episode, whatever the branch: patterns of different
        # configs (e.g. clean vs missing-view) stay aligned draw for draw.
        u_cond, u_persist, u_onset = rng.random(3)
        n_bursts = int(rng.integers(cfg.bursts[0], cfg.bursts[1] + 1))
        starts = rng.random(cfg.bursts[1])
        lengths = rng.integers(cfg.burst_frames[0], cfg.burst_frames[1] + 1, size=cfg.bursts[1])

        cdf = np.cumsum(cfg.probabilities)
        condition = _CONDITIONS[min(int(np.searchsorted(cdf, u_cond, side="right")), 3)]
        lost = np.zeros(length, dtype=bool)
        persistent, onset = False, None
        if condition is not Condition.H:
            if u_persist < cfg.p_persistent:
                persistent = True
                lo, hi = cfg.onset_range
                f = lo + (hi - lo) * u_onset
                # Same rounding as the benchmark's onset step (eq. 1), within the episode.
                onset = min(length - 1, math.floor(f * length + 0.5))
                lost[onset:] = True
            else:
                for s, n in zip(starts[:n_bursts], lengths[:n_bursts]):
                    t0 = int(s * length)
                    lost[t0:t0 + int(n)] = True
        roles = condition.lost_roles
        wrist = ~lost if Role.WRIST in roles else np.ones(length, dtype=bool)
        third = ~lost if Role.THIRD_PERSON in roles else np.ones(length, dtype=bool)
        return EpisodeAvailability(length=length, condition=condition, persistent=persistent,
                                   onset=onset, wrist=_ro(wrist), third_person=_ro(third))

    def frame_masks(self, episodes: np.ndarray, frames: np.ndarray, lengths: np.ndarray,
                    epoch: int = 0) -> np.ndarray:
        """Role availability for a batch of (episode, frame) samples, shape (B, 2) [wrist, third].

        This is the thin transform a trainer calls per batch: each sample reads its episode's
        pattern at its frame, so frames of one episode in one epoch see one temporal pattern.
        """
        out = np.ones((len(episodes), 2), dtype=bool)
        cache: dict[int, EpisodeAvailability] = {}
        for i, (e, t, n) in enumerate(zip(episodes, frames, lengths)):
            e = int(e)
            if e not in cache:
                cache[e] = self.episode(e, int(n), epoch)
            pat = cache[e]
            out[i, 0], out[i, 1] = pat.wrist[int(t)], pat.third_person[int(t)]
        return out

    def camera_masks(self, masks: np.ndarray, cameras: Sequence[CameraSpec]) -> np.ndarray:
        """Expand role masks (B, 2) to camera masks (B, n_cameras) in ``cameras`` order."""
        col = [0 if c.role is Role.WRIST else 1 for c in cameras]
        return np.asarray(masks)[:, col]


def role_masks_to_dict(masks: np.ndarray) -> Mapping[Role, np.ndarray]:
    """(B, 2) role masks → {Role: (B,)} (for framework transforms that key by role)."""
    return {r: np.asarray(masks)[:, i] for i, r in enumerate(_ROLES)}


def _ro(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a
