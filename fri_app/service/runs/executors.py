"""Where trials run: a bounded pool of worker processes (forked by a fork server), or a Dask cluster."""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
import threading

from fri_app.common.errors import UserError
from fri_app.common.lifeline import tie_then
from fri_app.service.runs.live import LiveChannel
from fri_app.service.runs.worker import RECORD_DT_S, WARM_MODULES, TrialFn, execute_packed, warm_up

# What the fork server imports before it forks a worker: the worker's module and what the
# closed-loop trial imports, readied by ``preload`` (no GL context is made until a trial renders,
# in the worker).
WORKER_PRELOAD = ("fri_app.service.runs.worker", "fri_app.service.runs.preload", *WARM_MODULES)


def start_fork_server() -> None:
    """Start the workers' fork server now, before the pool that forks from it: its imports
    (``WORKER_PRELOAD``, ~0.45 s) then run beside the caller's own start-up (``fri run`` reads
    its settings and validates its protocol meanwhile). Idempotent; a pool started later forks
    its workers from this server."""
    from multiprocessing import forkserver

    multiprocessing.get_context("forkserver").set_forkserver_preload(list(WORKER_PRELOAD))
    forkserver.ensure_running()


class ProcessExecutor:
    """A bounded pool of worker processes, forked by multiprocessing's fork server: a clean
    single-threaded process that has imported MuJoCo and the brain once (``WORKER_PRELOAD``), so
    no worker inherits this process's threads or GL contexts, and none imports them again: a
    spawned worker paid ~0.8 CPU s of imports before its first sample (docs/benchmarks.md, issue 21).

    With a :class:`LiveChannel` the workers stream the trials they run into it.
    """

    kind = "process"

    def __init__(self, workers: int = 2, live: LiveChannel | None = None) -> None:
        if not 1 <= int(workers) <= 64:
            raise UserError(f"--workers must be 1..64, not {workers}")
        self.slots = int(workers)
        self.live = live
        self._pool: cf.ProcessPoolExecutor | None = None
        self._lock = threading.Lock()

    def warm(self, trial_fn: TrialFn | None = None) -> list[cf.Future]:
        """Start the workers and have each import what ``trial_fn``'s trials need (``warm_up``)."""
        pool = self._get_pool()
        return [pool.submit(warm_up, trial_fn) for _ in range(self.slots)]

    def _get_pool(self) -> cf.ProcessPoolExecutor:
        with self._lock:
            if self._pool is None:
                start_fork_server()  # running already when the caller started it early
                ctx = multiprocessing.get_context("forkserver")
                queue = self.live.queue if self.live is not None else None
                # the tie to the server first, before the worker imports the service (lifeline)
                self._pool = cf.ProcessPoolExecutor(
                    max_workers=self.slots, mp_context=ctx, initializer=tie_then,
                    initargs=(os.getpid(), "fri_app.service.runs.worker:init_worker", (queue,)))
            return self._pool

    def submit(self, inputs: dict, trial_fn: TrialFn | None, live_tag: tuple[str, int] | None = None,
               record_dt_s: float = RECORD_DT_S) -> cf.Future:
        """Run one trial in a worker: a future of its ``PackedTrial`` (or its error)."""
        return self._get_pool().submit(execute_packed, inputs, trial_fn, live_tag if self.live else None,
                                       record_dt_s)

    def call(self, fn, *args) -> cf.Future:
        """Any picklable call in a worker (the analysis's subjects' noise, drawn beside it once the
        trials are done): a future of its result."""
        return self._get_pool().submit(fn, *args)

    def reset(self) -> None:
        """After a worker died (BrokenProcessPool): start a fresh pool (and live queue)."""
        with self._lock:
            if self._pool is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None
            if self.live is not None:
                self.live.renew()

    def kill(self) -> None:
        """Stop every trial in flight now (a trial past its time limit, a cancel, a stop): kill the
        workers and start afresh. The futures in flight are abandoned, never completed."""
        with self._lock:
            pool, self._pool = self._pool, None
            if self.live is not None:
                self.live.renew()
        if pool is None:
            return
        # The pool has no public way to stop a call that is running: its worker processes are killed.
        procs = list((getattr(pool, "_processes", None) or {}).values())
        for proc in procs:
            proc.kill()
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.join(timeout=10)

    def shutdown(self, kill: bool = False, wait: bool = True) -> None:
        """Stop the pool: wait for the calls in flight, or (``kill``) kill them; ``wait=False``
        returns at once and lets the idle workers exit meanwhile."""
        if kill:
            self.kill()
        with self._lock:
            if self._pool is not None:
                self._pool.shutdown(wait=wait, cancel_futures=True)
            self._pool = None
            if self.live is not None:
                self.live.close()

    def describe(self) -> dict:
        return {"kind": self.kind, "workers": self.slots, "live": self.live is not None}


class DaskExecutor:
    """Trials on a Dask cluster (``tcp://host:port``); many machines for a sweep."""

    kind = "dask"

    def __init__(self, address: str, slots: int | None = None) -> None:
        from distributed import Client

        if not isinstance(address, str) or "://" not in address:
            raise UserError(f"--dask needs a scheduler address like tcp://host:8786, not {address!r}")
        try:
            self.client = Client(address, timeout="10s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise UserError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.address = address
        n_threads = sum(self.client.nthreads().values()) or 1
        self.slots = int(slots or max(1, n_threads))
        self._running: set = set()  # the Dask futures in flight: kept alive until they are done

    def submit(self, inputs: dict, trial_fn: TrialFn | None, live_tag: tuple[str, int] | None = None,
               record_dt_s: float = RECORD_DT_S) -> cf.Future:
        """``live_tag`` is ignored: Dask workers do not stream (the live view replays finished trials)."""
        out: cf.Future = cf.Future()
        fut = self.client.submit(execute_packed, inputs, trial_fn, None, record_dt_s, pure=False)

        def _done(f) -> None:
            self._running.discard(f)
            try:
                out.set_result(f.result())
            except BaseException as exc:  # noqa: BLE001 — passed on to the waiting thread
                out.set_exception(exc)

        self._running.add(fut)
        fut.add_done_callback(_done)
        return out

    def reset(self) -> None:
        pass

    def kill(self) -> None:
        """Cancel the trials in flight (a task already running on a worker runs on there)."""
        for fut in list(self._running):
            fut.cancel()

    def shutdown(self, kill: bool = False, wait: bool = True) -> None:
        if kill:
            self.kill()
        self.client.close()

    def describe(self) -> dict:
        return {"kind": self.kind, "address": self.address, "slots": self.slots}


def make_executor(workers: int = 2, dask: str | None = None, live: LiveChannel | None = None):
    return DaskExecutor(dask) if dask else ProcessExecutor(workers, live=live)
