"""The recording step changes what a trial's record holds, never what the trial does: the brain
senses the moving body at its own step (run.SENSE_DT_S), so a coarser record (a benchmark's
``record_dt_s``) is the fine one's every other sample."""
import pytest

from fri_app.brain.trial import TrialInputs, run_trial
from fri_app.brain.trial.run import SENSE_DT_S

pytestmark = pytest.mark.rendered


def test_a_coarser_record_is_the_same_trial_sampled_less_often():
    inputs = TrialInputs(object="box:60x60x120", distance_mm=600.0, slant_deg=30.0, view_deg=30.0, seed=5)
    fine = run_trial(inputs, record_dt_s=SENSE_DT_S)
    coarse = run_trial(inputs, record_dt_s=2 * SENSE_DT_S)
    assert coarse["outcome"] == fine["outcome"] and coarse["events"] == fine["events"]
    assert coarse["plan"] == fine["plan"]
    t_fine, t_coarse = fine["timeseries"]["t_s"], coarse["timeseries"]["t_s"]
    assert len(t_coarse) < len(t_fine)
    assert t_coarse == t_fine[::2][:len(t_coarse)]
    for key, series in coarse["timeseries"]["areas"].items():
        assert series == fine["timeseries"]["areas"][key][::2][:len(series)], key
    for name, poses in coarse["trajectory"]["geoms"].items():
        assert poses == fine["trajectory"]["geoms"][name][::2][:len(poses)], name
