"""LOC — lateral occipital complex: object identity on top of the shape class (§5.2.3, §4.3.3.2).

A knowledge base of known objects (class, size, weight, friction, compliance, previous grasps and
their outcome) is matched against V4's class and CIP's estimated size. Recognition confidence is
the class confidence times a size likeness; below the threshold the object is *unknown* — stated
plainly, so AIP plans conservatively (§6.2.2.3).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

from fri_app.brain.modules.base import Module
from fri_app.brain.populations import Activity, activity

KNOWLEDGE_BASE = Path(__file__).with_name("data") / "loc_knowledge.json"
RECOGNITION_THRESHOLD = 0.6
SIZE_TOLERANCE = 0.15  # relative size error at which likeness falls to e^-1/2


def load_knowledge(path: Path | str = KNOWLEDGE_BASE) -> list[dict[str, Any]]:
    return json.loads(Path(path).read_text())["objects"]


def size_likeness(estimated: Sequence[float], known: Sequence[float], tolerance: float = SIZE_TOLERANCE) -> float:
    """Gaussian likeness of two sizes compared as sorted dimensions (the view may swap w and d)."""
    est = sorted(float(v) for v in estimated)
    ref = sorted(float(v) for v in known)
    if len(est) != len(ref) or not all(math.isfinite(v) and v > 0 for v in est):
        return 0.0
    z2 = sum(((e - r) / (tolerance * r)) ** 2 for e, r in zip(est, ref)) / len(ref)
    return math.exp(-0.5 * z2)


def recognise(shape_class: str | None, class_confidence: Mapping[str, float | None], size_mm,
              knowledge: list[dict[str, Any]], threshold: float = RECOGNITION_THRESHOLD) -> dict[str, Any]:
    """Best known object for this class and size, with confidence; None below the threshold."""
    scores = []
    if shape_class is None or size_mm is None:
        return {"identity": None, "confidence": 0.0, "knowledge": None, "compared": 0, "scores": []}
    for obj in knowledge:
        p_class = class_confidence.get(obj["kind"]) or 0.0
        if obj["kind"] != shape_class:
            p_class *= 0.5  # the class stage disagrees
        dims = obj["size_mm"]
        if obj["kind"] == "sphere":
            dims = [dims[0]] * 3
        elif obj["kind"] == "cylinder":
            dims = [dims[0], dims[0], dims[1]]
        scores.append((p_class * size_likeness(size_mm, dims), obj))
    scores.sort(key=lambda s: -s[0])
    best_score, best = scores[0] if scores else (0.0, None)
    listing = [{"name": o["name"], "score": round(s, 4)} for s, o in scores[:5]]
    if best is None or best_score < threshold:
        return {"identity": None, "confidence": best_score, "knowledge": None, "compared": len(scores),
                "scores": listing}
    return {"identity": best["name"], "confidence": best_score, "knowledge": dict(best), "compared": len(scores),
            "scores": listing}


# LO answers to the ipsilateral hemifield at 36 % of its response to the contralateral one
# (Hemond, Kanwisher & Op de Beeck 2007, PLoS ONE 2:e574; J Vis abstract: "a response to ipsilateral
# stimuli that was 45% and 36% the magnitude of the response to contralateral stimuli in OFA and LO").
IPSILATERAL_SHARE = 0.36


def field_confidence(own: Mapping[str, float | None], other: Mapping[str, float | None],
                     ipsilateral: float = IPSILATERAL_SHARE) -> dict[str, float]:
    """A hemisphere's class evidence: its own V4's, plus the other hemisphere's at the ipsilateral
    share, normalised."""
    keys = set(own) | set(other)
    return {k: (float(own.get(k) or 0.0) + ipsilateral * float(other.get(k) or 0.0)) / (1.0 + ipsilateral)
            for k in keys}


def loc_units(scores: Sequence[Mapping[str, Any]], knowledge: Sequence[Mapping[str, Any]]) -> Activity:
    """One unit per stored object, at its match score (0 for objects outside the best matches)."""
    by_name = {entry["name"]: float(entry["score"]) for entry in scores or []}
    return activity([by_name.get(obj.get("name"), 0.0) for obj in knowledge] or [0.0])


class LOC(Module):
    """Object identity and recalled knowledge from V4's class and CIP's size.

    inputs: ``shape_class``, ``class_confidence`` (V4), ``size_mm`` (CIP, or None);
    ``field_confidence``: this hemisphere's class evidence (its own V4's and, at
    :data:`IPSILATERAL_SHARE`, the other's; None: ``class_confidence``).
    outputs: ``identity`` (name or None = unknown), ``identity_confidence``, ``knowledge``
    (mass_kg, friction, compliance, grasps: [{grip, success}]) or None — from the whole outline's
    class, both hemispheres pooled.
    The level is the mean rate of this hemisphere's units: one per known object, firing at how well
    the class evidence this hemisphere has and the size match it (IT's object-selective units;
    unmatched objects stay silent).
    """

    name = "loc"
    area = "LOC"
    inputs = ("shape_class", "class_confidence", "size_mm")
    outputs = ("identity", "identity_confidence", "knowledge")

    def __init__(self, hemisphere: str | None = None, knowledge: list[dict[str, Any]] | None = None) -> None:
        super().__init__(hemisphere)
        self.knowledge = knowledge if knowledge is not None else load_knowledge()

    def work(self, *, shape_class, class_confidence, size_mm, field_confidence=None, **_: Any):
        res = recognise(shape_class, class_confidence or {}, size_mm, self.knowledge)
        own = res if field_confidence is None else recognise(shape_class, field_confidence, size_mm, self.knowledge)
        rec = self.respond(loc_units(own["scores"], self.knowledge), compared=res["compared"],
                           match=own["confidence"], identity=res["identity"])
        return {"identity": res["identity"], "identity_confidence": res["confidence"],
                "knowledge": res["knowledge"], "candidates": res["scores"]}, rec
