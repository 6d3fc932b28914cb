"""What the app's 3-D scene shows: one viser mirror (:class:`~fri_app.service.scene.SceneMirror`,
started on first use, on its own port), posed as in a stored trial at a time, or following a
trial that is running.

A stored trial is shown from its recorded ``trajectory`` (``seek`` moves it in time). A running
trial (the live stream names it with ``"source": "running"``) is shown as far as it has got and
then followed: each frame its worker streams (``RunService.frame_listeners``) poses the scene,
at most :data:`LIVE_POSES_PER_S` a second, until another trial is shown; when it ends, the next
running trial of the same run on the same object is followed by itself.
"""
from __future__ import annotations

import threading
import time

from fri_app.common.errors import Conflict
from fri_app.common.lru import LRU
from fri_app.service.trial_records import TrialRecords, stored_else_running

DEFAULT_OBJECT = "box:60x60x120"
LIVE_POSES_PER_S = 30.0   # poses a second the scene takes from a running trial, at most
                          # (a browser without a GPU draws each pose on the simulation's CPUs)
MODELS_KEPT = 16          # compiled models by object spec


class SceneUnavailable(Conflict):
    """The 3-D scene cannot be served (viser failed to start): the request is fine, the server can't."""


def _model(spec_text: str):
    from robot_sim.objects import parse_object_spec
    from robot_sim.scene import build_model

    return build_model(parse_object_spec(spec_text))


def _live_source(run_id: str, frame: dict) -> dict:
    return {"kind": "running", "run": run_id, "trial": frame["index"], "condition": frame.get("condition")}


class SceneState:
    """The app's scene: the mirror (started lazily), the trial shown, the running trial followed.

    ``running_frame(run_id, index, finishing)`` gives a running trial's newest streamed frame
    (``RunService.running_frame``); ``records`` the stored trials' recordings."""

    def __init__(self, records: TrialRecords, running_frame, host: str = "127.0.0.1", port: int = 0) -> None:
        self.records = records
        self.running_frame = running_frame
        self.host, self.port = host, int(port)
        self.lock = threading.RLock()
        self.mirror = None
        self.error: str | None = None
        self.models: LRU[str, object] = LRU(max_items=MODELS_KEPT)
        self.shown: tuple | None = None     # (run, trial) stored, or (run, trial, "running")
        self.following: tuple[str, int] | None = None  # the running trial the scene follows
        self.followed_s = 0.0

    def model_for(self, object_spec: str | None):
        spec_text = object_spec or DEFAULT_OBJECT
        return self.models.get_or_build(spec_text, lambda: _model(spec_text))

    def get_mirror(self):
        with self.lock:
            if self.mirror is None:
                if self.error:
                    raise SceneUnavailable(f"the 3-D scene is unavailable: {self.error}")
                try:
                    from fri_app.service.scene import SceneMirror

                    self.mirror = SceneMirror(host=self.host, port=self.port)
                    # The robot with the default object, until a trial is shown.
                    self.mirror.load_model(self.model_for(DEFAULT_OBJECT), key=DEFAULT_OBJECT)
                except Exception as exc:  # noqa: BLE001 — the API must live without the scene
                    self.error = f"{type(exc).__name__}: {exc}"
                    raise SceneUnavailable(f"the 3-D scene is unavailable: {self.error}") from None
            return self.mirror

    def close(self) -> None:
        with self.lock:
            if self.mirror is not None:
                self.mirror.stop()
                self.mirror = None

    def info(self) -> dict:
        """Where the viser server is (started on first call) and what it shows."""
        mirror = self.get_mirror()
        return {**mirror.status(), "host": mirror.host}

    def set_view(self, kind: str) -> dict:
        """Point the browsers' cameras: the framed workspace, a side view or the left eye's
        (:meth:`SceneMirror.set_view`)."""
        with self.lock:
            return self.get_mirror().set_view(kind)

    # ---- showing a trial
    def show(self, run_id: str, index: int, t_s: float) -> dict:
        """Pose the scene as in trial ``index`` at ``t_s``: a stored trial's recording, or a
        running trial as it goes (then ``t_s`` is its newest frame's, whatever was asked)."""
        return stored_else_running(lambda finishing: self.running_frame(run_id, index, finishing),
                                   lambda: self._show_stored(run_id, index, t_s),
                                   lambda frame: self._show_running(run_id, index, frame))

    def _show_stored(self, run_id: str, index: int, t_s: float) -> dict:
        record = self.records.get(run_id, index)
        mirror = self.get_mirror()
        with self.lock:
            self.following = None
            if self.shown != (run_id, index):
                mirror.load_model(self.model_for(record["object"]), key=record["object"])
                mirror.load_trajectory(record["trajectory"], record["events"],
                                       source={"kind": "trial", "run": run_id, "trial": index,
                                               "condition": record["condition"]})
                self.shown = (run_id, index)
            frame = mirror.seek(t_s)
        return {"run": run_id, "trial": index, "duration_s": mirror.duration_s, **frame}

    def _show_running(self, run_id: str, index: int, entry: dict) -> dict:
        """Show a running trial as far as it has got, and follow it from now on (:meth:`follow_frame`)."""
        mirror = self.get_mirror()
        with self.lock:
            if self.shown != (run_id, index, "running"):
                spec = entry.get("object") or DEFAULT_OBJECT
                mirror.load_model(self.model_for(spec), key=spec)
                self.shown = (run_id, index, "running")
            self.following = (run_id, index)
            if mirror.t_s == entry["t_s"] and mirror.source == _live_source(run_id, entry):
                # the stream already posed this sample (follow_frame): say so, send nothing again
                frame = {"t_s": mirror.t_s, "frame": mirror.live_frames - 1, "frames": mirror.live_frames,
                         "contacts": []}
            else:
                frame = mirror.show_live(entry["geoms"], entry["t_s"], source=_live_source(run_id, entry),
                                         contacts=entry.get("contacts"))
        return {"run": run_id, "trial": index, "duration_s": frame["t_s"], **frame, "running": True}

    def seek(self, t_s: float) -> dict:
        """Move the shown trial to another time (a running trial shows where it is, not ``t_s``)."""
        mirror = self.get_mirror()
        with self.lock:
            if self.shown is None:
                raise Conflict("no trial is shown: POST /api/scene/show first")
            if len(self.shown) == 3:
                run_id, index, _ = self.shown
                status = mirror.status()
                return {"run": run_id, "trial": index, "t_s": status["t_s"] or 0.0,
                        "frame": max(0, status["frames"] - 1), "frames": status["frames"],
                        "duration_s": status["duration_s"], "contacts": []}
            frame = mirror.seek(t_s)
            run_id, index = self.shown
        return {"run": run_id, "trial": index, "duration_s": mirror.duration_s, **frame}

    # ---- following a running trial (the service's drain thread)
    def follow_frame(self, run_id: str, index: int, entry: dict) -> None:
        """A running trial's frame: pose the scene if it follows that trial. Never waits: while a
        request holds the scene (loading a model), the frame is skipped.

        When the followed trial has finished and another trial of the same run, on the same object,
        streams, the scene moves on to it by itself (the page need not ask: it follows the run)."""
        if self.following is None or self.mirror is None or self.following[0] != run_id:
            return
        if self.following[1] != index and not self._move_on(run_id, index, entry):
            return
        now = time.monotonic()
        if now - self.followed_s < 1.0 / LIVE_POSES_PER_S:
            return
        if not self.lock.acquire(blocking=False):
            return
        try:
            if self.following == (run_id, index) and self.shown == (run_id, index, "running"):
                self.mirror.show_live(entry["geoms"], entry["t_s"], source=_live_source(run_id, entry),
                                      contacts=entry.get("contacts"))
                self.followed_s = now
        finally:
            self.lock.release()

    def _move_on(self, run_id: str, index: int, entry: dict) -> bool:
        """Follow trial ``index`` instead of the one followed, if that one has ended and this one
        is on the object shown (another object: the page's show loads its model)."""
        if self.running_frame(run_id, self.following[1], False) is not None:
            return False  # the followed trial is still running: stay with it
        if (entry.get("object") or DEFAULT_OBJECT) != self.mirror.key:
            return False
        if not self.lock.acquire(blocking=False):
            return False
        try:
            if self.following is not None and self.following[0] == run_id:
                self.following = (run_id, index)
                self.shown = (run_id, index, "running")
        finally:
            self.lock.release()
        return True
