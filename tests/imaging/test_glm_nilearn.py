"""The GLM's design matrix, fits, contrasts and FDR threshold are nilearn's, piece for piece.

glm.py computes them itself (importing nilearn.glm costs ~2 CPU s); each is checked here
against nilearn's own function on the same inputs."""
import subprocess
import sys
import warnings

import numpy as np
import pandas as pd
import pytest

from fri_app.imaging import glm

EVENTS = pd.DataFrame({"onset": [12.0, 50, 88, 126, 130, 3], "duration": [25.0, 25, 25, 25, 0, 1.5],
                       "trial_type": ["b", "a", "b", "a", "c", "c"]})


def _nilearn_design(times, events, hrf, high_pass=glm.HIGH_PASS_HZ):
    from nilearn.glm.first_level import make_first_level_design_matrix

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return make_first_level_design_matrix(times, events, hrf_model=hrf, drift_model="cosine",
                                              high_pass=high_pass)


@pytest.mark.parametrize("hrf", ["spm", "glover"])
@pytest.mark.parametrize("tr,n", [(2.0, 84), (1.0, 200), (2.5, 61)])
def test_design_matrix_is_nilearns(hrf, tr, n):
    times = np.arange(n) * tr
    ours = glm.design_matrix(times, EVENTS, hrf=hrf)
    ref = _nilearn_design(times, EVENTS, hrf)
    assert list(ours.columns) == list(ref.columns)
    np.testing.assert_array_equal(ours.index.to_numpy(), ref.index.to_numpy())
    np.testing.assert_allclose(ours.to_numpy(), ref.to_numpy(), rtol=1e-12, atol=1e-14)


def test_design_matrix_with_duplicated_events_and_a_late_start():
    times = 30.0 + np.arange(90) * 2.0  # the first scan at 30 s: events before it still count
    events = pd.concat([EVENTS, EVENTS.iloc[[1]]], ignore_index=True)  # one event twice: amplitude 2
    ref = _nilearn_design(times, events, "spm", high_pass=1 / 100)
    ours = glm.design_matrix(times, events, hrf="spm", high_pass_hz=1 / 100)
    assert list(ours.columns) == list(ref.columns)
    np.testing.assert_allclose(ours.to_numpy(), ref.to_numpy(), rtol=1e-12, atol=1e-14)


def _data(n_voxels, seed):
    times = np.arange(84) * 2.0
    X = glm.design_matrix(times, EVENTS)
    rng = np.random.default_rng(seed)
    e = rng.standard_normal((84, n_voxels))
    for t in range(1, 84):  # AR(1) 0.4 noise
        e[t] += 0.4 * e[t - 1]
    Y = 100 + X.to_numpy()[:, :3] @ rng.normal(0, 1, (3, n_voxels)) + e
    return X, Y


@pytest.mark.parametrize("pool", ["global", "voxel"])
def test_fit_and_contrast_are_nilearns_models(pool):
    from nilearn.glm.contrasts import compute_contrast
    from nilearn.glm.regression import ARModel

    X, Y = _data(3000, 1)
    ours = glm.fit(Y, X, ["a", "b", "c"], pool=pool)
    assert (len(ours.results) == 1) == (pool == "global")
    ref_results = {label: ARModel(X.to_numpy(), float(label)).fit(Y[:, ours.labels == label])
                   for label in ours.results}
    for label, reg in ours.results.items():
        np.testing.assert_allclose(reg.theta, ref_results[label].theta, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(reg.dispersion, ref_results[label].dispersion, rtol=1e-12)
        assert reg.df_residuals == ref_results[label].df_residuals
    for expr in ("a - b", "2*c - a - b", "a"):
        vec = glm.contrast_vector(expr, X.columns, ["a", "b", "c"])
        ref = compute_contrast(ours.labels, ref_results, vec, stat_type="t")
        maps = glm.contrast(ours, expr)
        np.testing.assert_allclose(maps.effect, ref.effect_size(), rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(maps.t, ref.stat(), rtol=1e-11, atol=1e-12)
        np.testing.assert_allclose(maps.z, ref.z_score(), rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(maps.p, ref.p_value(), rtol=1e-10, atol=1e-300)


def test_ols_is_nilearns_ols_model():
    from nilearn.glm.regression import OLSModel

    X, Y = _data(500, 2)
    ours = glm.fit(Y, X, ["a", "b", "c"], noise_model="ols")
    ref = OLSModel(X.to_numpy()).fit(Y)
    reg = next(iter(ours.results.values()))
    np.testing.assert_allclose(reg.theta, ref.theta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(reg.residuals, ref.residuals, rtol=1e-12, atol=1e-10)


def test_the_ar1_estimates_residuals_are_the_ols_fits():
    X, Y = _data(400, 3)
    reg = glm.Regression(X.to_numpy(), Y)
    np.testing.assert_array_equal(glm.ols_residuals(X.to_numpy(), Y), reg.residuals)


def test_fdr_threshold_is_nilearns():
    from nilearn.glm import fdr_threshold

    rng = np.random.default_rng(5)
    for shift in (0.0, 3.0, 6.0):
        z = rng.standard_normal(5000)
        z[:100] += shift
        for alpha in (0.05, 0.01):
            assert glm.fdr_threshold(z, alpha) == fdr_threshold(z, alpha)


def test_the_glm_imports_neither_nilearn_nor_scipy_stats():
    code = ("import sys, numpy as np; from fri_app.imaging import glm; from tests.imaging.test_glm_nilearn "
            "import _data; X, Y = _data(50, 0); m = glm.contrast(glm.fit(Y, X, ['a', 'b', 'c']), 'a - b'); "
            "glm.z_threshold(m.z, correction='fdr'); "
            "print(sorted(k for k in ('nilearn.glm', 'sklearn', 'scipy.stats') if k in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
