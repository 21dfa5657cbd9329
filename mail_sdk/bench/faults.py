"""What each camera delivers at each control step under a fault schedule (the runtime side of
:mod:`mail_sdk.schedules`): the query plan with the chunk discard at T_f (§3.2), overlapping
operators (the most severe wins: missing/loss/burst > blackout > freeze > stale > fresh),
seeded bursts and stale captures.
"""

from __future__ import annotations

import enum
import hashlib
from dataclasses import dataclass
from typing import Iterable, Sequence

from ..schedules import FaultKind, FaultOp, FaultSchedule
from ..types import Role

__all__ = ["Delivery", "ResolvedSchedule", "query_plan", "capture_steps"]


class Delivery(enum.IntEnum):
    """What a camera delivers at one step; higher values are more severe and win overlaps."""

    FRESH = 0
    STALE = 1
    FROZEN = 2
    BLACK = 3
    MISSING = 4


_SEVERITY = {
    FaultKind.MISSING: Delivery.MISSING, FaultKind.LOSS: Delivery.MISSING,
    FaultKind.BURST: Delivery.MISSING, FaultKind.BLACKOUT: Delivery.BLACK,
    FaultKind.FREEZE: Delivery.FROZEN, FaultKind.STALE: Delivery.STALE,
}


@dataclass(frozen=True)
class _Window:
    op: FaultOp
    index: int
    start: int
    end: int  # exclusive


def _uniform(seed: int, index: int, step: int) -> float:
    """A counter-based uniform in [0, 1): the burst pattern of one step is a pure function
    of (seed, operator, step), so it is the same in every arm and replay."""
    h = hashlib.blake2b(f"burst/{seed}/{index}/{step}".encode(), digest_size=8).digest()
    return int.from_bytes(h, "little") / 2.0**64


@dataclass(frozen=True)
class ResolvedSchedule:
    """A schedule with concrete windows: answers what each role delivers at each step."""

    schedule: FaultSchedule
    windows: tuple[_Window, ...]
    seed: int

    @classmethod
    def of(cls, schedule: FaultSchedule, t_healthy: int | None, t_max: int,
           seed: int) -> "ResolvedSchedule":
        """``schedule``'s step windows for one rollout (seed: the rollout's policy seed)."""
        windows = []
        for i, op in enumerate(schedule.ops):
            start = op.start_step(t_healthy, t_max)
            end = t_max if op.duration is None else min(t_max, start + op.duration)
            windows.append(_Window(op, i, start, end))
        return cls(schedule, tuple(windows), seed)

    @property
    def first_step(self) -> int:
        """The first step any operator may affect; the audited prefix ends here."""
        return min(w.start for w in self.windows)

    @property
    def requery_steps(self) -> frozenset[int]:
        return frozenset(w.start for w in self.windows if w.op.requery)

    def _active(self, w: _Window, step: int) -> bool:
        if not (w.start <= step < w.end):
            return False
        if w.op.kind is not FaultKind.BURST:
            return True
        length = w.op.length or 1
        lo = max(w.start, step - length + 1)
        return any(_uniform(self.seed, w.index, s) < w.op.p for s in range(lo, step + 1))

    def delivery(self, role: Role, step: int) -> tuple[Delivery, int, str | None]:
        """(delivery kind, stale delay in steps or 0, operator name or None) at ``step``."""
        best, delay, name = Delivery.FRESH, 0, None
        for w in self.windows:
            if role in w.op.roles and self._active(w, step):
                d = _SEVERITY[w.op.kind]
                if d > best or (d is best is Delivery.STALE and (w.op.delay or 0) > delay):
                    best, name = d, w.op.kind.value
                    delay = (w.op.delay or 0) if d is Delivery.STALE else 0
        return best, delay, name

    def stale_windows(self, role: Role) -> list[tuple[int, int, int]]:
        """(start, end, delay) of the stale operators on ``role``."""
        return [(w.start, w.end, w.op.delay) for w in self.windows
                if w.op.kind is FaultKind.STALE and role in w.op.roles]


def query_plan(t_max: int, interval: int, requery: Iterable[int] = ()) -> list[int]:
    """Control steps at which the policy is queried.

    Every ``interval`` steps from 0; at each requery step (a fault onset T_f) the rest of the
    current chunk is discarded and the policy is queried at once (q_f, §3.2), and the cadence
    restarts from there. ``interval`` is already min(query interval, action horizon h).
    """
    if interval < 1:
        raise ValueError(f"query interval must be ≥ 1, got {interval}")
    pending = sorted(s for s in set(requery) if 0 <= s < t_max)
    steps, t = [], 0
    while t < t_max:
        steps.append(t)
        nxt = t + interval
        while pending and pending[0] <= t:
            pending.pop(0)
        if pending and pending[0] < nxt:
            nxt = pending.pop(0)
        t = nxt
    return steps


def capture_steps(plan: Sequence[int], resolved: ResolvedSchedule, role: Role) -> set[int]:
    """Extra steps at which a stale role must be captured so that the frame delivered at a
    query q is exactly the one of step q − delay (frames exist only where captured)."""
    out: set[int] = set()
    for start, end, delay in resolved.stale_windows(role):
        out.update(q - delay for q in plan if start <= q < end and q - delay >= 0)
    return out
