"""The visual brain's equations against hand-worked values (Chapter 5, §6.1)."""
import math

import numpy as np
import pytest

from fri_app.brain.modules import cip, lip, v4

I = 65.0  # noqa: E741 — the book's interocular distance I (mm)


def _eye_tangents(x, z):
    """Head-frame tangents of point (x, z) from the left (x = −I/2) and right (x = +I/2) eyes."""
    return (x + I / 2) / z, (x - I / 2) / z


def test_distance_and_nearness_from_vergence():
    gamma = lip.vergence_from_distance(600.0, I)
    assert lip.distance_from_vergence(gamma, I) == pytest.approx(600.0)
    assert lip.nearness_from_vergence(gamma) == pytest.approx(I / 600.0)
    # (5.2): nearness is 1 at the maximum vergence 0.927 rad, where d = I
    assert lip.nearness_from_vergence(lip.GAMMA_MAX_RAD) == pytest.approx(1.0)
    assert lip.GAMMA_MAX_RAD == pytest.approx(0.927, abs=1e-3)
    assert lip.distance_from_vergence(lip.GAMMA_MAX_RAD, I) == pytest.approx(I)


@pytest.mark.parametrize("theta_deg", [10.0, 30.0, 55.0, 70.0])
@pytest.mark.parametrize("d", [450.0, 850.0])
def test_stereo_slant_exact_and_biological_forms_agree(theta_deg, d):
    t = math.radians(theta_deg)
    xq, zq = 100 * math.cos(t), d + 100 * math.sin(t)
    lp, rp = _eye_tangents(0.0, d)
    lq, rq = _eye_tangents(xq, zq)
    assert math.degrees(cip.stereo_slant_exact(lp, rp, lq, rq)) == pytest.approx(theta_deg, abs=1e-9)
    rel, near, sep = cip.stereo_terms(lp, rp, lq, rq)
    assert near == pytest.approx(I / d)  # (5.2) with P fixated
    assert math.degrees(cip.stereo_slant(rel, near, sep)) == pytest.approx(theta_deg, abs=1e-9)
    # (5.3) holds for a reference point off the line of sight too
    lp2, rp2 = _eye_tangents(40.0, d)
    lq2, rq2 = _eye_tangents(40.0 + xq, zq)
    assert math.degrees(cip.stereo_slant_exact(lp2, rp2, lq2, rq2)) == pytest.approx(theta_deg, abs=1e-9)


def test_small_angle_approximation_distorts_slant_as_fig_5_6():
    """Fig. 5.5/5.6: P at (0, 30) cm; approximating tan α by α distorts θ badly near the eyes."""
    d = 300.0
    worst = 0.0
    for xq in np.linspace(-200, 200, 9):
        for zq in np.linspace(100, 600, 11):
            if abs(xq) < 1:
                continue
            lp, rp = _eye_tangents(0.0, d)
            lq, rq = _eye_tangents(xq, zq)
            exact = math.degrees(cip.stereo_slant_exact(lp, rp, lq, rq))
            small = [math.atan(t) for t in (lp, rp, lq, rq)]
            approx = math.degrees(cip.stereo_slant_small_angle(*small))
            truth = math.degrees(math.atan2(zq - d, xq))
            assert abs((truth - exact + 90.0) % 180.0 - 90.0) < 1e-6
            worst = max(worst, abs(exact - approx))
    assert worst > 10.0  # "unacceptably wrong estimations"


@pytest.mark.parametrize("theta_deg", [10.0, 40.0, 70.0])
def test_perspective_slant_exact_with_tangents(theta_deg):
    t = math.radians(theta_deg)
    d, h = 600.0, 80.0
    for xp in (0.0, 30.0):  # P on and off the line of sight
        xq, zq = xp + 120 * math.cos(t), d + 120 * math.sin(t)
        est = cip.perspective_slant(h / d, h / zq, xp / d, xq / zq)
        assert math.degrees(est) == pytest.approx(theta_deg, abs=1e-9)
    # literal (5.8) with P fixated: |θ| from pd / separation
    pd = cip.perspective_disparity(h / d, h / (d + 120 * math.sin(t)))
    sep = 120 * math.cos(t) / (d + 120 * math.sin(t))
    assert abs(math.degrees(cip.perspective_slant_book(pd, sep))) == pytest.approx(theta_deg, abs=1e-9)


def test_sos_and_aos_book_values():
    # (6.5) at a = b = 200, c = 20 (Fig. 6.6): 1 − 0 − 0.03·20/400 − 0.5/(1 + e^5.2)
    assert cip.sos_response(200, 200, 20) == pytest.approx(1 - 0.0015 - 0.5 / (1 + math.exp(5.2)), abs=1e-12)
    assert cip.sos_response(200, 200, 20) == pytest.approx(0.99576, abs=1e-4)
    # asymmetry with k_s = 2 vs the robot's k_s = 1
    expected = 1 - (1 / 3) ** 2 - 0.03 * 20 / 300 - 0.5 / (1 + math.exp(5.2))
    assert cip.sos_response(200, 100, 20, k_s=2) == pytest.approx(expected)
    assert cip.sos_response(200, 100, 20, k_s=1) < cip.sos_response(200, 100, 20, k_s=2)
    # thickness beyond H inhibits strongly: the sigmoid is 0.5 at c = H
    assert cip.sos_response(200, 200, 150) == pytest.approx(1 - 0.03 * 150 / 400 - 0.25)
    # (6.10) at a = b = 80, c = 300 (Fig. 6.7b)
    assert cip.aos_response(80, 80, 300) == pytest.approx(1 - 0.37 * 80 / 300 - 0.5 / (1 + math.exp(2.8)), abs=1e-12)
    assert cip.aos_response(80, 80, 300) == pytest.approx(0.87267, abs=1e-4)
    # AOS grows with length, falls with width (Fig. 6.7)
    assert cip.aos_response(80, 80, 400) > cip.aos_response(80, 80, 200)
    assert cip.aos_response(40, 40, 300) > cip.aos_response(120, 120, 300)
    # the robot's mapping: flat box → SOS, long box → AOS
    sos_flat, aos_flat = cip.sos_aos_from_size((120, 120, 20))
    sos_long, aos_long = cip.sos_aos_from_size((40, 40, 250))
    assert sos_flat > aos_flat and aos_long > sos_long


# NIST/SEMATECH e-Handbook §1.3.5.17.3 (Rosner's data): the generalised ESD test finds 3 outliers at α = 0.05.
ROSNER_DATA = [-0.25, 0.68, 0.94, 1.15, 1.20, 1.26, 1.26, 1.34, 1.38, 1.43, 1.49, 1.49, 1.55, 1.56, 1.58,
               1.65, 1.69, 1.70, 1.76, 1.77, 1.81, 1.91, 1.94, 1.96, 1.99, 2.06, 2.09, 2.10, 2.14, 2.15,
               2.23, 2.24, 2.26, 2.35, 2.37, 2.40, 2.47, 2.54, 2.62, 2.64, 2.90, 2.92, 2.92, 2.93, 3.21,
               3.26, 3.30, 3.59, 3.68, 4.30, 4.64, 5.34, 5.42, 6.01]


def test_rosner_on_a_known_outlier_set():
    out = cip.rosner_outliers(ROSNER_DATA, alpha=0.05, max_outliers=10)
    assert sorted(ROSNER_DATA[i] for i in out) == [5.34, 5.42, 6.01]
    slants = [30.2, 29.5, 31.0, 30.4, 29.8, 30.1, 52.0, 30.6]
    assert cip.rosner_outliers(slants, alpha=0.01) == [6]
    assert cip.rosner_outliers([30.2, 29.5, 31.0, 30.4, 29.8, 30.1, 30.3, 30.6], alpha=0.01) == []


def test_merge_estimators_removes_outliers_before_averaging():
    single = {1: 31.0, 2: 29.0, 3: 30.5, 4: 29.5, 5: 30.2, 6: 29.8, 7: 30.1, 8: 60.0}
    merged, outliers = cip.merge_estimators(single)
    assert outliers == [8]
    assert merged[10] == pytest.approx(np.mean([30.2, 29.8, 30.1]))
    assert merged[12] == pytest.approx(np.mean([31.0, 29.0, 30.5, 29.5, 30.2, 29.8, 30.1]))
    assert merged[11] == pytest.approx(0.5 * (merged[9] + merged[10]))
    assert abs(merged[13] - 30.0) < abs(merged[12] - 30.0) + 0.5
    merged_raw, none = cip.merge_estimators(single, reject_outliers=False)
    assert none == [] and merged_raw[12] > merged[12] + 3


def test_reliability_weights_follow_learnt_sse():
    w_s, w_p = cip.reliability_weights(1.0, 3.0)
    assert (w_s, w_p) == (0.75, 0.25)
    table = cip.SSETable(theta_deg=(10.0, 70.0), sse_s=(1.0, 9.0), sse_p=(9.0, 1.0))
    # the simple average indexes the table: (12 + 8)/2 = 10°, (72 + 68)/2 = 70°
    assert table.weighted(12.0, 8.0) == pytest.approx(0.9 * 12 + 0.1 * 8)  # low θ: stereo trusted
    assert table.weighted(72.0, 68.0) == pytest.approx(0.1 * 72 + 0.9 * 68)  # high θ: perspective


def _classifier():
    return v4.CurvednessClassifier(mu={"box": 0.02, "cylinder": 0.40, "sphere": 0.95},
                                   sigma={"box": 0.02, "cylinder": 0.08, "sphere": 0.04})


def test_curvedness_classifier_memberships_and_70_percent_rule():
    clf = _classifier()
    p = clf.percentages(0.05)
    m = {"box": 0.02 / 0.03, "cylinder": 0.08 / 0.35, "sphere": 0.04 / 0.90}  # (5.13)
    total = sum(m.values())
    for k in m:
        assert p[k] == pytest.approx(m[k] / total)  # (5.14)
    assert clf.classify(0.05)[0] == "box"
    assert clf.classify(0.40)[0] == "cylinder"
    assert clf.classify(0.93)[0] == "sphere"


def test_box_cylinder_fallback_and_not_classified():
    scores = {"box": 0.55, "cylinder": 0.30, "sphere": 0.15}
    assert v4.decide(scores) == ("cylinder", scores, "box-cylinder fallback")
    cls, _, rule = v4.decide({"box": 0.40, "cylinder": 0.25, "sphere": 0.35})
    assert cls is None and rule == "not classified"
    cls, _, rule = v4.decide({"box": 0.05, "cylinder": 0.55, "sphere": 0.40})
    assert cls is None  # a sphere/cylinder doubt has no safe fallback
    assert v4.decide({"box": 0.71, "cylinder": 0.2, "sphere": 0.09})[0] == "box"


def test_chain_code_is_normalised_and_starts_at_p():
    square = np.array([[0, 0], [10, 0], [10, 10], [0, 10]], float)
    dense = np.vstack([np.linspace(square[i], square[(i + 1) % 4], 10, endpoint=False) for i in range(4)])
    code = v4.chain_code(dense, 0, n_points=8)
    assert code.shape == (8,) and np.all(np.abs(code) <= 1.0)
    assert code[0] == pytest.approx(0.0) and abs(code[2]) == pytest.approx(1.0)


def test_rbf_economy_nearness_needs_fewer_units():
    res = lip.rbf_economy()
    assert res["units_nearness"] is not None and res["units_distance"] is not None
    assert res["units_nearness"] < res["units_distance"]


def test_table_5_1_cue_combination_beats_single_cues():
    from fri_app.service.validation.simulation import table_5_1

    res = table_5_1(n_train=1500, n_test=1500)
    e = res["mean_error_deg"]
    assert e["A"] < min(e["S"], e["P"]) and e["W"] < min(e["S"], e["P"])
    assert res["gain_w_over_best_single"] > 0.2
    # Table 5.1's ordering needs the SSE indexed by h/I as well as θ (θ alone gives W ≈ A).
    assert e["W"] < e["A"], e


def test_sse_grid_trusts_the_cue_with_the_smaller_error_in_each_bin():
    # Two θ bins × index bins from quantiles; in the low-index half stereo is exact, in the high half
    # perspective is: the learnt weights must follow.
    th = np.array([20.0, 20.0, 20.0, 20.0])
    idx = np.array([0.5, 0.6, 1.4, 1.5])
    s = th + np.array([0.0, 0.0, 3.0, -3.0])
    p = th + np.array([2.0, -2.0, 0.0, 0.0])
    grid = cip.SSEGrid.learn(th, s, p, idx, (10.0, 30.0, 50.0), n_index_bins=2)
    assert grid.at(20.0, 0.55) == (0.0, 4.0) and grid.at(20.0, 1.45) == (9.0, 0.0)
    assert grid.weighted(20.0, 26.0, 0.55) == pytest.approx(20.0)  # all weight on stereo
    assert grid.weighted(20.0, 26.0, 1.45) == pytest.approx(26.0)  # all weight on perspective
    # h/I from β_PS and nearness: an edge of 45 mm at 600 mm with I = 65 mm
    assert cip.edge_height_nearness(45.0 / 600.0, 65.0 / 600.0) == pytest.approx(45.0 / 65.0)


def test_loc_size_likeness_and_unknown_objects():
    from fri_app.brain.modules import loc

    kb = loc.load_knowledge()
    conf = {"box": 0.9, "cylinder": 0.08, "sphere": 0.02}
    hit = loc.recognise("box", conf, [60, 61, 119], kb)
    assert hit["identity"] == "tall-box" and hit["confidence"] > 0.8
    assert loc.recognise("box", conf, [61, 60, 119], kb)["identity"] == "tall-box"  # w/d swapped by the view
    miss = loc.recognise("box", conf, [200, 90, 30], kb)
    assert miss["identity"] is None and miss["knowledge"] is None
    assert loc.recognise(None, conf, [60, 60, 120], kb)["identity"] is None
    assert loc.size_likeness([60, 60, 120], [60, 60, 120]) == pytest.approx(1.0)
    assert loc.size_likeness([69, 60, 120], [60, 60, 120]) == pytest.approx(math.exp(-0.5 * 1.0 / 3))


def _box_tangents(theta_deg, w=80.0, d=50.0, h=100.0, p=(20.0, 250.0, 600.0)):
    """Exact head-level tangents of a box's corners seen by eyes at x = ∓I/2 (y down, z forward)."""
    t = math.radians(theta_deg)
    P = np.array(p)
    pts = {"P": P, "Q": P + w * np.array([math.cos(t), 0, math.sin(t)]),
           "U": P + d * np.array([-math.sin(t), 0, math.cos(t)])}
    up = np.array([0.0, -h, 0.0])
    pts.update(S=pts["P"] + up, R=pts["Q"] + up, T=pts["U"] + up)
    eyes = {"left": -I / 2, "right": I / 2}
    return {side: {k: {"tan_alpha": (v[0] - ex) / v[2], "tan_v": v[1] / v[2]} for k, v in pts.items()}
            for side, ex in eyes.items()}, float(np.linalg.norm(P))


@pytest.mark.parametrize("theta_deg", [10.0, 35.0, 70.0])
def test_table_5_4_estimators_and_size_are_exact_on_an_ideal_box(theta_deg):
    corners, dist = _box_tangents(theta_deg)
    single = cip.box_estimators(corners["left"], corners["right"])
    for k in range(1, 9):
        assert single[k] == pytest.approx(theta_deg, abs=1e-6), k
    merged, outliers = cip.merge_estimators(single)
    assert outliers == [] and merged[13] == pytest.approx(theta_deg, abs=1e-6)
    geo = cip.box_geometry(corners["left"], corners["right"], theta_deg, dist)
    assert np.allclose(geo["size_mm"], (80.0, 50.0, 100.0), atol=0.5)


def test_cip_activation_follows_the_estimators_computed():
    corners, dist = _box_tangents(30.0)
    frame = {"origin_mm": [0.0, 0.0, 0.0], "rotation": [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}
    full_out, full = cip.CIP().work(corners=corners, shape_class="box", distance_mm=dist, head_frame=frame)
    face = {s: {k: v for k, v in c.items() if k in "PQRS"} for s, c in corners.items()}
    part_out, part = cip.CIP().work(corners=face, shape_class="cylinder", distance_mm=dist, head_frame=frame)
    assert full.quantities["estimators_computed"] == 8 and part.quantities["estimators_computed"] == 4
    assert full.level > part.level > 0.0
    assert full_out["slant_best_deg"] == pytest.approx(30.0, abs=1e-6)
    none_out, none = cip.CIP().work(corners=None, shape_class="box", distance_mm=dist, head_frame=frame)
    assert none.level == 0.0 and none_out["object_estimate"] is None


def test_cip_reliability_weighted_merge_uses_the_learnt_table():
    corners, dist = _box_tangents(30.0)
    frame = {"origin_mm": [0.0, 0.0, 0.0], "rotation": [[1, 0, 0], [0, 0, 1], [0, -1, 0]]}
    table = cip.SSETable(theta_deg=(10.0, 70.0), sse_s=(1.0, 1.0), sse_p=(3.0, 3.0))
    out, _ = cip.CIP(sse=table).work(corners=corners, shape_class="box", distance_mm=dist, head_frame=frame)
    weighted = 0.75 * out["slant_deg"][10] + 0.25 * out["slant_deg"][9]
    assert out["slant_reliability_weighted_deg"] == pytest.approx(weighted)


def test_each_hemisphere_sees_the_curvedness_of_its_own_hemifield_and_loc_pools_the_other_at_36_percent():
    from fri_app.brain.modules.loc import IPSILATERAL_SHARE, field_confidence
    from fri_app.brain.modules.v1 import EyeView, hemifield_curvedness
    from fri_app.brain.modules.v4 import V4

    # a contour of 100 points: the left half of the image (x < 50) straight, the right half curved
    xs = np.concatenate([np.linspace(10, 49, 50), np.linspace(51, 90, 50)])
    contour = np.column_stack([xs, np.full(100, 40.0)])
    view = EyeView(found=True, contour=contour, straight_runs=[(0, 49)])
    # the left hemisphere sees the right hemifield (x >= centre) and vice versa
    assert hemifield_curvedness(view, 100, "L") == pytest.approx(1.0)
    assert hemifield_curvedness(view, 100, "R") == pytest.approx(0.0)
    assert hemifield_curvedness(EyeView(found=False), 100, "L") is None
    v4 = V4("L")
    whole, rec_whole = v4.work(curvedness=0.5)
    curved, rec_curved = v4.work(curvedness=0.5, field_curvedness=0.8)
    straight, rec_straight = v4.work(curvedness=0.5, field_curvedness=0.1)
    # the class is the whole outline's; what the units do is the hemifield's
    assert whole["class"] == curved["class"] == straight["class"]
    assert whole["class_confidence"] == curved["class_confidence"] == straight["class_confidence"]
    assert curved["field_class_confidence"] != straight["field_class_confidence"]
    assert rec_curved.level != rec_straight.level
    mixed = field_confidence({"box": 1.0, "sphere": 0.0}, {"box": 0.0, "sphere": 1.0})
    assert mixed["box"] == pytest.approx(1 / (1 + IPSILATERAL_SHARE))
    assert mixed["sphere"] == pytest.approx(IPSILATERAL_SHARE / (1 + IPSILATERAL_SHARE))
