"""``fri run``: a protocol in the foreground, its results written into a folder."""
from __future__ import annotations

import gc
import json
import logging
import sys
import threading
from pathlib import Path

from fri_app.common.errors import NotFound
from fri_app.service import analysis as analysis_mod
from fri_app.service import protocol as protocol_mod
from fri_app.service.analysis import stored_analysis
from fri_app.service.budget import check_analysis
from fri_app.service.results import Results
from fri_app.service.runs.batch import execute_run, finish_run
from fri_app.service.runs.executors import make_executor
from fri_app.service.runs.service import with_overrides
from fri_app.service.runs.worker import TrialFn
from fri_app.service.settings import Settings
from fri_app.service.store import Store, lock_data_dir

STORE_DIR = ".fri"  # the run's database and lock, beside the results they make
log = logging.getLogger("fri.run")


def run_protocol(ref, out_dir, settings: Settings | None = None, seed: int | None = None,
                 trials_per_condition: int | None = None, progress: bool = False,
                 trial_fn: TrialFn | None = None, name: str | None = None, note: str | None = None,
                 lesion: str | None = None, connectome: str | None = None, executor=None,
                 warmup: AnalysisWarmup | None = None) -> dict:
    """Run a protocol in the foreground; write the export files into ``out_dir``; the summary.

    The store lives in ``out_dir/.fri``: the same command after a kill resumes the unfinished run.
    ``lesion``/``connectome`` apply to every condition; ``name`` and ``note`` go into report.md.
    ``executor``: where the trials run (``make_executor``), when the caller started it early so
    that its workers' start-up overlaps the caller's own; shut down once the analysis is done (its
    workers draw the subjects' noise meanwhile). ``warmup``: the analysis's warm-up, when the
    caller started it before the workers (``AnalysisWarmup``).
    """
    out_dir = Path(out_dir)
    proto, overrides = with_overrides(protocol_mod.load(ref), seed, trials_per_condition, lesion, connectome)
    seed = proto["seed"] if seed is None else seed
    tpc = proto["trials_per_condition"] if trials_per_condition is None else trials_per_condition
    n = len(protocol_mod.expand(proto, seed=seed, trials_per_condition=tpc))
    settings = settings or Settings()
    check_analysis(proto, tpc, settings.analysis_max_bytes())
    store_dir = out_dir / STORE_DIR
    lock_data_dir(store_dir)
    store = Store(store_dir, max_bytes=settings.store_max_bytes(), check=True)
    store.mark_interrupted()
    run_id = (_same_run(store, proto, seed, tpc)
              or store.create_run(proto, seed, tpc, n, name=name, note=note, overrides=overrides))
    store.set_status(run_id, "running")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=n, initial=store.count_trials(run_id), desc=proto["name"], unit="trial",
                   file=sys.stderr)
    if executor is None:
        executor = make_executor(settings.workers, settings.dask)
    heard = _Heard(bar)
    warmup = warmup or AnalysisWarmup(proto).start()
    try:
        _trials(store, run_id, executor, trial_fn, heard, settings)
    finally:
        warmup.finish()
    steps = None
    if progress:
        from tqdm import tqdm

        steps = tqdm(total=2, desc="analysis", unit="step", file=sys.stderr,
                     bar_format="{desc}: {n}/{total} {postfix} [{elapsed}]")
        steps.set_postfix_str("BOLD, GLM, maps")
    # This run's analysis, maps and slices, drawn in this process. Every trial is stored: the
    # idle workers draw the subjects' noise and encode their BOLD files, then exit; the subjects'
    # scans are kept from the analysis to the export, which writes them.
    with Results(store, keep_scans=True, pool=getattr(executor, "call", None)) as results:
        results.analyses.hand_series(run_id, heard.series)
        try:
            finish_run(store, run_id, results)
            if steps:
                steps.update(1)
                steps.set_postfix_str("writing the files")
            files = results.export_files(run_id)
        finally:
            executor.shutdown(wait=False)
        for file_name, data in files.items():
            path = out_dir / file_name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        if steps:
            steps.update(1)
            steps.set_postfix_str("")
            steps.close()
    summary = json.loads((out_dir / "derivatives" / "fri" / "summary.json").read_text())
    summary["out_dir"] = str(out_dir)
    try:  # the t of each contrast's findings is t(dof)
        thresholds = stored_analysis(store, run_id).get("thresholds") or {}
    except NotFound:
        thresholds = {}
    summary["dof"] = {c: thr.get("dof") for c, thr in thresholds.items()}
    summary["digest"] = store.get_run(run_id)["digest"]
    summary["executor"] = executor.describe()
    store.close()
    return summary


def _trials(store: Store, run_id: str, executor, trial_fn, heard, settings: Settings) -> None:
    try:
        execute_run(store, run_id, executor, trial_fn, on_trial=heard,
                    trial_timeout_s=settings.trial_timeout_s, record_dt_s=settings.record_dt_s)
    except KeyboardInterrupt:
        store.set_status(run_id, "interrupted", error="interrupted; run the same command to resume")
        raise
    except BaseException:
        executor.shutdown(wait=False)
        raise
    finally:
        if heard.bar:
            heard.bar.close()


class _Heard:
    """Told of each finished trial: moves the progress bar and keeps the trial's activation series
    as its worker returned it, for the analysis (``Analyses.hand_series``)."""

    def __init__(self, bar) -> None:
        self.bar = bar
        self.series: dict[int, dict] = {}

    def __call__(self, trial: dict, result: dict | None) -> None:
        if result is not None and result.get("timeseries"):
            self.series[trial["index"]] = result["timeseries"]
        if self.bar:
            self.bar.update(1)


class AnalysisWarmup:
    """The analysis's imports and anatomy (``analysis.warm``) loaded in a thread of this process
    while the trials run in the workers: it is what a short run waits for after its trials.

    Started before the workers, it also has the core that the fork server's start leaves idle
    (this process waits for the server to import the trial's modules). It runs without the cyclic
    collector: its passes over the growing heap of loaded modules cost ~12 % of those imports' CPU
    (2.8 s instead of 3.2 s measured); :meth:`finish` freezes the loaded modules out of its later
    passes. What fails here is the analysis's to report when it runs.
    """

    def __init__(self, proto: dict) -> None:
        self._thread = threading.Thread(target=self._warm, args=(proto,), name="fri-warm-analysis",
                                        daemon=True)
        self._collecting = gc.isenabled()

    def start(self) -> AnalysisWarmup:
        gc.disable()
        self._thread.start()
        return self

    def finish(self, wait: bool = True) -> None:
        """Wait for the warm-up (unless the run failed: then the process needs none of it);
        the collector as it was."""
        try:
            if wait:
                self._thread.join()
                gc.freeze()
        finally:
            if self._collecting:
                gc.enable()

    @staticmethod
    def _warm(proto: dict) -> None:
        try:
            analysis_mod.warm(proto)
        except Exception:  # noqa: BLE001 — the analysis after the trials raises it where it belongs
            log.debug("warming the analysis failed", exc_info=True)


def _same_run(store: Store, proto: dict, seed: int, tpc: int) -> str | None:
    """A run of the store with the same protocol, seed and trials per condition (to resume)."""
    for r in store.list_runs(limit=1000):
        if (r["protocol_name"] == proto["name"] and r["seed"] == seed and r["trials_per_condition"] == tpc
                and store.get_run(r["id"])["protocol"] == proto):
            return r["id"]
    return None
