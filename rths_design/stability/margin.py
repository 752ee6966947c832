"""Exact delay margins and stability intervals of a loop closed through one delay.

Sign convention: the open loop ``L`` closes with negative unity feedback
through a delay ``tau``, ``det(I + L(s) exp(-s tau)) = 0``.  A root pair
crosses the imaginary axis at ``s = j w`` (``w > 0``) where an eigenvalue
``lam`` of ``L(j w)`` has ``|lam| = 1``, at the delays

    tau_n = (arg(-lam) mod 2 pi + 2 pi n) / w,   n = 0, 1, 2, ...

and enters the right half-plane (destabilizing) where ``|lam|`` falls through
1, leaves it where it rises.  A biproper loop with ``rho(L(j inf)) >= 1`` is of
neutral type and unstable for every positive delay (``neutral`` is True, the
margin 0).  The crossings come from :mod:`rths_design.stability.crossings`;
the derivation is in docs/stability.md, "Exact delay margin".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rths_design.errors import InputError
from rths_design.stability._lti import LoopData, check_finite, loop_data
from rths_design.stability.crossings import (DEFAULTS, _branch, _siso_frequencies, _trim,
                                             crossing_frequencies)

__all__ = ["DelayMargin", "Crossing", "delay_margin", "delay_margin_tf", "stability_intervals",
           "CROSSING_DTYPE"]


@dataclass(frozen=True)
class Crossing:
    """One imaginary-axis crossing of a characteristic root pair.

    Attributes
    ----------
    omega : float
        Crossing frequency (rad/s, or rad/sample for discrete loops).
    tau : float
        Delay at which the crossing occurs (s, or samples for discrete loops).
    direction : int
        +1 if the pair enters the right half-plane (destabilizing), -1 if it
        leaves, 0 for a tangency (no change).
    multiplicity : int
        Roots that cross: 2 for a complex pair, 1 for a real crossing at
        ``z = -1`` in discrete time.
    """

    omega: float
    tau: float
    direction: int
    multiplicity: int = 2


#: Structured dtype of the crossings array of :class:`DelayMargin`: frequency
#: (rad/s), delay (s), direction (+1 destabilizing, -1 stabilizing, 0 tangent),
#: roots that cross (2 for a pair).
CROSSING_DTYPE = np.dtype([("omega", float), ("tau", float), ("direction", np.int8),
                           ("multiplicity", np.int8)])


@dataclass(frozen=True)
class DelayMargin:
    """Result of :func:`delay_margin`.

    Attributes
    ----------
    tau : float
        Delay margin (s): the largest ``T`` such that the loop is stable for
        every delay in ``[0, T)``; 0 if unstable at zero delay or neutral,
        ``inf`` if stable independently of delay.
    omega : float
        Crossing frequency at ``tau`` (rad/s); ``nan`` if there is none.
    stable_intervals : list of (float, float)
        Delay intervals (s) of stability in ``[0, tau_max]``; ``hi`` is
        ``inf`` when no crossing can ever occur.
    neutral : bool
        True when the delayed loop is of neutral type with ``rho(L(j inf)) >= 1``
        (every positive delay is unstable).
    gain_inf : float
        Spectral radius of ``L(j inf)``.
    rhp_at_zero : int
        Roots in the open right half-plane of the delay-free closed loop.
    crossings : ndarray of CROSSING_DTYPE
        All crossings with delay in ``[0, tau_max]``, sorted by delay
        (fields ``omega``, ``tau``, ``direction``, ``multiplicity``).
    frequencies : ndarray
        Distinct crossing frequencies (rad/s).
    tau_max : float
        End of the scanned delay axis (s).
    delay_independent : bool
        True if stable for every delay ``>= 0``.
    """

    tau: float
    omega: float
    stable_intervals: list
    neutral: bool
    gain_inf: float
    rhp_at_zero: int
    crossings: np.ndarray = field(repr=False)
    frequencies: np.ndarray = field(repr=False)
    tau_max: float = math.inf
    delay_independent: bool = False

    def as_dict(self) -> dict:
        """Return a JSON-friendly summary (``inf`` becomes the string "inf")."""
        def f(x):
            return "inf" if x == math.inf else (None if x != x else float(x))
        return {"tau": f(self.tau), "omega": f(self.omega), "neutral": self.neutral,
                "stable_intervals": [[f(lo), f(hi)] for lo, hi in self.stable_intervals],
                "gain_inf": float(self.gain_inf), "rhp_at_zero": int(self.rhp_at_zero),
                "frequencies": [float(w) for w in self.frequencies],
                "delay_independent": self.delay_independent, "tau_max": f(self.tau_max)}


def delay_margin(L, *, tau_max=None, neutral_tol=None, rhp_tol=None) -> DelayMargin:
    """Exact delay margin and stability intervals of ``det(I + L(s) e^{-s tau}) = 0``.

    Parameters
    ----------
    L : control.TransferFunction or control.StateSpace
        Continuous-time square open loop (negative unity feedback through the
        delay).  Discrete loops are handled by
        :func:`rths_design.stability.discrete_delay_margin`.
    tau_max : float, optional
        End of the delay axis scanned for stability switches (s).  Default
        ``max(20, 50 * first crossing delay)`` s.
    neutral_tol : float, optional
        ``rho(L(j inf))`` within this of 1 counts as 1 (default 1e-9).
    rhp_tol : float, optional
        Real part (1/s) above which a delay-free closed-loop pole counts as
        unstable (default 1e-9).

    Returns
    -------
    DelayMargin

    Raises
    ------
    InputError
        Improper loop, algebraic loop, non-square or non-finite loop,
        discrete loop, or a non-positive ``tau_max``.

    Notes
    -----
    Crossing frequencies come without a frequency grid (SISO: the level-1
    Hamiltonian's imaginary eigenvalues and the roots of
    ``|D(j w)|^2 - |N(j w)|^2``; MIMO: the unit-circle eigenvalues of a
    Kronecker-sum pencil, Chen, Gu and Nett 1995), polished by Newton's method;
    only MIMO loops with feedthrough ``D != 0`` sweep the unit circle.  The
    method: docs/stability.md, "Exact delay margin".

    Examples
    --------
    >>> import control as ct
    >>> res = delay_margin(ct.tf([0.3], [1, 0.05, 1]))
    >>> round(res.tau, 7)
    0.1676821
    """
    data = loop_data(L)
    if data.dt:
        raise InputError("L: discrete-time loop; use discrete_delay_margin for margins in samples")
    opts = _options(tau_max=tau_max, neutral_tol=neutral_tol, rhp_tol=rhp_tol)
    gain_inf = float(max(abs(np.linalg.eigvals(data.D)))) if data.m else 0.0
    rhp0 = _rhp_count(_closed_loop_matrix(data), opts["rhp_tol"])
    if gain_inf >= 1.0 - opts["neutral_tol"]:
        return DelayMargin(0.0, math.nan, [], True, gain_inf, rhp0,
                           np.empty(0, dtype=CROSSING_DTYPE), np.zeros(0), 0.0, False)
    freqs = crossing_frequencies(data)
    branches = [_branch(data, w) for w in freqs]
    return _assemble(branches, rhp0, gain_inf, opts["tau_max"], period=2 * math.pi)


def delay_margin_tf(num, den, *, tau_max=None, neutral_tol=None, rhp_tol=None) -> DelayMargin:
    """:func:`delay_margin` of a SISO loop ``L = num / den`` given by coefficients.

    A fast path for studies that evaluate many small loops (no python-control
    object is built); results equal those of :func:`delay_margin`.

    Parameters
    ----------
    num, den : array_like
        Polynomial coefficients in ``s`` (rad/s), highest power first.
    tau_max, neutral_tol, rhp_tol : float, optional
        As in :func:`delay_margin`.

    Returns
    -------
    DelayMargin

    Raises
    ------
    InputError
        Non-finite coefficients, zero denominator, improper or algebraic loop.
    """
    num = _trim(np.atleast_1d(check_finite("num", num)))
    den = _trim(np.atleast_1d(check_finite("den", den)))
    if den.size == 0:
        raise InputError("den: zero denominator")
    if num.size > den.size:
        raise InputError(f"num: improper loop (numerator degree {num.size - 1} > "
                         f"denominator degree {den.size - 1})")
    opts = _options(tau_max=tau_max, neutral_tol=neutral_tol, rhp_tol=rhp_tol)
    d_inf = num[0] / den[0] if num.size == den.size else 0.0
    if num.size and abs(1.0 + d_inf) < 1e-12:
        raise InputError("num: algebraic loop, 1 + L(inf) = 0 so the delay-free loop is "
                         "ill-posed")
    char = den.copy()
    char[den.size - num.size:] += num
    roots_cl = np.roots(char)
    rhp0 = int(np.sum(roots_cl.real > opts["rhp_tol"]))
    gain_inf = abs(d_inf)
    if gain_inf >= 1.0 - opts["neutral_tol"]:
        return DelayMargin(0.0, math.nan, [], True, gain_inf, rhp0,
                           np.empty(0, dtype=CROSSING_DTYPE), np.zeros(0), 0.0, False)
    gain = num[0] / den[0] if num.size else 0.0
    data = LoopData(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)),
                    np.array([[d_inf]]), 0.0, np.roots(den), np.roots(num) if num.size > 1
                    else np.zeros(0, complex), float(gain), 1)
    freqs = _siso_frequencies(data)
    branches = [_branch(data, w) for w in freqs]
    return _assemble(branches, rhp0, gain_inf, opts["tau_max"], period=2 * math.pi)


def _options(**given) -> dict:
    opts = dict(DEFAULTS)
    opts.update({k: v for k, v in given.items() if v is not None})
    if opts["tau_max"] is not None:
        t = float(check_finite("tau_max", opts["tau_max"]))
        if t <= 0:
            raise InputError(f"tau_max: must be > 0, got {t}")
    return opts


def _closed_loop_matrix(data: LoopData) -> np.ndarray:
    """State matrix of the delay-free loop ``u = -y``: ``A - B (I + D)^-1 C``."""
    if data.A.size == 0:
        return data.A
    return data.A - data.B @ np.linalg.solve(np.eye(data.m) + data.D, data.C)


def _rhp_count(Acl: np.ndarray, tol: float, discrete: bool = False) -> int:
    if Acl.size == 0:
        return 0
    ev = np.linalg.eigvals(Acl)
    if discrete:
        return int(np.sum(np.abs(ev) > 1.0 + tol))
    return int(np.sum(ev.real > tol))


# --------------------------------------------------------------------------- intervals
def _assemble(branches, rhp0, gain_inf, tau_max, period):
    flat = [b for group in branches for b in group]
    freqs = np.array(sorted({b[0] for b in flat}))
    if tau_max is None:
        first = min((b[1] for b in flat), default=0.0)
        tau_max = max(20.0, 50.0 * first)
    parts = []
    for w, tau0, direction, mult in flat:
        if tau0 > tau_max:
            continue
        taus = tau0 + (period / w) * np.arange(int(math.floor((tau_max - tau0) * w / period)) + 1)
        block = np.empty(taus.size, dtype=CROSSING_DTYPE)
        block["omega"], block["tau"] = w, taus
        block["direction"], block["multiplicity"] = direction, mult
        parts.append(block)
    crossings = np.concatenate(parts) if parts else np.empty(0, dtype=CROSSING_DTYPE)
    crossings = crossings[np.argsort(crossings["tau"], kind="stable")]
    intervals = stability_intervals(crossings, rhp0, tau_max, unbounded=not flat)
    bad = [(b[1], b[0]) for b in flat if b[2] > 0]
    delay_independent = rhp0 == 0 and not bad
    if delay_independent:
        tau, omega, intervals = math.inf, math.nan, [(0.0, math.inf)]
    elif rhp0 == 0:
        # the first destabilizing crossing (n = 0 of its branch), even beyond tau_max
        tau, omega = (float(x) for x in min(bad))
        # the first interval is [0, tau) even when tau lies beyond tau_max
        intervals = [(0.0, tau)] + [iv for iv in intervals[1:] if iv[0] > tau]
    else:
        tau, omega = 0.0, math.nan
    return DelayMargin(float(tau), float(omega), intervals, False, gain_inf, rhp0,
                       crossings, freqs, float(tau_max), delay_independent)


def stability_intervals(crossings, rhp0: int, tau_max: float, unbounded: bool = False):
    """Delay intervals with no root in the right half-plane.

    Parameters
    ----------
    crossings : ndarray of CROSSING_DTYPE or list of Crossing
        Sorted by delay.
    rhp0 : int
        Unstable roots at zero delay.
    tau_max : float
        End of the scanned axis (s); a stable interval still open there ends at
        ``tau_max``, or at ``inf`` if ``unbounded``.
    unbounded : bool
        True when no crossing can ever occur (no crossing frequency).

    Returns
    -------
    list of (float, float)
    """
    if not isinstance(crossings, np.ndarray):
        crossings = np.array([(c.omega, c.tau, c.direction, c.multiplicity) for c in crossings],
                             dtype=CROSSING_DTYPE)
    taus = crossings["tau"]
    if taus.size == 0:
        return [(0.0, math.inf if unbounded else tau_max)] if rhp0 == 0 else []
    # crossings at the same delay (different frequencies) act together
    new = np.concatenate([[True], np.diff(taus) > 1e-12 * np.maximum(taus[1:], 1.0)])
    group = np.cumsum(new) - 1
    change = np.bincount(group, weights=crossings["direction"] * crossings["multiplicity"])
    at = taus[new]
    count = rhp0 + np.cumsum(change)           # roots in the RHP just after each event
    stable_after = count <= 0
    out = []
    start = 0.0 if rhp0 == 0 else None
    # only events where stability flips matter
    prev = rhp0 <= 0
    flips = np.flatnonzero(stable_after != np.concatenate([[prev], stable_after[:-1]]))
    for k in flips:
        if stable_after[k]:
            start = float(at[k])
        else:
            if start is not None and at[k] > start:
                out.append((start, float(at[k])))
            start = None
    if start is not None:
        out.append((start, math.inf if unbounded else float(tau_max)))
    return out
