"""A run's analysis: its inputs from the store, the study made of them, and what is kept of it —
``analysis.json`` and each map (``map:<name>``, .nii.gz: a statistic on the study grid, an
activation map at 1 mm) as artifacts in the store, and an :class:`Analysis` in memory.

The analysis is ``fri_app.imaging.study.analyse`` over the stored trials' activation series; it is
deterministic for the stored trials and the protocol seed, so it is rebuilt on demand. A process
that does not hold it (a server after a restart) draws the stored maps, and BOLD from the first
subject's scans simulated alone (``study.scans``: the same scans), never analysing the run again.
"""
from __future__ import annotations

import collections
import dataclasses
import itertools
import json
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np

from fri_app.common.compress import gunzip_bytes, gzip_bytes
from fri_app.common.errors import NotFound, UserError
from fri_app.common.jsonable import to_jsonable
from fri_app.common.lru import LRU
from fri_app.service.findings import summarise
from fri_app.service.protocol import expand, parse_contrast
from fri_app.service.store import Store

# Analyses held in memory: each holds a study's coarse scans, and its 1 mm maps (~35 MB each)
# until they are stored and prepared for drawing; two keep a server well under its memory budget.
ANALYSES_KEPT = 2
SCANS_KEPT = 2
DECODED_MAPS_KEPT = 4
# Runs whose study inputs (each trial's activation series, decoded from its stored result: ~11 ms
# a trial) are kept: the analysis, its power verdicts and the export read them once.
INPUTS_KEPT = 2


class ImagingUnavailable(UserError):
    """The imaging part is missing: a 409 (the request is fine, the server cannot serve it yet)."""

    status_code = 409


class Scans(Protocol):
    """A study's scans: their times, and the scan nearest a time as an image (coarse grid)."""

    frame_times_s: Any

    def bold_at(self, t_s: float): ...


def floats(values) -> list[float]:
    """A series (list or array) as a list of Python floats; [] for None."""
    if values is None:
        return []
    return [float(x) for x in np.asarray(values, dtype=float).ravel()]


def decode_nifti(blob: bytes):
    """A .nii.gz as a ``nibabel.Nifti1Image``."""
    import nibabel as nib

    return nib.Nifti1Image.from_bytes(gunzip_bytes(blob))


def decode_map(blob: bytes):
    """A stored map (``map:<name>``) on the 1 mm template grid: a statistic is stored on the
    study grid it was fitted on and resampled here as the analysis resamples it
    (``study.on_template``: the same voxels as the analysis's 1 mm map)."""
    return _study().on_template(decode_nifti(blob))


def nifti_bytes(img) -> bytes:
    """The image as .nii.gz bytes (:func:`gzip_bytes`)."""
    return gzip_bytes(img.to_bytes())


# ---------------------------------------------------------------- the study's inputs

def trial_series(store: Store, run_id: str) -> list[dict]:
    """Every stored trial's index, condition, status and activation series (``t_s`` and
    ``areas`` of its ``timeseries``: empty when it has none), in presentation order: what the
    study and the activation time courses read of a trial's result, without the rest of it."""
    out = []
    for t in store.trial_results(run_id):
        ts = (t["result"] or {}).get("timeseries") or {}
        out.append({"index": t["index"], "condition": t["condition"], "status": t["status"],
                    "t_s": ts.get("t_s") or [], "areas": ts.get("areas") or {}})
    return out


def study_trials(store: Store, run_id: str, series: list[dict] | None = None) -> list[dict]:
    """The trials as ``study.analyse`` takes them, in presentation order (done trials only);
    a virtual subject's trials say whose they are (``"subject"``, from the run's expansion).
    ``series``: the run's :func:`trial_series` read already."""
    run = store.get_run(run_id)
    subject_of = {}
    if run["protocol"].get("subjects"):
        subject_of = {t["index"]: t["subject"] for t in expand(run["protocol"], seed=run["seed"],
                                                               trials_per_condition=run["trials_per_condition"])}
    out = []
    for t in series if series is not None else trial_series(store, run_id):
        if t["status"] != "done" or not t["t_s"]:
            continue
        trial = {"condition": t["condition"], "t_s": t["t_s"], "areas": t["areas"], "index": t["index"]}
        if t["index"] in subject_of:
            trial["subject"] = subject_of[t["index"]]
        out.append(trial)
    return out


class StudyInputs(NamedTuple):
    """What a run's study is made from."""

    trials: list[dict]
    contrasts: list[str]
    settings: dict  # design (without snr), seed, snr when the protocol gives one, subjects


def study_design(design: dict) -> dict:
    """The protocol's design as ``study.analyse`` takes it: ``hemodynamics`` picks the HRF
    (``balloon``; the double gammas are the subjects' own, or the canonical one) and ``snr``
    travels apart."""
    out = {k: v for k, v in design.items() if k not in ("snr", "hemodynamics")}
    if design.get("hemodynamics") == "balloon":
        out["hrf"] = "balloon"
    return out


def study_settings(proto: dict, seed: int) -> dict:
    """``study.analyse``'s keyword arguments for a run of ``proto`` seeded ``seed`` (but the
    trials and contrasts): design, seed, snr when the protocol gives one, and the run's virtual
    subjects when it has them."""
    settings = {"design": study_design(proto["design"]), "seed": seed}
    if proto["design"].get("snr") is not None:
        settings["snr"] = proto["design"]["snr"]
    if proto.get("subjects"):
        from fri_app.service.subjects import imaging_subjects

        settings["subjects"] = imaging_subjects(proto, seed)
    return settings


def study_inputs(store: Store, run_id: str, series: list[dict] | None = None) -> StudyInputs:
    """The run's trials, the contrasts whose conditions they cover, and the study's settings
    (``series``: the run's :func:`trial_series` read already)."""
    run = store.get_run(run_id)
    proto = run["protocol"]
    trials = study_trials(store, run_id, series)
    if not trials:
        raise UserError(f"run {run_id} has no finished trial with an activation series to analyse")
    conditions = {t["condition"] for t in trials}
    names = [c["name"] for c in proto["conditions"]]
    contrasts = [c for c in proto["contrasts"] if set(parse_contrast(c, names)) <= conditions]
    return StudyInputs(trials, contrasts, study_settings(proto, run["seed"]))


def _study():
    try:
        from fri_app.imaging import study
    except ImportError as exc:
        raise ImagingUnavailable(f"the imaging part is not available ({exc})") from None
    return study


def warm(proto: dict) -> None:
    """Load what the analysis of a run of ``proto`` loads on first use (``study.warm``: its
    libraries, the template and the study grid), so that it starts on them; nothing when the
    imaging part is missing (the analysis itself says so)."""
    try:
        study = _study()
    except ImagingUnavailable:
        return
    study.warm(study_design(proto["design"]))


def analyse(store: Store, run_id: str, inputs: StudyInputs | None = None, keep_scans=None,
            draw_noise=None):
    """The run's study (``study.analyse``): a ``StudyResult`` with its 1 mm maps. ``inputs``: the
    run's :func:`study_inputs` read already; ``keep_scans`` (told each subject's scans as fitted)
    and ``draw_noise`` (:func:`pooled_noise`) are ``study.analyse``'s."""
    inputs = inputs or study_inputs(store, run_id)
    return _study().analyse(inputs.trials, contrasts=inputs.contrasts, keep_scans=keep_scans,
                            draw_noise=draw_noise, **inputs.settings)


def subject_bold(store: Store, run_id: str, first_scans=None, inputs: StudyInputs | None = None,
                 kept_scans=None, images: bool = True):
    """Each subject's 4-D BOLD, events and design matrix, one at a time
    (``study.subject_bold``: the scans the analysis fitted); ``first_scans``: the first
    subject's, from an analysis in memory, and ``kept_scans`` every subject's the analysis kept
    (:class:`ScanSpool`): those are not simulated again."""
    inputs = inputs or study_inputs(store, run_id)
    return _study().subject_bold(inputs.trials, first_scans=first_scans, kept_scans=kept_scans,
                                 images=images, **inputs.settings)


def simulate_scans(store: Store, run_id: str, inputs: StudyInputs | None = None) -> Scans:
    """The run's scans without the analysis (``study.scans``: the first subject alone, ~1 s)."""
    inputs = inputs or study_inputs(store, run_id)
    return _study().scans(inputs.trials, **inputs.settings)


def pooled_noise(call: Callable, ahead: int = 2) -> Callable:
    """A ``draw_noise`` for ``study.analyse``: each subject's noise drawn by ``call(fn, *args) ->
    Future`` (a worker pool's), ``ahead`` at a time so that at most that many wait in memory
    (~40 MB each); one the pool fails to draw is drawn here (the same numbers)."""

    def draw(jobs):
        pending: collections.deque = collections.deque()
        rest = iter(jobs)

        def submit(job) -> None:
            try:
                pending.append((job, call(job.draw)))
            except Exception:  # noqa: BLE001 — a pool that is gone: drawn here instead
                pending.append((job, None))

        for job in itertools.islice(rest, ahead):
            submit(job)
        while pending:
            job, future = pending.popleft()
            nxt = next(rest, None)
            if nxt is not None:
                submit(nxt)
            try:
                yield future.result() if future is not None else job.draw()
            except Exception:  # noqa: BLE001 — a worker that died: the same numbers, drawn here
                yield job.draw()

    return draw


class ScanSpool:
    """Every subject's scans as the analysis fitted them (float32, as the BOLD image holds them),
    kept on disk in ``directory`` until the export writes them, then deleted: simulating a
    subject's scans again costs ~1 s (its noise), and holding them in memory ~20 MB a subject.
    Called as ``study.analyse``'s ``keep_scans``; read as ``subject_bold``'s ``kept_scans``."""

    def __init__(self, directory: Path) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)

    def _path(self, n: int) -> Path:
        return self.directory / f"subject-{int(n)}.npy"

    def __call__(self, n: int, scans) -> None:
        np.save(self._path(n), np.asarray(scans, dtype=np.float32))

    def get(self, n: int, default=None):
        path = self._path(n)
        return np.load(path, mmap_mode="r") if path.exists() else default

    def path(self, n: int) -> Path | None:
        """Where subject ``n``'s scans are (a .npy), or None when they are not kept."""
        path = self._path(n)
        return path if path.exists() else None

    def close(self) -> None:
        shutil.rmtree(self.directory, ignore_errors=True)


# ---------------------------------------------------------------- what is kept

class StoredMaps:
    """An analysis's 1 mm maps by name, kept compressed in the store (``map:<name>`` artifacts,
    ~0.2-0.6 MB each instead of ~35 MB of float32) and decoded on use; ``decoded`` keeps the last
    few."""

    def __init__(self, store: Store, run_id: str, names: list[str], decoded: LRU) -> None:
        self.store, self.run_id, self.names = store, run_id, list(names)
        self.decoded = decoded

    def __contains__(self, name) -> bool:
        return name in self.names

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, name: str):
        if name not in self.names:
            raise KeyError(name)
        return self.decoded.get_or_build((self.run_id, name), lambda: self.decode(name))

    def decode(self, name: str):
        """The map decoded from the store, not kept (its prepared form is kept instead)."""
        if name not in self.names:
            raise KeyError(name)
        art = self.store.get_artifact(self.run_id, f"map:{name}")
        if art is None:
            raise NotFound(f"map {name!r} of run {self.run_id} is not stored")
        return decode_map(art[1])


@dataclasses.dataclass
class Analysis:
    """A run's analysis as a process holds it: the study's numbers, its maps by name (stored) and
    its scans (``bold_at``)."""

    frame_times_s: list[float]
    bold: dict[str, list[float]]   # area key -> % signal change per scan
    events: list[dict]             # BIDS-style: onset, duration, trial_type
    area_stats: dict               # contrast -> area key -> {"t", "p", "p_positive", "effect", …}
    clusters: dict                 # contrast -> cluster rows
    trial_onsets_s: list[float]    # each analysed trial's onset on the study clock, in study_trials' order
    maps: StoredMaps
    scans: Scans
    thresholds: dict = dataclasses.field(default_factory=dict)  # contrast -> z, t, dof, rule
    settings: dict = dataclasses.field(default_factory=dict)    # the design as checked, HRF, noise
    kept_scans: ScanSpool | None = None  # every subject's scans, until the export writes them

    def bold_at(self, t_s: float):
        return self.scans.bold_at(t_s)

    def as_json(self) -> dict:
        """``analysis.json`` without its summary."""
        return {"frame_times_s": self.frame_times_s, "bold": self.bold, "events": self.events,
                "area_stats": self.area_stats, "clusters": self.clusters,
                "maps": sorted(self.maps) + ["bold"], "trial_onsets_s": self.trial_onsets_s,
                "thresholds": self.thresholds, "settings": self.settings}


def keep(store: Store, run_id: str, res, decoded: LRU, kept_scans: ScanSpool | None = None) -> Analysis:
    """Move a fresh study's maps into the store, compressed, and keep the rest: two cached
    analyses of a 6-condition protocol would otherwise hold ~700 MB of volumes. A statistic is
    stored on the study grid it was fitted on (``res.stored_image``: ~0.2 MB where its 1 mm
    resampling takes ~7 MB compressed), an activation map as painted (1 mm)."""
    for name in res.maps:
        store.put_artifact(run_id, f"map:{name}", "application/gzip", nifti_bytes(res.stored_image(name)))
    for expr, img in res.subject_effect_images().items():  # what a comparison of runs tests
        store.put_artifact(run_id, f"effects:{expr}", "application/gzip", nifti_bytes(img))
    return Analysis(frame_times_s=floats(res.frame_times_s), bold={k: floats(v) for k, v in res.bold.items()},
                    events=res.events.to_dict(orient="records"), area_stats=res.area_stats or {},
                    clusters=res.clusters or {}, trial_onsets_s=floats(res.trial_onsets_s),
                    maps=StoredMaps(store, run_id, sorted(res.maps), decoded),
                    scans=dataclasses.replace(res, maps={}), thresholds=res.thresholds or {},
                    settings=res.settings or {}, kept_scans=kept_scans)


def subject_effects(store: Store, run_id: str, contrast: str):
    """The run's subjects' first-level effects of ``contrast`` (``effects:<contrast>``, a 4-D
    image on the coarse grid); NotFound when the run has none (one subject, or not analysed)."""
    art = store.get_artifact(run_id, f"effects:{contrast}")
    if art is None:
        run = store.get_run(run_id)
        contrasts = run["protocol"].get("contrasts") or []
        if contrast not in contrasts:
            raise NotFound(f"run {run_id} has no contrast {contrast!r}; its contrasts: "
                           f"{', '.join(contrasts) or 'none'}")
        raise NotFound(f"run {run_id} keeps no subject effects of {contrast!r} (status "
                       f"{run['status']}; a run of one subject, or not analysed yet)")
    return decode_nifti(art[1])


def stored_analysis(store: Store, run_id: str) -> dict:
    """The run's ``analysis.json`` (404 until the run is analysed)."""
    art = store.get_artifact(run_id, "analysis.json")
    if art is None:
        run = store.get_run(run_id)
        raise NotFound(f"run {run_id} has no analysis yet (status {run['status']})")
    return json.loads(art[1])


def stored_summary(store: Store, run_id: str) -> dict:
    """The run's summary (:func:`~fri_app.service.findings.summarise`) from what the store holds:
    with the analysis's statistics once it is analysed, without them before."""
    return summarise_stored(store, store.get_run(run_id), store.trial_rows(run_id))


def summarise_stored(store: Store, run: dict, rows: list[dict]) -> dict:
    """:func:`stored_summary` of a run and its trial rows already read."""
    try:
        data = stored_analysis(store, run["id"])
    except NotFound:
        data = None
    return summarise(run, rows, data)


def power_verdicts(store: Store, run: dict, inputs: StudyInputs | None = None) -> dict:
    """``{"power": [...]}``: the effect size, power and robustness of a run of virtual subjects'
    imaging findings (``power.verdicts``), or ``{"power_error": why}`` when they cannot be had
    (the study's own statistics stand either way)."""
    from fri_app.service.power import imaging_findings, verdicts

    if not imaging_findings(run["protocol"]):
        return {}
    try:
        trials = inputs.trials if inputs is not None else study_trials(store, run["id"])
        return {"power": verdicts(trials, run["protocol"], run["seed"])}
    except UserError as exc:
        return {"power_error": str(exc)}


def release_memory() -> None:
    """Hand freed heap back to the system (glibc keeps it otherwise: an analysis allocates and
    frees hundreds of MB of 1 mm volumes, and the server's RSS would keep its high-water mark)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass


class Analyses:
    """The analyses one store's runs have in this process: the last :data:`ANALYSES_KEPT` analyses,
    the scans of the last :data:`SCANS_KEPT` runs not analysed here, the last few maps decoded.

    ``on_analysed(run_id, images)`` is told of each fresh analysis with its 1 mm maps (name ->
    image) while they are still in memory, once it is kept (the slices prepare them from there).
    ``keep_scans``: a fresh analysis keeps every subject's scans (:class:`ScanSpool`, beside the
    store) for the export that follows it (``fri run --out``), which then does not simulate them
    again; :meth:`close` deletes what is left of them. ``pool``: a worker pool's ``call(fn, *args)
    -> Future`` (``fri run``'s idle trial workers) that draws the subjects' noise
    (:func:`pooled_noise`) and encodes their BOLD files (``bold_file.BoldFile.encoded``); None:
    here.
    """

    def __init__(self, store: Store,
                 on_analysed: Callable[[str, dict], None] | None = None, keep_scans: bool = False,
                 pool: Callable | None = None) -> None:
        self.store = store
        self.on_analysed = on_analysed
        self.keep_scans = keep_scans
        self.pool = pool
        self._analyses: LRU[str, Analysis] = LRU(max_items=ANALYSES_KEPT)
        self._scans: LRU[tuple, Scans] = LRU(max_items=SCANS_KEPT)
        self._series: LRU[tuple, list[dict]] = LRU(max_items=INPUTS_KEPT)
        self._inputs: LRU[tuple, StudyInputs] = LRU(max_items=INPUTS_KEPT)
        self._spools: list[ScanSpool] = []
        self._handed: dict[str, dict[int, dict]] = {}
        self.decoded = LRU(max_items=DECODED_MAPS_KEPT)

    def hand_series(self, run_id: str, series: dict[int, dict]) -> None:
        """Trials' activation series as their workers returned them to this process (trial index
        -> the result's ``timeseries``, with its ``t_s`` and ``areas``), so that the run's
        :meth:`series` need not decode the stored results (~11 ms a trial); used only when they
        cover every trial the store holds as done (a resumed run's earlier trials are read)."""
        self._handed[run_id] = dict(series)

    def series(self, run_id: str) -> list[dict]:
        """The run's :func:`trial_series`, read once for its trials as they are stored now."""
        key = (run_id, tuple(self.store.trial_digests(run_id)))
        return self._series.get_or_build(key, lambda: self._read_series(run_id))

    def _read_series(self, run_id: str) -> list[dict]:
        handed = self._handed.pop(run_id, None)
        if handed:
            rows = self.store.trial_rows(run_id)
            if all(r["idx"] in handed for r in rows if r["status"] == "done"):
                out = []
                for r in rows:
                    ts = handed.get(r["idx"]) if r["status"] == "done" else None
                    out.append({"index": r["idx"], "condition": r["condition"], "status": r["status"],
                                "t_s": (ts or {}).get("t_s") or [], "areas": (ts or {}).get("areas") or {}})
                return out
        return trial_series(self.store, run_id)

    def inputs(self, run_id: str) -> StudyInputs:
        """The run's :func:`study_inputs`, read once for its trials as they are stored now."""
        key = (run_id, tuple(self.store.trial_digests(run_id)))
        return self._inputs.get_or_build(key, lambda: study_inputs(self.store, run_id, self.series(run_id)))

    def get(self, run_id: str) -> Analysis:
        """The run's analysis, analysed once (others asking meanwhile wait for it)."""
        fresh: dict = {}

        def build() -> Analysis:
            spool = None
            if self.keep_scans:
                spool = ScanSpool(tempfile.mkdtemp(prefix=f"scans-{run_id}-", dir=self.store.data_dir))
                self._spools.append(spool)
            res = analyse(self.store, run_id, self.inputs(run_id), keep_scans=spool,
                          draw_noise=pooled_noise(self.pool) if self.pool is not None else None)
            fresh.update(res.maps)  # still in memory: keep() moves them to the store
            analysis = keep(self.store, run_id, res, self.decoded, spool)
            release_memory()
            return analysis

        analysis = self._analyses.get_or_build(run_id, build)
        if fresh and self.on_analysed is not None:  # its maps ready to draw before they are asked
            self.on_analysed(run_id, fresh)
        return analysis

    def peek(self, run_id: str) -> Analysis | None:
        """The analysis if it is in memory, else None (never analyses)."""
        return self._analyses.peek(run_id)

    def drop(self, run_id: str) -> None:
        self._analyses.pop(run_id)

    def scans(self, run_id: str) -> Analysis | Scans:
        """The run's scans: the analysis's if it is in memory, else the first subject's simulated
        alone (per run digest: a resumed run has other scans)."""
        analysis = self.peek(run_id)
        if analysis is not None:
            return analysis
        key = (run_id, self.store.run_digest(run_id))
        return self._scans.get_or_build(key, lambda: simulate_scans(self.store, run_id, self.inputs(run_id)))

    def scans_kept(self) -> int:
        """How many runs' scans are kept apart from their analyses."""
        return len(self._scans)

    def analyse_and_store(self, run_id: str) -> dict:
        """Analyse a finished run; store ``analysis.json`` (with the run's summary) as an artifact."""
        analysis = self.get(run_id)
        data = analysis.as_json()
        run = self.store.get_run(run_id)
        if run["protocol"].get("subjects"):
            data.update(power_verdicts(self.store, run, self.inputs(run_id)))
        data["summary"] = summarise(run, self.store.trial_rows(run_id), data)
        self.store.put_artifact(run_id, "analysis.json", "application/json",
                                json.dumps(to_jsonable(data), allow_nan=False).encode())
        release_memory()
        return data

    def close(self) -> None:
        """Delete the scans kept for exports that did not take them."""
        for spool in self._spools:
            spool.close()
        self._spools.clear()
