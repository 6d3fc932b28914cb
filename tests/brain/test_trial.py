"""Closed-loop trials on the real body and the real visual brain (book §6.2, §7.3).

At most four full trials (box, standing cylinder, sphere, perturbed box); the rest stop after
planning (``execute=False``) or are refused before moving, so the file stays fast.
"""
import json
import subprocess
import sys

import pytest

from fri_app.brain.contracts import validate_trial_result
from fri_app.brain.trial import TrialInputs, run_trial

pytestmark = pytest.mark.rendered

SHAPES = {
    "box": dict(object="box:60x60x120", distance_mm=600, slant_deg=30, view_deg=30),
    "cylinder": dict(object="cylinder:60x150", distance_mm=650, slant_deg=20, view_deg=30),
    "sphere": dict(object="sphere:80", distance_mm=600, slant_deg=0, view_deg=30),
}


def check_result_shape(r):
    for key in ("class", "class_confidence", "identity", "distance_mm", "slant_deg", "slant_outliers", "size_mm",
                "sos", "aos", "truth", "plan", "outcome", "duration_sim_s", "wall_time_s", "cpu_time_s", "activations",
                "timeseries", "events", "trajectory"):
        assert key in r, key
    n = len(r["timeseries"]["t_s"])
    assert n > 5 and all(len(v) == n for v in r["timeseries"]["areas"].values())
    assert all(len(v) == n for v in r["trajectory"]["geoms"].values())
    steps = [b - a for a, b in zip(r["timeseries"]["t_s"], r["timeseries"]["t_s"][1:])]
    assert max(steps) - min(steps) < 1e-6  # a fixed step of simulated time
    json.dumps(r)  # JSON-able
    validate_trial_result(r)


def test_view_task_plans_nothing_but_aip_and_pmv_see_the_object():
    """Viewing: PFC holds no goal, so AIP builds no candidate and BG selects nothing; AIP's
    visual-dominant units and PMv's canonical units still answer to the graspable object."""
    r = run_trial(TrialInputs(task="view", **SHAPES["box"]))
    assert r["outcome"]["looked_only"] and r["plan"] is None
    assert "pfc" not in r["recruitment"]["aip"]["contributions"]  # the projection carries only a goal
    assert r["activations"]["AIP_L"]["peak"] > 0 and r["activations"]["PMv_L"]["peak"] > 0
    assert r["activations"]["BG_L"]["peak"] == 0.0
    assert r["activations"]["V1_L"]["peak"] > 0 and r["activations"]["CIP_L"]["peak"] > 0


def test_precision_engages_aip_and_cip_more_than_power_from_the_work():
    runs = {task: run_trial(TrialInputs(task=task, execute=False, **SHAPES["box"])) for task in ("precision", "power")}
    p, w = runs["precision"], runs["power"]
    assert p["plan"]["work"] > w["plan"]["work"]
    assert p["activations"]["AIP_L"]["peak"] > w["activations"]["AIP_L"]["peak"]
    # SOS/AOS answer to the object in every task; CIP differs by AIP's feedback to them.
    assert p["activations"]["CIP_L"]["mean"] > w["activations"]["CIP_L"]["mean"]
    for r in (p, w):
        assert r["timeseries"]["synaptic"]["sos_L"]["local"][-1] > 0
        assert r["timeseries"]["synaptic"]["aos_L"]["local"][-1] > 0


def test_visual_agnosia_loses_recognition_but_still_plans():
    r = run_trial(TrialInputs(lesion="visual-agnosia", execute=False, **SHAPES["box"]))
    assert r["class"] is None and r["identity"] is None
    assert r["plan"] is not None and r["lesion"] == "visual-agnosia"
    assert r["activations"]["V4_L"]["peak"] == 0.0 and r["activations"]["LOC_L"]["peak"] == 0.0


def test_deterministic_for_the_same_inputs_and_seed():
    a = run_trial(TrialInputs(execute=False, seed=3, noise_deg=0.5, **SHAPES["box"]))
    b = run_trial(TrialInputs(execute=False, seed=3, noise_deg=0.5, **SHAPES["box"]))
    for key in ("wall_time_s", "cpu_time_s"):
        a.pop(key), b.pop(key)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_unstable_simulation_fails_the_trial_not_the_process():
    from robot_sim.errors import UnstableSimulation

    class DivergingVision:
        def see(self, *_a, **_k):
            raise UnstableSimulation("physics diverged (test)")

    r = run_trial(TrialInputs(**SHAPES["box"]), visual_brain=DivergingVision())
    assert r["outcome"]["success"] is False and r["outcome"]["failure"] == "unstable-simulation"
    validate_trial_result(r)  # a trial that failed before vision still keeps the contract


def test_cli_errors_are_one_line():
    for args, needle in (
        (["--lesion", "nope"], "lesion 'nope'"),
        (["--connectome", "nope"], "connectome 'nope'"),
        (["--perturb", "3"], "DX_MM,DROT_DEG"),
    ):
        p = subprocess.run([sys.executable, "-m", "fri_app.cli", "trial", "--object", "box:60x60x120", *args, "--json"],
                           capture_output=True, text=True, timeout=120)
        assert p.returncode == 2, p.stderr
        assert needle in p.stderr and len(p.stderr.strip().splitlines()) == 1, p.stderr


def test_trial_activations_follow_the_demands_not_the_task_name(monkeypatch):
    """Swap the demands behind the task names at PFC's input: AIP and CIP follow the demands."""
    import fri_app.brain.modules.pfc as pfc_mod

    base = dict(execute=False, **SHAPES["box"])
    normal = run_trial(TrialInputs(task="power", **base))
    swapped = dict(pfc_mod.TASKS)
    swapped["precision"], swapped["power"] = pfc_mod.TASKS["power"], pfc_mod.TASKS["precision"]
    monkeypatch.setattr(pfc_mod, "TASKS", swapped)
    renamed = run_trial(TrialInputs(task="precision", **base))  # the label says precision
    for key in ("AIP_L", "CIP_L", "BG_L"):
        assert renamed["activations"][key] == normal["activations"][key], key
    assert renamed["plan"]["grip"] == "power" and renamed["plan"]["work"] == normal["plan"]["work"]


def test_editing_a_rule_in_the_connectome_file_changes_the_trial(tmp_path):
    """Lower the reach limit of LIP's inhibition in a copy of the default file: the same box, in
    reach by the shipped rule, is now refused — a file edit, no code."""
    from fri_app.brain.connectome import load_connectome

    doc = load_connectome("default").to_dict()
    for p in doc["projections"]:
        if p["sign"] == "inhibitory" and p["from"] == "lip":
            p["when"]["above"] = 300.0
    path = tmp_path / "short-arm.json"
    path.write_text(json.dumps(doc))
    r = run_trial(TrialInputs(connectome=str(path), **SHAPES["box"]))
    assert r["outcome"]["failure"] == "out-of-reach" and r["recruitment"]["aip"]["inhibited_by"] == ["lip"]


def test_left_and_right_areas_are_computed_from_their_own_hemifields():
    """A box seen at 30° of slant shows more of one face on one side of fixation: the left and
    right V1, V3, V4 and LOC differ somewhere in the trial (each sees its contralateral hemifield), and M1's
    ipsilateral share stays below the contralateral one."""
    r = run_trial(TrialInputs(task="power", **SHAPES["box"]))
    areas = r["timeseries"]["areas"]
    for area in ("V1", "V3", "V4"):
        gap = max(abs(a - b) for a, b in zip(areas[f"{area}_L"], areas[f"{area}_R"]))
        assert gap > 0.01, area
    # LOC sees both hemifields, the ipsilateral one at 36 % (Hemond et al. 2007): its sides differ
    # less, but they differ
    gap = max(abs(a - b) for a, b in zip(areas["LOC_L"], areas["LOC_R"]))
    assert gap > 1e-3, gap
    assert r["activations"]["M1_L"]["peak"] > 2 * r["activations"]["M1_R"]["peak"] > 0


def test_power_grip_aip_varies_with_the_object_and_sos_aos_answer():
    """Within the power grip AIP's activity follows the object (no fixed level); SOS and AOS
    answer to every object CIP measured. Two objects well apart in size differ by more than 0.01."""
    runs = [run_trial(TrialInputs(task="power", execute=False, **SHAPES[k])) for k in ("box", "sphere")]
    aip = [r["activations"]["AIP_L"]["peak"] for r in runs]
    assert abs(aip[0] - aip[1]) > 0.01, aip
    for r in runs:
        assert max(r["timeseries"]["synaptic"]["sos_L"]["local"]) > 0
        assert max(r["timeseries"]["synaptic"]["aos_L"]["local"]) > 0
