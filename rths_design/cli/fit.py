"""``rths fit``: rational transfer-function fit of an FRF, with an optional delay.

``rths fit FRF.json --zeros M --poles N [--delay auto|SECONDS|none] [--band LO HI]
-o FIT.json [--plot FILE] [--json]``
"""

from __future__ import annotations

from rths_design.cli._common import (
    HERTZ, POSITIVE, add_output_options, check_band, finish, load_frfs, subcommand, write_outputs,
)
from rths_runtime.validate import integer, option

__all__ = ["register"]


def _arguments(p):
    p.add_argument("frf", metavar="FRF.json", help="FRF written by rths frf")
    p.add_argument("--zeros", type=option(integer, lo=0), required=True, metavar="M", help="numerator degree")
    p.add_argument("--poles", type=option(integer, lo=0), required=True, metavar="N", help="denominator degree")
    p.add_argument("--delay", default="none", metavar="auto|SECONDS|none",
                   help="delay term: estimated, fixed (s) or none (default none)")
    p.add_argument("--max-delay", type=POSITIVE, default=0.05, metavar="S", help="bound of an estimated delay, s")
    p.add_argument("--band", type=HERTZ, nargs=2, default=None, metavar=("LO", "HI"), help="fit band, Hz")
    p.add_argument("--outputs", nargs="+", default=None, metavar="CH", help="outputs to fit (common poles)")
    p.add_argument("--weighting", default="variance", choices=["variance", "relative", "none"],
                   help="residual weights (default inverse variance)")
    add_output_options(p, ("FIT.json", "fit to write"), plot_help="Bode figure of data and fit",
                       json_help="print the fit report as JSON")


def _delay(text):
    from rths_runtime.validate import fail, nonnegative

    if text.lower() in ("auto", "none"):
        return text.lower() if text.lower() == "auto" else None
    try:
        value = float(text)
    except ValueError:
        fail("auto, none or a number of seconds >= 0", text, source="--delay")
    return nonnegative(value, source="--delay", unit="s")


_ERRORS = ("rms_db", "max_db", "rms_deg", "max_deg")


def _check_results(path, results):
    """Refuse a fit whose error or coefficients are not finite (a zero of the data or the model)."""
    import numpy as np

    from rths_runtime.validate import fail

    for r in results:
        for key in _ERRORS:
            if not np.isfinite(r.report[key]):
                fail("a finite fit error (no zero of the data or the model in the band)", r.report[key],
                     name=f"{r.output}: {key}", source=path)
        for name, coeffs in (("num", r.tf.num[0][0]), ("den", r.tf.den[0][0])):
            if not np.all(np.isfinite(coeffs)):
                fail("finite coefficients", next(float(c) for c in coeffs if not np.isfinite(c)),
                     name=f"{r.output}: {name}", source=path)


def _run(args):
    """Execute ``rths fit`` on the parsed ``args``; returns the exit code 0 (errors raise)."""
    from rths_design.sysid.fit import RationalFit
    from rths_design.sysid.plant import write_fits

    import numpy as np

    delay = _delay(args.delay)
    band = check_band(args.band)
    frf = load_frfs([args.frf])[0]
    with np.errstate(all="ignore"):  # a degenerate fit is refused by _check_results, in our words
        fitter = RationalFit(n_zeros=args.zeros, n_poles=args.poles, band=band, delay=delay,
                             max_delay=args.max_delay, weighting=args.weighting).fit(frf, args.outputs)
    results = fitter.results_
    _check_results(args.frf, results)

    def plot(path):
        sel = frf.select(outputs=[r.output for r in results], band=results[0].band)
        sel.plot(path, fits=[("fit", np.vstack([r.frequency_response(sel.freq) for r in results]))])

    write_outputs((args.output, lambda path: write_fits(path, results)), (args.plot, plot))
    lines = []
    for r in results:
        rep = r.report
        lines.append(f"{r.output}/{r.input}: {rep['rms_db']:.3f} dB / {rep['rms_deg']:.2f} deg RMS "
                     f"(max {rep['max_db']:.3f} dB / {rep['max_deg']:.2f} deg), delay {r.delay * 1e3:.3f} ms, "
                     f"{'minimum' if r.is_minimum_phase else 'NON-minimum'} phase")
        if rep["hint"]:
            lines.append("  note: " + rep["hint"])
    return finish(args, {"fit": args.output, "fits": [r.to_dict() for r in results]}, "\n".join(lines))


register = subcommand("fit", __doc__, "fit N(s)/D(s) exp(-s tau) to an FRF", _arguments, _run,
                      inputs=[("frf", "")], outputs=[("output", "-o"), ("plot", "--plot")])
