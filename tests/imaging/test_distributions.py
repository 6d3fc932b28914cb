"""The analysis's distribution functions equal scipy.stats' bit for bit, and import no scipy.stats."""
import subprocess
import sys

import numpy as np
import pytest
from scipy import stats

from fri_app.imaging import distributions as dist

X = np.concatenate([np.linspace(-40, 40, 801), [-np.inf, np.inf, 0.0, 1e-300, -1e-300]])
Q = np.concatenate([np.logspace(-300, 0, 301), 1 - np.logspace(-16, -1, 50), [0.0, 0.5, 1.0]])


@pytest.mark.parametrize("df", [1, 2.5, 7, 30, 1e6])
def test_student_t(df):
    np.testing.assert_array_equal(dist.t_sf(X, df), stats.t.sf(X, df))
    np.testing.assert_array_equal(dist.t_cdf(X, df), stats.t.cdf(X, df))
    np.testing.assert_array_equal(dist.t_isf(Q, df), stats.t.isf(Q, df))


def test_student_t_with_an_array_of_dfs():
    dfs = np.array([1, 3, 7, 20])
    np.testing.assert_array_equal(dist.t_isf(0.025, dfs), stats.t.isf(0.025, dfs))


def test_normal():
    np.testing.assert_array_equal(dist.norm_sf(X), stats.norm.sf(X))
    np.testing.assert_array_equal(dist.norm_isf(Q), stats.norm.isf(Q))
    np.testing.assert_array_equal(dist.norm_ppf(Q), stats.norm.ppf(Q))


@pytest.mark.parametrize("df,nc", [(7, 0.0), (7, 1.3), (19, -2.0)])
def test_noncentral_t(df, nc):
    x = np.linspace(-8, 8, 161)
    np.testing.assert_array_equal(dist.nct_cdf(x, df, nc), stats.nct.cdf(x, df, nc))


@pytest.mark.parametrize("a,scale,loc", [(6.0, 1.0, 0.0), (16.0, 1.0, 0.0), (6.67, 0.9, 0.0),
                                         (0.5, 2.0, 0.0), (6.0, 1.0, 0.06), (1.0, 1.0, 0.0)])
def test_gamma_density(a, scale, loc):
    x = np.concatenate([np.linspace(-2, 40, 4201), [0.0, loc]])
    np.testing.assert_array_equal(dist.gamma_pdf(x, a, scale=scale, loc=loc),
                                  stats.gamma.pdf(x, a, loc=loc, scale=scale))


def test_quantiles_keep_scipys_signed_zero():
    q = np.array([0.5, 0.25, 0.75])
    np.testing.assert_array_equal(np.signbit(dist.t_isf(q, 7)), np.signbit(stats.t.isf(q, 7)))
    np.testing.assert_array_equal(np.signbit(dist.norm_isf(q)), np.signbit(stats.norm.isf(q)))
    np.testing.assert_array_equal(np.signbit(dist.norm_ppf(q)), np.signbit(stats.norm.ppf(q)))


def test_importing_it_loads_no_scipy_stats():
    code = ("import sys; import fri_app.imaging.distributions as d; d.t_sf(1.0, 3); "
            "print('scipy.stats' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
