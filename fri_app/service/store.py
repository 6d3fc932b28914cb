"""The embedded store: one SQLite file (WAL) in the data directory.

Tables: ``protocols`` (user-created ones; shipped ones live in the package), ``runs``, ``trials``
(inputs, outcome, digest and the full result, zlib-compressed JSON), ``artifacts`` (analysis
products by name). Each trial is committed as soon as it finishes, so a crash loses at most the
trials in flight; :meth:`Store.mark_interrupted` turns runs left ``running``/``queued`` by a dead
process into ``interrupted`` and :meth:`Store.missing_trials` says what a resume must still run.

>>> s = Store(Path("/tmp/fri-doc"))          # doctest: +SKIP
>>> run_id = s.create_run(proto, trials)     # doctest: +SKIP
"""
from __future__ import annotations

import fcntl
import json
import logging
import os
import secrets
import sqlite3
import threading
import time
import zlib
from pathlib import Path
from typing import Any, Iterable, NamedTuple

from fri_app.common.errors import Conflict, NotFound, UserError
from fri_app.service.wal import WalReport, inspect_wal

log = logging.getLogger("fri.store")
DB_NAME = "fri.sqlite3"

STATUSES = ("queued", "running", "done", "failed", "cancelled", "interrupted")
FINISHED = ("done", "failed", "cancelled")
RUN_ID_LEN = 12  # hex characters

_SCHEMA = """
CREATE TABLE IF NOT EXISTS protocols (
  name TEXT PRIMARY KEY,
  body TEXT NOT NULL,
  created_s REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS runs (
  id TEXT PRIMARY KEY,
  protocol_name TEXT NOT NULL,
  protocol TEXT NOT NULL,
  seed INTEGER NOT NULL,
  trials_per_condition INTEGER NOT NULL,
  n_trials INTEGER NOT NULL,
  status TEXT NOT NULL,
  error TEXT,
  digest TEXT,
  replay_of TEXT,
  created_s REAL NOT NULL,
  started_s REAL,
  finished_s REAL
);
CREATE TABLE IF NOT EXISTS trials (
  run_id TEXT NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  idx INTEGER NOT NULL,
  condition TEXT NOT NULL,
  repetition INTEGER NOT NULL,
  inputs TEXT NOT NULL,
  status TEXT NOT NULL,
  outcome TEXT,
  error TEXT,
  digest TEXT,
  wall_time_s REAL,
  result BLOB,
  finished_s REAL NOT NULL,
  PRIMARY KEY (run_id, idx)
);
CREATE TABLE IF NOT EXISTS artifacts (
  run_id TEXT NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  name TEXT NOT NULL,
  mime TEXT NOT NULL,
  data BLOB NOT NULL,
  PRIMARY KEY (run_id, name)
);
CREATE TABLE IF NOT EXISTS idempotency (
  key TEXT PRIMARY KEY,
  run_id TEXT NOT NULL REFERENCES runs(id) ON DELETE CASCADE,
  request TEXT NOT NULL,
  created_s REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS runs_created ON runs(created_s);
"""
# Columns added to ``runs`` after the first stores were written (added to an older file on open).
_RUN_COLUMNS_ADDED = {"name": "TEXT", "note": "TEXT", "overrides": "TEXT", "pinned": "INTEGER NOT NULL DEFAULT 0"}


class Retention(NamedTuple):
    """Which finished runs the store deletes by itself: beyond the newest ``keep_runs`` finished
    ones, or finished more than ``keep_days`` ago (None: no such rule). Pinned runs, and runs not
    finished (queued, running, interrupted: a resume may still want them), are never deleted."""

    keep_runs: int | None = None
    keep_days: float | None = None

    def active(self) -> bool:
        return self.keep_runs is not None or self.keep_days is not None


class StoreFull(UserError):
    """The store reached its size budget (``--max-store-mb``) or the disk is full."""

    status_code = 507


class StoreUnavailable(UserError):
    """The store cannot be opened or read: damaged, not a database, read-only, or gone."""

    status_code = 503


def store_error(exc: sqlite3.Error, path: Path) -> UserError:
    """A SQLite failure as the one-line error a user can act on."""
    text = str(exc)
    if "full" in text:
        return StoreFull(f"the store {path} is full ({text}): free disk space, raise --max-store-mb or "
                         "delete runs (DELETE /api/runs/{id})")
    return StoreUnavailable(f"the store {path} cannot be used: {text}")


_LOCKS: dict[str, int] = {}  # data directory -> the open, flock-ed lock file of this process
# data directory -> what its WAL held when this process claimed it (None: nothing a crash left)
_WAL_AT_CLAIM: dict[str, WalReport | None] = {}


def lock_data_dir(data_dir: Path | str) -> None:
    """Claim a data directory for this process (one server or batch per store: a second one would
    mark the first one's running runs interrupted). Re-entrant in a process; the kernel drops the
    lock when the process dies, kill -9 included."""
    data_dir = Path(data_dir).resolve()
    data_dir.mkdir(parents=True, exist_ok=True)
    key = str(data_dir)
    if key in _LOCKS:
        return
    fd = os.open(data_dir / "fri.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        other = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise Conflict(f"data directory {data_dir} is in use by another fri process (pid {other})") from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    _LOCKS[key] = fd
    # Read before any connection of ours opens the store: SQLite replays (or drops) the WAL on
    # open, and with the lock held no other fri process has it open, so frames here are a crash's.
    report = inspect_wal(data_dir / (DB_NAME + "-wal"))
    _WAL_AT_CLAIM[key] = report
    if report is not None:
        log.warning("fri: the store %s was not closed cleanly; its write-ahead log: %s",
                    data_dir / DB_NAME, report["detail"])


def wal_at_claim(data_dir: Path | str) -> WalReport | None:
    """What the store's WAL held when this process claimed ``data_dir`` (:func:`lock_data_dir`):
    None when it held nothing (a clean stop) or the directory is not claimed."""
    return _WAL_AT_CLAIM.get(str(Path(data_dir).resolve()))


def unlock_data_dir(data_dir: Path | str) -> None:
    _WAL_AT_CLAIM.pop(str(Path(data_dir).resolve()), None)
    fd = _LOCKS.pop(str(Path(data_dir).resolve()), None)
    if fd is not None:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def check_run_id(run_id: str) -> str:
    """Run IDs are 12 lower-case hex characters; anything else (``../x``, ``%00``) is refused."""
    if not (isinstance(run_id, str) and len(run_id) == RUN_ID_LEN
            and all(c in "0123456789abcdef" for c in run_id)):
        raise UserError(f"run id {str(run_id)[:40]!r} is not valid: {RUN_ID_LEN} hex characters")
    return run_id


def pack(obj: Any) -> bytes:
    return zlib.compress(json.dumps(obj, separators=(",", ":"), allow_nan=False).encode(), 6)


def unpack(blob: bytes | None) -> Any:
    return None if blob is None else json.loads(zlib.decompress(blob))


class _ProbeDone(Exception):
    """Ends the write probe's transaction (rolled back: nothing is kept)."""


class Store:
    """Thread-safe access to the SQLite file; one connection per thread.

    ``max_bytes``: the store's size budget (SQLite's ``max_page_count``): a write beyond it fails
    with :class:`StoreFull`, as a full disk does. ``check``: run ``PRAGMA quick_check`` first and
    refuse a damaged file with one line (:class:`StoreUnavailable`).
    """

    def __init__(self, data_dir: Path | str, max_bytes: int | None = None, check: bool = False,
                 retention: Retention | None = None) -> None:
        self.data_dir = Path(data_dir)
        self.retention = retention or Retention()
        self.retention_deleted: list[str] = []  # runs the retention rule deleted, in this process
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.path = self.data_dir / DB_NAME
        self.max_bytes = max_bytes
        self.write_error: str | None = None  # the last failed write's message, until a write succeeds
        # Why the last write failed for lack of room, until runs are deleted (or the process restarts):
        # new runs are refused meanwhile rather than started to fail.
        self.full: str | None = None
        self._local = threading.local()
        try:
            if check:
                self.quick_check()
            self._db().executescript(_SCHEMA)
            have = {r["name"] for r in self._db().execute("PRAGMA table_info(runs)").fetchall()}
            for column, kind in _RUN_COLUMNS_ADDED.items():
                if column not in have:
                    self._db().execute(f"ALTER TABLE runs ADD COLUMN {column} {kind}")
        except sqlite3.Error as exc:
            self.close()
            raise store_error(exc, self.path) from None
        if self.retention.active():
            self.apply_retention()

    # ---- connections ----
    def _db(self) -> sqlite3.Connection:
        db = getattr(self._local, "db", None)
        if db is None:
            db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None, check_same_thread=False)
            db.row_factory = sqlite3.Row
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=NORMAL")  # WAL + NORMAL: survives a process crash, not power loss
            db.execute("PRAGMA foreign_keys=ON")
            db.execute("PRAGMA busy_timeout=30000")
            if self.max_bytes is not None:
                page = db.execute("PRAGMA page_size").fetchone()[0]
                db.execute(f"PRAGMA max_page_count={max(1, int(self.max_bytes) // page)}")
            self._local.db = db
        return db

    def quick_check(self) -> None:
        """``PRAGMA quick_check``: a damaged file is refused (one line) rather than half read."""
        if not self.path.exists():
            return
        rows = [r[0] for r in self._db().execute("PRAGMA quick_check(5)").fetchall()]
        if rows != ["ok"]:
            raise StoreUnavailable(f"the store {self.path} is damaged (quick_check: {'; '.join(rows)[:200]}); "
                                   "move it away or restore a copy")

    class _Tx:
        """One write transaction. A failed write (the disk or the budget full) rolls back only if
        SQLite has not already done so, and becomes :class:`StoreFull`/:class:`StoreUnavailable`."""

        def __init__(self, store: "Store") -> None:
            self.store = store
            self.db = store._db()

        def __enter__(self) -> sqlite3.Connection:
            try:
                self.db.execute("BEGIN IMMEDIATE")
            except sqlite3.Error as exc:
                raise self._failed(exc) from None
            return self.db

        def __exit__(self, exc_type, exc, tb) -> bool:
            if exc_type is None:
                try:
                    self.db.execute("COMMIT")
                except sqlite3.Error as err:
                    raise self._failed(err) from None
                self.store.write_error = None
                return False
            if isinstance(exc, sqlite3.Error):
                raise self._failed(exc) from None
            self._rollback()
            return False

        def _rollback(self) -> None:
            if self.db.in_transaction:
                try:
                    self.db.execute("ROLLBACK")
                except sqlite3.Error:
                    pass

        def _failed(self, exc: sqlite3.Error) -> UserError:
            self._rollback()
            self.store.write_error = str(exc)
            err = store_error(exc, self.store.path)
            if isinstance(err, StoreFull):
                self.store.full = str(err)
            return err

    def _tx(self) -> "Store._Tx":
        return Store._Tx(self)

    def writable(self) -> str | None:
        """None when a write of a few pages would succeed now (tried, then rolled back), else why not."""
        try:
            with self._tx() as db:
                db.execute("CREATE TABLE IF NOT EXISTS write_probe(b BLOB)")
                db.execute("INSERT INTO write_probe(b) VALUES (zeroblob(16384))")
                raise _ProbeDone
        except _ProbeDone:
            return self.write_error
        except UserError as exc:
            return str(exc)

    def size_bytes(self) -> int:
        """The store's file and its write-ahead log, in bytes."""
        return sum(p.stat().st_size for p in (self.path, self.path.with_name(self.path.name + "-wal"))
                   if p.exists())

    def journal_mode(self) -> str:
        return self._db().execute("PRAGMA journal_mode").fetchone()[0]

    # ---- protocols created through the API ----
    def put_protocol(self, proto: dict, replace: bool = False) -> None:
        with self._tx() as db:
            exists = db.execute("SELECT 1 FROM protocols WHERE name=?", (proto["name"],)).fetchone()
            if exists and not replace:
                raise Conflict(f"protocol {proto['name']!r} already exists")
            db.execute("INSERT OR REPLACE INTO protocols(name, body, created_s) VALUES (?,?,?)",
                       (proto["name"], json.dumps(proto), time.time()))

    def get_protocol(self, name: str) -> dict | None:
        row = self._db().execute("SELECT body FROM protocols WHERE name=?", (name,)).fetchone()
        return None if row is None else json.loads(row["body"])

    def list_protocols(self) -> list[dict]:
        rows = self._db().execute("SELECT body FROM protocols ORDER BY name").fetchall()
        return [json.loads(r["body"]) for r in rows]

    # ---- runs ----
    def create_run(self, proto: dict, seed: int, trials_per_condition: int, n_trials: int,
                   replay_of: str | None = None, name: str | None = None, note: str | None = None,
                   overrides: dict | None = None, idempotency_key: str | None = None,
                   request: str = "") -> str:
        """A new queued run; ``name`` and ``note`` are the user's words for it, ``overrides`` what
        the request changed of the protocol (lesion, connectome, seed, trials per condition); with
        ``idempotency_key``, the key is kept with it (one transaction) so :meth:`run_for_key` finds
        it again."""
        run_id = secrets.token_hex(RUN_ID_LEN // 2)
        with self._tx() as db:
            db.execute(
                "INSERT INTO runs(id, protocol_name, protocol, seed, trials_per_condition, n_trials,"
                " status, replay_of, created_s, name, note, overrides) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                (run_id, proto["name"], json.dumps(proto), int(seed), int(trials_per_condition),
                 int(n_trials), "queued", replay_of, time.time(), name, note,
                 json.dumps(overrides or {})))
            if idempotency_key is not None:
                db.execute("INSERT INTO idempotency(key, run_id, request, created_s) VALUES (?,?,?,?)",
                           (idempotency_key, run_id, request, time.time()))
        return run_id

    def run_for_key(self, idempotency_key: str, request: str = "") -> str | None:
        """The run created with this ``Idempotency-Key`` (None: none yet); 422 when the key came
        with another request."""
        row = self._db().execute("SELECT run_id, request FROM idempotency WHERE key=?",
                                 (idempotency_key,)).fetchone()
        if row is None:
            return None
        if row["request"] != request:
            raise UserError("this Idempotency-Key was used for another request; use a new key")
        return row["run_id"]

    def delete_run(self, run_id: str) -> None:
        """Delete a finished run with its trials and artifacts (409 while it is queued or running)."""
        with self._tx() as db:
            row = db.execute("SELECT status FROM runs WHERE id=?", (check_run_id(run_id),)).fetchone()
            if row is None:
                raise NotFound(f"no run {run_id!r}")
            if row["status"] in ("queued", "running"):
                raise Conflict(f"run {run_id} is {row['status']}; cancel it first")
            db.execute("DELETE FROM runs WHERE id=?", (run_id,))
        self.full = None  # room again, perhaps: the next write says

    def get_run(self, run_id: str) -> dict:
        check_run_id(run_id)
        row = self._db().execute("SELECT * FROM runs WHERE id=?", (run_id,)).fetchone()
        if row is None:
            raise NotFound(f"no run {run_id!r}")
        run = dict(row)
        run["protocol"] = json.loads(run["protocol"])
        run["overrides"] = json.loads(run["overrides"] or "{}")
        return run

    def run_digest(self, run_id: str) -> str | None:
        """Only the run's digest (None until it finishes): what a slice request needs to key its
        cache, without decoding the stored protocol."""
        check_run_id(run_id)
        row = self._db().execute("SELECT digest FROM runs WHERE id=?", (run_id,)).fetchone()
        if row is None:
            raise NotFound(f"no run {run_id!r}")
        return row[0]

    def list_runs(self, limit: int = 100, offset: int = 0) -> list[dict]:
        rows = self._db().execute(
            "SELECT r.id, r.protocol_name, r.status, r.seed, r.trials_per_condition, r.n_trials,"
            " r.digest, r.replay_of, r.created_s, r.finished_s, r.name, r.note, r.overrides, r.pinned,"
            " (SELECT COUNT(*) FROM trials t WHERE t.run_id=r.id) AS trials_finished"
            " FROM runs r ORDER BY r.created_s DESC, r.id LIMIT ? OFFSET ?", (limit, offset)).fetchall()
        return [dict(r, overrides=json.loads(r["overrides"] or "{}"), pinned=bool(r["pinned"])) for r in rows]

    def set_status(self, run_id: str, status: str, error: str | None = None,
                   digest: str | None = None, only_from: Iterable[str] | None = None) -> bool:
        """Set a run's status; with ``only_from``, only if its current status is one of those."""
        assert status in STATUSES, status
        now = time.time()
        with self._tx() as db:
            row = db.execute("SELECT status FROM runs WHERE id=?", (run_id,)).fetchone()
            if row is None:
                raise NotFound(f"no run {run_id!r}")
            if only_from is not None and row["status"] not in tuple(only_from):
                return False
            fields = {"status": status, "error": error}
            if status == "running":
                fields["started_s"] = now
            if status in FINISHED or status == "interrupted":
                fields["finished_s"] = now
            if digest is not None:
                fields["digest"] = digest
            if status in ("queued", "running"):
                fields["finished_s"] = None
            sets = ", ".join(f"{k}=?" for k in fields)
            db.execute(f"UPDATE runs SET {sets} WHERE id=?", (*fields.values(), run_id))
        if status in FINISHED and self.retention.active():
            self.apply_retention()
        return True

    # ---- retention ----
    def pin_run(self, run_id: str, pinned: bool = True) -> None:
        """Keep a run whatever the retention rule says (``pinned=False``: let the rule have it)."""
        with self._tx() as db:
            cur = db.execute("UPDATE runs SET pinned=? WHERE id=?", (int(bool(pinned)), check_run_id(run_id)))
            if cur.rowcount == 0:
                raise NotFound(f"no run {run_id!r}")

    def retention_candidates(self, now_s: float | None = None) -> list[str]:
        """The runs :attr:`retention` would delete now (finished, unpinned; oldest first)."""
        keep_runs, keep_days = self.retention
        rows = self._db().execute(
            "SELECT id, finished_s FROM runs WHERE status IN (?,?,?) AND pinned=0"
            " ORDER BY COALESCE(finished_s, created_s) DESC, id", FINISHED).fetchall()
        doomed = set()
        if keep_runs is not None:
            doomed.update(r["id"] for r in rows[keep_runs:])
        if keep_days is not None:
            cutoff = (time.time() if now_s is None else now_s) - keep_days * 86400.0
            doomed.update(r["id"] for r in rows if r["finished_s"] is not None and r["finished_s"] < cutoff)
        return [r["id"] for r in reversed(rows) if r["id"] in doomed]

    def apply_retention(self, now_s: float | None = None) -> list[str]:
        """Delete what :meth:`retention_candidates` names, each run in its own transaction; the
        deleted ids. A failure is logged, never raised: it must not fail the run that just ended."""
        deleted: list[str] = []
        try:
            for run_id in self.retention_candidates(now_s):
                try:
                    with self._tx() as db:  # the status again under the write lock: never a run that restarted
                        cur = db.execute("DELETE FROM runs WHERE id=? AND status IN (?,?,?) AND pinned=0",
                                         (run_id, *FINISHED))
                        if cur.rowcount:  # counted before the commit: a reader never sees it gone uncounted
                            deleted.append(run_id)
                            self.retention_deleted.append(run_id)
                except BaseException:
                    if deleted and deleted[-1] == run_id:
                        deleted.pop()
                        self.retention_deleted.pop()
                    raise
        except (sqlite3.Error, UserError) as exc:
            log.error("retention: could not delete finished runs: %s", exc)
        if deleted:
            self.full = None
            log.info("retention (%s): deleted %d finished run(s): %s", self.retention_rule(), len(deleted),
                     ", ".join(deleted))
        return deleted

    def retention_rule(self) -> str:
        """The rule in words (empty: none)."""
        keep_runs, keep_days = self.retention
        parts = ([f"keep the newest {keep_runs} finished runs"] if keep_runs is not None else []) + (
            [f"delete finished runs after {keep_days:g} days"] if keep_days is not None else [])
        return "; ".join(parts)

    def mark_interrupted(self) -> list[str]:
        """After a restart: runs a dead process left queued or running become ``interrupted``."""
        with self._tx() as db:
            ids = [r["id"] for r in db.execute(
                "SELECT id FROM runs WHERE status IN ('queued','running')").fetchall()]
            db.execute("UPDATE runs SET status='interrupted', finished_s=?, error=? "
                       "WHERE status IN ('queued','running')",
                       (time.time(), "the server stopped while this run was going; resume it"))
        return ids

    # ---- trials ----
    def put_trial(self, run_id: str, trial: dict, status: str, result: dict | None,
                  outcome: dict | None, digest: str | None, error: str | None = None) -> None:
        """Commit one finished trial (its own transaction: nothing finished is lost on a crash)."""
        wall = None if result is None else result.get("wall_time_s")
        self.put_packed_trial(run_id, trial, status, None if result is None else pack(result), outcome, digest,
                              wall, error=error)

    def put_packed_trial(self, run_id: str, trial: dict, status: str, packed: bytes | None,
                         outcome: dict | None, digest: str | None, wall_time_s: float | None,
                         error: str | None = None) -> None:
        """:meth:`put_trial` of a result packed already (a worker's ``PackedTrial``: the zlib'd JSON
        :func:`unpack` reads), stored as it comes."""
        with self._tx() as db:
            db.execute(
                "INSERT OR REPLACE INTO trials(run_id, idx, condition, repetition, inputs, status,"
                " outcome, error, digest, wall_time_s, result, finished_s) VALUES (?,?,?,?,?,?,?,?,?,?,?,?)",
                (run_id, trial["index"], trial["condition"], trial["repetition"],
                 json.dumps(trial["inputs"]), status, None if outcome is None else json.dumps(outcome),
                 error, digest, wall_time_s, packed, time.time()))

    def trial_rows(self, run_id: str) -> list[dict]:
        """Every finished trial without its full result (cheap: for status pages)."""
        rows = self._db().execute(
            "SELECT idx, condition, repetition, inputs, status, outcome, error, digest, wall_time_s, finished_s"
            " FROM trials WHERE run_id=? ORDER BY idx", (run_id,)).fetchall()
        out = []
        for r in rows:
            d = dict(r)
            d["inputs"] = json.loads(d["inputs"])
            d["outcome"] = None if d["outcome"] is None else json.loads(d["outcome"])
            out.append(d)
        return out

    def trial_results(self, run_id: str) -> list[dict]:
        """Every finished trial with its full result, in presentation order."""
        rows = self._db().execute(
            "SELECT idx, condition, repetition, status, digest, result FROM trials WHERE run_id=?"
            " ORDER BY idx", (run_id,)).fetchall()
        return [{"index": r["idx"], "condition": r["condition"], "repetition": r["repetition"],
                 "status": r["status"], "digest": r["digest"], "result": unpack(r["result"])}
                for r in rows]

    def trial(self, run_id: str, index: int) -> dict | None:
        """One finished trial with its full result (one row), or None if it has not finished."""
        r = self._db().execute(
            "SELECT idx, condition, repetition, inputs, status, digest, result FROM trials"
            " WHERE run_id=? AND idx=?", (run_id, int(index))).fetchone()
        if r is None:
            return None
        return {"index": r["idx"], "condition": r["condition"], "repetition": r["repetition"],
                "inputs": json.loads(r["inputs"]), "status": r["status"], "digest": r["digest"],
                "result": None if r["result"] is None else unpack(r["result"])}

    def finished_indices(self, run_id: str) -> set[int]:
        rows = self._db().execute("SELECT idx FROM trials WHERE run_id=?", (run_id,)).fetchall()
        return {r["idx"] for r in rows}

    def count_trials(self, run_id: str) -> int:
        return self._db().execute("SELECT COUNT(*) FROM trials WHERE run_id=?", (run_id,)).fetchone()[0]

    def trial_digests(self, run_id: str) -> list[str | None]:
        rows = self._db().execute("SELECT digest FROM trials WHERE run_id=? ORDER BY idx",
                                  (run_id,)).fetchall()
        return [r["digest"] for r in rows]

    # ---- artifacts ----
    def put_artifact(self, run_id: str, name: str, mime: str, data: bytes) -> None:
        with self._tx() as db:
            db.execute("INSERT OR REPLACE INTO artifacts(run_id, name, mime, data) VALUES (?,?,?,?)",
                       (run_id, name, mime, data))

    def get_artifact(self, run_id: str, name: str) -> tuple[str, bytes] | None:
        row = self._db().execute("SELECT mime, data FROM artifacts WHERE run_id=? AND name=?",
                                 (run_id, name)).fetchone()
        return None if row is None else (row["mime"], bytes(row["data"]))

    def artifact_names(self, run_id: str) -> list[str]:
        rows = self._db().execute("SELECT name FROM artifacts WHERE run_id=? ORDER BY name",
                                  (run_id,)).fetchall()
        return [r["name"] for r in rows]

    def close(self) -> None:
        db = getattr(self._local, "db", None)
        if db is not None:
            db.close()
            self._local.db = None
