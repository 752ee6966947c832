"""``rths bundle``: build a whole-test bundle (Realization 1 or 2) from identified models and compensators.

``rths bundle --realization 1|2 --building MODEL.json --split K [--compensator ROLE=COMP.json ...]
[--delays-from RECORD | --delay NAME=SECONDS ...] [--trim-from RECORD [--reference RECORD]] [--cart CART.json]
[--fs HZ]
-o BUNDLE.json [--json]``

MODEL.json is a shear building (``rths building``); COMP.json a filter bundle
(``rths compensate``) whose filter named ROLE (or its only filter) serves that
role; ``mass=auto`` designs Realization 2's convex-optimal mass-path compensator
from the delays (``mass=lead``: a first-order lead).
Delays (s): ``sensor`` (accelerometer lag), ``actuator`` (command index to
effect; Realization 1: the table's), identified from an open-loop playback
record with ``--delays-from``; ``--trim-from`` corrects the sensor delay by
the residual loop delay fitted on a Realization 1 trial record (in time,
against the building's loop model; with ``--reference``, on FRFs against the
measured reference instead).  The schema
is documented in ``docs/rths-loops.md``.
"""

from __future__ import annotations

from rths_design.cli import emit

__all__ = ["register", "run", "parse_assignments"]


def register(subparsers):
    """Add ``bundle`` to the ``rths`` parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``rths`` parser's subcommand collection.
    """
    p = subparsers.add_parser("bundle", help="build a whole-test bundle (Realization 1 or 2)",
                              description=__doc__.splitlines()[0])
    p.add_argument("--realization", type=int, required=True, choices=[1, 2], help="1 or 2")
    p.add_argument("--building", required=True, metavar="MODEL.json", help="reference shear building")
    p.add_argument("--split", type=int, required=True, metavar="K", help="floors in the bottom part")
    p.add_argument("--compensator", action="append", default=[], metavar="ROLE=COMP.json",
                   help="compensator for a role (R1: table, floor2_acc; R2: floor1_acc, mass, table); mass=auto or mass=lead")
    p.add_argument("--delay", action="append", default=[], metavar="NAME=SECONDS", help="sensor or actuator delay")
    p.add_argument("--delays-from", default=None, metavar="RECORD", help="identify delays from a playback record")
    p.add_argument("--trim-from", default=None, metavar="RECORD", help="R1 trial-run record to trim the sensor delay")
    p.add_argument("--reference", default=None, metavar="RECORD",
                   help="with --trim-from: playback record of the physical reference structure (table_cmd, floor2_acc); "
                        "the trim then fits FRFs against it")
    p.add_argument("--cart", default=None, metavar="CART.json", help="R2: identified cart drive model")
    p.add_argument("--fs", type=float, default=1000.0, metavar="HZ", help="loop rate (default 1000)")
    p.add_argument("-o", "--output", required=True, metavar="BUNDLE.json", help="bundle to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=run)


def parse_assignments(items, what):
    """``["a=b", ...]`` -> ``{"a": "b"}``; InputError naming ``what`` on a malformed item.

    Parameters
    ----------
    items : list of str
        ``NAME=VALUE`` strings.
    what : str
        Option name for messages.

    Returns
    -------
    dict
    """
    from rths_design.errors import InputError

    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name or not value:
            raise InputError(f"{what}: expected NAME=VALUE, got {item!r}")
        if name in out:
            raise InputError(f"{what}: {name!r} given twice")
        out[name] = value
    return out


def run(args):
    """Execute ``rths bundle``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed options (see ``rths bundle --help``).

    Returns
    -------
    int
        0 (errors raise and become exit code 2).
    """
    import numpy as np

    from rths_design.bundles import build_test_bundle
    from rths_design.errors import InputError
    from rths_design.io import load_record
    from rths_design.sysid.building import ShearBuilding
    from rths_design.sysid.delays import delays_from_record, trim_loop_delay
    from rths_runtime.bundle import write_test_bundle

    building = ShearBuilding.from_json(args.building)
    comps = parse_assignments(args.compensator, "--compensator")
    delays = {}
    if args.delays_from:
        delays.update(delays_from_record(load_record(args.delays_from)))
    for name, value in parse_assignments(args.delay, "--delay").items():
        try:
            delays[name] = float(value)
        except ValueError:
            raise InputError(f"--delay {name}: {value!r} is not a number of seconds") from None
    cart = None
    if args.cart:
        from rths_design.sysid.cart import CartDriveModel

        cart = CartDriveModel.from_json(args.cart)
    provenance = {"building": str(args.building), "compensators": comps, "delays_from": args.delays_from}
    if args.trim_from:
        if args.realization != 1:
            raise InputError("--trim-from: the trim fits a Realization 1 trial run")
        rec = load_record(args.trim_from)
        for name in ("num_ag", "floor2_acc"):
            if name not in rec.channels:
                raise InputError(f"{args.trim_from}: lacks {name!r}; give a Realization 1 run record")
        used = rec.metadata.get("test", {}).get("delays", {}).get("sensor", delays.get("sensor", 0.0))
        reference = None
        if args.reference:
            from rths_runtime.loops.preflight import ground_from_displacement

            ref = load_record(args.reference)
            for name in ("table_cmd", "floor2_acc"):
                if name not in ref.channels:
                    raise InputError(f"{args.reference}: lacks {name!r}; give a playback record of the full structure")
            # its floor is measured with the same sensor (lag its ground alike) and its table was played
            # without preview (it lags the command by the table's delay)
            table_lag = delays.get("table", delays.get("actuator", 0.0))
            ground = ground_from_displacement(ref.channels["table_cmd"], ref.fs, lag=used + table_lag)[0]
            reference = (np.asarray(ground), np.asarray(ref.channels["floor2_acc"]))
        from rths_design.stability import realization1

        residual = trim_loop_delay(np.asarray(rec.channels["num_ag"]), np.asarray(rec.channels["floor2_acc"]),
                                   rec.fs, realization1(building), reference=reference,
                                   method="time" if reference is None else "frf")
        delays["sensor"] = max(0.0, used + residual)
        provenance["trim"] = {"record": str(args.trim_from), "residual": residual}
    doc = build_test_bundle(args.realization, building, args.split, args.fs, delays=delays, compensators=comps,
                            cart=cart, provenance=provenance)
    write_test_bundle(args.output, doc)
    summary = {"bundle": str(args.output), "realization": args.realization, "fs": args.fs,
               "delays": doc["delays"], "compensators": sorted(doc["compensators"]),
               "parameters": doc["parameters"], "sha256": doc["sha256"]}
    emit(args, summary, f"wrote {args.output}: Realization {args.realization} at {args.fs:g} Hz, delays "
                        f"{ {k: round(v, 6) for k, v in doc['delays'].items()} }, compensators "
                        f"{sorted(doc['compensators']) or 'none'}")
    return 0
