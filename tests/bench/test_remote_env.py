"""A suite behind the Env protocol over a local socket (mail_sdk.remote_env, issue 14): the
wire format, identical stores in-process and in a child process, render-on-query in the child,
and one clear error for each kind of bad child. The child here is this interpreter started
again (the toy plugin is on its path); envs/robosuite/tests/test_remote_env.py runs the embedded
suite in a second virtual environment."""

import collections
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mail_sdk import Forkable, Instructed, make_suite
from mail_sdk.bench.engine import Worker, run_rollout
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import ResultsStore
from mail_sdk.remote_env import EnvChildError, RemoteSuite, pack, unpack
from mail_sdk.types import Cell
from mail_thirdparty_fixture.toybench import CAMERAS

PY = sys.executable
CELLS3 = tuple(Cell.parse(c) for c in ("W30", "T45", "B60"))


def test_arrays_cross_as_dtype_shape_bytes_and_nothing_else_does():
    for a in (np.arange(12, dtype=np.float32).reshape(3, 4), np.zeros((2, 0, 3), np.uint8),
              np.array(7, dtype=">i8"), np.array([True, False]), np.linspace(0, 1, 5)):
        b = unpack(pack({"x": a}))["x"]
        assert b.dtype == a.dtype and b.shape == a.shape and np.array_equal(a, b)
        assert b.flags.writeable
    assert unpack(pack({"s": b"\x00\xff", "n": np.float64(0.5)})) == {"s": b"\x00\xff", "n": 0.5}
    with pytest.raises(TypeError, match="only numeric arrays"):
        pack(np.array([object()]))
    with pytest.raises(TypeError, match="cannot send set"):  # never a pickle fallback
        pack({1, 2})


def _toy_run(toy, kit, tmp_path, name, **over):
    arms = [kit.arm("servo"), kit.arm("servo+hold", config={"noise": 0.04}, routes={
        "wrist": {"predictor": {"name": "toy-hold"}, "gate": {"name": "toy-age"}}})]
    cfg = dict(suite="toy", tasks=("reach",), scenes=2, cells=CELLS3,
               faults=("stale:all@0.30:delay=5",), workers=0)
    cfg.update(over)
    with ResultsStore(tmp_path / name) as st:
        summary = run_bench(arms, st, BenchConfig(**cfg), manager=toy)
    return summary, tmp_path / name


def test_a_child_interpreter_gives_the_same_store(toy, kit, tmp_path, store_contents):
    """Outcomes, steps, executed actions and state-digest traces are identical in-process and
    with the suite in a child process; the pool worker inherits --env-python."""
    local, a = _toy_run(toy, kit, tmp_path, "local.sqlite")
    remote, b = _toy_run(toy, kit, tmp_path, "remote.sqlite", env_python=PY, workers=1)
    assert local.exit_code == remote.exit_code == 0
    assert store_contents(a) == store_contents(b) and len(store_contents(a)) == 2 * 2 * 5
    assert "MAIL_ENV_PYTHON" not in os.environ  # the override ends with the run


def _rollouts(suite, kit, cells):
    """Run the healthy rollout and ``cells`` of scene 0 on ``suite``'s env; (job, t_f) each."""
    arm = kit.arm("servo")
    env = suite.make_env("reach")
    worker = Worker()
    policy = worker._plugin("policies", arm.policy)
    out = []
    try:
        h = run_rollout(env, policy, worker.router(arm, CAMERAS, env.spec), kit.job(arm))
        out.append((None, None))
        for c in cells:
            job = kit.job(arm, condition=c.condition.value, onset=c.onset,
                          t_healthy=h.record.t_healthy)
            out.append((c, run_rollout(env, policy, worker.router(arm, CAMERAS, env.spec),
                                       job).record.t_f))
    finally:
        env.close()
    return out


def _renders(log: Path) -> list[tuple[str, int]]:
    return [(c, int(s)) for c, s in (line.split() for line in log.read_text().splitlines())]


def test_a_lost_camera_is_never_rendered_in_the_child_either(toy, kit, tmp_path):
    """Render-on-query across the boundary (§3.2, leakage guard): the child renders exactly the
    frames the in-process env renders, and never a camera of the lost role after onset."""
    from mail_thirdparty_fixture.toybench import ToySuite

    logs = {}
    for where in ("local", "child"):
        logs[where] = tmp_path / f"{where}.log"
        config = {"render_log": str(logs[where])}
        suite = (ToySuite(ToySuite.Config(**config)) if where == "local"
                 else RemoteSuite("toy", PY, config))
        runs = _rollouts(suite, kit, CELLS3)
    local, child = _renders(logs["local"]), _renders(logs["child"])
    assert child == local and len(child) > 50
    per_camera = collections.Counter(c for c, _ in child)
    assert set(per_camera) == {c.name for c in CAMERAS}
    # the rollouts ran one after another: split the child's log at each reset (step 0)
    starts = [i for i, (_, s) in enumerate(child) if s == 0 and (i == 0 or child[i - 1][1] != 0)]
    segments = [child[a:b] for a, b in zip(starts, starts[1:] + [len(child)])]
    assert len(segments) == len(runs)
    for (cell, t_f), seg in zip(runs, segments):
        if cell is None:
            continue
        lost = {c.name for c in CAMERAS if cell.condition.value == "B" or
                c.role.value == {"W": "wrist", "T": "third_person"}[cell.condition.value]}
        assert not [r for r in seg if r[0] in lost and r[1] >= t_f], cell.name
        assert [r for r in seg if r[0] in lost and r[1] < t_f]  # it was rendered before


def test_a_declared_interpreter_serves_the_suite_without_flags(toy, monkeypatch):
    suite = make_suite("toy-elsewhere")
    assert isinstance(suite, RemoteSuite) and suite.python == PY
    env = suite.make_env("reach")
    try:
        assert isinstance(env, Forkable) and not isinstance(env, Instructed)
        env.reset(suite.scenes("reach")[3])
        d = env.state_digest()
        snap = env.snapshot()
        env.step(np.ones(7))
        assert env.state_digest() != d
        env.restore(snap)
        assert env.state_digest() == d
    finally:
        env.close()
    monkeypatch.setenv("MAIL_ENV_PYTHON", "in-process")
    assert type(make_suite("toy-elsewhere")).__name__ == "ToySuite"


# -- bad input: one clear error each, naming the interpreter --------------------------------

def test_a_missing_interpreter(toy, tmp_path):
    with pytest.raises(EnvChildError, match=r"env python .*/nope/bin/python for suite 'toy' "
                                            r"does not exist or is not executable"):
        RemoteSuite("toy", str(tmp_path / "nope/bin/python"))


def test_an_interpreter_without_the_sdk(toy, tmp_path):
    bare = tmp_path / "bare"
    import venv

    venv.create(bare, with_pip=False)
    with pytest.raises(EnvChildError) as e:
        RemoteSuite("toy", str(bare / "bin/python"))
    assert f"{bare}/bin/python has no mail_sdk (the SDK) installed" in str(e.value)
    assert "No module named 'mail_sdk'" in str(e.value)


def test_an_interpreter_without_the_plugin(toy, monkeypatch):
    monkeypatch.setenv("MAIL_DISABLE_PLUGIN_AUTOLOAD", "1")  # the child loads no plugin
    with pytest.raises(EnvChildError, match=rf"env child \(pid \d+, {re.escape(PY)}\) cannot "
                                            r"serve suite 'toy': PluginError: unknown suite "
                                            r"'toy'"):
        RemoteSuite("toy", PY)


def test_another_sdk_version(toy, tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text("import mail_sdk\nmail_sdk.__version__ = '0.0.9'\n")
    other = tmp_path / "python"
    other.write_text(f"#!/bin/sh\nPYTHONPATH={site}:$PYTHONPATH exec {PY} \"$@\"\n")
    other.chmod(0o755)
    with pytest.raises(EnvChildError, match=rf"env child \(pid \d+, {re.escape(str(other))}\) "
                                            r"speaks env protocol 1 of mail-sdk 0\.0\.9; this "
                                            r"harness speaks protocol 1 of mail-sdk 0\.1\.0"):
        RemoteSuite("toy", str(other))


def test_another_scene_store(toy):
    with pytest.raises(EnvChildError, match=rf"suite 'toy' in {re.escape(PY)} serves frozen "
                                            r"scenes with store digest \(no store\), but this "
                                            r"harness expects 0123"):
        RemoteSuite("toy", PY, expect_digest="0123")


def test_a_hanging_child_is_killed_after_the_call_timeout(toy):
    suite = RemoteSuite("toy", PY, {"step_delay": 30.0}, call_timeout=0.5)
    env = suite.make_env("reach")
    env.reset(suite.scenes("reach")[0])
    t0 = time.monotonic()
    with pytest.raises(EnvChildError, match=rf"env child \(pid {env.pid}, {re.escape(PY)}\) did "
                                            r"not answer step within 0\.5 s at step 0; killed"):
        env.step(np.zeros(7))
    assert time.monotonic() - t0 < 5
    assert env.child.proc.poll() is not None
    env.close()


def _kill_when_held(marker: Path, killed: list) -> threading.Thread:
    """Kill -9 the env child that wrote its pid to ``marker`` (MAIL_TOY_HOLD) and hangs."""

    def run():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if marker.exists() and marker.read_text():
                pid = int(marker.read_text())
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)
                return
            time.sleep(0.01)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_a_child_killed_mid_rollout_is_an_errored_rollout_and_a_resumed_run_completes(
        toy, kit, tmp_path, store_contents, monkeypatch):
    arms = [kit.arm("servo")]
    cfg = dict(suite="toy-slow", tasks=("reach",), scenes=4, cells=CELLS3, workers=0)
    with ResultsStore(tmp_path / "local.sqlite") as st:
        run_bench(arms, st, BenchConfig(**cfg), manager=toy)
    killed: list[int] = []
    monkeypatch.setenv("MAIL_TOY_HOLD", str(tmp_path / "held"))  # the children inherit it
    watcher = _kill_when_held(tmp_path / "held", killed)
    with ResultsStore(tmp_path / "remote.sqlite") as st:
        s = run_bench(arms, st, BenchConfig(**cfg, env_python=PY), manager=toy)
    watcher.join()
    assert killed and s.exit_code == 4
    (err,) = [e["error"] for e in s.errored]
    assert re.search(rf"env child \(pid {killed[0]}, {re.escape(PY)}\) died during "
                     r"(step|render|proprio|state_digest|success|reset) at step \d+: exit code -9",
                     err), err
    assert len(s.errored) == 1 and s.ran > 1  # the next rollout got a fresh child
    with ResultsStore(tmp_path / "remote.sqlite") as st:
        assert st.integrity() == "ok"
        s = run_bench(arms, st, BenchConfig(**cfg, env_python=PY, retry_errored=True),
                      manager=toy)
    assert s.exit_code == 0
    assert store_contents(tmp_path / "remote.sqlite") == store_contents(tmp_path / "local.sqlite")


def test_a_run_whose_child_hangs_records_errored_rollouts_and_resumes(
        toy, kit, tmp_path, store_contents, monkeypatch):
    arms = [kit.arm("servo")]
    cfg = dict(suite="toy-slow", tasks=("reach",), scenes=1, cells=CELLS3[:1], workers=0)
    monkeypatch.setenv("MAIL_ENV_CALL_TIMEOUT", "0.001")  # 2 ms steps: every one hangs
    with ResultsStore(tmp_path / "remote.sqlite") as st:
        s = run_bench(arms, st, BenchConfig(**cfg, env_python=PY), manager=toy)
    assert s.exit_code == 4
    assert "within 0.001 s" in s.errored[0]["error"] and "killed it" in s.errored[0]["error"]
    monkeypatch.delenv("MAIL_ENV_CALL_TIMEOUT")
    with ResultsStore(tmp_path / "remote.sqlite") as st:
        assert st.integrity() == "ok"
        assert run_bench(arms, st, BenchConfig(**cfg, env_python=PY, retry_errored=True),
                         manager=toy).exit_code == 0
    with ResultsStore(tmp_path / "local.sqlite") as st:
        run_bench(arms, st, BenchConfig(**cfg), manager=toy)
    assert store_contents(tmp_path / "remote.sqlite") == store_contents(tmp_path / "local.sqlite")


def test_a_child_that_never_connects(toy, tmp_path, monkeypatch):
    silent = tmp_path / "python"
    silent.write_text("#!/bin/sh\nexec sleep 60\n")
    silent.chmod(0o755)
    monkeypatch.setenv("MAIL_ENV_START_TIMEOUT", "1")
    t0 = time.monotonic()
    with pytest.raises(EnvChildError, match=rf"env child \(pid \d+, {re.escape(str(silent))}\) "
                                            r"did not connect within 1 s"):
        RemoteSuite("toy", str(silent))
    assert time.monotonic() - t0 < 5


def test_mail_run_with_a_bad_env_python_is_one_error_and_the_store_is_untouched(
        toy, tmp_path, capsys, store_contents):
    from mail_sdk.cli import main

    arms = tmp_path / "arms.yaml"
    arms.write_text("arms:\n  - name: servo\n    policy: {name: toy-servo}\n")
    store = tmp_path / "s.sqlite"
    args = ["run", str(arms), "--suite", "toy", "--tasks", "reach", "--cells", "W30",
            "--workers", "0", "--store", str(store)]
    assert main([*args, "--scenes", "1"]) == 0
    before = store_contents(store)
    capsys.readouterr()
    assert main([*args, "--scenes", "2", "--env-python", str(tmp_path / "nope")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: env python {tmp_path / 'nope'} for suite 'toy' does not "
                          "exist") and "\n" not in err
    assert store_contents(store) == before and len(before) == 2
    with ResultsStore(store, readonly=True) as st:
        assert st.integrity() == "ok"
