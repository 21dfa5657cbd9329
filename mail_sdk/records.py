"""What one rollout leaves in the results store, read by scoring and reports.

Keyed by (arm, task, scene, condition, onset, seed). ``status`` separates outcomes that count
(``ok``) from those excluded and reported separately (``errored``, ``audit_failed``): an
errored rollout is never a task failure (DESIGN.md "The benchmark protocol").
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from .types import Cell, Condition, FrozenModel

Status = Literal["ok", "errored", "audit_failed"]


class RolloutRecord(FrozenModel):
    arm: str
    task: str
    scene: int = Field(ge=0)
    condition: Condition
    onset: float | None = Field(None, description="onset fraction f; None for the healthy rollout")
    seed: int
    status: Status = "ok"
    success: bool = False
    steps: int = Field(0, ge=0, description="control steps executed")
    t_healthy: int | None = Field(None, description="completion step of the healthy rollout")
    t_f: int | None = Field(None, description="onset step T_f (eq. 1)")
    error: str | None = None
    audit_divergence: int | None = Field(None, description="first diverging pre-onset step")
    wall_s: float = 0.0
    privileged: bool = False
    weights: str | None = Field(None, description="the policy's declared weights identity")
    stats: dict[str, Any] = Field(default_factory=dict, description="route statistics, timings")

    @property
    def cell(self) -> Cell | None:
        return None if self.condition is Condition.H else Cell(condition=self.condition,
                                                               onset=self.onset)

    @property
    def key(self) -> tuple:
        return (self.arm, self.task, self.scene, self.condition.value, self.onset, self.seed)
