"""A run read as an fMRI study (``/api/runs/{id}/…``): time courses, NIfTI maps, PNG slices,
cluster tables, the summary, the trials on the study clock, export.zip."""
from __future__ import annotations

import asyncio
from typing import Annotated, Literal, Optional

from fastapi import APIRouter, Query, Request
from fastapi import Path as PathParam
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import PlainTextResponse, Response

from fri_app.api.deps import MapNameQuery, ResultsDep, RunIdPath, StoreDep, example
from fri_app.api.middleware import png_response
from fri_app.api.schemas import ClusterRow, Summary, Timecourses, Timeline
from fri_app.common.jsonable import to_jsonable
from fri_app.common.naming import map_file_stem
from fri_app.imaging.conventions import Convention
from fri_app.imaging.conventions import DisplayView as View
from fri_app.service import maps, timeline
from fri_app.service.analysis import stored_summary
from fri_app.service.export import timecourses_csv

router = APIRouter(prefix="/api/runs/{run_id}", tags=["results"])
AreaQuery = Annotated[Optional[str], Query(
    min_length=1, max_length=16, pattern=r"^[A-Za-z0-9]{1,8}(_[LR])?$",
    description="an area (AIP) or area and hemisphere (AIP_L); all when omitted", **example("AIP_L", "AIP"))]
CutQuery = Annotated[Optional[str], Query(
    max_length=60, pattern=r"^\s*-?[0-9.]+\s*(,\s*-?[0-9.]+\s*,\s*-?[0-9.]+\s*)?$",
    description="mm along the view's axis, or x,y,z MNI mm (ortho); default the peak", **example("40", "-40,-40,44"))]
ScanTimeQuery = Annotated[Optional[float], Query(ge=-1e6, le=1e6, description="scan time (s) for map=bold",
                                                 **example(60.0))]
ThresholdQuery = Annotated[Optional[float], Query(
    ge=0, le=1e6, description="|value| below which nothing is painted; default 10 % of the peak", **example(3.0))]
LOOSE = {"response_model_exclude_unset": True}


def _download(data: bytes | str, media_type: str, filename: str) -> Response:
    return Response(data, media_type=media_type, headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/timecourses", response_model=Timecourses, responses={200: {"content": {"text/csv": {}}}})
def timecourses(run_id: RunIdPath, store: StoreDep, area: AreaQuery = None,
                kind: Annotated[Literal["activation", "bold"], Query(**example("activation", "bold"))] = "activation",
                format: Annotated[Literal["json", "csv"], Query(**example("json", "csv"))] = "json"):
    """Activation (per trial, simulated time) or BOLD (per scan) time courses per area."""
    store.get_run(run_id)
    tc = (maps.activation_timecourses(store, run_id, area) if kind == "activation"
          else maps.bold_timecourses(store, run_id, area))
    if format == "csv":
        return PlainTextResponse(timecourses_csv(tc), media_type="text/csv",
                                 headers={"Content-Disposition": f'attachment; filename="{run_id}_{kind}.csv"'})
    return to_jsonable(tc)


@router.get("/maps/{name}.nii.gz", responses={200: {"content": {"application/gzip": {}}}})
async def map_nifti(run_id: RunIdPath, results: ResultsDep, store: StoreDep,
                    name: Annotated[str, PathParam(min_length=1, max_length=220,
                                                   **example("t:precision - power", "bold"))],
                    t: ScanTimeQuery = None):
    """A map as NIfTI (MNI space): activation:<condition>, t:<contrast>, z:<contrast>, bold (at t)."""
    maps.check_map_name(name)
    store.get_run(run_id)
    data = await run_in_threadpool(results.maps.nifti, run_id, name, t)
    return _download(data, "application/gzip", f"{map_file_stem(name)}.nii.gz")


@router.get("/slices.png", responses={200: {"content": {"image/png": {}}}})
async def slices_png(run_id: RunIdPath, results: ResultsDep, request: Request, map: MapNameQuery,
                     view: Annotated[View, Query(**example("ortho", "axial"))] = "ortho", cut: CutQuery = None,
                     t: ScanTimeQuery = None, threshold: ThresholdQuery = None,
                     convention: Annotated[Convention, Query(**example("neurological"))] = "neurological"):
    """A map painted on the MRI template: one view or the three (sagittal, coronal, axial)."""
    # 404/422 raised here; a slice drawn before is answered at once, a new one is drawn on the
    # server's drawing threads, first come first served
    fut = results.slices.future(run_id, map, view, cut, t, threshold, convention,
                                url=request.scope.get("query_string", b""))
    return png_response(fut.result() if fut.done() else await asyncio.wrap_future(fut))


@router.get("/clusters", response_model=dict[str, list[ClusterRow]], **LOOSE)
def cluster_table(run_id: RunIdPath, store: StoreDep,
                  contrast: Annotated[Optional[str], Query(min_length=1, max_length=200,
                                                            **example("precision - power"))] = None) -> dict:
    """Clusters of a contrast (peak MNI and Talairach mm, size, atlas label, modelled area)."""
    store.get_run(run_id)
    return to_jsonable(maps.clusters(store, run_id, contrast))


@router.get("/summary", response_model=Summary, **LOOSE)
def summary(run_id: RunIdPath, store: StoreDep) -> dict:
    """Per condition success and activation; per contrast peak t; each expected finding."""
    return to_jsonable(stored_summary(store, run_id))


@router.get("/timeline", response_model=Timeline)
def run_timeline(run_id: RunIdPath, store: StoreDep) -> dict:
    """Onset and duration of each analysed trial on the study clock (the BOLD maps' scan times)."""
    return timeline.timeline(store, run_id)


@router.get("/export.zip", responses={200: {"content": {"application/zip": {}}}})
async def export(run_id: RunIdPath, results: ResultsDep, store: StoreDep):
    """PNG slices, NIfTI maps, CSV time courses, events.tsv, the protocol and a report."""
    store.get_run(run_id)
    data = await run_in_threadpool(results.export_zip, run_id)
    return _download(data, "application/zip", f"fri-{run_id}.zip")
