"""``rths compensate --feedback``: a feed-forward plus feedback compensator for a displacement-controlled actuator.

``rths compensate FIT.json --fs HZ --band LO HI --feedback [--max-hf-gain DB] [--hf-start HZ] -o COMP.json``
designs, on the identified path of FIT.json (``act_cmd -> act_pos``), the
feed-forward ``F`` and the outer PI loop ``K`` of
:mod:`rths_design.compensation.feedback`, prints the loop's margins (gain,
phase, the exact delay margin and its headroom over the fit's delay) and the
predicted closed-loop band error, and writes a sealed bundle of two filters
(``act_cmd``: ``act_cmd -> act_cmd``; ``act_feedback``: ``act_error -> act_cmd``)
that ``rths run --rig twin:hydraulic --compensator`` runs per sample.  When the
prediction misses the tolerance (0.5 dB and 3 degrees, or ``--tolerance``), the
command says by how much, writes nothing and exits 2.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["add_feedback_options", "run_feedback", "FEEDBACK_MAX_HF_GAIN_DB"]

#: Default bound on the feed-forward's gain above ``--hf-start``, dB (the desired displacement of an RTHS loop
#: is computed, not measured: its noise is the numerical substructure's, not a sensor's).
FEEDBACK_MAX_HF_GAIN_DB = 30.0


def add_feedback_options(p):
    """Add ``--feedback`` to ``rths compensate``'s parser.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``compensate`` parser.
    """
    p.add_argument("--feedback", action="store_true",
                   help="feed-forward plus an outer PI loop on the tracking error (a displacement-controlled "
                        "actuator: act_cmd -> act_pos); --max-hf-gain defaults to 30 dB then")


def run_feedback(args):
    """Design, report and export the feed-forward plus feedback compensator (see the module docstring).

    Parameters
    ----------
    args : argparse.Namespace
        ``compensate``'s options: ``fit``, ``fit_output``, ``fs``, ``band``,
        ``max_hf_gain``, ``hf_start``, ``output``, ``json``; ``tolerance`` when
        the parser has it.

    Returns
    -------
    int
        0, or 2 when the predicted error misses the tolerance (nothing written).
    """
    from rths_design.cli import emit
    from rths_design.compensation.feedback import design_ffb
    from rths_design.errors import InputError
    from rths_design.sysid.plant import DelayedPlant
    from rths_runtime.bundle import write_bundle
    from rths_runtime.jsonio import jsonable

    fit = DelayedPlant.load(args.fit, getattr(args, "fit_output", None))
    if (fit.input, fit.output) != ("act_cmd", "act_pos"):
        raise InputError(f"{args.fit}: --feedback needs the path act_cmd -> act_pos, the fit is "
                         f"{fit.input} -> {fit.output}")
    tolerance = tuple(getattr(args, "tolerance", None) or (0.5, 3.0))
    max_hf = FEEDBACK_MAX_HF_GAIN_DB if args.max_hf_gain is None else args.max_hf_gain
    band = tuple(float(b) for b in args.band)
    design = design_ffb(fit, args.fs, band, tolerance=tolerance, max_hf_gain_db=max_hf, hf_start=args.hf_start)
    m, pred = design.info["margins"], design.info["predicted"]
    fb = design.info["feedback"]
    lines = [f"feed-forward + feedback at {args.fs:g} Hz on {args.fit} ({fit.input} -> {fit.output}, fit band "
             f"{fit.band[0]:g}-{fit.band[1]:g} Hz)",
             f"  feedback K = {fb['kp']:.4g} (s + {fb['wi']:.4g}) / (s + {2 * 3.141592653589793 * fb['lag_hz']:.3g}),"
             f" roll-off {fb['rolloff_hz']:g} Hz: crossover {m['crossover_hz']:.2f} Hz, phase margin "
             f"{m['phase_margin_deg']:.1f} deg, gain margin {m['gain_margin_db']:.2f} dB, delay margin "
             f"{m['delay_margin_ms']:.3f} ms (the fit's delay {m['loop_delay_ms']:.3f} ms: headroom "
             f"{m['headroom_ms']:.3f} ms)",
             f"  feed-forward: gain above {design.info['feedforward']['hf_start']:g} Hz "
             f"{design.info['feedforward']['hf_gain_db']:.2f} dB (bound {max_hf:g} dB)",
             f"  predicted closed loop over {band[0]:g}-{band[1]:g} Hz: {pred['gain_db']:.3f} dB, "
             f"{pred['phase_deg']:.3f} deg (tolerance {tolerance[0]:g} dB, {tolerance[1]:g} deg)"]
    summary = {"method": "feedforward+feedback", "fs": args.fs, "band_hz": list(band), "margins": m,
               "predicted": pred, "feedback": fb, "feedforward": design.info["feedforward"]}
    if not pred["tolerance_met"]:
        lines.append(f"  not written: the prediction misses the tolerance; raise --max-hf-gain (now {max_hf:g} dB) "
                     f"or --hf-start, or narrow --band")
        emit(args, jsonable(dict(summary, bundle=None), nonfinite=str), "\n".join(lines))
        return 2
    doc = design.bundle_document({"fit": str(Path(args.fit).resolve()), "fit_band_hz": list(fit.band),
                                  "fit_input": fit.input, "fit_output": fit.output,
                                  "source_record": fit.report.get("source", fit.report.get("record"))})
    path = write_bundle(args.output, doc)
    lines.insert(0, f"wrote {path}: filters 'act_cmd' (feed-forward) and 'act_feedback' (act_error -> act_cmd)")
    emit(args, jsonable(dict(summary, bundle=str(path)), nonfinite=str), "\n".join(lines))
    return 0
