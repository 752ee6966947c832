"""``rths building``: fit an n-story shear building to base-to-floor FRFs.

``rths building FRF.json ... --stories N (--mass KG [KG ...] | --known-mass FLOOR KG)
[--damping modal|rayleigh] [--band LO HI] [--sensor-gains [--calibrate-from RECORD]] [-o MODEL.json] [--json]``

FRF outputs are the absolute floor accelerations over the base acceleration,
bottom floor first.  Give every mass, or one known mass (the others follow
from the mode shapes): acceleration ratios alone do not fix the mass scale.

``--sensor-gains`` also fits each floor accelerometer's sensitivity relative
to the FRFs' input (the table accelerometer): a floor sensor 1 % off its
nominal sensitivity biases the building and, in a hybrid loop, its modes.
``--calibrate-from RECORD`` (a playback record with ``table_pos`` and
``table_acc``, e.g. the one the FRFs came from) calibrates the table
accelerometer against the encoder's second difference, which makes every
gain absolute.  The gains go into MODEL.json (``sensor_gains``: ``gains``
per channel and where each came from), where ``rths bundle`` (the loop
accelerometer's) and ``rths evaluate --gains`` read them.
"""

from __future__ import annotations

from rths_design.cli._common import COUNT, HERTZ, POSITIVE, add_output_options, check_band, finish, load_frfs, subcommand

__all__ = ["register"]


def _arguments(p):
    p.add_argument("frfs", nargs="+", metavar="FRF.json", help="base-to-floor FRFs, bottom floor first")
    p.add_argument("--stories", type=COUNT, required=True, metavar="N", help="number of stories")
    p.add_argument("--mass", type=POSITIVE, nargs="+", default=None, metavar="KG", help="all floor masses, kg")
    p.add_argument("--known-mass", type=POSITIVE, nargs=2, default=None, metavar=("FLOOR", "KG"),
                   help="one known floor mass (floor counted from 1), kg")
    p.add_argument("--damping", default="modal", choices=["modal", "rayleigh"], help="damping targets")
    p.add_argument("--band", type=HERTZ, nargs=2, default=None, metavar=("LO", "HI"), help="fit band, Hz")
    p.add_argument("--no-refine", action="store_true", help="skip the nonlinear refinement on the FRFs")
    p.add_argument("--sensor-gains", action="store_true",
                   help="also fit each floor accelerometer's gain relative to the FRFs' input (written to MODEL.json)")
    p.add_argument("--calibrate-from", default=None, metavar="RECORD",
                   help="with --sensor-gains: playback record (table_pos, table_acc) calibrating the table "
                        "accelerometer on its encoder, so the gains are absolute")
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
    if args.calibrate_from and not args.sensor_gains:
        raise InputError("--calibrate-from: give --sensor-gains too (it calibrates the fitted sensor gains)")
    if args.sensor_gains and args.no_refine:
        raise InputError("--sensor-gains: the gains are fitted by the refinement; drop --no-refine")
    frfs = load_frfs(args.frfs)
    fit = ShearBuildingFit(n_stories=args.stories, masses=args.mass, known_mass=known, damping=args.damping,
                           band=check_band(args.band), refine=not args.no_refine,
                           sensor_gains=args.sensor_gains).fit(frfs)
    model = fit.model_
    rep = fit.report_
    calibration = _calibration(args, frfs, fit) if args.sensor_gains else None
    lines = [f"{'story':>5} {'m (kg)':>9} {'k (N/m)':>10} {'c (N s/m)':>10}"]
    for i in range(model.n_stories):
        lines.append(f"{i + 1:5d} {model.masses[i]:9.4f} {model.stiffness[i]:10.3f} {model.damping[i]:10.4f}")
    for j, (f, z) in enumerate(zip(rep["model_freq_hz"], rep["model_damping"])):
        lines.append(f"mode {j + 1}: {f:.4f} Hz, zeta {z:.4f} (identified {rep['identified_freq_hz'][j]:.4f} Hz, "
                     f"{rep['identified_damping'][j]:.4f})")
    lines.append("fit RMS error per floor: " + ", ".join(
        f"{d:.3f} dB / {g:.2f} deg" for d, g in zip(rep["rms_db"], rep["rms_deg"])))
    document = model
    if calibration is not None:
        gains = calibration["gains"]
        lines.append("accelerometer sensitivities (relative to nominal"
                     + (f"; table_acc calibrated on the encoder of {args.calibrate_from}): " if args.calibrate_from
                        else "; table_acc taken as nominal, not calibrated): ")
                     + ", ".join(f"{ch} {g:.4f}" for ch, g in gains.items()))
        spread = _spread(args, frfs, fit)
        lines.append(f"reported spreads: response {100 * spread['response']:.2f} %, sensitivity "
                     + ", ".join(f"{ch} {100 * g:.2f} %" for ch, g in spread["sensor_gain"].items())
                     + " (rths bundle carries them to the pre-run check)")
        document = _Calibrated(model, calibration, spread)
    summary = {"model": model.to_dict(), "report": rep, "output": args.output}
    if calibration is not None:
        summary["sensor_gains"] = calibration
        summary["uncertainty"] = document.uncertainty
    return finish(args, summary, "\n".join(lines), document, args.output)


class _Calibrated:
    """The building document with its ``sensor_gains`` block (what ``-o`` writes)."""

    def __init__(self, model, calibration, uncertainty=None):
        self.model, self.calibration, self.uncertainty = model, calibration, uncertainty

    def to_json(self, path):
        """Write the document to ``path`` atomically."""
        from rths_runtime.jsonio import write_json

        doc = dict(self.model.to_dict(), sensor_gains=self.calibration)
        if self.uncertainty:
            doc["uncertainty"] = self.uncertainty
        write_json(path, doc, indent=self.model.JSON_INDENT)


def _spread(args, frfs, fit):
    """The fit's reported spreads (:func:`rths_design.sysid.spread.building_spread`): MODEL.json's ``uncertainty``."""
    from rths_design.sysid.spread import building_spread

    record = None
    if args.calibrate_from:
        from rths_design.cli._common import load_record

        record = load_record(args.calibrate_from, ("table_pos", "table_acc"))
    return building_spread(fit, frfs, record)


def _calibration(args, frfs, fit):
    """The ``sensor_gains`` block: the fit's relative gains, absolute with ``--calibrate-from``."""
    from rths_design.errors import InputError
    from rths_design.sysid.delays import sensor_calibration
    from rths_design.sysid.modal import merge_frfs

    frf = merge_frfs(frfs)
    outputs = list(frf.outputs)
    if len(set(outputs)) != len(outputs):
        raise InputError(f"--sensor-gains: the FRFs' outputs must be distinct channels, got {outputs}")
    fit_source = {"fit": "rths building --sensor-gains", "frfs": [str(f) for f in args.frfs]}
    record = None
    if args.calibrate_from:
        from rths_design.cli._common import load_record

        if frf.input != "table_acc":
            raise InputError(f"--calibrate-from: the table accelerometer is calibrated, but the FRFs' input is "
                             f"{frf.input!r}; give FRFs from table_acc")
        record = load_record(args.calibrate_from, ("table_pos", "table_acc"),
                             " (give the playback record of the FRFs: it must have the encoder and the table "
                             "accelerometer)")
    return sensor_calibration(dict(zip(outputs, fit.gains_)), record, fit=fit_source,
                              record_name=args.calibrate_from)


register = subcommand("building", __doc__, "fit a shear-building model to floor FRFs", _arguments, _run,
                      inputs=[("frfs", ""), ("calibrate_from", "--calibrate-from")], outputs=[("output", "-o")])
