"""The MAIL-Bench protocol (paper §3.2) as a resumable run over a results store.

For each (arm, task, scene): a healthy rollout with the policy seed s; success gives
T_healthy, failure excludes the scene from that arm's cells. Then, from the same frozen
state and with the same seed, one fault rollout per cell — W/T/B × f ∈ {0.30, 0.45, 0.60},
onset T_f = min(T_max − 1, ⌊f·T_healthy + 0.5⌋) (eq. 1) — and any auxiliary schedules.
Every fault rollout's pre-onset prefix is audited against the healthy one. A fault rollout
starts from its healthy rollout's state at T_f (a prefix fork, ``forks.py``) instead of
replaying the prefix, except a drawn fraction (``audit_replay``) replayed from step 0 for the
audit, and those that cannot fork (the reason is in each record and in the run's summary).

An auxiliary schedule with an absolute onset (``@s40``) needs no T_healthy and also runs on
scenes whose healthy rollout failed. **Smoke mode** (``smoke_t_healthy``, ``mail run
--smoke-t-healthy N``) bypasses the rule that conditions the cells on a healthy success (eq. 2):
a scene whose healthy rollout failed still gets its nine fault rollouts, with onsets from the
assumed completion step N (eq. 1), so a policy that cannot solve a task yet can exercise its
missing-camera path. Those rollouts are stored under ``smoke@T<N>/<cell>`` fault keys: they are
never returned by ``ResultsStore.rollouts()`` and never enter a score; reports list them apart.

A run is a function of what the store already holds: re-running the same command skips
every recorded rollout and continues; killing it at any moment loses only rollouts in flight.
"""

from __future__ import annotations

import collections
import functools
import hashlib
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

from pydantic import Field, field_validator

from ..arms import Arm
from ..errors import MailError
from ..schedules import FaultKind, FaultSchedule
from ..types import CELLS, Cell, Condition, FrozenModel
from .audit import audit_prefix
from .engine import RolloutJob, RolloutResult, Trace, Worker, policy_seed
from .execution import Executor, GpuPlacement, make_executor
from .forks import AUDIT, AUDIT_REPLAY, RESUMED, STALE, audited, fork_at
from .store import ResultsStore

__all__ = ["BenchConfig", "RunSummary", "run_bench", "plan_units", "BenchError", "SMOKE",
           "smoke_fault", "parse_smoke"]

SMOKE = "smoke@T"
"""Fault-key prefix of smoke rollouts: ``smoke@T<assumed T_healthy>/<cell or schedule>``."""


def smoke_fault(t_healthy: int, label: str) -> str:
    """The store's fault key of a smoke rollout of ``label`` (a cell name or a schedule)."""
    return f"{SMOKE}{t_healthy}/{label}"


def parse_smoke(fault: str) -> tuple[int, str] | None:
    """(assumed T_healthy, label) of a smoke fault key; None for any other key."""
    if not fault.startswith(SMOKE):
        return None
    t, _, label = fault[len(SMOKE):].partition("/")
    return int(t), label


class BenchError(MailError, ValueError):
    """A run cannot start as configured (unknown task, bad fault schedule, …)."""


class BenchConfig(FrozenModel):
    """What a run covers and how it is executed (everything but the arms).

    Attributes:
        suite: registered suite name.
        tasks: task names to run (``None``: all of the suite's tasks).
        scenes: the first N bench scenes of each task (``None``: all).
        cells: the official cells to run (default: all nine).
        faults: auxiliary fault schedules run for every arm (diagnostic, not scored).
        seed: the run seed; each rollout's policy seed is ``policy_seed(seed, task, scene)``.
        backend: ``local`` (process pool), ``lockstep`` (rollouts driven at once by this
            process, queries batched: bench.lockstep) or ``ray``.
        workers: worker processes; ``None`` = number of cores, 0 = this process.
        address: Ray cluster address (``None``: start a local cluster).
        gpu: with the ray backend, policies (and world-model predictors) on GPU hosts,
            rollout workers without a GPU (``execution.GpuPlacement``).
        retry_errored: re-run rollouts recorded as errored (e.g. after restarting a server).
        smoke_t_healthy: smoke mode — give scenes whose healthy rollout failed their fault
            rollouts anyway, onsets from this assumed completion step (flagged, never scored).
        env_python: run the suite's simulator in a child process started with this interpreter
            (``mail_sdk.remote_env``; overrides the one the suite declares).
        audit_replay: fraction of the fault rollouts replayed from step 0 and audited against
            the healthy prefix (drawn by rollout key); the others fork from the healthy
            rollout's state at T_f. 1 replays every one (no forks).
    """

    suite: str = "embedded"
    tasks: tuple[str, ...] | None = None
    scenes: int | None = Field(None, gt=0)
    cells: tuple[Cell, ...] = CELLS
    faults: tuple[str, ...] = ()
    seed: int = 0
    backend: str = "local"
    workers: int | None = Field(None, ge=0)
    address: str | None = None
    gpu: GpuPlacement | None = None
    retry_errored: bool = False
    smoke_t_healthy: int | None = Field(None, ge=1)
    env_python: str | None = None
    audit_replay: float = Field(AUDIT_REPLAY, ge=0.0, le=1.0)

    @field_validator("cells")
    @classmethod
    def _official(cls, v: tuple[Cell, ...]) -> tuple[Cell, ...]:
        odd = [c.name for c in v if c not in CELLS]
        if odd:  # a report scores the nine cells only: another onset would poison the store
            raise ValueError(f"not an official cell: {', '.join(odd)}; the cells are "
                             f"{', '.join(c.name for c in CELLS)} (another onset is an auxiliary "
                             "--faults schedule, e.g. 'missing:wrist@0.31')")
        return v


@dataclass
class RunSummary:
    """Counts per arm and cell, errored rollouts and audit divergences of the whole store."""

    arms: dict[str, dict] = field(default_factory=dict)
    errored: list[dict] = field(default_factory=list)
    divergent: list[dict] = field(default_factory=list)
    privileged: list[str] = field(default_factory=list)
    smoke_t_healthy: int | None = None
    ran: int = 0
    interrupted: bool = False
    wall_s: float = 0.0

    @property
    def exit_code(self) -> int:
        """0 clean; 3 a pre-onset divergence was recorded; 4 errored rollouts; 130 Ctrl-C."""
        if self.interrupted:
            return 130
        if self.divergent:
            return 3
        if self.errored:
            return 4
        return 0

    def to_json(self) -> dict:
        return {"arms": self.arms, "errored": self.errored, "divergent": self.divergent,
                "privileged": self.privileged, "smoke_t_healthy": self.smoke_t_healthy,
                "ran": self.ran, "interrupted": self.interrupted,
                "wall_s": round(self.wall_s, 3)}

    def format(self) -> str:
        """A plain-text table: healthy successes, then N^c / N^H per cell (eq. 2 inputs)."""
        lines = []
        for arm, d in self.arms.items():
            tag = "  [privileged: not a benchmark arm]" if arm in self.privileged else ""
            lines.append(f"arm {arm!r}{tag}")
            h = d["H"]
            lines.append(f"  healthy  {h['success']}/{h['n']} scenes solved"
                         + (f", {h['errored']} errored" if h["errored"] else ""))
            for cell, c in d["cells"].items():
                lines.append(f"  {cell:<8} {c['success']}/{c['n']} retained{_extra(c)}")
            for name, c in d.get("aux", {}).items():
                lines.append(f"  aux {name}: {c['success']}/{c['n']} retained{_extra(c)}")
            for name, n in d.get("aux_skipped", {}).items():
                lines.append(f"  aux {name}: not run on {n} scene(s) whose healthy rollout "
                             "failed (an onset fraction needs T_healthy; use an absolute onset "
                             "@sN, or --smoke-t-healthy N)")
            if d.get("unsolved") and d["cells"]:
                lines.append(f"  {d['unsolved']} scene(s) without a healthy success have no cell "
                             "rollouts (eq. 2 conditions on healthy success, §3.2); "
                             "--smoke-t-healthy N runs them as a smoke test, never scored")
            fk = d.get("forks")
            if fk:
                why = "; ".join(f"{n} {k}" for k, n in fk["replayed"].items())
                lines.append(f"  forks: {fk['forked']} fault rollout(s) started from the healthy "
                             f"prefix at T_f, {sum(fk['replayed'].values())} replayed from step 0"
                             + (f" ({why})" if why else ""))
            if d.get("smoke"):
                lines.append(f"  SMOKE TEST (failed healthy scenes, assumed T_healthy = "
                             f"{self.smoke_t_healthy}; not scored):")
                for name, c in d["smoke"].items():
                    lines.append(f"    {name:<8} {c['success']}/{c['n']} solved{_extra(c)}")
        if self.divergent:
            lines.append(f"PRE-ONSET DIVERGENCE in {len(self.divergent)} rollout(s) "
                         "(excluded from scores):")
            lines += [f"  {d['rollout']}: first diverging step {d['step']} ({d['what']})"
                      for d in self.divergent[:20]]
        if self.errored:
            lines.append(f"ERRORED: {len(self.errored)} rollout(s) (not task failures):")
            lines += [f"  {e['rollout']}: {e['error']}" for e in self.errored[:20]]
            if len(self.errored) > 20:
                lines.append(f"  … and {len(self.errored) - 20} more")
        return "\n".join(lines)


def _extra(c: dict) -> str:
    return "".join(f", {c[k]} {k.replace('_', ' ')}" for k in ("errored", "audit_failed")
                   if c.get(k))


@dataclass
class _Unit:
    """One (arm, task, scene): its healthy rollout and the fault rollouts that follow."""

    arm: Arm
    task: object
    scene: object
    seed: int
    healthy: tuple | None = None  # (record, actions, Trace) once known
    pending: int = 0
    smoke: int | None = None  # assumed T_healthy: the healthy rollout failed, smoke mode is on
    replay: dict = field(default_factory=dict)  # fault job key → why it replays from step 0


def _git_revision() -> str | None:
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5)
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=5)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return None


def _scene_hash(suite, scene) -> str:
    extra = getattr(suite, "scene_hash", None)
    payload = scene.model_dump_json() + (str(extra(scene)) if callable(extra) else "")
    return hashlib.blake2b(payload.encode(), digest_size=8).hexdigest()


def plan_units(arms: Sequence[Arm], suite, config: BenchConfig) -> tuple[list[_Unit], dict, dict]:
    """The (arm, task, scene) units of a run, the suite info and the scene hashes."""
    tasks = {t.name: t for t in suite.tasks}
    names = list(config.tasks) if config.tasks else list(tasks)
    for n in names:
        if n not in tasks:
            import difflib

            close = difflib.get_close_matches(n, list(tasks), n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            raise BenchError(f"suite {config.suite!r} has no task {n!r}.{hint} Tasks: "
                             f"{', '.join(tasks)}")
    for arm in arms:
        for n in arm.cameras:
            if n not in tasks:
                raise BenchError(f"arm {arm.name!r}: cameras: suite {config.suite!r} has no task "
                                 f"{n!r}; tasks: {', '.join(tasks)}")
    units, info, hashes = [], {}, {}
    for n in names:
        task = tasks[n]
        scenes = list(suite.scenes(n, "bench"))
        if config.scenes is not None:
            scenes = scenes[: config.scenes]
        info[n] = {"n_scenes": len(scenes), "category": task.category, "horizon": task.horizon}
        for sc in scenes:
            hashes[sc.key] = _scene_hash(suite, sc)
        for arm in arms:
            run_seed = config.seed if arm.seed is None else arm.seed
            for sc in scenes:
                units.append(_Unit(arm, task, sc, policy_seed(run_seed, n, sc.index)))
    return units, info, hashes


def _build(arms: Sequence[Arm], manager) -> None:
    """Make every plugin of every arm once, here: one that cannot be made (a checkpoint that
    does not exist) fails before the store records the arm's definition."""
    probe = Worker(manager)
    try:
        for arm in arms:
            probe.build(arm)
    finally:
        probe.close()


def _fault_jobs(u: _Unit, config: BenchConfig, suite: str) -> list[RolloutJob]:
    """The fault rollouts of a unit whose healthy rollout is known (``u.healthy``).

    After a healthy success: the cells and every auxiliary schedule, onsets from T_healthy.
    After a failure: the schedules with absolute onsets (they need no T_healthy) and, in smoke
    mode, the cells and the fraction schedules from the assumed T_healthy (``u.smoke``).
    """
    rec = u.healthy[0]
    solved = rec.success
    u.smoke = None if solved else config.smoke_t_healthy
    t_healthy = rec.t_healthy if solved else u.smoke
    jobs = [] if t_healthy is None else [
        RolloutJob(arm=u.arm, suite=suite, task=u.task, scene=u.scene, condition=c.condition,
                   onset=c.onset, seed=u.seed, t_healthy=t_healthy) for c in config.cells]
    for text in _schedules(u.arm, config):
        s = FaultSchedule.parse(text)
        if s.onset is None or t_healthy is not None:
            jobs.append(RolloutJob(arm=u.arm, suite=suite, task=u.task, scene=u.scene,
                                   condition=s.condition, onset=s.onset, fault=s.name,
                                   seed=u.seed, t_healthy=None if s.onset is None else t_healthy))
    return jobs


def _schedules(arm: Arm, config: BenchConfig) -> tuple[str, ...]:
    return tuple(arm.faults) + tuple(config.faults)


def _store_fault(u: _Unit, job: RolloutJob) -> str:
    """The store's fault key of a job: its schedule, or a smoke key when its onset was assumed."""
    if u.smoke is None or job.t_healthy is None:
        return job.fault
    return smoke_fault(u.smoke, job.fault or Cell(condition=job.condition, onset=job.onset).name)


def _done_key(u: _Unit, job: RolloutJob) -> tuple:
    return job.key._replace(fault=_store_fault(u, job))


def _healthy_job(u: _Unit, suite: str, keep_forks: bool = False) -> RolloutJob:
    return RolloutJob(arm=u.arm, suite=suite, task=u.task, scene=u.scene, seed=u.seed,
                      keep_forks=keep_forks)


def _forked(u: _Unit, job: RolloutJob, healthy: RolloutResult | None,
            config: BenchConfig) -> RolloutJob:
    """``job`` starting from its healthy rollout's state at T_f; or ``job`` itself, a replay
    from step 0, with the reason in ``u.replay`` (``healthy`` None: a resumed run)."""
    t_f = job.schedule.resolve(job.t_healthy, job.task.horizon, job.seed).first_step
    if t_f < 1:
        return job  # no prefix to skip
    prefix = healthy.prefix if healthy is not None else None
    why = (AUDIT if audited(str(_done_key(u, job)), config.audit_replay) else
           RESUMED if prefix is None else
           prefix.refused or
           (STALE if any(op.kind is FaultKind.STALE for op in job.schedule.ops) else ""))
    if why:
        u.replay[job.key] = why
        return job
    return job.model_copy(update={"fork": fork_at(healthy, t_f)})


class _Progress:
    """A tqdm bar with ETA and per-cell success counts (or nothing when disabled)."""

    def __init__(self, total: int, enabled: bool):
        self.bar = None
        self.counts: dict[str, list[int]] = collections.OrderedDict()
        if enabled:
            try:
                from tqdm import tqdm

                self.bar = tqdm(total=total, unit="rollout", dynamic_ncols=True,
                                file=sys.stderr, smoothing=0.1)
            except ImportError:  # pragma: no cover — tqdm is a core dependency
                self.bar = None

    def update(self, label: str, success: bool, n: int = 1) -> None:
        c = self.counts.setdefault(label, [0, 0])
        c[0] += int(success)
        c[1] += 1
        if self.bar is not None:
            self.bar.update(n)
            self.bar.set_postfix_str(" ".join(f"{k}:{s}/{t}" for k, (s, t) in
                                              self.counts.items()), refresh=False)

    def shrink(self, n: int) -> None:
        if self.bar is not None and n:
            self.bar.total = max(self.bar.n, self.bar.total - n)
            self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _label(job: RolloutJob) -> str:
    if job.fault:
        return "aux"
    if job.condition is Condition.H:
        return "H"
    return Cell(condition=job.condition, onset=job.onset).name


def _in_env_python(run: Callable) -> Callable:
    """``config.env_python``, when given, holds for the whole run: for this process and for
    the workers it starts (mail_sdk.remote_env)."""

    @functools.wraps(run)
    def wrapper(arms, store, config: BenchConfig, **kwargs):
        from ..remote_env import env_python

        with env_python(config.env_python):
            return run(arms, store, config, **kwargs)

    return wrapper


@_in_env_python
def run_bench(arms: Sequence[Arm], store: ResultsStore, config: BenchConfig, *,
              manager=None, executor: Executor | None = None, progress: bool = False,
              command: str = "",
              on_result: Callable[[RolloutJob, RolloutResult], None] | None = None
              ) -> RunSummary:
    """Run (or resume) the benchmark protocol for ``arms`` into ``store``.

    Args:
        arms: validated arms (``mail_sdk.arms.load_arms`` + ``check_arms``).
        store: the results store; what it already holds is not run again.
        config: suite, tasks, scenes, cells, seeds and backend.
        manager: plugin manager (default: the process-wide one).
        executor: use this executor instead of making one from ``config``.
        progress: show a progress bar on stderr.
        command: the command line, recorded with the run.
        on_result: called with each finished job and its result (after it is stored).

    Returns:
        The summary of everything the store holds for these arms. A Ctrl-C stops the run
        cleanly (in-flight rollouts are dropped) and returns with ``interrupted`` set.
    """
    from ..plugins import get_manager

    t0 = time.perf_counter()
    names = [a.name for a in arms]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise BenchError(f"arm names must be unique; repeated: {dup}")
    m = manager or get_manager()
    suite = m.make("suites", config.suite)
    for text in config.faults:
        FaultSchedule.parse(text)
    units, info, hashes = plan_units(arms, suite, config)
    _build(arms, m)
    run_id = store.begin_run(
        suite=config.suite, suite_info=info, scene_hashes=hashes, arms=arms,
        config=config.model_dump(mode="json"), plugins=m.versions(),
        git_revision=_git_revision(), command=command)

    done = store.done()
    ready: collections.deque[RolloutJob] = collections.deque()
    by_unit: dict[tuple, _Unit] = {}
    n_faults = len(config.cells) + len(config.faults)
    expected = 0
    for u in units:
        by_unit[(u.arm.name, u.task.name, u.scene.index)] = u
        status = done.get(_healthy_job(u, config.suite).key)
        per = n_faults + len(u.arm.faults)
        if status is None or (status == "errored" and config.retry_errored):
            ready.append(_healthy_job(u, config.suite, keep_forks=config.audit_replay < 1))
            expected += 1 + per
            continue
        h = store.healthy(u.arm.name, u.task.name, u.scene.index, u.seed)
        rec, acts, tr = h
        if rec.status != "ok":
            continue
        u.healthy = (rec, acts, Trace.from_json(tr) if tr else Trace())
        for job in _fault_jobs(u, config, config.suite):
            st = done.get(_done_key(u, job))
            if st is None or (st == "errored" and config.retry_errored):
                ready.append(_forked(u, job, None, config))
                u.pending += 1
                expected += 1
        if not u.pending:
            u.healthy = None  # nothing left to audit against: free it

    summary = RunSummary()
    bar = _Progress(expected, progress)
    ex = executor or make_executor(config.backend, config.workers, config.address, m,
                                   config.gpu)
    in_flight = 0
    privileged: set[str] = set()
    try:
        while ready or in_flight:
            for w in ex.idle():
                if not ready:
                    break
                job = _pick(ready, ex.affinity(w))
                ex.submit(w, job)
                in_flight += 1
            for job, res in ex.wait(0.2):
                in_flight -= 1
                summary.ran += 1
                u = by_unit[(job.arm.name, job.task.name, job.scene.index)]
                _finish(store, run_id, u, job, res, config, ready, bar, retry=config.retry_errored)
                if res.record.privileged and job.arm.name not in privileged:
                    privileged.add(job.arm.name)
                    store.mark_privileged(run_id, [job.arm.name])
                if on_result is not None:
                    on_result(job, res)
    except KeyboardInterrupt:
        summary.interrupted = True
    finally:
        bar.close()
        if executor is None:
            ex.shutdown()
    _summarize(store, arms, config, summary)
    summary.wall_s = time.perf_counter() - t0
    store.end_run(run_id, summary.to_json())
    return summary


def _pick(ready: collections.deque, affinity) -> RolloutJob:
    """The first ready job, preferring one whose task the worker's env already holds."""
    if affinity is not None:
        for i, job in enumerate(ready):
            if i >= 256:
                break
            if (job.suite, job.task.name) == affinity:
                del ready[i]
                return job
    return ready.popleft()


def _finish(store: ResultsStore, run_id: int, u: _Unit, job: RolloutJob, res: RolloutResult,
            config: BenchConfig, ready: collections.deque, bar: _Progress, retry: bool) -> None:
    rec = res.record
    if job.condition is Condition.H and not job.fault:
        store.write(rec, actions=res.actions, queries=res.queries, trace=res.trace.to_json(),
                    run_id=run_id, replace_errored=retry)
        bar.update("H", rec.success)
        jobs = []
        if rec.status == "ok":
            u.healthy = (rec, res.actions, res.trace)
            jobs = [_forked(u, j, res, config) for j in _fault_jobs(u, config, config.suite)]
            u.pending = len(jobs)
            ready.extendleft(reversed(jobs))  # finish scenes first: frees their traces
        if not jobs:
            u.healthy = None
        bar.shrink(config_faults(u, config) - len(jobs))
        return
    h_rec, h_acts, h_trace = u.healthy
    if rec.status == "ok":
        a = audit_prefix(h_trace, h_acts, res.trace, res.actions, rec.t_f)
        if not a.ok:
            rec = rec.model_copy(update={
                "status": "audit_failed", "audit_divergence": a.first_divergence,
                "error": f"pre-onset divergence at step {a.first_divergence}: {a.what}"})
    fault = _store_fault(u, job)
    if fault != res.fault:  # a smoke rollout: flagged in the key and in its statistics
        rec = rec.model_copy(update={"stats": {**rec.stats, "fault": fault,
                                               "smoke_t_healthy": u.smoke}})
    why = u.replay.pop(job.key, None)
    if why and job.fork is None:
        rec = rec.model_copy(update={"stats": {**rec.stats, "fork": {"replay": why}}})
    store.write(rec, fault=fault, actions=res.actions, queries=res.queries,
                trace=res.trace.to_json(), run_id=run_id, replace_errored=retry)
    bar.update("smoke" if fault != res.fault else _label(job),
               rec.success and rec.status == "ok")
    u.pending -= 1
    if u.pending <= 0:
        u.healthy = None


def config_faults(u: _Unit, config: BenchConfig) -> int:
    return len(config.cells) + len(config.faults) + len(u.arm.faults)


def _summarize(store: ResultsStore, arms: Sequence[Arm], config: BenchConfig,
               summary: RunSummary) -> None:
    names = [a.name for a in arms]
    info = store.suite_info()
    tasks = set(config.tasks or info)
    recs = [r for r in store.rollouts(names) if r.task in tasks]
    aux = [(f, r) for f, r in store.aux_rollouts(names) if r.task in tasks]
    for arm in names:
        d = {"H": {"n": 0, "success": 0, "errored": 0},
             "cells": {c.name: {"n": 0, "success": 0, "errored": 0, "audit_failed": 0}
                       for c in config.cells}, "aux": {}, "smoke": {}}
        summary.arms[arm] = d
    for r in recs:
        d = summary.arms[r.arm]
        label = f"{r.arm}/{r.task}/{r.scene}/" + ("H" if r.cell is None else r.cell.name)
        if r.privileged and r.arm not in summary.privileged:
            summary.privileged.append(r.arm)
        if r.cell is None:
            d["H"]["n"] += 1
            d["H"]["success"] += int(r.status == "ok" and r.success)
            d["H"]["errored"] += int(r.status == "errored")
        else:
            c = d["cells"].setdefault(r.cell.name, {"n": 0, "success": 0, "errored": 0,
                                                    "audit_failed": 0})
            c["n"] += 1
            c["success"] += int(r.status == "ok" and r.success)
            c["errored"] += int(r.status == "errored")
            c["audit_failed"] += int(r.status == "audit_failed")
            _count_fork(d, r)
        _collect_problems(summary, r, label)
    for arm in arms:  # say why fault rollouts did not run, never just "0 rollouts run"
        d = summary.arms[arm.name]
        failed = sum(1 for r in recs if r.arm == arm.name and r.cell is None
                     and r.status == "ok" and not r.success)
        if failed and config.smoke_t_healthy is None:
            d["unsolved"] = failed
            relative = [f for f in _schedules(arm, config)
                        if FaultSchedule.parse(f).onset is not None]
            if relative:
                d["aux_skipped"] = {FaultSchedule.parse(f).name: failed for f in relative}
    for f, r in aux:
        smoke = parse_smoke(f)
        if smoke is not None:
            summary.smoke_t_healthy = smoke[0]
        group = summary.arms[r.arm]["smoke" if smoke else "aux"]
        c = group.setdefault(smoke[1] if smoke else f,
                             {"n": 0, "success": 0, "errored": 0, "audit_failed": 0})
        c["n"] += 1
        c["success"] += int(r.status == "ok" and r.success)
        c["errored"] += int(r.status == "errored")
        c["audit_failed"] += int(r.status == "audit_failed")
        _count_fork(summary.arms[r.arm], r)
        _collect_problems(summary, r, f"{r.arm}/{r.task}/{r.scene}/{f}")
    order = {c.name: i for i, c in enumerate(CELLS)}  # smoke cells in the paper's column order
    for d in summary.arms.values():
        d["smoke"] = dict(sorted(d["smoke"].items(), key=lambda kv: order.get(kv[0], 99)))


def _count_fork(d: dict, r) -> None:
    """Count a fault rollout as forked or replayed (and why) in its arm's summary."""
    f = r.stats.get("fork")
    if f:
        c = d.setdefault("forks", {"forked": 0, "replayed": {}})
        if "replay" in f:
            c["replayed"][f["replay"]] = c["replayed"].get(f["replay"], 0) + 1
        else:
            c["forked"] += 1


def _collect_problems(summary: RunSummary, r, label: str) -> None:
    if r.status == "errored":
        summary.errored.append({"rollout": label, "error": r.error})
    elif r.status == "audit_failed":
        summary.divergent.append({"rollout": label, "step": r.audit_divergence,
                                  "what": (r.error or "").split(": ", 1)[-1]})
