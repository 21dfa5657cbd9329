"""A gate of this package's own: the world-model gate plus a coverage check (Tutorial 2).

A gate is a pure function of a route's diagnostics (``mail_sdk.protocols.Gate``): it returns
ρ_q (eq:reliability) as a ``Verdict`` naming the checks that failed. Making the withdrawal
permanent (c_q = c_{q−1} ∧ ρ_q, eq. 9) is the router's job, not the gate's.
"""

from __future__ import annotations

from typing import Mapping

from pydantic import Field

from mail_sdk import Role, Verdict
from mail_gates.world_model import WorldModelGate


class CoverageGate:
    """Table 5's world-model checks, and ``valid_fraction`` ≥ ``min_valid_fraction``.

    Registered as gate ``world-model-coverage``. Its config is the world-model gate's (every
    Table 5 threshold, overridable in the arms file) plus one field.
    """

    class Config(WorldModelGate.Config):
        min_valid_fraction: float = Field(0.8, ge=0.0, le=1.0, description="share of the "
                                          "predicted pixels that must come from a real source")

    def __init__(self, config: "CoverageGate.Config | None" = None):
        self.config = config or self.Config()
        base = WorldModelGate.Config(**self.config.model_dump(exclude={"min_valid_fraction"}))
        self.table5 = WorldModelGate(base)

    def check(self, diagnostics: Mapping[str, float], *, role: Role, steps_since_onset: int,
              generations: int) -> Verdict:
        verdict = self.table5.check(diagnostics, role=role, steps_since_onset=steps_since_onset,
                                    generations=generations)
        failed = list(verdict.failed)
        if not diagnostics.get("valid_fraction", 0.0) >= self.config.min_valid_fraction:
            failed.append("valid_fraction")   # missing or NaN fails too
        return Verdict(accept=not failed, failed=tuple(failed))
