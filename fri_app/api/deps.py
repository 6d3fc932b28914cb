"""The routes' dependencies, typed once (as the FastAPI full-stack template's ``api/deps.py``):
what the app holds (``app.state``, made by ``create_app``'s lifespan) and the path parameters
every route checks the same way.

>>> @router.get("/{run_id}")                                   # doctest: +SKIP
... def get_run(run_id: RunIdPath, store: StoreDep) -> dict: ...
"""
from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path, Query
from starlette.requests import HTTPConnection

from fri_app.service.results import Results
from fri_app.service.runs import RunService
from fri_app.service.scene_state import SceneState
from fri_app.service.settings import Settings
from fri_app.service.store import Store
from fri_app.service.trial_maps import TrialMaps

RUN_ID_PATTERN = "^[0-9a-f]{12}$"


def example(*values) -> dict:
    """``Query(..., **example("axial", "ortho"))``: the values /docs shows and fills in for a
    parameter (OpenAPI's parameter ``examples``; every parameter has one, a test checks it)."""
    return {"openapi_examples": {str(v) if str(v) else "empty": {"value": v} for v in values}}


# async: no thread hop per request; HTTPConnection: the same for HTTP routes and WebSockets
async def get_store(conn: HTTPConnection) -> Store:
    return conn.app.state.store


async def get_service(conn: HTTPConnection) -> RunService:
    return conn.app.state.service


async def get_results(conn: HTTPConnection) -> Results:
    return conn.app.state.results


async def get_settings(conn: HTTPConnection) -> Settings:
    return conn.app.state.settings


async def get_scene(conn: HTTPConnection) -> SceneState:
    return conn.app.state.scene


async def get_trial_maps(conn: HTTPConnection) -> TrialMaps:
    return conn.app.state.trial_maps


StoreDep = Annotated[Store, Depends(get_store)]
ServiceDep = Annotated[RunService, Depends(get_service)]
ResultsDep = Annotated[Results, Depends(get_results)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
SceneDep = Annotated[SceneState, Depends(get_scene)]
TrialMapsDep = Annotated[TrialMaps, Depends(get_trial_maps)]

RunIdPath = Annotated[str, Path(description="a run id: 12 lower-case hex characters", min_length=12,
                                **example("3f2a9c0d1e4b"),
                                max_length=12, pattern=RUN_ID_PATTERN)]
TrialIndexPath = Annotated[int, Path(ge=0, le=100000, description="the trial's index in the run", **example(0, 5))]
MapNameQuery = Annotated[str, Query(min_length=1, max_length=220,
                                    **example("t:precision - power", "activation:power", "bold"),
                                    description="activation:<condition>, bold, t:<contrast> or z:<contrast>")]
