"""``mail run``: bad input, an end-to-end run, kill -9 at random moments then resume, and the
Ray backend against the local pool."""

import os
import random
import signal
import subprocess
import sys
import time

import pytest

from mail_sdk.bench.execution import RayExecutor
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import ResultsStore
from mail_sdk.cli import main

ARMS = """arms:
  - name: servo
    policy: {name: toy-servo}
  - name: servo+hold
    policy: {name: toy-servo, config: {noise: 0.04}}
    routes:
      wrist: {predictor: {name: toy-hold}, gate: {name: toy-age, config: {max_age: 16}}}
      all_vision: {predictor: {name: toy-hold}, gate: {name: toy-age}}
"""


def outcomes(kit, recs):
    return sorted((r.key, str(sorted(kit.outcome(r).items()))) for r in recs)


def test_invalid_arms_file_is_one_error_naming_arm_and_field(toy, tmp_path, capsys):
    p = tmp_path / "arms.yaml"
    p.write_text(ARMS.replace("name: toy-age, config", "name: toy-agee, config"))
    assert main(["run", str(p), "--suite", "toy", "--store", str(tmp_path / "s.sqlite")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: arm 'servo+hold': routes.wrist.gate.name: unknown gate "
                          "'toy-agee'. Did you mean 'toy-age'?")
    assert not (tmp_path / "s.sqlite").exists()  # nothing ran
    p.write_text(ARMS)
    assert main(["run", str(p), "--suite", "toy", "--faults", "smudge:wrist@0.3"]) == 1
    assert "fault operator 'smudge:wrist@0.3': unknown operator 'smudge'" in capsys.readouterr().err
    assert main(["run", str(p), "--suite", "toy", "--cells", "X30"]) == 1
    assert "unknown cell 'X30'" in capsys.readouterr().err
    assert main(["run", str(p), "--suite", "toy", "--policy-gpus", "1"]) == 1
    assert "error: --policy-gpus needs --backend ray" in capsys.readouterr().err
    assert main(["run", str(p), "--suite", "toy", "--gpu-predictors", "flow"]) == 1
    assert "--gpu-hosts and --gpu-predictors need --policy-gpus" in capsys.readouterr().err


def test_cli_run_end_to_end_and_resume(toy, tmp_path, capsys):
    p = tmp_path / "arms.yaml"
    p.write_text(ARMS)
    args = ["run", str(p), "--suite", "toy", "--tasks", "reach", "--scenes", "2", "--workers",
            "0", "--store", str(tmp_path / "s.sqlite"), "--faults", "blackout:wrist@0.3"]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "arm 'servo'" in out and "W30" in out and "aux blackout:wrist@0.30" in out
    with ResultsStore(tmp_path / "s.sqlite", readonly=True) as st:
        n = len(st.rollouts()) + len(st.aux_rollouts())
        assert n == 2 * (2 + 10 * sum(r.success for r in st.rollouts() if r.cell is None) // 2)
        assert st.runs()[0]["config"]["faults"] == ["blackout:wrist@0.30"]
    assert main(args) == 0
    assert "(0 rollouts run this time" in capsys.readouterr().out


def _run_cli(arms, store):
    return subprocess.Popen(
        [sys.executable, "-m", "mail_sdk.cli", "run", str(arms), "--suite", "toy-slow",
         "--scenes", "6", "--workers", "2", "--store", str(store), "--no-progress"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)


@pytest.mark.slow
def test_kill_minus_nine_at_random_moments_then_resume(toy, kit, tmp_path):
    p = tmp_path / "arms.yaml"
    p.write_text(ARMS)
    # Reference: one uninterrupted run (the same env without the per-step sleep).
    with ResultsStore(tmp_path / "ref.sqlite") as st:
        from mail_sdk.arms import load_arms

        run_bench(load_arms(p), st, BenchConfig(suite="toy", scenes=6, workers=0), manager=toy)
        ref = outcomes(kit, st.rollouts())
    store = tmp_path / "killed.sqlite"
    rng = random.Random(20261201)
    kills, mid_run, counts = 0, 0, [0]
    while kills < 10:
        proc = _run_cli(p, store)
        t0, before = time.time(), kit.committed(store)
        # Two kills at a random time (mostly during start-up), the others once a random
        # number of new rollouts is committed, plus a random few ms: mid-rollout, mid-write.
        deadline = t0 + rng.uniform(0.1, 1.5) if kills < 2 else None
        target = before + rng.randint(1, 6)
        while proc.poll() is None:
            if (deadline and time.time() > deadline) or (not deadline and
                                                         kit.committed(store) >= target):
                break
            time.sleep(0.01)
        finished = proc.poll() is not None
        if not finished:
            time.sleep(rng.uniform(0.0, 0.05))
            os.killpg(proc.pid, signal.SIGKILL)  # the driver and its workers, no cleanup
            proc.wait()
            kills += 1
        n = 0
        if store.exists():  # a kill during start-up leaves no file, or an empty one
            with ResultsStore(store) as st:  # the driver is dead: opening for write is safe
                assert st.integrity() == "ok"
                keys = [r.key for r in st.rollouts()]
                assert len(keys) == len(set(keys))  # never double-counted
                n = len(keys)
        assert n >= counts[-1]  # committed rollouts are never lost
        if not finished and counts[-1] < n < len(ref):
            mid_run += 1
        counts.append(n)
        if finished:
            assert proc.returncode == 0, proc.stderr.read().decode()
            break
    proc = _run_cli(p, store)  # the final resume
    assert proc.wait(timeout=120) == 0, proc.stderr.read().decode()
    with ResultsStore(store, readonly=True) as st:
        assert st.integrity() == "ok"
        assert outcomes(kit, st.rollouts()) == ref
        assert len(st.runs()) <= len(counts)  # every invocation that got going is recorded
    assert kills >= 10 and mid_run >= 8, counts


@pytest.mark.slow
def test_ray_backend_gives_the_same_outcomes_as_the_local_pool(toy, kit, tmp_path):
    from mail_sdk.arms import parse_arms
    import yaml

    arms = parse_arms(yaml.safe_load(ARMS))
    cfg = dict(suite="toy", tasks=("reach",), scenes=3, faults=("stale:all@0.3:delay=4",))
    with ResultsStore(tmp_path / "local.sqlite") as st:
        run_bench(arms, st, BenchConfig(workers=2, **cfg), manager=toy)
        local = outcomes(kit, st.rollouts() + [r for _, r in st.aux_rollouts()])
    ex = RayExecutor(2)
    try:
        with ResultsStore(tmp_path / "ray.sqlite") as st:
            s = run_bench(arms, st, BenchConfig(backend="ray", workers=2, **cfg), manager=toy,
                          executor=ex)
            remote = outcomes(kit, st.rollouts() + [r for _, r in st.aux_rollouts()])
    finally:
        ex.shutdown()
    assert s.exit_code == 0 and len(local) > 10 and remote == local


@pytest.mark.slow
def test_ctrl_c_stops_cleanly_and_leaves_the_store_resumable(toy, tmp_path):
    p = tmp_path / "arms.yaml"
    p.write_text(ARMS)
    store = tmp_path / "c.sqlite"
    cmd = [sys.executable, "-m", "mail_sdk.cli", "run", str(p), "--suite", "toy-slow",
           "--scenes", "4", "--workers", "2", "--store", str(store)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.time() + 60
    n = 0
    while n == 0 and time.time() < deadline:  # wait until rollouts are being stored
        time.sleep(0.2)
        if store.exists():
            with ResultsStore(store) as st:
                n = len(st.rollouts())
    os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C sends
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 130
    assert "interrupted: re-run the same command to resume" in err.decode()
    assert "Traceback" not in err.decode()
    with ResultsStore(store) as st:
        assert st.integrity() == "ok" and st.runs()[-1]["summary"]["interrupted"]
        partial = len(st.rollouts())
    assert subprocess.run(cmd + ["--no-progress"], capture_output=True, timeout=120).returncode == 0
    with ResultsStore(store) as st:
        done = st.rollouts()
    assert partial < len(done) and len({r.key for r in done}) == len(done)
