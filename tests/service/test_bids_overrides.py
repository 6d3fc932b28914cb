"""The BIDS dataset says what the run changed of its shipped protocol (dataset_description.json's
``FriProtocol``), and bids-validator still reports no error with it."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from fri_app.service.runs.headless import run_protocol
from fri_app.service.settings import Settings
from tests.service_helpers import tiny_trial


def test_dataset_description_records_the_overrides(tmp_path):
    out = tmp_path / "ds"
    run_protocol("quick", out, Settings(workers=1), seed=3, trials_per_condition=2, lesion="tms-aip",
                 trial_fn=tiny_trial)
    for desc_path in (out / "dataset_description.json", out / "derivatives/fri/dataset_description.json"):
        fri = json.loads(desc_path.read_text())["FriProtocol"]
        assert fri["Name"] == "quick" and fri["Shipped"] is True
        assert fri["Overrides"] == {"lesion": "tms-aip", "seed": 3, "trials_per_condition": 2}
        changed = fri["ChangedFromShipped"]
        assert changed["conditions[0].lesion"] == {"shipped": None, "run": "tms-aip"}
        assert changed["seed"]["run"] == 3 and changed["trials_per_condition"]["run"] == 2
        assert "design.tr_s" not in changed  # only what changed
    exe = Path(sys.executable).parent / "bids-validator-deno"
    r = subprocess.run([str(exe), str(out), "--format", "json"], capture_output=True, text=True, timeout=600)
    issues = json.loads(r.stdout)["issues"]["issues"]
    assert [(i["code"], i.get("location")) for i in issues if i["severity"] == "error"] == []


def test_an_unchanged_shipped_protocol_records_no_change(tmp_path):
    out = tmp_path / "ds"
    run_protocol("quick", out, Settings(workers=1), trial_fn=tiny_trial)
    fri = json.loads((out / "dataset_description.json").read_text())["FriProtocol"]
    assert fri["Overrides"] == {} and fri["ChangedFromShipped"] == {}
