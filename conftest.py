"""What every test of the repository shares: offscreen rendering, the test-only plugins, and a
fresh plugin manager per test (pytest's habit of one manager per test)."""

import os
import sys
from pathlib import Path

# Offscreen MuJoCo rendering on the CPU; must be set before robosuite/mujoco import.
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
os.environ.setdefault("RAY_AUTH_MODE", "disabled")
import mail_sdk  # noqa: E402,F401  (pins OpenBLAS's kernel before any test loads numpy)

# The test-only plugin distributions (the third-party fixture, the two example packages) are
# installed by scripts/setup.sh into .test-plugins/, outside the venv, so that they are
# discovered through their entry points here (and in every subprocess the tests start) but
# never appear in a user's `mail plugins`.
# Their code is read from the source folders (so an edit needs no reinstall), their metadata
# (entry points) from .test-plugins.
ROOT = Path(__file__).resolve().parent
TEST_PLUGINS = ROOT / ".test-plugins"
if not TEST_PLUGINS.is_dir():
    raise RuntimeError(f"{TEST_PLUGINS} is missing: run `bash scripts/setup.sh --tests` first")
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


ROLLOUT_COLUMNS = ("arm, task, scene, condition, onset, seed, fault, status, success, steps, "
                   "t_healthy, t_f, error, audit_divergence, privileged, actions, trace, stats")


@pytest.fixture
def store_contents():
    """``store_contents(path)``: every rollout of a results store as it must not depend on where
    it ran — outcomes, steps, executed actions, state-digest traces, render counts; no timings."""
    import json
    import sqlite3

    def read(path) -> list[tuple]:
        db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        try:
            rows = db.execute(f"SELECT {ROLLOUT_COLUMNS} FROM rollouts "
                              "ORDER BY arm, task, scene, condition, onset, fault").fetchall()
        finally:
            db.close()
        out = []
        for r in rows:
            stats = {k: v for k, v in json.loads(r[-1]).items()
                     if k in ("queries", "renders", "initial_digest", "fault")}
            out.append((*r[:-1], json.dumps(stats, sort_keys=True)))
        return out

    return read


@pytest.fixture
def env_child():
    """``env_child(task)``: the pid of the first running env child (``python -c … mail_sdk.envd
    SOCKET SUITE TASK``, mail_sdk.remote_env) serving ``task``, waited for up to ``timeout`` s."""
    import time

    def find(task: str, timeout: float = 300) -> int:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for pid in os.listdir("/proc"):
                try:
                    argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
                except OSError:
                    continue
                if any(b"mail_sdk.envd" in a for a in argv) and task.encode() in argv:
                    return int(pid)
            time.sleep(0.01)
        raise AssertionError(f"no env child of task {task!r} appeared within {timeout} s")

    return find
