"""The server's analyses in a process of their own, so a failing analysis costs a run, not the server.

A run's analysis allocates its study's arrays (hundreds of MB to GB; ``fri_app.service.budget``
estimates them) inside whatever process runs it. In the server's process a MemoryError, the OOM
killer or a crash in native code would take the API, the queue and every other run with it. Here
one long-lived *spawned* process (no thread, lock or GL context inherited) does the analyses one
at a time: it opens the same store (SQLite in WAL mode takes a second process; the parent holds
the data-directory lock), reads the run's trials, writes ``analysis.json`` and the maps, and
answers over a pipe. Spawned once and warmed (the imaging modules imported) it adds no start-up
to a run; it dies with the server (``PR_SET_PDEATHSIG``) and asks the kernel's OOM killer to pick
it first (``oom_score_adj`` 1000), so memory pressure ends the analysis, not the API. When it
dies mid-analysis, that run fails saying so and the next analysis starts a fresh process.

``fri run`` analyses in its own process: there the run is the process.

>>> proc = AnalysisProcess(store.data_dir, store.max_bytes)   # doctest: +SKIP
>>> proc.analyse(run_id)          # raises AnalysisFailed / ImagingUnavailable / StoreFull  # doctest: +SKIP
>>> proc.close()                                               # doctest: +SKIP
"""
from __future__ import annotations

import logging
import multiprocessing as mp
import os
import threading
from pathlib import Path
from typing import Callable

log = logging.getLogger("fri.analysis")
AnalyseFn = Callable[..., object]  # (store, run_id) -> anything; raises on failure
STOP_S = 3.0  # how long a stop waits for the process before killing it


class AnalysisFailed(RuntimeError):
    """The analysis raised in its process, or the process died during it."""


def _prefer_oom_kill() -> None:
    """Ask the kernel to kill this process first when memory runs out (raising one's own score
    needs no privilege): the server beside it keeps serving."""
    try:
        Path("/proc/self/oom_score_adj").write_text("1000")
    except OSError:
        pass


def _analyse_default(store, run_id: str) -> None:
    from fri_app.service.analysis import Analyses

    Analyses(store).analyse_and_store(run_id)  # a fresh holder: nothing kept between runs


def _reply_for(exc: BaseException) -> dict:
    from fri_app.service.analysis import ImagingUnavailable
    from fri_app.service.store import StoreFull

    kind = ("imaging_unavailable" if isinstance(exc, ImagingUnavailable)
            else "store_full" if isinstance(exc, StoreFull) else "error")
    return {"ok": False, "kind": kind, "error": f"{type(exc).__name__}: {exc}" if kind == "error" else str(exc)}


def serve_analyses(conn, data_dir: str, max_bytes: int | None, parent_pid: int,
                   analyse_fn: AnalyseFn | None) -> None:
    """The analysis process: a run id in, ``{"ok": True}`` or ``{"ok": False, "kind", "error"}``
    out, until the pipe closes."""
    from fri_app.common.lifeline import die_with_parent

    die_with_parent(parent_pid)  # before the imports below (fri_app.common.lifeline)
    _prefer_oom_kill()
    from fri_app.service.analysis import release_memory
    from fri_app.service.store import Store

    try:  # warm: what every analysis imports
        import fri_app.imaging.study  # noqa: F401
    except ImportError:
        pass  # said by the first analysis (ImagingUnavailable)
    store = Store(data_dir, max_bytes=max_bytes)
    analyse = analyse_fn or _analyse_default
    while True:
        try:
            run_id = conn.recv()
        except (EOFError, OSError):
            break
        if run_id is None:
            break
        try:
            analyse(store, run_id)
            reply = {"ok": True}
        except BaseException as exc:  # noqa: BLE001 — MemoryError included: said to the server, not raised
            reply = _reply_for(exc)
        release_memory()
        try:
            conn.send(reply)
        except (OSError, ValueError):
            break
    store.close()


class AnalysisProcess:
    """One spawned analysis process for a store (see the module docstring); thread-safe, one
    analysis at a time. ``warm``: start it now (a server), else at the first analysis.
    ``analyse_fn(store, run_id)`` replaces the analysis (a picklable function; tests)."""

    def __init__(self, data_dir: Path | str, max_bytes: int | None = None, warm: bool = False,
                 analyse_fn: AnalyseFn | None = None) -> None:
        self.data_dir = str(Path(data_dir))
        self.max_bytes = max_bytes
        self.analyse_fn = analyse_fn
        self.restarts = 0
        self.last_death: str | None = None
        self._closing = False
        self._ctx = mp.get_context("spawn")
        self._lock = threading.Lock()
        self._proc = None
        self._conn = None
        if warm:
            with self._lock:
                self._start()

    def _start(self) -> None:
        parent, child = self._ctx.Pipe()
        proc = self._ctx.Process(target=serve_analyses, name="fri-analysis", daemon=True,
                                 args=(child, self.data_dir, self.max_bytes, os.getpid(), self.analyse_fn))
        proc.start()
        child.close()  # the child holds its end: its death closes the pipe
        self._proc, self._conn = proc, parent

    def _stop(self) -> None:
        proc, conn, self._proc, self._conn = self._proc, self._conn, None, None
        if conn is not None:
            try:
                conn.send(None)
            except (OSError, ValueError):
                pass
            conn.close()
        if proc is not None:
            proc.join(STOP_S)
            if proc.is_alive():
                proc.kill()
                proc.join(STOP_S)

    def analyse(self, run_id: str) -> None:
        """Analyse ``run_id`` in the process and store what it makes; raises what the analysis
        raised there (:class:`AnalysisFailed`, or ``ImagingUnavailable``/``StoreFull`` as such)."""
        with self._lock:
            if self._closing:
                raise AnalysisFailed("the server is stopping; resume the run")
            if self._proc is None or not self._proc.is_alive():
                self._stop()
                self._start()
            try:
                self._conn.send(run_id)
                reply = self._conn.recv()
            except (EOFError, OSError) as exc:
                proc = self._proc
                proc.join(STOP_S)
                code = proc.exitcode
                self._stop()
                if self._closing:
                    raise AnalysisFailed("the server stopped during the analysis; resume the run") from exc
                self.restarts += 1
                how = (f"killed by signal {-code}" + (" (out of memory?)" if code == -9 else "")
                       if code is not None and code < 0 else f"exit code {code}")
                self.last_death = f"the analysis process died ({how}) analysing run {run_id}"
                log.error("%s; the next analysis starts a new one", self.last_death)
                raise AnalysisFailed(f"{self.last_death}; the server goes on") from exc
        if reply["ok"]:
            return
        from fri_app.service.analysis import ImagingUnavailable
        from fri_app.service.store import StoreFull

        error = {"imaging_unavailable": ImagingUnavailable, "store_full": StoreFull}.get(reply["kind"], AnalysisFailed)
        raise error(reply["error"])

    def health(self) -> dict:
        proc = self._proc
        return {"alive": proc is not None and proc.is_alive(), "pid": proc.pid if proc is not None else None,
                "restarts": self.restarts, "last_death": self.last_death}

    def close(self) -> None:
        """Stop the process; an analysis in flight is killed (its run fails; a resume analyses it)."""
        self._closing = True
        proc = self._proc
        if proc is not None and not self._lock.acquire(timeout=0.1):
            proc.kill()  # an analysis holds the lock: end it now, not when it is done
            self._lock.acquire()
        elif proc is None:
            self._lock.acquire()
        try:
            self._stop()
        finally:
            self._lock.release()
