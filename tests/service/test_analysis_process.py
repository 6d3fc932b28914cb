"""The analysis runs in a process of the server's own: one that dies (os._exit, as the OOM killer
would end it) or raises MemoryError fails that run, and the server serves the next run."""
import os
import time
from pathlib import Path

from fastapi.testclient import TestClient

from fri_app.api.app import create_app
from tests.service_helpers import analysis_dies_for_seed_1, analysis_out_of_memory_for_seed_2, tiny_protocol, tiny_trial

REPO = Path(__file__).resolve().parents[2]


def _run(c, seed):
    run_id = c.post("/api/runs", json={"protocol": tiny_protocol(), "seed": seed}).json()["id"]
    t0 = time.time()
    while (st := c.get(f"/api/runs/{run_id}").json())["status"] in ("queued", "running"):
        assert time.time() - t0 < 180, st
        time.sleep(0.1)
    return st


def test_a_dying_analysis_fails_its_run_and_the_next_run_is_analysed(tmp_path, monkeypatch, settings_for):
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    app = create_app(settings_for(tmp_path, workers=1), trial_fn=tiny_trial, analysis_fn=analysis_dies_for_seed_1)
    with TestClient(app) as c:
        died = _run(c, 1)
        assert died["status"] == "failed" and "analysis process died (exit code 3)" in died["error"], died
        health = c.get("/api/health").json()
        assert health["status"] == "ok" and health["checks"]["analysis_process"]["restarts"] == 1
        after = _run(c, 3)
        assert after["status"] == "done" and after["summary"]["findings"], after
        proc = c.get("/api/health").json()["checks"]["analysis_process"]
        assert proc["alive"] and proc["pid"] != os.getpid()  # analysed elsewhere
        # what the other process stored is served here: a map drawn from the store
        png = c.get(f"/api/runs/{after['id']}/slices.png", params={"map": "t:precision - power", "view": "axial"})
        assert png.status_code == 200 and png.content[:4] == b"\x89PNG"


def test_a_memory_error_in_the_analysis_fails_its_run_only(tmp_path, monkeypatch, settings_for):
    monkeypatch.setenv("PYTHONPATH", str(REPO))
    app = create_app(settings_for(tmp_path, workers=1), trial_fn=tiny_trial,
                     analysis_fn=analysis_out_of_memory_for_seed_2)
    with TestClient(app) as c:
        oom = _run(c, 2)
        assert oom["status"] == "failed" and "MemoryError" in oom["error"], oom
        assert _run(c, 4)["status"] == "done"
        assert c.get("/api/health").json()["checks"]["analysis_process"]["restarts"] == 0  # it raised, lived
