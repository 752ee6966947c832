"""Identification and compensation of the table, the accelerometers and cart 1 on the twin, measured.

Step 4 of the demo: :func:`rths_design.compensation.twin_check.check_twin`
identifies each channel with BLWN, fits ``G(s) e^{-s tau}``, designs the
convex-optimal compensator, writes it as a filter bundle and verifies it in
a new run; the fits it returns are the plants the stability step's loop
models use.  Tolerances over 0.5-10 Hz: :data:`TOLERANCE`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TOLERANCE", "TwinCompensation", "compensate_twin", "fit_warnings", "meets_tolerance",
           "step_compensation"]

#: Compensation tolerances over 0.5-10 Hz: dB, deg, ms.
TOLERANCE = {"gain_db": 0.5, "phase_deg": 3.0, "delay_ms": 0.5}


@dataclass
class TwinCompensation:
    """What :func:`compensate_twin` computed.

    Attributes
    ----------
    checks : dict
        :func:`~rths_design.compensation.twin_check.check_twin`'s result, per channel.
    fits : dict
        Channel -> the fit ``G(s) e^{-s tau}`` its compensator was designed from.
    compensators : dict
        Channel -> the continuous (convex-optimal) compensator.
    cart_drive : dict or None
        The identified cart drive (``CartDriveFit`` fields), when cart 1 was checked.
    """

    checks: dict
    fits: dict
    compensators: dict
    cart_drive: dict | None


def compensate_twin(bundles, *, seed=0, duration=30.0, channels=None, variation=0.0):
    """Identify, compensate and verify the twin's channels; filter bundles written to ``bundles``.

    Parameters
    ----------
    bundles : Path
        Folder of the filter bundles (``<channel>.json``), created.
    seed : int
        Seed of the twin.
    duration : float
        Length of each run, s.
    channels : list of str, optional
        Subset of :data:`~rths_design.compensation.twin_check.CHANNELS`.
    variation : float
        The twin unit's variation (0: the nominal twin).

    Returns
    -------
    TwinCompensation
    """
    from rths_design.compensation.twin_check import check_twin

    bundles.mkdir(parents=True, exist_ok=True)
    res = check_twin(seed=seed, duration=duration, workdir=bundles, channels=channels, variation=variation)
    fits = {ch: r["fit"] for ch, r in res.items()}
    comps = {ch: r["id"]["C_convex"] for ch, r in res.items()}
    drive = res.get("cart1_pos", {}).get("cart_drive")
    return TwinCompensation(res, fits, comps, drive)


def fit_warnings(fit, band):
    """Lightly damped fitted poles (damping < 0.05) outside ``band`` (Hz): extrapolation artefacts.

    Such a pair fits the in-band phase as well as a delay does, but it puts a
    resonance where no data was taken, which the loop models then take at
    face value.

    Parameters
    ----------
    fit : DelayedPlant
        A fit with a transfer function ``tf``.
    band : (float, float)
        The identified band, Hz.

    Returns
    -------
    list of str
    """
    poles = np.roots(np.ravel(fit.tf.den[0][0]))
    out = []
    for p in poles[np.imag(poles) >= 0]:
        f_hz, zeta = abs(p) / (2 * np.pi), -p.real / abs(p)
        if zeta < 0.05 and not band[0] <= f_hz <= band[1]:
            out.append(f"pole at {f_hz:.1f} Hz with damping {zeta:.2g}, outside the identified "
                       f"{band[0]:g}-{band[1]:g} Hz")
    return out


def meets_tolerance(res):
    """Whether residuals (``gain_db``, ``phase_deg``, ``delay_ms``) are within :data:`TOLERANCE`.

    Parameters
    ----------
    res : dict
        Residuals over the band (``Residuals.as_dict()``).

    Returns
    -------
    bool
    """
    return bool(res["gain_db"] <= TOLERANCE["gain_db"] and res["phase_deg"] <= TOLERANCE["phase_deg"]
                and abs(res["delay_ms"]) < TOLERANCE["delay_ms"])


def step_compensation(ctx):
    """Step 4: identify and compensate table, accelerometers and cart 1; bundles under ``out/bundles``.

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps; sets
        ``results["fits"]``, ``results["compensators"]`` and, when identified,
        ``results["cart_drive"]``.

    Returns
    -------
    section : dict
        Its summary section (see :mod:`rths_design.workflows.demo` for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    from rths_design.compensation.twin_check import CHANNELS, plot_results

    duration = 15.0 if ctx.quick else 30.0
    bundles = ctx.out / "bundles"
    ctx.log(f"  BLWN {duration:.0f} s per run, identification + verification, channels "
            + ", ".join(CHANNELS))
    comp = compensate_twin(bundles, seed=ctx.seed, duration=duration)
    res = comp.checks
    channels, rows = {}, []
    for ch, r in res.items():
        fit = comp.fits[ch]
        u, c = r["uncompensated"], r["compensated"]
        warnings = fit_warnings(fit, (0.5, 10.0))
        for w in warnings:
            ctx.log(f"  {ch:<11} fit: {w}")
        ok = meets_tolerance(c)
        channels[ch] = {
            "fit_warnings": warnings,
            "run": r["run"], "kind": CHANNELS[ch][1], "bundle": str(bundles / f"{ch}.json"),
            "fit_delay_ms": r["fit_delay_ms"], "fit_source": "check_twin",
            "fit_rms_db": fit.report.get("rms_db"), "fit_rms_deg": fit.report.get("rms_deg"),
            "fit": {"num": np.ravel(fit.tf.num[0][0]), "den": np.ravel(fit.tf.den[0][0]), "delay_s": fit.delay},
            "compensator": {"zeros_rad_s": [[z.real, z.imag] for z in r["id"]["C_convex"].z],
                            "poles_rad_s": [[p.real, p.imag] for p in r["id"]["C_convex"].p],
                            "gain": r["id"]["C_convex"].k},
            "uncompensated": u, "compensated": c, "predicted": r["predicted"],
            "hf_gain_db": r["hf_gain_db"], "min_coherence": r["min_coherence"],
            "meets_tolerance": ok,
        }
        rows.append([ch, CHANNELS[ch][1], u["gain_db"], u["phase_deg"], u["delay_ms"], c["gain_db"],
                     c["phase_deg"], c["delay_ms"], r["hf_gain_db"], r["min_coherence"],
                     "yes" if ok else "NO", "; ".join(warnings) or "-"])
        ctx.log(f"  {ch:<11} compensated {c['gain_db']:.2f} dB / {c['phase_deg']:.2f} deg / "
                f"{c['delay_ms']:.3f} ms ({'meets' if ok else 'misses'} the tolerance)")
    ctx.results["fits"], ctx.results["compensators"] = comp.fits, comp.compensators
    drive = comp.cart_drive
    if drive is not None:
        ctx.results["cart_drive"] = drive
        ctx.log(f"  cart drive identified: {drive['force_per_volt']:.4g} N/V, damping {drive['damping']:.4g} N s/m, "
                f"Coulomb {drive['coulomb']:.3g} N (r^2 {drive['r2']:.4f})")
    section = {
        "duration_s": duration, "bundles": str(bundles), "tolerance": TOLERANCE,
        "band_hz": [0.5, 10.0], "channels": channels, "cart_drive": drive,
        "tables": [{"title": "Residuals over 0.5-10 Hz, measured on the twin (worst |gain| dB, worst "
                             "|phase| deg, fitted delay ms); tolerance +/-0.5 dB, +/-3 deg, |delay| < 0.5 ms",
                    "columns": ["channel", "kind", "uncomp. dB", "uncomp. deg", "uncomp. ms", "comp. dB",
                                "comp. deg", "comp. ms", "HF gain (dB)", "min coherence", "meets",
                                "fit warnings"],
                    "rows": rows}],
    }
    plot_results(res, ctx.out / "compensation.png")
    return section, {"compensation": "compensation.png"}
