"""``rths building``: fit an n-story shear building to base-to-floor FRFs.

``rths building FRF.json ... --stories N (--mass KG [KG ...] | --known-mass FLOOR KG)
[--damping modal|rayleigh] [--band LO HI] [-o MODEL.json] [--json]``

FRF outputs are the absolute floor accelerations over the base acceleration,
bottom floor first.  Give every mass, or one known mass (the others follow
from the mode shapes): acceleration ratios alone do not fix the mass scale.
"""

from __future__ import annotations

from rths_design.cli._common import add_output_options, finish, load_frfs, subcommand

__all__ = ["register"]


def _arguments(p):
    p.add_argument("frfs", nargs="+", metavar="FRF.json", help="base-to-floor FRFs, bottom floor first")
    p.add_argument("--stories", type=int, required=True, metavar="N", help="number of stories")
    p.add_argument("--mass", type=float, nargs="+", default=None, metavar="KG", help="all floor masses, kg")
    p.add_argument("--known-mass", type=float, nargs=2, default=None, metavar=("FLOOR", "KG"),
                   help="one known floor mass (floor counted from 1), kg")
    p.add_argument("--damping", default="modal", choices=["modal", "rayleigh"], help="damping targets")
    p.add_argument("--band", type=float, nargs=2, default=None, metavar=("LO", "HI"), help="fit band, Hz")
    p.add_argument("--no-refine", action="store_true", help="skip the nonlinear refinement on the FRFs")
    add_output_options(p, ("MODEL.json", "model to write"), required=False,
                       json_help="print the model and report as JSON")


def _run(args):
    """Execute ``rths building`` on the parsed ``args``; returns the exit code 0 (errors raise)."""
    from rths_design.errors import InputError
    from rths_design.sysid.building import ShearBuildingFit

    if args.mass is not None and len(args.mass) != args.stories:
        raise InputError(f"--mass needs {args.stories} values (one per floor), got {len(args.mass)}")
    known = None
    if args.known_mass is not None:
        floor, kg = args.known_mass
        if floor != int(floor):
            raise InputError(f"--known-mass FLOOR must be an integer, got {floor}")
        known = (int(floor), kg)
    frfs = load_frfs(args.frfs)
    fit = ShearBuildingFit(n_stories=args.stories, masses=args.mass, known_mass=known, damping=args.damping,
                           band=args.band, refine=not args.no_refine).fit(frfs)
    model = fit.model_
    rep = fit.report_
    lines = [f"{'story':>5} {'m (kg)':>9} {'k (N/m)':>10} {'c (N s/m)':>10}"]
    for i in range(model.n_stories):
        lines.append(f"{i + 1:5d} {model.masses[i]:9.4f} {model.stiffness[i]:10.3f} {model.damping[i]:10.4f}")
    for j, (f, z) in enumerate(zip(rep["model_freq_hz"], rep["model_damping"])):
        lines.append(f"mode {j + 1}: {f:.4f} Hz, zeta {z:.4f} (identified {rep['identified_freq_hz'][j]:.4f} Hz, "
                     f"{rep['identified_damping'][j]:.4f})")
    lines.append("fit RMS error per floor: " + ", ".join(
        f"{d:.3f} dB / {g:.2f} deg" for d, g in zip(rep["rms_db"], rep["rms_deg"])))
    return finish(args, {"model": model.to_dict(), "report": rep, "output": args.output}, "\n".join(lines), model,
                  args.output)


register = subcommand("building", __doc__, "fit a shear-building model to floor FRFs", _arguments, _run)
