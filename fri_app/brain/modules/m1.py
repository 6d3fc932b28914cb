"""M1 (primary motor cortex): executes PMv's program through the body's motor primitives.

M1 is the only module that commands ``sim.motor`` during the reach and grasp. Each step of PMv's
program becomes one primitive call (open, spread, move to the via-posture, straight approach,
close until contact, close firmly, lift, hold). Its activity is a population of units tuned
to the movement it produces, read from proprioception between two readings:

- each unit has a preferred direction in joint-velocity space (the 7 arm joints and the 3 fingers'
  flexion) and fires as ``d · (1 + k · cos θ)``, θ the angle between the movement and its
  preferred direction — the cosine tuning Georgopoulos, Kalaska, Caminiti & Massey (1982,
  J Neurosci 2:1527-1537) found in 75 % of directionally tuned motor-cortex cells,
  ``D = b0 + c1 cos(θ − θ0)``; tuning in joint space rather than hand space follows Mussa-Ivaldi
  (1988, Neurosci Lett 91:106-111), who showed that units coding muscle/joint state give the same
  single-cell and population tuning;
- ``d`` is the movement's drive (the joints' and fingers' speed on a saturating scale) and ``k``
  the depth of the tuning, 1 until a unit would exceed its maximum rate (then ``(1 − d)/d``);
- preferred directions come in opposite pairs, so the population's mean rate — its level — is the
  drive, whatever the direction, and the population vector (Σ rate · preferred direction) points
  along the movement.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from fri_app.brain.modules.base import ActivationRecord, Module
from fri_app.brain.populations import activity

ARM_SPEED_SCALE_RAD_S = 0.8  # joint speed (norm over the 7 joints) at which the arm term is 1 − e^(−1)
FINGER_SPEED_SCALE_RAD_S = 1.5
# Flexion of the open hand for a wanted thumb–finger opening (mm): the body opens to −0.55 rad
# (about 160 mm); a narrower preshape keeps the fingers closer to the object (§6.2.4.1).
OPEN_FLEX_RAD = -0.55
GUARD_MM = 40.0  # the last part of a straight approach is made in steps, feeling for touch
GUARD_STEP_MM = 20.0
N_BASES = 3             # 60 units: three random orthonormal bases of the 10-D velocity space, ±
PREFERRED_SEED = 1982   # the preferred directions are fixed: one M1, whichever trial


def preferred_directions(bases: int = N_BASES, dims: int = 10) -> np.ndarray:
    """Unit vectors spread evenly over the directions of joint velocity, each with its opposite:
    ``bases`` random orthonormal bases, so that Σ p pᵀ is isotropic and the population vector
    points exactly along the movement."""
    rng = np.random.default_rng(PREFERRED_SEED)
    half = np.concatenate([np.linalg.qr(rng.standard_normal((dims, dims)))[0].T for _ in range(bases)])
    return np.concatenate([half, -half])


PREFERRED = preferred_directions()


def velocity(q_prev: Sequence[float], q_now: Sequence[float], f_prev: Sequence[float],
             f_now: Sequence[float], dt_s: float) -> np.ndarray:
    """The movement as one vector: joint and finger speeds, each on the drive's scale."""
    v = np.zeros(PREFERRED.shape[1])
    if dt_s <= 0:
        return v
    arm = np.subtract(q_now, q_prev)[:7] / dt_s / ARM_SPEED_SCALE_RAD_S
    fingers = 0.5 * np.subtract(f_now, f_prev)[:3] / dt_s / FINGER_SPEED_SCALE_RAD_S
    v[:arm.size] = arm
    v[7:7 + fingers.size] = fingers
    return v


def tuned_rates(drive: float, v: np.ndarray) -> np.ndarray:
    """The units' rates for a movement of drive ``drive`` along ``v`` (module docstring)."""
    speed = float(np.linalg.norm(v))
    if drive <= 0.0 or speed == 0.0:
        return np.zeros(PREFERRED.shape[0])
    cos = PREFERRED @ (v / speed)
    depth = min(1.0, (1.0 - drive) / drive)
    return drive * (1.0 + depth * cos)


def motor_drive(q_prev: Sequence[float], q_now: Sequence[float], f_prev: Sequence[float],
                f_now: Sequence[float], dt_s: float) -> float:
    """Drive in [0, 1) from joint and finger speeds over one reading interval."""
    if dt_s <= 0:
        return 0.0
    arm = float(np.linalg.norm(np.subtract(q_now, q_prev))) / dt_s
    fingers = float(np.linalg.norm(np.subtract(f_now, f_prev))) / dt_s
    return 1.0 - math.exp(-(arm / ARM_SPEED_SCALE_RAD_S + 0.5 * fingers / FINGER_SPEED_SCALE_RAD_S))


class M1(Module):
    name = "m1"
    area = "M1"
    inputs = ("program",)
    outputs = ("reports",)

    def __init__(self, hemisphere: str | None = None) -> None:
        super().__init__(hemisphere)
        self._last: tuple[float, list[float], list[float]] | None = None

    def execute(self, motor: Any, steps: Sequence[Mapping[str, Any]], feel: Any = None,
                where: Any = None) -> list[dict[str, Any]]:
        """Run program steps through the primitives; returns one report per step.

        ``feel`` (optional, ``() -> bool``): whether SI reports touch now. With it, the last
        ``GUARD_MM`` of a straight approach go in short steps and stop at the first touch — the
        object is nearer than estimated (M1's online use of touch, §4.3.4). ``where`` (``() -> mm``):
        the hand's position from proprioception, for moves relative to where the hand is."""
        return [self._step(motor, step, feel, where) for step in steps]

    def _step(self, motor: Any, step: Mapping[str, Any], feel: Any, where: Any) -> dict[str, Any]:
        op = step["op"]
        if op == "open":
            return {"op": op, **motor.open_hand(float(step.get("flex_rad", OPEN_FLEX_RAD)))}
        if op == "spread":
            return {"op": op, **motor.set_spread(float(step["theta_rad"]))}
        if op == "move":
            return {"op": op, **motor.move_hand_to(list(step["palm_mm"]), np.asarray(step["rotation"]),
                                                   speed_mm_s=float(step["speed_mm_s"]))}
        if op == "retreat":
            return {"op": op, **self._retreat(motor, step, where)}
        if op == "readvance":
            # the palm re-approaches with the fingers still round the object, until it feels it
            return {"op": op, **self._readvance(motor, step, where)}
        if op == "approach":
            return {"op": op, **self._approach(motor, step, feel)}
        if op == "close":
            kw = {"wrap": True} if step.get("wrap") else {}
            return {"op": op, "fingers": motor.close_fingers(force_threshold_n=float(step["force_threshold_n"]), **kw)}
        if op == "grip":
            return {"op": op, "fingers": motor.grip(torque_nm=float(step["torque_nm"]))}
        if op == "lift":
            return {"op": op, **motor.lift(float(step["mm"]))}
        if op == "hold":
            return {"op": op, **motor.hold(float(step["s"]))}
        raise ValueError(f"M1: unknown program step {op!r}")

    def _retreat(self, motor: Any, step: Mapping[str, Any], where: Any) -> dict[str, Any]:
        if where is None:
            raise ValueError("M1: a retreat needs the hand's position (where)")
        rot = np.asarray(step["rotation"], dtype=float)
        back = np.asarray(where(), dtype=float) - rot[:, 2] * float(step["mm"])
        return motor.approach(list(back), rot, speed_mm_s=float(step["speed_mm_s"]))

    def _readvance(self, motor: Any, step: Mapping[str, Any], where: Any) -> dict[str, Any]:
        if where is None:
            raise ValueError("M1: a re-advance needs the hand's position (where)")
        rot = np.asarray(step["rotation"], dtype=float)
        here = np.asarray(where(), dtype=float)
        target = here + rot[:, 2] * float(step["advance_mm"])
        return motor.approach(list(target), rot, speed_mm_s=float(step["speed_mm_s"]), stop_on_palm_contact=True)

    def _approach(self, motor: Any, step: Mapping[str, Any], feel: Any) -> dict[str, Any]:
        target = np.asarray(step["palm_mm"], dtype=float)
        rot = np.asarray(step["rotation"], dtype=float)
        speed = float(step["speed_mm_s"])
        if step.get("stop_on_palm_contact"):
            # Power grip: on to the object, the last part slowly, until the palm array feels it.
            approach = rot[:, 2]
            slow_from = float(step.get("slow_from_mm", GUARD_MM))
            motor.approach(list(target - approach * slow_from), rot, speed_mm_s=speed)
            slow = float(step.get("slow_mm_s", speed))
            report = motor.approach(list(target), rot, speed_mm_s=slow, stop_on_palm_contact=True,
                                    palm_threshold_n=float(step.get("palm_threshold_n", 0.5)))
            press = float(step.get("press_mm", 0.0))
            if report.get("palm_contact") and press > 0 and "position_mm" in report:
                # press the palm on: the hand stays firm against the object while the fingers wrap
                here = np.asarray(report["position_mm"], dtype=float)
                motor.approach(list(here + approach * press), rot, speed_mm_s=slow)
            return {**report, "stopped_by_touch": bool(report.get("palm_contact"))}
        if feel is None:
            return motor.approach(list(target), rot, speed_mm_s=speed)
        approach = rot[:, 2]
        report = motor.approach(list(target - approach * GUARD_MM), rot, speed_mm_s=speed)
        if feel():
            return {**report, "stopped_by_touch": True, "guard_left_mm": GUARD_MM}
        n = int(GUARD_MM // GUARD_STEP_MM)
        for k in range(1, n + 1):
            report = motor.approach(list(target - approach * (GUARD_MM - k * GUARD_STEP_MM)), rot, speed_mm_s=speed)
            if feel():
                return {**report, "stopped_by_touch": True, "guard_left_mm": GUARD_MM - k * GUARD_STEP_MM}
        return {**report, "stopped_by_touch": False}

    def observe(self, proprioception: Mapping[str, Any], t_s: float) -> ActivationRecord:
        """The drive M1 produced since the last reading (from the movement itself)."""
        q = list(proprioception["joint_angles_rad"])
        f = list(proprioception.get("finger_flexion_rad", {}).values())
        drive, v = 0.0, np.zeros(PREFERRED.shape[1])
        if self._last is not None:
            t0, q0, f0 = self._last
            drive = motor_drive(q0, q, f0, f, t_s - t0)
            v = velocity(q0, q, f0, f, t_s - t0)
        self._last = (t_s, q, f)
        return self.respond(activity(tuned_rates(drive, v)), t_s=t_s, drive=round(drive, 4))
