"""Runs: create (202 + id), list, status, cancel, resume, replay."""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Header, Query
from fastapi.responses import JSONResponse

from fri_app.api.deps import RunIdPath, ServiceDep, StoreDep, example
from fri_app.api.schemas import ActionReply, RunCreated, RunListItem, RunRequest, RunStatus
from fri_app.service import protocol as protocol_mod
from fri_app.service.runs import run_status

router = APIRouter(prefix="/api/runs", tags=["runs"])


def _accepted(model) -> JSONResponse:
    return JSONResponse(model.model_dump(), status_code=202)


IdempotencyKey = Annotated[str | None, Header(
    alias="Idempotency-Key", min_length=1, max_length=200, pattern=r"^[\x21-\x7e]+$", **example("7c1e-run-42"),
    description="a client's own key for this request: sent again (a retry), the same run is answered")]


@router.post("", status_code=202, response_model=RunCreated)
def create_run(req: RunRequest, store: StoreDep, service: ServiceDep, idempotency_key: IdempotencyKey = None):
    """Start a run of a stored (by name) or posted protocol; 429 when the queue is full. With an
    ``Idempotency-Key`` a retry of the same request answers the run the first one created."""
    proto = (protocol_mod.resolve(store, req.protocol) if isinstance(req.protocol, str)
             else protocol_mod.validate(req.protocol))
    return _accepted(RunCreated(**service.start(proto, req.seed, req.trials_per_condition, name=req.name,
                                                note=req.note, lesion=req.lesion, connectome=req.connectome,
                                                idempotency_key=idempotency_key)))


@router.get("", response_model=list[RunListItem])
def list_runs(store: StoreDep, limit: Annotated[int, Query(ge=1, le=1000, **example(20))] = 100,
              offset: Annotated[int, Query(ge=0, le=10**9, **example(0, 20))] = 0) -> list[dict]:
    """The runs, newest first."""
    return store.list_runs(limit=limit, offset=offset)


@router.get("/{run_id}", response_model=RunStatus, response_model_exclude_unset=True)
def get_run(run_id: RunIdPath, store: StoreDep) -> dict:
    """Status, progress (0–1), per-trial outcomes and digests, and the summary once done."""
    return run_status(store, run_id)


@router.delete("/{run_id}", response_model=ActionReply)
def delete_run(run_id: RunIdPath, service: ServiceDep) -> ActionReply:
    """Delete a finished run with its trials and artifacts; 409 while it is queued or running."""
    service.delete(run_id)
    return ActionReply(id=run_id, status="deleted")


@router.put("/{run_id}/pin", response_model=ActionReply)
def pin_run(run_id: RunIdPath, store: StoreDep) -> ActionReply:
    """Keep the run whatever the retention rule (``--keep-runs``, ``--keep-days``) says."""
    store.pin_run(run_id, True)
    return ActionReply(id=run_id, status="pinned")


@router.delete("/{run_id}/pin", response_model=ActionReply)
def unpin_run(run_id: RunIdPath, store: StoreDep) -> ActionReply:
    """Let the retention rule delete the run once it is among the old finished ones."""
    store.pin_run(run_id, False)
    return ActionReply(id=run_id, status="unpinned")


@router.post("/{run_id}/cancel", status_code=202, response_model=ActionReply)
def cancel_run(run_id: RunIdPath, service: ServiceDep):
    return _accepted(ActionReply(id=run_id, status=service.cancel(run_id)))


@router.post("/{run_id}/resume", status_code=202, response_model=ActionReply)
def resume_run(run_id: RunIdPath, service: ServiceDep):
    """Run only the trials an interrupted (or cancelled, failed) run is missing."""
    service.resume(run_id)
    return _accepted(ActionReply(id=run_id, status="queued"))


@router.post("/{run_id}/replay", status_code=202, response_model=RunCreated)
def replay_run(run_id: RunIdPath, service: ServiceDep):
    """A new run with identical inputs; once done, ``replay_matches`` compares the digests."""
    return _accepted(RunCreated(**service.replay(run_id)))
