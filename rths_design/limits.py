"""Kinematic limits of the shake table and the AMD-2 carts, and feasibility checks.

A command is feasible when its peak displacement, velocity and acceleration
all stay within the limits of the actuator that plays it.  The numbers come
from :mod:`rths_runtime.rig` (the rig's nominal facts); the margins and the
velocity limits, which the rig module does not state, are set here and
documented with their source.

Conventions
-----------
* Displacements in m, velocities in m/s, accelerations in m/s^2; limits are
  symmetric (+/-), peaks are absolute values.
* Every peak scales linearly with an amplitude factor applied to the whole
  command (all processing in this package is linear), so the largest
  feasible factor is ``scale * min(limit / peak)``: computed, never searched.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rths_runtime import rig
from rths_runtime.rig import hydraulic

from rths_design.errors import InputError

__all__ = [
    "MotionLimits",
    "Feasibility",
    "TABLE_STROKE_MARGIN",
    "TABLE_VEL_LIMIT",
    "TABLE_LIMITS",
    "CART_STROKE_MARGIN",
    "CART_VEL_LIMIT",
    "CART_ACC_LIMIT",
    "CART_LIMITS",
    "ACTUATOR_STROKE_MARGIN",
    "ACTUATOR_LIMITS",
    "check_peaks",
    "peaks_of",
    "command_derivatives",
]

#: m; kept free at each end of the table's travel so the servo's overshoot
#: (about 2 % by Quanser's tuning) and tracking error never reach the stops.
TABLE_STROKE_MARGIN = 0.005

#: m/s; the runtime's set-point velocity limit (Quanser's Shake Table II
#: product sheet: 66.5 cm/s peak velocity), the same number the interlock uses.
TABLE_VEL_LIMIT = rig.TABLE_VEL_LIMIT

#: m; the cart's software limit already sits inside its mechanical travel,
#: this keeps the command clear of the software interlock.
CART_STROKE_MARGIN = 0.005

#: m/s; no-load speed of the cart at the amplifier's voltage limit:
#: V / (Km * Kg / r).  An upper bound: friction and back-EMF lower it.
CART_VEL_LIMIT = rig.CART_AMP_LIMIT_V / (rig.CART_MOTOR_KT * rig.CART_GEARBOX / rig.CART_PINION_RADIUS)

#: m/s^2; stall force at the voltage limit, (V/Rm) Kt Kg / r, divided by the
#: bare cart's mass.  An upper bound for a cart without added weights.
CART_ACC_LIMIT = (
    rig.CART_AMP_LIMIT_V / rig.CART_MOTOR_RM * rig.CART_MOTOR_KT * rig.CART_GEARBOX / rig.CART_PINION_RADIUS
) / rig.CART_MASS


@dataclass(frozen=True)
class MotionLimits:
    """Symmetric kinematic limits of one actuator: the envelope a design keeps its commands in.

    Not the rig's interlocks (:class:`rths_runtime.rig.TripLimits`), which stop
    a run; these limits keep a command clear of them.

    Parameters
    ----------
    name : str
        Actuator name used in messages (``"table"``, ``"cart"``).
    stroke : float
        Usable displacement, m (+/-), margin already removed.
    velocity : float
        Velocity limit, m/s (+/-).
    acceleration : float
        Acceleration limit, m/s^2 (+/-).
    """

    name: str
    stroke: float
    velocity: float
    acceleration: float

    def as_dict(self):
        """Return the limits as ``{"displacement", "velocity", "acceleration"}`` in SI."""
        return {"displacement": self.stroke, "velocity": self.velocity, "acceleration": self.acceleration}


TABLE_LIMITS = MotionLimits("table", rig.TABLE_STROKE - TABLE_STROKE_MARGIN, TABLE_VEL_LIMIT, rig.TABLE_ACC_LIMIT)
CART_LIMITS = MotionLimits("cart", rig.CART_STROKE - CART_STROKE_MARGIN, CART_VEL_LIMIT, CART_ACC_LIMIT)

#: m; kept free at each end of the servo-hydraulic actuator's stroke (+/-7 mm) for its tracking error.
ACTUATOR_STROKE_MARGIN = 0.5e-3
#: The servo-hydraulic actuator of :mod:`rths_runtime.rig.hydraulic` (stroke, 300 mm/s); the paper states no
#: acceleration limit, so none is imposed (its force capacity is checked by the rig on the load cell).
ACTUATOR_LIMITS = MotionLimits("actuator", hydraulic.STROKE - ACTUATOR_STROKE_MARGIN, hydraulic.VELOCITY_LIMIT,
                               math.inf)

_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}


@dataclass(frozen=True)
class Feasibility:
    """Result of :func:`check_peaks`.

    Attributes
    ----------
    peaks : dict
        ``{"displacement": m, "velocity": m/s, "acceleration": m/s^2}``, absolute peaks.
    limits : dict
        The limits in the same keys and units.
    ratios : dict
        ``peak / limit`` per quantity (1 means exactly at the limit).
    binding : str
        The quantity with the largest ratio: the one that limits the scale.
    scale : float
        The amplitude factor the peaks were computed with.
    max_scale : float
        Largest feasible amplitude factor, ``scale / max(ratios)`` (inf if all peaks are 0).
    feasible : bool
        True when every ratio is <= 1.
    actuator : str
        Name of the actuator the limits belong to (``"table"``, ``"cart"``).
    """

    peaks: dict
    limits: dict
    ratios: dict
    binding: str
    scale: float
    max_scale: float
    feasible: bool
    actuator: str = "table"

    def as_dict(self):
        """JSON-friendly summary."""
        return {
            "actuator": self.actuator,
            "peaks": dict(self.peaks),
            "limits": dict(self.limits),
            "ratios": dict(self.ratios),
            "binding": self.binding,
            "scale": self.scale,
            "max_scale": self.max_scale,
            "feasible": self.feasible,
        }

    def text(self):
        """Multi-line human-readable report."""
        lines = [f"feasibility on the {self.actuator} (scale {self.scale:.4g}):"]
        for key in ("displacement", "velocity", "acceleration"):
            lines.append(
                f"  {key:12s} peak {self.peaks[key]:.4g} {_UNITS[key]:6s} limit {self.limits[key]:.4g} "
                f"{_UNITS[key]:6s} ({100 * self.ratios[key]:.1f} %)"
            )
        verdict = "feasible" if self.feasible else "NOT feasible"
        lines.append(f"  {verdict}; binding limit: {self.binding}; largest feasible scale {self.max_scale:.4g}")
        return "\n".join(lines)


def command_derivatives(displacement, fs):
    """Velocity and acceleration of a displacement command as the runtime's interlock computes them.

    Parameters
    ----------
    displacement : array_like
        Displacement samples, m, uniformly spaced.
    fs : float
        Sample rate, Hz.

    Returns
    -------
    velocity, acceleration : ndarray
        Backward differences from rest at 0 (the sample before the command is
        0 with zero velocity), m/s and m/s^2, same length as ``displacement``:
        ``v[k] = (d[k] - d[k-1]) fs`` and ``a[k] = (v[k] - v[k-1]) fs``, exactly
        the set-point checks of :class:`rths_runtime.rig.Rig`.
    """
    import numpy as np

    d = np.asarray(displacement, dtype=float)
    fs = float(fs)
    v = np.diff(d, prepend=0.0) * fs
    a = np.diff(v, prepend=0.0) * fs
    return v, a


def peaks_of(displacement, fs):
    """Absolute peaks of a displacement command and of its derivatives.

    Parameters
    ----------
    displacement : array_like
        Displacement samples, m, uniformly spaced.
    fs : float
        Sample rate, Hz.

    Returns
    -------
    dict
        ``{"displacement": m, "velocity": m/s, "acceleration": m/s^2}``, with the
        derivatives of :func:`command_derivatives` (a command that does not start
        at rest at 0 shows it as a large velocity and acceleration peak, as it
        would trip the rig).
    """
    import numpy as np

    d = np.asarray(displacement, dtype=float)
    if d.ndim != 1 or d.size < 1:
        raise InputError(f"displacement: need a 1-D array of at least 1 sample, got shape {d.shape}")
    v, a = command_derivatives(d, fs)
    return {"displacement": float(np.max(np.abs(d))), "velocity": float(np.max(np.abs(v))),
            "acceleration": float(np.max(np.abs(a)))}


def check_peaks(peaks, limits=TABLE_LIMITS, scale=1.0):
    """Compare peaks with an actuator's limits and compute the largest feasible scale.

    Parameters
    ----------
    peaks : dict
        ``{"displacement": m, "velocity": m/s, "acceleration": m/s^2}`` at amplitude ``scale``.
    limits : MotionLimits, optional
        The actuator's limits (default: the table's).
    scale : float, optional
        The amplitude factor the peaks belong to (default 1).

    Returns
    -------
    Feasibility
        Peaks, ratios, binding quantity and largest feasible scale.
    """
    lim = limits.as_dict()
    missing = [k for k in lim if k not in peaks]
    if missing:
        raise InputError(f"peaks: missing {', '.join(missing)}")
    ratios = {k: float(peaks[k]) / lim[k] for k in lim}
    for k, r in ratios.items():
        if not math.isfinite(r):
            raise InputError(f"peaks: {k} peak is not finite ({peaks[k]})")
    binding = max(ratios, key=ratios.get)
    worst = ratios[binding]
    max_scale = math.inf if worst == 0.0 else float(scale) / worst
    return Feasibility(
        peaks={k: float(peaks[k]) for k in lim},
        limits=lim,
        ratios=ratios,
        binding=binding,
        scale=float(scale),
        max_scale=max_scale,
        feasible=worst <= 1.0,
        actuator=limits.name,
    )
