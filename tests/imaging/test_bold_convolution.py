"""bold's FFT convolution equals scipy.signal.fftconvolve and np.convolve to rounding, and importing
or running the HRF loads neither scipy.signal nor scipy.stats."""
import subprocess
import sys

import numpy as np
import pytest
from scipy import signal

from fri_app.imaging import bold


@pytest.fixture(scope="module")
def data():
    rng = np.random.default_rng(7)
    neural = rng.standard_normal((6000, 21))
    kernel = bold.double_gamma_hrf(np.arange(0.0, bold.HRF_LENGTH_S, 0.01))
    assert kernel.size == 3200
    return neural, kernel / kernel.sum()


def test_equals_scipy_fftconvolve(data):
    neural, kernel = data
    n = neural.shape[0]
    np.testing.assert_allclose(bold.fft_convolve(neural, kernel),
                               signal.fftconvolve(neural, kernel[:, None], axes=0)[:n],
                               rtol=1e-10, atol=1e-12)


def test_equals_np_convolve_per_column(data):
    neural, kernel = data
    n = neural.shape[0]
    out = bold.fft_convolve(neural, kernel)
    assert out.shape == neural.shape
    for j in range(neural.shape[1]):
        np.testing.assert_allclose(out[:, j], np.convolve(neural[:, j], kernel)[:n],
                                   rtol=1e-10, atol=1e-12)


def test_kernel_longer_than_the_signal():
    rng = np.random.default_rng(1)
    neural, kernel = rng.standard_normal((50, 3)), rng.random(320)
    np.testing.assert_allclose(bold.fft_convolve(neural, kernel),
                               signal.fftconvolve(neural, kernel[:, None], axes=0)[:50],
                               rtol=1e-10, atol=1e-12)


def test_a_sustained_input_reaches_a_plateau_of_one():
    neural = np.zeros((4000, 2))
    neural[500:, :] = 1.0
    out = bold.convolve(neural)
    np.testing.assert_allclose(out[-1], 1.0, atol=1e-9)


@pytest.mark.parametrize("n", [1, 2, 7, 11, 97, 6319, 9199])
def test_fast_length_is_the_smallest_5_smooth_length(n):
    from scipy.fft import next_fast_len

    assert bold._fast_length(n) == next_fast_len(n, real=True)


def test_hrf_and_convolution_load_no_scipy_stats_or_signal():
    code = ("import sys, numpy as np; from fri_app.imaging import bold; "
            "bold.convolve(np.ones((600, 3))); "
            "print(sorted(m for m in ('scipy.stats', 'scipy.signal') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
