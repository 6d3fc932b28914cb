"""First-level GLM with nilearn's pieces, contrasts by name, thresholds and cluster tables.

nilearn does the design matrix (``make_first_level_design_matrix``: the conditions convolved
with the SPM HRF, cosine drifts), the fit (``run_glm`` with AR(1) noise) and the contrasts
(``compute_contrast``). Written here: parsing contrast strings ("precision - power",
"2*A - B - C") into weight vectors, a bias-corrected pooled AR(1) (see ``ar1_coefficients``),
thresholds (uncorrected p, FDR, Bonferroni; cluster extent) and the cluster table. Tests check
them against nilearn's ``run_glm``, ``FirstLevelModel`` and ``threshold_stats_img`` on shared
data.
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
    from nilearn.glm.first_level import make_first_level_design_matrix

    return make_first_level_design_matrix(times, events, hrf_model=hrf, drift_model="cosine",
                                          high_pass=high_pass_hz)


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


def fit(Y: np.ndarray, design: pd.DataFrame, conditions, noise_model: str = "ar1",
        bias_correct: bool = True, pool: str = "global", bins: int = 100) -> Fit:
    """Voxel-wise GLM with nilearn's OLSModel / ARModel.

    noise_model "ar1": AR(1) prewhitening. ``pool="voxel"`` uses each voxel's own AR(1)
    estimate binned to 1/bins (nilearn's run_glm; with bias_correct=False it *is* run_glm);
    ``pool="global"`` (default) one pooled estimate, the median over voxels, as SPM's pooled
    AR(1): per-voxel estimates from ~100 scans are so noisy that prewhitening with them
    inflates t (AR(1) 0.3 noise, 84 scans: z sd 1.04 per voxel vs 1.00 pooled).
    """
    from nilearn.glm.regression import ARModel, OLSModel

    X = np.asarray(design.values, dtype=float)
    Y = np.asarray(Y, dtype=float)
    ols = OLSModel(X).fit(Y)
    if noise_model == "ols":
        return Fit(np.zeros(Y.shape[1]), {0.0: ols}, design, list(conditions))
    if noise_model != "ar1":
        raise UserError(f"unknown noise model {noise_model!r}; use ar1 or ols")
    rho = np.clip(ar1_coefficients(ols.residuals, X, bias_correct), -0.99, 0.99)
    del ols
    if pool == "global":
        rho = np.full_like(rho, float(np.median(rho)))
    elif pool != "voxel":
        raise UserError(f"unknown AR pooling {pool!r}; use global or voxel")
    binned = (rho * bins).astype(int) * 1.0 / bins  # as nilearn's run_glm
    values, which = np.unique(binned, return_inverse=True)
    names = np.array([str(v) for v in values])  # nilearn's labels: str of each voxel's AR(1)
    labels = names[which.ravel()]
    if values.size == 1:  # pooled: one model for every voxel, no column selection (a copy of Y)
        return Fit(labels, {names[0]: ARModel(X, values[0]).fit(Y)}, design, list(conditions), rho)
    results = {}
    for k, value in enumerate(values):
        results[names[k]] = ARModel(X, value).fit(Y[:, which.ravel() == k])
    return Fit(labels, results, design, list(conditions), rho)


class ContrastMaps:
    """t, z, p (one-sided, positive direction, as nilearn's p_value), two-sided p, effect.

    The statistics are nilearn's ``Contrast``'s, computed when first read: a group's first
    levels need only the subjects' effects, and Student's t survival function and CDF over a
    whole brain are the costliest part of a contrast (~20 ms each per 50 000 voxels)."""

    def __init__(self, name: str, con) -> None:
        self.name = name
        self._con = con
        self.effect = np.asarray(con.effect_size()).ravel()
        self._z = self._p = None

    @property
    def t(self) -> np.ndarray:
        return np.asarray(self._con.stat_ if self._con.stat_ is not None else self._con.stat())

    @property
    def z(self) -> np.ndarray:
        if self._z is None:
            self._z = np.asarray(self._con.z_score())
        return self._z

    @property
    def p(self) -> np.ndarray:
        if self._p is None:  # z_score computed it on the way: the same values
            self._p = np.asarray(self._con.p_value_ if self._con.p_value_ is not None
                                 else self._con.p_value())
        return self._p

    @property
    def p_two_sided(self) -> np.ndarray:
        return np.minimum(1.0, 2.0 * np.minimum(self.p, 1.0 - self.p))


def contrast(glm: Fit, expr: str) -> ContrastMaps:
    from nilearn.glm.contrasts import compute_contrast

    vec = contrast_vector(expr, glm.design.columns, glm.conditions)
    return ContrastMaps(expr, compute_contrast(glm.labels, glm.results, vec, stat_type="t"))


def z_threshold(z: np.ndarray, p_value: float = 0.001, correction: str = "none",
                alpha: float = 0.05, two_sided: bool = True) -> float:
    """The |z| above which a voxel is significant, as nilearn's ``threshold_stats_img``:
    correction "none" (height_control "fpr") at ``p_value``, "fdr" (Benjamini-Hochberg) or
    "bonferroni" at ``alpha``; two-sided halves the level and tests |z|."""
    from scipy import stats

    if correction == "none":
        if not (0 < p_value < 1):
            raise UserError("p threshold must be in (0, 1)")
        return float(stats.norm.isf(p_value / 2 if two_sided else p_value))
    if not (0 < alpha < 1):
        raise UserError(f"{correction} alpha must be in (0, 1)")
    level = alpha / 2 if two_sided else alpha
    values = np.abs(np.asarray(z, float)) if two_sided else np.asarray(z, float)
    if correction == "fdr":
        from nilearn.glm import fdr_threshold

        return float(fdr_threshold(values, level))
    if correction == "bonferroni":
        return float(stats.norm.isf(level / values.size))
    raise UserError(f"unknown correction {correction!r}; use none, fdr or bonferroni")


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
