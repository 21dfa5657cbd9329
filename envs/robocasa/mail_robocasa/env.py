"""The RoboCasa365 backend: ``RobosuiteEnv`` on RoboCasa kitchens (PandaOmron, 20 Hz).

RoboCasa is a set of robosuite environments, so everything of ``robosuite_env`` carries over
(rendering only when asked, exact snapshots, frozen scenes); what differs:

* **Per-scene models.** A kitchen's layout, style and objects are drawn at reset, so each
  scene is frozen with its own model XML (content-addressed in the store). ``reset(scene)``
  follows RoboCasa's own ``reset_to`` recipe — set the episode metadata, reset, load the
  scene's XML — and then restores the exact snapshot; consecutive rollouts of one scene
  (healthy and the nine faults) skip the reload.
* **Fixture state.** RoboCasa updates fixtures (stove knobs, microwave, faucet) in Python
  after every step; their numeric attributes join the snapshot.
* **A mobile base.** The action is RoboCasa's 12-D PandaOmron action (arm 6, gripper 1,
  base 4, mode 1); proprioception is the 16-D state of the RoboCasa365 datasets the
  checkpoints were trained on: ``base_pos`` (0:3), ``base_quat`` (3:7, xyzw), the
  end-effector in the base frame ``eef_pos`` (7:10) and ``eef_quat`` (10:14), and
  ``gripper_qpos`` (14:16). Base-frame end-effector slices keep the flow route's wrist
  budget (end-effector + base) from counting the base twice.
* **Pinned version.** The suite data pins robocasa 1.0.1 (the paper's App. A); the version
  is checked before anything is built, and without robocasa one error says what to install.

Scenes come from the benchmark ("target") split: the ten target kitchens
(layout, style) = (1, 1) … (10, 10) and the target object instances.
"""

from __future__ import annotations

import importlib.util
import json
import os
from typing import Any

import numpy as np

from mail_robosuite.geometry import quat_xyzw
from mail_robosuite.robosuite_env import PLAIN_TYPES, RobosuiteEnv, check_versions
from mail_robosuite.robosuite_env import Freezer as RobosuiteFreezer
from mail_robosuite.suites import SuiteData

__all__ = ["RoboCasaEnv", "Freezer", "require_robocasa", "robocasa365_state", "ROBOCASA_INSTALL"]

ROBOCASA_INSTALL = (
    "install RoboCasa365 1.0.1 and its kitchen assets: git clone "
    "https://github.com/robocasa/robocasa && pip install -e robocasa && python -m "
    "robocasa.scripts.download_kitchen_assets (RoboCasa pins its own mujoco and numpy; use a "
    "separate virtualenv from the embedded suite's)")

PROPRIO_LAYOUT_MOBILE = {"base_pos": (0, 3), "base_quat": (3, 7), "eef_pos": (7, 10),
                         "eef_quat": (10, 14), "gripper_qpos": (14, 16)}


def _mat_xyzw(q: np.ndarray) -> np.ndarray:
    import mujoco

    m = np.empty(9)
    mujoco.mju_quat2Mat(m, np.array([q[3], q[0], q[1], q[2]], dtype=np.float64))
    return m.reshape(3, 3)


def robocasa365_state(base_pos: np.ndarray, base_mat: np.ndarray,
                      eef_world: np.ndarray) -> np.ndarray:
    """The 16-D RoboCasa365 dataset state from the base pose and the world-frame 9-D proprio
    (eef_pos, eef_quat xyzw, gripper_qpos): base pose, then the end-effector in the base frame."""
    eef_mat = _mat_xyzw(eef_world[3:7])
    return np.concatenate([base_pos, quat_xyzw(base_mat), base_mat.T @ (eef_world[0:3] - base_pos),
                           quat_xyzw(base_mat.T @ eef_mat), eef_world[7:9]])


def require_robocasa(data: SuiteData) -> dict[str, str]:
    """Raise one clear ``RuntimeError`` unless robocasa (at the pinned version) is importable."""
    if importlib.util.find_spec("robocasa") is None:
        raise RuntimeError(f"suite {data.name!r} runs on RoboCasa, which is not installed: "
                           f"{ROBOCASA_INSTALL}")
    try:
        return check_versions(data)
    except RuntimeError as e:
        raise RuntimeError(f"{e}; or {ROBOCASA_INSTALL}") from None


def _jsonable(x: Any) -> Any:
    """RoboCasa's ep_meta with numpy values turned into JSON values."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


class RoboCasaEnv(RobosuiteEnv):
    """One RoboCasa365 task as a MAIL-Bench ``Env`` (see the module docstring)."""

    backend = "robocasa"
    PROPRIO_LAYOUT = PROPRIO_LAYOUT_MOBILE
    PROPRIO_DIM = 16

    class Config(RobosuiteEnv.Config):
        suite: str = "robocasa365-atomic-seen"

    def _require(self) -> dict[str, str]:
        return require_robocasa(self.data)

    def _make_robosuite(self):
        import robocasa  # noqa: F401 — registers the kitchen environments with robosuite
        import robosuite
        from robosuite.controllers import load_composite_controller_config

        kwargs = dict(robots=self.data.robot,
                      controller_configs=load_composite_controller_config(
                          controller=None, robot=self.data.robot),
                      has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False,
                      ignore_done=True, control_freq=self.data.control_hz,
                      horizon=self.task.horizon, seed=self.data.construction_seed,
                      renderer="mujoco", camera_names=list(self.task.cameras),
                      camera_widths=self._size, camera_heights=self._size)
        kwargs.update(self.data.env_kwargs)
        kwargs.update(self.task.kwargs)
        return robosuite.make(self.task.env, **kwargs)

    def _asset_roots(self) -> dict[str, str]:
        import robocasa

        roots = super()._asset_roots()
        roots["${ROBOCASA}"] = os.path.dirname(robocasa.__file__)
        return roots

    def _python_state(self) -> dict[str, Any]:
        objs = super()._python_state()
        for name, fixture in getattr(self.rs, "fixtures", {}).items():
            if any(isinstance(v, PLAIN_TYPES) or isinstance(v, np.ndarray)
                   for v in vars(fixture).values()):
                objs[f"fixture/{name}"] = fixture
        return objs

    def proprio(self) -> np.ndarray:
        return robocasa365_state(*self._base_pose(), super().proprio())

    def freeze_scene(self, split: str, index: int, seed: int):
        fs = super().freeze_scene(split, index, seed)
        episode = dict(fs.episode)
        episode["ep_meta"] = _jsonable(episode.get("ep_meta") or {})
        json.dumps(episode)  # fail here, at build time, if anything is not JSON
        return type(fs)(state=fs.state, model_xml=fs.model_xml, episode=episode)


class Freezer(RobosuiteFreezer):
    """``build_scenes``'s ``freeze`` argument for the RoboCasa suite."""

    env_class = RoboCasaEnv

    def versions(self) -> dict[str, str]:
        return require_robocasa(self.data)
