"""System identification on the simulated twin against the twin's own ground truth:
modes against its eigen-analysis, actuator delays against ``TwinCard.path_delays()``
(short versions of the done-when checks in benchmarks/bench_sysid.py), and the
order-selection support in rths_design/sysid/fit.py these checks rely on."""

import numpy as np
import pytest

twin_card = pytest.importorskip("rths_runtime.twin.card", reason="needs the simulated twin")

from rths_runtime import rig as _rig  # noqa: E402

from rths_design.io import load_record  # noqa: E402
from rths_design.sysid.excitation import blwn  # noqa: E402
from rths_design.sysid.frf_estimation import frf_from_record  # noqa: E402
from rths_design.sysid.modal import ModalFit  # noqa: E402


def _run_blwn(tmp_path, duration, seed, variation):
    fs = 1000.0
    card = twin_card.TwinCard(config="full", fs=fs, seed=seed, variation=variation)
    # The twin is not paced here: loop compute time is no deadline, so the overrun interlock is off.
    rig = _rig.Rig(card, "full", fs=fs, limits=_rig.TripLimits(max_overruns=10 ** 9), recorder=tmp_path / "r.rec")
    cmd = blwn(duration, fs=fs, cutoff=10.0, rms_acc=0.5, seed=seed)
    rig.start()
    try:
        for value in cmd:
            rig.read()
            rig.write(float(value))
    finally:
        rig.shutdown()
        card.close()
    return load_record(tmp_path / "r.rec"), card.true_modes()


@pytest.mark.slow
def test_lpm_poles_match_twin_true_modes_with_variation(tmp_path):
    rec, truth = _run_blwn(tmp_path, 120.0, seed=5, variation=0.1)
    frf = frf_from_record(rec, "table_acc", ["floor1_acc", "floor2_acc"], method="lpm", band=(0.3, 8.0))
    modes = ModalFit(n_modes=2).fit(frf).modes_
    np.testing.assert_allclose([m.freq_hz for m in modes], truth.frequencies[:2], rtol=5e-3)
    np.testing.assert_allclose([m.damping for m in modes], truth.damping[:2], rtol=0.2)
    np.testing.assert_allclose(np.column_stack([m.shape for m in modes]), truth.shapes[:, :2], atol=0.02)


# --------------------------------------------------------------------------
# path delays: the twin's stated ground truth, and the delays identified
# --------------------------------------------------------------------------
@pytest.mark.parametrize("extra", [0.0, 0.37e-3])
def test_path_delay_is_the_phase_lag_of_a_driven_stage(extra):
    """An AO0 sine on the frictionless bare stage: the velocity lags the
    analytical mass-damper response by exactly the stated pure delay."""
    from rths_runtime.twin import TwinParams

    fs, f, n = 1000.0, 20.0, 2000
    card = twin_card.TwinCard(config="table", fs=fs, params=TwinParams(table_coulomb=0.0))
    if extra:
        card.inject("delay", "ao0", value=extra)
    card.write_digital([1], [1])
    card.start_clock(fs, [0], [0], [0])
    vel = np.empty(n)
    for k in range(n):
        card.read_sample()
        vel[k] = card.truth()["table_vel"]
        # 0.2 V (about 50 N): DAC steps are 0.15 % of it; a cosine keeps the stage's mean velocity at 0.
        card.write_analog([0], [0.2 * np.cos(2 * np.pi * f * k / fs)])
    tau = card.path_delays()["table"].pure
    p = card.params
    t = np.arange(n) / fs
    keep = t > 0.5  # the viscous transient (1/3.9 s) has decayed to 1 %
    basis = np.column_stack([np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t), np.ones(n), t])[keep]
    a, b = np.linalg.lstsq(basis, vel[keep], rcond=None)[0][:2]
    w = 2 * np.pi * f
    mech = np.angle(1.0 / (1j * w * p.table_moving_mass + p.table_viscous))
    # a sin + b cos has phase angle(a + j b) against sin; the drive (cos) has pi/2.
    measured = -(np.angle((a + 1j * b) / 1j) - mech) / w
    assert tau == pytest.approx(1.5 / fs + extra, abs=1e-12)
    print(f"extra {extra * 1e3:.2f} ms: stated {tau * 1e6:.3f} us, measured {measured * 1e6:.3f} us")
    assert measured == pytest.approx(tau, abs=1e-6)


def test_path_delays_report_sensor_filter_apart_and_follow_fault_windows():
    card = twin_card.TwinCard(config="bottom", fs=500.0)
    card.inject("delay", "ai1", at=1.0, duration=1.0, value=2e-3)
    card.inject("delay", "enc1", at=0.0, value=0.5e-3)
    before, during = card.path_delays(t=0.5), card.path_delays(t=1.5)
    assert sorted(before) == ["ai0", "ai1", "ai3", "cart1", "table"]  # floor 2 is absent in bottom; ai3: cart 1's accelerometer
    p = card.params
    ai1 = during["ai1"]
    assert (ai1.latch, ai1.hold, ai1.pure) == (0.0, 0.0, 2e-3) and before["ai1"].pure == 0.0
    # The filter's DC group delay, from its own coefficients: -d(phase)/dw at w -> 0.
    wn, z, dw = 2 * np.pi * ai1.filter_hz, ai1.filter_zeta, 1e-3
    phase = np.angle(wn ** 2 / ((1j * dw) ** 2 + 2 * z * wn * 1j * dw + wn ** 2))
    assert (ai1.filter_hz, ai1.filter_zeta) == (p.accel_bandwidth[1], p.accel_zeta[1])
    assert ai1.filter_group_delay == pytest.approx(-phase / dw, rel=1e-6)
    cart = before["cart1"]
    assert (cart.latch, cart.hold, cart.sensor_extra) == (2e-3, 1e-3, 0.5e-3)
    assert cart.pure == pytest.approx(3.5e-3)


def _open_loop_frf(rec, ref, u, y, nperseg):
    """AO volts -> position through the loop, with the reference as instrument.

    ``(ref -> y) / (ref -> u)`` is unbiased by the feedback of the loop's noise
    (friction, quantization), which a direct ``u -> y`` estimate is not; the
    variance adds the two relative variances (first order, correlation ignored).
    """
    from rths_design.sysid.frf import FRF

    both = frf_from_record(rec, ref, [y, u], nperseg=nperseg, band=(0.2, 20.0))
    hy, hu = both.response
    h = hy / hu
    var = np.abs(h) ** 2 * (both.variance[0] / np.abs(hy) ** 2 + both.variance[1] / np.abs(hu) ** 2)
    return FRF(both.freq, h[None], None, var[None], u, [y])


ORDERS = [(m, n) for n in range(1, 5) for m in range(n + 1)]


@pytest.mark.slow
@pytest.mark.parametrize("path", ["table", "cart1"])
def test_bic_chosen_order_gives_the_twins_actuator_delay(tmp_path, path):
    """Order from the data (BIC over 0..4 zeros and 1..4 poles), then the
    fitted delay against ``TwinCard.path_delays()``: within 0.5 ms."""
    from rths_design.limits import CART_LIMITS
    from rths_design.sysid.orders import scan_orders

    fs, duration = 1000.0, 60.0
    config = "table" if path == "table" else "bottom"
    card = twin_card.TwinCard(config=config, fs=fs, seed=1)
    rig = _rig.Rig(card, config, fs=fs, limits=_rig.TripLimits(max_overruns=10 ** 9), recorder=tmp_path / "r.rec")
    # 3 m/s^2 RMS keeps the inertial force well above Coulomb friction (5 N on the stage).
    cmd = blwn(duration, fs=fs, cutoff=25.0, rms_acc=3.0, highpass=1.5, seed=1,
               **({} if path == "table" else {"limits": CART_LIMITS}))
    rig.start()
    try:
        for value in cmd:
            rig.read()
            rig.write(float(value) if path == "table" else 0.0, cart1_ref=0.0 if path == "table" else float(value))
    finally:
        rig.shutdown()
        card.close()
    truth = card.path_delays()[path].pure
    rec = load_record(tmp_path / "r.rec")
    ch = "0" if path == "table" else "1"
    frf = _open_loop_frf(rec, f"{path}_cmd", f"ao{ch}", f"{path}_pos", nperseg=8192)
    rows = scan_orders(frf, ORDERS, criterion="bic", delay="auto", n_starts=2)
    best = next(r for r in rows if r["best"])
    print(f"{path}: BIC order {best['n_zeros']}/{best['n_poles']}, {best['rms_db']:.3f} dB, "
          f"{best['rms_deg']:.3f} deg, delay {best['delay'] * 1e3:.3f} ms (twin {truth * 1e3:.3f} ms)")
    assert best["delay"] == pytest.approx(truth, abs=0.5e-3)
    assert best["rms_db"] < 0.3
    if path == "table":
        # The cart's 60 s FRF carries its Coulomb friction as noise (2.4 deg RMS measured); the 2 deg
        # target is checked on 5 min records by benchmarks/bench_sysid.py --paths (1.2 deg).
        assert best["rms_deg"] < 2.0


# --------------------------------------------------------------------------
# the order-selection support these checks rely on (rths_design/sysid/fit.py)
# --------------------------------------------------------------------------
def _mass_damper_frf(seed, rel_noise=0.02, tau=1.5e-3):
    """Force-driven mass with viscous damping, ``7 exp(-s tau) / (s (s + 10))``, 2 % complex noise."""
    from rths_design.sysid.frf import FRF

    f = np.linspace(0.2, 20.0, 162)
    s = 2j * np.pi * f
    h = 7.0 / (s * (s + 10.0)) * np.exp(-s * tau)
    var = (rel_noise * np.abs(h)) ** 2
    rng = np.random.default_rng(seed)
    noisy = h + np.sqrt(var / 2) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    return FRF(f, noisy[None], None, var[None], "u", ["y"])


def test_several_starts_recover_an_integrator_the_linear_start_misses():
    from rths_design.sysid.fit import RationalFit

    frf = _mass_damper_frf(0)
    single = RationalFit(n_zeros=0, n_poles=2, delay="auto").fit(frf).result_
    multi = RationalFit(n_zeros=0, n_poles=2, delay="auto", n_starts=3).fit(frf).result_
    assert single.report["rms_db"] > 5.0  # the regression: a lightly damped pair far above the band
    assert multi.report["cost"] < single.report["cost"]
    assert multi.report["rms_db"] < 0.2 and multi.delay == pytest.approx(1.5e-3, abs=0.1e-3)
    np.testing.assert_allclose(np.sort(multi.poles.real), [-10.0, 0.0], atol=0.2)


def test_bic_identifies_the_true_order_and_delay():
    from rths_design.sysid.orders import scan_orders

    orders = [(m, n) for n in range(1, 4) for m in range(n + 1)]
    rows = scan_orders(_mass_damper_frf(0), orders, criterion="bic", delay="auto", n_starts=3)
    best = next(r for r in rows if r["best"])
    assert (best["n_zeros"], best["n_poles"]) == (0, 2)
    assert best["delay"] == pytest.approx(1.5e-3, abs=0.05e-3)
    assert best["bic"] == min(r["bic"] for r in rows)


def test_order_selection_options_are_checked():
    from rths_design.errors import InputError
    from rths_design.sysid import RationalFit, scan_orders

    frf = _mass_damper_frf(0)
    with pytest.raises(InputError, match="criterion must be 'aic' or 'bic'"):
        scan_orders(frf, [(0, 2)], criterion="mdl")
    with pytest.raises(InputError, match="n_starts must be an integer >= 1"):
        RationalFit(n_zeros=0, n_poles=2, n_starts=0).fit(frf)
