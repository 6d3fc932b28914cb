"""Hemodynamics from the activity: the Balloon–Windkessel model (Friston et al. 2000, with the
revised BOLD output of Stephan et al. 2007), driven by each area's activity on the fine grid.

States per area: vasodilatory signal s, inflow f, blood volume v, deoxyhaemoglobin q (rest:
0, 1, 1, 1). As coded in SPM's ``spm_fx_fmri.m`` / ``spm_gx_fmri.m`` and TVB's
``fmri_balloon.py`` (both read; SPM integrates log f, v, q, we integrate the states)::

    ds/dt = efficacy * x - kappa * s - gamma * (f - 1)
    df/dt = s
    dv/dt = (f - v**(1/alpha)) / tau
    dq/dt = (f * E(f) / E0 - v**(1/alpha) * q / v) / tau,    E(f) = 1 - (1 - E0)**(1/f)
    y     = V0 * (k1 (1 - q) + k2 (1 - q/v) + k3 (1 - v)),
            k1 = 4.3 nu0 E0 TE,  k2 = epsilon r0 E0 TE,  k3 = 1 - epsilon

Constants: SPM's current ones (``spm_fx_fmri``: kappa 0.64, gamma 0.32, tau 2.00, alpha 0.32,
E0 0.4; ``spm_gx_fmri``: V0 4 %, TE 0.04 s, epsilon exp(0) = 1, r0 25 Hz, nu0 40.3 Hz). SPM labels
the output constants "for 1.5T"; Stephan et al. (2007)'s 3 T values were not verified, so none are
used. With the transit time of 2 s the impulse response peaks at ~4.5 s with an undershoot
trough near 12.6 s, inside the measured 4–7 s peak window; the Friston 2000 priors (tau 0.98 s)
peak at ~3 s (docs/imaging.md).

Scale: ``efficacy`` (the input's weight) is solved so that a sustained unit activation gives a
BOLD plateau of exactly 1 — the double gamma's scale — which ``AMPLITUDE_PCT`` / the noise
model's ``psc`` then turn into % signal change; stronger activation saturates, as the model does.

Integration: fixed-step fourth-order Runge–Kutta on the activity's own 0.1 s grid (the input
linear between samples), vectorised over areas (columns), each column with its own parameters.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fri_app.common.errors import UserError

FLOW_MIN = 0.05  # inflow is kept above this in the derivative: E(f) needs f > 0


@dataclass(frozen=True)
class BalloonParams:
    """Hemodynamic parameters of one area (or one subject). Defaults: SPM's ``spm_fx_fmri`` (H)
    and ``spm_gx_fmri`` (the "1.5T" biophysical constants)."""

    kappa: float = 0.64  # signal decay (1/s)
    gamma: float = 0.32  # flow-dependent elimination, autoregulation (1/s^2)
    tau: float = 2.0  # haemodynamic transit time (s)
    alpha: float = 0.32  # Grubb's exponent (stiffness)
    E0: float = 0.4  # resting oxygen extraction fraction
    V0: float = 4.0  # resting venous blood volume, in % (SPM writes V0 = 100 * 0.04)
    TE: float = 0.04  # echo time (s)
    epsilon: float = 1.0  # intra- to extravascular signal ratio
    nu0: float = 40.3  # frequency offset at the outer surface of magnetised vessels (Hz)
    r0: float = 25.0  # slope of intravascular relaxation rate vs extraction (Hz)

    def __post_init__(self):
        for name in ("kappa", "gamma", "tau", "alpha", "V0", "TE", "nu0", "r0"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise UserError(f"balloon {name} must be a positive number, got {value}")
        if not (0 < self.E0 < 1) or not (0 <= self.epsilon <= 3):
            raise UserError("balloon E0 must be in (0, 1) and epsilon in [0, 3]")

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


def _coefficients(p: BalloonParams) -> tuple[float, float, float]:
    # revised output coefficients, Stephan et al. 2007 Eq. 12 (as coded in spm_gx_fmri / TVB)
    k1 = 4.3 * p.nu0 * p.E0 * p.TE
    k2 = p.epsilon * p.r0 * p.E0 * p.TE
    return k1, k2, 1.0 - p.epsilon


def _extraction(f, E0):
    return 1.0 - (1.0 - E0) ** (1.0 / f)


def steady_state_bold(u: float, p: BalloonParams, efficacy: float = 1.0) -> float:
    """The BOLD plateau (in the units of V0) of a sustained input ``u``: s = 0, f = 1 + e u / gamma,
    v = f**alpha, q = v E(f) / E0."""
    f = 1.0 + efficacy * u / p.gamma
    if f <= 0:
        raise UserError("balloon: the sustained input drives the inflow below zero")
    v = f ** p.alpha
    q = v * _extraction(f, p.E0) / p.E0
    k1, k2, k3 = _coefficients(p)
    return float(p.V0 * (k1 * (1 - q) + k2 * (1 - q / v) + k3 * (1 - v)))


def unit_efficacy(p: BalloonParams) -> float:
    """The input efficacy at which a sustained unit activation gives a plateau of 1."""
    from scipy import optimize  # only here: its import costs ~0.4 CPU s

    return float(optimize.brentq(lambda e: steady_state_bold(1.0, p, e) - 1.0, 1e-6, 10.0,
                                 xtol=1e-12))


def _columns(params, n_cols: int) -> dict[str, np.ndarray]:
    """Per-column constants (with each column's unit efficacy) from one BalloonParams or a
    sequence of them (one per column), precomputed for the derivative."""
    if isinstance(params, BalloonParams):
        params = [params] * n_cols
    params = list(params)
    if len(params) != n_cols:
        raise UserError(f"balloon: {len(params)} parameter sets for {n_cols} areas")
    cache: dict[BalloonParams, float] = {}
    for p in params:
        if p not in cache:
            cache[p] = unit_efficacy(p)

    def col(values):
        return np.array(list(values), dtype=float)

    k = col(_coefficients(p) for p in params).reshape(n_cols, 3)
    return {"efficacy": col(cache[p] for p in params), "kappa": col(p.kappa for p in params),
            "gamma": col(p.gamma for p in params), "inv_tau": col(1 / p.tau for p in params),
            "inv_alpha": col(1 / p.alpha for p in params), "inv_E0": col(1 / p.E0 for p in params),
            "log_1mE0": col(np.log1p(-p.E0) for p in params),
            "V0k1": col(p.V0 for p in params) * k[:, 0], "V0k2": col(p.V0 for p in params) * k[:, 1],
            "V0k3": col(p.V0 for p in params) * k[:, 2]}


def _derivative(s, f, v, q, x, c: dict):
    f_safe = np.maximum(f, FLOW_MIN)
    v_out = v ** c["inv_alpha"]  # outflow, Friston et al. 2000 (balloon: v^(1/alpha))
    extraction = 1.0 - np.exp(c["log_1mE0"] / f_safe)  # E(f) = 1 - (1 - E0)^(1/f)
    ds = c["efficacy"] * x - c["kappa"] * s - c["gamma"] * (f - 1.0)
    dv = (f - v_out) * c["inv_tau"]
    dq = (f_safe * extraction * c["inv_E0"] - v_out * q / v) * c["inv_tau"]
    return ds, s, dv, dq


def _output(v, q, c: dict):
    return c["V0k1"] * (1 - q) + c["V0k2"] * (1 - q / v) + c["V0k3"] * (1 - v)


def balloon_bold(neural, dt_s: float = 0.1, params=BalloonParams()) -> np.ndarray:
    """Activity on a fine grid (time first; 1-D or time x areas) -> BOLD on the same grid, in the
    double gamma's units (a sustained unit activation -> plateau 1).

    Parameters
    ----------
    neural : array, (n,) or (n, n_areas)
        Each area's activity, sampled every ``dt_s``; linear between samples.
    dt_s : float
        The grid step (s); the RK4 step is the same.
    params : BalloonParams or a sequence of them (one per column)

    Returns
    -------
    array like ``neural``: y(t) / y_plateau(unit input), starting from rest (y = 0).

    Example
    -------
    >>> x = np.zeros(400); x[0] = 1.0        # a 0.1 s pulse
    >>> y = balloon_bold(x)                  # peaks ~4.5 s, undershoot ~12.6 s
    """
    x = np.asarray(neural, dtype=float)
    one_d = x.ndim == 1
    x = x[:, None] if one_d else x
    if x.ndim != 2 or not np.all(np.isfinite(x)):
        raise UserError("balloon: the activity must be finite numbers, time first")
    if not (np.isfinite(dt_s) and 0 < dt_s <= 0.5):
        raise UserError("balloon: dt_s must be in (0, 0.5] s for a stable RK4 step")
    n, n_cols = x.shape
    c = _columns(params, n_cols)
    s, f, v, q = np.zeros(n_cols), np.ones(n_cols), np.ones(n_cols), np.ones(n_cols)
    out = np.empty((n, n_cols))
    h, h2, h6 = float(dt_s), 0.5 * float(dt_s), float(dt_s) / 6.0
    x_next = np.vstack([x[1:], x[-1:]])
    for i in range(n):  # RK4, the input linear between samples (its midpoint at h/2)
        out[i] = _output(v, q, c)
        x0, x1 = x[i], x_next[i]
        xm = 0.5 * (x0 + x1)
        a = _derivative(s, f, v, q, x0, c)
        b = _derivative(s + h2 * a[0], f + h2 * a[1], v + h2 * a[2], q + h2 * a[3], xm, c)
        d = _derivative(s + h2 * b[0], f + h2 * b[1], v + h2 * b[2], q + h2 * b[3], xm, c)
        e = _derivative(s + h * d[0], f + h * d[1], v + h * d[2], q + h * d[3], x1, c)
        s = s + h6 * (a[0] + 2 * b[0] + 2 * d[0] + e[0])
        f = f + h6 * (a[1] + 2 * b[1] + 2 * d[1] + e[1])
        v = v + h6 * (a[2] + 2 * b[2] + 2 * d[2] + e[2])
        q = q + h6 * (a[3] + 2 * b[3] + 2 * d[3] + e[3])
    return out[:, 0] if one_d else out


def impulse_response(duration_s: float = 40.0, dt_s: float = 0.1, pulse_s: float = 0.1,
                     params: BalloonParams = BalloonParams()) -> tuple[np.ndarray, np.ndarray]:
    """(t_s, y): the BOLD response to a unit pulse of ``pulse_s`` at t = 0."""
    t = np.arange(0.0, duration_s, dt_s)
    x = (t < pulse_s - 1e-9).astype(float)
    return t, balloon_bold(x, dt_s, params)
