"""``fri backup DATA OUT``: a consistent copy of a store, taken while a server may be writing it.

SQLite's online backup API (``sqlite3.Connection.backup``) copies the database page by page; with
every page in one step (``pages=-1``) the copy is made inside one read transaction, so it is a
snapshot of one moment: in WAL mode a reader neither waits for the server's writes nor blocks
them (https://www.sqlite.org/backup.html, https://www.sqlite.org/wal.html "readers do not block
writers"). The source is opened read-only (``mode=ro``): a backup never writes the store, never
checkpoints it, and needs no data-directory lock. The copy is written beside its final name and
renamed once ``PRAGMA quick_check`` passes, so OUT never holds half a copy.
"""
from __future__ import annotations

import os
import sqlite3
import time
from pathlib import Path
from typing import TypedDict

from fri_app.common.errors import UserError
from fri_app.service.store import DB_NAME


class BackupReport(TypedDict):
    source: str
    backup: str
    bytes: int
    runs: int
    trials: int
    quick_check: str
    seconds: float


def backup_store(data_dir: Path | str, out_dir: Path | str) -> BackupReport:
    """Copy ``data_dir``'s store into ``out_dir/fri.sqlite3`` (``out_dir`` is made; it must not
    hold a store already): a folder ``fri serve --data`` can open as it is."""
    data_dir, out_dir = Path(data_dir), Path(out_dir)
    src_path = data_dir / DB_NAME
    if not data_dir.is_dir():
        raise UserError(f"DATA {data_dir} is not a directory")
    if not src_path.is_file():
        raise UserError(f"DATA {data_dir} holds no store ({DB_NAME})")
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"OUT {out_dir} is a file, not a directory")
    if out_dir.resolve() == data_dir.resolve():
        raise UserError("OUT is DATA: a backup goes into another directory")
    dst_path = out_dir / DB_NAME
    if dst_path.exists():
        raise UserError(f"OUT {out_dir} already holds a store; choose a new directory")
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp_path = out_dir / f".{DB_NAME}.{os.getpid()}.partial"
    t0 = time.perf_counter()
    try:
        src = sqlite3.connect(f"file:{src_path.resolve()}?mode=ro", uri=True, timeout=30.0)
    except sqlite3.Error as exc:
        raise UserError(f"cannot open the store {src_path}: {exc}") from None
    try:
        dst = sqlite3.connect(tmp_path)
        try:
            src.execute("PRAGMA busy_timeout=30000")
            src.backup(dst)  # pages=-1: every page in one step, one snapshot
            check = [r[0] for r in dst.execute("PRAGMA quick_check(5)").fetchall()]
            runs = dst.execute("SELECT COUNT(*) FROM runs").fetchone()[0]
            trials = dst.execute("SELECT COUNT(*) FROM trials").fetchone()[0]
        finally:
            dst.close()
    except sqlite3.Error as exc:
        tmp_path.unlink(missing_ok=True)
        raise UserError(f"cannot back up the store {src_path}: {exc}") from None
    finally:
        src.close()
    if check != ["ok"]:
        tmp_path.unlink(missing_ok=True)
        raise UserError(f"the copy of {src_path} fails quick_check ({'; '.join(check)[:200]}): the store is "
                        "damaged; nothing written")
    os.replace(tmp_path, dst_path)
    return BackupReport(source=str(src_path), backup=str(dst_path), bytes=dst_path.stat().st_size, runs=runs,
                        trials=trials, quick_check="ok", seconds=round(time.perf_counter() - t0, 3))
