"""V4 — shape class from the contour's curvedness (§5.2.3, §5.4.2).

The curvedness classifier (5.13)/(5.14) is the one the book keeps; the chain-code classifier (5.12)
with a probabilistic neural network is kept as the baseline the book rejected (it recognises known
views but generalises badly and is over-confident). "Not classified" is a first-class answer.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from fri_app.brain.modules.base import Module
from fri_app.brain.populations import Activity, activity, gaussian

CLASSES = ("box", "cylinder", "sphere")
CONFIDENCE = 0.70  # a class needs p ≥ 70 % (§5.4.2)
DATA_DIR = Path(__file__).with_name("data")
CURVEDNESS_TABLE = DATA_DIR / "v4_curvedness.json"


# --- curvedness classifier (5.13)–(5.14) -----------------------------------------------------

@dataclass(frozen=True)
class CurvednessClassifier:
    """Per-class mean μ_K and standard deviation σ_K of the curved fraction of the contour."""

    mu: Mapping[str, float]
    sigma: Mapping[str, float]
    n_train: Mapping[str, int] | None = None

    @classmethod
    def train(cls, samples: Sequence[tuple[str, float]]) -> "CurvednessClassifier":
        mu, sigma, n = {}, {}, {}
        for k in CLASSES:
            vals = np.array([c for kind, c in samples if kind == k], float)
            if vals.size == 0:
                raise ValueError(f"no training samples for class {k!r}")
            mu[k] = float(vals.mean())
            sigma[k] = float(max(vals.std(ddof=1) if vals.size > 1 else 0.0, 0.01))
            n[k] = int(vals.size)
        return cls(mu, sigma, n)

    def percentages(self, curvedness: float) -> dict[str, float]:
        """p_iK = m_iK / Σ m_iK with m_iK = σ_K / |c_i − μ_K| (5.13)–(5.14)."""
        m = {}
        for k in CLASSES:
            gap = abs(curvedness - self.mu[k])
            if gap < 1e-9:
                return {kk: (1.0 if kk == k else 0.0) for kk in CLASSES}
            m[k] = self.sigma[k] / gap
        total = sum(m.values())
        return {k: m[k] / total for k in CLASSES}

    def classify(self, curvedness: float) -> tuple[str | None, dict[str, float], str]:
        return decide(self.percentages(curvedness))

    def to_dict(self) -> dict[str, Any]:
        return {"mu": dict(self.mu), "sigma": dict(self.sigma), "n_train": dict(self.n_train or {})}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "CurvednessClassifier":
        return cls(dict(d["mu"]), dict(d["sigma"]), dict(d.get("n_train") or {}))

    @classmethod
    def load(cls, path: Path = CURVEDNESS_TABLE) -> "CurvednessClassifier":
        return cls.from_dict(json.loads(Path(path).read_text())["classifier"])


def decide(p: Mapping[str, float], threshold: float = CONFIDENCE) -> tuple[str | None, dict[str, float], str]:
    """The 70 % rule and the box/cylinder fallback (§5.4.2). Returns (class or None, p, rule)."""
    best = max(CLASSES, key=lambda k: p[k])
    if p[best] >= threshold:
        return best, dict(p), "confident"
    if p["box"] + p["cylinder"] > threshold:
        return "cylinder", dict(p), "box-cylinder fallback"
    return None, dict(p), "not classified"


# --- chain code baseline (5.12) --------------------------------------------------------------

def chain_code(contour_xy: np.ndarray, start_index: int, n_points: int = 24) -> np.ndarray:
    """c_i = atan((y_i − y_{i−1}) / (x_i − x_{i−1})) / (π/2) over points evenly spaced from P (5.12)."""
    pts = np.asarray(contour_xy, float)
    pts = np.roll(pts, -start_index, axis=0)
    seg = np.linalg.norm(np.diff(np.vstack([pts, pts[:1]]), axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = s[-1]
    closed = np.vstack([pts, pts[:1]])
    t = np.linspace(0.0, total, n_points + 1)
    x = np.interp(t, s, closed[:, 0])
    y = np.interp(t, s, closed[:, 1])
    dx, dy = np.diff(x), np.diff(y)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = np.where(np.abs(dx) < 1e-12, np.sign(dy) * (math.pi / 2), np.arctan(dy / np.where(dx == 0, 1, dx)))
    return c / (math.pi / 2)  # normalised to [−1, 1]


@dataclass
class ChainCodePNN:
    """Probabilistic neural network (Parzen kernels) on chain codes — the rejected baseline."""

    codes: np.ndarray
    labels: list[str]
    spread: float = 0.3

    def percentages(self, code: np.ndarray) -> dict[str, float]:
        d2 = np.sum((self.codes - np.asarray(code)[None, :]) ** 2, axis=1)
        k = np.exp(-(d2 - d2.min()) / (2.0 * self.spread**2))
        scores = {c: float(np.mean(k[[label == c for label in self.labels]])) if c in self.labels else 0.0
                  for c in CLASSES}
        total = sum(scores.values()) or 1.0
        return {c: v / total for c, v in scores.items()}

    def classify(self, code: np.ndarray) -> tuple[str | None, dict[str, float], str]:
        p = self.percentages(code)
        best = max(CLASSES, key=lambda k: p[k])
        return best, p, "winner-take-all"


# --- the module ------------------------------------------------------------------------------

CURVEDNESS_PREF = np.linspace(0.0, 1.0, 8)
CURVEDNESS_SIGMA = 0.12


def v4_units(curvedness: float | None, memberships) -> Activity:
    curved = np.zeros(CURVEDNESS_PREF.size) if curvedness is None else gaussian(curvedness, CURVEDNESS_PREF,
                                                                               CURVEDNESS_SIGMA)
    classes = np.array([float(memberships.get(k) or 0.0) for k in CLASSES])
    return activity(np.concatenate([curved, classes]))


class V4(Module):
    """Shape class with a confidence per class from V1's curved fraction of the contour.

    inputs: ``curvedness`` (V1, mean of both eyes) or None when V1 saw nothing;
    ``field_curvedness``: the curved share of the outline in this hemisphere's (contralateral)
    hemifield, as V1 of this hemisphere sees it (None: the whole outline's).
    outputs: ``class`` (box | cylinder | sphere | None), ``class_confidence`` {class: p},
    ``rule`` (confident, box-cylinder fallback, not classified) — the class of the whole outline,
    the two hemispheres' evidence pooled — and ``field_class_confidence``, this hemisphere's own.
    The level is the mean rate of this hemisphere's units: curvedness-tuned units (Gaussian over the
    curved fraction of the contour in its hemifield, Pasupathy & Connor) and one class unit per
    shape class firing at its membership for that part of the outline. V4 is retinotopic: its units
    see the contralateral hemifield, as V1's do (assumption: no measurement of V4's ipsilateral
    share was read).
    """

    name = "v4"
    area = "V4"
    inputs = ("curvedness",)
    outputs = ("class", "class_confidence", "rule")

    def __init__(self, hemisphere: str | None = None, classifier: CurvednessClassifier | None = None) -> None:
        super().__init__(hemisphere)
        self.classifier = classifier or CurvednessClassifier.load()

    def work(self, *, curvedness, field_curvedness: float | None = None, **_: Any):
        if curvedness is None or not math.isfinite(curvedness):
            return ({"class": None, "class_confidence": {k: None for k in CLASSES}, "rule": "no contour",
                     "field_class_confidence": {k: None for k in CLASSES}},
                    self.respond(v4_units(None, {}), curvedness=None, evidence=0.0))
        cls, p, rule = self.classifier.classify(curvedness)
        own = curvedness if field_curvedness is None else field_curvedness
        if own is None or not math.isfinite(own):
            own_p: dict = {k: None for k in CLASSES}
            rec = self.respond(v4_units(None, {}), curvedness=None, evidence=0.0)
        else:
            _, own_p, own_rule = self.classifier.classify(float(own))
            rec = self.respond(v4_units(float(own), own_p), curvedness=float(own),
                               evidence=max(own_p.values()), rule=own_rule)
        return {"class": cls, "class_confidence": p, "rule": rule, "field_class_confidence": own_p}, rec
