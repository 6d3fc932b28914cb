"""What analysing runs in the server's analysis process costs a run (issue #20, budgets).

    .venv/bin/python bench/bench_analysis_process.py --runs 3 --json

An in-process app (TestClient, the tiny trial of tests/service_helpers.py, a real SQLite store and
a real worker process) runs the same tiny runs with ``analysis_process`` off and on, each app
warmed first; per run: POST to a finished status (s), then the first t-map slice PNG (s). The
first run of each app pays the pool's and the imports' warm-up; the later runs are the fixed cost.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def measure(analysis_process: bool, runs: int) -> list[dict]:
    from fastapi.testclient import TestClient

    from fri_app.api.app import create_app
    from fri_app.service.settings import Settings
    from tests.service_helpers import tiny_protocol, tiny_trial

    out = []
    with tempfile.TemporaryDirectory() as d:
        settings = Settings(data_dir=d, workers=1, draw_processes=0, allowed_hosts=("testserver",),
                            analysis_process=analysis_process, warm_workers=True)
        with TestClient(create_app(settings, trial_fn=tiny_trial)) as c:
            for seed in range(1, runs + 1):
                t0 = time.perf_counter()
                run_id = c.post("/api/runs", json={"protocol": tiny_protocol(), "seed": seed}).json()["id"]
                while (st := c.get(f"/api/runs/{run_id}").json())["status"] in ("queued", "running"):
                    time.sleep(0.05)
                t1 = time.perf_counter()
                png = c.get(f"/api/runs/{run_id}/slices.png", params={"map": "t:precision - power", "view": "axial"})
                out.append({"analysis_process": analysis_process, "run": seed, "status": st["status"],
                            "run_s": round(t1 - t0, 2), "first_slice_s": round(time.perf_counter() - t1, 2),
                            "slice_ok": png.status_code == 200})
    return out


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    rows = measure(False, args.runs) + measure(True, args.runs)
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for r in rows:
            print(r)
    return 0


if __name__ == "__main__":
    sys.exit(main())
