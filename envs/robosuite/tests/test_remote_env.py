"""The embedded suite with its simulator in a second virtual environment (.venv-robosuite, built
by envs/robosuite/setup.sh): the same store as in-process through the real `mail run`, a child
killed mid-rollout then a resumed run, the same frames and digests across the boundary, and the
commands that forward --env-python."""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from mail_sdk import Forkable, Instructed, NamedProprio
from mail_sdk.remote_env import EnvChildError, RemoteSuite

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="session")
def env_python() -> str:
    """The second environment's interpreter; built here when scripts/setup.sh has not."""
    python = ROOT / ".venv-robosuite" / "bin" / "python"
    if not python.exists():
        subprocess.run(["bash", str(ROOT / "envs/robosuite/setup.sh")], check=True, timeout=1800)
    return str(python)


def test_frames_digests_and_snapshots_cross_the_boundary_unchanged(env_python, embedded, lift_env):
    suite = RemoteSuite("embedded", env_python, expect_digest=embedded.scene_digest())
    assert suite.scene_digest() == embedded.scene_digest() != ""
    assert suite.tasks == embedded.tasks and suite.scenes("Lift") == embedded.scenes("Lift")
    env = suite.make_env("Lift")
    try:
        assert isinstance(env, Forkable)
        assert isinstance(env, Instructed) == isinstance(lift_env, Instructed)
        assert env.spec == lift_env.spec
        cams = [c.name for c in env.spec.cameras]
        scene = suite.scenes("Lift")[2]
        rng = np.random.default_rng(0)
        actions = rng.uniform(-1, 1, (12, env.spec.action_dim))
        for e in (env, lift_env):
            e.reset(scene)
        for a in actions:
            env.step(a)
            lift_env.step(a)
        assert env.state_digest() == lift_env.state_digest()
        assert np.array_equal(env.proprio(), lift_env.proprio())
        assert isinstance(env, NamedProprio)  # declared across the boundary (issue 20)
        parts = ["joint_pos", "gripper_qpos", "joint_vel"]
        assert np.array_equal(env.proprio_of(parts), lift_env.proprio_of(parts))
        far, near = env.render(cams), lift_env.render(cams)
        assert all(np.array_equal(far[c], near[c]) for c in cams)
        snap = env.snapshot()
        d = env.state_digest()
        env.step(actions[0])
        env.restore(snap)
        assert env.state_digest() == d
        assert env.success() == lift_env.success()
        if isinstance(env, Instructed):
            assert env.instruction() == lift_env.instruction()
    finally:
        env.close()


def test_a_child_environment_without_the_plugin(env_python):
    # mail-robocasa is installed in the harness's environment, not in .venv-robosuite
    with pytest.raises(EnvChildError, match=rf"env child \(pid \d+, {re.escape(env_python)}\) "
                                            r"cannot serve suite 'robocasa365-atomic-seen': "
                                            r"PluginError: unknown suite"):
        RemoteSuite("robocasa365-atomic-seen", env_python)


def mail(*args: str, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mail_sdk.cli", *args], capture_output=True,
                          text=True, timeout=900, **kw)


def test_scenes_and_check_env_run_in_the_env_python(env_python, tmp_path):
    r = mail("scenes", "verify", "embedded", "--env-python", env_python)
    assert r.returncode == 0 and "embedded: all 500 scenes verified" in r.stdout, r.stderr
    (tmp_path / "env.yaml").write_text("suite: embedded\ntask: Lift\n")
    r = mail("check", "env", "robosuite", "--suite", "embedded", "--tasks", "Lift",
             "--config", str(tmp_path / "env.yaml"), "--env-python", env_python)
    assert r.returncode == 0 and "all checks passed" in r.stdout, r.stdout + r.stderr


def _wait_for_rollouts(store: Path, n: int, timeout: float = 600) -> None:
    """Until ``store`` holds ``n`` committed rollouts (a kill after a fixed sleep can land after
    a fast machine has finished the run)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=1) as db:
                if db.execute("SELECT COUNT(*) FROM rollouts").fetchone()[0] >= n:
                    return
        except sqlite3.OperationalError:  # not created yet
            pass
        time.sleep(0.05)
    raise AssertionError(f"{store} did not reach {n} rollouts within {timeout} s")


@pytest.mark.slow
def test_mail_run_with_env_python_same_outcomes_and_a_killed_child(env_python, tmp_path,
                                                                   store_contents, env_child):
    """The issue's bar: `mail run examples/arms/embedded.yaml --tasks Lift --scenes 1
    --env-python .venv-robosuite/bin/python` gives the same store as without the flag (one arm,
    healthy + 9 cells); killing the child mid-rollout records an errored rollout with the cause,
    and a resumed run completes."""
    base = ["run", str(ROOT / "examples/arms/embedded.yaml"), "--tasks", "Lift", "--scenes", "1",
            "--arms", "Base", "--cells", "all", "--workers", "1", "--no-progress"]
    r = mail(*base, "--store", str(tmp_path / "local.sqlite"))
    assert r.returncode == 0, r.stderr
    remote = [*base, "--store", str(tmp_path / "remote.sqlite"), "--env-python", env_python]
    proc = subprocess.Popen([sys.executable, "-m", "mail_sdk.cli", *remote], text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    pid = env_child("Lift")
    _wait_for_rollouts(tmp_path / "remote.sqlite", 2)  # mid-run: 8 rollouts still to go
    os.kill(pid, signal.SIGKILL)
    out, err = proc.communicate(timeout=900)
    assert proc.returncode == 4, out + err
    assert re.search(rf"env child \(pid {pid}, {re.escape(env_python)}\) died during \w+ at "
                     r"step \d+: exit code -9", out), out
    r = mail(*remote, "--retry-errored")
    assert r.returncode == 0, r.stdout + r.stderr
    assert store_contents(tmp_path / "remote.sqlite") == store_contents(tmp_path / "local.sqlite")
    assert r.stdout.split("store:")[0].strip() != ""
