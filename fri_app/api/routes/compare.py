"""``GET /api/compare/slices.png`` — two runs side by side: run A's map minus run B's, painted."""
from __future__ import annotations

from typing import Annotated, Optional

from fastapi import APIRouter, Query
from fastapi.concurrency import run_in_threadpool

from fri_app.api.deps import RUN_ID_PATTERN, ResultsDep, StoreDep, example
from fri_app.api.middleware import png_response
from fri_app.imaging.conventions import Convention
from fri_app.imaging.conventions import DisplayView as View
from fri_app.service.compare import difference_png
from fri_app.service.maps import check_map_name

router = APIRouter(prefix="/api/compare", tags=["compare"])
StoredMapQuery = Annotated[str, Query(min_length=1, max_length=220, **example("t:precision - power"),
                                      description="activation:<condition>, t:<contrast> or z:<contrast>")]


@router.get("/slices.png", responses={200: {"content": {"image/png": {}}}})
async def compare_slices(a: Annotated[str, Query(pattern=RUN_ID_PATTERN, description="run A",
                                                        **example("3f2a9c0d1e4b"))],
                         b: Annotated[str, Query(pattern=RUN_ID_PATTERN, description="run B",
                                                        **example("9b1c7e2a4d60"))],
                         map: StoredMapQuery, results: ResultsDep, store: StoreDep,
                         view: Annotated[View, Query(**example("ortho", "axial"))] = "ortho",
                         cut: Annotated[Optional[float], Query(ge=-200, le=200, **example(40))] = None,
                         threshold: Annotated[float, Query(ge=0, le=1e6, **example(0.1))] = 0.1,
                         convention: Annotated[Convention, Query(**example("neurological"))] = "neurological"):
    """Run A's map minus run B's: the difference map of two runs (intact vs lesioned, two connectomes)."""
    check_map_name(map)
    store.get_run(a)
    store.get_run(b)
    return png_response(await run_in_threadpool(difference_png, results.maps, a, b, map, view, cut, threshold,
                                                convention))
