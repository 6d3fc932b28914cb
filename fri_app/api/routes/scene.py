"""The 3-D robot scene (viser, its own port): ``GET /api/scene`` says where it is and what it
shows (started on first use), ``POST /api/scene/show`` poses it as in a trial at a time,
``POST /api/scene/seek`` moves the shown trial to another time, ``POST /api/scene/view`` points
the browsers' cameras (framed workspace, side, the left eye)."""
from __future__ import annotations

from fastapi import APIRouter

from fri_app.api.deps import SceneDep
from fri_app.api.schemas import SceneFrame, SceneInfo, SceneSeek, SceneShow, SceneView, SceneViewRequest

router = APIRouter(prefix="/api/scene", tags=["scene"])


@router.get("", response_model=SceneInfo, response_model_exclude_unset=True)
def scene_info(scene: SceneDep) -> dict:
    """The viser server (started on first call): port, URL, connected clients, what it shows."""
    return scene.info()


@router.post("/show", response_model=SceneFrame)
def scene_show(req: SceneShow, scene: SceneDep) -> dict:
    """Pose the 3-D robot as in a stored trial at simulated time ``t_s`` (clamped to the recording);
    a trial still running is shown as it goes, and followed until another trial is shown."""
    return scene.show(req.run, req.trial, req.t_s)


@router.post("/seek", response_model=SceneFrame)
def scene_seek(req: SceneSeek, scene: SceneDep) -> dict:
    """Move the trial shown to another time."""
    return scene.seek(req.t_s)


@router.post("/view", response_model=SceneView)
def scene_view(req: SceneViewRequest, scene: SceneDep) -> dict:
    """Point every browser's camera at the workspace (framed; drag to orbit), from the side, or
    from the robot's left eye (its position, axis and field of view)."""
    return scene.set_view(req.view)
