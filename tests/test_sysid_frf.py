"""FRF estimation: estimators against scipy.signal truth, error-bound coverage,
LPM on a lightly damped mode, serialization, bad input."""

import json

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from rths_design.errors import InputError
from rths_design.sysid import FRF, FRFEstimator, effective_averages, estimate_frf

# A smooth discrete system (short impulse response: negligible leakage bias at nperseg=256).
B_SMOOTH, A_SMOOTH = signal.butter(2, 0.3)
B_SMOOTH = np.convolve(B_SMOOTH, [1.0, 0.5])


def _true(freq, fs=1.0, b=B_SMOOTH, a=A_SMOOTH):
    return signal.freqz(b, a, worN=freq, fs=fs)[1]


def test_effective_averages_matches_welch_formula():
    # Hann at 50 % overlap: the normalized overlap correlation is 1/6 (Welch 1967), rho = 1/36.
    w = signal.get_window("hann", 256)
    rho = (np.sum(w[:128] * w[128:]) / np.sum(w * w)) ** 2
    k = 20
    assert effective_averages(w, 256, 128, k) == pytest.approx(k / (1 + 2 * (1 - 1 / k) * rho))
    assert effective_averages(w, 256, 256, k) == k  # no overlap: independent segments
    assert rho == pytest.approx(1 / 36, rel=0.01)


@pytest.mark.parametrize("estimator", ["H1", "H2", "Hv"])
def test_noise_free_estimators_equal_the_system(estimator):
    rng = np.random.default_rng(0)
    x = rng.standard_normal(2 ** 15)
    y = signal.lfilter(B_SMOOTH, A_SMOOTH, x)
    frf = estimate_frf(x, y, 1.0, nperseg=1024, estimator=estimator, band=(0, 0.3))  # gain ~0 near Nyquist
    err = np.abs(frf.response[0] / _true(frf.freq) - 1)
    assert np.median(err) < 2e-3
    assert np.all(frf.coherence > 0.99)


def test_h1_h2_bias_under_output_and_input_noise():
    """H1 is unbiased by output noise, H2 by input noise; Hv lies between."""
    rng = np.random.default_rng(1)
    n = 2 ** 17
    u = rng.standard_normal(n)
    y = signal.lfilter(B_SMOOTH, A_SMOOTH, u)
    band = (0.02, 0.15)
    out_noisy = estimate_frf(u, y + 0.5 * rng.standard_normal(n), 1.0, nperseg=512, band=band)
    h_true = _true(out_noisy.freq)
    assert np.median(np.abs(out_noisy.response[0]) / np.abs(h_true)) == pytest.approx(1, abs=0.01)
    x_noisy = u + 0.5 * rng.standard_normal(n)
    h1 = estimate_frf(x_noisy, y, 1.0, nperseg=512, band=band, estimator="H1")
    h2 = estimate_frf(x_noisy, y, 1.0, nperseg=512, band=band, estimator="H2")
    hv = estimate_frf(x_noisy, y, 1.0, nperseg=512, band=band, estimator="Hv")
    r1, r2, rv = (np.median(np.abs(f.response[0]) / np.abs(h_true)) for f in (h1, h2, hv))
    assert r1 == pytest.approx(1 / 1.25, rel=0.02)  # H1 = H Sxx/(Sxx + Snn)
    assert r2 == pytest.approx(1, abs=0.01)
    assert r1 < rv < r2


@pytest.mark.parametrize("overlap", [0.0, 0.5])
@pytest.mark.parametrize("level", [0.68, 0.95])
def test_bounds_cover_true_frf_at_nominal_rate(overlap, level):
    """Coverage of the Bendat & Piersol bounds over many noisy realizations.

    2400 or more (bin, realization) pairs: the binomial standard error of a
    coverage near 0.95 is about 0.005, near 0.68 about 0.01; the allowance
    below adds the first-order (Gaussian) approximation of the formulas.
    """
    rng = np.random.default_rng(7)
    hits_m, hits_p, total = 0, 0, 0
    for _ in range(24):
        x = rng.standard_normal(256 * 30)
        y = signal.lfilter(B_SMOOTH, A_SMOOTH, x) + 0.3 * rng.standard_normal(x.size)
        frf = estimate_frf(x, y, 1.0, nperseg=256, overlap=overlap, band=(0, 0.25))
        h = _true(frf.freq)
        lo, hi = frf.magnitude_bounds(level)
        hits_m += np.sum((np.abs(h) >= lo[0]) & (np.abs(h) <= hi[0]))
        plo, phi = frf.phase_bounds(level)
        dphi = np.angle(h * np.exp(-1j * np.angle(frf.response[0])))
        hits_p += np.sum(np.abs(dphi) <= (phi[0] - plo[0]) / 2)
        total += frf.freq.size
    tol = 0.02 if level > 0.9 else 0.035
    assert hits_m / total == pytest.approx(level, abs=tol)
    assert hits_p / total == pytest.approx(level, abs=tol)


def test_overlap_correction_matters():
    """Without the overlap correction (n_eff = K) 75 %-overlap bounds would be too narrow."""
    rng = np.random.default_rng(3)
    x = rng.standard_normal(256 * 30)
    frf = estimate_frf(x, x, 1.0, nperseg=256, overlap=0.75)
    k = frf.meta["n_segments"]
    assert frf.n_averages < 0.6 * k


def test_delay_removal():
    rng = np.random.default_rng(2)
    fs, lag = 1000.0, 7
    x = rng.standard_normal(2 ** 15)
    y = np.concatenate([np.zeros(lag), x[:-lag]])
    frf = estimate_frf(x, y, fs, nperseg=2048, delay=lag / fs, band=(1, 100))
    assert np.max(np.abs(np.angle(frf.response[0]))) < 0.02
    assert frf.delay_removed == lag / fs


def test_periodic_estimator_is_leakage_free_with_noise_estimate():
    fs, period, n_per = 100.0, 1000, 8
    rng = np.random.default_rng(4)
    lines = np.arange(5, 300)
    spec = np.zeros(period // 2 + 1, complex)
    spec[lines] = np.exp(2j * np.pi * rng.random(lines.size))
    one = np.fft.irfft(spec, period)
    x = np.tile(one, n_per)
    # Lightly damped system: Welch would smear it; whole periods do not.
    wn, z = 2 * np.pi * 5.0, 0.005
    sysd = signal.cont2discrete(([wn ** 2], [1, 2 * z * wn, wn ** 2]), 1 / fs, method="bilinear")
    b, a = sysd[0].ravel(), sysd[1]
    y = signal.lfilter(b, a, np.tile(one, n_per + 20))[-x.size:]  # steady state
    noisy = y + 1e-3 * rng.standard_normal(y.size)
    frf = estimate_frf(x, noisy, fs, method="periodic", period=period, n_transient=0)
    h = signal.freqz(b, a, worN=frf.freq, fs=fs)[1]
    z_err = np.abs(frf.response[0] - h) / np.sqrt(frf.variance[0])
    # Standardized complex errors: E|e|^2 = 1 -> chi^2_2 / 2; 95 % below sqrt(3.0).
    assert np.mean(z_err < np.sqrt(-np.log(0.05))) == pytest.approx(0.95, abs=0.04)
    near = np.abs(frf.freq - 5.0) < 0.5  # the resonance, where leakage would show
    assert np.max(np.abs(frf.response[0][near] / h[near] - 1)) < 0.01


def test_lpm_resolves_a_lightly_damped_mode():
    """A 1 %-damped mode at 1.3 Hz (half-power width 0.026 Hz): LPM keeps it,
    Welch at 16 s segments broadens it (lower peak)."""
    fs = 100.0
    n = int(400 * fs)
    rng = np.random.default_rng(5)
    wn, z = 2 * np.pi * 1.3, 0.01
    sysd = signal.cont2discrete(([wn ** 2], [1, 2 * z * wn, wn ** 2]), 1 / fs, method="bilinear")
    b, a = sysd[0].ravel(), sysd[1]
    x = rng.standard_normal(n)
    y = signal.lfilter(b, a, x) + 0.05 * rng.standard_normal(n)
    lpm = estimate_frf(x, y, fs, method="lpm", band=(0.5, 3))
    h = signal.freqz(b, a, worN=lpm.freq, fs=fs)[1]
    near = np.abs(lpm.freq - 1.3) < 0.05
    assert np.median(np.abs(lpm.response[0][near] / h[near] - 1)) < 0.05
    zscore = np.abs(lpm.response[0] - h) ** 2 / lpm.variance[0]
    assert 0.6 < np.mean(zscore) < 1.6  # the LPM noise variance is about right
    welch = estimate_frf(x, y, fs, nperseg=1600, band=(0.5, 3))
    assert np.max(np.abs(welch.response[0])) < 0.8 * np.max(np.abs(h))


def test_json_roundtrip_and_frd(tmp_path):
    rng = np.random.default_rng(0)
    x = rng.standard_normal(4096)
    frf = estimate_frf(x, {"a": 2 * x, "b": -x + 0.1 * rng.standard_normal(x.size)}, 100.0, nperseg=256,
                       input_name="u")
    path = tmp_path / "f.json"
    frf.to_json(path)
    back = FRF.from_json(path)
    assert back.outputs == ["a", "b"] and back.input == "u"
    np.testing.assert_allclose(back.response, frf.response)
    np.testing.assert_allclose(back.variance, frf.variance)
    frd = back.to_frd("a")
    assert isinstance(frd, control.FrequencyResponseData)
    np.testing.assert_allclose(np.squeeze(frd.frdata), frf.response[0])
    np.testing.assert_allclose(frd.omega, 2 * np.pi * frf.freq)
    assert back.to_frd().frdata.shape == (2, 1, frf.freq.size)
    fig = back.plot(tmp_path / "bode.png")
    assert (tmp_path / "bode.png").stat().st_size > 1000
    assert len(fig.axes) == 3


def test_from_json_rejects_other_documents(tmp_path):
    p = tmp_path / "x.json"
    p.write_text(json.dumps({"schema": "something/else"}))
    with pytest.raises(InputError, match="not an rths FRF"):
        FRF.from_json(p)
    with pytest.raises(InputError, match="cannot read"):
        FRF.from_json(tmp_path / "missing.json")


@pytest.mark.parametrize("kwargs, x, y, match", [
    ({"nperseg": 1024}, np.ones(500), np.ones(500), "shorter than one segment"),
    ({}, np.r_[np.ones(10), np.nan, np.ones(10)], np.ones(21), "NaN"),
    ({}, np.ones(100), np.ones(99), "samples but outputs have"),
    ({"band": (1, 80)}, np.ones(1000), np.ones(1000), "past the Nyquist"),
    ({"nperseg": 64, "band": (1, 5)}, np.zeros(1000), np.ones(1000), "no power in the band"),
    ({"estimator": "H3"}, np.ones(100), np.ones(100), "estimator must be one of"),
    ({"method": "periodic"}, np.ones(100), np.ones(100), "needs period"),
])
def test_bad_input_one_line_errors(kwargs, x, y, match):
    with pytest.raises(InputError, match=match) as info:
        estimate_frf(x, y, 100.0, **kwargs)
    assert "\n" not in str(info.value)


def test_input_without_power_in_band_only():
    """Power below the band but none inside it is still 'no power in the band'."""
    fs = 100.0
    t = np.arange(4096) / fs
    x = np.sin(2 * np.pi * 1.0 * t)
    with pytest.raises(InputError, match="no power"):
        estimate_frf(x, x, fs, nperseg=4096, band=(20, 40))


@settings(max_examples=15, deadline=None)
@given(gain=st.floats(0.1, 10), seed=st.integers(0, 1000), nper=st.sampled_from([64, 128, 256]))
def test_property_scaling_invariance(gain, seed, nper):
    """Scaling the output scales H by the gain and leaves the coherence unchanged."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(nper * 12)
    y = signal.lfilter(B_SMOOTH, A_SMOOTH, x) + 0.2 * rng.standard_normal(x.size)
    est = FRFEstimator(nperseg=nper)
    f1 = est.fit(x, y, 1.0).frf_
    f2 = est.fit(x, gain * y, 1.0).frf_
    np.testing.assert_allclose(f2.response, gain * f1.response, rtol=1e-9)
    np.testing.assert_allclose(f2.coherence, f1.coherence, rtol=1e-9, atol=1e-12)
    assert np.all((f1.coherence >= 0) & (f1.coherence <= 1))
