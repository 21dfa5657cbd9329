"""The world-model route's gate (paper §4.3 "World-model route", Appendix B, Table 5)."""

from __future__ import annotations

from typing import Mapping

from mail_sdk.constants import WorldModelRouteConstants
from mail_sdk.protocols import Verdict
from mail_sdk.types import Role

from ._checks import as_role, check_counter, within

__all__ = ["WorldModelGate"]


class WorldModelGate:
    """ρ_q (eq:reliability) of the world-model route, checked on every block from the first.

    Checks, each named in ``Verdict.failed`` when it fails:

    - ``wrist_consistency``: d^w = D(Î^w_q, I^w_q) ≤ 0.20 (eq. 10, eq:wrist_consistency), D the
      normalised disagreement of :func:`mail_sdk.constants.visual_disagreement`;
    - ``visual_change``: change between consecutive predicted third-person frames ≤ 0.35
      (a jump is a hallucination);
    - ``visual_change_moving``: visual change ≥ 0.002 while the robot moves (``moving`` = 1): a
      frozen rollout under motion has stopped following the actions;
    - ``moving``: the route must report whether the robot moved (0/1);
    - ``ood_fraction``: out-of-domain fraction of the conditioning ≤ 0.35;
    - ``generation_cap``: at most 8 generated blocks (64 steps); block 9 is rejected.

    A diagnostic that is missing or not finite fails its check. Withdrawal being permanent
    (eq. 9) and the two third-person cameras being admitted together are the router's rules.

    Args:
        config: thresholds; defaults are the paper's Table 5.
    """

    class Config(WorldModelRouteConstants):
        """Table 5's world-model block (:class:`mail_sdk.constants.WorldModelRouteConstants`)."""

    def __init__(self, config: "WorldModelGate.Config | None" = None) -> None:
        self.config = config if config is not None else self.Config()

    def check(self, diagnostics: Mapping[str, float], *, role: Role | str = Role.THIRD_PERSON,
              steps_since_onset: int = 0, generations: int) -> Verdict:
        """Return ρ_q and the names of the failed checks.

        Args:
            diagnostics: the world model's z_{q,k} (``wrist_consistency``, ``visual_change``,
                ``moving``, ``ood_fraction``).
            role: the role served; all roles use the same thresholds.
            steps_since_onset: unused: there is no tenancy, every block is checked.
            generations: blocks generated so far in this episode (``Prediction.generations``).
        """
        as_role(role, "world-model gate")
        check_counter(steps_since_onset, "steps_since_onset", "world-model gate")
        blocks = check_counter(generations, "generations", "world-model gate")
        c = self.config
        failed = []
        if not within(diagnostics, "wrist_consistency", lo=0.0, hi=c.max_wrist_consistency):
            failed.append("wrist_consistency")
        if not within(diagnostics, "visual_change", lo=0.0, hi=c.max_visual_change):
            failed.append("visual_change")
        if not within(diagnostics, "moving", lo=0.0, hi=1.0):
            failed.append("moving")
        elif float(diagnostics["moving"]) >= 0.5 and not within(
                diagnostics, "visual_change", lo=c.min_visual_change_moving):
            failed.append("visual_change_moving")
        if not within(diagnostics, "ood_fraction", lo=0.0, hi=c.max_ood_fraction):
            failed.append("ood_fraction")
        if blocks > c.generation_cap:
            failed.append("generation_cap")
        return Verdict(accept=not failed, failed=tuple(failed))
