"""The pre-onset audit: fault prefixes equal the healthy one; divergence is recorded with its
first step, reported, excluded from scores and reflected in the exit status."""

import numpy as np

from mail_sdk import CELLS, ActionChunk
from mail_sdk.bench.audit import audit_prefix
from mail_sdk.bench.engine import Trace
from mail_sdk.bench.protocol import BenchConfig, run_bench
from mail_sdk.bench.store import ResultsStore
from mail_sdk.cli import main
from mail_sdk.hookspecs import hookimpl
from mail_thirdparty_fixture.toybench import ToyServo

GLOBAL = np.random.default_rng(123)  # process state a careless policy leaks into its actions


class Unseeded(ToyServo):
    """Seeded like the servo, except from its second query on it adds noise from process-
    global state — so paired rollouts agree up to step 8 and then drift apart."""

    def reset(self, seed, instruction):
        super().reset(seed, instruction)
        self.q = 0

    def act(self, obs):
        chunk = super().act(obs)
        self.q += 1
        if self.q >= 2:
            return ActionChunk(actions=chunk.actions + GLOBAL.normal(0, 1e-3, chunk.actions.shape))
        return chunk


class Plugin:
    @hookimpl
    def register_policies(register):
        register("unseeded", lambda: Unseeded())


def trace(n_steps, states=None):
    t = Trace(query_steps=list(range(0, n_steps, 8)))
    t.state = [f"s{s}" for s in t.query_steps]
    t.proprio = [f"p{s}" for s in t.query_steps]
    t.chunks = [f"c{s}" for s in t.query_steps]
    t.step_state = states or [f"s{s}" for s in range(n_steps + 1)]
    return t


def test_audit_prefix_finds_the_first_diverging_step():
    acts = np.arange(40 * 7, dtype=float).reshape(40, 7)
    h = trace(40)
    assert audit_prefix(h, acts, trace(40), acts.copy(), 20).ok
    other = acts.copy()
    other[13, 2] += 1e-12  # bitwise comparison: any difference counts
    r = audit_prefix(h, acts, trace(40), other, 20)
    assert (r.ok, r.first_divergence, r.what) == (False, 13, "executed action")
    assert audit_prefix(h, acts, trace(40), other, 13).ok  # step 13 is not in the prefix
    states = [f"s{s}" for s in range(41)]
    states[5] = "bad"
    r = audit_prefix(h, acts, trace(40, states), acts.copy(), 20)
    assert (r.first_divergence, r.what) == (5, "sim-state digest")
    f = trace(40)
    f.proprio[2] = "other"  # proprio differs at the query of step 16
    r = audit_prefix(h, acts, f, acts.copy(), 20)
    assert (r.first_divergence, r.what) == (16, "proprioception")
    # the state at T_f itself belongs to the audited prefix (the state the fault acts on)
    states = [f"s{s}" for s in range(41)]
    states[20] = "bad"
    assert audit_prefix(h, acts, trace(40, states), acts.copy(), 20).first_divergence == 20


def test_audit_passes_on_the_toy_suite_for_all_cells(toy, kit, tmp_path):
    with ResultsStore(tmp_path / "a.sqlite") as store:
        s = run_bench([kit.arm()], store, BenchConfig(suite="toy", scenes=4, workers=0),
                      manager=toy)
        recs = store.rollouts()
        faults = [r for r in recs if r.cell is not None]
        assert len(faults) == 9 * sum(r.success for r in recs if r.cell is None) > 0
        assert all(r.status == "ok" for r in recs) and s.exit_code == 0 and not s.divergent
        for r in faults:  # the stored actions agree with the audit's verdict
            h = next(x for x in recs if x.cell is None and (x.task, x.scene) == (r.task, r.scene))
            assert np.array_equal(store.actions(r.key)[: r.t_f], store.actions(h.key)[: r.t_f])


def test_divergence_is_recorded_reported_excluded_and_sets_exit_status(toy, kit, tmp_path):
    toy.register(Plugin, name="audit-test")
    with ResultsStore(tmp_path / "d.sqlite") as store:
        s = run_bench([kit.arm("careless", "unseeded")], store,
                      BenchConfig(suite="toy", tasks=("reach",), scenes=4, workers=0,
                                  audit_replay=1.0),  # every fault rollout replayed
                      manager=toy)
        faults = [r for r in store.rollouts() if r.cell is not None]
    assert faults
    for r in faults:
        if r.t_f > 8:  # the prefix contains the drifting second chunk
            assert r.status == "audit_failed" and r.audit_divergence == 8, r
            assert r.error == "pre-onset divergence at step 8: executed action"
        else:
            assert r.status == "ok" and r.audit_divergence is None
    n_bad = sum(r.status == "audit_failed" for r in faults)
    assert n_bad > 0 and len(s.divergent) == n_bad and s.exit_code == 3
    text = s.format()
    assert f"PRE-ONSET DIVERGENCE in {n_bad} rollout(s)" in text
    assert "first diverging step 8 (executed action)" in text
    # excluded: the cell counts only 'ok' successes
    cell = CELLS[0].name
    assert s.arms["careless"]["cells"][cell]["audit_failed"] == sum(
        r.status == "audit_failed" for r in faults if r.cell.name == cell)


def test_cli_exit_status_says_divergence(toy, tmp_path, capsys):
    toy.register(Plugin, name="audit-test")
    arms = tmp_path / "arms.yaml"
    arms.write_text("arms:\n  - name: careless\n    policy: {name: unseeded}\n")
    code = main(["run", str(arms), "--suite", "toy", "--tasks", "reach", "--scenes", "3",
                 "--workers", "0", "--store", str(tmp_path / "s.sqlite"), "--cells", "W60,B60",
                 "--audit-replay", "1"])
    out = capsys.readouterr().out
    assert code == 3 and "PRE-ONSET DIVERGENCE" in out
