"""The servo-hydraulic plant of the RTHS benchmark: parameters, closed form, state space, constants.

See :mod:`rths_runtime.twin.hydraulic` for the model and its source (Silva et al. 2020, Mechanical
Systems and Signal Processing 134, "the paper" below).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ...errors import TwinError
from ...rig.hydraulic import (AI_DISPLACEMENT, AI_FORCE, AO_COMMAND, CONVERTER_BITS, DISPLACEMENT_M_PER_V,
                              FORCE_LIMIT, FORCE_N_PER_V, FS, RANGE_V, STROKE, VELOCITY_LIMIT)

__all__ = [
    "HydraulicParams",
    "STD_DEV",
    "PACKAGE_GAIN",
    "FS",
    "RANGE_V",
    "CONVERTER_BITS",
    "DISPLACEMENT_M_PER_V",
    "FORCE_N_PER_V",
    "NOISE_V",
    "FORCE_LIMIT",
    "STROKE",
    "VELOCITY_LIMIT",
    "STATES",
    "OUTPUTS",
    "AO_COMMAND",
    "AI_DISPLACEMENT",
    "AI_FORCE",
    "coefficients",
    "transfer_function",
    "force_transfer_function",
    "state_space",
    "discretize",
    "perturbed_plants",
]

NOISE_V = 0.002
"""RMS measurement noise of each transducer, V (paper Section 3.4)."""
PACKAGE_GAIN = 1.0261
"""Gain the benchmark's MATLAB package puts on ``GP`` (not in the paper); ``HydraulicParams(gain=...)``."""
STD_DEV = {"a3": 1.3, "b1": 3.3, "b2": 3.31e3, "ke": 5.0e4}
"""Std. devs. of the perturbed parameters (paper Table 2), their units."""
STATES = ("q", "dq", "force", "displacement", "velocity")
"""State vector of :func:`state_space`: servo-valve output ``q`` (N/s) and its rate, actuator force (N),
displacement (m), velocity (m/s)."""
OUTPUTS = ("displacement", "force")
"""Outputs of :func:`state_space`: displacement (m) and force on the specimen (N)."""


@dataclass(frozen=True)
class HydraulicParams:
    """Parameters of the actuator-specimen plant (paper Table 2, nominal values; SI units).

    Parameters
    ----------
    a1b0 : float
        Servo-valve gain ``a1 beta0`` (2.13e13).
    a2 : float
        Natural velocity feedback coefficient (4.23e6).
    a3 : float
        Actuator pole, 1/s (3.3).
    b1 : float
        Servo-valve damping coefficient, 1/s (425).
    b2 : float
        Servo-valve stiffness coefficient, 1/s^2 (1.0e5).
    me : float
        Specimen mass, kg (29.1).
    ce : float
        Specimen damping, N s/m (114.6).
    ke : float
        Specimen stiffness, N/m (1.19e6).
    gain : float
        Gain on the command at the plant's input (1: the paper's plant;
        :data:`PACKAGE_GAIN` reproduces the MATLAB package).
    """

    a1b0: float = 2.13e13
    a2: float = 4.23e6
    a3: float = 3.3
    b1: float = 425.0
    b2: float = 1.0e5
    me: float = 29.1
    ce: float = 114.6
    ke: float = 1.19e6
    gain: float = 1.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
                raise TwinError(f"{f.name}: expected a number, got {value!r}")
            if not math.isfinite(value):
                raise TwinError(f"{f.name}: expected a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        for name in ("a1b0", "me", "ke", "gain"):
            if getattr(self, name) <= 0:
                raise TwinError(f"{name}: must be > 0, got {getattr(self, name)!r}")

    @classmethod
    def package(cls, gain=PACKAGE_GAIN):
        """The values of the benchmark's MATLAB package (paper's rounded values refined).

        ``a1b0`` 2.1283e13, ``a2`` 4.2297e6, ``b2`` 9.9976e4, ``me`` 29.13,
        ``ce = 2 (0.0097) sqrt(ke me)``, with the package's gain.

        Parameters
        ----------
        gain : float
            Gain on ``GP`` (the package's 1.0261 by default).

        Returns
        -------
        HydraulicParams
        """
        me, ke = 29.13, 1.19e6
        return cls(a1b0=2.1283e13, a2=4.2297e6, a3=3.3, b1=425.0, b2=9.9976e4, me=me,
                   ce=2.0 * 0.0097 * math.sqrt(ke * me), ke=ke, gain=gain)

    def perturbed(self, rng):
        """One perturbed plant: ``a3``, ``b1``, ``b2``, ``ke`` drawn as value + std. dev. x N(0, 1).

        The std. devs. are the paper's (Table 2, :data:`STD_DEV`); the other
        fields (``ce`` included) keep their values.  Draws are made in the
        order ``a3, b1, b2, ke``.

        Parameters
        ----------
        rng : numpy.random.Generator or int
            Generator, or a seed for ``numpy.random.default_rng``.

        Returns
        -------
        HydraulicParams
        """
        if not isinstance(rng, np.random.Generator):
            rng = np.random.default_rng(rng)
        z = rng.standard_normal(len(STD_DEV))
        changes = {name: getattr(self, name) + sd * float(zi) for (name, sd), zi in zip(STD_DEV.items(), z)}
        return dataclasses.replace(self, **changes)


def perturbed_plants(n, seed=0, nominal=None):
    """``n`` perturbed plants, reproducible by ``seed`` (paper: at least 20).

    Parameters
    ----------
    n : int
        Number of plants.
    seed : int
        Seed of ``numpy.random.default_rng``; the same seed gives the same plants.
    nominal : HydraulicParams or None
        Plant perturbed (default the paper's nominal).

    Returns
    -------
    list of HydraulicParams
    """
    if isinstance(n, bool) or not isinstance(n, int) or n < 0:
        raise TwinError(f"n: expected a non-negative int, got {n!r}")
    nominal = HydraulicParams() if nominal is None else nominal
    rng = np.random.default_rng(seed)
    return [nominal.perturbed(rng) for _ in range(n)]


def coefficients(params=None):
    """Closed-form coefficients of ``GP(s) = B0 / (A5 s^5 + ... + A0)`` (paper Eqs. 21-22).

    Parameters
    ----------
    params : HydraulicParams or None
        Plant (default nominal).  ``gain`` multiplies ``B0``.

    Returns
    -------
    B0 : float
        Numerator.
    A : ndarray
        ``[A5, A4, A3, A2, A1, A0]`` (highest power first).
    """
    p = HydraulicParams() if params is None else params
    k = p.ke + p.ce * p.a3 + p.a2
    c = p.ce + p.me * p.a3
    a = np.array([
        p.me,
        c + p.me * p.b1,
        k + c * p.b1 + p.me * p.b2,
        p.ke * p.a3 + k * p.b1 + c * p.b2,
        p.ke * p.a3 * p.b1 + k * p.b2,
        p.ke * p.a3 * p.b2 + p.a1b0,
    ])
    return p.gain * p.a1b0, a


def transfer_function(params=None, output="displacement"):
    """Command-to-``output`` transfer function of the plant as polynomials.

    Parameters
    ----------
    params : HydraulicParams or None
        Plant (default nominal).
    output : str
        One of :data:`OUTPUTS`: ``"displacement"``, ``GP(s)`` (m per m
        commanded), or ``"force"``, ``GP(s) (me s^2 + ce s + ke)`` (N per m
        commanded: what the specimen needs to move as it does).

    Returns
    -------
    num, den : ndarray
        Coefficients, highest power first.
    """
    if output not in OUTPUTS:
        raise TwinError(f"output must be one of {', '.join(OUTPUTS)}, got {output!r}")
    p = HydraulicParams() if params is None else params
    b0, a = coefficients(p)
    return (np.array([b0]) if output == "displacement" else b0 * np.array([p.me, p.ce, p.ke])), a


def force_transfer_function(params=None):
    """Command-to-force polynomials (N per m commanded) of ``params``: ``transfer_function(params, "force")``."""
    return transfer_function(params, "force")


def state_space(params=None):
    """Continuous state-space model ``x' = A x + B r``, ``y = C x`` of the plant.

    Parameters
    ----------
    params : HydraulicParams or None
        Plant (default nominal).

    Returns
    -------
    A : ndarray, shape (5, 5)
        States :data:`STATES`.
    B : ndarray, shape (5, 1)
        Input: desired displacement ``r`` (m), times ``gain``.
    C : ndarray, shape (2, 5)
        Outputs :data:`OUTPUTS`: displacement (m), force on the specimen (N).
    D : ndarray, shape (2, 1)
        Zero.
    """
    p = HydraulicParams() if params is None else params
    A = np.array([
        [0.0, 1.0, 0.0, 0.0, 0.0],
        [-p.b2, -p.b1, 0.0, -p.a1b0, 0.0],
        [1.0, 0.0, -p.a3, 0.0, -p.a2],
        [0.0, 0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, 1.0 / p.me, -p.ke / p.me, -p.ce / p.me],
    ])
    B = np.array([[0.0], [p.gain * p.a1b0], [0.0], [0.0], [0.0]])
    C = np.array([[0.0, 0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 1.0, 0.0, 0.0]])
    return A, B, C, np.zeros((2, 1))


def discretize(params=None, fs=FS):
    """Exact zero-order-hold discretization of :func:`state_space` at ``fs``.

    Parameters
    ----------
    params : HydraulicParams or None
        Plant (default nominal).
    fs : float
        Sample rate, Hz.

    Returns
    -------
    Ad, Bd, C, D : ndarray
        ``x[k+1] = Ad x[k] + Bd r[k]``, ``y[k] = C x[k] + D r[k]`` with ``r``
        held over each period (``Ad = expm(A T)``, ``Bd`` from the augmented
        exponential).
    """
    if isinstance(fs, bool) or not isinstance(fs, (int, float)) or not (math.isfinite(fs) and fs > 0):
        raise TwinError(f"fs: expected a positive sample rate in Hz, got {fs!r}")
    A, B, C, D = state_space(params)
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = A, B
    e = scipy.linalg.expm(aug / float(fs))
    return e[:n, :n], e[:n, n:], C, D
