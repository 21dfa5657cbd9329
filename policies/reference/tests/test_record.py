"""Recording a real scripted-expert demonstration on a training scene (real MuJoCo rendering)."""

import numpy as np
import pytest

pytest.importorskip("robosuite")

from mail_sdk import make_policy, make_suite  # noqa: E402
from mail_reference.demos import load_demos, record_episode, write_hdf5  # noqa: E402
from mail_reference.preprocess import downsample  # noqa: E402


@pytest.mark.slow
def test_record_lift_training_scene_with_every_camera(manager, tmp_path):
    suite = make_suite("embedded")
    scene = suite.scenes("Lift", "train")[0]
    assert scene.split == "train"
    env = suite.make_env("Lift")
    try:
        cams = [c.name for c in env.spec.cameras]
        env.reset(scene)
        first = env.render(cams)
        ep = record_episode(env, make_policy("scripted-expert", chunk=1), scene,
                            "lift the red cube", 150)
    finally:
        env.close()
    assert ep.success and 10 < ep.length < 150
    assert sorted(ep.images) == sorted(cams) and len(cams) == 3
    for c in cams:
        assert ep.images[c].shape == (ep.length, 64, 64, 3)
        # Stored frames are exactly what the reference policy computes from a 128² render.
        assert np.array_equal(ep.images[c][0], downsample(first[c], 64))
    assert ep.actions.shape == (ep.length, 7) and np.abs(ep.actions).max() <= 1.0
    back = load_demos(write_hdf5(tmp_path / "d.hdf5", [ep], {}))[0]
    assert np.array_equal(back.images[cams[0]], ep.images[cams[0]])


@pytest.mark.slow
def test_mail_demos_recording_is_reproducible(manager, tmp_path):
    # Shipped checkpoints record the sha256 of their demonstrations; `mail record-demos` with the
    # same arguments must give back that very file, so retraining can reproduce them.
    from mail_reference.demos import DemoConfig, dataset_digest, record

    cfg = DemoConfig(tasks=("Lift",), episodes=2, max_attempts=2, workers=1, noise_fraction=1.0)
    a = record(cfg, tmp_path / "a.hdf5", log=lambda _: None)
    b = record(cfg, tmp_path / "b.hdf5", log=lambda _: None)
    assert a["tasks"]["Lift"]["kept"] == 2
    assert a["digest"] == b["digest"] == dataset_digest(tmp_path / "b.hdf5")
    eps = load_demos(tmp_path / "a.hdf5")
    assert all(e.noisy for e in eps) and [e.scene_index for e in eps] == [0, 1]
