"""Tables in the paper's layouts, rendered as Markdown, HTML, LaTeX (booktabs) or CSV.

Builders return a format-neutral ``Table``; numbers are formatted only by the renderer so one
table prints identically-rounded values in every format (3 decimals; 2 for the per-task cells
as in the paper's Tables 9–12; "n/a" for a task without healthy success; "err" for a ratio whose
every rollout was excluded; Δ with its sign). One rounding rule everywhere, Python's own
(``f"{x:.2f}"``: round-half-even on the binary value, so 20/32 = 0.625 prints 0.62, as in the
paper). A value computed from an incomplete run (missing or errored rollouts) carries "*".

* ``main_table``      — Table 6: H, W30 … B60, S_MAIL per arm.
* ``category_table``  — Table 2: the same per task category, AVG and Δ vs a base arm.
* ``ladder_table``    — Table 7: an ablation ladder, Δ to the row above.
* ``ci_table``, ``condition_ci_table`` — Table 8: bootstrap intervals, paired differences.
* ``task_table``      — Tables 9–12: per task × per cell with N^H_j, S_j, mean row.
* ``excluded_table``, ``coverage_table`` — what was left out, and why.
* ``diagnostic_table`` — auxiliary-operator and smoke-test rollouts, never scored.
* ``route_table``     — App. F's compute accounting: per arm and cell, how often a route
  served the lost view, withdrawals and the failed check, generations, predictor time.
"""

from __future__ import annotations

import collections
import csv
import dataclasses
import html
import io
import re
from dataclasses import dataclass, field
from typing import Mapping, Sequence

from .bootstrap import BootstrapResult
from .scores import CELL_NAMES, ArmScore, TaskScore

__all__ = [
    "Fmt", "Table", "GROUPS", "shown", "shown_delta", "num", "signed", "interval", "text", "blank",
    "main_table", "category_table", "ladder_table", "ci_table", "condition_ci_table",
    "task_table", "excluded_table", "coverage_table", "ordered_categories", "latex_escape",
    "latex_prose", "route_table", "diagnostic_table",
]

GROUPS = (("Wrist missing", CELL_NAMES[0:3]), ("Third-person missing", CELL_NAMES[3:6]),
          ("All vision missing", CELL_NAMES[6:9]))
"""The column groups of every grid table (the LaTeX cmidrule groups)."""

DAGGER = "†"
INCOMPLETE = "*"
"""Marks a number computed from an incomplete run (rollouts missing or errored)."""
UNMEASURED = "err"
"""Printed for a ratio whose every rollout was excluded: it has no value (never 0)."""


@dataclass(frozen=True)
class Fmt:
    """One table cell, formatted per output format by ``Table``'s renderers.

    ``kind``: "num" (x or None → n/a), "signed" (Δ, with its sign), "interval" /
    "signed_interval" (value is (low, high)), "text", "blank", "dash" (Δ of the base row).
    """

    kind: str
    value: object = None
    decimals: int = 3
    bold: bool = False
    mark: bool = False  # a dagger: this ratio's denominator lost excluded rollouts
    incomplete: bool = False  # "*": computed from a run with missing or errored rollouts
    none: str = "n/a"  # what None prints: n/a (no healthy success) or err (unmeasured)
    latex: str | None = None
    html: str | None = None

    def plain(self, minus: str = "-") -> str:
        if self.kind == "blank":
            return ""
        if self.kind == "dash":
            return "-"
        if self.kind == "text":
            return str(self.value)
        if self.kind == "num":
            s = self.none if self.value is None else _fixed(self.value, self.decimals)
        elif self.kind == "signed":
            s = _signed(self.value, self.decimals, minus)
        elif self.kind in ("interval", "signed_interval"):
            lo, hi = self.value
            f = (lambda x: _signed(x, self.decimals, minus)) if self.kind == "signed_interval" \
                else (lambda x: _fixed(x, self.decimals))
            s = f"[{f(lo)}, {f(hi)}]"
        else:
            raise ValueError(f"unknown cell kind {self.kind!r}")
        return s + (DAGGER if self.mark else "") + (INCOMPLETE if self.incomplete else "")

    def as_latex(self) -> str:
        if self.latex is not None:
            s = self.latex
        elif self.kind == "text":
            s = latex_escape(str(self.value))
        elif self.kind in ("signed", "signed_interval"):
            s = f"${self._bare()}$"
        else:
            s = self._bare()
        if self.mark:
            s += r"$^\dagger$"
        if self.incomplete:
            s += r"$^{*}$"
        return rf"\textbf{{{s}}}" if self.bold and s else s

    def _bare(self) -> str:
        s = self.plain()
        s = s[:-1] if self.incomplete else s
        return s[:-1] if self.mark else s

    def as_html(self) -> str:
        s = self.html if self.html is not None else html.escape(self.plain(minus="\u2212"))
        return f"<b>{s}</b>" if self.bold and s else s

    def as_markdown(self) -> str:
        s = self.plain().replace("|", r"\|")
        return f"**{s}**" if self.bold and s else s


def _fixed(x: float, d: int) -> str:
    # Python's rounding, the paper's and every other printer's (plots, f-strings): one rule.
    s = f"{float(x):.{d}f}"
    return s[1:] if s.startswith("-") and float(s) == 0 else s  # no "-0.000"


def _signed(x: float, d: int, minus: str = "-") -> str:
    s = _fixed(x, d)
    if float(s) == 0:
        return s
    return ("+" + s if not s.startswith("-") else s).replace("-", minus)


def shown(x: float, decimals: int = 3) -> float:
    """``x`` as printed (Python's rounding to ``decimals``)."""
    return float(_fixed(x, decimals))


def shown_delta(a: float, b: float, decimals: int = 3) -> float:
    """Δ of two printed values, as the paper's Tables 2 and 7 report it: a reader subtracting
    the printed numbers gets the printed Δ. (Table 8's bootstrap Δ is on unrounded values.)"""
    return round(shown(a, decimals) - shown(b, decimals), decimals)


def num(x: float | None, decimals: int = 3, *, bold: bool = False, mark: bool = False,
        incomplete: bool = False, unmeasured: bool = False) -> Fmt:
    """A number; None prints n/a, or err when ``unmeasured`` (every rollout excluded)."""
    return Fmt("num", x, decimals, bold, mark, incomplete, UNMEASURED if unmeasured else "n/a")


def signed(x: float, decimals: int = 3, *, bold: bool = False) -> Fmt:
    return Fmt("signed", x, decimals, bold)


def interval(low: float, high: float, *, signed: bool = False, decimals: int = 3) -> Fmt:
    return Fmt("signed_interval" if signed else "interval", (low, high), decimals)


def text(s: str, *, bold: bool = False, latex: str | None = None, html: str | None = None) -> Fmt:
    return Fmt("text", s, bold=bold, latex=latex, html=html)


def blank() -> Fmt:
    return Fmt("blank")


_LATEX_SPECIAL = {"&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{",
                  "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}",
                  "\\": r"\textbackslash{}"}


def latex_escape(s: str) -> str:
    """Escape LaTeX's special characters in plain text (arm, task and category names)."""
    return re.sub(r"[&%$#_{}~^\\]", lambda m: _LATEX_SPECIAL[m.group()], s)


# The paper's symbols as they appear in captions and notes, after escaping.
_LATEX_SYMBOLS = [
    (r"ΔS\_MAIL", r"$\Delta S_{\mathrm{MAIL}}$"), (r"ΔM\_c", r"$\Delta M_c$"),
    (r"S\_MAIL", r"$S_{\mathrm{MAIL}}$"), (r"N\textasciicircum{}H\_j", r"$N^H_j$"),
    (r"M\_c", r"$M_c$"), (r"S\_j", r"$S_j$"), (r"n\_j", r"$n_j$"), ("Δ", r"$\Delta$"),
    ("−", "$-$"), (DAGGER, r"$^\dagger$"),
]


_HTML_SYMBOLS = [
    ("ΔS_MAIL", "&Delta;S<sub>MAIL</sub>"), ("S_MAIL", "S<sub>MAIL</sub>"),
    ("N^H_j", "<i>N</i><sup>H</sup><sub>j</sub>"), ("M_c,j", "<i>M</i><sub>c,j</sub>"),
    ("M_c", "<i>M</i><sub>c</sub>"), ("S_j", "<i>S</i><sub>j</sub>"),
    ("n_j", "<i>n</i><sub>j</sub>"),
]


def html_prose(s: str) -> str:
    """Escape a caption or note for HTML and set the paper's symbols with sub/superscripts."""
    s = html.escape(s)
    for a, b in _HTML_SYMBOLS:
        s = s.replace(a, b)
    return s


def latex_prose(s: str) -> str:
    """Escape a caption or note and typeset the paper's symbols (S_MAIL, M_c, N^H_j, Δ) as math."""
    s = latex_escape(s)
    for a, b in _LATEX_SYMBOLS:
        s = s.replace(a, b)
    return s


@dataclass
class Table:
    """A table in a paper layout: header, optional spanning column groups, rows, rules.

    Attributes:
        caption: the table's caption (plain text; LaTeX escapes it).
        label: LaTeX label / HTML id, e.g. ``tab:mail``.
        header: one label per column.
        rows: body rows, each as long as ``header``.
        groups: spanning header groups ``(label, first_col, last_col)``, 0-based inclusive.
        align: LaTeX column spec, e.g. ``"lc ccc ccc ccc c"``.
        midrules: indices of body rows preceded by a rule.
        notes: printed under the table (LaTeX: as comments, so the paste stays clean).
    """

    caption: str
    label: str
    header: list[Fmt]
    rows: list[list[Fmt]]
    groups: list[tuple[str, int, int]] = field(default_factory=list)
    align: str = ""
    midrules: set[int] = field(default_factory=set)
    notes: list[str] = field(default_factory=list)
    caption_latex: str | None = None
    md_group_prefix: bool = False  # Markdown has one header row: name the group in each label

    def __post_init__(self) -> None:
        for i, r in enumerate(self.rows):
            if len(r) != len(self.header):
                raise ValueError(f"table {self.label!r}: row {i} has {len(r)} cells, "
                                 f"header has {len(self.header)}")

    # -- renderers ----------------------------------------------------------------------
    def to_markdown(self) -> str:
        out = [f"**{self.caption}**", ""]
        heads = [h.as_markdown() for h in self.header]
        if self.md_group_prefix:
            for label, a, b in self.groups:
                for i in range(a, b + 1):
                    heads[i] = f"{label}: {heads[i]}".replace("|", r"\|")
        out.append("| " + " | ".join(heads) + " |")
        al = self._align_chars()
        out.append("|" + "|".join(":--" if a == "l" else "--:" if a == "r" else ":-:"
                                  for a in al) + "|")
        for r in self.rows:
            out.append("| " + " | ".join(c.as_markdown() for c in r) + " |")
        out += [f"_{n}_" for n in self.notes]
        return "\n".join(out) + "\n"

    def to_latex(self, *, resize: bool = True, placement: str = "t") -> str:
        """booktabs LaTeX; ``resize`` scales a table wider than the text down to
        ``\textwidth`` and leaves a narrower one at its natural size (adjustbox's
        ``max width``: scale down only, never up to oversized type)."""
        n = len(self.header)
        lines = [r"% Generated by `mail report` (MAIL SDK); needs \usepackage{booktabs}"
                 + (r" and \usepackage{adjustbox} (max width)." if resize else "."),
                 rf"\begin{{table}}[{placement}]",
                 rf"\caption{{{self.caption_latex or latex_prose(self.caption)}}}",
                 rf"\label{{{self.label}}}", r"\centering\footnotesize",
                 r"\setlength{\tabcolsep}{3.2pt}"]
        if resize:
            lines.append(r"\begin{adjustbox}{max width=\textwidth}")
        lines += [rf"\begin{{tabular}}{{{self.align or 'l' + 'c' * (n - 1)}}}", r"\toprule"]
        if self.groups:
            cells, col = [], 0
            for label, a, b in sorted(self.groups, key=lambda g: g[1]):
                cells += [""] * (a - col)
                cells.append(rf"\multicolumn{{{b - a + 1}}}{{c}}{{{latex_prose(label)}}}")
                col = b + 1
            cells += [""] * (n - col)
            lines.append(" & ".join(cells) + r" \\")
            lines.append("".join(rf"\cmidrule(lr){{{a + 1}-{b + 1}}}" for _, a, b in self.groups))
        lines.append(" & ".join(h.as_latex() for h in self.header) + r" \\")
        lines.append(r"\midrule")
        for i, r in enumerate(self.rows):
            if i in self.midrules:
                lines.append(r"\midrule")
            lines.append(" & ".join(c.as_latex() for c in r) + r" \\")
        lines += [r"\bottomrule", r"\end{tabular}"]
        if resize:
            lines.append(r"\end{adjustbox}")
        lines += [f"% note: {latex_prose(n)}" for n in self.notes]
        lines.append(r"\end{table}")
        return "\n".join(lines) + "\n"

    def to_html(self) -> str:
        al = self._align_chars()
        css = {"l": "l", "r": "r", "c": "c"}
        out = [f'<table class="mail" id="{html.escape(self.label)}">',
               f"<caption>{html_prose(self.caption)}</caption>", "<thead>"]
        if self.groups:
            out.append("<tr>")
            col = 0
            for label, a, b in sorted(self.groups, key=lambda g: g[1]):
                out += ["<th></th>"] * (a - col)
                out.append(f'<th class="group" colspan="{b - a + 1}">{html.escape(label)}</th>')
                col = b + 1
            out += ["<th></th>"] * (len(self.header) - col)
            out.append("</tr>")
        out.append("<tr>" + "".join(f'<th class="{css[a]}">{h.as_html()}</th>'
                                    for h, a in zip(self.header, al)) + "</tr>")
        out += ["</thead>", "<tbody>"]
        for i, r in enumerate(self.rows):
            cls = ' class="midrule"' if i in self.midrules else ""
            out.append(f"<tr{cls}>" + "".join(f'<td class="{css[a]}">{c.as_html()}</td>'
                                              for c, a in zip(r, al)) + "</tr>")
        out += ["</tbody>", "</table>"]
        out += [f'<p class="note">{html_prose(n)}</p>' for n in self.notes]
        return "\n".join(out) + "\n"

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow([h.plain() for h in self.header])
        for r in self.rows:
            w.writerow([c.plain() for c in r])
        return buf.getvalue()

    def render(self, fmt: str) -> str:
        """``fmt`` ∈ md, html, latex, csv."""
        try:
            return {"md": self.to_markdown, "html": self.to_html, "latex": self.to_latex,
                    "csv": self.to_csv}[fmt]()
        except KeyError:
            raise ValueError(f"unknown table format {fmt!r}; formats: md, html, latex, csv") \
                from None

    def _align_chars(self) -> list[str]:
        chars = [c for c in self.align if c in "lcr"]
        if len(chars) != len(self.header):
            chars = ["l"] + ["c"] * (len(self.header) - 1)
        return chars


# -- header pieces ------------------------------------------------------------------------

def _h(plain: str, latex: str | None = None, html_: str | None = None) -> Fmt:
    return text(plain, latex=latex, html=html_)


H_HEAD = _h("H", "$H$", "<i>H</i>")
S_HEAD = _h("S_MAIL", r"$S_{\mathrm{MAIL}}$", "S<sub>MAIL</sub>")
D_HEAD = _h("Δ", r"$\Delta$", "&Delta;")
CELL_HEADS = [_h(c) for c in CELL_NAMES]
GRID_ALIGN = "ccc ccc ccc"


def _grid_groups(first: int) -> list[tuple[str, int, int]]:
    return [(label, first + 3 * i, first + 3 * i + 2) for i, (label, _) in enumerate(GROUPS)]


def _arm(name: str) -> Fmt:
    return text(name)


def _partial(tasks: Sequence[TaskScore], column: str) -> bool:
    """Some task's ``column`` ("H", a cell, or "S" for S_j) comes from an incomplete run."""
    return any(not (t.complete if column == "S" else t.column_complete(column)) for t in tasks)


def _value(x: float | None, tasks: Sequence[TaskScore], column: str, *, decimals: int = 3,
           bold: bool = False) -> Fmt:
    """A mean over ``tasks`` of one column, marked "*" when any of them is incomplete; None
    prints n/a when no task had a healthy success (a cell), else err (nothing measured)."""
    unmeasured = x is None and (column in ("H", "S") or any(t.n_healthy for t in tasks))
    return num(x, decimals, bold=bold, incomplete=_partial(tasks, column), unmeasured=unmeasured)


def _grid(s: ArmScore, tasks: Sequence[TaskScore] | None = None,
          values: tuple | None = None) -> list[Fmt]:
    """H, W30 … B60 and S (bold) of an arm, or of ``tasks`` (a category) with ``values``."""
    ts = list(s.tasks.values()) if tasks is None else list(tasks)
    H, M, S = values or (s.H, s.M, s.s_mail)
    return ([_value(H, ts, "H")] + [_value(M[c], ts, c) for c in CELL_NAMES]
            + [_value(S, ts, "S", bold=True)])


def _notes(scores: Sequence[ArmScore]) -> list[str]:
    notes = []
    for s in scores:
        if not s.complete:
            n_err = sum(t.n_errored for t in s.tasks.values())
            unscored = s.unscored_tasks
            notes.append(
                f"{s.arm}: INCOMPLETE run ({s.n_missing} rollouts missing, {n_err} errored; "
                f"tasks {', '.join(s.incomplete_tasks)}): numbers marked {INCOMPLETE} come from "
                f"it and are not final"
                + (f"; S_MAIL averages the {len(s.tasks) - len(unscored)} of {len(s.tasks)} "
                   f"tasks that have an S_j ({UNMEASURED}: every rollout of {', '.join(unscored)} "
                   f"in some column errored)" if unscored else "")
                + (", lower bounds where rollouts are missing" if s.n_missing else "") + ".")
        if s.excluded:
            notes.append(f"{s.arm}: {len(s.excluded)} rollout(s) excluded (errored or failed "
                         f"the audit); see the excluded table.")
        if s.privileged:
            notes.append(f"{s.arm}: uses privileged simulator state (scripted expert); "
                         f"a reference, not a policy result.")
    return notes


def _check_arms(scores: Sequence[ArmScore], what: str) -> None:
    if not scores:
        raise ValueError(f"{what}: no arms to tabulate")


# -- builders -----------------------------------------------------------------------------

def main_table(scores: Sequence[ArmScore], *, caption: str | None = None,
               label: str = "tab:mail") -> Table:
    """Table 6: healthy success H, M_c per cell and S_MAIL (bold), one row per arm."""
    _check_arms(scores, "main table")
    n_tasks = len(scores[0].tasks)
    rows = [[_arm(s.arm)] + _grid(s) for s in scores]
    return Table(
        caption=caption or (f"Main results. Healthy success H, conditional scores M_c under "
                            f"wrist (W), third-person (T) and all-vision (B) interruption at "
                            f"the 30/45/60% onsets, and S_MAIL (eq. 2), averaged over the "
                            f"{n_tasks} tasks."),
        label=label,
        header=[_h("Policy"), H_HEAD] + CELL_HEADS + [S_HEAD], rows=rows,
        groups=_grid_groups(2), align=f"lc {GRID_ALIGN} c", notes=_notes(scores))


def ladder_table(scores: Sequence[ArmScore], *, caption: str | None = None,
                 label: str = "tab:mail-ladder") -> Table:
    """Table 7: arms in ladder order; Δ is the printed S_MAIL minus the printed row above."""
    _check_arms(scores, "ladder table")
    rows = []
    for i, s in enumerate(scores):
        prev = scores[i - 1].s_mail if i else None
        d = (blank() if prev is None or s.s_mail is None
             else signed(shown_delta(s.s_mail, prev)))
        rows.append([_arm(s.arm)] + _grid(s) + [d])
    return Table(
        caption=caption or "Ablation ladder. Δ is S_MAIL minus the row above.",
        label=label, header=[_h("Arm"), H_HEAD] + CELL_HEADS + [S_HEAD, D_HEAD], rows=rows,
        groups=_grid_groups(2), align=f"lc {GRID_ALIGN} cc", notes=_notes(scores))


_PAPER_CATEGORIES = ("pick & place", "small appliances", "fixtures & navigation")


def _norm_cat(c: str) -> str:
    c = c.lower().replace("_", " ").replace("-", " ").replace(" and ", " & ")
    return re.sub(r"\s+", " ", c).strip()


def ordered_categories(scores: Sequence[ArmScore]) -> list[str]:
    """Categories in the paper's order (Appendix C) when they are RoboCasa365's, else as found."""
    found = list(dict.fromkeys(c for s in scores for c in s.categories))
    rank = {c: _PAPER_CATEGORIES.index(_norm_cat(c)) for c in found
            if _norm_cat(c) in _PAPER_CATEGORIES}
    return sorted(found, key=lambda c: (rank.get(c, len(_PAPER_CATEGORIES)), found.index(c)))


def category_table(scores: Sequence[ArmScore], *, base: str | Mapping[str, str] | None = None,
                   caption: str | None = None, label: str = "tab:mail-grid-categories") -> Table:
    """Table 2: per arm and task category, Healthy, W30 … B60, AVG and Δ vs a base arm.

    Category values are means over the category's tasks (n/a counted as 0, as in S_MAIL);
    AVG is the mean S_j; Δ is the printed AVG minus the base's printed AVG (as in the paper).
    Bold marks the best arm per category and column.

    Args:
        base: one base arm for every row, or ``arm → its base`` (e.g. each backbone's MINT
            arm against that backbone, as in the paper); base rows show "-".
    """
    _check_arms(scores, "category table")
    by_arm = {s.arm: s for s in scores}
    bases = ({} if base is None else dict(base) if isinstance(base, Mapping)
             else {s.arm: base for s in scores if s.arm != base})
    for b in set(bases.values()) | set(bases):
        if b not in by_arm:
            raise ValueError(f"base arm {b!r} is not among the arms {', '.join(by_arm)}")
    cats = ordered_categories(scores)

    def values(s: ArmScore, cat: str) -> list[float | None]:
        c = s.categories.get(cat)
        return [None] * 11 if c is None else [c.H] + [c.M[k] for k in CELL_NAMES] + [c.S]

    best = {}
    for cat in cats:
        cols = list(zip(*(values(s, cat) for s in scores)))
        best[cat] = [max((v for v in col if v is not None), default=None) for col in cols]
    rows, midrules = [], set()
    for i, s in enumerate(scores):
        if i:
            midrules.add(len(rows))
        for j, cat in enumerate(cats):
            v = values(s, cat)
            c = s.categories.get(cat)
            cells = _grid(s, [s.tasks[t] for t in (c.tasks if c else ())],
                          (v[0], dict(zip(CELL_NAMES, v[1:10])), v[10]))
            cells = [dataclasses.replace(f, bold=len(scores) > 1 and x is not None
                                         and shown(x) == shown(best[cat][k]))
                     for k, (f, x) in enumerate(zip(cells, v))]
            if s.arm in bases:
                b = by_arm[bases[s.arm]].categories.get(cat)
                delta = (signed(shown_delta(v[-1], b.S))
                         if b is not None and v[-1] is not None and b.S is not None else blank())
            elif s.arm in bases.values():
                delta = Fmt("dash")
            else:
                delta = blank()
            rows.append([_arm(s.arm) if j == 0 else blank(), text(cat)] + cells + [delta])
    dtext = (f" and Δ its improvement over {base}" if isinstance(base, str)
             else " and Δ its improvement over the arm's base" if bases else "")
    return Table(
        caption=caption or (f"MAIL-Bench results by task category. Healthy: success with all "
                            f"cameras; W/T/B: scores under wrist, third-person and all-vision "
                            f"interruption at 30/45/60% of completion time; AVG is the "
                            f"category's MAIL-Bench score{dtext}. Bold marks the best arm per "
                            f"category and column."),
        label=label,
        header=[_h("Method"), _h("Tasks"), _h("Healthy")] + CELL_HEADS
        + [_h("AVG"), D_HEAD],
        rows=rows, groups=_grid_groups(3), align=f"llc {GRID_ALIGN} cc", midrules=midrules,
        notes=_notes(scores))


def ci_table(boot: BootstrapResult, pairs: Sequence[tuple[str, str]], *,
             arms: Sequence[str] | None = None, caption: str | None = None,
             label: str = "tab:mail-ci", incomplete: Sequence[str] = ()) -> Table:
    """Table 8 (top): S_MAIL with its 95% interval per arm, beside paired differences.

    ``incomplete``: arms of an incomplete run; their S_MAIL and differences are marked "*".
    """
    arms = list(arms or boot.arms)
    pct = f"{round(boot.level * 100):d}%"
    left = []
    for a in arms:
        iv = boot.interval(a)
        left.append([_arm(a), num(iv.estimate, incomplete=a in incomplete),
                     interval(iv.low, iv.high)])
    right = []
    for a, b in pairs:
        iv = boot.difference(a, b)
        d = signed(iv.estimate)
        right.append([text(f"{a} − {b}", latex=f"{latex_escape(a)} $-$ {latex_escape(b)}"),
                      dataclasses.replace(d, incomplete=a in incomplete or b in incomplete),
                      interval(iv.low, iv.high, signed=True)])
    n = max(len(left), len(right))
    rows = [(left[i] if i < len(left) else [blank()] * 3)
            + (right[i] if i < len(right) else [blank()] * 3) for i in range(n)]
    return Table(
        caption=caption or (f"Bootstrap {pct} intervals. Scenes are resampled within each task "
                            f"({boot.n_resamples:,} resamples, seed {boot.seed}), and differences "
                            f"between arms are paired on the same resampled scenes."),
        label=label,
        header=[_h("Arm"), S_HEAD, _h(f"{pct} interval", latex=f"{pct[:-1]}\\% interval"),
                _h("Paired difference"), _h("ΔS_MAIL", r"$\Delta S_{\mathrm{MAIL}}$",
                                             "&Delta;S<sub>MAIL</sub>"),
                _h(f"{pct} interval", latex=f"{pct[:-1]}\\% interval")],
        rows=rows, align="lcc lcc")


def condition_ci_table(boot: BootstrapResult, pairs: Sequence[tuple[str, str]], *,
                       caption: str | None = None, label: str = "tab:mail-ci-conditions") -> Table:
    """Table 8 (bottom): per-cell paired differences ΔM_c with intervals, one column pair per
    comparison."""
    if not pairs:
        raise ValueError("condition CI table: give at least one (arm, base) pair")
    pct = f"{round(boot.level * 100):d}%"
    diffs = [boot.condition_differences(a, b) for a, b in pairs]
    rows = [[text(c)] + [x for d in diffs for x in (signed(d[c].estimate),
                                                   interval(d[c].low, d[c].high, signed=True))]
            for c in CELL_NAMES]
    header = [_h("Condition")]
    for _ in pairs:
        header += [_h("ΔM_c", r"$\Delta M_c$", "&Delta;M<sub>c</sub>"),
                   _h(f"{pct} interval", latex=f"{pct[:-1]}\\% interval")]
    groups = [(f"{a} − {b}", 1 + 2 * i, 2 + 2 * i) for i, (a, b) in enumerate(pairs)]
    return Table(
        caption=caption or (f"Per-condition paired differences ΔM_c with bootstrap {pct} "
                            f"intervals ({boot.n_resamples:,} resamples)."),
        label=label, header=header, rows=rows, groups=groups,
        align="l" + " cc" * len(pairs), md_group_prefix=True)


def task_table(score: ArmScore, *, caption: str | None = None, label: str | None = None,
               decimals: int = 2) -> Table:
    """Tables 9–12: per task N^H_j, M_{c,j} (n/a without healthy success), S_j; a mean row.

    A dagger marks a ratio whose denominator lost excluded (errored / audit-failed) rollouts.
    """
    ns = {t.n_scenes for t in score.tasks.values()}
    uniform = len(ns) == 1
    rows = []
    for t in score.tasks.values():
        nh = str(t.n_healthy) if uniform else f"{t.n_healthy}/{t.n_scenes}"
        nh += INCOMPLETE if not t.column_complete("H") else ""
        blind = t.H is None  # every healthy rollout errored: no cell can be known either
        cells = [num(t.M[c], decimals, mark=t.n_healthy > 0 and 0 < t.n_scored[c] < t.n_healthy,
                     incomplete=not t.column_complete(c),
                     unmeasured=blind or c in t.unmeasured) for c in CELL_NAMES]
        rows.append([text(t.task), text(nh)] + cells
                    + [num(t.S, incomplete=not t.complete, unmeasured=t.S is None)])
    total = str(score.n_healthy) if uniform else f"{score.n_healthy}/{score.n_scenes}"
    total += INCOMPLETE if _partial(list(score.tasks.values()), "H") else ""
    rows.append([text(f"Mean over {len(score.tasks)} tasks"), text(total)] + _grid(score)[1:])
    of = f"out of n_j = {ns.pop()} scenes" if uniform else "out of n_j scenes"
    notes = _notes([score])
    if any(r[2 + k].mark for r in rows for k in range(9)):
        notes.append(f"{DAGGER} the cell's denominator excludes errored or audit-failed "
                     f"rollouts of healthy-solved scenes.")
    return Table(
        caption=caption or (f"Per-task, per-condition results for {score.arm}. N^H_j is the "
                            f"number of healthy successes {of}; n/a marks a task without "
                            f"healthy success, which contributes zero to S_j."),
        label=label or f"tab:mail-cond-{re.sub(r'[^A-Za-z0-9]+', '-', score.arm).strip('-')}",
        header=[_h("Task"), _h("N^H_j", "$N^H_j$", "<i>N</i><sup>H</sup><sub>j</sub>")]
        + CELL_HEADS + [_h("S_j", "$S_j$", "<i>S</i><sub>j</sub>")],
        rows=rows, align=f"lc {GRID_ALIGN} c", midrules={len(rows) - 1}, notes=notes)


def excluded_table(scores: Sequence[ArmScore], *, label: str = "tab:mail-excluded") -> Table:
    """Every excluded rollout: arm, task, scene, cell, seed, status and the reason."""
    rows = [[text(e.arm), text(e.task), text(str(e.scene)), text(e.column), text(str(e.seed)),
             text(e.status), text(e.reason)] for s in scores for e in s.excluded]
    return Table(
        caption="Excluded rollouts (errored or failed the pre-onset audit): left out of their "
                "denominators, never counted as task failures.",
        label=label, header=[_h(h) for h in ("Arm", "Task", "Scene", "Cell", "Seed", "Status",
                                              "Reason")],
        rows=rows, align="lllllll")


def coverage_table(scores: Sequence[ArmScore], *, label: str = "tab:mail-coverage") -> Table:
    """Per arm: scenes, healthy successes, rollouts missing and excluded, completeness."""
    rows = []
    for s in scores:
        n_err = sum(t.n_errored for t in s.tasks.values())
        rows.append([text(s.arm), text(str(s.n_scenes)), text(str(s.n_healthy)),
                     text(str(s.n_missing)), text(str(len(s.excluded))), text(str(n_err)),
                     text(", ".join(s.incomplete_tasks) or "-"),
                     text("yes" if s.complete else "no")])
    return Table(
        caption="Coverage. Missing rollouts keep their scene in the denominators (an "
                "incomplete run is not rescored on fewer scenes); excluded ones leave it. A run "
                "is complete when no rollout is missing or errored and every S_j has a value.",
        label=label, header=[_h(h) for h in ("Arm", "Scenes", "Healthy successes", "Missing",
                                              "Excluded", "Errored", "Incomplete tasks",
                                              "Complete")],
        rows=rows, align="lrrrrrll")


def diagnostic_table(aux: Sequence[tuple[str, object]], arms: Sequence[str] | None = None, *,
                     label: str = "tab:mail-diagnostic") -> Table | None:
    """Rollouts that are not part of any score, by arm and schedule: auxiliary fault operators
    (App. A) and smoke-test rollouts (``mail run --smoke-t-healthy``: cells of scenes without a
    healthy success, onsets from an assumed T_healthy). ``aux``: ``ResultsStore.aux_rollouts()``.
    Returns None when there are none."""
    from ..bench.protocol import parse_smoke

    acc: dict[tuple[str, str, str], collections.Counter] = {}
    for fault, r in aux:
        if arms and r.arm not in arms:
            continue
        smoke = parse_smoke(fault)
        kind = f"SMOKE (T_healthy := {smoke[0]})" if smoke else "auxiliary"
        c = acc.setdefault((r.arm, kind, smoke[1] if smoke else fault), collections.Counter())
        c["n"] += 1
        c["success"] += r.status == "ok" and r.success
        c[r.status] += 1
    if not acc:
        return None
    first = {k[0]: i for i, k in reversed(list(enumerate(acc)))}
    cells = {c: i for i, c in enumerate(CELL_NAMES)}  # the paper's column order, then schedules
    keys = sorted(acc, key=lambda k: (first[k[0]], k[1], cells.get(k[2], len(cells)), k[2]))
    rows = [[text(k) for k in key] + [text(str(acc[key][c]))
                                      for c in ("n", "success", "errored", "audit_failed")]
            for key in keys]
    return Table(
        caption="Diagnostic rollouts, NOT part of any score: auxiliary fault operators, and "
                "smoke-test rollouts of scenes whose healthy rollout failed (eq. 2 scores cells "
                "on healthy-solved scenes only; their onsets come from an assumed T_healthy).",
        label=label, header=[_h(h) for h in ("Arm", "Kind", "Cell / schedule", "Rollouts",
                                              "Solved", "Errored", "Audit failed")],
        rows=rows, align="lllrrrr")


def route_table(records: Sequence, arms: Sequence[str] | None = None, *,
                label: str = "tab:mail-routes") -> Table | None:
    """Route accounting per arm and cell over the counted (``ok``) fault rollouts (App. F).

    Per (rollout, lost role) the engine records how many queries from q_f on were served by
    the route's prediction or left missing, where and why the route was withdrawn (eq. 9),
    the world-model generations and the predictor's time. Returns None when no rollout of
    ``arms`` ran a route.
    """
    from ..types import CELLS

    acc: dict[tuple[str, str], dict] = {}
    for r in records:
        # Only roles that had a route: a role left missing by design is not accounted here.
        routes = [st for st in ((r.stats or {}).get("routes") or {}).values() if st["route"]]
        if r.status != "ok" or r.cell is None or not routes or (arms and r.arm not in arms):
            continue
        a = acc.setdefault((r.arm, r.cell.name), {
            "n": 0, "routes": set(), "served": 0, "queries": 0, "roles": 0, "withdrawn": 0,
            "failed": collections.Counter(), "gens": 0, "pred_s": 0.0, "policy_s": 0.0,
            "policy_q": 0})
        a["n"] += 1
        a["policy_s"] += float(r.stats.get("policy_s", 0.0))
        a["policy_q"] += int(r.stats.get("queries", 0))
        for st in routes:
            a["routes"].add(st["route"])
            a["served"] += st["predicted_queries"]
            a["queries"] += st["predicted_queries"] + st["missing_queries"]
            a["roles"] += 1
            a["withdrawn"] += st["withdrawn_query"] is not None
            a["failed"].update(st["failed"])
            a["gens"] += st["generations"]
            a["pred_s"] += st["predictor_s"]
    if not acc:
        return None
    order = list(arms) if arms else sorted({k[0] for k in acc})
    rows, rules, cells = [], set(), [c.name for c in CELLS]
    for arm in order:
        keys = [(arm, c) for c in cells if (arm, c) in acc]
        if rows and keys:
            rules.add(len(rows))
        for i, key in enumerate(keys):
            a = acc[key]
            check = ", ".join(f"{k} ({v})" for k, v in a["failed"].most_common(2)) or "-"
            rows.append([
                text(arm if i == 0 else ""), text(key[1]), text(str(a["n"])),
                text(" + ".join(sorted(a["routes"]))),
                num(a["served"] / a["queries"] if a["queries"] else None),
                num(a["withdrawn"] / a["roles"]), text(check),
                num(a["gens"] / a["n"], 2), num(a["pred_s"] / a["n"], 3),
                num(1000 * a["pred_s"] / a["served"] if a["served"] else None, 1),
                num(1000 * a["policy_s"] / a["policy_q"] if a["policy_q"] else None, 1)])
    return Table(
        caption="Route accounting. Per arm and cell over the counted fault rollouts: the share "
                "of post-onset queries whose lost view was served by a prediction, the share "
                "of routes withdrawn (eq. 9) and the checks that failed, world-model "
                "generations and predictor seconds per rollout, predictor ms per served "
                "query, and policy ms per query for comparison.",
        label=label,
        header=[_h(h) for h in ("Arm", "Cell", "Rollouts", "Routes", "Served", "Withdrawn",
                                "Failed checks", "Generations", "Predictor s",
                                "ms / served query", "Policy ms / query")],
        rows=rows, align="llrlccl cccc".replace(" ", ""), midrules=rules)
