"""Where a simulated step's time goes: physics vs rendering per camera, fast vs default settings.

    python benchmarks/render_cost.py [--task Lift] [--steps 60] [--size 128]

One run, one process, the same scene and actions for every configuration, interleaved step
by step (medians), so the ratios hold on a machine whose load drifts:

* physics: ``env.step`` alone (robosuite's controller + 25 MuJoCo substeps + one forward);
* render per camera: ``env.render([camera])`` with the fast settings (image-sized buffer, no
  multisampling, no shadows or reflections, frustum culling — the default), the same without
  culling, and with robosuite's defaults (640×480 buffer, 4× MSAA, shadows, reflections);
* a full step with every camera rendered, both ways, and robosuite's own ``env.step`` with
  camera observations for reference.

Prints milliseconds and the ratios (render/physics, default/fast). Speed targets are shown
here, not asserted in tests.
"""

from __future__ import annotations

import argparse
import gc
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import numpy as np  # noqa: E402


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return 1000 * (time.perf_counter() - t0)


def measure(task: str, steps: int, size: int) -> dict[str, dict[str, float]]:
    """Median ms per call, the three configurations interleaved step by step.

    Interleaving (rather than one configuration after the other) keeps the ratios honest on a
    machine whose load drifts; medians ignore the scheduler's spikes.
    """
    import robosuite

    from mail_robosuite.suites import EmbeddedSuite

    fast_suite, slow_suite = EmbeddedSuite(image_size=size), EmbeddedSuite(fast_render=False,
                                                                          image_size=size)
    fast, slow = fast_suite.make_env(task), slow_suite.make_env(task)
    cams = [c.name for c in fast.spec.cameras]
    t = fast_suite.task(task)
    native = robosuite.make(t.env, robots="Panda", has_renderer=False,
                            has_offscreen_renderer=True, use_camera_obs=True,
                            camera_names=cams, camera_heights=size, camera_widths=size,
                            ignore_done=True, control_freq=20, seed=0, **t.kwargs)
    native.reset()
    scene = fast_suite.scenes(task)[0]
    for env in (fast, slow):
        env.reset(scene)
        env.render(cams)  # context creation is a one-off, keep it out of the numbers
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, 7))
    samples: dict[str, list[float]] = {}

    def add(key: str, ms: float) -> None:
        samples.setdefault(key, []).append(ms)

    for a in actions:
        add("physics", _timed(lambda: fast.step(a)))
        for c in cams:
            add(f"fast/{c}", _timed(lambda: fast.render([c])))
            fast._renderer.cull = False  # the same fast settings, every geom drawn
            add(f"unculled/{c}", _timed(lambda: fast.render([c])))
            fast._renderer.cull = True
        add("fast/all", _timed(lambda: fast.render(cams)))
        add("physics", _timed(lambda: slow.step(a)))
        for c in cams:
            add(f"default/{c}", _timed(lambda: slow.render([c])))
        add("default/all", _timed(lambda: slow.render(cams)))
        add("native", _timed(lambda: native.step(a)))
    for env in (fast, slow):
        env.close()
    native.close()
    gc.collect()
    med = {k: float(np.median(v)) for k, v in samples.items()}
    return {"cams": cams, "med": med}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="physics vs render cost per step")
    p.add_argument("--task", default="Lift")
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--size", type=int, default=128)
    a = p.parse_args(argv)
    r = measure(a.task, a.steps, a.size)
    m, cams = r["med"], r["cams"]
    phys = m["physics"]
    print(f"{a.task}, {a.size}x{a.size}, {a.steps} steps interleaved, medians, "
          f"MUJOCO_GL={os.environ['MUJOCO_GL']}")
    print(f"  physics only (env.step)        {phys:7.1f} ms")
    print(f"  {'render one camera':28s} {'fast ms':>8s} {'default ms':>11s} {'fast/physics':>13s} "
          f"{'default/fast':>13s} {'unculled/fast':>14s}")
    for c in cams:
        f, d, u = m[f"fast/{c}"], m[f"default/{c}"], m[f"unculled/{c}"]
        print(f"  {c:28s} {f:8.1f} {d:11.1f} {f / phys:13.2f} {d / f:13.2f} {u / f:14.2f}")
    n = len(cams)
    fast_step, slow_step = phys + m["fast/all"], phys + m["default/all"]
    print(f"  step + {n} cameras, fast         {fast_step:7.1f} ms "
          f"({fast_step / phys:.1f}x physics)")
    print(f"  step + {n} cameras, default      {slow_step:7.1f} ms "
          f"({slow_step / phys:.1f}x physics, {slow_step / fast_step:.2f}x fast)")
    print(f"  robosuite env.step with camera obs {m['native']:5.1f} ms "
          f"({m['native'] / fast_step:.2f}x our fast step)")
    print(f"  rendering's share of a fast step: {m['fast/all'] / fast_step:.0%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
