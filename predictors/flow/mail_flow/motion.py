"""Accumulated robot motion since the last real frame, from proprioception only (flow route's
motion budget).

The flow route's prediction is a warp of the last real frame I_{q_f−1} (eq. 6); it stays
meaningful only while the camera has not moved much since that frame was taken. The motion
budget (Table 5) bounds the *accumulated* motion: the path length of the end-effector
(translation, m) and its accumulated rotation angle (rad), plus the base's, summed over
consecutive control steps from the step of the last real frame on — along the path at control
rate (``Observation.proprio_path``), so motion that returns between two queries still counts.

Proprio layout keys (``EnvSpec.proprio_layout``, names configurable):

- ``eef_pos`` (3) and ``eef_quat`` (4): required. The rotation between two orientations is the
  geodesic angle 2·acos|⟨q₁, q₂⟩|, which does not depend on the component order, so robosuite's
  ``robot0_eef_quat`` (x, y, z, w) and a (w, x, y, z) layout give the same budget; only unit
  quaternions are assumed (they are normalised here).
- ``base_pos`` (2 or 3) and ``base_yaw`` (1) or ``base_quat`` (4): optional, 0 when absent
  (a fixed-base Panda); RoboCasa365's 16-D state carries ``base_quat``.

The end-effector slices are taken as the layout gives them. A mobile-base env whose
``eef_pos`` is in the world frame already contains the base motion, so the wrist budget
(end-effector + base) counts the base twice — conservative; such a layout should point
``eef_pos`` / ``eef_quat`` at base-frame slices (RoboCasa's ``robot0_base_to_eef_*``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mail_sdk.protocols import EnvSpec
from mail_sdk.types import Observation

__all__ = ["MotionKeys", "MotionAccumulator", "quat_angle", "wrap_angle"]


def quat_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    """Geodesic angle (rad, in [0, π]) between two orientations given as quaternions.

    Invariant to the component order (xyzw or wxyz, as long as both use the same) and to the
    sign of either quaternion (q and −q are the same rotation).
    """
    a = np.asarray(q1, dtype=np.float64)
    b = np.asarray(q2, dtype=np.float64)
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    if na == 0.0 or nb == 0.0:
        raise ValueError("quat_angle: zero quaternion (is eef_quat the right proprio slice?)")
    d = abs(float(np.dot(a / na, b / nb)))
    return 2.0 * math.acos(min(1.0, d))


def wrap_angle(x: float) -> float:
    """Wrap an angle difference to (−π, π]."""
    return -((-x + math.pi) % (2.0 * math.pi) - math.pi)


@dataclass(frozen=True)
class MotionKeys:
    """Which proprio layout keys hold the end-effector and base pose."""

    eef_pos: str = "eef_pos"
    eef_quat: str = "eef_quat"
    base_pos: str = "base_pos"
    base_yaw: str = "base_yaw"
    base_quat: str = "base_quat"


_SIZES = {"eef_pos": (3,), "eef_quat": (4,), "base_pos": (2, 3), "base_yaw": (1,),
          "base_quat": (4,)}


@dataclass
class MotionAccumulator:
    """Sums end-effector and base motion over consecutive proprio vectors.

    Args:
        env: the env spec whose ``proprio_layout`` names the slices.
        keys: the layout keys to use.
        where: a name for error messages (the predictor using it).
    """

    env: EnvSpec
    keys: MotionKeys = field(default_factory=MotionKeys)
    where: str = "flow predictor"
    eef_translation: float = 0.0
    eef_rotation: float = 0.0
    base_translation: float = 0.0
    base_rotation: float = 0.0
    _slices: dict[str, slice] = field(default_factory=dict, init=False)
    _last: np.ndarray | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        layout = self.env.proprio_layout
        for role, key in (("eef_pos", self.keys.eef_pos), ("eef_quat", self.keys.eef_quat),
                          ("base_pos", self.keys.base_pos), ("base_yaw", self.keys.base_yaw),
                          ("base_quat", self.keys.base_quat)):
            if key not in layout:
                if role.startswith("eef"):
                    raise ValueError(
                        f"{self.where}: the env's proprio_layout has no {key!r} slice "
                        f"(needed for the motion budget); layout keys are "
                        f"{sorted(layout) or '(none)'} — set the predictor's {role}_key")
                continue
            lo, hi = layout[key]
            if hi - lo not in _SIZES[role] or lo < 0 or hi > self.env.proprio_dim:
                raise ValueError(
                    f"{self.where}: proprio_layout[{key!r}] = {(lo, hi)} must have size "
                    f"{' or '.join(map(str, _SIZES[role]))} within proprio_dim "
                    f"{self.env.proprio_dim}")
            self._slices[role] = slice(lo, hi)

    def follow(self, obs: Observation) -> None:
        """Add the motion up to ``obs``: along its control-rate ``proprio_path`` where the
        runtime recorded one, else the chord from the previous proprio to ``obs.proprio``."""
        for p in (obs.proprio_path if obs.proprio_path is not None else (obs.proprio,)):
            self.update(p)
        if obs.proprio_path is not None:
            self.update(obs.proprio)  # no motion if the path ends there, as it should

    def update(self, proprio: np.ndarray) -> None:
        """Add the motion from the previous proprio vector to ``proprio`` (first call: none)."""
        p = np.asarray(proprio, dtype=np.float64)
        if p.shape != (self.env.proprio_dim,):
            raise ValueError(f"{self.where}: proprio has shape {p.shape}, env declares "
                             f"({self.env.proprio_dim},)")
        if self._last is not None:
            s, prev = self._slices, self._last
            self.eef_translation += float(np.linalg.norm(p[s["eef_pos"]] - prev[s["eef_pos"]]))
            self.eef_rotation += quat_angle(prev[s["eef_quat"]], p[s["eef_quat"]])
            if "base_pos" in s:
                self.base_translation += float(
                    np.linalg.norm(p[s["base_pos"]] - prev[s["base_pos"]]))
            if "base_yaw" in s:
                self.base_rotation += abs(wrap_angle(float(p[s["base_yaw"]][0]
                                                           - prev[s["base_yaw"]][0])))
            elif "base_quat" in s:
                self.base_rotation += quat_angle(prev[s["base_quat"]], p[s["base_quat"]])
        self._last = p.copy()

    def of_role(self, wrist: bool) -> tuple[float, float]:
        """(translation, rotation) the role's budget bounds: wrist = end-effector + base,
        third-person = base only (Table 5)."""
        if wrist:
            return (self.eef_translation + self.base_translation,
                    self.eef_rotation + self.base_rotation)
        return self.base_translation, self.base_rotation
