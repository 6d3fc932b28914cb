"""The server's runs: a bounded queue and one dispatcher thread, each run spreading its trials
over the executor's workers."""
from __future__ import annotations

import collections
import json
import logging
import threading
import time
from typing import Callable

from fri_app.common.errors import Conflict, UserError
from fri_app.service import protocol as protocol_mod
from fri_app.service.budget import check_analysis
from fri_app.service.results import Results
from fri_app.service.runs.batch import execute_run, finish_run
from fri_app.service.runs.executors import ProcessExecutor, make_executor
from fri_app.service.runs.live import LiveChannel, LiveState, live_frame
from fri_app.service.runs.worker import RECORD_DT_S, TrialFn
from fri_app.service.store import Store, StoreFull

log = logging.getLogger("fri.runs")
SUPERVISE_S = 1.0  # how often the supervisor looks at the dispatcher (and retries unsaved ends)


class QueueFull(UserError):
    status_code = 429


def with_overrides(proto: dict, seed: int | None, trials_per_condition: int | None,
                   lesion: str | None, connectome: str | None) -> tuple[dict, dict]:
    """The protocol with ``lesion``/``connectome`` set on every condition (checked again), and
    what was overridden, as a run lists it."""
    overrides = {k: v for k, v in (("lesion", lesion), ("connectome", connectome), ("seed", seed),
                                   ("trials_per_condition", trials_per_condition)) if v is not None}
    if lesion is None and connectome is None:
        return proto, overrides
    changed = dict(proto, conditions=[dict(c, **{k: v for k, v in (("lesion", lesion), ("connectome", connectome))
                                                 if v is not None}) for c in proto["conditions"]])
    return protocol_mod.validate(changed), overrides


class RunService:
    """One dispatcher thread; runs wait in a bounded queue (429 beyond it) and go one at a time,
    each spreading its trials over the executor's workers; a finished run is analysed into
    ``results``.

    Every run ends: admission (the room, the row, the queue) is one step under the service's lock;
    the dispatcher's own failures end the run it held as ``failed``, and a status the store could
    not take (a full disk) is kept and retried; a supervisor thread restarts a dispatcher that
    died and fails what it held; ``trial_timeout_s`` bounds each trial's wall time.
    """

    def __init__(self, store: Store, results: Results, workers: int = 2, dask: str | None = None,
                 max_queue: int = 8, trial_fn: TrialFn | None = None, warm_workers: bool = False,
                 trial_timeout_s: float | None = None, executor=None,
                 analysis_limit_bytes: int | None = None, record_dt_s: float = RECORD_DT_S) -> None:
        self.store = store
        self.results = results
        self.warm_workers = warm_workers
        self.workers = workers
        self.dask = dask
        self.max_queue = max_queue
        self.trial_fn = trial_fn
        self.trial_timeout_s = trial_timeout_s
        self.record_dt_s = record_dt_s
        self.analysis_limit_bytes = analysis_limit_bytes
        self._executor = executor
        self._queue: collections.deque[str] = collections.deque()
        self._cancel: set[str] = set()
        self._live: dict[str, LiveState] = {}
        self._cv = threading.Condition()
        self._current: str | None = None
        self._closing = False
        self._unsaved: dict[str, tuple[str, str | None]] = {}  # run -> the end the store did not take yet
        self.dispatcher_restarts = 0
        self.last_dispatcher_error: str | None = None
        # Called with (run_id, index, entry) for each running trial's frame (the 3-D scene).
        self.frame_listeners: list[Callable[[str, int, dict], None]] = []
        self._live_channel: LiveChannel | None = None
        self.interrupted_at_start = store.mark_interrupted()
        self._stopped = threading.Event()
        self._thread = self._start_dispatcher()
        self._supervisor = threading.Thread(target=self._supervise, name="fri-supervisor", daemon=True)
        self._supervisor.start()

    # -- API used by the routes --
    def start(self, proto: dict, seed: int | None = None, trials_per_condition: int | None = None,
              replay_of: str | None = None, name: str | None = None, note: str | None = None,
              lesion: str | None = None, connectome: str | None = None,
              idempotency_key: str | None = None) -> dict:
        """Queue a new run of a validated protocol (its own seed and trials per condition unless
        given; ``lesion``/``connectome``: for every condition); ``{"id", "status", "n_trials",
        "replay_of"}``. 429 when the queue is full. The same ``idempotency_key`` with the same
        request again answers the run it created."""
        proto, overrides = with_overrides(proto, seed, trials_per_condition, lesion, connectome)
        seed = proto["seed"] if seed is None else seed
        tpc = proto["trials_per_condition"] if trials_per_condition is None else trials_per_condition
        n = len(protocol_mod.expand(proto, seed=seed, trials_per_condition=tpc))
        check_analysis(proto, tpc, self.analysis_limit_bytes)
        request = json.dumps([proto, seed, tpc, replay_of, name, note], sort_keys=True) if idempotency_key else ""
        with self._cv:  # admission: the room, the row and the queue at once (no row without its place)
            if idempotency_key is not None:
                known = self.store.run_for_key(idempotency_key, request)
                if known is not None:
                    run = self.store.get_run(known)
                    return {"id": known, "status": run["status"], "n_trials": run["n_trials"],
                            "replay_of": run["replay_of"]}
            self._check_room()
            run_id = self.store.create_run(proto, seed, tpc, n, replay_of=replay_of, name=name, note=note,
                                           overrides=overrides, idempotency_key=idempotency_key,
                                           request=request)
            self._enqueue(run_id, n, 0)
        return {"id": run_id, "status": "queued", "n_trials": n, "replay_of": replay_of}

    def replay(self, run_id: str) -> dict:
        """A new run with the inputs of ``run_id`` (its status then says whether the digests match)."""
        run = self.store.get_run(run_id)
        ov = run["overrides"]
        return self.start(run["protocol"], run["seed"], run["trials_per_condition"], replay_of=run_id,
                          name=run["name"], note=run["note"], lesion=ov.get("lesion"),
                          connectome=ov.get("connectome"))

    def _enqueue(self, run_id: str, n_trials: int, finished: int) -> None:
        """Under ``_cv``, with room checked: the run's live state and its place in the queue."""
        self._live[run_id] = LiveState(n_trials)
        self._live[run_id].finished = finished
        self._queue.append(run_id)
        self._cv.notify_all()

    def _check_room(self) -> None:
        if self.store.full:
            raise StoreFull(self.store.full)
        if len(self._queue) >= self.max_queue:
            raise QueueFull(f"the run queue is full ({self.max_queue} waiting); try again later")

    def check_room(self) -> None:
        with self._cv:
            self._check_room()

    def cancel(self, run_id: str) -> str:
        """Cancel a queued run, or a running one (its trials in flight are killed); a run the
        store says is queued or running that this service does not hold is ended too."""
        run = self.store.get_run(run_id)
        with self._cv:
            if run_id in self._queue:
                self._queue.remove(run_id)
                self._end(run_id, "cancelled", "cancelled before it started")
                return "cancelled"
            if run_id == self._current:
                self._cancel.add(run_id)
                self._cv.notify_all()
                return "cancelling"
            if run["status"] in ("queued", "running") and run_id not in self._unsaved:
                self._end(run_id, "cancelled", "cancelled; no dispatcher held this run")
                return "cancelled"
        raise Conflict(f"run {run_id} is {run['status']}; only queued or running runs can be cancelled")

    def resume(self, run_id: str) -> None:
        run = self.store.get_run(run_id)
        if run["status"] not in ("interrupted", "cancelled", "failed"):
            raise Conflict(f"run {run_id} is {run['status']}; only interrupted, cancelled or failed "
                           "runs can be resumed")
        with self._cv:
            self._check_room()
            finished = self.store.count_trials(run_id)
            if not self.store.set_status(run_id, "queued", only_from=("interrupted", "cancelled", "failed")):
                raise Conflict(f"run {run_id} changed status meanwhile; try again")
            self._enqueue(run_id, run["n_trials"], finished)

    def delete(self, run_id: str) -> None:
        """Delete a finished run from the store and forget its live state (409 while it goes)."""
        with self._cv:
            if run_id in self._queue or run_id == self._current:
                raise Conflict(f"run {run_id} is queued or running; cancel it first")
            self.store.delete_run(run_id)
            self._live.pop(run_id, None)
            self._unsaved.pop(run_id, None)

    def live(self, run_id: str) -> LiveState | None:
        return self._live.get(run_id)

    def running_frame(self, run_id: str, index: int, finishing: bool = False) -> dict | None:
        """The newest streamed frame of trial ``index`` of ``run_id`` while it runs (None before its
        first sample, or after); ``finishing``: also its last frame between the end of its
        simulation and its result being stored."""
        live = self._live.get(run_id)
        if live is None:
            return None
        frame = live.running_trial(index)
        if frame is None and finishing:
            frame = live.finishing_trial(index)
        return frame

    def live_frame(self, run_id: str, seq: int) -> dict:
        """The live stream's frame ``seq`` of a run (docs/service.md, *The live stream*): from its
        live state while this server runs it, else from the store."""
        st = self._live.get(run_id)
        if st is None:
            run = self.store.get_run(run_id)
            return live_frame(run_id, seq, run["status"], run["n_trials"], self.store.count_trials(run_id))
        return live_frame(run_id, seq, st.status, st.n_trials, st.finished, st.latest, st.running())

    def queue_length(self) -> int:
        return len(self._queue)

    def executor_info(self) -> dict:
        if self.dask:
            return {"kind": "dask", "address": self.dask}
        return {"kind": "process", "workers": self.workers}

    def close(self) -> None:
        """Stop: the run in flight is interrupted (its trials killed), the workers stopped."""
        with self._cv:
            self._closing = True
            if self._current:
                self._cancel.add(self._current)
            self._cv.notify_all()
        self._stopped.set()
        self._thread.join(timeout=10)
        if self._executor is not None:
            self._executor.shutdown(kill=True)
        self._save_unsaved()

    def health(self) -> dict:
        """What ``/api/health`` says of the runs: the dispatcher alive, the pool, ends not saved."""
        executor = self._executor
        return {"dispatcher_alive": self._thread.is_alive(), "dispatcher_restarts": self.dispatcher_restarts,
                "last_dispatcher_error": self.last_dispatcher_error,
                "executor_started": executor is not None, "unsaved_ends": sorted(self._unsaved)}

    # -- the dispatcher and its supervisor --
    def _start_dispatcher(self) -> threading.Thread:
        thread = threading.Thread(target=self._loop, name="fri-dispatcher", daemon=True)
        thread.start()
        return thread

    def _supervise(self) -> None:
        while not self._stopped.wait(SUPERVISE_S):
            self._save_unsaved()
            with self._cv:
                if self._closing or self._thread.is_alive():
                    continue
                held, self._current = self._current, None
                self.dispatcher_restarts += 1
            log.error("the dispatcher died (%s); restarting it", self.last_dispatcher_error)
            if held is not None:
                self._cancel.discard(held)
                self._end(held, "failed", "the dispatcher stopped while running this run; resume it")
            if self._executor is not None:  # its workers may be mid-trial for the run just failed
                self._executor.kill()
            with self._cv:
                self._thread = self._start_dispatcher()

    def _end(self, run_id: str, status: str, error: str | None = None, digest: str | None = None) -> None:
        """A run's final status into its live state and the store; a store that cannot take it
        (full, gone) is retried by the supervisor, and health says so meanwhile."""
        self._set_live(run_id, status)
        try:
            self.store.set_status(run_id, status, error=error, digest=digest)
            self._unsaved.pop(run_id, None)
        except Exception as exc:  # noqa: BLE001 — the run has ended whatever the store says
            log.error("run %s: could not store its status %s: %s", run_id, status, exc)
            self._unsaved[run_id] = (status, error)

    def _save_unsaved(self) -> None:
        for run_id, (status, error) in list(self._unsaved.items()):
            try:
                self.store.set_status(run_id, status, error=error)
                self._unsaved.pop(run_id, None)
            except Exception:  # noqa: BLE001 — still not: the next round tries again
                pass

    def _set_live(self, run_id: str, status: str) -> None:
        st = self._live.get(run_id)
        if st is not None:
            st.status = status
            st.changed_s = time.monotonic()

    def _loop(self) -> None:
        try:
            self._dispatch()
        except BaseException as exc:  # noqa: BLE001 — said to the supervisor, which restarts this thread
            self.last_dispatcher_error = f"{type(exc).__name__}: {exc}"
            raise

    def _dispatch(self) -> None:
        if self.warm_workers and self._executor is None:
            try:
                self._ensure_executor()  # start (and warm) the workers before the first run comes
            except Exception:  # noqa: BLE001 — e.g. an unreachable Dask scheduler: said at the first run
                self._executor = None
        while True:
            with self._cv:
                while not self._queue and not self._closing:
                    self._cv.wait()
                if self._closing:
                    return
                run_id = self._queue.popleft()
                self._current = run_id
            try:
                self._run_one(run_id)
            except Exception as exc:  # noqa: BLE001 — the dispatcher must survive any run
                self._end(run_id, "failed", f"{type(exc).__name__}: {exc}")
            # Not in a finally: a dispatcher killed by anything else leaves the run it held in
            # _current, for the supervisor to end.
            with self._cv:
                self._current = None
                self._cancel.discard(run_id)

    def _on_live_frame(self, msg: dict) -> None:
        """The drain thread: a worker's frame of a running trial into its run's live state."""
        st = self._live.get(msg.get("run_id"))
        if st is None:
            return
        entry = st.take_frame(msg)
        if entry is None:
            return
        for listener in list(self.frame_listeners):
            try:
                listener(msg["run_id"], entry["index"], entry)
            except Exception:  # noqa: BLE001 — a listener's trouble is not the stream's
                pass

    def _ensure_executor(self) -> None:
        if self._executor is None:
            if not self.dask and self._live_channel is None:
                self._live_channel = LiveChannel(self._on_live_frame)
            self._executor = make_executor(self.workers, self.dask, live=self._live_channel)
            if isinstance(self._executor, ProcessExecutor):
                self._executor.warm(self.trial_fn)

    def _run_one(self, run_id: str) -> None:
        if self.store.full:  # queued before the store filled: it could not keep its results either
            raise StoreFull(self.store.full)
        self._ensure_executor()
        if not self.store.set_status(run_id, "running", only_from=("queued",)):
            return
        self._set_live(run_id, "running")
        state = self._live[run_id]
        run = self.store.get_run(run_id)
        state.trials = {t["index"]: {"condition": t["condition"], "object": t["inputs"].get("object")}
                        for t in protocol_mod.expand(run["protocol"], seed=run["seed"],
                                                     trials_per_condition=run["trials_per_condition"])}

        try:
            status = execute_run(self.store, run_id, self._executor, self.trial_fn,
                                 should_stop=lambda: run_id in self._cancel or self._closing,
                                 on_trial=state.trial_stored, trial_timeout_s=self.trial_timeout_s,
                                 record_dt_s=self.record_dt_s)
        finally:
            state.end_all()
        if status == "cancelled":
            if self._closing:
                self._end(run_id, "interrupted", "the server stopped during this run; resume it")
            else:
                self._end(run_id, "cancelled", "cancelled by request")
            return
        self._set_live(run_id, "analysing")
        final = finish_run(self.store, run_id, self.results)
        self._set_live(run_id, final)
