"""``mail report STORE [STORE …] [--arms …] [--base ARM] [--format md|html|latex|csv|parquet]``.

Scores a results store (eq. 2), bootstraps intervals (Table 8) and prints the paper's tables.
Several stores (one per suite, e.g. ``embedded`` and ``embedded-long``) are scored as one suite.
``csv`` / ``parquet`` export the raw rollouts instead, in a form ``mail import`` reads back.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

FORMATS = ("md", "html", "latex", "csv", "parquet")


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="score a results store and print the paper's tables")
    p.add_argument("store", nargs="+",
                   help="results store (SQLite file written by `mail run`); several stores "
                        "with different tasks are pooled into one suite")
    p.add_argument("--arms", nargs="+", metavar="ARM",
                   help="arms to report, in this order (default: all in the store)")
    p.add_argument("--base", metavar="ARM",
                   help="arm the category Δ and the paired differences are taken against")
    p.add_argument("--format", choices=FORMATS, default="md",
                   help="md (terminal, default), html (self-contained report), latex "
                        "(booktabs), csv / parquet (raw rollouts)")
    p.add_argument("-o", "--output", metavar="PATH",
                   help="write here instead of stdout (required for parquet; html defaults "
                        "to STORE's name with .html)")
    p.add_argument("--ladder", action="store_true",
                   help="add the ablation ladder table (Δ to the row above, --arms order)")
    p.add_argument("--pair", action="append", default=None, metavar="ARM:BASE",
                   help="paired comparison ARM − BASE for the interval tables (repeatable)")
    p.add_argument("--resamples", type=int, default=10_000,
                   help="bootstrap resamples (default 10000; 0 skips the intervals)")
    p.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    p.add_argument("--run-seed", type=int, default=None,
                   help="score only the rollouts of the run with this seed (`mail run --seed`), "
                        "when the store holds several")
    p.add_argument("--no-tasks", action="store_true", help="leave out the per-task tables")
    p.add_argument("--no-figures", action="store_true", help="html: leave out the figures")
    p.add_argument("--figures", metavar="DIR",
                   help="also write Fig. 1b and Fig. 4 as PNG files into DIR "
                        "(PREFIX-scenes-solved.png, PREFIX-score-vs-onset.png)")
    p.add_argument("--figure-prefix", default="mail", metavar="PREFIX",
                   help="file-name prefix of --figures (default: %(default)s)")
    p.set_defaults(func=run)


def open_store(path: str):
    """Open an existing results store; a clear error if it is absent or the bench is missing."""
    if not Path(path).is_file():
        raise SystemExit(f"mail: no results store at {path!r} (write one with `mail run`)")
    try:
        from ..bench.store import ResultsStore, StoreError
    except ImportError as e:
        raise SystemExit(f"mail: cannot open {path!r}: the results store "
                         f"(mail_sdk.bench.store) is unavailable: {e}") from None
    try:
        return ResultsStore(path, readonly=True)  # a report never writes (a run may be live)
    except StoreError as e:  # a damaged, foreign or unreadable file: it says which and why
        raise SystemExit(f"mail report: {e}") from None


def figure_cache(store: str) -> Path:
    """Where the figures of a store's reports are kept (drawn once per content)."""
    return Path(store).with_suffix(".figure-cache")


def _pairs(specs: list[str] | None) -> list[tuple[str, str]] | None:
    if not specs:
        return None
    out = []
    for s in specs:
        arm, sep, base = s.partition(":")
        if not sep or not arm or not base:
            raise SystemExit(f"mail report: --pair {s!r} must be ARM:BASE")
        out.append((arm, base))
    return out


def _run_order(store, records) -> list[str]:
    """Arms in the order the arms files declared them (ladders read top-down), then the rest."""
    declared = [d.get("name") for r in (store.runs() if hasattr(store, "runs") else [])
                for d in r.get("arms") or []]
    found = sorted({r.arm for r in records})
    return [a for a in dict.fromkeys(declared) if a in found] + \
        [a for a in found if a not in declared]


def _emit(text: str, output: str | None) -> None:
    if output:
        Path(output).write_text(text, encoding="utf-8")
        print(f"wrote {output}", file=sys.stderr)
    else:
        sys.stdout.write(text)


def run(args) -> int:
    from ..scoring import collect_outcomes, paired_bootstrap, score
    from ..scoring.export import rollouts_csv, write_parquet
    from ..scoring.report import build_tables, html_report, render_tables

    if args.resamples < 0:
        raise SystemExit(f"mail report: --resamples must be ≥ 0 (0 skips the intervals), got "
                         f"{args.resamples}")
    stores = [open_store(p) for p in args.store]
    if len(stores) > 1:
        from ..bench.store import PooledStores, StoreError

        try:
            store = PooledStores(stores)
        except StoreError as e:
            raise SystemExit(f"mail report: {e}") from None
    else:
        store = stores[0]
    args.store = args.store[0]   # names the html page and the figure cache
    records = store.rollouts()  # all arms: an unknown --arms name is reported against them
    aux = store.aux_rollouts()  # auxiliary and smoke rollouts: shown apart, never scored
    if args.run_seed is not None:
        from ..bench.engine import policy_seed

        def of_run(r) -> bool:
            return r.seed == policy_seed(args.run_seed, r.task, r.scene)

        records = [r for r in records if of_run(r)]
        aux = [(f, r) for f, r in aux if of_run(r)]
    if args.format in ("csv", "parquet"):
        if args.arms:
            known = {r.arm for r in records}
            unknown = [a for a in args.arms if a not in known]
            if unknown:
                raise SystemExit(f"mail report: arm(s) {', '.join(map(repr, unknown))} have no "
                                 f"rollouts; arms found: {', '.join(sorted(known)) or '(none)'}")
        # In report order, scored rollouts then the rest, with the suite's n_j: `mail import`
        # of this file reproduces the report.
        order = {a: i for i, a in enumerate(args.arms or _run_order(store, records))}
        rows = sorted([("", r) for r in records] + aux, key=lambda p: order.get(p[1].arm, 1e9))
        rows = [p for p in rows if p[1].arm in order]
        if args.format == "parquet":
            if not args.output:
                raise SystemExit("mail report: --format parquet needs -o PATH")
            n = write_parquet(rows, args.output, store.suite_info())
            print(f"wrote {n} rollouts to {args.output}", file=sys.stderr)
        else:
            _emit(rollouts_csv(rows, suite_info=store.suite_info()), args.output)
        return 0
    arms = args.arms or _run_order(store, records)
    try:
        outcomes = collect_outcomes(records, store.suite_info(), arms=arms)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # coverage is reported below and in the tables
            scores = score(outcomes)
        pairs = _pairs(args.pair)
        arms = list(outcomes.arms)
        for a, b in pairs or []:
            for x in (a, b):
                if x not in arms:
                    raise ValueError(f"--pair names arm {x!r}, which is not reported; arms: "
                                     f"{', '.join(arms)}")
        boot = (paired_bootstrap(outcomes, n_resamples=args.resamples, seed=args.seed)
                if args.resamples > 0 else None)
        tables = build_tables(scores, boot, base=args.base, ladder=args.ladder, pairs=pairs,
                              per_task=not args.no_tasks, records=records,
                              aux=aux)
    except ValueError as e:
        raise SystemExit(f"mail report: {e}") from None
    for s in scores.values():
        for w in s.warnings:
            print(f"warning: {w}", file=sys.stderr)
    from ..scoring.report import FigureCache, summary_figures

    cache = FigureCache(figure_cache(args.store))
    if args.figures:
        Path(args.figures).mkdir(parents=True, exist_ok=True)
        for stem, (png, _) in summary_figures(list(scores.values()), cache).items():
            path = Path(args.figures) / f"{args.figure_prefix}-{stem}.png"
            path.write_bytes(png)
            print(f"wrote {path}", file=sys.stderr)
    if args.format == "html":
        out = args.output or str(Path(args.store).with_suffix(".html"))
        runs = store.runs() if hasattr(store, "runs") else []
        page = html_report(scores, tables, title="MAIL-Bench report",
                           subtitle=f"{args.store} — arms: {', '.join(arms)}",
                           figures=not args.no_figures, runs=runs, cache=cache)
        _emit(page, out)
        return 0
    _emit(render_tables(tables, args.format), args.output)
    return 0
