"""``rths fit``: rational transfer-function fit of an FRF, with an optional delay.

``rths fit FRF.json --zeros M --poles N [--delay auto|SECONDS|none] [--band LO HI]
-o FIT.json [--plot FILE] [--json]``
"""

from __future__ import annotations

from rths_design.cli._common import add_output_options, finish, load_frfs, subcommand

__all__ = ["register"]


def _arguments(p):
    p.add_argument("frf", metavar="FRF.json", help="FRF written by rths frf")
    p.add_argument("--zeros", type=int, required=True, metavar="M", help="numerator degree")
    p.add_argument("--poles", type=int, required=True, metavar="N", help="denominator degree")
    p.add_argument("--delay", default="none", metavar="auto|SECONDS|none",
                   help="delay term: estimated, fixed (s) or none (default none)")
    p.add_argument("--max-delay", type=float, default=0.05, metavar="S", help="bound of an estimated delay, s")
    p.add_argument("--band", type=float, nargs=2, default=None, metavar=("LO", "HI"), help="fit band, Hz")
    p.add_argument("--outputs", nargs="+", default=None, metavar="CH", help="outputs to fit (common poles)")
    p.add_argument("--weighting", default="variance", choices=["variance", "relative", "none"],
                   help="residual weights (default inverse variance)")
    add_output_options(p, ("FIT.json", "fit to write"), plot_help="Bode figure of data and fit",
                       json_help="print the fit report as JSON")


def _delay(text):
    from rths_design.errors import InputError

    if text.lower() in ("auto", "none"):
        return text.lower() if text.lower() == "auto" else None
    try:
        return float(text)
    except ValueError as exc:
        raise InputError(f"--delay must be auto, none or seconds, got {text!r}") from exc


def _run(args):
    """Execute ``rths fit`` on the parsed ``args``; returns the exit code 0 (errors raise)."""
    from rths_design.sysid.fit import RationalFit
    from rths_design.sysid.plant import write_fits

    frf = load_frfs([args.frf])[0]
    fitter = RationalFit(n_zeros=args.zeros, n_poles=args.poles, band=args.band, delay=_delay(args.delay),
                         max_delay=args.max_delay, weighting=args.weighting).fit(frf, args.outputs)
    results = fitter.results_
    write_fits(args.output, results)
    if args.plot:
        sel = frf.select(outputs=[r.output for r in results], band=results[0].band)
        import numpy as np

        sel.plot(args.plot, fits=[("fit", np.vstack([r.frequency_response(sel.freq) for r in results]))])
    lines = []
    for r in results:
        rep = r.report
        lines.append(f"{r.output}/{r.input}: {rep['rms_db']:.3f} dB / {rep['rms_deg']:.2f} deg RMS "
                     f"(max {rep['max_db']:.3f} dB / {rep['max_deg']:.2f} deg), delay {r.delay * 1e3:.3f} ms, "
                     f"{'minimum' if r.is_minimum_phase else 'NON-minimum'} phase")
        if rep["hint"]:
            lines.append("  note: " + rep["hint"])
    return finish(args, {"fit": args.output, "fits": [r.to_dict() for r in results]}, "\n".join(lines))


register = subcommand("fit", __doc__, "fit N(s)/D(s) exp(-s tau) to an FRF", _arguments, _run)
