"""A study of virtual subjects: each subject's BOLD is made from its own trials (its own
activation time courses), through its own hemodynamics, with its areas where it has them and at
its gains (:class:`~fri_app.imaging.subjects.ImagingSubject`); each subject gets its own
first-level GLM, and the group the random-effects one-sample t over the subjects' effects.

Trials say whose they are with ``"subject"`` (an index >= 0); every trial does, or none (then
:func:`~fri_app.imaging.study.analyse` analyses them as always). Every subject's run has the same
layout rules and the study's seed, so with the same trials per condition (and the default
``trial_slot_s="auto"``, whose slot is then the longest trial of the whole study) every subject
sees the same paradigm timing, as in a real study; the analysis's events, design matrix and
``bold_at`` are the first subject's. Areas are measured at their library places (the atlas an
analyst would use), wherever a subject's lie.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fri_app.common.errors import UserError
from fri_app.imaging import glm, locations, paint
from fri_app.imaging import subjects as subjects_mod
from fri_app.imaging.effect_size import cohens_d
from fri_app.imaging.study import fit
from fri_app.imaging.study.design import Run, build_run, check_design, longest_trial_s, model_hrf
from fri_app.imaging.study.result import StudyResult
from fri_app.imaging.study.simulate import (
    Scans,
    Simulation,
    drawn_noise,
    noise_draw,
    profiles,
    simulate,
    subject_scans,
)
from fri_app.imaging.subjects import ImagingSubject


def has_subjects(trials) -> bool:
    """Whether the trials carry subjects (``"subject"`` on every one; some but not all is a
    UserError)."""
    if not isinstance(trials, (list, tuple)) or not trials:
        return False
    keyed = [isinstance(t, dict) and t.get("subject") is not None for t in trials]
    if any(keyed) and not all(keyed):
        raise UserError("either every trial carries a \"subject\" index or none does")
    return all(keyed)


def split(trials) -> dict[int, list[int]]:
    """Subject index -> the positions of its trials in ``trials`` (indices ascending)."""
    by: dict[int, list[int]] = {}
    for n, tr in enumerate(trials):
        s = tr["subject"]
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise UserError(f"trial {n}: subject must be an index >= 0, got {s!r}")
        by.setdefault(int(s), []).append(n)
    return dict(sorted(by.items()))


def pick_subjects(indices: list[int], given, seed: int, library) -> list[ImagingSubject]:
    if given is None:
        return subjects_mod.draw_subjects(indices, seed, library)
    by_index = {int(s.index): s for s in given}
    missing = [i for i in indices if i not in by_index]
    if missing:
        raise UserError(f"no ImagingSubject given for subject(s) {', '.join(map(str, missing))}")
    return [by_index[i] for i in indices]


def common_design(design: dict | None, trials, n_subjects: int) -> dict:
    """The design every subject's run uses: ``trial_slot_s="auto"`` becomes the longest trial of
    the whole study, so subjects whose trials differ in length still share the paradigm's timing;
    ``design["subjects"]``, when set above 1, must be the number of subjects the trials have."""
    d = check_design(design)
    if d["subjects"] > 1 and d["subjects"] != n_subjects:
        raise UserError(f"design subjects is {d['subjects']} but the trials have {n_subjects} "
                        "subjects")
    out = dict(design or {})
    if d["trial_slot_s"] == "auto":
        out["trial_slot_s"] = longest_trial_s(trials)
    return out


@dataclass
class SubjectRun:
    """One subject's part of the study: who, where its trials are in the study's list, its run
    and what its scans are made from."""

    subject: ImagingSubject
    positions: list[int]
    run: Run
    sim: Simulation


def subject_runs(trials, design: dict | None, seed: int, snr: float | None, library=None,
                 subjects=None, first_only: bool = False) -> list[SubjectRun]:
    """Every subject's run and simulation (or the first subject's alone)."""
    library = library if library is not None else locations.load_library()
    by = split(trials)
    subs = pick_subjects(list(by), subjects, seed, library)
    d = common_design(design, trials, len(by))
    out = []
    for s in subs[:1] if first_only else subs:
        positions = by[s.index]
        run = build_run([trials[i] for i in positions], d, seed)
        out.append(SubjectRun(s, positions, run, simulate(run, d, snr, library, subject=s)))
    return out


def first_scans(trials, design, seed: int, snr, library=None, subjects=None) -> Scans:
    """The first subject's scans, bit for bit those :func:`analyse_subjects` shows."""
    sr = subject_runs(trials, design, seed, snr, library, subjects, first_only=True)[0]
    return Scans(frame_times_s=sr.sim.frame_times_s, _grid=sr.sim.grid, _mask=sr.sim.mask,
                 _Y=subject_scans(sr.sim, sr.subject.index, seed))


def _atlas(runs: list[SubjectRun]) -> Simulation:
    """The areas at their library places (every subject's areas), on the first subject's scans:
    what the areas are measured with and the clusters are named by."""
    first = runs[0].sim
    keys = sorted({k for sr in runs for k in sr.run.area_keys})
    placed, unplaced, P = profiles(keys, first.grid, first.mask, first.library)
    return Simulation(first.design, first.noise_sd, first.library, first.frame_times_s,
                      first.grid, first.mask, placed, unplaced, P,
                      np.zeros((first.frame_times_s.size, len(placed))), first.noise_model)


def _designs(runs: list[SubjectRun], contrasts) -> list:
    """Each subject's design matrix (its own events; the model's HRF), the contrasts checked
    against each subject's conditions before anything is simulated."""
    out = []
    for sr in runs:
        conditions = sorted(sr.run.events["trial_type"].unique())
        for expr in contrasts:
            try:
                glm.parse_contrast(expr, conditions)
            except UserError as exc:
                raise UserError(f"subject {sr.subject.index}: {exc}") from None
        out.append((glm.design_matrix(sr.sim.frame_times_s, sr.run.events,
                                      hrf=model_hrf(sr.sim.design)), conditions))
    return out


def _condition_maps(runs: list[SubjectRun], atlas: Simulation) -> dict:
    """``activation:<condition>``: each area's mean level over the subjects, at its library place."""
    levels: dict[str, dict[str, list[float]]] = {}
    for sr in runs:
        for cond, per in sr.run.mean_levels.items():
            for k, v in per.items():
                levels.setdefault(cond, {}).setdefault(k, []).append(v)
    return {f"activation:{cond}": paint.activation_map(
        {k: max(float(np.mean(v)), 0.0) for k, v in per.items() if k in atlas.placed},
        library=atlas.library) for cond, per in levels.items()}


def _model_bold(runs: list[SubjectRun], placed: list[str], n_scans: int) -> dict:
    """Each area's noise-free BOLD (% change), averaged over the subjects laid out as the first."""
    out = {}
    for key in placed:
        series = [sr.sim.signal_pct * sr.sim.area_bold[:, sr.sim.placed.index(key)] for sr in runs
                  if key in sr.sim.placed and sr.sim.area_bold.shape[0] == n_scans]
        out[key] = np.mean(series, axis=0) if series else np.zeros(n_scans)
    return out


def _add_effect_sizes(area_stats: dict, effects: dict) -> None:
    for expr, per_area in area_stats.items():
        for key, st in per_area.items():
            values = effects[expr][key]
            if len(values) >= 2:
                es = cohens_d(values)
                st["d"], st["ci95"] = es.d, list(es.ci95)


def analyse_subjects(trials, design: dict | None, contrasts: list[str], seed: int = 0,
                     snr: float | None = None, subjects=None, p_threshold: float = 0.001,
                     correction: str = "fdr", fdr_alpha: float = 0.05,
                     cluster_min_voxels: int = 2, library=None,
                     condition_maps: bool = True, keep_scans=None, draw_noise=None) -> StudyResult:
    """The study of the trials' virtual subjects (see the module docstring); the arguments are
    :func:`~fri_app.imaging.study.analyse`'s. ``area_stats`` also give each area's Cohen's d and
    its 95 % interval (noncentral t) over the subjects' effects."""
    runs = subject_runs(trials, design, seed, snr, library, subjects)
    designs = _designs(runs, contrasts)
    atlas = _atlas(runs)
    weights = fit.area_weights(atlas.profiles)

    def first_level():
        noises = drawn_noise([noise_draw(sr.sim, sr.subject.index, seed) for sr in runs], draw_noise)
        for n, (sr, (X, conditions)) in enumerate(zip(runs, designs)):
            Y = subject_scans(sr.sim, sr.subject.index, seed, next(noises))
            if keep_scans is not None:
                keep_scans(n, Y)
            out, Y_area = fit.fit_scans(Y, X, conditions, contrasts, weights)
            yield out, Y_area, (Y if n == 0 else None)
            del Y

    fits = fit.collect_fits(first_level(), contrasts)
    X0 = designs[0][0]
    g = fit.second_level(fits, contrasts, X0, len(runs), atlas, p_threshold, correction,
                          fdr_alpha, cluster_min_voxels)
    effects = fit.subject_area_effects(fits, contrasts, atlas.placed)
    _add_effect_sizes(g.area_stats, effects)
    maps = _condition_maps(runs, atlas) if condition_maps else {}
    maps.update(g.maps)
    onsets = [0.0] * len(trials)
    for sr in runs:
        for pos, onset in zip(sr.positions, sr.run.trial_onsets_s):
            onsets[pos] = onset
    Y_area = fits.area_signal
    mean_area = Y_area.mean(axis=0)
    first = runs[0]
    return StudyResult(
        events=first.run.events, frame_times_s=first.sim.frame_times_s,
        bold={k: (Y_area[:, a] - mean_area[a]) / mean_area[a] * 100 for a, k in enumerate(atlas.placed)},
        bold_model=_model_bold(runs, atlas.placed, first.sim.frame_times_s.size),
        maps=maps, clusters=g.clusters, area_stats=g.area_stats, design_matrix=X0,
        thresholds=g.thresholds, unplaced_areas=atlas.unplaced,
        settings={**fit.settings_of(first.sim, snr, seed), "subjects": len(runs),
                  "subjects_averaged_in_bold": fits.n_averaged},
        _grid=first.sim.grid, _mask=first.sim.mask, _Y=fits.first_scans,
        coarse_maps=g.coarse_maps, trial_onsets_s=onsets, subject_effects=effects,
        subjects=[sr.subject for sr in runs],
        subject_effect_maps=fit.subject_voxel_effects(fits, contrasts) if len(runs) > 1 else {})
