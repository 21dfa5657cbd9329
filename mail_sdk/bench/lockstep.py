"""Lockstep lanes: one process drives several rollouts at once and batches their queries.

``mail run ARMS --backend lockstep --workers K`` runs K *lanes* in this process. A lane is a
thread with its own :class:`~mail_sdk.bench.engine.Worker`, whose env runs in a child
process (mail_sdk.remote_env: one env per process, so offscreen GL contexts never mix, and a
lane waiting on its simulator holds no lock). Each lane has its own policy instance (its
episode state); the weights are shared (``mail_sdk.plugins.shared``). A policy that is
:class:`mail_sdk.Batched` answers the lanes' concurrent queries in one ``act_batch`` call:
a batch runs when every lane in a rollout of that policy has queued its query, or once the
oldest has waited ``max_wait_ms`` (lanes drift apart: routes, renders, episode ends). A
batched answer equals the instance's own ``act`` bit for bit (the protocol's contract), so
which rollouts share a batch changes no outcome: the store equals a serial run's.

This is the shape of a GPU evaluation: K simulators on the CPU cores, one policy on the GPU
filled K queries at a time. (Across machines, ``--backend ray`` with ``--policy-gpus``.)

Deadlines: a thread cannot be interrupted, so a lane whose plugin call overruns its deadline
is abandoned — its rollout is recorded errored with the deadline's message, its env child is
killed, and a fresh lane (new plugins, a new batch for that policy) takes its place.
"""

from __future__ import annotations

import json
import os
import queue
import threading
import time
from typing import Any

from ..arms import PluginRef
from ..protocols import Batched
from ..serving import _Batcher
from .engine import RolloutJob, RolloutResult, Watch, Worker, _errored

MAX_WAIT_MS = 50.0


class _LaneWatch(Watch):
    """Keeps the lane's current call (expiry, description) for the executor to check."""

    in_process = False

    def __init__(self):
        super().__init__()
        self.current: tuple[float, str] | None = None

    def _set(self, call: tuple[float, str] | None) -> None:
        self.current = call

    def overrun(self) -> str | None:
        call = self.current
        return call[1] if call is not None and time.monotonic() > call[0] else None


class _LanePolicy:
    """A lane's policy instance whose ``act`` goes through the policy's batch; everything
    else (reset, snapshot / restore, spec) is the instance's own."""

    def __init__(self, policy: Any, batcher: _Batcher):
        self._policy, self._batcher = policy, batcher

    def __getattr__(self, attr: str) -> Any:
        return getattr(self._policy, attr)

    def act(self, observation):
        return self._batcher.act(self._policy, observation)[0]


def _key(ref: PluginRef) -> tuple[str, str]:
    return ref.name, json.dumps(ref.config, sort_keys=True, default=str)


class _Lane:
    def __init__(self, owner: "LockstepExecutor", index: int):
        self.owner, self.index = owner, index
        self.watch = _LaneWatch()
        self.worker = Worker(owner.manager, watch=self.watch, remote_envs=True,
                             front=lambda policy, ref: owner._front(policy, ref))
        self.job: RolloutJob | None = None
        self.started = 0.0
        self.abandoned = False
        self.jobs: queue.SimpleQueue = queue.SimpleQueue()
        self.thread = threading.Thread(target=self._loop, daemon=True, name=f"lane-{index}")
        self.thread.start()

    def _loop(self) -> None:
        try:
            while (job := self.jobs.get()) is not None:
                key = _key(job.arm.policy)
                self.owner._enter(self, key)
                try:
                    result = self.worker.run(job)
                finally:
                    self.owner._leave(self, key)
                if self.abandoned:
                    return
                self.owner._done.put((self, job, result))
        finally:
            try:
                self.worker.close()
            except Exception:  # noqa: BLE001 — an abandoned lane's env may be gone already
                pass

    def kill_env(self) -> None:
        """Kill the lane's env child: a call waiting on it returns (with an error) at once."""
        child = getattr(self.worker._env, "child", None)
        if child is not None:
            child.kill()


class LockstepExecutor:
    """``lanes`` rollouts at once in this process (see the module docstring).

    Args:
        lanes: rollouts driven at once (default: the number of cores); also the largest
            batch.
        manager: the plugin manager (default: the process-wide one).
        max_wait_ms: how long a query waits for the other lanes' before its batch runs.
    """

    def __init__(self, lanes: int | None = None, manager=None, max_wait_ms: float = MAX_WAIT_MS):
        from ..plugins import get_manager

        self.n_workers = lanes or os.cpu_count() or 1
        self.manager = manager or get_manager()
        self.max_wait_s = max_wait_ms / 1e3
        self._lock = threading.Lock()
        self._active: dict[tuple[str, str], set[int]] = {}  # policy → lanes in a rollout of it
        self._batchers: dict[tuple[str, str], _Batcher] = {}
        self._done: queue.Queue = queue.Queue()
        self._lanes = [_Lane(self, i) for i in range(self.n_workers)]

    # -- the batch each policy's lanes share ----------------------------------------------
    def _front(self, policy: Any, ref: PluginRef) -> Any:
        if not isinstance(policy, Batched):
            return policy
        key = _key(ref)
        with self._lock:
            b = self._batchers.get(key)
            if b is None:
                b = self._batchers[key] = _Batcher(
                    self.n_workers, self.max_wait_s, lambda: len(self._active.get(key, ())))
        return _LanePolicy(policy, b)

    def _enter(self, lane: _Lane, key: tuple[str, str]) -> None:
        with self._lock:
            self._active.setdefault(key, set()).add(id(lane))

    def _leave(self, lane: _Lane, key: tuple[str, str]) -> None:
        with self._lock:
            self._active.get(key, set()).discard(id(lane))
            b = self._batchers.get(key)
        if b is not None:
            b.notify()  # a batch that waited for this lane runs without it

    @property
    def batches(self) -> list[int]:
        """Sizes of the batches run so far, every policy (for tests and benchmarks)."""
        return [n for b in self._batchers.values() for n in b.batches]

    # -- Executor ------------------------------------------------------------------------
    def idle(self) -> list[int]:
        return [i for i, lane in enumerate(self._lanes) if lane.job is None]

    def affinity(self, worker: int):
        return self._lanes[worker].worker.task

    def submit(self, worker: int, job: RolloutJob) -> None:
        lane = self._lanes[worker]
        lane.job, lane.started = job, time.perf_counter()
        lane.jobs.put(job)

    def wait(self, timeout: float) -> list[tuple[RolloutJob, RolloutResult]]:
        end = time.monotonic() + timeout
        out: list[tuple[RolloutJob, RolloutResult]] = []
        while True:
            try:
                lane, job, result = self._done.get(timeout=max(0.0, min(0.05, end - time.monotonic())))
                if lane is self._lanes[lane.index] and lane.job is job:
                    lane.job = None
                    out.append((job, result))
                continue  # drain whatever else is done
            except queue.Empty:
                pass
            out += self._overruns()
            if out or time.monotonic() >= end:
                return out

    def _overruns(self) -> list[tuple[RolloutJob, RolloutResult]]:
        out = []
        for i, lane in enumerate(self._lanes):
            why = lane.watch.overrun() if lane.job is not None else None
            if why is None:
                continue
            out.append((lane.job, _errored(lane.job, f"{why}; its lane was abandoned (a thread "
                                                     "cannot be interrupted) and replaced",
                                           time.perf_counter() - lane.started)))
            self._abandon(lane)
            self._lanes[i] = _Lane(self, i)
        return out

    def _abandon(self, lane: _Lane) -> None:
        lane.abandoned = True
        key = _key(lane.job.arm.policy) if lane.job is not None else None
        with self._lock:
            if key is not None:
                self._active.get(key, set()).discard(id(lane))
                self._batchers.pop(key, None)  # it may be stuck in the overrun call
        lane.kill_env()

    def shutdown(self) -> None:
        for lane in self._lanes:
            if lane.job is None:
                lane.jobs.put(None)
            else:  # mid-rollout (Ctrl-C): its result is not wanted
                self._abandon(lane)
        deadline = time.monotonic() + 10
        for lane in self._lanes:
            lane.thread.join(max(0.0, deadline - time.monotonic()))
