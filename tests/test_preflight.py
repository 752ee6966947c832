"""The whole-test preflight: its predicted peaks bound what the twin measures, and a refusal names the scale.

Independent truth: the twin's own run of the same test (the peaks the rig's
interlocks watch).  The bundle is designed from a building near the twin's and the datasheet
drive, with the twin's accelerometer noise, and run on varied twin units:
the unit differs from the design as another rig does, and the bundle states
that spread (``uncertainty.response``).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

pytest.importorskip("scipy")

from rths_design.bundles import build_test_bundle
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.cart import CartDriveModel
from rths_runtime.bundle import loads_test_bundle
from rths_runtime.errors import TestError
from rths_runtime.loops import open_test_rig, run_test
from rths_runtime.loops.preflight import (CONFIDENCE, PREFLIGHT_MARGIN, SCALE_RTOL, check_test_feasible,
                                          preflight, run_peak_factor)

FS = 1000.0
#: Twin's accelerometer noise, m/s^2 rms per sample (0.002 V at 1 g/V): what rths bundle --noise-from reads.
TWIN_NOISE = 0.002 * 9.80665


def _building():
    # a two-story building near the twin's (1.32 / 3.58 Hz, 1-2 % damping), as rths building would give it
    return ShearBuilding(masses=[3.18, 2.50], stiffness=[470.0, 630.0], damping=[1.4, 0.75])


def _bundle(washout_hz=0.2, noise=TWIN_NOISE, coulomb=0.0, force_loop=False):
    # the building is near the twin's, not identified on the varied unit it runs on: its response spread is
    # stated as such (30 %: the unit's stiffnesses and masses vary by up to 10 %, its modes by about 5 %)
    cart = dataclasses.replace(CartDriveModel.nominal(n_weights=2), coulomb=coulomb)
    doc = build_test_bundle(2, _building(), 1, FS, delays={"sensor": 0.0045}, compensators={"mass": "auto"},
                            cart=cart, rig_floor_mass=1.85, cart_mass=0.65,
                            washout_hz=washout_hz, uncertainty={"accel_noise": noise, "response": 0.3},
                            force_loop=force_loop)
    return loads_test_bundle(json.dumps(doc))


def _motion(seed=0, n=20000):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    env = np.sin(np.pi * t / t[-1]) ** 2
    x = env * sum(a * np.sin(2 * np.pi * f * t + p) for a, f, p in
                  zip(rng.uniform(0.5, 1.0, 4), (1.1, 1.4, 2.5, 3.6), rng.uniform(0, 2 * np.pi, 4)))
    return 0.01 * x / np.max(np.abs(x))


def test_peak_factor_is_rice_level():
    # white noise through a first-order low-pass: the factor grows with the run's length, never below 3 sigma
    a = math.exp(-2 * math.pi * 1.0 / FS)
    h = [a ** k for k in range(5000)]
    short, long = run_peak_factor(h, FS, 1.0, CONFIDENCE), run_peak_factor(h, FS, 100.0, CONFIDENCE)
    assert CONFIDENCE <= short < long
    # Rice: the level u with 2 nu0 T exp(-u^2/2) = P(3 sigma)
    s0 = sum(v * v for v in h)
    s1 = sum((h[k] - h[k - 1]) ** 2 for k in range(1, len(h))) * FS * FS
    nu0 = math.sqrt(s1 / s0) / (2 * math.pi)
    assert 2 * nu0 * 100.0 * math.exp(-long ** 2 / 2) == pytest.approx(math.erfc(CONFIDENCE / math.sqrt(2)), rel=1e-9)


def test_refusal_names_the_largest_passing_scale():
    bundle = _bundle()
    x = _motion()
    plan = preflight(bundle, (x * 10).tolist())
    assert not plan.accepted and 0 < plan.max_scale < 1
    with pytest.raises(TestError, match=r"largest scale that passes is [0-9.]+ times this one") as err:
        check_test_feasible(bundle, (x * 10).tolist())
    assert f"{plan.max_scale:.3g}" in str(err.value)
    # the scale it names passes, and a little more does not (the prediction is linear in the motion)
    assert preflight(bundle, (x * 10 * plan.max_scale * 0.999).tolist()).accepted
    assert not preflight(bundle, (x * 10 * plan.max_scale * 1.01).tolist()).accepted
    text = plan.text()
    for name in ("table_stroke", "cart_stroke", "cart_voltage", "floor1_acc"):
        assert name in text
    assert "REFUSED" in text


def test_the_scale_returned_is_the_largest_that_passes():
    # the cart stroke binds: the row that is not linear in the motion (the friction mismatch saturates), so
    # the largest passing scale is solved for, not extrapolated from the motion's own prediction
    bundle = _bundle()
    x = _motion(3)
    plan = preflight(bundle, x.tolist())
    assert plan.binding == "cart_stroke" and 0 < plan.max_scale < math.inf
    scale = plan.max_scale
    at = preflight(bundle, (x * scale).tolist())
    assert at.accepted
    assert not preflight(bundle, (x * scale * (1 + SCALE_RTOL)).tolist()).accepted
    # the same answer from the scaled motion, and the printed verdict says it
    assert at.max_scale == pytest.approx(1.0, abs=SCALE_RTOL)
    assert f"the largest scale that passes is {scale:.4g} times this motion" in plan.text()
    # the stroke is the worst corner run's (named), never below the trajectory with its gain spread
    row = plan.row("cart_stroke")
    assert row["predicted"] >= (1 + row["spread"]) * row["nominal"] and row["corner"]


@pytest.mark.parametrize("coulomb", [0.0, 0.3])
def test_the_cart_rows_are_the_plain_search(coulomb):
    # independent truth: the worst level over every corner run, each run built sample by sample and bisected
    # on its own, and the plain bisection that runs the row's verdict at every step; the preflight's rows skip
    # the runs that cannot be the worst and start the search from the secant method (with a Coulomb-friction
    # mismatch the runs are not linear in the scale)
    from rths_runtime.loops import preflight as pf
    from rths_runtime.loops.cartcheck import CartCheck, _stretches, scaled_row
    from rths_runtime.loops.exceedance import expected_crossings, level_with_probability
    from rths_runtime.rig import TripLimits

    bundle = _bundle(coulomb=coulomb)
    x = _motion(3).tolist()
    plan = preflight(bundle, x)
    unc = pf._uncertainty(bundle)
    a1 = pf.simulate_reference(bundle, pf.ground_from_displacement(x, FS)[0])["a1"]
    limit = TripLimits().cart_stroke
    cart = CartCheck(bundle, a1, unc, limit, TripLimits().cart_voltage, pf.R2_SETTLE, CONFIDENCE)
    assert (cart.fric_force > 0) == (coulomb > 0)
    e_c = cart._friction(1.0)
    runs = [cart.centre] + [[p + sc * c for p, c in zip(path, e_c)] for path in cart.paths.values() for sc in (-1, 1)]
    levels = [level_with_probability(_stretches(r, cart.stride), cart.dt, cart.sigma, cart.sigma_dot,
                                     cart.probability) for r in runs]
    row = plan.row("cart_stroke")
    assert row["predicted"] == max(levels)
    assert row["corner"] == cart.runs[levels.index(max(levels))][0]
    for name, at, passes in (("cart_stroke", cart.stroke_row, cart.stroke_passes),
                             ("cart_voltage", cart.voltage_row, None)):
        plain = scaled_row(name, plan.row(name)["unit"], at, plan.row(name)["limit"], PREFLIGHT_MARGIN,
                           passes, cart.stroke_estimate if passes else None)
        assert plan.row(name) == plain
    # the count stopped early gives the same verdict
    path = _stretches(runs[1], cart.stride)
    for level in (0.9 * max(levels), max(levels)):
        full = expected_crossings(path, cart.dt, level, cart.sigma, cart.sigma_dot)
        part = expected_crossings(path, cart.dt, level, cart.sigma, cart.sigma_dot, stop=cart.probability)
        assert (part > cart.probability) == (full > cart.probability)


def test_no_stated_noise_still_solves_the_scale():
    # an accelerometer noise stated as 0: no wander, the stroke is the corner runs' own peak (the still level's
    # bisection used to run for ever on a path of zeros)
    bundle = _bundle(noise=0.0)
    x = _motion(3)
    plan = preflight(bundle, x.tolist())
    assert plan.row("cart_stroke")["wander_rms"] == 0.0 and 0 < plan.max_scale < math.inf
    assert preflight(bundle, (x * plan.max_scale).tolist()).accepted
    assert not preflight(bundle, (x * plan.max_scale * (1 + SCALE_RTOL)).tolist()).accepted


def test_noise_alone_can_fill_the_stroke():
    # the 0.1 Hz washout turns the accelerometer's noise into a cart wander that the preflight must not ignore
    assert preflight(_bundle(washout_hz=0.1), np.zeros(20000).tolist()).row("cart_stroke")["fixed"] > \
        2 * preflight(_bundle(washout_hz=0.2), np.zeros(20000).tolist()).row("cart_stroke")["fixed"]


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_predicted_peaks_bound_the_twin(seed):
    # Realization 2 as the campaign runs it, the cart force loop on: the measured floor-1 peak is 0.98-1.14 times
    # the reference's on units 1-4 (the bundle states 30 %).  In drive mode with the datasheet drive the same units
    # measured 1.16-1.59 times it, and with each unit's true building the cart reached 73.7 mm against 71.9 mm
    # predicted (unit 3 tripped): a unit's drive is not within the 5 % drive spread the preflight assumes when a
    # bundle does not state one (it names those as "stated, not identified").
    bundle = _bundle(force_loop=True)
    x = _motion(seed)
    scale = 0.999 * preflight(bundle, x.tolist()).max_scale
    assert scale > 0
    plan = preflight(bundle, (x * scale).tolist())
    assert plan.accepted
    rig = open_test_rig("twin:bottom:variation=0.1", bundle, seed=seed)
    try:
        run = run_test(rig, bundle, (x * scale).tolist())
    finally:
        rig.card.close()
    assert not run["tripped"], run["reason"]
    peaks = run["peaks"]
    for name, measured in (("table_stroke", peaks["table_pos"]), ("cart_stroke", peaks["cart1_pos"]),
                           ("floor1_acc", peaks["floor1_acc"]), ("table_acc", peaks["table_acc"])):
        row = plan.row(name)
        assert measured <= row["predicted"], (name, measured, row)
        assert row["predicted"] <= row["allowed"] <= (1 - PREFLIGHT_MARGIN) * row["limit"] + 1e-12


def test_moving_barrier_crossings_bound_a_monte_carlo():
    # the cart row's statement (rths_runtime.loops.exceedance): E[N] of |P + n| crossing L, n a slow Gaussian
    # wander; against the analytic stationary count and a Monte Carlo of the same process
    from rths_runtime.loops.exceedance import expected_crossings, level_with_probability

    fs, n_t = 100.0, 2000
    a = math.exp(-2 * math.pi * 0.2 / fs)  # a smooth wander (two first-order stages at 0.2 Hz), unit rms
    h1 = a ** np.arange(4000)
    h = np.convolve(h1, h1)[:4000]
    h /= math.sqrt(np.sum(h * h))
    sigma_dot = math.sqrt(np.sum(np.diff(h) ** 2) * fs * fs / np.sum(h * h))
    nu0 = sigma_dot / (2 * math.pi)
    flat = expected_crossings([0.0] * n_t, 1 / fs, 3.0, 1.0, sigma_dot)
    assert flat == pytest.approx(2 * nu0 * (n_t - 1) / fs * math.exp(-4.5), rel=1e-9)
    t = np.arange(n_t) / fs
    path = 2.0 * np.exp(-((t - 10) / 2) ** 2) * np.sin(2 * np.pi * 1.3 * t)  # a motion's burst, 1.3 Hz
    level = level_with_probability(path.tolist(), 1 / fs, 1.0, sigma_dot, 0.01)
    assert 2.0 < level < 2.0 + 3.0  # less than the burst's peak plus the wander's run extreme
    rng = np.random.default_rng(0)
    runs = 4000
    from scipy import signal

    e = rng.standard_normal((runs, n_t + 4000))
    w = signal.lfilter(h, [1.0], e, axis=1)[:, 4000:]  # started long before: stationary
    hits = np.mean(np.max(np.abs(path + w), axis=1) >= level)
    assert hits <= 0.01 * 1.3  # the bound holds (Monte Carlo sd ~ 0.0016)
    assert hits > 0.002  # and it is not a worst case by orders of magnitude
