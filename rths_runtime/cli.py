"""``python -m rths_runtime run``: play a command or run a test bundle on the rig (standard library only).

``python -m rths_runtime [--debug] run --rig quanser[:CONFIG[:ID]]|twin:CONFIG --command FILE -o RECORD
[--bundle TEST.json] [--compensator COMP.json ...] [--cart CART.json] [--seed N] [--paced] [--status]
[--json] [--realtime]``

* Without ``--bundle``: open-loop playback of FILE's ``table_cmd`` (and of a
  free cart's ``cart1_cmd``/``cart2_cmd``) at FILE's rate, each command
  optionally filtered through a compensator filter bundle (``--compensator``,
  its filter named ``table``/``table_pos``, ``cartN``/``cartN_pos``, or its only
  one) and the cart loop fed forward from an identified drive (``--cart``, a
  ``rths cart`` model).
* With ``--bundle``: the whole test (Realization 0, 1 or 2) with FILE's
  ``table_cmd`` as the ground (table) displacement, at the bundle's rate.

FILE is an ``.npz`` record as the design side writes it (``rths excite``,
``rths motion -o cmd.npz``) or an earlier run's record, read without numpy by
:mod:`rths_runtime.loops.command`; every channel goes to RECORD (the crash-safe
format of :mod:`rths_runtime.log`).  The lab PC needs nothing but the
standard library and, for ``quanser``, Quanser's SDK (``quanser.hardware``).

Exit codes: 0 the run completed; 2 bad input (one line on stderr,
``rths_runtime run: error: <message>``, nothing run; ``--debug`` shows the
traceback instead); 3 an interlock tripped (its one-line reason on stderr, the
record kept and its path printed); 130 interrupted.

The design side's ``rths run`` reads its inputs with numpy and then hands the
rig part to :func:`execute` and :func:`finish`, so both commands run the same
code on the rig.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from rths_runtime import rig as _rig
from rths_runtime.argparsing import ArgumentParser, check_files, declare_files
from rths_runtime.bundle import load_bundle, load_test_bundle
from rths_runtime.card import CardError
from rths_runtime.errors import RuntimeFault, TestError, stated_warnings
from rths_runtime.loops import CartFeedForward, check_feasible, open_rig, open_test_rig, run_playback, run_test
from rths_runtime.loops.actuator import execute_actuator, is_actuator_spec
from rths_runtime.loops.command import Command, CommandError, load_command
from rths_runtime.loops.preflight import preflight
from rths_runtime.loops.playcheck import check_command_range, check_filter_role, check_loop_rate, free_carts

__all__ = ["main", "build_parser", "ArgumentParser", "declare_files", "check_files", "add_run_options", "prepare", "execute", "finish", "summary_text",
           "load_cart_drive", "describe_compensator", "check_cart_drive", "user_errors", "run_cli", "stated_warnings", "EXIT_INPUT", "EXIT_TRIPPED", "EXIT_INTERRUPTED",
           "CART_DRIVE_SCHEMA", "emit"]

#: Exit code of bad input (one line on stderr, nothing run).
EXIT_INPUT = 2
#: Exit code of a run stopped by an interlock (the record is kept).
EXIT_TRIPPED = 3
#: Exit code of a run interrupted from the keyboard.
EXIT_INTERRUPTED = 130
#: ``schema`` of an identified cart drive model (``rths cart``).
CART_DRIVE_SCHEMA = "rths.cart_drive/1"
#: ``(dest, option)`` of the files ``run`` reads besides its command, and of the record it writes.
RUN_INPUTS = (("bundle", "--bundle"), ("compensator", "--compensator"), ("cart", "--cart"))
RUN_OUTPUTS = (("output", "-o"),)
_DRIVE_FIELDS = ("mass", "force_per_volt", "back_emf", "viscous", "coulomb", "bias")


def add_run_options(p):
    """Add the options shared by ``python -m rths_runtime run`` and ``rths run`` (rig, record, test, filters).

    Parameters
    ----------
    p : argparse.ArgumentParser
        A ``run`` parser; the caller adds where the command comes from.
    """
    p.add_argument("--rig", required=True, metavar="SPEC",
                   help="twin:CONFIG or quanser[:CONFIG[:ID]], CONFIG one of table, full, top, bottom; or a "
                        "servo-hydraulic actuator, twin:hydraulic or quanser:hydraulic[:ID] (plays act_cmd)")
    p.add_argument("-o", "--output", required=True, metavar="RECORD", help="run record to write")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="twin's random seed (default 0)")
    p.add_argument("--paced", action="store_true", help="twin: pace the loop to the wall clock")
    p.add_argument("--status", action="store_true", help="print a live status line on stderr")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--bundle", metavar="BUNDLE.json", help="whole-test bundle (rths bundle): run Realization 1 or 2")
    p.add_argument("--compensator", action="append", default=[], metavar="COMP.json",
                   help="playback: compensator filter bundle for the table or the cart command (repeatable)")
    p.add_argument("--cart", metavar="CART.json", help="playback: identified cart drive (rths cart) for the cart "
                                                      "loop's feed-forward")
    p.add_argument("--realtime", action="store_true", help="ask for real-time priority during the loop")
    p.add_argument("--strict", action="store_true",
                   help="refuse a damaged run record as the command (exit 2) instead of replaying its intact start")


def build_parser():
    """The ``python -m rths_runtime`` argument parser (one subcommand, ``run``).

    Returns
    -------
    argparse.ArgumentParser
        With the global ``--debug`` flag; parsed arguments carry ``command``
        (``"run"`` or None).
    """
    parser = ArgumentParser(prog="rths_runtime",
                                     description="RTHS runtime: run a test or play a command on the rig "
                                                 "(standard library and the Quanser SDK only).")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    p = sub.add_parser("run", help="run a test bundle or play a command on the rig and record it",
                       description="Play FILE's table_cmd (and a free cart's command) open loop, or run the "
                                   "whole test of --bundle with FILE's table_cmd as the ground displacement, "
                                   "on the twin or the Quanser rig, recording every channel.  Exit 0: done; "
                                   "2: bad input; 3: an interlock tripped (record kept).")
    p.add_argument("--command", required=True, dest="command_file", metavar="FILE",
                   help=".npz record (rths excite, rths motion) or run record with table_cmd (m) and/or "
                        "cart1_cmd/cart2_cmd")
    add_run_options(p)
    declare_files(p, inputs=(("command_file", "--command"),) + RUN_INPUTS, outputs=RUN_OUTPUTS)
    p.set_defaults(func=_run)
    return parser


def prepare(args):
    """Read and check ``args.command_file`` (and the bundle's rate) into a command to play.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed ``run`` options: ``command_file``, ``bundle``.

    Returns
    -------
    rths_runtime.loops.command.Command
        For a playback its table command is checked against the rig's
        set-point limits (stroke, velocity, acceleration) and its cart
        command against the cart stroke, before anything moves.
    """
    fs = load_test_bundle(args.bundle).fs if args.bundle else None
    command = load_command(args.command_file, fs=fs, strict=getattr(args, "strict", False))
    if args.bundle:  # the test checks the motion against its own plan (run_test)
        command.metadata.update(bundle=str(args.bundle))
        return command
    try:
        check_feasible(command.table_cmd, command.fs, stroke_margin=0.0)
    except TestError as exc:
        raise CommandError(f"{command.source}: table_cmd: {str(exc).removeprefix('motion: table ')}") from None
    limit = _rig.TripLimits().cart_stroke
    peak = max((abs(x) for x in command.cart_cmd or ()), default=0.0)
    if peak > limit:
        raise CommandError(f"{command.source}: cart{command.cart}_cmd peak {peak:.4g} m exceeds the cart stroke "
                           f"+/-{limit:.4g} m")
    return command


def execute(command, args):
    """Run ``command`` on the rig named by ``args.rig``: the test of ``args.bundle``, or a playback.

    Parameters
    ----------
    command : rths_runtime.loops.command.Command
        Rate, table (and cart) command, metadata and source file.
    args : argparse.Namespace
        Options of :func:`add_run_options`: ``rig``, ``output``, ``seed``,
        ``paced``, ``status``, ``bundle``, ``compensator``, ``cart``, ``realtime``.

    Returns
    -------
    dict
        The run's summary (:func:`rths_runtime.loops.run_playback` or
        :func:`rths_runtime.loops.run_test`); ``tripped`` and
        ``reason`` say whether an interlock stopped it.
    """
    if is_actuator_spec(args.rig):  # a servo-hydraulic actuator: its own channels, interlocks, compensator
        if getattr(args, "bundle", None):
            raise CommandError(f"--bundle: the whole-test bundles run on the shake table, not on {args.rig}")
        for path in (getattr(args, "compensator", None) or [])[:1]:  # what it was designed to do, before it runs
            print(describe_compensator(_actuator_compensator(path, command.fs)), file=sys.stderr)
        return execute_actuator(command, args)
    if getattr(args, "bundle", None):
        return _execute_test(command, args)
    # everything known offline is checked before the card is opened (playcheck)
    check_loop_rate(command.fs, command.source)
    carts = free_carts(args.rig)
    if command.cart_cmd is not None and carts is not None and command.cart not in carts:
        config = (args.rig.split(":") + ["full"])[1] or "full"
        raise CommandError(f"{command.source}: cart{command.cart}_cmd needs cart {command.cart} free; "
                           f"configuration {config!r} has "
                           f"{'cart ' + str(list(carts)) if carts else 'no free cart'} "
                           f"(cart 1 is free in 'bottom')")
    metadata = dict(command.metadata, command_line={"rig": args.rig, "seed": args.seed, "paced": args.paced})
    applied = []
    for path in getattr(args, "compensator", None) or []:
        applied.append(apply_compensator(command, path))
        print(describe_compensator(applied[-1]), file=sys.stderr)
    if applied:
        metadata["compensator"] = applied[0] if len(applied) == 1 else applied
        check_command_range(command, ", ".join(a["path"] for a in applied), what="compensated command")
    cart_ff = None
    if getattr(args, "cart", None):
        cart_ff, metadata["cart_drive"] = _cart_feedforward(command, args.cart)
    rig = open_rig(args.rig, fs=command.fs, seed=args.seed, paced=args.paced, recorder=args.output,
                   metadata=metadata)
    try:
        return run_playback(rig, command.table_cmd, status=_status(args), cart_cmd=command.cart_cmd,
                            cart=command.cart, cart_ff=cart_ff)
    finally:
        rig.card.close()


def _status(args):
    return (lambda line: print(line, file=sys.stderr)) if getattr(args, "status", False) else None


def apply_compensator(command, path):
    """Filter the command's table or cart channel through the matching filter of a filter bundle.

    Parameters
    ----------
    command : rths_runtime.loops.command.Command
        Filtered in place (``table_cmd`` or ``cart_cmd``).
    path : str
        Filter bundle at ``command.fs``: its filter ``table``/``table_pos`` or
        ``cartN``/``cartN_pos`` (N = ``command.cart``), or its only filter.

    Returns
    -------
    dict
        What was done: ``path``, ``filter``, ``command`` (``"table"`` or ``"cart"``).
    """
    comp = load_bundle(path, fs=command.fs)
    c = command.cart
    for name, target in (("table", "table"), ("table_pos", "table"), (f"cart{c}", "cart"), (f"cart{c}_pos", "cart")):
        if name in comp.filters:
            break
    else:
        if len(comp.filters) != 1:
            raise CommandError(f"{path}: no filter named table, table_pos, cart{c} or cart{c}_pos among "
                               f"{sorted(comp.filters)}")
        name = next(iter(comp.filters))
        if command.cart_cmd is not None and any(command.table_cmd):
            raise CommandError(f"{path}: its one filter {name!r} could serve the table or cart {c}; name it "
                               f"table_pos or cart{c}_pos")
        target = "cart" if command.cart_cmd is not None else "table"
    check_filter_role(comp.filters[name], "table" if target == "table" else f"cart{c}", str(path))
    if target == "cart":
        if command.cart_cmd is None:
            raise CommandError(f"{path}: its filter {name!r} is for cart {c}, but the excitation has no "
                               f"cart{c}_cmd")
        command.cart_cmd = comp.make_filter(name).run(command.cart_cmd)
    else:
        command.table_cmd = comp.make_filter(name).run(command.table_cmd)
    tolerance = (comp.filters[name].provenance.get("design") or {}).get("tolerance")
    return {"path": str(path), "filter": name, "command": target, "tolerance": tolerance}


def _actuator_compensator(path, fs):
    """What :func:`describe_compensator` needs of an actuator's compensator bundle (its tolerance record)."""
    comp = load_bundle(path, fs=fs)
    name = next((n for n, f in comp.filters.items() if f.input.get("name") == "act_cmd"), next(iter(comp.filters)))
    design = comp.filters[name].provenance.get("design") or {}
    kind = "feed-forward + feedback" if len(comp.filters) > 1 else "feed-forward"
    return {"path": str(path), "filter": name, "command": f"actuator ({kind})", "tolerance": design.get("tolerance")}


def describe_compensator(applied):
    """One line on a loaded compensator: its predicted band error against its tolerance, met or accepted.

    Parameters
    ----------
    applied : dict
        What :func:`apply_compensator` returned.

    Returns
    -------
    str
    """
    head = f"compensator {applied['path']} (filter {applied['filter']!r} on the {applied['command']} command)"
    tol = applied.get("tolerance")
    if not isinstance(tol, dict) or not isinstance(tol.get("predicted"), dict):
        return head + ": no predicted band error recorded (designed before the tolerance gate)"
    p, band = tol["predicted"], tol.get("band_hz", ["?", "?"])
    verdict = "met" if tol.get("met") else ("NOT met, accepted at design" if tol.get("accepted") else "NOT met")
    return (f"{head}: predicted {p['gain_db']:.2f} dB / {p['phase_deg']:.2f} deg over {band[0]:g}-{band[1]:g} Hz, "
            f"tolerance {tol['gain_db']:g} dB / {tol['phase_deg']:g} deg {verdict}")


def load_cart_drive(path):
    """Read an identified cart drive model (``rths cart``, schema :data:`CART_DRIVE_SCHEMA`).

    Parameters
    ----------
    path : str or os.PathLike
        The JSON file.

    Returns
    -------
    dict
        ``mass`` (kg), ``force_per_volt`` (N/V), ``back_emf``, ``viscous``
        (N s/m), ``coulomb`` (N), ``bias`` (N, 0 when absent).

    Raises
    ------
    CommandError
        Unreadable, another schema, unknown or missing fields, a value not a
        finite number, ``mass`` or ``force_per_volt`` not > 0, or a damping or
        friction term < 0.
    """
    source = str(path)
    try:
        with open(path, encoding="utf-8") as handle:
            d = json.load(handle)
    except OSError as exc:
        raise CommandError(f"{source}: cannot read ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise CommandError(f"{source}: not valid JSON ({exc})") from None
    if not isinstance(d, dict) or d.pop("schema", None) != CART_DRIVE_SCHEMA:
        raise CommandError(f"{source}: not an rths cart drive model (expected schema '{CART_DRIVE_SCHEMA}')")
    d.pop("uncertainty", None)  # the fit's reported spreads: the design's bundle step reads them
    d.pop("accelerometers", None)  # the cart and floor accelerometers rths cart fitted: rths bundle reads them
    try:
        return check_cart_drive(d)
    except CommandError as exc:
        raise CommandError(f"{source}: {exc}") from None


def check_cart_drive(fields):
    """Check the fields of a cart drive model (without ``schema``) and fill the optional ``bias``.

    Parameters
    ----------
    fields : dict
        ``mass``, ``force_per_volt``, ``back_emf``, ``viscous``, ``coulomb``
        and optionally ``bias`` (SI, see :func:`load_cart_drive`).

    Returns
    -------
    dict
        The six fields as floats.

    Raises
    ------
    CommandError
        Unknown or missing fields, a value not a finite number, ``mass`` or
        ``force_per_volt`` not > 0, or a damping or friction term < 0.
    """
    unknown = sorted(set(fields) - set(_DRIVE_FIELDS))
    missing = [n for n in _DRIVE_FIELDS[:5] if n not in fields]
    if unknown or missing:
        raise CommandError(f"cart drive model has unknown fields {unknown} or lacks {missing}")
    for name, v in fields.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CommandError(f"{name} must be a finite number, got {v!r}")
    d = fields
    if not (d["mass"] > 0 and d["force_per_volt"] > 0) or min(d["back_emf"], d["viscous"], d["coulomb"]) < 0:
        raise CommandError("need mass and force_per_volt > 0 and back_emf, viscous, coulomb >= 0")
    return {name: float(d.get(name, 0.0)) for name in _DRIVE_FIELDS}


def _cart_feedforward(command, path):
    """The cart loop's feed-forward from an identified drive, and its description for the record."""
    if command.cart_cmd is None:
        raise CommandError(f"--cart {path}: the excitation has no cart command (cart1_cmd or cart2_cmd) to feed "
                           f"forward")
    d = load_cart_drive(path)
    damping = d["back_emf"] + d["viscous"]
    ff = CartFeedForward(d["mass"], d["force_per_volt"], damping, d["coulomb"], command.fs)
    return ff, {"path": str(path), "mass": d["mass"], "force_per_volt": d["force_per_volt"],
                "damping": damping, "coulomb": d["coulomb"]}


def _execute_test(command, args):
    """Run the whole test of ``args.bundle`` with the command's table displacement as the ground motion."""
    bundle = load_test_bundle(args.bundle)
    if abs(command.fs - bundle.fs) > 1e-9 * bundle.fs:
        raise CommandError(f"the command is at {command.fs:g} Hz, the bundle {args.bundle} runs at {bundle.fs:g} Hz")
    check_loop_rate(bundle.fs, str(args.bundle))
    table = bundle.make_filter("table") if bundle.realization == 0 else None
    if table is not None:  # a playback test: its compensated command over the whole run, before anything moves
        check_command_range(Command(bundle.fs, table.run(command.table_cmd)), str(args.bundle),
                            what="compensated command")
    metadata = dict(command.metadata, command_line={"rig": args.rig, "seed": args.seed, "paced": args.paced})
    rig = open_test_rig(args.rig, bundle, seed=args.seed, paced=args.paced, metadata=metadata)
    try:
        plan = preflight(bundle, command.table_cmd, rig.limits, rig.settle) if bundle.realization else None
        if plan is not None and plan.accepted:  # a refusal is run_test's one line; an accepted run shows its table
            print(plan.text(), file=sys.stderr)
        summary = run_test(rig, bundle, command.table_cmd, recorder=args.output, status=_status(args),
                           realtime=getattr(args, "realtime", False))
    finally:
        rig.card.close()
    summary.setdefault("max_tracking_error", float("nan"))
    return summary


def summary_text(summary, rig):
    """The human-readable result of a run (samples, record, peaks, tracking error, overruns).

    Parameters
    ----------
    summary : dict
        From :func:`execute`.
    rig : str
        The rig spec the run used.

    Returns
    -------
    str
        Two lines.
    """
    peaks = summary.get("peaks", {})
    tracking = summary["max_tracking_error"]
    text = (f"{summary['samples']} samples ({summary['duration']:.3f} s) on {rig}, record {summary['record']}\n"
            + (f"peak actuator displacement {1e3 * peaks['act_pos']:.2f} mm, force {peaks['act_force']:.0f} N"
               if "act_pos" in peaks else f"peak table position {1e3 * peaks.get('table_pos', 0.0):.2f} mm")
            + (f", tracking error {1e3 * tracking:.3f} mm" if tracking == tracking else "")
            + f", overruns {summary['overruns']}")
    if "realization" in summary:
        text += f", Realization {summary['realization']}"
    return text


def finish(args, summary, prog, emit):
    """Print a run's result and give its exit code (0, or :data:`EXIT_TRIPPED` with the reason on stderr).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options (``rig``; ``json`` chooses what ``emit`` prints).
    summary : dict
        From :func:`execute`.
    prog : str
        The command's name in the trip message (``"rths run"``).
    emit : callable
        ``emit(args, summary, text)`` prints the JSON summary or the text.

    Returns
    -------
    int
    """
    emit(args, summary, summary_text(summary, args.rig))
    if summary.get("tripped"):
        print(f"{prog}: interlock tripped: {summary['reason']}; record kept in {summary['record']}",
              file=sys.stderr)
        return EXIT_TRIPPED
    return 0


def emit(args, summary, text=None):
    """Print ``summary`` as JSON when ``--json`` was given, else ``text`` (both ``rths`` and the runtime's CLI).

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments of the subcommand; JSON is printed when it has a
        true ``json`` attribute.
    summary : dict
        Machine-readable result, printed as indented strict JSON on stdout
        (:func:`rths_runtime.jsonio.jsonable`: numpy scalars and arrays become
        plain numbers and lists, complex numbers ``[real, imag]``, NaN and inf
        ``null``).
    text : str, optional
        Human-readable result, printed otherwise (nothing when None or empty).
    """
    if getattr(args, "json", False):
        from rths_runtime.jsonio import dumps

        print(dumps(summary, indent=2))
    elif text:
        print(text)


def user_errors():
    """The exceptions a command reports as one line with exit code 2 (not a traceback).

    Returns
    -------
    tuple of type
        The runtime's :class:`~rths_runtime.errors.RuntimeFault` (bundles,
        commands, records, rig parameters), the card's ``CardError`` (a
        missing SDK among them), ``ValueError``, ``OSError`` and ``KeyError``.
    """
    return (RuntimeFault, CardError, ValueError, OSError, KeyError)


def run_cli(parser, argv, prog, errors=()):
    """Parse ``argv``, run the subcommand, and turn what it raises into its exit code and one line on stderr.

    Parameters
    ----------
    parser : argparse.ArgumentParser
        With a global ``--debug`` flag (re-raise instead of printing the
        line) and subparsers whose ``dest`` is ``command`` and whose
        defaults set ``func``: ``func(args)`` runs the subcommand and
        returns its exit code (None for 0).
    argv : list of str or None
        Arguments without the program name (None: ``sys.argv[1:]``).
    prog : str
        The program's name in the messages (``"rths"``, ``"rths_runtime"``).
    errors : tuple of type
        The caller's own user errors, reported like :func:`user_errors`.

    Returns
    -------
    int
        ``func``'s code; :data:`EXIT_INPUT` without a subcommand (the help is
        printed) or after a user error (printed as ``<prog> <command>: error:
        <first line of the message>``); :data:`EXIT_INTERRUPTED` on Ctrl-C.
    """
    args = parser.parse_args(argv)
    if not args.command:
        parser.print_help()
        return EXIT_INPUT
    try:
        check_files(args)
        with stated_warnings(f"{prog} {args.command}"):
            return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print(f"{prog} {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (*user_errors(), *errors) as exc:
        if args.debug:
            raise
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if isinstance(exc, KeyError):
            message = f"unknown key {exc}"
        print(f"{prog} {args.command}: error: {message}", file=sys.stderr)
        return EXIT_INPUT


def _run(args):
    return finish(args, execute(prepare(args), args), "rths_runtime run", emit)


def main(argv=None):
    """Run ``python -m rths_runtime`` on ``argv`` (default ``sys.argv[1:]``); the exit code (:func:`run_cli`)."""
    return run_cli(build_parser(), argv, "rths_runtime")
