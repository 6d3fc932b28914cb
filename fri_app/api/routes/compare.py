"""Two runs compared: ``GET /api/compare/slices.png`` paints run A's map minus run B's;
``GET /api/compare/interaction`` tests the interaction contrast of two runs of virtual subjects
(``(contrast)_A - (contrast)_B`` per voxel: paired t when they are the same subjects, else Welch)
and ``GET /api/compare/interaction.png`` paints its t map."""
from __future__ import annotations

from typing import Annotated, Literal, Optional

from fastapi import APIRouter, Query
from fastapi.concurrency import run_in_threadpool

from fri_app.api.deps import RUN_ID_PATTERN, ResultsDep, StoreDep, example
from fri_app.api.middleware import png_response
from fri_app.api.schemas import InteractionReply
from fri_app.common.jsonable import to_jsonable
from fri_app.imaging.conventions import Convention
from fri_app.imaging.conventions import DisplayView as View
from fri_app.service.compare import PAIRINGS, difference_png, interaction, interaction_png
from fri_app.service.maps import check_map_name

router = APIRouter(prefix="/api/compare", tags=["compare"])
RunA = Annotated[str, Query(pattern=RUN_ID_PATTERN, description="run A", examples=["0123456789ab"])]
RunB = Annotated[str, Query(pattern=RUN_ID_PATTERN, description="run B", examples=["ba9876543210"])]
ContrastQuery = Annotated[str, Query(min_length=1, max_length=200, description="a contrast both runs analysed",
                                     examples=["precision - power"])]
Pairing = Annotated[Literal[PAIRINGS], Query(
    description="auto: paired when the runs are the same virtual subjects (same seed and number of "
                "subjects), else unpaired (Welch)", examples=["auto"])]
TThreshold = Annotated[Optional[float], Query(ge=0, le=1e6, examples=[3.5],
                                              description="|t| for the clusters and the painting; "
                                                          "default: the FDR rule's")]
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


@router.get("/interaction", response_model=InteractionReply)
async def compare_interaction(a: RunA, b: RunB, contrast: ContrastQuery, store: StoreDep,
                              pairing: Pairing = "auto", threshold: TThreshold = None) -> dict:
    """The interaction contrast of two runs: each run's subjects' first-level effect of
    ``contrast``, run A's minus run B's, tested per voxel, with its threshold rule and clusters."""
    _, reply = await run_in_threadpool(interaction, store, a, b, contrast, pairing, threshold)
    return to_jsonable(reply)


@router.get("/interaction.png", responses={200: {"content": {"image/png": {}}}})
async def compare_interaction_png(a: RunA, b: RunB, contrast: ContrastQuery, store: StoreDep,
                                  pairing: Pairing = "auto", threshold: TThreshold = None,
                                  view: Annotated[View, Query(**example("ortho", "axial"))] = "ortho",
                                  cut: Annotated[Optional[float], Query(ge=-200, le=200, examples=[0.0])] = None,
                                  convention: Annotated[Convention, Query(**example("neurological"))] = "neurological"):
    """The interaction's t map (1 mm), painted where |t| passes ``threshold`` (the FDR rule's by
    default; nothing when no voxel passes it)."""
    return png_response(await run_in_threadpool(interaction_png, store, a, b, contrast, pairing, view, cut,
                                                threshold, convention))
