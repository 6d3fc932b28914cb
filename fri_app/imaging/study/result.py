"""What an analysis gives: events, scan times, area time courses, maps, cluster tables, area
statistics, the design matrix and thresholds, and the first subject's scans (``bold_at``)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from fri_app.imaging import template
from fri_app.imaging.study.simulate import scan_image


@dataclass
class StudyResult:
    events: pd.DataFrame
    frame_times_s: np.ndarray
    bold: dict[str, np.ndarray]  # area-average measured signal, % change, per scan
    bold_model: dict[str, np.ndarray]  # noise-free area BOLD, % change, per scan
    maps: dict  # name -> Nifti1Image (1 mm)
    clusters: dict[str, list[dict]]
    area_stats: dict[str, dict[str, dict]]
    design_matrix: pd.DataFrame
    thresholds: dict[str, dict]
    unplaced_areas: list[str]
    settings: dict
    _grid: template.Grid = field(repr=False, default=None)
    _mask: np.ndarray = field(repr=False, default=None)
    _Y: np.ndarray = field(repr=False, default=None)
    coarse_maps: dict = field(repr=False, default_factory=dict)
    trial_onsets_s: list[float] = field(default_factory=list)  # each trial's onset, as given
    # contrast -> area -> each subject's effect (% signal change) in the area's average signal
    subject_effects: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    subjects: list = field(default_factory=list)  # the virtual subjects (ImagingSubject), if any
    # contrast -> each subject's first-level effect at every voxel of ``_mask`` (subjects x voxels,
    # % signal change, float32): what a second level across studies is made from
    subject_effect_maps: dict[str, np.ndarray] = field(repr=False, default_factory=dict)

    def bold_at(self, t_s: float):
        """The simulated scan nearest ``t_s`` as % change from each voxel's mean (coarse grid)."""
        return scan_image(self._Y, self._grid, self._mask, self.frame_times_s, t_s)

    def subject_effect_images(self) -> dict:
        """contrast -> a 4-D image on the coarse grid, one volume per subject (its first-level
        effect, % signal change; NaN outside the analysed voxels): what
        :mod:`~fri_app.imaging.study.interaction` compares two studies with."""
        import nibabel as nib

        out = {}
        for expr, eff in self.subject_effect_maps.items():
            vol = np.full((*self._grid.shape, eff.shape[0]), np.nan, dtype=np.float32)
            vol[self._mask] = eff.T
            img = nib.Nifti1Image(vol, self._grid.affine)
            img.header.set_xyzt_units("mm")
            out[expr] = img
        return out

    def summary(self) -> dict:
        """JSON-able: events, thresholds, clusters, area statistics, settings (and, for virtual
        subjects, their parameters and per-subject area effects)."""
        out = {"events": self.events.to_dict(orient="records"),
               "n_scans": int(self.frame_times_s.size), "tr_s": self.settings["tr_s"],
               "thresholds": self.thresholds, "clusters": self.clusters,
               "area_stats": self.area_stats, "unplaced_areas": self.unplaced_areas,
               "maps": sorted(self.maps), "settings": self.settings}
        if self.subjects:
            out["participants"] = [s.to_row() for s in self.subjects]
            out["subject_effects"] = self.subject_effects
        return out
