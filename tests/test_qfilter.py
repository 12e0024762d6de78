"""Zero-phase Butterworth Q-filter (forward-backward, scipy sosfiltfilt)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import butter, sosfilt

from ilc_gcs.learning.qfilter import QFilter

FS = 1000.0
T = np.arange(0.0, 2.0, 1.0 / FS)


def test_slow_sinusoid_passes_without_lag() -> None:
    q = QFilter(cutoff_hz=10.0, sample_rate_hz=FS, order=2)
    x = np.sin(2 * np.pi * 1.0 * T)  # peaks at t = 0.25 s and 1.25 s
    y = q.apply(x[:, None])[:, 0]
    interior = slice(100, 1900)
    np.testing.assert_allclose(y[interior], x[interior], atol=3e-3)
    assert abs(int(np.argmax(y[:1000])) - int(np.argmax(x[:1000]))) <= 1
    assert abs(int(np.argmax(y[1000:])) - int(np.argmax(x[1000:]))) <= 1
    # the same Butterworth run causally (one pass) does lag: the test above could fail
    causal = sosfilt(butter(2, 10.0, fs=FS, output="sos"), x)
    assert int(np.argmax(causal[1000:])) - int(np.argmax(x[1000:])) >= 15


def test_tone_above_cutoff_is_attenuated() -> None:
    q = QFilter(cutoff_hz=10.0, sample_rate_hz=FS, order=2)
    tone = np.sin(2 * np.pi * 100.0 * T)
    y = q.apply(tone[:, None])[:, 0]
    # |H(f)|^2 of a 2nd-order Butterworth at f/fc = 10 is about 1e-4
    assert np.max(np.abs(y[200:-200])) < 1e-3
    at_cutoff = q.apply(np.sin(2 * np.pi * 10.0 * T)[:, None])[:, 0]
    assert np.max(np.abs(at_cutoff[500:-500])) == pytest.approx(0.5, abs=0.02)  # -3 dB twice = -6 dB


def test_columns_are_filtered_independently() -> None:
    q = QFilter(cutoff_hz=5.0, sample_rate_hz=FS)
    a = np.sin(2 * np.pi * 0.5 * T)
    b = np.sin(2 * np.pi * 200.0 * T)
    out = q.apply(np.column_stack([a, b]))
    np.testing.assert_allclose(out[:, 0], q.apply(a[:, None])[:, 0], atol=1e-12)
    assert np.max(np.abs(out[500:-500, 1])) < 1e-4  # away from the edge transients


def test_short_table_passes_through_unchanged() -> None:
    q = QFilter(cutoff_hz=5.0, sample_rate_hz=FS)
    short = np.arange(8.0)[:, None]
    out = q.apply(short)
    assert np.array_equal(out, short) and out is not short


@pytest.mark.parametrize("cutoff", [500.0, 750.0, 0.0, -1.0])
def test_cutoff_outside_zero_to_nyquist_raises(cutoff: float) -> None:
    with pytest.raises(ValueError, match=r"cutoff .* Hz must lie in \(0, 500.0\) Hz"):
        QFilter(cutoff_hz=cutoff, sample_rate_hz=FS)


def test_bad_order_raises() -> None:
    with pytest.raises(ValueError, match="order must be >= 1"):
        QFilter(cutoff_hz=5.0, sample_rate_hz=FS, order=0)
