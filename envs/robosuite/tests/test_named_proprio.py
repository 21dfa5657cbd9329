"""A policy that reads named proprio parts (issue 20: joint positions, which the default 9-D
embedded vector lacks): the engine assembles exactly those parts for the policy, routes keep
the env's own layout, and a part the env does not offer is one named error."""

from __future__ import annotations

import numpy as np
import pytest

from mail_sdk import ActionChunk, CameraSpec, Condition, PolicySpec, Role
from mail_sdk.arms import parse_arms
from mail_sdk.bench.engine import RolloutJob, Worker, policy_seed
from mail_sdk.hookspecs import hookimpl

PARTS = ("joint_pos", "gripper_qpos")


class JointSpy:
    """Holds still and logs the proprio it is given at every query."""

    def __init__(self, parts=PARTS, dim=9):
        self.spec = PolicySpec(cameras=(CameraSpec(name="agentview", role=Role.THIRD_PERSON,
                                                   height=128, width=128),),
                               action_dim=7, horizon=8, proprio_dim=dim, proprio_parts=parts)
        self.log: list[tuple[int, np.ndarray]] = []

    def reset(self, seed, instruction):
        self.log.clear()

    def act(self, obs):
        self.log.append((obs.step, obs.proprio.copy()))
        a = np.zeros((8, 7))
        a[:, 2] = 0.3  # move, so joint positions change between queries
        return ActionChunk(actions=a)


SPY = JointSpy()


class Plugin:
    @hookimpl
    def register_policies(register):
        register("joint-spy", lambda: SPY)
        register("torque-spy", lambda: JointSpy(("torque",), None))


@pytest.fixture
def worker(manager):
    pytest.importorskip("robosuite")
    manager.register(Plugin, name="named-proprio-test")
    w = Worker(manager)
    yield w
    w.close()


def job(manager, policy: str) -> RolloutJob:
    suite = manager.make("suites", "embedded")
    task = next(t for t in suite.tasks if t.name == "Lift")
    arm = parse_arms([{"name": policy, "policy": {"name": policy}}])[0]
    return RolloutJob(arm=arm, suite="embedded", task=task, scene=suite.scenes("Lift")[0],
                      condition=Condition("H"), seed=policy_seed(0, "Lift", 0))


def test_the_policy_gets_its_named_parts(worker, manager, embedded, lift_env):
    res = worker.run(job(manager, "joint-spy"))
    assert res.record.status == "ok", res.record.error
    assert len(SPY.log) >= 3
    # the same scene and actions in another env: what robosuite's own observables read there
    lift_env.reset(embedded.scenes("Lift")[0])
    sensors = [lift_env.rs._observables[f"robot0_{p}"]._sensor for p in PARTS]
    steps = dict(SPY.log)
    for t in range(max(steps) + 1):
        if t in steps:
            want = np.concatenate([s({}) for s in sensors])
            assert steps[t].shape == (9,) and np.array_equal(steps[t], want), t
        lift_env.step(res.actions[t])


def test_a_part_the_env_lacks_is_named(worker, manager):
    res = worker.run(job(manager, "torque-spy"))
    assert res.record.status == "errored"
    assert "policy reads proprio part(s) ['torque'], which the env does not offer; it " \
           "offers: ['eef_pos', 'eef_quat', 'gripper_qpos', 'joint_pos', 'joint_vel']" \
           in res.record.error


def test_mail_check_reads_the_named_parts(embedded, lift_env):
    from mail_sdk.check import CheckFailed, check_task

    scene = embedded.scenes("Lift")[0]
    spy = JointSpy()
    check_task(spy, lift_env, "Lift", scene)
    assert spy.log[-1][1].shape == (9,)
    with pytest.raises(CheckFailed, match=r"policy proprio_dim 10 ≠ 9, the width of its "
                                          r"proprio_parts \['joint_pos', 'gripper_qpos'\]"):
        check_task(JointSpy(dim=10), lift_env, "Lift", scene)
    with pytest.raises(CheckFailed, match=r"part\(s\) \['torque'\], which the env does not"):
        check_task(JointSpy(("torque",), None), lift_env, "Lift", scene)
