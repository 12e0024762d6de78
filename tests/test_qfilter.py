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


def test_a_correction_piled_up_at_the_edge_is_smoothed_not_kept() -> None:
    """A spike at t = 0 (a start offset's feedback stored there, iteration after iteration) is attenuated like
    one inside the table: the even extension makes it a peak of twice its width, which the low-pass cuts. Scipy's
    default odd extension keeps the value at the edge (it grew 10.0 -> 15.7 m/s^2 over 12 iterations, session 9)."""
    q = QFilter(cutoff_hz=1.0, sample_rate_hz=100.0, even_start_columns=(0,))
    t = np.arange(500) * 0.01
    spike = np.exp(-t / 0.05)[:, None]                       # 1 at t = 0, gone by 0.2 s
    assert q.apply(spike)[0, 0] < 0.3                        # 0.25 (the odd extension: 0.96)
    middle = np.exp(-np.abs(t - 2.5) / 0.05)[:, None]          # the same spike, mirrored, inside: 0.21
    assert q.apply(spike)[0, 0] == pytest.approx(q.apply(middle)[250, 0], rel=0.25)
    flat = np.full((500, 1), 9.81)                           # a table at rest at its ends is kept
    np.testing.assert_allclose(q.apply(flat), flat, atol=1e-9)
    assert QFilter(cutoff_hz=1.0, sample_rate_hz=100.0).apply(spike)[0, 0] > 0.9     # the default: odd, kept
    both = q.apply(np.column_stack([spike[:, 0], spike[:, 0]]))                       # only the columns named
    assert both[0, 0] < 0.3 and both[0, 1] > 0.9
