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

import multiprocessing as mp
import os
import shutil
import signal
import tempfile
import threading
import time
from multiprocessing import resource_tracker
from multiprocessing.connection import wait as mp_wait
from typing import Protocol

from ..plugins import PluginSet
from .engine import RolloutJob, RolloutResult, Watch, Worker, _errored

__all__ = ["Executor", "SerialExecutor", "LocalPoolExecutor", "RayExecutor", "make_executor"]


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


class _RayWorker:
    """A Ray actor holding one ``Worker`` (one env per actor process)."""

    def __init__(self, threads: str, plugins: PluginSet | None):
        for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
            os.environ.setdefault(var, threads)
        self.worker = Worker(plugins.manager() if plugins else None)

    def run(self, job: RolloutJob) -> RolloutResult:
        return self.worker.run(job)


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
                 temp_dir: str | None = None, plugins: PluginSet | None = None):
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
            if address:
                ray.init(address=address, log_to_driver=False)
            else:
                if temp_dir is None:  # short: Ray's socket paths must stay under 107 bytes
                    temp_dir = self._tmp = tempfile.mkdtemp(prefix="mail-ray-")
                ray.init(num_cpus=n or os.cpu_count() or 1, include_dashboard=False,
                         _temp_dir=temp_dir, log_to_driver=False)
                self._own = True
        self.n_workers = n or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._cls = ray.remote(num_cpus=1)(_RayWorker)
        threads = _threads_per_worker(self.n_workers)
        self._threads = threads
        self._plugins = plugins.sendable() if plugins else None
        self._actors = [self._cls.remote(threads, self._plugins) for _ in range(self.n_workers)]
        self._jobs: dict[int, RolloutJob | None] = {i: None for i in range(self.n_workers)}
        self._tasks: dict[int, tuple[str, str] | None] = {i: None for i in range(self.n_workers)}
        self._refs: dict = {}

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
                self._actors[w] = self._cls.remote(self._threads, self._plugins)
                self._tasks[w] = None
        return out

    def shutdown(self) -> None:
        for a in self._actors:
            try:
                self.ray.kill(a)
            except Exception:  # noqa: BLE001
                pass
        if self._own:
            self.ray.shutdown()
            if self._tmp:
                shutil.rmtree(self._tmp, ignore_errors=True)


def make_executor(backend: str, workers: int | None, address: str | None = None,
                  manager=None) -> Executor:
    """``local`` (``workers`` = 0: this process), or ``ray``. Workers in other processes
    rebuild ``manager``'s plugin set, so a run's recorded plugins are what its workers used."""
    from ..plugins import get_manager

    m = manager or get_manager()
    if backend == "local":
        return SerialExecutor(m) if workers == 0 else LocalPoolExecutor(workers, m.plugin_set())
    if backend == "ray":
        return RayExecutor(workers or None, address, plugins=m.plugin_set())
    raise ValueError(f"unknown backend {backend!r}; backends are local, ray")
