"""The toy video model as a MAIL SDK ``Predictor``: the world-model route (Tutorial 2).

The contract (``mail_sdk.protocols.Predictor``) has two calls, and it only ever receives what a
real robot's runtime would have:

* ``start(lost, history, env)`` at the interruption query q_f: the cameras that stopped, the
  observations delivered before (real frames only) and the env's spec (camera roles, proprio
  layout, control rate). Here: initialise the rollout memory M from the last real frame of
  every view (eq. 7, eq:wm).
* ``predict(observation, executed)`` at every query q ≥ q_f: the current observation (lost
  cameras missing, surviving cameras real) and the actions executed since the previous query,
  a^{(q−1)}. Return a ``Prediction``: a frame for each lost camera, the route's diagnostics
  z_{q,k} and the number of generated blocks.

The diagnostics are named as the built-in ``world-model`` gate reads them (Table 5), with D
the normalised visual disagreement of ``mail_sdk.constants.visual_disagreement``:
``wrist_consistency`` d^w = D(Î^w_q, I^w_q) (eq. 10) from an auxiliary prediction of the real
wrist view, ``visual_change`` D(Î_q, M_{q−1}) over the lost views, ``moving`` (0/1, from
proprio), ``ood_fraction`` (share of lost fixed views where the gripper projects outside the
image: conditioning the model cannot use); plus ``valid_fraction`` for this package's own gate.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mail_sdk import CameraSpec, EnvSpec, Observation, Prediction, Role
from mail_sdk.constants import visual_disagreement

from .video_model import PatchShiftModel


class ToyWorldModelPredictor:
    """Registered as predictor ``toy-world-model``; pair it with gate ``world-model``."""

    class Config(BaseModel):
        model_config = ConfigDict(frozen=True, extra="forbid")
        m_per_step: float = Field(0.01, gt=0, description="eef travel per unit action per "
                                  "control step (robosuite OSC_POSE default), m")
        patch: int = Field(14, gt=0, description="half side of the moved patch (px at 128²)")
        moving_threshold: float = Field(0.005, ge=0, description="eef motion per query "
                                        "above which the robot counts as moving, m")
        eef_pos_key: str = "eef_pos"

    def __init__(self, config: "ToyWorldModelPredictor.Config | None" = None):
        self.config = config or self.Config()
        self.memory: dict[str, np.ndarray] = {}

    def start(self, lost: Sequence[CameraSpec], history: Sequence[Observation],
              env: EnvSpec) -> None:
        c = self.config
        if c.eef_pos_key not in env.proprio_layout:
            raise ValueError(f"toy-world-model: the env's proprio_layout has no "
                             f"{c.eef_pos_key!r} slice; it has {sorted(env.proprio_layout)}")
        self.env, self.lost = env, tuple(lost)
        self.wrist = [cam.name for cam in env.cameras_of(Role.WRIST)]
        kinds = {cam.name: "ego" if cam.role is Role.WRIST else "fixed" for cam in env.cameras}
        self.model = PatchShiftModel(kinds, size=self.lost[0].height,
                                     patch=max(1, round(c.patch * self.lost[0].height / 128)))
        # M_{q_f−1}: the newest real frame of every view the policy gets, and where the
        # gripper was then.
        self.memory = {}
        for obs in reversed(history):
            for name, frame in obs.frames.items():
                if frame.available and name not in self.memory:
                    self.memory[name] = np.array(frame.pixels)
        missing = [cam.name for cam in self.lost if cam.name not in self.memory]
        if missing:
            raise ValueError(f"toy-world-model: no real frame of {missing} before the "
                             f"interruption (history of {len(history)} observations)")
        self.eef = self._eef(history[-1])
        self.generations = 0

    def predict(self, observation: Observation, executed: np.ndarray) -> Prediction:
        c = self.config
        executed = np.asarray(executed, dtype=np.float64).reshape(-1, self.env.action_dim)
        commanded = self.eef + c.m_per_step * np.clip(executed[:, :3], -1, 1).sum(axis=0)
        predicted, info = self.model.next_frame(self.memory, self.eef, commanded)
        self.generations += 1

        lost = {cam.name for cam in self.lost}
        frames = {name: predicted[name] for name in lost}
        diagnostics = {
            "visual_change": float(np.mean([visual_disagreement(predicted[n], self.memory[n])
                                            for n in lost])),
            "ood_fraction": float(np.mean([1.0 - info.get(f"seen/{n}", 1.0) for n in lost])),
            "valid_fraction": float(min(info[f"valid/{n}"] for n in lost)),
        }
        real_wrist = [n for n in self.wrist if n not in lost and observation.frames[n].available]
        if real_wrist:  # eq. 10: the auxiliary wrist prediction against the real wrist view
            diagnostics["wrist_consistency"] = float(np.mean(
                [visual_disagreement(predicted[n], observation.frames[n].pixels)
                 for n in real_wrist]))
        eef = self._eef(observation)
        diagnostics["moving"] = float(np.linalg.norm(eef - self.eef) > c.moving_threshold)

        # M_q: own predictions for the lost views, real frames for the surviving ones.
        for name in self.memory:
            frame = observation.frames.get(name)
            real = name not in lost and frame is not None and frame.available
            self.memory[name] = np.array(frame.pixels) if real else predicted[name]
        self.eef = eef
        return Prediction(frames=frames, diagnostics=diagnostics, generations=self.generations)

    def _eef(self, observation: Observation) -> np.ndarray:
        lo, hi = self.env.proprio_layout[self.config.eef_pos_key]
        return np.asarray(observation.proprio[lo:hi], dtype=np.float64)
