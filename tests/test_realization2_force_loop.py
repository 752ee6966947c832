"""Realization 2's cart force loop: the cart's accelerometer closes the loop on the force the cart applies.

Judged as the issue asks: NRMSE of both floors (floor 1 the accelerometer, floor 2 the numerical story aligned
by ``num_time_lag``) after a zero-phase 20 Hz low-pass, against the same twin unit's full-structure test played
with the same table command, with the drive model's ``alpha`` or ``beta`` off by 5 %.  The bundle is built from
the unit's own truth (structure, masses, sensor delay: what a perfect identification would give), so that only
the drive model is wrong.  Measured figures: docs/rths-loops.md, "Cart force loop".  The target itself (10 %
with the identified drive off by 5 %, on the matrix's units and motions, through the campaign's identification)
is tests/test_campaign_matrix.py's ``test_realization2_with_the_drive_model_off_by_five_percent``.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from rths_design.bundles import build_test_bundle
from rths_design.evaluation import lowpassed_nrmse
from rths_design.stability import realization2
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.cart import CartDriveModel
from rths_design.sysid.excitation import blwn
from rths_design.workflows.twin_truth import twin_cart_plant
from rths_runtime import rig as R
from rths_runtime.bundle import loads_test_bundle
from rths_runtime.bundle.seal import seal
from rths_runtime.errors import BundleError
from rths_runtime.log import read_record
from rths_runtime.loops import R2_SETTLE, Realization2Step, run_playback, run_test
from rths_runtime.twin.card import TwinCard

FS = 1000.0
UNITS = (1, 2, 3)
PERTURBATIONS = ((0.0, 0.05), (0.0, -0.05), (0.05, 0.0), (-0.05, 0.0))  # (alpha, beta) relative errors


def unit_bundle(params, d_alpha=0.0, d_beta=0.0, force_loop=True):
    """R2 bundle from the unit's truth, the drive model's alpha and beta off by the given fractions."""
    p = params
    m1, m2 = p.full_floor_masses()
    building = ShearBuilding([m1, m2], [p.k1, p.k2], [p.c1, p.c2])
    emf = p.cart_force_per_volt * p.cart_emf_per_speed
    beta = (p.cart_viscous + emf) * (1 + d_beta)
    drive = CartDriveModel(p.cart_mass, p.cart_force_per_volt * (1 + d_alpha), emf, beta - emf, p.cart_coulomb)
    delay = 2 * p.accel_zeta[1] / (2 * np.pi * p.accel_bandwidth[1])
    # the cart's accelerometer is a unit of its own (its delay differs from floor 1's by up to 0.5 ms on these
    # units, a lag of the whole applied force), and floor 1's sensitivity is the unit's: perfectly identified
    cart_delay = 2 * p.cart_accel_zeta[0] / (2 * np.pi * p.cart_accel_bandwidth[0])
    # and so is the cart accelerometer's sensitivity: the loop tracks m_AMD times its reading (1.7 % high on unit 2)
    return build_test_bundle(2, building, 1, FS, delays={"sensor": delay}, compensators={"mass": "auto"},
                             cart=drive, rig_floor_mass=p.plate_mass, cart_mass=p.cart_mass, force_loop=force_loop,
                             cart_sensor_delay=cart_delay if force_loop else None, sensor_gain=p.accel_gain[1],
                             cart_sensor_gain=p.cart_accel_gain[0] if force_loop else None)


def test_unrolled_step_with_the_force_loop_equals_the_readable_one():
    p = TwinCard("bottom", seed=1, variation=0.1).params
    bun = loads_test_bundle(json.dumps(unit_bundle(p)))
    fast, plain = Realization2Step(bun), Realization2Step(bun, unrolled=False)
    assert "force_ref" in fast.source and fast.source.count("_force_comp_s") > 0
    rng = np.random.default_rng(2)
    for a1, v, x, ac in 0.2 * rng.standard_normal((3000, 4)):
        assert fast.step(a1, v, x, ac) == pytest.approx(plain.step(a1, v, x, ac), rel=1e-12, abs=1e-15)
        assert (fast.f_cmd, fast.f_corr, fast.f_expected) == pytest.approx(
            (plain.f_cmd, plain.f_corr, plain.f_expected), rel=1e-12, abs=1e-15)
    assert plain.f_meas == pytest.approx(bun.parameters["m_amd"] * ac)


def test_force_loop_tracks_the_reading_the_commanded_force_should_give():
    # The loop's reference is the accelerometer model fed the previous command: a step of commanded force
    # (from the mass path, a1 held constant) appears in f_expected one sample later, through H_d.
    p = TwinCard("bottom", seed=1, variation=0.1).params
    bun = loads_test_bundle(json.dumps(unit_bundle(p)))
    step = Realization2Step(bun, unrolled=False)
    exp = []
    for k in range(400):
        step.step(1.0 if k >= 10 else 0.0)
        exp.append(step.f_expected)
    assert exp[11] == 0.0 and exp[12] != 0.0  # the command of sample 10 is read from sample 12 on (latch + H_d)
    assert exp[-1] == pytest.approx(step.f_cmd, rel=0.05)


def test_bundle_refuses_an_unstable_force_loop_reference():
    p = TwinCard("bottom", seed=1, variation=0.1).params
    doc = unit_bundle(p)
    doc["cart"]["force_loop"]["reference"] = [[0.0, 1.0, 0.0, 1.0, -2.5, 1.0]]
    doc = seal({k: v for k, v in doc.items() if k != "sha256"})
    with pytest.raises(BundleError, match="cart.force_loop.reference"):
        loads_test_bundle(json.dumps(doc))


def frf_error(params, doc, f=np.linspace(0.2, 10.0, 1500)):
    """Floor-1 FRF error over 0.2-10 Hz of the drive model against the unit's full structure."""
    p = params
    m1, m2 = p.full_floor_masses()
    M = np.diag([m1, m2])
    K = np.array([[p.k1 + p.k2, -p.k2], [-p.k2, p.k2]])
    C = np.array([[p.c1 + p.c2, -p.c2], [-p.c2, p.c2]])
    ref = np.array([(2j * np.pi * fi) ** 2 * np.linalg.solve(M * (2j * np.pi * fi) ** 2 + C * 2j * np.pi * fi + K,
                                                              -M @ np.ones(2))[0] + 1 for fi in f])
    loop = realization2(cart_mode="drive", bundle=doc, plant=twin_cart_plant(p))
    closed = loop.with_delay(0.0)
    h = np.array([closed(2j * np.pi * fi)[1, 0] for fi in f])
    return float(np.sqrt(np.sum(np.abs(h - ref) ** 2) / np.sum(np.abs(ref) ** 2))), loop


@pytest.mark.parametrize("seed", UNITS[:1])
def test_drive_model_with_the_force_loop_is_stable_and_insensitive_to_the_drive_model(seed):
    # The stability tools' R2 model with the loop (exact margin of the extra floor-1 sensor delay): stable, a
    # margin above the feed-forward's, and 5 % errors of alpha or beta change the FRF error by a few points,
    # against tens of points without the loop (measured, nominal twin: 5.1 % exact, 46-78 % with the errors
    # feed-forward only; 3.5-10 % with the loop, whose exact-model figure is 6.1 % with the PD's reference
    # lagged by the latch and hold, 9.9 % without).
    p = TwinCard("bottom", seed=seed, variation=0.1).params
    base, loop = frf_error(p, unit_bundle(p))
    margin = loop.margin()
    assert not margin.neutral and margin.stable_intervals[0][0] == 0.0
    _, ff = frf_error(p, unit_bundle(p, force_loop=False))
    assert margin.tau > ff.margin().tau
    for da, db in PERTURBATIONS:
        with_loop, _ = frf_error(p, unit_bundle(p, da, db))
        without, _ = frf_error(p, unit_bundle(p, da, db, force_loop=False))
        assert abs(with_loop - base) < 0.05 and without > 0.4, (da, db, with_loop, without)


@pytest.fixture
def no_refusal(monkeypatch):
    """Run without the preflight's refusal (its prediction is still made; the rig's interlocks stay armed).

    This file measures accuracy against the drive model's error, not the preflight: on a varied unit the
    preflight's default uncertainty (no ``uncertainty`` in these bundles) refuses every R2 motion at present.
    """
    import rths_runtime.loops.testrun as testrun
    from rths_runtime.loops.preflight import preflight

    def predicted(bundle, xg, limits=None, settle=None):
        plan = preflight(bundle, xg, limits, settle)
        return {"reference": plan.reference, "preflight": plan}

    monkeypatch.setattr(testrun, "check_test_feasible", predicted)


def _pair(seed, doc, xg, tmp_path):
    full_card = TwinCard("full", fs=FS, seed=seed, variation=0.1)
    run_playback(R.Rig(full_card, "full", fs=FS, settle=0.2), list(xg), recorder=tmp_path / "full.rec")
    full = read_record(tmp_path / "full.rec")
    bun = loads_test_bundle(json.dumps(doc))
    card = TwinCard("bottom", fs=FS, seed=seed, variation=0.1)
    rig = R.Rig(card, "bottom", fs=FS, settle=R2_SETTLE, gains=bun.rig_gains())
    summary = run_test(rig, bun, list(xg), recorder=tmp_path / "r2.rec")
    assert not summary["tripped"], summary["reason"]
    rec = read_record(tmp_path / "r2.rec")
    t = np.arange(len(xg)) / FS
    a2 = np.interp(t + rec.metadata["test"]["num_time_lag"], t, np.asarray(rec.channels["num_a2"]))
    return (lowpassed_nrmse(np.asarray(rec.channels["floor1_acc"]), np.asarray(full.channels["floor1_acc"]), FS),
            lowpassed_nrmse(a2, np.asarray(full.channels["floor2_acc"]), FS))


def _check_unit(seed, d_alpha, d_beta, tmp_path):
    p = TwinCard("bottom", seed=seed, variation=0.1).params
    xg = np.asarray(blwn(30, fs=FS, seed=3, rms_acc=0.02))
    loop = _pair(seed, unit_bundle(p, d_alpha, d_beta), xg, tmp_path)
    ff = _pair(seed, unit_bundle(p, d_alpha, d_beta, force_loop=False), xg, tmp_path)
    print(f"unit {seed} alpha {d_alpha:+.0%} beta {d_beta:+.0%}: feed-forward {ff[0]:.1%} / {ff[1]:.1%}, "
          f"force loop {loop[0]:.1%} / {loop[1]:.1%}")
    assert max(loop) < 0.5 * min(ff), (loop, ff)  # the loop removes most of the drive model's error
    return loop


def test_force_loop_on_a_varied_unit_beats_the_feed_forward(tmp_path, no_refusal):
    _check_unit(UNITS[0], 0.0, 0.05, tmp_path)


@pytest.mark.long
@pytest.mark.parametrize("seed", UNITS)
@pytest.mark.parametrize("d_alpha, d_beta", PERTURBATIONS)
def test_force_loop_on_three_units_and_four_perturbations(seed, d_alpha, d_beta, tmp_path, no_refusal):
    _check_unit(seed, d_alpha, d_beta, tmp_path)




@pytest.mark.parametrize("ratio", [0.0, 0.15, 0.3])
def test_controller_is_the_tustin_map_of_the_pi_force_controller(ratio):
    """C(s) = w_c (s + beta/m) (s + w_i) / s^3 against scipy's bilinear map of the whole polynomial."""
    from scipy import signal

    from rths_design.compensation.force_loop import force_loop_controller

    fc, beta, m, fs = 20.0, 10.6, 0.64, 1000.0
    wc = 2 * np.pi * fc
    sos = np.asarray(force_loop_controller(fc, beta, m, fs, integral_ratio=ratio))
    assert sos.shape == (1 if ratio == 0 else 2, 6)
    num = np.polymul([wc, wc * beta / m], [1.0, ratio * wc] if ratio else [1.0])
    den = [1.0, 0.0, 0.0, 0.0] if ratio else [1.0, 0.0, 0.0]
    b, a = signal.bilinear(num, den, fs)
    f = np.array([0.5, 1.32, 3.58, 20.0, 100.0])
    _, h_ref = signal.freqz(b, a, worN=f, fs=fs)
    _, h = signal.sosfreqz(sos, worN=f, fs=fs)
    np.testing.assert_allclose(h, h_ref, rtol=1e-9)


@pytest.mark.parametrize("ratio", [-0.1, 0.5, float("nan")])
def test_controller_refuses_an_integral_ratio_out_of_range(ratio):
    from rths_design.compensation.force_loop import force_loop_controller
    from rths_design.errors import InputError

    with pytest.raises(InputError, match="integral_ratio"):
        force_loop_controller(20.0, 10.6, 0.64, 1000.0, integral_ratio=ratio)
