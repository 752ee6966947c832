"""``rths stability``: exact delay margins of an RTHS loop described in a file.

``rths stability LOOP.json [--json] [--plot FILE] [--certificate]
[--motion PATH --scale X]`` reads the loop (schema in
:mod:`rths_design.stability.loopfile`), and prints the critical delay
(exact), the delay present and the headroom, the stable delay intervals, the
neutral status and ``|L(j inf)|``, the PSI and its sensitivity class, the
closed-loop modes at the present delay, the worst case over the file's
``uncertainty`` ranges (if any), an LMI certificate with ``--certificate``
(strictly proper loops), and the cart feasibility for a ground motion with
``--motion`` (Realization 2).  ``--plot`` draws the spectral abscissa against
delay with the margin marked.
"""

from __future__ import annotations

import math

from rths_design.cli import emit
from rths_runtime.validate import option, positive

__all__ = ["register", "summarize"]


def register(subparsers):
    """Add ``stability`` to the ``rths`` parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``rths`` parser's subcommand collection.
    """
    p = subparsers.add_parser("stability", help="exact delay margins of an RTHS loop",
                              description="Exact delay margin, stability intervals, PSI, neutral "
                                          "status and worst case of the loop in LOOP.json.")
    p.add_argument("loop", metavar="LOOP.json", help="loop description (schema rths.loop/1)")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--plot", metavar="FILE", help="figure of spectral abscissa against delay")
    p.add_argument("--certificate", action="store_true",
                   help="add the Wirtinger LMI certificate (strictly proper loops)")
    p.add_argument("--motion", metavar="PATH", help="ground motion for the cart feasibility (R2)")
    p.add_argument("--scale", type=option(positive), default=1.0, metavar="X",
                   help="ground-motion scale for --motion (default 1)")
    p.set_defaults(func=_run)
    from rths_runtime.cli import declare_files

    declare_files(p, inputs=[("loop", ""), ("motion", "--motion")], outputs=[("plot", "--plot")])


def _fmt(x, unit="ms", factor=1e3):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if x == math.inf:
        return "inf"
    return f"{factor * x:.4g} {unit}"


def summarize(spec, *, certificate=False, motion=None, scale=1.0) -> dict:
    """Summary dict of a loaded loop (what the command prints).

    Parameters
    ----------
    spec : LoopSpec
        From :func:`rths_design.stability.loopfile.load_loop`.
    certificate : bool
        Include the LMI certificate.
    motion : GroundMotion, optional
        Ground motion for the cart feasibility.
    scale : float
        Its scale.
    """
    from rths_design.errors import InputError
    from rths_design.stability import delay_margin, psi

    res = delay_margin(spec.open_loop, tau_max=spec.tau_max)
    present = float(sum(spec.delays.values()))
    p = psi(res.tau)
    out = {"loop": spec.source, "margin": res.as_dict(), "delays": spec.delays,
           "delay_present": present, "headroom": res.tau - present,
           "stable_at_present_delay": any(lo <= present < hi for lo, hi in res.stable_intervals),
           "psi": {"value": p.value, "sensitivity": p.sensitivity}}
    if spec.loop is not None:
        out["modes_hz_zeta"] = [[f, z] for f, z in spec.loop.modes(present)]
        out["realization"] = spec.loop.name
    if spec.uncertainty.get("ranges"):
        from rths_design.stability.uncertainty import Realization2Headroom, worst_case
        if spec.loop is None or spec.loop.name != "realization2":
            raise InputError(f"{spec.source}: uncertainty ranges are supported for "
                             "realization 2 loops")
        unc = spec.uncertainty
        build = dict(spec.build)
        objective = Realization2Headroom(build.pop("structure"), **build)
        try:
            ranges = {k: tuple(v) for k, v in unc["ranges"].items()}
        except (TypeError, AttributeError):
            raise InputError(f"{spec.source}: uncertainty.ranges must map names to "
                             "[lo, hi]") from None
        wc = worst_case(ranges, objective, grid=int(unc.get("grid", 3)),
                        samples=int(unc.get("samples", 0)))
        out["worst_case"] = {"headroom": wc.value, "params": wc.params, "stages": wc.stages,
                             "quantiles": wc.quantiles, "evaluations": wc.evaluations}
    if certificate:
        from rths_design.stability.lmi import certified_delay
        if res.neutral or abs(res.gain_inf) > 0:
            out["certificate"] = {"h": None, "note": "biproper loop: no LMI certificate"}
        else:
            c = certified_delay(spec.open_loop, level=1,
                                h_max=None if res.tau == math.inf else 1.5 * res.tau)
            out["certificate"] = {"h": c.h, "condition": c.name}
    if motion is not None:
        from rths_design.stability.feasibility import cart_demand
        if spec.loop is None or spec.loop.name != "realization2":
            raise InputError("--motion: cart feasibility needs a realization 2 loop")
        d = cart_demand(spec.loop, motion.acc, motion.dt, scale=scale)
        out["feasibility"] = {"scale": d.scale, "stroke": d.stroke, "velocity": d.velocity,
                              "voltage": d.voltage, "stroke_limit": d.stroke_limit,
                              "voltage_limit": d.voltage_limit, "max_scale": d.max_scale,
                              "feasible": d.feasible}
    return out


def _text(out) -> str:
    m = out["margin"]
    tau = math.inf if m["tau"] == "inf" else m["tau"]
    lines = [f"loop: {out['loop']}" + (f" ({out['realization']})" if "realization" in out else ""),
             f"critical delay: {_fmt(tau)}  at {m['omega'] / (2 * math.pi):.4g} Hz"
             if m["omega"] is not None else f"critical delay: {_fmt(tau)}",
             f"delay present: {_fmt(out['delay_present'])}  headroom: {_fmt(out['headroom'])}"
             f"  ({'stable' if out['stable_at_present_delay'] else 'UNSTABLE'} at present delay)",
             f"neutral: {m['neutral']}  |L(j inf)| = {m['gain_inf']:.4g}  "
             f"unstable roots at zero delay: {m['rhp_at_zero']}",
             "stable delay intervals: " + (", ".join(
                 f"[{_fmt(lo if lo != 'inf' else math.inf)}, "
                 f"{_fmt(hi if hi != 'inf' else math.inf)})"
                 for lo, hi in m["stable_intervals"]) or "none"),
             f"PSI: {out['psi']['value']:.3f} ({out['psi']['sensitivity']} sensitivity)"]
    if "modes_hz_zeta" in out:
        lines.append("modes at present delay: " + ", ".join(
            f"{f:.3f} Hz / {100 * z:.2f} %" for f, z in out["modes_hz_zeta"]))
    if "worst_case" in out:
        wc = out["worst_case"]
        lines.append(f"worst-case headroom: {_fmt(wc['headroom'])} at {wc['params']} "
                     f"({wc['evaluations']} evaluations)")
    if "certificate" in out:
        c = out["certificate"]
        lines.append(f"LMI certificate: {_fmt(c['h'])} ({c.get('condition', c.get('note'))})")
    if "feasibility" in out:
        f = out["feasibility"]
        lines.append(f"cart at scale {f['scale']:g}: stroke {1e3 * f['stroke']:.1f} mm "
                     f"(limit {1e3 * f['stroke_limit']:.0f}), {f['voltage']:.2f} V (limit "
                     f"{f['voltage_limit']:.0f}), speed {f['velocity']:.3f} m/s; largest feasible "
                     f"scale {f['max_scale']:.3g}")
    return "\n".join(lines)


def _plot(spec, out, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from rths_design.stability import spectral_abscissa

    m = out["margin"]
    tau = math.inf if m["tau"] == "inf" else m["tau"]
    span = 3 * tau if 0 < tau < math.inf else 0.05
    taus = np.linspace(0.0, span, 40)
    sa = spectral_abscissa(spec.open_loop, taus, N=24)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(1e3 * taus, sa, "-")
    ax.axhline(0.0, color="k", lw=0.8)
    if 0 < tau < math.inf:
        ax.axvline(1e3 * tau, color="r", ls="--", label=f"margin {1e3 * tau:.3g} ms")
        ax.legend()
    ax.set_xlabel("loop delay (ms)")
    ax.set_ylabel("spectral abscissa (1/s)")
    ax.set_title("rightmost characteristic root against delay")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def _run(args):
    from rths_design.stability.loopfile import load_loop

    spec = load_loop(args.loop)
    motion = None
    if args.motion:
        from rths_design.io.ground_motion import load_ground_motion
        motion = load_ground_motion(args.motion)
    if not args.scale > 0 or not math.isfinite(args.scale):
        from rths_design.errors import InputError
        raise InputError(f"--scale: must be a finite number > 0, got {args.scale}")
    out = summarize(spec, certificate=args.certificate, motion=motion, scale=args.scale)
    if args.plot:
        from rths_design.cli._common import write_outputs

        write_outputs((args.plot, lambda tmp: _plot(spec, out, tmp)))
        out["plot"] = args.plot
    emit(args, out, _text(out))
    return 0
