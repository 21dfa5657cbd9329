"""The pre-onset audit (paper §3.2): a fault rollout must replay the healthy one exactly
until its first fault step T_f — same executed actions, same proprioception, same simulator
state at every query, same state at T_f. A divergence means the two rollouts differ by more
than the camera intervention; it is recorded with the first diverging step and the rollout
is excluded from the scores (status ``audit_failed``), never silently averaged in.

A fault rollout forked from the healthy rollout (``forks.py``) inherits the prefix before its
fork point, so its audit covers the state it restored and every step it replayed up to T_f;
a drawn fraction of fault rollouts is replayed from step 0 and audited over the whole prefix.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .engine import Trace

__all__ = ["AuditResult", "audit_prefix"]


@dataclass(frozen=True)
class AuditResult:
    """``ok`` or the first diverging control step and what diverged there."""

    ok: bool
    first_divergence: int | None = None
    what: str = ""


def audit_prefix(healthy: Trace, healthy_actions: np.ndarray, fault: Trace,
                 fault_actions: np.ndarray, t_f: int) -> AuditResult:
    """Compare a fault rollout's prefix (control steps < ``t_f``) with the healthy one.

    Args:
        healthy: the healthy rollout's trace (per-step state digests over the episode).
        healthy_actions: its executed actions, shape (T_healthy, action_dim).
        fault: the fault rollout's trace.
        fault_actions: its executed actions.
        t_f: the first step the fault schedule may affect.
    """
    found: list[tuple[int, str]] = []
    n = min(t_f, len(healthy_actions), len(fault_actions))
    if n and not np.array_equal(healthy_actions[:n], fault_actions[:n]):
        diff = np.flatnonzero(np.any(healthy_actions[:n] != fault_actions[:n], axis=1))
        found.append((int(diff[0]), "executed action"))
    if len(fault_actions) < min(t_f, len(healthy_actions)):
        found.append((len(fault_actions), "episode ended before the onset"))
    hq = {s: i for i, s in enumerate(healthy.query_steps)}
    for i, s in enumerate(fault.query_steps):
        if s >= t_f:
            break
        j = hq.get(s)
        if j is None:
            found.append((s, "query cadence"))
            break
        for name in ("state", "proprio", "chunks"):
            if getattr(fault, name)[i] != getattr(healthy, name)[j]:
                found.append((s, {"state": "sim-state digest", "proprio": "proprioception",
                                  "chunks": "policy action chunk"}[name]))
                break
    # Per-step states up to and including T_f: the state the fault first acts on.
    m = min(len(healthy.step_state), len(fault.step_state), t_f + 1)
    for s in range(m):
        if healthy.step_state[s] != fault.step_state[s]:
            found.append((s, "sim-state digest"))
            break
    if not found:
        return AuditResult(True)
    step, what = min(found)
    return AuditResult(False, step, what)
