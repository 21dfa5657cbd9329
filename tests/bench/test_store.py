"""The SQLite results store: keys, idempotent writes, blobs, run metadata, safety checks."""

import sqlite3

import numpy as np
import pytest

from mail_sdk import Condition
from mail_sdk.arms import parse_arms
from mail_sdk.bench.store import ResultsStore, StoreError
from mail_sdk.records import RolloutRecord

ARM = parse_arms([{"name": "A", "policy": {"name": "p"}}])[0]
INFO = {"reach": {"n_scenes": 2, "category": "pick", "horizon": 80}}


def begin(store, arms=(ARM,), suite="toy", hashes=None, info=INFO):
    return store.begin_run(suite=suite, suite_info=info, scene_hashes=hashes or {"reach/0": "h0"},
                           arms=list(arms), config={"seed": 0}, plugins={"toy": {"version": "1"}},
                           git_revision="abc123")


def rec(**over):
    d = dict(arm="A", task="reach", scene=0, condition=Condition.H, onset=None, seed=42,
             success=True, steps=20, t_healthy=20)
    d.update(over)
    return RolloutRecord(**d)


def test_round_trip_and_idempotent_writes(tmp_path):
    with ResultsStore(tmp_path / "s.sqlite") as st:
        run = begin(st)
        acts = np.random.default_rng(0).normal(size=(20, 7))
        q = [{"q": 0, "step": 0, "frames": {"w": "camera"}}]
        assert st.write(rec(), actions=acts, queries=q, trace={"step_state": ["x"]}, run_id=run)
        # the same key again is ignored, whatever the payload: never double-counted
        assert not st.write(rec(success=False, steps=80), actions=acts[:3], run_id=run)
        w30 = rec(condition=Condition.W, onset=0.3, t_f=6, success=False, steps=80)
        assert st.write(w30, actions=acts, run_id=run)
        assert st.write(rec(condition=Condition.W, onset=0.3, t_f=6), fault="blackout:wrist@0.30")
        recs = st.rollouts()
        assert [(r.condition.value, r.onset, r.success) for r in recs] == \
            [("H", None, True), ("W", 0.3, False)]
        # one key type for job, store and protocol (the official cells' fault is empty)
        assert recs[0] == rec() and recs[1].key == ("A", "reach", 0, "W", 0.3, 42, "")
        assert str(recs[1].key) == "A/reach/0/W30"
        assert np.array_equal(st.actions(recs[0].key), acts)  # float64, bit-exact
        assert st.queries(recs[0].key) == q
        assert st.trace(recs[0].key) == {"step_state": ["x"]}
        assert [(f, r.condition.value) for f, r in st.aux_rollouts()] == \
            [("blackout:wrist@0.30", "W")]
        assert st.rollouts(["B"]) == [] and len(st.rollouts(["A"])) == 2
        assert st.suite_info() == INFO
        (r,) = st.runs()
        assert r["git_revision"] == "abc123" and r["plugins"] == {"toy": {"version": "1"}}
        assert r["scene_hashes"] == {"reach/0": "h0"} and r["suite"] == "toy"
        assert r["arms"][0]["name"] == "A" and len(r["suite_hash"]) == 16
        with pytest.raises(KeyError, match="no rollout"):
            st.actions(("A", "reach", 9, "H", None, 42))
        assert st.integrity() == "ok"


def test_errored_rows_are_replaced_only_on_retry(tmp_path):
    with ResultsStore(tmp_path / "s.sqlite") as st:
        begin(st)
        st.write(rec(status="errored", error="boom", success=False))
        assert not st.write(rec())
        assert st.rollouts()[0].status == "errored"
        assert st.write(rec(), replace_errored=True)
        assert st.rollouts()[0].status == "ok"
        assert not st.write(rec(success=False), replace_errored=True)  # ok rows stay
        assert st.rollouts()[0].success


def test_a_store_refuses_to_mix_suites_scenes_or_changed_arms(tmp_path):
    with ResultsStore(tmp_path / "s.sqlite") as st:
        begin(st)
        with pytest.raises(StoreError, match="holds results of suite 'toy', not 'embedded'"):
            begin(st, suite="embedded")
        with pytest.raises(StoreError, match=r"scenes \['reach/0'\] differ"):
            begin(st, hashes={"reach/0": "other"})
        changed = parse_arms([{"name": "A", "policy": {"name": "p", "config": {"x": 1}}}])[0]
        with pytest.raises(StoreError, match="arm 'A' was run in .* with a different definition"):
            begin(st, arms=[changed])
        same = parse_arms([{"name": "A", "policy": {"name": "p"}, "description": "new words"}])
        begin(st, arms=same)  # descriptions do not affect outcomes
        # more scenes later: n_scenes grows, a partial re-run never shrinks it
        begin(st, info={"reach": {"n_scenes": 5, "category": "pick", "horizon": 80}})
        begin(st, info={"reach": {"n_scenes": 1, "category": "pick", "horizon": 80}})
        assert st.suite_info()["reach"]["n_scenes"] == 5


def test_readers_see_committed_rows_while_a_writer_is_open(tmp_path):
    path = tmp_path / "s.sqlite"
    with ResultsStore(path) as st:
        begin(st)
        st.write(rec())
        assert sqlite3.connect(path).execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        with ResultsStore(path, readonly=True) as reader:
            assert len(reader.rollouts()) == 1
            st.write(rec(scene=1))
            assert len(reader.rollouts()) == 2
            with pytest.raises(sqlite3.OperationalError):
                reader._db.execute("DELETE FROM rollouts")
    with pytest.raises(StoreError, match="no results store"):
        ResultsStore(tmp_path / "none.sqlite", readonly=True)


def test_a_store_refuses_other_weights_under_the_same_arm(tmp_path):
    # A checkpoint retrained under the same name must not be mixed into an arm's results
    # (the paired scores compare one policy across cells of a scene, §3.2).
    with ResultsStore(tmp_path / "s.sqlite") as st:
        begin(st)
        assert st.write(rec(weights="aa" * 32))
        assert st.write(rec(scene=1, weights="aa" * 32))
        with pytest.raises(StoreError, match="arm 'A' was run with policy weights aaaa.*"
                                             "declares bbbb.*checkpoint changed"):
            st.write(rec(scene=2, weights="bb" * 32))
        assert len(st.rollouts()) == 2  # nothing written, nothing lost
        assert st.write(rec(scene=3))  # a policy that declares no weights is not checked


def test_a_store_written_before_weights_were_recorded_is_upgraded(tmp_path):
    path = tmp_path / "old.sqlite"
    db = sqlite3.connect(path)
    db.execute("CREATE TABLE arms (name TEXT PRIMARY KEY, digest TEXT NOT NULL, "
               "definition TEXT NOT NULL)")
    db.commit()
    db.close()
    with ResultsStore(path) as st:
        begin(st)
        assert st.write(rec(weights="cc" * 32))
        with pytest.raises(StoreError, match="checkpoint changed"):
            st.write(rec(scene=1, weights="dd" * 32))
