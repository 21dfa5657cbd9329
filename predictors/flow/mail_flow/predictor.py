"""The optical-flow route of MINT (paper §4.2 "Optical-flow prediction", eq. 6 / eq:flow).

From the last two available frames of a lost camera the route estimates Farnebäck flow
F = Flow(I_{q_f−2}, I_{q_f−1}) once, at the interruption, and at every later query q serves
Î_q = Warp(I_{q_f−1}, F, k), the last frame extrapolated k = q − q_f + 1 flow intervals at
constant velocity. It runs on the CPU (a few ms per camera at 128², see
``benchmarks/flow_cost.py``) and is used for wrist loss and for all-vision loss.

Its diagnostics z_{q,k} (checked by the flow gate, ``mail_gates.flow``):

- ``flow_confidence`` = P · D_k · V_k (Appendix B), the minimum over the route's cameras, with
  P the photometric consistency, D_k the accumulated-drift term and V_k the valid-warp fraction
  defined in :class:`FlowPredictor`;
- ``motion_translation`` (m) / ``motion_rotation`` (rad): accumulated robot motion since the
  last real frame (the query q_f − 1 whose frame the warp starts from), along the path at
  control rate, from proprioception — end-effector + base for a wrist route, base only for a
  third-person route (:mod:`mail_flow.motion`);
- for the record: ``photometric_consistency``, ``drift``, ``valid_fraction``,
  ``flow_magnitude_px``, ``horizon``, the four motion components, and
  ``flow_confidence/<camera>`` per camera.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Sequence

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from mail_sdk.protocols import EnvSpec, Prediction
from mail_sdk.types import CameraSpec, Observation, Provenance, Role

from .motion import MotionAccumulator, MotionKeys

__all__ = ["FlowPredictor", "FlowConfidence", "farneback", "warp", "valid_fraction"]


def farneback(prev: np.ndarray, nxt: np.ndarray, cfg: "FlowPredictor.Config") -> np.ndarray:
    """Dense Farnebäck flow from ``prev`` to ``nxt`` (uint8 RGB) on grayscale, (H, W, 2) float32.

    ``F(x)`` is the displacement of the pixel at ``x`` in ``prev``: prev(x) ≈ nxt(x + F(x)).
    """
    g0 = cv2.cvtColor(np.ascontiguousarray(prev), cv2.COLOR_RGB2GRAY)
    g1 = cv2.cvtColor(np.ascontiguousarray(nxt), cv2.COLOR_RGB2GRAY)
    return cv2.calcOpticalFlowFarneback(g0, g1, None, cfg.pyr_scale, cfg.levels, cfg.winsize,
                                        cfg.iterations, cfg.poly_n, cfg.poly_sigma, cfg.flags)


def _source(flow: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    # Constant velocity: the pixel at x after k intervals came from x − k·F(x) (backward map;
    # F is taken at x, the usual small-gradient approximation of a smooth flow field).
    h, w = flow.shape[:2]
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    return xs - np.float32(k) * flow[..., 0], ys - np.float32(k) * flow[..., 1]


def warp(frame: np.ndarray, flow: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """Warp(I, F, k) of eq. 6: ``frame`` extrapolated ``k`` flow intervals.

    Returns the warped uint8 image and the boolean mask of pixels whose source lies inside the
    image (its pixel extent, centres ±½). Pixels without a valid source repeat the nearest
    border pixel (so the policy never sees a black band) and are counted invalid.
    """
    mx, my = _source(flow, k)
    valid = _inside(mx, my, flow.shape[:2])
    out = cv2.remap(np.ascontiguousarray(frame), mx, my, interpolation=cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out, valid


def valid_fraction(flow: np.ndarray, k: float) -> float:
    """V_k: fraction of pixels whose k-step warp source lies inside the image."""
    mx, my = _source(flow, k)
    return float(np.mean(_inside(mx, my, flow.shape[:2])))


def _inside(mx: np.ndarray, my: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    # Inside the image's pixel extent: centres 0 … W−1, each pixel covering ±½.
    h, w = shape
    return (mx >= -0.5) & (mx <= w - 0.5) & (my >= -0.5) & (my <= h - 0.5)


class FlowConfidence(BaseModel):
    """The flow confidence of one camera at one horizon (Appendix B): C = P · D_k · V_k."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    photometric_consistency: float = Field(ge=0.0, le=1.0, description="P")
    drift: float = Field(ge=0.0, le=1.0, description="D_k, accumulated-drift term")
    valid_fraction: float = Field(ge=0.0, le=1.0, description="V_k")

    @property
    def value(self) -> float:
        return self.photometric_consistency * self.drift * self.valid_fraction


@dataclass
class _CameraState:
    spec: CameraSpec
    last: np.ndarray            # I_{q_f−1}
    flow: np.ndarray            # F, per flow interval
    photometric: float          # P
    magnitude: float            # mean |F| in px
    last_query: int
    last_step: int
    gap_queries: int            # flow interval in queries (1 under hard missing)
    gap_steps: int              # … and in control steps


class FlowPredictor:
    """Farnebäck extrapolation of the lost cameras (eq. 6) with flow-confidence diagnostics.

    Terms of the flow confidence C_k = P · D_k · V_k, with κ the extrapolation horizon in flow
    intervals (κ = k = q − q_f + 1 under hard missing with ``horizon="queries"``):

    - Photometric consistency, measured once at start:
      P = exp(−e / τ), e = mean over valid pixels of |I_{q_f−1} − Warp(I_{q_f−2}, F, 1)| / 255
      (RGB): how well the very operator used for prediction explains the one step it can be
      checked on. τ = ``photometric_tau``. With a single available frame there is no flow to
      check: F = 0 and P = ``single_frame_consistency``.
    - Accumulated drift: D_k = exp(−κ · (σ₀ + α·|F̄|) / (s · diag)), |F̄| the mean flow
      magnitude (px per interval), σ₀ = ``drift_floor_px`` (velocity uncertainty even of a
      static view), α = ``drift_rate`` (relative error of the flow), s = ``drift_scale`` a
      fraction of the image diagonal. The expected pixel error grows linearly with κ, so the
      confidence falls as the extrapolation horizon grows, faster for larger motion.
    - Valid fraction: V_k = fraction of pixels whose κ-step source x − κ·F(x) lies inside the
      image.

    Args:
        config: Farnebäck parameters, confidence terms, horizon unit and proprio layout keys.
    """

    class Config(BaseModel):
        """Options of the flow route."""

        model_config = ConfigDict(frozen=True, extra="forbid")

        # Farnebäck (OpenCV) on grayscale: pyramid scale, levels, window, iterations, poly_n,
        # poly_sigma, flags — the values measured in notes/measured-facts.md (3 ms at 128²).
        pyr_scale: float = Field(0.5, gt=0.0, lt=1.0)
        levels: int = Field(3, ge=1)
        winsize: int = Field(15, ge=3)
        iterations: int = Field(3, ge=1)
        poly_n: int = Field(5, ge=3)
        poly_sigma: float = Field(1.2, gt=0.0)
        flags: int = 0
        photometric_tau: float = Field(0.1, gt=0.0, description="τ of P = exp(−e/τ)")
        drift_floor_px: float = Field(0.5, ge=0.0, description="σ₀, px per flow interval")
        drift_rate: float = Field(0.25, ge=0.0, description="α, relative flow error")
        drift_scale: float = Field(0.1, gt=0.0, description="s, fraction of the image diagonal")
        single_frame_consistency: float = Field(
            0.0, ge=0.0, le=1.0, description="P when only one frame of the camera exists")
        horizon: Literal["queries", "control_steps"] = Field(
            "queries", description="count κ in policy queries (eq. 6) or in control steps, "
                                   "which accounts for the chunk cut short at onset")
        eef_pos_key: str = "eef_pos"
        eef_quat_key: str = "eef_quat"
        base_pos_key: str = "base_pos"
        base_yaw_key: str = "base_yaw"

    def __init__(self, config: "FlowPredictor.Config | None" = None) -> None:
        self.config = config if config is not None else self.Config()
        self._cams: dict[str, _CameraState] = {}
        self._motion: MotionAccumulator | None = None
        self._wrist = True

    # -- Predictor protocol -------------------------------------------------------------------
    def start(self, lost: Sequence[CameraSpec], history: Sequence[Observation],
              env: EnvSpec) -> None:
        """Estimate each lost camera's flow from its last two available frames before q_f.

        Raises:
            ValueError: if a lost camera has no available frame in ``history``, a frame has the
                wrong shape, or the proprio layout lacks the end-effector slices.
        """
        if not lost:
            raise ValueError("flow predictor: start() needs at least one lost camera")
        c = self.config
        self._motion = MotionAccumulator(
            env, MotionKeys(c.eef_pos_key, c.eef_quat_key, c.base_pos_key, c.base_yaw_key))
        # A route serving a wrist camera is bounded by end-effector + base motion.
        self._wrist = any(cam.role is Role.WRIST for cam in lost)
        self._cams = {cam.name: self._start_camera(cam, history) for cam in lost}
        # The budget counts from the last real frame, the one the warp starts from (I_{q_f−1}
        # of eq. 6): the step q_f − 1 → q_f is motion the served view has to explain too. With
        # several cameras, from the oldest of their last frames.
        since = min(st.last_step for st in self._cams.values())
        for obs in history:
            if obs.step == since:
                self._motion.update(obs.proprio)
            elif obs.step > since:
                self._motion.follow(obs)

    def predict(self, observation: Observation, executed: np.ndarray) -> Prediction:
        """Warp each lost camera's last frame to query ``observation.query`` (eq. 6)."""
        if self._motion is None:
            raise RuntimeError("flow predictor: predict() called before start()")
        self._motion.follow(observation)
        frames: dict[str, np.ndarray] = {}
        conf: dict[str, FlowConfidence] = {}
        kappa = 0.0
        for name, st in self._cams.items():
            kappa = self._horizon(st, observation)
            frames[name], valid = warp(st.last, st.flow, kappa)
            conf[name] = FlowConfidence(photometric_consistency=st.photometric,
                                        drift=self._drift(st, kappa),
                                        valid_fraction=float(valid.mean()))
        # The route's cameras are admitted together: its confidence is the worst camera's.
        worst = conf[min(conf, key=lambda n: conf[n].value)]
        m = self._motion
        trans, rot = m.of_role(self._wrist)
        diagnostics = {
            "flow_confidence": worst.value,
            "photometric_consistency": worst.photometric_consistency,
            "drift": worst.drift,
            "valid_fraction": worst.valid_fraction,
            "flow_magnitude_px": max(st.magnitude for st in self._cams.values()),
            "horizon": kappa,
            "motion_translation": trans,
            "motion_rotation": rot,
            "eef_translation": m.eef_translation,
            "eef_rotation": m.eef_rotation,
            "base_translation": m.base_translation,
            "base_rotation": m.base_rotation,
        }
        if len(conf) > 1:
            diagnostics.update({f"flow_confidence/{n}": c.value for n, c in conf.items()})
        return Prediction(frames=frames, diagnostics=diagnostics)

    # -- internals ----------------------------------------------------------------------------
    def _start_camera(self, cam: CameraSpec, history: Sequence[Observation]) -> _CameraState:
        avail = []
        for obs in history:
            f = obs.frames.get(cam.name)
            if f is not None and f.pixels is not None and f.provenance is Provenance.CAMERA:
                try:
                    cam.check_pixels(f.pixels, f"history query {obs.query}")
                except ValueError as e:
                    raise ValueError(f"flow predictor: {e}") from None
                avail.append((obs.query, obs.step, f.pixels))
        if not avail:
            raise ValueError(
                f"flow predictor: lost camera {cam.name!r} has no available frame before onset "
                f"(history of {len(history)} observations); the flow route needs at least one")
        q1, s1, last = avail[-1]
        if len(avail) == 1:
            flow = np.zeros((cam.height, cam.width, 2), np.float32)
            return _CameraState(cam, last, flow, self.config.single_frame_consistency, 0.0,
                                q1, s1, 1, 1)
        q0, s0, prev = avail[-2]
        flow = farneback(prev, last, self.config)
        recon, valid = warp(prev, flow, 1.0)
        if valid.any():
            err = np.abs(recon.astype(np.float32) - last.astype(np.float32)).mean(axis=2)
            e = float(err[valid].mean()) / 255.0
        else:
            e = 1.0
        p = math.exp(-e / self.config.photometric_tau)
        mag = float(np.linalg.norm(flow, axis=2).mean())
        return _CameraState(cam, last, flow, p, mag, q1, s1, max(1, q1 - q0), max(1, s1 - s0))

    def _horizon(self, st: _CameraState, obs: Observation) -> float:
        # κ in flow intervals; = q − q_f + 1 when the two frames are the queries just before q_f.
        if self.config.horizon == "queries":
            return max(0, obs.query - st.last_query) / st.gap_queries
        return max(0, obs.step - st.last_step) / st.gap_steps

    def _drift(self, st: _CameraState, kappa: float) -> float:
        c = self.config
        diag = math.hypot(st.spec.height, st.spec.width)
        return math.exp(-kappa * (c.drift_floor_px + c.drift_rate * st.magnitude)
                        / (c.drift_scale * diag))
