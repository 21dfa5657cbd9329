"""Fault schedules: the nine MAIL-Bench cells and the auxiliary (diagnostic) operators.

A schedule is a composition of operators, each acting on one or more visual roles from an
onset. The official cells are one ``missing`` operator each (hard missing from T_f, eq. 1);
the auxiliary operators of the paper's appendix are diagnostic only, never in S_MAIL:

==========  =====================================================================
missing     no frame, availability 0, until the end of the episode (hard missing)
loss        like ``missing`` but for ``duration`` control steps, then recovery
blackout    a black frame is delivered with availability 1
freeze      the last delivered frame is repeated, availability 1
stale       the frame captured ``delay`` control steps earlier is delivered
burst       seeded intermittent dropout: from the onset, each control step starts a
            burst of ``length`` missing steps with probability ``p``
==========  =====================================================================

Text form (CLI ``--faults``, arms files ``faults:``), operators joined by ``+``::

    KIND:ROLES@ONSET[:key=value...]     e.g.  missing:wrist@0.30
                                              stale:third_person@0.45:delay=16
                                              loss:all@0.3:duration=40+blackout:wrist@s100

``ROLES`` is ``wrist``, ``third_person`` or ``all`` (comma-separated allowed); ``ONSET`` is a
fraction f of the healthy completion time (T_f by eq. 1) or ``sN`` for absolute step N.
Where operators overlap on a role the most severe wins:
missing/loss/burst > blackout > freeze > stale > fresh.
"""

from __future__ import annotations

import enum
import hashlib
from dataclasses import dataclass
from typing import Iterable, Sequence

from pydantic import Field, field_validator, model_validator

from ..errors import MailError
from ..types import Cell, Condition, FrozenModel, Role, onset_step

__all__ = [
    "FaultKind", "FaultOp", "FaultSchedule", "Delivery", "ResolvedSchedule", "FaultError",
    "query_plan",
]


class FaultError(MailError, ValueError):
    """A fault schedule is malformed; the message names the operator and the field."""


class FaultKind(str, enum.Enum):
    MISSING = "missing"
    LOSS = "loss"
    BLACKOUT = "blackout"
    FREEZE = "freeze"
    STALE = "stale"
    BURST = "burst"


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
_PARAMS = {  # kind -> (required, allowed) parameter names
    FaultKind.MISSING: ((), ("duration",)),
    FaultKind.LOSS: (("duration",), ("duration",)),
    FaultKind.BLACKOUT: ((), ("duration",)),
    FaultKind.FREEZE: ((), ("duration",)),
    FaultKind.STALE: (("delay",), ("delay", "duration")),
    FaultKind.BURST: (("p",), ("p", "length", "duration")),
}
_ROLE_ORDER = (Role.WRIST, Role.THIRD_PERSON)
ONSET_DECIMALS = 6  # onset fractions are kept, keyed and stored to this many decimals


class FaultOp(FrozenModel):
    """One operator: what happens to which roles, from when, for how long.

    Attributes:
        kind: the operator (see the module docstring).
        roles: the visual roles it acts on; all cameras of a role share one state.
        onset: onset fraction f of the healthy completion time; T_f by eq. 1.
        at_step: absolute onset step (instead of ``onset``).
        duration: control steps the operator lasts; ``None`` = to the end of the episode.
        delay: ``stale`` only: age of the delivered frame in control steps (≥ 1).
        p: ``burst`` only: probability that a control step starts a burst.
        length: ``burst`` only: burst length in control steps.
        requery: discard the rest of the current chunk and query at the onset, as the
            benchmark does at T_f (§3.2); without it the fault first shows at the next query.
    """

    kind: FaultKind
    roles: tuple[Role, ...]
    onset: float | None = Field(None, gt=0.0, lt=1.0)
    at_step: int | None = Field(None, ge=0)
    duration: int | None = Field(None, gt=0)
    delay: int | None = Field(None, gt=0)
    p: float | None = Field(None, gt=0.0, le=1.0)
    length: int | None = Field(None, gt=0)
    requery: bool = True

    @model_validator(mode="after")
    def _check(self) -> "FaultOp":
        if not self.roles:
            raise ValueError(f"{self.kind.value}: names no role")
        if (self.onset is None) == (self.at_step is None):
            raise ValueError(f"{self.kind.value}: give exactly one of onset (fraction) or "
                             "at_step (absolute step)")
        required, allowed = _PARAMS[self.kind]
        for name in ("duration", "delay", "p", "length"):
            v = getattr(self, name)
            if name in required and v is None:
                raise ValueError(f"{self.kind.value}: needs {name}=…")
            if name not in allowed and v is not None:
                raise ValueError(f"{self.kind.value}: takes no {name} (allowed: "
                                 f"{', '.join(allowed) or 'none'})")
        return self

    @field_validator("onset", mode="after")
    @classmethod
    def _six_decimals(cls, v: float | None) -> float | None:
        # The store keys rollouts by the onset to 6 decimals: the schedule holds that value,
        # so its name, its job key and the stored row are one key (resume finds it).
        if v is None:
            return None
        f = round(v, ONSET_DECIMALS)
        if not 0.0 < f < 1.0:
            raise ValueError(f"onset fraction {v} rounds to {f} at {ONSET_DECIMALS} decimals; "
                             "it must lie in (0, 1)")
        return f

    @field_validator("roles", mode="after")
    @classmethod
    def _canonical_roles(cls, v: tuple[Role, ...]) -> tuple[Role, ...]:
        # Canonical order, no duplicates: equal operators get equal names.
        return tuple(r for r in _ROLE_ORDER if r in set(v))

    @property
    def name(self) -> str:
        roles = "all" if len(self.roles) == 2 else self.roles[0].value
        if self.at_step is not None:
            at = f"s{self.at_step}"
        else:  # two decimals like the cells (0.30), more only when needed: names are keys
            at = f"{self.onset:.2f}" if round(self.onset, 2) == self.onset else repr(self.onset)
        extra = "".join(f":{k}={getattr(self, k)}" for k in ("delay", "p", "length", "duration")
                        if getattr(self, k) is not None)
        if not self.requery:
            extra += ":requery=0"
        return f"{self.kind.value}:{roles}@{at}{extra}"

    def start_step(self, t_healthy: int | None, t_max: int) -> int:
        """The operator's first affected control step: T_f (eq. 1) or ``at_step``."""
        if self.at_step is not None:
            return min(self.at_step, t_max - 1)
        if t_healthy is None:
            raise FaultError(f"{self.name}: an onset fraction needs the healthy completion "
                             "time T_healthy; use an absolute onset (@sN) instead")
        return onset_step(self.onset, t_healthy, t_max)  # eq. 1

    @classmethod
    def parse(cls, text: str) -> "FaultOp":
        """Parse ``KIND:ROLES@ONSET[:key=value...]``."""
        text = text.strip()
        try:
            head, _, onset_and_params = text.partition("@")
            kind_s, _, roles_s = head.partition(":")
            if not onset_and_params or not roles_s:
                raise ValueError("expected KIND:ROLES@ONSET[:key=value...]")
            parts = onset_and_params.split(":")
            onset_s, params = parts[0], parts[1:]
            try:
                kind = FaultKind(kind_s.strip().lower())
            except ValueError:
                raise ValueError(f"unknown operator {kind_s!r}; operators are "
                                 f"{', '.join(k.value for k in FaultKind)}") from None
            roles: list[Role] = []
            for r in roles_s.split(","):
                r = r.strip().lower()
                if r == "all":
                    roles += list(_ROLE_ORDER)
                else:
                    try:
                        roles.append(Role(r))
                    except ValueError:
                        raise ValueError(f"unknown role {r!r}; roles are wrist, third_person, "
                                         "all") from None
            fields: dict = {"kind": kind, "roles": tuple(roles)}
            onset_s = onset_s.strip()
            if onset_s.lower().startswith("s"):
                fields["at_step"] = int(onset_s[1:])
            else:
                fields["onset"] = float(onset_s)
            for p in params:
                k, eq, v = p.partition("=")
                k = k.strip()
                if not eq or k not in ("duration", "delay", "p", "length", "requery"):
                    raise ValueError(f"bad parameter {p!r}; parameters are key=value with key in "
                                     "duration, delay, p, length, requery")
                fields[k] = (float(v) if k == "p" else bool(int(v)) if k == "requery"
                             else int(v))
            return cls(**fields)
        except Exception as e:  # noqa: BLE001 — one message naming the operator text
            msg = e.errors()[0]["msg"] if hasattr(e, "errors") else str(e)
            loc = ""
            if hasattr(e, "errors") and e.errors()[0].get("loc"):
                loc = ".".join(map(str, e.errors()[0]["loc"])) + ": "
            raise FaultError(f"fault operator {text!r}: {loc}{msg}") from None


class FaultSchedule(FrozenModel):
    """A composition of fault operators applied in one rollout."""

    ops: tuple[FaultOp, ...]

    @model_validator(mode="after")
    def _nonempty(self) -> "FaultSchedule":
        if not self.ops:
            raise ValueError("a fault schedule needs at least one operator")
        return self

    @property
    def name(self) -> str:
        return "+".join(op.name for op in self.ops)

    @property
    def roles(self) -> frozenset[Role]:
        return frozenset(r for op in self.ops for r in op.roles)

    @property
    def condition(self) -> Condition:
        """The availability condition whose roles this schedule touches (W, T or B)."""
        roles = self.roles
        if roles == {Role.WRIST}:
            return Condition.W
        if roles == {Role.THIRD_PERSON}:
            return Condition.T
        return Condition.B

    @property
    def onset(self) -> float | None:
        """The earliest onset fraction (None when every operator has an absolute onset)."""
        fs = [op.onset for op in self.ops if op.onset is not None]
        return min(fs) if fs else None

    @classmethod
    def parse(cls, text: str) -> "FaultSchedule":
        ops = tuple(FaultOp.parse(t) for t in text.split("+") if t.strip())
        if not ops:
            raise FaultError(f"fault schedule {text!r}: names no operator")
        return cls(ops=ops)

    @classmethod
    def of_cell(cls, cell: Cell) -> "FaultSchedule":
        """The official cell: hard missing of the cell's roles from T_f (§3.1)."""
        return cls(ops=(FaultOp(kind=FaultKind.MISSING, roles=tuple(cell.condition.lost_roles),
                                onset=cell.onset),))

    def resolve(self, t_healthy: int | None, t_max: int, seed: int) -> "ResolvedSchedule":
        """Concrete step windows for one rollout (seed: the rollout's policy seed)."""
        windows = []
        for i, op in enumerate(self.ops):
            start = op.start_step(t_healthy, t_max)
            end = t_max if op.duration is None else min(t_max, start + op.duration)
            windows.append(_Window(op, i, start, end))
        return ResolvedSchedule(self, tuple(windows), seed)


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
