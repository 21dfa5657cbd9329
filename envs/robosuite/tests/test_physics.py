"""The lean physics step (mail_robosuite/physics.py) is robosuite 1.5.2's own ``env.step``, bit
for bit: whole episodes of every embedded task, and the stock path where it does not apply."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from mail_robosuite import snapshot as snap
from mail_robosuite.experts import ScriptedExpert
from mail_robosuite.robosuite_env import RobosuiteEnv
from mail_robosuite.suites import load_suite_data

TASKS = [t.name for t in load_suite_data("embedded").tasks]


def sim_digest(env) -> str:
    """The snapshot's hash without the env's own step counter (robosuite's step does not
    advance it): MuJoCo's integration state, model poses, every controller and gripper
    attribute, robosuite's step counters and RNG."""
    meta, arrays = env._capture()
    del meta["step"], meta["scene"]
    return hashlib.sha256(snap.pack(meta, arrays)).hexdigest()


def expert_actions(env, scene, extra: int) -> np.ndarray:
    """The scripted expert's closed-loop episode (chunks of 16, re-planned every 8 steps)
    until success or the horizon, then ``extra`` seeded random actions (arbitrary commands,
    gripper flips, contacts after the task)."""
    p = ScriptedExpert(chunk=16)
    p.bind(env)
    env.reset(scene)
    p.reset(scene.seed, "")
    actions: list[np.ndarray] = []
    while len(actions) < env.task.horizon and not env.success():
        for a in p.act(None).actions[:8]:
            env.step(a)
            actions.append(a)
            if env.success():
                break
    rng = np.random.default_rng(scene.seed)
    return np.concatenate([actions, rng.uniform(-1, 1, (extra, env.spec.action_dim))])


def digests(env, scene, actions, step) -> tuple[list[str], bool]:
    env.reset(scene)
    out = []
    for a in actions:
        step(a)
        out.append(sim_digest(env))
    return out, env.success()


@pytest.mark.parametrize("task", TASKS)
def test_lean_physics_equals_robosuites_env_step_over_whole_episodes(embedded, task):
    env = embedded.make_env(task)
    try:
        assert env.physics == "lean"  # otherwise both sides would be robosuite's own loop
        scene = embedded.scenes(task)[0]
        actions = expert_actions(env, scene, extra=30)
        lean, lean_ok = digests(env, scene, actions, env.step)
        stock, stock_ok = digests(env, scene, actions, env.rs.step)  # robosuite's env.step
        first = next((i for i, (x, y) in enumerate(zip(lean, stock)) if x != y), None)
        assert first is None, f"{task}: state differs from robosuite's env.step at step {first}"
        assert lean_ok == stock_ok and len(actions) > 60
    finally:
        env.close()


def test_a_mobile_base_or_another_controller_keeps_robosuites_control_at_every_substep(
        embedded):
    """RoboCasa's PandaOmron (a wheeled base: the controller's base pose moves within a control
    step) and an OSC that interpolates its goal are not what the lean substeps reproduce:
    the env says so and runs robosuite's control at every substep."""
    from mail_robosuite.physics import lean_substeps

    data = load_suite_data("embedded").model_copy(update={"robot": "PandaOmron"})
    env = RobosuiteEnv(RobosuiteEnv.Config(task="Lift"), suite_data=data, building=True)
    try:
        assert env.physics == "stock (robot WheeledRobot is not a plain fixed-base robot)"
        before = sim_digest(env)
        env.step(np.full(env.spec.action_dim, 0.5))
        assert sim_digest(env) != before
    finally:
        env.close()
    env = embedded.make_env("Lift")
    try:
        arm = env.robot.composite_controller.part_controllers["right"]
        arm.interpolator_pos = object()
        assert lean_substeps(env.rs) == "the OSC controller interpolates its goal"
    finally:
        env.close()


def test_mail_lean_physics_0_switches_the_lean_step_off(embedded, monkeypatch):
    monkeypatch.setenv("MAIL_LEAN_PHYSICS", "0")
    env = embedded.make_env("Lift")
    try:
        assert env.physics == "stock (MAIL_LEAN_PHYSICS=0)"
    finally:
        env.close()
