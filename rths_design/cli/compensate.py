"""``rths compensate``: design a compensator from a fit, gate it on a tolerance, export it as a filter bundle.

``rths compensate FIT.json --fs HZ --band LO HI [--method inverse|convex] [--max-hf-gain DB]
[--tolerance DB DEG] [--accept-tolerance] -o COMP.json [--json] [--plot [PNG]]`` reads a fit written by
the identification step (``G(s) exp(-s tau)``), designs the analytic inverse or the convex optimum as
the discrete filter that will run, predicts its band error on the fit and compares it with the
tolerance (default 0.5 dB and 3 degrees).  Without ``--max-hf-gain`` it picks the least gain above the
band that meets the tolerance (the automatic trade-off, up to ``--hf-ceiling``).  When the tolerance
is not met it writes nothing and exits 2 with the best it reached and the options that would reach it,
unless ``--accept-tolerance`` is given (the acceptance is recorded in the bundle).  The sealed filter
bundle records the prediction, the tolerance and whether it was met or accepted; ``rths run
--compensator`` and the runtime load it.  The margin added to the prediction is the fit's own error
over the band (:func:`rths_design.compensation.gate.fit_band_error`).

On the path the runtime can feed back (``act_cmd -> act_pos``, the servo-hydraulic actuator), a
feed-forward that misses the tolerance is followed by the feed-forward plus feedback design
(:mod:`rths_design.cli._feedback`), written when it meets the tolerance, the bundle recording which design
was chosen and why; ``--feedback`` asks for it directly, ``--no-feedback`` never.
"""

from __future__ import annotations

import math
from pathlib import Path

from rths_design.cli import emit
from rths_design.cli._feedback import add_feedback_options, run_feedback
from rths_design.cli._common import HERTZ, NONNEGATIVE, NUMBER, POSITIVE, check_band, subcommand, write_outputs

__all__ = ["register"]


def _arguments(p):
    p.add_argument("fit", metavar="FIT.json", help="fit file (rths.fit/1)")
    p.add_argument("--fs", type=POSITIVE, required=True, metavar="HZ", help="loop sample rate, Hz")
    p.add_argument("--band", type=HERTZ, nargs=2, required=True, metavar=("LO", "HI"), help="band, Hz")
    p.add_argument("--method", choices=("inverse", "convex"), default="inverse",
                   help="analytic pole-zero inverse, or the convex optimum over its discretized poles, kept only when "
                        "it tracks better in the loop (default inverse)")
    p.add_argument("--max-hf-gain", type=NUMBER, default=None, metavar="DB",
                   help="bound on the compensator's gain above --hf-start, dB (default: the least bound up to "
                        "--hf-ceiling that meets the tolerance)")
    p.add_argument("--hf-ceiling", type=NUMBER, default=20.0, metavar="DB",
                   help="highest bound the automatic trade-off may choose, dB (default 20)")
    p.add_argument("--tolerance", type=POSITIVE, nargs=2, default=[0.5, 3.0], metavar=("DB", "DEG"),
                   help="tolerance on the predicted band error: gain dB, phase deg (default 0.5 3)")
    p.add_argument("--accept-tolerance", action="store_true",
                   help="write the best design even when it misses the tolerance (recorded in the bundle)")
    p.add_argument("--hf-start", type=POSITIVE, default=None, metavar="HZ",
                   help="where the gain bound starts, Hz (default twice the band's upper edge)")
    p.add_argument("--rhp", choices=("reflect", "zpetc"), default="reflect",
                   help="treatment of right-half-plane zeros (default reflect)")
    p.add_argument("--target-delay", type=NONNEGATIVE, default=0.0, metavar="MS",
                   help="target delay of the compensated path, ms (default 0)")
    p.add_argument("--discretization", choices=("tustin", "matched", "foh", "zoh"), default="tustin",
                   help="discretization method (default tustin, pre-warped at the band edge)")
    p.add_argument("--allow-zoh", action="store_true", help="allow the zero-order hold (distorts the band)")
    p.add_argument("--apply-to", choices=("command", "sensor"), default="command",
                   help="filter the fit's input (an actuator command) or its output (a sensor); default command")
    p.add_argument("--fit-output", metavar="NAME", help="which fit of a multi-output fit file")
    p.add_argument("--name", metavar="NAME", help="filter name in the bundle (default: the filtered signal)")
    p.add_argument("--unit", metavar="UNIT", help="SI unit of the filtered signal (default from the channel name)")
    p.add_argument("-o", "--output", required=True, metavar="COMP.json", help="bundle to write")
    p.add_argument("--plot", nargs="?", const="", default=None, metavar="PNG",
                   help="write a gain/phase figure (default name: the bundle's with .png)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    add_feedback_options(p)


def _run(args):
    import sys

    from rths_design.compensation import UNITS, design_compensator, write_compensator_bundle
    from rths_design.compensation.gate import fit_band_error
    from rths_design.errors import InputError
    from rths_design.sysid.plant import DelayedPlant
    from rths_runtime.jsonio import jsonable

    band = check_band(args.band, nyquist=0.5 * args.fs)
    if getattr(args, "feedback", False):
        return run_feedback(args)
    fit = DelayedPlant.load(args.fit, args.fit_output)
    signal_name = fit.input if args.apply_to == "command" else fit.output
    unit = args.unit or UNITS.get(signal_name)
    if unit is None:
        raise InputError(f"--unit is needed: the unit of channel {signal_name!r} is not known")
    _check_unit(unit, signal_name, UNITS)
    import numpy as np

    from rths_design.cli._feedback import can_feed_back

    def feedforward(suggest):
        try:
            with np.errstate(all="ignore"):  # a degenerate design is refused by _check_design, in our words
                d = design_compensator(
                    fit.tf, fit.delay, band, args.fs, method=args.method, max_hf_gain_db=args.max_hf_gain,
                    hf_start=args.hf_start, tolerance=tuple(args.tolerance), hf_ceiling_db=args.hf_ceiling,
                    rhp=args.rhp, target_delay=args.target_delay * 1e-3, discretization=args.discretization,
                    allow_zoh=args.allow_zoh, suggest=suggest, model_error=fit_band_error(fit.report, band))
                if d.D is not None:
                    _check_design(args.fit, d.D, band)
        except InputError as exc:
            if str(exc).startswith(str(args.fit)):
                raise
            raise InputError(f"{args.fit}: {exc}") from None
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as exc:
            raise InputError(f"{args.fit}: no compensator can be designed from this fit ({exc})") from None
        return d

    feeds_back = can_feed_back(fit, args)
    # the suggestions (a search) wait until the feedback design, tried first, misses too
    design = feedforward(not args.accept_tolerance and not feeds_back[0])
    design.accepted = bool(args.accept_tolerance) and not design.met
    D = design.D
    name = args.name or signal_name
    summary = {"filter": name, "signal": signal_name, "unit": unit, "fs": args.fs, "band_hz": list(band),
               "method": args.method, "used": design.used, "discretization": args.discretization,
               "design": design.as_dict()}
    if D is not None:
        D.info["tolerance"] = design.tolerance_record()
        pred = design.predicted
        summary.update({
            "n_sections": int(D.sos.shape[0]), "max_hf_gain_db": design.bound_db,
            "hf_gain_db": D.info.get("hf_gain_db"), "residuals": D.info.get("residuals"),
            "residuals_discrete": pred.as_dict(), "equivalent_delay_ms": pred.delay_ms,
            "deviation": D.info.get("deviation") if design.used == "inverse" else None,
            "reference_inverse": D.info.get("reference_inverse"), "rhp": D.info.get("rhp"),
            "tolerance": design.tolerance_record(), "loop": design.loop,
        })
    png = None
    if args.plot is not None:
        png = Path(args.plot) if args.plot else Path(args.output).with_suffix(".png")
        summary["plot"] = str(png)
    if D is None:
        design.accepted = False
    if not design.met:
        ok, why_not = feeds_back
        if ok:
            code = _with_feedback(args, fit, design, png, lambda: feedforward(True))
            if code is not None:
                return code
        elif why_not != "--no-feedback" and fit.input == "act_cmd":
            design.notes.append(f"no feed-forward plus feedback: {why_not}")
    if not design.met and not design.accepted:
        if png is not None:
            write_outputs((png, lambda tmp: _plot(tmp, fit, design)))
        head, detail = design.failure()
        if getattr(args, "json", False):
            emit(args, jsonable(summary, nonfinite=str))
        print(f"rths compensate: error: {head}", file=sys.stderr)
        print("\n".join(detail), file=sys.stderr)
        return 2
    provenance = {"fit": str(Path(args.fit).resolve()), "fit_band_hz": list(fit.band),
                  "fit_input": fit.input, "fit_output": fit.output,
                  "source_record": fit.report.get("source", fit.report.get("record")),
                  "applied_to": args.apply_to}
    write_outputs((args.output, lambda tmp: write_compensator_bundle(tmp, D, name, (signal_name, unit),
                                                                    provenance=provenance)),
                  (png, None if png is None else (lambda tmp: _plot(tmp, fit, design))))
    path = args.output
    summary["bundle"] = str(path)
    summary = jsonable(summary, nonfinite=str)
    pred, (tg, tp) = design.predicted, design.tolerance
    verdict = "met" if design.met else "NOT met, accepted (--accept-tolerance)"
    lines = [
        f"wrote {path}: filter {name!r} on {signal_name} ({unit}), {D.sos.shape[0]} sections at {args.fs:g} Hz",
        f"  {design.used} design, band {band[0]:g}-{band[1]:g} Hz: {pred}",
        f"  tolerance {tg:g} dB / {tp:g} deg: {verdict}",
        f"  gain above {design.hf_start:g} Hz {D.info['hf_gain_db']:.2f} dB (bound {design.bound_db:.3g} dB, "
        + ("yours)" if design.bound_source == "user" else f"least meeting the tolerance up to {args.hf_ceiling:g} dB)"
           if design.met else f"best up to {args.hf_ceiling:g} dB)"),
    ]
    if design.used == "inverse":
        dev = D.info["deviation"]
        lines.append(f"  {args.discretization} deviation {dev['gain_db']:.4f} dB, {dev['phase_deg']:.3f} deg")
    else:
        ref = D.info["reference_inverse"]
        lines.append(f"  optimised in z over the discretized inverse's poles; the inverse: worst |error| "
                     f"{ref['worst_error']:.4f} vs convex {pred.worst_error:.4f}")
    loop = design.loop
    lines.append(f"  in the loop (fitted plant, {loop['command']}): RMS tracking error inverse "
                 f"{100 * loop['inverse']:.2f} %" + (f", convex {100 * loop['convex']:.2f} %" if "convex" in loop else ""))
    lines += [f"  note: {n}" for n in design.notes]
    emit(args, summary, "\n".join(lines))
    return 0


def _with_feedback(args, fit, ff, png, with_suggestions):
    """The feed-forward alone misses the tolerance on a path the runtime feeds back: design the feed-forward plus
    feedback and write it when it meets the tolerance (or is accepted and better); else refuse with what each
    design reaches and what would reach the tolerance (``with_suggestions()``: the feed-forward design again,
    with its suggestions).  Returns the exit code, or None to go on with the feed-forward alone (accepted)."""
    import sys

    from rths_design.cli import emit
    from rths_design.cli._feedback import (design_feedback_for, feedback_lines, suggest_feedback_bound, summary_of,
                                           write_feedback)

    ffb, why = design_feedback_for(args, fit)
    tg, tp = ff.tolerance
    lo, hi = ff.band
    if ff.predicted is None:
        ff_text = f"feed-forward alone: no design meets a bound up to {ff.bound_db:g} dB above {ff.hf_start:g} Hz"
    else:
        p = ff.predicted
        ff_text = (f"feed-forward alone: {p.gain_db:.2f} dB / {p.phase_deg:.1f} deg"
                   + (f" plus the fit's {ff.margin[0]:.2f} dB / {ff.margin[1]:.2f} deg" if any(ff.margin) else "")
                   + f" ({ff.used}, {ff.bound_db:.3g} dB above {ff.hf_start:g} Hz)")
    if ffb is None:
        fb_text = f"feed-forward plus feedback: {why}"
    else:
        t = ffb.info["tolerance"]
        fb_text = (f"feed-forward plus feedback: {t['predicted']['gain_db']:.2f} dB / {t['predicted']['phase_deg']:.2f} "
                   f"deg plus the fit's {t['model_margin']['gain_db']:.2f} dB / {t['model_margin']['phase_deg']:.2f} deg "
                   f"({ffb.info['tradeoff']['bound_db']:.3g} dB from {hi:g} Hz up)")
    score = (lambda g, q: max(g / tg, q / tp))
    ff_score = math.inf if ff.predicted is None else score(ff.predicted.gain_db + ff.margin[0],
                                                            ff.predicted.phase_deg + ff.margin[1])
    accept = bool(getattr(args, "accept_tolerance", False))
    if ffb is not None:
        t = ffb.info["tolerance"]
        fb_score = score(t["predicted"]["gain_db"] + t["model_margin"]["gain_db"],
                         t["predicted"]["phase_deg"] + t["model_margin"]["phase_deg"])
        if t["met"] or (accept and fb_score < ff_score):
            t["accepted"] = not t["met"]
            choice = {"chosen": "feedforward+feedback", "tolerance_met": t["met"],
                      "why": f"{ff_text} misses the tolerance {tg:g} dB / {tp:g} deg over {lo:g}-{hi:g} Hz; {fb_text} "
                             + ("meets it" if t["met"] else "is the nearer (accepted)"),
                      "feedforward_only": ff.tolerance_record()}
            path = write_feedback(args, fit, ffb, choice)
            if png is not None:
                _plot_feedback(png, fit, ff, ffb)
            lines = [f"wrote {path}: feed-forward plus feedback, filters 'act_cmd' (feed-forward) and 'act_feedback' "
                     f"(act_error -> act_cmd)", f"  chosen: {choice['why']}"]
            emit(args, summary_of(ffb, choice, path), "\n".join(lines + feedback_lines(args, fit, ffb)))
            return 0
    if accept and ff.D is not None:
        ff.notes.append(f"{fb_text}: the feed-forward alone is nearer the tolerance")
        return None
    ff = with_suggestions()
    would = [" ".join(s["options"]) + " (feed-forward alone)" for s in ff.suggestions]
    b = suggest_feedback_bound(args, fit) if ffb is not None else None
    if b is not None:
        would.insert(0, f"--max-hf-gain {b:g} (with feedback)")
    print(f"rths compensate: error: no design meets the tolerance {tg:g} dB / {tp:g} deg over {lo:g}-{hi:g} Hz: "
          f"{ff_text}; {fb_text}; "
          + (f"would reach it: {' or '.join(would)}" if would else "no option set tried reaches it")
          + (" (or --accept-tolerance)" if ff.D is not None or ffb is not None else ""), file=sys.stderr)
    print("\n".join([f"  {s['text']}" for s in ff.suggestions] + [f"  note: {n}" for n in ff.notes]
                    + ["  nothing written"]), file=sys.stderr)
    if getattr(args, "json", False):
        from rths_runtime.jsonio import jsonable

        emit(args, jsonable({"design": ff.as_dict(), "feedback": None if ffb is None else summary_of(ffb, None),
                             "bundle": None}, nonfinite=str))
    return 2


def _plot_feedback(png, fit, ff, ffb):
    """The compensated paths (feed-forward alone, feed-forward plus feedback) and the latter's trade-off front."""
    import types

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from rths_design.compensation import DesignPoint, as_plant, plot_compensated, plot_front

    plant = as_plant(fit.tf, fit.delay)
    band = ffb.band
    f = np.linspace(band[1] * 1e-3, min(3 * band[1], 0.45 * ffb.fs), 600)
    curves = {"uncompensated": plant.frequency_response(f)}
    if ff.D is not None:
        curves[f"{ff.used} alone (best)"] = ff.D.frf(f) * curves["uncompensated"]
    curves["feed-forward + feedback (written)"] = ffb.tracking_frf(fit, f)
    t, trade = ffb.info["tolerance"], ffb.info["tradeoff"]
    view = types.SimpleNamespace(
        front=[DesignPoint(**q) for q in trade["front"]], tolerance=(t["gain_db"], t["phase_deg"]),
        bound_db=trade["bound_db"], bound_source=trade["bound_source"], used="feedforward+feedback",
        method="feedforward+feedback", met=t["met"], hf_start=band[1], D=types.SimpleNamespace(info={"tradeoff": trade}),
        predicted=types.SimpleNamespace(gain_db=t["predicted"]["gain_db"], phase_deg=t["predicted"]["phase_deg"]))
    fig = plt.figure(figsize=(12.5, 5.5))
    left, right = fig.subfigures(1, 2, width_ratios=[1.4, 1.0])
    plot_compensated(f, curves, band, title="compensated path (predicted on the fit)", fig=left, tolerance=view.tolerance)
    plot_front(view, fig=right)
    fig.savefig(png, dpi=110, format="png")
    plt.close(fig)


#: Units a filtered signal may have: SI, as every channel of the project.
SI_UNITS = ("m", "m/s", "m/s^2", "N", "V", "A", "rad", "rad/s", "1")

#: Largest gain of a compensator over its band (120 dB): beyond it the fit, not the rig, is being inverted.
MAX_BAND_GAIN = 1e6


def _check_unit(unit, signal_name, known):
    """Refuse ``--unit`` when it is not SI or not the known unit of ``signal_name``."""
    from rths_runtime.validate import fail

    if unit not in SI_UNITS:
        fail(f"an SI unit ({', '.join(SI_UNITS)})", unit, source="--unit")
    if known.get(signal_name, unit) != unit:
        fail(f"{known[signal_name]}, the unit of {signal_name}", unit, source="--unit")


def _check_design(source, D, band):
    """Refuse a compensator that is not finite or not usable (band gain beyond +/-120 dB)."""
    import numpy as np

    from rths_design.compensation import band_grid
    from rths_runtime.validate import fail

    sos = np.asarray(D.sos, float)
    if not np.all(np.isfinite(sos)):
        fail("a compensator with finite sections", float(sos[~np.isfinite(sos)][0]), name="design", source=source)
    gain = np.abs(D.frf(band_grid(band, 200)))
    hf = D.info.get("hf_gain_db", 0.0)
    if not np.all(np.isfinite(gain)) or not np.isfinite(hf if hf is not None else 0.0):
        bad = gain[~np.isfinite(gain)][0] if not np.all(np.isfinite(gain)) else hf
        fail("a compensator with a finite gain over and above the band", float(bad), name="design", source=source)
    worst = gain.max() if gain.max() * gain.min() > 1 else gain.min()
    if not 1 / MAX_BAND_GAIN <= worst <= MAX_BAND_GAIN:
        fail("a compensator gain within +/-120 dB over the band (a fit of the rig's scale)",
             f"{20 * np.log10(worst):.4g} dB", name="design", source=source, described=True)


def _plot(png, fit, design):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from rths_design.compensation import as_plant, plot_compensated, plot_front

    plant = as_plant(fit.tf, fit.delay)
    band = design.band
    f = np.linspace(band[1] * 1e-3, min(3 * band[1], 0.45 * design.fs), 600)
    P = plant.frequency_response(f)
    curves = {"uncompensated": P}
    if design.D is not None:
        curves[f"{design.used} (written)"] = design.D.frf(f) * P
    fig = plt.figure(figsize=(12.5, 5.5))
    left, right = fig.subfigures(1, 2, width_ratios=[1.4, 1.0])
    plot_compensated(f, curves, band, title="compensated path (predicted on the fit)", fig=left,
                     tolerance=design.tolerance)
    plot_front(design, fig=right)
    fig.savefig(png, dpi=110, format="png")
    plt.close(fig)


register = subcommand("compensate", __doc__, "design a compensator from a fit and export a filter bundle",
                      _arguments, _run, inputs=[("fit", "")], outputs=[("output", "-o"), ("plot", "--plot")])
