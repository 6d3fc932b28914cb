"""PFC (dorsolateral prefrontal cortex): the task, given by the protocol (book §4.3.3, §6.2.3).

The prefrontal cortex "organizes action plans according to the context, and sets goals and
tasks". It turns the protocol's task into a *goal*: what kind of opposition the hand must make,
whether finger placement needs a detailed analysis of the object's shape, and what to do once the
object is held ("stably lift"). Downstream areas read the goal's demands, never the task's name.
"""
from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from fri_app.brain.modules.base import ActivationRecord, Module
from fri_app.brain.populations import activity, log_gaussian, log_spaced, sigmoid
from fri_app.common.errors import UserError

# The task vocabulary of the protocols: each task is a set of demands. "view" holds no grasp goal:
# the robot only looks: AIP's visuomotor units build no candidate (§7.3.1). A goal without
# ``grip`` grips (``grip`` False: touch only).
TASKS: Mapping[str, Mapping[str, Any] | None] = {
    # Precision grip: pad opposition of thumb against fingers, contact points chosen from the
    # object's shape (SOS/AOS), fingertips only, then stably lift.
    "precision": {"opposition": "pad", "shape_detail": True, "palm_contact": False, "lift_mm": 60.0, "hold_s": 0.3},
    # Power grip: the whole hand around the object's centre, palm contact (§6.2.3), then lift.
    "power": {"opposition": "palm", "shape_detail": False, "palm_contact": True, "lift_mm": 60.0, "hold_s": 0.3},
    # Reach and touch: the hand goes to the object and touches it with the palm side, no grip, no
    # lift (the transport component alone; Culham et al. 2003's reach, Cavina-Pratesi et al.
    # 2010's touch). Its demand differs from a power grasp's in the grip: none.
    "touch": {"opposition": "palm", "shape_detail": False, "palm_contact": True, "grip": False,
              "lift_mm": None, "hold_s": 0.3},
    "view": None,
}

# Task-set units hold the goal in working memory: one unit per opposition, one for a shape
# analysis, one for palm contact, lift-height and hold-time units tuned on a log scale; one unit
# holds fixation (always: the robot looks at the object in every task).
OPPOSITIONS = ("pad", "palm")
LIFT_PREF_MM = log_spaced(20.0, 160.0, 4)
HOLD_PREF_S = log_spaced(0.1, 1.0, 3)
# Control units answer to how uncertain the object is (1 − recognition confidence, LOC → PFC):
# each fires above its own threshold, so more uncertainty recruits more control (Miller & Cohen).
CONTROL_CENTRES = np.linspace(0.1, 0.9, 8)
CONTROL_SLOPE = 10.0
PRIOR_UNCERTAINTY = 0.5  # before the object is recognised


def goal_for_task(task: str) -> dict[str, Any] | None:
    """The goal (a dict of demands) for a protocol task; ``None`` for looking only."""
    if task not in TASKS:
        raise UserError(f"unknown task {task!r} (allowed: {', '.join(TASKS)})")
    goal = TASKS[task]
    return None if goal is None else dict(goal)


def task_set_rates(goal: Mapping[str, Any] | None) -> np.ndarray:
    """The task-set units' rates for a goal's demands (all silent but fixation without a goal)."""
    fixation = [1.0]
    if goal is None:
        return np.array(fixation + [0.0] * (len(OPPOSITIONS) + 2 + LIFT_PREF_MM.size + HOLD_PREF_S.size))
    opp = [1.0 if goal.get("opposition") == o else 0.0 for o in OPPOSITIONS]
    flags = [float(bool(goal.get("shape_detail"))), float(bool(goal.get("palm_contact")))]
    lift = log_gaussian(float(goal.get("lift_mm") or 1e-6), LIFT_PREF_MM, 0.5)
    hold = log_gaussian(float(goal.get("hold_s") or 1e-6), HOLD_PREF_S, 0.5)
    return np.concatenate([fixation, opp, flags, lift, hold])


def uncertainty(identity_confidence: float | None, class_confidence: Mapping[str, Any] | None) -> float:
    """How uncertain the object is: the mean of 1 − LOC's identity confidence and 1 − V4's best
    class membership, over those known; the prior before recognition."""
    parts = []
    if identity_confidence is not None:
        parts.append(1.0 - float(identity_confidence))
    known = [float(v) for v in (class_confidence or {}).values() if v is not None]
    if known:
        parts.append(1.0 - max(known))
    return float(np.clip(np.mean(parts), 0.0, 1.0)) if parts else PRIOR_UNCERTAINTY


class PFC(Module):
    """Holds the task as a goal (task-set units) and exerts control under uncertainty (control
    units); its activation is the units' mean rate."""

    name = "pfc"
    area = "PFC"
    inputs = ("task", "identity_confidence", "class_confidence")
    outputs = ("goal", "looking")

    def work(self, *, task: str, identity_confidence: float | None = None,
             class_confidence: Mapping[str, Any] | None = None,
             t_s: float | None = None) -> tuple[dict[str, Any], ActivationRecord]:
        goal = goal_for_task(task)
        outputs: dict[str, Any] = {"looking": True}
        if goal is not None:
            outputs["goal"] = goal
        u = uncertainty(identity_confidence, class_confidence)
        held = task_set_rates(goal)
        control = sigmoid(u, CONTROL_CENTRES, CONTROL_SLOPE)
        act = activity(np.concatenate([held, control]), afferent=float(np.mean(held)))
        return outputs, self.respond(act, t_s=t_s, uncertainty=round(u, 4),
                                     task_set=round(float(np.mean(held)), 4), control=round(float(np.mean(control)), 4))
