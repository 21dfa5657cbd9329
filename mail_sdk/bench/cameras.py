"""An arm's per-task camera mapping: the env seen through the names a policy expects.

A suite's tasks need not share camera names (the embedded PickPlaceCan has ``frontview`` where
Lift, Stack and Door have ``sideview``), while a policy declares one set of cameras. An arm
maps them per task::

    cameras:
      PickPlaceCan: {sideview: frontview}   # policy camera ← env camera

``CameraView`` wraps the task's env so that its spec lists ``frontview`` under the name
``sideview`` (same role and size) and ``render(["sideview"])`` renders ``frontview``; an env
camera whose name a mapping takes over is hidden. Everything else — stepping, snapshots, the
audit's state digests, success — is the env's own, so rollouts stay bit-identical.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from ..protocols import Env

__all__ = ["CameraMapError", "CameraView", "camera_view"]


class CameraMapError(ValueError):
    """An arm maps a camera to one the env does not have."""


class CameraView:
    """``env`` with cameras renamed: ``mapping`` is policy name → env camera name."""

    def __init__(self, env: Env, mapping: Mapping[str, str], task: str = ""):
        names = {c.name: c for c in env.spec.cameras}
        unknown = {p: e for p, e in mapping.items() if e not in names}
        if unknown:
            p, e = next(iter(unknown.items()))
            raise CameraMapError(f"the arm's cameras for task {task!r} map {p!r} to env camera "
                                 f"{e!r}, which the env does not have; its cameras: "
                                 f"{', '.join(sorted(names))}")
        self._env = env
        self._to_env = dict(mapping)
        to_policy = {e: p for p, e in mapping.items()}
        cams = [c.model_copy(update={"name": to_policy[c.name]}) if c.name in to_policy else c
                for c in env.spec.cameras if c.name in to_policy or c.name not in mapping]
        self.spec = env.spec.model_copy(update={"cameras": tuple(cams)})

    def render(self, cameras: Sequence[str]) -> dict[str, np.ndarray]:
        out = self._env.render([self._to_env.get(c, c) for c in cameras])
        return {c: out[self._to_env.get(c, c)] for c in cameras}

    def __getattr__(self, name: str) -> Any:  # reset, step, snapshot, restore, … unchanged
        return getattr(self._env, name)


def camera_view(env: Env, mapping: Mapping[str, str] | None, task: str = "") -> Env:
    """``env`` itself without a mapping, else a ``CameraView`` of it."""
    return CameraView(env, mapping, task) if mapping else env
