"""The results store: one SQLite file (WAL) per benchmark run, safe to kill at any moment.

Tables:
    runs        one row per invocation: config, plugin versions, git revision, suite and
                scene hashes, arm definitions.
    suite       the run's suite: task → scenes evaluated, category, horizon.
    arms        arm name → definition digest and the policy's weights identity (a resumed
                run must not change an arm, nor the checkpoint behind its name).
    rollouts    keyed by (arm, task, scene, condition, onset, seed, fault) with outcome,
                T_healthy, T_f, audit status, timings, route statistics, and compressed
                blobs: executed actions, per-query records, the audit trace.

Each rollout is written in its own transaction by a single writer (the driver process), so a
``kill -9`` loses at most the rollouts in flight and never leaves a half-written row; the
primary key makes writes idempotent (a second write of a key is ignored). A run claims the
store (``begin_run``: an exclusive ``flock``, released when the process ends, even by
``kill -9``), so a second ``mail run`` on the same file refuses instead of running everything
twice.

Our files are marked (``PRAGMA application_id``): a file that is not a results store — another
program's database, random bytes, a damaged file — is refused with one clear error, and
nothing is ever written into it. Every SQLite failure surfaces as ``StoreError``.
"""

from __future__ import annotations

import errno
import functools
import io
import json
import os
import socket
import sqlite3
import time
import urllib.parse
import zlib
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from ..errors import MailError
from ..records import RolloutKey, RolloutRecord
from ..schedules import ONSET_DECIMALS
from ..types import Condition


try:
    import fcntl
except ImportError:  # pragma: no cover — not POSIX: concurrent runs are not detected
    fcntl = None

__all__ = ["ResultsStore", "StoreError"]

_HEALTHY = -1.0  # onset column value of the healthy rollout (NULL would break the key)
APPLICATION_ID = 0x4D41494C  # "MAIL" in the SQLite header: this file is a results store

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY AUTOINCREMENT, started REAL NOT NULL, finished REAL,
    command TEXT, config TEXT NOT NULL, plugins TEXT NOT NULL, git_revision TEXT,
    suite TEXT NOT NULL, suite_hash TEXT NOT NULL, scene_hashes TEXT NOT NULL,
    arms TEXT NOT NULL, privileged TEXT NOT NULL DEFAULT '[]', summary TEXT);
CREATE TABLE IF NOT EXISTS suite (
    task TEXT PRIMARY KEY, n_scenes INTEGER NOT NULL, category TEXT NOT NULL,
    horizon INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS arms (
    name TEXT PRIMARY KEY, digest TEXT NOT NULL, definition TEXT NOT NULL, weights TEXT);
CREATE TABLE IF NOT EXISTS rollouts (
    arm TEXT NOT NULL, task TEXT NOT NULL, scene INTEGER NOT NULL, condition TEXT NOT NULL,
    onset REAL NOT NULL, seed INTEGER NOT NULL, fault TEXT NOT NULL DEFAULT '',
    status TEXT NOT NULL, success INTEGER NOT NULL, steps INTEGER NOT NULL,
    t_healthy INTEGER, t_f INTEGER, error TEXT, audit_divergence INTEGER,
    wall_s REAL NOT NULL, privileged INTEGER NOT NULL, stats TEXT NOT NULL,
    actions BLOB, queries BLOB, trace BLOB, run_id INTEGER, written REAL NOT NULL,
    PRIMARY KEY (arm, task, scene, condition, onset, seed, fault));
"""

_COLS = ("arm, task, scene, condition, onset, seed, fault, status, success, steps, t_healthy, "
         "t_f, error, audit_divergence, wall_s, privileged, stats")


class StoreError(MailError, RuntimeError):
    """The store cannot be used as asked (another suite, a changed arm, a corrupt file)."""


def _pack(obj: Any) -> bytes:
    return zlib.compress(json.dumps(obj, separators=(",", ":")).encode(), 6)


def _unpack(blob: bytes | None) -> Any:
    return None if blob is None else json.loads(zlib.decompress(blob))


def _pack_array(a: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.ascontiguousarray(a), allow_pickle=False)
    return zlib.compress(buf.getvalue(), 6)


def _unpack_array(blob: bytes | None) -> np.ndarray | None:
    if blob is None:
        return None
    return np.load(io.BytesIO(zlib.decompress(blob)), allow_pickle=False)


def _onset_col(onset: float | None) -> float:
    return _HEALTHY if onset is None else round(float(onset), ONSET_DECIMALS)


def _guarded(method):
    """Any SQLite failure inside a store method becomes one ``StoreError`` naming the file."""
    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except sqlite3.Error as e:
            raise self._error(e) from None
    return wrapper


def _tables(db: sqlite3.Connection) -> dict[str, list[str]]:
    names = [r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table' AND "
                                      "name NOT LIKE 'sqlite_%' ORDER BY name")]
    return {n: [c[1] for c in db.execute(f"PRAGMA table_info(\"{n}\")")] for n in names}


def _our_tables() -> dict[str, list[str]]:
    db = sqlite3.connect(":memory:")
    try:
        db.executescript(_SCHEMA)
        return _tables(db)
    finally:
        db.close()


class ResultsStore:
    """A SQLite results store. Open it, write rollouts, read them back for scoring.

    Args:
        path: the SQLite file (created with its folder if missing).
        readonly: open for reading only (reports while a run is going on).

    Example:
        >>> with ResultsStore("runs/embedded.sqlite") as store:   # doctest: +SKIP
        ...     records = store.rollouts(["MINT"])
    """

    def __init__(self, path: str | Path, *, readonly: bool = False):
        self.path = Path(path)
        self._claim: int | None = None  # a descriptor of the file, for the run's flock
        self._created = False
        try:
            self._db = self._open_ro() if readonly else self._open_rw()
            self._db.execute("PRAGMA busy_timeout=30000")
        except sqlite3.Error as e:
            raise self._error(e) from None

    def _open_ro(self) -> sqlite3.Connection:
        if self.path.is_dir():
            raise StoreError(f"{self.path} is a folder, not a results store")
        if not self.path.is_file():
            raise StoreError(f"no results store at {str(self.path)!r}")
        # A URI (mode=ro never creates a file): its path must be %-escaped, or a '#' or '%'
        # in it would name another file.
        uri = f"file:{urllib.parse.quote(str(self.path.resolve()))}?mode=ro"
        db = sqlite3.connect(uri, uri=True, timeout=30)
        try:
            fresh = self._identify(db)
        except sqlite3.OperationalError:
            # A WAL store on read-only media cannot get its -shm file: read it as immutable
            # (a store that was closed cleanly has everything in the main file).
            db.close()
            db = sqlite3.connect(uri + "&immutable=1", uri=True, timeout=30)
            fresh = self._identify(db)
        if fresh:
            db.close()
            raise StoreError(f"{self.path} holds no results yet (an empty file)")
        return db

    def _open_rw(self) -> sqlite3.Connection:
        if self.path.is_dir():
            raise StoreError(f"{self.path} is a folder, not a results store; give a file path, "
                             f"e.g. {self.path / 'results.sqlite'}")
        above = next(p for p in self.path.parents if p.exists())
        if not above.is_dir():
            raise StoreError(f"cannot create results store {self.path}: {str(above)!r} is a "
                             "file, not a folder")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise self._error(e) from None
        self._created = not self.path.exists()
        try:  # held until close(), after the connection: closing a descriptor of the file
            # would drop the POSIX locks SQLite holds on it
            self._claim = os.open(self.path, os.O_RDONLY | os.O_CREAT, 0o644)
        except OSError as e:
            raise self._error(e) from None
        db = sqlite3.connect(self.path, timeout=30, isolation_level=None)
        try:
            fresh = self._identify(db)  # reads only: nothing is written to a foreign file
            db.execute("PRAGMA journal_mode=WAL")
            # NORMAL in WAL mode: committed transactions survive a process crash (kill -9).
            db.execute("PRAGMA synchronous=NORMAL")
            db.executescript(_SCHEMA)
            if fresh or db.execute("PRAGMA application_id").fetchone()[0] != APPLICATION_ID:
                db.execute(f"PRAGMA application_id={APPLICATION_ID}")  # new, or written before
            cols = {r[1] for r in db.execute("PRAGMA table_info(arms)")}
            if "weights" not in cols:  # a store written before weights were recorded
                db.execute("ALTER TABLE arms ADD COLUMN weights TEXT")
        except BaseException:
            db.close()
            os.close(self._claim)
            self._claim = None
            self._remove_if_created()
            raise
        return db

    def _identify(self, db: sqlite3.Connection) -> bool:
        """True for an empty database (a new store), False for ours; refuses anything else."""
        app = db.execute("PRAGMA application_id").fetchone()[0]
        tables = _tables(db)
        if app == APPLICATION_ID:
            return False
        ours = _our_tables()
        if app == 0 and not tables:
            return True
        # Written before stores were marked: only our tables, with our columns.
        if app == 0 and all(t in ours and set(cols) <= set(ours[t])
                            for t, cols in tables.items()):
            return False
        listed = ", ".join(sorted(tables)) or "none"
        raise StoreError(f"{self.path} is an SQLite database but not a MAIL-Bench results store "
                         f"(application id {app:#x}, tables: {listed}); nothing was written to "
                         "it: use another --store")

    def _error(self, e: sqlite3.Error | OSError) -> StoreError:
        """One clear line for an SQLite (or file system) failure on this store."""
        msg = e.strerror if isinstance(e, OSError) else str(e)
        where = str(self.path)
        denied = isinstance(e, OSError) and e.errno in (errno.EACCES, errno.EPERM, errno.EROFS)
        if "not a database" in msg or "malformed" in msg or "disk I/O" in msg:
            why = (f"{where} is damaged or not an SQLite file ({msg}); use another --store, or "
                   "restore the file from a copy")
        elif denied or "readonly" in msg or "unable to open" in msg:
            folder = self.path.parent
            if self.path.exists() and not os.access(self.path, os.W_OK):
                hint = "the file is read-only"
            elif not os.access(folder, os.W_OK):
                hint = (f"its folder {str(folder)!r} is read-only (SQLite needs to create "
                        f"{self.path.name}-wal and -shm beside it)")
            else:
                hint = msg
            why = f"cannot write results store {where}: {hint}; use another --store"
        else:
            why = f"results store {where}: {msg}"
        return StoreError(why)

    # -- context -----------------------------------------------------------------------
    def close(self) -> None:
        """Close the store; a file this object created and never wrote to is removed again
        (a command that fails validation leaves no empty store behind)."""
        try:
            empty = self._created and not self._db.execute(
                "SELECT EXISTS (SELECT 1 FROM runs) OR EXISTS (SELECT 1 FROM rollouts)"
            ).fetchone()[0]
        except sqlite3.Error:
            empty = False
        self._db.close()
        if self._claim is not None:  # after the connection (see _open_rw); drops the flock
            os.close(self._claim)
            self._claim = None
        if empty:
            self._remove_if_created()

    def _remove_if_created(self) -> None:
        if self._created:
            for suffix in ("", "-wal", "-shm", "-journal"):
                Path(f"{self.path}{suffix}").unlink(missing_ok=True)

    def __enter__(self) -> "ResultsStore":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- runs --------------------------------------------------------------------------
    @_guarded
    def begin_run(self, *, suite: str, suite_info: dict[str, dict], scene_hashes: dict[str, str],
                  arms: Iterable, config: dict, plugins: dict, git_revision: str | None,
                  command: str = "", privileged: Iterable[str] = ()) -> int:
        """Record a run; check it is compatible with what the store already holds.

        Raises:
            StoreError: the store holds another suite, different scenes under the same
                names, or an arm of the same name with a different definition.
        """
        arms = list(arms)
        self._claim_run()
        with self._tx():
            self._db.execute("INSERT OR REPLACE INTO meta VALUES ('writer', ?)", (json.dumps(
                {"pid": os.getpid(), "host": socket.gethostname(), "command": command,
                 "started": time.strftime("%Y-%m-%d %H:%M:%S")}),))
            row = self._db.execute("SELECT value FROM meta WHERE key='suite'").fetchone()
            if row and row[0] != suite:
                raise StoreError(f"{self.path} holds results of suite {row[0]!r}, not {suite!r}; "
                                 "use another --store")
            self._db.execute("INSERT OR IGNORE INTO meta VALUES ('suite', ?)", (suite,))
            old = self._db.execute("SELECT value FROM meta WHERE key='scene_hashes'").fetchone()
            known = json.loads(old[0]) if old else {}
            changed = sorted(k for k, v in scene_hashes.items() if k in known and known[k] != v)
            if changed:
                raise StoreError(f"{self.path}: scenes {changed[:5]} differ from those already "
                                 "evaluated in this store (the suite's frozen scenes changed); "
                                 "use another --store")
            known.update(scene_hashes)
            self._db.execute("INSERT OR REPLACE INTO meta VALUES ('scene_hashes', ?)",
                             (json.dumps(known, sort_keys=True),))
            for arm in arms:
                r = self._db.execute("SELECT digest FROM arms WHERE name=?", (arm.name,)).fetchone()
                if r and r[0] != arm.digest:
                    raise StoreError(
                        f"arm {arm.name!r} was run in {self.path} with a different definition; "
                        "rename the arm or use another --store (results would be mixed)")
                self._db.execute("INSERT OR IGNORE INTO arms (name, digest, definition) "
                                 "VALUES (?, ?, ?)", (arm.name, arm.digest, arm.model_dump_json()))
            for task, info in suite_info.items():
                self._db.execute(
                    "INSERT INTO suite VALUES (?, ?, ?, ?) ON CONFLICT(task) DO UPDATE SET "
                    "n_scenes=max(n_scenes, excluded.n_scenes), category=excluded.category, "
                    "horizon=excluded.horizon",
                    (task, int(info["n_scenes"]), info["category"], int(info["horizon"])))
            suite_hash = _hash_json({"suite": suite, "scenes": known})
            cur = self._db.execute(
                "INSERT INTO runs (started, command, config, plugins, git_revision, suite, "
                "suite_hash, scene_hashes, arms, privileged) VALUES (?,?,?,?,?,?,?,?,?,?)",
                (time.time(), command, json.dumps(config, sort_keys=True, default=str),
                 json.dumps(plugins, sort_keys=True), git_revision, suite, suite_hash,
                 json.dumps(scene_hashes, sort_keys=True),
                 json.dumps([json.loads(a.model_dump_json()) for a in arms]),
                 json.dumps(sorted(set(privileged)))))
            return int(cur.lastrowid)

    def _claim_run(self) -> None:
        """Take the store for this run; another live run holding it is one clear error."""
        if fcntl is None or self._claim is None:
            return
        try:
            fcntl.flock(self._claim, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            row = self._db.execute("SELECT value FROM meta WHERE key='writer'").fetchone()
            w = json.loads(row[0]) if row else {}
            by = (f" (pid {w.get('pid')} on {w.get('host')}, since {w.get('started')}: "
                  f"{w.get('command') or 'no command recorded'})" if w else "")
            raise StoreError(f"{self.path} is being written by another run{by}; wait for it to "
                             "finish, or use another --store") from None

    @_guarded
    def mark_privileged(self, run_id: int, arms: Iterable[str]) -> None:
        """Add arms whose policy read privileged simulator state to the run's record."""
        row = self._db.execute("SELECT privileged FROM runs WHERE id=?", (run_id,)).fetchone()
        have = set(json.loads(row[0])) if row else set()
        self._db.execute("UPDATE runs SET privileged=? WHERE id=?",
                         (json.dumps(sorted(have | set(arms))), run_id))

    @_guarded
    def end_run(self, run_id: int, summary: dict) -> None:
        self._db.execute("UPDATE runs SET finished=?, summary=? WHERE id=?",
                         (time.time(), json.dumps(summary, default=str), run_id))

    @_guarded
    def runs(self) -> list[dict]:
        """Every recorded invocation: config, plugin versions, git revision, hashes."""
        cur = self._db.execute("SELECT * FROM runs ORDER BY id")
        names = [d[0] for d in cur.description]
        out = []
        for row in cur.fetchall():
            d = dict(zip(names, row))
            for k in ("config", "plugins", "scene_hashes", "arms", "privileged", "summary"):
                if d.get(k) is not None:
                    d[k] = json.loads(d[k])
            out.append(d)
        return out

    @_guarded
    def suite_info(self) -> dict[str, dict]:
        """task → {"n_scenes", "category", "horizon"} for the run's suite."""
        return {t: {"n_scenes": n, "category": c, "horizon": h}
                for t, n, c, h in self._db.execute("SELECT * FROM suite ORDER BY task")}

    @_guarded
    def suite_name(self) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key='suite'").fetchone()
        return row[0] if row else None

    @_guarded
    def arm_identities(self) -> dict[str, tuple[str, str | None]]:
        """arm → (definition digest, policy weights identity)."""
        return {n: (d, w) for n, d, w in self._db.execute("SELECT name, digest, weights FROM arms")}

    # -- rollouts ----------------------------------------------------------------------
    @_guarded
    def write(self, record: RolloutRecord, *, fault: str = "", actions: np.ndarray | None = None,
              queries: list[dict] | None = None, trace: dict | None = None,
              run_id: int | None = None, replace_errored: bool = False) -> bool:
        """Write one rollout atomically; returns False if its key was already there.

        Args:
            replace_errored: overwrite an existing *errored* row of the same key (a retry).

        Raises:
            StoreError: the rollout's policy declares other weights than the arm's earlier
                rollouts (a checkpoint retrained under the same name); nothing is written.
        """
        r = record
        values = (r.arm, r.task, r.scene, r.condition.value, _onset_col(r.onset), r.seed, fault,
                  r.status, int(r.success), r.steps, r.t_healthy, r.t_f, r.error,
                  r.audit_divergence, r.wall_s, int(r.privileged),
                  json.dumps(r.stats, sort_keys=True, default=float),
                  None if actions is None else _pack_array(actions),
                  None if queries is None else _pack(queries),
                  None if trace is None else _pack(trace), run_id, time.time())
        with self._tx():
            if r.weights is not None:
                self._check_weights(r.arm, r.weights)
            if replace_errored:
                self._db.execute(
                    "DELETE FROM rollouts WHERE arm=? AND task=? AND scene=? AND condition=? "
                    "AND onset=? AND seed=? AND fault=? AND status='errored'", values[:7])
            cur = self._db.execute(
                f"INSERT OR IGNORE INTO rollouts ({_COLS}, actions, queries, trace, run_id, "
                f"written) VALUES ({', '.join('?' * 22)})", values)
            return cur.rowcount == 1

    def _check_weights(self, arm: str, weights: str) -> None:
        row = self._db.execute("SELECT weights FROM arms WHERE name=?", (arm,)).fetchone()
        if row is None:
            return
        if row[0] is None:
            self._db.execute("UPDATE arms SET weights=? WHERE name=?", (weights, arm))
        elif row[0] != weights:
            raise StoreError(
                f"{self.path}: arm {arm!r} was run with policy weights {row[0][:16]}…, this "
                f"policy declares {weights[:16]}… (the checkpoint changed under the same name); "
                "use another --store or rename the arm (results would be mixed)")

    def _select(self, where: str = "", params: tuple = ()) -> list[tuple[str, RolloutRecord]]:
        rows = self._db.execute(
            f"SELECT {_COLS} FROM rollouts {where} ORDER BY arm, task, scene, condition, onset, "
            "fault", params).fetchall()
        out = []
        for (arm, task, scene, cond, onset, seed, fault, status, success, steps, t_h, t_f, err,
             div, wall, priv, stats) in rows:
            out.append((fault, RolloutRecord(
                arm=arm, task=task, scene=scene, condition=Condition(cond),
                onset=None if onset == _HEALTHY else onset, seed=seed, status=status,
                success=bool(success), steps=steps, t_healthy=t_h, t_f=t_f, error=err,
                audit_divergence=div, wall_s=wall, privileged=bool(priv),
                stats=json.loads(stats))))
        return out

    def _arm_filter(self, arms: list[str] | None, extra: str) -> tuple[str, tuple]:
        if arms is None:
            return f"WHERE {extra}", ()
        marks = ", ".join("?" * len(arms))
        return f"WHERE {extra} AND arm IN ({marks})", tuple(arms)

    @_guarded
    def rollouts(self, arms: list[str] | None = None) -> list[RolloutRecord]:
        """Healthy and official-cell rollouts (what S_MAIL is computed from)."""
        where, params = self._arm_filter(arms, "fault = ''")
        return [r for _, r in self._select(where, params)]

    @_guarded
    def aux_rollouts(self, arms: list[str] | None = None) -> list[tuple[str, RolloutRecord]]:
        """Rollouts under auxiliary fault schedules, as (schedule, record); diagnostic only."""
        where, params = self._arm_filter(arms, "fault != ''")
        return self._select(where, params)

    @_guarded
    def _blob(self, column: str, key: tuple, fault: str) -> bytes | None:
        arm, task, scene, cond, onset, seed, own = RolloutKey(*key)
        fault = fault or own
        cond = cond.value if isinstance(cond, Condition) else cond
        row = self._db.execute(
            f"SELECT {column} FROM rollouts WHERE arm=? AND task=? AND scene=? AND condition=? "
            "AND onset=? AND seed=? AND fault=?",
            (arm, task, scene, cond, _onset_col(onset), seed, fault)).fetchone()
        if row is None:
            raise KeyError(f"no rollout {key!r}{f' under {fault!r}' if fault else ''} in "
                           f"{self.path}")
        return row[0]

    def actions(self, key: tuple, fault: str = "") -> np.ndarray:
        """Executed actions of a rollout, shape (steps, action_dim), for re-rendering videos."""
        a = _unpack_array(self._blob("actions", key, fault))
        return np.zeros((0, 0)) if a is None else a

    def queries(self, key: tuple, fault: str = "") -> list[dict]:
        """Per-query records: per camera provenance (camera/predicted/missing), route state,
        failed checks, diagnostics, predictor time, generations, policy time."""
        return _unpack(self._blob("queries", key, fault)) or []

    def trace(self, key: tuple, fault: str = "") -> dict | None:
        """The audit trace (healthy rollouts: per-step sim-state digests)."""
        return _unpack(self._blob("trace", key, fault))

    @_guarded
    def done(self) -> dict[RolloutKey, str]:
        """Every stored rollout's key → its status, for resuming."""
        return {RolloutKey(a, t, s, c, None if o == _HEALTHY else o, sd, f): st
                for a, t, s, c, o, sd, f, st in self._db.execute(
                    "SELECT arm, task, scene, condition, onset, seed, fault, status "
                    "FROM rollouts")}

    @_guarded
    def healthy(self, arm: str, task: str, scene: int, seed: int
                ) -> tuple[RolloutRecord, np.ndarray, dict | None] | None:
        """The healthy rollout of a scene with its actions and trace, if recorded."""
        recs = self._select("WHERE arm=? AND task=? AND scene=? AND condition='H' AND seed=? "
                            "AND fault=''", (arm, task, scene, seed))
        if not recs:
            return None
        key = RolloutKey(arm, task, scene, "H", None, seed)
        return recs[0][1], self.actions(key), self.trace(key)

    @_guarded
    def integrity(self) -> str:
        """SQLite's own integrity check ("ok" when the file is sound)."""
        return self._db.execute("PRAGMA integrity_check").fetchone()[0]

    # -- helpers -----------------------------------------------------------------------
    def _tx(self):
        return _Tx(self._db)


class _Tx:
    def __init__(self, db: sqlite3.Connection):
        self.db = db

    def __enter__(self):
        self.db.execute("BEGIN IMMEDIATE")

    def __exit__(self, exc_type, *_):
        self.db.execute("ROLLBACK" if exc_type else "COMMIT")


class PooledStores:
    """Several stores read as one suite (e.g. ``embedded`` and ``embedded-long``, one store
    each): their tasks side by side, scored and bootstrapped together (eq. 2 pools tasks).

    Raises:
        StoreError: two stores hold the same task, or the same arm name under another
            definition or other policy weights (their rollouts are not one arm).
    """

    def __init__(self, stores: Sequence["ResultsStore"]):
        self.stores = list(stores)
        owner: dict[str, Path] = {}
        for st in self.stores:
            for task in st.suite_info():
                if task in owner:
                    raise StoreError(f"task {task!r} is in both {owner[task]} and {st.path}: "
                                     f"pooled stores must hold different tasks")
                owner[task] = st.path
        first: dict[str, tuple] = {}
        for st in self.stores:
            for arm, (digest, weights) in st.arm_identities().items():
                d0, w0, where = first.setdefault(arm, (digest, weights, st.path))
                if d0 != digest or (w0 and weights and w0 != weights):
                    raise StoreError(f"arm {arm!r} differs between {where} and {st.path} "
                                     f"(another definition or policy weights): rename one")

    # In one store's order (by arm, then task: each task is in one store), so the bootstrap
    # draws what it would draw from a single store holding every task.
    def suite_info(self) -> dict[str, dict]:
        return dict(sorted((t, i) for st in self.stores for t, i in st.suite_info().items()))

    def rollouts(self, arms: list[str] | None = None) -> list[RolloutRecord]:
        return sorted((r for st in self.stores for r in st.rollouts(arms)),
                      key=lambda r: (r.arm, r.task))

    def aux_rollouts(self, arms: list[str] | None = None) -> list[tuple[str, RolloutRecord]]:
        return sorted((p for st in self.stores for p in st.aux_rollouts(arms)),
                      key=lambda p: (p[1].arm, p[1].task))

    def runs(self) -> list[dict]:
        return [r for st in self.stores for r in st.runs()]


def _hash_json(obj: Any) -> str:
    import hashlib

    return hashlib.blake2b(json.dumps(obj, sort_keys=True).encode(), digest_size=8).hexdigest()
