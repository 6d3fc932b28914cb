"""`fri serve [--host 127.0.0.1] [--port 8000] [--data DIR]` — the API, the dashboard and the runs."""
from __future__ import annotations

import sys
from pathlib import Path

from fri_app.cli.main import command

GRACEFUL_S = 3  # seconds a stop waits for open connections (a live stream never ends by itself)


def register(sub) -> None:
    p = command(sub, "serve", help="serve the REST API and the dashboard",
                description="The REST API (OpenAPI at /docs), the dashboard at / and the run queue. Settings not "
                            "given here come from FRI_* environment variables, then the defaults shown.",
                examples=["fri serve", "fri serve --port 8080 --data ~/fri-data --workers 2"])
    p.add_argument("--host", default=None, help="bind address (default 127.0.0.1; anything but loopback needs a token)")
    p.add_argument("--port", type=int, default=None, help="HTTP port (default 8000)")
    p.add_argument("--data", type=Path, default=None, dest="data_dir", help="data directory (default ./data)")
    p.add_argument("--workers", type=int, default=None, help="worker processes for trials (default 2)")
    p.add_argument("--dask", default=None, metavar="ADDR", help="run trials on a Dask cluster (tcp://…)")
    p.add_argument("--token", default=None, help="token every request must send (default: $FRI_TOKEN; visible "
                                                 "in ps: prefer --token-file)")
    p.add_argument("--token-file", type=Path, default=None, help="file whose first line is the token "
                                                                 "(default: $FRI_TOKEN_FILE)")
    p.add_argument("--allowed-host", action="append", default=None, dest="allowed_hosts", metavar="NAME",
                   help="also answer to this Host name (loopback names only, by default)")
    p.add_argument("--trial-timeout", type=float, default=None, dest="trial_timeout_s", metavar="S",
                   help="wall-clock seconds a trial may take before its worker is killed (default 600)")
    p.add_argument("--max-store-mb", type=float, default=None, help="size budget of the store (default: the disk)")
    p.add_argument("--max-analysis-gb", type=float, default=None,
                   help="estimated analysis memory above which a run is refused (default 8)")
    p.add_argument("--keep-runs", type=int, default=None, metavar="N",
                   help="retention: keep the newest N finished runs, delete older unpinned ones (default: all)")
    p.add_argument("--keep-days", type=float, default=None, metavar="D",
                   help="retention: delete unpinned finished runs D days after they ended (default: never)")
    p.add_argument("--max-queue", type=int, default=None, help="runs that may wait (default 8; 429 beyond)")
    p.add_argument("--cors-origin", action="append", default=None, dest="cors_origins",
                   help="allow this browser origin (CORS is closed by default)")
    p.add_argument("--draw-processes", type=int, default=None, metavar="N",
                   help="processes that draw new slice PNGs (default 2; 0: in the server's own threads)")
    p.set_defaults(func=_run)


def _run(args) -> int:
    serve(settings_from_args(args), trial_fn=getattr(args, "trial_fn", None))
    return 0


def settings_from_args(args):
    """The server's settings: what the command line gave, then ``FRI_*``, then the defaults."""
    from fri_app.service.settings import load_settings

    given = {k: getattr(args, k) for k in ("host", "port", "data_dir", "workers", "dask", "token", "token_file",
                                           "allowed_hosts", "trial_timeout_s", "max_store_mb", "max_analysis_gb",
                                           "max_queue", "cors_origins", "draw_processes", "keep_runs", "keep_days")}
    return load_settings(warm_workers=True, **given)


def serve(settings, trial_fn=None) -> None:
    """Serve ``settings`` until stopped (``trial_fn``: see ``fri_app.service.runs.worker``)."""
    import socket

    import uvicorn

    from fri_app.api.app import check_bind, create_app
    from fri_app.common.errors import UserError
    from fri_app.service.runs import DaskExecutor
    from fri_app.service.store import Store, lock_data_dir

    check_bind(settings.host, settings.token_value())
    _few_malloc_arenas()
    lock_data_dir(settings.data_dir)  # before anything touches the store: one server per data directory
    Store(settings.data_dir, max_bytes=settings.store_max_bytes(), check=True).close()  # a damaged store: one line
    family = socket.AF_INET6 if ":" in settings.host else socket.AF_INET
    with socket.socket(family) as probe:
        # as uvicorn binds: a port whose last connections are still in TIME_WAIT after a stop is free
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind((settings.host, settings.port))
        except OSError as exc:
            raise UserError(f"cannot listen on {settings.host}:{settings.port}: {exc.strerror}") from None
    if settings.dask:  # an unreachable scheduler is said now, not by every run failing later
        DaskExecutor(settings.dask).shutdown()
    app = create_app(settings, trial_fn=trial_fn)
    print(f"fri serve: http://{settings.host}:{settings.port}/ (data in {settings.data_dir})", file=sys.stderr,
          flush=True)
    # h11, not httptools: only h11 bounds a request's head (httptools took a 64 MB header)
    uvicorn.run(app, host=settings.host, port=settings.port, log_level="warning", http="h11",
                h11_max_incomplete_event_size=settings.max_header_bytes, limit_concurrency=settings.max_connections,
                timeout_keep_alive=5, timeout_graceful_shutdown=GRACEFUL_S)


def _few_malloc_arenas(n: int = 2) -> None:
    """glibc gives each thread its own heap arena; with the thread pool rendering 1 mm volumes
    that multiplies the resident memory. Two arenas are plenty for a server on two cores."""
    try:
        import ctypes

        M_ARENA_MAX = -8
        ctypes.CDLL("libc.so.6").mallopt(M_ARENA_MAX, n)
    except (OSError, AttributeError):
        pass
