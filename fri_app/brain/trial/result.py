"""The trial's result, assembled from its state and its record (docs/architecture.md "Trial",
docs/motor.md), and the files ``fri trial --out`` writes."""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from fri_app.brain.connectome import Connectome, Lesion
from fri_app.brain.trial.recorder import Recorder, summarise
from fri_app.brain.trial.state import Trial

# What the visual brain saw, as `fri see` prints it.
SEE_FIELDS = ("class", "class_confidence", "identity", "distance_mm", "slant_deg", "slant_outliers",
              "size_mm", "sos", "aos",
              # the rest of what `fri see` prints
              "seen", "reason", "class_rule", "identity_confidence", "knowledge", "nearness", "vergence_rad",
              "slant_best_deg", "object_estimate", "corners_matched")


def build_result(trial: Trial, rec: Recorder, truth: dict[str, Any], connectome: Connectome,
                 lesion: Lesion | None) -> dict[str, Any]:
    """Everything the trial produced but its wall and CPU time (``run_trial`` adds them)."""
    result: dict[str, Any] = {}
    seen = trial.seen or {}
    for key in SEE_FIELDS:
        result[key] = seen.get(key)
    result["truth"] = truth
    # The visual brain's own per-module activations, as `fri see` prints them.
    result["visual_activations"] = seen.get("activations") or {}
    if seen.get("reason") is not None or seen.get("seen") is False:
        result["cannot_see"] = seen.get("reason")
    result["plan"] = trial.plan
    result["outcome"] = dict(trial.outcome, lifted_mm=_lifted_mm(trial.sim))
    result["duration_sim_s"] = round(float(rec.t_s[-1]) if rec.t_s else 0.0, 6)
    areas = rec.areas()
    modules = rec.modules()
    result["activations"] = summarise(areas)
    result["module_activations"] = summarise(modules)
    result["timeseries"] = {"t_s": rec.t_s, "areas": areas, "modules": modules, "robot": rec.robot_series(),
                            "synaptic": rec.series}
    result["events"] = trial.events
    result["trajectory"] = {"t_s": rec.t_s, "geoms": rec.geom_series()}
    result["connectome"] = connectome.name
    result["lesion"] = lesion.name if lesion is not None else None
    result["recruitment"] = trial.recruitment
    result["memory"] = trial.memory
    return result


def _lifted_mm(sim: Any) -> float:
    """How far the object rose (mm); 0 when the physics diverged and a height means nothing."""
    try:
        lifted = round(float(sim.truth.lifted_mm()), 3)
    except Exception:  # noqa: BLE001 — a diverged physics state has no meaningful height
        return 0.0
    return lifted if math.isfinite(lifted) else 0.0


def write_out(out: Path, result: Mapping[str, Any], images: Any) -> None:
    """``timeseries.csv`` (areas, then modules), and the eyes' last images as PNGs."""
    import csv

    out.mkdir(parents=True, exist_ok=True)
    ts = result["timeseries"]
    with open(out / "timeseries.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        areas = list(ts["areas"])
        mods = list(ts["modules"])
        w.writerow(["t_s"] + areas + [f"module:{m}" for m in mods])
        for i, t in enumerate(ts["t_s"]):
            w.writerow([t] + [ts["areas"][a][i] for a in areas] + [ts["modules"][m][i] for m in mods])
    if images is not None:
        import cv2

        for side, img in zip(("left", "right"), images):
            cv2.imwrite(str(out / f"{side}.png"), cv2.cvtColor(np.asarray(img), cv2.COLOR_RGB2BGR))
