"""The robosuite backend as an ``Env``: spec, rendering only on demand, upright images,
determinism, and one clear error for each kind of bad input."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mail_sdk.protocols import Env, Scene
from mail_robosuite.snapshot import SnapshotError
from mail_robosuite.suites import UnknownNameError
from mail_sdk.types import Role

CAMS = ["agentview", "sideview", "robot0_eye_in_hand"]


@pytest.fixture
def lift(lift_env, embedded):
    lift_env.reset(embedded.scenes("Lift")[0])
    return lift_env


def test_spec_follows_the_interfaces(lift):
    assert isinstance(lift, Env)
    s = lift.spec
    assert [c.name for c in s.cameras] == CAMS
    assert [c.role for c in s.cameras] == [Role.THIRD_PERSON, Role.THIRD_PERSON, Role.WRIST]
    assert all(c.shape == (128, 128, 3) for c in s.cameras)
    assert s.action_dim == 7 and s.proprio_dim == 9 and s.control_hz == 20
    assert s.proprio_layout == {"eef_pos": (0, 3), "eef_quat": (3, 7), "gripper_qpos": (7, 9)}
    p = lift.proprio()
    assert p.shape == (9,) and abs(np.linalg.norm(p[3:7]) - 1) < 1e-9
    priv = lift.privileged()
    assert np.allclose(p[0:3], priv["eef_pos"]) and np.allclose(p[3:7], priv["eef_quat"])


def test_renders_only_the_cameras_asked_for(lift):
    n0 = lift.render_calls
    for a in np.random.default_rng(0).uniform(-1, 1, (5, 7)):
        lift.step(a)
    assert lift.render_calls == n0  # stepping never renders
    imgs = lift.render(["robot0_eye_in_hand"])
    assert list(imgs) == ["robot0_eye_in_hand"] and lift.render_calls == n0 + 1
    assert lift.render([]) == {} and lift.render_calls == n0 + 1
    imgs = lift.render(["sideview", "agentview"])
    assert list(imgs) == ["sideview", "agentview"] and lift.render_calls == n0 + 3
    for img in imgs.values():
        assert img.dtype == np.uint8 and img.shape == (128, 128, 3) and img.std() > 5


def _red_rows(img):
    red = (img[..., 0] > 150) & (img[..., 1] < 90) & (img[..., 2] < 90)
    return np.nonzero(red)[0]


def test_images_are_upright(lift, embedded):
    """Raise the (red) cube: in an upright image it moves toward the top rows."""
    env = lift
    adr = env.sim.model.get_joint_qpos_addr("cube_joint0")[0]
    rows = []
    for dz in (0.0, 0.25):
        env.reset(embedded.scenes("Lift")[0])
        env.d.qpos[adr + 2] += dz
        mujoco.mj_forward(env.m, env.d)
        rows.append(_red_rows(env.render(["agentview"])["agentview"]))
    assert len(rows[0]) > 10 and len(rows[1]) > 10
    assert rows[1].mean() < rows[0].mean() - 10


def test_same_scene_and_actions_give_the_same_rollout(lift, embedded):
    actions = np.random.default_rng(3).uniform(-1, 1, (25, 7))
    runs = []
    for _ in range(2):
        lift.reset(embedded.scenes("Lift")[4])
        digests = [lift.state_digest()]
        for a in actions:
            lift.step(a)
            digests.append(lift.state_digest())
        runs.append((digests, lift.render(CAMS)))
    assert runs[0][0] == runs[1][0] and len(set(runs[0][0])) == len(actions) + 1
    for c in CAMS:
        assert np.array_equal(runs[0][1][c], runs[1][1][c])


def test_reset_is_in_place_and_exact(lift, embedded):
    scene = embedded.scenes("Lift")[1]
    lift.reset(scene)
    snap0, d0 = lift.snapshot(), lift.state_digest()
    for a in np.random.default_rng(5).uniform(-1, 1, (10, 7)):
        lift.step(a)
    lift.reset(scene)
    assert lift.state_digest() == d0 and lift.snapshot() == snap0
    assert lift.steps == 0 and lift.scene == scene


def test_bad_input_gets_one_clear_error(lift, embedded):
    with pytest.raises(UnknownNameError, match=r"unknown camera 'wrist' in task 'Lift'.*"
                       r"Valid cameras: agentview, sideview, robot0_eye_in_hand"):
        lift.render(["wrist"])
    with pytest.raises(ValueError, match=r"Lift step 0: action must be a finite vector of "
                       r"shape \(7,\), got shape \(6,\)"):
        lift.step(np.zeros(6))
    with pytest.raises(ValueError, match=r"Lift step 0: .*nan"):
        lift.step([0, 0, np.nan, 0, 0, 0, 0])
    with pytest.raises(ValueError, match=r"scene embedded/Door/bench/0000 cannot be reset in "
                       r"the env of embedded/Lift"):
        lift.reset(embedded.scenes("Door")[0])
    with pytest.raises(UnknownNameError, match=r"unknown task 'Lfit'.*Did you mean 'Lift'"):
        embedded.make_env("Lfit")
    with pytest.raises(SnapshotError, match="not a MAIL snapshot"):
        lift.restore(b"\x00" * 64)


def test_the_registered_backend_builds_the_same_env(manager, embedded, lift):
    from mail_sdk import make_env

    env = make_env("robosuite", suite="embedded", task="Lift", image_size=64)
    try:
        assert env.model_sha256 == lift.model_sha256
        assert env.spec.cameras[0].shape == (64, 64, 3)
        env.reset(embedded.scenes("Lift")[0])
        assert env.state_digest() == lift.state_digest()
        assert env.render(["agentview"])["agentview"].shape == (64, 64, 3)
    finally:
        env.close()


def test_default_render_settings_are_switchable(embedded, lift):
    from mail_robosuite.suites import EmbeddedSuite

    slow = EmbeddedSuite(fast_render=False).make_env("Lift")
    try:
        slow.reset(embedded.scenes("Lift")[0])
        a = slow.render(["agentview"])["agentview"]
        # robosuite's defaults: 640×480 buffer, 4× multisampling (fast: image-sized, none)
        assert (slow.m.vis.global_.offwidth, slow.m.vis.quality.offsamples) == (640, 4)
        assert (lift.m.vis.global_.offwidth, lift.m.vis.quality.offsamples) == (128, 0)
        b = lift.render(["agentview"])["agentview"]
        assert a.shape == b.shape and not np.array_equal(a, b)  # shadows, antialiasing
        assert np.abs(a.astype(int) - b).mean() < 40  # but the same scene
    finally:
        slow.close()


def test_an_env_refuses_a_suite_of_another_backend():
    from mail_robosuite.robosuite_env import RobosuiteEnv

    with pytest.raises(ValueError, match=r"runs on the 'robocasa' env backend, not 'robosuite'"):
        RobosuiteEnv(suite="robocasa365-atomic-seen", task="OpenDrawer")


def test_scene_from_another_suite_is_refused(lift):
    other = Scene(suite="robocasa365-atomic-seen", task="Lift", index=0, seed=1)
    with pytest.raises(ValueError, match="cannot be reset"):
        lift.reset(other)


@pytest.mark.parametrize("task", ["Lift", "Door"])
def test_named_proprio_parts_are_robosuites_own_observables(embedded, task):
    """Issue 20: joint positions on request (named parts), the default 9-D layout unchanged.
    Each part equals robosuite's own observable of that name (robot0_joint_pos, …) on
    random steps, and each layout part equals its slice of ``proprio()``."""
    from mail_sdk.protocols import NamedProprio

    env = embedded.make_env(task)
    try:
        assert isinstance(env, NamedProprio)
        assert env.spec.proprio_dim == 9 and env.spec.proprio_parts == {
            "eef_pos": 3, "eef_quat": 4, "gripper_qpos": 2, "joint_pos": 7, "joint_vel": 7}
        env.reset(embedded.scenes(task)[0])
        sensors = {part: env.rs._observables[f"robot0_{part}"]._sensor for part in
                   ("joint_pos", "joint_vel", "gripper_qpos")}
        for a in np.random.default_rng(1).uniform(-1, 1, (6, 7)):
            env.step(a)
            p = env.proprio()
            for part, sensor in sensors.items():
                assert np.array_equal(env.proprio_of([part]), sensor({})), part
            got = env.proprio_of(["joint_pos", "eef_pos", "gripper_qpos"])
            assert np.array_equal(got, np.concatenate([sensors["joint_pos"]({}), p[0:3],
                                                       p[7:9]]))
        with pytest.raises(KeyError, match="'torque' is not offered"):
            env.proprio_of(["torque"])
    finally:
        env.close()
