"""Hand-worked cases for PFC, AIP, BG, SI/SII and the cerebellum (book §6.2)."""
import math

import numpy as np
import pytest

from fri_app.brain.modules import aip as aip_mod
from fri_app.brain.modules import aip_units
from fri_app.brain.modules import pfc as pfc_mod
from fri_app.brain.modules.aip import AIP, HandModel, dominance, plan_grasp, tripod_spread_rad
from fri_app.brain.modules.bg import BG, select
from fri_app.brain.modules.cerebellum import Cerebellum, correction, rotation_error_rad, translation_error_mm
from fri_app.brain.modules.pfc import PFC, goal_for_task
from fri_app.brain.modules.si import SI, SII, read_pad
from fri_app.common.errors import UserError

HAND_POSE = {"position_mm": [300.0, 0.0, 300.0], "approach_dir": [1.0, 0.0, 0.0], "opposition_dir": [0.0, 1.0, 0.0]}


def box(size, yaw=0.0, kind="box", centre=(650.0, 0.0, None)):
    z = size[2] / 2.0 if centre[2] is None else centre[2]
    return {"kind": kind, "position_mm": [centre[0], centre[1], z], "yaw_deg": yaw, "size_mm": list(size)}


# -- cerebellum (6.12)/(6.13) ---------------------------------------------------------------
def test_corrections_hand_worked():
    # e = (30, 40, 44) mm, i = 50 mm: α = atan(4/50) = 4.574°, z = ½(42 − 30) = 6 mm.
    assert math.degrees(rotation_error_rad(40, 44, 50)) == pytest.approx(4.5739, abs=1e-3)
    assert translation_error_mm(30, 40, 44) == pytest.approx(6.0)
    c = correction({"e1": 30, "e2": 40, "e3": 44}, 50)
    assert c["rotate"] and c["translate"] and c["needed"]
    # (40, 40, 41): α = 1.15° < 2°, z = 0.25 mm < 5 mm → no correction.
    c = correction({"e1": 40, "e2": 40, "e3": 41}, 50)
    assert not c["needed"] and c["apply_alpha_deg"] == 0.0 and c["apply_z_mm"] == 0.0
    # Only the component over threshold is applied: (30, 40, 40) → z = 5.0 is not > 5.
    c = correction({"e1": 29, "e2": 40, "e3": 40}, 50)
    assert c["translate"] and not c["rotate"] and c["apply_z_mm"] == pytest.approx(5.5)
    out, rec = Cerebellum().work(extensions_mm={"e1": 30, "e2": 40, "e3": 44}, inter_finger_mm=50)
    quiet_out, quiet = Cerebellum().work(extensions_mm={"e1": 40, "e2": 40, "e3": 40}, inter_finger_mm=50)
    assert "correction" in out and "correction" not in quiet_out
    assert rec.level > quiet.level == 0.0 and rec.key == "CB_R"


# -- AIP ------------------------------------------------------------------------------------
def test_tripod_spread_matches_6_11():
    # θ = (D − i)/D with i = 50 mm: Fig. 6.16's spheres of 80, 130, 180 mm.
    assert [round(tripod_spread_rad(d, 50), 4) for d in (80, 130, 180)] == [0.375, 0.6154, 0.7222]
    assert tripod_spread_rad(40, 50) == 0.0


def test_dominance_thresholds():
    assert dominance(0.8, 0.2) == "sos" and dominance(0.1, 0.6) == "aos"
    assert dominance(0.5, 0.45) == "neutral" and dominance(None, 0.9) == "neutral"


def test_power_plan_is_one_centre_of_mass_candidate_with_least_rotation():
    p = plan_grasp(goal=goal_for_task("power"), estimate=box((60, 60, 120), yaw=30), hand_pose=HAND_POSE)
    (cand,) = p["candidates"]
    assert cand.grip == "palm" and p["criteria"] == ["com", "cost"]
    np.testing.assert_allclose(cand.grasp_point_mm, [650, 0, 60])
    np.testing.assert_allclose(cand.approach_dir, [1, 0, 0], atol=1e-9)  # straight at the object
    np.testing.assert_allclose(cand.opposition_dir, [0, 1, 0], atol=1e-9)  # no wrist rotation


def test_standing_cylinder_aos_gives_side_grasps_through_the_centre():
    p = plan_grasp(goal=goal_for_task("precision"), estimate=box((60, 60, 160), kind="cylinder"),
                   hand_pose=HAND_POSE, sos=0.1, aos=0.6)
    assert p["dominance"] == "aos"
    assert {c.approach for c in p["candidates"]} == {"side"}
    best = max(p["candidates"], key=lambda c: c.total)
    np.testing.assert_allclose(best.approach_dir, [1, 0, 0], atol=1e-9)  # straightest path wins
    np.testing.assert_allclose(best.grasp_point_mm, [650, 0, 80])  # fingertips level with the centre


def test_lying_aos_object_is_grasped_from_above_across_its_long_axis():
    p = plan_grasp(goal=goal_for_task("precision"), estimate=box((200, 50, 50), yaw=20),
                   hand_pose=HAND_POSE, sos=0.1, aos=0.5)
    assert {c.approach for c in p["candidates"]} == {"above"}
    long_axis = np.array([math.cos(math.radians(20)), math.sin(math.radians(20)), 0.0])
    for c in p["candidates"]:
        assert abs(float(c.opposition_dir @ long_axis)) < 0.1


def test_sos_flat_standing_box_opposes_across_the_thin_dimension():
    p = plan_grasp(goal=goal_for_task("precision"), estimate=box((30, 120, 120), yaw=0),
                   hand_pose=HAND_POSE, sos=0.7, aos=0.1)
    assert p["candidates"]
    for c in p["candidates"]:
        assert abs(c.opposition_dir[0]) > 0.9 and c.width_mm == 30


def test_sphere_is_a_tripod_from_above_with_the_6_11_spread():
    p = plan_grasp(goal=goal_for_task("precision"), estimate=box((80, 80, 80), kind="sphere"),
                   hand_pose=HAND_POSE, sos=0.4, aos=0.4, hand=HandModel(inter_finger_mm=50))
    assert {c.grip for c in p["candidates"]} == {"tripod"}
    assert all(c.spread_rad == pytest.approx(0.375) for c in p["candidates"])


def test_knowledge_biases_weights_by_confidence():
    heavy = {"identity": "brick", "confidence": 0.9, "mass_kg": 2.0}
    light = {"identity": "cup", "confidence": 0.9, "mass_kg": 0.1}
    w_heavy, style_heavy = aip_mod.criteria_weights(heavy)
    w_light, _ = aip_mod.criteria_weights(light)
    w_none, style_none = aip_mod.criteria_weights(None)
    assert w_heavy["com"] > w_none["com"] and w_light["margin"] > w_none["margin"]
    assert style_none["initial_force_n"] < style_heavy["initial_force_n"]
    assert style_none["speed_scale"] < style_heavy["speed_scale"]  # unknown → slower


def _aip_level(visual_features, candidates=(), n_constraints=0, correction_work=0.0):
    """AIP's mean rate, rebuilt from its unit classes."""
    rates = aip_units.population(aip_units.visual_dominant_rates(visual_features),
                                 aip_units.visuomotor_rates(candidates),
                                 aip_units.motor_dominant_rates(n_constraints, correction_work))
    return float(np.mean(rates))


def test_aip_level_is_its_units_mean_rate_never_the_task_name(monkeypatch):
    est = box((60, 60, 120), yaw=25)
    aip = AIP()
    levels = {}
    for task in ("precision", "power"):
        goal = PFC().work(task=task)[0]["goal"]
        out, rec = aip.work(goal=goal, estimate=est, hand_pose=HAND_POSE, sos=0.3, aos=0.5)
        q = rec.quantities
        assert q["work"] == q["candidates"] * q["criteria"] + q["features"]
        assert rec.level == pytest.approx(_aip_level({"size_mm": out["size_mm"], "sos": 0.3, "aos": 0.5},
                                                     out["candidates"]), abs=1e-9)
        levels[task] = rec.level
    # More candidates scored on more criteria engage more units (an outcome of planning, not a rule).
    assert levels["precision"] > levels["power"]
    # Rename the tasks at PFC's input: AIP sees the same demands, so the same level.
    renamed = {"pinch": pfc_mod.TASKS["precision"], "whole-hand": pfc_mod.TASKS["power"], "view": None}
    monkeypatch.setattr(pfc_mod, "TASKS", renamed)
    goal = PFC().work(task="pinch")[0]["goal"]
    assert aip.work(goal=goal, estimate=est, hand_pose=HAND_POSE, sos=0.3, aos=0.5)[1].level == levels["precision"]
    with pytest.raises(UserError):
        PFC().work(task="precision")
    # Swap the demands under the names: the "precision" label with power's demands plans like power.
    monkeypatch.setattr(pfc_mod, "TASKS", {"precision": renamed["whole-hand"], "power": renamed["pinch"], "view": None})
    goal = PFC().work(task="precision")[0]["goal"]
    assert aip.work(goal=goal, estimate=est, hand_pose=HAND_POSE, sos=0.3, aos=0.5)[1].level == levels["power"]


def test_aip_power_grip_activity_depends_on_the_object():
    """A power grip's plan still scores the object: its size drives the visual-dominant units and
    the criteria's scores the visuomotor ones, so two objects give two levels."""
    goal = goal_for_task("power")
    small = AIP().work(goal=goal, estimate=box((40, 40, 60)), hand_pose=HAND_POSE, sos=0.1, aos=0.2)[1]
    large = AIP().work(goal=goal, estimate=box((100, 80, 80)), hand_pose=HAND_POSE, sos=0.6, aos=0.0)[1]
    assert small.quantities["candidates"] == large.quantities["candidates"] == 1
    assert abs(small.level - large.level) > 0.005
    assert small.quantities["visual_dominant"] != large.quantities["visual_dominant"]


def test_aip_visual_dominant_units_answer_when_only_viewing():
    aip = AIP()
    out, rec = aip.attend(goal=None, features={"size_mm": [60, 60, 120], "sos": 0.2, "aos": 0.4})
    assert rec.level > 0.0 and rec.quantities["visuomotor"] == 0.0 and "shape_request" not in out
    assert out["object"]["size_mm"] == [60, 60, 120]
    blind = AIP().attend(goal=None, features=None)[1]
    assert blind.level == 0.0


def test_view_task_holds_no_goal_and_pfc_load_is_computed():
    out, rec = PFC().work(task="view")
    assert "goal" not in out and out["looking"]
    out_p, rec_p = PFC().work(task="precision")
    out_w, rec_w = PFC().work(task="power")
    assert rec.level < rec_p.level == rec_w.level  # as many demands held, each by its own units
    # Control units answer to uncertainty: a well-recognised object needs less control.
    sure = PFC().work(task="power", identity_confidence=0.95, class_confidence={"box": 0.9})[1]
    unsure = PFC().work(task="power", identity_confidence=0.2, class_confidence={"box": 0.4})[1]
    assert unsure.level > sure.level
    with pytest.raises(UserError, match="unknown task"):
        goal_for_task("juggle")


# -- BG ---------------------------------------------------------------------------------------
def test_bg_selects_the_best_and_competition_drives_its_level():
    idx, probs, h = select([0.5, 0.9, 0.5])
    assert idx == 1 and probs[1] > 0.99 and h < 0.1
    idx, probs, h = select([0.8, 0.8])
    assert idx == 0 and h == pytest.approx(1.0)
    close = BG().work(candidates=[{"total": 0.80}, {"total": 0.79}, {"total": 0.78}])[1]
    clear = BG().work(candidates=[{"total": 0.90}, {"total": 0.20}, {"total": 0.10}])[1]
    lone = BG().work(candidates=[{"total": 0.90}])[1]
    assert close.level > clear.level and close.level > lone.level
    out, _ = BG().work(candidates=[{"total": 0.0}])
    assert out["chosen"] is None


# -- SI / SII ---------------------------------------------------------------------------------
def test_si_reads_pads_and_sii_detects_slip():
    pad = np.zeros((8, 5))
    pad[2, 1] = 1.0
    pad[2, 3] = 1.0
    r = read_pad(pad)
    assert r["contact"] and r["force_n"] == 2.0 and r["active_cells"] == 2 and r["centroid"] == [2.0, 2.0]
    empty = {"f1": np.zeros((8, 5)), "f2": np.zeros((8, 5)), "f3": np.zeros((8, 5)), "palm": np.zeros((4, 4))}
    touch = {"f1": pad * 2, "f2": pad, "f3": pad, "palm": np.zeros((4, 4))}
    out0, rec0 = SI().work(tactile=empty)
    out1, rec1 = SI().work(tactile=touch)
    assert out0["contacts"] == [] and out1["contacts"] == ["f1", "f2", "f3"] and rec1.level > rec0.level == 0.0
    sii = SII()
    a, _ = sii.work(si=out1)
    assert a["grip_contacts"] == 3 and a["balance"] == pytest.approx(1.0) and a["slip"] == 0.0
    lost = {"f1": pad * 2, "f2": pad, "f3": np.zeros((8, 5)), "palm": np.zeros((4, 4))}
    b, rec = sii.work(si=SI().work(tactile=lost)[0])
    assert b["slip"] >= 1.0 and rec.quantities["slip"] >= 1.0


# -- PMv / M1 ---------------------------------------------------------------------------------
def test_pmv_program_via_posture_and_correction_geometry():
    from fri_app.brain.modules.m1 import motor_drive
    from fri_app.brain.modules.pmv import ReachModel, build_program, corrected, hand_rotation

    rot = hand_rotation([1, 0, 0], [0, 1, 0])
    np.testing.assert_allclose(rot, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12)  # x = y × z
    chosen = {"grip": "pad", "approach": "side", "approach_dir": [1.0, 0.0, 0.0], "opposition_dir": [0.0, 1.0, 0.0],
              "grasp_point_mm": [700.0, 0.0, 60.0], "width_mm": 60.0, "spread_rad": 0.0}
    est = {"size_mm": [60.0, 60.0, 120.0], "yaw_deg": 0.0}
    reach = ReachModel(pad_depth_mm=100.0, via_clearance_mm=60.0, safety_margin_mm=20.0)
    prog = build_program(chosen, est, {"speed_scale": 0.5}, reach)
    # Fingertip pads level with the grasp point: the palm 100 mm before it on the approach line.
    np.testing.assert_allclose(prog["final_mm"], [600.0, 0.0, 60.0])
    # Via-posture: half the depth (30) + safety margin (20) + pads (100) + clearance (60) = 210 mm.
    np.testing.assert_allclose(prog["via_mm"], [490.0, 0.0, 60.0])
    assert [s["op"] for s in prog["steps"]] == ["open", "spread", "move", "approach", "close"]
    assert prog["steps"][3]["speed_mm_s"] == pytest.approx(0.5 * reach.approach_speed_mm_s)  # conservative
    # Correction: z = +6 mm moves the palm 6 mm toward the fingers (hand +y); α = +4° turns the
    # hand by −4° about its approach axis (toward finger 2, the shorter one).
    new = corrected(prog, alpha_deg=4.0, z_mm=6.0, reach=reach)
    turned = np.asarray(new["rotation"])
    np.testing.assert_allclose(turned[:, 2], [1, 0, 0], atol=1e-12)  # same approach axis
    assert math.degrees(math.atan2(turned[2, 1], turned[1, 1])) == pytest.approx(-4.0)
    np.testing.assert_allclose(new["final_mm"], np.array([600.0, 0.0, 60.0]) + 6.0 * turned[:, 1])
    assert motor_drive([0] * 7, [0] * 7, [0] * 3, [0] * 3, 0.05) == 0.0
    assert motor_drive([0] * 7, [0.04] + [0] * 6, [0] * 3, [0] * 3, 0.05) > 0.5


def test_location_from_lip_fixation_and_cip_shape_hand_worked():
    from fri_app.brain.modules.aip import locate_from_fixation, usable_size

    eye = [0.0, 0.0, 300.0]
    # A 60×40×100 box at yaw 0 seen from −x: P is its footprint corner nearest the eye, so the
    # centre is half the width behind P along +x and half the depth aside, at half the height.
    p = [600.0, 0.0, 0.0]
    centre = locate_from_fixation({"kind": "box", "yaw_deg": 0.0}, p, eye, (60.0, 40.0, 100.0))
    assert centre[0] == pytest.approx(630.0) and abs(centre[1]) == pytest.approx(20.0)
    assert centre[2] == pytest.approx(50.0)
    # A standing cylinder (D 60): P is the rim point facing the eye, the axis 30 mm behind it.
    c = locate_from_fixation({"kind": "cylinder"}, p, eye, (60.0, 60.0, 150.0))
    np.testing.assert_allclose(c, [630.0, 0.0, 75.0], atol=1e-9)
    # A sphere: vergence on its centroid fixates its centre.
    np.testing.assert_allclose(locate_from_fixation({"kind": "sphere"}, [600, 0, 40], eye, (80, 80, 80)), [600, 0, 40])
    # Unmeasured dimensions take the median of the measured ones.
    assert usable_size([float("nan"), 60.0, 120.0]) == ((90.0, 60.0, 120.0), True)
    assert usable_size([50.0, 40.0, 30.0]) == ((50.0, 40.0, 30.0), False)
    assert usable_size(None) == ((60.0, 60.0, 60.0), True)


def test_gaze_on_the_table_plane_and_vergence_point_hand_worked():
    from fri_app.brain.trial import fixation_point_mm, table_point_mm

    # Two eyes 65 mm apart, 300 mm above the table, both axes aimed at (300, 0, 0).
    left, right = np.array([0.0, 32.5, 300.0]), np.array([0.0, -32.5, 300.0])
    target = np.array([300.0, 0.0, 0.0])
    dirs = {k: ((target - p) / np.linalg.norm(target - p)).tolist() for k, p in (("left", left), ("right", right))}
    prop = {"cameras": {"left": {"position_mm": left.tolist()}, "right": {"position_mm": right.tolist()}},
            "eye_direction": dirs, "cyclopean_position_mm": [0.0, 0.0, 300.0]}
    np.testing.assert_allclose(table_point_mm(prop), target, atol=1e-9)
    point, eye = fixation_point_mm(prop)
    np.testing.assert_allclose(point, target, atol=1e-9)
    # Looking level (no declination) gives no table point; parallel axes give no vergence point.
    level = dict(prop, eye_direction={"left": [1.0, 0.0, 0.0], "right": [1.0, 0.0, 0.0]})
    assert table_point_mm(level) is None and fixation_point_mm(level) is None


# -- the power grip: SI's palm and links, the cerebellum's enclosure model, PMv's program ---------
def test_si_palm_centre_of_pressure_and_links_hand_worked():
    from fri_app.brain.modules.si import palm_centroid_mm

    palm = np.zeros((6, 6))
    palm[4, 2] = 1.0  # row 4 of 6 over 40 mm along y: (4.5/6)·40 − 20 = +10 mm; column 2 of 6 over 60 mm: −5 mm
    np.testing.assert_allclose(palm_centroid_mm(palm), [-5.0, 10.0])
    palm[0, 2] = palm[5, 2] = 1.0  # pressure from edge to edge along y: the face covers the palm
    assert palm_centroid_mm(palm)[1] == 0.0
    assert palm_centroid_mm(np.zeros((6, 6))) is None
    prox = np.zeros((8, 3))
    prox[2, 1] = 0.8
    out, rec = SI().work(tactile={"f1": np.zeros((8, 5)), "f2": np.full((8, 5), 0.05), "f3": np.zeros((8, 5)),
                                  "palm": np.zeros((6, 6)), "f1_prox": prox, "f2_prox": np.zeros((8, 3)),
                                  "f3_prox": np.zeros((8, 3))})
    assert out["links"]["f1"] == {"dist": False, "prox": True} and out["links"]["f2"] == {"dist": True, "prox": False}
    assert out["touching"] == ["f1", "f2"] and out["wrap_links"] == 2 and out["contacts"] == ["f2"]
    assert out["palm_centroid_mm"] is None and rec.quantities["wrap_links"] == 2


def test_power_forward_model_corrections_hand_worked():
    cb = Cerebellum()
    ext = {"e1": 40.0, "e2": 40.0, "e3": 40.0}
    full = {"palm": True, "e1": True, "e2": True, "e3": True}
    # Palm, three fingers: nothing to correct whatever the palm's centre of pressure says.
    out, quiet = cb.work(extensions_mm=ext, inter_finger_mm=52, expect="enclosure", contacts=full,
                         palm_centroid_mm=[0.0, 9.0], round_object=True)
    assert "correction" not in out
    # The palm 12 mm short of the object (from the proximal links' contacts): re-approach by 12 mm
    # with the fingers kept round the object; 3 mm is under the 5 mm threshold.
    out, rec = cb.work(extensions_mm=ext, inter_finger_mm=52, expect="enclosure", contacts=dict(full, palm=False),
                       palm_gap_mm=12.0)
    c = out["correction"]
    assert c["power"] and c["advance_mm"] == 12.0 and c["keep_closed"] and c["apply_z_mm"] == 0.0
    assert rec.level > quiet.level
    out, _ = cb.work(extensions_mm=ext, inter_finger_mm=52, expect="enclosure", contacts=dict(full, palm=False),
                     palm_gap_mm=3.0)
    assert "correction" not in out
    # The gap unknown (no proximal contact): the search step.
    out, _ = cb.work(extensions_mm=ext, inter_finger_mm=52, expect="enclosure", contacts=dict(full, palm=False))
    assert out["correction"]["advance_mm"] == 10.0
    # A round object 8 mm toward the fingers on the palm and finger 3 empty: shift 8 mm along +y;
    # the same offset on a box says nothing (its edge need not be its centre line).
    part = dict(full, e3=False)
    out, _ = cb.work(extensions_mm=ext, inter_finger_mm=52, expect="enclosure", contacts=part,
                     palm_centroid_mm=[3.0, 8.0], round_object=True)
    c = out["correction"]
    assert c["z_mm"] == 8.0 and c["shift_x_mm"] == 0.0 and not c["keep_closed"] and c["advance_mm"] == 0.0
    out, _ = cb.work(extensions_mm=ext, inter_finger_mm=52, expect="enclosure", contacts=part,
                     palm_centroid_mm=[3.0, 8.0], round_object=False)
    assert "correction" not in out
    # No finger touched: the object is further along (the search), hand opened again.
    out, _ = cb.work(extensions_mm=ext, inter_finger_mm=52, expect="enclosure",
                     contacts={"palm": False, "e1": False, "e2": False, "e3": False})
    corr = out["correction"]
    assert corr["missed"] and corr["advance_mm"] == 30.0 and not corr["keep_closed"]
    # PMv's efference copy says the palm could not be brought to the object: no palm expected.
    out, _ = cb.work(extensions_mm=ext, inter_finger_mm=52, expect="enclosure", contacts=dict(full, palm=False),
                     palm_gap_mm=20.0, expect_palm=False)
    assert "correction" not in out and out["comparison"]["missing"] == []


def test_power_program_opens_fully_stops_on_the_palm_and_presses_only_wide_objects():
    from fri_app.brain.modules.pmv import ReachModel, build_program, corrected

    reach = ReachModel(pad_depth_mm=100.0, via_clearance_mm=60.0, safety_margin_mm=20.0)
    chosen = {"grip": "palm", "approach": "side", "approach_dir": [1.0, 0.0, 0.0], "opposition_dir": [0.0, 1.0, 0.0],
              "grasp_point_mm": [700.0, 0.0, 60.0], "width_mm": 60.0, "spread_rad": 0.0}
    prog = build_program(chosen, {"size_mm": [60.0, 60.0, 120.0], "yaw_deg": 0.0}, {}, reach)
    steps = {s["op"]: s for s in prog["steps"]}
    assert steps["open"]["flex_rad"] == reach.power_open_flex_rad and steps["close"]["wrap"]
    # the cushion (20 mm) at the near face (30 mm before the centre), aiming 25 mm past it
    np.testing.assert_allclose(prog["final_mm"], [700.0 - 30.0 - 20.0 + 25.0, 0.0, 60.0])
    assert steps["approach"]["stop_on_palm_contact"] and steps["approach"]["press_mm"] == reach.power_press_mm
    assert prog["expect_palm"]
    narrow = build_program(dict(chosen, width_mm=40.0), {"size_mm": [40.0, 40.0, 120.0], "yaw_deg": 0.0}, {}, reach)
    assert next(s for s in narrow["steps"] if s["op"] == "approach")["press_mm"] == 0.0
    # From above onto a 50 mm high box the fingertips must clear the table: the palm stays above
    # the top, and the program says so.
    above = dict(chosen, approach="above", approach_dir=[0.0, 0.0, -1.0], grasp_point_mm=[700.0, 0.0, 25.0])
    low = build_program(above, {"size_mm": [100.0, 50.0, 50.0], "yaw_deg": 0.0}, {}, reach)
    assert low["final_mm"][2] == pytest.approx(reach.open_tip_depth_mm + reach.tip_clearance_mm)
    assert not low["expect_palm"]
    # Palm short: re-approach 12 mm with the fingers closed (no opening), then close again.
    again = corrected(prog, 0.0, 0.0, reach, advance_mm=12.0, keep_closed=True)
    assert [s["op"] for s in again["steps"]] == ["readvance", "close"] and again["steps"][0]["advance_mm"] == 12.0
    # Off centre: open, straight back out, shift, approach to the palm again.
    shifted = corrected(prog, 0.0, 8.0, reach)
    assert [s["op"] for s in shifted["steps"]] == ["open", "retreat", "move", "approach", "close"]


def test_palm_gap_from_where_the_proximal_links_feel_the_object():
    from fri_app.brain.trial import palm_gap_mm

    # Row 3.5 of 8 (from the distal end) on a link of skin 5–70 mm from the root: 70 − 4/8·65 =
    # 37.5 mm along the link; flexion 0.2 rad: 37.5·cos 0.2 = 36.75 mm ahead of the palm face;
    # less the 20 mm cushion: 16.75 mm.
    si = {"pads": {"f1_prox": {"contact": True, "centroid": [3.5, 1.0]}, "f2_prox": {"contact": False}}}
    gap = palm_gap_mm(si, {"finger_flexion_rad": {"e1": 0.2, "e2": 0.0, "e3": 0.0}})
    assert gap == pytest.approx(37.5 * math.cos(0.2) - 20.0)
    assert palm_gap_mm({"pads": {}}, {"finger_flexion_rad": {}}) is None


def test_aip_taking_a_correction_is_work_that_grows_with_the_correction():
    chosen = {"grip": "precision", "approach": "side"}
    aip = AIP("L")
    monitor = aip.monitor(chosen=chosen).level
    small = aip.monitor(chosen=chosen, correction={"apply_alpha_deg": 0.0, "apply_z_mm": 6.0}).level
    big = aip.monitor(chosen=chosen, correction={"apply_alpha_deg": 8.0, "apply_z_mm": 20.0}).level
    assert monitor < small < big < 1.0
    # hand-worked: a side precision grip has 4 constraints (3 contacts + the opposition axis); a
    # 6 mm z correction adds 2*4 + 6/5 = 9.2 of work, shared by the 4 motor-dominant units.
    assert small == pytest.approx(_aip_level(None, (), 4, 9.2))
    assert aip_mod.correction_work(None, 4) == 0.0


def test_m1_units_are_cosine_tuned_to_the_movement_and_their_mean_is_its_drive():
    from fri_app.brain.modules.m1 import M1, PREFERRED, motor_drive, tuned_rates, velocity

    rng = np.random.default_rng(0)
    for _ in range(50):
        q0, f0 = rng.normal(0, 1, 7), rng.normal(0, 1, 3)
        dq, df = rng.normal(0, 0.02, 7) * rng.uniform(0.1, 5), rng.normal(0, 0.05, 3)
        d = motor_drive(q0, q0 + dq, f0, f0 + df, 0.05)
        v = velocity(q0, q0 + dq, f0, f0 + df, 0.05)
        r = tuned_rates(d, v)
        assert r.mean() == pytest.approx(d, abs=1e-12) and r.min() >= -1e-12 and r.max() <= 1 + 1e-12
        # each unit's rate is linear in the cosine to its preferred direction (Georgopoulos 1982)
        cos = PREFERRED @ (v / np.linalg.norm(v))
        slope, intercept = np.polyfit(cos, r, 1)
        assert intercept == pytest.approx(d) and np.allclose(r, intercept + slope * cos)
        # the population vector points along the movement
        pv = (r - r.mean()) @ PREFERRED
        assert pv @ v / (np.linalg.norm(pv) * np.linalg.norm(v)) == pytest.approx(1.0)
    # the same speed in another direction: another pattern, the same level
    a = tuned_rates(0.4, np.eye(10)[0])
    b = tuned_rates(0.4, np.eye(10)[3])
    assert a.mean() == pytest.approx(b.mean()) and not np.allclose(a, b)
    assert not tuned_rates(0.0, np.zeros(10)).any()
    m1 = M1()
    m1.observe({"joint_angles_rad": [0.0] * 7, "finger_flexion_rad": {"e1": 0, "e2": 0, "e3": 0}}, 0.0)
    rec = m1.observe({"joint_angles_rad": [0.03] + [0.0] * 6, "finger_flexion_rad": {"e1": 0, "e2": 0, "e3": 0}},
                     0.05)
    assert rec.level == pytest.approx(rec.quantities["drive"], abs=1e-4) and rec.quantities["units"] == 60
    assert 0 < rec.quantities["active_units"] < 60
