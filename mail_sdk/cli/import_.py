"""``mail import FILE --store STORE``: per-rollout outcomes produced elsewhere into a results
store that ``mail report`` reads.

FILE is CSV, JSONL or Parquet, one row per rollout (the columns of ``mail report --format
csv``; see ``mail_sdk.scoring.export``). Every row is validated before anything is written, and
importing the same file twice changes nothing (the store's keys are idempotent).
"""

from __future__ import annotations

import sys
from pathlib import Path


def add_parser(sub) -> None:
    p = sub.add_parser("import", help="import per-rollout outcomes (CSV/JSONL/Parquet) into a "
                                      "results store",
                       description=__doc__.split("\n\n", 1)[1] if __doc__ else None)
    p.add_argument("file", metavar="FILE", help="outcomes file: .csv, .jsonl or .parquet")
    p.add_argument("--store", required=True, help="results store to write (created if absent)")
    p.add_argument("--suite", default="external",
                   help="suite name recorded in the store (default: %(default)s; a store holds "
                        "one suite)")
    p.add_argument("--suite-info", metavar="YAML",
                   help="task → {n_scenes, category, horizon}, for files without those columns")
    p.set_defaults(func=run)


def _suite_info(path: str | None) -> dict | None:
    if path is None:
        return None
    import yaml

    try:
        data = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as e:
        raise SystemExit(f"mail import: cannot read --suite-info {path!r}: {e}") from None
    if not isinstance(data, dict) or not all(isinstance(v, dict) and "n_scenes" in v
                                             for v in data.values()):
        raise SystemExit(f"mail import: --suite-info {path!r} must map each task to "
                         "{n_scenes: N, category: C, horizon: T}")
    return data


def run(args) -> int:
    from ..arms import parse_arms
    from ..bench.store import ResultsStore, StoreError
    from ..scoring.export import ResultsFileError, read_rollouts

    try:
        rows, info = read_rollouts(args.file, _suite_info(args.suite_info))
    except ResultsFileError as e:
        raise SystemExit(f"mail import: {e}") from None
    names = list(dict.fromkeys(r.arm for _, r in rows))
    arms = parse_arms([{"name": n, "policy": {"name": "imported"},
                        "description": f"imported from {args.file}"} for n in names])
    written = 0
    try:
        with ResultsStore(args.store) as store:
            run_id = store.begin_run(
                suite=args.suite, suite_info=info, scene_hashes={}, arms=arms,
                config={"imported": str(args.file)}, plugins={}, git_revision=None,
                command=" ".join(["mail", "import", *sys.argv[2:]]))
            for fault, rec in rows:
                written += store.write(rec, fault=fault, run_id=run_id)
            privileged = sorted({r.arm for _, r in rows if r.privileged})
            if privileged:
                store.mark_privileged(run_id, privileged)
            store.end_run(run_id, {"imported": written, "rows": len(rows)})
    except StoreError as e:
        raise SystemExit(f"mail import: {e}") from None
    kept = len(rows) - written
    print(f"imported {written} rollouts of {len(names)} arm(s) and {len(info)} task(s) into "
          f"{args.store}" + (f" ({kept} already there, kept as stored)" if kept else ""),
          file=sys.stderr)
    print(f"next: mail report {args.store}", file=sys.stderr)
    return 0
