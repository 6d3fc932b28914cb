"""One run's trials: run what the store does not hold yet, commit each as it finishes, then the
run digest and the analysis.

Each trial runs in a worker, which serialises, digests and compresses its result once
(``runs.worker.execute_packed``); the parent hands it to one writer thread that commits it to the
store at once, each trial in its own transaction, so a kill loses only trials in flight (and the
few milliseconds of one being written), and a resume runs only the trials the store does not
hold. The parent's own thread only waits for workers and hands out trials.
Trial seeds come from the protocol (``fri_app.service.protocol.expand``), never from the
executor, so results do not depend on it or on the number of workers.
"""
from __future__ import annotations

import collections
import concurrent.futures as cf
import queue
import threading
import time
from typing import TYPE_CHECKING, Callable

from fri_app.service import protocol as protocol_mod
from fri_app.service.analysis import ImagingUnavailable
from fri_app.service.runs.digest import run_digest, run_settings
from fri_app.service.runs.worker import RECORD_DT_S, TrialFn
from fri_app.service.store import Store

if TYPE_CHECKING:
    from fri_app.service.results import Results


def execute_run(store: Store, run_id: str, executor, trial_fn: TrialFn | None = None,
                should_stop: Callable[[], bool] = lambda: False,
                on_trial: Callable[[dict, dict | None], None] | None = None,
                trial_timeout_s: float | None = None, record_dt_s: float = RECORD_DT_S) -> str:
    """Run the trials of ``run_id`` the store does not hold yet; commit each as it finishes.

    Returns the final status: ``done`` (every trial stored), ``cancelled`` (``should_stop`` said
    so). A cancel kills the trials in flight (they are not stored: a resume runs them). A trial
    still running ``trial_timeout_s`` after it was handed to a worker is stored ``timed_out`` and
    its worker killed (the others in flight run again). Anything that stops the batch early (the
    store full, Ctrl-C) kills what is in flight before it is passed on. ``on_trial(trial, result)``
    is called (from the writer thread) once a trial is stored; ``result`` holds its ``outcome`` and
    its ``timeseries`` ``t_s`` and ``areas`` (None for a failed trial). ``record_dt_s``: the step of
    the trials' record.
    """
    return _Batch(store, run_id, executor, trial_fn, on_trial, trial_timeout_s, record_dt_s).run(should_stop)


class TrialWriter:
    """The parent's one writer of trials: each commit is its own transaction, taken in the order
    handed in, on a thread of its own so the parent's main thread goes back to its workers at once.
    A failed write (the store full) stops the writing; :meth:`check` raises it in the caller's
    thread, and :meth:`close` waits for what was handed in."""

    def __init__(self, store: Store, on_trial) -> None:
        self.store, self.on_trial = store, on_trial
        self.error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._loop, name="fri-trial-writer", daemon=True)
        self._thread.start()

    def put(self, run_id: str, trial: dict, status: str, packed: bytes | None, outcome: dict | None,
            digest: str | None, wall_time_s: float | None, error: str | None = None,
            result: dict | None = None) -> None:
        self._queue.put((run_id, trial, status, packed, outcome, digest, wall_time_s, error, result))

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self.error is not None:
                continue  # the store refused a write: the batch stops at its next check
            run_id, trial, status, packed, outcome, digest, wall, error, result = item
            try:
                self.store.put_packed_trial(run_id, trial, status, packed, outcome, digest, wall, error=error)
                if self.on_trial:
                    self.on_trial(trial, result)
            except BaseException as exc:  # noqa: BLE001 — raised in the batch's thread (check)
                self.error = exc

    def check(self) -> None:
        if self.error is not None:
            raise self.error

    def close(self) -> None:
        """Write what was handed in, then stop the thread."""
        self._queue.put(None)
        self._thread.join()


class _Batch:
    """One run's trials through an executor. Trials that were in flight when a worker died are
    *suspects*: which one killed it is unknown, so each runs alone in a fresh pool; one that
    kills its worker alone fails, the others are run normally."""

    def __init__(self, store: Store, run_id: str, executor, trial_fn: TrialFn | None, on_trial,
                 trial_timeout_s: float | None = None, record_dt_s: float = RECORD_DT_S) -> None:
        self.store, self.run_id, self.executor, self.trial_fn, self.on_trial = (
            store, run_id, executor, trial_fn, on_trial)
        self.timeout_s = trial_timeout_s
        self.record_dt_s = record_dt_s
        self.writer: TrialWriter | None = None
        run = store.get_run(run_id)
        trials = protocol_mod.expand(run["protocol"], seed=run["seed"],
                                     trials_per_condition=run["trials_per_condition"])
        have = store.finished_indices(run_id)
        self.todo = collections.deque(t for t in trials if t["index"] not in have)
        self.suspects: collections.deque = collections.deque()
        self.in_flight: dict[cf.Future, dict] = {}
        self.handed_s: dict[cf.Future, float] = {}  # when each trial in flight went to a worker
        self.solo = False  # the one trial in flight is a suspect running alone

    def run(self, should_stop: Callable[[], bool]) -> str:
        self.writer = TrialWriter(self.store, self.on_trial)
        try:
            try:
                status = self._run(should_stop)
            finally:
                self.writer.close()
            self.writer.check()
            return status
        except BaseException:
            if self.in_flight:
                self.executor.kill()
            raise

    def _run(self, should_stop: Callable[[], bool]) -> str:
        stopping = False
        while self.todo or self.suspects or self.in_flight:
            if not stopping and should_stop():
                stopping = True
                self.todo.clear()
                self.suspects.clear()
                if self.in_flight:
                    self.in_flight.clear()
                    self.executor.kill()
            try:
                self._fill()
            except cf.process.BrokenProcessPool:  # a worker died since the last wait
                self._broken()
                continue
            if not self.in_flight:
                break
            self._collect()
            self.writer.check()
        return "cancelled" if stopping else "done"

    def _submit(self, queue: collections.deque) -> None:
        trial = queue.popleft()
        try:
            fut = self.executor.submit(trial["inputs"], self.trial_fn, (self.run_id, trial["index"]),
                                       record_dt_s=self.record_dt_s)
        except cf.process.BrokenProcessPool:
            queue.appendleft(trial)  # it never started
            raise
        self.in_flight[fut] = trial
        self.handed_s[fut] = time.monotonic()

    def _fill(self) -> None:
        if self.suspects:
            if not self.in_flight:
                self._submit(self.suspects)
                self.solo = True
            return
        if self.solo:
            return  # a suspect runs alone until it is done: nothing shares its fresh pool
        while self.todo and len(self.in_flight) < self.executor.slots:
            self._submit(self.todo)

    def _broken(self) -> None:
        """A worker died: what was in flight becomes suspect, and the pool starts afresh."""
        self.suspects.extend(self.in_flight.values())
        self.in_flight.clear()
        self.handed_s.clear()
        self.solo = False
        self.executor.reset()

    def _collect(self) -> None:
        done, _ = cf.wait(list(self.in_flight), timeout=0.25, return_when=cf.FIRST_COMPLETED)
        broken = False
        for fut in done:
            trial = self.in_flight.pop(fut)
            self.handed_s.pop(fut, None)
            reply = self._reply(fut, trial)
            if reply is None:
                broken = True
                continue
            broken = broken or reply.pop("broken", False)
            _commit(self.writer, self.run_id, trial, reply)
        if not self.in_flight:
            self.solo = False
        if broken:
            self._broken()
        elif self.timeout_s is not None:
            self._time_out()

    def _time_out(self) -> None:
        """Trials past their time limit are stored ``timed_out``; their workers are killed, and the
        other trials in flight (innocent: they were not late) go back to the front of the line."""
        now = time.monotonic()
        late = [f for f in self.in_flight if now - self.handed_s.get(f, now) > self.timeout_s]
        if not late:
            return
        for fut in late:
            trial = self.in_flight.pop(fut)
            error = f"the trial ran longer than its {self.timeout_s:g} s limit; its worker was killed"
            self.writer.put(self.run_id, trial, "timed_out", None, None, None, None, error=error)
        for trial in reversed(list(self.in_flight.values())):
            (self.suspects if self.solo else self.todo).appendleft(trial)
        self.in_flight.clear()
        self.handed_s.clear()
        self.solo = False
        self.executor.kill()

    def _reply(self, fut: cf.Future, trial: dict) -> dict | None:
        """The worker's reply; None when the trial became a suspect of a dead worker."""
        try:
            return fut.result()
        except cf.process.BrokenProcessPool:
            if self.solo:
                return {"ok": False, "broken": True,
                        "error": "the worker process died running this trial (alone, in a fresh pool)"}
            self.suspects.append(trial)
            return None
        except Exception as exc:  # noqa: BLE001 — e.g. a Dask worker lost
            return {"ok": False, "error": f"executor: {type(exc).__name__}: {exc}"}


def _checked(reply: dict) -> dict:
    """A result that came unpacked (an executor of another kind) keeps the trial's contract, or
    the trial fails saying what was wrong. (A packed one was checked by its worker.)"""
    from fri_app.brain.contracts import ContractError, validate_trial_result

    try:
        validate_trial_result(reply["result"])
    except ContractError as exc:
        return {"ok": False, "error": str(exc)}
    return reply


def _commit(writer: TrialWriter, run_id: str, trial: dict, reply: dict) -> None:
    if reply.get("ok") and "packed" not in reply:
        reply = _checked(reply)
        if reply.get("ok"):
            from fri_app.service.runs.worker import serialise_reply

            reply = serialise_reply(reply["result"])
    if reply.get("ok"):
        result = dict(reply["replay"], outcome=reply["outcome"])
        writer.put(run_id, trial, "done", reply["packed"], reply["outcome"], reply["digest"],
                   reply["wall_time_s"], result=result)
    else:
        writer.put(run_id, trial, "error", None, None, None, None, error=reply.get("error"))


def finish_run(store: Store, run_id: str, results: Results) -> str:
    """After every trial: the run digest, the analysis (``results``: where it is kept), status
    ``done``/``failed``."""
    digest = run_digest(store.trial_digests(run_id), run_settings(store.get_run(run_id)))
    try:
        results.analyse_and_store(run_id)
    except ImagingUnavailable as exc:  # every trial is stored; only the imaging is missing
        store.set_status(run_id, "done", error=f"no analysis: {exc}", digest=digest)
        return "done"
    except Exception as exc:  # noqa: BLE001 — a broken analysis fails this run, not the server
        store.set_status(run_id, "failed", error=f"analysis: {type(exc).__name__}: {exc}", digest=digest)
        return "failed"
    store.set_status(run_id, "done", digest=digest)
    return "done"
