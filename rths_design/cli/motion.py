"""``rths motion``: a ground motion turned into a table displacement command.

``rths motion PATH [--scale X | --fit-table | --fit-bundle BUNDLE] [--fs HZ] [--band LO HI] [--pad S]
[-o FILE]`` reads a ground motion (PEER AT2 or two-column text; ``PATH`` = ``kanai-tajimi`` makes a
seeded stochastic one), converts it with
:func:`rths_design.io.motion_to_table_command`, prints its PGA, duration,
peaks and feasibility on the table (with the largest feasible scale), and
writes a record with ``table_cmd`` (m) and ``ground_acc`` (the scaled,
time-scaled ground acceleration, m/s^2).  ``--fit-table`` picks
:data:`FIT_FRACTION` of the largest feasible scale; ``--fit-bundle`` the
smaller of that and :data:`BUNDLE_FRACTION` of the largest scale the test
bundle's pre-run check accepts (:func:`rths_runtime.loops.preflight.preflight`,
what ``rths run --bundle`` checks), so the motion written is one the test
will run.  Without ``-o`` it only
reports (exit 0, feasible or not); with ``-o`` an infeasible scale is an error
(exit 2) and nothing is written.
"""

from __future__ import annotations

from rths_design.cli import emit
from rths_design.cli._common import HERTZ, NUMBER, POSITIVE, add_output_options, check_band, finish
from rths_runtime.validate import nonnegative, option

__all__ = ["register", "FIT_FRACTION", "BUNDLE_FRACTION", "SYNTHETIC"]

#: Fraction of the largest feasible scale chosen by ``--fit-table``: leaves
#: 10 % for the servo's tracking error and overshoot on top of the stroke margin.
FIT_FRACTION = 0.9
#: Fraction of the largest scale a test bundle's pre-run check accepts chosen by ``--fit-bundle``: the check
#: already holds its stated margins and the identification's spreads; 2 % keeps a rerun of the check (another
#: settle window's bias) from refusing the motion it scaled.
BUNDLE_FRACTION = 0.98
#: ``PATH`` value that asks for a Kanai-Tajimi motion instead of a file.
SYNTHETIC = "kanai-tajimi"


def register(subparsers):
    """Add ``motion`` to the ``rths`` parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``rths`` parser's subcommand collection.
    """
    p = subparsers.add_parser("motion", help="ground motion -> table displacement command, with feasibility",
                              description="Convert a ground motion to a table displacement command, report "
                                          "its peaks against the table's limits and the largest feasible "
                                          "scale, and write it as a record (table_cmd, ground_acc).")
    p.add_argument("path", metavar="PATH", help=f"AT2 or two-column (t, a) file, or '{SYNTHETIC}'")
    group = p.add_mutually_exclusive_group()
    group.add_argument("--scale", type=NUMBER, default=1.0, metavar="X", help="amplitude factor (default 1)")
    group.add_argument("--fit-table", action="store_true",
                       help=f"use {100 * FIT_FRACTION:g} %% of the largest scale the table can play")
    group.add_argument("--fit-bundle", metavar="BUNDLE", default=None,
                       help=f"the smaller of --fit-table and {100 * BUNDLE_FRACTION:g} %% of the largest scale the "
                            "test bundle's pre-run check accepts (what rths run --bundle checks)")
    p.add_argument("--fs", type=POSITIVE, default=1000.0, metavar="HZ", help="loop rate of the command, Hz (default 1000)")
    p.add_argument("--time-scale", type=POSITIVE, default=1.0, metavar="X",
                   help="time compression: model time = record time / X, accelerations unchanged (default 1)")
    p.add_argument("--band", type=HERTZ, nargs=2, default=(0.1, 20.0), metavar=("LO", "HI"),
                   help="band-pass corners, Hz of model time (default 0.1 20)")
    p.add_argument("--pad", type=option(nonnegative, unit="s"), default=None, metavar="S",
                   help="quiet time before and after the motion, s (default 1.5 / LO: the band-pass's settling)")
    p.add_argument("--units", choices=("m/s^2", "g"), default="m/s^2",
                   help="units of a two-column file's acceleration (default m/s^2)")
    p.add_argument("--seed", type=int, default=None, metavar="N", help=f"seed for '{SYNTHETIC}' (default 0)")
    p.add_argument("--duration", type=POSITIVE, default=None, metavar="S",
                   help=f"length of '{SYNTHETIC}', s (default 20)")
    add_output_options(p, ("FILE", "record to write (.csv, .npz or .mat)"), required=False)
    p.set_defaults(func=_run)
    from rths_runtime.cli import declare_files

    declare_files(p, inputs=[("fit_bundle", "--fit-bundle")], outputs=[("output", "-o")],
                  extra=lambda args: ([] if args.path == SYNTHETIC else [("", args.path)], []))


def _load(args):
    from rths_design.errors import InputError
    from rths_design.io import kanai_tajimi, load_ground_motion

    if args.path == SYNTHETIC:
        if args.duration is not None:
            from rths_runtime.validate import sample_count

            sample_count(args.duration, 200.0, "--duration")  # kanai_tajimi's 5 ms step
        return kanai_tajimi(duration=20.0 if args.duration is None else args.duration,
                            seed=0 if args.seed is None else args.seed)
    given = [f"--{name}" for name in ("seed", "duration") if getattr(args, name) is not None]
    if given:
        raise InputError(f"{given[0]}: only for PATH = {SYNTHETIC}, not for a file ({args.path})")
    return load_ground_motion(args.path, units=args.units)


def _run(args):
    from rths_design.errors import InputError
    from rths_design.io import feasibility, motion_to_table_command
    from rths_runtime.rig import G

    from rths_runtime.validate import MAX_SAMPLES, fail

    band = check_band(args.band)
    motion = _load(args)
    # the command's length before it is made (motion_to_table_command pads it by a few seconds at most)
    n = motion.duration / args.time_scale * args.fs
    if n > MAX_SAMPLES:
        fail(f"a command of at most {MAX_SAMPLES} samples", f"{n:.3g} samples ({motion.duration:g} s / "
             f"{args.time_scale:g} at {args.fs:g} Hz)", source="--fs, --time-scale", described=True)
    options = {"fs": args.fs, "time_scale": args.time_scale, "band": band, "pad": args.pad}
    scale, test_check = args.scale, None
    if args.fit_table or args.fit_bundle:
        unit_command = motion_to_table_command(motion, scale=1.0, **options)
        scale = FIT_FRACTION * feasibility(unit_command).max_scale
        if args.fit_bundle:
            test_check = _bundle_scale(args.fit_bundle, unit_command.displacement, args.fs)
            scale = min(scale, BUNDLE_FRACTION * test_check.max_scale)
    command = motion_to_table_command(motion, scale=scale, **options)
    report = feasibility(command)
    summary = {
        "motion": motion.name, "source": motion.source.get("path", motion.source.get("format")),
        "npts": motion.npts, "dt": motion.dt, "duration": motion.duration,
        "pga": motion.pga, "pga_g": motion.pga / G, "pga_scaled": abs(scale) * motion.pga,
        "scale": scale, "time_scale": args.time_scale,
        "command_duration": command.displacement.size / args.fs, "feasibility": report.as_dict(),
        "output": None,
    }
    if test_check is not None:
        summary["bundle_check"] = {"bundle": args.fit_bundle, "max_scale": test_check.max_scale,
                                   "binding": test_check.binding, "fraction": BUNDLE_FRACTION}
    text = (f"{motion.name}: {motion.npts} samples at dt {motion.dt:g} s ({motion.duration:.2f} s), "
            f"PGA {motion.pga:.4g} m/s^2 ({motion.pga / G:.4g} g)\n"
            f"command: scale {scale:.4g} (PGA {abs(scale) * motion.pga:.4g} m/s^2), time scale {args.time_scale:g}, "
            f"{command.displacement.size / args.fs:.2f} s at {args.fs:g} Hz\n{report.text()}")
    if test_check is not None:
        text += (f"\n{args.fit_bundle}: its pre-run check accepts up to {test_check.max_scale:.4g} times this motion "
                 f"(binding: {test_check.binding}); chosen {scale:.4g}")
    if not report.feasible and args.output:
        emit(args, summary, text)
        raise InputError(f"--scale: {scale:g} exceeds the largest feasible scale {report.max_scale:.4g} "
                         f"({report.binding} binds); nothing written")
    if args.output:
        summary["output"] = str(_write(args, motion, command, report))
        text += f"\nwrote {summary['output']}"
    return finish(args, summary, text)


def _bundle_scale(path, displacement, fs):
    """The pre-run check of the test bundle ``path`` on ``displacement`` (scale 1): its largest passing scale."""
    from rths_design.errors import InputError
    from rths_runtime.bundle import load_test_bundle
    from rths_runtime.loops.preflight import preflight

    check = preflight(load_test_bundle(path, fs=fs), [float(v) for v in displacement])
    if not check.max_scale > 0:
        raise InputError(f"--fit-bundle: {path}: no scale of this motion passes its pre-run check "
                         f"(binding: {check.binding}); nothing written")
    return check


def _write(args, motion, command, report):
    from rths_design.io import Record, save_record

    meta = {"motion": motion.name, "motion_source": {k: v for k, v in motion.source.items() if k != "header"},
            "scale": command.scale, "time_scale": command.time_scale, "band": list(command.band),
            "pad": command.pad, "feasibility": report.as_dict()}
    record = Record(command.fs, {"table_cmd": command.displacement, "ground_acc": command.ground_acc},
                    {"table_cmd": "m", "ground_acc": "m/s^2"}, meta)
    return save_record(record, args.output)
