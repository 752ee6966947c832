"""``rths modal``: natural frequencies, damping ratios and mode shapes from FRFs.

``rths modal FRF.json [FRF.json ...] --modes N [--band LO HI] [--delay auto|none] [--json]``

Modes come from the poles of a common-denominator rational fit of all outputs
(use FRFs from ``rths frf --method lpm`` for lightly damped modes); peak
picking with half-power bandwidth is printed beside them as a cross-check.
"""

from __future__ import annotations

from rths_design.cli._common import COUNT, HERTZ, add_output_options, check_band, finish, load_frfs, subcommand
from rths_runtime.validate import integer, option

__all__ = ["register"]


def _arguments(p):
    p.add_argument("frfs", nargs="+", metavar="FRF.json", help="FRFs on one input and frequency grid")
    p.add_argument("--modes", type=COUNT, required=True, metavar="N", help="number of modes in the band")
    p.add_argument("--extra-poles", type=option(integer, lo=0), default=0, metavar="K", help="poles beyond 2 N (default 0)")
    p.add_argument("--band", type=HERTZ, nargs=2, default=None, metavar=("LO", "HI"), help="fit band, Hz")
    p.add_argument("--delay", default="none", choices=["auto", "none"], help="delay term of the fit")
    add_output_options(p, json_help="print the modes as JSON")


def _run(args):
    """Execute ``rths modal`` on the parsed ``args``; returns the exit code 0 (errors raise)."""
    from rths_design.sysid.modal import ModalFit

    frfs = load_frfs(args.frfs)
    fit = ModalFit(n_modes=args.modes, n_extra_poles=args.extra_poles, band=check_band(args.band),
                   delay=None if args.delay == "none" else "auto").fit(frfs)
    rows = fit.report()
    outputs = [o for f in frfs for o in f.outputs]
    lines = [f"{'mode':>4} {'f (Hz)':>9} {'zeta':>8} {'f_peak':>9} {'zeta_hp':>8}  shape over {outputs}"]
    for r in rows:
        fp = f"{r['peak_freq_hz']:9.4f}" if r["peak_freq_hz"] else f"{'-':>9}"
        zp = f"{r['peak_damping']:8.4f}" if r["peak_damping"] else f"{'-':>8}"
        shape = ", ".join(f"{v:+.3f}" for v in r["shape"])
        lines.append(f"{r['mode']:4d} {r['freq_hz']:9.4f} {r['damping']:8.4f} {fp} {zp}  [{shape}]")
    rep = fit.fit_.result_.report
    lines.append(f"fit: {rep['rms_db']:.3f} dB / {rep['rms_deg']:.2f} deg RMS over "
                 f"{rep['band'][0]:.3g}-{rep['band'][1]:.3g} Hz")
    return finish(args, {"modes": rows, "outputs": outputs,
                         "fit": {k: rep[k] for k in ("rms_db", "rms_deg", "max_db", "max_deg", "delay", "band")}},
                  "\n".join(lines))


register = subcommand("modal", __doc__, "modes from the poles of FRF fits", _arguments, _run,
                      inputs=[("frfs", "")])
