"""Fault schedules as data: the nine MAIL-Bench cells and the auxiliary (diagnostic) operators.

The grammar and its validation only (pydantic, no bench): arms files, the CLI and the store
use it; what a camera delivers at each step under a schedule is :mod:`mail_sdk.bench.faults`.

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

from pydantic import Field, field_validator, model_validator

from .errors import MailError
from .types import Cell, Condition, FrozenModel, Role, onset_step

__all__ = ["FaultKind", "FaultOp", "FaultSchedule", "FaultError", "ONSET_DECIMALS"]


class FaultError(MailError, ValueError):
    """A fault schedule is malformed; the message names the operator and the field."""


class FaultKind(str, enum.Enum):
    MISSING = "missing"
    LOSS = "loss"
    BLACKOUT = "blackout"
    FREEZE = "freeze"
    STALE = "stale"
    BURST = "burst"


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

    def resolve(self, t_healthy: int | None, t_max: int, seed: int):
        """Concrete step windows for one rollout (seed: the rollout's policy seed); what each
        role then delivers at each step is the bench's business (``mail_sdk.bench.faults``)."""
        from .bench.faults import ResolvedSchedule

        return ResolvedSchedule.of(self, t_healthy, t_max, seed)
