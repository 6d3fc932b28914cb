"""The GLM of a simulated study: every subject's scans fitted per voxel and per area, the named
contrasts, the single-subject or random-effects group statistics, thresholds, stat maps, cluster
tables with atlas labels, and per-area statistics."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fri_app.common.errors import UserError
from fri_app.imaging import glm, locations, paint, template, transforms
from fri_app.imaging.distributions import norm_isf, norm_sf, t_cdf, t_isf, t_sf
from fri_app.imaging.docs import fill_doc
from fri_app.imaging.study.design import Run, build_run, check_design, model_hrf
from fri_app.imaging.study.result import StudyResult
from fri_app.imaging.study.simulate import Simulation, drawn_noise, noise_draw, simulate, subject_scans

AREA_MIN_PROFILE = 0.05


def one_sample(effects: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Random-effects one-sample t over subjects (axis 0): t, z, one-sided p, mean effect."""
    n = effects.shape[0]
    mean = effects.mean(axis=0)
    sem = effects.std(axis=0, ddof=1) / np.sqrt(n)
    t = np.where(sem > 0, mean / np.where(sem > 0, sem, 1.0), 0.0)
    p = t_sf(t, n - 1)
    z = np.where(t >= 0, norm_isf(np.clip(p, 1e-300, 1.0)),
                 -norm_isf(np.clip(t_cdf(t, n - 1), 1e-300, 1.0)))
    return t, z, p, mean


@dataclass
class Fits:
    """Every subject fitted: what the statistics are made from."""

    first: dict[str, tuple]  # contrast -> (voxel, area) ContrastMaps of subject 0
    effects: dict[str, dict[str, list]]  # contrast -> {"voxel": [...], "area": [...]}, per subject
    area_signal: np.ndarray  # scans x placed areas: the measured area averages, mean over subjects
    first_scans: np.ndarray  # subject 0's scans (what ``bold_at`` shows)
    n_averaged: int = 1  # subjects in ``area_signal`` (those laid out as subject 0)


def fit_scans(Y: np.ndarray, X, conditions, contrasts, weights: np.ndarray
               ) -> tuple[dict[str, tuple], np.ndarray]:
    """One subject's first level: each contrast per voxel and per area (the areas' weighted
    averages of the scans), and those averages."""
    voxel_fit = glm.fit(Y, X, conditions)
    Y_area = Y @ weights.T
    area_fit = glm.fit(Y_area, X, conditions)
    out = {expr: (glm.contrast(voxel_fit, expr), glm.contrast(area_fit, expr)) for expr in contrasts}
    return out, Y_area


def collect_fits(first_level, contrasts) -> Fits:
    """The first levels (an iterable of (contrast maps, area averages, scans), subject 0 first)
    gathered; the area averages are averaged over the subjects whose scans match subject 0's."""
    effects: dict[str, dict[str, list]] = {e: {"voxel": [], "area": []} for e in contrasts}
    first, Y_first, Y_area_sum, n_averaged = {}, None, None, 0
    for out, Y_area, Y in first_level:
        for expr in contrasts:
            cm, ac = out[expr]
            effects[expr]["voxel"].append(cm.effect)
            effects[expr]["area"].append(ac.effect)
        if Y_first is None:
            first, Y_first, Y_area_sum = out, Y, np.zeros_like(Y_area)
        if Y_area.shape == Y_area_sum.shape:
            Y_area_sum += Y_area
            n_averaged += 1
    return Fits(first, effects, Y_area_sum / n_averaged, Y_first, n_averaged)


def area_weights(profiles: np.ndarray) -> np.ndarray:
    """Each area's profile as weights summing to 1 (in the profiles' own precision), held as
    float64: the scans are float64, and a float32 operand sends ``scans @ weights.T`` through
    numpy's casting loop instead of BLAS (measured 1.4 s instead of ~10 ms for 80 scans x
    53 608 voxels x 21 areas)."""
    return (profiles / profiles.sum(axis=1, keepdims=True)).astype(np.float64)


def _fit_subjects(sim: Simulation, seed: int, X, conditions, contrasts, keep_scans=None,
                  draw_noise=None) -> Fits:
    weights = area_weights(sim.profiles)
    n = sim.design["subjects"]

    def first_level():
        noises = drawn_noise([noise_draw(sim, s, seed) for s in range(n)], draw_noise)
        for subject in range(n):
            Y = subject_scans(sim, subject, seed, next(noises))
            if keep_scans is not None:
                keep_scans(subject, Y)
            out, Y_area = fit_scans(Y, X, conditions, contrasts, weights)
            yield out, Y_area, (Y if subject == 0 else None)
            del Y

    return collect_fits(first_level(), contrasts)


@dataclass
class _ContrastStats:
    """One contrast's statistics: per voxel (t, z) and per placed area (t, z, one-sided p,
    effect), with their degrees of freedom."""

    voxel_t: np.ndarray
    voxel_z: np.ndarray
    area_t: np.ndarray
    area_z: np.ndarray
    area_p: np.ndarray
    area_effect: np.ndarray
    dof: int


def _contrast_stats(fits: Fits, expr: str, X, n_subjects: int) -> _ContrastStats:
    """A single subject's own statistics; for a group, the random-effects one-sample t over the
    subjects' effects."""
    if n_subjects == 1:
        cm, ac = fits.first[expr]
        dof = X.shape[0] - np.linalg.matrix_rank(X.values)
        return _ContrastStats(cm.t, cm.z, ac.t, ac.z, ac.p, ac.effect, dof)
    t_vox, z_vox, _, _ = one_sample(np.array(fits.effects[expr]["voxel"]))
    t_area, z_area, p_area, eff_area = one_sample(np.array(fits.effects[expr]["area"]))
    return _ContrastStats(t_vox, z_vox, t_area, z_area, p_area, eff_area, n_subjects - 1)


def _thresholds(st: _ContrastStats, n_subjects: int, p_threshold: float, correction: str,
                fdr_alpha: float, cluster_min_voxels: int) -> dict:
    """The z threshold and its t equivalent (at the contrast's dof), with how they were chosen."""
    zthr = glm.z_threshold(st.voxel_z, p_threshold, correction, fdr_alpha)
    tthr = float(t_isf(norm_sf(zthr), st.dof)) if np.isfinite(zthr) else zthr
    return {"z": zthr, "t": tthr, "dof": int(st.dof),
            "p": p_threshold if correction == "none" else None,
            "correction": correction, "fdr_alpha": fdr_alpha
            if correction == "fdr" else None,
            "cluster_min_voxels": cluster_min_voxels,
            "level": "subject" if n_subjects == 1 else
            f"group of {n_subjects} (random effects)"}


def _area_stats(st: _ContrastStats, placed: list[str]) -> dict[str, dict]:
    p_two = np.minimum(1.0, 2.0 * np.minimum(st.area_p, 1.0 - st.area_p))
    return {k: {"t": float(st.area_t[a]), "z": float(st.area_z[a]),
                "p": float(p_two[a]), "p_positive": float(st.area_p[a]),
                "effect": float(st.area_effect[a])}
            for a, k in enumerate(placed)}


def _modelled_area(ijk, mni, index_of, sim: Simulation, lib: dict) -> str:
    """The placed area with the largest profile at the peak, else the nearest library location
    within twice its extent, else ""."""
    P = sim.profiles
    v = index_of[tuple(ijk)]
    if v >= 0 and P.shape[0]:
        best = int(np.argmax(P[:, v]))
        if P[best, v] >= AREA_MIN_PROFILE:
            return sim.placed[best]
    d = {k: np.linalg.norm(np.array(r.mni_mm) - mni) / r.extent_mm for k, r in lib.items()}
    k = min(d, key=d.get)
    return k if d[k] <= 2.0 else ""


def cluster_table(z_vol, t_vol, zthr, min_voxels, sim: Simulation) -> list[dict]:
    """The clusters of ``z_vol`` (coarse grid) beyond ``zthr``, both signs, with their peak (z,
    t, MNI and Talairach mm), Talairach-atlas label and lobe, and modelled area."""
    grid = sim.grid
    rows = []
    index_of = np.full(grid.shape, -1, dtype=np.int64)
    index_of[sim.mask] = np.arange(int(sim.mask.sum()))
    lib = locations.by_key(sim.library)
    for n, c in enumerate(glm.clusters(z_vol, zthr, min_voxels), start=1):
        ijk = np.array(c["peak_ijk"])
        mni = transforms.voxel_to_mm(grid.affine, ijk)
        where = template.describe_location(mni)
        rows.append({
            "cluster": n, "sign": "+" if c["sign"] > 0 else "-",
            "size_voxels": c["size_voxels"],
            "size_mm3": float(c["size_voxels"] * grid.voxel_mm ** 3),
            "peak_z": c["peak_z"], "peak_t": float(t_vol[tuple(ijk)]),
            "peak_mni_mm": [float(x) for x in mni],
            "peak_tal_mm": [round(float(x), 1) for x in transforms.mni_to_tal(mni)],
            "label": where["label"], "lobe": where["lobe"],
            "area": _modelled_area(ijk, mni, index_of, sim, lib),
        })
    return rows


def _condition_maps(run: Run, sim: Simulation) -> dict:
    """``activation:<condition>``: the painted map of each placed area's mean level."""
    maps = {}
    for cond, levels in run.mean_levels.items():
        placed_levels = {k: max(v, 0.0) for k, v in levels.items() if k in sim.placed}
        maps[f"activation:{cond}"] = paint.activation_map(placed_levels, library=sim.library)
    return maps


def _stat_maps(st: _ContrastStats, expr: str, sim: Simulation, maps: dict, coarse_maps: dict) -> None:
    """``t:<expr>`` and ``z:<expr>`` on the coarse grid (``coarse_maps``) and on the 1 mm
    template (``maps``)."""
    for kind, values in (("t", st.voxel_t), ("z", st.voxel_z)):
        vol = np.zeros(sim.grid.shape, dtype=np.float32)
        vol[sim.mask] = values
        coarse_maps[f"{kind}:{expr}"] = vol
        fine = template.to_template_grid(vol, sim.grid.affine)
        img = template.make_image(fine, template.load_template().affine)
        # NIfTI intent codes let a viewer (and nilearn) read the statistic: t with its dof
        if kind == "t":
            img.header.set_intent("t test", (float(st.dof),), name=f"t({st.dof})")
        else:
            img.header.set_intent("z score", (), name="z")
        maps[f"{kind}:{expr}"] = img


@dataclass
class _Group:
    """The second level of every contrast: thresholds, stat maps (coarse and 1 mm), cluster tables
    and area statistics."""

    maps: dict
    coarse_maps: dict
    clusters: dict
    area_stats: dict
    thresholds: dict
    stats: dict  # contrast -> _ContrastStats


def second_level(fits: Fits, contrasts, X, n_subjects: int, sim: Simulation, p_threshold: float,
                  correction: str, fdr_alpha: float, cluster_min_voxels: int) -> _Group:
    g = _Group({}, {}, {}, {}, {}, {})
    for expr in contrasts:
        st = g.stats[expr] = _contrast_stats(fits, expr, X, n_subjects)
        g.thresholds[expr] = _thresholds(st, n_subjects, p_threshold, correction, fdr_alpha,
                                         cluster_min_voxels)
        _stat_maps(st, expr, sim, g.maps, g.coarse_maps)
        g.clusters[expr] = cluster_table(g.coarse_maps[f"z:{expr}"], g.coarse_maps[f"t:{expr}"],
                                         g.thresholds[expr]["z"], cluster_min_voxels, sim)
        g.area_stats[expr] = _area_stats(st, sim.placed)
    return g


def settings_of(sim: Simulation, snr: float | None, seed: int) -> dict:
    """What a result says it was made with: the checked design, the SNR (as given, else the noise
    model's own), seed, noise sd, voxel count and the coordinate transform."""
    out = {**sim.design, "snr": float(snr) if snr is not None else sim.signal_pct / sim.noise_sd,
           "seed": int(seed), "noise_sd_pct": sim.noise_sd, "n_voxels": int(sim.mask.sum()),
           "transform": transforms.DESCRIPTIONS[transforms.DEFAULT_METHOD]}
    if sim.noise_model is not None:
        out["noise_model"] = sim.noise_model.as_dict()
    return out


@fill_doc
def simulate_and_fit(run: Run, contrasts, design: dict | None = None, seed: int = 0,
                     snr: float | None = None, p_threshold: float = 0.001, correction: str = "fdr",
                     fdr_alpha: float = 0.05, cluster_min_voxels: int = 2,
                     library=None, condition_maps: bool = True, keep_scans=None,
                     draw_noise=None) -> StudyResult:
    """BOLD simulation + GLM for a run (the part shared by ``analyse`` and ``fri glm``).

    ``design["subjects"] = N > 1`` simulates N subjects (the same trials; their own noise and
    an area amplitude varying by ``subject_sd`` between subjects), fits each, and reports the
    random-effects group statistics (one-sample t of the subjects' effects, dof N - 1).

    Parameters
    ----------
    run : the run's neural signal and events (:func:`build_run`, :func:`run_from_series`).
    %(contrasts)s
    %(design)s
    %(seed)s
    %(snr)s
    p_threshold, correction, fdr_alpha : the voxel threshold: "fdr" (Benjamini-Hochberg at
        ``fdr_alpha``), "none" (uncorrected at ``p_threshold``) or "bonferroni"; two-sided.
    cluster_min_voxels : smaller clusters are not reported.
    %(library)s
    condition_maps : also paint ``activation:<condition>`` maps.
    %(keep_scans)s
    %(draw_noise)s
    """
    sim = simulate(run, design, snr, library)
    d = sim.design
    conditions = sorted(run.events["trial_type"].unique())
    X = glm.design_matrix(sim.frame_times_s, run.events, hrf=model_hrf(d))
    for expr in contrasts:  # fail before the simulation on bad names
        glm.parse_contrast(expr, conditions)
    fits = _fit_subjects(sim, seed, X, conditions, contrasts, keep_scans, draw_noise)

    maps = _condition_maps(run, sim) if condition_maps else {}
    g = second_level(fits, contrasts, X, d["subjects"], sim, p_threshold, correction, fdr_alpha,
                      cluster_min_voxels)
    maps.update(g.maps)
    Y_area = fits.area_signal
    mean_area = Y_area.mean(axis=0)
    return StudyResult(
        events=run.events, frame_times_s=sim.frame_times_s,
        bold={k: (Y_area[:, a] - mean_area[a]) / mean_area[a] * 100 for a, k in enumerate(sim.placed)},
        bold_model={k: sim.signal_pct * sim.area_bold[:, a] for a, k in enumerate(sim.placed)},
        maps=maps, clusters=g.clusters, area_stats=g.area_stats, design_matrix=X,
        thresholds=g.thresholds, unplaced_areas=sim.unplaced, settings=settings_of(sim, snr, seed),
        _grid=sim.grid, _mask=sim.mask, _Y=fits.first_scans, coarse_maps=g.coarse_maps,
        trial_onsets_s=list(run.trial_onsets_s),
        subject_effects=subject_area_effects(fits, contrasts, sim.placed),
        subject_effect_maps=subject_voxel_effects(fits, contrasts) if d["subjects"] > 1 else {})


def subject_voxel_effects(fits: Fits, contrasts) -> dict[str, np.ndarray]:
    """contrast -> each subject's first-level effect per voxel (subjects x voxels, float32)."""
    return {expr: np.asarray(fits.effects[expr]["voxel"], dtype=np.float32) for expr in contrasts}


def subject_area_effects(fits: Fits, contrasts, placed) -> dict[str, dict[str, list[float]]]:
    """contrast -> area -> each subject's effect (% signal change) in the area's average."""
    return {expr: {k: [float(e[a]) for e in fits.effects[expr]["area"]] for a, k in enumerate(placed)}
            for expr in contrasts}


def one_blas_thread():
    """A context in which BLAS runs on one thread. The study's products are thin (scans x ~50 000
    voxels x a few areas or regressors: ~10 ms on one core), and OpenBLAS's two threads wait on
    each other when the cores are busy (trial workers, another run): measured 1.8-3.7 s for one
    80 x 53 608 x 21 product on a loaded 2-core machine, 7-15 ms on one thread."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def warm(design: dict | None = None) -> None:
    """Load in this process what :func:`analyse` and the export load on first use besides its
    trials: the libraries they import when they first need them (pandas for the events and design
    matrices, scipy's linear algebra for the fits, threadpoolctl, the slices' renderer and the
    gzip of the .nii.gz files), the template with its brain mask and the design's study grid, and
    the atlas maps the areas' profiles read; each is kept, so the analysis that follows finds them
    ready. ``fri run`` calls it while its trials run (in other processes)."""
    import pandas  # noqa: F401
    import scipy.linalg  # noqa: F401
    import threadpoolctl  # noqa: F401
    from isal import igzip  # noqa: F401

    from fri_app.imaging import render  # noqa: F401

    template.grid(int(check_design(design)["voxel_mm"]))
    template.grid(1)  # the activation maps and the stat maps are drawn at 1 mm
    paint.load_profiles(locations.load_library())


@fill_doc
def analyse(trials, design: dict | None = None, contrasts=(), seed: int = 0,
            snr: float | None = None, subjects=None, **kwargs) -> StudyResult:
    """Simulate and analyse a study from the trials' activation time series.

    Trials that carry a ``"subject"`` index are virtual subjects' own trials: each subject's
    BOLD is made from its trials with its own hemodynamics, area places and gains
    (``subjects``, else drawn from ``seed``), fitted on its own, and the group statistics are the
    random-effects one-sample t over the subjects (:mod:`~fri_app.imaging.study.group`). Trials
    without one are analysed as always: one run, ``design["subjects"]`` noise copies of it.

    Parameters
    ----------
    %(trials)s
    %(design)s
    %(contrasts)s
    %(seed)s
    %(snr)s
    %(subjects)s
    kwargs : passed to :func:`simulate_and_fit`: correction ("fdr", default, at fdr_alpha 0.05 |
        "none", at p_threshold 0.001 | "bonferroni"), cluster_min_voxels (2), library,
        condition_maps (True), keep_scans and draw_noise (None: see :func:`simulate_and_fit`).

    Example
    -------
    >>> res = analyse(trials, design={"kind": "block", "tr_s": 2.0, "rest_s": 12.0},
    ...               contrasts=["precision - power"], seed=0, snr=1.0)    # doctest: +SKIP
    >>> res.clusters["precision - power"][0]["label"]                     # doctest: +SKIP
    """
    from fri_app.imaging.study import group

    with one_blas_thread():
        if group.has_subjects(trials):
            return group.analyse_subjects(trials, design, list(contrasts), seed, snr, subjects, **kwargs)
        if subjects is not None:
            raise UserError("subjects were given but no trial carries a \"subject\" index")
        run = build_run(trials, design, seed)
        return simulate_and_fit(run, list(contrasts), design, seed, snr, **kwargs)
