"""SPARC as defined by Balasubramanian et al. 2015, against hand-computed cases."""

import math

import numpy as np
import pytest

from lerobot_phasecure.engine.metrics import sparc, sparc_batch


def test_impulse_has_flat_spectrum_and_sparc_minus_one():
    # One sample: the zero-padded spectrum is flat (magnitude 1 in every bin), so the band
    # is every bin up to the cut-off and its normalised arc length is exactly the width.
    assert sparc(np.array([3.0]), fs=20.0) == pytest.approx(-1.0)


def test_two_samples_match_closed_form_spectrum():
    # Speed [1, 1]: N=2, nfft = 2^(1+4) = 32; |M(f_k)| = 2|cos(pi k/32)|, normalised
    # |cos(pi k / 32)|. With fs=20, f_k = 0.625 k; the 10 Hz cut-off keeps k = 0..16 and
    # the 0.05 threshold keeps k = 0..15 (cos(15 pi/32) = 0.098, cos(16 pi/32) = 0).
    k = range(16)
    mag = [abs(math.cos(math.pi * i / 32)) for i in k]
    width = 15 * 0.625
    expected = -sum(math.sqrt((0.625 / width) ** 2 + (mag[i + 1] - mag[i]) ** 2) for i in range(15))
    assert sparc(np.array([1.0, 1.0]), fs=20.0) == pytest.approx(expected, rel=1e-12)


def test_smooth_movement_scores_higher_than_jerky_one():
    t = np.linspace(0, 1, 200)
    smooth = np.exp(-((t - 0.5) ** 2) / 0.02)
    jerky = smooth * (1 + 0.5 * np.sin(2 * np.pi * 6 * t))
    assert sparc(smooth, fs=200) > sparc(jerky, fs=200)


def test_amplitude_invariance():
    speed = np.abs(np.sin(np.linspace(0, 3, 57)))
    assert sparc(speed, fs=20) == pytest.approx(sparc(7.5 * speed, fs=20))


@pytest.mark.parametrize("fs", [20.0, 12.0])  # 12 Hz puts the 10 Hz cut-off above Nyquist
def test_batch_equals_row_by_row(fs):
    rng = np.random.default_rng(0)
    lengths = np.array([1, 2, 5, 17, 33, 64, 65, 100, 0])
    batch = np.zeros((len(lengths), lengths.max()))
    for i, n in enumerate(lengths):
        batch[i, :n] = np.abs(rng.normal(size=n)).cumsum()
    out = sparc_batch(batch, lengths, fs)
    for i, n in enumerate(lengths):
        if n == 0:
            assert np.isnan(out[i])
        else:
            assert out[i] == pytest.approx(sparc(batch[i, :n], fs), rel=1e-10)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="non-empty"):
        sparc(np.array([]), fs=20)
    with pytest.raises(ValueError, match="positive sampling frequency"):
        sparc(np.ones(4), fs=0)
    assert np.isnan(sparc(np.zeros(10), fs=20))


def test_a_cut_off_below_the_second_bin_leaves_no_arc():
    # At 200 Hz a one-sample profile's 16-point FFT has bins 12.5 Hz apart: only DC lies
    # below the 10 Hz cut-off, and one bin has no arc length.
    assert sparc(np.array([1.0]), 200.0) == 0.0
    np.testing.assert_array_equal(sparc_batch(np.array([[1.0, 0.0]]), np.array([1]), 200.0), [0.0])
