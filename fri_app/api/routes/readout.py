"""What the dashboard reads off a run's map (``/api/runs/{id}/…``): its range and units, the value
and place under the cursor, the clusters at the threshold the page shows."""
from __future__ import annotations

from typing import Annotated, Literal, Optional

from fastapi import APIRouter, Query
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from fri_app.api.deps import MapNameQuery, ResultsDep, RunIdPath, example
from fri_app.api.schemas import ClusterTableAt, MapInfo, MapPoint
from fri_app.common.jsonable import to_jsonable
from fri_app.service.trial_maps import parse_xyz

router = APIRouter(prefix="/api/runs/{run_id}", tags=["results"])
ScanTime = Annotated[Optional[float], Query(ge=-1e6, le=1e6, description="scan time (s) for map=bold",
                                            **example(60.0))]


@router.get("/map-info", response_model=MapInfo)
async def map_info(run_id: RunIdPath, results: ResultsDep, map: MapNameQuery, t: ScanTime = None) -> dict:
    """A map's range, whether it is signed, its units (t with its dof) and the analysis's rule."""
    return to_jsonable(await run_in_threadpool(results.readout.info, run_id, map, t))


@router.get("/point", response_model=MapPoint)
async def map_point(run_id: RunIdPath, results: ResultsDep,
                    xyz: Annotated[str, Query(max_length=60, description="x,y,z MNI mm", **example("-40,-40,44"))],
                    map: Annotated[Optional[str], Query(min_length=1, max_length=220, **example("t:precision - power"),
                                                        description=(
                        "activation:<condition>, bold, t:<contrast> or z:<contrast>; omitted: the place only"))] = None,
                    t: ScanTime = None) -> dict:
    """The map's value at an MNI point, the point in Talairach mm, atlas label and modelled area."""
    return to_jsonable(await run_in_threadpool(results.readout.point, run_id, map, parse_xyz(xyz), t))


@router.get("/clusters-at", response_model=ClusterTableAt)
async def clusters_at(run_id: RunIdPath, results: ResultsDep,
                      contrast: Annotated[str, Query(min_length=1, max_length=200, **example("precision - power"))],
                      threshold: Annotated[Optional[float], Query(
                          ge=0, le=1e6, description="|value| painted from; omitted: the analysis's FDR rule",
                          **example(3.0))] = None,
                      kind: Annotated[Literal["t", "z"], Query(**example("t", "z"))] = "t") -> dict:
    """The clusters of the contrast's 1 mm map at a threshold (as the slices paint it), with the rule."""
    return to_jsonable(await run_in_threadpool(results.readout.clusters, run_id, contrast, threshold, kind))


@router.get("/glass.png", responses={200: {"content": {"image/png": {}}}})
async def glass_png(run_id: RunIdPath, results: ResultsDep, map: MapNameQuery,
                    threshold: Annotated[Optional[float], Query(
                        ge=0, le=1e6, description="|value| shown from", **example(3.0))] = None):
    """A stored map as a glass brain (four maximum-intensity projections, nilearn), with its colour bar."""
    png = await run_in_threadpool(results.readout.glass_png, run_id, map, threshold)
    return Response(png, media_type="image/png")
