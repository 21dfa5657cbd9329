"""A render backend that cannot start gives one message: what was tried, what is missing."""

from __future__ import annotations

import ctypes.util

import pytest

from mail_robosuite import rendering

from .conftest import run_py

_RENDER = """
import json
from mail_robosuite.rendering import RenderBackendError
from mail_robosuite.suites import EmbeddedSuite
suite = EmbeddedSuite()
env = suite.make_env("Lift")
env.reset(suite.scenes("Lift")[0])
try:
    env.render(["agentview"])
    print(json.dumps({"error": None}))
except RenderBackendError as e:
    print(json.dumps({"error": str(e)}))
"""


@pytest.mark.slow
def test_broken_egl_names_the_working_alternative():
    # A libglvnd without vendor files: EGL loads but finds no driver.
    out = run_py(_RENDER, env={"MUJOCO_GL": "egl", "PYOPENGL_PLATFORM": "egl",
                               "__EGL_VENDOR_LIBRARY_FILENAMES": "/nonexistent/egl.json"})
    msg = out["error"]
    assert msg is not None and msg.startswith("cannot start an offscreen OpenGL context")
    assert "MUJOCO_GL=egl:" in msg
    assert "tried MUJOCO_GL=osmesa: works" in msg
    assert "fix: export MUJOCO_GL=osmesa PYOPENGL_PLATFORM=osmesa" in msg


@pytest.mark.slow
def test_a_display_backend_without_display_is_reported():
    out = run_py(_RENDER, env={"MUJOCO_GL": "glfw"},
                 unset=("DISPLAY", "WAYLAND_DISPLAY", "PYOPENGL_PLATFORM"))
    msg = out["error"]
    assert msg is not None and "MUJOCO_GL=glfw:" in msg
    assert "tried MUJOCO_GL=egl: works" in msg and "tried MUJOCO_GL=osmesa: works" in msg


def test_missing_libraries_are_named_with_their_packages(monkeypatch):
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    monkeypatch.setattr(rendering, "_GL_PACKAGES", {"egl": ("EGL", "libegl1 libegl-mesa0 "
                                                            "libgl1-mesa-dri"),
                                                    "osmesa": ("OSMesa", "libosmesa6")})
    monkeypatch.setattr(rendering.subprocess, "run", _fail_probe)
    msg = rendering.diagnose_gl("RuntimeError: no display")
    assert "missing system libraries: libEGL (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri); "\
           "libOSMesa (Debian: libosmesa6)" in msg
    assert "tried MUJOCO_GL=osmesa: fails: ImportError: libOSMesa.so: cannot open" in msg
    assert "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6" in msg


class _Failed:
    returncode = 1
    stderr = "Traceback ...\nImportError: libOSMesa.so: cannot open shared object file"


def _fail_probe(*args, **kwargs):
    return _Failed()
