"""Cost of the env boundary (mail_sdk.remote_env): a step and a render of the embedded suite
in-process vs with the simulator in a child process of another interpreter.

    python benchmarks/bench_env_boundary.py [--env-python .venv-robosuite/bin/python]
                                             [--task Lift] [--steps 200] [--size 128]

The same scene and actions on both envs, interleaved step by step (medians), every camera of
the task rendered after each step (Lift: 3 cameras at 128²). Prints per-call milliseconds, the
round trip the boundary adds to a step and to a render (and to ``success()``, a call doing
almost no work: the bare round trip), and that overhead as a ratio to the in-process
step + render (target: < 5 %). The child simulates on its own core, so on a loaded machine the
difference of two medians can be noise of either sign; the bare round trip is the floor.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def _ms(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return 1000 * (time.perf_counter() - t0)


def measure(python: str, task: str, steps: int, size: int) -> dict[str, dict[str, float]]:
    from mail_robosuite.suites import EmbeddedSuite

    from mail_sdk.remote_env import RemoteSuite

    local_suite = EmbeddedSuite(image_size=size)
    remote_suite = RemoteSuite("embedded", python, {"image_size": size},
                               expect_digest=local_suite.scene_digest())
    envs = {"in-process": local_suite.make_env(task), "child": remote_suite.make_env(task)}
    cams = [c.name for c in envs["in-process"].spec.cameras]
    scene = local_suite.scenes(task)[0]
    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (steps, envs["child"].spec.action_dim))
    times = {k: {"step": [], "render": [], "success": []} for k in envs}
    try:
        for env in envs.values():
            env.reset(scene)
        for i, a in enumerate(actions):
            for name, env in envs.items():
                times[name]["step"].append(_ms(lambda: env.step(a)))
                times[name]["render"].append(_ms(lambda: env.render(cams)))
                times[name]["success"].append(_ms(env.success))  # ~no work: the bare round trip
            if i % 50 == 49:  # both sides saw the same actions: same state
                assert envs["child"].state_digest() == envs["in-process"].state_digest()
    finally:
        for env in envs.values():
            env.close()
    return {k: {op: float(np.median(v[10:])) for op, v in d.items()} for k, d in times.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--env-python", default=str(ROOT / ".venv-robosuite/bin/python"))
    ap.add_argument("--task", default="Lift")
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--size", type=int, default=128)
    args = ap.parse_args()
    r = measure(args.env_python, args.task, args.steps, args.size)
    local, child = r["in-process"], r["child"]
    print(f"embedded {args.task}, {args.size}² cameras, {args.steps} steps, medians (ms):")
    print(f"{'':12s} {'step':>8s} {'render':>8s} {'step+render':>12s}")
    for name, d in r.items():
        print(f"{name:12s} {d['step']:8.3f} {d['render']:8.3f} {d['step'] + d['render']:12.3f}")
    d_step, d_render = child["step"] - local["step"], child["render"] - local["render"]
    base = local["step"] + local["render"]
    print(f"round trip added: step {d_step:+.3f} ms, render {d_render:+.3f} ms; a call doing "
          f"no work (success) {child['success'] - local['success']:+.3f} ms")
    print(f"overhead / in-process step + render: {(d_step + d_render) / base:.2%} (target < 5 %)")


if __name__ == "__main__":
    main()
