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

    @property
    def first_scans(self) -> np.ndarray:
        """The first subject's scans (scans x mask voxels): what ``bold_at`` shows and what its
        BIDS BOLD holds (``subject_bold(..., first_scans=)`` takes them instead of simulating)."""
        return self._Y

    def stored_image(self, name: str):
        """The map as a run keeps and exports it: a statistic on the study grid it was fitted on
        (its 1 mm map, ``maps[name]``, is that grid resampled trilinearly, made again from it when
        drawn: :func:`on_template`), an activation map as painted at 1 mm."""
        if name not in self.coarse_maps:
            return self.maps[name]
        img = template.make_image(self.coarse_maps[name], self._grid.affine)
        code, params, label = self.maps[name].header.get_intent()
        img.header.set_intent(code, params, name=label)
        return img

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


def on_template(img):
    """A map on the 1 mm template grid: as it is when it is there, else resampled as the
    analysis resamples its statistics (``template.to_template_grid``, trilinear), with its
    intent (statistic and dof) kept: a stored statistic gives back the analysis's 1 mm map."""
    tpl = template.load_template()
    if img.shape == tpl.shape and np.allclose(img.affine, tpl.affine):
        return img
    fine = template.make_image(template.to_template_grid(np.asarray(img.dataobj), img.affine), tpl.affine)
    code, params, label = img.header.get_intent()
    fine.header.set_intent(code, params, name=label)
    return fine
