"""Full closed-loop trials (four in the suite: box, standing cylinder, sphere, perturbed box), the
connectome edit that must change a trial's outputs without code, and the out-of-reach refusal.

The motor brain plans from the visual brain's estimates, so these trials test the whole loop: a
failed grasp fails the test whichever part caused it; the message carries the estimate beside the
truth to say which.
"""
import math

import pytest

from fri_app.trial import TrialInputs, run_trial
from tests.test_trial import SHAPES, _check_result_shape


def _vision_usable(r):
    """Whether the estimate AIP planned from is close enough to the truth to expect a grasp."""
    plan = r.get("plan")
    if plan is None:
        return False, f"no plan: {r['outcome']}"
    est = plan["estimate"]
    truth = r["truth"]
    true_size = sorted(truth["size_mm"] * (3 // len(truth["size_mm"])) if len(truth["size_mm"]) != 2
                       else [truth["size_mm"][0], truth["size_mm"][0], truth["size_mm"][1]])
    est_size = sorted(est["size_mm"])
    size_ok = all(abs(a - b) <= 0.3 * b + 5 for a, b in zip(est_size, true_size))
    pos_err = math.dist(est["position_mm"], truth["pose"])
    return size_ok and pos_err <= 20.0, f"estimate {est} vs truth {truth} (position error {pos_err:.0f} mm)"


def _assert_grasped(r):
    ok, why = _vision_usable(r)
    assert r["outcome"]["success"], (r["outcome"], "vision usable" if ok else "vision off", why)


@pytest.mark.slow
@pytest.mark.parametrize("shape", ["box", "cylinder", "sphere"])
def test_closed_loop_grasp_succeeds(shape):
    r = run_trial(TrialInputs(task="precision", seed=1, **SHAPES[shape]))
    _check_result_shape(r)
    _assert_grasped(r)
    assert r["outcome"]["lifted_mm"] > 30
    events = [e["event"] for e in r["events"]]
    for name in ("vision_done", "plan_chosen", "movement_onset", "contact", "lift", "done"):
        assert name in events
    assert r["plan"]["grip"] == ("tripod" if shape == "sphere" else "precision")
    for area in ("V1_L", "LIP_L", "CIP_L", "AIP_L", "PMv_L", "M1_L", "SI_L", "CB_R", "PFC_L"):
        assert r["activations"][area]["peak"] > 0, area


@pytest.mark.slow
def test_perturbed_trial_is_corrected_and_succeeds():
    r = run_trial(TrialInputs(task="precision", seed=2, perturb=(15.0, 0.0), **SHAPES["box"]))
    assert len(r["outcome"]["corrections"]) >= 1, r["outcome"]
    c = r["outcome"]["corrections"][0]
    assert abs(c["z_mm"]) > 5 or abs(c["alpha_deg"]) > 2 or c.get("missed")  # only over-threshold errors
    assert "correction" in [e["event"] for e in r["events"]] and "perturbed" in [e["event"] for e in r["events"]]
    _assert_grasped(r)
    # AIP takes the correction (cb -> AIP -> PMv): its level while the correction is carried out
    # exceeds its level while it only monitored the reach (on-line adjustment, Tunik 2005).
    t = r["timeseries"]["t_s"]
    aip = r["timeseries"]["modules"]["aip"]
    first = {e["event"]: e["t_s"] for e in reversed(r["events"])}
    reach = [a for ti, a in zip(t, aip) if first["movement_onset"] < ti < first["correction"]]
    adjusting = [a for ti, a in zip(t, aip) if first["correction"] < ti < first["lift"]]
    assert reach and adjusting and max(adjusting) > max(reach) + 0.1, (max(reach), max(adjusting))


def test_connectome_edit_changes_behaviour_without_code():
    base = dict(task="precision", execute=False, **SHAPES["sphere"])
    default = run_trial(TrialInputs(**base))
    cut = run_trial(TrialInputs(connectome="no-v4-cip", **base))
    assert cut["connectome"] == "no-v4-cip" and default["connectome"] == "default"
    assert default["plan"] is not None and default["plan"]["grip"] == "tripod"
    # Without V4 -> CIP the pose module analyses the sphere as a box: no tripod — either a box
    # grasp, or, when it finds no box corners, AIP's default power grip at the fixation point.
    assert cut["plan"] is None or cut["plan"]["grip"] != "tripod"
    assert cut["plan"] is None or cut["plan"]["estimate"]["kind"] == "box" or cut["plan"]["fallback"]


def test_out_of_reach_object_is_refused_by_the_inhibition_rule():
    # The experimenter moves the object 400 mm further away along the line of sight.
    r = run_trial(TrialInputs(object="box:60x60x120", distance_mm=450, slant_deg=30, view_deg=15, farther_mm=400.0))
    assert r["outcome"]["success"] is False
    assert r["outcome"]["failure"] == "out-of-reach", (r["outcome"], r["distance_mm"])
    assert "inhibited by lip" in r["outcome"]["detail"] and "mm from the shoulder" in r["outcome"]["detail"]
    assert r["recruitment"]["aip"]["inhibited_by"] == ["lip"]
    assert r["plan"] is None and r["activations"]["M1_L"]["peak"] == 0.0  # nothing moved toward it


@pytest.mark.slow
def test_power_grip_on_a_wide_box_presses_the_palm_and_lifts():
    """A 60 mm box is wider than the gap between the finger roots' links (46 mm): the palm's
    cushion reaches it, the fingers wrap, SI feels the palm (its array) and the grasp lifts."""
    r = run_trial(TrialInputs(task="power", object="box:60x60x120", distance_mm=600, slant_deg=30, view_deg=30, seed=1))
    assert r["plan"]["grip"] == "power"
    touch = r["outcome"]["touch"]
    assert touch["palm"] and touch["palm_force_n"] > 0.3, touch
    assert len(touch["fingers"]) == 3, touch
    _assert_grasped(r)


@pytest.mark.slow
def test_perturbed_power_grip_is_corrected_and_succeeds():
    r = run_trial(TrialInputs(task="power", object="cylinder:60x150", distance_mm=600, slant_deg=30, view_deg=30,
                              seed=2, perturb=(-15.0, 0.0)))
    power = [c for c in r["outcome"]["corrections"] if c.get("power")]
    assert power, r["outcome"]
    assert all(abs(c["z_mm"]) > 5 or c["advance_mm"] > 5 for c in power)  # only over-threshold errors
    assert r["outcome"]["touch"]["palm"], r["outcome"]["touch"]
    _assert_grasped(r)
