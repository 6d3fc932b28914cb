"""Two runs compared: run A's map minus run B's (same map name), painted — intact against
lesioned, one connectome against another — and the statistical comparison, the interaction
contrast of two runs of virtual subjects with its t map and clusters."""
from __future__ import annotations

import numpy as np

from fri_app.common.errors import UserError
from fri_app.service.maps import Maps, check_map_name


def difference_png(maps: Maps, a: str, b: str, name: str, view: str = "ortho", cut_mm: float | None = None,
                   threshold: float = 0.1, convention: str = "neurological") -> bytes:
    """Map ``name`` of run ``a`` minus that of run ``b`` as a PNG (``ortho``: the three views
    through the difference's peak). Both maps must be stored ones on the same grid (not bold)."""
    import nibabel as nib
    import numpy as np

    from fri_app.imaging import render

    check_map_name(name)
    if name == "bold":
        raise UserError("compare a stored map (activation:<condition>, t:<contrast>, z:<contrast>), not bold")
    img_a, img_b = maps.get(a, name), maps.get(b, name)
    da, db = np.asarray(img_a.dataobj, dtype=np.float32), np.asarray(img_b.dataobj, dtype=np.float32)
    if da.shape != db.shape or not np.allclose(img_a.affine, img_b.affine):
        raise UserError(f"map {name!r} of runs {a} and {b} are on different grids")
    diff = nib.Nifti1Image(da - db, img_a.affine)
    if view == "ortho":
        return render.ortho_png(diff, threshold=threshold, convention=convention)
    return render.slice_png(diff, view=view, cut_mm=cut_mm, threshold=threshold, convention=convention)


# ---------------------------------------------------------------- the statistical comparison

PAIRINGS = ("auto", "paired", "unpaired")


def same_subjects(run_a: dict, run_b: dict) -> bool:
    """Whether two runs are the same virtual subjects: subjects are drawn from the run's seed and
    their index (``subjects.draw_subjects``, ``protocol.expand``), so the same seed and the same
    number of subjects are the same people (e.g. one study intact and lesioned)."""
    return (int(run_a["seed"]) == int(run_b["seed"])
            and int(run_a["protocol"].get("subjects") or 0) == int(run_b["protocol"].get("subjects") or 0))


def interaction(store, a: str, b: str, contrast: str, pairing: str = "auto",
                threshold: float | None = None):
    """The interaction contrast ``(contrast)_a - (contrast)_b`` of two runs of virtual subjects,
    tested per voxel (:func:`fri_app.imaging.study.interaction.interaction`); ``threshold`` an
    |t| for the clusters instead of the FDR rule. Returns the statistics and a JSON-able reply."""
    from fri_app.imaging.study import interaction as inter_mod
    from fri_app.service.analysis import subject_effects
    from fri_app.service.readout import rule_text

    if pairing not in PAIRINGS:
        raise UserError(f"pairing {pairing!r} is not one of {', '.join(PAIRINGS)}")
    run_a, run_b = store.get_run(a), store.get_run(b)
    same = same_subjects(run_a, run_b)
    if pairing == "paired" and not same:
        raise UserError(f"runs {a} and {b} are not the same virtual subjects (seeds {run_a['seed']} "
                        f"and {run_b['seed']}, {run_a['protocol'].get('subjects')} and "
                        f"{run_b['protocol'].get('subjects')} subjects): use pairing unpaired")
    paired = same if pairing == "auto" else pairing == "paired"
    one = inter_mod.SubjectEffects.from_image(subject_effects(store, a, contrast))
    two = inter_mod.SubjectEffects.from_image(subject_effects(store, b, contrast))
    res = inter_mod.interaction(one, two, paired)
    rule = rule_text(res.thresholds)
    if threshold is not None:
        clusters, source = inter_mod.clusters_at(res, threshold, inter_mod.where_of(one)), "threshold"
    else:
        clusters, source = res.clusters, "FDR rule"
    reply = {"a": a, "b": b, "contrast": contrast,
             "interaction": f"({contrast})[{a}] - ({contrast})[{b}]",
             "paired": res.paired, "test": res.thresholds["test"], "dof": res.dof,
             "n_subjects": list(res.n_subjects), "thresholds": res.thresholds, "rule": rule,
             "source": source, "threshold": threshold if threshold is not None else res.thresholds["t"],
             "clusters": clusters, "n_clusters": len(clusters),
             "peak_abs_t": float(np.max(np.abs(res.t)))}
    return res, reply


def interaction_png(store, a: str, b: str, contrast: str, pairing: str = "auto",
                    view: str = "ortho", cut_mm: float | None = None, threshold: float | None = None,
                    convention: str = "neurological") -> bytes:
    """The interaction's t map painted at |t| ≥ ``threshold`` (None: the FDR rule's |t|)."""
    from fri_app.imaging import render
    from fri_app.imaging.study import interaction as inter_mod

    res, _ = interaction(store, a, b, contrast, pairing)
    thr = threshold if threshold is not None else res.thresholds["t"]
    if thr is None or not np.isfinite(thr):
        thr = float(np.max(np.abs(res.t))) + 1.0  # nothing passes the rule: paint nothing
    img = inter_mod.stat_image(res, "t")
    if view == "ortho":
        return render.ortho_png(img, threshold=thr, convention=convention)
    return render.slice_png(img, view=view, cut_mm=cut_mm, threshold=thr, convention=convention)
