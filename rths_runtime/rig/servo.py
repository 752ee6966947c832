"""Servo gain design of the rig's inner loops: table PD to current, cart PD to volts.

The gains are designed from the rig's nominal facts (:mod:`.constants`) and a
second-order prototype; :class:`~rths_runtime.rig.rig.Rig` uses them unless
given its own.
"""

import math
from dataclasses import dataclass

from rths_runtime.errors import RigError

from .constants import (CART_DAMPING, CART_DESIGN_MASS, CART_FORCE_PER_VOLT, CART_LOOP_HZ, CART_LOOP_ZETA,
                        TABLE_FORCE_PER_AMP, TABLE_OVERSHOOT, TABLE_PEAK_TIME, TABLE_STAGE_MASS)

__all__ = ["Gains", "design_table_gains", "design_cart_gains", "second_order_from_overshoot"]


def second_order_from_overshoot(overshoot, peak_time):
    """Damping ratio and natural frequency of the second-order prototype.

    Parameters
    ----------
    overshoot : float
        Fractional step overshoot, 0 < overshoot < 1 (0.02 for 2 %).
    peak_time : float
        Time of the step-response peak, s (> 0).

    Returns
    -------
    zeta, wn : float
        ``zeta = -ln(OS) / sqrt(pi^2 + ln(OS)^2)`` and
        ``wn = pi / (peak_time sqrt(1 - zeta^2))`` (rad/s), for
        ``wn^2 / (s^2 + 2 zeta wn s + wn^2)``.
    """
    if not 0.0 < overshoot < 1.0:
        raise RigError(f"overshoot must be in (0, 1), got {overshoot!r}")
    if not peak_time > 0.0:
        raise RigError(f"peak_time must be > 0 s, got {peak_time!r}")
    lo = math.log(overshoot)
    zeta = -lo / math.sqrt(math.pi**2 + lo**2)
    wn = math.pi / (peak_time * math.sqrt(1.0 - zeta**2))
    return zeta, wn


def design_table_gains(payload=0.0, overshoot=TABLE_OVERSHOOT, peak_time=TABLE_PEAK_TIME):
    """PD gains of the table position loop, current out (A per m, A per m/s).

    The stage plus payload is a rigid mass ``M`` driven by the force
    ``TABLE_FORCE_PER_AMP * i``.  With ``i = kp e + kd de/dt`` (``e = r - x``,
    the derivative of the reference being the velocity feed-forward), the
    closed loop's characteristic polynomial is ``s^2 + (Kf kd / M) s + Kf kp / M``,
    matched to the prototype of :func:`second_order_from_overshoot`:
    ``kp = M wn^2 / Kf`` and ``kd = 2 zeta wn M / Kf``.

    Parameters
    ----------
    payload : float
        Mass carried by the stage, kg (>= 0).
    overshoot, peak_time : float
        Specification (default Quanser's: 2 %, 0.025 s).

    Returns
    -------
    kp, kd : float
        A/m and A s/m.
    """
    if not payload >= 0.0:
        raise RigError(f"payload must be >= 0 kg, got {payload!r}")
    zeta, wn = second_order_from_overshoot(overshoot, peak_time)
    mass = TABLE_STAGE_MASS + payload
    return mass * wn**2 / TABLE_FORCE_PER_AMP, 2.0 * zeta * wn * mass / TABLE_FORCE_PER_AMP


def design_cart_gains(mass=CART_DESIGN_MASS, hz=CART_LOOP_HZ, zeta=CART_LOOP_ZETA):
    """PD gains of a cart position loop, volts out (V per m, V per m/s).

    Plant ``m x'' = b u - c x'`` (``b = CART_FORCE_PER_VOLT``, ``c = CART_DAMPING``);
    with ``u = kp e + kd de/dt`` the characteristic polynomial is
    ``m s^2 + (c + b kd) s + b kp``, matched to ``wn = 2 pi hz`` and ``zeta``:
    ``kp = m wn^2 / b`` and ``kd = (2 zeta wn m - c) / b``.

    Parameters
    ----------
    mass : float
        Moving cart mass, kg (> 0).
    hz : float
        Closed-loop natural frequency, Hz (> 0).
    zeta : float
        Closed-loop damping ratio (> 0); must exceed the plant's own damping.

    Returns
    -------
    kp, kd : float
        V/m and V s/m.
    """
    if not (mass > 0.0 and hz > 0.0 and zeta > 0.0):
        raise RigError(f"cart design needs mass, hz, zeta > 0, got {mass!r}, {hz!r}, {zeta!r}")
    wn = 2.0 * math.pi * hz
    kd = (2.0 * zeta * wn * mass - CART_DAMPING) / CART_FORCE_PER_VOLT
    if kd < 0.0:
        raise RigError(f"cart design: zeta={zeta} is below the cart's own damping at {hz} Hz")
    return mass * wn**2 / CART_FORCE_PER_VOLT, kd


@dataclass
class Gains:
    """Servo gains.

    Attributes
    ----------
    table_kp, table_kd : float
        Table PD to current: A/m and A s/m.
    cart_kp, cart_kd : float
        Cart PD to volts: V/m and V s/m.
    """

    table_kp: float
    table_kd: float
    cart_kp: float
    cart_kd: float
