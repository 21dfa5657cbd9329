"""Small rotation helpers (numpy only) shared by the env and the scripted experts."""

from __future__ import annotations

import numpy as np

__all__ = ["rot_z", "yaw", "rotvec", "quat_xyzw_to_mat"]


def rot_z(theta: float) -> np.ndarray:
    """Rotation by ``theta`` about the world z axis."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw(mat: np.ndarray) -> float:
    """World yaw of a rotation matrix's x axis."""
    return float(np.arctan2(mat[1, 0], mat[0, 0]))


def rotvec(r: np.ndarray) -> np.ndarray:
    """Axis-angle vector of a rotation matrix (the log map)."""
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    if angle < 1e-8:
        return np.zeros(3)
    v = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if np.pi - angle < 1e-4:  # near π the antisymmetric part vanishes; use the diagonal
        axis = np.sqrt(np.maximum((np.diag(r) + 1.0) / 2.0, 0.0))
        axis *= np.sign(v + (v == 0))
        return axis / np.linalg.norm(axis) * angle
    return v / (2.0 * np.sin(angle)) * angle


def quat_xyzw_to_mat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion in (x, y, z, w) order."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def quat_xyzw(mat: np.ndarray) -> np.ndarray:
    """A rotation matrix as an (x, y, z, w) quaternion (MuJoCo's conversion, robosuite's order)."""
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(mat, dtype=np.float64).reshape(9))
    return np.array([q[1], q[2], q[3], q[0]])
