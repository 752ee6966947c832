"""Crossing frequencies and first crossing delays of a loop closed through one delay.

Where a root of ``det(I + L(s) e^{-s tau}) = 0`` can cross the imaginary axis:
the frequencies ``w > 0`` (rad/s) at which an eigenvalue ``lam`` of ``L(j w)``
has modulus 1, found without a frequency grid (except for MIMO loops with
feedthrough), and at each of them the first crossing delay
``tau_0 = (arg(-lam) mod 2 pi) / w`` (s) and the direction (+1 where ``|lam|``
falls through 1: destabilizing).  :mod:`rths_design.stability.margin` turns
them into margins and intervals; the methods are described in
docs/stability.md, "Exact delay margin".
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from rths_design.stability._lti import LoopData, loop_data

__all__ = ["crossing_frequencies", "DEFAULTS"]


#: Defaults of the margin functions (the first three overridable by keyword).
#: ``tau_max`` bounds the delay axis that is scanned for stability switches
#: (s); ``None`` means ``max(20 s, 50 * first crossing delay)``.
#: ``neutral_tol`` is the band around ``|L(j inf)| = 1`` treated as exactly 1
#: (not strongly stable); ``rhp_tol`` the real part (1/s) above which a
#: delay-free closed-loop pole counts as unstable; ``newton_tol`` the relative
#: step at which the Newton polish of a crossing frequency stops.
DEFAULTS = {"tau_max": None, "neutral_tol": 1e-9, "rhp_tol": 1e-9, "newton_tol": 1e-13}


def _trim(c: np.ndarray) -> np.ndarray:
    """Drop leading zero coefficients (np.trim_zeros is slow for short arrays)."""
    nz = np.flatnonzero(c)
    return c[nz[0]:] if nz.size else c[:0]


def crossing_frequencies(L) -> np.ndarray:
    """Frequencies ``w > 0`` (rad/s) where an eigenvalue of ``L(j w)`` has modulus 1.

    Parameters
    ----------
    L : control.LTI or LoopData
        Continuous-time square open loop.

    Returns
    -------
    ndarray
        Sorted distinct crossing frequencies (rad/s).
    """
    data = L if isinstance(L, LoopData) else loop_data(L)
    if data.m == 1:
        return _siso_frequencies(data)
    return _mimo_frequencies(data)


def _siso_frequencies(data: LoopData) -> np.ndarray:
    """Crossings ``|L(j w)| = 1``: candidates from two exact formulations, kept
    only once Newton on the state-space ``L(j w)`` confirms them.

    The factored form's zeros are ill-conditioned when the realization is not
    minimal (a compensator cancelling the plant's poles), so the polynomial
    ``|D|^2 - |N|^2`` alone can misplace or miss crossings; the imaginary-axis
    eigenvalues of the Hamiltonian of ``(A, B, C, D)`` at level 1 (Boyd and
    Balakrishnan 1990) do not depend on the zeros.  Every candidate is polished
    and checked on the realization itself.
    """
    if data.gain == 0.0 and data.A.size == 0:
        return np.zeros(0)
    cands = list(_hamiltonian_candidates(data))
    # the polynomial's roots only add what the Hamiltonian did not find
    cands += [w for w in _polynomial_candidates(data)
              if not any(abs(w - c) <= 1e-6 * max(w, 1e-300) for c in cands)]
    out = []
    for w in cands:
        w = _newton_siso(data, w)
        if w is not None and w > 0:
            out.append(w)
    return _dedupe(out)


def _polynomial_candidates(data: LoopData):
    """Positive real roots ``w`` of ``|D(j w)|^2 - |N(j w)|^2`` from the factored form."""
    if data.gain == 0.0:
        return []
    p, z, k = data.poles, data.zeros, data.gain
    # Scaling x = w^2 by a typical squared pole/zero size keeps the product
    # coefficients of moderate size (poles spread over decades otherwise).
    mags = np.abs(np.concatenate([p, z]))
    mags = mags[mags > 0]
    x0 = float(np.exp(np.mean(np.log(mags))) ** 2) if mags.size else 1.0
    poly_d = np.real(np.poly(-(p ** 2) / x0)) if p.size else np.ones(1)
    poly_n = (k ** 2) * x0 ** (z.size - p.size) * (np.real(np.poly(-(z ** 2) / x0))
                                                   if z.size else np.ones(1))
    n = max(poly_d.size, poly_n.size)
    F = np.zeros(n)
    F[n - poly_d.size:] += poly_d
    F[n - poly_n.size:] -= poly_n
    F = _trim(F)
    if F.size <= 1:
        return []
    roots = np.roots(F) * x0
    return [math.sqrt(r.real) for r in roots if r.real > 0 and abs(r.imag) <= 1e-6 * abs(r)]


def _hamiltonian_candidates(data: LoopData):
    """``w > 0`` where ``j w`` is an eigenvalue of the level-1 Hamiltonian of the realization."""
    A, B, C, D = data.A, data.B, data.C, data.D
    if A.size == 0:
        return []
    r = 1.0 - float(D[0, 0]) ** 2
    if abs(r) < 1e-12:  # |L(j inf)| = 1: the neutral case, decided before crossings matter
        return []
    H = np.block([[A + (B @ D @ C) / r, -(B @ B.T) / r],
                  [(C.T @ C) / r, -A.T - (C.T @ D @ B.T) / r]])
    ev = np.linalg.eigvals(H)
    scale = max(1.0, float(np.max(np.abs(ev))) if ev.size else 1.0)
    return [float(e.imag) for e in ev if e.imag > 0 and abs(e.real) <= 1e-6 * scale]


def _siso_response(data: LoopData, w: float):
    """``L(j w)`` and ``dL/dw`` from the state-space realization (exact for any realization)."""
    d = float(data.D[0, 0])
    if data.A.size == 0:
        if data.poles.size == 0:
            return complex(d), 0j
        # polynomial loops (delay_margin_tf) carry only their factored form
        s = 1j * w
        L = data.gain * np.prod(s - data.zeros) / np.prod(s - data.poles)
        dlog = np.sum(1.0 / (s - data.zeros)) - np.sum(1.0 / (s - data.poles))
        return complex(L), complex(1j * L * dlog)
    M = 1j * w * np.eye(data.A.shape[0]) - data.A
    x = np.linalg.solve(M, data.B[:, 0])
    y = np.linalg.solve(M, x)
    c = data.C[0]
    # dL/ds = -C (sI - A)^-2 B, and d/dw = j d/ds
    return complex(c @ x) + d, complex(-1j * (c @ y))


def _siso_log_gain(data: LoopData, w: float):
    """``log|L(j w)|`` and its derivative in ``w``, from the realization."""
    L, dL = _siso_response(data, w)
    if L == 0:
        return -math.inf, 0.0
    return math.log(abs(L)), (dL / L).real


def _newton_siso(data: LoopData, w: float, iters: int = 40):
    for _ in range(iters):
        h, dh = _siso_log_gain(data, w)
        if abs(h) < 1e-13:
            return w
        if dh == 0.0 or not np.isfinite(dh) or not np.isfinite(h):
            break
        step = h / dh
        # log-space step keeps w positive when a root sits near 0
        w_new = w * math.exp(-step / w) if abs(step) > 0.5 * w else w - step
        if abs(w_new - w) <= DEFAULTS["newton_tol"] * max(w, 1e-300):
            w = w_new
            break
        w = w_new
    h, _ = _siso_log_gain(data, w)
    return w if abs(h) < 1e-8 else None


def _dedupe(ws, rel=1e-9) -> np.ndarray:
    ws = np.sort(np.asarray(ws, float))
    keep = []
    for w in ws:
        if not keep or w - keep[-1] > rel * max(w, 1.0):
            keep.append(w)
    return np.asarray(keep)


def _lam_at(data: LoopData, w: float):
    """Eigenvalues of ``L(j w)`` with right/left eigenvectors and ``dL/dw``."""
    s = 1j * w
    n = data.A.shape[0]
    if n:
        R = np.linalg.solve(s * np.eye(n) - data.A, data.B)
        Lw = data.C @ R + data.D
        # dL/dw = j dL/ds,  dL/ds = -C (sI - A)^-2 B
        dL = -1j * data.C @ np.linalg.solve(s * np.eye(n) - data.A, R)
    else:
        Lw = data.D.astype(complex)
        dL = np.zeros_like(Lw)
    lam, vl, vr = sla.eig(Lw, left=True, right=True)
    return lam, vl, vr, dL


def _dlogabs(lam, vl, vr, dL, i):
    """``d log|lam_i(j w)| / dw`` from first-order eigenvalue perturbation."""
    dlam = (vl[:, i].conj() @ dL @ vr[:, i]) / (vl[:, i].conj() @ vr[:, i])
    return float(np.real(dlam / lam[i]))


def _mimo_frequencies(data: LoopData) -> np.ndarray:
    if np.allclose(data.D, 0):
        cands = []
        for z in _unit_circle_z(data):
            for s in _cl_matrix_for_z(data, z):
                if abs(s.real) <= 1e-6 * max(1.0, abs(s)) and s.imag > 1e-12:
                    cands.append(s.imag)
    else:
        cands = _unit_circle_sweep(data)
    ws = [w for w in (_newton_mimo(data, c) for c in cands) if w is not None]
    return _dedupe(ws)


def _unit_circle_sweep(data: LoopData, points: int = 1440) -> list:
    """Crossing candidates of a MIMO loop with feedthrough (``D != 0``).

    The Kronecker pencil of :func:`_unit_circle_z` is singular for descriptor
    systems, so ``z = exp(j theta)`` is swept over the unit circle instead: the
    number of eigenvalues of ``A - z B (I + z D)^-1 C`` in the right half-plane
    changes exactly where one of them crosses the imaginary axis, and each such
    change is located by bisection in ``theta``, then polished on ``|lam| = 1``.
    A tangency (touching without crossing) between two sweep points is missed.
    """
    def count(theta):
        ev = _cl_matrix_for_z(data, np.exp(1j * theta))
        return -1 if ev is None else int(np.sum(ev.real > 0))

    thetas = np.linspace(0.0, 2 * math.pi, points + 1)
    counts = [count(t) for t in thetas]
    out = []
    for i in range(points):
        if counts[i] == counts[i + 1] or min(counts[i], counts[i + 1]) < 0:
            continue
        a, b, ca = thetas[i], thetas[i + 1], counts[i]
        for _ in range(50):
            mid = 0.5 * (a + b)
            if count(mid) == ca:
                a = mid
            else:
                b = mid
        ev = _cl_matrix_for_z(data, np.exp(0.5j * (a + b)))
        s = ev[np.argmin(np.abs(ev.real))]
        if abs(s.imag) > 1e-12:
            out.append(abs(s.imag))
    return out


def _cl_matrix_for_z(data: LoopData, z: complex):
    """Eigenvalues ``s`` of ``det(I + z L(s)) = 0`` (closed loop with gain ``z``)."""
    m = data.m
    M = np.eye(m) + z * data.D
    if abs(np.linalg.det(M)) < 1e-12:
        return None
    if data.A.size == 0:
        return np.zeros(0, complex)
    Az = data.A - z * data.B @ np.linalg.solve(M, data.C)
    return np.linalg.eigvals(Az)


def _unit_circle_z(data: LoopData) -> np.ndarray:
    """Unit-modulus ``z`` for which ``det(I + z L(s)) = 0`` has an imaginary root.

    Descriptor form of the loop, state ``xi = (x, u)``:
    ``E xi' = M0 xi + z M1 xi`` with ``E = diag(I, 0)``,
    ``M0 = [[A, B], [0, -I]]``, ``M1 = [[0, 0], [-C, -D]]``.  An imaginary
    root ``s`` and its conjugate give ``(M0 + z M1) v = s E v`` and
    ``(M0 + M1 / z) u = -s E u``, hence the quadratic eigenproblem
    ``[z^2 (M1 (x) E) + z (M0 (x) E + E (x) M0) + E (x) M1] (v (x) u) = 0``.
    """
    n, m = data.A.shape[0], data.m
    if np.allclose(data.D, 0):
        E = np.eye(n)
        M0 = data.A
        M1 = -data.B @ data.C
    else:
        N = n + m
        E = np.zeros((N, N)); E[:n, :n] = np.eye(n)
        M0 = np.zeros((N, N)); M0[:n, :n] = data.A; M0[:n, n:] = data.B; M0[n:, n:] = -np.eye(m)
        M1 = np.zeros((N, N)); M1[n:, :n] = -data.C; M1[n:, n:] = -data.D
    K2 = np.kron(M1, E)
    K1 = np.kron(M0, E) + np.kron(E, M0)
    K0 = np.kron(E, M1)
    q = K0.shape[0]
    I = np.eye(q)
    Z = np.zeros((q, q))
    AA = np.block([[Z, I], [-K0, -K1]])
    BB = np.block([[I, Z], [Z, K2]])
    ev = sla.eigvals(AA, BB)
    ev = ev[np.isfinite(ev)]
    return ev[np.abs(np.abs(ev) - 1.0) < 1e-6]


def _newton_mimo(data: LoopData, w: float, iters: int = 40):
    for _ in range(iters):
        lam, vl, vr, dL = _lam_at(data, w)
        i = int(np.argmin(np.abs(np.log(np.abs(lam) + 1e-300))))
        h = math.log(abs(lam[i]))
        dh = _dlogabs(lam, vl, vr, dL, i)
        if dh == 0.0:
            break
        w_new = w - h / dh
        if w_new <= 0:
            w_new = 0.5 * w
        if abs(w_new - w) <= 1e-14 * w:
            w = w_new
            break
        w = w_new
    lam, *_ = _lam_at(data, w)
    ok = np.min(np.abs(np.abs(lam) - 1.0)) < 1e-8
    return w if ok else None


def _branch(data: LoopData, w: float):
    """Phase delay ``tau_0`` (s), direction and ``w`` of every unit eigenvalue at ``w``."""
    if data.m == 1:
        L, dL = _siso_response(data, w)
        tau0 = (math.pi + np.angle(L)) % (2 * math.pi) / w   # arg(-L) = arg(L) + pi
        slope = (dL / L).real   # d log|L| / dw
        direction = -int(np.sign(slope)) if abs(slope) > 1e-12 / w else 0
        return [(w, tau0, direction, 2)]
    lam, vl, vr, dL = _lam_at(data, w)
    out = []
    for i in np.flatnonzero(np.abs(np.abs(lam) - 1.0) < 1e-7):
        tau0 = (np.angle(-lam[i]) % (2 * math.pi)) / w
        slope = _dlogabs(lam, vl, vr, dL, i)
        direction = -int(np.sign(slope)) if abs(slope) > 1e-12 / w else 0
        out.append((w, tau0, direction, 2))
    return out
