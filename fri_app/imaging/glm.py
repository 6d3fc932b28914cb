"""First-level GLM: design matrices, AR(1) fits, contrasts by name, thresholds, cluster tables.

The design matrix, the fit and the contrasts are nilearn's methods
(``make_first_level_design_matrix``: the conditions convolved with the SPM or Glover HRF at 50x
oversampling, cosine drifts; ``OLSModel``/``ARModel``; ``compute_contrast`` and its z scores;
``fdr_threshold``), written here in numpy and ``scipy.special``: importing ``nilearn.glm`` loads
scikit-learn, scipy.stats and pandas' plotting helpers, ~2 CPU s that a short ``fri run`` waited
for after its trials (docs/benchmarks.md, "Throughput"), for ~150 lines of arithmetic. Tests check
every piece against nilearn's own on shared data (tests/imaging/test_glm_nilearn.py: equal to
1e-12). Also here: parsing contrast strings ("precision - power", "2*A - B - C") into weight
vectors, a bias-corrected pooled AR(1) (see ``ar1_coefficients``), thresholds (uncorrected p,
FDR, Bonferroni; cluster extent) and the cluster table.
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from fri_app.common.errors import UserError
from fri_app.common.lru import LRU

if TYPE_CHECKING:
    import pandas as pd

HIGH_PASS_HZ = 1.0 / 128.0


def check_events(events) -> pd.DataFrame:
    """A BIDS-style events table (onset, duration, trial_type), validated."""
    import pandas as pd

    if not isinstance(events, pd.DataFrame):
        events = pd.DataFrame(events)
    missing = [c for c in ("onset", "duration", "trial_type") if c not in events.columns]
    if missing:
        raise UserError(f"events need columns onset, duration, trial_type; missing "
                        f"{', '.join(missing)}")
    if events.empty:
        raise UserError("events table is empty")
    out = events[["onset", "duration", "trial_type"]].copy()
    for col in ("onset", "duration"):
        out[col] = pd.to_numeric(out[col], errors="coerce")
        if out[col].isna().any() or not np.all(np.isfinite(out[col])):
            raise UserError(f"events: column {col} must hold numbers (seconds)")
    if (out["duration"] < 0).any() or (out["onset"] < 0).any():
        raise UserError("events: onsets and durations must be >= 0 s")
    out["trial_type"] = out["trial_type"].astype(str)
    return out.sort_values("onset").reset_index(drop=True)


# Design matrices built, by scan times, events, HRF and high-pass: an analysis asks for one
# subject's several times (its fit, its BIDS design.tsv) and subjects laid out alike share one;
# nilearn takes ~20-60 ms a matrix (its checks and the HRF convolution at 50x oversampling).
DESIGNS_KEPT = 64
_designs: LRU = LRU(max_items=DESIGNS_KEPT)


def design_matrix(frame_times_s: np.ndarray, events: pd.DataFrame, hrf: str = "spm",
                  high_pass_hz: float = HIGH_PASS_HZ) -> pd.DataFrame:
    """nilearn's first-level design matrix (the conditions convolved with ``hrf``, cosine drifts
    up to ``high_pass_hz``), built once per design: a copy of the one kept."""
    times = np.asarray(frame_times_s, float)
    ev = check_events(events)
    key = (times.tobytes(), tuple(ev.itertuples(index=False, name=None)), str(hrf), float(high_pass_hz))
    return _designs.get_or_build(key, lambda: _build_design(times, ev, hrf, high_pass_hz)).copy()


def _build_design(times: np.ndarray, events: pd.DataFrame, hrf: str, high_pass_hz: float):
    """nilearn's ``make_first_level_design_matrix(times, events, hrf_model=hrf,
    drift_model="cosine", high_pass=high_pass_hz)``: one column per condition (sorted by name),
    the cosine drifts ``drift_1..``, then ``constant``; the index is the scan times."""
    import pandas as pd

    if hrf not in ("spm", "glover"):
        raise UserError(f"unknown HRF model {hrf!r} for the design matrix; use spm or glover")
    # duplicated events (same condition, onset and duration) add their amplitudes, as nilearn's
    ev = (events.assign(modulation=1.0)
          .groupby(["trial_type", "onset", "duration"], sort=False)["modulation"].sum().reset_index())
    trial_type = ev["trial_type"].to_numpy()
    onset, duration, amplitude = (ev[c].to_numpy(dtype=float) for c in ("onset", "duration", "modulation"))
    names = [str(c) for c in np.unique(trial_type)]
    columns = [_regressor(times, onset[trial_type == c], duration[trial_type == c],
                          amplitude[trial_type == c], hrf) for c in names]
    drift = _cosine_drift(high_pass_hz, times)
    names += [f"drift_{k}" for k in range(1, drift.shape[1])] + ["constant"]
    matrix = _full_rank(np.hstack([np.column_stack(columns), drift]) if columns else drift)
    return pd.DataFrame(matrix, columns=names, index=times)


OVERSAMPLING = 50  # nilearn's: the HRF convolution runs at TR / 50
MIN_ONSET_S = -24.0  # nilearn's: events from 24 s before the first scan count


def _regressor(frame_times, onsets, durations, amplitudes, hrf: str) -> np.ndarray:
    """One condition's regressor at the scan times (nilearn's ``compute_regressor``)."""
    n = frame_times.size
    lo, hi = float(frame_times.min()), float(frame_times.max())
    n_high = (n - 1) * 1.0 / (hi - lo) * (hi * (1 + 1.0 / (n - 1)) - lo - MIN_ONSET_S) * OVERSAMPLING + 1
    times_high = np.linspace(lo + MIN_ONSET_S, hi * (1 + 1.0 / (n - 1)), np.rint(n_high).astype(int))
    last = len(times_high) - 1
    boxcar = np.zeros_like(times_high)
    t_on = np.minimum(np.searchsorted(times_high, onsets), last)
    for t, v in zip(t_on, amplitudes):
        boxcar[t] += v
    t_off = np.minimum(np.searchsorted(times_high, onsets + durations), last)
    t_off = np.where((t_off < last) & (t_off == t_on), t_off + 1, t_off)  # a zero duration: one step
    for t, v in zip(t_off, amplitudes):
        boxcar[t] -= v
    boxcar = np.cumsum(boxcar)
    tr = float(np.min(np.diff(frame_times)))
    convolved = np.convolve(boxcar, _hrf_kernel(tr, hrf))[: boxcar.size]
    # linear interpolation to the scan times as scipy's interp1d computes it (nilearn's), so the
    # columns are the same bit for bit
    hi_idx = np.clip(np.searchsorted(times_high, frame_times), 1, last)
    lo_idx = hi_idx - 1
    slope = (convolved[hi_idx] - convolved[lo_idx]) / (times_high[hi_idx] - times_high[lo_idx])
    return slope * (frame_times - times_high[lo_idx]) + convolved[lo_idx]


# nilearn's double gammas: (delay, undershoot, dispersion, undershoot dispersion, ratio)
_KERNELS = {"spm": (6.0, 16.0, 1.0, 1.0, 0.167), "glover": (6.0, 12.0, 0.9, 0.9, 0.48)}


def _hrf_kernel(tr: float, hrf: str, length_s: float = 32.0) -> np.ndarray:
    """nilearn's ``spm_hrf`` / ``glover_hrf`` at TR / 50, summing to 1."""
    from fri_app.imaging.distributions import gamma_pdf

    delay, under, disp, udisp, ratio = _KERNELS[hrf]
    dt = tr / OVERSAMPLING
    t = np.linspace(0, length_s, np.rint(float(length_s) / dt).astype(int))
    h = gamma_pdf(t, delay / disp, loc=dt, scale=disp) - ratio * gamma_pdf(t, under / udisp, loc=dt, scale=udisp)
    return h / h.sum()


def _cosine_drift(high_pass_hz: float, frame_times: np.ndarray) -> np.ndarray:
    """nilearn's ``create_cosine_drift``: the DCT basis below ``high_pass_hz``, then a constant."""
    n = len(frame_times)
    steps = np.arange(n)
    dt = (frame_times[-1] - frame_times[0]) / (n - 1)
    order = np.minimum(n - 1, int(np.floor(2 * n * high_pass_hz * dt)))
    drift = np.zeros((n, order + 1))
    normalizer = np.sqrt(2.0 / n)
    for k in range(1, order + 1):
        drift[:, k - 1] = normalizer * np.cos((np.pi / n) * (steps + 0.5) * k)
    drift[:, -1] = 1.0
    return drift


def _full_rank(X: np.ndarray, cmax: float = 1e15) -> np.ndarray:
    """nilearn's ``full_rank``: a design whose condition number is >= ``cmax`` has its singular
    values lifted until it is not."""
    from scipy import linalg

    U, s, V = linalg.svd(X, full_matrices=False)
    if s.max() / s.min() < cmax:
        return X
    lda = (s.max() - cmax * s.min()) / (cmax - 1)
    return np.dot(U, np.dot(np.diag(s + lda), V))


def parse_contrast(expr: str, conditions) -> dict[str, float]:
    """'precision - power' -> {'precision': 1, 'power': -1}; '2*A - B - C'; 'A' (vs rest).

    Condition names may hold letters, digits, '_', '.', '-' inside but are matched longest
    first against the known conditions, so "pre-grasp - rest" works when "pre-grasp" is known.
    """
    conditions = list(conditions)
    text = expr.strip()
    if not text:
        raise UserError("empty contrast")
    weights: dict[str, float] = {}
    pos = 0
    names = sorted(conditions, key=len, reverse=True)
    pattern = re.compile(r"\s*([+-])?\s*(?:(\d+(?:\.\d*)?|\.\d+)\s*\*?\s*)?")
    while pos < len(text):
        m = pattern.match(text, pos)
        sign, number = m.group(1), m.group(2)
        pos = m.end()
        if weights and sign is None:
            raise UserError(f"cannot parse contrast {expr!r}: terms must be joined by + or -")
        name = next((n for n in names if text.startswith(n, pos)
                     and (pos + len(n) == len(text) or text[pos + len(n)] in " +-*")), None)
        if name is None:
            token = re.match(r"[^\s+*]+(?:-[^\s+*-]+)*", text[pos:])
            bad = token.group(0) if token else text[pos:]
            raise UserError(f"contrast {expr!r} names unknown condition {bad!r}; known: "
                            f"{', '.join(sorted(conditions))}")
        pos += len(name)
        w = float(number) if number else 1.0
        weights[name] = weights.get(name, 0.0) + (-w if sign == "-" else w)
        rest = text[pos:].lstrip()
        pos = len(text) - len(rest)
    return weights


def contrast_vector(expr: str, columns, conditions) -> np.ndarray:
    weights = parse_contrast(expr, conditions)
    vec = np.zeros(len(columns))
    cols = list(columns)
    for name, w in weights.items():
        vec[cols.index(name)] = w
    if not np.any(vec):
        raise UserError(f"contrast {expr!r} has all-zero weights")
    return vec


@dataclass
class Fit:
    labels: np.ndarray
    results: dict
    design: pd.DataFrame
    conditions: list[str]
    rho: np.ndarray | None = None


def ar1_coefficients(residuals: np.ndarray, X: np.ndarray, bias_correct: bool = True
                     ) -> np.ndarray:
    """AR(1) coefficient per voxel from OLS residuals (scans x voxels).

    Without correction this is nilearn's Yule-Walker estimate (run_glm, noise_model="ar1").
    Residuals of a regression are biased towards negative autocorrelation, strongly so in
    short runs, which makes nilearn's t values too large (white noise, 84-scan block design:
    z sd 1.07 instead of 1; AR(1) 0.3 noise: 1.15). The correction follows the idea of
    Worsley et al. (2002, fmristat) carried to the full AR(1) covariance: with R = I - X X+,
    Sigma(rho)_ij = rho^|i-j| and S the lag-1 shift, the expected residual lag-1 ratio is
    r(rho) = tr(S R Sigma R) / tr(R Sigma R); it is monotonic in rho, so the observed ratio is
    mapped back through r^-1 (a 200-point table).
    """
    e = np.asarray(residuals, dtype=float)
    n = e.shape[0]
    y = e - e.mean()  # as nilearn's _yule_walker (one global mean)
    c0 = np.einsum("tv,tv->v", y, y)
    c1 = np.einsum("tv,tv->v", y[1:], y[:-1])
    if not bias_correct:
        return (c1 / (n - 1)) / (c0 / n)
    X = np.ascontiguousarray(X, dtype=float)
    expected, grid = _bias_table.get_or_build((X.shape, X.tobytes()), lambda: _ar1_bias_table(X))
    observed = c1 / np.where(c0 > 0, c0, 1.0)
    return np.interp(observed, expected, grid)


# The bias correction's table depends on the design alone: built once per design matrix (an
# n x n product and a 200-point polynomial table, ~10-40 ms at 100-300 scans) instead of for
# every subject's voxel fit and area fit.
_bias_table: LRU = LRU(max_items=DESIGNS_KEPT)


def _ar1_bias_table(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(expected residual lag-1 ratio, the AR(1) coefficients it comes from) for design ``X``."""
    n = X.shape[0]
    R = np.eye(n) - X @ np.linalg.pinv(X)
    RSR_t = (R @ np.eye(n, k=1) @ R).T  # tr(S R Sig R) = tr(R S R Sig) = sum((R S R)' * Sig)
    lags = np.abs(np.subtract.outer(np.arange(n), np.arange(n))).ravel()
    # Sig = rho^lag: both traces are polynomials in rho with these coefficients per lag
    coef_num = np.bincount(lags, weights=RSR_t.ravel(), minlength=n)
    coef_den = np.bincount(lags, weights=R.ravel(), minlength=n)  # tr(R Sig R) = sum(R * Sig)
    grid = np.linspace(-0.95, 0.95, 200)
    powers = grid[:, None] ** np.arange(n)[None, :]
    expected = (powers @ coef_num) / (powers @ coef_den)
    return expected, grid


class Regression:
    """One least-squares fit of ``Y`` (scans x voxels) on design ``X`` after AR(1) prewhitening
    with coefficient ``rho`` (0: ordinary least squares): nilearn's ``OLSModel``/``ARModel``
    ``.fit`` and the attributes its ``RegressionResults`` give a t contrast."""

    def __init__(self, X: np.ndarray, Y: np.ndarray, rho: float = 0.0) -> None:
        from scipy import linalg

        wX, wY = _whiten(X, rho), _whiten(Y, rho)
        calc_beta = linalg.pinv(wX)
        self.cov = np.dot(calc_beta, np.transpose(calc_beta))  # normalized_cov_beta
        self.theta = np.dot(calc_beta, wY)
        wresid = wY - np.dot(wX, self.theta)
        self.dispersion = np.sum(wresid**2, 0) / (wX.shape[0] - wX.shape[1])
        eps = np.abs(X).sum() * np.finfo(np.float64).eps
        self.df_residuals = wX.shape[0] - np.linalg.matrix_rank(X, eps)
        self._X, self._Y = X, Y

    @property
    def residuals(self) -> np.ndarray:
        """Y - X beta (not whitened)."""
        return self._Y - np.dot(self._X, self.theta)

    def t_contrast(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(effect, variance) per voxel of the contrast row ``c`` (as nilearn's ``Tcontrast``:
        the variance is its sd squared)."""
        c = np.atleast_2d(c)
        effect = np.dot(c, self.theta)
        sd = np.sqrt(np.dot(c, np.dot(self.cov, np.transpose(c)))[:, :, np.newaxis] * self.dispersion)
        return np.squeeze(effect), np.squeeze(sd) ** 2


def ols_residuals(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Y - X beta of the ordinary least-squares fit, as ``Regression(X, Y).residuals`` computes
    them (the same operations: the same values), without the fit's whitened residuals, variances
    and covariance, which the AR(1) estimate does not read (one product and two passes over
    scans x voxels fewer)."""
    from scipy import linalg

    X = np.asarray(X, np.float64)
    return Y - np.dot(X, np.dot(linalg.pinv(X), Y))


def _whiten(A: np.ndarray, rho: float) -> np.ndarray:
    A = np.asarray(A, np.float64)
    if rho == 0.0:
        return A
    out = A.copy()
    out[1:] -= rho * A[:-1]
    return out


def fit(Y: np.ndarray, design: pd.DataFrame, conditions, noise_model: str = "ar1",
        bias_correct: bool = True, pool: str = "global", bins: int = 100) -> Fit:
    """Voxel-wise GLM, as nilearn's ``run_glm``.

    noise_model "ar1": AR(1) prewhitening. ``pool="voxel"`` uses each voxel's own AR(1)
    estimate binned to 1/bins (nilearn's run_glm; with bias_correct=False it *is* run_glm);
    ``pool="global"`` (default) one pooled estimate, the median over voxels, as SPM's pooled
    AR(1): per-voxel estimates from ~100 scans are so noisy that prewhitening with them
    inflates t (AR(1) 0.3 noise, 84 scans: z sd 1.04 per voxel vs 1.00 pooled).
    """
    X = np.asarray(design.values, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if noise_model == "ols":
        return Fit(np.zeros(Y.shape[1]), {0.0: Regression(X, Y)}, design, list(conditions))
    if noise_model != "ar1":
        raise UserError(f"unknown noise model {noise_model!r}; use ar1 or ols")
    rho = np.clip(ar1_coefficients(ols_residuals(X, Y), X, bias_correct), -0.99, 0.99)
    if pool == "global":
        rho = np.full_like(rho, float(np.median(rho)))
    elif pool != "voxel":
        raise UserError(f"unknown AR pooling {pool!r}; use global or voxel")
    binned = (rho * bins).astype(int) * 1.0 / bins  # as nilearn's run_glm
    values, which = np.unique(binned, return_inverse=True)
    names = np.array([str(v) for v in values])  # nilearn's labels: str of each voxel's AR(1)
    labels = names[which.ravel()]
    if values.size == 1:  # pooled: one model for every voxel, no column selection (a copy of Y)
        return Fit(labels, {names[0]: Regression(X, Y, values[0])}, design, list(conditions), rho)
    results = {}
    for k, value in enumerate(values):
        results[names[k]] = Regression(X, Y[:, which.ravel() == k], value)
    return Fit(labels, results, design, list(conditions), rho)


TINY = 1e-50  # nilearn's: the smallest variance a t divides by
DOF_MAX = 1e10  # nilearn's: the largest degrees of freedom its p values use


class ContrastMaps:
    """t, z, p (one-sided, positive direction, as nilearn's p_value), two-sided p, effect.

    The statistics are nilearn's ``Contrast``'s, computed when first read: a group's first
    levels need only the subjects' effects, and Student's t survival function and CDF over a
    whole brain are the costliest part of a contrast (~20 ms each per 50 000 voxels)."""

    def __init__(self, name: str, effect: np.ndarray, variance: np.ndarray, dof: float) -> None:
        self.name = name
        self.effect = np.asarray(effect).ravel()
        self.variance = np.asarray(variance).ravel()
        self.dof = float(dof)
        self._t = self._z = self._p = None

    @property
    def t(self) -> np.ndarray:
        if self._t is None:
            self._t = self.effect / np.sqrt(np.maximum(self.variance, TINY))
        return self._t

    @property
    def p(self) -> np.ndarray:
        if self._p is None:
            from fri_app.imaging.distributions import t_sf

            self._p = t_sf(self.t, min(self.dof, DOF_MAX))
        return self._p

    @property
    def z(self) -> np.ndarray:
        """nilearn's ``z_score``: from the upper tail where it is the smaller one, else the lower."""
        if self._z is None:
            from fri_app.imaging.distributions import norm_isf, norm_ppf, t_cdf

            z_sf = norm_isf(np.clip(self.p, 1.0e-300, 1.0 - 1.0e-16))
            lower = z_sf < 0
            z = z_sf.copy()
            if lower.any():
                below = np.clip(t_cdf(self.t[lower], min(self.dof, DOF_MAX)), 1.0e-300, 1.0 - 1.0e-16)
                z[lower] = norm_ppf(below)
            self._z = z
        return self._z

    @property
    def p_two_sided(self) -> np.ndarray:
        return np.minimum(1.0, 2.0 * np.minimum(self.p, 1.0 - self.p))


def contrast(glm: Fit, expr: str) -> ContrastMaps:
    """The t contrast ``expr`` of a fit (nilearn's ``compute_contrast(..., stat_type="t")``)."""
    vec = contrast_vector(expr, glm.design.columns, glm.conditions)
    effect = np.zeros(glm.labels.size)
    variance = np.zeros(glm.labels.size)
    for label, reg in glm.results.items():
        here = glm.labels == label
        effect[here], variance[here] = reg.t_contrast(vec)
    return ContrastMaps(expr, effect, variance, reg.df_residuals)


def z_threshold(z: np.ndarray, p_value: float = 0.001, correction: str = "none",
                alpha: float = 0.05, two_sided: bool = True) -> float:
    """The |z| above which a voxel is significant, as nilearn's ``threshold_stats_img``:
    correction "none" (height_control "fpr") at ``p_value``, "fdr" (Benjamini-Hochberg) or
    "bonferroni" at ``alpha``; two-sided halves the level and tests |z|."""
    from fri_app.imaging.distributions import norm_isf

    if correction == "none":
        if not (0 < p_value < 1):
            raise UserError("p threshold must be in (0, 1)")
        return float(norm_isf(p_value / 2 if two_sided else p_value))
    if not (0 < alpha < 1):
        raise UserError(f"{correction} alpha must be in (0, 1)")
    level = alpha / 2 if two_sided else alpha
    values = np.abs(np.asarray(z, float)) if two_sided else np.asarray(z, float)
    if correction == "fdr":
        return fdr_threshold(values, level)
    if correction == "bonferroni":
        return float(norm_isf(level / values.size))
    raise UserError(f"unknown correction {correction!r}; use none, fdr or bonferroni")


def fdr_threshold(z: np.ndarray, alpha: float) -> float:
    """nilearn's ``fdr_threshold``: the Benjamini-Hochberg threshold of the z values at ``alpha``
    (inf when none passes)."""
    from fri_app.imaging.distributions import norm_sf

    z_sorted = -np.sort(-np.asarray(z, float))
    p = norm_sf(z_sorted)
    n = len(p)
    passing = p < alpha * np.linspace(1 / n, 1, n)
    return float(z_sorted[passing][-1] - 1.0e-12) if passing.any() else float("inf")


def clusters(z_vol: np.ndarray, threshold: float, min_voxels: int = 1, two_sided: bool = True
             ) -> list[dict]:
    """Connected (26-neighbour) supra-threshold clusters of a 3-D z volume, largest first.

    Each: sign, size (voxels), peak index (i, j, k), peak z."""
    from scipy import ndimage

    out = []
    signs = (1, -1) if two_sided else (1,)
    structure = np.ones((3, 3, 3), bool)
    for sign in signs:
        mask = sign * z_vol > threshold
        labels, n = ndimage.label(mask, structure=structure)
        if n == 0:
            continue
        idx = np.arange(1, n + 1)
        sizes = ndimage.sum(mask, labels, idx)
        peaks = ndimage.maximum_position(sign * z_vol, labels, idx)
        for size, peak in zip(sizes, peaks):
            if size >= min_voxels:
                out.append({"sign": sign, "size_voxels": int(size),
                            "peak_ijk": tuple(int(v) for v in peak),
                            "peak_z": float(z_vol[peak])})
    out.sort(key=lambda c: (-c["size_voxels"], -abs(c["peak_z"])))
    return out
