"""Full closed-loop trials on the real body and the real visual brain, asserted as rates.

A closed-loop trial's exact path depends on the machine: llvmpipe rasterises a little differently
on another CPU (and Mesa's softpipe, which the suite's second pass uses, differently again), so
the images, the estimates and every later step differ slightly. One seed's exact outcome is
therefore never asserted here. Each test runs a small batch of placements and asserts a rate
with a margin that says why; the mechanisms themselves (the forward model's corrections, the
palm re-approach, the programs) are tested on inputs we control in tests/brain/test_motor_modules.py.

The margins come from running the batches below on EGL/llvmpipe and on OSMesa/softpipe and from
bench_motor.py (docs/benchmarks.md): one failure in a batch of 6-8 is allowed, so a machine whose
trials fail at a few per cent still passes, while a broken loop (every trial failing, nothing
corrected) cannot.
"""
import concurrent.futures as cf
import math
import multiprocessing as mp

import pytest

from fri_app.brain.trial import TrialInputs, run_trial
from tests.brain.test_trial import SHAPES, check_result_shape

pytestmark = [pytest.mark.slow, pytest.mark.rendered]

UNPERTURBED = [
    dict(object="box:60x60x120", distance_mm=600, slant_deg=30, view_deg=30),
    dict(object="box:60x60x120", distance_mm=650, slant_deg=40, view_deg=35),
    dict(object="cylinder:60x150", distance_mm=650, slant_deg=20, view_deg=30),
    dict(object="cylinder:60x150", distance_mm=560, slant_deg=40, view_deg=25),
    dict(object="sphere:80", distance_mm=600, slant_deg=0, view_deg=30),
    dict(object="sphere:80", distance_mm=700, slant_deg=0, view_deg=30),
]
# 15-20 mm along the grasp axis after vision: always over the 5 mm threshold of (6.13).
PERTURBED = [
    dict(object="box:60x60x120", distance_mm=600, slant_deg=30, view_deg=30, perturb=(15.0, 0.0)),
    dict(object="box:60x60x120", distance_mm=650, slant_deg=40, view_deg=35, perturb=(-15.0, 0.0)),
    dict(object="box:60x60x120", distance_mm=560, slant_deg=20, view_deg=25, perturb=(20.0, 0.0)),
    dict(object="cylinder:60x150", distance_mm=650, slant_deg=20, view_deg=30, perturb=(15.0, 0.0)),
    dict(object="cylinder:60x150", distance_mm=600, slant_deg=30, view_deg=30, perturb=(-15.0, 0.0)),
    dict(object="box:40x80x100", distance_mm=600, slant_deg=30, view_deg=30, perturb=(-20.0, 0.0)),
]
# Objects wider than the gap between the finger roots' links (46 mm): the palm's cushion reaches them.
WIDE = [
    dict(object="box:60x60x120", distance_mm=600, slant_deg=30, view_deg=30),
    dict(object="box:70x70x130", distance_mm=650, slant_deg=30, view_deg=30),
    dict(object="box:60x60x120", distance_mm=560, slant_deg=20, view_deg=25),
    dict(object="cylinder:60x150", distance_mm=650, slant_deg=20, view_deg=30),
]
POWER_PERTURBED = [
    dict(object="cylinder:60x150", distance_mm=600, slant_deg=30, view_deg=30, perturb=(-15.0, 0.0)),
    dict(object="cylinder:60x150", distance_mm=650, slant_deg=20, view_deg=30, perturb=(-20.0, 0.0)),
    dict(object="cylinder:70x130", distance_mm=600, slant_deg=30, view_deg=30, perturb=(-20.0, 0.0)),
    dict(object="cylinder:60x150", distance_mm=560, slant_deg=40, view_deg=25, perturb=(20.0, 0.0)),
    dict(object="cylinder:70x130", distance_mm=650, slant_deg=20, view_deg=35, perturb=(15.0, 0.0)),
    dict(object="box:60x60x120", distance_mm=600, slant_deg=30, view_deg=30, perturb=(-20.0, 0.0)),
    dict(object="cylinder:60x150", distance_mm=700, slant_deg=25, view_deg=30, perturb=(-20.0, 0.0)),
    dict(object="cylinder:70x130", distance_mm=560, slant_deg=30, view_deg=30, perturb=(20.0, 0.0)),
]


def _run(kw: dict) -> dict:
    return run_trial(TrialInputs(**kw))


def _batch(jobs: list[dict]) -> list[dict]:
    with cf.ProcessPoolExecutor(max_workers=2, mp_context=mp.get_context("spawn")) as pool:
        return list(pool.map(_run, jobs))


@pytest.fixture(scope="module")
def unperturbed():
    return _batch([dict(kw, task="precision", seed=1) for kw in UNPERTURBED])


@pytest.fixture(scope="module")
def perturbed():
    return _batch([dict(kw, task="precision", seed=2) for kw in PERTURBED])


@pytest.fixture(scope="module")
def wide_power():
    return _batch([dict(kw, task="power", seed=1) for kw in WIDE])


@pytest.fixture(scope="module")
def perturbed_power():
    return _batch([dict(kw, task="power", seed=2) for kw in POWER_PERTURBED])


def _why(r: dict) -> str:
    """The estimate AIP planned from beside the truth: says whether vision or the motor side failed."""
    plan = r.get("plan")
    if plan is None:
        return f"no plan: {r['outcome']}"
    est, truth = plan["estimate"], r["truth"]
    err = math.dist(est["position_mm"], truth["pose"])
    return f"{truth['spec']}: {r['outcome'].get('failure')}; estimate {est['size_mm']} at {err:.0f} mm from the truth"


def _lifted(r: dict) -> bool:
    return bool(r["outcome"]["success"]) and r["outcome"]["lifted_mm"] > 30


def test_unperturbed_grasps_lift_at_least_five_of_six(unperturbed):
    for r in unperturbed:
        check_result_shape(r)
    lifted = [r for r in unperturbed if _lifted(r)]
    assert len(lifted) >= 5, [_why(r) for r in unperturbed if not _lifted(r)]
    for r in lifted:
        events = [e["event"] for e in r["events"]]
        for name in ("vision_done", "plan_chosen", "movement_onset", "contact", "lift", "done"):
            assert name in events, (r["truth"]["spec"], name)
        for area in ("V1_L", "LIP_L", "CIP_L", "AIP_L", "PMv_L", "M1_L", "SI_L", "CB_R", "PFC_L"):
            assert r["activations"][area]["peak"] > 0, (r["truth"]["spec"], area)
    # The grip follows the seen class: a tripod for spheres, a precision grip otherwise (§6.2.3).
    right_grip = [r for r in unperturbed if r["plan"] and r["plan"]["grip"]
                  == ("tripod" if r["truth"]["kind"] == "sphere" else "precision")]
    assert len(right_grip) >= 5, [(r["truth"]["spec"], (r["plan"] or {}).get("grip")) for r in unperturbed]


def test_perturbed_precision_grasps_are_corrected_and_lift_at_least_five_of_six(perturbed):
    good = [r for r in perturbed if r["outcome"]["corrections"] and _lifted(r)]
    assert len(good) >= 5, [(_why(r), r["outcome"]["corrections"]) for r in perturbed]
    for r in perturbed:
        events = [e["event"] for e in r["events"]]
        assert "perturbed" in events
        # Only over-threshold errors are corrected (6.12)-(6.13), on every trial and every machine.
        for c in r["outcome"]["corrections"]:
            assert abs(c["z_mm"]) > 5 or abs(c["alpha_deg"]) > 2 or c.get("missed") or c.get("power"), c
        if r["outcome"]["corrections"]:
            assert "correction" in events


def test_aip_works_harder_while_it_takes_a_correction_in_most_corrected_trials(perturbed):
    """AIP takes the correction (cb -> AIP -> PMv): its signal while the correction is carried out
    (the cerebellum's input and the motor-dominant units re-deriving the constraints) exceeds its
    signal while it only monitored the reach (on-line adjustment, Tunik 2005), by 0.015 — about half
    the smallest excess measured (0.029, on AIP's full-drive scale) — on at least 4 of the (at least
    5) corrected trials."""
    higher, seen = 0, []
    for r in perturbed:
        first = {e["event"]: e["t_s"] for e in reversed(r["events"])}
        if not {"movement_onset", "correction", "lift"} <= set(first):
            continue
        t, aip = r["timeseries"]["t_s"], r["timeseries"]["modules"]["aip_L"]
        reach = [a for ti, a in zip(t, aip) if first["movement_onset"] < ti < first["correction"]]
        adjusting = [a for ti, a in zip(t, aip) if first["correction"] < ti < first["lift"]]
        if reach and adjusting:
            seen.append((round(max(reach), 3), round(max(adjusting), 3)))
            higher += max(adjusting) > max(reach) + 0.015
    assert higher >= 4, seen


def test_power_grips_on_wide_objects_press_the_palm_and_lift_three_of_four(wide_power):
    def palm_grasp(r):
        touch = r["outcome"].get("touch") or {}
        return (r["plan"] and r["plan"]["grip"] == "power" and touch.get("palm")
                and touch.get("palm_force_n", 0) > 0.3 and len(touch.get("fingers", [])) == 3 and _lifted(r))
    good = [r for r in wide_power if palm_grasp(r)]
    assert len(good) >= 3, [(_why(r), r["outcome"].get("touch")) for r in wide_power]


def test_perturbed_power_grips_lift_at_least_seven_of_eight(perturbed_power):
    lifted = [r for r in perturbed_power if _lifted(r)]
    assert len(lifted) >= 7, [_why(r) for r in perturbed_power if not _lifted(r)]
    power = [c for r in perturbed_power for c in r["outcome"]["corrections"] if c.get("power")]
    # The palm re-approach is the forward model's answer to a palm-short contact; whether a given
    # 15-20 mm displacement leaves the palm short depends on how the fingers pulled the object,
    # i.e. on the trial's exact path (3 of 8 on llvmpipe, 4 of 8 on softpipe). That it happens
    # is asserted at least once; what it does is hand-worked in tests/brain/test_motor_modules.py.
    assert power, [r["outcome"]["corrections"] for r in perturbed_power]
    assert all(abs(c["z_mm"]) > 5 or c["advance_mm"] > 5 for c in power), power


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
    # The experimenter moves the object 400 mm further away along the line of sight: 850 mm from
    # the eyes, far past the rule's reach limit whatever a few millimetres of vergence error do.
    r = run_trial(TrialInputs(object="box:60x60x120", distance_mm=450, slant_deg=30, view_deg=15, farther_mm=400.0))
    assert r["outcome"]["success"] is False
    assert r["outcome"]["failure"] == "out-of-reach", (r["outcome"], r["distance_mm"])
    assert "inhibited by lip" in r["outcome"]["detail"] and "mm from the shoulder" in r["outcome"]["detail"]
    assert r["recruitment"]["aip"]["inhibited_by"] == ["lip"]
    assert r["plan"] is None and r["activations"]["M1_L"]["peak"] == 0.0  # nothing moved toward it


TOUCH = [
    dict(object="box:60x60x120", distance_mm=600, slant_deg=30, view_deg=30),
    dict(object="cylinder:50x120", distance_mm=650, slant_deg=20, view_deg=30),
    dict(object="box:40x80x100", distance_mm=550, slant_deg=45, view_deg=30),
    dict(object="cylinder:40x100", distance_mm=700, slant_deg=60, view_deg=30),
]


def test_touch_trials_reach_and_touch_without_a_grip_three_of_four():
    """The touch task: the palm reaches the object and feels it, the hand never closes, nothing is
    lifted. One miss in four is allowed (a machine whose vision places the object a little off)."""
    trials = _batch([dict(kw, task="touch", seed=1) for kw in TOUCH])
    for r in trials:
        check_result_shape(r)
        assert r["plan"]["grip"] == "none (touch)" and r["plan"]["touch_only"] is True
        assert not any(e["event"] == "lift" for e in r["events"])
        assert abs(r["outcome"]["lifted_mm"]) < 5.0
    touched = [r for r in trials if r["outcome"]["success"]]
    assert len(touched) >= 3, [(r["truth"]["spec"], r["outcome"]) for r in trials]
    for r in touched:
        assert r["outcome"]["reached"]["touched"] and r["outcome"]["reached"]["object_moved_mm"] < 20.0
