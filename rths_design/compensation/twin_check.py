"""Measured compensation check on the simulated twin (the issue's "done when" test).

For each compensated channel of the twin (table and cart position tracking,
table and floor accelerometers):

1. an identification run with band-limited white noise, the FRF estimated
   (``rths_design.sysid.frf``) and fitted as ``G(s) exp(-s tau)``
   (``rths_design.sysid.fit``);
2. a compensator designed from the fit (convex optimum by default, the
   analytic inverse alongside), discretized (Tustin) and loaded into the
   runtime's :class:`~rths_runtime.dsp.SosFilter` through a sealed bundle;
3. a verification run with a *new* excitation: actuator compensators filter
   the command sample by sample before it is written to the rig; sensor
   compensators filter the sensor stream sample by sample; the compensated
   FRF (desired command -> position, or the twin's true acceleration ->
   compensated sensor) is estimated with ``scipy.signal.csd`` and its
   residuals over the band are reported beside the uncompensated ones.

Run ``python -m rths_design.compensation.twin_check [--variation 0.1] [--seed N]
[--plot out.png]``; it prints one row per channel.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from rths_design.compensation.convex import design_convex
from rths_design.compensation.discretize import discretize
from rths_design.compensation.export import write_compensator_bundle
from rths_design.compensation.inverse import design_inverse
from rths_design.compensation.verify import residuals
from rths_design.errors import InputError
from rths_design.sysid.frf_estimation import estimate_frf
from rths_runtime.jsonio import write_json

__all__ = ["CHANNELS", "record_run", "check_twin", "plot_results", "main"]

FS = 1000.0
BAND = (0.0, 10.0)
#: Band used for the measured residuals: the BLWN's high-pass leaves little power below 0.5 Hz.
MEASURE_BAND = (0.5, 10.0)
#: Cart excitation, m/s^2 RMS relative to the floor: large enough that the 10 Hz motion spans many
#: encoder counts (22.7 um each) and dominates the cart's Coulomb friction.
CART_RMS_ACC = 1.0
CART_HIGHPASS = 0.5  # Hz, the BLWN default
#: Band of the rational fits, Hz: past the BLWN's 10 Hz cutoff, where a smooth physical response still shows.
FIT_BAND = (0.3, 30.0)
#: channel -> (run, kind, fit orders (n_zeros, n_poles), unit, gain bound override in dB or None, fit band or
#: None for FIT_BAND).  A run is a configuration and what is excited: "bottom+cart" excites cart 1 alone (the
#: table excitation would move the floor under it and swamp its tracking FRF).
CHANNELS = {
    "table_pos": ("table", "actuator", (1, 2), "m", None, None),
    "table_acc": ("table", "sensor", (0, 2), "m/s^2", None, None),
    "floor2_acc": ("top", "sensor", (0, 2), "m/s^2", None, None),
    "floor1_acc": ("bottom", "sensor", (0, 2), "m/s^2", None, None),
    # the cart runs with the identified drive's feed-forward under its PD loop (record_run's cart_drive):
    # near unity with a 1 ms delay to 10 Hz; above the excitation its friction-dominated FRF is noise, so
    # the fit stops at 12 Hz
    "cart1_pos": ("bottom+cart", "actuator", (1, 2), "m", None, (0.3, 12.0)),
}


def _excitations(duration, seed, run):
    from rths_design.sysid.excitation import blwn

    if run.endswith("+cart"):  # cart 1 alone ("bottom" is the only configuration with a free cart)
        return np.zeros(int(round(duration * FS))), blwn(duration, fs=FS, seed=seed + 1000, rms_acc=CART_RMS_ACC, highpass=CART_HIGHPASS)
    return blwn(duration, fs=FS, seed=seed), None


def record_run(config, table_cmd, cart_cmd=None, *, seed=0, variation=0.0, table_filter=None, cart_filter=None,
               cart_drive=None):
    """Play commands on the twin and record calibrated and true signals.

    Parameters
    ----------
    config : str
        Twin configuration.
    table_cmd, cart_cmd : ndarray
        Desired table and cart position commands, m (cart: the configuration's free cart).
    seed, variation : int, float
        Twin seed and unit-to-unit variation.
    table_filter, cart_filter : SosFilter, optional
        Runtime compensators applied to the commands sample by sample.
    cart_drive : rths_design.sysid.cart.CartDriveModel, optional
        Identified cart drive: the cart's position loop then gets the
        model-based feed-forward of the written reference
        (:class:`rths_runtime.loops.CartFeedForward`), so the PD loop only
        corrects what the model misses.

    Returns
    -------
    dict of ndarray
        ``table_pos``, ``table_acc``, ``floorN_acc``, ``cartN_pos`` (sensors)
        and ``true_*`` accelerations, plus the commands as written.
    """
    from rths_runtime import rig as rig_mod
    from rths_runtime.twin.card import TwinCard

    card = TwinCard(config=config, fs=FS, seed=seed, variation=variation)
    # unpaced simulation on a shared machine: wall-clock overruns say nothing about the physics
    rig = rig_mod.Rig(card, config, fs=FS, limits=rig_mod.TripLimits(max_overruns=10**9))
    n = table_cmd.size
    cart = {"bottom": 1}.get(config)
    keys = ["table_pos", "table_acc", "floor1_acc", "floor2_acc", "cart1_pos", "cart2_pos",
            "true_table_acc", "true_floor1_acc", "true_floor2_acc", "written_table", "written_cart", "cart_volts"]
    out = {k: np.zeros(n) for k in keys}
    ff_cart = None
    if cart_drive is not None:
        from rths_runtime.loops import CartFeedForward

        ff_cart = CartFeedForward(cart_drive.mass, cart_drive.force_per_volt, cart_drive.damping,
                                  cart_drive.coulomb, FS)
    try:
        rig.start()
        for k in range(n):
            s = rig.read()
            for name in keys[:6]:
                out[name][k] = getattr(s, name)
            ref = float(table_cmd[k])
            if table_filter is not None:
                ref = table_filter.step(ref)
            cref = 0.0 if cart_cmd is None else float(cart_cmd[k])
            if cart_filter is not None and cart_cmd is not None:
                cref = cart_filter.step(cref)
            out["written_table"][k] = ref
            out["written_cart"][k] = cref
            if cart == 1:
                ff = 0.0 if ff_cart is None else ff_cart.step(cref, s.floor1_acc)
                rig.write(ref, cart1_ref=cref, cart1_ff=ff)
                out["cart_volts"][k] = rig.cart_voltage(1)
            else:
                rig.write(ref)
            # after the write (outside the timed read-to-write span); the state is still this sample's
            truth = card.truth()
            for body in ("table", "floor1", "floor2"):
                out[f"true_{body}_acc"][k] = truth[f"{body}_acc"]
    finally:
        rig.shutdown()
        card.close()
    return out


def _identify_drive(seed, variation, sensor_delay=None, duration=30.0):
    """Cart drive model from a multisine run under the PD loop (``CartDriveFit``), and its report.

    The written voltage, the cart's encoder and the floor accelerometer
    (delayed by ``sensor_delay``, s) give ``alpha``, ``beta`` and ``F_c``;
    the mass is the unit's cart as a lab's scale reads it, the latency the
    card's 1.5 samples.
    """
    from rths_design.sysid.cart import FLOOR_ACCEL_DELAY, cart_drive_test_signal, identify_drive
    from rths_runtime.twin.card import TwinCard

    delay = FLOOR_ACCEL_DELAY if sensor_delay is None else float(sensor_delay)
    cmd = cart_drive_test_signal(duration=duration, seed=seed).displacement
    run = record_run("bottom", np.zeros(cmd.size), cmd, seed=seed, variation=variation)
    # the unit's cart as a lab's scale reads it (grams; rths_design.workflows.twin_truth.weigh)
    mass = round(TwinCard(config="bottom", fs=FS, seed=seed, variation=variation).params.cart_mass, 3)
    return identify_drive(run["cart_volts"], run["cart1_pos"], FS, run["floor1_acc"], mass=mass, sensor_delay=delay)


def _pair(channel, run, table_cmd, cart_cmd):
    """(input, output) of a channel's path in a run: desired command -> position, truth -> sensor."""
    if channel == "table_pos":
        return table_cmd, run["table_pos"]
    if channel.startswith("cart"):
        return cart_cmd, run[channel]
    return run[f"true_{channel}"], run[channel]


def _fit(u, y, orders, band=FIT_BAND):
    from rths_design.sysid.fit import fit_frf
    from rths_design.sysid.frf_estimation import estimate_frf as sysid_frf

    frf = sysid_frf(u, y, FS, nperseg=4000, band=band)
    fit = fit_frf(frf, orders[0], orders[1], delay="auto", band=band)
    return fit.results_[0] if hasattr(fit, "results_") else fit


def check_twin(*, variation=0.0, seed=0, duration=30.0, max_hf_gain_db=12.0, channels=None, workdir=None):
    """Identify, compensate and verify every channel on the twin.

    Parameters
    ----------
    variation : float
        Twin unit-to-unit variation (0 = nominal, at most ``TwinParams.MAX_VARIATION``).
    seed : int
        Twin seed (the variation draw and the sensor noise).
    duration : float
        Length of each run, s.
    max_hf_gain_db : float
        Gain bound of the compensators, dB (channels with an override in
        :data:`CHANNELS` use theirs).
    channels : list of str, optional
        Subset of :data:`CHANNELS`.
    workdir : path, optional
        Where the bundles are written (a temporary folder by default).

    Returns
    -------
    dict
        channel -> ``fit`` (the fitted ``G(s) exp(-s tau)`` the compensators
        were designed from, a :class:`~rths_design.sysid.plant.DelayedPlant`),
        ``uncompensated`` and ``compensated`` residual dicts
        (measured), ``predicted`` (from the fit), ``same_frf`` (convex and
        analytic inverse under the same bound, both applied to the
        identification run's measured FRF; the inverse's entry is its error
        message when it cannot meet the bound), the fit delay and the
        measured FRFs (``f``, ``H_uncomp``, ``H_comp``) and, under ``id``, the
        identification FRF and both designs; a cart channel also has
        ``cart_drive``, the identified :class:`~rths_design.sysid.cart.CartDriveModel`
        fields (SI) with ``damping``, ``r2`` and the floor accelerometer delay used.
    """
    from rths_runtime.bundle import load_bundle

    channels = list(CHANNELS) if channels is None else list(channels)
    tmp = tempfile.TemporaryDirectory() if workdir is None else None
    folder = Path(workdir or tmp.name)
    results = {}
    try:
        by_config = {}
        for ch in channels:
            if ch not in CHANNELS:
                raise InputError(f"channel must be one of {', '.join(CHANNELS)}, got {ch!r}")
            by_config.setdefault(CHANNELS[ch][0], []).append(ch)
        sensor_delay = {}
        for run, chans in by_config.items():
            config = run.split("+")[0]
            drive = None
            if run.endswith("+cart"):
                drive, drive_report = _identify_drive(seed, variation, sensor_delay.get("floor1_acc"))
            t_id, c_id = _excitations(duration, 1, run)
            run_id = record_run(config, t_id, c_id, seed=seed, variation=variation, cart_drive=drive)
            filters, designs = {}, {}
            for ch in chans:
                _, kind, orders, unit, bound, band = CHANNELS[ch]
                bound = max_hf_gain_db if bound is None else bound
                u, y = _pair(ch, run_id, t_id, c_id)
                fit = _fit(u, y, orders, FIT_BAND if band is None else band)
                if kind == "sensor":  # its delay in the band, for the cart drive fit's floor accelerometer
                    sensor_delay[ch] = float(-np.angle(fit.frequency_response(np.array([0.5]))[0]) / (2 * np.pi * 0.5))
                C = design_convex(fit.tf, fit.delay, BAND, fs=FS, max_hf_gain_db=bound)
                # both designs on the same measured FRF (the identification run's)
                frf_id = estimate_frf(u, y, FS, nperseg=4000)
                f_id, H_id = frf_id.freq, frf_id.response[0]
                inv = {"convex_on_measured": residuals(f_id, C.frf(f_id) * H_id, MEASURE_BAND).as_dict(),
                       "f": f_id, "H_id": H_id, "C_convex": C}
                # the convex design made on that measured FRF itself (same poles and bound as the inverse)
                Cm = design_convex(fit.tf, fit.delay, MEASURE_BAND, fs=FS, max_hf_gain_db=bound, frf=(f_id, H_id))
                inv["convex_designed_on_measured"] = residuals(f_id, Cm.frf(f_id) * H_id, MEASURE_BAND).as_dict()
                try:
                    Ci = design_inverse(fit.tf, fit.delay, BAND, fs=FS, max_hf_gain_db=bound)
                    inv["inverse_on_measured"] = residuals(f_id, Ci.frf(f_id) * H_id, MEASURE_BAND).as_dict()
                    inv["C_inverse"] = Ci
                except InputError as exc:
                    inv["inverse_on_measured"] = str(exc)
                D = discretize(C, FS, BAND)
                path = write_compensator_bundle(folder / f"{ch}.json", D, ch, (ch, unit))
                filters[ch] = load_bundle(path, fs=FS).make_filter(ch)
                designs[ch] = (fit, C, inv, kind)
            t_v, c_v = _excitations(duration, 2, run)
            table_f = filters.get("table_pos")
            cart_f = next((filters[ch] for ch in chans if ch.startswith("cart")), None)
            run_un = record_run(config, t_v, c_v, seed=seed, variation=variation, cart_drive=drive)
            run_co = record_run(config, t_v, c_v, seed=seed, variation=variation, table_filter=table_f,
                                cart_filter=cart_f, cart_drive=drive)
            for ch in chans:
                fit, C, inv, kind = designs[ch]
                u_un, y_un = _pair(ch, run_un, t_v, c_v)
                u_co, y_co = _pair(ch, run_co, t_v, c_v)
                if kind == "sensor":
                    f_sensor = filters[ch]
                    f_sensor.reset()
                    y_co = np.array(f_sensor.run(y_un.tolist()))
                    u_co = u_un
                un, co = estimate_frf(u_un, y_un, FS, nperseg=4000), estimate_frf(u_co, y_co, FS, nperseg=4000)
                f, H_un, H_co, coh = un.freq, un.response[0], co.response[0], co.coherence[0]
                results[ch] = {
                    "run": run,
                    "fit": fit,
                    "fit_delay_ms": 1e3 * fit.delay,
                    "uncompensated": residuals(f, H_un, MEASURE_BAND).as_dict(),
                    "compensated": residuals(f, H_co, MEASURE_BAND).as_dict(),
                    "predicted": C.info["residuals"],
                    "same_frf": {k: inv[k] for k in ("convex_on_measured", "convex_designed_on_measured",
                                                     "inverse_on_measured")},
                    "id": inv,
                    "hf_gain_db": C.info["hf_gain_db"],
                    "min_coherence": float(coh[(f >= MEASURE_BAND[0]) & (f <= MEASURE_BAND[1])].min()),
                    "f": f, "H_uncomp": H_un, "H_comp": H_co,
                }
                if drive is not None and ch.startswith("cart"):
                    results[ch]["cart_drive"] = drive_report
    finally:
        if tmp is not None:
            tmp.cleanup()
    return results


def _table(results):
    rows = [f"{'channel':<11} {'uncompensated (dB / deg / ms)':>30} {'compensated (dB / deg / ms)':>30} "
            f"{'HF dB':>6} {'coh':>6}"]
    for ch, r in results.items():
        u, c = r["uncompensated"], r["compensated"]
        rows.append(f"{ch:<11} {u['gain_db']:>9.3f} {u['phase_deg']:>9.2f} {u['delay_ms']:>9.3f}  "
                    f"{c['gain_db']:>9.3f} {c['phase_deg']:>9.2f} {c['delay_ms']:>9.3f}  "
                    f"{r['hf_gain_db']:>6.2f} {r['min_coherence']:>6.3f}")
    return "\n".join(rows)


def main(argv=None):
    """Command-line entry: print the check's table (and optionally a JSON summary and a figure).

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments without the program name (default
        ``sys.argv[1:]``): ``--variation``, ``--seed``, ``--duration`` (s),
        ``--max-hf-gain`` (dB), ``--json FILE`` and ``--plot PNG``.

    Returns
    -------
    int
        Exit code: 0 when every channel's compensated residuals are within
        +/-0.5 dB, +/-3 degrees and 0.5 ms of delay, else 1.
    """
    p = argparse.ArgumentParser(prog="python -m rths_design.compensation.twin_check", description=__doc__.splitlines()[0])
    p.add_argument("--variation", type=float, default=0.0, help="twin unit-to-unit variation (default 0)")
    p.add_argument("--seed", type=int, default=0, help="twin seed (default 0)")
    p.add_argument("--duration", type=float, default=30.0, help="run length, s (default 30)")
    p.add_argument("--max-hf-gain", type=float, default=12.0, help="gain bound, dB (default 12)")
    p.add_argument("--json", metavar="FILE", help="write the residuals as JSON")
    p.add_argument("--plot", metavar="PNG", help="write a figure of the measured FRFs")
    args = p.parse_args(argv)
    res = check_twin(variation=args.variation, seed=args.seed, duration=args.duration,
                     max_hf_gain_db=args.max_hf_gain)
    print(f"twin seed {args.seed}, variation {args.variation:g}, band {MEASURE_BAND[0]:g}-{MEASURE_BAND[1]:g} Hz")
    print(_table(res))
    ok = all(r["compensated"]["gain_db"] <= 0.5 and r["compensated"]["phase_deg"] <= 3.0
             and abs(r["compensated"]["delay_ms"]) < 0.5 for r in res.values())
    print("PASS (+/-0.5 dB, +/-3 deg, |delay| < 0.5 ms)" if ok else "FAIL")
    print("same measured FRF (identification run), worst |C H - 1| over the band, same bound:")
    print("  convex (from the fit) / convex (designed on this FRF) / analytic inverse (from the fit)")
    for ch, r in res.items():
        inv = r["same_frf"]["inverse_on_measured"]
        inv_txt = f"{inv['worst_error']:.4f}" if isinstance(inv, dict) else f"n/a ({inv})"
        print(f"  {ch:<11} {r['same_frf']['convex_on_measured']['worst_error']:.4f} / "
              f"{r['same_frf']['convex_designed_on_measured']['worst_error']:.4f} / {inv_txt}")
    if args.json:
        write_json(args.json, {ch: {k: v for k, v in r.items() if k not in ("fit", "f", "H_uncomp", "H_comp", "id")}
                               for ch, r in res.items()}, indent=1)
    if args.plot:
        plot_results(res, args.plot)
    return 0 if ok else 1


def plot_results(res, png, title="Measured on the twin: uncompensated and compensated paths (tolerance dashed)"):
    """One figure of :func:`check_twin`'s results: per channel, the measured paths and both designs.

    Per channel (columns), gain and phase (rows) over the measured band: the
    uncompensated and the compensated path as measured in the verification
    run, and, on the identification run's measured FRF, the analytic inverse
    and the convex design under the same bound (issue: "both shown in one
    figure"); the tolerance (+/-0.5 dB, +/-3 deg) dashed.

    Parameters
    ----------
    res : dict
        :func:`check_twin`'s return value.
    png : str or Path
        Figure file.
    title : str
        Figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(res), figsize=(3.2 * len(res), 5.4), sharex=True, squeeze=False)
    for j, (ch, r) in enumerate(res.items()):
        f = np.asarray(r["f"])
        keep = (f > 0.2) & (f <= 1.05 * MEASURE_BAND[1])  # no excitation above the band
        ident = r["id"]
        f_id = np.asarray(ident["f"])
        k_id = (f_id > 0.2) & (f_id <= 1.05 * MEASURE_BAND[1])
        curves = [(f[keep], np.asarray(r["H_uncomp"])[keep], "uncompensated", "-"),
                  (f[keep], np.asarray(r["H_comp"])[keep], "compensated (convex), measured", "-")]
        if "C_inverse" in ident:
            curves.append((f_id[k_id], ident["C_inverse"].frf(f_id[k_id]) * ident["H_id"][k_id],
                           "inverse on the id FRF", ":"))
        curves.append((f_id[k_id], ident["C_convex"].frf(f_id[k_id]) * ident["H_id"][k_id],
                       "convex on the id FRF", "--"))
        for x, H, label, ls in curves:
            axes[0, j].plot(x, 20 * np.log10(np.abs(H)), ls=ls, lw=1, label=label)
            axes[1, j].plot(x, np.degrees(np.angle(H)), ls=ls, lw=1, label=label)
        for ax, tol in ((axes[0, j], 0.5), (axes[1, j], 3.0)):
            ax.axhline(tol, ls="--", c="0.5", lw=0.8)
            ax.axhline(-tol, ls="--", c="0.5", lw=0.8)
            ax.axvspan(*MEASURE_BAND, color="0.94", zorder=0)
            ax.grid(True, alpha=0.3)
        axes[0, j].set_title(ch)
        axes[0, j].set_ylim(-6, 6)
        axes[1, j].set_ylim(-60, 20)
        axes[1, j].set_xlabel("frequency (Hz)")
    axes[0, 0].set_ylabel("gain (dB)")
    axes[1, 0].set_ylabel("phase (deg)")
    axes[0, 0].legend(fontsize=6)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
