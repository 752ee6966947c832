"""Numerics of the rational fit (:mod:`rths_design.sysid.fit`).

Frequencies are scaled so the band edge is 1; polynomials are highest power
first (the numpy.polyval convention).  The linearized start is
Sanathanan-Koerner; the refinement is variable projection over a stable
factorization of the denominator (see the algorithm in the fit module).
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

__all__ = ["delay_starts", "refine", "spread_den", "unscale"]

# Delays scanned by the linear start when delay="auto", as a fraction of the
# maximum delay; the nonlinear step refines from the best grid point.
_DELAY_GRID = 41
# At most about this many frequency points enter the delay scan.
_GRID_POINTS = 200
# Bound on the log-coefficients of the denominator factors (scaled frequency):
# poles between about 1e-8 and 1e8 times the band edge.
_LOG_RANGE = 36.0


def delay_starts(s, h, wt, m, n, w0, tau_max, n_starts, sk_iterations):
    """Start delays for the refinement: the best local minima of a delay scan.

    The linearized (Sanathanan-Koerner) fit's cost is evaluated on a grid of
    delays in ``[0, tau_max]``.

    Parameters
    ----------
    s : ndarray of complex
        Scaled Laplace variable ``j w / w0`` at the fit's points.
    h : ndarray of complex, shape (n_out, n_f)
        Measured responses.
    wt : ndarray, shape (n_out, n_f)
        Residual weights.
    m, n : int
        Numerator and denominator degrees.
    w0 : float
        Frequency scale, rad/s (the band edge).
    tau_max : float
        Largest delay, s.
    n_starts : int
        How many starts to return.
    sk_iterations : int
        Sanathanan-Koerner iterations of the fit (a third of them, at least
        3, are used per grid point).

    Returns
    -------
    list of float
        Delays, s, lowest cost first.
    """
    # The coarse delay scan only needs the shape of the cost: a
    # subsample of the points keeps it cheap for long FRFs.
    sub = slice(None, None, max(1, s.size // _GRID_POINTS))
    grid = np.linspace(0.0, tau_max, _DELAY_GRID)
    costs = np.array([_sk_cost(s[sub], h[:, sub], wt[:, sub], m, n, tau * w0, sk_iterations) for tau in grid])
    return [float(grid[i]) for i in _local_minima(costs)[:n_starts]]


def refine(s, h, wt, m, n, tau0, w0, free_tau, tau_max, den0, sk_iterations, max_nfev):
    """Nonlinear least-squares refinement from delay ``tau0`` and denominator ``den0``.

    Parameters
    ----------
    s, h, wt, m, n, w0 :
        As in :func:`delay_starts`.
    tau0 : float
        Start delay, s.
    free_tau : bool
        Whether the delay is refined too (else it stays ``tau0``).
    tau_max : float
        Upper bound of a free delay, s.
    den0 : ndarray or None
        Start denominator (scaled frequency); None for the linearized
        Sanathanan-Koerner start at ``tau0``.
    sk_iterations : int
        Sanathanan-Koerner iterations of the linearized start.
    max_nfev : int
        Evaluation budget (0 or None: no refinement, the start is returned).

    Returns
    -------
    (cost, den, nums, tau_n)
        Weighted squared error, denominator, numerators (one per output) and
        delay times ``w0``, all in scaled frequency.
    """
    if den0 is None:
        den0 = _sk(s, h * np.exp(s * tau0 * w0), wt, m, n, sk_iterations)
    params = _den_to_params(den0)
    x0 = np.append(params, tau0 * w0) if free_tau else params
    fixed_tau = tau0 * w0

    def split(x):
        return (x[:-1], x[-1]) if free_tau else (x, fixed_tau)

    cache = {}

    def evaluate(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            p, tau_n = split(x)
            cache[key] = _vp_residual_jac(s, h, wt, m, p, n, tau_n, free_tau)
        return cache[key]

    if max_nfev and max_nfev > 0 and x0.size:
        # Log-coefficients stay within +/- _LOG_RANGE of the band scale so a
        # pole drifting to 0 or infinity cannot overflow the evaluation.
        lb = np.full(x0.size, -_LOG_RANGE)
        ub = np.full(x0.size, _LOG_RANGE)
        if free_tau:
            lb[-1], ub[-1] = 0.0, tau_max * w0
        x0 = np.clip(x0, lb + 1e-12, ub - 1e-12)
        sol = optimize.least_squares(lambda x: evaluate(x)[0], x0, jac=lambda x: evaluate(x)[1],
                                     bounds=(lb, ub), method="trf", x_scale="jac",
                                     max_nfev=int(max_nfev), xtol=1e-12, ftol=1e-12, gtol=1e-10)
        x = sol.x
    else:
        x = x0
    p = x[:-1] if free_tau else x
    tau_n = x[-1] if free_tau else fixed_tau
    den = _params_to_den(p, n)
    res, nums = _vp_residual(s, h, wt, m, den, tau_n)
    return float(np.sum(np.abs(res) ** 2)), den, nums, tau_n


def _sk_cost(s, h, wt, m, n, tau_n, sk_iterations):
    den = _sk(s, h * np.exp(s * tau_n), wt, m, n, max(3, sk_iterations // 3))
    den = _stabilize(den)
    return float(np.sum(np.abs(_vp_residual(s, h, wt, m, den, tau_n)[0]) ** 2))


def _local_minima(costs):
    """Indices of the local minima of a sampled cost, lowest first (ends count)."""
    c = np.asarray(costs, float)
    c = np.where(np.isfinite(c), c, np.inf)
    left = np.concatenate([[np.inf], c[:-1]])
    right = np.concatenate([c[1:], [np.inf]])
    idx = np.flatnonzero((c <= left) & (c <= right) & np.isfinite(c))
    if not idx.size:
        idx = np.array([int(np.argmin(c))])
    return [int(i) for i in idx[np.argsort(c[idx], kind="stable")]]


def spread_den(s, n):
    """Denominator with ``n`` real poles log-spaced over the (scaled) band.

    Parameters
    ----------
    s : ndarray of complex
        Scaled Laplace variable at the fit's points.
    n : int
        Degree.

    Returns
    -------
    ndarray
        Coefficients, highest power first.
    """
    w = np.abs(s.imag)
    poles = np.geomspace(max(w.min(), 1e-3), max(w.max(), 1e-3), n)
    return np.atleast_1d(np.real(np.poly(-poles)))


def unscale(c, w0):
    """Coefficients of a polynomial in ``s / w0`` as coefficients in ``s``.

    Parameters
    ----------
    c : array_like
        Coefficients in scaled frequency, highest power first.
    w0 : float
        Frequency scale, rad/s.

    Returns
    -------
    ndarray
    """
    deg = len(c) - 1
    return np.asarray(c, float) / w0 ** np.arange(deg, -1, -1)


def _vander(s, deg):
    """Columns s^deg ... s^0."""
    return s[:, None] ** np.arange(deg, -1, -1)[None, :]


def _sk(s, h, wt, m, n, iterations):
    """Sanathanan-Koerner iterations; returns the denominator (monic in s^n
    after normalization, highest power first) with D(0) normalized to 1 while
    solving."""
    n_out = h.shape[0]
    vm = _vander(s, m)
    vn = _vander(s, n)[:, :-1]  # s^n .. s^1 (d_0 = 1)
    dprev = np.ones(s.size, complex)
    den = None
    for _ in range(max(1, iterations)):
        blocks, rhs = [], []
        for i in range(n_out):
            scale = wt[i] / np.abs(dprev)
            row_num = np.zeros((s.size, (m + 1) * n_out), complex)
            row_num[:, i * (m + 1):(i + 1) * (m + 1)] = vm * scale[:, None]
            row_den = -(h[i] * scale)[:, None] * vn
            blocks.append(np.hstack([row_num, row_den]))
            rhs.append(h[i] * scale)
        a = np.vstack(blocks)
        b = np.concatenate(rhs)
        a_r = np.vstack([a.real, a.imag])
        b_r = np.concatenate([b.real, b.imag])
        sol = _lstsq(a_r, b_r)
        den = np.append(sol[(m + 1) * n_out:], 1.0)
        dnew = np.polyval(den, s)
        if not np.all(np.isfinite(dnew)) or np.any(dnew == 0):
            break
        dprev = dnew
    return den


def _qr(a):
    """Thin QR of a tall matrix by Cholesky-QR2 (two Gram-Cholesky passes).

    Why not numpy.linalg.qr: on small tall matrices threaded LAPACK QR was
    measured 15x slower than these two BLAS-3 passes on the shared machine;
    the second pass restores orthogonality up to condition numbers of about
    1e7 (columns are scaled first).  Falls back to LAPACK when the Gram matrix
    is not numerically positive definite.
    """
    try:
        # Inverting the small triangular factor and multiplying keeps every
        # operation on the tall matrix a plain matrix product.
        r1 = np.linalg.cholesky(a.T @ a).T
        q = a @ np.linalg.inv(r1)
        r2 = np.linalg.cholesky(q.T @ q).T
        q = q @ np.linalg.inv(r2)
        return q, r2 @ r1
    except np.linalg.LinAlgError:
        return np.linalg.qr(a)


def _lstsq(a, b):
    """Least squares with column scaling through :func:`_qr` (SVD fallback
    when the scaled matrix is rank deficient)."""
    col = np.linalg.norm(a, axis=0)
    col[col == 0] = 1.0
    q, r = _qr(a / col)
    diag = np.abs(np.diag(r))
    if diag.size and diag.min() > 1e-10 * diag.max():
        return np.linalg.solve(r, q.T @ b) / col
    return np.linalg.lstsq(a / col, b, rcond=None)[0] / col


def _stabilize(den):
    """Reflect right-half-plane roots into the left half-plane (monic)."""
    roots = np.roots(den)
    roots = np.where(roots.real > 0, -roots.conj(), roots)
    roots = np.where(roots.real == 0, roots - 1e-3 * (np.abs(roots) + 1e-3), roots)
    return np.atleast_1d(np.real(np.poly(roots)))


def _den_to_params(den):
    """Log-parameters of the stable factorization of a denominator."""
    roots = np.roots(den)
    roots = np.where(roots.real >= 0, -np.abs(roots.real) - 1e-3 * (np.abs(roots) + 1e-3) + 1j * roots.imag,
                     roots)
    cplx = sorted([r for r in roots if r.imag > 0], key=lambda r: abs(r))
    reals = sorted([r.real for r in roots if r.imag == 0], key=abs)
    # Roots with |imag| tiny but nonzero come in conjugate pairs; keep those as complex.
    quads = [(-2.0 * r.real, abs(r) ** 2) for r in cplx]
    while len(reals) >= 2:
        c1, c2 = -reals.pop(0), -reals.pop(0)
        quads.append((c1 + c2, c1 * c2))
    params = []
    for a, b in quads:
        params += [np.log(max(a, 1e-9)), np.log(max(b, 1e-18))]
    if reals:
        params.append(np.log(max(-reals[0], 1e-9)))
    return np.array(params, float)


def _params_to_den(p, n):
    den = np.array([1.0])
    for j in range(n // 2):
        den = np.convolve(den, [1.0, np.exp(p[2 * j]), np.exp(p[2 * j + 1])])
    if n % 2:
        den = np.convolve(den, [1.0, np.exp(p[-1])])
    return den


def _vp_residual(s, h, wt, m, den, tau_n):
    """Weighted residuals with numerators solved by linear least squares.

    Returns the stacked real residual vector and the list of numerators.
    """
    basis = _vander(s, m) * (np.exp(-s * tau_n) / np.polyval(den, s))[:, None]
    res, nums = [], []
    for i in range(h.shape[0]):
        a = basis * wt[i][:, None]
        b = h[i] * wt[i]
        a_r = np.vstack([a.real, a.imag])
        b_r = np.concatenate([b.real, b.imag])
        c = _lstsq(a_r, b_r)
        nums.append(c)
        r = a_r @ c - b_r
        res.append(r)
    return np.concatenate(res), nums


def _factor_gradients(s, p, n):
    """``(dD/dtheta_k) / D`` at ``s`` for each log-parameter of the factorization."""
    grads = []
    for j in range(n // 2):
        a, b = np.exp(p[2 * j]), np.exp(p[2 * j + 1])
        q = s * s + a * s + b
        grads += [a * s / q, b / q]
    if n % 2:
        c = np.exp(p[-1])
        grads.append(c / (s + c))
    return grads


def _vp_residual_jac(s, h, wt, m, p, n, tau_n, free_tau):
    """Variable-projection residual and its Jacobian (Kaufman's approximation:
    the derivative at fixed numerators, projected off the numerator basis)."""
    den = _params_to_den(p, n)
    basis = _vander(s, m) * (np.exp(-s * tau_n) / np.polyval(den, s))[:, None]
    grads = _factor_gradients(s, p, n)
    if free_tau:
        grads.append(s)
    res, jac = [], []
    for i in range(h.shape[0]):
        a = basis * wt[i][:, None]
        a_r = np.vstack([a.real, a.imag])
        b = h[i] * wt[i]
        b_r = np.concatenate([b.real, b.imag])
        col = np.linalg.norm(a_r, axis=0)
        col[col == 0] = 1.0
        q, rr = _qr(a_r / col)
        diag = np.abs(np.diag(rr))
        if diag.size and diag.min() > 1e-10 * diag.max():
            c = np.linalg.solve(rr, q.T @ b_r) / col
        else:
            c = np.linalg.lstsq(rr, q.T @ b_r, rcond=None)[0] / col
        wmodel = a @ c
        res.append(np.concatenate([wmodel.real, wmodel.imag]) - b_r)
        d = np.stack([-wmodel * g for g in grads], axis=1)
        d_r = np.vstack([d.real, d.imag])
        jac.append(d_r - q @ (q.T @ d_r))
    return np.concatenate(res), np.vstack(jac)
