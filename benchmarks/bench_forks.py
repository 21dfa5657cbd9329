"""Prefix forks vs replay from step 0, per arm, on the embedded suite (no timed tests).

    python benchmarks/bench_forks.py [--tasks Lift] [--scenes 1] [--workers 2]

Runs the same protocol twice, from the same frozen scenes and seeds: once with every fault
rollout replaying its healthy prefix from step 0 (``audit_replay=1``), once with prefix forks
(the default: a fault rollout starts from the healthy rollout's snapshot at T_f, with the rest
of the chunk in flight; a drawn ``--audit`` fraction still replays from step 0 for the audit).
Per arm it prints the simulated control steps, camera renders, policy queries and rollout wall
time of both runs, and checks that every rollout's outcome, executed actions and audit trace
(sim-state, proprio and chunk digests) are bit-identical. The last line reads ``forks: steps
N.NN× fewer, outcomes identical`` (or says what differs).

Target: ≥ 1.25× fewer simulated steps for the Missing-view FT and MINT arms. The default
(Lift, one scene, four arms, 2 × 40 rollouts) takes ~3 min on 2 busy cores; ``--scenes`` and
``--tasks`` for more. Needs ``bash scripts/setup.sh`` (embedded suite, reference policy, routes).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from mail_sdk.arms import load_arms
from mail_sdk.bench.execution import make_executor
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import ResultsStore
from mail_sdk.logs import route_library_logs
from mail_sdk.plugins import get_manager

ARMS = Path(__file__).resolve().parents[1] / "examples" / "arms" / "embedded.yaml"


def collect(store: ResultsStore) -> tuple[dict, dict]:
    """Per arm: work done (steps simulated, renders, queries, wall); per rollout: what must
    not depend on forking (outcome, executed actions, audit trace)."""
    work: dict[str, dict[str, float]] = {}
    same: dict[str, tuple] = {}
    recs = [("", r) for r in store.rollouts()] + store.aux_rollouts()
    for fault, r in recs:
        fork = r.stats.get("fork", {})
        w = work.setdefault(r.arm, dict.fromkeys(("steps", "renders", "queries", "wall"), 0.0))
        w["steps"] += r.steps - fork.get("step", 0)
        w["renders"] += r.stats.get("renders", 0) - fork.get("renders", 0)
        w["queries"] += r.stats.get("queries", 0) - fork.get("queries", 0)
        w["wall"] += r.wall_s
        trace = store.trace(r.key, fault) or {}
        same[f"{r.key}{'/' + fault if fault else ''}"] = (
            r.status, r.success, r.steps, r.t_healthy, r.t_f, r.audit_divergence,
            r.stats.get("queries"), store.actions(r.key, fault).tobytes(),
            tuple(tuple(trace.get(k, ())) for k in ("query_steps", "state", "proprio", "chunks",
                                                    "step_state")))
    return work, same


FIELDS = ("status", "success", "steps", "t_healthy", "t_f", "audit", "queries", "actions",
          "trace")


def differences(a: dict, b: dict) -> list[str]:
    out = [f"{k}: only in one run" for k in sorted(set(a) ^ set(b))]
    for k in sorted(set(a) & set(b)):
        diff = [f for f, x, y in zip(FIELDS, a[k], b[k]) if x != y]
        if diff:
            out.append(f"{k}: {', '.join(diff)}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arms", default=str(ARMS), help="arms file (default: the four standard)")
    ap.add_argument("--tasks", default="Lift", help="comma-separated tasks, or 'all'")
    ap.add_argument("--scenes", type=int, default=1, help="bench scenes per task (default: 1)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--audit", type=float, default=BenchConfig().audit_replay,
                    help="fraction of fault rollouts the fork run replays for the audit")
    args = ap.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    arms = load_arms(args.arms)
    tasks = None if args.tasks == "all" else tuple(args.tasks.split(","))
    m = get_manager()
    runs: dict[str, tuple[dict, dict, float]] = {}
    with tempfile.TemporaryDirectory() as d, route_library_logs(Path(d) / "library.log"):
        ex = make_executor("local", args.workers, manager=m)  # simulator warnings: to the log
        try:
            cfg = dict(suite="embedded", tasks=tasks, scenes=args.scenes, workers=args.workers)
            with ResultsStore(Path(d) / "warm.sqlite") as st:  # env, GL and plugins in workers
                run_bench(arms, st, BenchConfig(cells=(), **cfg), manager=m, executor=ex)
            for label, frac in (("replay", 1.0), ("forks", args.audit)):
                with ResultsStore(Path(d) / f"{label}.sqlite") as st:
                    t0 = time.perf_counter()
                    s = run_bench(arms, st, BenchConfig(audit_replay=frac, **cfg), manager=m,
                                  executor=ex)
                    wall = time.perf_counter() - t0
                    if s.errored:
                        raise SystemExit(f"{label}: errored rollouts:\n{s.format()}")
                    runs[label] = (*collect(st), wall)
                    forks = {a: v.get("forks") for a, v in s.arms.items()}
                    print(f"{label}: {s.ran} rollouts in {wall:.1f} s; forks per arm: {forks}")
        finally:
            ex.shutdown()

    (rw, rs, rwall), (fw, fs, fwall) = runs["replay"], runs["forks"]
    print(f"\n{'arm':<24}{'steps replay→forks':>24}{'renders':>18}{'queries':>16}"
          f"{'rollout wall s':>22}")
    for arm in rw:
        a, b = rw[arm], fw[arm]
        print(f"{arm:<24}" + "".join(
            f"{f'{a[k]:.0f}→{b[k]:.0f} ({a[k] / b[k]:.2f}×)':>{w}}" if k != "wall" else
            f"{f'{a[k]:.1f}→{b[k]:.1f} ({a[k] / b[k]:.2f}×)':>{w}}"
            for k, w in (("steps", 24), ("renders", 18), ("queries", 16), ("wall", 22))))
    steps = sum(v["steps"] for v in rw.values()) / sum(v["steps"] for v in fw.values())
    print(f"run wall (both with {args.workers} workers): {rwall:.1f} s → {fwall:.1f} s "
          f"({rwall / fwall:.2f}×)")
    diff = differences(rs, fs)
    for line in diff[:10]:
        print("  differs:", line)
    print(f"forks: steps {steps:.2f}× fewer, " + (
        "outcomes identical" if not diff else
        f"outcomes differ in {len(diff)} of {len(rs)} rollouts (first: {diff[0]})"))


if __name__ == "__main__":
    main()
