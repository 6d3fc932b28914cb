"""The retention rule on a real store: the newest N finished runs kept, old ones deleted, pinned
and unfinished runs never; applied as runs end, at start, and by a server between its runs."""
import sqlite3
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from fri_app.service import protocol
from fri_app.service.store import Retention, Store

REPO = Path(__file__).resolve().parents[2]


def _finished_run(store, seed):
    run_id = store.create_run(protocol.load("quick"), seed, 1, 2)
    store.put_trial(run_id, {"index": 0, "condition": "precision", "repetition": 0, "inputs": {}}, "done",
                    {"x": seed, "wall_time_s": 0.1}, {"success": True}, f"d{seed}")
    store.put_artifact(run_id, "analysis.json", "application/json", b"{}")
    store.set_status(run_id, "done", digest=f"r{seed}")
    return run_id


def _ids(store):
    return {r["id"] for r in store.list_runs(limit=1000)}


def test_keep_runs_deletes_the_oldest_finished_unpinned_runs_as_runs_end(tmp_path):
    store = Store(tmp_path, retention=Retention(keep_runs=2))
    pinned = _finished_run(store, 0)
    store.pin_run(pinned)
    interrupted = store.create_run(protocol.load("quick"), 9, 1, 2)
    store.set_status(interrupted, "interrupted", error="killed")
    queued = store.create_run(protocol.load("quick"), 8, 1, 2)
    done = [_finished_run(store, s) for s in range(1, 5)]
    assert _ids(store) == {pinned, interrupted, queued, *done[-2:]}
    assert store.retention_deleted == done[:2]
    # the trials and artifacts went with their runs
    raw = sqlite3.connect(store.path)
    assert raw.execute("SELECT COUNT(*) FROM trials WHERE run_id IN (?,?)", done[:2]).fetchone()[0] == 0
    assert raw.execute("SELECT COUNT(*) FROM artifacts WHERE run_id IN (?,?)", done[:2]).fetchone()[0] == 0
    store.pin_run(pinned, False)  # unpinned, it is the oldest finished one beyond the two newest
    assert store.apply_retention() == [pinned]


def test_keep_days_and_the_rule_applied_at_start(tmp_path):
    plain = Store(tmp_path)
    runs = [_finished_run(plain, s) for s in range(3)]
    plain.close()
    store = Store(tmp_path, retention=Retention(keep_days=2))  # at start: nothing is two days old
    assert _ids(store) == set(runs)
    assert store.retention_candidates(now_s=time.time() + 1 * 86400) == []
    assert store.apply_retention(now_s=time.time() + 3 * 86400) == runs  # oldest first
    assert _ids(store) == set()
    store.close()
    again = Store(tmp_path)
    keep = [_finished_run(again, s) for s in range(3)]
    again.close()
    opened = Store(tmp_path, retention=Retention(keep_runs=1))  # at start
    assert _ids(opened) == {keep[-1]}


@pytest.mark.parametrize("flags", [{"keep_runs": 1}])
def test_a_server_keeps_the_newest_finished_run(tmp_path, monkeypatch, settings_for, flags):
    from fri_app.api.app import create_app
    from tests.service_helpers import tiny_protocol, tiny_trial

    monkeypatch.setenv("PYTHONPATH", str(REPO))
    app = create_app(settings_for(tmp_path, workers=1, **flags), trial_fn=tiny_trial)
    with TestClient(app) as c:
        ids = []
        for seed in (1, 2):
            run_id = c.post("/api/runs", json={"protocol": tiny_protocol(), "seed": seed}).json()["id"]
            t0 = time.time()
            while c.get(f"/api/runs/{run_id}").json()["status"] in ("queued", "running"):
                assert time.time() - t0 < 120
                time.sleep(0.05)
            ids.append(run_id)
        assert c.put(f"/api/runs/{ids[1]}/pin").json()["status"] == "pinned"
        listed = c.get("/api/runs").json()
        assert [r["id"] for r in listed] == [ids[1]] and listed[0]["pinned"] is True
        assert c.get(f"/api/runs/{ids[0]}").status_code == 404
        checks = c.get("/api/health").json()["checks"]
        assert checks["retention_deleted"] == 1 and "newest 1" in checks["retention"]
        assert c.put("/api/runs/0123456789ab/pin").status_code == 404
