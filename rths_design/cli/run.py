"""``rths run``: play a test on the rig (the twin or the Quanser hardware) and record it.

``rths run --rig twin:CONFIG|quanser[:CONFIG] --excitation FILE -o RECORD [--seed N] [--paced]
[--compensator COMP.json ...] [--cart CART.json]``
plays the ``table_cmd`` channel of FILE (any format :func:`rths_design.io.load_record`
reads) open loop at FILE's sample rate, and a ``cart1_cmd`` or ``cart2_cmd``
channel on that free cart (the table then holds still unless FILE has both;
a record of an earlier run replays its ``table_cmd`` only), recording every channel to RECORD (the runtime's crash-safe format, readable
by ``load_record``).  ``--compensator`` filters a command through a filter
bundle (its filter named ``table``/``table_pos``, or ``cartN``/``cartN_pos``,
or its only filter for the command being played); ``--cart`` adds the
identified drive's feed-forward (``rths cart``) to the cart's position loop.

Exit codes: 0 the run completed; 2 bad input (one line on stderr, nothing
run); 3 an interlock tripped (its one-line reason on stderr, the record is
kept and its path printed).

The command is assembled in three steps so options can be added without
touching the others: :func:`add_arguments` (the parser), :func:`prepare`
(inputs -> a :class:`~rths_runtime.loops.command.Command`: rate, table
command, metadata; each source of a command is one entry of
:data:`COMMAND_SOURCES`) and :func:`execute` (the command on the rig:
:func:`rths_runtime.cli.execute`, the same code ``python -m rths_runtime run``
runs on the lab PC without the design stack).
"""

from __future__ import annotations

from rths_design.cli import emit
from rths_runtime.cli import EXIT_TRIPPED, add_run_options, execute, finish
from rths_runtime.loops.command import START_TOLERANCE, Command
from rths_runtime.validate import finite, option

__all__ = ["register", "add_arguments", "prepare", "execute", "COMMAND_SOURCES", "EXIT_TRIPPED",
           "START_TOLERANCE"]
# ``--bundle/--motion/--scale/--compensator/--realtime`` (whole tests, Realization 1 and 2) run through
# rths_runtime.loops.run_test; see docs/rths-loops.md.


def register(subparsers):
    """Add ``run`` to the ``rths`` parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``rths`` parser's subcommand collection.
    """
    p = subparsers.add_parser("run", help="play a table command on the twin or the rig and record it",
                              description="Play the table_cmd channel of an excitation record open loop on "
                                          "the twin or the Quanser rig, recording every channel.  Exit 0: "
                                          "done; 2: bad input; 3: an interlock tripped (record kept).")
    add_arguments(p)
    p.set_defaults(func=_run)
    from rths_runtime.cli import RUN_INPUTS, RUN_OUTPUTS, declare_files

    declare_files(p, inputs=(("excitation", "--excitation"), ("motion", "--motion")) + RUN_INPUTS,
                  outputs=RUN_OUTPUTS)


def add_arguments(p):
    """Add the options of ``rths run`` (others append theirs here or in :data:`COMMAND_SOURCES`).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``run`` subcommand's parser.
    """
    p.add_argument("--excitation", metavar="FILE", help="record with a table_cmd channel (m) to play")
    p.add_argument("--motion", metavar="FILE", help="with --bundle: ground motion (AT2/two-column) or a record "
                                                   "with a table_cmd channel")
    p.add_argument("--scale", type=option(finite), default=1.0, metavar="X", help="scale of the motion (default 1)")
    add_run_options(p)


def _from_excitation(args):
    import numpy as np

    from rths_design.errors import InputError
    from rths_design.io import load_record
    from rths_design.limits import TABLE_LIMITS, check_peaks, peaks_of

    from rths_design.limits import ACTUATOR_LIMITS, CART_LIMITS

    record = load_record(args.excitation, strict=getattr(args, "strict", False))
    # a record of an earlier run (it has the encoder, table_pos) replays its table command only: its
    # cartN_cmd is what that run's loop commanded (an R2 cart reference, or zeros), not an excitation
    replay = "table_pos" in record.channels
    carts = [] if replay else [c for c in (1, 2) if f"cart{c}_cmd" in record.channels]
    if len(carts) > 1:
        raise InputError(f"{args.excitation}: has both cart1_cmd and cart2_cmd; one cart per run")
    actuator = "act_cmd" in record.channels  # a servo-hydraulic actuator's desired displacement: played alone
    if actuator and ("table_cmd" in record.channels or carts):
        raise InputError(f"{args.excitation}: has act_cmd and a table or cart command; an actuator command plays "
                         f"alone")
    if "table_cmd" not in record.channels and not carts and not actuator:
        record.channel("table_cmd")  # the standard one-line error naming the file and the channels it has
    commands, peaks = {}, {}
    played = (("act_cmd", ACTUATOR_LIMITS),) if actuator else (
        ("table_cmd", TABLE_LIMITS), *((f"cart{c}_cmd", CART_LIMITS) for c in carts))
    for name, limits in played:
        if name not in record.channels:
            continue
        cmd = record.channel(name)
        if record.units.get(name) not in ("m", ""):
            raise InputError(f"{args.excitation}: {name} is in '{record.units[name]}', expected m")
        if abs(cmd[0]) > START_TOLERANCE:
            raise InputError(f"{args.excitation}: {name} starts at {1e3 * cmd[0]:.3g} mm; it must start at 0 "
                             f"(within {1e3 * START_TOLERANCE:g} mm)")
        report = check_peaks(peaks_of(cmd, record.fs), limits)
        if not report.feasible:
            key = report.binding
            raise InputError(f"{args.excitation}: {name} {key} peak {report.peaks[key]:.4g} exceeds the "
                             f"{limits.name}'s limit {report.limits[key]:.4g} (SI); scale it by at most "
                             f"{report.max_scale:.3g}")
        commands[name], peaks[name] = np.asarray(cmd, dtype=float).tolist(), report.peaks
    n = max(len(c) for c in commands.values())
    meta = {"excitation": {"path": str(args.excitation), "metadata": record.metadata,
                           "peaks": peaks if carts else peaks[played[0][0]]}}
    plan = Command(record.fs, commands.get("table_cmd", [0.0] * n), meta, source=args.excitation)
    if actuator:
        plan.act_cmd = commands["act_cmd"]
    if carts:
        plan.cart, plan.cart_cmd = carts[0], commands[f"cart{carts[0]}_cmd"]
    return plan


def _from_motion(args):
    import math

    import numpy as np

    from rths_design.errors import InputError
    from rths_runtime.bundle import load_test_bundle

    if not getattr(args, "bundle", None):
        raise InputError("--motion needs --bundle (the test to run)")
    if not (math.isfinite(args.scale) and args.scale != 0):
        raise InputError(f"--scale must be a finite non-zero number, got {args.scale!r}")
    bundle = load_test_bundle(args.bundle)
    cmd = _motion_command(args.motion, bundle.fs, getattr(args, "strict", False)) * args.scale
    meta = {"motion": {"path": str(args.motion), "scale": args.scale}, "bundle": str(args.bundle)}
    return Command(bundle.fs, np.asarray(cmd, dtype=float).tolist(), meta, source=args.motion)


def _motion_command(path, fs, strict=False):
    """Table displacement command (m, at ``fs``) from a ground-motion file or a record with ``table_cmd``."""
    from rths_design.errors import InputError
    from rths_design.io import load_record
    from rths_design.io.ground_motion import load_ground_motion, motion_to_table_command

    from rths_runtime.log import MAGIC

    try:
        record = load_record(path, strict=strict)
    except (InputError, ValueError, OSError, KeyError):
        try:
            with open(path, "rb") as handle:
                native = handle.read(len(MAGIC)) == MAGIC
        except OSError:
            native = False
        if native:  # a run record: its own error, not a ground motion's
            raise
        record = None
    if record is not None and "table_cmd" in record.channels:
        if abs(record.fs - fs) > 1e-9 * fs:
            raise InputError(f"{path}: table_cmd is at {record.fs:g} Hz, the bundle runs at {fs:g} Hz")
        return record.channel("table_cmd")
    return motion_to_table_command(load_ground_motion(path), fs=fs).displacement


#: Option name -> function(args) -> Command; exactly one source must be given.
COMMAND_SOURCES = {"excitation": _from_excitation, "motion": _from_motion}


def prepare(args):
    """Turn the parsed options into a command to play (bad input raises ``InputError``).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``rths run`` options.

    Returns
    -------
    rths_runtime.loops.command.Command
        From the one command source given (:data:`COMMAND_SOURCES`).
    """
    from rths_design.errors import InputError

    given = [name for name in COMMAND_SOURCES if getattr(args, name, None) is not None]
    if len(given) != 1:
        options = ", ".join(f"--{n.replace('_', '-')}" for n in COMMAND_SOURCES)
        raise InputError(f"give exactly one of {options} (got {len(given)})")
    return COMMAND_SOURCES[given[0]](args)


def _run(args):
    return finish(args, execute(prepare(args), args), "rths run", emit)
