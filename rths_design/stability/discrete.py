"""Delay margins of sampled loops, in samples.

Convention: a discrete open loop ``L(z)`` (sample time ``dt``) closes with
negative unity feedback through ``d`` extra samples of delay, so the
characteristic equation is ``det(I + L(z) z**-d) = 0``; stability means every
root inside the unit circle.  A root crosses the unit circle at
``z = exp(j theta)`` (``0 < theta < pi``, rad/sample) when an eigenvalue
``lam`` of ``L(exp(j theta))`` has ``|lam| = 1``, at the (real-valued) delays
``d_n = (arg(-lam) mod 2 pi + 2 pi n) / theta`` samples; the root leaves the
disc (destabilizing) where ``|lam|`` falls with ``theta``.

The crossings are found without a frequency grid: the Cayley transform
``z = (1 + s) / (1 - s)`` maps the unit circle onto the imaginary axis
(``theta = 2 arctan v`` for ``s = j v``), which turns the problem into the
continuous one solved by :func:`rths_design.stability.crossing_frequencies`.
A crossing exactly at ``z = -1`` (``theta = pi``) is not tracked (it needs
``|L(-1)| = 1`` exactly and has a degenerate direction).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control as ct
import numpy as np

from rths_design.errors import InputError
from rths_design.stability._lti import LoopData, check_finite, loop_data
from rths_design.stability.crossings import DEFAULTS, _branch, crossing_frequencies
from rths_design.stability.margin import _assemble, _closed_loop_matrix, _rhp_count

__all__ = ["DiscreteDelayMargin", "discrete_delay_margin", "sample_loop"]


@dataclass(frozen=True)
class DiscreteDelayMargin:
    """Result of :func:`discrete_delay_margin`.

    Attributes
    ----------
    samples : float
        Real-valued delay margin in samples (the crossing delay ``d``).
    max_samples : int
        Largest integer ``d`` with the loop stable for every integer delay in
        ``0..d``; -1 if unstable at ``d = 0``.
    seconds : float
        ``samples * dt`` (s).
    theta : float
        Crossing frequency at the margin (rad/sample); ``omega = theta / dt``.
    omega : float
        Crossing frequency (rad/s).
    stable_intervals : list of (float, float)
        Real-valued delay intervals (samples) of stability.
    neutral : bool
        Always False in discrete time (kept for a uniform interface).
    dt : float
        Sample time (s).
    """

    samples: float
    max_samples: int
    seconds: float
    theta: float
    omega: float
    stable_intervals: list
    neutral: bool
    dt: float


def _cayley(data: LoopData) -> LoopData:
    """Continuous realization ``Lc(s) = L((1 + s) / (1 - s))``."""
    n, m = data.A.shape[0], data.m
    if n == 0:
        return LoopData(data.A, data.B, data.C, data.D, 0.0, data.poles, data.zeros,
                        data.gain, m)
    I = np.eye(n)
    P = I + data.A
    if abs(np.linalg.det(P)) < 1e-12:
        raise InputError("L: discrete loop has a pole at z = -1 (Nyquist frequency); "
                         "its delay margin is not defined")
    Pinv_B = np.linalg.solve(P, data.B)
    Ac = np.linalg.solve(P, data.A - I)
    Bc = math.sqrt(2.0) * Pinv_B
    Cc = math.sqrt(2.0) * data.C @ np.linalg.inv(P)
    Dc = data.D - data.C @ Pinv_B
    sysc = ct.ss(Ac, Bc, Cc, Dc)
    return loop_data(sysc, name="L (Cayley transform)")


def discrete_delay_margin(L, *, d_max=None, rhp_tol=None) -> DiscreteDelayMargin:
    """Delay margin in samples of ``det(I + L(z) z**-d) = 0``.

    Parameters
    ----------
    L : control.LTI
        Discrete-time square open loop with numeric ``dt`` (s).
    d_max : float, optional
        End of the delay axis scanned for stability switches (samples);
        default ``max(2000, 50 * first crossing delay)``.
    rhp_tol : float, optional
        Pole modulus above ``1 + rhp_tol`` counts as unstable (default 1e-9).

    Returns
    -------
    DiscreteDelayMargin

    Raises
    ------
    InputError
        Continuous loop, pole at ``z = -1``, or the errors of
        :func:`delay_margin`.
    """
    data = loop_data(L)
    if not data.dt:
        raise InputError("L: continuous-time loop; use delay_margin (or sample_loop first)")
    tol = DEFAULTS["rhp_tol"] if rhp_tol is None else float(rhp_tol)
    if d_max is not None and float(check_finite("d_max", d_max)) <= 0:
        raise InputError(f"d_max: must be > 0, got {d_max}")
    rhp0 = _rhp_count(_closed_loop_matrix(data), tol, discrete=True)
    cdata = _cayley(data)
    vs = crossing_frequencies(cdata)
    branches = []
    for v in vs:
        theta = 2.0 * math.atan(v)
        # same eigenvalue, same direction; only the phase-to-delay map changes
        branches.append([(theta, tau0 * v / theta, direction, mult)
                         for (_, tau0, direction, mult) in _branch(cdata, v)])
    if d_max is None:
        first = min((b[1] for g in branches for b in g), default=0.0)
        d_max = max(2000.0, 50.0 * first)
    res = _assemble(branches, rhp0, 0.0, float(d_max), period=2 * math.pi)
    samples = res.tau
    if rhp0:
        max_samples = -1
    elif math.isinf(samples):
        max_samples = int(d_max)
    else:
        max_samples = int(math.ceil(samples) - 1)
    theta = res.omega
    return DiscreteDelayMargin(samples, max_samples, samples * data.dt, theta,
                               theta / data.dt if theta == theta else math.nan,
                               res.stable_intervals, False, data.dt)


def sample_loop(L, dt: float, *, computation_delay: int = 1, method: str = "zoh"):
    """Sample a continuous open loop with a hold and a computation delay.

    Parameters
    ----------
    L : control.LTI
        Continuous-time open loop.
    dt : float
        Sample time (s), > 0.
    computation_delay : int
        Whole samples between reading the sensors and writing the output
        (>= 0); 1 for a loop that writes at the next clock tick.
    method : {"zoh", "foh", "tustin"}
        Hold used by :func:`control.sample_system` ("zoh" is the DAC hold).

    Returns
    -------
    control.StateSpace
        ``L_d(z) z**-computation_delay`` with sample time ``dt``.

    Raises
    ------
    InputError
        Non-positive or non-finite ``dt``, negative delay, unknown method.
    """
    dt = float(check_finite("dt", dt))
    if dt <= 0:
        raise InputError(f"dt: sample time must be > 0 s, got {dt}")
    if int(computation_delay) != computation_delay or computation_delay < 0:
        raise InputError(f"computation_delay: must be a whole number of samples >= 0, "
                         f"got {computation_delay}")
    methods = ("zoh", "foh", "tustin")
    if method not in methods:
        raise InputError(f"method: unknown hold {method!r}; choose one of {', '.join(methods)}")
    data = loop_data(L)
    Ld = ct.sample_system(ct.ss(data.A, data.B, data.C, data.D), dt, method=method)
    m = data.m
    if computation_delay:
        Ld = ct.ss(Ld) * _delay_block(m, int(computation_delay), dt)
    return ct.ss(Ld)


def _delay_block(m: int, k: int, dt: float):
    """``z**-k`` on each of ``m`` channels as one state space."""
    n = m * k
    A = np.zeros((n, n))
    B = np.zeros((n, m))
    C = np.zeros((m, n))
    for c in range(m):
        base = c * k
        B[base, c] = 1.0
        for i in range(1, k):
            A[base + i, base + i - 1] = 1.0
        C[c, base + k - 1] = 1.0
    return ct.ss(A, B, C, np.zeros((m, m)), dt)
