"""The run's design: the trials laid out in blocks or events with rest between (BIDS events), and
each area's neural signal on the run's fine time grid."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from fri_app.common.errors import UserError
from fri_app.imaging import bold, glm, noise
from fri_app.imaging.docs import fill_doc

DEFAULT_DESIGN = {
    "kind": "block",  # block | event
    "tr_s": 2.0,
    "rest_s": None,  # default 12 s (block) / 8 s (event)
    "trials_per_block": 4,
    "gap_s": 0.5,  # between trials inside a block
    # Each trial's slot in the run, as in a paradigm with fixed trial timing: "auto" = the
    # longest trial of the run (every trial of every condition then takes the same time, so a
    # condition whose trials end sooner — looking only, say — is not modelled by shorter, noisier
    # blocks); a number = at least that many seconds; None = each trial its own duration.
    "trial_slot_s": "auto",
    "jitter_s": 0.0,  # event-related: extra rest drawn uniformly in [0, jitter_s]
    "order": "alternate",  # alternate | shuffle (seeded) | given
    "lead_in_s": None,  # rest before the first trial (default rest_s)
    "tail_s": 16.0,  # scans after the last trial, for the HRF to return
    # spm | glover: the double gamma simulates and models the BOLD; balloon: the Balloon-Windkessel
    # model simulates it from the activity and SPM's canonical HRF models it, as an analyst would
    "hrf": "spm",
    "voxel_mm": 3,
    "fwhm_mm": 5.0,  # spatial smoothing of the simulated scans (0: none)
    # "legacy": AR(1) + drift at ``snr`` (ar1, drift_fraction below); "3t": the calibrated
    # preset (noise.PRESETS; snr, when given, overrides its tSNR); or a dict over a preset
    "noise": "legacy",
    "ar1": 0.3,
    "drift_fraction": 0.3,
    "subjects": 1,  # > 1: simulate a group and report random-effects statistics
    "subject_sd": 0.2,  # between-subject sd of each area's BOLD amplitude (relative)
}


@dataclass
class Run:
    """The neural side of a run: fine time grid, neural signal per area, events."""

    fine_t_s: np.ndarray
    neural: np.ndarray  # (n_fine, n_areas)
    area_keys: list[str]
    events: pd.DataFrame
    duration_s: float
    mean_levels: dict[str, dict[str, float]] = field(default_factory=dict)  # cond -> area -> lvl
    trial_onsets_s: list[float] = field(default_factory=list)  # per trial given, in that order


def check_design(design: dict | None) -> dict:
    """``DEFAULT_DESIGN`` with ``design``'s overrides, every value checked and normalised (numbers
    as float, counts as int, ``rest_s`` and ``lead_in_s`` filled in); a bad one is a UserError."""
    d = dict(DEFAULT_DESIGN)
    unknown = set(design or {}) - set(d)
    if unknown:
        raise UserError(f"unknown design key(s) {', '.join(sorted(unknown))}; known: "
                        f"{', '.join(d)}")
    d.update(design or {})
    if d["kind"] not in ("block", "event"):
        raise UserError(f"design kind must be block or event, got {d['kind']!r}")
    if d["order"] not in ("alternate", "shuffle", "given"):
        raise UserError("design order must be alternate, shuffle or given")
    if d["rest_s"] is None:
        d["rest_s"] = 12.0 if d["kind"] == "block" else 8.0
    if d["lead_in_s"] is None:
        d["lead_in_s"] = d["rest_s"]
    for key in ("tr_s", "rest_s", "gap_s", "jitter_s", "lead_in_s", "tail_s", "fwhm_mm"):
        d[key] = float(d[key])
        if not np.isfinite(d[key]) or d[key] < 0 or (key == "tr_s" and d[key] <= 0):
            raise UserError(f"design {key} must be a number >= 0 (tr_s > 0)")
    _check_group(d)
    if d["trial_slot_s"] is not None and d["trial_slot_s"] != "auto":
        d["trial_slot_s"] = _slot_seconds(d["trial_slot_s"])
    d["trials_per_block"] = int(d["trials_per_block"])
    if d["trials_per_block"] < 1:
        raise UserError("design trials_per_block must be >= 1")
    if int(d["voxel_mm"]) not in (2, 3, 4):
        raise UserError("design voxel_mm must be 2, 3 or 4")
    bold.Noise(d["ar1"], d["drift_fraction"])  # validates
    if d["hrf"] not in bold.HRF_KINDS:
        raise UserError(f"design hrf must be one of {', '.join(bold.HRF_KINDS)}, got {d['hrf']!r}")
    noise.noise_model(d["noise"])  # validates
    return d


def model_hrf(design: dict) -> str:
    """The HRF the GLM models the BOLD with: the simulated one's canonical kernel, or SPM's when
    the Balloon model simulates it."""
    return "spm" if design["hrf"] == "balloon" else design["hrf"]


def _check_group(d: dict) -> None:
    d["subjects"] = int(d["subjects"])
    if not (1 <= d["subjects"] <= 50):
        raise UserError("design subjects must be 1..50")
    d["subject_sd"] = float(d["subject_sd"])
    if not (0 <= d["subject_sd"] <= 2):
        raise UserError("design subject_sd must be in [0, 2]")


def _slot_seconds(slot) -> float:
    try:
        slot = float(slot)
    except (TypeError, ValueError):
        raise UserError("design trial_slot_s must be \"auto\", a number of seconds or null") from None
    if not np.isfinite(slot) or slot < 0:
        raise UserError("design trial_slot_s must be \"auto\", a number of seconds >= 0 or null")
    return slot


def _series(values, n: int, where: str) -> np.ndarray:
    """An activation series of n samples; missing samples (null/NaN: JSON has no NaN, so a
    recorded NaN comes back as null) count as no activity, infinities are refused."""
    try:
        v = np.array(values, dtype=float)  # a None is NaN
    except (TypeError, ValueError):
        raise UserError(f"{where}: values must be numbers") from None
    if v.shape != (n,) or np.any(np.isinf(v)):
        raise UserError(f"{where} needs {n} finite values")
    v[np.isnan(v)] = 0.0  # nan_to_num's result; it costs ~20 µs a call, and a run has ~2000 series
    return v


def check_trials(trials) -> list[dict]:
    out = []
    for n, tr in enumerate(_trial_list(trials)):
        t = _trial_times(tr, n)
        areas = {key: _series(values, t.size, f"trial {n}: area {key}")
                 for key, values in tr["areas"].items()}
        out.append({"condition": str(tr["condition"]), "t_s": t - t[0], "areas": areas})
    return out


def longest_trial_s(trials) -> float:
    """The longest trial (s), its times checked as :func:`check_trials` checks them (its series
    are checked where its run is built)."""
    return max(float(t[-1] - t[0]) for t in (_trial_times(tr, n) for n, tr in enumerate(_trial_list(trials))))


def _trial_list(trials):
    if not isinstance(trials, (list, tuple)) or not trials:
        raise UserError("a study needs a non-empty list of trials")
    return trials


def _trial_times(tr, n: int) -> np.ndarray:
    """Trial ``n``'s sample times, checked (the trial's keys with them)."""
    if not isinstance(tr, dict) or "condition" not in tr or "t_s" not in tr or "areas" not in tr:
        raise UserError(f"trial {n}: needs condition, t_s and areas")
    t = np.asarray(tr["t_s"], dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise UserError(f"trial {n}: t_s must be >= 2 increasing times (s)")
    return t


def _order(trials: list[dict], d: dict, rng: np.random.Generator) -> list[list[int]]:
    """Groups of trial indices, in run order (a group = a block, or one trial)."""
    conditions = list(dict.fromkeys(tr["condition"] for tr in trials))
    by_cond = {c: [i for i, tr in enumerate(trials) if tr["condition"] == c] for c in conditions}
    size = d["trials_per_block"] if d["kind"] == "block" else 1
    chunks = {c: [idx[i:i + size] for i in range(0, len(idx), size)] for c, idx in by_cond.items()}
    if d["order"] == "given":
        groups, current = [], []
        for i, tr in enumerate(trials):
            if current and (trials[current[0]]["condition"] != tr["condition"]
                            or len(current) == size):
                groups.append(current)
                current = []
            current.append(i)
        return groups + [current]
    groups = []
    for r in range(max(len(v) for v in chunks.values())):  # round robin: A B A B ...
        groups += [chunks[c][r] for c in conditions if r < len(chunks[c])]
    if d["order"] == "shuffle":
        perm = rng.permutation(len(groups))
        groups = [groups[i] for i in perm]
    return groups


def _slot_s(d: dict, durations_s) -> float:
    slot = d["trial_slot_s"]
    if slot == "auto":
        return float(max(durations_s, default=0.0))
    return 0.0 if slot is None else float(slot)


@fill_doc
def trial_slot_s(design: dict | None, durations_s) -> float:
    """The time each trial takes in the run (the rest of its slot after the trial is rest), for
    trials of these durations under this design; 0 means each trial its own duration.

    Parameters
    ----------
    %(design)s
    durations_s : the trials' durations (s).
    """
    return _slot_s(check_design(design), list(durations_s))


def _layout(trials: list[dict], d: dict, rng: np.random.Generator
            ) -> tuple[list[tuple[float, int]], list[dict], float]:
    """Each trial's onset (onset, trial index), the events (one per block or trial) and the
    run's duration (s)."""
    dt = bold.FINE_DT_S
    placements, events = [], []
    slot = _slot_s(d, [tr["t_s"][-1] for tr in trials])
    t = d["lead_in_s"]
    for group in _order(trials, d, rng):
        start = t
        for n, i in enumerate(group):
            if n:
                t += d["gap_s"]
            placements.append((t, i))
            t += max(trials[i]["t_s"][-1], slot) + dt  # the trial, then rest to fill its slot
        events.append({"onset": round(start, 3), "duration": round(t - start, 3),
                       "trial_type": trials[group[0]]["condition"]})
        t += d["rest_s"] + (rng.uniform(0, d["jitter_s"]) if d["jitter_s"] else 0.0)
    return placements, events, t - d["rest_s"] + d["tail_s"]


def _neural(trials: list[dict], placements, area_keys: list[str], fine_t: np.ndarray
            ) -> tuple[np.ndarray, dict[str, dict[str, float]]]:
    """Each area's signal on the fine grid (the trials' series at their onsets) and each
    condition's mean level per area."""
    neural = np.zeros((fine_t.size, len(area_keys)))
    sums: dict[str, dict[str, list[float]]] = {}
    for onset, i in placements:
        tr = trials[i]
        inside = (fine_t >= onset) & (fine_t <= onset + tr["t_s"][-1])
        for a, key in enumerate(area_keys):
            v = tr["areas"].get(key)
            if v is not None:
                neural[inside, a] += np.interp(fine_t[inside] - onset, tr["t_s"], v)
            sums.setdefault(tr["condition"], {}).setdefault(key, []).append(
                float(np.mean(v)) if v is not None else 0.0)
    mean_levels = {c: {k: float(np.mean(v)) for k, v in per.items()} for c, per in sums.items()}
    return neural, mean_levels


@fill_doc
def build_run(trials, design: dict | None = None, seed: int = 0) -> Run:
    """Lay the trials out in a run and return the neural signal and the events.

    Parameters
    ----------
    %(trials)s
    %(design)s
    %(seed)s
    """
    return layout_checked(check_trials(trials), check_design(design), seed)


def layout_checked(trials: list[dict], d: dict, seed: int = 0) -> Run:
    """:func:`build_run` for trials already checked (``check_trials``) and a checked design: what
    the power analysis lays out many times from the same trials."""
    rng = np.random.default_rng(seed)
    area_keys = sorted({k for tr in trials for k in tr["areas"]})
    placements, events, duration = _layout(trials, d, rng)
    fine_t = np.arange(0.0, duration, bold.FINE_DT_S)
    neural, mean_levels = _neural(trials, placements, area_keys, fine_t)
    onsets = [0.0] * len(trials)
    for onset, i in placements:
        onsets[i] = round(float(onset), 3)
    return Run(fine_t, neural, area_keys, pd.DataFrame(events), duration, mean_levels, onsets)


def run_from_series(t_s, areas: dict, events, tail_s: float = 16.0) -> Run:
    """A run from a continuous neural time series (``fri glm``): the run's activations and its
    events table, both given."""
    t = np.asarray(t_s, dtype=float)
    if t.ndim != 1 or t.size < 2 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
        raise UserError("activations: t_s must be >= 2 increasing times (s)")
    if not areas:
        raise UserError("activations: no areas")
    ev = glm.check_events(events)
    duration = max(float(t[-1]), float((ev["onset"] + ev["duration"]).max())) + tail_s
    fine_t = np.arange(0.0, duration, bold.FINE_DT_S)
    keys = sorted(areas)
    neural = np.zeros((fine_t.size, len(keys)))
    for a, key in enumerate(keys):
        v = _series(areas[key], t.size, f"activations: area {key}")
        neural[:, a] = np.interp(fine_t, t, v, left=0.0, right=0.0)
    mean_levels = {}
    for cond, rows in ev.groupby("trial_type"):
        inside = np.zeros(fine_t.size, bool)
        for _, r in rows.iterrows():
            inside |= (fine_t >= r["onset"]) & (fine_t <= r["onset"] + r["duration"])
        mean_levels[cond] = {k: float(neural[inside, a].mean()) if inside.any() else 0.0
                             for a, k in enumerate(keys)}
    return Run(fine_t, neural, keys, ev, duration, mean_levels)
