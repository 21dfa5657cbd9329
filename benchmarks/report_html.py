"""``mail report --format html`` on an embedded-suite-sized store: figures drawn vs cached.

The HTML report's cost is nearly all matplotlib drawing (Fig. 1b, Fig. 4, one heatmap per
arm). Target (issue 20): under 10 s for the embedded suite (4 arms × 4 tasks × 25 scenes).
Prints the cold report (every figure drawn, as every report did before figures were cached),
the warm one (the same store again: figures from STORE.figure-cache/) and their ratio.

    python benchmarks/report_html.py [--resamples 10000]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
import time
from pathlib import Path

import numpy as np

from mail_sdk.arms import parse_arms
from mail_sdk.bench.store import ResultsStore
from mail_sdk.cli import main
from mail_sdk.records import RolloutRecord
from mail_sdk.types import CELLS

TARGET_S = 10.0
ARMS = ("Base", "Clean FT + prediction", "Missing-view FT", "MINT")
TASKS = {"Lift": "pick", "Stack": "pick", "PickPlaceCan": "pick", "Door": "fixtures"}


def write_store(path: Path, n_scenes: int = 25, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    info = {t: {"n_scenes": n_scenes, "category": c, "horizon": 300} for t, c in TASKS.items()}
    arms = parse_arms([{"name": a, "policy": {"name": "synthetic"}} for a in ARMS])
    with ResultsStore(path) as store:
        run = store.begin_run(suite="embedded", suite_info=info, scene_hashes={}, arms=arms,
                              config={}, plugins={}, git_revision=None)
        for arm in ARMS:
            for t in TASKS:
                for s in range(n_scenes):
                    ok = bool(rng.random() < 0.7)
                    store.write(RolloutRecord(arm=arm, task=t, scene=s, condition="H", seed=0,
                                              success=ok, t_healthy=120 if ok else None),
                                run_id=run)
                    for c in CELLS if ok else ():
                        store.write(RolloutRecord(
                            arm=arm, task=t, scene=s, condition=c.condition, onset=c.onset,
                            seed=0, success=bool(rng.random() < 0.5)), run_id=run)


def timed_report(store: Path, resamples: int) -> float:
    t0 = time.perf_counter()
    with contextlib.redirect_stderr(io.StringIO()):
        assert main(["report", str(store), "--format", "html", "--resamples", str(resamples),
                     "--ladder", "--base", "Base"]) == 0
    return time.perf_counter() - t0


def main_() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--resamples", type=int, default=10_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        store = Path(d) / "embedded.sqlite"
        write_store(store)
        cold = timed_report(store, args.resamples)
        warm = timed_report(store, args.resamples)
    print(f"HTML report, embedded-sized store ({len(ARMS)} arms × {len(TASKS)} tasks × 25 "
          f"scenes, {args.resamples} resamples)")
    print(f"  every figure drawn (before):  {cold:6.2f} s   ({cold / TARGET_S:.2f} × the "
          f"{TARGET_S:.0f} s target)")
    print(f"  figures cached (after):       {warm:6.2f} s   ({warm / TARGET_S:.2f} × target)")
    print(f"  before / after:               {cold / warm:6.1f} ×")


if __name__ == "__main__":
    main_()
