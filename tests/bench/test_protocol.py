"""The protocol over a store: healthy → T_healthy → nine paired fault rollouts (eq. 1),
exclusion of unsolved scenes, seeds, auxiliary schedules, resume, Ctrl-C, retries, pool."""

import numpy as np
import pytest

from mail_sdk import CELLS, onset_step
from mail_sdk.bench.engine import policy_seed
from mail_sdk.bench.protocol import BenchConfig, BenchError, run_bench
from mail_sdk.bench.store import ResultsStore
from mail_sdk.arms import parse_arms
from mail_sdk.hookspecs import hookimpl
from mail_thirdparty_fixture.toybench import ToyServo

ROUTE = {"predictor": {"name": "toy-hold"}, "gate": {"name": "toy-age"}}


def run(toy, path, arms, **cfg):
    cfg.setdefault("suite", "toy")
    cfg.setdefault("workers", 0)
    with ResultsStore(path) as store:
        s = run_bench(arms, store, BenchConfig(**cfg), manager=toy)
        return s, store.rollouts(), store.aux_rollouts()


def outcomes(kit, recs):
    return sorted((r.key, str(sorted(kit.outcome(r).items()))) for r in recs)


def test_protocol_pairs_fault_rollouts_with_the_healthy_one(toy, kit, tmp_path):
    arms = [kit.arm("A"), kit.arm("B", routes={"wrist": ROUTE}), kit.arm("C", seed=5)]
    s, recs, _ = run(toy, tmp_path / "p.sqlite", arms, tasks=("reach-low",), scenes=10)
    horizon = 23
    healthy = {(r.arm, r.scene): r for r in recs if r.cell is None}
    assert len(healthy) == 3 * 10
    unsolved = [h for h in healthy.values() if not h.success]
    assert unsolved, "reach-low's short horizon leaves some scenes unsolved"
    for h in healthy.values():
        faults = [r for r in recs if r.cell is not None and (r.arm, r.scene) == (h.arm, h.scene)]
        if not h.success:
            assert faults == []  # excluded from that arm's cells (§3.2)
            continue
        assert sorted(r.cell.name for r in faults) == sorted(c.name for c in CELLS)
        for r in faults:
            assert r.seed == h.seed and r.t_healthy == h.steps
            assert r.t_f == onset_step(r.onset, h.steps, horizon)  # eq. 1
    # the policy seed is a pure function of (run seed, task, scene): same for every arm
    for (arm, scene), h in healthy.items():
        assert h.seed == policy_seed(5 if arm == "C" else 0, "reach-low", scene)
    assert healthy[("A", 3)].seed == healthy[("B", 3)].seed != healthy[("C", 3)].seed
    assert s.arms["A"]["H"] == {"n": 10, "success": 10 - sum(1 for h in unsolved if h.arm == "A"),
                                "errored": 0}


def test_auxiliary_schedules_from_config_and_arm(toy, kit, tmp_path):
    arms = [kit.arm("A", faults=["freeze:wrist@0.3"])]
    s, recs, aux = run(toy, tmp_path / "a.sqlite", arms, tasks=("reach",), scenes=3,
                       cells=(), faults=("blackout:all@0.45", "stale:wrist@0.3:delay=4"))
    solved = sum(r.success for r in recs)
    assert all(r.cell is None for r in recs)  # cells=(): no official cell ran
    names = sorted({f for f, _ in aux})
    assert names == ["blackout:all@0.45", "freeze:wrist@0.30", "stale:wrist@0.30:delay=4"]
    assert len(aux) == 3 * solved
    for f, r in aux:
        assert r.status == "ok" and r.stats["fault"] == f and r.t_healthy is not None
    assert set(s.arms["A"]["aux"]) == set(names)


class Flaky(ToyServo):
    """Fails while FLAKY['broken'] is set, like a policy server that is down."""

    def act(self, obs):
        if FLAKY["broken"]:
            raise ConnectionError("server down")
        return super().act(obs)


FLAKY = {"broken": True}


def test_resume_interrupt_and_retry(toy, kit, tmp_path):
    arms = [kit.arm("A"), kit.arm("B", routes={"wrist": ROUTE, "all_vision": ROUTE})]
    cfg = dict(tasks=("reach",), scenes=3)
    _, ref, _ = run(toy, tmp_path / "ref.sqlite", arms, **cfg)
    path = tmp_path / "r.sqlite"
    # Ctrl-C after 7 stored rollouts: the run stops cleanly, the store keeps all 7
    seen = []

    def stop(job, res):
        seen.append(job.key)
        if len(seen) == 7:
            raise KeyboardInterrupt

    with ResultsStore(path) as store:
        s = run_bench(arms, store, BenchConfig(suite="toy", workers=0, **cfg), manager=toy,
                      on_result=stop)
        assert s.interrupted and s.exit_code == 130 and len(store.rollouts()) == 7
    s, recs, _ = run(toy, path, arms, **cfg)  # resume
    assert s.ran == len(ref) - 7 and not s.interrupted
    assert outcomes(kit, recs) == outcomes(kit, ref)
    s, recs, _ = run(toy, path, arms, **cfg)  # nothing left to do
    assert s.ran == 0 and outcomes(kit, recs) == outcomes(kit, ref)
    s, recs, _ = run(toy, path, arms, tasks=("reach",), scenes=4)  # one more scene
    assert s.ran == len([r for r in recs if r.scene == 3])

    class P:
        @hookimpl
        def register_policies(register):
            register("flaky", lambda: Flaky())

    toy.register(P, name="flaky-test")
    fpath = tmp_path / "f.sqlite"
    FLAKY["broken"] = True
    s, recs, _ = run(toy, fpath, [kit.arm("F", "flaky")], **cfg)
    assert [r.status for r in recs] == ["errored"] * 3 and s.exit_code == 4
    assert all("ConnectionError: server down" in r.error for r in recs)
    FLAKY["broken"] = False
    s, recs, _ = run(toy, fpath, [kit.arm("F", "flaky")], **cfg)
    assert s.ran == 0 and len(s.errored) == 3  # recorded errors are not silently retried
    s, recs, _ = run(toy, fpath, [kit.arm("F", "flaky")], retry_errored=True, **cfg)
    assert s.exit_code == 0 and all(r.status == "ok" for r in recs)
    assert len(recs) == 3 + 9 * sum(r.success for r in recs if r.cell is None)


def test_bad_configuration_is_one_clear_error(toy, kit, tmp_path):
    with pytest.raises(BenchError, match=r"suite 'toy' has no task 'rech'. Did you mean 'reach'"):
        run(toy, tmp_path / "x.sqlite", [kit.arm()], tasks=("rech",))
    with pytest.raises(Exception, match="unknown suite 'tyo'. Did you mean 'toy'"):
        run(toy, tmp_path / "x.sqlite", [kit.arm()], suite="tyo")


def test_local_pool_gives_the_same_outcomes_as_in_process(toy, kit, tmp_path):
    arms = [kit.arm("A", routes={"wrist": ROUTE})]
    cfg = dict(scenes=2, faults=("burst:all@0.3:p=0.2:length=5",))
    _, serial, aux_s = run(toy, tmp_path / "s.sqlite", arms, **cfg)
    _, pool, aux_p = run(toy, tmp_path / "p.sqlite", arms, workers=2, **cfg)
    assert len(serial) > 4 and outcomes(kit, serial) == outcomes(kit, pool)
    assert outcomes(kit, [r for _, r in aux_s]) == outcomes(kit, [r for _, r in aux_p])
    with ResultsStore(tmp_path / "s.sqlite") as a, ResultsStore(tmp_path / "p.sqlite") as b:
        for r in serial:
            assert np.array_equal(a.actions(r.key), b.actions(r.key))
            assert kit.strip(a.queries(r.key)) == kit.strip(b.queries(r.key))


def test_pool_workers_use_the_managers_plugins_not_their_own(tmp_path):
    """run_bench(manager=…) with an inline plugin: every worker process rebuilds that plugin
    set, so what the run records as its plugins is what the workers used."""
    from mail_sdk.plugins import PluginError, PluginManager
    from mail_thirdparty_fixture.toybench import InlineToyPolicies

    m = PluginManager()
    m.register(InlineToyPolicies(), name="inline_toy")
    arms = parse_arms([{"name": "A", "policy": {"name": "toy-inline-servo"}}])
    with ResultsStore(tmp_path / "p.sqlite") as store:
        run_bench(arms, store, BenchConfig(suite="toy", scenes=2, workers=2), manager=m)
        recs = store.rollouts()
        plugins = store.runs()[-1]["plugins"]
    assert recs and all(r.status == "ok" for r in recs), [r.error for r in recs]
    assert "inline_toy" in plugins

    class Local:  # defined in a function: no worker process can import it by name
        @hookimpl
        def register_policies(self, register):
            register("toy-local", ToyServo)

    m2 = PluginManager()
    m2.register(Local(), name="local")
    arms = parse_arms([{"name": "B", "policy": {"name": "toy-local"}}])
    with ResultsStore(tmp_path / "q.sqlite") as store:
        with pytest.raises(PluginError, match=r"inline plugin\(s\) 'local' cannot be rebuilt in a "
                                              r"worker process .*--workers 0"):
            run_bench(arms, store, BenchConfig(suite="toy", scenes=1, workers=2), manager=m2)


def test_smoke_mode_runs_the_cells_of_a_policy_that_never_succeeds_and_never_scores_them(
        toy, kit, tmp_path):
    # gain 1e6: the servo barely moves, so no healthy rollout succeeds and, by eq. 2's rule
    # (§3.2), no scene gets a cell. Smoke mode runs the nine cells anyway from an assumed
    # T_healthy (eq. 1), stored under flagged keys that never reach a score.
    from mail_sdk.bench.protocol import parse_smoke
    from mail_sdk.scoring import score

    arms = [kit.arm("never", config={"gain": 1e6})]
    path = tmp_path / "s.sqlite"
    s, recs, aux = run(toy, path, arms, tasks=("reach-low",), scenes=2)
    assert [r.success for r in recs] == [False, False] and aux == [] and s.ran == 2
    assert "no cell rollouts (eq. 2 conditions on healthy success" in s.format()
    s, recs, aux = run(toy, path, arms, tasks=("reach-low",), scenes=2, smoke_t_healthy=20)
    assert s.ran == 2 * 9 and len(recs) == 2  # rollouts() holds no smoke rollout
    assert sorted(parse_smoke(f)[1] for f, r in aux if r.scene == 0) == sorted(
        c.name for c in CELLS)
    for f, r in aux:
        assert parse_smoke(f)[0] == 20 and r.stats["smoke_t_healthy"] == 20
        assert r.stats["fault"] == f and r.status == "ok" and r.t_healthy == 20
        assert r.t_f == onset_step(r.onset, 20, 23)  # eq. 1 from the assumed completion step
    assert "SMOKE TEST" in s.format() and "not scored" in s.format()
    assert set(s.arms["never"]["smoke"]) == {c.name for c in CELLS}
    sc = score(recs + [r for _, r in aux], {"reach-low": {"n_scenes": 2}}, warn=False)["never"]
    assert sc.s_mail == 0.0 and all(m is None for m in sc.M.values())
    s, _, _ = run(toy, path, arms, tasks=("reach-low",), scenes=2, smoke_t_healthy=20)
    assert s.ran == 0  # resumable like any other rollout


def test_absolute_onset_schedules_run_without_a_healthy_success(toy, kit, tmp_path):
    arms = [kit.arm("never", config={"gain": 1e6})]
    s, recs, aux = run(toy, tmp_path / "a.sqlite", arms, tasks=("reach-low",), scenes=2,
                       cells=(), faults=("missing:wrist@s10", "blackout:all@0.3"))
    assert not any(r.success for r in recs)
    assert sorted((f, r.scene) for f, r in aux) == [("missing:wrist@s10", 0),
                                                    ("missing:wrist@s10", 1)]
    assert all(r.t_f == 10 and r.t_healthy is None for _, r in aux)
    # the fraction schedule could not run: the summary says why instead of a silent 0
    assert "aux blackout:all@0.30: not run on 2 scene(s) whose healthy rollout failed" \
        in s.format()


def test_report_shows_smoke_rollouts_apart_and_scores_without_them(toy, kit, tmp_path, capsys):
    from mail_sdk.cli import main

    path = tmp_path / "s.sqlite"
    run(toy, path, [kit.arm("never", config={"gain": 1e6})], tasks=("reach-low",), scenes=2,
        smoke_t_healthy=20, faults=("missing:wrist@s10",))
    assert main(["report", str(path), "--resamples", "0"]) == 0
    out = capsys.readouterr().out
    assert "| never | 0.000 | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | " \
           "**0.000** |" in out  # the smoke rollouts' successes count nowhere
    assert "Diagnostic rollouts, NOT part of any score" in out
    assert "| never | SMOKE (T_healthy := 20) | W30 | 2 |" in out
    assert "| never | auxiliary | missing:wrist@s10 | 2 |" in out
