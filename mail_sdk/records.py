"""What one rollout leaves in the results store, read by scoring and reports.

Keyed by one :class:`RolloutKey` (arm, task, scene, condition, onset, seed, fault), the same
for the job that runs it, the store that keeps it and the protocol that resumes it. ``status`` separates outcomes that count
(``ok``) from those excluded and reported separately (``errored``, ``audit_failed``): an
errored rollout is never a task failure (DESIGN.md "The benchmark protocol").
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple

from pydantic import Field

from .types import Cell, Condition, FrozenModel

Status = Literal["ok", "errored", "audit_failed"]


class RolloutKey(NamedTuple):
    """The one key of a rollout: the store's primary key, a job's identity, what resumes.

    ``condition`` is the condition's letter, ``onset`` None for the healthy rollout, ``fault``
    the name of an auxiliary (or smoke) schedule, empty for the official cells.
    """

    arm: str
    task: str
    scene: int
    condition: str
    onset: float | None
    seed: int
    fault: str = ""

    def __str__(self) -> str:
        what = "H" if self.onset is None else Cell(condition=self.condition,
                                                   onset=self.onset).name
        return f"{self.arm}/{self.task}/{self.scene}/{self.fault or what}"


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
    def key(self) -> RolloutKey:
        """The key of this record as an official rollout (an auxiliary one adds its fault)."""
        return RolloutKey(self.arm, self.task, self.scene, self.condition.value, self.onset,
                          self.seed)
