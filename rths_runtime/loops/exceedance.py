"""The chance that a slow Gaussian wander pushes a known trajectory past a limit (Rice, moving barrier).

The preflight's cart stroke is a deterministic part ``P(t)`` (the loop's
computation on the reference response) plus the accelerometer noise's
wander ``n(t)``, a stationary Gaussian process of rms ``sigma`` and rms
rate ``sigma_dot``.  Adding the wander's own extreme over the whole run to
``max |P|`` supposes that the extreme meets the motion's peak; the wander
is slow (a few seconds of correlation) and the motion's largest peaks last
a fraction of the run, so the honest statement is the expected number of
crossings of the moving barriers ``L - P(t)`` (upward) and ``L + P(t)``
(downward), Rice's formula for a barrier ``b(t)``::

    E[N] = int sigma_dot psi(b'(t) / sigma_dot) phi(b(t) / sigma) / sigma dt,
    psi(x) = phi(x) - x Q(x)

(``phi`` the standard normal density, ``Q`` its tail), which bounds the
probability that ``|P + n|`` reaches ``L``.  For ``P = 0`` it is the
stationary count ``2 T nu0 exp(-L^2 / 2 sigma^2)`` of
:func:`run_peak_factor`.  Standard library only.
"""

from __future__ import annotations

import math

__all__ = ["expected_crossings", "level_with_probability", "run_peak_factor"]

_SQRT2PI = math.sqrt(2.0 * math.pi)
_SQRT2 = math.sqrt(2.0)


def _psi(x):
    """``phi(x) - x Q(x)``: the mean of ``(z - x)+`` for a standard normal ``z``."""
    return math.exp(-0.5 * x * x) / _SQRT2PI - x * 0.5 * math.erfc(x / math.sqrt(2.0))


def expected_crossings(path, dt, level, sigma, sigma_dot, stop=math.inf):
    """Expected crossings of ``+/- level`` by ``path + n`` (``n`` Gaussian, stationary).

    Parameters
    ----------
    path : sequence of float
        The deterministic part ``P(t)``, one value per ``dt``.
    dt : float
        s between values.
    level : float
        The limit ``L`` (> 0), same unit as ``path``.
    sigma, sigma_dot : float
        rms of the wander and of its rate (per s).
    stop : float
        Return as soon as the partial count exceeds it (the count only grows: a verdict ``E[N] > stop``
        needs no more terms); by default the whole count.

    Returns
    -------
    float
        ``E[N]`` over both barriers (an upper bound on the probability of
        reaching ``L``); ``inf`` where ``|P|`` itself reaches it; a partial
        count above ``stop`` when it stops early.
    """
    if sigma <= 0.0:
        return math.inf if max((abs(p) for p in path), default=0.0) >= level else 0.0
    exp, erfc = math.exp, math.erfc
    total = 0.0
    prev = None
    far = 9.0 * sigma  # beyond 9 sigma: below 1e-17 of the density, nothing the sum can notice
    norm = _SQRT2PI * sigma
    for p in path:
        if abs(p) >= level:
            return math.inf
        if prev is not None:
            # _psi inlined, the same operations in the same order: each term is the same float
            rate = (p - prev) / dt
            b = level - p
            if b <= far:
                x = -rate / sigma_dot
                total += (sigma_dot * (exp(-0.5 * x * x) / _SQRT2PI - x * 0.5 * erfc(x / _SQRT2))
                          * exp(-0.5 * (b / sigma) ** 2) / norm)
            b = level + p
            if b <= far:
                x = rate / sigma_dot
                total += (sigma_dot * (exp(-0.5 * x * x) / _SQRT2PI - x * 0.5 * erfc(x / _SQRT2))
                          * exp(-0.5 * (b / sigma) ** 2) / norm)
            if total * dt > stop:
                return total * dt
        prev = p
    return total * dt


def _rate_weights(path, dt, sigma_dot):
    """``(p, w_up, w_down)`` of each value after the first: the factors of :func:`expected_crossings`'s
    terms that do not depend on the level (``sigma_dot psi(-/+ rate / sigma_dot)``)."""
    out = []
    prev = None
    for p in path:
        if prev is not None:
            rate = (p - prev) / dt
            out.append((p, sigma_dot * _psi(-rate / sigma_dot), sigma_dot * _psi(rate / sigma_dot)))
        prev = p
    return out


def _crossings_at(weights, peak, dt, level, sigma, stop):
    """:func:`expected_crossings` from :func:`_rate_weights` (the same terms, summed in the same order)."""
    if peak >= level:
        return math.inf
    exp = math.exp
    total = 0.0
    far = 9.0 * sigma
    norm = _SQRT2PI * sigma
    for p, w_up, w_down in weights:
        b = level - p
        if b <= far:
            total += w_up * exp(-0.5 * (b / sigma) ** 2) / norm
        b = level + p
        if b <= far:
            total += w_down * exp(-0.5 * (b / sigma) ** 2) / norm
        if total * dt > stop:
            return total * dt
    return total * dt


def level_with_probability(path, dt, sigma, sigma_dot, probability, tol=1e-4):
    """The smallest ``L`` that ``|path + n|`` reaches with at most ``probability`` (bisection on ``L``).

    Parameters
    ----------
    path, dt, sigma, sigma_dot : sequence of float, float, float, float
        As for :func:`expected_crossings`.
    probability : float
        Allowed expected number of crossings.
    tol : float
        Relative tolerance on ``L``.

    Returns
    -------
    float
    """
    lo = max((abs(p) for p in path), default=0.0)
    if sigma <= 0.0 and lo <= 0.0:  # no wander, no path: nothing is reached (the bisection would not end)
        return 0.0
    hi = lo + 12.0 * sigma + 1e-12
    if sigma > 0.0:  # the rates' factors once: each bisection step only moves the barriers
        weights = _rate_weights(path, dt, sigma_dot)

        def above(level):
            return _crossings_at(weights, lo, dt, level, sigma, probability) > probability
    else:
        def above(level):
            return expected_crossings(path, dt, level, sigma, sigma_dot) > probability
    while above(hi):
        hi = lo + 2.0 * (hi - lo)
    while hi - lo > tol * hi:
        mid = 0.5 * (lo + hi)
        if above(mid):
            lo = mid
        else:
            hi = mid
    return hi


def run_peak_factor(h, fs, duration, confidence):
    """Standard deviations a stationary Gaussian wander reaches over a run with the stated confidence.

    Rice's formula: a process of rms ``sigma`` and rms rate ``sigma'`` crosses ``+/- u`` about ``2 T nu0
    exp(-u^2 / 2 sigma^2)`` times in ``T`` s, ``nu0 = sigma' / (2 pi sigma)``; the level crossed with the
    probability of ``confidence`` standard deviations of one Gaussian sample (0.27 % for 3) is returned, and
    never less than ``confidence`` itself.

    Parameters
    ----------
    h : sequence of float
        Impulse response of the wander to the white noise (per sample).
    fs : float
        Hz.
    duration : float
        s of the run.
    confidence : float
        Standard deviations of the per-sample statement (:data:`CONFIDENCE`).

    Returns
    -------
    float
    """
    s0 = sum(v * v for v in h)
    s1 = sum((h[k] - h[k - 1]) ** 2 for k in range(1, len(h))) * fs * fs
    if s0 <= 0.0:
        return confidence
    nu0 = math.sqrt(s1 / s0) / (2.0 * math.pi)
    p = math.erfc(confidence / math.sqrt(2.0))
    crossings = 2.0 * nu0 * duration / p
    return max(confidence, math.sqrt(2.0 * math.log(crossings)) if crossings > 1.0 else confidence)
