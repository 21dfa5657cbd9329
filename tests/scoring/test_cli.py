"""``mail report`` on a real SQLite results store written through ResultsStore's API."""

import csv
import io
import re
import subprocess
import sys

import pytest

from mail_sdk.arms import parse_arms
from mail_sdk.bench.store import ResultsStore
from mail_sdk.cli import main

T, F = True, False
INFO = {"PickPlaceCan": {"n_scenes": 4, "category": "pick-and-place", "horizon": 200},
        "Door": {"n_scenes": 4, "category": "fixtures & navigation", "horizon": 200}}
ALL = ["W30", "W45", "W60", "T30", "T45", "T60", "B30", "B45", "B60"]


@pytest.fixture
def store_path(tmp_path, rollouts):
    path = tmp_path / "run.sqlite"
    recs = (
        # base: PickPlaceCan 2/4 healthy, every cell of scene 0 solved, scene 1 none → M = 1/2
        rollouts("base", "PickPlaceCan", [T, T, F, F], {c: [T, F, None, None] for c in ALL})
        + rollouts("base", "Door", [F, F, F, F])
        # mint: everything healthy-solved; scene 3's B60 never ran (incomplete), scene 2's W30
        # errored (excluded)
        + rollouts("mint", "PickPlaceCan", [T, T, T, T],
                   {c: [T, T, T, T if c != "B60" else None] for c in ALL})
        + rollouts("mint", "Door", [T, T, F, F], {c: [T, T, None, None] for c in ALL}))
    recs = [r.model_copy(update={"status": "errored", "success": False, "error": "GL lost"})
            if (r.arm, r.task, r.scene, r.cell and r.cell.name) == ("mint", "PickPlaceCan", 2,
                                                                    "W30") else r
            for r in recs]
    # The arms file declares mint before base: reports list arms in that order by default.
    arms = parse_arms([{"name": n, "policy": {"name": "toy-servo"}} for n in ("mint", "base")])
    with ResultsStore(path) as store:
        run = store.begin_run(suite="embedded", suite_info=INFO, scene_hashes={}, arms=arms,
                              config={"seed": 0}, plugins={"builtins": {}}, git_revision="cafe12",
                              command="mail run arms.yaml")
        for r in recs:
            assert store.write(r, run_id=run)
    return path


def test_report_markdown(store_path, capsys):
    assert main(["report", str(store_path), "--resamples", "200"]) == 0
    out, err = capsys.readouterr()
    # base: H = (2/4 + 0)/2 = 0.25; M_c = (1/2 + 0)/2 = 0.25; S_PPC = (0.5 + 4.5)/10 = 0.5
    assert ("| base | 0.250 | 0.250 | 0.250 | 0.250 | 0.250 | 0.250 | 0.250 | 0.250 | 0.250 | "
            "0.250 | **0.250** |") in out
    # mint PickPlaceCan: W30 excludes scene 2 (3/3); B60 misses scene 3 → 3/4 as a lower bound
    # … and both mark the task (and every mean over it, S_MAIL included) as incomplete: "*"
    assert "| PickPlaceCan | 4 | 1.00†* | 1.00 |" in out and "| 0.75* | 0.975* |" in out
    assert "| mint | 0.750 | 1.000* |" in out and "| **0.962*** |" in out
    assert "| mint | 8 | 6 | 1 | 1 | 1 | PickPlaceCan | no |" in out  # coverage: not complete
    assert "| mint | 0.962* | [" in out and "| base − mint | -0.712* |" in out  # Table 8 too
    assert "INCOMPLETE run — PickPlaceCan (1 missing; 1 errored)" in err
    assert "| mint | PickPlaceCan | 2 | W30 | 0 | errored | GL lost |" in out
    assert "**Bootstrap 95% intervals." in out and "| base − mint |" in out
    assert out.index("| mint | 0.") < out.index("| base | 0.")  # arms-file order


def test_report_selection_base_and_formats(store_path, capsys, tmp_path):
    assert main(["report", str(store_path), "--arms", "mint", "base", "--base", "base",
                 "--format", "latex", "--resamples", "100", "--no-tasks"]) == 0
    tex = capsys.readouterr().out
    assert tex.index("\nmint & ") < tex.index("\nbase & ")  # --arms order
    assert r"\toprule" in tex and r"fixtures \& navigation" in tex and r"$\Delta$" in tex
    assert "tab:mail-cond" not in tex
    html_path = tmp_path / "r.html"
    assert main(["report", str(store_path), "--format", "html", "-o", str(html_path),
                 "--resamples", "100"]) == 0
    page = html_path.read_text()
    assert page.count("data:image/png;base64,") == 4 and "cafe12" in page
    figs = tmp_path / "figs"
    assert main(["report", str(store_path), "--resamples", "0", "--figures", str(figs),
                 "--figure-prefix", "run1"]) == 0
    pngs = sorted(p.name for p in figs.iterdir())
    assert pngs == ["run1-scenes-solved.png", "run1-score-vs-onset.png"]
    assert all((figs / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    capsys.readouterr()
    assert main(["report", str(store_path), "--format", "csv", "--arms", "base"]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert {r["arm"] for r in rows} == {"base"} and len(rows) == 4 + 2 * 9 + 4
    pq_path = tmp_path / "r.parquet"
    assert main(["report", str(store_path), "--format", "parquet", "-o", str(pq_path)]) == 0
    assert pq_path.stat().st_size > 0


@pytest.mark.parametrize("argv,match", [
    (["--arms", "zz"], r"arm\(s\) 'zz' have no rollouts; arms found: base, mint"),
    (["--base", "zz"], r"base arm 'zz' is not among the arms mint, base"),
    (["--pair", "mint-base"], r"--pair 'mint-base' must be ARM:BASE"),
    (["--pair", "mint:zz"], r"--pair names arm 'zz', which is not reported"),
    (["--format", "parquet"], r"--format parquet needs -o PATH"),
])
def test_report_errors(store_path, argv, match):
    with pytest.raises(SystemExit) as e:
        main(["report", str(store_path), "--resamples", "10"] + argv)
    assert re.search(match, str(e.value.code))


def _split_by_task(store_path, tmp_path, weights=None):
    """store_path's rollouts written into one store per task, as one `mail run` per suite."""
    arms = parse_arms([{"name": n, "policy": {"name": "toy-servo"}} for n in ("mint", "base")])
    with ResultsStore(store_path, readonly=True) as whole:
        recs = whole.rollouts()
    paths = []
    for task in INFO:
        path = tmp_path / f"{task}.sqlite"
        with ResultsStore(path) as store:
            run = store.begin_run(suite=task.lower(), suite_info={task: INFO[task]},
                                  scene_hashes={}, arms=arms, config={"seed": 0},
                                  plugins={"builtins": {}}, git_revision=None)
            for r in recs:
                if r.task == task:
                    assert store.write(r, run_id=run)
            if weights and task == "Door":
                store._check_weights("mint", weights)
        paths.append(str(path))
    return paths


def test_report_pools_stores_of_different_suites(store_path, tmp_path, capsys):
    # Eq. 2 averages over tasks: two stores with one task each (e.g. embedded and
    # embedded-long) report exactly what one store holding both tasks reports.
    assert main(["report", str(store_path), "--resamples", "200"]) == 0
    whole = capsys.readouterr().out
    assert main(["report", *_split_by_task(store_path, tmp_path), "--resamples", "200"]) == 0
    assert capsys.readouterr().out == whole and "| **0.962*** |" in whole


def test_report_refuses_to_pool_the_same_task_or_another_policy(store_path, tmp_path):
    with pytest.raises(SystemExit, match=r"task 'PickPlaceCan' is in both"):
        main(["report", str(store_path), _split_by_task(store_path, tmp_path)[0]])
    for f in tmp_path.glob("*.sqlite*"):
        if f.name.startswith(("PickPlaceCan", "Door")):
            f.unlink()
    a, b = _split_by_task(store_path, tmp_path, weights="ab" * 32)
    with ResultsStore(a) as store:
        store._check_weights("mint", "cd" * 32)
    with pytest.raises(SystemExit, match=r"arm 'mint' differs between .* rename one"):
        main(["report", a, b])


def test_report_missing_store(tmp_path):
    with pytest.raises(SystemExit, match="no results store at .*nope.sqlite"):
        main(["report", str(tmp_path / "nope.sqlite")])
    assert not (tmp_path / "nope.sqlite").exists()  # a report never creates a store


def test_console_entry_point(store_path):
    p = subprocess.run([sys.executable, "-m", "mail_sdk.cli", "report", str(store_path),
                        "--resamples", "50", "--no-tasks"], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 0, p.stderr
    assert "| mint |" in p.stdout


def test_report_picks_one_run_seed(tmp_path, rollouts, capsys):
    from mail_sdk.bench.engine import policy_seed

    info = {"Door": INFO["Door"]}
    path = tmp_path / "two-seeds.sqlite"
    runs = {0: rollouts("a", "Door", [T, F, F, F]), 1: rollouts("a", "Door", [T, T, T, F])}
    with ResultsStore(path) as store:
        for k, recs in runs.items():  # the bench's per-rollout seed: policy_seed(run, task, scene)
            run = store.begin_run(suite="embedded", suite_info=info, scene_hashes={}, arms=[],
                                  config={"seed": k}, plugins={}, git_revision=None)
            for r in recs:
                store.write(r.model_copy(update={"seed": policy_seed(k, r.task, r.scene)}),
                            run_id=run)
    with pytest.raises(SystemExit, match=r"two rollouts \(policy seeds .*--run-seed N"):
        main(["report", str(path), "--resamples", "0"])
    assert main(["report", str(path), "--resamples", "0", "--run-seed", "1", "--no-tasks"]) == 0
    assert "| a | 0.750 |" in capsys.readouterr().out  # run 1: 3 of 4 scenes healthy


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_import_of_the_report_export_reproduces_the_report(store_path, tmp_path, capsys, fmt):
    # Issue 20: `mail report --format csv` → `mail import` into a fresh store → same tables.
    report = ["--resamples", "300", "--seed", "3"]
    assert main(["report", str(store_path), *report]) == 0
    before_md = capsys.readouterr().out
    assert main(["report", str(store_path), "--format", "latex", *report]) == 0
    before_tex = capsys.readouterr().out
    export = tmp_path / f"out.{fmt}"
    assert main(["report", str(store_path), "--format", fmt, "-o", str(export)]) == 0
    fresh = tmp_path / "fresh.sqlite"
    assert main(["import", str(export), "--store", str(fresh)]) == 0
    assert "imported 87 rollouts of 2 arm(s) and 2 task(s)" in capsys.readouterr().err
    assert main(["report", str(fresh), *report]) == 0
    assert capsys.readouterr().out == before_md
    assert main(["report", str(fresh), "--format", "latex", *report]) == 0
    assert capsys.readouterr().out == before_tex
    if fmt == "csv":  # and the export of the imported store is the same file
        assert main(["report", str(fresh), "--format", "csv"]) == 0
        assert capsys.readouterr().out == export.read_text()
    assert main(["import", str(export), "--store", str(fresh)]) == 0  # idempotent
    assert "imported 0 rollouts" in capsys.readouterr().err


def test_import_example_file_and_suite_info(tmp_path, capsys):
    from pathlib import Path

    example = Path(__file__).parents[2] / "examples" / "results" / "outcomes.csv"
    store = tmp_path / "ex.sqlite"
    assert main(["import", str(example), "--store", str(store)]) == 0
    assert main(["report", str(store), "--resamples", "0", "--no-tasks"]) == 0
    out = capsys.readouterr().out
    # The worked example of Tutorial 1 §9 (see the file's comments): H = (2/2 + 1/2)/2,
    # M_W60 = (1/2 + 1/1)/2, M_B30 = (1/2 + 0/1)/2; S_Lift = S_Door = (1 + 5.5)/10 = 0.65.
    assert "| my-vla | 0.750 | 1.000 | 1.000 | 0.750 | 0.750 | 0.750 | 0.750 | 0.250 | 0.250 " \
           "| 0.250 | **0.650** |" in out
    jsonl = tmp_path / "o.jsonl"
    jsonl.write_text('{"arm": "x", "task": "t", "scene": 0, "cell": "H", "success": true}\n'
                     '{"arm": "x", "task": "t", "scene": 0, "cell": "W30", "success": false}\n')
    info = tmp_path / "suite.yaml"
    info.write_text("t: {n_scenes: 2, category: demo, horizon: 100}\n")
    assert main(["import", str(jsonl), "--store", str(tmp_path / "j.sqlite"),
                 "--suite-info", str(info)]) == 0


@pytest.mark.parametrize("body,match", [
    ("arm,task,scene,cell,success\nx,t,0,H,maybe\n",
     r"o.csv: row 2: success: expected true or false, got 'maybe'"),
    ("arm,task,scene,cell,success,n_scenes\nx,t,0,Q30,true,2\n", r"o.csv: row 2: .*Q30"),
    ("arm,task,scene,cell,success,n_scenes\nx,t,5,H,true,2\n",
     r"o.csv: row 2: scene 5 is out of range for task 't', which has n_scenes = 2"),
    ("arm,task,scene,cell,success\nx,t,0,H,true\n",
     r"o.csv: row 2: task 't' has no n_scenes .*--suite-info"),
    ("arm,task,cell,success,n_scenes\nx,t,H,true,2\n",
     r"o.csv: row 2: required column\(s\) scene missing or empty"),
    ("arm,task,scene,cell,condition,success,n_scenes\nx,t,0,W30,B,true,2\n",
     r"o.csv: row 2: cell 'W30' disagrees with condition 'B'"),
])
def test_import_errors_name_the_row_and_write_nothing(tmp_path, body, match):
    f = tmp_path / "o.csv"
    f.write_text(body)
    store = tmp_path / "s.sqlite"
    with pytest.raises(SystemExit, match=match):
        main(["import", str(f), "--store", str(store)])
    assert not store.exists()  # validated before anything is written


def test_report_of_a_fully_errored_task_marks_it_and_s_mail_incomplete(tmp_path, rollouts,
                                                                       capsys):
    # The bar of issue 20: every Door rollout errored (its healthy ones, so no cell ran).
    recs = (rollouts("arm", "PickPlaceCan", [T, T, F, F], {c: [T, F, None, None] for c in ALL})
            + rollouts("arm", "Door", [T, T, T, T], status={s: "errored" for s in range(4)}))
    path = tmp_path / "e.sqlite"
    with ResultsStore(path) as store:
        run = store.begin_run(suite="embedded", suite_info=INFO, scene_hashes={},
                              arms=parse_arms([{"name": "arm", "policy": {"name": "x"}}]),
                              config={}, plugins={}, git_revision=None)
        for r in recs:
            store.write(r, run_id=run)
    assert main(["report", str(path), "--resamples", "100"]) == 0
    out, err = capsys.readouterr()
    # S_PickPlaceCan = (0.5 + 9 × 0.5)/10 = 0.5; Door has no S_j: S_MAIL is 0.5 over 1 of 2
    # tasks, marked — not (0.5 + 0)/2 = 0.25 reported as complete.
    assert "| Door | 0* | err* | err* | err* | err* | err* | err* | err* | err* | err* | err* |" \
        in out
    assert "| arm | 0.500* | 0.500* |" in out and "**0.500*** |" in out
    assert "S_MAIL averages the 1 of 2 tasks that have an S_j" in out
    assert "| arm | 8 | 2 | 0 | 4 | 4 | Door | no |" in out
    assert "INCOMPLETE run — Door (4 errored; no value for H" in err
