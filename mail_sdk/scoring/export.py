"""Per-rollout outcomes as CSV, JSONL or Parquet: written by ``mail report --format csv|parquet``
and read back by ``mail import``, so results produced elsewhere can be scored and reported.

One row per rollout, every RolloutRecord field, plus the store's ``fault`` key (empty for the
healthy rollout and the nine scored cells; an auxiliary schedule or a ``smoke@T…`` key for
rollouts that are never scored) and the suite's ``n_scenes`` / ``category`` / ``horizon`` of
the row's task, so a file carries everything eq. 2 needs. ``stats`` (route statistics,
timings) is a nested dict, written as one JSON column so the tables stay flat and lose nothing.

Columns ``read_rollouts`` requires: ``arm``, ``task``, ``scene``, ``success`` and either
``cell`` ("H", "W30", …) or ``condition`` + ``onset``; the rest have defaults (seed 0, status
ok, …). ``n_scenes`` (and ``category``, ``horizon``) per task come from the file or from a
suite-info mapping.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any, Iterable, Mapping

from ..records import RolloutRecord
from ..types import Cell, Condition

__all__ = ["COLUMNS", "SUITE_COLUMNS", "ResultsFileError", "rollout_rows", "rollouts_csv",
           "write_parquet", "read_rollouts"]

COLUMNS = ("arm", "task", "scene", "condition", "onset", "cell", "seed", "status", "success",
           "steps", "t_healthy", "t_f", "error", "audit_divergence", "wall_s", "privileged",
           "fault", "n_scenes", "category", "horizon", "stats_json")
SUITE_COLUMNS = ("n_scenes", "category", "horizon")

Row = RolloutRecord | tuple[str, RolloutRecord]


class ResultsFileError(ValueError):
    """A results file cannot be read; the message names the file, the row and the field."""


def _pair(r: Row) -> tuple[str, RolloutRecord]:
    return r if isinstance(r, tuple) else ("", r)


def rollout_rows(records: Iterable[Row], suite_info: Mapping[str, Mapping] | None = None
                 ) -> list[dict]:
    """Flat dicts with ``COLUMNS`` as keys, in the order given.

    Args:
        records: rollouts, or ``(fault, rollout)`` pairs (``ResultsStore.aux_rollouts()``).
        suite_info: ``task → {"n_scenes", "category", "horizon"}`` (``suite_info()``).
    """
    info = suite_info or {}
    rows = []
    for fault, r in map(_pair, records):
        d = r.model_dump(mode="json")
        stats = d.pop("stats")
        cell = r.cell
        t = info.get(r.task, {})
        d.update(cell="H" if cell is None else cell.name, fault=fault,
                 stats_json=json.dumps(stats, sort_keys=True, default=str),
                 **{k: t.get(k) for k in SUITE_COLUMNS})
        rows.append({k: d[k] for k in COLUMNS})
    return rows


def rollouts_csv(records: Iterable[Row], path: str | Path | None = None,
                 suite_info: Mapping[str, Mapping] | None = None) -> str:
    """CSV text of the rollouts (written to ``path`` too when given)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rollout_rows(records, suite_info))
    text = buf.getvalue()
    if path is not None:
        Path(path).write_text(text, encoding="utf-8")
    return text


def _schema():
    import pyarrow as pa

    return pa.schema([
        ("arm", pa.string()), ("task", pa.string()), ("scene", pa.int64()),
        ("condition", pa.string()), ("onset", pa.float64()), ("cell", pa.string()),
        ("seed", pa.int64()), ("status", pa.string()), ("success", pa.bool_()),
        ("steps", pa.int64()), ("t_healthy", pa.int64()), ("t_f", pa.int64()),
        ("error", pa.string()), ("audit_divergence", pa.int64()), ("wall_s", pa.float64()),
        ("privileged", pa.bool_()), ("fault", pa.string()), ("n_scenes", pa.int64()),
        ("category", pa.string()), ("horizon", pa.int64()), ("stats_json", pa.string()),
    ])


def write_parquet(records: Iterable[Row], path: str | Path,
                  suite_info: Mapping[str, Mapping] | None = None) -> int:
    """Write the rollouts as a Parquet file with a typed schema; returns the row count."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = rollout_rows(records, suite_info)
    pq.write_table(pa.Table.from_pylist(rows, schema=_schema()), str(path))
    return len(rows)


# -- reading ------------------------------------------------------------------------------

_INT = ("scene", "seed", "steps", "t_healthy", "t_f", "audit_divergence", "n_scenes", "horizon")
_FLOAT = ("onset", "wall_s")
_BOOL = ("success", "privileged")
_TRUE, _FALSE = {"true", "1", "yes", "y", "t"}, {"false", "0", "no", "n", "f", ""}


def _raw_rows(path: Path) -> list[tuple[str, dict]]:
    """(where, row) per record of a CSV, JSONL or Parquet file; values as found."""
    ext = path.suffix.lower()
    if ext == ".csv":
        with path.open(newline="", encoding="utf-8") as f:
            lines = (ln for ln in f if not ln.startswith("#"))
            return [(f"row {i + 2}", row) for i, row in enumerate(csv.DictReader(lines))]
    if ext in (".jsonl", ".ndjson"):
        out = []
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines()):
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as e:
                raise ResultsFileError(f"{path}: line {i + 1}: not JSON ({e.msg})") from None
            if not isinstance(row, dict):
                raise ResultsFileError(f"{path}: line {i + 1}: expected a JSON object per line")
            out.append((f"line {i + 1}", row))
        return out
    if ext in (".parquet", ".pq"):
        try:
            import pyarrow.parquet as pq
        except ImportError:
            raise ResultsFileError(f"{path}: reading Parquet needs pyarrow (pip install pyarrow)") \
                from None
        return [(f"row {i + 1}", row) for i, row in enumerate(pq.read_table(path).to_pylist())]
    raise ResultsFileError(f"{path}: unknown format {ext or '(no extension)'!r}; use .csv, .jsonl "
                       f"or .parquet")


def _value(key: str, v: Any) -> Any:
    if v is None or (isinstance(v, str) and v.strip() == "" and key not in ("fault",)):
        return None
    if key in _INT:
        if isinstance(v, float) and v.is_integer():
            return int(v)
        if isinstance(v, bool) or not isinstance(v, (int, str)):
            raise ValueError(f"expected a whole number, got {v!r}")
        return int(v)
    if key in _FLOAT:
        return float(v)
    if key in _BOOL:
        if isinstance(v, bool):
            return v
        s = str(v).strip().lower()
        if s not in _TRUE | _FALSE:
            raise ValueError(f"expected true or false, got {v!r}")
        return s in _TRUE
    return v


def _record(row: Mapping[str, Any]) -> tuple[str, RolloutRecord, dict]:
    d = {}
    for k, v in row.items():
        if k is None:
            raise ValueError("more values than header columns")
        try:
            d[k] = _value(k, v)
        except ValueError as e:
            raise ValueError(f"{k}: {e}") from None
    missing = [k for k in ("arm", "task", "scene", "success") if d.get(k) is None]
    if missing:
        raise ValueError(f"required column(s) {', '.join(missing)} missing or empty")
    cell = d.pop("cell", None)
    if cell is not None:
        c = (None if cell.strip().upper() == "H" else Cell.parse(cell.strip()))
        cond, onset = ("H", None) if c is None else (c.condition.value, c.onset)
        if d.get("condition") not in (None, cond) or (
                d.get("onset") is not None and onset is not None
                and abs(d["onset"] - onset) > 1e-9):
            raise ValueError(f"cell {cell!r} disagrees with condition {d.get('condition')!r} / "
                             f"onset {d.get('onset')!r}")
        d["condition"], d["onset"] = cond, onset
    if d.get("condition") is None:
        raise ValueError("give a cell (H, W30, …) or a condition (H, W, T, B)")
    fault = d.pop("fault", None) or ""
    suite = {k: d.pop(k, None) for k in SUITE_COLUMNS}
    stats = d.pop("stats_json", None)
    d["stats"] = json.loads(stats) if stats else {}
    if fault and "fault" not in d["stats"]:
        d["stats"]["fault"] = fault  # never scored, even if read without its key
    d.setdefault("seed", 0)
    d = {k: v for k, v in d.items() if v is not None}
    d["condition"] = Condition(d["condition"])
    return fault, RolloutRecord.model_validate(d), suite


def read_rollouts(path: str | Path, suite_info: Mapping[str, Mapping] | None = None
                  ) -> tuple[list[tuple[str, RolloutRecord]], dict[str, dict]]:
    """Read per-rollout outcomes from CSV / JSONL / Parquet, validated row by row.

    Args:
        path: the file; its extension picks the format.
        suite_info: ``task → {"n_scenes", "category", "horizon"}`` for tasks whose rows do not
            carry ``n_scenes`` (it wins over the file's columns).

    Returns:
        ``(fault, record)`` pairs in file order, and the suite info of every task.

    Raises:
        ResultsFileError: naming the file, the row and the field; nothing is returned partially.
    """
    path = Path(path)
    if not path.is_file():
        raise ResultsFileError(f"no results file at {str(path)!r}")
    given = {t: dict(v) for t, v in (suite_info or {}).items()}
    out, info = [], {}
    for where, row in _raw_rows(path):
        try:
            fault, rec, suite = _record(row)
        except (ValueError, TypeError) as e:
            msg = str(e).splitlines()
            if hasattr(e, "errors"):  # pydantic: the first field error, named
                err = e.errors()[0]
                msg = [f"{'.'.join(map(str, err['loc']))}: {err['msg']}"]
            raise ResultsFileError(f"{path}: {where}: {msg[0]}") from None
        t = given.get(rec.task) or {k: v for k, v in suite.items() if v is not None}
        if "n_scenes" not in t:
            raise ResultsFileError(f"{path}: {where}: task {rec.task!r} has no n_scenes (the "
                               f"suite's n_j): add an n_scenes column or give --suite-info")
        t = {"n_scenes": int(t["n_scenes"]), "category": t.get("category") or "all",
             "horizon": int(t.get("horizon") or 0)}
        if info.setdefault(rec.task, t) != t:
            raise ResultsFileError(f"{path}: {where}: task {rec.task!r} has suite info {t}, an "
                               f"earlier row said {info[rec.task]}")
        if rec.scene >= t["n_scenes"]:
            raise ResultsFileError(f"{path}: {where}: scene {rec.scene} is out of range for task "
                               f"{rec.task!r}, which has n_scenes = {t['n_scenes']}")
        out.append((fault, rec))
    if not out:
        raise ResultsFileError(f"{path}: no rollouts in the file")
    return out, info
