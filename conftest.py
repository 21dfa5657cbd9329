"""What every test of the repository shares: offscreen rendering, the test-only plugins, and a
fresh plugin manager per test (pytest's habit of one manager per test)."""

import os
import sys
from pathlib import Path

# Offscreen MuJoCo rendering on the CPU; must be set before robosuite/mujoco import.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("RAY_AUTH_MODE", "disabled")

# The test-only plugin distributions (the third-party fixture, the two example packages) are
# installed by scripts/setup.sh into .test-plugins/, outside the venv, so that they are
# discovered through their entry points here (and in every subprocess the tests start) but
# never appear in a user's `mail plugins`.
# Their code is read from the source folders (so an edit needs no reinstall), their metadata
# (entry points) from .test-plugins.
ROOT = Path(__file__).resolve().parent
TEST_PLUGINS = ROOT / ".test-plugins"
if not TEST_PLUGINS.is_dir():
    raise RuntimeError(f"{TEST_PLUGINS} is missing: run `bash scripts/setup.sh` first")
_paths = [str(ROOT / d) for d in ("tests/plugin_fixture", "examples/custom_adapter",
                                  "examples/custom_world_model")] + [str(TEST_PLUGINS)]
sys.path[:0] = _paths
os.environ["PYTHONPATH"] = os.pathsep.join(
    _paths + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])

import pytest  # noqa: E402

from mail_sdk import plugins  # noqa: E402


@pytest.fixture
def manager():
    """A fresh plugin manager with entry points loaded, installed as the process-wide one."""
    m = plugins.PluginManager()
    plugins.set_manager(m)
    yield m
    plugins.set_manager(None)


@pytest.fixture
def bare_manager():
    """A fresh manager that loads no entry point: register inline plugin classes on it."""
    m = plugins.PluginManager(autoload=False)
    plugins.set_manager(m)
    yield m
    plugins.set_manager(None)
