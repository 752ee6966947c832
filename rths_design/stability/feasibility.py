"""Feasibility of Realization 2 for a ground motion: cart stroke, speed, voltage.

The linear loop model (:func:`rths_design.stability.realization2`) predicts
the cart's relative acceleration ``a_c = Q(s) e^{-s tau} a1 / m_AMD`` (position
mode) or ``Q e^{-s tau} a1 / m_AMD - a1`` (force mode: ``Q`` carries the whole
drive force), with ``a1`` the floor-1 response to the table acceleration.  The doubly integrated
position command passes the runtime's drift filter (the one of
:func:`rths_design.compensation.mass_path.drift_filter`: ``D(s) = 1 - L(s) /
(s + w)^7``, ``w = 2 pi washout_hz``, three zeros at ``s = 0``) that keeps it
centred: ``x_c = D(s) a_c / s^2``.  The motor voltage of the AMD-2 drive (rig constants of
:mod:`rths_runtime.rig`) is ``V = Rm r F / (Ng Kt) + Km Ng v / r`` with
``F = m_AMD (a1 + x_c'') + b v`` (viscous friction ``b``); Coulomb friction,
compensated by feed-forward on the rig, is not included.  Responses are the
steady-state linear ones, computed by FFT with zero padding.  Everything scales
linearly with the ground-motion scale, so the largest feasible scale is the
scale times the smallest ratio limit / peak.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rths_design.compensation.mass_path import DEFAULT_WASHOUT_HZ, drift_filter
from rths_design.errors import InputError
from rths_design.stability._lti import check_finite
from rths_design.stability.loops import RTHSLoop
from rths_design.stability.parts import _eval_matrix
from rths_runtime import rig

__all__ = ["CartDemand", "cart_demand"]


@dataclass(frozen=True)
class CartDemand:
    """Peaks of the cart demand at one ground-motion scale.

    Attributes
    ----------
    scale : float
        Ground-motion scale used (-).
    stroke, velocity, voltage : float
        Peak relative position (m), speed (m/s) and motor voltage (V).
    stroke_limit, voltage_limit : float
        Limits (m, V): cart software stroke and amplifier output.
    max_scale : float
        Largest scale that keeps stroke and voltage within their limits.
    feasible : bool
        True if both peaks are within the limits at ``scale``.
    """

    scale: float
    stroke: float
    velocity: float
    voltage: float
    stroke_limit: float
    voltage_limit: float
    max_scale: float
    feasible: bool


def cart_demand(loop: RTHSLoop, acc, dt: float, *, scale: float = 1.0,
                washout_hz: float = DEFAULT_WASHOUT_HZ, tau=None, cart_mass: float | None = None,
                viscous: float = rig.CART_VISCOUS) -> CartDemand:
    """Predicted cart demand of a Realization 2 test for a ground motion.

    Parameters
    ----------
    loop : RTHSLoop
        A Realization 2 loop.
    acc : array_like
        Ground (table) acceleration at scale 1 (m/s^2), uniformly sampled.
    dt : float
        Sample interval (s).
    scale : float
        Scale applied to ``acc`` (-), > 0.
    washout_hz : float
        Corner of the drift filter (Hz), > 0: the bundle's ``cart.washout_hz``
        (default the runtime's, 0.2 Hz).
    tau : float, optional
        Loop delay (s); default the loop's named delays.
    cart_mass : float, optional
        ``m_AMD`` (kg), weighed; default the cart mass the loop was built with
        (:func:`rths_design.stability.realization2`'s ``cart_mass``).
    viscous : float
        Cart viscous friction (N s/m).

    Returns
    -------
    CartDemand
    """
    if loop.name != "realization2":
        raise InputError(f"loop: cart demand needs a Realization 2 loop, got {loop.name}")
    a = np.asarray(check_finite("acc", acc), float).ravel()
    if a.size < 8:
        raise InputError(f"acc: need at least 8 samples, got {a.size}")
    dt = float(check_finite("dt", dt))
    for name, v in (("dt", dt), ("scale", scale), ("washout_hz", washout_hz)):
        if not float(v) > 0:
            raise InputError(f"{name}: must be > 0, got {v}")
    m_amd = getattr(loop, "cart_mass", None) if cart_mass is None else cart_mass
    if m_amd is None:
        raise InputError("cart_mass: give the weighed cart mass m_AMD, kg (the loop does not carry one)")
    m_amd = float(check_finite("cart_mass", m_amd))
    if not m_amd > 0:
        raise InputError(f"cart_mass: must be > 0 kg, got {m_amd}")
    nfft = 1 << int(math.ceil(math.log2(2 * a.size)))
    A = np.fft.rfft(a * scale, nfft)
    f = np.fft.rfftfreq(nfft, dt)
    s = 2j * np.pi * f
    a1 = loop.frf(f, tau)["floor1"]
    tau = loop.tau if tau is None else float(tau)
    Q = _eval_matrix(loop.Q, s)[0]
    # m_AMD a_c = Q e^{-s tau} a1 in position mode; in force mode Q carries the
    # whole drive force, m_AMD (a1 + a_c)
    ac = Q * np.exp(-s * tau) * a1 / m_amd - (a1 if loop.cart_mode == "force" else 0.0)
    drift = drift_filter(washout_hz, 1.0 / dt)
    num, den = drift["num"], drift["den"]
    # x = D / s^2: D's numerator has (at least) two zeros at s = 0, so its last two coefficients are 0
    xc = ac * np.polyval(num[:-2], s) / np.polyval(den, s)
    vc = s * xc
    force = m_amd * (a1 + s ** 2 * xc) + viscous * vc
    r, ng = rig.CART_PINION_RADIUS, rig.CART_GEARBOX
    volts = rig.CART_MOTOR_RM * r * force / (ng * rig.CART_MOTOR_KT) \
        + rig.CART_MOTOR_KT * ng * vc / r
    peak = {}
    for name, H in (("stroke", xc), ("velocity", vc), ("voltage", volts)):
        peak[name] = float(np.max(np.abs(np.fft.irfft(H * A, nfft)[: a.size])))
    ratio = min(rig.CART_STROKE / peak["stroke"] if peak["stroke"] else math.inf,
                rig.CART_AMP_LIMIT_V / peak["voltage"] if peak["voltage"] else math.inf)
    return CartDemand(float(scale), peak["stroke"], peak["velocity"], peak["voltage"],
                      rig.CART_STROKE, rig.CART_AMP_LIMIT_V, float(scale * ratio), ratio >= 1.0)
