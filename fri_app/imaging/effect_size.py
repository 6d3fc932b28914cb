"""A group's effect size from its subjects' contrast estimates: Cohen's d (one-sample: mean / sd)
with a confidence interval from the noncentral t distribution, the t statistic and its p.

The interval inverts the noncentral t: t = d sqrt(n) follows a noncentral t with n - 1 degrees of
freedom and noncentrality delta = d_true sqrt(n), so the bounds are the deltas at which the
observed t sits at the upper and lower 2.5 % tail (the usual inversion of the noncentral t);
exact for normal per-subject estimates, and a test checks its coverage.

>>> es = cohens_d([0.31, 0.12, 0.45, 0.2, 0.38, 0.05, 0.27, 0.33])
>>> round(es.d, 2), [round(v, 2) for v in es.ci95]      # doctest: +SKIP
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fri_app.common.errors import UserError
from fri_app.imaging.distributions import nct_cdf, norm_isf, t_sf


@dataclass(frozen=True)
class EffectSize:
    """One group's effect: Cohen's d and its interval, t (dof n - 1), two-sided p, n, the mean
    and sd of the estimates (their units, e.g. % signal change)."""

    d: float
    ci95: tuple[float, float]
    t: float
    p: float
    n: int
    mean: float
    sd: float
    confidence: float = 0.95

    def as_dict(self) -> dict:
        return {"d": self.d, "ci95": list(self.ci95), "t": self.t, "p": self.p, "n": self.n,
                "mean": self.mean, "sd": self.sd, "confidence": self.confidence}


def _delta_at(t: float, df: int, tail: float) -> float:
    """The noncentrality at which P(T <= t) = tail (the cdf falls as delta grows). The root is
    bracketed on a grid first: scipy's noncentral t can return NaN far in its tails."""
    spread = 8.0 + abs(t)
    grid = np.linspace(t - spread, t + spread, 81)
    values = nct_cdf(t, df, grid) - tail
    ok = np.isfinite(values)
    above, below = ok & (values > 0), ok & (values < 0)
    if above.any() and below.any():
        i = int(np.nonzero(above)[0].max())
        j = int(np.nonzero(below[i:])[0].min()) + i
        if j == i + 1:
            from scipy import optimize  # only here: its import costs ~0.4 CPU s

            return float(optimize.brentq(lambda d: nct_cdf(t, df, d) - tail,
                                         grid[i], grid[j], xtol=1e-10))
    # far tails (or a cdf scipy cannot evaluate): the normal approximation of the noncentral t
    z = norm_isf(tail)
    return float(t + z * np.sqrt(1.0 + t * t / (2.0 * df)))


def d_interval(d: float, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The ``confidence`` interval of a one-sample Cohen's d observed in ``n`` subjects."""
    if n < 2:
        raise UserError("an effect size needs at least 2 subjects")
    if not (0 < confidence < 1):
        raise UserError("confidence must be in (0, 1)")
    if not np.isfinite(d):
        return (float(d), float(d))
    t, df = d * np.sqrt(n), n - 1
    alpha = 1.0 - confidence
    return (float(_delta_at(t, df, 1 - alpha / 2) / np.sqrt(n)), float(_delta_at(t, df, alpha / 2) / np.sqrt(n)))


def cohens_d(estimates, confidence: float = 0.95) -> EffectSize:
    """Cohen's d of the subjects' contrast estimates (one value per subject) against zero.

    Parameters
    ----------
    estimates : array-like of float
        One contrast estimate per subject (e.g. % signal change in an area); NaNs are dropped.
    confidence : float, default=0.95

    Returns
    -------
    EffectSize. With no spread (every estimate equal) d is +-inf (0 when all are 0) and the
    interval is that point.
    """
    x = np.asarray(estimates, dtype=float).ravel()
    x = x[np.isfinite(x)]
    n = int(x.size)
    if n < 2:
        raise UserError("an effect size needs at least 2 subjects' estimates")
    mean, sd = float(x.mean()), float(x.std(ddof=1))
    if np.ptp(x) == 0:  # every estimate equal (sd can come out as 1e-17, not 0)
        sd = 0.0
        d = 0.0 if mean == 0 else float(np.copysign(np.inf, mean))
        t, p = d, (1.0 if mean == 0 else 0.0)
    else:
        d = mean / sd
        t = d * np.sqrt(n)
        p = float(2 * t_sf(abs(t), n - 1))
    return EffectSize(float(d), d_interval(d, n, confidence), float(t), float(p), n, mean, sd,
                      confidence)
