"""Smoothness: the spectral arc length (SPARC) of the speed profile.

Balasubramanian, Melendez-Calderon, Roby-Brami and Burdet (2015), "On the analysis of
movement smoothness", J. NeuroEng. Rehabil. 12:112. A smoother movement has a shorter
arc length of its normalised magnitude spectrum, so SPARC (minus the arc length) is
higher, which is the project's convention of higher = better.
"""

from __future__ import annotations

import numpy as np

from lerobot_phasecure.engine.metrics.base import Metric, Segments

PAD_LEVEL = 4
CUTOFF_HZ = 10.0
AMPLITUDE_THRESHOLD = 0.05
BLOCK_BINS = 1 << 17  # spectrum values transformed at once (1 MB of magnitudes)


def _nfft(n: np.ndarray | int) -> np.ndarray:
    """Zero-padded FFT length 2^(ceil(log2 N) + 4)."""
    n = np.maximum(np.asarray(n), 1)
    return (2 ** (np.ceil(np.log2(n)).astype(np.int64) + PAD_LEVEL)).astype(np.int64)


def _arc_length(spectrum: np.ndarray, freqs: np.ndarray, fc: float, amp_th: float) -> np.ndarray:
    """SPARC of rows of magnitude spectra (G, K) over evenly spaced bin frequencies (K,).

    Normalise each spectrum by its maximum, keep bins up to `fc`, then the contiguous band
    from the first to the last bin whose magnitude is at least `amp_th`, and return minus
    the arc length with frequency steps normalised by the band's width. `spectrum` is
    overwritten.
    """
    peak = spectrum.max(axis=1)
    moving = np.isfinite(peak) & (peak > 0)
    # The frequencies ascend, so the bins up to the cut-off are a leading slice (a view).
    k = int(np.count_nonzero(freqs <= fc))
    mag = spectrum[:, :k]
    f = freqs[:k]
    with np.errstate(invalid="ignore", divide="ignore"):
        mag /= peak[:, None]
    above = mag >= amp_th
    first = above.argmax(axis=1)
    # The last bin above threshold; argmax on a contiguous reversed copy is much faster
    # than on a reversed view.
    last = k - 1 - np.ascontiguousarray(above[:, ::-1]).argmax(axis=1)
    width = f[last] - f[first]
    step = f[1] - f[0] if k > 1 else 0.0
    # Arc length from bin `first` to bin `last` = difference of a running sum of steps:
    # running[j], the sum of the first j steps, is cumsum[j - 1] (and 0 for j = 0).
    steps = np.diff(mag, axis=1)
    np.square(steps, out=steps)
    with np.errstate(invalid="ignore", divide="ignore"):
        steps += ((step / width) ** 2)[:, None]
    np.sqrt(steps, out=steps)
    np.cumsum(steps, axis=1, out=steps)
    rows = np.arange(len(mag))
    arc = np.zeros(len(mag))
    if k > 1:  # one bin below the cut-off has no arc
        arc = steps[rows, last - 1] - np.where(first > 0, steps[rows, first - 1], 0.0)
    out = -np.where(last > first, arc, 0.0)
    out[~moving] = np.nan  # no movement: undefined
    return out


def sparc(speed: np.ndarray, fs: float, fc: float = CUTOFF_HZ, amp_th: float = AMPLITUDE_THRESHOLD) -> float:
    """Spectral arc length of one speed profile, as defined by Balasubramanian et al. 2015.

    Args:
        speed: 1-D speed profile (any units; SPARC is amplitude-invariant).
        fs: sampling frequency in Hz.
        fc: cut-off frequency in Hz (10 Hz in the paper).
        amp_th: magnitude threshold of the adaptive band (0.05 in the paper).

    Returns:
        SPARC, a non-positive number (closer to zero is smoother); NaN for a profile
        that is zero everywhere.
    """
    speed = np.asarray(speed, dtype=np.float64).ravel()
    if speed.size == 0:
        raise ValueError("sparc() needs a non-empty speed profile.")
    if fs <= 0:
        raise ValueError(f"sparc() needs a positive sampling frequency, got fs={fs}.")
    nfft = int(_nfft(speed.size))
    spectrum = np.abs(np.fft.fft(speed, nfft))
    freqs = np.arange(nfft) * fs / nfft
    return float(_arc_length(spectrum[None, :], freqs, fc, amp_th)[0])


def sparc_batch(
    speed: np.ndarray, length: np.ndarray, fs: float, fc: float = CUTOFF_HZ, amp_th: float = AMPLITUDE_THRESHOLD
) -> np.ndarray:
    """`sparc` of each row of a left-aligned, zero-padded (E, L) batch of speed profiles.

    Rows are grouped by FFT length (a power of two, so few groups) and transformed a block
    of rows at a time, small enough (BLOCK_BINS spectrum values) that the transform and
    the arc length that reads it stay in the processor's cache; a whole group at once
    would stream every intermediate array through main memory. Equal to calling
    `sparc(speed[i, :length[i]], fs)` row by row.
    """
    speed = np.asarray(speed, dtype=np.float64)
    length = np.asarray(length)
    out = np.full(speed.shape[0], np.nan)
    nfft = _nfft(length)
    for n in np.unique(nfft[length > 0]):
        n = int(n)
        rows = np.flatnonzero((nfft == n) & (length > 0))
        # For real input the spectrum is symmetric: the one-sided transform holds every
        # bin up to Nyquist and the same maximum. Bins above Nyquist are only needed
        # when the cut-off lies beyond it.
        one_sided = fc <= fs / 2
        freqs = np.arange(n // 2 + 1 if one_sided else n) * fs / n
        # No row is longer than its FFT, so only the first n frames are transformed.
        frames = min(speed.shape[1], n)
        block = max(1, BLOCK_BINS // n)
        for start in range(0, rows.size, block):
            part = rows[start : start + block]
            signal = speed[part, :frames]
            spectrum = np.abs(np.fft.rfft(signal, n, axis=1) if one_sided else np.fft.fft(signal, n, axis=1))
            out[part] = _arc_length(spectrum, freqs, fc, amp_th)
    return out


class Smoothness(Metric):
    """SPARC of the speed of the arm's moving state channels within each segment."""

    name = "smoothness"

    def score(self, segments: Segments) -> np.ndarray:
        return sparc_batch(segments.speed(), np.maximum(segments.length - 1, 0), segments.fps)
