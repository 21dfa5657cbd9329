"""Runs that survive hung plugins, signals, a second run and bad input (issue 22).

Real worker processes, real SQLite files, the toy suite (a real installed plugin) and its
deliberately hanging ``toy-stall`` policy and ``toy-stall-hold`` predictor.
"""

import contextlib
import os
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from mail_sdk.arms import parse_arms
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import APPLICATION_ID, ResultsStore, StoreError
from mail_sdk.cli import main

SERVO = """  - name: servo
    policy: {name: toy-servo}
"""


def arms_file(tmp_path, text):
    p = tmp_path / "arms.yaml"
    p.write_text("arms:\n" + text)
    return p


def one_line(err: str) -> str:
    """The error output: exactly one line, no traceback."""
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def cells(*names):
    from mail_sdk.types import Cell

    return tuple(Cell.parse(n) for n in names)


# -- deadlines ----------------------------------------------------------------------------

STALL = """  - name: stall
    policy: {name: toy-stall, config: {stall_in: act, at_query: 2}}
    deadlines: {policy: 1}
"""


def test_a_hanging_policy_errors_its_rollouts_and_the_other_arm_completes(toy, tmp_path, capsys):
    p = arms_file(tmp_path, STALL + SERVO)
    store = tmp_path / "s.sqlite"
    t0 = time.monotonic()
    code = main(["run", str(p), "--suite", "toy", "--tasks", "reach", "--scenes", "2",
                 "--cells", "W30,B60", "--workers", "2", "--store", str(store), "--no-progress"])
    wall = time.monotonic() - t0
    assert code == 4  # errored rollouts, not a frozen run
    with ResultsStore(store, readonly=True) as st:
        recs = st.rollouts()
    stall = [r for r in recs if r.arm == "stall"]
    assert [r.status for r in stall] == ["errored", "errored"]  # both healthy rollouts
    assert stall[0].error == (
        "policy.act at query 2 (step 16): policy 'toy-stall': act() did not return within its "
        "deadline of 1 s (deadlines.policy of arm 'stall'); the worker process was killed and "
        "replaced")
    assert all(r.wall_s >= 1.0 for r in stall)  # ended at its deadline, not before
    # the other arm ran everything, with the outcomes of a run without the hung arm
    with ResultsStore(tmp_path / "ref.sqlite") as st:
        run_bench(parse_arms([{"name": "servo", "policy": {"name": "toy-servo"}}]), st,
                  BenchConfig(suite="toy", tasks=("reach",), scenes=2,
                              cells=cells("W30", "B60"), workers=0), manager=toy)
        ref = sorted((r.key, r.status, r.success, r.steps) for r in st.rollouts())
    got = sorted((r.key, r.status, r.success, r.steps) for r in recs if r.arm == "servo")
    assert got == ref and len(got) >= 2
    assert wall < 60
    out = capsys.readouterr().out
    assert "ERRORED: 2 rollout(s)" in out and "deadline of 1 s" in out


@pytest.mark.slow
def test_a_hanging_policy_on_a_ray_actor_is_interrupted_at_its_deadline(toy, tmp_path, capsys):
    """On Ray the actor enforces the deadline itself (engine.Watch): the rollout errors with
    the same message, the actor goes on, the other arm completes."""
    pytest.importorskip("ray")
    p = arms_file(tmp_path, STALL + SERVO)
    store = tmp_path / "s.sqlite"
    code = main(["run", str(p), "--suite", "toy", "--tasks", "reach", "--scenes", "2",
                 "--cells", "W30", "--workers", "2", "--backend", "ray", "--store", str(store),
                 "--no-progress"])
    assert code == 4
    with ResultsStore(store, readonly=True) as st:
        recs = st.rollouts()
    stall = [r for r in recs if r.arm == "stall"]
    assert [r.status for r in stall] == ["errored", "errored"]
    assert stall[0].error == (
        "policy.act at query 2 (step 16): policy 'toy-stall': act() did not return within its "
        "deadline of 1 s (deadlines.policy of arm 'stall')")
    servo = [r for r in recs if r.arm == "servo"]
    assert servo and all(r.status == "ok" for r in servo)
    assert "deadline of 1 s" in capsys.readouterr().out


def test_a_hanging_policy_in_this_process_is_interrupted_at_its_deadline(toy, kit):
    arm = kit.arm("stall", "toy-stall", {"stall_in": "reset"}, deadlines={"policy": 0.5})
    from mail_sdk.bench.engine import Worker

    w = Worker(toy)
    t0 = time.monotonic()
    res = w.run(kit.job(arm))
    assert 0.5 <= time.monotonic() - t0 < 3
    assert res.record.status == "errored"
    assert res.record.error == ("policy.reset: policy 'toy-stall': reset() did not return "
                                "within its deadline of 0.5 s (deadlines.policy of arm 'stall')")
    ok = w.run(kit.job(kit.arm("servo")))  # the worker goes on with fresh plugins
    assert ok.record.status == "ok"
    w.close()
    assert signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None)  # handler restored


def test_a_hanging_predictor_errors_the_fault_rollout_naming_the_predictor(toy, kit, tmp_path):
    route = {"predictor": {"name": "toy-stall-hold"}, "gate": {"name": "toy-age"}}
    arm = kit.arm("hold", routes={"wrist": route}, deadlines={"predictor": 0.5})
    with ResultsStore(tmp_path / "s.sqlite") as st:
        s = run_bench([arm], st, BenchConfig(suite="toy", tasks=("reach",), scenes=1,
                                             cells=cells("W30", "T30"), workers=1),
                      manager=toy)
        recs = {r.cell.name if r.cell else "H": r for r in st.rollouts()}
    assert recs["H"].status == "ok" and recs["T30"].status == "ok"  # no wrist route used
    w = recs["W30"]
    assert w.status == "errored" and w.error.startswith("routing at query ")
    assert ("predictor 'toy-stall-hold': predict() did not return within its deadline of "
            "0.5 s (deadlines.predictor of arm 'hold'); the worker process was killed") in w.error
    assert s.exit_code == 4


def test_deadlines_are_not_part_of_the_arm_digest():
    a, b = parse_arms([{"name": "a", "policy": {"name": "p"}},
                       {"name": "b", "policy": {"name": "p"}, "deadlines": {"gate": 1}}])
    assert a.model_copy(update={"name": "b"}).digest == b.digest
    assert b.deadlines.gate == 1 and b.deadlines.policy == a.deadlines.policy == 120


# -- SIGTERM and a second run on one store ------------------------------------------------

ARMS = """  - name: servo
    policy: {name: toy-servo}
  - name: servo+hold
    policy: {name: toy-servo, config: {noise: 0.04}}
    routes:
      wrist: {predictor: {name: toy-hold}, gate: {name: toy-age, config: {max_age: 16}}}
"""


def _cli(arms, store, *extra):
    return [sys.executable, "-m", "mail_sdk.cli", "run", str(arms), "--suite", "toy-slow",
            "--scenes", "4", "--workers", "1", "--store", str(store), "--no-progress", *extra]


def _wait_rows(kit, store, proc, n=1, timeout=60):
    deadline = time.time() + timeout
    while kit.committed(store) < n and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()


@pytest.mark.slow
def test_sigterm_ends_a_run_like_ctrl_c(toy, kit, tmp_path):
    p = arms_file(tmp_path, ARMS)
    store = tmp_path / "t.sqlite"
    proc = subprocess.Popen(_cli(p, store), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            start_new_session=True)
    _wait_rows(kit, store, proc, 3)
    os.killpg(proc.pid, signal.SIGTERM)  # what Slurm sends to the job step (all processes)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err.decode()
    assert "arm 'servo'" in out.decode()  # the summary is printed
    assert "interrupted: re-run the same command to resume" in err.decode()
    assert "Traceback" not in err.decode()
    with ResultsStore(store, readonly=True) as st:
        assert st.integrity() == "ok"
        assert st.runs()[-1]["summary"]["interrupted"]
        partial = st.rollouts()
    assert not [r for r in partial if r.status == "errored"]  # killed workers are not errors
    done = subprocess.run(_cli(p, store), capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr.decode()
    with ResultsStore(store, readonly=True) as st:
        final = st.rollouts()
    assert len(partial) < len(final) and len({r.key for r in final}) == len(final)
    assert {r.key for r in partial} <= {r.key for r in final}


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_group_while_workers_start_kills_none_of_them(sig):
    # Ctrl-C reaches the whole process group, Slurm's SIGTERM every process: a worker still
    # importing must neither die nor print a traceback (the driver decides what happens).
    script = f"""
import os, signal, time
from mail_sdk.bench.execution import LocalPoolExecutor
if __name__ == "__main__":
    ex = LocalPoolExecutor(2)
    signal.signal({int(sig)}, signal.SIG_IGN)  # this driver stays to look
    os.killpg(0, {int(sig)})  # while the spawned workers are still importing
    time.sleep(3)
    print(all(p.proc.is_alive() for p in ex._procs))
    ex.shutdown()
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=60, start_new_session=True)
    assert out.stdout.strip() == "True" and "Traceback" not in out.stderr, out.stderr


@pytest.mark.slow
def test_a_second_run_on_the_same_store_refuses_with_one_line(toy, kit, tmp_path):
    p = arms_file(tmp_path, ARMS)
    store = tmp_path / "shared.sqlite"
    first = subprocess.Popen(_cli(p, store), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _wait_rows(kit, store, first)
    second = subprocess.run(_cli(p, store), capture_output=True, timeout=60)
    assert second.returncode == 1
    line = one_line(second.stderr.decode())
    assert line.startswith(f"error: {store} is being written by another run (pid {first.pid} ")
    assert line.endswith("wait for it to finish, or use another --store")
    assert first.wait(timeout=120) == 0, first.stderr.read().decode()
    with ResultsStore(store, readonly=True) as st:
        recs = st.rollouts()
        assert len(st.runs()) == 1  # the refused run recorded nothing
    assert len({r.key for r in recs}) == len(recs)
    # once the first has finished, the same command resumes (and finds nothing to do)
    again = subprocess.run(_cli(p, store), capture_output=True, timeout=60)
    assert again.returncode == 0 and b"(0 rollouts run this time" in again.stdout


# -- cells, options, files ----------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["--cells", "W31"], "error: --cells: not an official cell: W31; the cells are W30, W45, "
                         "W60, T30, T45, T60, B30, B45, B60"),
    (["--cells", "W30,T50"], "error: --cells: not an official cell: T50;"),
    (["--scenes", "0"], "error: --scenes: Input should be greater than 0 (got 0)"),
    (["--scenes", "-1"], "error: --scenes: Input should be greater than 0 (got -1)"),
    (["--workers", "-1"], "error: --workers: Input should be greater than or equal to 0 "
                          "(got -1)"),
    (["--tasks", "reahc"], "error: suite 'toy' has no task 'reahc'. Did you mean 'reach'?"),
])
def test_bad_options_are_one_line_naming_the_flag_and_create_no_store(toy, tmp_path, capsys,
                                                                      argv, message):
    p = arms_file(tmp_path, SERVO)
    store = tmp_path / "runs" / "s.sqlite"
    assert main(["run", str(p), "--suite", "toy", "--store", str(store), "--workers", "0",
                 *argv]) == 1
    assert one_line(capsys.readouterr().err).startswith(message)
    assert not store.exists() and not list(store.parent.glob("*"))


def test_an_arm_whose_policy_cannot_be_made_fails_before_the_run(toy, tmp_path, capsys):
    p = arms_file(tmp_path, SERVO + """  - name: ref
    policy: {name: toy-stall, config: {broken: true}}
""")
    store = tmp_path / "s.sqlite"
    assert main(["run", str(p), "--suite", "toy", "--scenes", "1", "--workers", "0",
                 "--store", str(store)]) == 1
    assert one_line(capsys.readouterr().err) == (
        "error: arm 'ref': policy: policy 'toy-stall' (plugin 'toybench'): constructor raised "
        "FileNotFoundError: checkpoint 'nope' not found")
    assert not store.exists()  # no store is tied to the wrong definition


def test_a_policy_that_hangs_when_made_fails_the_run_at_its_deadline(toy, tmp_path, capsys):
    p = arms_file(tmp_path, SERVO + """  - name: slow
    policy: {name: toy-stall, config: {stall_in: make}}
    deadlines: {policy: 0.5}
""")
    store = tmp_path / "s.sqlite"
    t0 = time.monotonic()
    assert main(["run", str(p), "--suite", "toy", "--scenes", "1", "--workers", "2",
                 "--store", str(store)]) == 1
    assert time.monotonic() - t0 < 10
    assert one_line(capsys.readouterr().err) == (
        "error: arm 'slow': policy: cannot make 'toy-stall': setup: policy 'toy-stall': make() "
        "did not return within its deadline of 0.5 s (deadlines.policy of arm 'slow')")
    assert not store.exists()


def test_an_onset_with_more_than_six_decimals_is_not_rerun_on_resume(toy, tmp_path, capsys):
    p = arms_file(tmp_path, SERVO)
    args = ["run", str(p), "--suite", "toy", "--tasks", "reach", "--scenes", "1", "--cells",
            "none", "--faults", "blackout:wrist@0.3333333", "--workers", "0", "--store",
            str(tmp_path / "s.sqlite")]
    assert main(args) == 0
    assert "(2 rollouts run this time" in capsys.readouterr().out
    assert main(args) == 0
    assert "(0 rollouts run this time" in capsys.readouterr().out
    with ResultsStore(tmp_path / "s.sqlite", readonly=True) as st:
        (fault, rec), = st.aux_rollouts()
    assert fault == "blackout:wrist@0.333333" and rec.onset == 0.333333


# -- store files ---------------------------------------------------------------------------

def _sqlite_file(path, sql):
    db = sqlite3.connect(path)
    db.executescript(sql)
    db.commit()
    db.close()
    return path.read_bytes()


def _good_store(toy, path):
    with ResultsStore(path) as st:
        run_bench(parse_arms([{"name": "servo", "policy": {"name": "toy-servo"}}]), st,
                  BenchConfig(suite="toy", tasks=("reach",), scenes=4, cells=(), workers=0),
                  manager=toy)
    return path.read_bytes()


def _bad_store(kind, path, toy):
    """Make ``path`` a bad store of ``kind``; returns what must stay exactly as it is."""
    if kind == "folder":
        path.mkdir()
        return None
    if kind == "under a file":
        path.parent.write_text("a file, not a folder")
        return None
    if kind == "random bytes":
        path.write_bytes(os.urandom(8192))
    elif kind == "foreign database":
        _sqlite_file(path, "CREATE TABLE patients (id INTEGER PRIMARY KEY, name TEXT);"
                           "INSERT INTO patients VALUES (1, 'x');")
    elif kind == "clashing table":
        _sqlite_file(path, "CREATE TABLE rollouts (id INTEGER PRIMARY KEY, what TEXT);")
    elif kind in ("truncated", "page-trashed"):
        data = _good_store(toy, path)
        if kind == "truncated":
            data = data[: len(data) // 2 + 100]
        else:  # every page after the schema page overwritten with garbage
            data = data[:4096] + bytes((i * 7 + 3) % 256 for i in range(len(data) - 4096))
        path.write_bytes(data)
    return path.read_bytes()


BAD = ["folder", "under a file", "random bytes", "foreign database", "clashing table",
       "truncated", "page-trashed"]


@pytest.mark.parametrize("kind", BAD)
def test_a_bad_store_is_one_line_for_run_and_report_and_is_left_alone(toy, tmp_path, capsys,
                                                                      kind):
    path = tmp_path / "d" / "store.sqlite" if kind == "under a file" else tmp_path / "st.sqlite"
    before = _bad_store(kind, path, toy)
    p = arms_file(tmp_path, SERVO)
    assert main(["run", str(p), "--suite", "toy", "--tasks", "reach", "--scenes", "1",
                 "--workers", "0", "--store", str(path)]) == 1
    line = one_line(capsys.readouterr().err)
    assert str(path) in line or str(path.parent) in line
    assert report_error(path, capsys).startswith("mail")
    if before is not None:
        assert path.read_bytes() == before  # nothing written into a file that is not ours
        left = sorted(x.name for x in path.parent.iterdir())
        if kind in ("truncated", "page-trashed"):  # our own (damaged) store: SQLite's WAL
            left = [x for x in left if not x.endswith(("-wal", "-shm"))]
        assert left == ["arms.yaml", path.name]


def report_error(path, capsys) -> str:
    """The one line ``mail report`` fails with (an exit, or a printed error and status 1)."""
    try:
        code = main(["report", str(path), "--resamples", "0"])
    except SystemExit as e:
        assert "\n" not in str(e) and "Traceback" not in str(e)
        return str(e)
    assert code == 1
    return one_line(capsys.readouterr().err)


def test_foreign_and_damaged_files_name_the_cause(toy, tmp_path):
    foreign = tmp_path / "f.sqlite"
    _bad_store("foreign database", foreign, toy)
    with pytest.raises(StoreError, match=r"is an SQLite database but not a MAIL-Bench results "
                                         r"store \(application id 0x0, tables: patients\)"):
        ResultsStore(foreign)
    junk = tmp_path / "j.sqlite"
    _bad_store("random bytes", junk, toy)
    with pytest.raises(StoreError, match="is damaged or not an SQLite file"):
        ResultsStore(junk, readonly=True)


def test_our_stores_are_marked_and_an_empty_file_is_a_new_store(toy, tmp_path):
    empty = tmp_path / "e.sqlite"
    empty.write_bytes(b"")  # what a kill during start-up can leave
    with pytest.raises(StoreError, match="holds no results yet"):
        ResultsStore(empty, readonly=True)
    _good_store(toy, empty)
    db = sqlite3.connect(empty)
    assert db.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    db.close()


@contextlib.contextmanager
def read_only(path):
    """``path`` cannot be written, even by root (which ignores permission bits): immutable."""
    if os.geteuid() == 0:
        subprocess.run(["chattr", "+i", str(path)], check=True)
    else:
        path.chmod(0o555 if path.is_dir() else 0o444)
    try:
        yield
    finally:
        if os.geteuid() == 0:
            subprocess.run(["chattr", "-i", str(path)], check=True)
        else:
            path.chmod(0o755)


@pytest.mark.parametrize("what", ["file", "folder"])
def test_a_read_only_store_is_one_line_for_run_and_still_reports(toy, tmp_path, capsys, what):
    folder = tmp_path / "ro"
    folder.mkdir()
    path = folder / "s.sqlite"
    before = _good_store(toy, path)
    with read_only(path if what == "file" else folder):
        p = arms_file(tmp_path, SERVO)
        assert main(["run", str(p), "--suite", "toy", "--tasks", "reach", "--scenes", "5",
                     "--cells", "none", "--workers", "0", "--store", str(path)]) == 1
        line = one_line(capsys.readouterr().err)
        assert line.startswith(f"error: cannot write results store {path}: ")
        assert ("the file is read-only" if what == "file" else "is read-only") in line
        assert main(["report", str(path), "--resamples", "0"]) == 0  # reading needs no writing
        assert "servo" in capsys.readouterr().out
        assert path.read_bytes() == before


def test_a_new_store_in_a_read_only_folder_is_one_line(toy, tmp_path, capsys):
    folder = tmp_path / "ro"
    folder.mkdir()
    with read_only(folder):
        p = arms_file(tmp_path, SERVO)
        assert main(["run", str(p), "--suite", "toy", "--workers", "0", "--store",
                     str(folder / "s.sqlite")]) == 1
        assert "is read-only" in one_line(capsys.readouterr().err)
    assert not list(folder.iterdir())


@pytest.mark.parametrize("name", ["a#b.sqlite", "100%.sqlite", "x%23y.sqlite"])
def test_a_store_path_with_uri_characters_reports_without_a_stray_file(toy, tmp_path, capsys,
                                                                      name):
    folder = tmp_path / "s"
    folder.mkdir()
    path = folder / name
    _good_store(toy, path)
    assert main(["report", str(path), "--resamples", "0"]) == 0
    assert "servo" in capsys.readouterr().out
    assert {x.name for x in folder.iterdir()} <= {name, f"{name}-wal", f"{name}-shm"}


def test_report_refuses_negative_resamples(toy, tmp_path):
    path = tmp_path / "s.sqlite"
    _good_store(toy, path)
    with pytest.raises(SystemExit, match=r"--resamples must be ≥ 0 .* got -5"):
        main(["report", str(path), "--resamples", "-5"])
