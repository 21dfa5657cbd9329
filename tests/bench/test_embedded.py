"""Integration on the real embedded suite (robosuite, MuJoCo offscreen rendering): the audit
passes with the privileged scripted expert, and Ray and the local pool agree. Kept small:
one task, two scenes (real rollouts cost tens of ms per step)."""

import pytest

from mail_sdk import CELLS
from mail_sdk.arms import parse_arms
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import ResultsStore

pytestmark = pytest.mark.slow


@pytest.fixture
def embedded(manager):
    pytest.importorskip("robosuite")
    if "embedded" not in manager.registry("suites") or \
            "scripted-expert" not in manager.registry("policies"):
        pytest.skip("the embedded suite / scripted expert are not registered (mail plugins)")
    return manager


EXPERT = parse_arms([{"name": "expert", "policy": {"name": "scripted-expert"}}])


def _skip_without_scenes(recs):
    if recs and all(r.status == "errored" and "no frozen scenes" in (r.error or "")
                    for r in recs):
        pytest.skip(f"the embedded suite's frozen scenes are not built here: {recs[0].error}")


def key_outcomes(recs):
    return sorted((r.key, r.status, r.success, r.steps, r.t_healthy, r.t_f,
                   r.stats.get("initial_digest")) for r in recs)


def test_audit_passes_on_the_embedded_suite(embedded, tmp_path):
    with ResultsStore(tmp_path / "e.sqlite") as st:
        s = run_bench(EXPERT, st, BenchConfig(suite="embedded", tasks=("Lift",), scenes=2,
                                              workers=0), manager=embedded)
        recs = st.rollouts()
        runs = st.runs()
    healthy = [r for r in recs if r.cell is None]
    _skip_without_scenes(healthy)
    assert len(healthy) == 2 and all(r.status == "ok" for r in recs), s.format()
    assert any(r.success for r in healthy)
    faults = [r for r in recs if r.cell is not None]
    assert len(faults) == len(CELLS) * sum(r.success for r in healthy)
    assert not s.divergent and s.exit_code == 0  # pre-onset prefixes identical (§3.2)
    # every rollout of a scene started from the same settled state
    for h in healthy:
        assert {r.stats["initial_digest"] for r in recs if r.scene == h.scene} == \
            {h.stats["initial_digest"]}
    assert all(r.privileged for r in recs) and runs[-1]["privileged"] == ["expert"]


def test_ray_and_local_pool_agree_on_the_embedded_suite(embedded, tmp_path):
    from mail_sdk.bench.execution import RayExecutor

    cfg = dict(suite="embedded", tasks=("Lift",), scenes=2, cells=CELLS[::8])
    with ResultsStore(tmp_path / "local.sqlite") as st:
        run_bench(EXPERT, st, BenchConfig(workers=2, **cfg), manager=embedded)
        _skip_without_scenes(st.rollouts())
        local = key_outcomes(st.rollouts())
    ex = RayExecutor(2)
    try:
        with ResultsStore(tmp_path / "ray.sqlite") as st:
            run_bench(EXPERT, st, BenchConfig(backend="ray", workers=2, **cfg),
                      manager=embedded, executor=ex)
            remote = key_outcomes(st.rollouts())
    finally:
        ex.shutdown()
    assert len(local) >= 2 and remote == local


def test_resuming_with_a_retrained_checkpoint_is_refused(embedded, tmp_path):
    # Same arm definition (checkpoint path), other weights behind it: the store says so and
    # keeps what it holds, instead of pairing one policy's healthy run with another's faults.
    pytest.importorskip("torch")
    import shutil

    from mail_sdk.bench.store import StoreError
    from mail_reference import CHECKPOINT_DIR

    ckpt = tmp_path / "policy.pt"
    shutil.copy(CHECKPOINT_DIR / "base.pt", ckpt)
    arms = parse_arms([{"name": "ref", "policy": {"name": "reference",
                                                   "config": {"checkpoint": str(ckpt)}}}])
    cfg = dict(suite="embedded", tasks=("Lift",), cells=(), workers=0)
    with ResultsStore(tmp_path / "e.sqlite") as st:
        run_bench(arms, st, BenchConfig(scenes=1, **cfg), manager=embedded)
        _skip_without_scenes(st.rollouts())
        assert [r.status for r in st.rollouts()] == ["ok"]
        shutil.copy(CHECKPOINT_DIR / "mvft.pt", ckpt)  # "retrained" under the same path
        with pytest.raises(StoreError, match="arm 'ref' was run with policy weights"):
            run_bench(arms, st, BenchConfig(scenes=2, **cfg), manager=embedded)
        assert len(st.rollouts()) == 1
