"""Eq. 2 on hand-computed cases, the paper's own per-task tables, and the n/a / zero /
exclusion / coverage rules (paper §3.2, Appendix C)."""

import warnings

import pytest

from mail_sdk.records import RolloutRecord
from mail_sdk.scoring import CoverageWarning, collect_outcomes, score
from mail_sdk.scoring.scores import CELL_NAMES, EXCLUDED, MISSING, NOT_RUN

T, F = True, False
INFO = {"A": {"n_scenes": 4, "category": "pick-and-place"},
        "B": {"n_scenes": 2, "category": "small appliances"}}
# Task A: scenes 0-2 solved healthy, scene 3 not; per-cell successes of scenes 0, 1, 2.
A_CELLS = {"W30": [T, T, F], "W45": [T, T, T], "W60": [T, T, T], "T30": [T, F, F],
           "T45": [T, T, F], "T60": [T, T, T], "B30": [F, F, F], "B45": [F, F, F],
           "B60": [T, F, F]}


def hand_case(rollouts, arm="arm"):
    cells = {c: v + [None] for c, v in A_CELLS.items()}
    return rollouts(arm, "A", [T, T, T, F], cells) + rollouts(arm, "B", [F, F])


def test_hand_computed_scores(rollouts):
    s = score(hand_case(rollouts), INFO)["arm"]
    a, b = s.tasks["A"], s.tasks["B"]
    # eq. 2: H_A = 3/4; M_{c,A} = N^c/3; ΣM = (2+3+3+1+2+3+0+0+1)/3 = 5; S_A = (0.75+5)/10
    assert a.n_healthy == 3 and a.H == pytest.approx(0.75)
    assert a.M["W30"] == pytest.approx(2 / 3) and a.M["T30"] == pytest.approx(1 / 3)
    assert a.M["B30"] == 0.0 and a.M["B60"] == pytest.approx(1 / 3)
    assert a.S == pytest.approx(0.575)
    # Task B has no healthy success: S_B = 0 and every cell is n/a (None), not 0.
    assert b.n_healthy == 0 and b.S == 0.0 and all(m is None for m in b.M.values())
    # S_MAIL = mean_j S_j; suite means count n/a as 0 (paper Table 9 mean row).
    assert s.s_mail == pytest.approx(0.2875)
    assert s.H == pytest.approx(0.375)
    assert s.M["W30"] == pytest.approx(1 / 3) and s.M["W45"] == pytest.approx(0.5)
    assert s.s_mail == pytest.approx((s.H + sum(s.M.values())) / 10)
    assert s.categories["pick-and-place"].S == pytest.approx(0.575)
    assert s.categories["small appliances"].S == 0.0
    assert s.complete and not s.excluded and s.n_healthy == 3 and s.n_scenes == 6


def test_paper_table9_row(rollouts):
    # Table 9, π0.5 CloseToasterOvenDoor: N^H = 2 of 50, M = 0 1 1 .5 .5 1 0 .5 1 → S_j 0.554.
    ms = dict(zip(CELL_NAMES, [0, 1, 1, .5, .5, 1, 0, .5, 1]))
    cells = {c: [m >= 0.5, m == 1] + [None] * 48 for c, m in ms.items()}
    s = score(rollouts("pi", "CloseToasterOvenDoor", [T, T] + [F] * 48, cells),
              {"CloseToasterOvenDoor": {"n_scenes": 50, "category": "x"}})["pi"]
    t = s.tasks["CloseToasterOvenDoor"]
    assert t.H == pytest.approx(0.04) and f"{t.S:.3f}" == "0.554"


def test_reproduces_the_papers_tables(paper_run):
    recs, info, rows = paper_run
    scores = score(recs, info)
    for r in rows:  # Tables 9-12: every S_j, and n/a exactly where N^H_j = 0
        t = scores[r["arm"]].tasks[r["task"]]
        assert f"{t.S:.3f}" == r["S_j"], (r["arm"], r["task"])
        assert (t.M["W30"] is None) == (r["W30"] == "n/a")
    # Table 6 (main results): H, the nine M_c and S_MAIL of each arm, to 3 decimals.
    table6 = {
        "pi0.5": "0.402 0.165 0.219 0.307 0.340 0.365 0.476 0.038 0.086 0.176 0.257",
        "pi0.5 + MINT": "0.463 0.156 0.274 0.417 0.497 0.522 0.571 0.116 0.187 0.286 0.349",
        "GR00T N1.5": "0.450 0.165 0.267 0.377 0.247 0.285 0.407 0.048 0.089 0.124 0.246",
        "GR00T N1.5 + MINT": "0.544 0.457 0.532 0.650 0.504 0.586 0.591 0.147 0.242 0.369 "
                             "0.462",
    }
    for arm, want in table6.items():
        s = scores[arm]
        got = " ".join(f"{x:.3f}" for x in [s.H] + [s.M[c] for c in CELL_NAMES] + [s.s_mail])
        assert got == want, arm
    # Table 2 (categories), GR00T N1.5 base and + MINT rows: Healthy, M_c, AVG.
    table2 = {
        ("GR00T N1.5", "pick-and-place"):
            "0.732 0.163 0.276 0.341 0.165 0.224 0.424 0.000 0.000 0.010 0.234",
        ("GR00T N1.5", "small appliances"):
            "0.290 0.153 0.277 0.398 0.245 0.296 0.403 0.110 0.170 0.226 0.257",
        ("GR00T N1.5 + MINT", "fixtures & navigation"):
            "0.497 0.450 0.507 0.649 0.335 0.488 0.566 0.076 0.197 0.378 0.414",
        ("pi0.5 + MINT", "small appliances"):
            "0.333 0.291 0.426 0.350 0.513 0.372 0.480 0.218 0.337 0.370 0.369",
    }
    for (arm, cat), want in table2.items():
        c = scores[arm].categories[cat]
        got = " ".join(f"{x:.3f}" for x in [c.H] + [c.M[k] for k in CELL_NAMES] + [c.S])
        assert got == want, (arm, cat)
    assert scores["GR00T N1.5"].n_healthy == 405 and scores["pi0.5"].n_healthy == 362


def test_errored_and_audit_failed_rollouts_are_excluded_not_failures(rollouts):
    cells = {c: v + [None] for c, v in A_CELLS.items()}
    cells["W30"] = ["errored", T, F, None]        # scene 0 leaves W30's denominator
    cells["T30"] = ["audit_failed", F, F, None]   # scene 0 leaves T30's denominator
    recs = rollouts("arm", "A", [T, T, T, F], cells, status={3: "errored"})
    s = score(recs, {"A": INFO["A"]})["arm"]
    a = s.tasks["A"]
    assert a.M["W30"] == pytest.approx(1 / 2)      # 1 of the 2 scored, not 1 of 3
    assert a.M["T30"] == 0.0 and a.n_scored["T30"] == 2
    assert a.n_scored["W45"] == 3
    # The errored healthy rollout of scene 3 leaves n_j: H = 3 / 3, not 3 / 4.
    assert a.healthy_denominator == 3 and a.H == pytest.approx(1.0)
    ex = {(e.scene, e.column, e.status) for e in s.excluded}
    assert ex == {(0, "W30", "errored"), (0, "T30", "audit_failed"), (3, "H", "errored")}
    reasons = {e.column: e.reason for e in s.excluded}
    assert reasons["W30"] == "policy server died" and "divergence at step 3" in reasons["T30"]
    # errored rollouts are excluded, not failures, but the run is not complete until they are
    # retried; an audit failure alone is a protocol outcome
    assert not s.complete and s.incomplete_tasks == ("A",) and a.n_errored == 2
    assert a.errored == {"H": 1, "W30": 1} and not a.column_complete("W30")
    assert a.column_complete("W45") and a.S is not None
    assert any("excluded" in w for w in s.warnings)


def test_missing_rollouts_are_incomplete_coverage_not_rescored(rollouts):
    cells = {c: v + [None] for c, v in A_CELLS.items()}
    cells["W30"] = [None, T, F, None]              # scene 0's W30 rollout never ran
    recs = rollouts("arm", "A", [T, T, None, F], cells)  # scene 2 has no healthy rollout
    with pytest.warns(CoverageWarning, match="INCOMPLETE run — A \\(2 missing\\).*lower bounds"):
        s = score(recs, {"A": INFO["A"]})["arm"]
    a = s.tasks["A"]
    assert a.H == pytest.approx(2 / 4)             # n_j stays the suite's 4, not 3 found
    assert a.M["W30"] == pytest.approx(1 / 2)      # scene 1 of {0, 1}: the missing one counts
    assert a.n_missing == 2 and not s.complete
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        score(recs, {"A": INFO["A"]}, warn=False)


def test_outcome_codes(rollouts):
    cells = {c: v + [None] for c, v in A_CELLS.items()}
    cells["B45"] = ["errored", F, None, None]
    o = collect_outcomes(rollouts("arm", "A", [T, T, T, F], cells), {"A": INFO["A"]})
    c = o.codes["A"][0]
    assert list(c[:, 0]) == [1, 1, 1, 0]
    b45 = 1 + CELL_NAMES.index("B45")
    assert c[0, b45] == EXCLUDED and c[2, b45] == MISSING and c[3, b45] == NOT_RUN


def test_fault_rollouts_of_unsolved_scenes_are_ignored_with_a_note(rollouts):
    recs = rollouts("arm", "B", [F, F]) + [RolloutRecord(
        arm="arm", task="B", scene=0, condition="W", onset=0.3, seed=0, success=True)]
    s = score(recs, {"B": INFO["B"]})["arm"]
    assert s.tasks["B"].S == 0.0 and s.tasks["B"].M["W30"] is None
    assert any("without a healthy success were ignored" in w for w in s.warnings)


def test_privileged_arm_is_flagged(rollouts):
    recs = rollouts("expert", "B", [T, T])
    recs[0] = recs[0].model_copy(update={"privileged": True})
    assert score(recs, {"B": INFO["B"]}, warn=False)["expert"].privileged


def test_arm_order_selection_and_seed_filter(rollouts):
    recs = rollouts("b", "B", [T, F]) + rollouts("a", "B", [T, T]) \
        + rollouts("a", "B", [F, F], seed=7)
    info = {"B": INFO["B"]}
    with pytest.raises(ValueError, match=r"scene 0, H: two rollouts \(policy seeds 0 and 7\)"):
        score(recs, info)
    s = score(recs, info, seed=0, warn=False)
    assert list(s) == ["b", "a"] and s["a"].tasks["B"].H == 1.0
    assert list(score(recs, info, arms=["a", "b"], seed=0, warn=False)) == ["a", "b"]
    assert score(recs, info, arms=["a"], seed=7, warn=False)["a"].tasks["B"].H == 0.0


@pytest.mark.parametrize("bad,match", [
    (dict(task="Z"), r"task 'Z', which is not in the suite's tasks \(A, B\)"),
    (dict(scene=4), r"scene 4 is out of range for task 'A', which has n_j = 4 scenes"),
    (dict(condition="W", onset=0.5), r"onset 0.5 is not a scored onset; cells are W30"),
    (dict(condition="W", onset=None), r"needs its onset fraction"),
])
def test_bad_records_get_one_clear_error(bad, match):
    rec = dict(arm="x", task="A", scene=0, condition="H", onset=None, seed=0, success=True)
    rec.update(bad)
    with pytest.raises(ValueError, match=match):
        score([RolloutRecord(**rec)], INFO)


def test_unknown_arm_and_bad_suite_info(rollouts):
    recs = rollouts("a", "B", [T, T])
    with pytest.raises(ValueError, match=r"arm\(s\) 'zz' have no rollouts; arms found: a"):
        score(recs, INFO, arms=["zz"])
    with pytest.raises(ValueError, match="suite info of task 'B' is invalid"):
        score(recs, {"B": {"n_scenes": 0}})
    with pytest.raises(ValueError, match="task_info .* is required"):
        score(recs)


def test_auxiliary_fault_rollouts_are_not_scored(rollouts):
    # Blackout, freeze, … are diagnostic operators, not part of the official score (App. A).
    recs = rollouts("arm", "B", [T, F], {c: [T, None] for c in CELL_NAMES})
    aux = RolloutRecord(arm="arm", task="B", scene=0, condition="W", onset=0.3, seed=0,
                        success=False, stats={"fault": "blackout(wrist, 0.3, 10)"})
    s = score(recs + [aux], {"B": INFO["B"]})["arm"]
    assert s.tasks["B"].M["W30"] == 1.0
    assert any("1 auxiliary fault rollout(s)" in w for w in s.warnings)
