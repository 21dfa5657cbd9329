"""The tiny world model's machinery (3b): samples as served, copy-last initialisation, the
backend contract through the adapter. Fixture episodes are synthetic (textures that move with
the integrated end-effector position), for speed; its quality is measured on the reference
demonstrations by ``mail world-model eval`` (see the package docs), not here.
"""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mail_sdk import CameraSpec, EnvSpec, Role  # noqa: E402
from mail_sdk import check as C  # noqa: E402
from mail_persistworld.backend import BackendUnavailable  # noqa: E402
from mail_persistworld.conditioning import integrate_deltas  # noqa: E402
from mail_persistworld.predictor import PersistWorldPredictor  # noqa: E402
from mail_persistworld.tiny import (SHIPPED_CHECKPOINT, Episode, StateLayout,  # noqa: E402
                                    TinyTrainConfig, TinyWorldModelBackend, _to_tensor,
                                    _to_uint8, build_model, make_samples, train)

VIEWS = ("agentview", "sideview", "robot0_eye_in_hand")


def synthetic_episode(seed: int, length: int = 40) -> Episode:
    rng = np.random.default_rng(seed)
    tex = [rng.integers(0, 256, (16, 16, 3), dtype=np.uint8).repeat(16, 0).repeat(16, 1)
           for _ in VIEWS]
    actions = np.zeros((length, 7))
    actions[:, :2] = rng.uniform(-0.5, 0.5, 2)
    actions[:, 6] = -1.0
    pos = np.zeros((length, 3))
    pos[:, 2] = 1.0
    for t in range(1, length):
        pos[t] = pos[t - 1] + 0.05 * actions[t - 1, :3]
    proprio = np.concatenate([pos, np.tile([0, 0, 0, 1, 0.04, -0.04], (length, 1))], 1)
    images = {}
    for v, name in enumerate(VIEWS):
        off = (100 + pos[:, :2] * 60).astype(int)
        images[name] = np.stack([tex[v][o[1]:o[1] + 64, o[0]:o[0] + 64] for o in off])
    return Episode(images=images, proprio=proprio, actions=actions)


def test_samples_are_built_as_the_adapter_serves_them():
    ep = synthetic_episode(0)
    data = make_samples([ep], VIEWS, StateLayout(), stride=4)
    x, s, y = data.batch(np.arange(len(data)))
    t = 8   # first sample: frames at 0 and 8, target at 16
    assert tuple(data.index[0]) == (0, t)
    assert x.shape[1:] == (2, 3, 64, 64, 3) and y.shape[1:] == (3, 64, 64, 3)
    assert np.array_equal(x[0, 0, 2], ep.images[VIEWS[2]][t - 8])
    assert np.array_equal(y[0, 1], ep.images[VIEWS[1]][t + 8])
    layout = StateLayout()
    nxt = integrate_deltas(layout.pose(ep.proprio[t]), ep.actions[t:t + 8],
                           position_scale=0.05, rotation_scale=0.5)[-1]
    np.testing.assert_allclose(s[0, 2], nxt.vector())
    np.testing.assert_allclose(s[0, 2, :3], ep.proprio[t + 8, :3], atol=1e-9)  # exact here
    # Without explicit views: third-person cameras in file order, then the wrist.
    wrist_first = Episode(images={VIEWS[2]: ep.images[VIEWS[2]], VIEWS[0]: ep.images[VIEWS[0]],
                                  VIEWS[1]: ep.images[VIEWS[1]]},
                          proprio=ep.proprio, actions=ep.actions)
    auto = make_samples([wrist_first], None, StateLayout(), stride=4)
    assert np.array_equal(auto.frames[0], data.frames[0])


def test_untrained_model_is_copy_last_frame():
    x, _, _ = make_samples([synthetic_episode(1)], VIEWS, StateLayout()).batch(np.arange(4))
    model = build_model()
    out = _to_uint8(model(_to_tensor(x), torch.zeros(4, 3, 7)))
    assert np.abs(out.astype(int) - x[:, 1]).max() <= 1


def test_trained_checkpoint_is_small_and_serves_through_the_adapter(tmp_path):
    eps = [synthetic_episode(i) for i in range(4)]
    out = tmp_path / "tiny.pt"
    ckpt = train(eps, TinyTrainConfig(views=VIEWS, steps=3, batch_size=4, held_out=0.25), out,
                 log=lambda *_: None)
    assert ckpt["steps"] == 3 and out.stat().st_size < 20e6
    assert {"one_step_psnr", "one_step_copy_psnr"} <= set(ckpt["metrics"]["all_views"])
    assert ckpt["metrics"]["first_third_person_and_wrist"]["views"] == [VIEWS[0], None, VIEWS[2]]
    backend = TinyWorldModelBackend(TinyWorldModelBackend.Config(checkpoint=str(out)))
    assert backend.spec.num_history == 1 and backend.spec.frame_hz == 2.5
    p = PersistWorldPredictor(PersistWorldPredictor.Config(backend="tiny", history_idx=(-2,)),
                              backend=backend)
    assert all(r.ok for r in C.run_checks(p, [C.check_predictor_contract]))
    # The embedded suite's cameras, third-person first: the checkpoint's view order.
    env = EnvSpec(cameras=(CameraSpec(name=VIEWS[2], role=Role.WRIST),
                           CameraSpec(name=VIEWS[0], role=Role.THIRD_PERSON),
                           CameraSpec(name=VIEWS[1], role=Role.THIRD_PERSON)),
                  action_dim=7, proprio_dim=9,
                  proprio_layout={"eef_pos": (0, 3), "eef_quat": (3, 7), "gripper_qpos": (7, 9)})
    assert [c.name for c in env.cameras_of(Role.THIRD_PERSON) + env.cameras_of(Role.WRIST)] \
        == list(backend.views)


def test_training_is_bounded_by_steps_and_reproduces_its_weights_digest(tmp_path):
    """Same data, seed, steps and threads ⇒ the same weights, bit for bit; another seed differs."""
    eps = [synthetic_episode(i) for i in range(4)]

    def run(name, seed):
        cfg = TinyTrainConfig(views=VIEWS, steps=4, batch_size=4, held_out=0.25, seed=seed,
                              threads=1)
        return train(eps, cfg, tmp_path / name, log=lambda *_: None)
    a, b, c = run("a.pt", 0), run("b.pt", 0), run("c.pt", 1)
    assert a["steps"] == 4 and len(a["weights_digest"]) == 64
    assert a["weights_digest"] == b["weights_digest"] and a["data_digest"] == b["data_digest"]
    assert c["weights_digest"] != a["weights_digest"]
    sa, sb = (torch.load(tmp_path / n, weights_only=False)["state_dict"] for n in ("a.pt", "b.pt"))
    assert all(torch.equal(sa[k], sb[k]) for k in sa)


def test_mail_world_model_train_writes_a_manifest_that_reproduces(manager, tmp_path, capsys):
    """`mail world-model train` on a `mail record-demos` file: the manifest beside the checkpoint
    names the command, seed, steps, demonstrations and data digests and the weights digest, and
    running its command again gives that weights digest."""
    import json
    import shlex

    from mail_sdk.cli import main as mail_main
    from mail_reference.demos import DemoEpisode, dataset_digest, write_hdf5

    demos = tmp_path / "demos.hdf5"
    write_hdf5(demos, [DemoEpisode(task=f"T{i % 2}", instruction="x", scene_index=i,
                                   scene_seed=i, success=True, images=e.images,
                                   proprio=e.proprio, actions=e.actions)
                       for i, e in enumerate(synthetic_episode(i) for i in range(4))], {})
    cmd = ["world-model", "train", "--demos", str(demos), "--out", str(tmp_path / "w.pt"),
           "--steps", "3", "--seed", "2"]
    assert mail_main(cmd) == 0
    m = json.loads((tmp_path / "w.json").read_text())
    assert m["seed"] == 2 and m["steps"] == 3 and m["threads"] == 1
    assert [d["sha256"] for d in m["demos"]] == [dataset_digest(demos)]
    assert len(m["data_digest"]) == 64
    assert m["checkpoint_sha256"] == __import__("hashlib").sha256(
        (tmp_path / "w.pt").read_bytes()).hexdigest()
    (tmp_path / "w.pt").unlink()
    again = shlex.split(m["command"])[1:]
    assert again[:2] == ["world-model", "train"] and mail_main(again) == 0
    assert json.loads((tmp_path / "w.json").read_text())["weights_digest"] == m["weights_digest"]
    capsys.readouterr()


def test_missing_checkpoint_says_how_to_train(tmp_path):
    with pytest.raises(BackendUnavailable, match="no checkpoint at .*mail world-model train"):
        TinyWorldModelBackend(TinyWorldModelBackend.Config(checkpoint=str(tmp_path / "x.pt")))


@pytest.mark.skipif(not SHIPPED_CHECKPOINT.is_file(), reason="no shipped checkpoint")
def test_shipped_checkpoint_is_registered_small_and_beats_copy_last(manager, capsys):
    from mail_sdk.cli import main as mail_main
    assert SHIPPED_CHECKPOINT.stat().st_size < 20e6
    backend = TinyWorldModelBackend()
    assert backend.spec.absent_views   # trained with view dropout
    for m in backend.metrics.values():   # held-out demonstrations, recorded by training
        assert m["one_step_psnr_third_person"] > m["one_step_copy_psnr_third_person"]
        assert m["rollout_psnr_third_person"] > m["rollout_copy_psnr_third_person"]
    assert mail_main(["check", "predictor", "tiny-world-model"]) == 0
    assert "all checks passed" in capsys.readouterr().out
