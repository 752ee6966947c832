"""The AMD-2 cart drive law: force and motor voltage, with back-EMF and Coulomb friction.

The cart's DC motor, driven through the voltage amplifier, pushes the cart
(relative to its floor) with the net force

    F_net = alpha V - beta v - F_c sgn(v) + F_0

and the feed-forward inverts it: the voltage that makes the drive deliver a
wanted force ``F`` at the cart velocity ``v`` is

    V = (F + beta v + F_c sgn(v) - F_0) / alpha

where ``alpha`` is the force per volt (N/V; nominal ``Kt Kg / (Rm r)``,
:data:`~rths_runtime.rig.constants.CART_FORCE_PER_VOLT`), ``beta`` the
velocity damping, back-EMF plus viscous (N s/m; nominal
``c + Kt Km Kg^2 / (Rm r^2)``, :data:`~rths_runtime.rig.constants.CART_DAMPING`),
``F_c`` the Coulomb friction (N) and ``F_0`` a constant bias (N).  The sign
``sgn(v)`` is ``tanh(v / v_s)`` when a smoothing velocity ``v_s > 0`` is
given (no chatter at reversals), the exact sign otherwise.

Sign convention: ``v``, ``F`` and ``V`` are all positive in the direction of
increasing cart encoder position; ``v`` is the cart's velocity relative to
its floor (m/s); ``F`` is the force on the cart (for a feed-forward, the cart
mass times its wanted *absolute* acceleration); the floor feels ``-F``.

Standard library only: one call computes one sample with floats.  Called with
numpy arrays it works element-wise (numpy's ``tanh``/``sign``, taken from the
caller's already imported numpy; this module never imports it), for the
design side's identification and checks.
"""

import math
import sys

__all__ = ["V_SMOOTH", "drive_voltage", "drive_force"]

#: m/s; default velocity scale of the smoothed Coulomb sign of the feed-forward.
V_SMOOTH = 1e-3


def _tanh(x):
    if isinstance(x, (int, float)):
        return math.tanh(x)
    return sys.modules["numpy"].tanh(x)  # an array: numpy is already imported by the caller


def _sign(x):
    if isinstance(x, (int, float)):
        return 0.0 if x == 0 else math.copysign(1.0, x)
    return sys.modules["numpy"].sign(x)


def drive_voltage(force, velocity, force_per_volt, damping, coulomb=0.0, v_smooth=V_SMOOTH, bias=0.0):
    """Motor voltage that makes the cart drive deliver ``force`` at ``velocity`` (the inverse law).

    ``V = (F + beta v + F_c sgn(v) - F_0) / alpha``, ``sgn(v) = tanh(v / v_s)``
    (the exact sign when ``v_s <= 0``); conventions in the module docstring.

    Parameters
    ----------
    force : float or ndarray
        ``F``, wanted force on the cart, N (for a feed-forward: cart mass
        times its wanted absolute acceleration).
    velocity : float or ndarray
        ``v``, cart velocity relative to its floor, m/s (measured or planned).
    force_per_volt : float
        ``alpha``, N/V (> 0).
    damping : float
        ``beta``, back-EMF plus viscous damping, N s/m.
    coulomb : float
        ``F_c``, Coulomb friction, N.
    v_smooth : float
        ``v_s``, velocity scale of the smoothed sign, m/s; ``<= 0`` for the
        exact sign.
    bias : float
        ``F_0``, constant drive force bias, N.

    Returns
    -------
    float or ndarray
        Volts at the motor (not limited: the caller checks the amplifier range).

    Examples
    --------
    >>> round(drive_voltage(1.0, 0.0, 2.0, 5.0), 12)
    0.5
    """
    sgn = _tanh(velocity / v_smooth) if v_smooth > 0 else _sign(velocity)
    return (force + damping * velocity + coulomb * sgn - bias) / force_per_volt


def drive_force(volts, velocity, force_per_volt, damping, coulomb=0.0, v_smooth=0.0, bias=0.0):
    """Net force of the cart drive on the cart at ``volts`` and ``velocity`` (the forward law).

    ``F_net = alpha V - beta v - F_c sgn(v) + F_0``, ``sgn`` the exact sign by
    default (``tanh(v / v_s)`` when ``v_s > 0``); conventions in the module
    docstring.

    Parameters
    ----------
    volts : float or ndarray
        ``V``, motor voltage, V.
    velocity : float or ndarray
        ``v``, cart velocity relative to its floor, m/s.
    force_per_volt : float
        ``alpha``, N/V.
    damping : float
        ``beta``, back-EMF plus viscous damping, N s/m.
    coulomb : float
        ``F_c``, Coulomb friction, N.
    v_smooth : float
        ``v_s``, m/s; ``<= 0`` (default) for the exact sign.
    bias : float
        ``F_0``, constant drive force bias, N.

    Returns
    -------
    float or ndarray
        N, on the cart (the floor feels the opposite).
    """
    sgn = _tanh(velocity / v_smooth) if v_smooth > 0 else _sign(velocity)
    return force_per_volt * volts - damping * velocity - coulomb * sgn + bias
