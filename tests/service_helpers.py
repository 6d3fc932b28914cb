"""Helpers for the service tests: a tiny, real, deterministic stand-in for the trial function, and
a launcher that runs the real ``fri serve`` with it.

The tiny trial is *only* for testing the store, the executor and the server (they must not depend
on what a trial computes); the service runs ``fri_app.brain.trial.run_trial`` by default. Its
result is built as a ``fri_app.brain.contracts.TrialResult``; the service validates every result a
worker sends back, so a stand-in that drifted from the contract fails every run it is in
(tests/brain/test_contracts.py checks it directly). It is
called as every trial function is, ``fn(TrialInputs, record_dt_s=…)``, and is injected, never
chosen by the environment: ``RunService(trial_fn=tiny_trial)``, ``create_app(settings,
trial_fn=…)``, or for a process ``python -m tests.service_helpers [--sleep S] serve|run ARGS``
(the real ``fri serve`` or ``fri run`` code with this trial function).
"""
from __future__ import annotations

import argparse
import functools
import os
import sys
import time
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the worker needs only the dicts; the service checks every result it gets back
    from fri_app.brain.contracts import Candidate, Plan, TrialResult

AREAS = ("V1_L", "CIP_L", "AIP_L", "PMv_L", "CB_R")


def tiny_trial(inputs, record_dt_s: float = 0.05, sleep_s: float = 0.0) -> TrialResult:
    t0, cpu0 = time.perf_counter(), time.process_time()
    time.sleep(sleep_s)
    rng = np.random.default_rng(int(inputs.seed))
    dims = [float(x) for x in inputs.object.split(":", 1)[1].split("x")]
    t_s = np.round(np.arange(0.0, 2.0, record_dt_s), 3)
    work = np.exp(-((t_s - 0.8) ** 2) / 0.1)  # one bump of work per trial
    areas = {a: np.clip(work * (0.3 + 0.002 * dims[i % len(dims)]) + 0.05 * rng.random(t_s.size), 0, 1)
             for i, a in enumerate(AREAS)}
    success = bool(rng.random() < 0.9)
    confidence = float(rng.random())
    distance_mm = inputs.distance_mm + float(rng.normal(0, 5))
    none_of_see = dict.fromkeys(("slant_outliers", "size_mm", "sos", "aos", "seen", "reason", "class_rule",
                                 "identity_confidence", "knowledge", "nearness", "vergence_rad", "slant_best_deg",
                                 "object_estimate", "corners_matched"))
    result: TrialResult = {
        **none_of_see,
        "class": "box", "class_confidence": {"box": confidence}, "identity": None,
        "distance_mm": distance_mm, "slant_deg": {"13": inputs.slant_deg},
        "truth": {"kind": "box", "size_mm": dims, "distance_mm": inputs.distance_mm,
                  "slant_deg": inputs.slant_deg, "view_deg": inputs.view_deg, "pose": [700.0, 0.0, 0.0]},
        "visual_activations": {},
        "plan": _tiny_plan(inputs.task, dims),
        "outcome": {"success": success, "lifted_mm": 50.0 if success else 0.0, "corrections": [],
                    "failure": None if success else "missed"},
        "duration_sim_s": float(t_s[-1]),
        "activations": {a: {"peak": float(v.max()), "mean": float(v.mean())} for a, v in areas.items()},
        "module_activations": {},
        "timeseries": {"t_s": t_s.tolist(), "areas": {a: v.tolist() for a, v in areas.items()}, "modules": {},
                       "robot": {"hand_mm": [], "extensions_mm": {}, "object_lift_mm": []}},
        "events": [{"t_s": 0.5, "event": "vision_done"}, {"t_s": 1.9, "event": "done"}],
        "trajectory": {"t_s": [], "geoms": {}},  # no body: nothing for the 3-D replay
        "connectome": inputs.connectome or "default", "lesion": inputs.lesion,
        "recruitment": {}, "memory": None,
        "wall_time_s": time.perf_counter() - t0, "cpu_time_s": time.process_time() - cpu0,
    }
    return result


def _tiny_plan(task: str, dims: list[float]) -> Plan | None:
    """A grasp straight from the side for the grasping tasks; none for looking."""
    if task == "view":
        return None
    grip = "palm" if task == "power" else "pad"
    chosen: Candidate = {"grip": grip, "approach": "side", "approach_dir": [1.0, 0.0, 0.0],
                         "opposition_dir": [0.0, 1.0, 0.0], "grasp_point_mm": [700.0, 0.0, 60.0],
                         "width_mm": dims[0], "spread_rad": 0.0, "scores": {}, "total": 1.0}
    return {"grip": "power" if task == "power" else "precision", "approach": "side", "spread_rad": 0.0,
            "dominance": None, "chosen": chosen, "chosen_index": 0, "candidates": 1, "criteria": [], "style": {},
            "size_repaired": False, "fallback": None, "shape_detail": task == "precision",
            "estimate": {"kind": "box", "position_mm": [700.0, 0.0, 60.0], "yaw_deg": 0.0, "size_mm": dims},
            "work": 1.0}


def slow_tiny_trial(sleep_s: float):
    """The tiny trial taking at least ``sleep_s`` of wall time (tests that need trials in flight)."""
    return functools.partial(tiny_trial, sleep_s=float(sleep_s))


def tiny_protocol(name: str = "quick", **changes) -> dict:
    """A shipped protocol on 4 mm scans (a faster GLM, for tests that post it), one robot rather
    than virtual subjects unless ``changes`` asks for them (the store, executor and server tests
    need few trials)."""
    from fri_app.service import protocol

    p = protocol.load(name)
    p.pop("subjects", None)
    for key in ("hemodynamics", "noise"):  # re-filled with the defaults of a protocol without subjects
        p["design"].pop(key, None)
    p["design"]["voxel_mm"] = 4
    p.update(changes)
    return p


def crashing_trial(inputs, record_dt_s: float = 0.05) -> dict:
    """Like tiny_trial, but the worker process dies outright (as on a segfault) for power grips."""
    if inputs.task == "power":
        os._exit(11)
    return tiny_trial(inputs, record_dt_s)


def raising_trial(inputs, record_dt_s: float = 0.05) -> dict:
    raise RuntimeError("this trial function always fails")


def main(argv: list[str]) -> int:
    """``fri serve`` or ``fri run`` with the tiny trial (``--sleep S``: each trial takes at least S s)."""
    from fri_app.cli.main import main as fri

    own = argparse.ArgumentParser(add_help=False)
    own.add_argument("--sleep", type=float, default=0.0)
    mine, rest = own.parse_known_args(argv)
    return fri(rest, trial_fn=slow_tiny_trial(mine.sleep))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))


def analysis_dies_for_seed_1(store, run_id: str) -> None:
    """An analysis (``create_app(analysis_fn=…)``) whose process dies on a run of seed 1 — as the
    OOM killer or a native crash would end it — and analyses any other run for real."""
    if store.get_run(run_id)["seed"] == 1:
        os._exit(3)
    from fri_app.service.analysis import Analyses

    Analyses(store).analyse_and_store(run_id)


def analysis_out_of_memory_for_seed_2(store, run_id: str) -> None:
    """An analysis that asks for more memory than the machine has on a run of seed 2 (a real
    MemoryError from numpy), and analyses any other run for real."""
    if store.get_run(run_id)["seed"] == 2:
        np.ones(2**62, dtype=np.uint8)
    from fri_app.service.analysis import Analyses

    Analyses(store).analyse_and_store(run_id)
