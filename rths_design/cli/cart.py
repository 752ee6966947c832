"""``rths cart``: identify a cart's drive (force per volt, damping, Coulomb friction) from a playback record.

``rths cart RECORD [--cart N] [--mass KG] [--latency S] [--sensor-delay S] -o CART.json [--json]``

RECORD is a run of ``rths excite cart-drive`` on a free cart (``rths run --rig
twin:bottom --excitation drive.npz``): its written motor voltage (``aoN``
times the amplifier gain), the cart's encoder ``cartN_pos`` and, when the floor
moves, the floor accelerometer ``floorN_acc`` give
:class:`rths_design.sysid.cart.CartDriveFit`'s least-squares model.  The model
feeds the cart loop forward in ``rths run --cart`` and in Realization 2
(``rths bundle --cart``).
"""

from __future__ import annotations

from rths_design.cli._common import (
    NONNEGATIVE, POSITIVE, add_output_options, add_strict_option, finish, load_record, subcommand,
)

__all__ = ["register"]


def _arguments(p):
    p.add_argument("record", metavar="RECORD", help="run record of a cart-drive excitation")
    p.add_argument("--cart", type=int, default=1, choices=[1, 2], help="which cart (default 1)")
    p.add_argument("--mass", type=POSITIVE, default=None, metavar="KG",
                   help="moving mass, kg (default the cart with two weights, 0.65)")
    p.add_argument("--latency", type=NONNEGATIVE, default=None, metavar="S",
                   help="written voltage to force, s (default 1.5 samples: the card's latch and hold)")
    p.add_argument("--sensor-delay", type=NONNEGATIVE, default=None, metavar="S",
                   help="floor accelerometer delay, s (default 4.46 ms, a 50 Hz zeta 0.7 sensor)")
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
    mass = rig.CART_DESIGN_MASS if args.mass is None else args.mass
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
    m, report = identify_drive(record.channel(ao) * rig.CART_AMP_GAIN, record.channel(f"cart{c}_pos"), record.fs,
                               floor, mass=mass, latency=latency, sensor_delay=delay)
    summary = {"output": str(args.output), "model": report, "floor_acc_used": floor is not None}
    text = (f"wrote {args.output}: force per volt {m.force_per_volt:.4g} N/V, damping {m.damping:.4g} N s/m "
            f"(back-EMF {m.back_emf:.4g}), Coulomb {m.coulomb:.3g} N, bias {m.bias:.3g} N; r^2 "
            f"{report['r2']:.4f} over {report['n_samples']} moving samples"
            + ("" if floor is not None else "; no floor accelerometer: the floor taken as fixed"))
    return finish(args, summary, text, m, args.output)


register = subcommand("cart", __doc__, "identify a cart's drive from a cart-drive playback record", _arguments, _run,
                      inputs=[("record", "")], outputs=[("output", "-o")])
