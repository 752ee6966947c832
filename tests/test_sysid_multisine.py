"""Multisines and swept sines: spectra, periodicity, crest factor, tapers, limits."""

import numpy as np
import pytest

from rths_design.errors import InputError
from rths_design.limits import CART_LIMITS, TABLE_LIMITS, peaks_of
from rths_design.sysid.frf_estimation import estimate_frf
from rths_design.sysid.multisine import multisine, swept_sine


def test_multisine_is_periodic_band_limited_and_flat():
    exc = multisine(fs=200.0, period=10.0, n_periods=4, band=(0.5, 10.0), rms_acc=0.4, fade=0.0)
    n = exc.period
    d = exc.displacement
    np.testing.assert_allclose(d[n:2 * n], d[2 * n:3 * n], atol=1e-15)  # steady periods repeat
    # The second difference of a steady period is the designed acceleration.
    acc = np.fft.irfft(np.fft.rfft(d[n:2 * n]) * -(2 * np.pi * np.fft.rfftfreq(n, 1 / 200.0)) ** 2, n)
    np.testing.assert_allclose(acc, exc.acceleration[n:2 * n], atol=1e-9)
    spec = np.abs(np.fft.rfft(exc.acceleration[n:2 * n]))
    f = np.fft.rfftfreq(n, 1 / 200.0)
    inband = (f >= 0.5) & (f <= 10.0)
    np.testing.assert_allclose(spec[inband], spec[inband][0], rtol=1e-9)  # flat amplitude
    assert np.max(spec[~inband]) < 1e-9 * spec[inband][0]
    assert np.sqrt(np.mean(exc.acceleration[n:2 * n] ** 2)) == pytest.approx(0.4, rel=1e-9)
    np.testing.assert_allclose(exc.lines_hz, f[inband])


def test_multisine_fades_in_and_out():
    exc = multisine(fs=200.0, period=10.0, n_periods=3, fade=2.0)
    d = exc.displacement
    assert d.size == 3 * exc.period + 400
    assert abs(d[0]) < 1e-12 and abs(d[-1]) < 1e-3 * np.max(np.abs(d))


def test_crest_factor_reduction():
    free = multisine(fs=200.0, period=20.0, band=(0.5, 10.0), seed=3)
    low = multisine(fs=200.0, period=20.0, band=(0.5, 10.0), seed=3, crest_factor=2.1)
    assert free.crest_factor > 2.5
    assert low.crest_factor <= 2.1
    with pytest.raises(InputError, match="crest_factor 1.45 not reached"):
        multisine(fs=200.0, period=20.0, band=(0.5, 10.0), crest_factor=1.45, clip_iterations=20)


def test_periodic_frf_of_a_multisine_needs_no_window():
    exc = multisine(fs=100.0, period=10.0, n_periods=5, band=(0.5, 10.0), fade=0.0)
    x = exc.acceleration
    y = 3.0 * np.roll(x, 2)  # a gain and a 20 ms circular delay, exact on periodic data
    frf = estimate_frf(x, y, 100.0, method="periodic", period=exc.period, band=(0.5, 10.0),
                       n_transient=2)  # the roll carries faded samples into period 2
    np.testing.assert_allclose(frf.response[0], 3.0 * np.exp(-2j * np.pi * frf.freq * 0.02), rtol=1e-9)


def test_limits_are_checked_not_clipped():
    with pytest.raises(InputError, match="displacement peak .* exceeds the table's limit"):
        multisine(band=(0.1, 10.0), rms_acc=3.0)
    with pytest.raises(InputError, match="cart's limit"):
        multisine(band=(0.3, 8.0), rms_acc=1.5, limits=CART_LIMITS)
    with pytest.raises(InputError, match="past the Nyquist"):
        multisine(fs=10.0, band=(0.5, 10.0))


def test_swept_sine_amplitude_taper_and_limits():
    sw = swept_sine(fs=500.0, f0=0.5, f1=10.0, duration=40.0, amp_acc=0.5, taper=2.0)
    mid = slice(int(5 * 500), int(35 * 500))
    assert np.max(np.abs(sw.acceleration[mid])) == pytest.approx(0.5, rel=0.05)
    assert abs(sw.displacement[0]) < 1e-12
    pk = peaks_of(sw.displacement, 500.0)
    assert pk["displacement"] <= TABLE_LIMITS.stroke
    lin = swept_sine(fs=500.0, f0=1.0, f1=5.0, duration=20.0, method="linear")
    assert lin.meta["method"] == "linear"
    with pytest.raises(InputError, match="exceeds the table's limit"):
        swept_sine(f0=0.05, f1=1.0, amp_acc=2.0)
    with pytest.raises(InputError, match="method must be"):
        swept_sine(method="cubic")
