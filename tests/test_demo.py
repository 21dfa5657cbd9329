"""`mail demo`, the main job, end to end on the smallest slice: one embedded task and the long
task, one scene each, the four standard arms (healthy + the nine cells each), both stores
scored as one suite and written as HTML."""

import os
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_mail_demo_runs_scores_and_writes_the_report(tmp_path):
    store = tmp_path / "demo.sqlite"
    r = subprocess.run([sys.executable, "-m", "mail_sdk.cli", "demo", "--tasks", "Lift",
                        "--scenes", "1", "--long", "--workers", "2", "--resamples", "200",
                        "--store", str(store)], capture_output=True, text=True,
                       env={**os.environ, "MUJOCO_GL": "egl"}, timeout=900)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    for arm in ("Base", "Clean FT + prediction", "Missing-view FT", "MINT"):
        assert arm in r.stdout
    assert "S_MAIL" in r.stdout and "[robosuite WARNING]" not in r.stdout + r.stderr
    html = store.with_suffix(".html")
    assert html.is_file() and "<table" in html.read_text()
    # The long task ran into its own store (one suite per store) and is scored with Lift.
    from mail_sdk.bench.store import ResultsStore

    with ResultsStore(tmp_path / "demo-long.sqlite", readonly=True) as long:
        assert long.suite_name() == "embedded-long"
        assert {r.task for r in long.rollouts()} == {"NutAssemblySquare"}
    assert "NutAssemblySquare" in html.read_text() and "Lift" in html.read_text()
