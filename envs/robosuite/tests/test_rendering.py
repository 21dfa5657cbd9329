"""A render backend that cannot start gives one message: what was tried, what is missing."""

from __future__ import annotations

import ctypes.util

import numpy as np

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


def _episode_frames(env, scene, cull: bool, every: int = 8) -> tuple[list[dict], int]:
    """Every camera at every ``every``-th step of the scripted expert's episode (plus 16
    random steps), rendered with frustum culling on or off."""
    from mail_robosuite.experts import ScriptedExpert

    expert = ScriptedExpert(chunk=16)
    expert.bind(env)
    env.reset(scene)
    expert.reset(scene.seed, "")
    cams = [c.name for c in env.spec.cameras]
    env.render(cams)  # the renderer exists from here on
    env._renderer.cull, culled0 = cull, env._renderer.culled
    frames, rng = [env.render(cams)], np.random.default_rng(scene.seed)
    steps = 0
    while steps < env.task.horizon and not env.success():
        for a in expert.act(None).actions[:every]:
            env.step(a)
        steps += every
        frames.append(env.render(cams))
    for _ in range(2):
        for a in rng.uniform(-1, 1, (every, env.spec.action_dim)):
            env.step(a)
        frames.append(env.render(cams))
    return frames, env._renderer.culled - culled0


@pytest.mark.parametrize("suite,task", [("embedded", t) for t in
                                        ("Lift", "Door", "PickPlaceCan", "Stack")] +
                         [("embedded-long", "NutAssemblySquare")])
def test_frustum_culling_changes_no_pixel_over_whole_episodes(suite, task):
    """Culling geoms outside the camera's frustum (rendering.py) draws the same images bit
    for bit, every camera along the expert's episode, and it does cull (the wrist camera
    sees a small part of the scene)."""
    from mail_robosuite.suites import EmbeddedLongSuite, EmbeddedSuite

    s = EmbeddedSuite() if suite == "embedded" else EmbeddedLongSuite()
    env = s.make_env(task)
    try:
        scene = s.scenes(task)[0]
        plain, none = _episode_frames(env, scene, cull=False)
        culled, n = _episode_frames(env, scene, cull=True)
        assert none == 0 and n > len(culled)  # at least one geom per render on average
        assert len(plain) == len(culled) > 5
        for i, (a, b) in enumerate(zip(plain, culled)):
            for cam in a:
                assert np.array_equal(a[cam], b[cam]), f"{task} {cam}: frame {i} differs"
    finally:
        env.close()


def test_nothing_is_culled_with_shadows_or_reflections(embedded):
    """A geom out of view can still cast a shadow or be mirrored into view: the quality
    settings (shadows, reflections) render every geom."""
    from mail_robosuite.suites import EmbeddedSuite

    env = EmbeddedSuite(fast_render=False).make_env("Lift")
    try:
        env.reset(embedded.scenes("Lift")[0])
        env.render([c.name for c in env.spec.cameras])
        assert env._renderer.culled == 0 and not env._renderer.cull
        env._renderer.cull = True  # even if asked: the shadow pass needs every geom
        env.render([c.name for c in env.spec.cameras])
        assert env._renderer.culled == 0
    finally:
        env.close()
