"""The world-model route of MINT (paper §4.2 "World-model prediction", eq. 7 / eq:wm).

At each query q ≥ q_f the route generates the lost views and an auxiliary wrist view::

    (Î^L_q, Î^R_q, Î^w_q) = G_ψ(M_{q−1}, I^w_{q−1}, a^{(q−1)}, g)

- The rollout memory M holds one multi-view frame per query with its robot state. It is
  initialised at start from the last available observations (the real frames before q_f) and
  then updated with the model's own predictions for the lost views — and with the real frame
  for every view that survives, so the surviving wrist I^w_{q−1} enters each generation.
- History frames are picked from M by ``history_idx`` (Ctrl-World's ``[0, 0, −12, −9, −6,
  −3]``: the first frame twice, then every third entry up to the last; an index beyond the
  memory's length takes its oldest / newest entry, as Ctrl-World's memory padded with copies
  of the first frame does).
- a^{(q−1)}: the actions executed since the previous query, converted to the model's states
  (:mod:`mail_persistworld.conditioning`); g: the instruction, for text-conditioned models.
- A block covers ``num_frames`` frames at ``frame_hz`` from q−1 (frame 0 is the conditioning
  frame itself); the frame served at q is the generated one nearest to the elapsed control
  time — at least frame 1, so the onset query, often only a few steps after q−1, is served
  a prediction and not a copy.

Diagnostics z_{q,k} (checked by the world-model gate, ``mail_gates.world_model``), with D the
normalised disagreement of :func:`mail_sdk.constants.visual_disagreement`, all at the model's
resolution:

- ``wrist_consistency`` d^w = D(Î^w_q, I^w_q) (eq. 10): only when a wrist view survives (the
  route is for third-person loss; served for a lost wrist there is nothing to check it against,
  d^w is not reported, and the gate rejects the route);
- ``visual_change``: mean over the predicted views of D(Î_q, M_{q−1}) — how far the block moved
  the picture from the previous memory frame;
- ``moving``: 1 if the end-effector moved more than ``moving_translation`` / ``moving_rotation``
  between q−1 and q (proprio), else 0;
- ``ood_fraction``: share of conditioning states outside the model's [p01, p99] box;
- ``frame_index``: which frame of the block was served. ``Prediction.generations`` counts
  blocks since start.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, Sequence

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mail_sdk.constants import visual_disagreement
from mail_sdk.protocols import EnvSpec, Prediction
from mail_sdk.types import CameraSpec, Observation, Provenance, Role

from .backend import BackendConfigError, BackendSpec, WorldModelBackend, make_backend
from .conditioning import (PoseState, gripper_closure, integrate_deltas, load_percentile_stats,
                           normalize_bound, ood_fraction, quat_to_matrix)

__all__ = ["PersistWorldPredictor", "TinyWorldModelPredictor"]


def resize(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """uint8 resize; area averaging when shrinking (no aliasing), bilinear when growing."""
    if img.shape[:2] == (height, width):
        return np.ascontiguousarray(img)
    shrink = img.shape[0] > height or img.shape[1] > width
    return cv2.resize(np.ascontiguousarray(img), (width, height),
                      interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


@dataclass
class _Entry:
    """One frame of the rollout memory M: views in slot order, robot state, control step."""

    views: np.ndarray     # (V, H, W, 3) uint8 at model resolution
    pose: PoseState
    step: int


def _real(frame) -> bool:
    return frame is not None and frame.pixels is not None and \
        frame.provenance is Provenance.CAMERA


class PersistWorldPredictor:
    """Adapter of an action-conditioned multi-view world model to the Predictor protocol.

    Args:
        config: backend choice and the adapter's conversion settings.
        backend: an already built backend (tests, notebooks); overrides ``config.backend``.

    Raises:
        BackendUnavailable: the chosen backend cannot run here (says what to install).
        BackendConfigError: the config does not fit the backend (e.g. ``history_idx`` length).
    """

    class Config(BaseModel):
        """Options of the world-model route."""

        model_config = ConfigDict(frozen=True, extra="forbid")

        backend: str = Field("ctrl-world", description="ctrl-world | stand-in | tiny | "
                                                       "package.module:Class")
        backend_config: dict[str, Any] = Field(default_factory=dict)
        views: tuple[str, ...] | None = Field(
            None, description="camera names in the model's view order; default: the "
                              "third-person cameras in env order, then the wrist "
                              "(Ctrl-World: exterior 1, exterior 2, wrist)")
        history_idx: tuple[int, ...] = (0, 0, -12, -9, -6, -3)
        stats_path: str | None = Field(
            None, description="stat.json with state_01 / state_99 overriding the backend's")
        quat_order: Literal["xyzw", "wxyz"] = Field(
            "xyzw", description="component order of the eef_quat slice (robosuite: xyzw)")
        position_scale: float = Field(0.05, gt=0.0, description="m per unit OSC delta")
        rotation_scale: float = Field(0.5, gt=0.0, description="rad per unit OSC delta")
        gripper_max_width: float = Field(0.08, gt=0.0, description="open finger gap, m")
        eef_pos_key: str = "eef_pos"
        eef_quat_key: str = "eef_quat"
        gripper_key: str = "gripper_qpos"
        moving_translation: float = Field(0.005, ge=0.0, description="m per query interval")
        moving_rotation: float = Field(0.02, ge=0.0, description="rad per query interval")

    def __init__(self, config: "PersistWorldPredictor.Config | None" = None, *,
                 backend: WorldModelBackend | None = None) -> None:
        self.config = c = config if config is not None else self.Config()
        self.backend = backend if backend is not None else make_backend(c.backend,
                                                                        c.backend_config)
        spec: BackendSpec = self.backend.spec
        if len(c.history_idx) != spec.num_history:
            raise BackendConfigError(
                f"persistworld: history_idx has {len(c.history_idx)} entries but backend "
                f"{spec.name!r} takes {spec.num_history} history frames")
        if c.stats_path is not None:
            try:
                self.state_low, self.state_high = load_percentile_stats(c.stats_path)
            except ValueError as e:
                raise BackendConfigError(f"persistworld: {e}") from None
        else:
            self.state_low = np.asarray(spec.state_low)
            self.state_high = np.asarray(spec.state_high)
        if self.state_low.shape != (spec.state_dim,):
            raise BackendConfigError(
                f"persistworld: percentile stats have {self.state_low.size} dimensions, "
                f"backend {spec.name!r} states have {spec.state_dim}")
        self.memory: list[_Entry] = []
        self.generations = 0
        self._slots: tuple[CameraSpec | None, ...] = ()
        self._available = np.zeros(0, bool)
        self._lost: tuple[CameraSpec, ...] = ()
        self._env: EnvSpec | None = None

    # -- Predictor protocol -------------------------------------------------------------------
    def start(self, lost: Sequence[CameraSpec], history: Sequence[Observation],
              env: EnvSpec) -> None:
        """Initialise the rollout memory from the real multi-view frames before q_f.

        Raises:
            ValueError: a lost camera is not one of the model's views, no history observation
                has every view, or the proprio layout lacks the end-effector slices.
        """
        c, spec = self.config, self.backend.spec
        slots = self._assign_slots(lost, history, env)
        for key in (c.eef_pos_key, c.eef_quat_key):
            if key not in env.proprio_layout:
                raise ValueError(f"persistworld: the env's proprio_layout has no {key!r} slice "
                                 f"(needed for the action conditioning); layout keys are "
                                 f"{sorted(env.proprio_layout) or '(none)'}")
        self._env, self._slots, self._lost = env, slots, tuple(lost)
        self._available = np.array([s is not None for s in slots])
        self.generations = 0
        reset = getattr(self.backend, "reset", None)
        if callable(reset):  # a stochastic backend restarts its seeds per episode
            reset()
        self.memory = []
        blank = np.zeros((spec.height, spec.width, 3), np.uint8)
        for obs in history:
            frames = [obs.frames.get(s.name) if s is not None else None for s in slots]
            if all(_real(f) for f, s in zip(frames, slots) if s is not None):
                views = np.stack([resize(f.pixels, spec.height, spec.width) if s is not None
                                  else blank for f, s in zip(frames, slots)])
                self._remember(_Entry(views, self._pose(obs.proprio, None), obs.step))
        if not self.memory:
            self._env = None   # not started: predict() must refuse, not half-run
            raise ValueError(
                f"persistworld: no observation before onset has all of the model's views "
                f"{self.slot_names} (history of {len(history)}); the rollout memory is "
                "initialised from real frames")

    @property
    def slot_names(self) -> list[str | None]:
        """Camera in each of the model's view slots (None: absent), after ``start``."""
        return [s.name if s is not None else None for s in self._slots]

    def _assign_slots(self, lost: Sequence[CameraSpec], history: Sequence[Observation],
                      env: EnvSpec) -> tuple[CameraSpec | None, ...]:
        """The model's view slots, filled from the cameras the route is given.

        The route sees only the policy's cameras (the benchmark renders nothing else), so the
        candidates are the env cameras with a real frame in the last observation before q_f
        (all env cameras when there is none). Explicit ``views`` win; else each slot of the
        backend's ``view_roles`` takes the next candidate of its role in env order; else the
        third-person candidates then the wrist.
        """
        c, spec = self.config, self.backend.spec
        by_name = {cam.name: cam for cam in env.cameras}
        last = history[-1] if history else None
        given = [cam for cam in env.cameras
                 if last is None or _real(last.frames.get(cam.name))] or list(env.cameras)
        if c.views is not None:
            unknown = [n for n in c.views if n not in by_name]
            if unknown:
                raise ValueError(f"persistworld: views {unknown} are not cameras of the env "
                                 f"(cameras: {sorted(by_name)})")
            slots: tuple[CameraSpec | None, ...] = tuple(by_name[n] for n in c.views)
        elif spec.view_roles is not None:
            pool = {r: [cam for cam in given if cam.role is r] for r in Role}
            slots = tuple(pool[r].pop(0) if pool[r] else None for r in spec.view_roles)
        else:
            slots = tuple(cam for cam in given if cam.role is Role.THIRD_PERSON) + \
                tuple(cam for cam in given if cam.role is Role.WRIST)
        names = [s.name if s is not None else None for s in slots]
        if spec.num_views is not None and len(slots) != spec.num_views:
            raise ValueError(f"persistworld: backend {spec.name!r} takes {spec.num_views} views, "
                             f"the route has {len(slots)} ({names}); set `views` to the "
                             "cameras in the model's order")
        if None in slots and not spec.absent_views:
            roles = [r.value for r, s in zip(spec.view_roles or (), slots) if s is None]
            raise ValueError(f"persistworld: backend {spec.name!r} needs a camera in every view "
                             f"slot; the route's cameras {[g.name for g in given]} leave "
                             f"{roles} slot(s) empty ({names})")
        missing = [cam.name for cam in lost if cam.name not in names]
        if missing:
            raise ValueError(f"persistworld: lost cameras {missing} are not among the model's "
                             f"views {names}")
        return slots

    def predict(self, observation: Observation, executed: np.ndarray) -> Prediction:
        """Generate one block from M_{q−1} and the executed actions; serve the frame at q."""
        if self._env is None:
            raise RuntimeError("persistworld: predict() called before start()")
        c, spec = self.config, self.backend.spec
        prev = self.memory[-1]
        executed = np.asarray(executed, dtype=np.float64)
        if executed.size == 0:
            executed = np.zeros((0, max(7, self._env.action_dim)))
        # a^{(q−1)} → the block's future states, from the real state at q−1.
        path = integrate_deltas(prev.pose, executed, position_scale=c.position_scale,
                                rotation_scale=c.rotation_scale)
        hz = self._env.control_hz
        future = []
        for j in range(spec.num_frames):
            t = int(round(j * hz / spec.frame_hz))
            future.append(path[min(t, len(path) - 1)].vector())  # hold after the last action
        picked = [self._pick(i) for i in c.history_idx]
        states = np.stack([e.pose.vector() for e in picked] + future)
        ood = ood_fraction(states, self.state_low, self.state_high)
        cond = normalize_bound(states, self.state_low, self.state_high).astype(np.float32)
        history = np.stack([e.views for e in picked])
        text = observation.instruction if spec.text_conditioned else None
        block = np.asarray(self.backend.generate(prev.views, history, cond, text,
                                                 self._available.copy()))
        want = (spec.num_frames, *prev.views.shape)
        if block.shape != want or block.dtype != np.uint8:
            raise ValueError(f"persistworld: backend {spec.name!r} returned {block.dtype} "
                             f"{block.shape}, expected uint8 {want}")
        self.generations += 1
        elapsed = max(0, observation.step - prev.step)
        # Frame 0 of a block is the conditioning frame itself: serve the generated frame
        # nearest the elapsed time (a copy would read as a frozen rollout to the gate).
        j_star = int(np.clip(round(elapsed * spec.frame_hz / hz), min(1, spec.num_frames - 1),
                             spec.num_frames - 1))
        predicted = block[j_star]

        lost = {cam.name for cam in self._lost}
        frames: dict[str, np.ndarray] = {}
        new_views = predicted.copy()
        change, consistency = [], []
        for i, slot in enumerate(self._slots):
            if slot is None:
                new_views[i] = 0   # an absent slot stays blank
                continue
            if slot.name in lost:
                frames[slot.name] = resize(predicted[i], slot.height, slot.width)
                change.append(visual_disagreement(predicted[i], prev.views[i]))
                continue
            f = observation.frames.get(slot.name)
            if f is None or f.pixels is None:
                continue  # neither lost by this route nor delivered: keep the model's view
            real = resize(f.pixels, spec.height, spec.width)
            new_views[i] = real   # a surviving view enters the memory as observed
            if slot.role is Role.WRIST:
                consistency.append(visual_disagreement(predicted[i], real))   # eq. 10
        pose = self._pose(observation.proprio, executed)
        moved = float(np.linalg.norm(pose.pos - prev.pose.pos))
        turned = float(np.arccos(np.clip((np.trace(pose.rot.T @ prev.pose.rot) - 1) / 2, -1, 1)))
        moving = moved > c.moving_translation or turned > c.moving_rotation
        self._remember(_Entry(new_views, pose, observation.step))   # M_q: own predictions

        diagnostics = {
            "visual_change": float(np.mean(change)) if change else 0.0,
            "moving": 1.0 if moving else 0.0,
            "ood_fraction": ood,
            "frame_index": float(j_star),
        }
        if consistency:
            diagnostics["wrist_consistency"] = float(np.mean(consistency))
        return Prediction(frames=frames, diagnostics=diagnostics, generations=self.generations)

    # -- internals ----------------------------------------------------------------------------
    def _pose(self, proprio: np.ndarray, executed: np.ndarray | None) -> PoseState:
        c, layout = self.config, self._env.proprio_layout
        p = np.asarray(proprio, dtype=np.float64)
        lo, hi = layout[c.eef_pos_key]
        pos = p[lo:hi]
        lo, hi = layout[c.eef_quat_key]
        rot = quat_to_matrix(p[lo:hi], c.quat_order)
        if c.gripper_key in layout:
            lo, hi = layout[c.gripper_key]
            grip = gripper_closure(p[lo:hi], c.gripper_max_width)
        elif executed is not None and len(executed):
            grip = float((np.clip(executed[-1, 6], -1, 1) + 1) / 2)
        else:
            grip = self.memory[-1].pose.gripper if self.memory else 0.0
        return PoseState(pos, rot, grip)

    def _pick(self, index: int) -> _Entry:
        n = len(self.memory)
        return self.memory[min(index, n - 1) if index >= 0 else max(n + index, 0)]

    def _remember(self, entry: _Entry) -> None:
        self.memory.append(entry)
        # Keep what history_idx can reach: the first entries and the newest window.
        head = max([i for i in self.config.history_idx if i >= 0], default=-1) + 1
        tail = max([-i for i in self.config.history_idx if i < 0], default=0) + 1
        while len(self.memory) > head + tail:
            del self.memory[head]


class TinyWorldModelPredictor(PersistWorldPredictor):
    """The world-model route on the small CPU world model (:mod:`mail_persistworld.tiny`).

    The same adapter with the ``tiny`` backend (the shipped checkpoint unless
    ``backend_config.checkpoint`` says otherwise) and its single history frame, the previous
    memory entry (``history_idx=(-2,)``).
    """

    class Config(PersistWorldPredictor.Config):
        backend: str = "tiny"
        history_idx: tuple[int, ...] = (-2,)
