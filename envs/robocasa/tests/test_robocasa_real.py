"""RoboCasaEnv against robocasa 1.0.1 itself (runs in .venv-robocasa, made by
`bash envs/robocasa/setup.sh`; in an environment without robocasa it is skipped, and
test_robocasa_env.py runs it there).

Kitchens need ~10 GB of assets that are not reachable here, so a kitchen is constructed but not
reset; what needs a reset robot runs on robocasa_probe.py's PandaOmron (Lift table, the
Kitchen's own controller configuration)."""

import ast
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("robocasa", reason="robocasa is not installed here: these tests run in "
                    ".venv-robocasa (bash envs/robocasa/setup.sh; test_robocasa_env.py)")

sys.path.insert(0, str(Path(__file__).parent))  # robocasa_probe (--import-mode=importlib)
from robocasa_probe import OBSERVABLES, probe_env, reference, robosuite_observables  # noqa: E402

from mail_robocasa.env import PROPRIO_LAYOUT_MOBILE  # noqa: E402
from mail_robocasa.suite import RoboCasaSuite  # noqa: E402

GOLDEN = Path(__file__).with_name("golden") / "robocasa-1.0.1-reference.json"


def lerobot_utils_constant(name: str):
    """A literal of ``robocasa/utils/lerobot_utils.py``, read from its source: the module
    itself imports lerobot, which RoboCasa's environment does not need."""
    src = Path(importlib.util.find_spec("robocasa").submodule_search_locations[0],
               "utils", "lerobot_utils.py").read_text()
    for node in ast.parse(src).body:
        if isinstance(node, ast.Assign) and [t.id for t in node.targets] == [name]:
            return ast.literal_eval(node.value)
    raise KeyError(name)


@pytest.fixture(scope="module")
def probe():
    env = probe_env()
    yield env
    env.close()


def test_all_18_atomic_seen_tasks_construct_through_our_env():
    suite = RoboCasaSuite()
    assert len(suite.data.tasks) == 18
    for task in suite.data.tasks:
        env = suite.make_env(task.name)
        try:
            # RoboCasa's Kitchen loads no model until its first reset (load_model_on_init=False)
            assert env.rs.sim is None and type(env.rs).__name__ == task.env
            assert env.spec.action_dim == 12 and env.spec.proprio_dim == 16
            # rendered as pi0.5 and GR00T were trained: 256², full quality
            assert {(c.name, c.height, c.width) for c in env.spec.cameras} == {
                (n, 256, 256) for n in task.cameras}
            assert env.config.fast_render is False
            assert env.versions == {"robocasa": "1.0.1",
                                    "robocasa-distribution": "rlinf-robocasa365"}
        finally:
            env.close()


def test_the_env_action_order_is_the_kitchen_controllers(probe):
    cc = probe.rs.robots[0].composite_controller
    assert dict(cc._action_split_indexes) == {"right": (0, 6), "right_gripper": (6, 7),
                                              "base": (7, 10), "torso": (10, 11)}
    assert lerobot_utils_constant("ACTION_KEY_ORDERING_HDF5") == {"end_effector_position": (0, 3),
                                        "end_effector_rotation": (3, 6),
                                        "gripper_close": (6, 7), "base_motion": (7, 11),
                                        "control_mode": (11, 12)}
    hold = np.asarray(probe.data.hold_action)
    assert hold[6] == -1 and hold[11] == -1  # gripper open, arm mode
    assert not np.delete(hold, [6, 11]).any()


def test_state_equals_robosuites_observables_on_random_steps(probe):
    rng = np.random.default_rng(1)
    for _ in range(30):
        probe.step(rng.uniform(-1, 1, 12))
        obs = robosuite_observables(probe)
        want = np.concatenate([obs[k] for k in OBSERVABLES])
        np.testing.assert_allclose(probe.proprio(), want, rtol=0, atol=1e-6)
    # the grip site's orientation (the old, wrong eef_quat) is a constant 90° about z away
    site = probe.rs._observables["robot0_base_to_eef_quat_site"]
    site.set_enabled(True)
    q_site = probe.rs._get_observations(force_update=True)["robot0_base_to_eef_quat_site"]
    site.set_enabled(False)
    assert abs(abs(np.dot(q_site, probe.proprio()[10:14])) - np.cos(np.pi / 4)) < 1e-4


def test_layout_is_robocasas_dataset_state():
    import robocasa.models

    modality = json.loads((Path(robocasa.models.assets_root) / "groot_dataset_assets" /
                           "PandaOmron_modality.json").read_text())
    ours = {"base_pos": "base_position", "base_quat": "base_rotation",
            "eef_pos": "end_effector_position_relative",
            "eef_quat": "end_effector_rotation_relative", "gripper_qpos": "gripper_qpos"}
    for name, (lo, hi) in PROPRIO_LAYOUT_MOBILE.items():
        entry = modality["state"][ours[name]]
        assert (entry["start"], entry["end"]) == (lo, hi)
        assert lerobot_utils_constant("LEROBOT_STATE_TO_HDF5_STATE")[ours[name]] == OBSERVABLES[
            list(PROPRIO_LAYOUT_MOBILE).index(name)]


def test_golden_reference_is_what_robocasa_produces_now():
    # 1e-6: the golden file was written on another CPU, whose BLAS kernels round the float32
    # state differently (~1e-7); a convention error (order, frame, sign) is of order 1.
    golden = json.loads(GOLDEN.read_text())
    now = reference()
    assert now["split"] == golden["split"]
    for a, b in zip(now["states"] + now["actions"], golden["states"] + golden["actions"]):
        for key in a:
            x, y = a[key], b[key]
            if isinstance(x, dict):
                assert x.keys() == y.keys()
                for k in x:
                    np.testing.assert_allclose(x[k], y[k], rtol=0, atol=1e-6)
            else:
                np.testing.assert_allclose(x, y, rtol=0, atol=1e-6)


def test_snapshot_restores_the_sites_robocasa_fixtures_write(probe):
    # Sink / Stove / CoffeeMachine show water and flames by writing site_rgba / site_size
    probe.step(np.random.default_rng(2).uniform(-1, 1, 12))
    shot = probe.snapshot()
    rgba, size = np.array(probe.m.site_rgba), np.array(probe.m.site_size)
    probe.m.site_rgba[:, 3] = 0.5  # "water on"
    probe.m.site_size[:, 0] *= 2
    assert probe.snapshot() != shot  # the sites are part of the state
    probe.restore(shot)
    np.testing.assert_array_equal(probe.m.site_rgba, rgba)
    np.testing.assert_array_equal(probe.m.site_size, size)


def test_scene_seed_seeds_numpys_global_generator(probe):
    # robocasa's counters draw their colours from np.random (models/fixtures/counter.py)
    probe._reseed(7)
    a = np.random.uniform(size=3)
    np.random.seed(123)
    probe._reseed(7)
    np.testing.assert_array_equal(np.random.uniform(size=3), a)
