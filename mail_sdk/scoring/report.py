"""Whole reports: the paper's tables for a set of arms, as Markdown, LaTeX or one HTML file.

The HTML report is self-contained (inline CSS, figures embedded as base64 PNG), so it can be
mailed, archived next to the results store, or opened by a headless browser. Drawing the
figures is nearly all of its cost, so each figure is drawn once per content: ``FigureCache``
keys its PNG by a digest of what it shows (and the matplotlib version), in memory and,
optionally, in a folder beside the store (``mail report`` uses ``STORE.figure-cache/``).
"""

from __future__ import annotations

import base64
import hashlib
import html
import json
import os
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from .bootstrap import BootstrapResult
from .scores import ArmScore
from .tables import (Table, category_table, ci_table, condition_ci_table, coverage_table,
                     diagnostic_table, excluded_table, ladder_table, main_table, route_table,
                     task_table)

__all__ = ["default_pairs", "build_tables", "render_tables", "summary_figures", "html_report",
           "FigureCache"]


def default_pairs(arms: Sequence[str], base: str | None = None) -> list[tuple[str, str]]:
    """Comparisons for the CI tables: every arm vs ``base``, else each arm vs the one before
    (the ablation ladder)."""
    arms = list(arms)
    if base is not None:
        if base not in arms:
            raise ValueError(f"base arm {base!r} is not among the arms {', '.join(arms)}")
        return [(a, base) for a in arms if a != base]
    return [(arms[i + 1], arms[i]) for i in range(len(arms) - 1)]


def build_tables(
    scores: Mapping[str, ArmScore] | Sequence[ArmScore],
    boot: BootstrapResult | None = None,
    *,
    base: str | None = None,
    ladder: bool = False,
    pairs: Sequence[tuple[str, str]] | None = None,
    per_task: bool = True,
    records: Sequence | None = None,
    aux: Sequence[tuple[str, Any]] = (),
) -> dict[str, Table]:
    """The report's tables by name, in print order.

    Args:
        scores: ``arm → ArmScore`` (or a list) in report order.
        boot: bootstrap replicates of those arms; None leaves out the CI tables.
        base: arm the category Δ and the CI comparisons are taken against.
        ladder: add the ablation ladder (arms in the given order, Δ to the row above).
        pairs: explicit (arm, base) comparisons; default ``default_pairs``.
        per_task: add one per-task table per arm (Tables 9–12).
        records: the rollouts; adds the route accounting when some arm ran a route.
        aux: ``ResultsStore.aux_rollouts()``: adds the diagnostic (never scored) rollouts.
    """
    arms = list(scores.values()) if isinstance(scores, Mapping) else list(scores)
    names = [s.arm for s in arms]
    out: dict[str, Table] = {"main": main_table(arms)}
    cat_base: str | dict[str, str] | None = base
    if base is None and pairs:
        cat_base = {}
        for a, b in pairs:  # each arm's first comparison is its base (paper Table 2)
            cat_base.setdefault(a, b)
    if len({c for s in arms for c in s.categories}) > 1 or cat_base:
        out["categories"] = category_table(arms, base=cat_base)
    if ladder:
        out["ladder"] = ladder_table(arms)
    if boot is not None:
        prs = list(pairs) if pairs is not None else default_pairs(names, base)
        out["ci"] = ci_table(boot, prs, arms=names,
                             incomplete=[s.arm for s in arms if not s.complete])
        if prs:
            out["ci_conditions"] = condition_ci_table(boot, prs)
    if per_task:
        for s in arms:
            out[f"tasks:{s.arm}"] = task_table(s)
    routes = route_table(records, names) if records is not None else None
    if routes is not None:
        out["routes"] = routes
    if any(s.excluded for s in arms):
        out["excluded"] = excluded_table(arms)
    out["coverage"] = coverage_table(arms)
    diagnostic = diagnostic_table(aux, names)
    if diagnostic is not None:
        out["diagnostic"] = diagnostic
    return out


def render_tables(tables: Mapping[str, Table], fmt: str) -> str:
    """Join the tables in one format: ``md``, ``latex``, ``html`` (fragments) or ``csv``."""
    return "\n".join(t.render(fmt) for t in tables.values())


_CSS = """
body { font-family: -apple-system, "Segoe UI", Helvetica, Arial, sans-serif; margin: 24px 32px;
       color: #1d1d1f; max-width: 1400px; }
h1 { font-size: 22px; margin-bottom: 4px; } h2 { font-size: 17px; margin-top: 28px;
     border-bottom: 1px solid #ddd; padding-bottom: 3px; }
.sub { color: #666; font-size: 13px; }
table.mail { border-collapse: collapse; margin: 10px 0 4px 0; font-size: 12.5px;
             border-top: 2px solid #222; border-bottom: 2px solid #222;
             font-variant-numeric: tabular-nums; }
table.mail caption { caption-side: top; text-align: left; font-size: 12.5px; color: #333;
                     padding-bottom: 6px; max-width: 1100px; }
table.mail th, table.mail td { padding: 3px 7px; white-space: nowrap; }
table.mail thead tr:last-child th { border-bottom: 1px solid #222; }
table.mail th.group { border-bottom: 1px solid #888; }
table.mail tr.midrule td { border-top: 1px solid #222; }
table.mail .l { text-align: left; } table.mail .c { text-align: center; }
table.mail .r { text-align: right; }
p.note { font-size: 12px; color: #8a4b00; margin: 2px 0; }
ul.warn li { color: #8a4b00; font-size: 13px; }
figure { margin: 12px 0; } figure img { max-width: 100%; border: 1px solid #eee; }
figcaption { font-size: 12px; color: #444; }
pre { background: #f6f6f6; padding: 8px; font-size: 11px; overflow-x: auto; }
"""


def _figure_html(png: bytes, caption: str) -> str:
    data = base64.b64encode(png).decode("ascii")
    return (f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


class FigureCache:
    """PNG bytes of figures by a digest of their inputs: each distinct figure is drawn once.

    Args:
        directory: also keep the PNGs here (created on first use), so a report of an unchanged
            store draws nothing; ``None`` keeps them in memory only. A folder that cannot be
            written is not an error: the figure is drawn and returned all the same.
    """

    def __init__(self, directory: str | Path | None = None):
        self.directory = None if directory is None else Path(directory)
        self._memory: dict[str, bytes] = {}
        self.drawn = 0  # figures rendered (not served from the cache)

    def png(self, kind: str, scores: Sequence[ArmScore], draw: Callable[[], Any]) -> bytes:
        """The PNG of figure ``kind`` of ``scores``; ``draw()`` returns the Figure if needed."""
        import matplotlib

        payload = json.dumps([kind, matplotlib.__version__,
                              [s.model_dump(mode="json") for s in scores]],
                             sort_keys=True, default=str)
        key = f"{kind}-{hashlib.blake2b(payload.encode(), digest_size=12).hexdigest()}"
        if key in self._memory:
            return self._memory[key]
        path = self.directory / f"{key}.png" if self.directory is not None else None
        if path is not None and path.is_file():
            data = path.read_bytes()
        else:
            from .plots import png_bytes

            data = png_bytes(draw())
            self.drawn += 1
            if path is not None:
                try:
                    path.parent.mkdir(parents=True, exist_ok=True)
                    tmp = path.with_suffix(f".{os.getpid()}.tmp")
                    tmp.write_bytes(data)
                    tmp.replace(path)  # atomic: a concurrent report never reads half a PNG
                except OSError:
                    pass
        self._memory[key] = data
        return data


def summary_figures(arms: Sequence[ArmScore], cache: FigureCache | None = None
                    ) -> dict[str, tuple[bytes, str]]:
    """Fig. 1b and Fig. 4 of these arms as PNG bytes with their captions, by file stem."""
    from .plots import scenes_solved, score_vs_onset

    cache = cache or FigureCache()
    arms = list(arms)
    return {
        "scenes-solved": (cache.png("scenes-solved", arms, lambda: scenes_solved(arms)),
                          "Scenes solved with every camera present (healthy) and after one "
                          "visual role is lost at 30, 45 or 60% of the policy's own completion "
                          "time (Fig. 1b)."),
        "score-vs-onset": (cache.png("score-vs-onset", arms, lambda: score_vs_onset(arms)),
                           "Score against interruption onset per lost role; the square at H is "
                           "the healthy success (Fig. 4)."),
    }


def html_report(
    scores: Mapping[str, ArmScore],
    tables: Mapping[str, Table],
    *,
    title: str = "MAIL-Bench report",
    subtitle: str = "",
    figures: bool = True,
    runs: Sequence[Mapping[str, Any]] = (),
    cache: FigureCache | None = None,
) -> str:
    """One self-contained HTML page: warnings, the tables, the figures, run provenance.

    Args:
        scores: ``arm → ArmScore`` of the tabulated arms (for the figures and warnings).
        tables: from ``build_tables``.
        title, subtitle: page heading.
        figures: embed Fig. 1b, Fig. 4 and one heatmap per arm (needs matplotlib).
        runs: ``ResultsStore.runs()`` records (config, plugin versions, git revision, hashes).
        cache: where figures already drawn are kept (default: this call only).
    """
    arms = list(scores.values())
    cache = cache or FigureCache()
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
             f"<h1>{html.escape(title)}</h1>"]
    if subtitle:
        parts.append(f'<p class="sub">{html.escape(subtitle)}</p>')
    warns = [w for s in arms for w in s.warnings]
    if warns:
        parts.append("<h2>Warnings</h2><ul class=\"warn\">"
                     + "".join(f"<li>{html.escape(w)}</li>" for w in warns) + "</ul>")
    sections = [("main", "Main results (Table 6 layout)"),
                ("categories", "By task category (Table 2 layout)"),
                ("ladder", "Ablation ladder (Table 7 layout)"),
                ("ci", "Bootstrap intervals (Table 8 layout)"), ("ci_conditions", None)]
    for key, heading in sections:
        if key in tables:
            if heading:
                parts.append(f"<h2>{html.escape(heading)}</h2>")
            parts.append(tables[key].to_html())
    if figures and arms:
        parts.append("<h2>Figures</h2>")
        for png, caption in summary_figures(arms, cache).values():
            parts.append(_figure_html(png, caption))
    task_keys = [k for k in tables if k.startswith("tasks:")]
    if task_keys:
        parts.append("<h2>Per task and condition (Tables 9–12 layout)</h2>")
    for k in task_keys:
        parts.append(tables[k].to_html())
        arm = k.split(":", 1)[1]
        if figures and arm in scores:
            from .plots import heatmap

            png = cache.png("heatmap", [scores[arm]], lambda: heatmap(scores[arm]))
            parts.append(_figure_html(png, f"M_c,j per task and cell for {arm}."))
    for key, heading in (("routes", "Route accounting (App. F)"),
                         ("excluded", "Excluded rollouts"), ("coverage", "Coverage"),
                         ("diagnostic", "Diagnostic rollouts (not scored)")):
        if key in tables:
            parts.append(f"<h2>{heading}</h2>")
            parts.append(tables[key].to_html())
    if runs:
        parts.append("<h2>Run provenance</h2>")
        for i, r in enumerate(runs):
            parts.append(f"<pre>run {i}: {html.escape(json.dumps(r, indent=1, default=str))}"
                         "</pre>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"
