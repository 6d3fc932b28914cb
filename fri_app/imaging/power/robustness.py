"""A finding's verdict over a documented range of study sizes and noise levels, so that a
verdict does not hang on one knob: subjects 8, 16, 32 x tSNR 30, 50, 80 (the 3 T preset's 50 —
Murphy et al. 2007 — and a noisier and a cleaner scanner around it).

Each cell is one simulated study (the first N of a fixed draw of subjects, each with a fixed
standard-normal scan noise scaled to the cell's noise: common random numbers, so cells differ
only by N and noise) — ``reproduced`` is its verdict (two-sided ``p < alpha`` with ``t`` of the
finding's sign) — and the power there (:func:`~fri_app.imaging.power.curves.power_curve`). The
finding holds over the range (``robust``) when every cell's study reproduces it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fri_app.imaging.distributions import t_sf
from fri_app.imaging.power.curves import (
    DEFAULT_STUDIES,
    Finding,
    omnibus_power_curve,
    power_curve,
    simulated_t,
    simulated_t2_p,
)

ROBUSTNESS_SUBJECTS = (8, 16, 32)
ROBUSTNESS_TSNR = (30.0, 50.0, 80.0)


@dataclass
class RobustnessTable:
    """Cells: ``{"n_subjects", "tsnr", "t", "p", "reproduced", "power"}``, subjects first."""

    finding: Finding
    cells: list[dict]
    n_subjects: list[int]
    tsnr: list[float]

    @property
    def robust(self) -> bool:
        return all(c["reproduced"] for c in self.cells)

    def as_dict(self) -> dict:
        return {"finding": self.finding.name, "area": self.finding.key,
                "contrast": self.finding.contrast, "n_subjects": self.n_subjects,
                "tsnr": self.tsnr, "cells": self.cells, "robust": self.robust}

    def markdown(self) -> str:
        """The table for a report: subjects down, tSNR across, "yes (t, power)" per cell."""
        head = "| subjects | " + " | ".join(f"tSNR {t:g}" for t in self.tsnr) + " |"
        rows = [head, "|---|" + "---|" * len(self.tsnr)]
        for n in self.n_subjects:
            cells = [c for c in self.cells if c["n_subjects"] == n]
            rows.append(f"| {n} | " + " | ".join(
                f"{'yes' if c['reproduced'] else 'no'} ("
                + (f"t {c['t']:.2f}" if c["t"] is not None else f"p {c['p']:.3g}") + f", power {c['power']:.2f})"
                for c in cells) + " |")
        return "\n".join(rows)


def robustness(estimates, finding: Finding, n_subjects=ROBUSTNESS_SUBJECTS, tsnr=ROBUSTNESS_TSNR,
               k_studies: int = DEFAULT_STUDIES, seed: int = 0) -> RobustnessTable:
    """The verdict table of ``finding`` from its subjects' :class:`RoiEstimates` (module
    docstring). A tSNR t means a voxel noise sd of 100 / t %, whatever model ``estimates`` were
    made with (their variances scale with the sd²).

    Example
    -------
    >>> table = robustness(est, Finding("AIP", "precision - power"))     # doctest: +SKIP
    >>> print(table.markdown())                                          # doctest: +SKIP
    """
    ns = sorted({int(n) for n in n_subjects})
    rng = np.random.default_rng([int(seed), 0x0B57])
    if finding.contrasts:
        return _omnibus(estimates, finding, ns, tsnr, k_studies, seed, rng)
    mean0, _ = estimates.select(finding.contrast, finding.key)
    idx = rng.integers(0, mean0.size, (1, max(ns)))
    z = rng.standard_normal((1, max(ns)))
    cells = []
    for n in ns:
        for level in tsnr:
            est = estimates.at_noise(100.0 / float(level))
            mean, variance = est.select(finding.contrast, finding.key)
            t = float(simulated_t(mean, variance, [n], 1, rng, z=z, idx=idx)[0, 0])
            p = float(2 * t_sf(abs(t), n - 1))
            power = power_curve(mean, variance, [n], finding.alpha, finding.sign, k_studies, seed)
            cells.append({"n_subjects": n, "tsnr": float(level), "t": round(t, 4), "p": p,
                          "reproduced": bool(finding.reproduced(t, p)),
                          "power": round(power.power[0], 4)})
    return RobustnessTable(finding, cells, ns, [float(v) for v in tsnr])


def _omnibus(estimates, finding: Finding, ns: list[int], tsnr, k_studies: int, seed: int,
             rng: np.random.Generator) -> RobustnessTable:
    """The table of an omnibus finding: each cell's study is tested by Hotelling's T² (``t`` is
    None: there is no signed t; ``p`` is the T² test's)."""
    mean0, _ = estimates.select_many(finding.contrasts, finding.key)
    idx = rng.integers(0, mean0.shape[0], (1, max(ns)))
    z = rng.standard_normal((1, max(ns), mean0.shape[1]))
    cells = []
    for n in ns:
        for level in tsnr:
            mean, cov = estimates.at_noise(100.0 / float(level)).select_many(finding.contrasts, finding.key)
            p = float(simulated_t2_p(mean, cov, [n], 1, rng, z=z, idx=idx)[0, 0])
            power = omnibus_power_curve(mean, cov, [n], finding.alpha, k_studies, seed)
            cells.append({"n_subjects": n, "tsnr": float(level), "t": None, "p": p,
                          "reproduced": bool(p < finding.alpha), "power": round(power.power[0], 4)})
    return RobustnessTable(finding, cells, ns, [float(v) for v in tsnr])
