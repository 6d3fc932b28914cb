"""The few distribution functions the analysis uses, from ``scipy.special``.

Each is the function ``scipy.stats`` itself evaluates for that distribution (``t.sf(x, df)`` is
``stdtr(df, -x)``, ``norm.isf(q)`` is ``-ndtri(q)``, ``gamma.pdf`` is ``exp(xlogy(a - 1, x) - x -
gammaln(a))``), so the values are the same bit for bit (tests/imaging/test_distributions.py).
Importing ``scipy.stats`` costs ~1.2 CPU s (it loads scipy.optimize, scipy.integrate,
scipy.interpolate and more), ``scipy.special`` ~0.25 s: with ``scipy.signal`` and nilearn's GLM
it was most of what a short ``fri run`` waited for after its trials (docs/benchmarks.md,
"Throughput").
"""
from __future__ import annotations

import numpy as np
from scipy import special


def t_sf(x, df):
    """Student's t survival function P(T > x)."""
    return special.stdtr(df, -np.asarray(x, dtype=float))


def t_cdf(x, df):
    """Student's t distribution function P(T <= x)."""
    return special.stdtr(df, np.asarray(x, dtype=float))


def t_isf(q, df):
    """The x with P(T > x) = q (inf at q = 0, -inf at q = 1, as scipy.stats' bounds)."""
    q = np.asarray(q, dtype=float)
    x = -special.stdtrit(df, q) + 0.0  # + loc, as scipy.stats: the median comes out +0, not -0
    return np.where(q == 0, np.inf, np.where(q == 1, -np.inf, x))[()]


def norm_sf(x):
    """The standard normal's survival function."""
    return special.ndtr(-np.asarray(x, dtype=float))


def norm_isf(q):
    """The z with P(Z > z) = q."""
    return -special.ndtri(np.asarray(q, dtype=float)) + 0.0  # +0 at q = 0.5, as scipy.stats


def norm_ppf(q):
    """The z with P(Z <= z) = q."""
    return special.ndtri(np.asarray(q, dtype=float))


def nct_cdf(x, df, nc):
    """The noncentral t distribution function with noncentrality ``nc``."""
    return special.nctdtr(df, nc, np.asarray(x, dtype=float))


def gamma_pdf(x, a: float, scale: float = 1.0, loc: float = 0.0) -> np.ndarray:
    """The gamma density of shape ``a`` at ``x``, shifted by ``loc`` and stretched by ``scale``
    (0 below ``loc``, as ``scipy.stats.gamma.pdf``)."""
    y = (np.asarray(x, dtype=float) - loc) / scale
    out = np.zeros(y.shape)
    inside = y >= 0
    yi = y[inside]
    out[inside] = np.exp(special.xlogy(a - 1.0, yi) - yi - special.gammaln(a)) / scale
    return out
