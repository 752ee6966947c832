"""The servo-hydraulic plant of the RTHS benchmark (rths_runtime.twin.hydraulic) against independent truth.

* the closed-form ``GP(s)`` coefficients (Silva et al. 2020, Eqs. 21-22) equal the block interconnection
  built with python-control (``control.series`` / ``control.feedback``);
* the state-space model has that transfer function (displacement) and ``GP (me s^2 + ce s + ke)`` (force);
* the DC gain is ``a1b0 / (ke a3 b2 + a1b0)``;
* the card's samples follow ``control.forced_response`` of ``control.c2d(..., "zoh")`` for a step and a
  sine, with either latency;
* the card's noise, converters and contract (range, watchdog);
* perturbed plants: reproducible by seed, spread as the published std. devs., all stable.
"""

import math

import control
import numpy as np
import pytest

from rths_runtime.card import CardError
from rths_runtime.errors import TwinError
from rths_runtime.twin import hydraulic as hy
from rths_runtime.twin.card import WATCHDOG_EXPIRED_CODE
from rths_runtime.twin.hydraulic import HydraulicCard, HydraulicParams

LSB = 2 * hy.RANGE_V / 2**hy.CONVERTER_BITS
PLANTS = [HydraulicParams(), HydraulicParams(gain=hy.PACKAGE_GAIN), HydraulicParams.package()] + \
    hy.perturbed_plants(3, seed=5)


def _blocks(p):
    """GP from the published blocks, interconnected by python-control."""
    valve = control.tf([p.a1b0], [1.0, p.b1, p.b2])
    actuator = control.tf([1.0], [1.0, p.a3])
    specimen = control.tf([1.0], [p.me, p.ce, p.ke])
    csi = control.tf([p.a2, 0.0], [1.0])  # natural velocity feedback a2 s
    inner = control.feedback(control.series(actuator, specimen), csi)
    return p.gain * control.feedback(control.series(valve, inner), 1)


def _normalized(num, den):
    num, den = np.trim_zeros(np.atleast_1d(np.asarray(num, float)), "f"), np.asarray(den, float)
    return num / den[0], den / den[0]


@pytest.mark.parametrize("p", PLANTS)
def test_closed_form_equals_the_block_interconnection(p):
    b0, a = hy.coefficients(p)
    gp = _blocks(p)
    num, den = _normalized(gp.num[0][0], gp.den[0][0])
    assert den.size == 6 and num.size == 1
    np.testing.assert_allclose(den, a / a[0], rtol=1e-9)
    np.testing.assert_allclose(num, [b0 / a[0]], rtol=1e-9)


@pytest.mark.parametrize("p", PLANTS)
def test_state_space_has_the_closed_form_transfer_functions(p):
    A, B, C, D = hy.state_space(p)
    sys = control.ss(A, B, C, D)
    s = 2j * np.pi * np.array([0.5, 5.0, 20.0, 60.0, 300.0])
    num, den = hy.transfer_function(p)
    fnum, fden = hy.force_transfer_function(p)
    response = sys(s)  # (outputs, inputs, frequencies)
    np.testing.assert_allclose(response[0, 0], np.polyval(num, s) / np.polyval(den, s), rtol=1e-9)
    np.testing.assert_allclose(response[1, 0], np.polyval(fnum, s) / np.polyval(fden, s), rtol=1e-9)
    # the force is what the specimen needs to move as it does: me x'' + ce x' + ke x
    np.testing.assert_allclose(response[1, 0], response[0, 0] * (p.me * s**2 + p.ce * s + p.ke), rtol=1e-9)


@pytest.mark.parametrize("p", PLANTS)
def test_dc_gain(p):
    A, B, C, D = hy.state_space(p)
    dc = control.dcgain(control.ss(A, B, C, D))
    expected = p.gain * p.a1b0 / (p.ke * p.a3 * p.b2 + p.a1b0)
    assert dc[0, 0] == pytest.approx(expected, rel=1e-9)
    assert dc[1, 0] == pytest.approx(expected * p.ke, rel=1e-9)


def test_nominal_values_are_the_papers():
    p = HydraulicParams()
    assert (p.a1b0, p.a2, p.a3, p.b1, p.b2, p.me, p.ce, p.ke, p.gain) == (
        2.13e13, 4.23e6, 3.3, 425.0, 1.0e5, 29.1, 114.6, 1.19e6, 1.0)
    assert hy.coefficients(p)[0] / hy.coefficients(p)[1][-1] == pytest.approx(0.9819, abs=1e-4)
    assert HydraulicParams.package().ce == pytest.approx(2 * 0.0097 * math.sqrt(1.19e6 * 29.13))


def test_discretization_is_the_exact_zoh():
    p = HydraulicParams()
    ad, bd, c, d = hy.discretize(p, hy.FS)
    ref = control.c2d(control.ss(*hy.state_space(p)), 1 / hy.FS, method="zoh")
    np.testing.assert_allclose(ad, ref.A, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(bd, ref.B, rtol=1e-9, atol=1e-12 * np.abs(ref.B).max())


def _run_card(card, volts, channels=(hy.AI_DISPLACEMENT, hy.AI_FORCE)):
    """Write volts[k] after read k (the loop's pattern); return the readings (k, channel)."""
    card.start_clock(card.fs, list(channels), [], [])
    out = []
    for v in volts:
        ai, _, _ = card.read_sample()
        out.append(list(ai))
        card.write_analog([hy.AO_COMMAND], [float(v)])
    return np.array(out)


@pytest.mark.parametrize("latency", [0, 1])
@pytest.mark.parametrize("p", [HydraulicParams(), HydraulicParams(gain=hy.PACKAGE_GAIN)])
@pytest.mark.parametrize("shape", ["step", "sine"])
def test_card_samples_follow_the_discretized_plant(latency, p, shape):
    n = 2048
    k = np.arange(n)
    volts = np.where(k >= 10, 0.35, 0.0) if shape == "step" else 0.3 * np.sin(2 * np.pi * 7.0 * k / hy.FS)
    card = HydraulicCard(params=p, noise_v=0.0, latency=latency)
    ai = _run_card(card, volts)
    # D/A codes, then the value written after read k acts over sample k (latency 0) or k + 1 (latency 1)
    applied = np.floor(volts / LSB + 0.5) * LSB * hy.DISPLACEMENT_M_PER_V
    u = np.concatenate([np.zeros(latency), applied])[:n]
    sysd = control.c2d(control.ss(*hy.state_space(p)), 1 / hy.FS, method="zoh")
    y = control.forced_response(sysd, T=k / hy.FS, U=u).outputs
    np.testing.assert_allclose(ai[:, 0], y[0] / hy.DISPLACEMENT_M_PER_V, atol=0.51 * LSB)
    np.testing.assert_allclose(ai[:, 1], y[1] / hy.FORCE_N_PER_V, atol=0.51 * LSB)
    assert np.ptp(ai[:, 0]) > 0.2 and np.max(np.abs(ai[:, 1])) < hy.RANGE_V - LSB  # moved, within range
    truth = card.truth()
    assert truth["time"] == pytest.approx((n - 1) / hy.FS)
    assert truth["displacement"] / hy.DISPLACEMENT_M_PER_V == pytest.approx(ai[-1, 0], abs=0.51 * LSB)


def test_card_rediscretizes_at_another_rate():
    card = HydraulicCard(noise_v=0.0, latency=0)
    card.start_clock(1000.0, [0], [], [])
    card.read_sample()
    card.write_analog([0], [1.0])
    for _ in range(1000):
        (v,), _, _ = card.read_sample()
    dc = hy.coefficients()[0] / hy.coefficients()[1][-1]
    assert card.t == pytest.approx(1.0)
    assert v == pytest.approx(dc, abs=1e-3)  # settled at the DC gain after 1 s


def test_card_noise_is_seeded_and_of_the_stated_rms():
    a = _run_card(HydraulicCard(seed=3), np.zeros(20000))
    b = _run_card(HydraulicCard(seed=3), np.zeros(20000))
    c = _run_card(HydraulicCard(seed=4), np.zeros(20000))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert np.std(a, axis=0) == pytest.approx([hy.NOISE_V, hy.NOISE_V], rel=0.03)
    assert abs(np.mean(a)) < 5 * hy.NOISE_V / math.sqrt(20000)
    codes = a / LSB
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-6)  # 18-bit codes


def test_card_converters_and_contract():
    card = HydraulicCard(noise_v=0.0, latency=0)
    with pytest.raises(CardError, match="outside"):
        card.write_analog([0], [3.9])
    with pytest.raises(CardError, match="outside"):
        card.write_analog([0], [math.nan])
    with pytest.raises(CardError, match="not running"):
        card.read_sample()
    card.start_clock(hy.FS, [0, 1, 2], [0], [0])
    card.read_sample()
    card.write_analog([0], [3.5])  # 27.6 mm: the force is far beyond the load cell's 4165 N
    for _ in range(4096):
        ai, enc, di = card.read_sample()
    assert ai[1] == (2**17 - 1) * LSB and ai[2] == 0.0  # the top code and enc == [0] and di == [0]
    assert card.truth()["force"] > hy.RANGE_V * hy.FORCE_N_PER_V
    assert card.read_digital([0, 1]) == [0, 0]
    card.stop_clock()
    card.close()
    with pytest.raises(CardError, match="closed"):
        card.write_analog([0], [0.0])


def test_card_watchdog_forces_its_state_and_refuses_writes():
    card = HydraulicCard(noise_v=0.0, latency=1)
    card.watchdog_set_expiration_state([0], [0.0], [], [])
    card.start_clock(hy.FS, [0], [], [])
    card.read_sample()
    card.watchdog_start(10 / hy.FS)
    card.write_analog([0], [1.0])
    for _ in range(5):
        assert card.watchdog_reload()
        card.read_sample()
    for _ in range(11):  # no reload: expires 10 samples after the last one
        card.read_sample()
    assert card.watchdog_expired and not card.watchdog_reload()
    assert card.truth()["command"] == 0.0
    with pytest.raises(CardError) as info:
        card.write_analog([0], [0.5])
    assert info.value.error_code == WATCHDOG_EXPIRED_CODE
    card.watchdog_clear()
    card.write_analog([0], [0.5])


def test_parameters_are_checked():
    with pytest.raises(TwinError, match="me"):
        HydraulicParams(me=-1.0)
    with pytest.raises(TwinError, match="ke"):
        HydraulicParams(ke=math.nan)
    with pytest.raises(TwinError, match="latency"):
        HydraulicCard(latency=2)
    with pytest.raises(TwinError, match="params"):
        HydraulicCard(params={"me": 29.1})


def test_perturbed_plants_are_reproducible_by_seed():
    assert hy.perturbed_plants(20, seed=7) == hy.perturbed_plants(20, seed=7)
    assert hy.perturbed_plants(20, seed=7) != hy.perturbed_plants(20, seed=8)
    assert HydraulicParams().perturbed(11) == HydraulicParams().perturbed(np.random.default_rng(11))


def test_perturbed_plants_spread_as_published():
    n = 4000
    plants = hy.perturbed_plants(n, seed=2)
    nominal = HydraulicParams()
    for name, sd in hy.STD_DEV.items():
        values = np.array([getattr(p, name) for p in plants])
        assert np.std(values, ddof=1) == pytest.approx(sd, rel=0.05)  # std error of a std: 1.1 %
        assert abs(np.mean(values) - getattr(nominal, name)) < 4 * sd / math.sqrt(n)
    for name in ("a1b0", "a2", "me", "ce", "gain"):
        assert {getattr(p, name) for p in plants} == {getattr(nominal, name)}


def test_twenty_perturbed_plants_are_stable():
    for p in hy.perturbed_plants(20, seed=0):
        poles = np.roots(hy.coefficients(p)[1])
        assert np.all(poles.real < 0), p
