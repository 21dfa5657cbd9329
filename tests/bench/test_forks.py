"""Prefix forks (mail_sdk.bench.forks): a fault rollout started from its healthy rollout's state at
T_f (at a query, or mid-chunk with the rest of the chunk in flight) is bit-identical to the same
rollout replayed from step 0 — outcome, executed actions, per-query records, route statistics,
sim-state / proprio / chunk digests — for every cell (the paired design, §3.2). Where env or
policy cannot fork, where a schedule needs frames captured before the onset, after a resume, and
for the audit's sample, the fault rollout replays from step 0 and its record and the run's
summary say why."""

import pytest

from mail_sdk import CELLS
from mail_sdk.arms import load_arms, parse_arms
from mail_sdk.bench.forks import AUDIT, RESUMED, STALE, audited
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import ResultsStore
from mail_sdk.hookspecs import hookimpl
from mail_thirdparty_fixture.toybench import ToyEnv, ToyServo

ROUTE = {"predictor": {"name": "toy-hold"}, "gate": {"name": "toy-age"}}
AUX = ("freeze:wrist@0.4", "blackout:all@0.5:requery=0", "burst:wrist@0.3:p=0.2:length=4",
       "loss:all@0.3:duration=20", "stale:third_person@0.45:delay=16", "missing:wrist@s0")


def toy_arms(policy="toy-servo"):
    return parse_arms([
        {"name": "plain", "policy": {"name": policy}},
        {"name": "routed", "policy": {"name": policy},
         "routes": {"wrist": ROUTE, "third_person": ROUTE, "all_vision": ROUTE}}])


def run(manager, tmp_path, name, arms, **config):
    with ResultsStore(tmp_path / f"{name}.sqlite") as store:
        summary = run_bench(arms, store, BenchConfig(**config), manager=manager)
        return summary, rollouts(store), store.runs()


def rollouts(store):
    """Every rollout by key: its record and everything forking must leave unchanged."""
    out = {}
    for fault, r in [("", r) for r in store.rollouts()] + store.aux_rollouts():
        d = r.model_dump(exclude={"wall_s", "stats"})
        d["routes"] = {k: {kk: vv for kk, vv in v.items() if kk != "predictor_s"}
                       for k, v in r.stats.get("routes", {}).items()}
        d["counts"] = {k: r.stats.get(k) for k in ("queries", "renders", "initial_digest")}
        d["queries"] = [{k: v for k, v in q.items() if not k.endswith("_s")}
                        for q in store.queries(r.key, fault)]
        for q in d["queries"]:
            for rr in q.get("routes", {}).values():
                rr.pop("predictor_s")
        d["actions"] = store.actions(r.key, fault).tobytes()
        d["trace"] = store.trace(r.key, fault)
        out[(str(r.key), fault)] = (r, d)
    return out


def assert_identical(replayed, forked):
    assert replayed.keys() == forked.keys()
    for k in replayed:
        a, b = replayed[k][1], forked[k][1]
        assert a == b, (k, [f for f in a if a[f] != b[f]])


def healthy_queries(recs, r) -> set[int]:
    """The control steps at which fault rollout ``r``'s healthy rollout queried its policy."""
    (d,) = [d for h, d in recs.values() if h.condition.value == "H" and not h.stats.get("fault")
            and (h.arm, h.task, h.scene, h.seed) == (r.arm, r.task, r.scene, r.seed)]
    return set(d["trace"]["query_steps"])


def simulated(recs) -> int:
    return sum(r.steps - r.stats.get("fork", {}).get("step", 0) for r, _ in recs.values())


def test_forks_are_bit_identical_to_replay_on_the_toy_suite(toy, tmp_path):
    cfg = dict(suite="toy", scenes=6, workers=0, faults=AUX)
    s1, replayed, _ = run(toy, tmp_path, "replay", toy_arms(), audit_replay=1.0, **cfg)
    s2, forked, runs = run(toy, tmp_path, "forks", toy_arms(), audit_replay=0.0, **cfg)
    assert s1.exit_code == s2.exit_code == 0
    assert_identical(replayed, forked)
    faults = [r for r, _ in forked.values() if r.condition.value != "H"]
    assert {r.cell.name for r in faults if not r.stats.get("fault")} == {c.name for c in CELLS}
    starts = set()
    for r in faults:
        fork, fault = r.stats.get("fork"), r.stats.get("fault", "")
        if fault.startswith("missing:wrist@s0"):  # T_f = 0: nothing to skip
            assert fork is None
        elif fault.startswith("stale"):  # its frames are captured before the onset
            assert fork == {"replay": STALE}
        else:
            assert fork["step"] == r.t_f, r  # restored at T_f itself: no step simulated twice
            starts.add(r.t_f in healthy_queries(forked, r))
    assert starts == {True, False}  # at a healthy query, and mid-chunk
    assert simulated(forked) < 0.85 * simulated(replayed)
    routed = [r.stats.get("fork", {}) for r in faults if r.arm == "routed"]
    n_forked, n_stale = sum("step" in f for f in routed), sum("replay" in f for f in routed)
    assert runs[-1]["summary"]["arms"]["routed"]["forks"] == {  # the run's record says it
        "forked": n_forked, "replayed": {STALE: n_stale}}
    assert f"forks: {n_forked} fault rollout(s) started from the healthy prefix at T_f, " \
           f"{n_stale} replayed from step 0 ({n_stale} {STALE})" in s2.format()


def test_forks_cross_processes_and_a_child_process_env(toy, tmp_path):
    # Pool workers fork from what the driver got back from another worker; the env runs in a
    # child interpreter (mail_sdk.remote_env), so snapshots cross two process boundaries.
    cfg = dict(tasks=("reach",), scenes=4, cells=CELLS[::2])
    _, replayed, _ = run(toy, tmp_path, "replay", toy_arms(), suite="toy", workers=0,
                         audit_replay=1.0, **cfg)
    _, forked, _ = run(toy, tmp_path, "forks", toy_arms(), suite="toy-elsewhere", workers=2,
                       audit_replay=0.0, **cfg)
    assert_identical(replayed, forked)
    assert all("step" in r.stats["fork"] for r, _ in forked.values() if r.cell is not None)


class Sealed:
    """toy-servo behind a wall (like a remote server with its own RNG): no snapshot/restore."""

    def __init__(self):
        self._p = ToyServo()
        self.spec = self._p.spec

    def reset(self, seed, instruction):
        self._p.reset(seed, instruction)

    def act(self, obs):
        return self._p.act(obs)


class SealedPlugin:
    @hookimpl
    def register_policies(register):
        register("sealed", lambda: Sealed())


def test_a_policy_that_cannot_fork_replays_and_the_run_says_so(toy, tmp_path):
    toy.register(SealedPlugin, name="sealed-test")
    cfg = dict(suite="toy", tasks=("reach",), scenes=3, workers=0, cells=CELLS[:3])
    s, forked, runs = run(toy, tmp_path, "sealed", toy_arms("sealed"), audit_replay=0.0, **cfg)
    _, replayed, _ = run(toy, tmp_path, "servo", toy_arms(), audit_replay=1.0, **cfg)
    assert_identical(replayed, forked)  # the same policy underneath: replay gives the same
    why = ("policy 'sealed' is not Forkable (its state cannot be saved and restored, e.g. a "
           "remote server with its own RNG)")
    faults = [r for r, _ in forked.values() if r.cell is not None]
    assert faults and all(r.stats["fork"] == {"replay": why} for r in faults)
    assert runs[-1]["summary"]["arms"]["plain"]["forks"] == {"forked": 0,
                                                            "replayed": {why: len(faults) // 2}}
    assert f"0 fault rollout(s) started from the healthy prefix at T_f, {len(faults) // 2} " \
           f"replayed from step 0 ({len(faults) // 2} {why})" in s.format()


def test_the_audit_sample_replays_from_step_0_and_a_resume_replays(toy, tmp_path):
    arms = toy_arms()[:1]
    cfg = dict(suite="toy", scenes=6, workers=0, audit_replay=0.5)
    s, fresh, _ = run(toy, tmp_path, "fresh", arms, **cfg)
    assert s.exit_code == 0
    recs = [r for r, _ in fresh.values() if r.cell is not None]
    drawn = {str(r.key): audited(str(r.key), 0.5) for r in recs}
    assert 0 < sum(drawn.values()) < len(recs)  # a fraction, drawn by key
    for r in recs:
        assert r.stats["fork"] == {"replay": AUDIT} if drawn[str(r.key)] else \
            "step" in r.stats["fork"]
    with ResultsStore(tmp_path / "resumed.sqlite") as store:
        run_bench(arms, store, BenchConfig(**{**cfg, "cells": ()}), manager=toy)  # healthy only
        run_bench(arms, store, BenchConfig(**cfg), manager=toy)  # their fork points are gone
        resumed = rollouts(store)
    assert_identical(fresh, resumed)
    for r, _ in resumed.values():
        if r.cell is not None:
            assert r.stats["fork"] == {"replay": AUDIT if drawn[str(r.key)] else RESUMED}


def test_a_forked_rollout_audits_the_state_it_restored(toy, tmp_path, monkeypatch):
    # An env whose restore loses a little state: the forked rollouts' audit finds it at the
    # step they started from; the replayed ones (the audit sample) are clean.
    restore = ToyEnv.restore

    def lossy(self, snapshot):
        restore(self, snapshot)
        self._p = self._p + 1e-9

    monkeypatch.setattr(ToyEnv, "restore", lossy)
    s, forked, _ = run(toy, tmp_path, "lossy", toy_arms()[:1], suite="toy", tasks=("reach",),
                       scenes=4, workers=0, audit_replay=0.3)
    faults = [r for r, _ in forked.values() if r.cell is not None]
    bad = [r for r in faults if "step" in r.stats["fork"]]
    assert bad and all(r.status == "audit_failed" and
                       r.audit_divergence == r.stats["fork"]["step"] and
                       r.error.endswith(": sim-state digest") for r in bad)
    assert all(r.status == "ok" for r in faults if r not in bad)
    assert s.exit_code == 3


@pytest.mark.slow
def test_forks_are_bit_identical_to_replay_on_the_embedded_suite_for_every_cell(
        manager, tmp_path):
    # The reference policy with MINT's routes (flow for the wrist and under all-vision loss,
    # the tiny world model for the third-person view, each behind its gate): every cell.
    pytest.importorskip("robosuite")
    from mail_sdk.cli.demo import arms_file

    need = {"suites": "embedded", "policies": "reference", "predictors": "tiny-world-model"}
    if any(n not in manager.registry(k) for k, n in need.items()):
        pytest.skip("the embedded suite, reference policy and routes are not installed")
    mint = [a for a in load_arms(arms_file()) if a.name == "MINT"]
    cfg = dict(suite="embedded", tasks=("Lift",), scenes=1, workers=0)
    s1, replayed, _ = run(manager, tmp_path, "replay", mint, audit_replay=1.0, **cfg)
    s2, forked, _ = run(manager, tmp_path, "forks", mint, audit_replay=0.0, **cfg)
    healthy = [r for r, _ in forked.values() if r.cell is None]
    if healthy and healthy[0].status == "errored" and "no frozen scenes" in healthy[0].error:
        pytest.skip(healthy[0].error)
    assert s1.exit_code == s2.exit_code == 0, s2.format()
    assert healthy[0].success and len(forked) == 1 + len(CELLS)
    assert_identical(replayed, forked)
    faults = [r for r, _ in forked.values() if r.cell is not None]
    assert all(r.stats["fork"]["step"] == r.t_f for r in faults)
    assert {r.t_f in healthy_queries(forked, r) for r in faults} == {True, False}
    routed = [r for r in faults if r.stats.get("routes")]
    assert {r.cell.condition.value for r in routed} == {"W", "T", "B"}  # routes exercised
    assert simulated(forked) < simulated(replayed) / 1.25
