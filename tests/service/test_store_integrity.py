"""WAL recovery is noticed: a real store written by a process killed with SIGKILL, then its WAL
read as left (committed work replayed) and damaged by a byte edit (committed work dropped)."""
import logging
import signal
import sqlite3
import subprocess
import sys
import textwrap

import pytest
from fastapi.testclient import TestClient

from fri_app.service.store import DB_NAME, Store, lock_data_dir, unlock_data_dir, wal_at_claim
from fri_app.service.wal import FRAME_HEADER_BYTES, WAL_HEADER_BYTES, inspect_wal

N_RUNS = 6

WRITER = textwrap.dedent("""
    import os, signal, sys
    from fri_app.service import protocol
    from fri_app.service.store import Store
    s = Store(sys.argv[1])
    p = protocol.load("quick")
    for i in range(int(sys.argv[2])):
        run = s.create_run(p, i, 1, 2)
        s.set_status(run, "done", digest=f"d{i}")
    os.kill(os.getpid(), signal.SIGKILL)   # no close, no checkpoint: the WAL stays as it was
""")


def _crashed_store(path) -> list[str]:
    """A store whose writer was killed after committing N_RUNS runs (each in two transactions)."""
    proc = subprocess.run([sys.executable, "-c", WRITER, str(path), str(N_RUNS)], capture_output=True)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.decode()
    assert (path / (DB_NAME + "-wal")).stat().st_size > WAL_HEADER_BYTES
    return sorted(p.name for p in path.iterdir())


def _sqlite_frames(path) -> int:
    """The frames SQLite itself keeps of the WAL (``wal_checkpoint``'s log size)."""
    db = sqlite3.connect(path / DB_NAME)
    try:
        return db.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchone()[1]
    finally:
        db.close()


def test_a_wal_a_kill_left_is_reported_and_replayed(tmp_path, caplog):
    _crashed_store(tmp_path)
    report = inspect_wal(tmp_path / (DB_NAME + "-wal"))
    assert report["recovered_wal"] and report["header_valid"]
    assert report["commits_dropped"] == 0
    assert report["commits_recovered"] >= N_RUNS  # each create_run and set_status commits
    with caplog.at_level(logging.WARNING, logger="fri.store"):
        lock_data_dir(tmp_path)
    try:
        lines = [r.getMessage() for r in caplog.records if r.name == "fri.store"]
        assert len(lines) == 1 and "not closed cleanly" in lines[0] and "\n" not in lines[0]
        assert wal_at_claim(tmp_path) == report
        assert _sqlite_frames(tmp_path) == report["frames_recovered"]  # SQLite keeps what we said
        store = Store(tmp_path)
        assert [r["status"] for r in store.list_runs()] == ["done"] * N_RUNS
        store.close()
    finally:
        unlock_data_dir(tmp_path)
    # closed cleanly now: a second claim finds nothing to report
    lock_data_dir(tmp_path)
    try:
        assert wal_at_claim(tmp_path) is None
    finally:
        unlock_data_dir(tmp_path)


def _flip_byte_in_frame(wal, frame: int) -> None:
    data = bytearray(wal.read_bytes())
    page_size = int.from_bytes(data[8:12], "big")
    off = WAL_HEADER_BYTES + frame * (FRAME_HEADER_BYTES + page_size) + FRAME_HEADER_BYTES + 100
    data[off] ^= 0xFF
    wal.write_bytes(bytes(data))


@pytest.fixture
def damaged_store(tmp_path):
    _crashed_store(tmp_path)
    wal = tmp_path / (DB_NAME + "-wal")
    before = inspect_wal(wal)
    _flip_byte_in_frame(wal, before["frames_recovered"] // 2)  # a byte in the middle of committed work
    return tmp_path, before


def test_a_damaged_wal_says_which_commits_sqlite_dropped(damaged_store):
    path, before = damaged_store
    report = inspect_wal(path / (DB_NAME + "-wal"))
    assert report["commits_dropped"] > 0 and "DROPPED" in report["detail"]
    assert report["frames_recovered"] < before["frames_recovered"]
    assert report["commits_recovered"] + report["commits_dropped"] == before["commits_recovered"]
    lock_data_dir(path)
    try:
        assert _sqlite_frames(path) == report["frames_recovered"]
        store = Store(path)
        runs = store.list_runs()
        store.close()
        # what SQLite lost is real: fewer runs, or runs that never reached 'done'
        assert len(runs) < N_RUNS or any(r["status"] != "done" for r in runs)
    finally:
        unlock_data_dir(path)


def test_health_reports_the_damaged_wal(damaged_store):
    from fri_app.api.app import create_app
    from fri_app.service.settings import Settings
    from tests.service_helpers import tiny_trial

    path, _ = damaged_store
    app = create_app(Settings(data_dir=path, draw_processes=0), trial_fn=tiny_trial)
    with TestClient(app, base_url="http://127.0.0.1") as client:
        body = client.get("/api/health").json()
    integrity = body["store_integrity"]
    assert integrity["commits_dropped"] > 0 and integrity["frames"] > integrity["frames_recovered"]
    assert "DROPPED" in integrity["detail"]


def test_health_of_a_cleanly_stopped_store_reports_nothing(tmp_path):
    from fri_app.api.app import create_app
    from fri_app.service.settings import Settings
    from tests.service_helpers import tiny_trial

    Store(tmp_path).close()
    app = create_app(Settings(data_dir=tmp_path, draw_processes=0), trial_fn=tiny_trial)
    with TestClient(app, base_url="http://127.0.0.1") as client:
        integrity = client.get("/api/health").json()["store_integrity"]
    assert integrity["recovered_wal"] is False and integrity["wal_bytes"] == 0


def test_a_wal_whose_header_fails_its_checksum_loses_every_commit(tmp_path):
    _crashed_store(tmp_path)
    wal = tmp_path / (DB_NAME + "-wal")
    before = inspect_wal(wal)
    data = bytearray(wal.read_bytes())
    data[12] ^= 0x01  # the checkpoint sequence: covered by the header's checksum
    wal.write_bytes(bytes(data))
    report = inspect_wal(wal)
    assert not report["header_valid"] and not report["recovered_wal"]
    assert report["commits_dropped"] == before["commits_recovered"] and report["frames_recovered"] == 0
    assert _sqlite_frames(tmp_path) == 0  # SQLite ignores the whole WAL, as reported
