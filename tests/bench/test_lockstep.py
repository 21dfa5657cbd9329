"""Lockstep lanes (mail_sdk.bench.lockstep): several rollouts driven at once by one process,
their envs in child processes, their queries batched — and the store of a serial run."""

from __future__ import annotations

import time

import pytest

from mail_sdk.bench.lockstep import LockstepExecutor
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import ResultsStore
from mail_sdk.types import Cell
from mail_thirdparty_fixture.toybench import ToyBatched

CELLS3 = tuple(Cell.parse(c) for c in ("W30", "T45", "B60"))


def test_lanes_batch_their_queries_and_give_the_serial_store(toy, kit, tmp_path, store_contents):
    """Batching is invisible in the results (the Batched contract): the same store, outcomes,
    executed actions and digests, as one rollout at a time in this process."""
    arms = [kit.arm("batched", "toy-batched"), kit.arm("servo")]
    cfg = dict(suite="toy", tasks=("reach", "reach-low"), scenes=3, cells=CELLS3)
    with ResultsStore(tmp_path / "serial.sqlite") as st:
        assert run_bench(arms, st, BenchConfig(**cfg, workers=0), manager=toy).exit_code == 0
    ToyBatched.batches.clear()
    ex = LockstepExecutor(4, toy)
    try:
        with ResultsStore(tmp_path / "lanes.sqlite") as st:
            s = run_bench(arms, st, BenchConfig(**cfg, backend="lockstep", workers=4),
                          manager=toy, executor=ex)
        assert s.exit_code == 0 and s.ran == 2 * 2 * 3 * 4
        envs = {lane.worker._env.pid for lane in ex._lanes if lane.worker._env is not None}
    finally:
        ex.shutdown()
    assert store_contents(tmp_path / "lanes.sqlite") == store_contents(tmp_path / "serial.sqlite")
    assert len(envs) == 4  # one env child per lane
    assert max(ex.batches) > 1 and sum(ex.batches) == sum(ToyBatched.batches)  # batched for real
    assert max(ToyBatched.batches) <= 4  # never more than the lanes


def test_a_lane_whose_policy_hangs_is_abandoned_and_the_run_completes(toy, kit, tmp_path):
    arms = [kit.arm("stall", "toy-stall", {"stall_in": "act", "at_query": 2},
                    deadlines={"policy": 1}), kit.arm("servo")]
    cfg = dict(suite="toy", tasks=("reach",), scenes=2, cells=CELLS3[:1])
    t0 = time.monotonic()
    with ResultsStore(tmp_path / "lanes.sqlite") as st:
        s = run_bench(arms, st, BenchConfig(**cfg, backend="lockstep", workers=2), manager=toy)
        recs = st.rollouts()
    assert s.exit_code == 4 and time.monotonic() - t0 < 60
    stall = [r for r in recs if r.arm == "stall"]
    assert [r.status for r in stall] == ["errored", "errored"]
    assert stall[0].error == (
        "policy.act at query 2 (step 16): policy 'toy-stall': act() did not return within its "
        "deadline of 1 s (deadlines.policy of arm 'stall'); its lane was abandoned (a thread "
        "cannot be interrupted) and replaced")
    servo = [r for r in recs if r.arm == "servo"]
    assert len(servo) == 4 and all(r.status == "ok" for r in servo)


def test_the_lockstep_backend_needs_a_lane(toy):
    from mail_sdk.bench.execution import make_executor

    with pytest.raises(ValueError, match=r"needs at least one lane \(--workers K\)"):
        make_executor("lockstep", 0, manager=toy)
