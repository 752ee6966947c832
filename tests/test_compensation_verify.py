"""Residuals, FRF estimation and an end-to-end measured check through the runtime filter."""

import math

import numpy as np
import pytest
from scipy import signal

from rths_design.compensation import (
    as_plant, design_convex, discretize, measured_compensated_frf, residuals,
)
from rths_design.sysid.frf_estimation import estimate_frf
from rths_runtime.dsp.sos import SosFilter

from _compensation_plants import BAND, FS, actuator, sensor


def test_residuals_of_a_pure_delay():
    tau = 0.004
    f = np.linspace(0.1, 10.0, 100)
    r = residuals(f, np.exp(-2j * np.pi * f * tau), BAND)
    assert r.delay_ms == pytest.approx(4.0, rel=1e-12)
    assert r.phase_deg == pytest.approx(360 * 10.0 * tau, rel=1e-12)
    assert r.gain_db == pytest.approx(0.0, abs=1e-12)
    assert r.worst_error == pytest.approx(abs(np.exp(-2j * np.pi * 10.0 * tau) - 1), rel=1e-12)
    assert r.f_worst == 10.0


def test_residuals_of_a_gain_error_ignore_out_of_band_points():
    f = np.array([1.0, 5.0, 10.0, 50.0])
    H = np.array([1.0, 1.0, 10 ** (0.3 / 20), 100.0])  # 50 Hz is outside the band
    r = residuals(f, H, BAND)
    assert r.gain_db == pytest.approx(0.3)
    assert r.delay_ms == 0.0


def test_estimate_frf_recovers_a_known_filter():
    rng = np.random.default_rng(0)
    b, a = signal.butter(2, 30.0, fs=FS)
    u = rng.normal(size=60000)
    y = signal.lfilter(b, a, u)
    frf = estimate_frf(u, y, FS, nperseg=4096)
    f, H, coh = frf.freq, frf.response[0], frf.coherence[0]
    _, H_ref = signal.freqz(b, a, worN=f, fs=FS)
    band = (f > 0.5) & (f < 10)
    np.testing.assert_allclose(H[band], H_ref[band], rtol=5e-3, atol=5e-3)
    assert np.all(coh[band] > 0.99)


def _sampled_plant_response(G, tau, u):
    """Sampled plant: ZOH equivalent of G, then an integer number of samples of delay (as on the card)."""
    num, den = (np.asarray(c[0][0], float) for c in (G.num, G.den))
    b, a, _ = signal.cont2discrete((num, den), 1.0 / FS, method="zoh")
    n = int(round(tau * FS))
    return signal.lfilter(np.ravel(b), a, np.r_[np.zeros(n), u[: u.size - n]])


@pytest.mark.parametrize("plant", [sensor, actuator])
def test_measured_compensated_frf_through_runtime_filter(plant):
    G, tau = plant()
    # what a fit of sampled data finds: the zero-order hold adds half a sample to the delay
    tau_fit = tau + 0.5 / FS
    C = design_convex(G, tau_fit, BAND, fs=FS, max_hf_gain_db=12.0)
    D = discretize(C, FS, BAND)
    rng = np.random.default_rng(1)
    b, a = signal.butter(4, 20.0, fs=FS)
    u = signal.lfilter(b, a, rng.normal(size=40000))
    runtime = SosFilter(D.sos_list())
    cmd = np.array(runtime.run(u.tolist()))
    y = _sampled_plant_response(G, tau, cmd)
    f, H, res = measured_compensated_frf(u, y, FS, (0.5, 10.0), nperseg=4000)
    _, _, uncomp = measured_compensated_frf(u, _sampled_plant_response(G, tau, u), FS, (0.5, 10.0), nperseg=4000)
    assert res.gain_db < 0.5 and res.phase_deg < 3.0 and abs(res.delay_ms) < 0.5
    assert uncomp.phase_deg > 10.0


def test_plant_frf_includes_delay():
    G, tau = sensor()
    f = np.array([2.0, 7.0])
    expected = np.array([complex(G(2j * math.pi * x)) for x in f]) * np.exp(-2j * np.pi * f * tau)
    np.testing.assert_allclose(as_plant(G, tau).frequency_response(f), expected, rtol=1e-12)
