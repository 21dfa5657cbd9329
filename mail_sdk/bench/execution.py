"""Where rollouts run: this process, a local process pool, or Ray actors.

Every backend runs the same ``Worker.run(job)`` on pure-data jobs, one env per process, so
the outcomes are identical across backends. Workers never touch the results store: they send
results back and the driver is the single writer.

``local`` starts its own worker processes (spawned, not forked: forking a process that holds
a GL context or torch threads is unsafe). A worker that dies mid-rollout (segfault, OOM,
``kill -9``) turns its rollout into an errored one and is replaced; the run goes on. So does
a worker whose plugin call overruns its deadline (``Arm.deadlines``): each worker publishes
its current call's deadline in shared memory and the driver kills it once that has passed.
In this process (``--workers 0``) and on Ray actors the deadline interrupts the call instead
(``engine.Watch``). Workers ignore SIGINT and SIGTERM: the driver decides when they stop.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import signal
import tempfile
import threading
import time
import uuid
from multiprocessing import resource_tracker
from multiprocessing.connection import wait as mp_wait
from typing import Any, Protocol

from pydantic import Field

from ..plugins import PluginSet
from ..protocols import Closeable, Forkable, Privileged
from ..types import FrozenModel
from .engine import RolloutJob, RolloutResult, Watch, Worker, _errored

__all__ = ["Executor", "SerialExecutor", "LocalPoolExecutor", "RayExecutor", "GpuPlacement",
           "make_executor"]


class Executor(Protocol):
    """A set of workers, each running one job at a time."""

    n_workers: int

    def idle(self) -> list[int]: ...

    def affinity(self, worker: int) -> tuple[str, str] | None:
        """(suite, task) of the env the worker holds: jobs of that task avoid an env switch."""

    def submit(self, worker: int, job: RolloutJob) -> None: ...

    def wait(self, timeout: float) -> list[tuple[RolloutJob, RolloutResult]]: ...

    def shutdown(self) -> None: ...


class SerialExecutor:
    """Runs jobs in this process, one at a time (``--workers 0``; debugging and tests)."""

    n_workers = 1

    def __init__(self, manager=None):
        self.worker = Worker(manager)
        self._done: list[tuple[RolloutJob, RolloutResult]] = []
        self._busy = False

    def idle(self) -> list[int]:
        return [] if self._busy else [0]

    def affinity(self, worker: int):
        return self.worker.task

    def submit(self, worker: int, job: RolloutJob) -> None:
        self._busy = True
        try:
            self._done.append((job, self.worker.run(job)))
        finally:
            self._busy = False

    def wait(self, timeout: float):
        out, self._done = self._done, []
        return out

    def shutdown(self) -> None:
        self.worker.close()


_STOP = {signal.SIGINT, signal.SIGTERM}  # the driver's to act on, never a worker's


def _threads_per_worker(n: int) -> str:
    return str(max(1, (os.cpu_count() or 1) // max(1, n)))


class _SharedWatch(Watch):
    """Publishes the current call's deadline and description to the driver (which kills and
    replaces this worker once the deadline has passed) instead of enforcing it here."""

    in_process = False

    def __init__(self, expiry, description):
        super().__init__()
        self._expiry, self._description = expiry, description

    def _set(self, call: tuple[float, str] | None) -> None:
        if call is None:
            self._expiry.value = 0.0
            return
        self._description.value = call[1].encode()[: len(self._description) - 1]
        self._expiry.value = call[0]


def _pool_main(conn, parent_pid: int, threads: str, expiry, description,
               plugins: PluginSet | None) -> None:
    """Entry point of a local pool worker process."""
    # Ctrl-C goes to the whole process group, SIGTERM may too (Slurm): the driver decides,
    # and a worker killed by it must not turn its rollout into an errored one.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP)  # blocked since birth (see _Proc)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(var, threads)

    def watchdog() -> None:  # an orphaned worker (driver killed with -9) exits on its own
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watchdog, daemon=True).start()
    worker = Worker(plugins.manager() if plugins else None,
                    watch=_SharedWatch(expiry, description))
    try:
        while True:
            try:
                job = conn.recv()
            except (EOFError, OSError):
                break
            if job is None:
                break
            conn.send(worker.run(job))
    finally:
        try:
            worker.close()
        except Exception:  # noqa: BLE001
            pass


class _Proc:
    def __init__(self, ctx, threads: str, plugins: PluginSet | None):
        self.conn, child = ctx.Pipe()
        # The deadline (time.monotonic) of the worker's current plugin call, 0 when none,
        # and what that call is: written by the worker, read by the driver.
        self.expiry = ctx.Value("d", 0.0, lock=False)
        self.description = ctx.Array("c", 1024, lock=False)
        self.proc = ctx.Process(target=_pool_main, args=(child, os.getpid(), threads,
                                                         self.expiry, self.description, plugins),
                                daemon=True)
        # Born with SIGINT/SIGTERM blocked (the mask survives fork and exec), so a Ctrl-C while
        # the worker still imports cannot kill it; in this process they just wait. The
        # resource tracker unblocks both when it starts: start it first.
        resource_tracker.ensure_running()
        mask = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP)
        try:
            self.proc.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        child.close()
        self.job: RolloutJob | None = None
        self.task: tuple[str, str] | None = None
        self.started = time.perf_counter()

    def overrun(self) -> str | None:
        """The description of the plugin call that has overrun its deadline, if one has."""
        expiry = self.expiry.value
        if expiry and time.monotonic() > expiry:
            return self.description.value.decode(errors="replace")
        return None


class LocalPoolExecutor:
    """A pool of ``n`` spawned worker processes on this machine.

    Args:
        n: number of worker processes (default: the number of cores).
        plugins: the plugin set every worker rebuilds (default: each worker's process-wide
            manager, from the environment).
    """

    def __init__(self, n: int | None = None, plugins: PluginSet | None = None):
        self.n_workers = n or os.cpu_count() or 1
        self._ctx = mp.get_context("spawn")
        self._threads = _threads_per_worker(self.n_workers)
        self._plugins = plugins.sendable() if plugins else None
        self._procs = [self._proc() for _ in range(self.n_workers)]
        self._deaths = 0  # consecutive worker deaths with no result in between

    def _proc(self) -> _Proc:
        return _Proc(self._ctx, self._threads, self._plugins)

    def idle(self) -> list[int]:
        return [i for i, p in enumerate(self._procs) if p.job is None]

    def affinity(self, worker: int):
        return self._procs[worker].task

    def submit(self, worker: int, job: RolloutJob) -> None:
        p = self._procs[worker]
        p.job, p.task, p.started = job, (job.suite, job.task.name), time.perf_counter()
        p.conn.send(job)

    def wait(self, timeout: float):
        busy = [p for p in self._procs if p.job is not None]
        if not busy:
            return []
        handles = {p.conn: p for p in busy} | {p.proc.sentinel: p for p in busy}
        ready = mp_wait(list(handles), timeout)
        out, seen = [], set()
        for h in ready:
            p = handles[h]
            if id(p) in seen:
                continue
            seen.add(id(p))
            job = p.job
            try:
                if p.conn.poll():
                    out.append((job, p.conn.recv()))
                    p.job = None
                    self._deaths = 0
                    continue
            except (EOFError, OSError):
                pass
            if not p.proc.is_alive():  # died mid-rollout: record it, replace the worker
                code = p.proc.exitcode
                self._deaths += 1
                if self._deaths > 2 * self.n_workers:
                    raise RuntimeError(
                        f"worker processes keep dying (last exit code {code}) without finishing "
                        "a rollout; run with --workers 0 to see the error in this process (a "
                        "script that starts the pool needs an `if __name__ == '__main__':` "
                        "guard)")
                out.append((job, _errored(job, f"worker process died (exit code {code}) "
                                               "while running this rollout", 0.0)))
                self._replace(p)
        for p in busy:  # a plugin call past its deadline: the rollout errors, the worker goes
            overrun = p.overrun() if id(p) not in seen else None
            if overrun:
                p.proc.kill()
                p.proc.join(5)
                out.append((p.job, _errored(p.job, f"{overrun}; the worker process was killed "
                                                   "and replaced",
                                            time.perf_counter() - p.started)))
                self._replace(p)
        return out

    def _replace(self, p: _Proc) -> None:
        p.conn.close()
        self._procs[self._procs.index(p)] = self._proc()

    def shutdown(self) -> None:
        for p in self._procs:
            try:
                if p.job is None:
                    p.conn.send(None)
            except (OSError, BrokenPipeError):
                pass
        deadline = time.time() + 5
        for p in self._procs:
            if p.job is not None:  # mid-rollout (Ctrl-C): its result is not wanted
                p.proc.kill()
            p.proc.join(max(0.0, deadline - time.time()))
            if p.proc.is_alive():
                p.proc.kill()
                p.proc.join(1)
            p.conn.close()


class GpuPlacement(FrozenModel):
    """Where the GPU-side plugins of a Ray run live (``mail run --policy-gpus``).

    Every arm's policy — and the predictors named in ``predictors`` (world models) — runs on a
    *GPU host*, a Ray actor holding ``gpus`` GPUs, instead of in the rollout workers. A host
    makes one instance per rollout worker (each keeps its own episode state, so outcomes are
    those of an in-worker run) and plugins share their weights in it
    (``mail_sdk.plugins.shared``): a checkpoint is loaded once per host, not once per worker.
    Rollout workers ask for no GPU and see none (``CUDA_VISIBLE_DEVICES`` is empty), so a
    simulator never competes with a policy for GPU memory. A privileged policy (a scripted
    expert reading the simulator) stays with its env.
    """

    gpus: float = Field(1.0, gt=0, description="GPUs per host (a fraction shares one GPU)")
    hosts: int | None = Field(None, ge=1, description="default: the cluster's GPUs / gpus")
    predictors: tuple[str, ...] = Field((), description="predictor plugins hosted too")


# Optional behaviour a hosted plugin may declare; its proxy has exactly those methods.
_OPTIONAL = {"Forkable": Forkable, "Closeable": Closeable}


class _PluginHost:
    """A Ray actor on a GPU: the plugin instances of the rollout workers assigned to it."""

    def __init__(self, threads: str, plugins: PluginSet | None):
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ.setdefault(var, threads)
        from ..plugins import get_manager

        self.manager = plugins.manager() if plugins else get_manager()
        self._objs: dict[str, Any] = {}

    def make(self, key: str, kind: str, name: str, config: dict):
        """(spec, optional protocols) of a new instance, or ``None`` if it must stay local."""
        obj = self.manager.make(kind, name, **config)
        if isinstance(obj, Privileged):
            return None
        self._objs[key] = obj
        return (getattr(obj, "spec", None),
                tuple(n for n, proto in _OPTIONAL.items() if isinstance(obj, proto)))

    def call(self, key: str, method: str, args: tuple) -> Any:
        obj = self._objs[key]
        try:
            return getattr(obj, method)(*args)
        finally:
            if method == "close":
                del self._objs[key]

    def placement(self) -> dict:
        from ..plugins import _SHARED

        return _placement(instances=len(self._objs), shared=len(_SHARED))


def _placement(**extra: Any) -> dict:
    import ray

    ctx = ray.get_runtime_context()
    return {"node": ctx.get_node_id(), "gpus": [str(g) for g in ray.get_gpu_ids()],
            "cuda_visible_devices": os.environ.get("CUDA_VISIBLE_DEVICES"), "pid": os.getpid(),
            **extra}


class _Hosted:
    """A plugin on a GPU host, called from a rollout worker (methods made by ``_proxy``)."""

    def __init__(self, host, key: str, spec: Any):
        self._host, self._key = host, key
        if spec is not None:
            self.spec = spec

    def _call(self, method: str, *args: Any) -> Any:
        return _get(self._host.call.remote(self._key, method, args))


def _get(ref) -> Any:
    """``ray.get`` raising the plugin's own error, not Ray's wrapper of it."""
    import ray

    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as e:
        raise (e.cause if isinstance(e.cause, BaseException) else e) from None


def _proxy(kind: str, optional: tuple[str, ...]) -> type:
    from ..protocols import Policy, Predictor, members

    protos = [{"policies": Policy, "predictors": Predictor}[kind]] + \
        [_OPTIONAL[n] for n in optional]
    methods = dict.fromkeys(m for p in protos for m in members(p) if m != "spec")

    def forward(method: str):
        def call(self, *args):
            return self._call(method, *args)
        call.__name__ = method
        return call

    return type("Hosted" + protos[0].__name__, (_Hosted,), {m: forward(m) for m in methods})


class _RayWorker:
    """A Ray actor holding one ``Worker`` (one env per actor process); with a GPU host, the
    policies and hosted predictors it uses live there."""

    def __init__(self, threads: str, plugins: PluginSet | None, host=None,
                 placement: GpuPlacement | None = None):
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ.setdefault(var, threads)
        self._host, self._gpu = host, placement
        self._session = f"{os.getpid()}-{uuid.uuid4().hex[:8]}"
        self.worker = Worker(plugins.manager() if plugins else None,
                             hosted=self._hosted if host is not None else None)

    def _hosted(self, kind: str, ref, slot: tuple):
        if kind != "policies" and not (kind == "predictors" and ref.name in
                                       self._gpu.predictors):
            return None
        key = json.dumps([self._session, kind, ref.name, ref.config, list(slot)],
                         sort_keys=True, default=str)
        made = _get(self._host.make.remote(key, kind, ref.name, ref.config))
        if made is None:
            return None
        spec, optional = made
        return _proxy(kind, optional)(self._host, key, spec)

    def run(self, job: RolloutJob) -> RolloutResult:
        return self.worker.run(job)

    def placement(self) -> dict:
        return _placement()


def _forwarded_env() -> dict[str, str]:
    """What a rollout worker on any node must see of this driver's environment: the SDK's
    own variables (MAIL_ENV_PYTHON, MAIL_TAP, …), the GL platform and the BLAS kernel
    (``mail_sdk/_blas.py``). A cluster started elsewhere (``--address``) does not inherit them
    otherwise."""
    return {k: v for k, v in os.environ.items() if k.startswith("MAIL_")
            or k in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "OPENBLAS_CORETYPE")}


class RayExecutor:
    """Ray actors as workers: a local cluster, or an existing one at ``address``.

    Args:
        n: number of actors (default: the cluster's CPUs).
        address: a running cluster (``ray://…`` or ``host:port``); ``None`` starts a local one.
        temp_dir: Ray's session folder for a local cluster (default: a fresh temporary one).
        plugins: the plugin set every actor rebuilds (default: each actor's process-wide
            manager, from its environment).
    """

    def __init__(self, n: int | None = None, address: str | None = None,
                 temp_dir: str | None = None, plugins: PluginSet | None = None,
                 gpu: GpuPlacement | None = None):
        try:
            import ray
        except ImportError:
            raise RuntimeError("the ray backend needs Ray: pip install 'mail-sdk[ray]'") from None
        self.ray = ray
        self._own = False
        self._tmp: str | None = None
        if not ray.is_initialized():
            # A local cluster must not write an auth token into the user's home (measured).
            os.environ.setdefault("RAY_AUTH_MODE", "disabled")
            self._own = True  # this executor connected: it disconnects (or stops) at the end
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                if temp_dir is None:  # short: Ray's socket paths must stay under 107 bytes
                    temp_dir = self._tmp = tempfile.mkdtemp(prefix="mail-ray-")
                ray.init(num_cpus=n or os.cpu_count() or 1, include_dashboard=False,
                         _temp_dir=temp_dir, log_to_driver=False)
        resources = ray.cluster_resources()
        self.n_workers = n or max(1, int(resources.get("CPU", 1)))
        env = _forwarded_env() | {"CUDA_VISIBLE_DEVICES": ""}  # workers never see a GPU
        self._cls = ray.remote(num_cpus=1, num_gpus=0,
                               runtime_env={"env_vars": env})(_RayWorker)
        threads = _threads_per_worker(self.n_workers)
        self._threads = threads
        self._plugins = plugins.sendable() if plugins else None
        self.gpu = gpu
        self._hosts: list = []
        if gpu is not None:
            have = float(resources.get("GPU", 0))
            k = gpu.hosts or max(1, int(have // gpu.gpus))
            if k * gpu.gpus > have:
                self.shutdown()
                raise RuntimeError(f"--policy-gpus: {k} GPU host(s) of {gpu.gpus} GPU(s) need "
                                   f"{k * gpu.gpus:g} GPUs; the cluster has {have:g}")
            host = ray.remote(num_cpus=0, num_gpus=gpu.gpus,
                              runtime_env={"env_vars": _forwarded_env()})(_PluginHost)
            self._hosts = [host.remote(threads, self._plugins) for _ in range(k)]
        self._actors = [self._actor(i) for i in range(self.n_workers)]
        self._jobs: dict[int, RolloutJob | None] = {i: None for i in range(self.n_workers)}
        self._tasks: dict[int, tuple[str, str] | None] = {i: None for i in range(self.n_workers)}
        self._refs: dict = {}

    def _actor(self, i: int):
        host = self._hosts[i % len(self._hosts)] if self._hosts else None
        return self._cls.remote(self._threads, self._plugins, host, self.gpu)

    def placement(self) -> dict[str, list[dict]]:
        """Where each rollout worker and GPU host runs: node, GPU ids, CUDA_VISIBLE_DEVICES."""
        return {"workers": self.ray.get([a.placement.remote() for a in self._actors]),
                "hosts": self.ray.get([h.placement.remote() for h in self._hosts])}

    def idle(self) -> list[int]:
        return [i for i, j in self._jobs.items() if j is None]

    def affinity(self, worker: int):
        return self._tasks[worker]

    def submit(self, worker: int, job: RolloutJob) -> None:
        self._jobs[worker], self._tasks[worker] = job, (job.suite, job.task.name)
        self._refs[self._actors[worker].run.remote(job)] = worker

    def wait(self, timeout: float):
        if not self._refs:
            return []
        ready, rest = self.ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        if ready and rest:
            ready += self.ray.wait(rest, num_returns=len(rest), timeout=0)[0]
        out = []
        for ref in ready:
            w = self._refs.pop(ref)
            job, self._jobs[w] = self._jobs[w], None
            try:
                out.append((job, self.ray.get(ref)))
            except Exception as e:  # noqa: BLE001 — the actor died: errored, replace it
                out.append((job, _errored(job, f"ray worker failed: {type(e).__name__}: {e}",
                                          0.0)))
                self._actors[w] = self._actor(w)
                self._tasks[w] = None
        return out

    def shutdown(self) -> None:
        for a in [*getattr(self, "_actors", ()), *self._hosts]:
            try:
                self.ray.kill(a)
            except Exception:  # noqa: BLE001
                pass
        if self._own:
            self.ray.shutdown()
            if self._tmp:
                shutil.rmtree(self._tmp, ignore_errors=True)


def make_executor(backend: str, workers: int | None, address: str | None = None,
                  manager=None, gpu: GpuPlacement | None = None) -> Executor:
    """``local`` (``workers`` = 0: this process), ``lockstep`` (``workers`` lanes in this
    process, their envs in child processes, their queries batched: mail_sdk.bench.lockstep),
    or ``ray``. Workers in other processes rebuild ``manager``'s plugin set, so a run's
    recorded plugins are what its workers used."""
    from ..plugins import get_manager

    m = manager or get_manager()
    if backend in ("local", "lockstep") and gpu is not None:
        raise ValueError("GPU placement (--policy-gpus) needs the ray backend")
    if backend == "local":
        return SerialExecutor(m) if workers == 0 else LocalPoolExecutor(workers, m.plugin_set())
    if backend == "lockstep":
        from .lockstep import LockstepExecutor

        if workers == 0:
            raise ValueError("the lockstep backend needs at least one lane (--workers K)")
        return LockstepExecutor(workers, m)
    if backend == "ray":
        return RayExecutor(workers or None, address, plugins=m.plugin_set(), gpu=gpu)
    raise ValueError(f"unknown backend {backend!r}; backends are local, lockstep, ray")
