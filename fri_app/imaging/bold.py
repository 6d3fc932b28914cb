"""Simulated BOLD: neural signal per area -> canonical HRF -> scans at a TR -> voxels + noise.

Memory: nothing is 4-D at 1 mm. BOLD is simulated per area, then per voxel only for the
grey-matter voxels of a coarse grid (default 3 mm): Y[scan, voxel] = baseline +
sum_area amplitude * profile_area(voxel) * bold_area(scan) + noise(scan, voxel).

The HRF is the canonical double gamma (Friston et al. 1998, SPM's spm_hrf: peak gamma with
delay 6 s, undershoot gamma with delay 16 s, ratio 1/6; Glover 1999 variant: 6 s / 12 s,
dispersion 0.9, ratio 0.48, as parameterised in nilearn), optionally reshaped per subject
(:class:`HRFShape`: its peak moved, its width and undershoot scaled), or the Balloon–Windkessel
model driven by the activity itself (``balloon.py``); :func:`response` picks one by name.
Noise (here, the original model): AR(1) (white innovations) plus a slow drift, at a chosen
SNR = (BOLD amplitude of a sustained unit activation) / noise sd; the 3 T calibrated model is in
``noise.py``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fri_app.common.errors import UserError
from fri_app.imaging.distributions import gamma_pdf

HRF_PARAMS = {
    # delay, undershoot, dispersion, undershoot dispersion, ratio
    "spm": (6.0, 16.0, 1.0, 1.0, 1.0 / 6.0),
    "glover": (6.0, 12.0, 0.9, 0.9, 0.48),
}
HRF_KINDS = ("spm", "glover", "balloon")  # what design["hrf"] may name
FINE_DT_S = 0.1
HRF_LENGTH_S = 32.0
BASELINE = 100.0  # voxel baseline, so effects read as percent signal change
AMPLITUDE_PCT = 1.0  # BOLD % change of a sustained unit activation at an area's peak


@dataclass(frozen=True)
class HRFShape:
    """How one subject's double gamma differs from the canonical one: its peak moved by
    ``peak_shift_s`` (the undershoot moves with it), both gammas' dispersions (the width) scaled
    by ``dispersion_scale``, the undershoot's ratio scaled by ``undershoot_scale``. The default is
    the canonical HRF itself."""

    peak_shift_s: float = 0.0
    dispersion_scale: float = 1.0
    undershoot_scale: float = 1.0

    def __post_init__(self):
        if not (np.isfinite(self.peak_shift_s) and abs(self.peak_shift_s) <= 4.0):
            raise UserError("HRF peak_shift_s must be within +-4 s")
        if not (0.25 <= self.dispersion_scale <= 4.0) or not (0.0 <= self.undershoot_scale <= 5.0):
            raise UserError("HRF dispersion_scale must be in [0.25, 4], undershoot_scale in [0, 5]")

    def params(self, kind: str = "spm") -> tuple[float, float, float, float, float]:
        """(delay, undershoot delay, dispersion, undershoot dispersion, ratio) of the reshaped
        kernel. A gamma with shape delay/dispersion and scale dispersion peaks at delay -
        dispersion, so the new delay keeps the peak at the canonical peak + the shift."""
        delay, under, disp, udisp, ratio = _canonical(kind)
        new_disp, new_udisp = disp * self.dispersion_scale, udisp * self.dispersion_scale
        return ((delay - disp) + self.peak_shift_s + new_disp,
                (under - udisp) + self.peak_shift_s + new_udisp,
                new_disp, new_udisp, ratio * self.undershoot_scale)

    def peak_s(self, kind: str = "spm") -> float:
        """Where the reshaped kernel peaks (s, to 0.01 s; the undershoot pulls Glover's peak a
        little earlier than its first gamma's mode)."""
        t = np.arange(0.0, HRF_LENGTH_S, 0.01)
        return float(t[np.argmax(double_gamma_hrf(t, kind, self))])


def _canonical(kind: str) -> tuple[float, float, float, float, float]:
    if kind not in HRF_PARAMS:
        raise UserError(f"unknown HRF {kind!r}; known: {', '.join(HRF_PARAMS)}")
    return HRF_PARAMS[kind]


def double_gamma_hrf(t_s, kind: str = "spm", shape: HRFShape | None = None) -> np.ndarray:
    """The canonical double-gamma HRF at times ``t_s`` (s), peak normalised to 1; ``shape``
    reshapes it for one subject."""
    delay, under, disp, udisp, ratio = _canonical(kind) if shape is None else shape.params(kind)
    t = np.asarray(t_s, dtype=float)
    h = gamma_pdf(t, delay / disp, scale=disp) - ratio * gamma_pdf(t, under / udisp, scale=udisp)
    fine = np.arange(0.0, HRF_LENGTH_S, 0.01)
    peak = (gamma_pdf(fine, delay / disp, scale=disp)
            - ratio * gamma_pdf(fine, under / udisp, scale=udisp)).max()
    return h / peak


def convolve(neural: np.ndarray, dt_s: float = FINE_DT_S, kind: str = "spm",
             shape: HRFShape | None = None) -> np.ndarray:
    """Neural signal on a fine grid (time first) -> BOLD on the same grid. The kernel is
    normalised to unit area, so a sustained unit input reaches a plateau of 1."""
    kernel = double_gamma_hrf(np.arange(0.0, HRF_LENGTH_S, dt_s), kind, shape)
    kernel /= kernel.sum()
    neural = np.asarray(neural, dtype=float)
    n = neural.shape[0]
    if neural.ndim == 1:
        return np.convolve(neural, kernel)[:n]
    return fft_convolve(neural, kernel)


def fft_convolve(signal: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """The first ``len(signal)`` samples of each column of ``signal`` (time first) convolved
    with ``kernel``: ``scipy.signal.fftconvolve(signal, kernel[:, None], axes=0)[:n]`` to
    rounding, without importing scipy.signal (~1 CPU s)."""
    signal = np.asarray(signal, dtype=float)
    kernel = np.asarray(kernel, dtype=float)
    n = signal.shape[0]
    size = _fast_length(n + kernel.size - 1)  # no wrap-around, and a length FFTs are quick at
    kernel_f = np.fft.rfft(kernel, size).reshape((-1,) + (1,) * (signal.ndim - 1))
    return np.fft.irfft(np.fft.rfft(signal, size, axis=0) * kernel_f, size, axis=0)[:n]


def _fast_length(n: int) -> int:
    """The smallest 2**i * 3**j * 5**k >= ``n``."""
    best = 1 << max(0, int(n) - 1).bit_length()
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            p = p35
            while p < n:
                p *= 2
            best = min(best, p)
            p35 *= 3
        p5 *= 5
    return best


def response(neural: np.ndarray, kind: str = "spm", dt_s: float = FINE_DT_S,
             shape: HRFShape | None = None, balloon_params=None) -> np.ndarray:
    """Each area's BOLD on the fine grid from its activity (time first), a sustained unit
    activation giving a plateau of 1: the double gamma ``kind`` ("spm" | "glover", reshaped by
    ``shape``) or the Balloon–Windkessel model ("balloon", with ``balloon_params``: one
    ``BalloonParams`` or one per column; default SPM's)."""
    if kind == "balloon":
        from fri_app.imaging import balloon

        params = balloon_params if balloon_params is not None else balloon.BalloonParams()
        return balloon.balloon_bold(neural, dt_s, params)
    if kind not in HRF_PARAMS:
        raise UserError(f"unknown HRF {kind!r}; known: {', '.join(HRF_KINDS)}")
    return convolve(neural, dt_s, kind, shape)


def sample(fine_t_s: np.ndarray, fine_values: np.ndarray, frame_times_s: np.ndarray) -> np.ndarray:
    """Fine-grid signal(s) sampled at the scan times (linear interpolation)."""
    if fine_values.ndim == 1:
        return np.interp(frame_times_s, fine_t_s, fine_values)
    return np.stack([np.interp(frame_times_s, fine_t_s, col) for col in fine_values.T], axis=1)


@dataclass(frozen=True)
class Noise:
    """Noise model: AR(1) coefficient and the share of variance in the slow drift."""

    ar1: float = 0.3
    drift_fraction: float = 0.3
    drift_min_period_s: float = 200.0

    def __post_init__(self):
        if not (0.0 <= self.ar1 < 1.0) or not (0.0 <= self.drift_fraction < 1.0):
            raise UserError("noise: ar1 must be in [0, 1), drift_fraction in [0, 1)")


def noise(n_scans: int, n_voxels: int, sd: float, tr_s: float, rng: np.random.Generator,
          model: Noise = Noise()) -> np.ndarray:
    """(n_scans, n_voxels) noise with total sd ``sd``: AR(1) + slow drift (random sinusoids
    with periods >= drift_min_period_s)."""
    ar_sd = sd * np.sqrt(1.0 - model.drift_fraction)
    innov = rng.standard_normal((n_scans, n_voxels)).astype(np.float64)
    innov *= ar_sd * np.sqrt(1.0 - model.ar1**2)
    out = np.empty_like(innov)
    out[0] = innov[0] / np.sqrt(1.0 - model.ar1**2)
    for t in range(1, n_scans):
        out[t] = model.ar1 * out[t - 1] + innov[t]
    if model.drift_fraction > 0:
        t_s = np.arange(n_scans) * tr_s
        period = rng.uniform(model.drift_min_period_s, 2 * model.drift_min_period_s, n_voxels)
        phase = rng.uniform(0, 2 * np.pi, n_voxels)
        # a sinusoid has variance amp^2 / 2
        amp = sd * np.sqrt(model.drift_fraction) * np.sqrt(2.0)
        out += amp * np.sin(2 * np.pi * t_s[:, None] / period[None, :] + phase[None, :])
    return out


def snr_to_sd(snr: float) -> float:
    if not np.isfinite(snr) or snr <= 0:
        raise UserError(f"snr must be a positive number, got {snr}")
    return AMPLITUDE_PCT / float(snr)
