"""The interaction contrast of two studies, on subject effects we write ourselves: an effect
that differs between the studies in one area is found there, with the right test and dof, and
one that is the same in both is not."""
import numpy as np
import pytest
from scipy import stats

from fri_app.common.errors import UserError
from fri_app.imaging import locations, template
from fri_app.imaging.study import interaction as inter

N = 8


def _effects(rng, mask, shift_at=None, shift=0.0, n=N, common=None):
    e = rng.normal(0.0, 0.3, size=(n, int(mask.sum())))
    if common is not None:
        e = e + common
    if shift_at is not None:
        e[:, shift_at] += shift
    return inter.SubjectEffects(effects=e.astype(np.float32), mask=mask, affine=template.grid(3).affine)


@pytest.fixture(scope="module")
def grid_and_blob():
    g = template.grid(3)
    mask = g.brain & (g.gm > 0.3)
    aip = locations.by_key()["AIP_L"]
    ijk = np.array(np.nonzero(mask)).T
    mm = (g.affine[:3, :3] @ ijk.T).T + g.affine[:3, 3]
    near = np.linalg.norm(mm - np.array(aip.mni_mm), axis=1) < 8.0
    assert near.sum() >= 5
    return g, mask, near


def test_paired_interaction_finds_the_area_whose_effect_differs(grid_and_blob):
    g, mask, near = grid_and_blob
    rng = np.random.default_rng(0)
    # the same subjects: each has its own baseline effect everywhere (shared by both studies),
    # and study one has 1 % more in AIP
    common = rng.normal(0.0, 1.0, size=(N, int(mask.sum())))
    one = _effects(rng, mask, near, 1.0, common=common)
    two = _effects(rng, mask, common=common)
    res = inter.interaction(one, two, paired=True)
    assert res.paired and res.dof == N - 1
    assert res.thresholds["test"].startswith("paired")
    assert np.isfinite(res.thresholds["t"])
    assert res.clusters, "the shifted area must pass FDR"
    top = res.clusters[0]
    assert top["sign"] == "+"
    assert np.linalg.norm(np.array(top["peak_mni_mm"]) - np.array(locations.by_key()["AIP_L"].mni_mm)) < 12.0
    assert top["area"] == "AIP_L"
    # pairing matters: the subjects' shared baseline (sd 1) swamps an unpaired test of a 1 % shift
    unpaired = inter.interaction(one, two, paired=False)
    assert np.abs(unpaired.t[res.t > 0]).max() < np.abs(res.t).max()


def test_no_difference_gives_no_cluster_and_the_t_is_the_paired_t(grid_and_blob):
    g, mask, _ = grid_and_blob
    rng = np.random.default_rng(1)
    one, two = _effects(rng, mask), _effects(rng, mask)
    res = inter.interaction(one, two, paired=True)
    assert res.clusters == []
    v = 123
    expected = stats.ttest_rel(one.effects[:, v], two.effects[:, v]).statistic
    assert res.t[mask][v] == pytest.approx(expected, rel=1e-4)


def test_welch_matches_scipy(grid_and_blob):
    _, mask, near = grid_and_blob
    rng = np.random.default_rng(2)
    one, two = _effects(rng, mask, near, 0.5, n=8), _effects(rng, mask, n=6)
    res = inter.interaction(one, two, paired=False)
    v = int(np.nonzero(near)[0][0])
    expected = stats.ttest_ind(one.effects[:, v], two.effects[:, v], equal_var=False).statistic
    assert res.t[mask][v] == pytest.approx(expected, rel=1e-4)
    assert res.n_subjects == (8, 6)


def test_the_4d_image_round_trips(grid_and_blob):
    import nibabel as nib

    g, mask, _ = grid_and_blob
    one = _effects(np.random.default_rng(3), mask)
    vol = np.full((*g.shape, N), np.nan, dtype=np.float32)
    vol[mask] = one.effects.T
    back = inter.SubjectEffects.from_image(nib.Nifti1Image(vol, g.affine))
    assert np.array_equal(back.mask, mask)
    assert np.array_equal(back.effects, one.effects)


def test_refuses_what_cannot_be_compared(grid_and_blob):
    _, mask, _ = grid_and_blob
    rng = np.random.default_rng(4)
    with pytest.raises(UserError, match="two or more virtual subjects"):
        inter.interaction(_effects(rng, mask, n=1), _effects(rng, mask), paired=False)
    with pytest.raises(UserError, match="same subjects"):
        inter.interaction(_effects(rng, mask, n=8), _effects(rng, mask, n=6), paired=True)
    other = mask.copy()
    other[tuple(np.array(np.nonzero(mask))[:, 0])] = False
    with pytest.raises(UserError, match="different grids"):
        inter.interaction(_effects(rng, mask), _effects(rng, other), paired=True)
