"""The simulated scans: each placed area's BOLD (its neural signal through the HRF) spread over
its voxels of a coarse grey-matter grid, plus noise, per subject; and a scan as an image.

With a virtual subject (:class:`~fri_app.imaging.subjects.ImagingSubject`) the areas lie where
that subject's lie, the BOLD goes through its own HRF (or Balloon parameters) and each area's
is scaled by its gain; with a calibrated noise model (``design["noise"]``, ``noise.py``) the noise
is that model's, generated already smoothed."""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from fri_app.common.errors import UserError
from fri_app.imaging import bold, locations, noise, paint, template
from fri_app.imaging.docs import fill_doc
from fri_app.imaging.study.design import Run, build_run, check_design
from fri_app.imaging.subjects import ImagingSubject

GM_MIN_COARSE = 0.25


@dataclass
class Simulation:
    """What every subject's scans are made from."""

    design: dict  # checked (``check_design``)
    noise_sd: float  # % signal change
    library: list  # the location library the areas were placed with
    frame_times_s: np.ndarray  # the scans' times
    grid: template.Grid  # the coarse grid
    mask: np.ndarray  # its simulated voxels: brain and grey matter
    placed: list[str]  # the run's area keys found in the library, in the run's order
    unplaced: list[str]  # the others
    profiles: np.ndarray  # placed areas x voxels: each area's blob on the mask
    area_bold: np.ndarray  # scans x placed areas: noise-free BOLD, before the % scaling
    noise_model: noise.NoiseModel | None = None  # None: the original AR(1) + drift model
    subject: ImagingSubject | None = None  # the virtual subject whose scans these are, if any
    _smoothed: np.ndarray | None = field(default=None, repr=False)

    @property
    def signal_pct(self) -> float:
        """% signal change of a sustained unit activation at an area's peak."""
        return bold.AMPLITUDE_PCT if self.noise_model is None else self.noise_model.psc

    def smoothed_profiles(self) -> np.ndarray:
        """The profiles through the analysis smoothing (the signal part of smoothed scans)."""
        if self._smoothed is None:
            fwhm = self.design["fwhm_mm"]
            self._smoothed = smooth(self.profiles, self.grid, self.mask, fwhm) if fwhm > 0 \
                else self.profiles.astype(np.float64)
        return self._smoothed


def profiles(keys, grid, mask, library) -> tuple[list[str], list[str], np.ndarray]:
    """(placed keys, unplaced keys, placed areas x mask voxels): each library area's blob."""
    rows = locations.by_key(library)
    placed, unplaced, P = [], [], []
    for key in keys:
        area, hemi = locations.parse_key(key)
        row = rows.get(f"{area}_{hemi}")
        if row is None:
            unplaced.append(key)
            continue
        box, values = paint.profile(row, grid)
        vol = np.zeros(grid.shape, dtype=np.float32)
        vol[box] = values
        placed.append(key)
        P.append(vol[mask])
    return placed, unplaced, (np.array(P) if P else np.zeros((0, int(mask.sum()))))


SMOOTH_TRUNCATE = 3.0  # the smoothing kernel's half-width, in its sigmas


def smooth(Y, grid, mask, fwhm_mm):
    """Gaussian smoothing of each scan (or area profile) inside the mask, normalised at the
    mask's edge.

    Each row is filtered in the box of its nonzero voxels widened by the kernel's half-width
    (clipped to the grid), the same values bit for bit as the whole grid filtered: outside that
    box the result is 0, and inside it every tap the whole grid's filter reads beyond the box's
    faces is a 0 that the box's own edge handling reads too. An area's profile fills a small box
    of the grid: an 8-subject run smooths 21 areas a subject (~1 s over the whole grid, ~0.05 s
    in their boxes; tests/imaging/test_smooth_box.py)."""
    from scipy import ndimage

    sigma = fwhm_mm / (2.0 * np.sqrt(2.0 * np.log(2.0))) / grid.voxel_mm
    radius = int(SMOOTH_TRUNCATE * float(sigma) + 0.5)  # ndimage's kernel half-width
    vol = np.zeros(grid.shape, dtype=np.float32)
    full = np.zeros(grid.shape, dtype=np.float32)
    out = np.empty(Y.shape, dtype=np.float64)
    for s in range(Y.shape[0]):
        vol[mask] = Y[s]
        box = _support_box(vol, radius)
        full[:] = 0.0
        if box is not None:
            full[box] = ndimage.gaussian_filter(vol[box], sigma, output=np.float32, truncate=SMOOTH_TRUNCATE)
        out[s] = full[mask]
    vol[:] = 0.0
    vol[mask] = 1.0
    weight = ndimage.gaussian_filter(vol, sigma, output=np.float32, truncate=SMOOTH_TRUNCATE)[mask]
    return out / weight


def _support_box(vol: np.ndarray, radius: int) -> tuple[slice, ...] | None:
    """The box of ``vol``'s nonzero voxels widened by ``radius`` on each side (within the grid);
    None when it has none."""
    nonzero = vol != 0
    box = []
    for axis in range(vol.ndim):
        hit = np.flatnonzero(nonzero.any(axis=tuple(a for a in range(vol.ndim) if a != axis)))
        if hit.size == 0:
            return None
        box.append(slice(max(0, int(hit[0]) - radius), min(vol.shape[axis], int(hit[-1]) + radius + 1)))
    return tuple(box)


def noise_sd(design: dict, snr: float | None) -> float:
    """The unsmoothed voxel noise sd (%): the original model's 1 % / snr (snr 1 when None), or the
    calibrated model's 100 / tSNR, which an explicit snr overrides (psc / snr)."""
    model = noise.noise_model(design["noise"])
    if model is None:
        return bold.snr_to_sd(1.0 if snr is None else snr)
    return model.sd_pct if snr is None else model.psc * bold.snr_to_sd(snr) / bold.AMPLITUDE_PCT


def area_response(run: Run, cols: list[int], design: dict,
                  subject: ImagingSubject | None = None) -> np.ndarray:
    """The placed areas' BOLD on the fine grid (unit plateau): the design's HRF, the subject's
    own shape or Balloon parameters, and its gains."""
    neural = run.neural[:, cols]
    if subject is None:
        if design["hrf"] == "balloon":
            return bold.response(neural, "balloon")
        return bold.convolve(neural, kind=design["hrf"])  # the original path, bit for bit
    fine = bold.response(neural, design["hrf"], shape=subject.hrf, balloon_params=subject.balloon)
    gains = np.array([subject.gain("_".join(locations.parse_key(run.area_keys[c]))) for c in cols])
    return fine * gains[None, :]


def simulate(run: Run, design: dict | None, snr: float | None, library=None,
             subject: ImagingSubject | None = None) -> Simulation:
    """The run's scan times, grid, mask, placed areas' profiles and noise-free BOLD: what every
    subject's scans are made from (see :func:`subject_scans`). ``subject`` (an
    ``ImagingSubject``): its areas' places, hemodynamics and gains; ``snr`` None: the noise
    model's own level (the original model: 1)."""
    d = check_design(design)
    sd = noise_sd(d, snr)
    library = library if library is not None else locations.load_library()
    n_scans = int(np.floor(run.duration_s / d["tr_s"])) + 1
    frame_times = np.arange(n_scans) * d["tr_s"]
    if n_scans < 8:
        raise UserError(f"the run is only {n_scans} scans long; add trials or lower tr_s")

    grid = template.grid(int(d["voxel_mm"]))
    mask = grid.brain & (grid.gm >= GM_MIN_COARSE)
    where = library if subject is None else subject.library(library)
    placed, unplaced, P = profiles(run.area_keys, grid, mask, where)
    if not placed:
        raise UserError(f"none of the areas {', '.join(run.area_keys)} is in the location "
                        "library")
    cols = [run.area_keys.index(k) for k in placed]
    fine_bold = area_response(run, cols, d, subject)
    area_bold = bold.sample(run.fine_t_s, fine_bold, frame_times)  # (scans, areas)
    return Simulation(d, sd, library, frame_times, grid, mask, placed, unplaced, P, area_bold,
                      noise.noise_model(d["noise"]), subject)


def _stream_key(seed: int, subject: int) -> tuple[int, ...]:
    return (int(seed), 0xB01D, *([int(subject)] if subject else []))


def _stream(seed: int, subject: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(list(_stream_key(seed, subject))))


def _amplitudes_drawn(sim: Simulation) -> bool:
    """Whether a subject's stream draws its areas' amplitudes first (a group of noise copies)."""
    return sim.design["subjects"] > 1 and sim.subject is None


def noise_draw(sim: Simulation, subject: int, seed: int) -> noise.NoiseDraw | None:
    """Subject ``subject``'s calibrated noise as a job that another process can draw, the numbers
    :func:`subject_scans` would draw (give them back as its ``noise``); None for the original
    noise model, which is drawn with the scans."""
    if sim.noise_model is None:
        return None
    return noise.NoiseDraw(sim.noise_model, int(sim.frame_times_s.size), float(sim.design["tr_s"]),
                           float(sim.grid.voxel_mm), sim.mask, _stream_key(seed, subject),
                           int(sim.profiles.shape[0]) if _amplitudes_drawn(sim) else 0,
                           float(sim.design["fwhm_mm"]), sim.noise_sd)


def drawn_noise(jobs: list, draw_noise=None) -> Iterator:
    """Each subject's noise in order: drawn by ``draw_noise`` (jobs -> their noises, in order,
    e.g. in other processes) when every job can be; else None for each (drawn with its scans)."""
    if draw_noise is None or not jobs or any(j is None for j in jobs):
        return iter([None] * len(jobs))
    return iter(draw_noise(jobs))


def subject_scans(sim: Simulation, subject: int, seed: int, noise_pct: np.ndarray | None = None
                  ) -> np.ndarray:
    """Subject ``subject``'s scans (scans x voxels), from its own seeded stream (subject 0
    keeps the single-subject stream, so subjects=1 is the plain analysis): baseline + area
    signals through the profiles (in a group of noise copies, each area scaled by the subject's
    amplitude; a virtual subject's gains are in its BOLD already) + noise, smoothed.
    ``noise_pct``: the calibrated noise drawn already (:func:`noise_draw`), not drawn here."""
    d, P = sim.design, sim.profiles
    rng = _stream(seed, subject)
    area_signal = sim.area_bold
    if _amplitudes_drawn(sim):
        amplitude = np.clip(1.0 + d["subject_sd"] * rng.standard_normal(P.shape[0]), 0, None)
        area_signal = sim.area_bold * amplitude[None, :]
    if sim.noise_model is not None:
        return _calibrated_scans(sim, area_signal, rng, noise_pct)
    Y = bold.BASELINE + bold.AMPLITUDE_PCT * area_signal @ P
    Y += bold.noise(Y.shape[0], P.shape[1], sim.noise_sd, d["tr_s"], rng,
                    bold.Noise(d["ar1"], d["drift_fraction"]))
    if d["fwhm_mm"] > 0:
        Y = smooth(Y, sim.grid, sim.mask, d["fwhm_mm"])
    return Y


def _calibrated_scans(sim: Simulation, area_signal: np.ndarray, rng: np.random.Generator,
                      noise_pct: np.ndarray | None = None) -> np.ndarray:
    """Smoothing is linear: smooth(baseline + signal) = baseline + signal through the smoothed
    profiles, and the noise comes smoothed from the model (one filter a scan, not two)."""
    d = sim.design
    Y = bold.BASELINE + sim.signal_pct * area_signal @ sim.smoothed_profiles()
    if noise_pct is None:
        noise_pct = noise.generate(sim.noise_model, Y.shape[0], d["tr_s"], sim.grid, sim.mask, rng,
                                   fwhm_mm=d["fwhm_mm"], sd_pct=sim.noise_sd)
    Y += noise_pct
    return Y


def scan_image(Y: np.ndarray, grid: template.Grid, mask: np.ndarray, frame_times_s: np.ndarray,
               t_s: float):
    """The scan of ``Y`` (scans x mask voxels) nearest ``t_s`` as percent change from each
    voxel's mean, a coarse-grid image."""
    scan = int(np.argmin(np.abs(frame_times_s - float(t_s))))
    mean = Y.mean(axis=0)
    vol = np.zeros(grid.shape, dtype=np.float32)
    vol[mask] = (Y[scan] - mean) / mean * 100.0
    return template.make_image(vol, grid.affine)


@dataclass
class Scans:
    """The first subject's simulated scans alone (what ``StudyResult.bold_at`` shows), without
    fitting anyone: :func:`scans` gives them in a fraction of an analysis's time."""

    frame_times_s: np.ndarray
    _grid: template.Grid = field(repr=False, default=None)
    _mask: np.ndarray = field(repr=False, default=None)
    _Y: np.ndarray = field(repr=False, default=None)

    def bold_at(self, t_s: float):
        """The scan nearest ``t_s`` as percent change from each voxel's mean (coarse grid)."""
        return scan_image(self._Y, self._grid, self._mask, self.frame_times_s, t_s)


@fill_doc
def scans(trials, design: dict | None = None, seed: int = 0, snr: float | None = None,
          library=None, subjects=None) -> Scans:
    """The scans :func:`~fri_app.imaging.study.analyse` would simulate for its first subject, bit
    for bit (the same run, the same streams), without the GLM: ``scans(...).bold_at(t)`` is
    ``analyse(...).bold_at(t)``.

    Parameters
    ----------
    %(trials)s
    %(design)s
    %(seed)s
    %(snr)s
    %(library)s
    %(subjects)s
    """
    from fri_app.imaging.study import group

    if group.has_subjects(trials):
        return group.first_scans(trials, design, seed, snr, library, subjects)
    run = build_run(trials, design, seed)
    sim = simulate(run, design, snr, library)
    return Scans(frame_times_s=sim.frame_times_s, _grid=sim.grid, _mask=sim.mask,
                 _Y=subject_scans(sim, 0, seed))
