"""``RobosuiteEnv``: the MAIL-Bench ``Env`` on real MuJoCo through robosuite, rendered on the CPU.

What this adds to a plain ``robosuite.make`` env, and why:

* **Rendering only when asked.** robosuite is built without a render context and without
  camera observables; ``render(cameras)`` renders exactly the cameras asked for (upright),
  through this env's own GL context (``rendering.py``). ``step`` renders nothing, so an
  interrupted camera costs nothing and is never rendered.
* **Observations are a function of the state.** robosuite's observables (timers, caches,
  corrupters) are disabled; proprioception is read from the simulator, and every step ends
  with ``mj_forward`` so positions, contacts and images all match the integration state
  (it changes nothing in the dynamics: measured bit-identical with and without).
* **Exact snapshot / restore.** A snapshot holds MuJoCo's integration state
  (``mj_getState(mjSTATE_INTEGRATION)``: time, qpos, qvel, act, ctrl, applied forces, mocap,
  warm start), the model's body poses (robosuite places fixed objects such as the door by
  editing the model), every numeric attribute of every part controller (the OSC nullspace
  target ``initial_joint``, goals, gains) and of the composite controller, each gripper's
  rate-limited ``current_action``, the step counters and the env RNG. Which controller
  arrays are one and the same object is recorded too (a fresh OSC's ``initial_joint`` *is*
  its ``joint_pos`` until the first update), and ``restore`` rebuilds exactly that sharing,
  then marks the controllers for a fresh kinematics update (robosuite's ``new_update``), so
  a restored env — in this process or a fresh one — continues bit-identically
  (``tests/sim/test_snapshot.py``).
* **Frozen scenes.** ``reset(scene)`` is an in-place restore of the scene's settled state
  from the hash-checked store (< 1 ms); the model is built once per env and its XML hash is
  checked against the store's at construction.

Action: 7-D OSC_POSE delta in the robot base frame (scaled by 0.05 m / 0.5 rad) + gripper
(−1 open, +1 close), each in [−1, 1]. Proprio (9-D): ``eef_pos`` (0:3, world, m),
``eef_quat`` (3:7, x y z w, of the grip site, matching ``eef_pos``), ``gripper_qpos`` (7:9).
"""

from __future__ import annotations

import gc
import hashlib
import importlib.metadata as md
import logging
import os
from typing import Any, Sequence

import numpy as np
from pydantic import Field

from mail_sdk.protocols import EnvSpec, Scene
from mail_sdk.types import CameraSpec, FrozenModel

from . import snapshot as snap
from .geometry import quat_xyzw, rot_z
from .physics import lean_substeps
from .rendering import OffscreenRenderer
from .scenes import FrozenScene, SceneError, SceneStore
from .suites import SuiteData, TaskData, UnknownNameError, load_suite_data, unknown_name

__all__ = ["RobosuiteEnv", "Freezer", "check_versions", "PROPRIO_LAYOUT", "HOLD_ACTION"]

PROPRIO_LAYOUT = {"eef_pos": (0, 3), "eef_quat": (3, 7), "gripper_qpos": (7, 9)}
HOLD_ACTION = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float64)
"""Used while settling: keep the pose, open the gripper."""

PLAIN_TYPES = (bool, int, float, np.bool_, np.integer, np.floating)


def check_versions(data: SuiteData) -> dict[str, str]:
    """Raise ``RuntimeError`` unless the suite's pinned packages are installed at those versions."""
    found = {}
    for pkg, want in data.requires.items():
        try:
            have = md.version(pkg)
        except md.PackageNotFoundError:
            raise RuntimeError(f"suite {data.name!r} needs {pkg}=={want}, which is not "
                               f"installed: pip install '{pkg}=={want}'") from None
        if have != want:
            raise RuntimeError(f"suite {data.name!r} is pinned to {pkg}=={want} (its frozen "
                               f"scenes and horizons assume it), but {pkg} {have} is installed: "
                               f"pip install '{pkg}=={want}'")
        found[pkg] = have
    return found


class RobosuiteEnv:
    """One task of a robosuite-backed suite as a MAIL-Bench ``Env`` (see the module docstring).

    Build it through a suite (``make_suite("embedded").make_env("Lift")``) or the registered
    backend (``make_env("robosuite", suite="embedded", task="Lift")``).
    """

    backend = "robosuite"
    PROPRIO_LAYOUT = PROPRIO_LAYOUT
    PROPRIO_DIM = 9

    class Config(FrozenModel):
        suite: str = Field("embedded", description="suite whose data defines the task")
        task: str
        fast_render: bool = Field(True, description="image-sized buffer, no MSAA/shadows/"
                                  "reflections")
        image_size: int | None = Field(None, gt=0, description="camera side; default: the "
                                       "suite's")
        scenes_dir: str | None = Field(None, description="directory holding suites' scene "
                                       "stores (default: SceneStore.default_root)")

    def __init__(self, config: "RobosuiteEnv.Config | None" = None, /, *,
                 suite_data: SuiteData | None = None, store: SceneStore | None = None,
                 building: bool = False, **kwargs: Any):
        cfg = config or self.Config(**kwargs)
        self.config = cfg
        self.data = suite_data or load_suite_data(cfg.suite)
        if self.data.backend != self.backend:
            raise ValueError(f"suite {self.data.name!r} runs on the {self.data.backend!r} env "
                             f"backend, not {self.backend!r}: use make_suite("
                             f"{self.data.name!r}).make_env(task)")
        self.task: TaskData = self.data.task(cfg.task)
        self.versions = self._require()
        self.store = None if building else (store or SceneStore.open(self.data, cfg.scenes_dir))
        self._size = cfg.image_size or self.data.image_size
        self._renderer: OffscreenRenderer | None = None
        self._step = 0
        self.scene: Scene | None = None
        self.rs = self._make_robosuite()
        self.spec = EnvSpec(
            cameras=tuple(CameraSpec(name=n, role=r, height=self._size, width=self._size)
                          for n, r in self.task.cameras.items()),
            action_dim=int(self.rs.action_dim), proprio_dim=self.PROPRIO_DIM,
            proprio_layout=dict(self.PROPRIO_LAYOUT), control_hz=self.data.control_hz)
        self._bind()
        # named parts on offer (NamedProprio): the layout's, and the arm's joints where a model
        # is bound at construction (a RoboCasa kitchen loads its model at the first reset)
        joints = ({"joint_pos": len(self._joint_qpos_idx), "joint_vel": len(self._joint_qvel_idx)}
                  if hasattr(self, "_joint_qpos_idx") else {})
        self.spec = self.spec.model_copy(update={"proprio_parts": {
            **{k: b - a for k, (a, b) in self.PROPRIO_LAYOUT.items()}, **joints}})
        self.model_xml = self._normalized_xml()
        self.model_sha256 = hashlib.sha256(self.model_xml.encode()).hexdigest()
        if self.store is not None and self.store.exists() and not self.data.per_scene_model:
            self._check_model_against_store()

    # -- construction --------------------------------------------------------------------
    def _require(self) -> dict[str, str]:
        return check_versions(self.data)

    def _make_robosuite(self):
        import robosuite
        from robosuite.utils.log_utils import ROBOSUITE_DEFAULT_LOGGER

        ROBOSUITE_DEFAULT_LOGGER.setLevel(logging.WARNING)  # one INFO line per env otherwise
        kwargs = dict(robots=self.data.robot, has_renderer=False, has_offscreen_renderer=False,
                      use_camera_obs=False, use_object_obs=False, hard_reset=False,
                      ignore_done=True, control_freq=self.data.control_hz,
                      horizon=self.task.horizon, seed=self.data.construction_seed,
                      renderer="mujoco")
        kwargs.update(self.data.env_kwargs)
        kwargs.update(self.task.kwargs)
        if self.task.env not in robosuite.ALL_ENVIRONMENTS:
            raise UnknownNameError(unknown_name("robosuite environment", self.task.env,
                                                sorted(robosuite.ALL_ENVIRONMENTS),
                                                f"task {self.task.name!r}"))
        rs = robosuite.make(self.task.env, **kwargs)
        self._apply_placement(rs)
        return rs

    def _samplers(self, rs) -> dict[str, Any]:
        out, todo = {}, [rs.placement_initializer] if getattr(rs, "placement_initializer",
                                                                None) else []
        while todo:
            s = todo.pop()
            out[s.name] = s
            todo.extend(getattr(s, "samplers", {}).values())
        return out

    def _apply_placement(self, rs) -> None:
        samplers = self._samplers(rs)
        for name, rng in self.task.placement.items():
            if name not in samplers:
                raise UnknownNameError(unknown_name("placement sampler", name, sorted(samplers),
                                                    f"task {self.task.name!r}"))
            s = samplers[name]
            if rng.x_range is not None:
                s.x_range = list(rng.x_range)
            if rng.y_range is not None:
                s.y_range = list(rng.y_range)
            if rng.rotation is not None:
                s.rotation = None if rng.rotation == "any" else rng.rotation

    def _bind(self) -> None:
        """(Re)bind handles into the current sim; called after any model (re)load."""
        import mujoco

        rs = self.rs
        for obs in rs._observables.values():
            obs.set_enabled(False)
        # robosuite hides its debug sites in reset(), not in the constructor: hide them here
        # so a freshly built env renders exactly what the env that froze the scene rendered.
        rs.visualize(vis_settings={vis: False for vis in rs._visualizations})
        self.sim = rs.sim
        self.m = rs.sim.model._model
        self.d = rs.sim.data._data
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._state_size = mujoco.mj_stateSize(self.m, self._state_spec)
        self._n_substeps = int(round(rs.control_timestep / rs.model_timestep))
        lean = lean_substeps(rs)
        self._lean, self.physics = (None, f"stock ({lean})") if isinstance(lean, str) else \
            (lean, "lean")
        robot = rs.robots[0]
        self.robot = robot
        self._eef_site = robot.eef_site_id["right"]
        self._gripper_qpos_idx = list(robot._ref_gripper_joint_pos_indexes["right"])
        # the arm's joints, as robosuite's robot0_joint_pos / robot0_joint_vel observables read
        self._joint_qpos_idx = list(robot._ref_joint_pos_indexes)
        self._joint_qvel_idx = list(robot._ref_joint_vel_indexes)
        self._bind_cameras()
        for key, item in self.task.privileged.items():
            lookup = {"body": rs.sim.model.body_names, "site": rs.sim.model.site_names,
                      "joint": rs.sim.model.joint_names}[item.kind]
            if item.element not in lookup:
                raise UnknownNameError(unknown_name(item.kind, item.element, sorted(
                    n for n in lookup if n), f"privileged item {key!r} of task "
                    f"{self.task.name!r}"))

    def _bind_cameras(self) -> None:
        """The task's cameras in the current model (one error naming any that is not)."""
        model = self.rs.sim.model
        missing = [c for c in self.task.cameras if c not in set(model.camera_names)]
        if missing:
            raise UnknownNameError(
                f"task {self.task.name!r}: camera(s) {missing} not in the model; valid "
                f"cameras: {', '.join(model.camera_names)}")
        self._camera_ids = {c: model.camera_name2id(c) for c in self.task.cameras}

    def _asset_roots(self) -> dict[str, str]:
        import robosuite

        return {"${ROBOSUITE}": os.path.dirname(robosuite.__file__)}

    def _normalized_xml(self) -> str:
        """The compiled model's MJCF with install paths factored out (portable, hashable)."""
        xml = self.rs.edit_model_xml(self.rs.model.get_xml())
        for token, path in self._asset_roots().items():
            xml = xml.replace(path, token)
        return xml

    def _denormalize(self, xml: str) -> str:
        for token, path in self._asset_roots().items():
            xml = xml.replace(token, path)
        return xml

    def _check_model_against_store(self) -> None:
        want = self.store.task_model_sha256(self.task.name)
        if want and want != {self.model_sha256}:
            raise SceneError(
                f"{self.store.root}: the frozen scenes of task {self.task.name!r} were built "
                f"on model {sorted(want)[0][:16]}, but this robosuite builds "
                f"{self.model_sha256[:16]} (robosuite {self.versions.get('robosuite')}); "
                f"rebuild with `mail scenes build {self.data.name} --force`")

    # -- Env protocol --------------------------------------------------------------------
    def reset(self, scene: Scene) -> None:
        """Restore the scene's frozen settled state (in place, byte-identical every time)."""
        if scene.task != self.task.name or scene.suite != self.data.name:
            raise ValueError(f"scene {scene.suite}/{scene.key} cannot be reset in the env of "
                             f"{self.data.name}/{self.task.name}")
        if self.store is None:
            raise SceneError("this env was built without a scene store (building mode)")
        self.restore(self.store.state(scene))
        self.scene = scene
        self._episode = self.store.episode(scene)

    def instruction(self) -> str:
        """The current scene's language instruction (RoboCasa's per-episode ``lang``), else
        the task's."""
        lang = (getattr(self, "_episode", None) or {}).get("ep_meta", {}).get("lang")
        return lang or self.task.instruction

    def step(self, action: np.ndarray) -> None:
        """Advance one control step (``1 / control_hz`` s of physics) under ``action``."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.spec.action_dim,) or not np.all(np.isfinite(a)):
            raise ValueError(f"{self.task.name} step {self._step}: action must be a finite "
                             f"vector of shape ({self.spec.action_dim},), got shape {a.shape}"
                             + ("" if a.shape != (self.spec.action_dim,) else f": {a}"))
        self._physics_step(a)

    def _physics_step(self, a: np.ndarray) -> None:
        # robosuite's MujocoEnv.step minus observables and viewer (lite physics). Its
        # _post_action stays: RoboCasa updates fixture states (stove on, ...) there, on the
        # same not-yet-forwarded data as in robosuite's own step.
        # Lean substeps (physics.py): robosuite's own control at the policy step, then the
        # same float operations without the work that cannot change within a control step.
        rs, sim, lean = self.rs, self.sim, self._lean
        rs.timestep += 1
        sim.step1()
        rs._pre_action(a, policy_step=True)
        sim.step2()
        if lean is not None:
            lean.begin()
        for i in range(1, self._n_substeps):
            sim.step1()
            if lean is None:
                rs._pre_action(a, policy_step=False)
            else:
                lean.control(last=i == self._n_substeps - 1)
            sim.step2()
        rs.cur_time += rs.control_timestep
        rs._post_action(a)
        self._step += 1
        sim.forward()

    @property
    def steps(self) -> int:
        """Control steps since the scene's settled state."""
        return self._step

    def proprio(self) -> np.ndarray:
        d = self.d
        return np.concatenate([d.site_xpos[self._eef_site],
                               quat_xyzw(d.site_xmat[self._eef_site]),
                               d.qpos[self._gripper_qpos_idx]])

    def proprio_of(self, parts: Sequence[str]) -> np.ndarray:
        """Named parts (``spec.proprio_parts``) concatenated in order: the layout's slices of
        ``proprio()`` and the arm's ``joint_pos`` / ``joint_vel`` (NamedProprio)."""
        d, layout, base, out = self.d, self.PROPRIO_LAYOUT, None, []
        for p in parts:
            if p in layout:
                base = self.proprio() if base is None else base
                out.append(base[slice(*layout[p])])
            elif p not in self.spec.proprio_parts:
                raise KeyError(f"proprio part {p!r} is not offered; parts: "
                               f"{', '.join(self.spec.proprio_parts)}")
            elif p == "joint_pos":
                out.append(d.qpos[self._joint_qpos_idx])
            else:
                out.append(d.qvel[self._joint_qvel_idx])
        return np.concatenate(out) if out else np.zeros(0)

    def _base_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The arm controller's base frame (OSC deltas are expressed in it; moves with a
        mobile base)."""
        pos, mat = self.robot.composite_controller.get_controller_base_pose("right")
        return np.array(pos), np.array(mat).reshape(3, 3)

    def render(self, cameras: Sequence[str]) -> dict[str, np.ndarray]:
        """Render exactly ``cameras`` (upright uint8 H×W×3); nothing else is rendered."""
        if isinstance(cameras, str):
            cameras = [cameras]
        specs = {c.name: c for c in self.spec.cameras}
        for name in cameras:
            if name not in specs:
                raise UnknownNameError(unknown_name("camera", name, list(specs),
                                                    f"task {self.task.name!r}"))
        if not cameras:
            return {}
        if self._renderer is None:
            w = max(c.width for c in self.spec.cameras)
            h = max(c.height for c in self.spec.cameras)
            self._renderer = OffscreenRenderer(self.m, w, h, fast=self.config.fast_render)
        return {n: self._renderer.render(self.d, self._camera_ids[n], specs[n].width,
                                         specs[n].height) for n in dict.fromkeys(cameras)}

    @property
    def render_calls(self) -> int:
        """Camera renders so far (0 until the first ``render``)."""
        return 0 if self._renderer is None else self._renderer.calls

    def success(self) -> bool:
        return bool(self.rs._check_success())

    # -- exact state ---------------------------------------------------------------------
    def _python_state(self) -> dict[str, Any]:
        """Every object whose numeric attributes the control loop reads between steps."""
        objs: dict[str, Any] = {}
        cc = self.robot.composite_controller
        objs["composite"] = cc
        for part, ctrl in cc.part_controllers.items():
            objs[f"ctrl/{part}"] = ctrl
        for arm, gripper in self.robot.gripper.items():
            if gripper is not None:
                objs[f"gripper/{arm}"] = gripper
        return objs

    def _capture(self) -> tuple[dict, dict[str, np.ndarray]]:
        import mujoco

        arrays: dict[str, np.ndarray] = {}
        scalars: dict[str, Any] = {}
        nones: list[str] = []
        state = np.empty(self._state_size)
        mujoco.mj_getState(self.m, self.d, state, self._state_spec)
        arrays["mj/integration"] = state
        arrays["model/body_pos"] = np.array(self.m.body_pos)
        arrays["model/body_quat"] = np.array(self.m.body_quat)
        aliases: dict[str, str] = {}
        first: dict[int, str] = {}
        for prefix, obj in self._python_state().items():
            for attr, v in vars(obj).items():
                key = f"{prefix}.{attr}"
                if isinstance(v, np.ndarray) and v.dtype.kind in "fiub":
                    # Controllers alias arrays (a fresh OSC's initial_joint *is* joint_pos);
                    # record who shares with whom so restore rebuilds the same structure.
                    if id(v) in first:
                        aliases[key] = first[id(v)]
                    else:
                        first[id(v)] = key
                        arrays[key] = v
                elif isinstance(v, PLAIN_TYPES):
                    scalars[key] = v.item() if isinstance(v, np.generic) else v
                elif v is None:
                    nones.append(key)
        rs = self.rs
        meta = {"backend": self.backend, "suite": self.data.name, "task": self.task.name,
                "model_sha256": self.model_sha256, "step": self._step,
                "timestep": int(rs.timestep), "cur_time": float(rs.cur_time),
                "rng": rs.rng.bit_generator.state, "scalars": scalars, "none": sorted(nones),
                "aliases": aliases,
                "scene": None if self.scene is None else self.scene.model_dump(mode="json")}
        return meta, arrays

    def snapshot(self) -> bytes:
        """The complete state as deterministic bytes (same state ⇒ same bytes)."""
        meta, arrays = self._capture()
        return snap.pack(meta, arrays)

    def state_digest(self) -> str:
        """16 hex digits of the snapshot's hash, without the scene identity."""
        meta, arrays = self._capture()
        meta["scene"] = None
        return hashlib.sha256(snap.pack(meta, arrays)).hexdigest()[:16]

    def restore(self, snapshot: bytes) -> None:
        """Set the complete state from ``snapshot`` (of this task's model), in place."""
        import mujoco

        meta, arrays = snap.unpack(snapshot)
        if (meta.get("backend"), meta.get("suite"), meta.get("task")) != \
                (self.backend, self.data.name, self.task.name):
            raise snap.SnapshotError(
                f"snapshot of {meta.get('backend')}/{meta.get('suite')}/{meta.get('task')} "
                f"cannot be restored into {self.backend}/{self.data.name}/{self.task.name}")
        self._ensure_model(meta)
        state = arrays["mj/integration"]
        if state.shape != (self._state_size,):
            raise snap.SnapshotError(f"snapshot state has {state.shape[0]} values, this model "
                                     f"needs {self._state_size}")
        mujoco.mj_setState(self.m, self.d, np.array(state), self._state_spec)
        self.m.body_pos[:] = arrays["model/body_pos"]
        self.m.body_quat[:] = arrays["model/body_quat"]
        objs = self._python_state()
        restored: dict[str, np.ndarray] = {}
        for key, v in arrays.items():
            if "." in key:
                restored[key] = self._set_attr(objs, key, np.array(v))
        for key, source in meta.get("aliases", {}).items():
            self._set_attr(objs, key, restored[source])
        for key, v in meta["scalars"].items():
            self._set_attr(objs, key, v)
        for key in meta["none"]:
            self._set_attr(objs, key, None)
        for ctrl in self.robot.composite_controller.part_controllers.values():
            ctrl.new_update = True  # next update() re-reads kinematics from the restored sim
        rs = self.rs
        rs.timestep, rs.cur_time = meta["timestep"], meta["cur_time"]
        rs.rng.bit_generator.state = meta["rng"]
        self._step = meta["step"]
        self.scene = Scene.model_validate(meta["scene"]) if meta.get("scene") else None
        mujoco.mj_forward(self.m, self.d)

    @staticmethod
    def _set_attr(objs: dict[str, Any], key: str, value: Any) -> Any:
        prefix, attr = key.rsplit(".", 1)
        obj = objs.get(prefix)
        if obj is None:
            raise snap.SnapshotError(f"snapshot holds state of {prefix!r}, which this env's "
                                     "robot does not have")
        setattr(obj, attr, value)
        return value

    def _ensure_model(self, meta: dict) -> None:
        """Make the snapshot's model the loaded one (per-scene models), or refuse."""
        want = meta.get("model_sha256")
        if want == self.model_sha256:
            return
        if self.data.per_scene_model and self.store is not None and meta.get("scene"):
            self._load_scene_model(Scene.model_validate(meta["scene"]))
            if self.model_sha256 == want:
                return
        raise snap.SnapshotError(
            f"snapshot was taken on model {str(want)[:16]}, this env runs model "
            f"{self.model_sha256[:16]} (task {self.task.name})")

    def _reseed(self, seed: int) -> None:
        gen = np.random.default_rng(seed)
        self.rs.rng = gen
        for s in self._samplers(self.rs).values():
            s.rng = gen

    def _load_scene_model(self, scene: Scene) -> None:
        """Load a scene's own model: RoboCasa's reset_to recipe (ep_meta, reset, XML)."""
        rs = self.rs
        xml = self.store.model_xml(scene)
        self._reseed(scene.seed)  # the Python-side objects regenerate as at freeze time
        if hasattr(rs, "set_ep_meta"):
            rs.set_ep_meta(self.store.episode(scene).get("ep_meta") or {})
        rs.hard_reset = True
        rs.reset()
        rs.reset_from_xml_string(self._denormalize(xml))
        rs.sim.reset()
        self._model_changed(xml)

    def _model_changed(self, xml: str) -> None:
        if self._renderer is not None:  # the GL context holds the old model's assets
            self._renderer.close()
            self._renderer = None
        self._bind()
        self.model_xml = xml
        self.model_sha256 = hashlib.sha256(xml.encode()).hexdigest()
        gc.collect()  # a reloaded sim leaves ~1 GB to collect (measured-facts.md)

    # -- ground truth (scripted experts only) --------------------------------------------
    def privileged(self) -> dict[str, Any]:
        """Simulator ground truth for the scripted experts; a policy under test never sees it.

        Keys: ``eef_pos``, ``eef_mat``, ``eef_quat`` (xyzw), ``gripper_qpos``, ``base_pos``,
        ``base_mat``, ``step``; per item of the task's ``privileged`` data: ``<key>_pos`` /
        ``<key>_mat`` / ``<key>_quat`` (bodies), ``<key>_pos`` (sites), ``<key>_qpos`` /
        ``<key>_anchor`` / ``<key>_axis`` (joints); and ``placements``: for each placed body,
        its pose and the nominal pose at the centre of its placement range.
        """
        d, sm = self.d, self.sim.model
        eef_mat = np.array(d.site_xmat[self._eef_site]).reshape(3, 3)
        base_pos, base_mat = self._base_pose()
        out: dict[str, Any] = {
            "eef_pos": np.array(d.site_xpos[self._eef_site]), "eef_mat": eef_mat,
            "eef_quat": quat_xyzw(eef_mat),
            "gripper_qpos": np.array(d.qpos[self._gripper_qpos_idx]),
            "base_pos": base_pos, "base_mat": base_mat, "step": self._step}
        placed_bodies: set[str] = set()
        for key, item in self.task.privileged.items():
            if item.kind == "body":
                i = sm.body_name2id(item.body)
                mat = np.array(d.xmat[i]).reshape(3, 3)
                out[f"{key}_pos"], out[f"{key}_mat"] = np.array(d.xpos[i]), mat
                out[f"{key}_quat"] = quat_xyzw(mat)
            elif item.kind == "site":
                out[f"{key}_pos"] = np.array(d.site_xpos[sm.site_name2id(item.site)])
            else:
                j = sm.joint_name2id(item.joint)
                out[f"{key}_qpos"] = float(d.qpos[sm.get_joint_qpos_addr(item.joint)])
                out[f"{key}_anchor"] = np.array(d.xanchor[j])
                out[f"{key}_axis"] = np.array(d.xaxis[j])
            placed_bodies.add(item.placed or item.body or "")
        out["placements"] = {b: p for b in sorted(placed_bodies - {""})
                             if (p := self._placement(b)) is not None}
        return out

    def _placement(self, body: str) -> dict[str, np.ndarray] | None:
        """True pose of a sampler-placed body and its nominal pose (centre of the range)."""
        for s in self._samplers(self.rs).values():
            if not hasattr(s, "x_range"):  # a composite sampler: its children place
                continue
            for obj in s.mujoco_objects:
                if obj.root_body != body:
                    continue
                i = self.sim.model.body_name2id(body)
                pos = np.array(self.d.xpos[i])
                mat = np.array(self.d.xmat[i]).reshape(3, 3)
                init = np.eye(3)
                if hasattr(obj, "init_quat"):
                    import mujoco

                    init = np.empty(9)
                    mujoco.mju_quat2Mat(init, np.asarray(obj.init_quat, dtype=np.float64))
                    init = init.reshape(3, 3)
                rel = mat @ init.T  # ≈ the sampled yaw rotation
                yaw = float(np.arctan2(rel[1, 0], rel[0, 0]))
                rot = s.rotation
                nominal_yaw = 0.0 if rot is None else float(np.mean(rot)) if \
                    np.ndim(rot) else float(rot)
                ref = np.asarray(s.reference_pos, dtype=np.float64)
                centre = ref[:2] + [np.mean(s.x_range), np.mean(s.y_range)]
                return {"pos": pos, "mat": mat,
                        "nominal_pos": np.array([centre[0], centre[1], pos[2]]),
                        "nominal_mat": rot_z(nominal_yaw - yaw) @ mat}
        return None

    # -- building frozen scenes ----------------------------------------------------------
    def freeze_scene(self, split: str, index: int, seed: int) -> FrozenScene:
        """Sample the scene of ``seed``, settle it, and return its frozen state.

        Every source of randomness is re-seeded from ``seed`` first and the simulator data is
        fully reset, so the result never depends on what this env did before.
        """
        rs = self.rs
        self._reseed(seed)
        rs.deterministic_reset = False
        rs.hard_reset = self.data.per_scene_model  # a new model per scene, or placement only
        rs.reset()
        if self.data.per_scene_model:
            self._model_changed(self._normalized_xml())
        self._bind()  # PickPlace/NutAssembly re-enable their object observables on reset
        self.scene = None
        self._step = 0
        hold = np.asarray(self.data.hold_action or HOLD_ACTION, dtype=np.float64)
        for _ in range(self.data.settle_steps):
            self._physics_step(hold)
        rs.timestep, rs.cur_time, self._step = 0, 0.0, 0
        self.scene = Scene(suite=self.data.name, task=self.task.name, index=index,
                           split=split, seed=seed)
        state = self.snapshot()
        priv = self.privileged()
        objects = {k: [round(float(x), 6) for x in priv[f"{k}_pos"]]
                   for k in self.task.privileged if f"{k}_pos" in priv}
        episode = {"task": self.task.name, "split": split, "index": index, "seed": seed,
                   "settle_steps": self.data.settle_steps, "objects": objects,
                   "ep_meta": rs.get_ep_meta()}
        return FrozenScene(state=state, model_xml=self.model_xml, episode=episode)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if getattr(self, "rs", None) is not None:
            self.rs.close()
            self.rs = None
        gc.collect()  # robosuite's sim holds ~1 GB until collected (measured-facts.md)

    def __enter__(self) -> "RobosuiteEnv":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Freezer:
    """``build_scenes``'s ``freeze`` argument: one env per task, closed before the next."""

    env_class = RobosuiteEnv

    def __init__(self, data: SuiteData):
        self.data = data
        self.env: RobosuiteEnv | None = None

    def __call__(self, task: str):
        self.close()
        self.env = self.env_class(self.env_class.Config(suite=self.data.name, task=task),
                                  suite_data=self.data, building=True)
        return self.env.freeze_scene

    def versions(self) -> dict[str, str]:
        return check_versions(self.data)

    def close(self) -> None:
        if self.env is not None:
            self.env.close()
            self.env = None
