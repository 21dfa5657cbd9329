"""Prefix forks (DESIGN.md "Scale"): a fault rollout starts where its healthy rollout stood.

A fault rollout is identical to its healthy rollout up to its first fault step T_f — same
frozen state, same policy seed, same frames, same actions (the paired design, §3.2) — so
simulating that prefix again is wasted work (19–28 % of an arm's simulated steps). While the
healthy rollout runs, the engine keeps a ``ForkPoint`` at every query q (control step t_q): the
env's snapshot at t_q, the policy's state once it has answered q, the executed part of the chunk
it returned, the observation delivered (the real frames a predictor's history needs), and the
env's snapshot after each step of that chunk (T_f is a fraction of T_healthy, unknown until the
healthy rollout ends, and a snapshot costs ~5 % of a step where the steps it saves are ~3.5 per
fault rollout). A fault rollout with onset T_f starts from the last query with t_q ≤ T_f
(``fork_at``): it restores env and policy at T_f itself, with the rest of the chunk in flight,
and goes on exactly as a replay from step 0 would: outcomes, executed actions and digests are
bit-identical (``tests/bench/test_forks.py``, every cell on the embedded suite).

A fault rollout replays from step 0 instead, and its record says why (``stats["fork"]``), when
the env or the policy does not declare ``Forkable`` (a remote policy server with its own RNG),
when its schedule delivers stale frames (captured before the onset, never at a query), or when
the run was resumed after its healthy rollout (fork points live in memory only). The audit keeps
its meaning: a fraction ``BenchConfig.audit_replay`` of the fault rollouts, drawn by rollout key,
is replayed from step 0 and audited against the healthy prefix; a forked rollout's audit
compares the state it restored (and any step it replayed) with the healthy rollout's.

Memory: one env snapshot per step of the healthy rollout (~10 KB each on the embedded suite,
less than the frames kept per query), and after it only the snapshots its fault rollouts start
from, held by their jobs until they have run.
"""

from __future__ import annotations

import bisect
import hashlib
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..protocols import Forkable
from ..types import Observation

if TYPE_CHECKING:
    from .engine import RolloutResult, Trace

__all__ = ["ForkPoint", "Prefix", "Fork", "fork_at", "cannot_fork", "audited", "AUDIT_REPLAY",
           "AUDIT", "RESUMED", "STALE"]

AUDIT_REPLAY = 0.1
"""The default fraction of fault rollouts replayed from step 0 for the audit."""

AUDIT = "audit sample"
"""Why an audited fault rollout replays from step 0."""
RESUMED = "resumed run (fork points are not stored)"
"""Why the fault rollouts of a healthy rollout from an earlier invocation replay."""
STALE = "stale delivery (frames captured before the onset)"


@dataclass(frozen=True)
class ForkPoint:
    """The healthy rollout at query q: where a fault rollout can start.

    Attributes:
        step: the query's control step t_q.
        env: the env's snapshot at t_q (before rendering, which changes nothing).
        policy: the policy's state after it answered q.
        chunk: the executed part of the chunk it returned, shape (min(interval, h), action_dim).
        observation: what the cameras delivered at q (every camera: a healthy rollout).
        after: the env's snapshot after each step of the chunk up to the next query
            (``after[k - 1]``: at step t_q + k).
        path: the proprio after each of those steps (routers that keep history only: the
            motion budgets' path since the query).
    """

    step: int
    env: bytes
    policy: bytes
    chunk: np.ndarray
    observation: Observation
    after: list[bytes] = field(default_factory=list)
    path: list[np.ndarray] = field(default_factory=list)


@dataclass
class Prefix:
    """What a healthy rollout kept so that its fault rollouts can fork, or why it could not.

    Attributes:
        policy: the policy's state after ``reset`` (before the first query).
        points: one ``ForkPoint`` per query, in order.
        history: the arm's router keeps history: a fork carries every earlier frame (its
            predictors start from them), otherwise only the last (a frozen camera repeats it).
        refused: why this rollout's fault rollouts cannot fork ("" when they can).
    """

    policy: bytes = b""
    points: list[ForkPoint] = field(default_factory=list)
    history: bool = False
    refused: str = ""


@dataclass(frozen=True)
class Fork:
    """Where a fault rollout starts: the healthy rollout at control step ``step``.

    The engine restores ``env`` and ``policy``, gives the router ``history`` and continues at
    ``step`` with ``query`` queries answered. ``chunk`` is what is left at ``step`` of the chunk
    in flight (its query was before ``step``); None when the fault rollout's own query at
    ``step`` = T_f replaces it. ``step`` is T_f, or the query before it where the healthy
    rollout kept no snapshot at T_f (the chunk's actions are then replayed up to T_f).
    ``actions``, ``trace`` and ``queries`` are the healthy rollout's before the fork: the fault
    rollout's record covers its whole episode, as a replay's does; ``renders`` are the camera
    renders before the fork (its record counts the episode's renders and queries, as a replay's
    does).
    """

    step: int
    query: int
    env: bytes
    policy: bytes
    chunk: np.ndarray | None
    history: tuple[Observation, ...]
    actions: np.ndarray
    trace: "Trace"  # query digests before ``query``, step states before ``step``
    queries: tuple[dict, ...]
    renders: int
    path: np.ndarray | None = None  # proprio after each step since the last query before it

    def __repr__(self) -> str:  # a job's repr must not print snapshots and frames
        return f"Fork(step={self.step}, query={self.query})"


def fork_at(healthy: "RolloutResult", t_f: int) -> Fork:
    """The fork of a fault rollout whose first fault step is ``t_f`` ≥ 1, from the result of
    its healthy rollout (``engine.RolloutResult`` with a ``prefix``)."""
    from .engine import Trace

    p: Prefix = healthy.prefix
    i = bisect.bisect_right([pt.step for pt in p.points], t_f) - 1  # last query with t_q ≤ T_f
    if i < 0 or t_f < 1:
        raise ValueError(f"no fork point at or before step {t_f}")
    pt = p.points[i]
    k = t_f - pt.step  # steps of the chunk in flight executed before T_f
    if k == 0:  # the fault query at T_f takes the place of the healthy one
        policy = p.points[i - 1].policy if i else p.policy
        q0, t0, env, chunk, path = i, t_f, pt.env, None, pt.observation.proprio_path
    elif k <= len(pt.after):  # restored at T_f itself, the rest of the chunk in flight
        q0, t0, env, policy, chunk = i + 1, t_f, pt.after[k - 1], pt.policy, pt.chunk[k:]
        path = np.stack(pt.path[:k]) if p.history else None
    else:  # no snapshot at T_f: replay the chunk from its query
        q0, t0, env, policy, chunk, path = i + 1, pt.step, pt.env, pt.policy, pt.chunk, None
    seen = [x.observation for x in p.points[:q0]]
    tr = healthy.trace
    trace = Trace(tr.query_steps[:q0], tr.state[:q0], tr.proprio[:q0], tr.chunks[:q0],
                  tr.step_state[:t0])
    renders = sum(len(x.observation.frames) for x in p.points[:q0])  # healthy: every camera
    return Fork(t0, q0, env, policy, chunk, tuple(seen if p.history else seen[-1:]),
                healthy.actions[:t0], trace, tuple(healthy.queries[:q0]), renders, path)


def cannot_fork(env, policy, name: str) -> str:
    """Why rollouts on ``env`` with ``policy`` (named ``name``) cannot fork ("" if they can)."""
    if not isinstance(env, Forkable):
        return f"env {type(env).__name__} is not Forkable (no snapshot/restore)"
    if not isinstance(policy, Forkable):
        return (f"policy {name!r} is not Forkable (its state cannot be saved and restored, e.g. "
                "a remote server with its own RNG)")
    return ""


def audited(key: str, fraction: float) -> bool:
    """Whether the fault rollout ``key`` is one of the ``fraction`` replayed from step 0 for the
    audit: a pure function of the key, so a resumed run and every backend draw the same ones."""
    if fraction >= 1.0:
        return True
    h = hashlib.blake2b(f"mail-bench/audit/{key}".encode(), digest_size=8).digest()
    return int.from_bytes(h, "little") / 2.0**64 < fraction
