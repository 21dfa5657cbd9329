"""LeRobotPolicy in-process, against lerobot 0.4.4 itself (runs in .venv-lerobot; in an
environment without lerobot it is skipped, and test_lerobot_env.py runs it there).

Small randomly initialised policies built from configs: ACT (resnet18 from scratch,
``pretrained_backbone_weights=None``) and Diffusion (n_obs_steps 2) — nothing downloaded.
"""

import numpy as np
import pytest

pytest.importorskip("lerobot", reason="lerobot is not installed here: these tests run in "
                    ".venv-lerobot (bash adapters/lerobot/setup.sh; test_lerobot_env.py)")

import torch  # noqa: E402

from mail_sdk import CameraSpec, PluginError, Role, make_policy  # noqa: E402
from mail_sdk.check import check_policy, make_observation  # noqa: E402

CAMERAS = [CameraSpec(name="hand", role=Role.WRIST, height=64, width=64),
           CameraSpec(name="front", role=Role.THIRD_PERSON, height=64, width=64)]
ACT = {"pretrained_backbone_weights": None, "dim_model": 32, "n_heads": 2,
       "dim_feedforward": 64, "n_encoder_layers": 1, "n_decoder_layers": 1,
       "n_vae_encoder_layers": 1, "chunk_size": 12, "n_action_steps": 8}
DIFFUSION = {"pretrained_backbone_weights": None, "n_obs_steps": 2, "horizon": 16,
             "n_action_steps": 8, "down_dims": [32, 64], "diffusion_step_embed_dim": 32,
             "num_inference_steps": 3, "crop_shape": None, "spatial_softmax_num_keypoints": 8,
             "use_group_norm": False}


def act(**over):
    return make_policy("lerobot", policy_type="act", cameras=CAMERAS, action_dim=7,
                       state_dim=9, policy_config={**ACT, **over.pop("policy_config", {})},
                       **over)


def diffusion(**over):
    return make_policy("lerobot", policy_type="diffusion", cameras=CAMERAS, action_dim=7,
                       state_dim=9, policy_config=DIFFUSION, **over)


def obs(seed, query=0, missing=()):
    return make_observation(CAMERAS, 9, seed=seed, query=query, missing=missing)


@pytest.mark.parametrize("make", [act, diffusion], ids=["act", "diffusion"])
def test_mail_check_policy_passes(make):
    p = make()
    results = check_policy(p)
    assert all(r.ok for r in results), [(r.name, r.message) for r in results if not r.ok]
    assert p.spec.horizon == 8 and p.spec.action_dim == 7 and p.spec.proprio_dim == 9
    assert p.spec.supports_masks is False  # neither ACT nor Diffusion masks cameras


def test_chunk_is_lerobots_own_chunk_through_its_pipelines():
    """act() = the first n_action_steps of lerobot's predict_action_chunk, postprocessed."""
    p = act()
    p.reset(0, "lift")
    o = obs(1)
    got = p.act(o).actions
    with torch.inference_mode():
        want = p.post(p.policy.predict_action_chunk(p.batch(o))[0, :8])
    np.testing.assert_allclose(got, want.numpy(), rtol=1e-6, atol=1e-6)


def test_every_query_computes_a_fresh_chunk_the_queue_is_flushed():
    """At T_f the engine discards the rest of a chunk and re-queries (§3.2): the next act()
    must not serve the policy's queued actions of the previous observation."""
    p, fresh = act(policy_config={"n_action_steps": 12}), act(policy_config={"n_action_steps": 12})
    p.reset(0, "lift")
    p.act(obs(1, query=0))
    after = p.act(obs(2, query=1)).actions  # the previous chunk's queue would still hold 11
    fresh.reset(0, "lift")
    alone = fresh.act(obs(2, query=1)).actions
    assert np.array_equal(after, alone)
    assert len(p.policy._action_queue) == 0


def test_diffusion_keeps_its_observation_history_across_the_flush():
    """Flushing the action queue keeps lerobot's other state: Diffusion's chunk at query 1
    is conditioned on the observations of queries 0 and 1."""
    p, q = diffusion(), diffusion()
    p.reset(3, "lift")
    p.act(obs(1, query=0))
    with_history = p.act(obs(2, query=1)).actions
    q.reset(3, "lift")
    q.act(obs(2, query=0))  # a different history, the same last observation and noise seed
    without = q.act(obs(2, query=1)).actions
    assert not np.allclose(with_history, without)
    assert len(p.policy._queues["observation.state"]) == 2


def test_seed_fixes_the_noise_and_instances_do_not_share_a_stream():
    """reset(seed) makes Diffusion's sampling deterministic; interleaving another instance
    (as `mail serve --sessions` does) or other torch draws changes nothing."""
    a, b = diffusion(), diffusion()
    a.reset(7, "lift")
    alone = [a.act(obs(i, query=i)).actions for i in range(2)]
    a.reset(7, "lift")
    b.reset(8, "lift")
    mixed = []
    for i in range(2):
        mixed.append(a.act(obs(i, query=i)).actions)
        torch.rand(100)
        other = b.act(obs(i, query=i)).actions
    assert all(np.array_equal(x, y) for x, y in zip(alone, mixed))
    assert not np.allclose(other, mixed[1])  # seed 8 draws other noise: the check can fail


def test_missing_camera_is_a_zero_image_for_policies_without_masks():
    p = act()
    p.reset(0, "lift")
    missing = p.act(obs(4, missing={"hand"})).actions
    zeros = make_observation(CAMERAS, 9, seed=4, overrides={"hand": np.zeros((64, 64, 3),
                                                                          np.uint8)})
    p.reset(0, "lift")
    assert np.array_equal(missing, p.act(zeros).actions)
    p.reset(0, "lift")
    assert not np.array_equal(missing, p.act(obs(4)).actions)  # the camera matters when seen


def test_same_config_same_weights_different_seed_other_weights():
    a, b, c = act(), act(), act(init_seed=1)
    assert a.spec.weights == b.spec.weights != c.spec.weights
    for p in (a, b, c):
        p.reset(0, "lift")
    o = obs(5)
    assert np.array_equal(a.act(o).actions, b.act(o).actions)
    assert not np.array_equal(a.act(o).actions, c.act(o).actions)


def test_bad_configs_name_the_cause():
    with pytest.raises(PluginError, match=r"image_keys names cameras \['nope'\] that are "
                       "not in cameras"):
        act(image_keys={"nope": "top"})
    with pytest.raises(PluginError, match="random initialisation .* needs action_dim"):
        make_policy("lerobot", policy_type="act", cameras=CAMERAS, policy_config=ACT)
    with pytest.raises(PluginError, match="state_indices pick 2 entries but observation.state "
                       "has 9"):
        act(state_indices=[0, 1])


def test_a_saved_checkpoint_loads_back_as_the_same_policy(tmp_path):
    """save_pretrained → `pretrained: PATH` (lerobot's from_pretrained and processor files)."""
    a = act()
    a.save_pretrained(str(tmp_path / "ckpt"))
    b = make_policy("lerobot", policy_type="act", pretrained=str(tmp_path / "ckpt"),
                    cameras=CAMERAS)
    assert (b.spec.horizon, b.spec.action_dim, b.spec.proprio_dim) == (8, 7, 9)
    assert b.spec.weights == str(tmp_path / "ckpt")
    for p in (a, b):
        p.reset(0, "lift")
    assert np.array_equal(a.act(obs(1)).actions, b.act(obs(1)).actions)


def test_torchvision_imports_in_any_program_of_this_environment():
    """The .pth line of setup.sh: lerobot's torchvision layers import beside CPU torch even
    where mail_lerobot is not imported first (its compiled ops cannot load there)."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import torchvision.models, torchvision.ops.misc"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]


@pytest.mark.parametrize("family", ["pi0", "pi05"])
def test_pi0_family_masks_the_camera_the_batch_leaves_out(family):
    """What `supports_masks` rests on, read from lerobot itself: pi0's / pi0.5's own
    `_preprocess_images` (the model is too big to build here, so it runs on a stand-in self
    with the features of our batch) turns the camera we leave out into an empty camera with
    image mask 0 (eq. 11)."""
    import importlib
    from types import SimpleNamespace

    module = importlib.import_module(f"lerobot.policies.{family}.modeling_{family}")
    preprocess = getattr(module, "PI0Policy" if family == "pi0" else "PI05Policy"
                         )._preprocess_images
    p = act(missing="mask")  # ACT's features stand in for pi0's
    assert p.spec.supports_masks
    me = SimpleNamespace(config=SimpleNamespace(image_features=p.policy.config.image_features,
                                                image_resolution=(64, 64)),
                         parameters=lambda: iter([torch.zeros(1)]))
    images, masks = preprocess(me, p.batch(obs(1, missing={"hand"})))
    assert [bool(m.item()) for m in masks] == [True, False]  # front seen, hand masked
    assert torch.all(images[1] == -1)  # the empty camera: SigLIP's padding value
    with pytest.raises(ValueError, match="All image features are missing"):  # hence B below
        preprocess(me, {k: v for k, v in p.batch(obs(1)).items()
                        if not k.startswith("observation.images.")})
    _, masks = preprocess(me, p.batch(obs(1, missing={"hand", "front"})))
    assert len(masks) == 2  # B: every camera goes in as a zero image (lerobot needs one)
