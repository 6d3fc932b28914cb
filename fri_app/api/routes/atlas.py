"""``GET /api/atlas/planes`` — what the dashboard paints a trial's frames from, in the page.

The profiles and the anatomy depend only on the cut, so the page fetches them once per cut and
each frame costs the server nothing: no request, no PNG. ``static/js/painter.js`` does the
per-frame part with the renderer's float32 arithmetic, and ``tests/browser/test_dashboard.py``
checks its pixels against ``/api/runs/{id}/trials/{i}/activation.png`` for the same frame.
"""
from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.concurrency import run_in_threadpool

from fri_app.api.deps import example
from fri_app.api.schemas import AtlasPlanes
from fri_app.imaging.conventions import CONVENTIONS
from fri_app.service.trial_maps import atlas_planes, parse_xyz

router = APIRouter(prefix="/api/atlas", tags=["atlas"])


@router.get("/planes", response_model=AtlasPlanes)
async def planes(xyz: Annotated[str, Query(max_length=64, description="the cuts x,y,z in MNI mm",
                                                      **example("-40,-40,44"))] = "-40,-40,44",
                 convention: Annotated[str, Query(pattern=f"^({'|'.join(CONVENTIONS)})$",
                                                             **example("neurological"))] = "neurological"):
    """The three views' base panels and area profiles through ``xyz`` (for painting in the page)."""
    snapped = tuple(float(round(v)) for v in parse_xyz(xyz))  # the renderer snaps to whole voxels: so does the cache
    return await run_in_threadpool(atlas_planes, snapped, convention)
