"""What runs in a worker process: one trial, its live frames, and the small outcome summary.

The trial function is injected (``RunService(trial_fn=…)``, ``run_protocol(trial_fn=…)``) and
called one way: ``trial_fn(TrialInputs, record_dt_s=…)``, returning a trial result. ``None``
means the closed-loop trial, ``fri_app.brain.trial.run_trial``, imported only in the worker so
that the server and ``fri --help`` need not import the brain. A function travels to a worker by
reference (its module and name), so it must be defined at a module's top level.
"""
from __future__ import annotations

import hashlib
import importlib
import json
import os
import time
import traceback
from typing import Any, Callable, TypedDict

from isal import isal_zlib

from fri_app.service.runs.digest import NOT_DIGESTED, canonical

TrialFn = Callable[..., dict]
# The default step of a trial's record (``Settings.record_dt_s``): the replay and the dashboard
# show the record at this step. The closed-loop trial's own default (fri_app.brain.trial.run).
RECORD_DT_S = 0.05
# A stored result is zlib data written by ISA-L (any zlib reads it): at its level 3 ~4.8x smaller
# than its JSON in ~2 ms, where zlib's level 6 took ~10 ms of a trial for ~5.3x.
PACK_LEVEL = 3
# Frames a second each worker sends of the trial it runs, at most. A trial runs ~13x faster than
# real time: its reach and grasp take ~0.2-0.5 s of wall time, so the 3-D scene, which takes up to
# 25 of them a second (api/scene_routes.LIVE_POSES_PER_S), needs them dense (a frame is a few
# µs to build and ~30 µs to queue).
LIVE_FPS = 100.0

# Modules the closed-loop trial imports only when it runs (MuJoCo and its GL bindings with the
# array handlers PyOpenGL loads at its first render, the body, the brain, pydantic for the trial's
# contract): ~0.9 CPU s of a worker's first trial. The process pool's fork server imports them
# once (``fri_app.service.runs.preload``) and every worker it forks starts with them
# (ProcessExecutor); a worker that starts bare imports them in ``warm_up``.
WARM_MODULES = ("robot_sim.simulation", "robot_sim.render", "fri_app.brain.trial",
                "fri_app.brain.trial.monitor", "fri_app.brain.contracts", "fri_app.brain.vision",
                "OpenGL.arrays.ctypesarrays", "OpenGL.arrays.ctypesparameters", "OpenGL.arrays.lists",
                "OpenGL.arrays.nones", "numpy.ma", "pydantic")

# In a worker process: the queue the running trial's frames go to (set by the pool initializer).
_live_queue = None


def closed_loop_trial() -> TrialFn:
    from fri_app.brain.trial import run_trial

    return run_trial


def init_worker(live_queue) -> None:
    """The process pool's initializer, called by ``lifeline.tie_then`` once the worker is tied to
    the server: remember where to stream running trials."""
    global _live_queue
    _live_queue = live_queue
    if live_queue is not None:
        live_queue.cancel_join_thread()  # at exit a worker never waits for frames nobody reads


class FrameSender:
    """A live-frame sink: the running trial's newest sample onto the live queue.

    At most ``fps`` frames a wall-clock second; a full queue drops the frame. It never raises and
    never blocks: the trial cannot tell it is there. A frame costs the trial a few µs (every
    area's level from precomputed module lists, every geom's newest pose), so the sender gates
    itself rather than being woken by a timer thread, whose wake-ups under load lost frames.
    """

    def __init__(self, live_queue, run_id: str, index: int, fps: float = LIVE_FPS) -> None:
        self.queue = live_queue
        self.run_id = run_id
        self.index = int(index)
        self.min_dt_s = 1.0 / fps
        self.last_s = -float("inf")
        self.sent = 0
        self.dropped = 0

    def started(self) -> None:
        """Say the trial has started (``t_s`` None: no sample yet; building the scene comes first)."""
        self._put({"run_id": self.run_id, "index": self.index, "t_s": None, "areas": {}, "geoms": {}})

    def __call__(self, frame: dict) -> None:
        now = time.monotonic()
        key = bool(frame.get("key"))
        if not key and now - self.last_s < self.min_dt_s:
            return
        # A key frame (the visual areas' levels, known only once vision is done) always goes; the
        # server's live state holds it as the stream's newest for KEY_HOLD_S (LiveState.take_frame)
        # while the frames after it still reach the 3-D scene (the reach comes right after vision).
        self.last_s = now
        self._put({"run_id": self.run_id, "index": self.index, "t_s": frame["t_s"],
                   "areas": frame["areas"], "geoms": frame["geoms"], "key": key,
                   "contacts": frame.get("contacts") or []})

    def ended(self) -> None:
        """The simulation is over (the trial says so before building its result): the server stops
        showing the trial as running, so a viewer moves on without waiting for the result to be
        built, sent and stored (~0.1 s, in which the next trial is already moving)."""
        self._put({"run_id": self.run_id, "index": self.index, "t_s": None, "end": True})

    def _put(self, msg: dict) -> None:
        try:
            self.queue.put_nowait(msg)
            self.sent += 1
        except Exception:  # noqa: BLE001 — queue.Full, a closed queue: the frame is dropped
            self.dropped += 1

def trial_inputs(inputs: dict) -> Any:
    """The protocol's inputs dict as the brain's TrialInputs (a JSON list for ``perturb``)."""
    from fri_app.brain.trial import TrialInputs

    kwargs = dict(inputs)
    for key in ("perturb", "visual_perturb"):
        if kwargs.get(key) is not None:
            kwargs[key] = tuple(kwargs[key])
    return TrialInputs(**kwargs)


def execute_trial(inputs: dict, trial_fn: TrialFn | None = None, live_tag: tuple[str, int] | None = None,
                  record_dt_s: float = RECORD_DT_S) -> dict:
    """Run one trial in this process. Returns ``{"ok": bool, "result"|"error": …}``, the result
    JSON-able (:func:`canonical`).

    A trial that raises fails alone; its error is kept with the trial. (An unstable simulation is
    already a failed *outcome* inside the trial runner and arrives here as an ordinary result.)
    With ``live_tag = (run_id, index)`` in a worker that has a live queue, the trial's samples
    are streamed while it runs (:class:`FrameSender`); the result is the same either way.
    """
    reply = _run(inputs, trial_fn, live_tag, record_dt_s)
    if reply["ok"]:
        reply["result"] = canonical(reply["result"])
    return reply


class PackedTrial(TypedDict):
    """A finished trial as a worker sends it to the parent (:func:`execute_packed`): its result
    serialised once — the digest's canonical JSON, zlib-compressed, is what the store keeps — and
    the little the parent needs without opening it."""

    ok: bool
    packed: bytes  # zlib(JSON of the whole result); Store.unpack gives the result back
    digest: str  # the trial's digest (trial_digest of the result)
    outcome: dict  # outcome_of(result): the store's per-trial summary
    wall_time_s: float | None
    replay: dict  # {"timeseries": {"t_s", "areas"}}: what a live view replays once it is stored
    json_bytes: int  # the result's JSON before compression


def execute_packed(inputs: dict, trial_fn: TrialFn | None = None, live_tag: tuple[str, int] | None = None,
                   record_dt_s: float = RECORD_DT_S) -> dict:
    """Run one trial in this (worker) process and serialise its result once, here: a
    :class:`PackedTrial`, or ``{"ok": False, "error": …}`` (the trial raised, or its result breaks
    the trial's contract). The parent stores the packed bytes as they come."""
    reply = _run(inputs, trial_fn, live_tag, record_dt_s)
    if not reply["ok"]:
        return reply
    try:
        return serialise_reply(reply["result"])
    except Exception as exc:  # noqa: BLE001 — one trial's failure must not end the run
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "traceback": traceback.format_exc(limit=8)}


def serialise_reply(result: dict) -> dict:
    """The result's JSON, written once: its digest hashes it (less the timings, as
    :func:`trial_digest` does), the store keeps it compressed; the contract is checked first on
    the JSON-able form the parent reads back."""
    from fri_app.brain.contracts import ContractError, validate_trial_result

    doc = jsonable_result(result)
    try:
        validate_trial_result(doc)
    except ContractError as exc:
        return {"ok": False, "error": str(exc)}
    body = {k: v for k, v in doc.items() if k not in NOT_DIGESTED}
    text = canonical_json(body)
    digest = hashlib.sha256(text.encode()).hexdigest()
    timings = {k: doc[k] for k in NOT_DIGESTED if k in doc}
    if timings:  # the same object with the timings after the rest ({"a":1} + {"t":2} → {"a":1,"t":2})
        text = text[:-1] + ("," if len(text) > 2 else "") + json.dumps(timings, separators=(",", ":"))[1:]
    ts = doc.get("timeseries") or {}
    return {"ok": True, "packed": isal_zlib.compress(text.encode(), PACK_LEVEL), "digest": digest,
            "outcome": outcome_of(doc), "wall_time_s": doc.get("wall_time_s"),
            "replay": {"timeseries": {"t_s": ts.get("t_s") or [], "areas": ts.get("areas") or {}}},
            "json_bytes": len(text)}


# The result's recorded series: the recorder gives them as lists of Python floats already (and a
# missing value as None), so they need no copying into JSON-able form; the rest is small.
RECORDED = ("timeseries", "trajectory")


def jsonable_result(result: dict) -> dict:
    """:func:`canonical` of a trial result, but for its recorded series, taken as they are (a NaN
    among them is caught when the JSON is written: :func:`canonical_json`)."""
    return {str(k): (v if k in RECORDED else canonical(v)) for k, v in result.items()}


def canonical_json(obj: Any) -> str:
    """The compact JSON of ``canonical(obj)`` (NaN as null), without copying what is JSON-able
    already: only a value JSON cannot write (NaN, a numpy value) sends the whole through
    :func:`canonical` first."""
    try:
        return json.dumps(obj, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError):
        return json.dumps(canonical(obj), separators=(",", ":"), allow_nan=False)


def _run(inputs: dict, trial_fn: TrialFn | None, live_tag: tuple[str, int] | None, record_dt_s: float) -> dict:
    try:
        fn = trial_fn or closed_loop_trial()
        args = trial_inputs(inputs)
        if live_tag is not None and _live_queue is not None and fn is closed_loop_trial():  # it streams
            sink = FrameSender(_live_queue, *live_tag)
            sink.started()
            result = fn(args, record_dt_s=record_dt_s, frame_sink=sink)
        else:
            result = fn(args, record_dt_s=record_dt_s)
        return {"ok": True, "result": result}
    except Exception as exc:  # noqa: BLE001 — one trial's failure must not end the run
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}",
                "traceback": traceback.format_exc(limit=8)}


def warm_up(trial_fn: TrialFn | None = None) -> str:
    """Import the trial function's module in a worker (and what the closed-loop trial imports
    lazily: MuJoCo, the body, the brain modules; and build its result's validator), so the first
    trial of a run does not pay for it."""
    fn = trial_fn or closed_loop_trial()
    importlib.import_module(fn.__module__)
    if trial_fn is None:
        for name in WARM_MODULES:
            importlib.import_module(name)
        from fri_app.brain.contracts import warm_validators

        warm_validators()
    return str(os.getpid())


def outcome_of(result: dict) -> dict:
    """The small per-trial summary stored beside the full result (status pages, CSV)."""
    outcome = dict(result.get("outcome") or {})
    return {
        "success": outcome.get("success"),
        "failure": outcome.get("failure"),
        "lifted_mm": outcome.get("lifted_mm"),
        "corrections": len(outcome.get("corrections") or []),
        **_visual_adjustments(outcome),
        "class": result.get("class"),
        "class_confidence": _confidence(result),
        "identity": result.get("identity"),
        "truth_class": _truth_class(result),
        "duration_sim_s": result.get("duration_sim_s"),
        "activations": result.get("activations") or {},
        "module_activations": result.get("module_activations") or {},
    }


def _visual_adjustments(outcome: dict) -> dict:
    """A visually perturbed trial's on-line adjustments (visual updates that moved the grasp);
    nothing for a trial without a visual perturbation, so its summary is as it always was."""
    if "visual_updates" not in outcome:
        return {}
    return {"visual_adjustments": sum(1 for u in outcome["visual_updates"] or [] if u.get("adjusted"))}


def _confidence(result: dict):
    """V4's confidence in the class it chose (``class_confidence`` may be one number or the
    per-class confidences); None when no class was chosen."""
    conf = result.get("class_confidence")
    if isinstance(conf, dict):
        conf = conf.get(result.get("class")) if result.get("class") is not None else None
    try:
        return None if conf is None else float(conf)
    except (TypeError, ValueError):
        return None


def _truth_class(result: dict):
    truth = result.get("truth") or {}
    if isinstance(truth, dict):
        for key in ("class", "kind", "shape"):
            if truth.get(key) is not None:
                return truth[key]
    return None
