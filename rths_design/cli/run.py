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
(inputs -> a :class:`Plan`: rate, table command, metadata; each source of a
command is one entry of :data:`COMMAND_SOURCES`) and :func:`execute` (the plan
on the rig).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

from rths_design.cli import emit

__all__ = ["register", "add_arguments", "prepare", "execute", "Plan", "COMMAND_SOURCES", "EXIT_TRIPPED",
           "START_TOLERANCE"]
# ``--bundle/--motion/--scale/--compensator/--realtime`` (whole tests, Realization 1 and 2) run through
# rths_runtime.realizations.run_test; see docs/rths-loops.md.

#: Exit code of a run stopped by an interlock (bad input is 2).
EXIT_TRIPPED = 3
#: m; a table command must start within this of 0 (a step is a set-point trip).
START_TOLERANCE = 1e-5


@dataclass
class Plan:
    """What to play.

    Parameters
    ----------
    fs : float
        Loop rate, Hz.
    table_cmd : list of float
        Table displacement command, m, one value per sample.
    metadata : dict, optional
        Copied into the run record's header (where the command came from).
    cart_cmd : list of float, optional
        Position command of cart ``cart`` relative to its floor, m.
    cart : int
        The cart ``cart_cmd`` drives.
    """

    fs: float
    table_cmd: object
    metadata: dict = field(default_factory=dict)
    cart_cmd: object = None
    cart: int = 1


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


def add_arguments(p):
    """Add the options of ``rths run`` (others append theirs here or in :data:`COMMAND_SOURCES`).

    Parameters
    ----------
    p : argparse.ArgumentParser
        The ``run`` subcommand's parser.
    """
    p.add_argument("--rig", required=True, metavar="SPEC",
                   help="twin:CONFIG or quanser[:CONFIG[:ID]], CONFIG one of table, full, top, bottom")
    p.add_argument("--excitation", metavar="FILE", help="record with a table_cmd channel (m) to play")
    p.add_argument("-o", "--output", required=True, metavar="RECORD", help="run record to write")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="twin's random seed (default 0)")
    p.add_argument("--paced", action="store_true", help="twin: pace the loop to the wall clock")
    p.add_argument("--status", action="store_true", help="print a live status line on stderr")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--bundle", metavar="BUNDLE.json", help="whole-test bundle (rths bundle): run Realization 1 or 2")
    p.add_argument("--motion", metavar="FILE", help="with --bundle: ground motion (AT2/two-column) or a record "
                                                   "with a table_cmd channel")
    p.add_argument("--scale", type=float, default=1.0, metavar="X", help="scale of the motion (default 1)")
    p.add_argument("--compensator", action="append", default=[], metavar="COMP.json",
                   help="playback: compensator filter bundle for the table or the cart command (repeatable)")
    p.add_argument("--cart", metavar="CART.json", help="playback: identified cart drive (rths cart) for the cart "
                                                      "loop's feed-forward")
    p.add_argument("--realtime", action="store_true", help="ask for real-time priority during the loop")


def _from_excitation(args):
    import numpy as np

    from rths_design.errors import InputError
    from rths_design.io import load_record
    from rths_design.limits import TABLE_LIMITS, check_peaks, peaks_of

    from rths_design.limits import CART_LIMITS

    record = load_record(args.excitation)
    # a record of an earlier run (it has the encoder, table_pos) replays its table command only: its
    # cartN_cmd is what that run's loop commanded (an R2 cart reference, or zeros), not an excitation
    replay = "table_pos" in record.channels
    carts = [] if replay else [c for c in (1, 2) if f"cart{c}_cmd" in record.channels]
    if len(carts) > 1:
        raise InputError(f"{args.excitation}: has both cart1_cmd and cart2_cmd; one cart per run")
    if "table_cmd" not in record.channels and not carts:
        record.channel("table_cmd")  # the standard one-line error naming the file and the channels it has
    commands, peaks = {}, {}
    for name, limits in (("table_cmd", TABLE_LIMITS), *((f"cart{c}_cmd", CART_LIMITS) for c in carts)):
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
                           "peaks": peaks if carts else peaks["table_cmd"]}}
    plan = Plan(record.fs, commands.get("table_cmd", [0.0] * n), meta)
    if carts:
        plan.cart, plan.cart_cmd = carts[0], commands[f"cart{carts[0]}_cmd"]
    return plan


def _from_motion(args):
    import math

    import numpy as np

    from rths_design.errors import InputError
    from rths_runtime.realizations import load_test_bundle

    if not getattr(args, "bundle", None):
        raise InputError("--motion needs --bundle (the test to run)")
    if not (math.isfinite(args.scale) and args.scale != 0):
        raise InputError(f"--scale must be a finite non-zero number, got {args.scale!r}")
    bundle = load_test_bundle(args.bundle)
    cmd = _motion_command(args.motion, bundle.fs) * args.scale
    meta = {"motion": {"path": str(args.motion), "scale": args.scale}, "bundle": str(args.bundle)}
    return Plan(bundle.fs, np.asarray(cmd, dtype=float).tolist(), meta)


def _motion_command(path, fs):
    """Table displacement command (m, at ``fs``) from a ground-motion file or a record with ``table_cmd``."""
    from rths_design.errors import InputError
    from rths_design.io import load_record
    from rths_design.io.ground_motion import load_ground_motion, motion_to_table_command

    try:
        record = load_record(path)
    except (InputError, ValueError, OSError, KeyError):
        record = None
    if record is not None and "table_cmd" in record.channels:
        if abs(record.fs - fs) > 1e-9 * fs:
            raise InputError(f"{path}: table_cmd is at {record.fs:g} Hz, the bundle runs at {fs:g} Hz")
        return record.channel("table_cmd")
    return motion_to_table_command(load_ground_motion(path), fs=fs).displacement


#: Option name -> function(args) -> Plan; exactly one source must be given.
COMMAND_SOURCES = {"excitation": _from_excitation, "motion": _from_motion}


def prepare(args):
    """Turn the parsed options into a :class:`Plan` (bad input raises ``InputError``).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``rths run`` options.

    Returns
    -------
    Plan
        From the one command source given (:data:`COMMAND_SOURCES`).
    """
    from rths_design.errors import InputError

    given = [name for name in COMMAND_SOURCES if getattr(args, name, None) is not None]
    if len(given) != 1:
        options = ", ".join(f"--{n.replace('_', '-')}" for n in COMMAND_SOURCES)
        raise InputError(f"give exactly one of {options} (got {len(given)})")
    return COMMAND_SOURCES[given[0]](args)


def execute(plan, args):
    """Play ``plan`` on the rig named by ``args.rig``.

    Parameters
    ----------
    plan : Plan
        Rate, table command and metadata (from :func:`prepare`).
    args : argparse.Namespace
        Parsed options: ``rig``, ``output``, ``seed``, ``paced``, ``status``.

    Returns
    -------
    dict
        The summary of :func:`rths_runtime.rths.run_playback` (``tripped`` and
        ``reason`` say whether an interlock stopped the run).
    """
    from rths_runtime.rths import open_rig, run_playback

    if getattr(args, "bundle", None):
        return _execute_test(plan, args)
    metadata = dict(plan.metadata, command_line={"rig": args.rig, "seed": args.seed, "paced": args.paced})
    applied = []
    for path in getattr(args, "compensator", None) or []:
        applied.append(_apply_compensator(plan, path))
    if applied:
        metadata["compensator"] = applied[0] if len(applied) == 1 else applied
    cart_ff = None
    if getattr(args, "cart", None):
        cart_ff, metadata["cart_drive"] = _cart_feedforward(plan, args.cart)
    rig = open_rig(args.rig, fs=plan.fs, seed=args.seed, paced=args.paced, recorder=args.output,
                   metadata=metadata)
    if plan.cart_cmd is not None and plan.cart not in rig.carts:
        rig.card.close()
        from rths_design.errors import InputError

        raise InputError(f"{args.excitation}: cart{plan.cart}_cmd needs cart {plan.cart} free; configuration "
                         f"{rig.config!r} has {'cart ' + str(list(rig.carts)) if rig.carts else 'no free cart'} "
                         f"(cart 1 is free in 'bottom')")
    status = (lambda line: print(line, file=sys.stderr)) if args.status else None
    try:
        return run_playback(rig, plan.table_cmd, status=status, cart_cmd=plan.cart_cmd, cart=plan.cart,
                            cart_ff=cart_ff)
    finally:
        rig.card.close()


def _apply_compensator(plan, path):
    """Filter the plan's table or cart command through the bundle's matching filter; what was done."""
    from rths_design.errors import InputError
    from rths_runtime.bundle import load_bundle

    comp = load_bundle(path, fs=plan.fs)
    c = plan.cart
    for name, target in (("table", "table"), ("table_pos", "table"), (f"cart{c}", "cart"), (f"cart{c}_pos", "cart")):
        if name in comp.filters:
            break
    else:
        if len(comp.filters) != 1:
            raise InputError(f"{path}: no filter named table, table_pos, cart{c} or cart{c}_pos among "
                             f"{sorted(comp.filters)}")
        name = next(iter(comp.filters))
        if plan.cart_cmd is not None and any(plan.table_cmd):
            raise InputError(f"{path}: its one filter {name!r} could serve the table or cart {c}; name it "
                             f"table_pos or cart{c}_pos")
        target = "cart" if plan.cart_cmd is not None else "table"
    if target == "cart":
        if plan.cart_cmd is None:
            raise InputError(f"{path}: its filter {name!r} is for cart {c}, but the excitation has no cart{c}_cmd")
        plan.cart_cmd = comp.make_filter(name).run(plan.cart_cmd)
    else:
        plan.table_cmd = comp.make_filter(name).run(plan.table_cmd)
    return {"path": str(path), "filter": name, "command": target}


def _cart_feedforward(plan, path):
    """The cart loop's feed-forward from an identified drive (``rths cart``), and its description."""
    from rths_design.errors import InputError
    from rths_design.sysid.cart import CartDriveModel
    from rths_runtime.rths import CartFeedForward

    if plan.cart_cmd is None:
        raise InputError(f"--cart {path}: the excitation has no cart command (cart1_cmd or cart2_cmd) to feed forward")
    drive = CartDriveModel.from_json(path)
    ff = CartFeedForward(drive.mass, drive.force_per_volt, drive.damping, drive.coulomb, plan.fs)
    return ff, {"path": str(path), "mass": drive.mass, "force_per_volt": drive.force_per_volt,
                "damping": drive.damping, "coulomb": drive.coulomb}


def _execute_test(plan, args):
    """Run the whole test of ``args.bundle`` with the plan's ground motion."""
    from rths_runtime.realizations import load_test_bundle, open_test_rig, run_test

    bundle = load_test_bundle(args.bundle)
    if abs(plan.fs - bundle.fs) > 1e-9 * bundle.fs:
        from rths_design.errors import InputError

        raise InputError(f"the command is at {plan.fs:g} Hz, the bundle {args.bundle} runs at {bundle.fs:g} Hz")
    metadata = dict(plan.metadata, command_line={"rig": args.rig, "seed": args.seed, "paced": args.paced})
    rig = open_test_rig(args.rig, bundle, seed=args.seed, paced=args.paced, metadata=metadata)
    status = (lambda line: print(line, file=sys.stderr)) if args.status else None
    try:
        summary = run_test(rig, bundle, plan.table_cmd, recorder=args.output, status=status,
                           realtime=getattr(args, "realtime", False))
    finally:
        rig.card.close()
    summary.setdefault("max_tracking_error", float("nan"))
    return summary


def _run(args):
    plan = prepare(args)
    summary = execute(plan, args)
    peaks = summary.get("peaks", {})
    tracking = summary["max_tracking_error"]
    text = (f"{summary['samples']} samples ({summary['duration']:.3f} s) on {args.rig}, record {summary['record']}\n"
            f"peak table position {1e3 * peaks.get('table_pos', 0.0):.2f} mm"
            + (f", tracking error {1e3 * tracking:.3f} mm" if tracking == tracking else "")
            + f", overruns {summary['overruns']}")
    if "realization" in summary:
        text += f", Realization {summary['realization']}"
    emit(args, summary, text)
    if summary.get("tripped"):
        print(f"rths run: interlock tripped: {summary['reason']}; record kept in {summary['record']}",
              file=sys.stderr)
        return EXIT_TRIPPED
    return 0
