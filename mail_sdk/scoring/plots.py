"""Figures of a MAIL-Bench run (matplotlib, object API: no pyplot state, no GUI backend).

* ``scenes_solved``  — the paper's Fig. 1b: scenes solved healthy and after each role is lost
  at 30/45/60 %, one bar per arm.
* ``score_vs_onset`` — Fig. 4: M_c against onset per lost role, one line per arm, H marked.
* ``heatmap``        — M_{c,j} per task and cell for one arm, labelled exactly as the per-task
  table prints them; n/a (and err, unmeasured) cells grey.

Each returns a ``matplotlib.figure.Figure``; ``png_bytes(fig)`` renders it.
"""

from __future__ import annotations

import io
from typing import Sequence

import numpy as np

from ..types import ONSETS
from .scores import CELL_NAMES, ArmScore

__all__ = ["ROLE_GROUPS", "scenes_solved", "score_vs_onset", "heatmap", "png_bytes"]

ROLE_GROUPS = (("Wrist", "W"), ("Third-person", "T"), ("All vision", "B"))


def _nan(x: float | None) -> float:
    return np.nan if x is None else x


def _figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), dpi=100, layout="constrained")


def _colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


def png_bytes(fig, dpi: int = 110) -> bytes:
    """Render a figure to PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def _check(scores: Sequence[ArmScore], what: str) -> None:
    if not scores:
        raise ValueError(f"{what}: no arms to plot")


def scenes_solved(scores: Sequence[ArmScore]):
    """Fig. 1b: scenes solved out of Σ n_j, healthy and per role × onset, bars per arm.

    The healthy bar is ΣN^H_j; a cell's bar is ΣN^c_j, the healthy-solved scenes that stay
    solved under that interruption.
    """
    _check(scores, "scenes solved")
    labels = ["Healthy"] + [f"{r} {round(f * 100)}%" for r, _ in ROLE_GROUPS for f in ONSETS]
    x = np.array([0.0] + [1.5 + g * 3.5 + i for g in range(3) for i in range(3)])
    fig = _figure(11, 4.2)
    ax = fig.add_subplot()
    n = len(scores)
    width = 0.8 / n
    for k, (s, color) in enumerate(zip(scores, _colors(n))):
        counts = [s.n_healthy] + [sum(t.n_success[c] for t in s.tasks.values())
                                  for c in CELL_NAMES]
        pos = x - 0.4 + width * (k + 0.5)
        bars = ax.bar(pos, counts, width * 0.95, color=color, label=s.arm)
        ax.bar_label(bars, fontsize=7, padding=1)
    ax.set_xticks(x, labels, rotation=30, ha="right", fontsize=8)
    total = scores[0].n_scenes
    ax.set_ylabel(f"scenes solved (of {total})")
    ax.set_ylim(0, max(1, max(s.n_healthy for s in scores)) * 1.15)
    for g, (role, _) in enumerate(ROLE_GROUPS):
        ax.axvspan(1.5 + g * 3.5 - 0.5, 1.5 + g * 3.5 + 2.5, color="0.93", zorder=0)
    ax.set_title("Scenes solved healthy and after one visual role is lost at 30/45/60% of "
                 "the policy's completion time", fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    return fig


def score_vs_onset(scores: Sequence[ArmScore]):
    """Fig. 4: per lost role, M_c (mean over tasks) at each onset; "H" marks each arm's H."""
    _check(scores, "score vs onset")
    fig = _figure(11, 3.6)
    axes = fig.subplots(1, 3, sharey=True)
    xs = [0] + [1 + i for i in range(len(ONSETS))]
    for ax, (role, cond) in zip(axes, ROLE_GROUPS):
        for s, color in zip(scores, _colors(len(scores))):
            ys = [_nan(s.M[f"{cond}{round(f * 100):02d}"]) for f in ONSETS]
            ax.plot(xs[1:], ys, "-o", color=color, label=s.arm, ms=4)
            ax.plot([xs[0]], [_nan(s.H)], marker="s", color=color, ls="none", ms=6)
        ax.set_xticks(xs, ["H"] + [f"{round(f * 100)}%" for f in ONSETS])
        ax.set_title(f"{role} missing", fontsize=10)
        ax.set_xlabel(r"onset (fraction of $T_\mathrm{healthy}$)", fontsize=8)
        ax.grid(alpha=0.3)
        ax.set_ylim(0, 1.02)
    axes[0].set_ylabel(r"score ($M_c$; $H$ at left)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center", fontsize=8)  # off the curves
    return fig


def heatmap(score: ArmScore):
    """M_{c,j} for every task (rows) and cell (columns); tasks without healthy success are
    grey and labelled n/a."""
    tasks = list(score.tasks.values())
    if not tasks:
        raise ValueError(f"heatmap of {score.arm!r}: no tasks")
    from .tables import num  # the tables' number formatting: the heatmap prints what they do

    data = np.array([[_nan(t.M[c]) for c in CELL_NAMES] for t in tasks])
    fig = _figure(7.5, 0.9 + 0.32 * len(tasks))
    ax = fig.add_subplot()
    ax.set_facecolor("0.85")
    im = ax.imshow(np.ma.masked_invalid(data), vmin=0, vmax=1, cmap="viridis", aspect="auto")
    for i in range(data.shape[0]):
        for j in range(data.shape[1]):
            v, t = data[i, j], tasks[i]
            label = num(t.M[CELL_NAMES[j]], 2, unmeasured=CELL_NAMES[j] in t.unmeasured).plain()
            ax.text(j, i, label, ha="center", va="center", fontsize=7,
                    color="0.3" if np.isnan(v) else "white" if v < 0.55 else "black")
    ax.set_xticks(range(len(CELL_NAMES)), CELL_NAMES, fontsize=8)
    ax.set_yticks(range(len(tasks)), [f"{t.task} ({t.n_healthy})" for t in tasks], fontsize=8)
    for x in (2.5, 5.5):
        ax.axvline(x, color="white", lw=2)
    ax.set_title(f"{score.arm}: " + r"$M_{c,j}$ per task ($N^H_j$ in brackets)", fontsize=10)
    fig.colorbar(im, ax=ax, shrink=0.8, label=r"$M_{c,j}$")
    return fig
