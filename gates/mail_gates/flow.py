"""The optical-flow route's gate (paper §4.3 "Optical-flow route", Appendix B, Table 5)."""

from __future__ import annotations

from typing import Mapping

from mail_sdk.constants import FlowRouteConstants
from mail_sdk.protocols import Verdict
from mail_sdk.types import Role

from ._checks import as_role, check_counter, within

__all__ = ["FlowGate"]


class FlowGate:
    """ρ_q (eq:reliability) of the flow route: flow confidence and accumulated motion.

    Semantics (Appendix B "Withdrawal"): while fewer than ``min_tenancy`` control steps have
    passed since onset the route is accepted unconditionally; from then on every query checks

    - ``flow_confidence`` ≥ min confidence of the role (0.05 wrist / 0.08 third-person),
    - ``motion_translation`` ≤ translation budget of the role (m),
    - ``motion_rotation`` ≤ rotation budget of the role (rad),

    with no upper limit on how long the route may stay. The wrist budget bounds end-effector
    plus base motion, the third-person budget base motion only (Table 5), accumulated along the
    path at control rate since the last real frame (q_f − 1); the flow predictor reports the
    role's motion under these names. A diagnostic that is missing or not finite
    fails its check. Irreversibility (c_q = c_{q-1} ∧ ρ_q, eq. 9) is the router's, not this
    gate's: ``check`` is a pure function of its inputs.

    Args:
        config: thresholds; defaults are the paper's Table 5.
    """

    class Config(FlowRouteConstants):
        """Table 5's optical-flow block (:class:`mail_sdk.constants.FlowRouteConstants`)."""

    def __init__(self, config: "FlowGate.Config | None" = None) -> None:
        self.config = config if config is not None else self.Config()

    def thresholds(self, role: Role | str) -> dict[str, float]:
        """The role's admissible bounds: min confidence and the two motion budgets."""
        c = self.config
        if as_role(role, "flow gate") is Role.WRIST:
            return {"flow_confidence": c.min_flow_confidence_wrist,
                    "motion_translation": c.wrist_translation_budget,
                    "motion_rotation": c.wrist_rotation_budget}
        return {"flow_confidence": c.min_flow_confidence_third_person,
                "motion_translation": c.third_person_translation_budget,
                "motion_rotation": c.third_person_rotation_budget}

    def check(self, diagnostics: Mapping[str, float], *, role: Role | str,
              steps_since_onset: int, generations: int = 0) -> Verdict:
        """Return ρ_q and the names of the failed checks.

        Args:
            diagnostics: the flow predictor's z_{q,k}.
            role: the role the route serves (selects the thresholds).
            steps_since_onset: control steps since the interruption T_f.
            generations: ignored (the flow route generates nothing).
        """
        steps = check_counter(steps_since_onset, "steps_since_onset", "flow gate")
        t = self.thresholds(role)
        if steps < self.config.min_tenancy:
            return Verdict(accept=True)
        failed = []
        if not within(diagnostics, "flow_confidence", lo=t["flow_confidence"]):
            failed.append("flow_confidence")
        for name in ("motion_translation", "motion_rotation"):
            if not within(diagnostics, name, lo=0.0, hi=t[name]):
                failed.append(name)
        return Verdict(accept=not failed, failed=tuple(failed))
