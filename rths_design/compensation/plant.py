"""The plant as the designs need it: checks of ``G(s) exp(-s tau)`` and of the band, factored-form helpers.

The plant itself is :class:`rths_design.sysid.plant.DelayedPlant` (what a fit
produces and a fit file holds); :func:`as_plant` checks one for a design
(stable, proper, invertible zeros, a delay >= 0).  Conventions: zeros and
poles in rad/s; ``k`` is the ratio of leading coefficients,
``G(s) = k prod(s - z) / prod(s - p)``; frequencies given by users are in
Hz.  Working in factored form keeps high-order products well conditioned (no
polynomial expansion).
"""

from __future__ import annotations

import control as ct
import numpy as np

from rths_design.errors import InputError
from rths_design.sysid._checks import check_band as _check_band
from rths_design.sysid.plant import DelayedPlant, real_poly_roots, zpk_eval, zpk_of_tf

__all__ = ["as_plant", "check_band", "tf_of_zpk", "cascade_realization", "ss_zpk"]

#: A zero or pole with ``|Re| <= AXIS_TOL * max(1, |p|)`` counts as on the imaginary axis.
AXIS_TOL = 1e-9


def tf_of_zpk(z, p, k):
    """A control.TransferFunction from zeros, poles (rad/s) and gain (real-coefficient result).

    Parameters
    ----------
    z, p : array_like of complex
        Zeros and poles, rad/s, closed under conjugation (only the real parts
        of the expanded polynomials are kept).
    k : float
        Leading-coefficient gain.

    Returns
    -------
    control.TransferFunction
        ``k prod(s - z) / prod(s - p)`` with expanded real polynomials.
    """
    return ct.tf(np.real(np.poly(z)) * k if len(z) else np.array([k]), np.real(np.poly(p)))


def as_plant(G, tau, name="G"):
    """Check a fitted model for a design and return it as a :class:`~rths_design.sysid.plant.DelayedPlant`.

    Parameters
    ----------
    G : control.TransferFunction
        Fitted rational part (continuous, SISO, proper, stable, ``G(0) != 0``;
        anything ``control.tf`` converts is accepted).
    tau : float
        Pure delay, s (finite, >= 0).
    name : str
        Name used in error messages.

    Returns
    -------
    DelayedPlant
        ``G`` (as a transfer function) and ``tau``; its ``zpk`` are the roots
        the designs invert and place, conjugate pairs exact.

    Raises
    ------
    InputError
        Unstable or marginal poles, an improper model, a zero at s = 0 or on
        the imaginary axis (not invertible), a negative or non-finite delay.
    """
    try:
        tau = float(tau)
    except (TypeError, ValueError) as exc:
        raise InputError(f"tau must be a delay in s, got {tau!r}") from exc
    if not np.isfinite(tau) or tau < 0.0:
        raise InputError(f"tau must be a finite delay >= 0 s, got {tau!r}")
    z, p, k = zpk_of_tf(G, name)
    if z.size > p.size:
        raise InputError(f"{name} is improper ({z.size} zeros > {p.size} poles): a fit must be proper")
    bad = p[p.real >= -AXIS_TOL * np.maximum(1.0, np.abs(p))]
    if bad.size:
        listed = ", ".join(f"{b:.4g}" for b in bad)
        raise InputError(f"{name} has unstable or marginal pole(s) {listed} rad/s (Re >= 0): refit with a stable model")
    on_axis = z[np.abs(z.real) <= AXIS_TOL * np.maximum(1.0, np.abs(z))]
    if on_axis.size:
        listed = ", ".join(f"{b:.4g}" for b in on_axis)
        raise InputError(f"{name} has zero(s) {listed} rad/s on the imaginary axis: they cannot be inverted")
    return DelayedPlant(G if isinstance(G, ct.TransferFunction) else ct.tf(G), tau)


def check_band(band, fs=None):
    """Check a compensation band ``(lo, hi)`` in Hz: ``0 <= lo < hi < fs/2``; return floats.

    The design side's one band check (:func:`rths_design.sysid._checks.check_band`)
    with ``hi`` below the Nyquist frequency.

    Parameters
    ----------
    band : (float, float)
        Band edges ``(lo, hi)``, Hz, finite, ``0 <= lo < hi``.
    fs : float, optional
        Loop sample rate, Hz (> 0); when given, ``hi`` must be below the
        Nyquist frequency ``fs / 2``.

    Returns
    -------
    lo, hi : float
        The band edges, Hz.

    Raises
    ------
    InputError
        When the band or ``fs`` breaks one of the conditions above.
    """
    return _check_band(band, fs, below_nyquist=True)


def cascade_realization(poles):
    """Real state-space ``(A, B)`` whose states span every strictly proper ``N/D``, ``D`` with these poles.

    A cascade of unit-DC sections (real pole ``-a``: ``x' = -a x + a v``;
    pair of radius ``wn`` and damping ``zeta``: ``x1' = wn x2``,
    ``x2' = -wn x1 - 2 zeta wn x2 + wn v``), each driven by the first state of
    the previous one; the first by the input.  Unit-DC sections keep the basis
    well scaled, and the chain is controllable, so ``c (sI - A)^-1 B + d``
    reaches every biproper transfer function with these poles.

    Parameters
    ----------
    poles : array_like of complex
        Poles, rad/s, closed under conjugation (see :func:`real_poly_roots`);
        a real pole ``-a`` needs ``a != 0`` for a unit-DC section.

    Returns
    -------
    A : numpy.ndarray, shape (n, n)
        Real state matrix, eigenvalues ``poles`` (``n = len(poles)``), 1/s.
    B : numpy.ndarray, shape (n, 1)
        Real input matrix.
    """
    poles = real_poly_roots(poles)
    blocks = []
    for p in poles:
        if p.imag == 0.0:
            blocks.append(("real", -p.real))
        elif p.imag > 0.0:
            wn = abs(p)
            blocks.append(("pair", wn, -p.real / wn))
    n = poles.size
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    i, prev = 0, None
    for blk in blocks:
        if blk[0] == "real":
            a = blk[1]
            A[i, i] = -a
            if prev is None:
                B[i, 0] = a
            else:
                A[i, prev] = a
            prev, i = i, i + 1
        else:
            wn, zeta = blk[1], blk[2]
            A[i, i + 1] = wn
            A[i + 1, i] = -wn
            A[i + 1, i + 1] = -2.0 * zeta * wn
            if prev is None:
                B[i + 1, 0] = wn
            else:
                A[i + 1, prev] = wn
            prev, i = i, i + 2
    return A, B


def ss_zpk(A, B, C, D, s_ref):
    """Zeros, poles and leading gain of the SISO system ``(A, B, C, D)`` (continuous or discrete).

    Zeros are the finite generalized eigenvalues of the Rosenbrock pencil;
    the gain is fixed by matching the response at the point ``s_ref``
    (away from poles and zeros), which avoids polynomial expansion.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix (1/s for a continuous system; ``n`` may be 0).
    B : array_like, shape (n, 1)
        Input matrix.
    C : array_like, shape (1, n)
        Output matrix.
    D : array_like, shape (1, 1)
        Feed-through.
    s_ref : complex
        Point where the gain is matched: in the s-plane (rad/s) for a
        continuous system, in the z-plane for a discrete one; it must not be
        a pole or a zero.

    Returns
    -------
    zeros, poles : numpy.ndarray of complex
        Finite zeros (generalized eigenvalues of the pencil below
        ``1e8 max(1, max |pole|)`` in modulus) and poles (eigenvalues of
        ``A``), conjugate pairs made exact.
    k : float
        Leading gain, ``H(s) = k prod(s - zeros) / prod(s - poles)``.
    """
    from scipy import linalg

    A = np.atleast_2d(A)
    n = A.shape[0]
    C = np.atleast_2d(C)
    B = np.atleast_2d(B).reshape(n, 1)
    D = np.atleast_2d(D)
    poles = np.linalg.eigvals(A) if n else np.zeros(0, complex)
    M = np.block([[A, B], [C, D]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = linalg.eigvals(M, N)
    scale = max(1.0, np.max(np.abs(poles)) if n else 1.0)
    zeros = lam[np.isfinite(lam) & (np.abs(lam) < 1e8 * scale)]
    zeros = real_poly_roots(zeros) if zeros.size else zeros
    h = (C @ np.linalg.solve(s_ref * np.eye(n) - A, B) + D)[0, 0] if n else D[0, 0]
    shape = zpk_eval(zeros, poles, 1.0, s_ref)
    return zeros, real_poly_roots(poles), float(np.real(h / shape))
