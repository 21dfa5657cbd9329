"""Measure the scripted and blind experts on a suite's frozen scenes.

    python -m mail_robosuite.expert_eval --split train            # scripted expert, train scenes
    python -m mail_robosuite.expert_eval --split bench --blind     # the proprio-only reference

Each episode runs the way the bench runs a policy: a chunk of ``--chunk`` actions per query,
the first ``--interval`` executed, until success or the task's horizon. Prints success counts
and completion steps per task, and a JSON summary on the last line.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time

import numpy as np


def run_episode(env, policy, scene, horizon: int, interval: int) -> tuple[bool, int]:
    """One closed-loop episode → (success, steps)."""
    env.reset(scene)
    policy.reset(scene.seed, env.task.instruction)
    t = 0
    while t < horizon:
        chunk = policy.act(None)
        for a in chunk.actions[:interval]:
            env.step(a)
            t += 1
            if env.success():
                return True, t
            if t >= horizon:
                break
    return False, t


def evaluate_task(args: tuple) -> dict:
    suite_name, task, split, n, chunk, interval, blind = args
    from mail_sdk.plugins import make_policy, make_suite

    suite = make_suite(suite_name)
    spec = next(t for t in suite.tasks if t.name == task)
    scenes = suite.scenes(task, split)[:n]
    env = suite.make_env(task)
    policy = make_policy("blind-expert" if blind else "scripted-expert", chunk=chunk)
    policy.bind(env)
    t0 = time.perf_counter()
    results = [run_episode(env, policy, s, spec.horizon, interval) for s in scenes]
    env.close()
    steps = [t for ok, t in results if ok]
    return {"task": task, "split": split, "blind": blind, "episodes": len(results),
            "successes": len(steps), "failed_scenes": [s.index for s, (ok, _) in
                                                       zip(scenes, results) if not ok],
            "median_steps": float(np.median(steps)) if steps else None,
            "max_steps": max(steps) if steps else None, "horizon": spec.horizon,
            "wall_s": round(time.perf_counter() - t0, 1)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--suite", default="embedded")
    p.add_argument("--split", default="train", choices=("bench", "train"))
    p.add_argument("--tasks", nargs="*", help="default: every task of the suite")
    p.add_argument("--n", type=int, default=None, help="scenes per task (default: all)")
    p.add_argument("--chunk", type=int, default=16)
    p.add_argument("--interval", type=int, default=8, help="actions executed per query")
    p.add_argument("--blind", action="store_true", help="the blind expert (proprio only)")
    p.add_argument("--workers", type=int, default=1, help="processes (one env each)")
    a = p.parse_args(argv)
    from mail_sdk.plugins import make_suite

    suite = make_suite(a.suite)
    tasks = a.tasks or [t.name for t in suite.tasks]
    n = a.n or len(suite.scenes(tasks[0], a.split))
    jobs = [(a.suite, t, a.split, n, a.chunk, a.interval, a.blind) for t in tasks]
    if a.workers > 1:
        with mp.get_context("spawn").Pool(a.workers) as pool:
            out = pool.map(evaluate_task, jobs, chunksize=1)
    else:
        out = [evaluate_task(j) for j in jobs]
    who = "blind expert" if a.blind else "scripted expert"
    for r in out:
        print(f"{r['task']:14s} {who}, {a.split}: {r['successes']}/{r['episodes']} "
              f"({100 * r['successes'] / r['episodes']:.0f} %), median {r['median_steps']} / max "
              f"{r['max_steps']} steps of {r['horizon']}, {r['wall_s']} s")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
