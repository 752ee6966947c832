"""Loop parts (numbers, continuous or discrete LTIs), named delays and state-space algebra.

The loop models of :mod:`rths_design.stability.loops` and
:mod:`rths_design.stability.driveloop` build their delayed paths from parts
given as a number, a continuous or a discrete python-control LTI; discrete
parts enter through :func:`continuous_equivalent`.  The private helpers work
on ``(A, B, C, D)`` array tuples, SISO unless stated.
"""

from __future__ import annotations

import math

import control as ct
import numpy as np

from rths_design.errors import InputError
from rths_design.stability._lti import check_finite

__all__ = ["DELAY_NAMES", "cart_servo_tracking", "continuous_equivalent"]

#: Delay names accepted by the loop builders (s each).
DELAY_NAMES = ("sensor", "actuator", "computation")


def cart_servo_tracking(*, mass=None, hz=None, zeta=None) -> ct.TransferFunction:
    """Relative-position tracking of the runtime's AMD-2 cart PD servo.

    The runtime (:mod:`rths_runtime.rig`) drives the cart with
    ``u = kp (r - x) + kd (r' - x')`` volts on the plant ``m x'' + c x' = b u``
    (``b`` = ``CART_FORCE_PER_VOLT``, ``c`` = ``CART_DAMPING``), gains from
    :func:`rths_runtime.rig.design_cart_gains`; so
    ``x / r = (b kd s + b kp) / (m s^2 + (c + b kd) s + b kp)``.  The push of the
    floor's acceleration on the cart (``-m a1`` through the servo) is not part
    of this transfer.

    Parameters
    ----------
    mass : float, optional
        Cart mass (kg); default ``rig.CART_DESIGN_MASS``.
    hz, zeta : float, optional
        Position-loop frequency (Hz) and damping (-); defaults from the rig.

    Returns
    -------
    control.TransferFunction
    """
    from rths_runtime import rig

    m = rig.CART_DESIGN_MASS if mass is None else float(mass)
    kp, kd = rig.design_cart_gains(m, rig.CART_LOOP_HZ if hz is None else float(hz),
                                   rig.CART_LOOP_ZETA if zeta is None else float(zeta))
    b, c = rig.CART_FORCE_PER_VOLT, rig.CART_DAMPING
    return ct.tf([b * kd, b * kp], [m, c + b * kd, b * kp])


def continuous_equivalent(K, name="compensator"):
    """A continuous LTI for a part given as a number, a continuous or a discrete LTI.

    Discrete parts (for example exported compensators, with sample time
    ``dt``) are mapped by the inverse Tustin transform
    ``z = (1 + s dt / 2) / (1 - s dt / 2)``, exact in gain and accurate in phase
    well below the Nyquist frequency; the one-sample hold and computation
    delays are not part of it and belong in the named delays.

    Parameters
    ----------
    K : float, control.LTI
        The part.
    name : str
        Name used in error messages.

    Returns
    -------
    control.StateSpace
    """
    if isinstance(K, (int, float, np.floating)):
        check_finite(name, K)
        return ct.ss([], [], [], [[float(K)]])
    if not isinstance(K, (ct.TransferFunction, ct.StateSpace)):
        raise InputError(f"{name}: expected a number or a python-control LTI, "
                         f"got {type(K).__name__}")
    sys = ct.ss(K)
    for label in "ABCD":
        check_finite(f"{name}.{label}", getattr(sys, label))
    if sys.dt in (0, None):
        return sys
    dt = float(sys.dt)
    n = sys.nstates
    if n == 0:
        return ct.ss([], [], [], sys.D)
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    P = np.eye(n) + A
    if abs(np.linalg.det(P)) < 1e-12:
        raise InputError(f"{name}: discrete part has a pole at z = -1; no continuous equivalent")
    Pinv = np.linalg.inv(P)
    # Cayley transform with s' = s dt / 2, then rescale time by 2 / dt
    Ac = (2.0 / dt) * Pinv @ (A - np.eye(n))
    Bc = math.sqrt(2.0) * Pinv @ B * math.sqrt(2.0 / dt)
    Cc = math.sqrt(2.0) * C @ Pinv * math.sqrt(2.0 / dt)
    Dc = D - C @ Pinv @ B
    return ct.ss(Ac, Bc, Cc, Dc)


def _delays(delays) -> dict:
    delays = dict(delays or {})
    for name, value in delays.items():
        if name not in DELAY_NAMES:
            raise InputError(f"delays: unknown delay name {name!r}; known: "
                             f"{', '.join(DELAY_NAMES)}")
        v = float(check_finite(f"delays[{name}]", value))
        if v < 0:
            raise InputError(f"delays[{name}]: must be >= 0 s, got {v}")
        delays[name] = v
    return delays


def _row(sys, i):
    """Arrays of output ``i`` of a state space."""
    A, B, C, D = _arrays(sys)
    return A, B, C[i:i + 1], D[i:i + 1]


def _eval_matrix(sys, s):
    """First input column of an LTI at each ``s``: shape (outputs, len(s))."""
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    s = np.atleast_1d(s)
    n = A.shape[0]
    if n == 0:
        return np.repeat(D[:, :1].astype(complex), s.size, axis=1)
    M = s[:, None, None] * np.eye(n) - A
    X = np.linalg.solve(M, np.broadcast_to(B[:, :1], (s.size, n, 1)))
    return (C @ X)[:, :, 0].T + D[:, :1]


def _part(x, name):
    """State-space arrays of a loop part (number, continuous or discrete LTI)."""
    if x is None or isinstance(x, (int, float, np.floating)):
        return _static(1.0 if x is None else float(check_finite(name, x)))
    return _arrays(continuous_equivalent(x, name))


def _arrays(sys):
    if isinstance(sys, tuple):
        return sys
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0] if A.size else 0
    return (A.reshape(n, n), B.reshape(n, -1) if n else np.zeros((0, D.shape[1])),
            C.reshape(-1, n) if n else np.zeros((D.shape[0], 0)), np.atleast_2d(D))


def _series(first, second):
    """State-space arrays of ``second * first`` (first acts first), SISO or SIMO-first."""
    A1, B1, C1, D1 = first
    A2, B2, C2, D2 = second
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [B2 @ C1, A2]])
    B = np.vstack([B1, B2 @ D1])
    C = np.hstack([D2 @ C1, C2])
    return A, B, C, D2 @ D1


def _parallel(a, b):
    """State-space arrays of ``a + b`` (SISO)."""
    A1, B1, C1, D1 = a
    A2, B2, C2, D2 = b
    n1, n2 = A1.shape[0], A2.shape[0]
    A = np.block([[A1, np.zeros((n1, n2))], [np.zeros((n2, n1)), A2]])
    return A, np.vstack([B1, B2]), np.hstack([C1, C2]), D1 + D2


def _static(value):
    return (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[float(value)]]))
