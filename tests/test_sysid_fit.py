"""Rational fits: recovery of known python-control systems, delay handling,
stability, reports, order scan, serialization, bad input."""

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rths_design.errors import InputError
from rths_design.sysid.fit import RationalFit, fit_frf
from rths_design.sysid.frf import FRF
from rths_design.sysid.orders import scan_orders
from rths_design.sysid.plant import DelayedPlant


def _actuator(wn_hz=8.0, zeta=0.5, pole_hz=40.0):
    """Servo-like plant: a 2nd-order mode with a zero, times a first-order lag."""
    wn = 2 * np.pi * wn_hz
    return control.tf([0.1 * wn ** 2 / 2 / np.pi, wn ** 2], [1, 2 * zeta * wn, wn ** 2]) * \
        control.tf([1], [1 / (2 * np.pi * pole_hz), 1])


def _frf(system, tau, f, rel_noise=0.01, seed=0):
    rng = np.random.default_rng(seed)
    h = system(2j * np.pi * f) * np.exp(-2j * np.pi * f * tau)
    var = (rel_noise * np.abs(h)) ** 2
    noise = np.sqrt(var / 2) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    return FRF(f, (h + noise)[None], None, var[None], "cmd", ["pos"], fs=1000.0)


F = np.linspace(0.1, 20.0, 300)


def test_delay_form_recovers_poles_zeros_and_delay():
    g = _actuator()
    tau = 0.012
    res = RationalFit(n_zeros=1, n_poles=3, delay="auto").fit(_frf(g, tau, F)).result_
    assert res.delay == pytest.approx(tau, abs=2e-4)
    np.testing.assert_allclose(np.sort_complex(res.poles), np.sort_complex(g.poles()), rtol=0.02)
    np.testing.assert_allclose(res.zeros, g.zeros(), rtol=0.05)
    assert res.is_minimum_phase and res.report["minimum_phase"]
    assert res.report["rms_db"] < 0.15 and res.report["rms_deg"] < 1.0
    assert res.report["dc_gain"] == pytest.approx(float(np.real(g.dcgain())), rel=0.01)


def test_without_delay_the_absorbed_delay_is_reported_as_rhp_zero():
    g = _actuator()
    tau = 0.012
    res = RationalFit(n_zeros=2, n_poles=3, delay=None).fit(_frf(g, tau, F)).result_
    assert not res.is_minimum_phase
    rhp = res.zeros[res.zeros.real > 0]
    assert rhp.size >= 1
    # The Pade zero of exp(-s tau) is 2 / tau; the fit puts a real RHP zero near it.
    real_rhp = rhp[np.abs(rhp.imag) < 1e-6 * np.abs(rhp)].real
    assert np.min(real_rhp) == pytest.approx(2 / tau, rel=0.3)
    assert "delay='auto'" in res.report["hint"]
    # The implied delay sums every RHP zero (some also fit other dynamics): a
    # hint of the right size, not an estimate; the delay form is the estimate.
    assert tau / 2 < res.report["implied_delay"] < 2 * tau
    # With two more poles the fit builds a Pade(2,2)-like pair: still reported.
    res2 = RationalFit(n_zeros=3, n_poles=4, delay=None).fit(_frf(g, tau, F)).result_
    assert not res2.is_minimum_phase
    assert tau / 2 < res2.report["implied_delay"] < 2 * tau
    # Its inverse is unstable: a python-control check of the inverse's poles.
    inv = control.tf(res.tf.den[0][0], res.tf.num[0][0])
    assert np.any(inv.poles().real > 0)


def test_fixed_delay_and_frequency_response_include_delay():
    g = _actuator()
    frf = _frf(g, 0.01, F, rel_noise=1e-4)
    res = RationalFit(n_zeros=1, n_poles=3, delay=0.01).fit(frf).result_
    assert res.delay == 0.01
    np.testing.assert_allclose(res.frequency_response(F), frf.response[0], rtol=2e-3)
    h_ct = np.squeeze(res.tf(2j * np.pi * F)) * np.exp(-2j * np.pi * F * 0.01)
    np.testing.assert_allclose(res.frequency_response(F), h_ct, rtol=1e-10)


def test_poles_stay_stable_for_unstable_start():
    """An FRF of an unstable system cannot pull the poles right: the
    parameterization keeps them in the left half-plane."""
    g = control.tf([1], [1, -2, 100])  # unstable 1.6 Hz pair
    res = RationalFit(n_zeros=0, n_poles=2).fit(_frf(g, 0.0, F, rel_noise=1e-3)).result_
    assert np.all(res.poles.real < 0)


def test_common_poles_over_outputs():
    den = np.convolve([1, 1.0, 70.0], [1, 0.8, 500.0])
    p1 = control.tf([30.0], den)
    p2 = control.tf([1.0, 40.0], den)
    f = np.linspace(0.2, 6, 400)
    both = FRF(f, np.vstack([p1(2j * np.pi * f), p2(2j * np.pi * f)]), None, None, "u", ["a", "b"])
    fitter = RationalFit(n_zeros=3, n_poles=4, weighting="relative").fit(both)
    assert len(fitter.results_) == 2
    np.testing.assert_allclose(fitter.results_[0].poles, fitter.results_[1].poles)
    np.testing.assert_allclose(np.sort_complex(fitter.result_.poles), np.sort_complex(p1.poles()), rtol=1e-4)
    for r, p in zip(fitter.results_, (p1, p2)):
        assert r.report["rms_db"] < 1e-3


def test_band_limits_the_fit():
    g = _actuator()
    res = fit_frf(_frf(g, 0.0, F), 1, 3, band=(1.0, 10.0))
    assert res.band[0] >= 1.0 and res.band[1] <= 10.0
    assert res.report["n_points"] == int(np.sum((F >= 1) & (F <= 10)))


def test_scan_orders_reports_error_against_complexity():
    g = _actuator()
    rows = scan_orders(_frf(g, 0.01, F), [(0, 1), (1, 2), (1, 3), (2, 4)], delay="auto")
    assert [r["n_params"] for r in rows] == sorted(r["n_params"] for r in rows)
    by = {(r["n_zeros"], r["n_poles"]): r for r in rows}
    assert by[(1, 3)]["rms_db"] < 0.2 < by[(0, 1)]["rms_db"]
    best = [r for r in rows if r["best"]]
    assert len(best) == 1 and best[0]["n_poles"] >= 3


def test_json_roundtrip(tmp_path):
    res = fit_frf(_frf(_actuator(), 0.01, F), 1, 3, delay="auto")
    path = tmp_path / "fit.json"
    res.to_json(path)
    back = DelayedPlant.from_json(path)
    assert back.delay == res.delay
    np.testing.assert_allclose(back.frequency_response(F), res.frequency_response(F), rtol=1e-12)
    assert back.report["rms_db"] == res.report["rms_db"]
    assert isinstance(back.tf, control.TransferFunction)


@pytest.mark.parametrize("kwargs, match", [
    ({"n_zeros": 4, "n_poles": 3}, "n_zeros must be"),
    ({"n_zeros": 0, "n_poles": -1}, "n_poles must be"),
    ({"n_zeros": 1, "n_poles": 3, "delay": "soon"}, "delay must be"),
    ({"n_zeros": 1, "n_poles": 3, "delay": -1.0}, "non-negative"),
    ({"n_zeros": 1, "n_poles": 3, "band": (1, 2000)}, "past the Nyquist"),
    ({"n_zeros": 8, "n_poles": 10, "band": (1.0, 1.3)}, "parameters but the band has only"),
    ({"n_zeros": 1, "n_poles": 3, "weighting": "odd"}, "weighting must be"),
])
def test_bad_input(kwargs, match):
    with pytest.raises(InputError, match=match) as info:
        RationalFit(**kwargs).fit(_frf(_actuator(), 0.0, F))
    assert "\n" not in str(info.value)


@settings(max_examples=12, deadline=None)
@given(fn=st.floats(0.5, 8.0), zeta=st.floats(0.01, 0.3), tau=st.floats(0.0, 0.02))
def test_property_second_order_with_delay_recovered(fn, zeta, tau):
    """Any stable 2nd-order mode with a delay, noise-free: frequency, damping
    and delay come back."""
    wn = 2 * np.pi * fn
    g = control.tf([wn ** 2], [1, 2 * zeta * wn, wn ** 2])
    f = np.linspace(0.05, 3 * fn, 400)
    h = g(2j * np.pi * f) * np.exp(-2j * np.pi * f * tau)
    res = fit_frf(FRF(f, h[None]), 0, 2, delay="auto", weighting="relative")
    p = res.poles[np.argmax(res.poles.imag)]
    assert abs(p) / (2 * np.pi) == pytest.approx(fn, rel=1e-3)
    assert -p.real / abs(p) == pytest.approx(zeta, rel=1e-2)
    assert res.delay == pytest.approx(tau, abs=1e-5)


def test_gain_and_delay_fit():
    """n_poles = 0: a sensor path as a gain and a delay."""
    f = np.linspace(0.1, 20, 100)
    h = 0.98 * np.exp(-2j * np.pi * f * 0.0045)
    res = fit_frf(FRF(f, h[None]), 0, 0, delay="auto", weighting="relative")
    assert res.delay == pytest.approx(0.0045, abs=1e-7)
    assert res.report["dc_gain"] == pytest.approx(0.98, rel=1e-6)
