"""The tiny-world-model route end to end on real MuJoCo renders of the embedded suite.

The scripted expert drives a benchmark scene of Stack; the third-person cameras are lost at
the third query and the shipped tiny world model serves them through the router (eq. 5) under
the world-model gate (Table 5). Slow (rendering, a model); runs in CI.
"""

from __future__ import annotations

import numpy as np
import pytest

from mail_sdk import Frame, Observation, Provenance, Role
from mail_sdk.plugins import make_gate, make_policy, make_predictor, make_suite
from mail_sdk.routing import Route, Router
from mail_persistworld.predictor import resize
from mail_persistworld.tiny import SHIPPED_CHECKPOINT, psnr

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not SHIPPED_CHECKPOINT.is_file(),
                                 reason="no shipped tiny world model checkpoint")]


@pytest.mark.parametrize("policy_cameras", [None, ("agentview", "robot0_eye_in_hand")],
                         ids=["all-cameras", "agentview+wrist"])
def test_tiny_world_model_route_on_rendered_stack(manager, policy_cameras):
    # The router sees only the policy's cameras: all three, or (like the reference policy)
    # agentview and the wrist, which leaves the model's second third-person slot absent.
    pytest.importorskip("torch")
    suite = make_suite("embedded")
    task = next(t for t in suite.tasks if t.name == "Stack")
    scene = suite.scenes("Stack")[0]
    env = suite.make_env("Stack")
    try:
        expert = make_policy("scripted-expert")
        expert.bind(env)
        env.reset(scene)
        expert.reset(scene.seed, task.instruction)
        cams = tuple(c for c in env.spec.cameras
                     if policy_cameras is None or c.name in policy_cameras)
        third = [c.name for c in cams if c.role is Role.THIRD_PERSON]
        router = Router(cams, env.spec, routes={Role.THIRD_PERSON: Route(
            make_predictor("tiny-world-model", backend_config={"threads": 1}),
            make_gate("world-model"), "tiny-world-model/world-model")})
        executed = np.zeros((0, 7))
        model_db, copy_db, records = [], [], []
        last_real = None
        for q in range(9):
            step = 8 * q
            lost = q >= 2
            images = env.render([c.name for c in cams])   # truth, compared but never routed
            frames = {c.name: (Frame.missing(c.name, step) if lost and c.name in third else
                               Frame(camera=c.name, pixels=images[c.name],
                                     provenance=Provenance.CAMERA, step=step)) for c in cams}
            obs = Observation(frames=frames, proprio=env.proprio(), instruction=task.instruction,
                              step=step, query=q)
            seen, rec = router.route(obs, executed)
            if lost:
                records.append(rec[Role.THIRD_PERSON])
                if rec[Role.THIRD_PERSON].state == "accepted":
                    for name in third:
                        truth = resize(images[name], 64, 64)
                        model_db.append(psnr(resize(seen.frames[name].pixels, 64, 64), truth))
                        copy_db.append(psnr(resize(last_real[name], 64, 64), truth))
            else:
                last_real = {n: images[n] for n in third}
            executed = np.asarray(expert.act(seen).actions[:8])   # planned closed-loop, exact
            for a in executed:
                env.step(a)
    finally:
        env.close()
    # In-domain scene: the route is admitted, block by block, with sane diagnostics.
    first = records[0]
    assert first.state == "accepted", first
    d = first.diagnostics
    assert d["wrist_consistency"] <= 0.20 and d["ood_fraction"] <= 0.35
    assert 0.0 < d["visual_change"] <= 0.35
    assert [r.state for r in records] == ["accepted"] * 7      # 7 blocks, under the cap of 8
    assert [r.generations for r in records] == list(range(1, 8))
    # It predicts the moving scene better than the frozen last frame (measured with the
    # shipped checkpoint: 18.0 vs 16.2 dB with all cameras, 16.9 vs 13.8 dB for agentview
    # with the second slot absent, over the 7 blocks).
    assert len(model_db) == 7 * len(third)
    assert np.mean(model_db) >= np.mean(copy_db) + 1.0, (np.mean(model_db), np.mean(copy_db))
