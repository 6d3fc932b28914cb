"""One trial of a run on its own clock: its full result, its activation series, its activation at
a time painted on the MRI template (``/api/runs/{id}/trials/{i}``…)."""
from __future__ import annotations

from typing import Annotated, Optional

from fastapi import APIRouter, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from fri_app.api.deps import RunIdPath, ServiceDep, StoreDep, TrialIndexPath, TrialMapsDep, example
from fri_app.api.schemas import TrialLevels, TrialRecord
from fri_app.common.errors import NotFound
from fri_app.imaging.conventions import Convention
from fri_app.imaging.conventions import DisplayView as View
from fri_app.service.trial_maps import TrialImage, parse_xyz, trial_levels
from fri_app.service.trial_records import stored_else_running

router = APIRouter(prefix="/api/runs/{run_id}/trials/{index}", tags=["trials"])


@router.get("", response_model=TrialRecord)
def get_trial(run_id: RunIdPath, index: TrialIndexPath, store: StoreDep) -> dict:
    """One trial's full result: time series, events and the trajectory for the 3-D replay."""
    store.get_run(run_id)
    found = store.trial(run_id, index)
    if found is None:
        raise NotFound(f"run {run_id} has no finished trial {index}")
    return found


@router.get("/levels", response_model=TrialLevels)
async def get_levels(run_id: RunIdPath, index: TrialIndexPath, store: StoreDep) -> dict:
    """A stored trial's area activation series and its peak (the top of the PNGs' colour scale)."""
    return await run_in_threadpool(trial_levels, store, run_id, index)


def _image_response(image: TrialImage) -> Response:
    if image.running:  # its newest frame: never cached, the stored trial will differ
        headers = {"Cache-Control": "no-store", "X-Fri-T-S": f"{image.t_s:.3f}", "X-Fri-Source": "running"}
    else:
        headers = {"Cache-Control": "private, max-age=60", "X-Fri-T-S": f"{image.t_s:.3f}"}
    return Response(image.png, media_type="image/png", headers=headers)


@router.get("/activation.png", responses={200: {"content": {"image/png": {}}}})
async def activation_png(
        run_id: RunIdPath, index: TrialIndexPath, maps: TrialMapsDep, service: ServiceDep,
        t: Annotated[float, Query(ge=-1e6, le=1e6, description="simulated time in the trial (s)",
                                   **example(1.5))] = 0.0,
        view: Annotated[View, Query(**example("axial", "ortho"))] = "axial",
        cut: Annotated[Optional[float], Query(ge=-200, le=200, description="cut in mm (MNI)", **example(40))] = None,
        threshold: Annotated[float, Query(ge=0, le=1e6, **example(0.1))] = 0.1,
        convention: Annotated[Convention, Query(**example("neurological"))] = "neurological",
        xyz: Annotated[Optional[str], Query(
            max_length=64, **example("-40,-40,44"),
            description="the three cuts x,y,z in MNI mm (all views through one point); overrides cut")]
        = None):
    """The trial's area activation at time ``t`` on the MRI template (the live and replay frame);
    for a trial still running, its newest streamed frame (``X-Fri-Source: running``)."""
    xyz_mm = parse_xyz(xyz)

    def paint() -> TrialImage:
        return stored_else_running(
            lambda finishing: service.running_frame(run_id, index, finishing),
            lambda: maps.stored_png(run_id, index, t, view, cut, threshold, convention, xyz_mm),
            lambda frame: maps.running_png(run_id, frame, view, cut, threshold, convention, xyz_mm))

    return _image_response(await run_in_threadpool(paint))
