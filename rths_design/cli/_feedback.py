"""``rths compensate`` on an actuator the runtime can feed back: the feed-forward plus feedback design.

``rths compensate FIT.json --fs HZ --band LO HI [--feedback | --no-feedback] [--max-hf-gain DB]
[--hf-start HZ] -o COMP.json`` on the identified path ``act_cmd -> act_pos`` (the servo-hydraulic
actuator's, whose runtime loop closes on the measured displacement) designs the feed-forward ``F`` and the
outer PI loop ``K`` of :mod:`rths_design.compensation.feedback`.  ``--feedback`` asks for it; by default it
is designed when the feed-forward alone misses the tolerance (``--no-feedback`` never).  Without
``--max-hf-gain`` the feed-forward's bound is the least up to
:data:`~rths_design.compensation.feedback.FFB_HF_CEILING_DB` (30 dB) whose predicted closed-loop band error,
plus the fit's own error weighted by the loop's sensitivity, meets the tolerance.  The command prints the
loop's margins (gain, phase, the exact delay margin and its headroom over the fit's delay) and the
prediction, and writes a sealed bundle of two filters (``act_cmd``: ``act_cmd -> act_cmd``;
``act_feedback``: ``act_error -> act_cmd``) that ``rths run --rig twin:hydraulic --compensator`` runs per
sample; the bundle records which design was chosen and why.  When the prediction misses the tolerance the
command says by how much and what would reach it, writes nothing and exits 2 (unless ``--accept-tolerance``).
"""

from __future__ import annotations

import math
from pathlib import Path

__all__ = ["add_feedback_options", "can_feed_back", "design_feedback_for", "feedback_lines", "write_feedback",
           "suggest_feedback_bound", "run_feedback"]

#: The path the runtime's actuator loop can feed back (rths_runtime.loops.actuator): command -> displacement.
FEEDBACK_PATH = ("act_cmd", "act_pos")
#: Highest bound a suggestion may name, dB (as the feed-forward-only design's).
SUGGEST_MAX_DB = 60.0


def add_feedback_options(p):
    """Add ``--feedback`` and ``--no-feedback`` to ``rths compensate``'s parser.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``compensate`` parser.
    """
    g = p.add_mutually_exclusive_group()
    g.add_argument("--feedback", action="store_true",
                   help="feed-forward plus an outer PI loop on the tracking error (act_cmd -> act_pos); by default "
                        "it is designed when the feed-forward alone misses the tolerance")
    g.add_argument("--no-feedback", action="store_true",
                   help="the feed-forward alone, even when it misses the tolerance on a path the runtime can feed back")


def can_feed_back(fit, args):
    """``(bool, reason)``: whether the default may design the feed-forward plus feedback for this fit and options.

    Parameters
    ----------
    fit : DelayedPlant
        The fit.
    args : argparse.Namespace
        ``compensate``'s options.

    Returns
    -------
    (bool, str)
    """
    if getattr(args, "no_feedback", False):
        return False, "--no-feedback"
    if (fit.input, fit.output) != FEEDBACK_PATH:
        return False, (f"the runtime feeds back {FEEDBACK_PATH[0]} -> {FEEDBACK_PATH[1]} (the actuator), not "
                       f"{fit.input} -> {fit.output}")
    if getattr(args, "apply_to", "command") != "command":
        return False, "--apply-to sensor"
    if getattr(args, "target_delay", 0.0):
        return False, "a target delay (the feedback tracks the desired displacement itself)"
    return True, ""


def design_feedback_for(args, fit, ceiling=None):
    """The feed-forward plus feedback design for ``compensate``'s options, or ``(None, why)``.

    Parameters
    ----------
    args : argparse.Namespace
        ``fs``, ``band``, ``tolerance``, ``hf_start``, ``max_hf_gain``.
    fit : DelayedPlant
        The fit (``act_cmd -> act_pos``).
    ceiling : float, optional
        The automatic trade-off up to this ceiling (dB), whatever the user's bound.

    Returns
    -------
    (FeedForwardFeedback or None, str)
    """
    from rths_design.compensation.feedback import FFB_HF_CEILING_DB, design_ffb
    from rths_design.errors import InputError

    bound = args.max_hf_gain if ceiling is None else None
    try:
        design = design_ffb(fit, args.fs, tuple(float(b) for b in args.band),
                            tolerance=tuple(getattr(args, "tolerance", None) or (0.5, 3.0)), max_hf_gain_db=bound,
                            hf_ceiling_db=FFB_HF_CEILING_DB if ceiling is None else ceiling, hf_start=args.hf_start)
    except InputError as exc:
        return None, str(exc)
    return design, ""


def suggest_feedback_bound(args, fit):
    """The least bound (dB, up to 60) at which the feed-forward plus feedback meets the tolerance.

    Parameters
    ----------
    args : argparse.Namespace
        ``compensate``'s options.
    fit : DelayedPlant
        The fit.

    Returns
    -------
    float or None
        Rounded up to 0.5 dB; None when no bound reaches the tolerance or the least is not above the one tried.
    """
    from rths_design.compensation.feedback import FFB_HF_CEILING_DB

    d, _ = design_feedback_for(args, fit, ceiling=SUGGEST_MAX_DB)
    if d is None or not d.info["tolerance"]["met"]:
        return None
    b = math.ceil(d.info["tradeoff"]["bound_db"] * 2 - 1e-9) / 2
    return b if b > (args.max_hf_gain if args.max_hf_gain is not None else FFB_HF_CEILING_DB) else None


def feedback_lines(args, fit, design):
    """The report lines of a feed-forward plus feedback design.

    Parameters
    ----------
    args : argparse.Namespace
        ``compensate``'s options (``fs``, ``fit``).
    fit : DelayedPlant
        The fit.
    design : FeedForwardFeedback
        The design (:func:`design_feedback_for`).

    Returns
    -------
    list of str
    """
    m, tol, fb = design.info["margins"], design.info["tolerance"], design.info["feedback"]
    trade, ffi = design.info["tradeoff"], design.info["feedforward"]
    pred, mm = tol["predicted"], tol["model_margin"]
    band = design.band
    src = ("yours" if trade["bound_source"] == "user" else
           f"least meeting the tolerance up to {trade['ceiling_db']:g} dB" if tol["met"] else
           f"best up to {trade['ceiling_db']:g} dB")
    return [f"feed-forward + feedback at {args.fs:g} Hz on {args.fit} ({fit.input} -> {fit.output}, fit band "
            f"{fit.band[0]:g}-{fit.band[1]:g} Hz)",
            f"  feedback K = {fb['kp']:.4g} (s + {fb['wi']:.4g}) / (s + {2 * math.pi * fb['lag_hz']:.3g}),"
            f" roll-off {fb['rolloff_hz']:g} Hz: crossover {m['crossover_hz']:.2f} Hz, phase margin "
            f"{m['phase_margin_deg']:.1f} deg, gain margin {m['gain_margin_db']:.2f} dB, delay margin "
            f"{m['delay_margin_ms']:.3f} ms (the fit's delay {m['loop_delay_ms']:.3f} ms: headroom "
            f"{m['headroom_ms']:.3f} ms)",
            f"  feed-forward ({ffi['n_terms']} Laguerre functions): gain from {band[1]:g} Hz up "
            f"{ffi['hf_gain_db']:.2f} dB (bound {trade['bound_db']:.3g} dB, {src})",
            f"  predicted closed loop over {band[0]:g}-{band[1]:g} Hz: {pred['gain_db']:.3f} dB, "
            f"{pred['phase_deg']:.3f} deg, {pred['delay_ms']:.3f} ms (plus the fit's {mm['gain_db']:.3f} dB / "
            f"{mm['phase_deg']:.3f} deg: {mm['over']})",
            f"  tolerance {tol['gain_db']:g} dB / {tol['phase_deg']:g} deg: "
            + ("met" if tol["met"] else "NOT met, accepted (--accept-tolerance)" if tol["accepted"] else "NOT met")]


def write_feedback(args, fit, design, choice):
    """Write the two-filter bundle with the design's records and ``choice``.

    Parameters
    ----------
    args : argparse.Namespace
        ``compensate``'s options (``fit``, ``output``).
    fit : DelayedPlant
        The fit (its provenance).
    design : FeedForwardFeedback
        The design.
    choice : dict
        Which design was chosen and why (``chosen``, ``why``, ``tolerance_met``, ...).

    Returns
    -------
    pathlib.Path
        The bundle written.
    """
    from rths_runtime.bundle import write_bundle

    doc = design.bundle_document({"fit": str(Path(args.fit).resolve()), "fit_band_hz": list(fit.band),
                                  "fit_input": fit.input, "fit_output": fit.output,
                                  "source_record": fit.report.get("source", fit.report.get("record")),
                                  "choice": choice, "tool": "rths compensate"})
    return write_bundle(args.output, doc)


def summary_of(design, choice, bundle=None):
    """The JSON summary of a feed-forward plus feedback design.

    Parameters
    ----------
    design : FeedForwardFeedback
        The design.
    choice : dict or None
        Which design was chosen and why.
    bundle : str or pathlib.Path, optional
        The bundle written.

    Returns
    -------
    dict
    """
    from rths_runtime.jsonio import jsonable

    return jsonable({"method": "feedforward+feedback", "fs": design.fs, "band_hz": list(design.band),
                     "margins": design.info["margins"], "predicted": design.info["predicted"],
                     "tolerance": design.info["tolerance"], "tradeoff": design.info["tradeoff"],
                     "feedback": design.info["feedback"], "feedforward": design.info["feedforward"],
                     "choice": choice, "bundle": None if bundle is None else str(bundle)}, nonfinite=str)


def run_feedback(args):
    """``--feedback``: design, report and export the feed-forward plus feedback compensator.

    Parameters
    ----------
    args : argparse.Namespace
        ``compensate``'s options.

    Returns
    -------
    int
        0, or 2 when the predicted error misses the tolerance and it is not accepted (nothing written).
    """
    import sys

    from rths_design.cli import emit
    from rths_design.errors import InputError
    from rths_design.sysid.plant import DelayedPlant

    fit = DelayedPlant.load(args.fit, getattr(args, "fit_output", None))
    if (fit.input, fit.output) != FEEDBACK_PATH:
        raise InputError(f"{args.fit}: --feedback needs the path act_cmd -> act_pos, the fit is "
                         f"{fit.input} -> {fit.output}")
    design, why = design_feedback_for(args, fit)
    if design is None:
        raise InputError(f"{args.fit}: {why}")
    tol = design.info["tolerance"]
    choice = {"chosen": "feedforward+feedback", "why": "asked for (--feedback)", "tolerance_met": tol["met"]}
    if not tol["met"] and not getattr(args, "accept_tolerance", False):
        b = suggest_feedback_bound(args, fit)
        p, mm = tol["predicted"], tol["model_margin"]
        print(f"rths compensate: error: predicted closed-loop band error {p['gain_db']:.2f} dB / "
              f"{p['phase_deg']:.2f} deg over {design.band[0]:g}-{design.band[1]:g} Hz plus the fit's "
              f"{mm['gain_db']:.2f} dB / {mm['phase_deg']:.2f} deg misses the tolerance {tol['gain_db']:g} dB / "
              f"{tol['phase_deg']:g} deg (feed-forward bound {design.info['tradeoff']['bound_db']:.3g} dB); "
              + (f"would reach it: --max-hf-gain {b:g}" if b is not None else "no bound up to 60 dB reaches it")
              + " (or --accept-tolerance); nothing written", file=sys.stderr)
        if getattr(args, "json", False):
            emit(args, summary_of(design, choice))
        return 2
    if not tol["met"]:
        tol["accepted"] = True
    path = write_feedback(args, fit, design, choice)
    lines = [f"wrote {path}: filters 'act_cmd' (feed-forward) and 'act_feedback' (act_error -> act_cmd)"]
    emit(args, summary_of(design, choice, path), "\n".join(lines + feedback_lines(args, fit, design)))
    return 0
