"""Smoothing a row in the box around its nonzero voxels gives the whole grid's filter, bit for bit."""
import numpy as np
import pytest
from scipy import ndimage

from fri_app.imaging import template
from fri_app.imaging.study.simulate import smooth


def _whole_grid(Y, grid, mask, fwhm_mm):
    sigma = fwhm_mm / (2.0 * np.sqrt(2.0 * np.log(2.0))) / grid.voxel_mm
    vol = np.zeros(grid.shape, dtype=np.float32)
    out = np.empty(Y.shape)
    for s in range(Y.shape[0]):
        vol[mask] = Y[s]
        out[s] = ndimage.gaussian_filter(vol, sigma, output=np.float32, truncate=3.0)[mask]
    vol[:] = 0.0
    vol[mask] = 1.0
    return out / ndimage.gaussian_filter(vol, sigma, output=np.float32, truncate=3.0)[mask]


@pytest.mark.parametrize("fwhm_mm", [4.0, 8.0, 12.0])
def test_box_smoothing_is_the_whole_grids(fwhm_mm):
    grid = template.grid(3)
    mask = grid.brain
    rng = np.random.default_rng(1)
    idx = np.argwhere(mask)
    rows = []
    for centre in idx[rng.choice(len(idx), 6)]:  # blobs, some at the brain's edge
        vol = np.zeros(grid.shape, np.float32)
        lo, hi = np.maximum(centre - 3, 0), centre + 4
        vol[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = rng.random(tuple(hi - lo)).astype(np.float32)
        rows.append(vol[mask])
    rows.append(np.zeros(int(mask.sum()), np.float32))  # an empty row
    rows.append(rng.standard_normal(int(mask.sum())).astype(np.float32))  # a whole scan of noise
    corner = np.zeros(grid.shape, np.float32)
    corner[0, 0, 0] = 1.0  # outside the mask: nothing to smooth
    rows.append(corner[mask])
    Y = np.array(rows)
    ours = smooth(Y, grid, mask, fwhm_mm)
    np.testing.assert_array_equal(ours, _whole_grid(Y, grid, mask, fwhm_mm))
    assert np.all(ours[-3] == 0.0)
