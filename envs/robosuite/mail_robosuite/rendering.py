"""Offscreen MuJoCo rendering on the CPU, one camera per call, and one clear error if GL fails.

``OffscreenRenderer`` owns its own GL context (robosuite is built without one), so the env
decides exactly which cameras are rendered and when: at a policy query, the cameras asked
for, nothing else. The context is made current before every render: several rendering envs
in one process otherwise corrupt each other's images (measured-facts.md).

Fast settings (the default, switchable): an offscreen buffer sized to the largest image
rather than robosuite's 640×480, no multisampling (``vis.quality.offsamples = 0``), no
shadows and no reflections. Per camera this is ~3.5× cheaper on llvmpipe
(``benchmarks/render_cost.py``).

View-frustum culling (with the fast settings): on llvmpipe a small image's cost is the
meshes' vertices, not its pixels (a 32² render costs what a 128² one does), and MuJoCo
draws every geom whatever the camera sees. A geom whose bounding sphere lies wholly outside
the camera's frustum rasterises to no fragment, so it is not drawn; the image is the same
bit for bit (``tests/test_rendering.py`` over whole episodes of every embedded task). Only
opaque, non-reflective model geoms are culled, and only without shadows and reflections,
where an unseen geom could still cast or mirror into the image. ``MAIL_FRUSTUM_CULL=0``
switches it off (to rule it out, or time it: benchmarks/bench_demo.py).
"""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys

import numpy as np

from mail_sdk.errors import MailError

__all__ = ["RenderBackendError", "OffscreenRenderer", "diagnose_gl"]

# Debian packages that provide each platform's shared library.
_GL_PACKAGES = {
    "egl": ("EGL", "libegl1 libegl-mesa0 libgl1-mesa-dri"),
    "osmesa": ("OSMesa", "libosmesa6"),
}

_PROBE = (
    "import os, sys; os.environ['MUJOCO_GL'] = sys.argv[1]; "
    "os.environ['PYOPENGL_PLATFORM'] = sys.argv[1]; "
    "from mujoco.gl_context import GLContext; c = GLContext(8, 8); c.make_current(); c.free()"
)


class RenderBackendError(MailError, RuntimeError):
    """No offscreen OpenGL context could be started; the message says what to install/set."""


def _platform_in_use() -> str:
    """The MUJOCO_GL value MuJoCo read at import (robosuite may rewrite the variable later)."""
    try:
        import mujoco.gl_context as g

        return getattr(g, "_MUJOCO_GL", "") or os.environ.get("MUJOCO_GL", "")
    except Exception:  # noqa: BLE001 — an invalid value makes the import itself fail
        return os.environ.get("MUJOCO_GL", "")


def diagnose_gl(first_error: str) -> str:
    """Probe each ``MUJOCO_GL`` value in a subprocess and name the missing Debian packages."""
    chosen = _platform_in_use()
    lines = [f"cannot start an offscreen OpenGL context for MuJoCo rendering "
             f"(MUJOCO_GL={chosen or '(unset)'}: {first_error})."]
    working = []
    for value in _GL_PACKAGES:
        if value == chosen:
            continue
        try:
            r = subprocess.run([sys.executable, "-c", _PROBE, value], capture_output=True,
                               text=True, timeout=60)
            ok, err = r.returncode == 0, (r.stderr.strip().splitlines() or ["?"])[-1]
        except (OSError, subprocess.TimeoutExpired) as e:
            ok, err = False, f"{type(e).__name__}: {e}"
        if ok:
            working.append(value)
        lines.append(f"  tried MUJOCO_GL={value}: {'works' if ok else 'fails: ' + err}")
    missing = [f"lib{lib} (Debian: {pkgs})" for lib, pkgs in _GL_PACKAGES.values()
               if ctypes.util.find_library(lib) is None]
    if missing:
        lines.append("  missing system libraries: " + "; ".join(missing))
    if working:
        lines.append(f"  fix: export MUJOCO_GL={working[0]} PYOPENGL_PLATFORM={working[0]} "
                     "before starting Python")
    else:
        lines.append("  fix: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 "
                     "(scripts/setup.sh does this) and export MUJOCO_GL=egl")
    return "\n".join(lines)


class OffscreenRenderer:
    """Renders named cameras of one MuJoCo model, upright uint8 RGB, into a private context.

    Args:
        model: the ``mujoco.MjModel`` (its ``vis`` settings are adjusted when ``fast``).
        width, height: the largest image this renderer will be asked for.
        fast: buffer sized to the image, no multisampling, no shadows, no reflections.
        cull: skip geoms outside the camera's frustum (module docstring; fast settings only).
    """

    def __init__(self, model, width: int, height: int, fast: bool = True, cull: bool = True):
        import mujoco

        self._mj = mujoco
        self.fast = fast
        if fast:
            # Read by mjr_makeContext: the framebuffer is allocated with these.
            model.vis.global_.offwidth = width
            model.vis.global_.offheight = height
            model.vis.quality.offsamples = 0
        else:
            model.vis.global_.offwidth = max(width, model.vis.global_.offwidth)
            model.vis.global_.offheight = max(height, model.vis.global_.offheight)
        self._gl = self._con = None
        try:
            from mujoco.gl_context import GLContext

            self._gl = GLContext(model.vis.global_.offwidth, model.vis.global_.offheight)
            self._gl.make_current()
            self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        except Exception as e:  # noqa: BLE001 — any failure here means no usable GL platform
            raise RenderBackendError(diagnose_gl(f"{type(e).__name__}: {e}")) from e
        self.model = model
        self._scn = mujoco.MjvScene(model, maxgeom=10000)
        if fast:
            self._scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self._scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._opt = mujoco.MjvOption()
        # robosuite's convention: visual meshes (group 1) only, no collision meshes (group 0).
        self._opt.geomgroup[0] = 0
        self._opt.geomgroup[1] = 1
        self._pert = mujoco.MjvPerturb()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.cull = cull and fast and os.environ.get("MAIL_FRUSTUM_CULL", "1") != "0"
        self.culled = 0  # geoms culled so far (tests and benchmarks read it)
        self.calls = 0  # render calls so far: lets tests prove nothing else is rendered

    def render(self, data, camera_id: int, width: int, height: int) -> np.ndarray:
        """One camera → an upright (height, width, 3) uint8 image."""
        mj = self._mj
        self._gl.make_current()
        self._cam.fixedcamid = camera_id
        mj.mjv_updateScene(self.model, data, self._opt, self._pert, self._cam,
                           mj.mjtCatBit.mjCAT_ALL, self._scn)
        if self.cull:
            self._cull(data, width / height)
        rect = mj.MjrRect(0, 0, width, height)
        mj.mjr_render(rect, self._scn, self._con)
        out = np.empty((height, width, 3), dtype=np.uint8)
        mj.mjr_readPixels(out, None, rect, self._con)
        self.calls += 1
        return np.ascontiguousarray(out[::-1])  # OpenGL rows run bottom-up

    def _cull(self, data, aspect: float) -> None:
        """Mark the scene's geoms outside the view frustum as drawing nothing (type NONE).

        The frustum is the one ``mjr_render`` builds (mono: the average of the scene's two GL
        cameras; the half-width from the viewport's aspect); the test is conservative
        (bounding sphere grown by 5 % + 1 cm, and by half the eyes' separation). A geom marked
        NONE keeps its place, colour and transparency, so the sorting and the reflective-geom
        rule of ``mjr_render`` see the same scene; it only issues no draw call.
        """
        mj, scn = self._mj, self._scn
        flags = scn.flags
        if flags[mj.mjtRndFlag.mjRND_SHADOW] or flags[mj.mjtRndFlag.mjRND_REFLECTION] or \
                scn.enabletransform or scn.stereo:
            return
        c0, c1 = scn.camera[0], scn.camera[1]
        if c0.orthographic or c0.frustum_width:
            return
        pos = (np.asarray(c0.pos, float) + np.asarray(c1.pos, float)) / 2
        fwd = np.asarray(c0.forward, float) + np.asarray(c1.forward, float)
        fwd /= np.linalg.norm(fwd)
        up = np.asarray(c0.up, float) + np.asarray(c1.up, float)
        up -= fwd * np.dot(up, fwd)
        up /= np.linalg.norm(up)
        right = np.cross(fwd, up)
        near = (c0.frustum_near + c1.frustum_near) / 2
        bottom = (c0.frustum_bottom + c1.frustum_bottom) / 2
        top = (c0.frustum_top + c1.frustum_top) / 2
        center = (c0.frustum_center + c1.frustum_center) / 2
        half = 0.5 * aspect * (top - bottom)
        rel = data.geom_xpos - pos
        x, y, z = rel @ right, rel @ up, rel @ fwd
        r = self.model.geom_rbound * 1.05 + 0.01 + np.linalg.norm(np.asarray(c0.pos) - c1.pos) / 2

        def outside(u, slope):  # beyond the side plane u = slope·z, on its far side
            return (u - slope * z) / np.sqrt(1 + slope ** 2)

        out = (z < near - r) | (outside(x, (center + half) / near) > r) | \
            (-outside(x, (center - half) / near) > r) | (outside(y, top / near) > r) | \
            (-outside(y, bottom / near) > r)
        out &= self.model.geom_rbound > 0  # rbound 0: a plane or an unbounded geom
        if not out.any():
            return
        geom, none = mj.mjtObj.mjOBJ_GEOM, mj.mjtGeom.mjGEOM_NONE
        drawn_anyway = (mj.mjtGeom.mjGEOM_PLANE, mj.mjtGeom.mjGEOM_HFIELD)
        for i in range(scn.ngeom):
            g = scn.geoms[i]
            if g.objtype != geom or not out[g.objid] or g.type in drawn_anyway:
                continue
            if g.rgba[3] < 0.995 or (g.type == mj.mjtGeom.mjGEOM_BOX and g.reflectance > 0):
                continue  # transparent (sorted) or reflective (one is drawn apart): keep
            g.type = none
            self.culled += 1

    def close(self) -> None:
        if getattr(self, "_con", None) is not None:
            self._gl.make_current()
            self._con.free()
            self._con = None
        if getattr(self, "_gl", None) is not None:
            self._gl.free()
            self._gl = None
