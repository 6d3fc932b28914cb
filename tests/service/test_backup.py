"""`fri backup`: a copy taken while another process holds the data directory and writes into it."""
import sqlite3
import subprocess
import sys
import textwrap
import time

from fri_app.service.store import DB_NAME, Store

WRITER = textwrap.dedent("""
    import os, sys, time
    from fri_app.service import protocol
    from fri_app.service.store import Store, lock_data_dir
    lock_data_dir(sys.argv[1])   # as a running server holds it
    s = Store(sys.argv[1])
    p = protocol.load("quick")
    print("ready", flush=True)
    i = 0
    while True:   # until killed: a run and its key in one transaction, then a ~200 KB trial
        run = s.create_run(p, i, 1, 2, idempotency_key=f"k{i}", request="r")
        s.put_trial(run, {"index": 0, "condition": "precision", "repetition": 0, "inputs": {"i": i}},
                    "done", {"x": list(range(i % 50, 40000)), "wall_time_s": 0.1}, {"success": True}, f"d{i}")
        i += 1
""")


def _backup(data, out):
    return subprocess.run([sys.executable, "-m", "fri_app.cli", "backup", str(data), str(out)],
                          capture_output=True, text=True, timeout=120)


def test_backup_while_another_process_writes(tmp_path):
    data = tmp_path / "data"
    writer = subprocess.Popen([sys.executable, "-c", WRITER, str(data)], stdout=subprocess.PIPE, text=True)
    try:
        assert writer.stdout.readline().strip() == "ready"
        copies = []
        for k in range(3):
            time.sleep(0.5)
            out = tmp_path / f"copy{k}"
            proc = _backup(data, out)
            assert proc.returncode == 0, proc.stderr
            copies.append(out)
        assert writer.poll() is None  # the writer kept its lock and went on writing throughout
    finally:
        writer.kill()
        writer.wait()
    counts = []
    for out in copies:
        store = Store(out, check=True)  # quick_check on open
        runs = {r["id"] for r in store.list_runs(limit=10**6)}
        raw = sqlite3.connect(out / DB_NAME)
        keyed = {r[0] for r in raw.execute("SELECT run_id FROM idempotency")}
        raw.close()
        assert keyed == runs  # each run came with its key in one transaction: the copy is one moment
        for run_id in runs:
            for t in store.trial_results(run_id):
                assert t["result"]["x"][-1] == 39999  # every stored trial decodes whole
        counts.append(len(runs))
        store.close()
    assert counts == sorted(counts) and counts[-1] > 0


def test_backup_refuses_bad_paths_in_one_line(tmp_path):
    data = tmp_path / "data"
    Store(data).close()
    (tmp_path / "file").write_text("x")
    cases = [(tmp_path / "nothing", tmp_path / "o1"), (tmp_path, tmp_path / "o2"),  # no store
             (data, tmp_path / "file"), (data, data), (data, "/proc/x")]
    for src, out in cases:
        proc = _backup(src, out)
        assert proc.returncode == 2, (src, out, proc.stderr)
        assert proc.stderr.count("\n") == 1 and proc.stderr.startswith("fri backup: error:"), proc.stderr
    ok = _backup(data, tmp_path / "o3")
    assert ok.returncode == 0 and (tmp_path / "o3" / DB_NAME).is_file()
    again = _backup(data, tmp_path / "o3")  # never over an existing copy
    assert again.returncode == 2 and "already holds a store" in again.stderr
