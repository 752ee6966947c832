"""System-identification benchmarks: FRF and fit speed, the fitter against
scikit-rf's VectorFitting, and (with ``--twin``) the done-when checks on the
simulated twin.

Run: ``python benchmarks/bench_sysid.py [--twin] [--quick] [--paths]`` (``--paths``: only the
twin's actuator and sensor paths, order selection and delays against ``TwinCard.path_delays()``).  Each table
prints the target, the measured figure and the ratio to a baseline measured
in the same run (scipy.signal for spectra, scikit-rf for fits).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy import signal

from rths_design.sysid.fit import RationalFit
from rths_design.sysid import FRF, estimate_frf


def _best_time(fn, repeat=3):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _row(name, target, measured, baseline=None, unit="s"):
    ratio = f"{measured / baseline:6.2f}" if baseline else "     -"
    base = f"{baseline:10.4f}" if baseline else f"{'-':>10}"
    print(f"  {name:46s} {target:>10} {measured:10.4f} {base} {ratio}  {unit}")


def _header(title):
    print(f"\n{title}")
    print(f"  {'case':46s} {'target':>10} {'measured':>10} {'baseline':>10} {'ratio':>6}")


# --------------------------------------------------------------------------
def bench_frf():
    """10 min at 1 kHz, one input, three outputs."""
    fs, n = 1000.0, 600_000
    rng = np.random.default_rng(0)
    x = rng.standard_normal(n)
    b, a = signal.butter(4, 0.02)
    ys = np.vstack([signal.lfilter(b, a, x) * g + 0.1 * rng.standard_normal(n) for g in (1.0, 2.0, 3.0)])
    t_welch, _ = _best_time(lambda: estimate_frf(x, ys, fs, nperseg=8192))

    def scipy_baseline():  # what a user would write: welch + csd + coherence per output
        out = []
        for y in ys:
            _, pxx = signal.welch(x, fs, nperseg=8192)
            _, pxy = signal.csd(x, y, fs, nperseg=8192)
            _, coh = signal.coherence(x, y, fs, nperseg=8192)
            out.append((pxy / pxx, coh))
        return out

    t_base, _ = _best_time(scipy_baseline)
    t_lpm, _ = _best_time(lambda: estimate_frf(x, ys, fs, method="lpm", band=(0.05, 20.0)), repeat=2)
    _header("FRF estimation, 10 min at 1 kHz, 3 outputs (baseline: scipy welch/csd/coherence per output)")
    _row("Welch H1 + coherence + bounds, nperseg 8192", "< 0.5", t_welch, t_base)
    _row("LPM (leakage-free), 0.05-20 Hz (12000 lines)", "< 0.5", t_lpm, t_base)


# --------------------------------------------------------------------------
def _five_mode_plant():
    """10 poles: modes at 1.3, 3.6, 7, 12, 17 Hz; a real zero; 5 ms delay."""
    f_modes = np.array([1.3, 3.6, 7.0, 12.0, 17.0])
    zeta = np.array([0.02, 0.03, 0.05, 0.08, 0.1])
    den = np.array([1.0])
    for fm, z in zip(f_modes, zeta):
        w = 2 * np.pi * fm
        den = np.convolve(den, [1, 2 * z * w, w * w])
    num = den[-1] * np.array([1 / 40.0, 1.0]) / 1.0
    return num, den, 0.005


def _noisy_frf(num, den, tau, f, rel_noise, seed):
    rng = np.random.default_rng(seed)
    s = 2j * np.pi * f
    h = np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * tau)
    var = (rel_noise * np.abs(h)) ** 2
    noisy = h + np.sqrt(var / 2) * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    return h, FRF(f, noisy[None], None, var[None], "u", ["y"])


def _errors(model, truth):
    ratio = model / truth
    return (float(np.sqrt(np.mean((20 * np.log10(np.abs(ratio))) ** 2))),
            float(np.sqrt(np.mean(np.degrees(np.angle(ratio)) ** 2))))


def _skrf_fit(f, h, n_cmplx, n_real=0):
    import skrf
    from skrf.vectorFitting import VectorFitting

    net = skrf.Network(frequency=skrf.Frequency.from_f(f, unit="hz"), s=h[:, None, None])
    vf = VectorFitting(net)
    vf.vector_fit(n_poles_real=n_real, n_poles_cmplx=n_cmplx, fit_constant=True, enforce_dc=False)
    return vf.get_model_response(0, 0, f)


def bench_fit(n_seeds=5):
    import warnings

    import rths_design.sysid.fit  # noqa: F401  (imports out of the timings)
    import control  # noqa: F401

    f = np.linspace(0.1, 20.0, 800)
    num, den, tau = _five_mode_plant()
    _header("Rational fit, 10 poles, 800 points, 1 % noise, 5 ms delay (baseline: scikit-rf VectorFitting)")
    ours_t, ours_e, vf_t, vf_e, vf2_t, vf2_e = [], [], [], [], [], []
    for seed in range(n_seeds):
        h, frf = _noisy_frf(num, den, tau, f, 0.01, seed)
        t, res = _best_time(lambda: RationalFit(n_zeros=1, n_poles=10, delay="auto").fit(frf).result_, repeat=1)
        ours_t.append(t)
        ours_e.append(_errors(res.frequency_response(f), h))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t, resp = _best_time(lambda: _skrf_fit(f, frf.response[0], 5), repeat=1)
            vf_t.append(t)
            vf_e.append(_errors(resp, h))
            t, resp = _best_time(lambda: _skrf_fit(f, frf.response[0], 10), repeat=1)
            vf2_t.append(t)
            vf2_e.append(_errors(resp, h))
    t_o, t_v, t_v2 = np.median(ours_t), np.median(vf_t), np.median(vf2_t)
    e_o, e_v, e_v2 = np.median(ours_e, axis=0), np.median(vf_e, axis=0), np.median(vf2_e, axis=0)
    _row("rths RationalFit 10 poles + delay: time", "< 1", t_o, t_v)
    _row("skrf VectorFitting 10 poles (no delay form): time", "-", t_v)
    _row("skrf VectorFitting 20 poles: time", "-", t_v2)
    _row("rths error vs true FRF (RMS dB)", "-", e_o[0], e_v[0], "dB")
    _row("rths error vs true FRF (RMS deg)", "-", e_o[1], e_v[1], "deg")
    _row("skrf 20 poles error vs true FRF (RMS dB)", "-", e_v2[0], e_v[0], "dB")
    _row("skrf 20 poles error vs true FRF (RMS deg)", "-", e_v2[1], e_v[1], "deg")
    # Noise-free, delay-free: what VectorFitting is built for (sanity of the baseline).
    h0, frf0 = _noisy_frf(num, den, 0.0, f, 0.0, 0)
    t, res = _best_time(lambda: RationalFit(n_zeros=1, n_poles=10).fit(frf0).result_, repeat=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tv, resp = _best_time(lambda: _skrf_fit(f, h0, 5), repeat=1)
    e0, ev0 = _errors(res.frequency_response(f), h0), _errors(resp, h0)
    _row("noise- and delay-free: rths time", "-", t, tv)
    _row("noise- and delay-free: rths RMS dB (baseline skrf)", "-", e0[0], ev0[0], "dB")
    print(f"  (median of {n_seeds} noise seeds; ratios are rths / skrf-10 for rows 1, 4, 5 and "
          "skrf-20 / skrf-10 for rows 6, 7.  VectorFitting's unweighted least squares spends its poles "
          "on the noisy 1.3 Hz peak: with 1 % noise it misses the 12 and 17 Hz modes.)")


# --------------------------------------------------------------------------
def _play(config, fs, table_cmd=None, cart_cmd=None, seed=0, variation=0.0, path=None):
    """Run a command on the twin (unpaced; overruns are not real-time here)."""
    from rths_design.io import load_record
    from rths_runtime import rig as _rig
    from rths_runtime.twin.card import TwinCard

    card = TwinCard(config=config, fs=fs, seed=seed, variation=variation)
    lim = _rig.TripLimits(max_overruns=10 ** 9)  # unpaced twin: compute time is not a deadline
    r = _rig.Rig(card, config, fs=fs, limits=lim, recorder=path)
    r.start()
    n = len(table_cmd if table_cmd is not None else cart_cmd)
    try:
        for k in range(n):
            r.read()
            r.write(float(table_cmd[k]) if table_cmd is not None else 0.0,
                    cart1_ref=float(cart_cmd[k]) if cart_cmd is not None else 0.0)
    finally:
        r.shutdown()
        card.close()
    return load_record(path), card


def bench_twin(tmpdir, duration=600.0):
    from rths_design.sysid.excitation import blwn
    from rths_design.sysid.frf_estimation import frf_from_record
    from rths_design.sysid.modal import ModalFit

    fs = 1000.0
    print("\nTwin done-when checks (10 min BLWN, 10 Hz cutoff; modes from LPM FRF + common-pole fit)")
    print(f"  {'case':34s} {'mode':>4} {'f true':>8} {'f id':>8} {'err %':>7} {'z true':>7} {'z id':>7} "
          f"{'err %':>7}")
    for variation, seed in ((0.0, 0), (0.1, 3), (0.1, 7)):
        rec, card = _play("full", fs, table_cmd=blwn(duration, fs=fs, cutoff=10.0, rms_acc=0.5, seed=seed),
                          seed=seed, variation=variation, path=f"{tmpdir}/full_{variation}_{seed}.rec")
        truth = card.true_modes()
        frf = frf_from_record(rec, "table_acc", ["floor1_acc", "floor2_acc"], method="lpm", band=(0.3, 8.0))
        modes = ModalFit(n_modes=2).fit(frf).modes_
        for j, m in enumerate(modes):
            ef = 100 * (m.freq_hz / truth.frequencies[j] - 1)
            ez = 100 * (m.damping / truth.damping[j] - 1)
            print(f"  {'full, variation ' + str(variation) + ', seed ' + str(seed):34s} {j + 1:4d} "
                  f"{truth.frequencies[j]:8.4f} {m.freq_hz:8.4f} {ef:7.3f} {truth.damping[j]:7.4f} "
                  f"{m.damping:7.4f} {ez:7.2f}")
        welch = frf_from_record(rec, "table_acc", ["floor1_acc", "floor2_acc"], nperseg=16384, band=(0.3, 8.0))
        wm = ModalFit(n_modes=2).fit(welch).modes_
        print(f"  {'  same, Welch 16 s segments':34s} {'1':>4} {'':8} {wm[0].freq_hz:8.4f} "
              f"{100 * (wm[0].freq_hz / truth.frequencies[0] - 1):7.3f} {'':7} {wm[0].damping:7.4f} "
              f"{100 * (wm[0].damping / truth.damping[0] - 1):7.2f}  (leakage bias)")

    bench_cart_drive(*_bench_paths(tmpdir, fs, duration / 2))


def bench_cart_drive(rec, card):
    """Cart drive parameters from a ``bottom`` record against the twin's."""
    fs = card.fs
    filt_delay = card.path_delays()["ai1"].filter_group_delay

    from rths_design.sysid.cart import CartDriveFit

    p = card.params
    kgr = p.cart_kt * p.cart_gearbox / p.cart_pinion
    true = {"force_per_volt": p.cart_amp_gain * kgr / p.cart_rm,
            "back_emf": kgr * p.cart_km * p.cart_gearbox / p.cart_pinion / p.cart_rm,
            "viscous": p.cart_viscous, "coulomb": p.cart_coulomb}
    c = rec.channels
    fit = CartDriveFit(mass=p.cart_mass, rm=p.cart_rm, latency=card.path_delays()["cart1"].pure,
                       floor_acc_delay=filt_delay).fit(
        c["ao1"], c["cart1_pos"], fs, floor_acc=c["floor1_acc"])
    print(f"\nCart drive on the twin (bottom config, same record; R^2 {fit.report_['r2']:.4f})")
    print(f"  {'parameter':20s} {'twin':>9} {'identified':>11} {'err %':>7}")
    for key, val in true.items():
        got = getattr(fit.model_, key)
        print(f"  {key:20s} {val:9.4f} {got:11.4f} {100 * (got / val - 1):7.2f}")


# --------------------------------------------------------------------------
ORDERS = [(m, n) for n in range(1, 6) for m in range(n + 1)]


def _open_loop_frf(rec, ref, u, y, nperseg=8192):
    """AO volts -> position with the loop's reference as instrument:
    ``(ref -> y) / (ref -> u)``, unbiased by the loop's fed-back noise."""
    from rths_design.sysid import FRF, frf_from_record

    both = frf_from_record(rec, ref, [y, u], nperseg=nperseg, band=(0.2, 20.0))
    hy, hu = both.response
    h = hy / hu
    var = np.abs(h) ** 2 * (both.variance[0] / np.abs(hy) ** 2 + both.variance[1] / np.abs(hu) ** 2)
    return FRF(both.freq, h[None], None, var[None], u, [y])


def _scan_rows(label, frf, truth):
    """Orders chosen by AIC and by BIC; the delay of each against the twin's."""
    from rths_design.sysid.orders import scan_orders

    rows = scan_orders(frf, ORDERS, delay="auto", n_starts=3)
    chosen = {}
    for crit in ("aic", "bic"):
        r = min(rows, key=lambda row: row[crit])
        err = (r["delay"] - truth) * 1e3
        print(f"  {label:48s} {crit.upper():>4} {r['n_zeros']}/{r['n_poles']:<3d} {r['rms_db']:7.3f} "
              f"{r['rms_deg']:8.3f} {r['delay'] * 1e3:9.3f} {truth * 1e3:7.3f} {err:+8.3f}")
        chosen[crit] = r
    return chosen


def _bench_paths(tmpdir, fs, duration):
    """Actuator and sensor paths: order from the data, delay against ``path_delays()``."""
    from rths_design.limits import CART_LIMITS
    from rths_design.sysid.excitation import blwn
    from rths_design.sysid.frf_estimation import frf_from_record

    print(f"\nTwin actuator and sensor paths over 0.2-20 Hz ({duration:.0f} s BLWN, 25 Hz cutoff), delay form; "
          f"order from the data ({len(ORDERS)} orders up to 5/5)")
    print(f"  {'path':48s} {'by':>4} {'order':5s} {'RMS dB':>7} {'RMS deg':>8} {'delay ms':>9} {'twin':>7} "
          f"{'err ms':>8}   target < 0.3 dB, < 2 deg, |err| < 0.5 ms")
    for config, acc in (("full", 0.5), ("table", 3.0)):
        # 3 m/s^2 (high-passed at 1.5 Hz to stay in the stroke) keeps the stage's inertial force well
        # above its 5 N Coulomb friction; 0.5 m/s^2 RMS is `rths excite blwn`'s default.
        extra = {"highpass": 1.5} if acc > 1 else {}
        cmd = blwn(duration, fs=fs, cutoff=25.0, rms_acc=acc, seed=1, **extra)
        rec, card = _play(config, fs, table_cmd=cmd, seed=1, path=f"{tmpdir}/table_{config}.rec")
        truth = card.path_delays()["table"].pure
        frf = frf_from_record(rec, "table_cmd", ["table_pos"], nperseg=8192, band=(0.2, 20.0))
        _scan_rows(f"table_cmd -> table_pos ({config}, {acc} m/s^2), loop", frf, truth)
        _scan_rows(f"ao0 -> table_pos ({config}), open loop", _open_loop_frf(rec, "table_cmd", "ao0", "table_pos"),
                   truth)
        if config == "full":
            x = rec.channels["table_pos"]
            a_enc = np.zeros_like(x)
            a_enc[1:-1] = (x[2:] - 2 * x[1:-1] + x[:-2]) * fs ** 2  # central: zero phase
            frf_s = estimate_frf(a_enc, rec.channels["table_acc"], fs, nperseg=8192, band=(0.2, 20.0))
            ai0 = card.path_delays()["ai0"]
            r = RationalFit(n_zeros=0, n_poles=0, delay="auto").fit(frf_s).result_
            print(f"  {'table_acc vs encoder-derived accel, 0/0':48s} {'-':>4} {'0/0':5s} {r.report['rms_db']:7.3f} "
                  f"{r.report['rms_deg']:8.3f} {r.delay * 1e3:9.3f} {ai0.filter_group_delay * 1e3:7.3f} "
                  f"{(r.delay - ai0.filter_group_delay) * 1e3:+8.3f}  (twin: pure {ai0.pure * 1e3:.1f} ms + "
                  "filter group delay 2 zeta / wn)")
    damping = {}
    for acc in (3.0, 1.0):
        cmd = blwn(duration, fs=fs, cutoff=25.0, rms_acc=acc, highpass=1.5, seed=2, limits=CART_LIMITS)
        rec_c, card_c = _play("bottom", fs, cart_cmd=cmd, seed=2, path=f"{tmpdir}/cart_paths_{acc}.rec")
        truth = card_c.path_delays()["cart1"].pure
        if acc == 3.0:
            rec, card = rec_c, card_c  # the cart-drive check below uses the larger amplitude
            frf = frf_from_record(rec_c, "cart1_cmd", ["cart1_pos"], nperseg=8192, band=(0.2, 20.0))
            _scan_rows(f"cart1_cmd -> cart1_pos (bottom, {acc} m/s^2), loop", frf, truth)
        chosen = _scan_rows(f"ao1 -> cart1_pos (bottom, {acc} m/s^2), open loop",
                            _open_loop_frf(rec_c, "cart1_cmd", "ao1", "cart1_pos"), truth)
        poles = chosen["bic"]["fit"].poles
        damping[acc] = -poles[(np.abs(poles.imag) < 1e-9) & (poles.real < -1e-3)].real
    modes = card.true_modes()  # linear structure, table held: the open-loop path's poles without friction
    linear = -modes.real_poles[modes.real_poles < -1e-3]
    print(f"  cart's real (damping) pole of the BIC fit, 1/s: {np.round(damping[3.0], 1)} at 3 m/s^2, "
          f"{np.round(damping[1.0], 1)} at 1 m/s^2; linear twin (no Coulomb friction): {np.round(linear, 1)}."
          "\n  Coulomb friction acts as an amplitude-dependent damper (describing function); the delay does not move")
    print("  twin: TwinCard.path_delays(): 1 sample latch + 1/2 sample ZOH; 'loop' paths close the servo around "
          "it,\n  'open loop' is AO volts -> position with the command as instrument")
    return rec, card


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--twin", action="store_true", help="also run the twin done-when checks (~2 min)")
    parser.add_argument("--quick", action="store_true", help="fewer noise seeds in the fit comparison")
    parser.add_argument("--paths", action="store_true",
                        help="only the twin's actuator and sensor paths (order selection, delays; ~2 min)")
    args = parser.parse_args(argv)
    if args.paths:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            _bench_paths(tmp, 1000.0, 300.0)
        return
    bench_frf()
    bench_fit(n_seeds=2 if args.quick else 5)
    if args.twin:
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:
            bench_twin(tmp)


if __name__ == "__main__":
    main()
