"""``rths bundle``: build a whole-test bundle (Realization 1 or 2) from identified models and compensators.

``rths bundle --realization 1|2 --building MODEL.json --split K [--compensator ROLE=COMP.json ...]
[--delays-from RECORD | --delay NAME=SECONDS ...] [--trim-from RECORD [--reference RECORD]]
[--floor-mass KG] [--cart-mass KG] [--cart CART.json] [--[no-]force-loop] [--sensor-gain G] [--fs HZ]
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
measured reference instead).  Realization 2 needs the weighed masses:
``--floor-mass`` (floor 1 on the rig without the cart) and ``--cart-mass``
(the moving cart, m_AMD; or the mass its drive fit was given, from
``--cart``: with both, they must agree to 1 %).  Realization 2 closes the
cart force loop (``m_AMD`` times the cart accelerometer ``cart1_acc`` tracks
the commanded force) when that accelerometer was identified (CART.json's
``accelerometers`` block) or ``--force-loop`` is given, and not with
``--no-force-loop``: a loop on an assumed cart accelerometer applies its
sensitivity error as a force error, so it is never the default.  When CART.json has the
``accelerometers`` block (``rths cart`` on a record with ``cart1_acc`` and
``floor1_acc``), its floor-1 accelerometer delay is the loop's sensor delay
(instead of ``--delays-from``'s, the table accelerometer's; ``--delay
sensor=S`` still wins) and its cart accelerometer's sensitivity and delay are
the force loop's; without it those are assumed (the table's delay, gain 1)
and ``provenance.sources`` says so.  The loop accelerometer's
sensitivity (Realization 1: ``floor2_acc``, 2: ``floor1_acc``; the runtime
divides its reading by it) is read from MODEL.json when ``rths building
--sensor-gains`` wrote it there, or given with ``--sensor-gain``; without
either it is the nominal 1, and the bundle says so.  The bundle names the source
of every physical number (``provenance.sources``).  The pre-run check's spreads
(``uncertainty``, with their ``sources``) are what the fits report: CART.json's
(``rths cart``: the drive), MODEL.json's (``rths building --sensor-gains``: the
response and the loop accelerometer's sensitivity) and the noise at rest of
``--noise-from RECORD`` (:mod:`rths_design.sysid.spread`).  The schema is documented
in ``docs/rths-loops.md``.
"""

from __future__ import annotations

import argparse

from rths_design.cli import emit
from rths_runtime.validate import integer, nonnegative, option, positive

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
    p.add_argument("--split", type=option(integer, lo=1), required=True, metavar="K", help="floors in the bottom part")
    p.add_argument("--compensator", action="append", default=[], metavar="ROLE=COMP.json",
                   help="compensator for a role (R1: table, floor2_acc; R2: floor1_acc, mass, table); mass=auto or mass=lead")
    p.add_argument("--delay", action="append", default=[], metavar="NAME=SECONDS", help="sensor or actuator delay")
    p.add_argument("--delays-from", default=None, metavar="RECORD", help="identify delays from a playback record")
    p.add_argument("--trim-from", default=None, metavar="RECORD", help="R1 trial-run record to trim the sensor delay")
    p.add_argument("--reference", default=None, metavar="RECORD",
                   help="with --trim-from: playback record of the physical reference structure (table_cmd, floor2_acc); "
                        "the trim then fits FRFs against it")
    p.add_argument("--floor-mass", type=float, default=None, metavar="KG",
                   help="R2 (required): floor 1's mass on the rig without the cart, weighed, kg")
    p.add_argument("--cart-mass", type=float, default=None, metavar="KG",
                   help="R2: the moving cart's mass m_AMD, weighed, kg (default the mass the --cart fit was given)")
    p.add_argument("--cart", default=None, metavar="CART.json",
                   help="R2: identified cart drive model (default the datasheet's, recorded as nominal); its "
                        "accelerometers block (rths cart on a record with cart1_acc) gives floor 1's sensor delay "
                        "and the force loop's cart accelerometer")
    p.add_argument("--force-loop", action=argparse.BooleanOptionalAction, default=None,
                   help="R2: close the cart force loop (m_AMD times cart1_acc tracks the commanded force), as the "
                        "identification workflow builds it (default: on when --cart has the identified cart "
                        "accelerometer, off otherwise; --no-force-loop: the drive's feed-forward alone)")
    p.add_argument("--sensor-gain", type=option(positive), default=None, metavar="G",
                   help="the loop accelerometer's sensitivity relative to its nominal (default: MODEL.json's "
                        "sensor_gains from rths building --sensor-gains, else 1)")
    p.add_argument("--noise-from", default=None, metavar="RECORD",
                   help="a run record reading the loop's accelerometer (R1: floor2_acc, R2: floor1_acc): its noise "
                        "at rest, for the pre-run check (default the --delays-from record when it reads it)")
    p.add_argument("--fs", type=option(positive), default=1000.0, metavar="HZ", help="loop rate (default 1000)")
    p.add_argument("-o", "--output", required=True, metavar="BUNDLE.json", help="bundle to write")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--strict", action="store_true",
                   help="refuse a damaged record (exit 2) instead of reading its intact part")
    p.set_defaults(func=run)
    from rths_runtime.cli import declare_files

    declare_files(p, inputs=[("building", "--building"), ("delays_from", "--delays-from"), ("trim_from", "--trim-from"),
                             ("reference", "--reference"), ("cart", "--cart")], outputs=[("output", "-o")],
                  extra=_compensator_files)


def _compensator_files(args):
    """``--compensator ROLE=FILE`` items that name files (not ``mass=auto`` or ``mass=lead``)."""
    files = []
    for item in args.compensator:
        role, sep, value = item.partition("=")
        if sep and value and not (role == "mass" and value in ("auto", "lead")):
            files.append((f"--compensator {role}=", value))
    return files, []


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
        delays.update(delays_from_record(load_record(args.delays_from, strict=args.strict)))
    for name, value in parse_assignments(args.delay, "--delay").items():
        try:
            number = float(value)
        except ValueError:
            raise InputError(f"--delay {name}: {value!r} is not a number of seconds") from None
        delays[name] = nonnegative(number, source=f"--delay {name}", unit="s")
    cart = None
    if args.cart:
        from rths_design.sysid.cart import CartDriveModel

        cart = CartDriveModel.from_json(args.cart)
    sources = _mass_sources(args, cart)
    sources.update(_building_sources(args, building))
    force_loop = _force_loop(args, cart)
    accelerometers, accel_options, accel_sources = _accelerometers(args, cart, delays, force_loop)
    sources.update(_delay_sources(args, delays))
    sources.update(accel_sources)
    sensor_gain, sources["sensor_gain"] = _sensor_gain(args)
    provenance = {"building": str(args.building), "compensators": comps, "delays_from": args.delays_from}
    if accelerometers is not None:
        provenance["accelerometers"] = accelerometers
    if args.trim_from:
        if args.realization != 1:
            raise InputError("--trim-from: the trim fits a Realization 1 trial run")
        rec = load_record(args.trim_from, strict=args.strict)
        for name in ("num_ag", "floor2_acc"):
            if name not in rec.channels:
                raise InputError(f"{args.trim_from}: lacks {name!r}; give a Realization 1 run record")
        used = rec.metadata.get("test", {}).get("delays", {}).get("sensor", delays.get("sensor", 0.0))
        reference = None
        if args.reference:
            from rths_runtime.loops.preflight import ground_from_displacement

            ref = load_record(args.reference, strict=args.strict)
            for name in ("table_cmd", "floor2_acc"):
                if name not in ref.channels:
                    raise InputError(f"{args.reference}: lacks {name!r}; give a playback record of the full structure")
            # its floor is measured with the same sensor (lag its ground alike) and its table was played
            # without preview (it lags the command by the table's delay)
            table_lag = delays.get("table", delays.get("actuator", 0.0))
            ground = ground_from_displacement(ref.channels["table_cmd"], ref.fs, lag=used + table_lag)[0]
            reference = (np.asarray(ground), np.asarray(ref.channels["floor2_acc"]))
        from rths_design.stability import realization1

        # the floor accelerometer read in true units: divided by its sensitivity, as the loop reads it
        floor2 = np.asarray(rec.channels["floor2_acc"]) / (1.0 if sensor_gain is None else sensor_gain)
        residual = trim_loop_delay(np.asarray(rec.channels["num_ag"]), floor2,
                                   rec.fs, realization1(building), reference=reference,
                                   method="time" if reference is None else "frf")
        delays["sensor"] = max(0.0, used + residual)
        provenance["trim"] = {"record": str(args.trim_from), "residual": residual}
        sources["delays.sensor"] = dict(sources.get("delays.sensor", {"source": "identified"}), source="identified",
                                        trim=str(args.trim_from))
    uncertainty = _uncertainty(args, load_record, cart)
    doc = build_test_bundle(args.realization, building, args.split, args.fs, delays=delays, compensators=comps,
                            cart=cart, provenance=provenance, rig_floor_mass=args.floor_mass,
                            cart_mass=args.cart_mass, sources=sources, uncertainty=uncertainty,
                            sensor_gain=sensor_gain, **accel_options)
    write_test_bundle(args.output, doc)
    srcs = doc["provenance"]["sources"]
    nominal = sorted(k for k, v in srcs.items() if v["source"] == "nominal")
    summary = {"bundle": str(args.output), "realization": args.realization, "fs": args.fs,
               "delays": doc["delays"], "compensators": sorted(doc["compensators"]),
               "parameters": doc["parameters"], "sources": srcs, "nominal": nominal, "sha256": doc["sha256"]}
    emit(args, summary, f"wrote {args.output}: Realization {args.realization} at {args.fs:g} Hz, delays "
                        f"{ {k: round(v, 6) for k, v in doc['delays'].items()} }, compensators "
                        f"{sorted(doc['compensators']) or 'none'}"
                        + ("\nnominal (documented constants or assumptions, not identified or given): "
                           + "; ".join(f"{', '.join(k for k in nominal if srcs[k]['note'] == note)}: {note}"
                                       for note in dict.fromkeys(srcs[k]["note"] for k in nominal))
                           if nominal else ""))
    return 0


def _mass_sources(args, cart):
    """Check the mass options (one-line errors naming them) and say where each mass comes from."""
    from rths_design.bundles import CART_MASS_TOLERANCE
    from rths_design.errors import InputError

    given = [(name, v) for name, v in (("--floor-mass", args.floor_mass), ("--cart-mass", args.cart_mass))
             if v is not None]
    for name, v in given:
        if not (v == v and abs(v) != float("inf") and v > 0):
            raise InputError(f"{name} must be a finite mass > 0 kg, got {v!r}")
    if args.realization == 1:
        if given:
            raise InputError(f"{given[0][0]}: only Realization 2 uses the weighed floor and cart masses")
        return {}
    if args.floor_mass is None:
        raise InputError("--floor-mass: Realization 2 needs floor 1's mass on the rig without the cart, weighed "
                         "(--floor-mass KG)")
    if args.cart_mass is None and cart is None:
        raise InputError("--cart-mass: Realization 2 needs the cart's moving mass m_AMD, weighed (--cart-mass KG), "
                         "or the drive fit that was given it (--cart CART.json)")
    out = {"p": {"source": "given", "option": "--floor-mass"}}
    if args.cart_mass is None:
        out["m_amd"] = {"source": "given", "fit": str(args.cart), "note": "the moving mass rths cart was given (--mass)"}
    else:
        out["m_amd"] = {"source": "given", "option": "--cart-mass"}
        if cart is not None:
            if abs(args.cart_mass - cart.mass) > CART_MASS_TOLERANCE * cart.mass:
                raise InputError(f"--cart-mass {args.cart_mass:g} kg disagrees with the {cart.mass:g} kg that "
                                 f"{args.cart} was fitted with (more than {100 * CART_MASS_TOLERANCE:g} %): refit "
                                 f"the drive with the weighed mass (rths cart RECORD --mass KG)")
            out["m_amd"]["fit_mass"] = {"fit": str(args.cart), "kg": float(cart.mass)}
    if cart is not None:
        for key in ("force_per_volt", "damping", "coulomb"):
            out[f"cart.{key}"] = {"source": "identified", "fit": str(args.cart)}
    return out


def _force_loop(args, cart):
    """Realization 2's cart force loop: as given, else on iff CART.json identified the cart accelerometer.

    None for Realization 1, which has none.
    """
    from rths_design.errors import InputError

    if args.realization == 1:
        if args.force_loop is not None:
            raise InputError("--force-loop: only Realization 2 has the cart force loop")
        return None
    if args.force_loop is None:
        return getattr(cart, "accelerometers", None) is not None
    return bool(args.force_loop)


def _accelerometers(args, cart, delays, force_loop):
    """Floor 1's sensor delay and the cart accelerometer from CART.json's ``accelerometers`` (``rths cart``).

    Returns the block as the bundle's provenance records it (None without one), the keyword arguments
    of :func:`~rths_design.bundles.build_test_bundle` and ``provenance.sources`` entries.  ``delays``
    is updated in place: floor 1's own delay replaces the ``--delays-from`` one (the table
    accelerometer's) unless ``--delay sensor=S`` gave it.
    """
    import math

    from rths_design.errors import InputError

    if args.realization != 2:
        return None, {}, {}
    options = {"force_loop": force_loop}
    block = getattr(cart, "accelerometers", None) if cart is not None else None
    given = set(parse_assignments(args.delay, "--delay"))
    if block is None:
        if args.delays_from and "sensor" not in given:
            return None, options, {"delays.sensor": {
                "source": "identified", "record": str(args.delays_from), "fit": "delays_from_record",
                "note": "the table accelerometer's delay, assumed for floor 1's: fit it with rths cart on a record "
                        "with cart1_acc and floor1_acc"}}
        return None, options, {}
    where = f"--cart {args.cart}: accelerometers"
    if not isinstance(block, dict):
        raise InputError(f"{where}: expected the block rths cart writes, found {type(block).__name__}")
    values = {}
    for key, hi, what in (("gain", 2.0, "a sensitivity in (0.5, 2)"), ("delay", 0.05, "a delay in (0, 0.05] s"),
                          ("floor_delay", 0.05, "a delay in (0, 0.05] s")):
        v = block.get(key)
        ok = not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
        if not (ok and (0.5 < v < hi if key == "gain" else 0.0 < v <= hi)):
            raise InputError(f"{where}.{key}: expected {what}, found {v!r}")
        values[key] = float(v)
    entry = {"source": "identified", "fit": str(args.cart), "method": "cart_accelerometer_fit",
             "record": str(block.get("record"))}
    sources = {}
    if "sensor" not in given:
        delays["sensor"] = values["floor_delay"]
        sources["delays.sensor"] = dict(entry, channel=str(block.get("floor_channel", "floor1_acc")))
    if force_loop:
        options.update(cart_sensor_delay=values["delay"], cart_sensor_gain=values["gain"])
        channel = str(block.get("cart_channel", "cart1_acc"))
        sources.update({f"cart.force_loop.sensor_{k}": dict(entry, channel=channel) for k in ("delay", "gain")})
    return dict(values, fit="cart_accelerometer_fit", cart=str(args.cart), record=str(block.get("record"))), \
        options, sources


def _sensor_gain(args):
    """The loop accelerometer's sensitivity and its source: ``--sensor-gain``, MODEL.json's, or nominal (None)."""
    from rths_design.errors import InputError
    from rths_design.sysid._document import read_json
    from rths_design.sysid.delays import read_sensor_gains

    channel = "floor2_acc" if args.realization == 1 else "floor1_acc"
    if args.sensor_gain is not None:
        if not 0.5 < args.sensor_gain < 2.0:
            raise InputError(f"--sensor-gain must be a sensitivity in (0.5, 2), got {args.sensor_gain:g}")
        return float(args.sensor_gain), {"source": "given", "option": "--sensor-gain", "channel": channel}
    calibration = read_sensor_gains(read_json(args.building, "shear building")[0], str(args.building))
    if calibration is None or channel not in calibration[0]:
        return None, {"source": "nominal", "channel": channel,
                      "note": "the accelerometer's nominal sensitivity (gain 1): calibrate it with rths building "
                              "--sensor-gains --calibrate-from RECORD, or give --sensor-gain"}
    gains, where = calibration
    return gains[channel], {"source": "identified", "fit": str(args.building), "channel": channel,
                            "sensor_gains": {ch: where.get(ch) for ch in ("table_acc", channel) if ch in where}}


def _building_sources(args, building):
    """The building's numbers: identified by ``rths building`` (its masses as that fit was given them)."""
    entry = {"source": "identified", "fit": str(args.building),
             "note": "stiffness and damping fitted to FRFs by rths building; masses as its --mass/--known-mass "
                     "and the mode shapes gave them"}
    keys = ("stories", "m1", "m2") if args.realization == 1 else ("stories", "m2", "m1_reference")
    return {key: dict(entry) for key in keys}


def _delay_sources(args, delays):
    """Delays identified from ``--delays-from`` or given with ``--delay``."""
    given = set(parse_assignments(args.delay, "--delay"))
    out = {}
    for name in delays:
        if name == "table" and args.realization == 2:
            continue  # the table's lag: Realization 1's actuator only
        key = "actuator" if name == "table" else name
        target = key if key == "table_acc_ff" else f"delays.{key}"
        if key not in ("sensor", "actuator", "table_acc_ff") or (args.realization == 2 and key == "table_acc_ff"):
            continue
        if name in given:
            out[target] = {"source": "given", "option": f"--delay {name}"}
        else:
            out[target] = {"source": "identified", "record": str(args.delays_from), "fit": "delays_from_record"}
    return out


def _uncertainty(args, load_record, cart=None):
    """The bundle's ``uncertainty``: what the fits report of their spreads, with the provenance of each.

    The loop accelerometer's noise at rest from ``--noise-from`` (or the delays record when it reads that
    accelerometer), the drive's spreads from CART.json's ``uncertainty`` (``rths cart``), the response's and
    the loop accelerometer's sensitivity's from MODEL.json's ``uncertainty`` (``rths building
    --sensor-gains``); what none reports takes the pre-run check's stated defaults (it prints which).
    """
    from rths_design.errors import InputError
    from rths_design.sysid._document import read_json
    from rths_design.sysid.noise import accel_noise_from_record
    from rths_design.sysid.spread import bundle_uncertainty

    channel = "floor2_acc" if args.realization == 1 else "floor1_acc"
    path = args.noise_from
    noise = None
    if path is None and args.delays_from:
        path = args.delays_from
        record = load_record(path)
        if channel not in record.channels:
            path = None
    elif path is not None:
        record = load_record(path)
        if channel not in record.channels:
            raise InputError(f"--noise-from {path}: lacks {channel!r} (Realization {args.realization}'s loop "
                             f"accelerometer); give a run of a configuration that reads it")
    if path is not None:
        value, source = accel_noise_from_record(record, channel)
        noise = (value, dict(source, record=str(path), channel=channel))
    drive = None
    if args.realization == 2 and cart is not None and getattr(cart, "uncertainty", None):
        drive = dict(cart.uncertainty, fit=str(args.cart))
    building = read_json(args.building, "shear building")[0].get("uncertainty")
    if isinstance(building, dict):
        building = dict(building, fit=str(args.building))
    else:
        building = None
    return bundle_uncertainty(cart=drive, building=building, channel=channel, noise=noise)
