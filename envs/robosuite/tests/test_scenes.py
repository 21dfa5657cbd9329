"""Frozen scenes (paper §3.2): written once, content-hashed, byte-identical for every rollout.

The store's bookkeeping is tested with a tiny pure-Python freezer; the simulator-backed claims
(a scene never depends on how many resets came before it; the shipped store is exactly what
this code builds) run real MuJoCo, in separate processes where the claim is about processes.
"""

from __future__ import annotations

import gzip
import json

import pytest

from mail_sdk.protocols import Scene
from mail_robosuite.scenes import FrozenScene, SceneError, SceneStore, build_scenes
from mail_robosuite.suites import load_suite_data, read_suite_file, scene_seed

from .conftest import run_py

TASKS = [t.name for t in load_suite_data("embedded").tasks]


def tiny_suite(n_bench=3, n_train=2):
    d = load_suite_data("embedded")
    return d.model_copy(update={"n_bench": n_bench, "n_train": n_train, "shipped": False})


def fake_freeze(log=None):
    """A deterministic stand-in backend: the state is a function of (task, split, seed)."""
    def for_task(task):
        def freeze(split, index, seed):
            if log is not None:
                log.append((task, split, index))
            return FrozenScene(state=f"{task}|{split}|{seed}".encode() * 3,
                               model_xml=f"<mujoco model='{task}'/>",
                               episode={"task": task, "index": index, "seed": seed})
        return freeze
    return for_task


def scene(d, task="Lift", split="bench", i=0):
    return Scene(suite=d.name, task=task, index=i, split=split,
                 seed=scene_seed(d.name, task, split, i))


# -- the store's bookkeeping (no simulator) --------------------------------------------------

def test_build_writes_once_and_reads_back(tmp_path):
    d = tiny_suite()
    root = build_scenes(d, fake_freeze(), tmp_path, log=lambda s: None)
    assert root == tmp_path / "embedded"
    store = SceneStore.open(d, tmp_path)
    assert store.verify() == []
    sc = scene(d, "Stack", "train", 1)
    assert store.state(sc) == f"Stack|train|{sc.seed}".encode() * 3
    assert store.episode(sc)["index"] == 1
    assert store.model_xml(sc) == "<mujoco model='Stack'/>"
    with pytest.raises(SceneError, match=r"already has tasks .*pass --force to rebuild"):
        build_scenes(d, fake_freeze(), tmp_path, log=lambda s: None)


def test_rebuild_is_byte_identical_and_partial_builds_keep_the_rest(tmp_path):
    d = tiny_suite()
    build_scenes(d, fake_freeze(), tmp_path, log=lambda s: None)
    before = {p.name: p.read_bytes() for p in (tmp_path / "embedded").rglob("*") if p.is_file()}
    calls = []
    build_scenes(d, fake_freeze(calls), tmp_path, tasks=["Door"], force=True,
                 log=lambda s: None)
    assert {c[0] for c in calls} == {"Door"}  # only the named task was re-frozen
    after = {p.name: p.read_bytes() for p in (tmp_path / "embedded").rglob("*") if p.is_file()}
    assert after == before
    assert SceneStore.open(d, tmp_path).verify() == []


def test_missing_builds_only_the_tasks_the_store_lacks(tmp_path):
    """A setup script run again (``mail scenes build --missing``) keeps what is built."""
    d = tiny_suite()
    build_scenes(d, fake_freeze(), tmp_path, tasks=["Door"], log=lambda s: None)
    before = (tmp_path / "embedded" / "Door").exists()
    calls = []
    build_scenes(d, fake_freeze(calls), tmp_path, missing=True, log=lambda s: None)
    assert before and calls and "Door" not in {c[0] for c in calls}
    calls.clear()
    build_scenes(d, fake_freeze(calls), tmp_path, missing=True, log=lambda s: None)
    assert calls == []  # everything built: nothing frozen again
    assert SceneStore.open(d, tmp_path).verify() == []


def test_a_failed_build_leaves_the_old_store(tmp_path):
    d = tiny_suite()
    build_scenes(d, fake_freeze(), tmp_path, log=lambda s: None)

    def broken(task):
        def freeze(split, index, seed):
            raise RuntimeError("simulator crashed")
        return freeze

    with pytest.raises(RuntimeError, match="simulator crashed"):
        build_scenes(d, broken, tmp_path, force=True, log=lambda s: None)
    assert SceneStore.open(d, tmp_path).verify() == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["embedded"]  # no temp dir left


@pytest.mark.parametrize("victim", ["Lift/bench.bin.gz", "Lift/bench.json",
                                    "models/{model}"])
def test_a_tampered_file_is_refused_by_name(tmp_path, victim):
    d = tiny_suite()
    root = build_scenes(d, fake_freeze(), tmp_path, log=lambda s: None)
    model = next((root / "models").iterdir()).name
    path = root / victim.format(model=model)
    raw = bytearray(path.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    store = SceneStore.open(d, tmp_path)
    problems = store.verify()
    assert problems and all(str(path) in p for p in problems[:1])
    assert "refusing to run this scene file" in problems[0]
    if not victim.startswith("models"):
        with pytest.raises(SceneError, match=str(path)):
            store.state(scene(d))


def test_a_scene_whose_state_was_swapped_fails_its_own_hash(tmp_path):
    d = tiny_suite()
    root = build_scenes(d, fake_freeze(), tmp_path, log=lambda s: None)
    # Rewrite the blob consistently with the manifest but not with the per-scene hash.
    blob = gzip.decompress((root / "Lift/bench.bin.gz").read_bytes()).replace(b"Lift", b"Lxft")
    (root / "Lift/bench.bin.gz").write_bytes(gzip.compress(blob, mtime=0))
    m = json.loads((root / "manifest.json").read_text())
    import hashlib
    m["files"]["Lift/bench.bin.gz"] = hashlib.sha256(
        (root / "Lift/bench.bin.gz").read_bytes()).hexdigest()
    (root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(SceneError, match=r"bench.bin.gz: scene 0 fails its hash; refusing"):
        SceneStore.open(d, tmp_path).state(scene(d))


def test_missing_and_stale_stores_say_how_to_fix(tmp_path):
    d = tiny_suite()
    with pytest.raises(SceneError, match=r"no frozen scenes .*run `mail scenes build embedded "
                       r"--out "):
        SceneStore.open(d, tmp_path).state(scene(d))
    build_scenes(d, fake_freeze(), tmp_path, log=lambda s: None)
    edited = d.model_copy(update={"settle_steps": 3})
    with pytest.raises(SceneError, match=r"built from different suite data.*--force"):
        SceneStore.open(edited, tmp_path).state(scene(edited))
    with pytest.raises(SceneError, match=r"stale .*--force"):
        build_scenes(edited, fake_freeze(), tmp_path, log=lambda s: None)


def test_a_scene_identity_must_match_the_store(tmp_path):
    d = tiny_suite()
    build_scenes(d, fake_freeze(), tmp_path, log=lambda s: None)
    store = SceneStore.open(d, tmp_path)
    with pytest.raises(SceneError, match=r"no scene 7 \(has 3\)"):
        store.state(scene(d, i=7))
    wrong = Scene(suite=d.name, task="Lift", index=0, split="bench", seed=1)
    with pytest.raises(SceneError, match=r"frozen with seed \d+, asked for 1"):
        store.state(wrong)


# -- the shipped store -----------------------------------------------------------------------

def test_the_shipped_store_verifies(embedded):
    store = embedded.store
    assert store.root == SceneStore.packaged_root("embedded")
    assert store.verify() == []
    d = embedded.data
    for task in TASKS:
        states = {store.state(s) for split in ("bench", "train")
                  for s in embedded.scenes(task, split)}
        assert len(states) == d.n_bench + d.n_train  # every scene distinct, splits disjoint
        assert len(store.task_model_sha256(task)) == 1  # one model per task, placement by state


# -- determinism on the real simulator ------------------------------------------------------

_RESETS = """
import json, sys
import numpy as np
from mail_robosuite.suites import EmbeddedSuite
suite = EmbeddedSuite()
order = [int(i) for i in sys.argv[1].split(",")]
out = {}
for task in sys.argv[2].split(","):
    env = suite.make_env(task)
    scenes = suite.scenes(task)
    digests, solved = {}, []
    for i in order:
        env.reset(scenes[i])
        digests[i] = env.state_digest()
        solved.append(env.success())
        for a in np.random.default_rng(i).uniform(-1, 1, (5, 7)):  # dirty the env in between
            env.step(a)
    out[task] = {"digests": digests, "solved": solved}
    env.close()
print(json.dumps(out))
"""


@pytest.mark.slow
def test_a_scene_never_depends_on_earlier_resets():
    """Same scene, two processes, different numbers of earlier resets ⇒ same state digest."""
    first = run_py(_RESETS, "4", ",".join(TASKS))
    later = run_py(_RESETS, "9,2,0,17,4", ",".join(TASKS))
    for task in TASKS:
        assert first[task]["digests"]["4"] == later[task]["digests"]["4"], task
        assert len(set(later[task]["digests"].values())) == 5
        assert not any(later[task]["solved"]), f"{task}: a frozen scene starts solved"


_FREEZE = """
import json, sys
from mail_robosuite.robosuite_env import RobosuiteEnv
from mail_robosuite.suites import load_suite_data, scene_seed
from mail_robosuite.scenes import SceneStore, sha256
from mail_sdk.protocols import Scene
data = load_suite_data("embedded")
store = SceneStore.open(data)
out = {}
for task in sys.argv[1].split(","):
    env = RobosuiteEnv(RobosuiteEnv.Config(task=task), suite_data=data, building=True)
    got = {}
    for split, i in [("train", 5), ("bench", 3), ("bench", 0), ("train", 5)]:
        seed = scene_seed("embedded", task, split, i)
        fs = env.freeze_scene(split, i, seed)
        shipped = store.state(Scene(suite="embedded", task=task, index=i, split=split, seed=seed))
        got.setdefault(f"{split}{i}", []).append([sha256(fs.state), fs.state == shipped])
    out[task] = got
    env.close()
print(json.dumps(out))
"""


@pytest.mark.slow
def test_freezing_is_reproducible_and_made_the_shipped_store():
    out = run_py(_FREEZE, ",".join(TASKS))
    for task, got in out.items():
        for key, runs in got.items():
            assert all(same for _, same in runs), f"{task} {key}: differs from the shipped store"
        assert got["train5"][0][0] == got["train5"][1][0]  # frozen again after other scenes


def test_per_scene_models_reload_exactly(tmp_path):
    """RoboCasa's freezing logic (a model per scene, reset_to recipe) on the robosuite backend:
    Lift rebuilt per scene draws a new cube size, so every scene has its own model XML."""
    from mail_robosuite.robosuite_env import Freezer, RobosuiteEnv

    d = read_suite_file(__file__.rsplit("/", 1)[0] + "/data/lift_per_scene.yaml")
    build_scenes(d, Freezer(d), tmp_path, log=lambda s: None)
    store = SceneStore.open(d, tmp_path)
    assert store.verify() == []
    s0, s1 = (scene(d, "Lift", "bench", i) for i in (0, 1))
    assert store.model_sha256(s0) != store.model_sha256(s1)
    env = RobosuiteEnv(RobosuiteEnv.Config(suite=d.name, task="Lift"), suite_data=d, store=store)
    try:
        env.reset(s0)
        d0 = env.state_digest()
        env.reset(s1)  # loads scene 1's model
        assert env.model_sha256 == store.model_sha256(s1)
        env.step([0.3, 0, -0.3, 0, 0, 0, 1])
        mid = env.snapshot()
        env.step([0.3, 0, -0.3, 0, 0, 0, 1])
        want = env.state_digest()
        env.reset(s0)  # back to scene 0's model: the same state as the first time
        assert env.state_digest() == d0
        env.restore(mid)  # a snapshot of scene 1 brings its model back
        env.step([0.3, 0, -0.3, 0, 0, 0, 1])
        assert env.state_digest() == want
    finally:
        env.close()
