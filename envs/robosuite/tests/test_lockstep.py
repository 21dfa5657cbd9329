"""Lockstep lanes on the embedded suite: real robosuite envs in child processes, the reference
policy's queries batched (act_batch), MINT's routes in the lanes — and the serial store."""

from __future__ import annotations

from pathlib import Path

import pytest

from mail_sdk.arms import load_arms
from mail_sdk.bench.lockstep import LockstepExecutor
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import ResultsStore
from mail_sdk.plugins import get_manager

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.slow
def test_lockstep_lanes_give_the_serial_store_on_lift(tmp_path, store_contents):
    arms = [a for a in load_arms(ROOT / "examples/arms/embedded.yaml")
            if a.name in ("Missing-view FT", "MINT")]
    cfg = dict(suite="embedded", tasks=("Lift",), scenes=1)
    m = get_manager()
    with ResultsStore(tmp_path / "serial.sqlite") as st:
        assert run_bench(arms, st, BenchConfig(**cfg, workers=0), manager=m).exit_code == 0
    ex = LockstepExecutor(3, m)
    try:
        with ResultsStore(tmp_path / "lanes.sqlite") as st:
            s = run_bench(arms, st, BenchConfig(**cfg, backend="lockstep", workers=3),
                          manager=m, executor=ex)
    finally:
        ex.shutdown()
    assert s.exit_code == 0 and s.ran == 2 * 10
    assert store_contents(tmp_path / "lanes.sqlite") == store_contents(tmp_path / "serial.sqlite")
    assert max(ex.batches) > 1  # the reference policy answered several lanes at once
