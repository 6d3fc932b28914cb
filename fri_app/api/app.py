"""The FastAPI application: what it holds, its routers, security, error handling.

``create_app(settings)`` gives a ready app; ``fri serve`` runs it with uvicorn. Its lifespan makes
what the routes are given (``fri_app.api.deps``): the store, the run service, the results (the
analyses, maps and slices the process keeps), the trials on the trial clock and the 3-D scene.
Security: the server binds 127.0.0.1 unless a token is set (:func:`check_bind`); with a token every
request (every route, the WebSocket, /docs) needs it; writes from other sites and unknown Host names
are refused; request bodies are bounded (413); no CORS headers are sent unless origins are given
(``fri_app.api.middleware.GuardMiddleware``).
"""
from __future__ import annotations

import contextlib
import logging
import sqlite3
import threading
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi_offline import FastAPIOffline
from starlette.exceptions import HTTPException as StarletteHTTPException

import fri_app
from fri_app.api.middleware import GuardMiddleware, RepeatedSlices, error_response
from fri_app.api.routes import ROUTERS
from fri_app.api.routes.live import LiveClients
from fri_app.api.schemas import PROBLEM_RESPONSES
from fri_app.common.errors import UserError
from fri_app.service import protocol as protocol_mod
from fri_app.service.analysis_process import AnalyseFn, AnalysisProcess
from fri_app.service.results import Results
from fri_app.service.runs import RunService, TrialFn
from fri_app.service.scene_state import SceneState
from fri_app.service.settings import LOOPBACK, Settings
from fri_app.service.store import Store, lock_data_dir, store_error, unlock_data_dir
from fri_app.service.trial_maps import TrialMaps, warm_planes
from fri_app.service.trial_records import TrialRecords

log = logging.getLogger("fri.api")
STATIC_DIR = Path(__file__).resolve().parent / "static"


def check_bind(host: str, token: str | None) -> None:
    """Any bind but loopback refuses to start without a token."""
    if host not in LOOPBACK and not token:
        raise UserError(f"refusing to bind {host}: set a token (--token-file, FRI_TOKEN or --token) to serve beyond "
                        "127.0.0.1; every request will then need it")


def allowed_hosts(settings: Settings) -> tuple[str, ...] | None:
    """The Host names a server answers to: on loopback, loopback's names and those given (a DNS
    name rebound to 127.0.0.1 is refused); beyond it, those given, or any (the token guards it)."""
    if settings.host in LOOPBACK:
        return (*LOOPBACK, *settings.allowed_hosts)
    return tuple(settings.allowed_hosts) or None


def _open(app: FastAPI, settings: Settings, trial_fn: TrialFn | None, analysis_fn: AnalyseFn | None = None) -> None:
    """What the routes are given, on ``app.state``: made once per app, closed by :func:`_close`."""
    store = Store(settings.data_dir, max_bytes=settings.store_max_bytes(), check=True,
                  retention=settings.retention())
    analyser = (AnalysisProcess(settings.data_dir, settings.store_max_bytes(), warm=settings.warm_workers,
                                analyse_fn=analysis_fn) if settings.analysis_process else None)
    results = Results(store, draw_processes=settings.draw_processes, analysis_process=analyser)
    service = RunService(store, results, workers=settings.workers, dask=settings.dask,
                         max_queue=settings.max_queue, trial_fn=trial_fn, warm_workers=settings.warm_workers,
                         trial_timeout_s=settings.trial_timeout_s,
                         analysis_limit_bytes=settings.analysis_max_bytes(), record_dt_s=settings.record_dt_s)
    if service.interrupted_at_start:
        log.warning("marked interrupted: %s", ", ".join(service.interrupted_at_start))
    records = TrialRecords(store)
    scene = SceneState(records, service.running_frame, settings.scene_host, settings.scene_port)
    service.frame_listeners.append(scene.follow_frame)
    app.state.store, app.state.results, app.state.service = store, results, service
    app.state.trial_maps, app.state.scene = TrialMaps(records), scene
    app.state.live_clients = LiveClients()


def _close(app: FastAPI) -> None:
    app.state.scene.close()
    if app.state.results.analysis_process is not None:  # an analysis in flight ends now (its run can be
        app.state.results.analysis_process.close()      # resumed): the dispatcher is free to stop at once
    app.state.service.close()
    app.state.results.close()


def create_app(settings: Settings, trial_fn: TrialFn | None = None, static_dir: Path | None = None,
               analysis_fn: AnalyseFn | None = None) -> FastAPI:
    """The app for ``settings``; ``trial_fn`` runs each trial (None: the closed-loop trial);
    ``analysis_fn(store, run_id)`` replaces the analysis in its process (tests)."""
    data_dir = Path(settings.data_dir)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        lock_data_dir(data_dir)
        protocol_mod.warm()
        _open(app, settings, trial_fn, analysis_fn)
        if settings.warm_workers:  # the dashboard's first brain frame needs every area's profile (~1 s)
            threading.Thread(target=warm_planes, name="fri-warm-planes", daemon=True).start()
        try:
            yield
        finally:
            _close(app)
            unlock_data_dir(data_dir)

    # Swagger UI and ReDoc from the package's own assets: /docs works without the network
    app = FastAPIOffline(title="fRI — functional Robotic Imaging", version=fri_app.__version__,
                         description="Run grasping protocols on a simulated robot brain and read them as an "
                                     "fMRI study (book §7.3). Errors are RFC 9457 problem details "
                                     "(application/problem+json: type, title, status, detail).",
                         lifespan=lifespan, responses=PROBLEM_RESPONSES)
    app.state.settings = settings
    _install_errors(app)
    app.add_middleware(RepeatedSlices)  # innermost: after the guard (and CORS, when open)
    app.add_middleware(GuardMiddleware, token=settings.token_value(), max_body_bytes=settings.max_body_bytes,
                       allowed_hosts=allowed_hosts(settings), origins=settings.cors_origins)
    if settings.cors_origins:
        from fastapi.middleware.cors import CORSMiddleware

        app.add_middleware(CORSMiddleware, allow_origins=list(settings.cors_origins), allow_methods=["GET", "POST"],
                           allow_headers=["Authorization", "Content-Type"])
    for router in ROUTERS:
        app.include_router(router)
    static = static_dir or STATIC_DIR
    if (static / "index.html").is_file():
        from fastapi.staticfiles import StaticFiles

        app.mount("/", StaticFiles(directory=static, html=True), name="static")
    return app


def _install_errors(app: FastAPI) -> None:
    @app.exception_handler(UserError)
    async def user_error(request: Request, exc: UserError):
        return error_response(getattr(exc, "status_code", 422), str(exc))

    @app.exception_handler(RequestValidationError)
    async def bad_request(request: Request, exc: RequestValidationError):
        errs = exc.errors()
        parts = []
        for e in errs[:5]:
            where = ".".join(str(p) for p in e.get("loc", ()))
            parts.append(f"{where}: {e.get('msg', 'invalid')}")
        detail = [{"loc": [str(p) for p in e.get("loc", ())], "msg": str(e.get("msg", "")),
                   "type": str(e.get("type", ""))} for e in errs[:20]]
        return error_response(422, "; ".join(parts) or "invalid request", errors=detail)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException):
        return error_response(exc.status_code, str(exc.detail))

    @app.exception_handler(RecursionError)
    async def too_deep(request: Request, exc: RecursionError):
        return error_response(422, "the request is nested too deeply")

    @app.exception_handler(sqlite3.Error)
    async def store_failed(request: Request, exc: sqlite3.Error):
        err = store_error(exc, request.app.state.store.path)
        return error_response(err.status_code, str(err))

    @app.exception_handler(Exception)
    async def unexpected(request: Request, exc: Exception):  # a bug: still JSON, and logged
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        return error_response(500, f"internal error: {type(exc).__name__}")
