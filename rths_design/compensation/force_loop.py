"""Realization 2's cart force loop: the force the cart applies, measured, tracks the commanded force.

The cart drive's feed-forward ``V = (F + beta^ v + F_c^ tanh(v / v_s)) / alpha^``
delivers ``F`` only as well as ``alpha^`` and ``beta^`` match the drive
(docs/rths-loops.md: 17 % NRMSE for ``beta`` 1 % off).  The force the cart
applies to the floor is, exactly and whatever the drive, ``m_AMD a_c`` with
``a_c`` the cart's absolute acceleration: every force on the cart (motor,
back-EMF, friction) acts between cart and floor.  The cart's accelerometer
(``cart1_acc``) measures it, and an inner loop closes around the feed-forward:

    e = H_d(z) z^-1 F_cmd - m_AMD a_c,meas,       F_corr = C(z) e,
    V = (F + F_corr + beta^ v + F_c^ tanh(v / v_s)) / alpha^  (+ the rig's PD)

``F_cmd = F + alpha^ u_PD`` is the force asked for: the feed-forward force
and the rig's position PD in newtons; ``H_d z^-1`` is what the cart's
accelerometer reads when the cart applies ``F_cmd`` (the output latch, the
hold and the sensor's low-pass, :func:`force_reference`).  With an exact drive
model the loop only sees the back-EMF's damping of the velocity error;
with ``alpha`` or ``beta`` off, ``C`` removes the error in its band.

``C(s) = w_c (s + beta^ / m_AMD) (s + w_i) / s^3`` (:func:`force_loop_controller`,
Tustin, two sections): the plant from the correction force to the applied
force is the high-pass ``s / (s + beta / m)`` (a constant voltage gives a
constant velocity, no force), which ``C``'s first zero cancels, so the loop
is ``w_c (s + w_i) / s^2`` in the band (crossover ``w_c``, delays: latch,
hold and the sensor's group delay); the PI zero at ``w_i``
(:data:`FORCE_LOOP_INTEGRAL` ``w_c``) raises the loop gain below it, at the
modes, for 9 deg of phase margin.  Its integrators remove a force error at
low frequency, so the position PD (in ``F_cmd``) keeps the cart centred: a
constant bias difference ``b`` between the two accelerometers offsets the
cart by ``b / w_d^2``.  Without the PI zero the sensitivity ``1 / (1 + L) ~
s / w_c`` turns a drive gain error into a quadrature force error ``omega /
w_c`` times it, a damper on the floor: with ``alpha`` 5 % low the test
matrix's worst cell was 10.8 % (unit 1), 7.1 % with it.  Stability and accuracy with the whole
loop: :mod:`rths_design.stability.driveloop` (docs/stability.md).

Units: SI (s, Hz, kg, N); filters in ``scipy.signal.sosfilt`` sections.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from rths_design.compensation.mass_path import sensor_model
from rths_design.errors import InputError

__all__ = ["FORCE_LOOP_HZ", "FORCE_LOOP_INTEGRAL", "force_reference", "force_loop_controller", "force_loop_entry"]

#: Hz; default crossover ``w_c / 2 pi`` of the cart force loop: with the twin's and the Quanser rig's delays in
#: the loop (1.5 samples of latch and hold, the 50 Hz accelerometer's 4.5 ms) a phase margin of 51 deg without
#: the PI zero, 42 deg with it (40 deg with the drive's force per volt 5 % above its model); 35 Hz leaves 17 deg.
FORCE_LOOP_HZ = 20.0
#: ``w_i / w_c`` of the force loop's PI zero.  Measured on the test matrix (units 1-3 x 3 motions, the
#: identified drive's ``alpha`` or ``beta`` off by 5 %): worst Realization 2 cell 10.80 % -> 9.47 %, exact-drive
#: cells within +0.3 points, the loop's delay margin +6 %; 0.25 gains little more (9.09 % on the worst of the
#: three cells it was tried on) at 35 deg of phase margin.  The sensitivity at mode 1 falls from 0.069 to 0.028.
FORCE_LOOP_INTEGRAL = 0.15


def force_reference(sensor_delay, fs, sensor_zeta=0.7):
    """The cart accelerometer's reading of an applied force, one sample late: ``H_d(z)`` as sections.

    ``H_d`` is the zero-order-hold discretization of the accelerometer model
    (:func:`~rths_design.compensation.mass_path.sensor_model`): the reading
    at ``t_{k+1}`` of a force held over ``[t_k, t_{k+1})``.  The runtime feeds
    it the previous sample's commanded force (applied from the next tick on:
    the output latch), so the reference is ``H_d(z) z^-1 F_cmd``.

    Parameters
    ----------
    sensor_delay : float
        The cart accelerometer's identified delay, s (its low-pass's DC group delay; >= 0).
    fs : float
        Loop rate, Hz.
    sensor_zeta : float
        Damping of the accelerometer model.

    Returns
    -------
    list of list of float
        Sections (strictly proper: ``b0 = 0`` in the first).

    Examples
    --------
    >>> sos = force_reference(0.0045, 1000.0)
    >>> sos[0][0] == 0.0 and abs(sum(sos[0][:3]) / sum(sos[0][3:]) - 1.0) < 1e-9
    True
    """
    if not (isinstance(fs, (int, float)) and math.isfinite(fs) and fs > 0):
        raise InputError(f"fs must be a positive number of Hz, got {fs!r}")
    dt = 1.0 / fs
    if sensor_delay == 0:
        return [[0.0, 1.0, 0.0, 1.0, 0.0, 0.0]]  # a flat sensor: the reading one sample later
    H = sensor_model(sensor_delay, sensor_zeta)
    num, den, _ = signal.cont2discrete((np.asarray(H.num[0][0], float), np.asarray(H.den[0][0], float)), dt,
                                       method="zoh")
    num = np.trim_zeros(np.atleast_1d(np.squeeze(num)), "f")
    b = np.zeros(3)
    b[3 - num.size:] = num  # strictly proper: b0 = 0
    a = np.asarray(den, float)
    return [[float(b[0]), float(b[1]), float(b[2]), 1.0, float(a[1] / a[0]), float(a[2] / a[0])]]


def force_loop_controller(crossover_hz, damping, cart_mass, fs, integral_ratio=FORCE_LOOP_INTEGRAL):
    """The force loop's controller ``C(s) = w_c (s + beta / m) (s + w_i) / s^3`` by Tustin, as sections (N per N).

    Parameters
    ----------
    crossover_hz : float
        ``w_c / 2 pi``, Hz (> 0, well below Nyquist).
    damping : float
        ``beta^``, the drive model's velocity damping, N s/m (>= 0).
    cart_mass : float
        ``m_AMD``, kg (> 0).
    fs : float
        Loop rate, Hz.
    integral_ratio : float
        ``w_i / w_c`` of the PI zero, in [0, 0.5); 0 leaves ``w_c (s + beta / m) / s^2``.

    Returns
    -------
    list of list of float
        The first section with a double pole at ``z = 1``; with the PI zero a
        second, ``(s + w_i) / s``, with a pole at ``z = 1``.
    """
    for name, value, low in (("crossover_hz", crossover_hz, 0.0), ("cart_mass", cart_mass, 0.0),
                             ("fs", fs, 0.0)):
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > low):
            raise InputError(f"force loop: {name} must be a positive number, got {value!r}")
    if not (math.isfinite(damping) and damping >= 0):
        raise InputError(f"force loop: damping must be >= 0 N s/m, got {damping!r}")
    if crossover_hz >= fs / 10:
        raise InputError(f"force loop: crossover_hz {crossover_hz:g} Hz must stay below fs/10 = {fs / 10:g} Hz")
    if not (isinstance(integral_ratio, (int, float)) and math.isfinite(integral_ratio) and 0 <= integral_ratio < 0.5):
        raise InputError(f"force loop: integral_ratio must be in [0, 0.5), got {integral_ratio!r}")
    wc = 2 * math.pi * crossover_hz
    num, den = signal.bilinear([wc, wc * damping / cart_mass], [1.0, 0.0, 0.0], fs)
    num = np.concatenate([np.zeros(3 - len(num)), num])
    sos = [[float(num[0]), float(num[1]), float(num[2]), 1.0, float(den[1] / den[0]), float(den[2] / den[0])]]
    if integral_ratio > 0:
        h = integral_ratio * wc / (2.0 * fs)
        sos.append([1.0 + h, h - 1.0, 0.0, 1.0, -1.0, 0.0])  # Tustin of (s + w_i) / s
    return sos


def force_loop_entry(drive, cart_mass, sensor_delay, fs, *, crossover_hz=FORCE_LOOP_HZ, sensor_zeta=0.7,
                     source=None, position_lag=None):
    """The bundle's ``cart.force_loop`` object, designed from the identified drive and sensor.

    Parameters
    ----------
    drive : CartDriveModel
        The identified cart drive (its ``damping``, N s/m).
    cart_mass : float
        ``m_AMD``, kg (weighed).
    sensor_delay : float
        The cart accelerometer's delay, s.
    fs : float
        Loop rate, Hz.
    crossover_hz : float
        Loop crossover, Hz.
    sensor_zeta : float
        Damping of the accelerometer model.
    source : dict, optional
        Where ``sensor_delay`` comes from (recorded as provenance).
    position_lag : float, optional
        Delay of the position reference the rig's PD follows behind the
        drift filter's plan, s (0 to 2 samples); default 1.5 samples, the
        output latch and hold after which the force of the plan acts.  With
        the plan itself the PD reads the cart lagging by that delay and
        pushes back with about ``2 zeta w_d tau F``, in phase with the force
        (a mass error: the model's floor-1 FRF error drops from 9.9 % to
        6.1 %, nominal twin, docs/rths-loops.md).

    Returns
    -------
    dict
        ``reference`` and ``controller`` sections, ``position_lag``,
        ``crossover_hz``, ``sensor_delay``, ``sensor_zeta``, ``provenance``.
    """
    damping = float(drive.damping)
    lag = 1.5 / fs if position_lag is None else float(position_lag)
    if not (math.isfinite(lag) and 0.0 <= lag * fs <= 2.0):
        raise InputError(f"force loop: position_lag must be from 0 to 2 samples ({2.0 / fs:g} s), got {position_lag!r}")
    return {"reference": force_reference(sensor_delay, fs, sensor_zeta), "position_lag": lag,
            "controller": force_loop_controller(crossover_hz, damping, cart_mass, fs),
            "crossover_hz": float(crossover_hz), "integral_ratio": float(FORCE_LOOP_INTEGRAL),
            "sensor_delay": float(sensor_delay), "sensor_zeta": float(sensor_zeta),
            "provenance": {"design": "C(s) = w_c (s + beta/m) (s + w_i) / s^3 (Tustin) on m_AMD cart1_acc against "
                                     "H_d(z) z^-1 F_cmd (force_loop_entry)",
                           "damping": damping, "cart_mass": float(cart_mass),
                           "sensor_delay": dict(source) if source else "the floor accelerometer's (same type)"}}
