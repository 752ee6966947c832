"""``rths excite``: write excitation records (table or cart displacement commands).

``rths excite blwn --duration S [--fs HZ] [--cutoff HZ] [--rms X] [--seed N] [--channel CH] -o FILE``
writes a record with one channel, ``table_cmd`` (m; or ``cart1_cmd``/``cart2_cmd``,
a cart's position relative to its floor, checked against the cart's limits),
loadable by :func:`rths_design.io.load_record` and playable by ``rths run``.
``rths excite cart-drive [--duration S] [--rms X] [--seed N] [--cart N] -o FILE``
writes the cart drive test (a multisine, :func:`rths_design.sysid.cart.cart_drive_test_signal`)
that ``rths cart`` identifies the drive from.  The kinds of excitation are
subcommands so others slot in beside these.
"""

from __future__ import annotations

from rths_design.cli._common import NONNEGATIVE, POSITIVE, add_output_options, finish

__all__ = ["register"]


def register(subparsers):
    """Add ``excite`` to the ``rths`` parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``rths`` parser's subcommand collection.
    """
    parser = subparsers.add_parser("excite", help="write an excitation record (table_cmd, m)",
                                   description="Write an excitation record: a table displacement command "
                                               "(channel table_cmd, m) inside the table's limits.")
    kinds = parser.add_subparsers(dest="kind", metavar="KIND", required=True)
    _register_blwn(kinds)
    _register_cart_drive(kinds)


def _register_blwn(kinds):
    p = kinds.add_parser("blwn", help="band-limited white noise table acceleration",
                         description="Band-limited white-noise table acceleration, written as a table "
                                     "displacement command that stays inside the stroke.")
    p.add_argument("--duration", type=POSITIVE, required=True, metavar="S", help="length, s")
    p.add_argument("--fs", type=POSITIVE, default=1000.0, metavar="HZ", help="sample rate, Hz (default 1000)")
    p.add_argument("--cutoff", type=POSITIVE, default=10.0, metavar="HZ", help="band edge, Hz (default 10)")
    p.add_argument("--rms", type=POSITIVE, default=0.5, metavar="X",
                   help="table acceleration RMS, m/s^2 (default 0.5)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="random seed (default 0)")
    # The default lives in rths_design.sysid.excitation (BLWN_HIGHPASS, 0.5 Hz); importing it here
    # would load the sysid package for every rths command.
    p.add_argument("--highpass", type=POSITIVE, default=None, metavar="HZ",
                   help="high-pass corner bounding the displacement, Hz (default 0.5)")
    p.add_argument("--taper", type=NONNEGATIVE, default=1.0, metavar="S", help="cosine taper at each end, s (default 1)")
    p.add_argument("--channel", default="table_cmd", choices=["table_cmd", "cart1_cmd", "cart2_cmd", "act_cmd"],
                   help="what it drives: the table, a free cart relative to its floor, or a servo-hydraulic "
                        "actuator (default table_cmd)")
    add_output_options(p, ("FILE", "record to write (.csv, .npz or .mat)"))
    p.set_defaults(func=_run_blwn)
    _declare(p)


def _register_cart_drive(kinds):
    p = kinds.add_parser("cart-drive", help="cart drive test (multisine) for rths cart",
                         description="Multisine position command of a free cart (6 periods, 0.5-8 Hz) inside "
                                     "its limits, to identify its drive with rths cart.")
    p.add_argument("--duration", type=POSITIVE, default=30.0, metavar="S", help="length, s (default 30)")
    p.add_argument("--fs", type=POSITIVE, default=1000.0, metavar="HZ", help="sample rate, Hz (default 1000)")
    p.add_argument("--rms", type=POSITIVE, default=0.5, metavar="X", help="cart acceleration RMS, m/s^2 (default 0.5)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="phase seed (default 0)")
    p.add_argument("--cart", type=int, default=1, choices=[1, 2], help="which cart (default 1)")
    add_output_options(p, ("FILE", "record to write (.csv, .npz or .mat)"))
    p.set_defaults(func=_run_cart_drive)
    _declare(p)


def _declare(p):
    from rths_runtime.cli import declare_files

    declare_files(p, outputs=[("output", "-o")])


def _save(record, path):
    """Save ``record`` to ``path`` (atomically, the format from the extension); the path."""
    from rths_design.io import save_record

    return save_record(record, path)


def _samples(args):
    from rths_runtime.validate import sample_count

    sample_count(args.duration, args.fs)  # refused before anything is allocated


def _run_cart_drive(args):
    from rths_design.io import Record
    from rths_design.limits import CART_LIMITS, check_peaks, peaks_of
    from rths_design.sysid.cart import cart_drive_test_signal

    _samples(args)
    d = cart_drive_test_signal(fs=args.fs, duration=args.duration, rms_acc=args.rms, seed=args.seed).displacement
    name = f"cart{args.cart}_cmd"
    params = {"kind": "cart-drive", "duration": args.duration, "fs": args.fs, "rms_acc": args.rms, "seed": args.seed}
    path = _save(Record(args.fs, {name: d}, {name: "m"}, {"excitation": params}), args.output)
    report = check_peaks(peaks_of(d, args.fs), CART_LIMITS)
    return finish(args, {"output": str(path), "samples": int(d.size), "channel": name, "excitation": params,
                         "feasibility": report.as_dict()},
                  f"wrote {path}: cart drive multisine {args.duration:g} s on {name}, {args.rms:g} m/s^2 RMS\n"
                  f"{report.text()}")


def _run_blwn(args):
    from rths_design.io import Record
    from rths_design.limits import ACTUATOR_LIMITS, CART_LIMITS, TABLE_LIMITS, check_peaks, peaks_of
    from rths_design.sysid.excitation import BLWN_HIGHPASS, blwn

    limits = {"table_cmd": TABLE_LIMITS, "act_cmd": ACTUATOR_LIMITS}.get(args.channel, CART_LIMITS)
    if args.highpass is None:
        args.highpass = BLWN_HIGHPASS
    _samples(args)
    d = blwn(args.duration, fs=args.fs, cutoff=args.cutoff, rms_acc=args.rms, seed=args.seed,
             taper=args.taper, highpass=args.highpass, limits=limits)
    params = {"kind": "blwn", "duration": args.duration, "fs": args.fs, "cutoff": args.cutoff,
              "rms_acc": args.rms, "seed": args.seed, "highpass": args.highpass, "taper": args.taper}
    record = Record(args.fs, {args.channel: d}, {args.channel: "m"}, {"excitation": params})
    path = _save(record, args.output)
    report = check_peaks(peaks_of(d, args.fs), limits)
    summary = {"output": str(path), "samples": int(d.size), "excitation": params, "feasibility": report.as_dict()}
    text = (f"wrote {path}: BLWN {args.duration:g} s at {args.fs:g} Hz, {args.rms:g} m/s^2 RMS up to "
            f"{args.cutoff:g} Hz (seed {args.seed})\n{report.text()}")
    return finish(args, summary, text)
