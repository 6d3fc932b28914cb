"""Two studies compared statistically: the interaction contrast ``(A - B)_1 - (A - B)_2``.

Each study of virtual subjects keeps every subject's first-level effect of a contrast per voxel
(:attr:`~fri_app.imaging.study.result.StudyResult.subject_effect_maps`). The interaction is the
second-level test of the difference between the two studies' effects, voxel by voxel:

- **paired** when the two studies are the same subjects (the same virtual subjects under two
  conditions of the model, e.g. intact and lesioned: subject *s* of one is subject *s* of the
  other): the one-sample t of the per-subject differences, dof n - 1;
- **unpaired** otherwise: Welch's two-sample t (unequal variances), with the
  Welch-Satterthwaite dof per voxel.

Thresholds, clusters and their labels are those of a single study (:mod:`.fit`): FDR q < 0.05
two-sided by default, 26-neighbour clusters, the Talairach label and the nearest modelled area.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fri_app.common.errors import UserError
from fri_app.imaging import glm, locations, template
from fri_app.imaging.distributions import norm_isf, norm_sf, t_cdf, t_isf, t_sf
from fri_app.imaging.study import fit


@dataclass(frozen=True)
class SubjectEffects:
    """One contrast of one study: each subject's first-level effect (% signal change) at every
    voxel of ``mask`` on the coarse grid ``affine``/``shape`` (subjects x voxels)."""

    effects: np.ndarray
    mask: np.ndarray
    affine: np.ndarray

    @property
    def n_subjects(self) -> int:
        return int(self.effects.shape[0])

    @classmethod
    def from_image(cls, img) -> "SubjectEffects":
        """From :meth:`StudyResult.subject_effect_images`' 4-D image (NaN outside the mask)."""
        data = np.asarray(img.dataobj, dtype=np.float32)
        if data.ndim != 4:
            raise UserError("subject effects must be a 4-D image (one volume per subject)")
        mask = np.all(np.isfinite(data), axis=3)
        return cls(effects=data[mask].T.copy(), mask=mask, affine=np.asarray(img.affine))


@dataclass
class Interaction:
    """The interaction's statistics on the coarse grid, its threshold and its clusters."""

    t: np.ndarray          # 3-D, 0 outside the mask
    z: np.ndarray          # 3-D
    dof: float             # n - 1 (paired) or the median Welch dof over the mask (unpaired)
    paired: bool
    n_subjects: tuple[int, int]
    thresholds: dict
    clusters: list[dict]
    affine: np.ndarray
    mean_difference: np.ndarray  # 3-D, % signal change: study 1's effect minus study 2's


@dataclass(frozen=True)
class _Where:
    """What :func:`fit.cluster_table` reads of a simulation to name clusters: the grid, the mask
    and the location library (no area profiles: a cluster of a difference between two studies is
    named by the nearest library area, not by one study's profiles)."""

    grid: template.Grid
    mask: np.ndarray
    library: list
    profiles: np.ndarray
    placed: list


def _t_to_z(t: np.ndarray, dof) -> np.ndarray:
    p_up = t_sf(t, dof)
    return np.where(t >= 0, norm_isf(np.clip(p_up, 1e-300, 1.0)),
                    -norm_isf(np.clip(t_cdf(t, dof), 1e-300, 1.0)))


def paired_t(diff: np.ndarray) -> tuple[np.ndarray, float]:
    """One-sample t of per-subject differences (subjects x voxels) and its dof."""
    n = diff.shape[0]
    mean = diff.mean(axis=0)
    sem = diff.std(axis=0, ddof=1) / np.sqrt(n)
    return np.where(sem > 0, mean / np.where(sem > 0, sem, 1.0), 0.0), float(n - 1)


def welch_t(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Welch's two-sample t (a - b, subjects x voxels each) and its per-voxel dof."""
    na, nb = a.shape[0], b.shape[0]
    va, vb = a.var(axis=0, ddof=1) / na, b.var(axis=0, ddof=1) / nb
    se2 = va + vb
    ok = se2 > 0
    t = np.where(ok, (a.mean(axis=0) - b.mean(axis=0)) / np.sqrt(np.where(ok, se2, 1.0)), 0.0)
    denom = va ** 2 / (na - 1) + vb ** 2 / (nb - 1)
    dof = np.where(denom > 0, se2 ** 2 / np.where(denom > 0, denom, 1.0), na + nb - 2.0)
    return t, dof


def interaction(one: SubjectEffects, two: SubjectEffects, paired: bool,
                correction: str = "fdr", fdr_alpha: float = 0.05, p_threshold: float = 0.001,
                cluster_min_voxels: int = 2, library=None) -> Interaction:
    """Study ``one``'s effects minus study ``two``'s, tested per voxel (see the module docstring).

    ``paired`` needs the same subjects in the same order; both studies need two subjects or more
    and the same grid."""
    if one.effects.shape[1:] != two.effects.shape[1:] or one.mask.shape != two.mask.shape \
            or not np.array_equal(one.mask, two.mask) or not np.allclose(one.affine, two.affine):
        raise UserError("the two runs' maps are on different grids: compare runs analysed with "
                        "the same voxel size")
    if min(one.n_subjects, two.n_subjects) < 2:
        raise UserError("a statistical comparison needs two or more virtual subjects in each run "
                        f"(these have {one.n_subjects} and {two.n_subjects}); set the protocol's "
                        "subjects")
    if paired and one.n_subjects != two.n_subjects:
        raise UserError(f"paired comparison needs the same subjects; the runs have "
                        f"{one.n_subjects} and {two.n_subjects}")
    a = one.effects.astype(np.float64)
    b = two.effects.astype(np.float64)
    if paired:
        t, dof = paired_t(a - b)
        dof_vox = dof
        dof_report: float = int(dof)
    else:
        t, dof_vox = welch_t(a, b)
        dof_report = round(float(np.median(dof_vox)), 1)
    z = _t_to_z(t, dof_vox)
    vol = lambda values: _volume(values, one.mask)  # noqa: E731
    zthr = glm.z_threshold(z, p_threshold, correction, fdr_alpha)
    tthr = float(t_isf(norm_sf(zthr), dof_report)) if np.isfinite(zthr) else zthr
    thresholds = {"z": zthr, "t": tthr, "dof": dof_report, "correction": correction,
                  "fdr_alpha": fdr_alpha if correction == "fdr" else None,
                  "p": p_threshold if correction == "none" else None,
                  "cluster_min_voxels": cluster_min_voxels,
                  "test": "paired t of the subjects' differences" if paired
                  else "Welch two-sample t (unequal variances)",
                  "level": f"interaction of two groups of {one.n_subjects} and {two.n_subjects}"}
    where = where_of(one, library)
    t_vol, z_vol = vol(t), vol(z)
    clusters = fit.cluster_table(z_vol, t_vol, zthr, cluster_min_voxels, where) if np.isfinite(zthr) else []
    return Interaction(t=t_vol, z=z_vol, dof=dof_report, paired=paired,
                       n_subjects=(one.n_subjects, two.n_subjects), thresholds=thresholds,
                       clusters=clusters, affine=one.affine,
                       mean_difference=vol(a.mean(axis=0) - b.mean(axis=0)))


def clusters_at(inter: Interaction, t_threshold: float, where: _Where) -> list[dict]:
    """The interaction's clusters where |t| exceeds ``t_threshold`` (at the reported dof)."""
    zthr = float(norm_isf(t_sf(t_threshold, inter.dof)))
    return fit.cluster_table(inter.z, inter.t, zthr, inter.thresholds["cluster_min_voxels"], where)


def where_of(effects: SubjectEffects, library=None) -> _Where:
    """What :func:`fit.cluster_table` needs to name the clusters of a comparison on this grid."""
    return _Where(_grid_of(effects), effects.mask,
                  library if library is not None else locations.load_library(),
                  np.zeros((0, int(effects.mask.sum()))), [])


def _volume(values: np.ndarray, mask: np.ndarray) -> np.ndarray:
    out = np.zeros(mask.shape, dtype=np.float32)
    out[mask] = values
    return out


def _grid_of(effects: SubjectEffects) -> template.Grid:
    """The coarse template grid the effects lie on (found by its voxel size)."""
    voxel_mm = int(round(float(np.abs(effects.affine[0, 0]))))
    g = template.grid(voxel_mm)
    if g.shape != effects.mask.shape or not np.allclose(g.affine, effects.affine):
        raise UserError(f"the runs' maps are not on the {voxel_mm} mm template grid")
    return g


def stat_image(inter: Interaction, kind: str = "t"):
    """The interaction's ``t`` or ``z`` map on the 1 mm template, with its NIfTI intent."""
    vol = inter.t if kind == "t" else inter.z
    fine = template.to_template_grid(vol, inter.affine)
    img = template.make_image(fine, template.load_template().affine)
    if kind == "t":
        img.header.set_intent("t test", (float(inter.dof),), name=f"t({inter.dof:.3g})")
    else:
        img.header.set_intent("z score", (), name="z")
    return img
