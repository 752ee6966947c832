"""``rths compensate``: design a compensator from a fit and export it as a filter bundle.

``rths compensate FIT.json --fs HZ --band LO HI [--method inverse|convex] [--max-hf-gain DB]
-o COMP.json [--json] [--plot [PNG]]`` reads a fit written by the identification step
(``G(s) exp(-s tau)``), designs the analytic inverse or the convex optimum, discretises it
(Tustin pre-warped at the band edge by default) into second-order sections, checks the
discrete response against the continuous one over the band, and writes a sealed filter
bundle that ``rths run --compensator`` and the runtime load.
"""

from __future__ import annotations

from pathlib import Path

from rths_design.cli import emit
from rths_design.cli._common import subcommand

__all__ = ["register"]


def _arguments(p):
    p.add_argument("fit", metavar="FIT.json", help="fit file (rths.fit/1)")
    p.add_argument("--fs", type=float, required=True, metavar="HZ", help="loop sample rate, Hz")
    p.add_argument("--band", type=float, nargs=2, required=True, metavar=("LO", "HI"), help="band, Hz")
    p.add_argument("--method", choices=("inverse", "convex"), default="inverse",
                   help="analytic pole-zero inverse or convex optimum with the same poles (default inverse)")
    p.add_argument("--max-hf-gain", type=float, default=None, metavar="DB",
                   help="bound on the compensator's gain above --hf-start, dB (default 12)")
    p.add_argument("--hf-start", type=float, default=None, metavar="HZ",
                   help="where the gain bound starts, Hz (default twice the band's upper edge)")
    p.add_argument("--rhp", choices=("reflect", "zpetc"), default="reflect",
                   help="treatment of right-half-plane zeros (default reflect)")
    p.add_argument("--target-delay", type=float, default=0.0, metavar="MS",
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


def _run(args):
    import numpy as np

    from rths_design.compensation import (
        DEFAULT_MAX_HF_GAIN_DB, UNITS, as_plant, band_grid, design_convex, design_inverse, discretize, residuals,
        write_compensator_bundle,
    )
    from rths_design.errors import InputError
    from rths_design.sysid.plant import DelayedPlant
    from rths_runtime.jsonio import jsonable

    fit = DelayedPlant.load(args.fit, args.fit_output)
    max_hf = DEFAULT_MAX_HF_GAIN_DB if args.max_hf_gain is None else args.max_hf_gain
    band = tuple(args.band)
    common = dict(fs=args.fs, max_hf_gain_db=max_hf, hf_start=args.hf_start, target_delay=args.target_delay * 1e-3)
    if args.method == "inverse":
        C = design_inverse(fit.tf, fit.delay, band, rhp=args.rhp, **common)
        reference = None
    else:
        C = design_convex(fit.tf, fit.delay, band, inverse_options={"rhp": args.rhp}, **common)
        reference = C.info.get("reference")
    D = discretize(C, args.fs, band, method=args.discretization, allow_zoh=args.allow_zoh)
    plant = as_plant(fit.tf, fit.delay)
    f = band_grid(band, 200)
    res_d = residuals(f, D.frf(f) * plant.frequency_response(f), band, args.target_delay * 1e-3)
    D.info["residuals_discrete"] = res_d.as_dict()
    signal_name = fit.input if args.apply_to == "command" else fit.output
    unit = args.unit or UNITS.get(signal_name)
    if unit is None:
        raise InputError(f"--unit is needed: the unit of channel {signal_name!r} is not known")
    name = args.name or signal_name
    provenance = {"fit": str(Path(args.fit).resolve()), "fit_band_hz": list(fit.band),
                  "fit_input": fit.input, "fit_output": fit.output,
                  "source_record": fit.report.get("source", fit.report.get("record")),
                  "applied_to": args.apply_to}
    path = write_compensator_bundle(args.output, D, name, (signal_name, unit), provenance=provenance)
    summary = jsonable({
        "bundle": str(path), "filter": name, "signal": signal_name, "unit": unit, "fs": args.fs,
        "band_hz": list(band), "method": args.method, "discretization": args.discretization,
        "n_sections": int(D.sos.shape[0]), "max_hf_gain_db": max_hf, "hf_gain_db": C.info["hf_gain_db"],
        "residuals": C.info["residuals"], "residuals_discrete": res_d.as_dict(),
        "equivalent_delay_ms": res_d.delay_ms, "deviation": D.info["deviation"],
        "reference_inverse": reference, "rhp": C.info.get("rhp"),
    }, nonfinite=str)
    if args.plot is not None:
        png = Path(args.plot) if args.plot else Path(args.output).with_suffix(".png")
        _plot(png, plant, C, D, band, reference_design=(design_inverse(fit.tf, fit.delay, band, rhp=args.rhp, **common)
                                                       if args.method == "convex" and reference else None))
        summary["plot"] = str(png)
    lines = [
        f"wrote {path}: filter {name!r} on {signal_name} ({unit}), {D.sos.shape[0]} sections at {args.fs:g} Hz",
        f"  {args.method} design, band {band[0]:g}-{band[1]:g} Hz: {res_d}",
        f"  gain above the band {C.info['hf_gain_db']:.2f} dB (bound {max_hf:g} dB); "
        f"{args.discretization} deviation {D.info['deviation']['gain_db']:.4f} dB, "
        f"{D.info['deviation']['phase_deg']:.3f} deg",
    ]
    if reference:
        lines.append(f"  analytic inverse on the same frequencies: worst |error| {reference['worst_error']:.4f} "
                     f"vs convex {C.info['residuals']['worst_error']:.4f}")
    emit(args, summary, "\n".join(lines))
    return 0 if np.isfinite(res_d.worst_error) else 1


def _plot(png, plant, C, D, band, reference_design=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from rths_design.compensation.plot import plot_compensated

    f = np.linspace(band[1] * 1e-3, 3 * band[1], 600)
    P = plant.frequency_response(f)
    curves = {"uncompensated": P}
    if reference_design is not None:
        curves["inverse"] = reference_design.frf(f) * P
    curves[C.method] = C.frf(f) * P
    curves[f"{C.method}, discrete"] = D.frf(f) * P
    fig = plot_compensated(f, curves, band, title=f"compensated path (predicted), {D.method}")
    fig.savefig(png, dpi=110)
    plt.close(fig)


register = subcommand("compensate", __doc__, "design a compensator from a fit and export a filter bundle",
                      _arguments, _run)
