"""The trainer is deterministic and the matched fine-tunes differ only in the curriculum."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from mail_reference.policy import load_checkpoint  # noqa: E402
from mail_reference.train import TrainConfig, TrainData, _random_shift, train  # noqa: E402

CAMS = ("robot0_eye_in_hand", "agentview", "sideview")
ROLES = ("wrist", "third_person", "third_person")


def synthetic(n_eps=8, length=24, seed=0):
    """The wrist camera's brightness and a bright square's position are the actions to output.

    Both stay put within an episode, so the whole chunk of h actions is predictable from the
    wrist pixels alone (third-person cameras show noise, proprio is zeros)."""
    rng = np.random.default_rng(seed)
    eps = []
    for e in range(n_eps):
        imgs = rng.integers(0, 40, (length, 3, 64, 64, 3), dtype=np.uint8)
        level = int(rng.integers(0, 160))
        imgs[:, 0] += np.uint8(level)
        y, x = rng.integers(4, 52, 2)
        imgs[:, 0, y:y + 8, x:x + 8] = 255
        act = np.zeros((length, 7), np.float32)
        act[:, 0] = (level - 80) / 80.0
        act[:, 1:3] = (np.array([y, x]) - 28) / 24.0
        eps.append({"images": imgs, "proprio": np.zeros((length, 9), np.float32),
                    "actions": act, "instruction": f"task {e % 2}"})
    return TrainData.from_episodes(eps, CAMS, ROLES)


def small(stage="base", steps=12, **kw):
    kw = {"batch_size": 16, "threads": 1, "warmup": 2, "log_every": 4, **kw}
    return TrainConfig(stage=stage, steps=steps,
                       model={"d_model": 64, "n_layers": 1, "ffn": 64, "head_hidden": 64}, **kw)


def test_same_seed_same_weights_and_different_seed_differs(tmp_path):
    data = synthetic()
    a = train(data, small(seed=1), tmp_path / "a.pt", log=lambda s: None)
    b = train(data, small(seed=1), tmp_path / "b.pt", log=lambda s: None)
    c = train(data, small(seed=2), tmp_path / "c.pt", log=lambda s: None)
    assert a["weights_digest"] == b["weights_digest"] and a["l1_curve"] == b["l1_curve"]
    assert c["weights_digest"] != a["weights_digest"]
    ma, _, _ = load_checkpoint(str(tmp_path / "a.pt"))
    mb, _, _ = load_checkpoint(str(tmp_path / "b.pt"))
    for (k, va), (_, vb) in zip(ma.state_dict().items(), mb.state_dict().items()):
        assert torch.equal(va, vb), k
    assert (tmp_path / "a.json").is_file()


def test_finetunes_matched_except_curriculum(tmp_path):
    data = synthetic()
    train(data, small(seed=0), tmp_path / "base.pt", log=lambda s: None)
    kw = dict(steps=10, seed=5, init=str(tmp_path / "base.pt"))
    clean = train(data, small("clean-ft", **kw), tmp_path / "clean.pt", log=lambda s: None)
    mvft = train(data, small("mvft", **kw), tmp_path / "mvft.pt", log=lambda s: None)
    assert clean["init_weights_digest"] == mvft["init_weights_digest"]
    assert clean["masked_fraction"] == 0.0
    # Table 5: 40 % of episodes faulted, about half their frames lost → a clearly non-zero share.
    assert 0.03 < mvft["masked_fraction"] < 0.5
    assert clean["weights_digest"] != mvft["weights_digest"]
    again = train(data, small("mvft", **kw), None, log=lambda s: None)
    assert again["weights_digest"] == mvft["weights_digest"]


def test_learns_from_pixels():
    # Normalised L1 of predicting the mean is ~0.87 here; only the wrist pixels tell the
    # target, so a clear fall means the encoder → attention → head path learns.
    data = synthetic(n_eps=16, length=8)
    meta = train(data, small(steps=150, lr=1e-3, shift=0, log_every=25), None, log=lambda s: None)
    assert meta["l1_curve"][-1] < 0.8 * meta["l1_curve"][0], meta["l1_curve"]


def test_stage_errors_name_the_fix():
    data = synthetic(n_eps=2)
    with pytest.raises(ValueError, match="pass --init"):
        train(data, small("mvft"), None)
    with pytest.raises(ValueError, match="no episodes"):
        TrainData.from_episodes([], CAMS, ROLES)


def test_random_shift_moves_content_by_at_most_pad():
    img = np.zeros((1, 1, 16, 16, 3), np.uint8)
    img[0, 0, 8, 8] = 255
    for s in range(20):
        out = _random_shift(img, 2, np.random.default_rng(s))
        y, x = np.argwhere(out[0, 0, :, :, 0] == 255)[0]
        assert abs(y - 8) <= 2 and abs(x - 8) <= 2 and out.shape == img.shape


def test_chunk_targets_pad_with_last_action():
    data = synthetic(n_eps=2, length=5)
    idx = data.chunk_index(4)
    assert idx[0].tolist() == [0, 1, 2, 3] and idx[3].tolist() == [3, 4, 4, 4]
    assert idx[5].tolist() == [5, 6, 7, 8]


def _demo_file(path, task, instruction, n, seed, suite=None):
    from mail_reference.demos import DemoEpisode, write_hdf5

    rng = np.random.default_rng(seed)
    eps = [DemoEpisode(task=task, instruction=instruction, scene_index=i, scene_seed=i,
                       success=True,
                       images={c: rng.integers(0, 256, (6, 64, 64, 3), dtype=np.uint8)
                               for c in ("robot0_eye_in_hand", "agentview")},
                       proprio=rng.normal(size=(6, 9)), actions=rng.uniform(-1, 1, (6, 7)))
           for i in range(n)]
    return write_hdf5(path, eps, {"suite": suite} if suite else {})


def test_mail_train_all_stages_records_provenance(tmp_path):
    # `mail train --stage all` on two robomimic-style files (one per suite, as the shipped
    # checkpoints are made): three checkpoints, the JSON beside each names the command and,
    # per file, its sha256 and how it was recorded; both FTs start from base.
    import json

    from mail_sdk.cli import main
    from mail_reference.demos import dataset_digest

    demos = _demo_file(tmp_path / "d.hdf5", "Lift", "lift the red cube", 3, 0)
    long = _demo_file(tmp_path / "long.hdf5", "NutAssemblySquare",
                      "put the square nut on the square peg", 2, 1, suite="embedded-long")
    made = {"command": "mail record-demos --episodes 3", "digest": "x"}  # what `mail record-demos` writes
    (tmp_path / "d.json").write_text(json.dumps(made))
    rc = main(["train", "--stage", "all", "--demos", str(demos), "--demos", str(long),
               "--steps", "3", "--ft-steps", "2", "--batch-size", "4", "--threads", "1",
               "--out", str(tmp_path / "ck")])
    assert rc == 0
    recs = {s: json.loads((tmp_path / "ck" / f"{s}.json").read_text())
            for s in ("base", "clean-ft", "mvft")}
    assert recs["clean-ft"]["init_weights_digest"] == recs["base"]["weights_digest"]
    assert recs["mvft"]["init_weights_digest"] == recs["base"]["weights_digest"]
    for r in recs.values():
        assert r["command"].startswith("mail ") and r["cameras"] == [
            "robot0_eye_in_hand", "agentview"]
        assert [d["sha256"] for d in r["demos"]] == [dataset_digest(demos), dataset_digest(long)]
        assert [d["recorded"] for d in r["demos"]] == [made, None]
    assert recs["base"]["n_episodes"] == 5   # both files' episodes
    with pytest.raises(FileNotFoundError, match=r"demonstrations .*nope.hdf5: no such file"):
        main(["train", "--demos", str(demos), "--demos", str(tmp_path / "nope.hdf5"),
              "--out", str(tmp_path / "ck2")])
    assert not (tmp_path / "ck2").exists()   # nothing written
    assert recs["mvft"]["train_config"]["steps"] == recs["clean-ft"]["train_config"]["steps"] == 2
