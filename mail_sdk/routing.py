"""Routing of missing views (paper §4.2–4.3): what the policy sees for each visual role.

Per role r at query q (eq. 5)::

    (I_q^r, 1)      if the camera delivered a frame           (m_q^r = 1)
    (Î_q^r, 1)      if it did not and the route is accepted    (m_q^r = 0, c_q^r = 1)
    (∅, 0)          otherwise                                  (m_q^r = 0, c_q^r = 0)

with the route state c_q^r = c_{q−1}^r ∧ ρ_q^r, c_{q_f}^r = 1 (eq. 9): withdrawal is final for
the episode. One route per role serves all of that role's cameras, so the two third-person
cameras are admitted and withdrawn together.

Timing of the check: the route is admitted at q_f (c = 1) and every prediction, the first
included, is checked before it is shown — a block that fails its checks is never supplied
(App. B: the world-model route "is withdrawn at the first rejected block"); the flow gate's
minimum tenancy keeps ρ = 1 over its first queries.

Predictors receive only what the runtime really has: ``start`` gets the lost cameras and the
observations delivered before the loss (earlier real frames), ``predict`` gets the current
observation with the lost cameras missing (surviving cameras, proprioception, instruction)
and the actions executed since the previous query. Nothing else is reachable from here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .errors import MailError
from .protocols import EnvSpec, Gate, Prediction, Predictor, Verdict
from .types import CameraSpec, Frame, Observation, Provenance, Role

__all__ = ["Route", "RouteState", "RouteRecord", "Router", "RoutingError"]


class RoutingError(MailError, RuntimeError):
    """A predictor or gate broke its contract; the message names the route and the query."""


@dataclass
class Route:
    """A predictor and the gate that decides whether its predictions are trusted.

    Attributes:
        predictor: proposes frames for the lost cameras (Predictor protocol).
        gate: turns the prediction's diagnostics into ρ_q (Gate protocol).
        name: for records, e.g. ``"flow/flow"``.
    """

    predictor: Predictor
    gate: Gate
    name: str = ""


@dataclass
class RouteState:
    """c_q of one role (eq. 9): starts accepted at q_f, and once withdrawn stays withdrawn.

    Attributes:
        accepted: the current c_q.
        withdrawn_query: query index at which ρ_q first was 0, if it was.
        withdrawn_step: control step of that query.
        failed: names of the checks that failed at withdrawal.
    """

    accepted: bool = True
    withdrawn_query: int | None = None
    withdrawn_step: int | None = None
    failed: tuple[str, ...] = ()

    def update(self, verdict: Verdict, query: int, step: int) -> bool:
        """c_q = c_{q−1} ∧ ρ_q (eq. 9); returns the new c_q."""
        if self.accepted and not verdict.accept:
            self.accepted = False
            self.withdrawn_query, self.withdrawn_step = query, step
            self.failed = tuple(verdict.failed)
        return self.accepted


@dataclass
class RouteRecord:
    """What happened to one missing role at one query (stored per query)."""

    route: str | None
    state: str  # "accepted" | "withdrawn" (at this query) | "off" (withdrawn earlier) | "none"
    failed: tuple[str, ...] = ()
    diagnostics: dict[str, float] = field(default_factory=dict)
    predictor_s: float = 0.0
    generations: int = 0

    def as_dict(self) -> dict:
        return {"route": self.route, "state": self.state, "failed": list(self.failed),
                "diagnostics": dict(self.diagnostics), "predictor_s": self.predictor_s,
                "generations": self.generations}


@dataclass
class _Segment:
    route: Route | None
    state: RouteState
    start_step: int
    started: bool = False


class Router:
    """Applies eq. 5 and eq. 9 to each query's delivered observation.

    Args:
        cameras: the cameras the policy sees, with their roles.
        env: the environment spec handed to predictors at ``start``.
        routes: route per role, used when that role alone is lost.
        all_vision: route per role, used for each lost role when every role is lost
            (condition B); one instance per role.

    No route for a role means the role stays missing. Call ``reset()`` at each episode, then
    ``route()`` at every query in order.
    """

    def __init__(self, cameras: Sequence[CameraSpec], env: EnvSpec,
                 routes: Mapping[Role, Route] | None = None,
                 all_vision: Mapping[Role, Route] | None = None):
        self.cameras = tuple(cameras)
        self.env = env
        self.routes = dict(routes or {})
        self.all_vision = dict(all_vision or {})
        self._by_role = {r: tuple(c for c in self.cameras if c.role is r) for r in Role}
        self._roles = tuple(r for r in Role if self._by_role[r])
        self.keeps_history = bool(self.routes or self.all_vision)
        self.reset()

    def reset(self, history: Sequence[Observation] = ()) -> None:
        """Start an episode: every route state back to c = 1, history cleared — or, for a
        rollout forked before any loss, the observations delivered before the fork."""
        self.history: list[Observation] = list(history) if self.keeps_history else []
        self._segments: dict[Role, _Segment] = {}
        self.states: dict[Role, RouteState] = {}

    def route(self, observation: Observation, executed: np.ndarray
              ) -> tuple[Observation, dict[Role, RouteRecord]]:
        """Return the observation the policy sees at this query, and per missing role a record.

        Args:
            observation: what the cameras delivered (lost cameras missing).
            executed: actions executed since the previous query, shape (k, action_dim).
        """
        frames = dict(observation.frames)
        records: dict[Role, RouteRecord] = {}
        lost_roles = [r for r in self._roles
                      if any(not observation.frames[c.name].available for c in self._by_role[r])]
        everything_lost = len(lost_roles) == len(self._roles)
        for role in self._roles:
            if role not in lost_roles:
                self._segments.pop(role, None)  # the real frame is back (eq. 5, first case)
                continue
            lost = tuple(c for c in self._by_role[role]
                         if not observation.frames[c.name].available)
            seg = self._segments.get(role)
            if seg is None:  # a new loss of this role: the route is admitted (c_{q_f} = 1)
                table = self.all_vision if everything_lost else self.routes
                state = self.states.setdefault(role, RouteState())
                seg = self._segments[role] = _Segment(table.get(role), state, observation.step)
            records[role] = self._route_role(role, lost, seg, observation, executed, frames)
        if self.keeps_history:
            self.history.append(observation)
        if not records:
            return observation, records
        return observation.model_copy(update={"frames": frames}), records

    def _route_role(self, role: Role, lost: tuple[CameraSpec, ...], seg: _Segment,
                    observation: Observation, executed: np.ndarray,
                    frames: dict[str, Frame]) -> RouteRecord:
        if seg.route is None:
            return RouteRecord(None, "none")
        name = seg.route.name
        if not seg.state.accepted:
            return RouteRecord(name, "off", seg.state.failed)
        where = f"route {name!r} for {role.value} at query {observation.query}"
        t0 = time.perf_counter()
        try:
            if not seg.started:
                seg.route.predictor.start(lost, tuple(self.history), self.env)
                seg.started = True
            pred = seg.route.predictor.predict(observation, np.asarray(executed))
        except Exception as e:  # noqa: BLE001 — a broken predictor errors the rollout, named
            raise RoutingError(f"{where}: predictor raised {type(e).__name__}: {e}") from e
        dt = time.perf_counter() - t0
        if not isinstance(pred, Prediction):
            raise RoutingError(f"{where}: predict() returned {type(pred).__name__}, "
                               "not Prediction")
        try:
            verdict = seg.route.gate.check(pred.diagnostics, role=role,
                                           steps_since_onset=observation.step - seg.start_step,
                                           generations=pred.generations)
        except Exception as e:  # noqa: BLE001
            raise RoutingError(f"{where}: gate raised {type(e).__name__}: {e}") from e
        if not isinstance(verdict, Verdict):
            raise RoutingError(f"{where}: gate returned {type(verdict).__name__}, not Verdict")
        diag = {k: float(v) for k, v in pred.diagnostics.items()}
        if not seg.state.update(verdict, observation.query, observation.step):  # eq. 9
            return RouteRecord(name, "withdrawn", tuple(verdict.failed), diag, dt,
                               pred.generations)
        for cam in lost:  # eq. 5, second case: every lost camera of the role, together
            if cam.name not in pred.frames:
                raise RoutingError(f"{where}: prediction lacks camera {cam.name!r} "
                                   f"(got {sorted(pred.frames)})")
            px = np.asarray(pred.frames[cam.name])
            try:
                cam.check_pixels(px, "prediction")
            except ValueError as e:
                raise RoutingError(f"{where}: {e}") from None
            frames[cam.name] = Frame(camera=cam.name, pixels=px, provenance=Provenance.PREDICTED,
                                     step=observation.step)
        return RouteRecord(name, "accepted", (), diag, dt, pred.generations)
