"""`fri backup DATA OUT` — a consistent copy of a store, safe while `fri serve` runs on DATA."""
from __future__ import annotations

from pathlib import Path

from fri_app.cli.main import command


def register(sub) -> None:
    p = command(sub, "backup", help="copy a data directory's store, safely while a server uses it",
                description="A consistent copy of DATA/fri.sqlite3 into OUT/fri.sqlite3 through SQLite's online "
                            "backup API: one snapshot, taken without stopping or locking a server running on "
                            "DATA (it goes on writing meanwhile). OUT is created and must not hold a store; "
                            "`fri serve --data OUT` opens the copy as it is. Prints what was copied as JSON.",
                examples=["fri backup data backups/monday", "fri serve --data backups/monday --port 8001"])
    p.add_argument("data", type=Path, help="the data directory of the store to copy (fri serve --data)")
    p.add_argument("backup_out", type=Path, metavar="out", help="a new directory for the copy")
    p.set_defaults(func=_run)


def _run(args) -> int:
    from fri_app.cli.main import check_output_dir, emit_json
    from fri_app.service.backup import backup_store

    check_output_dir(args.backup_out, "OUT")
    emit_json(backup_store(args.data, args.backup_out))
    return 0
