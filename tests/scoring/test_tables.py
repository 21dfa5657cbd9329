"""Tables in the paper's layouts (Tables 2, 6, 7, 8, 9-12) and their number formatting."""

import csv
import io

import pytest

from mail_sdk.scoring import (CoverageWarning, category_table, ci_table, collect_outcomes,
                              condition_ci_table, coverage_table,
                              excluded_table, ladder_table, main_table, paired_bootstrap, score,
                              task_table)
from mail_sdk.scoring.scores import CELL_NAMES
from mail_sdk.scoring.tables import Table, interval, latex_escape, num, signed, text

T, F = True, False
INFO = {"A": {"n_scenes": 4, "category": "pick-and-place"},
        "B": {"n_scenes": 2, "category": "fixtures & navigation"}}
A_CELLS = {"W30": [T, T, F], "W45": [T, T, T], "W60": [T, T, T], "T30": [T, F, F],
           "T45": [T, T, F], "T60": [T, T, T], "B30": [F, F, F], "B45": [F, F, F],
           "B60": [T, F, F]}


@pytest.fixture
def hand(rollouts):
    """Arm "base": the hand case of test_scores (S_MAIL 0.2875); arm "mint": all of task A's
    cells solved and B solved healthy once with both cells of that scene solved."""
    base = rollouts("base", "A", [T, T, T, F], {c: v + [None] for c, v in A_CELLS.items()}) \
        + rollouts("base", "B", [F, F])
    mint = rollouts("mint", "A", [T, T, T, F], {c: [T, T, T, None] for c in A_CELLS}) \
        + rollouts("mint", "B", [T, F], {c: [T, None] for c in A_CELLS})
    return score(base + mint, INFO)


def test_number_formatting():
    assert num(0.25).plain() == "0.250" and num(None).plain() == "n/a"
    assert num(-0.0001).plain() == "0.000"              # never "-0.000"
    assert signed(0.105).plain() == "+0.105" and signed(-0.01).plain() == "-0.010"
    assert signed(0.0).plain() == "0.000" and signed(-0.0002).plain() == "0.000"
    assert interval(-0.068, 0.044, signed=True).plain() == "[-0.068, +0.044]"
    assert interval(0.221, 0.275).plain() == "[0.221, 0.275]"
    assert signed(-0.01).as_latex() == "$-0.010$"
    assert num(0.2574, bold=True).as_latex() == r"\textbf{0.257}"
    assert num(0.5, bold=True).as_markdown() == "**0.500**"
    assert signed(-0.01).as_html() == "\u22120.010"
    assert latex_escape("fixtures & navigation_1 50%") == r"fixtures \& navigation\_1 50\%"


def test_main_table_rows_and_formats(hand):
    t = main_table(list(hand.values()))
    md = t.to_markdown()
    # Hand case (test_scores): H = 0.375, W30 = (2/3)/2, W45 = 0.5, …, S_MAIL = 0.2875 (bold).
    assert ("| base | 0.375 | 0.333 | 0.500 | 0.500 | 0.167 | 0.333 | 0.500 | 0.000 | 0.000 "
            "| 0.167 | **0.287** |") in md  # Python's rounding of 0.2875 (binary 0.28749…)
    # mint: H = (0.75 + 0.5)/2; every M_c = 1; S_A = (0.75 + 9)/10, S_B = (0.5 + 9)/10
    assert "| mint | 0.625 | 1.000 |" in md and "**0.962** |" in md
    tex = t.to_latex()
    assert r"\toprule" in tex and r"\bottomrule" in tex and r"\midrule" in tex
    assert (r"\multicolumn{3}{c}{Wrist missing} & \multicolumn{3}{c}{Third-person missing} & "
            r"\multicolumn{3}{c}{All vision missing}") in tex
    assert r"\cmidrule(lr){3-5}\cmidrule(lr){6-8}\cmidrule(lr){9-11}" in tex
    assert r"\begin{tabular}{lc ccc ccc ccc c}" in tex
    assert r"Policy & $H$ & W30 & W45 & W60 & T30 & T45 & T60 & B30 & B45 & B60 & " \
           r"$S_{\mathrm{MAIL}}$ \\" in tex
    assert r"mint & 0.625 & 1.000 & 1.000" in tex and r"\textbf{0.962} \\" in tex
    assert tex.count("{") == tex.count("}")
    h = t.to_html()
    assert '<th class="group" colspan="3">Wrist missing</th>' in h and "<b>0.962</b>" in h
    rows = list(csv.reader(io.StringIO(t.to_csv())))
    assert rows[0][0] == "Policy" and rows[1][-1] == "0.287" and len(rows) == 3


def test_task_table_na_mean_row_and_dagger(hand, rollouts):
    t = task_table(hand["base"])
    md = t.to_markdown()
    # n_j differ (4 and 2), so N^H_j prints as N^H_j/n_j
    assert ("| A | 3/4 | 0.67 | 1.00 | 1.00 | 0.33 | 0.67 | 1.00 | 0.00 | 0.00 | 0.33 | 0.575 |"
            in md)
    assert "| B | 0/2 | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | 0.000 |" in md
    assert "| Mean over 2 tasks | 3/6 | 0.333 | 0.500 |" in md and "**0.287** |" in md
    assert "n/a marks a task without healthy success" in t.caption
    assert r"\midrule" + "\nMean over 2 tasks & 3/6 &" in t.to_latex()
    cells = {c: v + [None] for c, v in A_CELLS.items()}
    cells["W30"] = ["errored", T, F, None]
    s = score(rollouts("x", "A", [T, T, T, F], cells) + rollouts("x", "B", [F, F]), INFO)["x"]
    md2 = task_table(s).to_markdown()
    # an errored rollout: excluded (†) and the run is incomplete (*) until it is retried
    assert "| A | 3/4 | 0.50†* | 1.00 |" in md2 and "† the cell's denominator excludes" in md2
    assert "| 0.33 | 0.558* |" in md2 and "INCOMPLETE run" in md2
    assert r"0.50$^\dagger$$^{*}$" in task_table(s).to_latex()
    assert "| x | A | 0 | W30 | 0 | errored | policy server died |" in \
        excluded_table([s]).to_markdown()


def test_task_table_equal_scene_counts(rollouts):
    info = {"A": {"n_scenes": 4}, "B": {"n_scenes": 4}}
    s = score(rollouts("x", "A", [T, F, F, F]) + rollouts("x", "B", [F, F, F, F]), info,
              warn=False)["x"]
    t = task_table(s)
    md = t.to_markdown()
    assert "| A | 1 |" in md and "| Mean over 2 tasks | 1 |" in md
    assert "out of n_j = 4 scenes" in t.caption


def test_category_table_delta_bold_and_paper_order(hand):
    t = category_table(list(hand.values()), base="base")
    md = t.to_markdown()
    lines = [ln for ln in md.splitlines() if ln.startswith("| ")]
    # Paper order (App. C): pick-and-place before fixtures & navigation; arm named once.
    assert lines[1].startswith("| base | pick-and-place | **0.750** | 0.667 |")  # tie: both bold
    # no healthy success in the category: its cells are n/a, as in the per-task table
    assert lines[2].startswith("|  | fixtures & navigation | 0.000 | n/a |")
    assert lines[1].endswith("| 0.575 | - |")         # the base row's Δ is "-"
    # mint pick-and-place: S = (0.75 + 9)/10 = 0.975 vs 0.575 → Δ = +0.400; bold: best arm.
    assert lines[3].startswith("| mint | pick-and-place | **0.750** | **1.000** |")
    assert lines[3].endswith("| **0.975** | +0.400 |")
    tex = t.to_latex()
    assert r"fixtures \& navigation" in tex and "$+0.400$" in tex
    assert r"\midrule" + "\nmint & pick-and-place" in tex
    with pytest.raises(ValueError, match="base arm 'zz' is not among the arms base, mint"):
        category_table(list(hand.values()), base="zz")
    per_arm = category_table(list(hand.values()), base={"mint": "base"}).to_markdown()
    assert "| **0.975** | +0.400 |" in per_arm


def test_ladder_delta_to_row_above(hand):
    t = ladder_table([hand["base"], hand["mint"]])
    rows = [ln for ln in t.to_markdown().splitlines() if ln.startswith("| ")]
    assert rows[1].endswith("| **0.287** |  |")
    d = hand["mint"].s_mail - hand["base"].s_mail
    assert d == pytest.approx(0.675) and rows[2].endswith("| **0.962** | +0.675 |")


def test_ci_tables(hand, rollouts):
    o = collect_outcomes(
        rollouts("base", "A", [T, T, T, F], {c: v + [None] for c, v in A_CELLS.items()})
        + rollouts("base", "B", [F, F])
        + rollouts("mint", "A", [T, T, T, F], {c: [T, T, T, None] for c in A_CELLS})
        + rollouts("mint", "B", [T, F], {c: [T, None] for c in A_CELLS}), INFO)
    boot = paired_bootstrap(o, n_resamples=500, seed=0)
    t = ci_table(boot, [("mint", "base")])
    md = t.to_markdown()
    iv = boot.interval("base")
    assert f"| base | 0.287 | [{iv.low:.3f}, {iv.high:.3f}] | mint − base | +0.675 |" in md
    assert "|  |  |  |" in md  # the second arm row has no comparison beside it
    tex = t.to_latex()
    assert r"mint $-$ base & $+0.675$ & $[" in tex and r"95\% interval" in tex
    c = condition_ci_table(boot, [("mint", "base")])
    cmd = c.to_markdown()
    assert "| Condition | mint − base: ΔM_c | mint − base: 95% interval |" in cmd
    w30 = boot.condition_differences("mint", "base")["W30"]
    assert f"| W30 | {w30.estimate:+.3f} | [" in cmd
    assert r"\multicolumn{2}{c}{mint $-$ base}" in c.to_latex()


def test_table_validates_row_width():
    with pytest.raises(ValueError, match="table 'tab:x': row 0 has 1 cells, header has 2"):
        Table(caption="x", label="tab:x", header=[text("a"), text("b")], rows=[[text("1")]])
    with pytest.raises(ValueError, match="unknown table format 'pdf'"):
        Table(caption="x", label="tab:x", header=[text("a")], rows=[]).render("pdf")


def test_paper_tables_6_and_8_from_the_papers_per_task_results(paper_run):
    recs, info, _ = paper_run
    o = collect_outcomes(recs, info)
    scores = score(o)
    tex = main_table(list(scores.values())).to_latex()
    # Table 6's rows, as the paper typesets them (less its \rowcolor shading).
    assert (r"GR00T N1.5 & 0.450 & 0.165 & 0.267 & 0.377 & 0.247 & 0.285 & 0.407 & 0.048 & "
            r"0.089 & 0.124 & \textbf{0.246} \\") in tex
    assert (r"pi0.5 + MINT & 0.463 & 0.156 & 0.274 & 0.417 & 0.497 & 0.522 & 0.571 & 0.116 & "
            r"0.187 & 0.286 & \textbf{0.349} \\") in tex
    boot = paired_bootstrap(o, n_resamples=200, seed=0)
    pairs = [("pi0.5 + MINT", "pi0.5"), ("GR00T N1.5 + MINT", "GR00T N1.5")]
    top = ci_table(boot, pairs).to_latex()
    # Table 8 (top): paired ΔS_MAIL point estimates +0.091 and +0.216.
    assert r"pi0.5 + MINT $-$ pi0.5 & $+0.091$ &" in top
    assert r"GR00T N1.5 + MINT $-$ GR00T N1.5 & $+0.216$ &" in top
    bottom = condition_ci_table(boot, pairs).to_markdown()
    # Table 8 (bottom): ΔM_c per condition for both backbones, every row.
    paper = {"W30": ("-0.010", "+0.291"), "W45": ("+0.056", "+0.264"),
             "W60": ("+0.110", "+0.273"), "T30": ("+0.157", "+0.257"),
             "T45": ("+0.158", "+0.301"), "T60": ("+0.095", "+0.184"),
             "B30": ("+0.078", "+0.099"), "B45": ("+0.101", "+0.152"),
             "B60": ("+0.110", "+0.245")}
    for c, (pi, gr) in paper.items():
        row = next(ln for ln in bottom.splitlines() if ln.startswith(f"| {c} |"))
        cells = [x.strip() for x in row.strip("|").split("|")]
        assert (cells[1], cells[3]) == (pi, gr), c
    # Table 2: each backbone's MINT arm against its own base; Δ of AVG per category.
    cat = category_table(list(scores.values()), base=dict(pairs)).to_markdown()
    deltas = [ln.rsplit("|", 2)[-2].strip() for ln in cat.splitlines()
              if ln.startswith("| ") and ("MINT" in ln or ln.startswith("|  |"))]
    assert [d for d in deltas if d not in ("-", "Δ")] == [
        "+0.154", "+0.119", "+0.023", "+0.229", "+0.260", "+0.168"]


def test_route_table_accounts_served_withdrawn_generations_and_cost():
    # App. F's compute accounting, from the per-(rollout, role) route records of the engine.
    from mail_sdk import Condition
    from mail_sdk.records import RolloutRecord
    from mail_sdk.scoring.tables import route_table

    def route(served, missing, withdrawn_q=None, failed=(), gens=0, pred_s=0.0, name="wm/gate"):
        return {"route": name, "predicted_queries": served, "missing_queries": missing,
                "withdrawn_query": withdrawn_q, "withdrawn_step": None, "failed": list(failed),
                "generations": gens, "predictor_s": pred_s}

    def rec(arm, scene, cond, onset, routes, status="ok"):
        return RolloutRecord(arm=arm, task="A", scene=scene, condition=cond, onset=onset, seed=0,
                             status=status, stats={"policy_s": 0.2, "queries": 10,
                                                   "routes": routes})

    T30 = (Condition.T, 0.3)
    recs = [
        rec("mint", 0, *T30, {"third_person": route(6, 2, 14, ["generation_cap"], 8, 0.4)}),
        rec("mint", 1, *T30, {"third_person": route(4, 0, None, [], 4, 0.2)}),
        rec("mint", 2, *T30, {"third_person": route(9, 9, 3, [], 9, 9.0)}, status="errored"),
        rec("mint", 0, Condition.H, None, {}),  # healthy: no cell, never accounted
        rec("base", 0, *T30, {"third_person": route(0, 8, name=None)}),  # no route: left out
    ]
    t = route_table(recs, ["base", "mint"])
    (row,) = [[c.plain() for c in r] for r in t.rows]
    assert row[:4] == ["mint", "T30", "2", "wm/gate"]
    assert row[4] == "0.833"           # 10 of 12 post-onset queries served by a prediction
    assert row[5] == "0.500"           # one of two routes withdrawn (eq. 9) ...
    assert row[6] == "generation_cap (1)"  # ... at the generation cap
    assert row[7] == "6.00" and row[8] == "0.300"  # generations and predictor s per rollout
    assert row[9] == "60.0" and row[10] == "20.0"  # ms per served query; policy ms per query
    assert route_table(recs[3:], ["base", "mint"]) is None
    assert "Route accounting" in t.to_markdown() and t.render("latex")


def test_every_printed_per_task_number_is_the_papers(paper_run):
    # Tables 9-12 print M_{c,j} to 2 decimals and S_j to 3 with Python's rounding (round-half-
    # even on the binary value: 20/32 = 0.625 → 0.62); every printed number must match.
    recs, info, rows = paper_run
    scores = score(recs, info)
    n = 0
    for r in rows:
        t = task_table(scores[r["arm"]])
        row = next(x for x in t.rows if x[0].plain() == r["task"])
        assert [c.plain() for c in row[1:]] == [r["n_healthy"]] + [r[c] for c in CELL_NAMES] \
            + [r["S_j"]], (r["arm"], r["task"])
        n += 10
    assert n == 720 and num(20 / 32, 2).plain() == "0.62" and num(0.2875).plain() == "0.287"


def test_fully_errored_task_marks_the_task_and_s_mail_incomplete(paper_run):
    # Issue 20: every rollout of one task errors. It must not score 0 (S_MAIL 0.2574 → 0.241)
    # nor leave the report "complete": S_MAIL averages the other 17 tasks and is marked.
    recs, info, _ = paper_run
    arm, task = "pi0.5", "CloseFridge"
    # Every healthy rollout errored, so no fault rollout of the task was ever run.
    bad = [r.model_copy(update={"status": "errored", "success": False, "error": "GL lost"})
           if (r.arm, r.task) == (arm, task) else r for r in recs
           if (r.arm, r.task) != (arm, task) or r.cell is None]
    full = score(recs, info)[arm]
    with pytest.warns(CoverageWarning, match=r"INCOMPLETE run — CloseFridge \(50 errored; no "
                                             r"value for H\b.*S_MAIL averages 17 of 18 tasks"):
        s = score(bad, info)[arm]
    t = s.tasks[task]
    assert t.S is None and t.H is None and t.unmeasured == ("H",) and not s.complete
    others = [x.S for k, x in full.tasks.items() if k != task]
    assert s.s_mail == pytest.approx(sum(others) / 17) and f"{s.s_mail:.3f}" != "0.241"
    md = main_table([s]).to_markdown()
    assert f"| **{s.s_mail:.3f}*** |" in md and "INCOMPLETE run" in md
    per_task = task_table(s).to_markdown()
    assert "| CloseFridge | 0* | err* | err* | err* | err* | err* | err* | err* | err* | err* | " \
           "err* |" in per_task
    cov = coverage_table([s]).to_markdown()
    assert "| CloseFridge | no |" in cov and "| yes |" not in cov


def test_fully_errored_cell_adds_nothing_and_prints_err(rollouts):
    cells = {c: v + [None] for c, v in A_CELLS.items()}
    cells["W45"] = ["errored", "errored", "errored", None]
    s = score(rollouts("x", "A", [T, T, T, F], cells), {"A": INFO["A"]}, warn=False)["x"]
    a = s.tasks["A"]
    assert a.M["W45"] is None and a.unmeasured == ("W45",) and a.S is None and s.s_mail is None
    md = task_table(s).to_markdown()
    assert "| A | 3 | 0.67 | err* | 1.00 |" in md and "| 0.33 | err* |" in md
    assert "| x | 0.750 | 0.667 | err* | 1.000 |" in main_table([s]).to_markdown()


def test_main_table_prints_na_where_the_task_table_does(rollouts):
    # No task has a healthy success: every cell is n/a in both tables (S_MAIL is 0, §3.2).
    s = score(rollouts("x", "B", [F, F]), {"B": INFO["B"]})["x"]
    main = main_table([s]).to_markdown()
    assert "| x | 0.000 | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | n/a | **0.000** |" in main
    assert "| B | 0 | n/a |" in task_table(s).to_markdown()


def test_heatmap_prints_what_the_table_prints(paper_run):
    from mail_sdk.scoring.plots import heatmap

    recs, info, _ = paper_run
    s = score(recs, info)["pi0.5"]
    labels = [x.get_text() for x in heatmap(s).axes[0].texts]
    table = [c.plain() for row in task_table(s).rows[:-1] for c in row[2:11]]
    assert labels == table and "0.62" in labels


def test_latex_tables_scale_down_only(hand):
    # Issue 20: \resizebox{\textwidth} scaled narrow tables *up* (oversized type). adjustbox's
    # max width shrinks a table wider than the text and leaves a narrower one as it is.
    tex = main_table(list(hand.values())).to_latex()
    assert r"\resizebox" not in tex and r"\usepackage{adjustbox}" in tex
    body = tex[tex.index(r"\begin{adjustbox}{max width=\textwidth}"):]
    assert body.index(r"\begin{tabular}") < body.index(r"\end{tabular}") \
        < body.index(r"\end{adjustbox}")
    plain = main_table(list(hand.values())).to_latex(resize=False)
    assert "adjustbox" not in plain and plain.count("{") == plain.count("}")
