"""Figures (Fig. 1b, Fig. 4, heatmap), the self-contained HTML report, raw-rollout export."""

import base64
import csv
import io
import re

import numpy as np
import pytest

from mail_sdk.scoring import collect_outcomes, paired_bootstrap, score
from mail_sdk.scoring.export import COLUMNS, rollouts_csv, write_parquet
from mail_sdk.scoring.plots import heatmap, png_bytes, scenes_solved, score_vs_onset
from mail_sdk.scoring.report import build_tables, default_pairs, html_report, render_tables
from mail_sdk.scoring.scores import CELL_NAMES

INFO = {"t0": {"n_scenes": 12, "category": "pick-and-place"},
        "t1": {"n_scenes": 12, "category": "small appliances"},
        "t2": {"n_scenes": 12, "category": "small appliances"}}


@pytest.fixture
def records(random_records, rollouts):
    recs = random_records(["base", "mint"], INFO, p_err=0.03, seed=4)
    # t2 of "base": no healthy success at all → n/a row, S_j = 0
    recs = [r for r in recs if not (r.arm == "base" and r.task == "t2")]
    return recs + rollouts("base", "t2", [False] * 12)


def test_scenes_solved_bars_are_the_counts(records):
    s = score(records, INFO)
    fig = scenes_solved(list(s.values()))
    ax = fig.axes[0]
    bars = [c for c in ax.containers if hasattr(c, "patches")]
    assert len(bars) == 2
    for container, arm in zip(bars, s.values()):
        heights = [p.get_height() for p in container.patches]
        # Fig. 1b: healthy = ΣN^H_j, a cell = ΣN^c_j (healthy-solved scenes still solved)
        assert heights == [arm.n_healthy] + [sum(t.n_success[c] for t in arm.tasks.values())
                                             for c in CELL_NAMES]
    assert ax.get_ylabel() == "scenes solved (of 36)"
    assert png_bytes(fig).startswith(b"\x89PNG")


def test_score_vs_onset_lines_are_the_scores(records):
    s = score(records, INFO)
    fig = score_vs_onset(list(s.values()))
    assert [a.get_title() for a in fig.axes] == ["Wrist missing", "Third-person missing",
                                                 "All vision missing"]
    lines = fig.axes[1].get_lines()
    mint = s["mint"]
    curve = [ln for ln in lines if ln.get_label() == "mint"][0]
    assert list(curve.get_ydata()) == [mint.M["T30"], mint.M["T45"], mint.M["T60"]]
    h_marker = [ln for ln in lines if list(ln.get_xdata()) == [0]]
    assert [ln.get_ydata()[0] for ln in h_marker] == [s["base"].H, mint.H]


def test_heatmap_masks_na(records):
    s = score(records, INFO)["base"]
    fig = heatmap(s)
    img = fig.axes[0].get_images()[0].get_array()
    assert img.shape == (3, 9)
    assert np.all(img.mask[2]) and not np.any(img.mask[0])  # t2 has no healthy success
    assert img[0, 0] == pytest.approx(s.tasks["t0"].M["W30"])
    assert "n/a" in [t.get_text() for t in fig.axes[0].texts]


def test_html_report_is_self_contained(records):
    o = collect_outcomes(records, INFO)
    s = score(o)
    boot = paired_bootstrap(o, n_resamples=300, seed=0)
    tables = build_tables(s, boot, base="base", ladder=True)
    assert list(tables) == ["main", "categories", "ladder", "ci", "ci_conditions", "tasks:base",
                            "tasks:mint", "excluded", "coverage"]
    page = html_report(s, tables, runs=[{"git": "abc123", "suite": "embedded"}])
    assert page.startswith("<!DOCTYPE html>") and page.rstrip().endswith("</html>")
    for tid in ("tab:mail", "tab:mail-grid-categories", "tab:mail-ladder", "tab:mail-ci",
                "tab:mail-ci-conditions", "tab:mail-cond-base", "tab:mail-excluded"):
        assert f'id="{tid}"' in page
    imgs = re.findall(r'src="data:image/png;base64,([^"]+)"', page)
    assert len(imgs) == 2 + 2  # Fig. 1b, Fig. 4, one heatmap per arm
    assert all(base64.b64decode(i).startswith(b"\x89PNG") for i in imgs)
    assert not re.search(r'(src|href)="(https?:)?//', page)  # nothing fetched from outside
    assert "abc123" in page and "n/a" in page
    md = render_tables(tables, "md")
    assert md.count("**MAIL-Bench results by task category") == 1


def test_figures_are_drawn_once_per_content(records, tmp_path):
    from mail_sdk.scoring.report import FigureCache

    s = score(records, INFO, warn=False)
    tables = build_tables(s, None)
    cold = FigureCache(tmp_path / "figs")
    page = html_report(s, tables, cache=cold)
    assert cold.drawn == 2 + 2 and len(list((tmp_path / "figs").glob("*.png"))) == 4
    again = html_report(s, tables, cache=cold)  # same scores: served from memory
    warm = FigureCache(tmp_path / "figs")  # a later report of the unchanged store: from disk
    assert again == page == html_report(s, tables, cache=warm) and cold.drawn == 4
    assert warm.drawn == 0
    # another result is another figure: a changed score is never served a stale picture
    other = score([r for r in records if r.scene != 0], INFO, warn=False)
    html_report(other, build_tables(other, None), cache=warm)
    assert warm.drawn == 4
    # a folder that cannot be written still gives the figures
    ro = FigureCache(tmp_path / "figs" / "x.png" / "no")
    assert html_report(s, tables, cache=ro) == page


def test_default_pairs():
    assert default_pairs(["a", "b", "c"], "a") == [("b", "a"), ("c", "a")]
    assert default_pairs(["a", "b", "c"]) == [("b", "a"), ("c", "b")]
    with pytest.raises(ValueError, match="base arm 'z' is not among the arms a, b"):
        default_pairs(["a", "b"], "z")


def test_csv_and_parquet_export(records, tmp_path):
    text = rollouts_csv(records, tmp_path / "r.csv")
    rows = list(csv.DictReader(io.StringIO(text)))
    assert tuple(rows[0]) == COLUMNS and len(rows) == len(records)
    assert (tmp_path / "r.csv").read_text() == text
    first = rows[0]
    assert (first["arm"], first["cell"], first["condition"]) == (records[0].arm, "H", "H")
    cell_rows = [r for r in rows if r["cell"] == "W45"]
    assert cell_rows and all(r["onset"] == "0.45" for r in cell_rows)
    import pyarrow.parquet as pq

    n = write_parquet(records, tmp_path / "r.parquet")
    t = pq.read_table(tmp_path / "r.parquet")
    assert n == t.num_rows == len(records)
    assert t.column_names == list(COLUMNS)
    assert t.column("success").to_pylist() == [r.success for r in records]
    assert str(t.schema.field("scene").type) == "int64"


def test_scoring_import_is_light():
    import subprocess
    import sys

    code = ("import sys, mail_sdk.scoring, mail_sdk.scoring.report, mail_sdk.scoring.video; "
            "print(sorted(m for m in ('torch', 'matplotlib', 'cv2', 'pyarrow', 'imageio', "
            "'robosuite', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.strip()
    assert out == "[]"  # plots, Parquet and video import their libraries when used
