"""Shared pieces of the bench tests: the toy suite (mail_thirdparty_fixture.toybench, a real
installed plugin) and a job builder."""

import sqlite3

import numpy as np
import pytest

from mail_sdk import Condition
from mail_sdk.arms import parse_arms
from mail_sdk.bench.engine import RolloutJob, policy_seed
from mail_thirdparty_fixture.toybench import ToySuite

SUITE = ToySuite()


def toy_arm(name="servo", policy="toy-servo", config=None, **over):
    raw = {"name": name, "policy": {"name": policy, "config": config or {}}}
    raw.update(over)
    return parse_arms([raw])[0]


def toy_job(arm, task="reach", scene=0, condition="H", onset=None, fault="", t_healthy=None,
            run_seed=0):
    spec = next(t for t in SUITE.tasks if t.name == task)
    return RolloutJob(arm=arm, suite="toy", task=spec, scene=SUITE.scenes(task)[scene],
                      condition=Condition(condition), onset=onset, fault=fault,
                      seed=policy_seed(run_seed, task, scene), t_healthy=t_healthy)


def outcome(rec):
    """The parts of a record that must not depend on where or when it ran."""
    d = rec.model_dump(exclude={"wall_s", "stats"})
    d["routes"] = {k: {kk: vv for kk, vv in v.items() if kk != "predictor_s"}
                   for k, v in rec.stats.get("routes", {}).items()}
    d["queries"] = rec.stats.get("queries")
    return d


def strip_timings(queries):
    out = []
    for q in queries:
        q = {k: v for k, v in q.items() if not k.endswith("_s")}
        if "routes" in q:
            q["routes"] = {r: {k: v for k, v in d.items() if k != "predictor_s"}
                           for r, d in q["routes"].items()}
        out.append(q)
    return out


@pytest.fixture
def toy(manager):
    """The process-wide plugin manager with the installed toy plugins."""
    assert "toy" in manager.registry("suites"), "pip install -e tests/plugin_fixture"
    ToySuite.live.clear()
    return manager


def committed(store) -> int:
    """Rollouts committed so far, read without disturbing a live writer (WAL)."""
    if not store.exists():
        return 0
    db = sqlite3.connect(f"file:{store}?mode=ro", uri=True, timeout=5)
    try:
        return db.execute("SELECT count(*) FROM rollouts").fetchone()[0]
    except sqlite3.OperationalError:  # the schema is not there yet
        return 0
    finally:
        db.close()


def same(a, b):
    return np.array_equal(np.asarray(a), np.asarray(b))


@pytest.fixture
def kit():
    """The helpers above, for test modules (conftest is not importable under importlib mode)."""
    import types

    return types.SimpleNamespace(arm=toy_arm, job=toy_job, outcome=outcome,
                                 strip=strip_timings, suite=SUITE, same=same,
                                 committed=committed)
