"""Demonstrations round-trip through the robomimic-style HDF5 layout."""

import h5py
import numpy as np
import pytest

from mail_reference.demos import DemoEpisode, dataset_digest, load_demos, write_hdf5


def _ep(task, n, seed):
    rng = np.random.default_rng(seed)
    return DemoEpisode(task=task, instruction=f"do {task}", scene_index=seed, scene_seed=100 + seed,
                       success=True, noisy=bool(seed % 2),
                       images={c: rng.integers(0, 256, (n, 64, 64, 3), dtype=np.uint8)
                               for c in ("robot0_eye_in_hand", "agentview")},
                       proprio=rng.normal(size=(n, 9)), actions=rng.uniform(-1, 1, (n, 7)))


def test_roundtrip_and_robomimic_layout(tmp_path):
    eps = [_ep("Lift", 5, 0), _ep("Door", 7, 1), _ep("Lift", 3, 2)]
    path = write_hdf5(tmp_path / "d.hdf5", eps, {"suite": "embedded"})
    back = load_demos(path)
    assert [e.task for e in back] == ["Lift", "Door", "Lift"]
    for a, b in zip(eps, back):
        assert a.scene_seed == b.scene_seed and a.noisy == b.noisy
        assert np.array_equal(a.actions, b.actions) and np.array_equal(a.proprio, b.proprio)
        for c in a.images:
            assert np.array_equal(a.images[c], b.images[c])
    with h5py.File(path) as f:
        assert f["data"].attrs["total"] == 15
        assert f["data/demo_1"].attrs["num_samples"] == 7
        assert f["data/demo_1/obs/agentview_image"].shape == (7, 64, 64, 3)
        assert np.array_equal(f["data/demo_0/obs/robot0_eef_pos"][()], eps[0].proprio[:, :3])
        assert f["data/demo_2/dones"][()].tolist() == [0, 0, 1]
        assert [n.decode() for n in f["mask/Lift"][()]] == ["demo_0", "demo_2"]
    only = load_demos(path, tasks=["Door"], cameras=["agentview"])
    assert len(only) == 1 and list(only[0].images) == ["agentview"]
    assert len(dataset_digest(path)) == 64


def test_load_errors_name_file_and_cause(tmp_path):
    with pytest.raises(FileNotFoundError, match="mail record-demos"):
        load_demos(tmp_path / "none.hdf5")
    path = write_hdf5(tmp_path / "d.hdf5", [_ep("Lift", 2, 0)], {})
    with pytest.raises(ValueError, match="no camera \\['sideview'\\]"):
        load_demos(path, cameras=["sideview"])
    with pytest.raises(ValueError, match="no episodes of task\\(s\\) \\['Stack'\\]"):
        load_demos(path, tasks=["Stack"])
