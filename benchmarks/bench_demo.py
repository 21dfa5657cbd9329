"""`mail demo --full` before / after the lean physics step, frustum culling and prefix forks.

    python benchmarks/bench_demo.py [--scenes N] [--tasks Lift,Door] [--workers 2]

Runs the demo's protocol (the packaged four arms, every bench scene of every embedded task;
``--scenes`` for the first N only) twice, each through ``mail run`` in its own process:

* before — robosuite's control stack at every physics substep (``MAIL_LEAN_PHYSICS=0``), every
  geom drawn by every camera (``MAIL_FRUSTUM_CULL=0``) and every fault rollout replayed from
  step 0 (``--audit-replay 1``): what `mail demo` did before this release;
* after — the defaults: lean substeps, frustum culling, fault rollouts forked from the
  healthy prefix with a 10 % replay audit.

Then it compares the two stores: the scores `mail report` prints (every per-task, per-category
and S_MAIL value), every rollout's outcome, executed actions and audit trace, and the work
each arm did (simulated control steps). Last line:
``demo --full: N.NN× faster (B s → A s), scores identical`` (or says what differs).

The full run takes about an hour on 2 cores (before ~40 min, after ~20 min). Needs
``bash scripts/setup.sh``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_forks import collect, differences  # noqa: E402 — one definition of "identical"

from mail_sdk.bench.store import ResultsStore  # noqa: E402
from mail_sdk.cli.demo import arms_file  # noqa: E402
from mail_sdk.scoring import collect_outcomes, score  # noqa: E402

SIDES = {"before": ({"MAIL_LEAN_PHYSICS": "0", "MAIL_FRUSTUM_CULL": "0"}, ["--audit-replay", "1"]),
         "after": ({}, [])}


def run_side(label: str, store: Path, args) -> float:
    env_extra, flags = SIDES[label]
    cmd = [sys.executable, "-m", "mail_sdk.cli", "run", arms_file(), "--suite", "embedded",
           "--store", str(store), "--workers", str(args.workers), "--no-progress", *flags]
    cmd += ["--scenes", str(args.scenes)] if args.scenes else []
    cmd += ["--tasks", args.tasks] if args.tasks else []
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env={**os.environ, **env_extra}, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        raise SystemExit(f"{label}: `mail run` exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
    print(f"{label}: {wall / 60:.1f} min", flush=True)
    return wall


def scores(store: ResultsStore) -> dict:
    return {a: s.model_dump() for a, s in score(collect_outcomes(store.rollouts(),
                                                                 store.suite_info())).items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenes", type=int, help="first N bench scenes per task (default: all)")
    ap.add_argument("--tasks", help="comma-separated embedded tasks (default: all)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--keep", metavar="DIR", help="keep both stores there (before.sqlite, "
                    "after.sqlite: `mail report DIR/after.sqlite --base Base --ladder`)")
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(args.keep or tmp)
        d.mkdir(parents=True, exist_ok=True)
        for label in SIDES:  # a fresh run, never a resumed one
            for f in d.glob(f"{label}.sqlite*"):
                f.unlink()
        walls = {label: run_side(label, d / f"{label}.sqlite", args) for label in SIDES}
        got = {}
        for label in SIDES:
            with ResultsStore(d / f"{label}.sqlite") as st:
                got[label] = (*collect(st), scores(st))
    (bw, bs, bscore), (aw, as_, ascore) = got["before"], got["after"]
    print(f"\n{'arm':<24}{'S_MAIL':>10}{'steps before→after':>28}")
    for arm in bw:
        b, a, s = bw[arm]["steps"], aw[arm]["steps"], ascore[arm]["s_mail"]
        steps = f"{b:.0f}→{a:.0f} ({b / a:.2f}×)"
        print(f"{arm:<24}{'n/a' if s is None else f'{s:.3f}':>10}{steps:>28}")
    diff = differences(bs, as_)
    for line in diff[:10]:
        print("  differs:", line)
    same = bscore == ascore and not diff
    what = "scores identical" if same else (
        f"scores {'identical' if bscore == ascore else 'differ'}, "
        f"{len(diff)} of {len(bs)} rollouts differ")
    ratio = walls["before"] / walls["after"]
    print(f"demo --full: {ratio:.2f}× faster ({walls['before']:.0f} s → {walls['after']:.0f} s), "
          f"{what}")


if __name__ == "__main__":
    main()
