"""The rollout engine: one closed-loop episode under a fault schedule (paper §3.2).

The policy is queried on a precomputed plan (``faults.query_plan``): every
min(query_interval, h) control steps, and at each fault onset T_f the rest of the current
chunk is discarded and the policy is queried at once (q_f). At a query the engine renders
*only* the cameras that deliver a fresh frame at that step — an interrupted camera is never
rendered, so its pixels cannot reach the policy or any predictor (leakage guard). The
delivered observation goes through the Router (eq. 5, eq. 9) before the policy sees it.

Everything a rollout needs travels in a ``RolloutJob`` (pure data), so the same job gives
the same result in this process, in a pool worker or on a Ray actor. A healthy rollout can keep
a snapshot at each query, and a fault rollout start from one (``forks.py``): the same result as
a replay from step 0, without simulating the prefix again.

Every plugin call (env, policy, predictor, gate) runs under its arm's deadline
(``Arm.deadlines``, through ``Watch``): a call that hangs errors its rollout, naming the
plugin, the call and the deadline, and never freezes the run.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import json
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from pydantic import Field, InstanceOf

from ..arms import Arm, ArmsError, Deadlines, PluginRef, RouteSpec, plugin_refs
from ..errors import MailError
from ..plugins import SINGULAR
from ..protocols import (Closeable, Env, EnvSpec, Instructed, NamedProprio, PolicySpec,
                         Privileged, Scene, TaskSpec)
from ..records import RolloutKey, RolloutRecord
from ..routing import Route, RouteRecord, Router, RoutingError
from ..schedules import FaultSchedule
from ..tap import tap_from_env
from ..types import (ActionChunk, CameraSpec, Condition, Frame, FrozenModel, Observation,
                     Provenance, Role)
from .cameras import camera_view
from .faults import Delivery, capture_steps, query_plan
from .forks import Fork, ForkPoint, Prefix, cannot_fork

__all__ = ["RolloutJob", "RolloutResult", "Trace", "Worker", "Watch", "run_rollout",
           "policy_seed", "digest", "EngineError", "RolloutError", "DeadlineExceeded"]


class EngineError(MailError, RuntimeError):
    """A plugin broke its contract during a rollout; the message says which and where."""


class RolloutError(MailError, RuntimeError):
    """A rollout failed; the message starts with where (e.g. ``policy.act at query 3``)."""


class DeadlineExceeded(BaseException):
    """A plugin call overran its deadline. Not an ``Exception``: a plugin's own
    ``except Exception`` must not swallow it."""


class Watch:
    """The deadline of every plugin call of the current rollout (``Arm.deadlines``).

    This one enforces it in this process with SIGALRM, which interrupts the call with
    ``DeadlineExceeded`` (main thread on POSIX only; elsewhere deadlines are not enforced).
    The local pool's workers use a watch that tells the driver instead, and the driver kills
    and replaces a worker whose call overran: that also ends a call stuck in C code.
    """

    in_process = True  # enforced here, with SIGALRM

    def __init__(self):
        self.deadlines = Deadlines()
        self.arm = ""
        self.where = ["setup"]  # where the rollout is (the engine keeps it current)
        self._calls: list[tuple[float, str]] = []  # (expiry, description), innermost last
        self._alarm = False

    @contextlib.contextmanager
    def rollout(self, arm: Arm):
        """The scope of one rollout of ``arm``: its deadlines apply to the calls inside."""
        self.deadlines, self.arm, self.where[0] = arm.deadlines, arm.name, "setup"
        self._alarm = self.in_process and hasattr(signal, "setitimer") and \
            threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGALRM, self._expired) if self._alarm else None
        try:
            yield
        finally:
            self._calls.clear()
            self._set(None)
            if self._alarm:
                signal.signal(signal.SIGALRM, previous)
                self._alarm = False

    @contextlib.contextmanager
    def call(self, kind: str, name: str, method: str):
        """One call of plugin ``name`` of ``kind`` (a ``Deadlines`` field)."""
        seconds = getattr(self.deadlines, kind)
        expiry = None if seconds is None else time.monotonic() + seconds
        if expiry is None or (self._calls and self._calls[-1][0] <= expiry):
            yield  # no limit, or the enclosing call's earlier deadline governs
            return
        self._calls.append((expiry, (
            f"{self.where[0]}: {kind} {name!r}: {method}() did not return within its deadline "
            f"of {seconds:g} s (deadlines.{kind} of arm {self.arm!r})")))
        self._set(self._calls[-1])
        try:
            yield
        finally:
            self._calls.pop()
            self._set(self._calls[-1] if self._calls else None)

    def _set(self, call: tuple[float, str] | None) -> None:
        """Arm the timer for ``call`` (expiry, description), or disarm it."""
        if self._alarm:
            left = 0.0 if call is None else max(call[0] - time.monotonic(), 1e-4)
            signal.setitimer(signal.ITIMER_REAL, left)

    def _expired(self, signum, frame) -> None:  # noqa: ARG002
        if self._calls:
            raise DeadlineExceeded(self._calls[-1][1])


class _Watched:
    """A plugin whose every method call runs under the watch's deadline for its kind."""

    __slots__ = ("_obj", "_kind", "_name", "_watch")

    def __init__(self, obj: Any, kind: str, name: str, watch: Watch):
        self._obj, self._kind, self._name, self._watch = obj, kind, name, watch

    def __getattr__(self, attr: str) -> Any:
        value = getattr(self._obj, attr)
        if attr.startswith("_") or not callable(value):
            return value
        watch, kind, name = self._watch, self._kind, self._name

        def call(*args, **kwargs):
            with watch.call(kind, name, attr):
                return value(*args, **kwargs)
        return call


def _describe(e: BaseException) -> str:
    if isinstance(e, (EngineError, RoutingError)):
        return str(e)
    tb = traceback.extract_tb(e.__traceback__)
    at = f" [{tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}]" if tb else ""
    return f"{type(e).__name__}: {e}{at}"


def digest(a: Any) -> str:
    """16 hex digits of a blake2b hash of an array's dtype, shape and bytes."""
    a = np.ascontiguousarray(a)
    h = hashlib.blake2b(digest_size=8)
    h.update(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def policy_seed(run_seed: int, task: str, scene: int) -> int:
    """The per-rollout policy seed: a pure function of (run seed, task, scene), so every arm
    and every cell of a scene uses the same one (the paired design, §3.2)."""
    h = hashlib.blake2b(f"mail-bench/{run_seed}/{task}/{scene}".encode(), digest_size=4)
    return int.from_bytes(h.digest(), "little") & 0x7FFFFFFF


class RolloutJob(FrozenModel):
    """One rollout to run: arm, scene, condition, schedule, seed (pure data, picklable).

    Attributes:
        arm: the arm (policy, routes, cadence).
        suite: registered suite name, made in the worker.
        task: the task (its horizon is T_max).
        scene: the frozen scene.
        condition: H for the healthy rollout, else W/T/B.
        onset: onset fraction f of an official cell (or an auxiliary schedule's earliest).
        fault: auxiliary schedule text; empty for the healthy rollout and the nine cells.
        seed: the policy seed (``policy_seed``).
        t_healthy: completion step of the healthy rollout; needed for onset fractions.
        keep_forks: (healthy rollout) keep what its fault rollouts need to fork from it.
        fork: (fault rollout) start from this point of the healthy rollout instead of
            replaying its prefix from step 0 (``forks.fork_at``).
    """

    arm: Arm
    suite: str
    task: TaskSpec
    scene: Scene
    condition: Condition = Condition.H
    onset: float | None = None
    fault: str = ""
    seed: int
    t_healthy: int | None = Field(None, ge=1)
    keep_forks: bool = False
    fork: InstanceOf[Fork] | None = Field(None, repr=False)

    @property
    def schedule(self) -> FaultSchedule | None:
        if self.fault:
            return FaultSchedule.parse(self.fault)
        if self.condition is Condition.H:
            return None
        from ..types import Cell

        return FaultSchedule.of_cell(Cell(condition=self.condition, onset=self.onset))

    @property
    def key(self) -> RolloutKey:
        """The store's primary key of this job's rollout."""
        return RolloutKey(self.arm.name, self.task.name, self.scene.index, self.condition.value,
                          self.onset, self.seed, self.fault)

    @property
    def label(self) -> str:
        return str(self.key)


@dataclass
class Trace:
    """What the pre-onset audit compares (§3.2 step 5): per query the step, sim-state digest,
    proprio digest and returned-chunk digest; per control step the sim-state digest (all
    steps for the healthy rollout, up to the first fault step for a fault rollout)."""

    query_steps: list[int] = field(default_factory=list)
    state: list[str] = field(default_factory=list)
    proprio: list[str] = field(default_factory=list)
    chunks: list[str] = field(default_factory=list)
    step_state: list[str] = field(default_factory=list)

    def to_json(self) -> dict:
        return self.__dict__.copy()

    @classmethod
    def from_json(cls, d: dict) -> "Trace":
        return cls(**d)


@dataclass
class RolloutResult:
    """A finished rollout: its record, the executed actions, per-query records, the trace,
    and (a healthy rollout asked to ``keep_forks``) what its fault rollouts fork from."""

    record: RolloutRecord
    fault: str
    actions: np.ndarray
    queries: list[dict]
    trace: Trace
    prefix: Prefix | None = None


def _policy_cameras(policy_cams: tuple[CameraSpec, ...], env: EnvSpec) -> tuple[CameraSpec, ...]:
    by_name = {c.name: c for c in env.cameras}
    out = []
    for c in policy_cams:
        e = by_name.get(c.name)
        if e is None:
            raise EngineError(f"policy expects camera {c.name!r} but the env has "
                              f"{sorted(by_name)}; map camera names in the adapter's config, "
                              f"or per task in the arm (cameras: {{TASK: {{{c.name}: "
                              f"ENV_CAMERA}}}})")
        if e.role is not c.role:
            raise EngineError(f"camera {c.name!r}: the policy declares role {c.role.value} but "
                              f"the env says {e.role.value}")
        if e.shape != c.shape:
            raise EngineError(f"camera {c.name!r}: the policy expects {c.shape[:2]} but the env "
                              f"renders {e.shape[:2]}; configure one to match the other")
        out.append(e)
    return tuple(out)


def _policy_proprio(pspec: PolicySpec, env: Env) -> Callable[[], np.ndarray] | None:
    """The named proprio parts the policy reads, as a reader checked here (once, before step
    0) against what the env offers; ``None`` when it reads the env's default vector."""
    parts = pspec.proprio_parts
    if parts is None:
        return None
    offered = env.spec.proprio_parts if isinstance(env, NamedProprio) else {}
    unknown = [p for p in parts if p not in offered]
    if unknown:
        raise EngineError(f"policy reads proprio part(s) {unknown}, which the env does not "
                          f"offer; it offers: {sorted(offered) or 'none (not NamedProprio)'}")
    dim = sum(offered[p] for p in parts)
    if pspec.proprio_dim is not None and pspec.proprio_dim != dim:
        raise EngineError(f"policy proprio_dim {pspec.proprio_dim} ≠ {dim}, the width of its "
                          f"proprio_parts {list(parts)} in this env")
    parts = list(parts)

    def read() -> np.ndarray:
        p = np.asarray(env.proprio_of(parts), dtype=np.float64)
        if p.shape != (dim,):
            raise EngineError(f"env.proprio_of({parts}) returned shape {p.shape}; the env's "
                              f"proprio_parts say ({dim},)")
        return p
    return read


def run_rollout(env: Env, policy, router: Router, job: RolloutJob,
                where: list[str] | None = None) -> RolloutResult:
    """Run one episode of ``job`` on ``env`` with ``policy`` behind ``router``.

    Args:
        where: a one-item list the engine keeps set to where the rollout is (for messages).

    Raises:
        RolloutError: any failure, its message prefixed with where it happened (the Worker
            records it as an errored rollout, never as a task failure).
    """
    where = where if where is not None else ["setup"]
    where[0] = "setup"
    try:
        return _rollout(env, policy, router, job, where)
    except Exception as e:  # noqa: BLE001
        msg = _describe(e)
        raise RolloutError(msg if msg.startswith(where[0]) else f"{where[0]}: {msg}") from e


def _rollout(env: Env, policy, router: Router, job: RolloutJob, at: list[str]) -> RolloutResult:
    wall0 = time.perf_counter()
    espec: EnvSpec = env.spec
    pspec = policy.spec
    cams = _policy_cameras(tuple(pspec.cameras), espec)
    if pspec.action_dim != espec.action_dim:
        raise EngineError(f"policy action_dim {pspec.action_dim} ≠ env action_dim "
                          f"{espec.action_dim}")
    read_proprio = _policy_proprio(pspec, env)
    h = pspec.horizon
    if job.arm.horizon is not None and job.arm.horizon != h:
        raise EngineError(f"arm {job.arm.name!r}: horizon is {job.arm.horizon} but the policy "
                          f"declares an action horizon of {h}")
    n_exec = min(job.arm.query_interval, h)
    t_max = job.task.horizon
    schedule = job.schedule
    resolved = schedule.resolve(job.t_healthy, t_max, job.seed) if schedule else None
    plan = query_plan(t_max, n_exec, resolved.requery_steps if resolved else ())
    plan_set = set(plan)
    first_fault = resolved.first_step if resolved else None
    captures: dict[int, list[CameraSpec]] = {}
    if resolved:
        for c in cams:
            for s in capture_steps(plan, resolved, c.role):
                if s not in plan_set:
                    captures.setdefault(s, []).append(c)
    record_steps = t_max if first_fault is None else first_fault  # digests up to this step
    privileged = isinstance(policy, Privileged)
    fork = job.fork
    prefix = Prefix(refused=cannot_fork(env, policy, job.arm.policy.name)) \
        if job.keep_forks and schedule is None else None
    keeping = prefix is not None and not prefix.refused

    timings = {"policy_s": 0.0, "render_s": 0.0, "step_s": 0.0, "reset_s": 0.0, "fork_s": 0.0}
    trace = Trace()
    actions: list[np.ndarray] = []
    queries: list[dict] = []
    route_stats: dict[str, dict] = {}
    last: dict[str, np.ndarray] = {}  # last delivered pixels per camera (freeze)
    buffer: dict[str, list[tuple[int, np.ndarray]]] = {}  # stale captures per camera
    n_renders = 0

    def render(names: list[str], t: int) -> dict[str, np.ndarray]:
        nonlocal n_renders
        if not names:
            return {}
        r0 = time.perf_counter()
        imgs = env.render(names)
        timings["render_s"] += time.perf_counter() - r0
        n_renders += len(names)
        out = {}
        for c in cams:
            if c.name in names:
                if c.name not in imgs:
                    raise EngineError(f"env.render({names}) at step {t} returned no image for "
                                      f"{c.name!r}")
                px = np.asarray(imgs[c.name])
                try:
                    c.check_pixels(px, f"env.render at step {t}")
                except ValueError as e:
                    raise EngineError(str(e)) from None
                # Own the pixels: renderers may reuse their buffer, and history, freeze and
                # stale delivery keep frames across renders.
                out[c.name] = px.copy()
        return out

    def keep(c: CameraSpec, t: int, px: np.ndarray) -> None:
        if resolved and resolved.stale_windows(c.role):
            buf = buffer.setdefault(c.name, [])
            buf.append((t, px))
            if len(buf) > 64:
                del buf[:-64]

    at[0] = "env.reset"
    r0 = time.perf_counter()
    env.reset(job.scene)
    timings["reset_s"] = time.perf_counter() - r0
    initial = env.state_digest()
    instruction = job.task.instruction
    if isinstance(env, Instructed):
        instruction = env.instruction() or instruction
    at[0] = "policy.bind"
    if privileged:
        policy.bind(env)
    at[0] = "policy.reset"
    policy.reset(job.seed, instruction)
    router.reset(fork.history if fork else ())

    t, q = 0, 0
    queue = np.zeros((0, espec.action_dim))
    qi = 0
    executed: list[np.ndarray] = []
    path: list[np.ndarray] | None = [] if router.keeps_history else None  # motion budgets
    answered = -1  # the step whose query a fork has answered already
    if fork is not None:  # start where the healthy rollout stood (forks.py)
        at[0] = f"restoring the fork at step {fork.step}"
        f0 = time.perf_counter()
        env.restore(fork.env)
        policy.restore(fork.policy)
        timings["fork_s"] += time.perf_counter() - f0
        t, q = fork.step, fork.query
        actions, queries = list(fork.actions), list(fork.queries)
        trace = Trace(**{k: list(v) for k, v in fork.trace.to_json().items()})
        last = {n: f.pixels for n, f in fork.history[-1].frames.items() if f.pixels is not None}
        executed = actions[fork.trace.query_steps[-1]:]  # since the last query
        if fork.chunk is not None:  # the rest of the chunk of the query before the fork
            queue, answered = fork.chunk, fork.trace.query_steps[-1]
        if path is not None and fork.path is not None:  # the motion since the last query
            path = list(fork.path)  # (before T_f's own query if there is one), as a replay has it
    trace.step_state.append(env.state_digest() if fork else initial)  # restored: audited
    if keeping:
        prefix.policy, prefix.history = policy.snapshot(), router.keeps_history
    success = False
    while t < t_max:
        if t in plan_set and t != answered:
            # -- deliver: decide per camera, render only the fresh (or stale-captured) ones --
            at[0] = f"query {q} (step {t})"
            if keeping:
                f0 = time.perf_counter()
                here = env.snapshot()  # before rendering (which changes nothing)
                timings["fork_s"] += time.perf_counter() - f0
            kinds = {}
            for c in cams:
                kinds[c.name] = (resolved.delivery(c.role, t) if resolved
                                 else (Delivery.FRESH, 0, None))
            want = [c.name for c in cams if kinds[c.name][0] in (Delivery.FRESH, Delivery.STALE)]
            r_before = timings["render_s"]
            imgs = render(want, t)
            frames: dict[str, Frame] = {}
            faults_at: dict[str, str] = {}
            for c in cams:
                kind, delay, op = kinds[c.name]
                px: np.ndarray | None
                if kind is Delivery.FRESH:
                    px = imgs[c.name]
                    keep(c, t, px)
                elif kind is Delivery.STALE:
                    keep(c, t, imgs[c.name])
                    older = [p for s, p in buffer.get(c.name, []) if s <= t - delay]
                    px = older[-1] if older else None
                elif kind is Delivery.BLACK:
                    px = np.zeros(c.shape, np.uint8)
                elif kind is Delivery.FROZEN:
                    px = last.get(c.name)
                else:
                    px = None
                if op:
                    faults_at[c.name] = op
                if px is None:
                    frames[c.name] = Frame.missing(c.name, step=t)
                else:
                    last[c.name] = px
                    frames[c.name] = Frame(camera=c.name, pixels=px,
                                           provenance=Provenance.CAMERA, step=t)
            proprio = np.asarray(env.proprio(), dtype=np.float64)
            state = env.state_digest()
            obs = Observation(frames=frames, proprio=proprio, instruction=instruction, step=t,
                              query=q, proprio_path=np.stack(path) if path else None)
            ex = (np.stack(executed) if executed else np.zeros((0, espec.action_dim)))
            at[0] = f"routing at query {q} (step {t})"
            seen, rrecs = router.route(obs, ex)
            if read_proprio is not None:  # routes keep the env's layout; the policy its parts
                at[0] = f"proprio_of at query {q} (step {t})"
                seen = Observation(**{**dict(seen), "proprio": read_proprio()})
            at[0] = f"policy.act at query {q} (step {t})"
            p0 = time.perf_counter()
            chunk = policy.act(seen)
            dt = time.perf_counter() - p0
            timings["policy_s"] += dt
            if not isinstance(chunk, ActionChunk):
                raise EngineError(f"{at[0]}: returned {type(chunk).__name__}, not ActionChunk")
            if chunk.actions.shape != (h, espec.action_dim):
                raise EngineError(f"{at[0]}: returned actions of shape {chunk.actions.shape}; "
                                  f"the policy declares (horizon, action_dim) = "
                                  f"{(h, espec.action_dim)}")
            queue, qi, executed = chunk.actions[:n_exec], 0, []
            if keeping:
                f0 = time.perf_counter()
                prefix.points.append(ForkPoint(t, here, policy.snapshot(), queue, obs))
                timings["fork_s"] += time.perf_counter() - f0
            path = [] if path is not None else None
            trace.query_steps.append(t)
            trace.state.append(state)
            trace.proprio.append(digest(proprio))
            trace.chunks.append(digest(chunk.actions))
            rec: dict[str, Any] = {
                "q": q, "step": t,
                "frames": {n: f.provenance.value for n, f in seen.frames.items()},
                "policy_s": dt, "render_s": timings["render_s"] - r_before,
            }
            if faults_at:
                rec["faults"] = faults_at
            if rrecs:
                rec["routes"] = {r.value: rr.as_dict() for r, rr in rrecs.items()}
                _route_stats(route_stats, rrecs, q, t)
            queries.append(rec)
            q += 1
        elif t in captures:
            at[0] = f"stale capture at step {t}"
            imgs = render([c.name for c in captures[t]], t)
            for c in captures[t]:
                keep(c, t, imgs[c.name])
        if qi >= len(queue):
            raise EngineError(f"internal: no action left at step {t} (plan {plan[:8]}…)")
        a = queue[qi]
        qi += 1
        at[0] = f"env.step at step {t}"
        s0 = time.perf_counter()
        env.step(a)
        timings["step_s"] += time.perf_counter() - s0
        actions.append(a)
        executed.append(a)
        if path is not None:
            path.append(np.asarray(env.proprio(), dtype=np.float64))
        t += 1
        if keeping and prefix.points and t not in plan_set:  # a fork can start here (forks.py)
            at[0] = f"env.snapshot at step {t}"
            f0 = time.perf_counter()
            prefix.points[-1].after.append(env.snapshot())
            if path is not None:
                prefix.points[-1].path.append(path[-1])
            timings["fork_s"] += time.perf_counter() - f0
        if t <= record_steps:
            trace.step_state.append(env.state_digest())
        at[0] = f"env.success at step {t}"
        if env.success():
            success = True
            break

    wall = time.perf_counter() - wall0
    t_f = first_fault
    stats: dict[str, Any] = {
        **{k: round(v, 6) for k, v in timings.items()},
        "queries": q, "renders": n_renders, "initial_digest": initial,
    }
    if route_stats:
        stats["routes"] = route_stats
    if job.fault:
        stats["fault"] = job.fault
    if fork is not None:  # counts above are the episode's; these came with the fork
        stats["renders"] += fork.renders
        stats["fork"] = {"step": fork.step, "queries": fork.query, "renders": fork.renders}
    record = RolloutRecord(
        arm=job.arm.name, task=job.task.name, scene=job.scene.index, condition=job.condition,
        onset=job.onset, seed=job.seed, status="ok", success=success, steps=t,
        t_healthy=t if (job.condition is Condition.H and not job.fault and success)
        else job.t_healthy,
        t_f=t_f, wall_s=round(wall, 6), privileged=privileged, weights=pspec.weights,
        stats=stats)
    acts = np.stack(actions) if actions else np.zeros((0, espec.action_dim))
    return RolloutResult(record, job.fault, acts, queries, trace, prefix)


def _route_stats(stats: dict, rrecs: dict[Role, RouteRecord], q: int, t: int) -> None:
    for role, rr in rrecs.items():
        s = stats.setdefault(role.value, {"route": rr.route, "predicted_queries": 0,
                                          "missing_queries": 0, "withdrawn_query": None,
                                          "withdrawn_step": None, "failed": [],
                                          "generations": 0, "predictor_s": 0.0})
        if rr.state == "accepted":
            s["predicted_queries"] += 1
        else:
            s["missing_queries"] += 1
        if rr.state == "withdrawn":
            s["withdrawn_query"], s["withdrawn_step"], s["failed"] = q, t, list(rr.failed)
        s["generations"] = max(s["generations"], rr.generations)
        s["predictor_s"] = round(s["predictor_s"] + rr.predictor_s, 6)


def _errored(job: RolloutJob, message: str, wall: float) -> RolloutResult:
    rec = RolloutRecord(arm=job.arm.name, task=job.task.name, scene=job.scene.index,
                        condition=job.condition, onset=job.onset, seed=job.seed,
                        status="errored", error=message[:4000], t_healthy=job.t_healthy,
                        wall_s=round(wall, 6),
                        stats={"fault": job.fault} if job.fault else {})
    return RolloutResult(rec, job.fault, np.zeros((0, 0)), [], Trace())


class Worker:
    """Runs jobs in this process, keeping one env (one task) and the arms' plugins alive.

    One env per process: offscreen GL contexts of several envs in one process are known to
    cross-contaminate, so switching task closes the previous env first.

    Args:
        manager: the plugin manager (default: the process-wide one).
        watch: enforces the arms' deadlines on plugin calls (default: in this process).
        hosted: ``(kind, ref, slot) → plugin or None``: a plugin made elsewhere (a Ray GPU
            host, ``execution.GpuPlacement``) instead of here; ``None`` makes it here.
        remote_envs: every env in a child process (the suite's interpreter, else this one):
            a worker of lockstep lanes (mail_sdk.bench.lockstep) holds no simulator itself.
        front: ``(policy, ref) → what the rollout calls``, e.g. a lane's share of a batch.
    """

    def __init__(self, manager=None, watch: Watch | None = None,
                 hosted: Callable[[str, PluginRef, tuple], Any] | None = None,
                 remote_envs: bool = False, front: Callable[[Any, PluginRef], Any] | None = None):
        from ..plugins import get_manager

        self.manager = manager or get_manager()
        self.watch = watch or Watch()
        self.hosted, self.remote_envs, self.front = hosted, remote_envs, front
        self._suites: dict[str, Any] = {}
        self._env_key: tuple[str, str] | None = None
        self._env: Env | None = None
        self._plugins: dict[tuple, Any] = {}

    @property
    def task(self) -> tuple[str, str] | None:
        """(suite, task) of the env currently held, for scheduling affinity."""
        return self._env_key

    def env(self, suite: str, task: str) -> Env:
        key = (suite, task)
        if self._env_key != key:
            self._close_env()
            s = self._suites.get(suite)
            if s is None:
                python = (self.manager.env_python(suite) or sys.executable) \
                    if self.remote_envs else None
                s = self._suites[suite] = self.manager.make_suite(suite, python)
            with self.watch.call("env", f"{suite}/{task}", "make_env"):
                self._env = s.make_env(task)
            self._env_key = key
        return self._env

    def _close_env(self) -> None:
        if self._env is not None:
            try:
                self._env.close()
            finally:
                self._env, self._env_key = None, None
                gc.collect()

    def _plugin(self, kind: str, ref: PluginRef, slot: tuple = ()) -> Any:
        key = (kind, ref.name, json.dumps(ref.config, sort_keys=True, default=str), slot)
        obj = self._plugins.get(key)
        if obj is None:
            with self.watch.call(SINGULAR[kind], ref.name, "make"):
                obj = self.hosted(kind, ref, slot) if self.hosted else None  # on a GPU host
                if obj is None:
                    obj = self.manager.make(kind, ref.name, **ref.config)
                self._plugins[key] = obj
        return obj

    def _route(self, spec: RouteSpec | None, role: Role, slot: str) -> Route | None:
        if spec is None:
            return None
        return Route(_Watched(self._plugin("predictors", spec.predictor, (slot, role.value)),
                              "predictor", spec.predictor.name, self.watch),
                     _Watched(self._plugin("gates", spec.gate, (slot, role.value)), "gate",
                              spec.gate.name, self.watch), spec.label)

    def router(self, arm: Arm, cams: tuple[CameraSpec, ...], env: EnvSpec) -> Router:
        routes = {r: self._route(arm.routes.for_role(r), r, r.value) for r in Role}
        allv = {r: self._route(arm.routes.all_vision, r, "all_vision") for r in Role}
        return Router(cams, env, {r: v for r, v in routes.items() if v},
                      {r: v for r, v in allv.items() if v})

    def build(self, arm: Arm) -> None:
        """Make every plugin of ``arm`` (under its deadlines): a checkpoint that does not exist
        or a server that does not answer fails here, before any rollout runs.

        Raises:
            ArmsError: naming the arm, the field and the plugin's own error.
        """
        from ..plugins import PluginError

        with self.watch.rollout(arm):
            for where, kind, ref in plugin_refs(arm):
                try:
                    self._plugin(kind, ref)
                except (Exception, DeadlineExceeded) as e:  # noqa: BLE001 — the arm's error
                    # A PluginError already names the plugin and what its constructor did.
                    why = str(e) if isinstance(e, PluginError) else \
                        f"cannot make {ref.name!r}: " + (
                            str(e) if isinstance(e, DeadlineExceeded)
                            else f"{type(e).__name__}: {e}")
                    raise ArmsError(f"arm {arm.name!r}: {where}: {why}") from None

    def run(self, job: RolloutJob) -> RolloutResult:
        """Run ``job``; a plugin that raises, hangs past its deadline or breaks its contract
        gives an errored result."""
        t0 = time.perf_counter()
        stage = "making the env"
        with self.watch.rollout(job.arm):
            try:
                view = camera_view(self.env(job.suite, job.task.name),
                                   job.arm.cameras.get(job.task.name), job.task.name)
                env = _Watched(view, "env", f"{job.suite}/{job.task.name}", self.watch)
                stage = f"making policy {job.arm.policy.name!r}"
                policy = self._plugin("policies", job.arm.policy)
                if self.front is not None:
                    policy = self.front(policy, job.arm.policy)
                tapped = tap_from_env(policy,  # MAIL_TAP
                                      {"arm": job.arm.name, "task": job.task.name,
                                       "scene": job.scene.index, "rollout": job.label},
                                      job.arm.cameras.get(job.task.name))
                policy = _Watched(tapped, "policy", job.arm.policy.name, self.watch)
                stage = "matching the policy's cameras to the env's"
                cams = _policy_cameras(tuple(policy.spec.cameras), env.spec)
                stage = "making the routes"
                router = self.router(job.arm, cams, env.spec)
                stage = "rollout"
                return run_rollout(env, policy, router, job, self.watch.where)
            except DeadlineExceeded as e:
                msg = str(e)
            except Exception as e:  # noqa: BLE001 — recorded as errored, the run goes on
                msg = str(e) if isinstance(e, RolloutError) else f"{stage}: {_describe(e)}"
            # A crashed or hung plugin may hold a dead connection or a broken sim: rebuild.
            self.close()
        return _errored(job, msg, time.perf_counter() - t0)

    def close(self) -> None:
        """Close every cached plugin that has ``close()`` and the env."""
        for obj in self._plugins.values():
            if isinstance(obj, Closeable):
                try:
                    obj.close()
                except (Exception, DeadlineExceeded):  # noqa: BLE001
                    pass
        self._plugins.clear()
        try:
            self._close_env()
        except Exception:  # noqa: BLE001
            self._env, self._env_key = None, None
