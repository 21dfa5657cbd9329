"""MINT hyperparameters: the paper's Table 5 as pydantic models, the one place they live.

Every other module takes its defaults from here (the gates' configs subclass these models),
so an arm that overrides a value overrides it everywhere it is used, and a reader with the
paper open finds each number once. All models are frozen with ``extra="forbid"``.

Equations are cited by the compiled paper's numbers with its LaTeX label, e.g. "eq. 10
(eq:wrist_consistency)", so they can be found in the source too.

The normalised visual disagreement ``D`` of eq. 10 is defined here too
(:func:`visual_disagreement`), because the wrist-consistency and visual-change diagnostics a
world-model route emits and the thresholds below must mean the same thing for every route.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field, model_validator

from .types import FrozenModel

__all__ = [
    "FlowRouteConstants", "WorldModelRouteConstants", "CurriculumConstants",
    "ServingConstants", "MintConstants", "TABLE5", "visual_disagreement",
]


class FlowRouteConstants(FrozenModel):
    """Optical-flow route (Table 5, top block; Appendix B "Withdrawal").

    Admissible ranges A_{r,k} of ρ_q (eq:reliability): ``flow_confidence ≥ min``, accumulated
    motion ``≤ budget`` — the robot's path since the last real frame (q_f − 1, the frame the
    warp of eq. 6 starts from), integrated at control rate.
    The route is checked only once ``min_tenancy`` control steps have passed since onset and
    has no upper limit on its duration.
    """

    min_flow_confidence_wrist: float = Field(0.05, ge=0.0, le=1.0)
    min_flow_confidence_third_person: float = Field(0.08, ge=0.0, le=1.0)
    wrist_translation_budget: float = Field(
        0.15, gt=0.0, description="m, accumulated end-effector + base translation")
    wrist_rotation_budget: float = Field(
        0.70, gt=0.0, description="rad, accumulated end-effector + base rotation")
    third_person_translation_budget: float = Field(
        0.30, gt=0.0, description="m, accumulated base translation")
    third_person_rotation_budget: float = Field(
        0.70, gt=0.0, description="rad, accumulated base rotation")
    min_tenancy: int = Field(64, ge=0, description="control steps after onset before any check")


class WorldModelRouteConstants(FrozenModel):
    """World-model route (Table 5, middle block): checked on every block from the first."""

    max_wrist_consistency: float = Field(
        0.20, ge=0.0, description="max d^w = D(Î^w_q, I^w_q) (eq. 10, eq:wrist_consistency)")
    max_visual_change: float = Field(
        0.35, ge=0.0, description="max D between consecutive predicted third-person frames")
    min_visual_change_moving: float = Field(
        0.002, ge=0.0, description="min visual change while the robot moves (frozen rollout)")
    max_ood_fraction: float = Field(
        0.35, ge=0.0, le=1.0, description="max out-of-domain fraction of the conditioning")
    generation_cap: int = Field(8, ge=1, description="generated blocks allowed per episode")
    block_steps: int = Field(8, ge=1, description="control steps per generated block")

    @model_validator(mode="after")
    def _change_range(self) -> "WorldModelRouteConstants":
        if self.min_visual_change_moving > self.max_visual_change:
            raise ValueError(
                f"min_visual_change_moving ({self.min_visual_change_moving}) exceeds "
                f"max_visual_change ({self.max_visual_change}): no prediction could pass")
        return self

    @property
    def generation_cap_steps(self) -> int:
        """The cap in control steps (Table 5: 8 blocks = 64 steps)."""
        return self.generation_cap * self.block_steps


class CurriculumConstants(FrozenModel):
    """The availability curriculum C of eq. 4 (eq:train; Table 5, bottom block; Appendix B)."""

    p_healthy: float = Field(0.60, ge=0.0, le=1.0)
    p_wrist: float = Field(0.17, ge=0.0, le=1.0)
    p_third_person: float = Field(0.17, ge=0.0, le=1.0)
    p_all_vision: float = Field(0.06, ge=0.0, le=1.0)
    p_persistent: float = Field(0.7, ge=0.0, le=1.0,
                                description="a faulted episode loses the group persistently")
    onset_range: tuple[float, float] = Field(
        (0.3, 0.7), description="onset ~ U[lo, hi] as a fraction of the episode")

    @model_validator(mode="after")
    def _check(self) -> "CurriculumConstants":
        total = self.p_healthy + self.p_wrist + self.p_third_person + self.p_all_vision
        if abs(total - 1.0) > 1e-6:
            raise ValueError(f"curriculum probabilities must sum to 1, got {total:.6g}")
        lo, hi = self.onset_range
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(f"onset_range must satisfy 0 ≤ lo ≤ hi ≤ 1, got {(lo, hi)}")
        return self


class ServingConstants(FrozenModel):
    """Training and serving (Table 5, bottom block)."""

    fine_tuning_steps: int = Field(30_000, gt=0)
    query_interval: int = Field(8, gt=0, description="control steps between policy queries")
    action_horizon: dict[str, int] = Field(
        default_factory=lambda: {"gr00t-n1.5": 16, "pi0.5": 50},
        description="action horizon h per backbone")


class MintConstants(FrozenModel):
    """All of Table 5."""

    flow: FlowRouteConstants = Field(default_factory=FlowRouteConstants)
    world_model: WorldModelRouteConstants = Field(default_factory=WorldModelRouteConstants)
    curriculum: CurriculumConstants = Field(default_factory=CurriculumConstants)
    serving: ServingConstants = Field(default_factory=ServingConstants)


TABLE5 = MintConstants()
"""The paper's defaults. Override per arm through a gate's or predictor's config."""


def visual_disagreement(a: np.ndarray, b: np.ndarray) -> float:
    """Normalised visual disagreement D(a, b) of eq. 10 (eq:wrist_consistency): mean |a − b| / 255.

    0 for identical images, 1 for black against white. Both images are uint8 (or values on
    the uint8 scale) of the same shape; a route that compares images of different sizes
    resizes one to the other first (every route here compares at the model's resolution).

    Raises:
        ValueError: if the shapes differ.
    """
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"visual_disagreement: shapes differ, {a.shape} vs {b.shape}")
    return float(np.mean(np.abs(a.astype(np.float32) - b.astype(np.float32))) / 255.0)
