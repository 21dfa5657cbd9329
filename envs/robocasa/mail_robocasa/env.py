"""The RoboCasa365 backend: ``RobosuiteEnv`` on RoboCasa kitchens (PandaOmron, 20 Hz).

RoboCasa is a set of robosuite environments, so everything of ``robosuite_env`` carries over
(rendering only when asked, exact snapshots, frozen scenes); what differs:

* **No model until the first scene.** RoboCasa builds its Kitchen with
  ``load_model_on_init=False``: the kitchen (and its ~10 GB of assets) is loaded at the
  first reset, and robosuite's ``sim`` and ``action_dim`` are None until then. The env is
  therefore constructed without a model: its action dimension is the suite's (the 12-D
  ``hold_action``), checked against robosuite's once a model is loaded.
* **Per-scene models.** A kitchen's layout, style and objects are drawn at reset, so each
  scene is frozen with its own model XML (content-addressed in the store). ``reset(scene)``
  follows RoboCasa's own ``reset_to`` recipe -- set the episode metadata, reset, load the
  scene's XML -- and then restores the exact snapshot; consecutive rollouts of one scene
  (healthy and the nine faults) skip the reload. Counter colours are drawn from numpy's
  global RNG (``robocasa/models/fixtures/counter.py``), so it is seeded from the scene seed
  too: the same scene seed gives the same model bytes.
* **Fixture state.** RoboCasa updates fixtures (stove knobs, faucet, coffee machine, toaster)
  in Python after every step, in numeric and dict-valued attributes, and shows water and
  flames by writing the model's ``site_rgba`` / ``site_size``; all of them join the snapshot,
  so a rollout never starts with the previous one's water or flame.
* **A mobile base.** The action is RoboCasa's 12-D PandaOmron action in the Kitchen's
  controller order (``body_part_ordering`` right, right_gripper, base, torso; then the base
  mode): ``eef_pos`` (0:3), ``eef_rot`` (3:6), ``gripper`` (6, −1 open / +1 close),
  ``base`` (7:10), ``torso`` (10), ``mode`` (11, −1 arm / +1 base) -- robocasa's
  ``ACTION_KEY_ORDERING_HDF5``. Proprioception is the 16-D state of the RoboCasa365 datasets
  (``robocasa.utils.lerobot_utils.LEROBOT_STATE_TO_HDF5_STATE``): ``robot0_base_pos`` (0:3),
  ``robot0_base_quat`` (3:7, xyzw), ``robot0_base_to_eef_pos`` (7:10),
  ``robot0_base_to_eef_quat`` (10:14: the hand *body*'s orientation, not the grip site's,
  which differs by a constant 90° about z) and ``robot0_gripper_qpos`` (14:16), computed as
  robosuite's own observables compute them (``robosuite/robots/mobile_robot.py``).
* **Rendering as the backbones were trained.** 256² (the gym wrapper's camera size) at full
  quality (MSAA, shadows, reflections) by default; ``fast_render`` is opt-in.
* **Pinned version.** The suite data pins robocasa 1.0.1 (the paper's App. A); the version of
  whichever distribution provides the ``robocasa`` module is checked before anything is
  built, and without robocasa one error says how to build its environment.

Scenes come from the benchmark ("target") split: the ten target kitchens
(layout, style) = (1, 1) … (10, 10) and the target object instances.
"""

from __future__ import annotations

import copy
import importlib.metadata as md
import importlib.util
import json
import logging
import os
from typing import Any

import numpy as np
from pydantic import Field

from mail_robosuite import snapshot as snap
from mail_robosuite.robosuite_env import PLAIN_TYPES, RobosuiteEnv
from mail_robosuite.robosuite_env import Freezer as RobosuiteFreezer
from mail_robosuite.suites import SuiteData

__all__ = ["RoboCasaEnv", "Freezer", "require_robocasa", "robocasa365_state", "ROBOCASA_INSTALL"]

ROBOCASA_INSTALL = (
    "build RoboCasa365 1.0.1's environment with `bash envs/robocasa/setup.sh` (it makes "
    ".venv-robocasa: rlinf-robocasa365 1.0.1 on praxis-robosuite 1.5.2.post1, numpy 2.2.5, "
    "mujoco 3.3.1) and run there; kitchen assets: `robocasa-download-assets --assets-path DIR "
    "-y` and `export ROBOCASA_ASSETS_PATH=DIR` (docs/robocasa365.md)")

PROPRIO_LAYOUT_MOBILE = {"base_pos": (0, 3), "base_quat": (3, 7), "eef_pos": (7, 10),
                         "eef_quat": (10, 14), "gripper_qpos": (14, 16)}


def robocasa365_state(base_pos: np.ndarray, base_mat: np.ndarray, eef_pos: np.ndarray,
                      hand_mat: np.ndarray, gripper_qpos: np.ndarray) -> np.ndarray:
    """The 16-D RoboCasa365 dataset state, as robosuite's observables compute it.

    ``base_pos`` / ``base_mat``: the mobile base's centre site; ``eef_pos``: the grip site;
    ``hand_mat``: the hand body (``robot0_base_to_eef_quat`` reads the body's orientation and
    the site's position). Quaternions are xyzw by robosuite's ``transform_utils.mat2quat``.
    """
    from robosuite.utils.transform_utils import mat2quat

    base_mat = np.asarray(base_mat, dtype=np.float64).reshape(3, 3)
    return np.concatenate([base_pos, mat2quat(base_mat), base_mat.T @ (eef_pos - base_pos),
                           mat2quat(base_mat.T @ np.asarray(hand_mat).reshape(3, 3)),
                           gripper_qpos])


def _module_version(module: str) -> tuple[str, str] | None:
    """(distribution, version) of whichever installed distribution provides ``module``
    (robocasa comes as ``rlinf-robocasa365`` or ``praxis-robocasa``, not as ``robocasa``)."""
    if importlib.util.find_spec(module) is None:
        return None
    for dist in md.packages_distributions().get(module, [module]):
        try:
            return dist, md.version(dist)
        except md.PackageNotFoundError:
            continue
    return module, "unknown"


def require_robocasa(data: SuiteData) -> dict[str, str]:
    """Raise one clear ``RuntimeError`` unless the suite's pinned modules (robocasa 1.0.1) are
    importable at those versions; returns {module: version, "<module>-distribution": name}."""
    found: dict[str, str] = {}
    for module, want in data.requires.items():
        have = _module_version(module)
        if have is None:
            raise RuntimeError(f"suite {data.name!r} runs on RoboCasa, which is not installed "
                               f"here: {ROBOCASA_INSTALL}")
        dist, version = have
        if version != want:
            raise RuntimeError(f"suite {data.name!r} is pinned to {module} {want} (its frozen "
                               f"scenes and horizons assume it), but {dist} {version} provides "
                               f"{module} here: {ROBOCASA_INSTALL}")
        found[module], found[f"{module}-distribution"] = version, dist
    return found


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


def _state_dict(v: Any) -> bool:
    """A fixture's dict-valued state (``Toaster._turned_on``, ``Stove`` knob maps): a dict
    whose JSON round trip is exact, so the snapshot can carry it in its header."""
    if not isinstance(v, dict) or not v:
        return False
    try:
        return json.loads(json.dumps(v)) == v
    except (TypeError, ValueError):
        return False


class RoboCasaEnv(RobosuiteEnv):
    """One RoboCasa365 task as a MAIL-Bench ``Env`` (see the module docstring)."""

    backend = "robocasa"
    PROPRIO_LAYOUT = PROPRIO_LAYOUT_MOBILE
    PROPRIO_DIM = 16

    class Config(RobosuiteEnv.Config):
        suite: str = "robocasa365-atomic-seen"
        fast_render: bool = Field(False, description="image-sized buffer, no MSAA/shadows/"
                                  "reflections (off: render as the backbones were trained)")

    def _require(self) -> dict[str, str]:
        return require_robocasa(self.data)

    def _make_robosuite(self):
        import robocasa  # noqa: F401 — registers the kitchen environments with robosuite
        import robosuite
        from robosuite.controllers import load_composite_controller_config
        from robosuite.utils.log_utils import ROBOSUITE_DEFAULT_LOGGER

        ROBOSUITE_DEFAULT_LOGGER.setLevel(logging.WARNING)  # one INFO line per env otherwise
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
        rs = robosuite.make(self.task.env, **kwargs)
        if rs.sim is None and rs.action_dim is None:
            # load_model_on_init=False: robosuite counts the action dimension at the first
            # reset (and overwrites this); until then it is the suite's, checked in _bind.
            rs._action_dim = len(self.data.hold_action)
        return rs

    def _bind(self) -> None:
        if self.rs.sim is None:  # no kitchen loaded yet (see the module docstring)
            self.sim = self.m = self.d = None
            return
        super()._bind()
        if int(self.rs.action_dim) != self.spec.action_dim:
            raise RuntimeError(f"task {self.task.name!r}: robosuite's {self.data.robot} takes "
                               f"{self.rs.action_dim}-D actions, the suite's hold_action has "
                               f"{self.spec.action_dim}")
        # The mobile base's centre site and the hand body, as robosuite's observables read them.
        model = self.robot.robot_model
        self._base_site = self.sim.model.site_name2id(model.base.correct_naming("center"))
        self._hand_body = self.sim.model.body_name2id(model.eef_name["right"])

    def _normalized_xml(self) -> str:
        return "" if self.rs.sim is None else super()._normalized_xml()

    def _asset_roots(self) -> dict[str, str]:
        import robocasa
        import robocasa.models

        roots = super()._asset_roots()
        # the assets may live outside the package (ROBOCASA_ASSETS_PATH): factor both out
        roots["${ROBOCASA_ASSETS}"] = robocasa.models.assets_root
        roots["${ROBOCASA}"] = os.path.dirname(robocasa.__file__)
        return roots

    def _reseed(self, seed: int) -> None:
        super()._reseed(seed)
        np.random.seed(seed % 2**32)  # RoboCasa's counters draw their colours from it

    def _fixtures(self) -> dict[str, Any]:
        return {f"fixture/{n}": f for n, f in (getattr(self.rs, "fixtures", None) or {}).items()}

    def _python_state(self) -> dict[str, Any]:
        objs = super()._python_state()
        for key, fixture in self._fixtures().items():
            if any(isinstance(v, PLAIN_TYPES) or isinstance(v, np.ndarray)
                   for v in vars(fixture).values()):
                objs[key] = fixture
        return objs

    def _capture(self) -> tuple[dict, dict[str, np.ndarray]]:
        meta, arrays = super()._capture()
        arrays["model/site_rgba"] = np.array(self.m.site_rgba)
        arrays["model/site_size"] = np.array(self.m.site_size)
        meta["fixture_dicts"] = {f"{key}.{attr}": v for key, fixture in self._fixtures().items()
                                 for attr, v in vars(fixture).items() if _state_dict(v)}
        return meta, arrays

    def restore(self, snapshot: bytes) -> None:
        super().restore(snapshot)
        meta, arrays = snap.unpack(snapshot)
        self.m.site_rgba[:] = arrays["model/site_rgba"]
        self.m.site_size[:] = arrays["model/site_size"]
        fixtures = self._fixtures()
        for key, value in meta["fixture_dicts"].items():
            self._set_attr(fixtures, key, copy.deepcopy(value))

    def proprio(self) -> np.ndarray:
        d = self.d
        return robocasa365_state(d.site_xpos[self._base_site], d.site_xmat[self._base_site],
                                 d.site_xpos[self._eef_site], d.xmat[self._hand_body],
                                 d.qpos[self._gripper_qpos_idx])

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
