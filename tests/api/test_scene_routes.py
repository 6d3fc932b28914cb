"""The dashboard's routes on the real app: real SQLite store, real MuJoCo model, real viser server,
real painting and rendering. The stored trial's trajectory is real MuJoCo forward kinematics."""
from __future__ import annotations

import mujoco
import numpy as np
import pytest
from fastapi.testclient import TestClient

import robot_sim  # noqa: F401
from fri_app.api.app import create_app
from fri_app.service import protocol
from fri_app.service.settings import Settings
from robot_sim.objects import parse_object_spec
from robot_sim.scene import build_model, geom_poses

OBJECT = "box:60x60x120"


def stored_trial_result(n_frames=6, dt_s=0.1):
    model = build_model(parse_object_spec(OBJECT))
    data = mujoco.MjData(model)
    times, frames = [], {}
    for k in range(n_frames):
        data.qpos[:] = model.qpos0
        data.qpos[0] = 0.2 * k
        mujoco.mj_forward(model, data)
        times.append(round(k * dt_s, 3))
        for name, pose in geom_poses(model, data).items():
            frames.setdefault(name, []).append(pose)
    t = np.asarray(times)
    aip = np.clip(t / t[-1], 0, 1)            # AIP rises through the trial, V1 falls
    v1 = 1.0 - aip
    return {
        "outcome": {"success": True, "failure": None, "lifted_mm": 40.0, "corrections": []},
        "timeseries": {"t_s": times, "areas": {"AIP_L": aip.tolist(), "V1_L": v1.tolist()}},
        "events": [{"t_s": 0.3, "event": "contact", "geoms": ["f1_pad"]}],
        "trajectory": {"t_s": times, "geoms": frames},
        "activations": {"AIP_L": {"peak": 1.0, "mean": float(aip.mean())}},
    }


@pytest.fixture(scope="module")
def client(tmp_path_factory):
    app = create_app(Settings(data_dir=tmp_path_factory.mktemp("data"), workers=1, draw_processes=0,
                              allowed_hosts=("testserver",)))
    with TestClient(app) as c:
        store = app.state.store
        proto = protocol.load("quick")
        run_id = store.create_run(proto, seed=1, trials_per_condition=1, n_trials=2)
        trial = protocol.expand(proto)[0]
        store.put_trial(run_id, trial, "done", stored_trial_result(), {"success": True}, digest="x")
        c.run_id = run_id
        c.app_ = app
        yield c


def test_scene_reports_its_own_port_and_serves_the_viser_client(client):
    info = client.get("/api/scene").json()
    assert info["port"] > 0 and info["url"].endswith(f":{info['port']}/")
    import httpx

    page = httpx.get(info["url"], timeout=10)
    assert page.status_code == 200 and "<html" in page.text.lower()


def test_show_poses_the_robot_as_in_the_stored_trial(client):
    res = client.post("/api/scene/show", json={"run": client.run_id, "trial": 0, "t_s": 0.25})
    assert res.status_code == 200, res.text
    frame = res.json()
    assert frame["frame"] == 2 and frame["t_s"] == pytest.approx(0.2) and frame["duration_s"] == pytest.approx(0.5)
    assert frame["contacts"] == []
    mirror = client.app_.state.scene.mirror
    want = stored_trial_result()["trajectory"]["geoms"]["palm_geom"][2]
    assert np.allclose(mirror.geoms["palm_geom"].handle.position, want[:3], atol=1e-6)
    later = client.post("/api/scene/seek", json={"t_s": 0.45}).json()
    assert later["frame"] == 4 and later["contacts"] == ["f1_pad"]
    info = client.get("/api/scene").json()
    assert info["model"] == OBJECT and info["source"]["trial"] == 0 and info["frames"] == 6


def test_trial_activation_png_changes_with_time(client):
    url = f"/api/runs/{client.run_id}/trials/0/activation.png"
    early = client.get(url, params={"t": 0.0, "view": "axial", "cut": 44, "threshold": 0.05})
    late = client.get(url, params={"t": 0.5, "view": "axial", "cut": 44, "threshold": 0.05})
    assert early.status_code == late.status_code == 200
    assert early.headers["content-type"] == "image/png" and early.content[:4] == b"\x89PNG"
    assert early.headers["x-fri-t-s"] == "0.000" and late.headers["x-fri-t-s"] == "0.500"
    assert early.content != late.content


@pytest.mark.parametrize("method,url,body,status", [
    ("post", "/api/scene/show", {"run": "0" * 12, "trial": 0}, 404),
    ("post", "/api/scene/show", {"run": "../etc", "trial": 0}, 422),
    ("post", "/api/scene/show", {"run": "0" * 12, "trial": -1}, 422),
    ("post", "/api/scene/seek", {"t_s": "soon"}, 422),
    ("get", "/api/runs/000000000000/trials/0/activation.png", None, 404),
    ("get", "/api/compare/slices.png?a=zz&b=zz&map=t:x", None, 422),
])
def test_bad_requests_get_json_4xx(client, method, url, body, status):
    res = client.post(url, json=body) if method == "post" else client.get(url)
    assert res.status_code == status, res.text
    assert "error" in res.json()


def test_unknown_trial_of_a_real_run_is_404_with_the_reason(client):
    res = client.post("/api/scene/show", json={"run": client.run_id, "trial": 1})
    assert res.status_code == 404 and "no finished trial 1" in res.json()["error"]


@pytest.mark.parametrize("design", [{"kind": "block", "tr_s": 2.0, "rest_s": 6.0, "trials_per_block": 2},
                                    {"kind": "block", "tr_s": 2.0, "rest_s": 6.0, "trials_per_block": 2,
                                     "trial_slot_s": None},
                                    {"kind": "block", "tr_s": 2.0, "rest_s": 6.0, "trials_per_block": 3,
                                     "trial_slot_s": 1.8},
                                    {"kind": "event", "tr_s": 2.0, "rest_s": 4.0}])
def test_trials_are_placed_on_the_study_clock_where_the_study_put_them(design):
    """Each trial drives its own area, so the study's neural signal says where it put the trial."""
    from fri_app.imaging import bold, study
    from fri_app.service.timeline import place_trials

    trials, placed_in = [], []
    for i, (cond, dur) in enumerate([("a", 1.0), ("b", 1.5), ("a", 2.0), ("b", 1.0), ("a", 1.2), ("b", 0.8)]):
        t = np.round(np.arange(0.0, dur + 1e-9, 0.05), 3)
        trials.append({"condition": cond, "t_s": t.tolist(), "areas": {f"V1_{i}": np.ones(t.size).tolist()}})
        placed_in.append({"index": 10 + i, "condition": cond, "duration_s": float(t[-1])})
    run = study.build_run(trials, design=design, seed=0)
    slot = study.trial_slot_s(design, [t["duration_s"] for t in placed_in])
    segments = place_trials(placed_in, run.events.to_dict("records"), bold.FINE_DT_S, slot)
    assert sorted(s["trial"] for s in segments) == [10 + i for i in range(6)]
    for s in segments:
        column = run.area_keys.index(f"V1_{s['trial'] - 10}")
        on = run.fine_t_s[run.neural[:, column] > 0]
        assert s["onset_s"] == pytest.approx(on[0], abs=bold.FINE_DT_S + 1e-6)
        assert s["onset_s"] + s["duration_s"] == pytest.approx(on[-1], abs=bold.FINE_DT_S + 1e-6)


@pytest.mark.parametrize("order", ["shuffle", "alternate"])
def test_the_study_says_where_it_put_each_trial_and_the_timeline_uses_it(order, tmp_path):
    """study.build_run's trial_onsets_s are where each trial's own area turns on, also when
    the blocks are shuffled (which place_trials cannot tell); the timeline route reads them from
    the stored analysis."""
    from fri_app.imaging import bold, study
    from fri_app.service import timeline

    design = {"kind": "block", "tr_s": 2.0, "rest_s": 6.0, "trials_per_block": 2, "order": order}
    trials = []
    for i, (cond, dur) in enumerate([("a", 1.0), ("b", 1.5), ("a", 2.0), ("b", 1.0), ("a", 1.2),
                                     ("b", 0.8), ("a", 0.9), ("b", 1.1)]):
        t = np.round(np.arange(0.0, dur + 1e-9, 0.05), 3)
        trials.append({"condition": cond, "t_s": t.tolist(), "areas": {f"V1_{i}": np.ones(t.size).tolist()}})
    run = study.build_run(trials, design=design, seed=3)
    assert len(run.trial_onsets_s) == len(trials)
    for i, onset in enumerate(run.trial_onsets_s):
        on = run.fine_t_s[run.neural[:, run.area_keys.index(f"V1_{i}")] > 0]
        assert onset == pytest.approx(on[0], abs=bold.FINE_DT_S + 1e-6), i
    if order == "shuffle":  # what the events alone gave: shuffled blocks put trials elsewhere
        placed = [{"index": i, "condition": tr["condition"], "duration_s": tr["t_s"][-1]}
                  for i, tr in enumerate(trials)]
        slot = study.trial_slot_s(design, [p["duration_s"] for p in placed])
        guessed = {g["trial"]: g["onset_s"] for g in timeline.place_trials(
            placed, run.events.to_dict("records"), bold.FINE_DT_S, slot)}
        assert any(abs(guessed[i] - o) > 0.1 for i, o in enumerate(run.trial_onsets_s))
    # the route, on a real store: trials as stored, onsets as the analysis stored them
    import json

    from fri_app.service.store import Store

    store = Store(tmp_path)
    proto = protocol.load("quick")
    proto["design"] = {**proto["design"], **design}
    run_id = store.create_run(proto, seed=3, trials_per_condition=4, n_trials=len(trials))
    for i, tr in enumerate(trials):
        store.put_trial(run_id, {"index": 10 + i, "condition": tr["condition"], "repetition": i // 2,
                                 "inputs": {}}, "done", {"timeseries": {"t_s": tr["t_s"]}}, {}, "x")
    store.put_artifact(run_id, "analysis.json", "application/json", json.dumps(
        {"frame_times_s": [0.0, 2.0], "events": [], "trial_onsets_s": run.trial_onsets_s}).encode())
    segments = timeline.timeline(store, run_id)["segments"]
    assert {s["trial"]: s["onset_s"] for s in segments} == \
        {10 + i: round(o, 3) for i, o in enumerate(run.trial_onsets_s)}
    assert [s["onset_s"] for s in segments] == sorted(s["onset_s"] for s in segments)


@pytest.mark.parametrize("view,xyz,convention", [("axial", (-40, -40, 44), "neurological"),
                                                  ("sagittal", (-38, -44, 50), "neurological"),
                                                  ("coronal", (-40, -40, 44), "radiological")])
def test_plane_painter_draws_exactly_what_the_full_painting_draws(view, xyz, convention):
    """The fast live path must be byte-identical to paint.activation_map + render.slice_png."""
    from fri_app.imaging import paint, render
    from fri_app.service.trial_maps import plane_slice_png

    levels = {"AIP_L": 0.8, "CIP_L": 0.5, "V1_L": 0.3, "PMv_L": 0.02, "M1_L": 0.6, "SI_L": 0.4}
    fast = plane_slice_png(levels, view, xyz, threshold=0.1, convention=convention, vmax=0.9)
    slow = render.slice_png(paint.activation_map(levels), view=view, cut_mm=xyz, threshold=0.1,
                            convention=convention, vmax=0.9)
    assert fast == slow


def test_trial_activation_through_one_point_and_bad_points(client):
    url = f"/api/runs/{client.run_id}/trials/0/activation.png"
    res = client.get(url, params={"t": 0.5, "view": "coronal", "xyz": "-40,-40,44"})
    assert res.status_code == 200 and res.content[:4] == b"\x89PNG"
    for bad in ("1,2", "a,b,c", "0,0,999", "nan,0,0"):
        res = client.get(url, params={"t": 0.5, "view": "coronal", "xyz": bad})
        assert res.status_code == 422 and "xyz" in res.json()["error"], bad


def test_a_trial_record_is_the_stored_trial_read_once(client):
    """TrialRecords: the scene and the trial's MRI frame read a stored trial through one record,
    the store's own one-row read (Store.trial), the same as its public reads of the whole run."""
    from fri_app.common.errors import NotFound
    from fri_app.service.trial_records import TrialRecords

    store = client.app_.state.store
    records = TrialRecords(store)
    record = records.get(client.run_id, 0)
    public = next(t for t in store.trial_results(client.run_id) if t["index"] == 0)
    assert record["trajectory"] == public["result"]["trajectory"] and record["condition"] == public["condition"]
    assert record["timeseries"] == public["result"]["timeseries"] and record["object"] == OBJECT
    assert records.get(client.run_id, 0) is record  # kept
    with pytest.raises(NotFound, match="no finished trial 1"):
        records.get(client.run_id, 1)


def test_the_view_buttons_point_the_camera_at_the_workspace_the_side_and_through_the_left_eye(client):
    client.post("/api/scene/show", json={"run": client.run_id, "trial": 0, "t_s": 0.0})
    scene = client.app_.state.scene
    mirror = scene.mirror
    ws = client.post("/api/scene/view", json={"view": "workspace"}).json()
    assert ws["kind"] == "workspace" and ws["position"] == pytest.approx(mirror.camera["position"])
    side = client.post("/api/scene/view", json={"view": "side"}).json()
    assert side["look_at"] == pytest.approx(ws["look_at"])
    assert np.subtract(side["position"], side["look_at"]) == pytest.approx([0.0, 0.8, 0.0])
    # pose the mirror from a real MjData: the left eye's frustum is then where MuJoCo's camera is
    model = scene.model_for(OBJECT)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    mirror.update_from_data(model, data)
    eye = client.post("/api/scene/view", json={"view": "eye"}).json()
    c = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "cam_left")
    assert eye["position"] == pytest.approx(data.cam_xpos[c], abs=1e-6)
    forward = np.subtract(eye["look_at"], eye["position"])
    assert forward == pytest.approx(-data.cam_xmat[c].reshape(3, 3)[:, 2], abs=1e-6)  # MuJoCo looks along -z
    assert eye["fov_rad"] == pytest.approx(np.deg2rad(model.cam_fovy[c]))
    assert not any(cam["handle"].visible for cam in mirror.cameras)  # no frustum around the eye's view
    client.post("/api/scene/view", json={"view": "workspace"})
    assert all(cam["handle"].visible for cam in mirror.cameras)
    assert client.post("/api/scene/view", json={"view": "top"}).status_code == 422
