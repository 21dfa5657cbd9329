"""The embedded suite's long tasks (``embedded-long``): frozen and shipped, solved by the scripted
expert, and long enough that after a 30 % onset the flow route outlives its minimum tenancy and
the world-model route reaches its generation cap (Table 5) before the healthy completion."""

from __future__ import annotations

import pytest

from mail_sdk import onset_step
from mail_sdk.constants import TABLE5
from mail_robosuite.expert_eval import run_episode
from mail_robosuite.experts import ScriptedExpert
from mail_robosuite.scenes import SceneStore
from mail_robosuite.suites import EmbeddedLongSuite, load_suite_data
from mail_sdk.types import Role

# Completion steps of the scripted expert on the training scenes (closed loop, one action per
# query; 100 of 100 solved): the noise-free episodes of `mail record-demos --suite
# embedded-long`, see envs/robosuite/README.md.
SHORTEST = {"NutAssemblySquare": 122}
LONGEST = {"NutAssemblySquare": 156}


@pytest.fixture(scope="module")
def long_suite():
    return EmbeddedLongSuite()


def left_after_onset(t_healthy: int, horizon: int, f: float = 0.30) -> int:
    return t_healthy - onset_step(f, t_healthy, horizon)  # eq. 1


def test_shape_and_horizons_written_down(long_suite):
    d = load_suite_data("embedded-long")
    assert [t.name for t in long_suite.tasks] == list(SHORTEST)
    for t in d.tasks:
        roles = list(t.cameras.values())
        assert roles.count(Role.THIRD_PERSON) == 2 and roles.count(Role.WRIST) == 1
        assert t.expert and t.category in d.categories
        # the horizon leaves room for a slower policy than the expert
        assert t.horizon >= 1.5 * LONGEST[t.name]
    assert d.task("NutAssemblySquare").placement["SquareNutSampler"].x_range == (-0.15, -0.07)


def test_even_the_shortest_completion_outlasts_tenancy_and_generation_cap(long_suite):
    """T_healthy − T_f at f = 0.30 > the 64-step tenancy + 2 blocks, and > the 8-block cap."""
    tenancy = TABLE5.flow.min_tenancy
    cap = TABLE5.world_model.generation_cap_steps
    block = TABLE5.serving.query_interval
    for t in long_suite.tasks:
        left = left_after_onset(SHORTEST[t.name], t.horizon)
        assert left > tenancy + 2 * block and left > cap, (t.name, left)
    # the embedded suite's Lift (≈ 36 steps) leaves neither
    assert left_after_onset(36, 150) < tenancy


def test_the_shipped_store_verifies(long_suite):
    store = long_suite.store
    assert store.root == SceneStore.packaged_root("embedded-long")
    assert store.verify() == []
    d = long_suite.data
    for task in SHORTEST:
        states = {store.state(s) for split in ("bench", "train")
                  for s in long_suite.scenes(task, split)}
        assert len(states) == d.n_bench + d.n_train


@pytest.mark.slow
@pytest.mark.parametrize("task", list(SHORTEST))
def test_the_expert_solves_training_scenes_in_more_than_the_shortest_steps(long_suite, task):
    env = long_suite.make_env(task)
    try:
        p = ScriptedExpert(chunk=1)
        p.bind(env)
        for scene in long_suite.scenes(task, "train")[:2]:
            ok, steps = run_episode(env, p, scene, env.task.horizon, interval=1)
            assert ok, f"{task} train scene {scene.index}: expert failed"
            assert SHORTEST[task] <= steps <= LONGEST[task], (task, steps)
    finally:
        env.close()
