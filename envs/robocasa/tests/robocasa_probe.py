"""A RoboCasa robot that can be reset here: our ``RoboCasaEnv`` on robosuite's Lift table with
RoboCasa's PandaOmron, its controller configured exactly as RoboCasa's Kitchen configures it.

Kitchens cannot be reset on this machine (their ~10 GB of assets are not reachable), but the
robot, its controllers and robosuite's observables are the same code on any table, so the
16-D state, the action order and the presets' decoding are checked here against robocasa
1.0.1 and its robosuite line (``praxis-robosuite``) themselves. Runs in .venv-robocasa.

``python envs/robocasa/tests/robocasa_probe.py OUT.json`` writes, as JSON, what the presets' tests
compare with (test_presets_upstream.py runs it there): per random step our proprio and
robosuite's observables mapped by robocasa's gym wrapper (``PandaOmronKeyConverter.map_obs``),
and for random GR00T-style outputs the env action robocasa's gym wrapper would step
(``unmap_action`` then the Kitchen controller's split, as ``RoboCasaGymEnv.step`` does).
"""

from __future__ import annotations

import json
import sys

import numpy as np

OBSERVABLES = ("robot0_base_pos", "robot0_base_quat", "robot0_base_to_eef_pos",
               "robot0_base_to_eef_quat", "robot0_gripper_qpos")


def kitchen_controller_config(task: str = "OpenDrawer") -> dict:
    """The composite controller config RoboCasa's Kitchen builds for PandaOmron (read from a
    real kitchen env constructed through our suite)."""
    from mail_robocasa.suite import RoboCasaSuite

    env = RoboCasaSuite().make_env(task)
    try:
        return env.rs.robot_configs[0]["composite_controller_config"]
    finally:
        env.close()


def probe_env():
    """``RoboCasaEnv`` on Lift with the Kitchen's PandaOmron controller (reset and stepping)."""
    from mail_robocasa.env import RoboCasaEnv
    from mail_robosuite.suites import SuiteData, load_suite_data

    rc = load_suite_data("robocasa365-atomic-seen")
    data = SuiteData.model_validate(dict(
        name="robocasa-probe", backend="robocasa", robot=rc.robot, control_hz=rc.control_hz,
        image_size=64, n_bench=1, n_train=0, hold_action=rc.hold_action,
        requires=rc.requires, cameras={"robot0_eye_in_hand": "wrist", "agentview": "third_person"},
        tasks=[dict(name="Lift", env="Lift", horizon=100, category="probe", instruction="lift",
                    kwargs={"controller_configs": kitchen_controller_config()})]))
    return RoboCasaEnv(RoboCasaEnv.Config(suite=data.name, task="Lift"), suite_data=data,
                       building=True)


def robosuite_observables(env) -> dict[str, np.ndarray]:
    """robosuite's own values of the dataset's state observables in ``env``'s current state."""
    rs = env.rs
    for k in OBSERVABLES:
        rs._observables[k].set_enabled(True)
    try:
        obs = rs._get_observations(force_update=True)
    finally:
        for k in OBSERVABLES:
            rs._observables[k].set_enabled(False)
    return {k: np.asarray(obs[k], dtype=np.float64) for k in OBSERVABLES}


def gym_wrapper_action(env, model_out: dict[str, np.ndarray]) -> np.ndarray:
    """The env action robocasa's gym wrapper steps for one step of GR00T ``action.*`` output."""
    from robocasa.wrappers.gym_wrapper import PandaOmronKeyConverter
    from robosuite.controllers.composite.composite_controller import HybridMobileBase

    parts = PandaOmronKeyConverter.unmap_action(dict(model_out))
    robot = env.rs.robots[0]
    cc, pf = robot.composite_controller, robot.robot_model.naming_prefix
    action = np.zeros(cc.action_limits[0].shape)
    for part_name in cc.part_controllers:
        start, end = cc._action_split_indexes[part_name]
        action[start:end] = parts.pop(f"{pf}{part_name}")
    assert isinstance(cc, HybridMobileBase)
    action[-1] = parts.pop(f"{pf}base_mode")
    assert not parts, parts
    return action


def reference(steps: int = 12, seed: int = 0) -> dict:
    from robocasa.wrappers.gym_wrapper import PandaOmronKeyConverter

    env = probe_env()
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(steps):
        env.step(rng.uniform(-1, 1, env.spec.action_dim))
        mapped = PandaOmronKeyConverter.map_obs_in_eval(
            {k: v for k, v in robosuite_observables(env).items()})
        states.append({"proprio": env.proprio().tolist(),
                       "groot": {k: np.asarray(v).tolist() for k, v in mapped.items()}})
    dims = {"end_effector_position": 3, "end_effector_rotation": 3, "gripper_close": 1,
            "base_motion": 4, "control_mode": 1}
    actions = []
    for _ in range(steps):
        out = {f"action.{k}": rng.uniform(-0.2, 1.2, d) for k, d in dims.items()}
        actions.append({"model": {k: v.tolist() for k, v in out.items()},
                        "env": gym_wrapper_action(env, out).tolist()})
    cc = env.rs.robots[0].composite_controller
    split = {k: list(v) for k, v in cc._action_split_indexes.items()}
    env.close()
    return {"states": states, "actions": actions, "split": split}


if __name__ == "__main__":
    with open(sys.argv[1], "w") as f:  # a file: robosuite and robocasa print to stdout
        json.dump(reference(), f)
