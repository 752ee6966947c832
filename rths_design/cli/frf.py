"""``rths frf``: FRF estimate (with coherence and error bounds) from a record.

``rths frf RECORD --input CH --output CH [CH ...] [--estimator H1|H2|Hv]
[--method welch|periodic|lpm] -o FRF.json [--plot FILE] [--json]``
"""

from __future__ import annotations

from rths_design.cli._common import (
    HERTZ, NONNEGATIVE, add_output_options, add_strict_option, check_band, finish, load_record, subcommand, write_outputs,
)
from rths_runtime.validate import finite, integer, option

__all__ = ["register"]


def _arguments(p):
    p.add_argument("record", metavar="RECORD", help="record file (any format rths reads)")
    p.add_argument("--input", required=True, metavar="CH", help="input channel")
    p.add_argument("--output", required=True, nargs="+", metavar="CH", help="output channel(s)")
    p.add_argument("--estimator", default="H1", choices=["H1", "H2", "Hv"], help="spectral ratio (default H1)")
    p.add_argument("--method", default="welch", choices=["welch", "periodic", "lpm"],
                   help="averaging: Welch segments, per period, or local polynomial (leakage-free, "
                        "full resolution; use it for modal damping) (default welch)")
    p.add_argument("--nperseg", type=option(integer, lo=2), default=None, metavar="N",
                   help="Welch segment length, samples")
    p.add_argument("--overlap", type=option(finite, lo=0.0, hi=1.0, hi_open=True), default=0.5, metavar="F",
                   help="Welch overlap fraction (default 0.5)")
    p.add_argument("--window", default="hann", metavar="W", help="Welch window (default hann)")
    p.add_argument("--period", type=option(integer, lo=2), default=None, metavar="N",
                   help="samples per period (periodic)")
    p.add_argument("--band", type=HERTZ, nargs=2, default=None, metavar=("LO", "HI"), help="band kept, Hz")
    p.add_argument("--delay", type=NONNEGATIVE, default=0.0, metavar="S", help="known bulk delay to remove, s")
    add_strict_option(p)
    add_output_options(p, ("FRF.json", "FRF to write"), flags=("-o", "--output-file"), dest="out",
                       plot_help="Bode figure with coherence and error band")


def _run(args):
    """Execute ``rths frf`` on the parsed ``args``; returns the exit code 0 (errors raise)."""
    from rths_design.sysid.frf_estimation import frf_from_record

    import numpy as np

    band = check_band(args.band)
    record = load_record(args.record, strict=args.strict)
    if args.delay >= record.n / record.fs:
        from rths_runtime.validate import fail

        fail(f"a delay shorter than the record ({record.n / record.fs:g} s)", args.delay, source="--delay")
    from rths_design.errors import InputError

    try:
        with np.errstate(all="ignore"):  # a degenerate estimate is refused by FRF, in our words
            frf = frf_from_record(record, args.input, args.output, method=args.method, estimator=args.estimator,
                                  nperseg=args.nperseg, overlap=args.overlap, window=args.window,
                                  period=args.period, band=band, delay=args.delay)
    except InputError as exc:
        if not str(exc).startswith("FRF "):
            raise
        raise InputError(f"{args.record}: {exc}") from None
    write_outputs((args.out, frf.to_json), (args.plot, frf.plot))
    summary = {"frf": args.out, "input": frf.input, "outputs": frf.outputs, "estimator": frf.estimator,
               "method": frf.method, "n_points": int(frf.freq.size),
               "band_hz": [float(frf.freq[0]), float(frf.freq[-1])], "n_averages": frf.n_averages,
               "mean_coherence": [float(c.mean()) for c in frf.coherence], "meta": frf.meta}
    text = (f"wrote {args.out}: {frf.n_outputs} output(s), {frf.freq.size} points "
            f"{frf.freq[0]:.4g}-{frf.freq[-1]:.4g} Hz, {frf.estimator}/{frf.method}, n_eff {frf.n_averages:.1f}")
    return finish(args, summary, text)


register = subcommand("frf", __doc__, "estimate FRFs from one input to several outputs", _arguments, _run,
                      inputs=[("record", "")], outputs=[("out", "-o"), ("plot", "--plot")])
