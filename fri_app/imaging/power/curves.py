"""Power from simulated studies: the fraction of K simulated studies of N subjects whose group
one-sample t reproduces a finding (``sign * t > 0`` and two-sided ``p < alpha``, the verdict rule
of ``area_stats``), for N on a grid.

How a study is simulated (Desmond & Glover 2002's approach, at the ROI level of Mumford & Nichols
2008): its N subjects are drawn with replacement from the M simulated subjects (a bootstrap of
subjects: the M subjects' noise-free estimates are the sample of the population's spread of true
effects — their parameters and their own trials), and each drawn subject is scanned afresh: its
estimate is its noise-free estimate plus N(0, its scan-noise variance). This is valid because
the two-level model of a group study has exactly these two sources — between subjects (which
subject) and within (which scan) — and the second is known exactly at the ROI level
(:mod:`~fri_app.imaging.power.estimates`); a subject drawn twice is scanned twice, as a
re-test. It cannot add spread the M subjects do not show: with few subjects the curve is only
as good as their sample (use M >= 8).

Common random numbers: study k at N + 1 subjects is study k at N plus one more subject, so the
curve is smooth; what Monte-Carlo noise is left is removed by a monotone (isotonic, pool-adjacent-
violators) fit in the direction of the population effect — power cannot fall with N while the
effect has the finding's sign. ``power_mc`` keeps the raw fractions, with their standard errors.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fri_app.common.errors import UserError
from fri_app.imaging import locations
from fri_app.imaging.distributions import t_isf
from fri_app.imaging.effect_size import EffectSize, cohens_d

DEFAULT_N_SUBJECTS = tuple(range(4, 41))
DEFAULT_STUDIES = 2000
TARGET_POWER = 0.8


MAX_OMNIBUS_CONDITIONS = 8


def skip_reason(expected: dict) -> str | None:
    """Why a protocol's imaging finding gets no power figure (None: it gets one). A modulation
    with ``test: "any"`` over more than :data:`MAX_OMNIBUS_CONDITIONS` conditions: its test
    (Hotelling's T² over k − 1 contrasts, :func:`omnibus_power_curve`) needs more subjects than
    k − 1 in every study, and 8 simulated subjects cannot give the covariance of more contrasts."""
    if expected.get("kind") == "modulation" and expected.get("test") == "any" \
            and len(expected.get("conditions") or []) > MAX_OMNIBUS_CONDITIONS:
        return (f"test 'any' over more than {MAX_OMNIBUS_CONDITIONS} conditions: Hotelling's T² over "
                "that many contrasts needs more subjects than the simulated ones can estimate a "
                "covariance for")
    return None


def omnibus_contrasts(conditions) -> tuple[str, ...]:
    """An omnibus test's contrasts: each condition after the first minus the first (k − 1 of them:
    all conditions equal exactly when all are 0)."""
    conditions = list(conditions)
    return tuple(f"{c} - {conditions[0]}" for c in conditions[1:])


@dataclass(frozen=True)
class Finding:
    """What a study should show: ``contrast`` in ``area`` with ``sign`` (+1 / -1; 0: either
    direction) at ``alpha``; ``expects`` "none" (with sign 0): the source found no difference, so
    the finding holds when a two-sided test finds none."""

    area: str
    contrast: str
    sign: int = 1
    alpha: float = 0.05
    name: str = ""
    expects: str = "effect"
    # an omnibus finding ("any" difference over k > 2 conditions): its k − 1 contrasts, tested
    # together by Hotelling's T² (``contrast`` then names them)
    contrasts: tuple[str, ...] = ()

    def __post_init__(self):
        if self.sign not in (1, -1, 0):
            raise UserError("a finding's sign is +1, -1 or 0 (either direction)")
        if not (0 < self.alpha < 1):
            raise UserError("a finding's alpha must be in (0, 1)")
        if self.expects not in ("effect", "none") or (self.expects == "none" and self.sign != 0):
            raise UserError("a finding expects an 'effect' or, with sign 0, 'none'")
        if self.contrasts and (self.sign != 0 or self.expects != "effect" or len(self.contrasts) < 2):
            raise UserError("an omnibus finding tests two or more contrasts, in either direction")

    @property
    def tested(self) -> tuple[str, ...]:
        """The contrasts whose estimates the finding needs."""
        return self.contrasts or (self.contrast,)

    @property
    def key(self) -> str:
        return "_".join(locations.parse_key(self.area))

    def reproduced(self, t, p) -> np.ndarray:
        """The verdict of group t values with two-sided p values."""
        t, p = np.asarray(t), np.asarray(p)
        if self.expects == "none":
            return p >= self.alpha
        return (p < self.alpha) & ((self.sign * t > 0) | (self.sign == 0))

    @classmethod
    def from_expected(cls, expected: dict) -> Finding:
        """From a protocol's ``expected`` entry: an "activation" (contrast, area, sign
        "positive"/"negative", "none": no difference expected, alpha, finding), or a "modulation"
        (area, conditions in order): the linear trend over its conditions, either direction unless
        a sign is given; with ``test: "any"`` over two conditions, their difference two-sided, over
        more the omnibus test of every condition against the first (Hotelling's T²).
        Behaviour findings, and those :func:`skip_reason` names, have none (UserError)."""
        kind = expected.get("kind", "activation")
        reason = skip_reason(expected)
        if reason:
            raise UserError(f"no power figure for this finding: {reason}")
        if kind == "modulation" and expected.get("test") == "any":
            conditions = list(expected["conditions"])
            if len(conditions) == 2:
                contrast, default_sign = f"{conditions[1]} - {conditions[0]}", "either"
            else:
                tested = omnibus_contrasts(conditions)
                return cls(expected["area"], "any of: " + ", ".join(tested), 0,
                           float(expected.get("alpha", 0.05)), str(expected.get("finding", "")),
                           contrasts=tested)
        elif kind == "modulation":
            contrast, default_sign = trend_contrast(expected["conditions"]), "either"
        elif kind == "activation":
            contrast, default_sign = expected["contrast"], "positive"
        else:
            raise UserError(f"a {kind!r} finding has no imaging power analysis")
        given = expected.get("sign", default_sign)
        sign = {"positive": 1, "negative": -1, "either": 0, "none": 0}.get(given)
        if sign is None:
            raise UserError("an expected finding's sign is positive, negative, either or none")
        return cls(expected["area"], contrast, sign, float(expected.get("alpha", 0.05)),
                   str(expected.get("finding", "")), "none" if given == "none" else "effect")


def trend_contrast(conditions) -> str:
    """The linear trend over conditions in order, as a contrast: ["small", "medium", "large"]
    -> "large - small"; four -> "3*d + c - b - 3*a"."""
    conditions = list(conditions)
    if len(conditions) < 2:
        raise UserError("a modulation needs at least two conditions")
    k = len(conditions)
    weights = [2 * i - (k - 1) for i in range(k)]  # integers, centred, symmetric
    divisor = np.gcd.reduce([abs(w) for w in weights if w])
    terms = [(w // divisor, c) for w, c in zip(weights, conditions) if w]
    terms.sort(key=lambda wc: -wc[0])  # the weights are symmetric: the first one is positive
    parts = []
    for w, c in terms:
        joint = "" if not parts else (" + " if w > 0 else " - ")
        parts.append(f"{joint}{'' if abs(w) == 1 else f'{abs(w)}*'}{c}")
    return "".join(parts)


@dataclass
class PowerCurve:
    """Power against the number of subjects (``n_subjects``), monotone, with the raw Monte-Carlo
    fractions and their standard errors."""

    n_subjects: list[int]
    power: list[float]
    power_mc: list[float]
    mc_se: list[float]
    k_studies: int

    def as_dict(self) -> dict[str, float]:
        return {str(n): round(float(p), 4) for n, p in zip(self.n_subjects, self.power)}

    def n_for(self, target: float = TARGET_POWER) -> int | None:
        """The smallest N with power >= ``target`` (None: none on the grid)."""
        return next((n for n, p in zip(self.n_subjects, self.power) if p >= target), None)


def isotonic(y, increasing: bool = True) -> np.ndarray:
    """The least-squares monotone fit of ``y`` (pool adjacent violators, equal weights)."""
    y = np.asarray(y, dtype=float)
    if not increasing:
        return -isotonic(-y, True)
    blocks: list[list[float]] = []  # [mean, count]
    for v in y:
        blocks.append([v, 1.0])
        while len(blocks) > 1 and blocks[-2][0] > blocks[-1][0]:
            m2, c2 = blocks.pop()
            m1, c1 = blocks.pop()
            blocks.append([(m1 * c1 + m2 * c2) / (c1 + c2), c1 + c2])
    return np.concatenate([np.full(int(c), m) for m, c in blocks])


def _check_inputs(mean, variance, n_subjects) -> tuple[np.ndarray, np.ndarray, list[int]]:
    mean = np.asarray(mean, dtype=float).ravel()
    variance = np.asarray(variance, dtype=float).ravel()
    if mean.size < 2 or mean.shape != variance.shape:
        raise UserError("power needs at least 2 subjects' estimates and one variance each")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(variance)) and np.all(variance >= 0)):
        raise UserError("power: estimates must be finite and variances >= 0")
    ns = sorted({int(n) for n in n_subjects})
    if not ns or ns[0] < 2:
        raise UserError("power: every number of subjects must be >= 2")
    return mean, variance, ns


def simulated_t(mean, variance, n_subjects, k_studies: int, rng: np.random.Generator,
                z: np.ndarray | None = None, idx: np.ndarray | None = None) -> np.ndarray:
    """(len(n_subjects), k_studies) group t values of simulated studies (module docstring), with
    common random numbers across N: draws ``idx`` (which subjects) and ``z`` (their scan noise),
    (k_studies, max N), may be given to share them across calls too."""
    n_max = max(n_subjects)
    if idx is None:
        idx = rng.integers(0, mean.size, (k_studies, n_max))
    if z is None:
        z = rng.standard_normal((k_studies, n_max))
    x = mean[idx] + np.sqrt(variance[idx]) * z
    out = np.empty((len(n_subjects), k_studies))
    for row, n in enumerate(n_subjects):
        part = x[:, :n]
        sd = part.std(axis=1, ddof=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = part.mean(axis=1) / (sd / np.sqrt(n))
        out[row] = np.nan_to_num(t, nan=0.0, posinf=1e12, neginf=-1e12)
    return out


def power_curve(mean, variance, n_subjects=DEFAULT_N_SUBJECTS, alpha: float = 0.05, sign: int = 1,
                k_studies: int = DEFAULT_STUDIES, seed: int = 0) -> PowerCurve:
    """Power of a group one-sample t to reproduce an effect of ``sign`` at ``alpha`` (two-sided p)
    for each N, from the subjects' noise-free estimates ``mean`` and scan-noise ``variance``.

    Parameters
    ----------
    mean, variance : array-like, one per simulated subject
        (:meth:`RoiEstimates.select`.)
    n_subjects : iterable of int
        The group sizes (default 4..40).
    alpha : float
        The finding's alpha (two-sided, as ``area_stats``' p).
    sign : +1, -1 or 0
        The finding's direction (0: either).
    k_studies : int
        Simulated studies per N.
    seed : int

    Returns
    -------
    PowerCurve

    Example
    -------
    >>> curve = power_curve([0.1, 0.2, 0.05, 0.15], [0.01] * 4, n_subjects=[4, 8, 16])
    >>> curve.as_dict(), curve.n_for(0.8)                 # doctest: +SKIP
    """
    mean, variance, ns = _check_inputs(mean, variance, n_subjects)
    if int(k_studies) < 10:
        raise UserError("power: simulate at least 10 studies")
    rng = np.random.default_rng([int(seed), 0x90E7])
    t = simulated_t(mean, variance, ns, int(k_studies), rng)
    crit = t_isf(alpha / 2, np.array(ns) - 1)[:, None]
    hits = ((np.abs(t) if sign == 0 else sign * t) > crit).mean(axis=1)
    se = np.sqrt(hits * (1 - hits) / int(k_studies))
    increasing = sign == 0 or sign * float(mean.mean()) >= 0
    return PowerCurve(ns, [float(p) for p in isotonic(hits, increasing)], [float(p) for p in hits],
                      [float(s) for s in se], int(k_studies))


def simulated_t2_p(mean, covariance, n_subjects, k_studies: int, rng: np.random.Generator,
                   z: np.ndarray | None = None, idx: np.ndarray | None = None) -> np.ndarray:
    """(len(n_subjects), k_studies) p values of the one-sample Hotelling T² of simulated studies:
    each drawn subject's p contrast estimates are its noise-free ones plus scan noise of its own
    covariance (common random numbers across N, as :func:`simulated_t`). A study of N <= p
    subjects cannot run the test: p = 1."""
    from scipy import stats  # only here: its import costs ~1.2 CPU s

    mean = np.asarray(mean, float)
    cov = np.asarray(covariance, float)
    s_count, p = mean.shape
    n_max = max(n_subjects)
    if idx is None:
        idx = rng.integers(0, s_count, (k_studies, n_max))
    if z is None:
        z = rng.standard_normal((k_studies, n_max, p))
    jitter = 1e-12 * np.eye(p) * max(1e-30, float(np.max(np.abs(np.diagonal(cov, axis1=1, axis2=2)))))
    chol = np.linalg.cholesky(cov + jitter)
    x = mean[idx] + np.einsum("knij,knj->kni", chol[idx], z)
    out = np.ones((len(n_subjects), k_studies))
    for row, n in enumerate(n_subjects):
        if n <= p:
            continue
        part = x[:, :n]
        xbar = part.mean(axis=1)
        dev = part - xbar[:, None, :]
        S = np.einsum("kni,knj->kij", dev, dev) / (n - 1)
        t2 = n * np.einsum("ki,ki->k", xbar, np.linalg.solve(S + jitter, xbar[..., None])[..., 0])
        f = (n - p) / (p * (n - 1)) * t2
        out[row] = stats.f.sf(np.nan_to_num(f, nan=0.0), p, n - p)
    return out


def omnibus_power_curve(mean, covariance, n_subjects=DEFAULT_N_SUBJECTS, alpha: float = 0.05,
                        k_studies: int = DEFAULT_STUDIES, seed: int = 0) -> PowerCurve:
    """Power of the one-sample Hotelling T² (all p contrasts 0, i.e. every condition equal,
    against any difference: the multivariate test of a repeated-measures design) at ``alpha``,
    from the subjects' noise-free estimates ``mean`` (subjects, p) and scan-noise ``covariance``
    (subjects, p, p). Non-decreasing in N (isotonic fit, as :func:`power_curve`)."""
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(covariance, dtype=float)
    if mean.ndim != 2 or mean.shape[0] < 2 or cov.shape != (*mean.shape, mean.shape[1]):
        raise UserError("omnibus power needs at least 2 subjects' estimates of p contrasts and a p x p "
                        "covariance each")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
        raise UserError("power: estimates must be finite")
    ns = sorted({int(n) for n in n_subjects})
    if not ns or ns[0] < 2:
        raise UserError("power: every number of subjects must be >= 2")
    if int(k_studies) < 10:
        raise UserError("power: simulate at least 10 studies")
    rng = np.random.default_rng([int(seed), 0x90E8])
    pvals = simulated_t2_p(mean, cov, ns, int(k_studies), rng)
    hits = (pvals < alpha).mean(axis=1)
    se = np.sqrt(hits * (1 - hits) / int(k_studies))
    return PowerCurve(ns, [float(p) for p in isotonic(hits, True)], [float(p) for p in hits],
                      [float(s) for s in se], int(k_studies))


def omnibus_d(mean, covariance) -> float:
    """The multivariate effect size the subjects imply (Mahalanobis D of the mean effect over the
    observed spread: between-subject covariance + the mean scan-noise covariance); D reduces to
    :func:`population_d`'s |d| for one contrast."""
    mean, cov = np.asarray(mean, float), np.asarray(covariance, float)
    spread = np.atleast_2d(np.cov(mean, rowvar=False, ddof=1)) + cov.mean(axis=0)
    m = mean.mean(axis=0)
    try:
        return float(np.sqrt(max(0.0, m @ np.linalg.solve(spread, m))))
    except np.linalg.LinAlgError:
        return 0.0


def population_d(mean, variance) -> float:
    """The population effect size the simulated subjects imply: mean of the true effects over
    the sd of an observed one (between-subject variance + the mean scan-noise variance)."""
    mean, variance = np.asarray(mean, float), np.asarray(variance, float)
    spread = float(mean.var(ddof=1) + variance.mean())
    return float(mean.mean() / np.sqrt(spread)) if spread > 0 else 0.0


@dataclass
class FindingPower:
    """One finding's effect size and power (``as_dict``: the issue's JSON entry)."""

    finding: Finding
    effect_size: EffectSize  # of one simulated study of the M subjects, each scanned once
    population_d: float
    curve: PowerCurve  # at the trials per condition as given
    by_trials: dict[int, PowerCurve] = field(default_factory=dict)
    effect_size_of: str = ""  # an omnibus finding: the contrast its d is of (its largest)

    @property
    def n_for_80(self) -> int | None:
        return self.curve.n_for(TARGET_POWER)

    def as_dict(self) -> dict:
        f, es = self.finding, self.effect_size
        out = {"finding": f.name, "area": f.key, "contrast": f.contrast, "sign": f.sign,
               "alpha": f.alpha,
               "test": ("Hotelling T² over the contrasts (any difference)" if f.contrasts
                        else "two-sided" if f.sign == 0 else "two-sided p, the finding's sign"),
               "expects": f.expects, "effect_size_d": round(es.d, 4),
               "ci95": [round(es.ci95[0], 4), round(es.ci95[1], 4)], "t": round(es.t, 4),
               "p": es.p, "n_simulated_subjects": es.n, "population_d": round(self.population_d, 4),
               "power": self.curve.as_dict(), "n_for_80": self.n_for_80,
               "power_by_trials": {str(t): c.as_dict() for t, c in self.by_trials.items()},
               "n_for_80_by_trials": {str(t): c.n_for(TARGET_POWER) for t, c in self.by_trials.items()}}
        if f.contrasts:
            out.update(contrasts=list(f.contrasts), effect_size_of=self.effect_size_of,
                       note="an omnibus test: 'population_d' is the Mahalanobis D over the contrasts; "
                            "'effect_size_d' and 'ci95' are Cohen's d of the contrast named in "
                            "'effect_size_of' (the largest)")
        if f.expects == "none":
            # The source found no difference: "power" stays the two-sided test's chance of finding
            # one; the finding's own figure is the chance of finding none, 1 - that power.
            out.update(n_for_80=None, n_for_80_by_trials={str(t): None for t in self.by_trials},
                       probability_no_effect_found={n: round(1.0 - p, 4) for n, p in out["power"].items()},
                       probability_no_effect_found_by_trials={
                           str(t): {n: round(1.0 - p, 4) for n, p in c.as_dict().items()}
                           for t, c in self.by_trials.items()},
                       note="expects no effect: 'power' is the chance that a two-sided test finds one "
                            "anyway; 'probability_no_effect_found' (1 - power) is the chance the "
                            "study agrees with the source; no N gives 80 % power to an expected null")
        return out


def finding_power(finding: Finding, estimates, by_trials: dict | None = None,
                  n_subjects=DEFAULT_N_SUBJECTS, k_studies: int = DEFAULT_STUDIES,
                  seed: int = 0) -> FindingPower:
    """A finding's effect size (Cohen's d of the M subjects each scanned once, seeded) and power
    curves, from its :class:`RoiEstimates` (and those at other trials per condition)."""
    if finding.contrasts:
        return _omnibus_power(finding, estimates, by_trials, n_subjects, k_studies, seed)
    mean, variance = estimates.select(finding.contrast, finding.key)
    observed = mean + np.sqrt(variance) * np.random.default_rng([int(seed), 0x0B5]).standard_normal(mean.size)

    def curve(m, v):
        return power_curve(m, v, n_subjects, finding.alpha, finding.sign, k_studies, seed)

    return FindingPower(finding, cohens_d(observed), population_d(mean, variance), curve(mean, variance),
                        {t: curve(*est.select(finding.contrast, finding.key))
                         for t, est in (by_trials or {}).items()})


def _omnibus_power(finding: Finding, estimates, by_trials, n_subjects, k_studies: int, seed: int) -> FindingPower:
    """An omnibus finding: Hotelling T² power curves, the Mahalanobis D, and Cohen's d of its
    largest contrast (by |population d|)."""
    def curve(est):
        m, c = est.select_many(finding.contrasts, finding.key)
        return omnibus_power_curve(m, c, n_subjects, finding.alpha, k_studies, seed)

    largest = max(finding.contrasts, key=lambda c: abs(population_d(*estimates.select(c, finding.key))))
    mean, variance = estimates.select(largest, finding.key)
    observed = mean + np.sqrt(variance) * np.random.default_rng([int(seed), 0x0B5]).standard_normal(mean.size)
    return FindingPower(finding, cohens_d(observed), omnibus_d(*estimates.select_many(finding.contrasts, finding.key)),
                        curve(estimates), {t: curve(est) for t, est in (by_trials or {}).items()}, largest)


@dataclass
class PowerResult:
    """Every finding's power; ``to_dict`` is the JSON of ``fri power`` (the service adds the
    plot's path)."""

    findings: list[FindingPower]
    simulated_studies: int
    n_subjects: list[int]
    trials_per_condition: list[int]
    target_power: float = TARGET_POWER

    def to_dict(self) -> dict:
        return {"findings": [f.as_dict() for f in self.findings],
                "simulated_studies": self.simulated_studies, "n_subjects": self.n_subjects,
                "trials_per_condition": self.trials_per_condition,
                "target_power": self.target_power}
