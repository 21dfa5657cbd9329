"""The scripted experts: privileged Policies that solve every embedded task, plan their chunks
exactly, leave the env untouched, and — blind — fail where vision is needed."""

from __future__ import annotations

import numpy as np
import pytest

from mail_sdk.protocols import Policy, Privileged
from mail_robosuite.expert_eval import run_episode
from mail_robosuite.experts import BlindExpert, ScriptedExpert
from mail_robosuite.suites import load_suite_data

TASKS = [t.name for t in load_suite_data("embedded").tasks]


def test_experts_are_privileged_policies(lift_env):
    for cls in (ScriptedExpert, BlindExpert):
        p = cls(chunk=8)
        assert isinstance(p, Policy) and isinstance(p, Privileged)  # declared, not probed
        assert p.spec.horizon == 8 and p.spec.action_dim == 7 and p.spec.cameras == ()
        with pytest.raises(RuntimeError, match=r"call bind\(env\) first"):
            p.reset(0, "lift")


def test_planning_a_chunk_leaves_the_env_byte_identical(lift_env, embedded):
    env = lift_env
    env.reset(embedded.scenes("Lift")[3])
    p = ScriptedExpert(chunk=16)
    p.bind(env)
    p.reset(0, "lift the red cube")
    before = env.snapshot()
    chunk = p.act(None)
    assert env.snapshot() == before
    assert chunk.actions.shape == (16, 7) and np.all(np.abs(chunk.actions) <= 1)


def _trajectory(env, scene, chunk, interval, horizon):
    p = ScriptedExpert(chunk=chunk)
    p.bind(env)
    env.reset(scene)
    p.reset(0, "")
    actions, digests = [], []
    while len(actions) < horizon and not env.success():
        for a in p.act(None).actions[:interval]:
            env.step(a)
            actions.append(a)
            digests.append(env.state_digest())
            if env.success() or len(actions) >= horizon:
                break
    return np.array(actions), digests, env.success()


def test_chunks_are_exactly_the_closed_loop_actions(lift_env, embedded):
    """A 16-step chunk planned on the env, cut after 5 or 8, equals acting at every step."""
    scene = embedded.scenes("Lift", "train")[7]
    a1, d1, ok1 = _trajectory(lift_env, scene, chunk=1, interval=1, horizon=150)
    a16, d16, ok16 = _trajectory(lift_env, scene, chunk=16, interval=8, horizon=150)
    a5, d5, _ = _trajectory(lift_env, scene, chunk=16, interval=5, horizon=150)
    assert ok1 and ok16 and 20 < len(a1) < 150
    assert np.array_equal(a1, a16) and d1 == d16
    assert np.array_equal(a1, a5) and d1 == d5


def test_the_expert_refuses_a_chunk_it_did_not_plan(lift_env, embedded):
    lift_env.reset(embedded.scenes("Lift")[0])
    p = ScriptedExpert(chunk=4)
    p.bind(lift_env)
    p.reset(0, "")
    for a in p.act(None).actions:
        lift_env.step(a)
    lift_env.step(np.zeros(7))  # one step more than the chunk covered
    with pytest.raises(RuntimeError, match=r"the env moved 5 steps since the last query; a "
                       r"chunk covers 4"):
        p.act(None)


@pytest.mark.slow
@pytest.mark.parametrize("task", TASKS)
def test_the_expert_solves_training_scenes_well_within_the_horizon(embedded, task):
    env = embedded.make_env(task)
    try:
        # chunk 1 acts exactly like chunk 16 (test above) at half the physics
        p = ScriptedExpert(chunk=1)
        p.bind(env)
        horizon = env.task.horizon
        for scene in embedded.scenes(task, "train")[:2]:
            ok, steps = run_episode(env, p, scene, horizon, interval=1)
            assert ok, f"{task} train scene {scene.index}: expert failed"
            assert steps < 0.7 * horizon, f"{task}: {steps} of {horizon} steps"
    finally:
        env.close()


@pytest.mark.slow
def test_the_blind_expert_fails_where_the_cube_is_off_centre(lift_env, embedded):
    env = lift_env
    far = []
    for s in embedded.scenes("Lift"):
        env.reset(s)
        if np.linalg.norm(env.privileged()["cube_pos"][:2]) > 0.05:
            far.append(s)
    assert len(far) >= 15  # the widened range puts most cubes far from the centre
    blind, seeing = BlindExpert(chunk=1), ScriptedExpert(chunk=1)
    blind.bind(env)
    seeing.bind(env)
    for s in far[:2]:
        assert run_episode(env, seeing, s, 150, 1)[0]
        assert not run_episode(env, blind, s, 150, 1)[0]


def test_the_blind_expert_sees_objects_at_the_centre_of_their_range(lift_env, embedded):
    lift_env.reset(embedded.scenes("Lift")[5])
    blind = BlindExpert(chunk=1)
    blind.bind(lift_env)
    blind.reset(0, "")
    true = lift_env.privileged()
    seen = blind._world()
    # Lift's sampler: x, y ∈ [−0.12, 0.12] about the table centre (0, 0); yaw "any" → 0
    assert np.allclose(seen["cube_pos"], [0.0, 0.0, true["cube_pos"][2]])
    assert np.allclose(seen["cube_mat"], np.eye(3), atol=1e-6)
    assert np.allclose(seen.eef_pos, true["eef_pos"])  # its own state: from proprioception
    assert np.linalg.norm(true["cube_pos"][:2]) > 0.01  # the scene's cube is elsewhere


def test_blind_door_geometry_stays_rigid(embedded):
    env = embedded.make_env("Door")
    try:
        env.reset(embedded.scenes("Door")[2])
        blind = BlindExpert(chunk=1)
        blind.bind(env)
        blind.reset(0, "")
        true, seen = env.privileged(), blind._world()
        for a, b in [("handle_pos", "hinge_anchor"), ("leaf_pos", "handle_pos")]:
            assert np.isclose(np.linalg.norm(true[a] - true[b]), np.linalg.norm(seen[a] - seen[b]))
        assert np.linalg.norm(true["handle_pos"] - seen["handle_pos"]) > 0.01
    finally:
        env.close()
