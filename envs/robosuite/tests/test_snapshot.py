"""Exact snapshot / restore: the byte format, and the fresh-process fork of every embedded task.

The fork test is the audit's and prefix-forking's foundation: snapshot at step k of a rollout,
restore in a process that has never stepped anything, replay the same actions, and the
proprioception, the images and the state digests are bit-identical for 100 steps.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from mail_robosuite import snapshot as snap
from mail_robosuite.suites import load_suite_data

from .conftest import run_py

TASKS = [t.name for t in load_suite_data("embedded").tasks]
K, N = 20, 100  # fork at step K, compare N steps after it


def test_pack_is_deterministic_and_round_trips():
    arrays = {"a": np.arange(5.0), "b": np.array([[1, 2], [3, 4]], dtype=np.int32),
              "flag": np.array([True, False])}
    meta = {"step": 3, "rng": {"state": 2 ** 100}, "none": ["x.y"]}
    blob = snap.pack(meta, arrays)
    assert blob == snap.pack(dict(meta), {k: v.copy() for k, v in arrays.items()})
    m2, a2 = snap.unpack(blob)
    assert m2 == meta and set(a2) == set(arrays)
    for k in arrays:
        assert a2[k].dtype == arrays[k].dtype and np.array_equal(a2[k], arrays[k])


@pytest.mark.parametrize("mangle, message", [
    (lambda b: b"NOTASNAP" + b[8:], "bad magic"),
    (lambda b: b[:-3], "truncated"),
    (lambda b: b + b"xx", "trailing bytes"),
    (lambda b: b[:8] + b"\x07" + b[9:], "format version 7"),
])
def test_corrupt_snapshots_are_refused(mangle, message):
    blob = snap.pack({"step": 1}, {"a": np.zeros(4)})
    with pytest.raises(snap.SnapshotError, match=message):
        snap.unpack(mangle(blob))


def test_in_place_restore_continues_identically(lift_env, embedded):
    env = lift_env
    env.reset(embedded.scenes("Lift")[2])
    rng = np.random.default_rng(1)
    for a in rng.uniform(-1, 1, (15, 7)):
        env.step(a)
    s = env.snapshot()
    assert s == env.snapshot()  # same state ⇒ same bytes
    tail = rng.uniform(-1, 1, (30, 7))
    runs = []
    for _ in range(2):
        env.restore(s)
        digests = []
        for a in tail:
            env.step(a)
            digests.append(env.state_digest())
        runs.append((digests, env.proprio(), env.render(["robot0_eye_in_hand", "agentview"])))
    assert runs[0][0] == runs[1][0]
    assert np.array_equal(runs[0][1], runs[1][1])
    for cam in runs[0][2]:
        assert np.array_equal(runs[0][2][cam], runs[1][2][cam])


def test_snapshot_of_another_task_is_refused(lift_env, embedded):
    blob = bytearray(lift_env.snapshot())
    meta, arrays = snap.unpack(bytes(blob))
    meta["task"] = "Door"
    with pytest.raises(snap.SnapshotError, match=r"snapshot of robosuite/embedded/Door cannot "
                       r"be restored into robosuite/embedded/Lift"):
        lift_env.restore(snap.pack(meta, arrays))


_RECORD = """
import hashlib, json, sys
import numpy as np
from mail_robosuite.suites import EmbeddedSuite

def h(a):
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()[:16]

def record(env, actions):
    out = {"proprio": [], "images": [], "digest": []}
    cams = [c.name for c in env.spec.cameras]
    for i, a in enumerate(actions):
        env.step(a)
        out["proprio"].append(h(env.proprio()))
        out["digest"].append(env.state_digest())
        if i % 5 == 4:
            imgs = env.render(cams)
            out["images"].append([h(imgs[c]) for c in cams])
    return out
"""

_ORIGINAL = _RECORD + """
work = sys.argv[1]
suite = EmbeddedSuite()
result = {}
for task in sys.argv[2].split(","):
    env = suite.make_env(task)
    env.reset(suite.scenes(task)[0])
    rng = np.random.default_rng(7)
    actions = rng.uniform(-1, 1, (%d + %d, 7))
    for a in actions[:%d]:
        env.step(a)
    open(f"{work}/{task}.snap", "wb").write(env.snapshot())
    np.save(f"{work}/{task}.actions.npy", actions[%d:])
    result[task] = record(env, actions[%d:])
    env.close()
print(json.dumps(result))
""" % (K, N, K, K, K)

_FORK = _RECORD + """
work, task = sys.argv[1], sys.argv[2]
env = EmbeddedSuite().make_env(task)   # a fresh process: this env has never stepped
env.restore(open(f"{work}/{task}.snap", "rb").read())
assert env.steps == %d
print(json.dumps(record(env, np.load(f"{work}/{task}.actions.npy"))))
""" % K


@pytest.mark.slow
def test_fork_in_a_fresh_process_is_bit_identical(tmp_path):
    original = run_py(_ORIGINAL, str(tmp_path), ",".join(TASKS))
    for task in TASKS:
        fork = run_py(_FORK, str(tmp_path), task)
        o = original[task]
        assert len(o["proprio"]) == N and len(o["images"]) == N // 5
        assert fork["proprio"] == o["proprio"], f"{task}: proprio diverged"
        assert fork["images"] == o["images"], f"{task}: images diverged"
        assert fork["digest"] == o["digest"], f"{task}: state diverged"
        # random actions really moved the robot: the comparison is not of a still scene
        assert len(set(o["proprio"])) == N, json.dumps(o["proprio"][:3])
