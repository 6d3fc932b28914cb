"""The live stream of a run, ``/api/runs/{id}/live``: WebSocket, and the same frames as
Server-Sent Events on ``GET``.

Each client has its own loop that builds a frame from the run's in-memory state every ``1/FPS``
s (``RunService.live_frame``; fields in docs/service.md) and sends it; a slow client just gets
fewer frames (nothing queues up), and the runner only ever writes that state, so no client can
slow a simulation. The last message is ``{"type": "end", …}`` once the run is done, failed,
cancelled or interrupted.
"""
from __future__ import annotations

import asyncio
import json
import time
from typing import Annotated, Optional

from fastapi import APIRouter, Path, Query, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import StreamingResponse

from fri_app.api.deps import ServiceDep, StoreDep, example
from fri_app.common.errors import UserError
from fri_app.service.runs import QueueFull, RunService
from fri_app.service.store import check_run_id

router = APIRouter(prefix="/api/runs/{run_id}/live", tags=["live"])
FPS = 20.0
MAX_CLIENTS = 64


class LiveClients:
    """How many live clients an app has (at most ``limit``); the app's event loop alone counts."""

    def __init__(self, limit: int = MAX_CLIENTS) -> None:
        self.limit = limit
        self.n = 0

    def full(self) -> bool:
        return self.n >= self.limit


async def frames(service: RunService, run_id: str, max_frames: int | None):
    """The run's frames, ``1/FPS`` s apart (a client that falls behind skips the ones it missed)."""
    seq = 0
    period = 1.0 / FPS
    next_t = time.monotonic()
    while True:
        f = service.live_frame(run_id, seq)
        yield f
        seq += 1
        if f["type"] == "end" or (max_frames is not None and seq >= max_frames):
            return
        next_t += period
        delay = next_t - time.monotonic()
        if delay < 0:  # this client fell behind: skip the frames it missed, never queue them
            next_t = time.monotonic()
            delay = 0
        await asyncio.sleep(delay)


@router.websocket("")
async def live_ws(websocket: WebSocket, run_id: str, store: StoreDep, service: ServiceDep):
    try:
        check_run_id(run_id)
        store.get_run(run_id)
    except UserError as exc:  # accept, then close with the reason: clients see why
        await websocket.accept()
        await websocket.close(code=4404 if getattr(exc, "status_code", 422) == 404 else 4422,
                              reason=str(exc)[:120])
        return
    clients: LiveClients = websocket.app.state.live_clients
    if clients.full():
        await websocket.close(code=1013, reason="too many live clients")
        return
    clients.n += 1
    await websocket.accept()
    try:
        async for f in frames(service, run_id, None):
            await websocket.send_text(json.dumps(f))
        await websocket.close()
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        clients.n -= 1


@router.get("", responses={200: {"content": {"text/event-stream": {}}}})
async def live_sse(request: Request, run_id: Annotated[str, Path(**example("3f2a9c0d1e4b"))], store: StoreDep,
                   service: ServiceDep,
                   max_frames: Annotated[Optional[int], Query(ge=1, le=100000, **example(20),
                                                              description="stop after this many frames")] = None):
    """The same frames as Server-Sent Events (``data: {json}``), for clients without WebSocket."""
    check_run_id(run_id)
    store.get_run(run_id)
    clients: LiveClients = request.app.state.live_clients
    if clients.full():
        raise QueueFull("too many live clients")

    async def body():
        clients.n += 1
        try:
            async for f in frames(service, run_id, max_frames):
                if await request.is_disconnected():
                    return
                yield f"data: {json.dumps(f)}\n\n"
        finally:
            clients.n -= 1

    return StreamingResponse(body(), media_type="text/event-stream",
                             headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"})
