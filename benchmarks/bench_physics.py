"""Physics ms per control step on the embedded suite: robosuite's step vs the lean step.

    python benchmarks/bench_physics.py [--steps 100] [--repeats 5] [--tasks Lift Door]

Per task, from the first bench scene, the same seeded random actions (7-D OSC_POSE +
gripper in [-1, 1]) are stepped three ways, interleaved and best-of-``repeats`` (the machine
is shared, single timings are noisy):

* robosuite ``env.step`` — robosuite 1.5.2's own loop (observables disabled, as in the env);
* before — this env's step with robosuite's whole control stack at every physics substep
  (what ``RobosuiteEnv.step`` did before the lean substeps, and what it still does where
  they do not apply);
* after — ``RobosuiteEnv.step`` with the lean substeps (envs/robosuite/mail_robosuite/physics.py).

All three reach the same final state (digests compared here too; tests/test_physics.py
compares every step of whole expert episodes). Last line: the ratio before / after over
all tasks.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from mail_robosuite.suites import EmbeddedSuite


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--tasks", nargs="*", default=None)
    args = ap.parse_args()
    suite = EmbeddedSuite()
    tasks = args.tasks or [t.name for t in suite.tasks]
    totals = {"robosuite": 0.0, "before": 0.0, "after": 0.0}
    for task in tasks:
        env = suite.make_env(task)
        scene = suite.scenes(task)[0]
        actions = np.random.default_rng(0).uniform(-1, 1, (args.steps, env.spec.action_dim))
        lean = env._lean  # the benchmark switches the lean substeps off and on again
        assert lean is not None, f"{task}: {env.physics}"

        def run(way: str) -> tuple[float, str]:
            env.reset(scene)
            env._lean = None if way == "before" else lean
            step = env.rs.step if way == "robosuite" else env.step
            t0 = time.perf_counter()
            for a in actions:
                step(a)
            dt = time.perf_counter() - t0
            env._lean = lean
            _, arrays = env._capture()
            return dt, repr(sorted((k, v.tobytes()) for k, v in arrays.items()))

        best = {way: float("inf") for way in totals}
        states = {}
        for _ in range(args.repeats):
            for way in totals:
                dt, states[way] = run(way)
                best[way] = min(best[way], dt)
        same = len(set(states.values())) == 1
        env.close()
        ms = {w: best[w] * 1e3 / args.steps for w in best}
        for w in totals:
            totals[w] += ms[w]
        print(f"{task:13s} physics ms/control step: robosuite env.step {ms['robosuite']:6.2f}  "
              f"before {ms['before']:6.2f}  after {ms['after']:6.2f}  "
              f"ratio {ms['before'] / ms['after']:.2f}×  final states "
              f"{'identical' if same else 'DIFFER'}")
    print(f"all tasks: robosuite env.step {totals['robosuite'] / totals['after']:.2f}× and "
          f"before {totals['before'] / totals['after']:.2f}× the time of the lean step")
    print(f"physics: {totals['before'] / totals['after']:.2f}× faster per control step "
          f"({totals['before'] / len(tasks):.2f} → {totals['after'] / len(tasks):.2f} ms)")


if __name__ == "__main__":
    main()
