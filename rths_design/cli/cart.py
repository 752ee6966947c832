"""``rths cart``: identify a cart's drive (force per volt, damping, Coulomb friction) from a playback record.

``rths cart RECORD --mass KG [--cart N] [--sensor-gain G | --gains MODEL.json] [--latency S] [--sensor-delay S]
-o CART.json [--json]``

RECORD is a run of ``rths excite cart-drive`` on a free cart (``rths run --rig
twin:bottom --excitation drive.npz``): its written motor voltage (``aoN``
times the amplifier gain), the cart's encoder ``cartN_pos`` and, when the floor
moves, the floor accelerometer ``floorN_acc`` give
:class:`rths_design.sysid.cart.CartDriveFit`'s least-squares model.  The
moving mass is the weighed cart with its weights (``--mass``, required: the
fit's force per volt and damping scale with it).  The floor accelerometer's
reading is divided by its sensitivity relative to the nominal one:
``--sensor-gain G``, or ``--gains MODEL.json`` (the ``floorN_acc`` gain
``rths building --sensor-gains`` wrote); without either it is the nominal 1,
and the summary says so.  When RECORD also reads the cart's accelerometer
``cartN_acc`` (with ``floorN_acc``),
:func:`rths_design.sysid.cart.cart_accelerometer_fit` fits that
accelerometer's sensitivity and delay and the floor accelerometer's own delay
against the encoder's second difference; CART.json's ``accelerometers``
block holds them (``gain``; ``delay``, ``floor_delay`` in s), the drive is
fitted with that floor delay (unless ``--sensor-delay`` is given), and
``rths bundle --realization 2 --cart CART.json`` uses them.  The model feeds
the cart loop forward in ``rths run --cart`` and in Realization 2 (``rths
bundle --cart``).
"""

from __future__ import annotations

from rths_design.cli._common import (
    NONNEGATIVE, POSITIVE, add_output_options, add_strict_option, finish, load_record, subcommand,
)

__all__ = ["register"]


def _arguments(p):
    p.add_argument("record", metavar="RECORD", help="run record of a cart-drive excitation")
    p.add_argument("--cart", type=int, default=1, choices=[1, 2], help="which cart (default 1)")
    p.add_argument("--mass", type=POSITIVE, required=True, metavar="KG",
                   help="moving mass: the cart with its weights, weighed, kg")
    gain = p.add_mutually_exclusive_group()
    gain.add_argument("--sensor-gain", type=POSITIVE, default=None, metavar="G",
                      help="the floor accelerometer's sensitivity relative to its nominal one (its reading is "
                           "divided by it; default 1)")
    gain.add_argument("--gains", default=None, metavar="MODEL.json",
                      help="read the floor accelerometer's sensitivity from a building's sensor_gains "
                           "(rths building --sensor-gains)")
    p.add_argument("--latency", type=NONNEGATIVE, default=None, metavar="S",
                   help="written voltage to force, s (default 1.5 samples: the card's latch and hold)")
    p.add_argument("--sensor-delay", type=NONNEGATIVE, default=None, metavar="S",
                   help="floor accelerometer delay, s (default: fitted when RECORD reads cartN_acc and floorN_acc, else "
                        "4.46 ms, a 50 Hz zeta 0.7 sensor)")
    add_output_options(p, ("CART.json", "drive model to write"), json_help="print the model and report as JSON")
    add_strict_option(p)


def _run(args):
    """Execute ``rths cart`` on the parsed ``args``; returns the exit code 0 (errors raise)."""
    from rths_design.errors import InputError
    from rths_design.sysid.cart import FLOOR_ACCEL_DELAY, CartDriveFit, identify_drive

    CART_FIT_TRIM = CartDriveFit.trim
    from rths_runtime import rig

    c = args.cart
    ao = f"ao{c}"
    record = load_record(args.record, (ao, f"cart{c}_pos"),
                         f"; give a run record with cart {c} free (rths run --rig twin:bottom --excitation DRIVE)",
                         strict=args.strict)
    floor = record.channels.get(f"floor{c}_acc")
    mass = args.mass
    latency = 1.5 / record.fs if args.latency is None else args.latency
    delay = FLOOR_ACCEL_DELAY if args.sensor_delay is None else args.sensor_delay
    for name, v in (("--mass", mass), ("--latency", latency), ("--sensor-delay", delay)):
        if not (v == v and abs(v) != float("inf")) or v < 0 or (name == "--mass" and v == 0):
            raise InputError(f"{name} must be a finite number {'> 0' if name == '--mass' else '>= 0'}, got {v!r}")
    for name, v in (("--latency", latency), ("--sensor-delay", delay)):
        if v > CART_FIT_TRIM:  # beyond the trimmed ends the record's end samples would be held into the fit
            from rths_runtime.validate import fail

            fail(f"a delay of at most {CART_FIT_TRIM:g} s (the ends trimmed from the {record.n / record.fs:g} s "
                 f"record)", v, source=name)
    gain, gain_source = _floor_gain(args, f"floor{c}_acc")
    accelerometers = None
    if floor is not None and f"cart{c}_acc" in record.channels:
        accelerometers = _accelerometers(args, record, c, gain, gain_source)
        if args.sensor_delay is None:  # the drive's inertial term sees the floor through its own accelerometer
            delay = accelerometers["floor_delay"]
    if floor is not None:
        floor = floor / gain
    m, report = identify_drive(record.channel(ao) * rig.CART_AMP_GAIN, record.channel(f"cart{c}_pos"), record.fs,
                               floor, mass=mass, latency=latency, sensor_delay=delay)
    if accelerometers is not None:
        m.accelerometers = accelerometers
    summary = {"output": str(args.output), "model": report, "floor_acc_used": floor is not None,
               "floor_acc_gain": dict(gain_source, value=gain) if floor is not None else None,
               "accelerometers": accelerometers}
    text = (f"wrote {args.output}: force per volt {m.force_per_volt:.4g} N/V, damping {m.damping:.4g} N s/m "
            f"(back-EMF {m.back_emf:.4g}), Coulomb {m.coulomb:.3g} N, bias {m.bias:.3g} N; r^2 "
            f"{report['r2']:.4f} over {report['n_samples']} moving samples"
            + ("; no floor accelerometer: the floor taken as fixed" if floor is None else
               f"; floor accelerometer gain {gain:.4g} ({gain_source['source']}), delay {1e3 * delay:.3f} ms ("
               + ("given" if args.sensor_delay is not None else "fitted" if accelerometers else "assumed") + ")")
            + ("" if accelerometers is None else
               f"\naccelerometers (cart_accelerometer_fit, residual {100 * accelerometers['rms_residual']:.2g} %): "
               f"cart{c}_acc gain {accelerometers['gain']:.5g}, delay {1e3 * accelerometers['delay']:.3f} ms; "
               f"floor{c}_acc delay {1e3 * accelerometers['floor_delay']:.3f} ms"))
    return finish(args, summary, text, m, args.output)


def _accelerometers(args, record, c, floor_gain, gain_source):
    """CART.json's ``accelerometers``: the cart's sensitivity and delay and the floor's delay, fitted on ``record``."""
    from rths_design.sysid.cart import cart_accelerometer_fit

    fit = cart_accelerometer_fit(record.channel(f"cart{c}_acc"), record.channel(f"cart{c}_pos"),
                                 record.channel(f"floor{c}_acc"), record.fs, floor_gain=floor_gain)
    return dict(fit, fit="cart_accelerometer_fit", record=str(args.record), cart_channel=f"cart{c}_acc",
                floor_channel=f"floor{c}_acc", floor_gain=dict(gain_source, value=floor_gain))


def _floor_gain(args, channel):
    """The floor accelerometer's sensitivity and its source: ``--sensor-gain``, ``--gains MODEL.json`` or nominal."""
    from rths_design.errors import InputError

    if args.sensor_gain is not None:
        if not 0.5 < args.sensor_gain < 2.0:
            raise InputError(f"--sensor-gain must be a sensitivity in (0.5, 2), got {args.sensor_gain:g}")
        return float(args.sensor_gain), {"source": "given", "option": "--sensor-gain", "channel": channel}
    if args.gains is None:
        return 1.0, {"source": "nominal", "channel": channel,
                     "note": "the accelerometer's nominal sensitivity: give --sensor-gain or --gains MODEL.json"}
    from rths_design.sysid._document import read_json
    from rths_design.sysid.delays import read_sensor_gains

    found = read_sensor_gains(read_json(args.gains, "shear building")[0], str(args.gains))
    if found is None or channel not in found[0]:
        raise InputError(f"--gains {args.gains}: has no sensor gain of {channel} (write it with rths building "
                         f"--sensor-gains --calibrate-from RECORD -o MODEL.json)")
    return found[0][channel], {"source": "identified", "fit": str(args.gains), "channel": channel}


register = subcommand("cart", __doc__, "identify a cart's drive from a cart-drive playback record", _arguments, _run,
                      inputs=[("record", ""), ("gains", "--gains")], outputs=[("output", "-o")])
