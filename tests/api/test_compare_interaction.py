"""The statistical comparison of two runs through the API (real SQLite, real worker processes,
the real imaging; the tiny trial, whose AIP level follows the object's height): two runs of the
same virtual subjects, one where the conditions differ in height and one where they do not,
give a paired interaction whose clusters include AIP; a run against its own replay gives none."""
import copy
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from fri_app.api.app import create_app
from fri_app.service import protocol
from fri_app.service.settings import Settings
from tests.service_helpers import tiny_trial

REPO = Path(__file__).resolve().parents[2]
SUBJECTS = 4
SNR = 50.0  # the tiny trial's one bump of work is faint in 3 T noise
# With 4 subjects (dof 3) no voxel passes FDR q < 0.05 here: the subjects' own gains and places
# dominate; the AIP difference peaks near t = 17, nothing else passes |t| > 5.
T_SHOWN = 5.0


def heights(name, tall_mm, short_mm, subjects=SUBJECTS):
    p = copy.deepcopy(protocol.load_shipped("quick"))
    stim = p["conditions"][0]["stimuli"][0]
    p.update(name=name, trials_per_condition=1, contrasts=["tall - short"], expected=[])
    if subjects:
        p["subjects"] = subjects
    p["design"].update(snr=SNR, voxel_mm=4)
    p["conditions"] = [
        {"name": "tall", "task": "precision", "stimuli": [dict(stim, object=f"box:60x60x{tall_mm}")]},
        {"name": "short", "task": "precision", "stimuli": [dict(stim, object=f"box:60x60x{short_mm}")]}]
    return p


def _done(c, run_id, timeout=240):
    t0 = time.time()
    while time.time() - t0 < timeout:
        st = c.get(f"/api/runs/{run_id}").json()
        if st["status"] not in ("queued", "running"):
            assert st["status"] == "done", st
            return st
        time.sleep(0.1)
    raise AssertionError("run did not finish")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    mp.setenv("PYTHONPATH", str(REPO))
    settings = Settings(data_dir=tmp_path_factory.mktemp("cmp"), workers=2, draw_processes=0,
                        allowed_hosts=("testserver",))
    app = create_app(settings, trial_fn=tiny_trial)
    with TestClient(app) as c:
        post = lambda proto, seed: c.post("/api/runs", json={"protocol": proto, "seed": seed}).json()["id"]  # noqa: E731
        ids = {"differs": post(heights("differs", 160, 40), 3), "same": post(heights("same", 100, 100), 3),
               "other_seed": post(heights("same", 100, 100), 4),
               "one_robot": post(heights("one", 160, 40, subjects=None), 3)}
        for run_id in ids.values():
            _done(c, run_id)
        yield c, ids
    mp.undo()


def test_same_subjects_are_paired_and_the_height_effect_interacts_in_aip(runs):
    c, ids = runs
    params = {"a": ids["differs"], "b": ids["same"], "contrast": "tall - short"}
    r = c.get("/api/compare/interaction", params={**params, "threshold": T_SHOWN})
    assert r.status_code == 200, r.text
    out = r.json()
    assert out["paired"] is True and out["dof"] == SUBJECTS - 1 and out["n_subjects"] == [SUBJECTS, SUBJECTS]
    assert out["test"].startswith("paired") and out["rule"].startswith("FDR q < 0.05")
    assert out["source"] == "threshold" and out["threshold"] == T_SHOWN
    assert out["clusters"] and out["clusters"][0]["area"] == "AIP_L" and out["clusters"][0]["sign"] == "+"
    assert {row["area"] for row in out["clusters"]} <= {"AIP_L", "AIP_R"}, out["clusters"]
    # the reversed comparison is the same test with the sign flipped
    back = c.get("/api/compare/interaction", params={**params, "a": ids["same"], "b": ids["differs"],
                                                      "threshold": T_SHOWN}).json()
    assert back["peak_abs_t"] == pytest.approx(out["peak_abs_t"], rel=1e-5)
    assert [row["sign"] for row in back["clusters"]] == ["-"] * len(out["clusters"])
    png = c.get("/api/compare/interaction.png", params={**params, "threshold": T_SHOWN})
    assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_fdr_rule_and_its_clusters_agree(runs):
    c, ids = runs
    params = {"a": ids["differs"], "b": ids["same"], "contrast": "tall - short"}
    fdr = c.get("/api/compare/interaction", params=params).json()
    assert fdr["source"] == "FDR rule"
    if fdr["threshold"] is None:  # nothing passes the rule: the words say so and no cluster is listed
        assert fdr["rule"].endswith("no voxel passes") and fdr["clusters"] == []
    else:
        assert all(abs(row["peak_t"]) > fdr["threshold"] for row in fdr["clusters"])
    high = c.get("/api/compare/interaction", params={**params, "threshold": fdr["peak_abs_t"] + 1}).json()
    assert high["source"] == "threshold" and high["clusters"] == []
    low = c.get("/api/compare/interaction", params={**params, "threshold": 1.0}).json()
    shown = c.get("/api/compare/interaction", params={**params, "threshold": T_SHOWN}).json()
    assert sum(r["size_voxels"] for r in low["clusters"]) > sum(r["size_voxels"] for r in shown["clusters"])


def test_a_run_against_its_own_subjects_twice_interacts_nowhere(runs):
    c, ids = runs
    out = c.get("/api/compare/interaction", params={"a": ids["same"], "b": ids["same"], "contrast": "tall - short",
                                                     "threshold": 0.001}).json()
    assert out["paired"] is True and out["peak_abs_t"] == 0.0 and out["clusters"] == []


def test_other_subjects_are_compared_unpaired(runs):
    c, ids = runs
    out = c.get("/api/compare/interaction", params={"a": ids["differs"], "b": ids["other_seed"],
                                                     "contrast": "tall - short"}).json()
    assert out["paired"] is False and out["test"].startswith("Welch")
    bad = c.get("/api/compare/interaction", params={"a": ids["differs"], "b": ids["other_seed"],
                                                     "contrast": "tall - short", "pairing": "paired"})
    assert bad.status_code == 422 and "not the same virtual subjects" in bad.json()["detail"]


@pytest.mark.parametrize("which, params, status, words", [
    ("one_robot", {"contrast": "tall - short"}, 404, "keeps no subject effects"),
    ("same", {"contrast": "left - right"}, 404, "no contrast 'left - right'"),
    ("same", {"contrast": "tall - short", "pairing": "sometimes"}, 422, "pairing"),
])
def test_what_cannot_be_compared_is_a_json_4xx(runs, which, params, status, words):
    c, ids = runs
    r = c.get("/api/compare/interaction", params={"a": ids["differs"], "b": ids[which], **params})
    assert r.status_code == status, r.text
    assert words in r.text
