"""Cost of the optical-flow route against the camera render it replaces.

Under wrist loss the lost camera is no longer rendered; the flow route instead estimates
Farnebäck flow once at q_f (``start``) and warps one frame per query (``predict``). The route
keeps a fault rollout no slower than a healthy one when ``predict / render < 1``; ``start``
is paid once per interruption.

    python benchmarks/flow_cost.py [--reps 50] [--no-render]

Prints milliseconds per call and the ratios, for 84², 128² and 224² frames. The render
baseline is a real MuJoCo render of robosuite Lift's wrist camera with the fast settings of
``mail_robosuite.rendering`` (no multisampling, shadows or reflections).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import numpy as np  # noqa: E402

from mail_sdk import CameraSpec, EnvSpec, Frame, Observation, Provenance, Role  # noqa: E402
from mail_flow.predictor import FlowPredictor  # noqa: E402

SIZES = (84, 128, 224)
CAM = "robot0_eye_in_hand"


def _ms(fn, reps: int) -> float:
    fn()  # warm-up (allocations, OpenCV's thread pool)
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return 1e3 * statistics.median(times)


def _frames(size: int):
    """Two consecutive rendered-looking frames: a smooth texture shifted by (2, 1) px."""
    import cv2

    rng = np.random.default_rng(0)
    tex = cv2.GaussianBlur(rng.integers(0, 256, (size + 16, size + 16, 3)).astype(np.float32),
                           (0, 0), 3)
    tex = ((tex - tex.min()) / (np.ptp(tex) + 1e-9) * 255).astype(np.uint8)
    return (np.ascontiguousarray(tex[8:8 + size, 8:8 + size]),
            np.ascontiguousarray(tex[7:7 + size, 6:6 + size]))


def flow_costs(size: int, reps: int) -> tuple[float, float]:
    spec = CameraSpec(name=CAM, role=Role.WRIST, height=size, width=size)
    env = EnvSpec(cameras=(spec,), action_dim=7, proprio_dim=9,
                  proprio_layout={"eef_pos": (0, 3), "eef_quat": (3, 7)})
    a, b = _frames(size)
    prop = np.r_[0, 0, 1, 0, 0, 0, 1, 0, 0]

    def obs(q, px):
        f = (Frame(camera=CAM, pixels=px, provenance=Provenance.CAMERA, step=8 * q)
             if px is not None else Frame.missing(CAM, 8 * q))
        return Observation(frames={CAM: f}, proprio=prop, instruction="", step=8 * q, query=q)

    history = [obs(0, a), obs(1, b)]
    p = FlowPredictor()
    start = _ms(lambda: p.start([spec], history, env), reps)
    p.start([spec], history, env)
    later = obs(5, None)
    predict = _ms(lambda: p.predict(later, np.zeros((8, 7))), reps)
    return start, predict


def render_costs(reps: int) -> dict[int, float] | None:
    try:
        import robosuite as suite
        from robosuite.controllers import load_composite_controller_config

        from mail_robosuite.rendering import OffscreenRenderer
    except Exception as e:  # noqa: BLE001
        print(f"(render baseline unavailable: {type(e).__name__}: {e})")
        return None
    env = suite.make("Lift", robots="Panda",
                     controller_configs=load_composite_controller_config(controller="BASIC"),
                     has_renderer=False, has_offscreen_renderer=False, use_camera_obs=False)
    env.reset()
    model, data = env.sim.model._model, env.sim.data._data
    cam_id = env.sim.model.camera_name2id(CAM)
    out = {}
    r = OffscreenRenderer(model, max(SIZES), max(SIZES), fast=True)
    try:
        for size in SIZES:
            out[size] = _ms(lambda: r.render(data, cam_id, size, size), reps)
    finally:
        r.close()
        env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=50)
    ap.add_argument("--no-render", action="store_true", help="skip the MuJoCo baseline")
    args = ap.parse_args()
    import cv2

    render = None if args.no_render else render_costs(args.reps)
    print(f"flow route, median of {args.reps} calls, OpenCV threads = {cv2.getNumThreads()}")
    print(f"{'size':>5} {'start ms':>9} {'predict ms':>11} {'render ms':>10} "
          f"{'predict/render':>15} {'start/render':>13}")
    for size in SIZES:
        start, predict = flow_costs(size, args.reps)
        rend = render.get(size) if render else None
        cols = (f"{rend:10.2f} {predict / rend:15.2f} {start / rend:13.2f}" if rend
                else f"{'-':>10} {'-':>15} {'-':>13}")
        print(f"{size:>4}² {start:9.2f} {predict:11.2f} {cols}")


if __name__ == "__main__":
    main()
