"""mail-robosuite: the robosuite backend, the embedded suite, frozen scenes, scripted experts.

Importing this package is light (numpy, pydantic, json): robosuite and MuJoCo are imported
only by :mod:`mail_robosuite.robosuite_env`. Offscreen rendering on the CPU needs an OpenGL
platform chosen *before* MuJoCo is imported, so this package sets ``MUJOCO_GL=egl`` (and the
matching ``PYOPENGL_PLATFORM``) unless the user chose one; ``osmesa`` works too and gives
bit-identical images.

Modules:
    suites: suites as data (tasks, horizons, categories, cameras), ``DataSuite``, the embedded
        suite.
    scenes: the frozen-scene store (build once, content-hashed, verified on every load).
    snapshot: the byte format of an exact state snapshot (no pickle).
    rendering: the offscreen renderer and the one clear error when no GL backend starts.
    robosuite_env: ``RobosuiteEnv``, the ``Env`` on real MuJoCo through robosuite.
    experts: the scripted experts (privileged state) used to make demonstrations.
    expert_eval: ``python -m mail_robosuite.expert_eval`` measures the experts on frozen scenes.
    geometry: small rotation helpers shared by the env and the experts.
    cli: ``mail scenes`` (registered through ``register_commands``).
    plugin: the entry point (env ``robosuite``, suite ``embedded``, the scripted experts).
"""

from __future__ import annotations

import os

# Must precede any ``import mujoco``: mujoco.gl_context reads it once, at import.
os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

from .scenes import SceneError, SceneStore  # noqa: E402
from .suites import SuiteData, TaskData, load_suite_data, suite_names  # noqa: E402

__all__ = ["SceneError", "SceneStore", "SuiteData", "TaskData", "load_suite_data",
           "suite_names"]
