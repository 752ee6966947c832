"""Convex optimal compensators (cvxpy): fixed poles, free numerator.

With the poles fixed, ``C(s) = c (sI - A)^-1 B + d`` (``A, B`` a fixed real
realization of the poles, :func:`~rths_design.compensation.plant.cascade_realization`) is linear in
``x = (c, d)``, and so is the compensated response ``C(jw) P(jw)``.  The design
problem is then a second-order cone program:

    minimise   max_i  W_i |C(jw_i) P(jw_i) - exp(-jw_i t_d)|      (objective="worst")
            or sum_i  W_i^2 |C(jw_i) P(jw_i) - exp(-jw_i t_d)|^2  (objective="weighted")
    subject to |C(jw_j)| <= g   for f_j >= hf_start (a grid up to 1000x the largest pole, and |d| <= g at infinity)
               C(0) G(0) = 1    (DC gain, when dc_gain=True)

``P`` is the model ``G(jw) exp(-jw tau)`` or, when given, a measured FRF (then
the design is on the data).  The poles come from the analytic inverse
(``poles="inverse"``: the same poles, so the analytic numerator is a feasible
point and the optimum can only be as good or better on the same grid), or a
Laguerre (repeated real) or Kautz (repeated pair) basis, or any stable set.

The discrete variant :func:`design_convex_discrete` fixes a discrete
denominator ``A(z)`` (the matched image of continuous poles, or 1 for an FIR)
and optimises ``b`` in ``C(z) = sum_k b_k z^-k / A(z)`` the same way, with the
gain bound up to Nyquist.
"""

from __future__ import annotations

import math
import warnings

import cvxpy as cp
import numpy as np
from scipy import signal

from rths_design.compensation.plant import as_plant, cascade_realization, check_band, ss_zpk
from rths_design.compensation.discretize import DiscreteCompensator
from rths_design.compensation.inverse import DEFAULT_MAX_HF_GAIN_DB, design_inverse
from rths_design.compensation.verify import Compensator, band_grid, hf_gain, hf_grid, residuals
from rths_design.errors import InputError
from rths_design.sysid.plant import real_poly_roots

__all__ = ["design_convex", "design_convex_discrete", "laguerre_poles", "kautz_poles"]

OBJECTIVES = ("worst", "weighted")
#: Iterations that tighten the grid bound when the dense check finds a peak between grid points.
_TIGHTEN = 4


def laguerre_poles(a_hz, n):
    """``n`` repeated real poles at ``-2 pi a_hz`` rad/s (a Laguerre basis).

    Parameters
    ----------
    a_hz : float
        Corner frequency of the repeated pole, Hz (> 0); the pole is
        ``-2 pi a_hz`` rad/s.
    n : int
        Number of repeated poles (>= 1).

    Returns
    -------
    numpy.ndarray of complex, shape (n,)
        The poles, rad/s (real, negative).
    """
    if a_hz <= 0 or n < 1:
        raise InputError(f"laguerre_poles needs a_hz > 0 and n >= 1, got {a_hz!r}, {n!r}")
    return np.full(int(n), -2 * np.pi * a_hz, complex)


def kautz_poles(fn_hz, zeta, n_pairs):
    """``n_pairs`` repeated complex pairs of natural frequency ``fn_hz`` and damping ``zeta`` (a Kautz basis).

    Parameters
    ----------
    fn_hz : float
        Natural frequency of the pair, Hz (> 0); the poles lie on the
        circle of radius ``2 pi fn_hz`` rad/s.
    zeta : float
        Damping ratio, dimensionless, strictly between 0 and 1.
    n_pairs : int
        Number of repeated conjugate pairs (>= 1).

    Returns
    -------
    numpy.ndarray of complex, shape (2 n_pairs,)
        The poles, rad/s, ordered ``p, conj(p), p, conj(p), ...`` with
        ``p = 2 pi fn_hz (-zeta + j sqrt(1 - zeta^2))``.
    """
    if fn_hz <= 0 or not 0 < zeta < 1 or n_pairs < 1:
        raise InputError(f"kautz_poles needs fn_hz > 0, 0 < zeta < 1, n_pairs >= 1; got {fn_hz!r}, {zeta!r}, {n_pairs!r}")
    wn = 2 * np.pi * fn_hz
    p = wn * complex(-zeta, math.sqrt(1 - zeta**2))
    return np.array([p, p.conjugate()] * int(n_pairs))


def _band_data(plant, band, frf, n_band):
    if frf is None:
        f = band_grid(band, n_band)
        return f, plant.frequency_response(f)
    f_m, H_m = (np.asarray(a) for a in frf)
    if f_m.shape != H_m.shape or f_m.ndim != 1:
        raise InputError(f"frf must be two 1-D arrays (f_hz, H) of equal length, got {f_m.shape}, {H_m.shape}")
    inside = (f_m >= band[0]) & (f_m <= band[1]) & (f_m > 0) & np.isfinite(H_m)
    if inside.sum() < 4:
        raise InputError(f"frf has {inside.sum()} finite points in the band {band[0]:g}-{band[1]:g} Hz, need >= 4")
    return f_m[inside], H_m[inside].astype(complex)


#: What :func:`solve` tries, in order, when no solver is named: Clarabel as it comes, then the two settings that
#: rescue its ``InsufficientProgress`` on the ill-conditioned fixed-pole bases (a five-pole mass path on a twin
#: unit stalled at a gap of 6e-5 with the defaults and solved with either), then SCS.
SOLVER_LADDER = ((cp.CLARABEL, {}), (cp.CLARABEL, {"equilibrate_enable": False}),
                 (cp.CLARABEL, {"static_regularization_constant": 1e-7}),
                 (cp.SCS, {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 200000}))


def solve(problem, solver=None):
    """Solve a cvxpy problem: with ``solver`` alone if named, else down :data:`SOLVER_LADDER` to the first success.

    Every caller checks its result on its own dense grid and reports figures
    computed from the compensator, never from the solver's objective, so a
    later rung's lower accuracy cannot pass unseen.

    Parameters
    ----------
    problem : cvxpy.Problem
    solver : str, optional
        A cvxpy solver name.

    Returns
    -------
    str
        The problem's status after the last attempt.

    Raises
    ------
    cvxpy.SolverError
        When every attempt raised.
    """
    ladder = ((solver, {}),) if solver else SOLVER_LADDER
    error = None
    for name, settings in ladder:
        try:
            # cvxpy's "Solution may be inaccurate" advises a solver switch: the ladder is that switch, and the
            # callers check the result themselves.
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                problem.solve(solver=name, **settings)
        except cp.SolverError as exc:
            error = exc
            continue
        if problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE, cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return problem.status
    if error is not None and problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise error
    return problem.status


def _socp(M_band, target, weight, M_hf, dc_row, dc_value, bound, objective, solver):
    """Solve for x; return (x, status).  Rows are complex; columns are pre-scaled by the caller."""
    nx = M_band.shape[1]
    x = cp.Variable(nx)
    e_re = (weight[:, None] * M_band.real) @ x - weight * target.real
    e_im = (weight[:, None] * M_band.imag) @ x - weight * target.imag
    cons = []
    if dc_row is not None:
        cons.append(dc_row @ x == dc_value)
    if bound is not None:
        h = cp.vstack([M_hf.real @ x, M_hf.imag @ x])
        cons.append(cp.norm(h, 2, axis=0) <= bound)
    if objective == "worst":
        t = cp.Variable()
        cons.append(cp.norm(cp.vstack([e_re, e_im]), 2, axis=0) <= t)
        prob = cp.Problem(cp.Minimize(t), cons)
    else:
        prob = cp.Problem(cp.Minimize(cp.sum_squares(e_re) + cp.sum_squares(e_im)), cons)
    try:
        # an inaccurate optimum is harmless here: the caller checks the bound on the dense grid, and every figure
        # reported (band error, gain) is computed from the compensator itself
        solve(prob, solver)
    except cp.SolverError as exc:
        return None, f"solver error ({exc})"
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or x.value is None:
        return None, prob.status
    return np.asarray(x.value), prob.status


def _lowest_hf_gain(M_hf, dc_row, dc_value, solver):
    """Smallest achievable max |C| over the high-frequency grid with the DC constraint only."""
    x = cp.Variable(M_hf.shape[1])
    g = cp.Variable()
    cons = [cp.norm(cp.vstack([M_hf.real @ x, M_hf.imag @ x]), 2, axis=0) <= g]
    if dc_row is not None:
        cons.append(dc_row @ x == dc_value)
    solve(cp.Problem(cp.Minimize(g), cons), solver)
    return float(g.value) if g.value is not None else math.nan


def _check_common(objective, weight, n_f):
    if objective not in OBJECTIVES:
        raise InputError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if weight is None:
        return np.ones(n_f)
    weight = np.asarray(weight, float)
    if weight.shape != (n_f,) or not np.all(np.isfinite(weight)) or np.any(weight < 0):
        raise InputError(f"weight must be {n_f} finite values >= 0 (one per band frequency), got shape {weight.shape}")
    return weight


def _solve_with_bound(M_band, target, weight, M_hf, dc_row, dc_value, bound, objective, solver,
                      check, what):
    """Solve, then tighten the grid bound until the dense check ``check(x)`` (linear gain) meets it."""
    grid_bound = bound
    for _ in range(_TIGHTEN):
        x, status = _socp(M_band, target, weight, M_hf, dc_row, dc_value, grid_bound, objective, solver)
        if x is None:
            if bound is not None and status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
                low = _lowest_hf_gain(M_hf, dc_row, dc_value, solver)
                low_db = 20 * math.log10(low)
                bound_db = 20 * math.log10(bound)
                raise InputError(
                    f"max_hf_gain_db = {bound_db:g} dB cannot be met by the {what} with these poles: the lowest "
                    f"achievable is {low_db:.2f} dB (short by {low_db - bound_db:.2f} dB)")
            raise InputError(f"the {what} design failed: solver status {status}")
        if bound is None:
            return x
        g = check(x)
        if g <= bound * (1 + 1e-6):
            return x
        grid_bound = grid_bound * bound / g * (1 - 1e-4)
    raise InputError(f"the {what} could not be made to meet the gain bound between grid points "
                     f"(reached {20 * math.log10(g):.3f} dB)")


def design_convex(G, tau, band, *, poles="inverse", fs=None, max_hf_gain_db=DEFAULT_MAX_HF_GAIN_DB,
                  hf_start=None, target_delay=0.0, objective="worst", weight=None, dc_gain=True,
                  frf=None, n_band=200, n_hf=300, solver=None, inverse_options=None):
    """Convex optimal continuous compensator with fixed poles (see the module notes).

    Parameters
    ----------
    G : control.TransferFunction
        Fitted rational part.
    tau : float
        Fitted delay, s.
    band : (float, float)
        Band, Hz.
    poles : "inverse" or array_like of complex
        Fixed poles, rad/s: those of the analytic inverse designed with the
        same bound, or a given stable set (e.g. :func:`laguerre_poles`).
    fs : float, optional
        Loop sample rate, Hz (band checked against Nyquist).
    max_hf_gain_db : float or None
        Bound on ``|C|`` at and above ``hf_start``, dB.
    hf_start : float, optional
        Start of the bounded region, Hz (default twice the band's upper edge).
    target_delay : float
        Target delay ``t_d``, s.
    objective : {"worst", "weighted"}
        Worst-case (minimax) or weighted least-squares band error.
    weight : array_like, optional
        Weights ``W_i`` at the band frequencies (default 1).
    dc_gain : bool
        Impose ``C(0) G(0) = 1``.
    frf : (array_like, array_like), optional
        Measured plant FRF ``(f_hz, H)``: the band error is taken on it.
    n_band, n_hf : int
        Grid sizes (band grid unused when ``frf`` is given).
    solver : str, optional
        cvxpy solver name (default: :data:`SOLVER_LADDER`, Clarabel first).
    inverse_options : dict, optional
        Extra keyword arguments for the reference :func:`design_inverse`.

    Returns
    -------
    Compensator
        ``info`` holds the residuals and, under ``"reference"``, the analytic
        inverse's residuals on the same frequencies.
    """
    plant = as_plant(G, tau)
    lo, hi = check_band(band, fs)
    hf_start = 2.0 * hi if hf_start is None else float(hf_start)
    f_band, P_band = _band_data(plant, (lo, hi), frf, n_band)
    weight = _check_common(objective, weight, f_band.size)
    reference = None
    ref_error = None
    opts = dict(inverse_options or {})
    try:
        reference = design_inverse(G, tau, (lo, hi), fs=fs, max_hf_gain_db=max_hf_gain_db, hf_start=hf_start,
                                   target_delay=target_delay, **opts)
    except InputError as exc:
        ref_error = str(exc)
    if isinstance(poles, str):
        if poles != "inverse":
            raise InputError(f"poles must be 'inverse' or an array of poles (rad/s), got {poles!r}")
        if reference is None:
            # the inverse cannot meet the bound: take its structure with poles a little above the band
            opts.setdefault("pole_radius_hz", 3.0 * hi)
            fallback = design_inverse(G, tau, (lo, hi), fs=fs, max_hf_gain_db=None, hf_start=hf_start,
                                      target_delay=target_delay, **opts)
            poles = fallback.p
        else:
            poles = reference.p
        pole_source = "inverse"
    else:
        poles = real_poly_roots(np.asarray(poles, complex))
        if poles.size == 0 or np.any(poles.real >= 0):
            raise InputError("poles must be a non-empty set of stable poles (Re < 0), rad/s")
        pole_source = "given"
    A, B = cascade_realization(poles)
    n = A.shape[0]

    def basis(f):
        s = 2j * np.pi * np.asarray(f, float)
        phi = np.linalg.solve(s[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (s.size, n, 1)))[:, :, 0]
        return np.hstack([phi, np.ones((s.size, 1))])

    f_hf = hf_grid(hf_start, 1000.0 * max(np.abs(poles).max() / (2 * np.pi), hf_start), n_hf)
    M_hf = np.vstack([basis(f_hf), np.r_[np.zeros(n), 1.0][None, :]])  # last row: C(j inf) = d
    M_band = basis(f_band) * P_band[:, None]
    dc_row = np.r_[(-np.linalg.solve(A, B))[:, 0], 1.0] * plant.dc_gain if dc_gain else None
    scale = 1.0 / np.maximum(np.linalg.norm(np.vstack([M_band, M_hf]), axis=0), 1e-300)
    target = np.exp(-2j * np.pi * f_band * target_delay)
    bound = None if max_hf_gain_db is None else 10 ** (max_hf_gain_db / 20)

    def to_comp(x):
        c, d = x[:n], x[n]
        s_ref = 2j * np.pi * (0.37 * hi + 0.1)  # a point off every pole and zero in practice
        z, p, k = ss_zpk(A, B, c[None, :], np.array([[d]]), s_ref)
        return Compensator(z, p, k, method="convex")

    def dense_gain(y):
        return hf_gain(to_comp(y * scale), hf_start)[0]

    y = _solve_with_bound(M_band * scale, target, weight, M_hf * scale, None if dc_row is None else dc_row * scale,
                          1.0, bound, objective, solver, dense_gain, "convex design")
    C = to_comp(y * scale)
    g, f_at = hf_gain(C, hf_start)
    res = residuals(f_band, C.frf(f_band) * P_band, (lo, hi), target_delay)
    C.info = {
        "band_hz": [lo, hi],
        "objective": objective,
        "poles_from": pole_source,
        "n_poles": int(n),
        "on": "measured FRF" if frf is not None else "model",
        "target_delay_s": float(target_delay),
        "hf_start_hz": hf_start,
        "max_hf_gain_db": max_hf_gain_db,
        "hf_gain_db": 20 * math.log10(g),
        "hf_gain_at_hz": f_at,
        "equivalent_delay_ms": res.delay_ms,
        "residuals": res.as_dict(),
    }
    if reference is not None:
        C.info["rhp"] = reference.info["rhp"]
        C.info["reference"] = residuals(f_band, reference.frf(f_band) * P_band, (lo, hi), target_delay).as_dict()
        C.info["reference_hf_gain_db"] = reference.info["hf_gain_db"]
    else:
        C.info["reference"] = None
        C.info["reference_error"] = ref_error
    return C


def design_convex_discrete(G, tau, band, fs, *, poles=None, n_taps=None, max_hf_gain_db=DEFAULT_MAX_HF_GAIN_DB,
                           hf_start=None, target_delay=0.0, objective="worst", weight=None, dc_gain=True,
                           frf=None, n_band=200, n_hf=300, path_gain_db=None, path_start=None, path_plants=None,
                           solver=None):
    """Convex optimal discrete compensator ``C(z) = sum_k b_k z^-k / A(z)`` with ``A`` fixed.

    Parameters
    ----------
    G, tau, band : see :func:`design_convex`
    fs : float
        Sample rate, Hz.
    poles : None, "inverse" or array_like of complex
        Continuous poles (rad/s) mapped by ``z = exp(p / fs)`` into ``A(z)``;
        None for an FIR (``A = 1``).
    n_taps : int, optional
        Numerator length (default: number of poles + 1, or 24 for an FIR).
    max_hf_gain_db : float or None
        Bound on ``|C(e^{j 2 pi f / fs})|`` for ``hf_start <= f <= fs / 2``,
        dB (default 12 dB); None leaves the gain unbounded.
    hf_start : float, optional
        Start of the bounded region, Hz, below Nyquist (default twice the
        band's upper edge).
    target_delay : float
        Target delay ``t_d`` of the compensated path, s: the band target is
        ``exp(-j 2 pi f t_d)`` (0 asks for ``C P = 1``).
    objective : {"worst", "weighted"}
        Worst-case (minimax) or weighted least-squares band error, as in
        :func:`design_convex`.
    weight : array_like, optional
        Non-negative weights ``W_i``, one per band frequency (default 1).
    dc_gain : bool
        Impose unit DC gain of the compensated path, ``C(z=1) G(0) = 1``.
    frf : (array_like, array_like), optional
        Measured plant FRF ``(f_hz, H)``: frequencies, Hz, and complex
        response in the fit's output-per-input units; the band error is taken
        on its finite points inside the band instead of on the model.
    n_band : int
        Number of band grid frequencies (unused when ``frf`` is given).
    n_hf : int
        Number of grid frequencies from ``hf_start`` to Nyquist on which the
        gain bound is imposed (a denser check then tightens it if needed).
    path_gain_db : float, optional
        A second bound, on the compensated path ``|C(e^{j 2 pi f / fs})
        P(j 2 pi f)|`` (model ``P``) for ``path_start <= f <= fs / 2``, dB.
        This is the bound a feedback path needs: Realization 2's mass path
        keeps its loop gain below 1 above the band through it, while
        ``max_hf_gain_db`` keeps the noise gain of ``C`` itself bounded.
    path_start : float, optional
        Start of the path-bounded region, Hz (default ``hf_start``).
    path_plants : list, optional
        Plants the path bound must hold for, each a continuous LTI or a
        ``(G, tau)`` pair (default the design plant alone): a family around
        the model makes the bound robust to its error.
    solver : str, optional
        cvxpy solver name (default: :data:`SOLVER_LADDER`, Clarabel first).

    Returns
    -------
    DiscreteCompensator
        Sections, the band deviation is not applicable (there is no
        continuous design), ``info["residuals"]`` holds the predicted residuals
        ``C(e^{jwT}) P(jw)``.
    """
    plant = as_plant(G, tau)
    lo, hi = check_band(band, fs)
    fs = float(fs)
    hf_start = 2.0 * hi if hf_start is None else float(hf_start)
    if hf_start >= 0.5 * fs:
        raise InputError(f"hf_start {hf_start:g} Hz must be below Nyquist {0.5 * fs:g} Hz")
    f_band, P_band = _band_data(plant, (lo, hi), frf, n_band)
    weight = _check_common(objective, weight, f_band.size)
    if isinstance(poles, str):
        if poles != "inverse":
            raise InputError(f"poles must be None, 'inverse' or an array (rad/s), got {poles!r}")
        poles = design_inverse(G, tau, (lo, hi), fs=fs, max_hf_gain_db=None, hf_start=hf_start,
                               target_delay=target_delay, pole_radius_hz=min(3.0 * hi, 0.2 * fs)).p
    if poles is None:
        zp = np.zeros(0, complex)
        n_taps = 24 if n_taps is None else int(n_taps)
    else:
        zp = real_poly_roots(np.exp(np.asarray(poles, complex) / fs))
        n_taps = zp.size + 1 if n_taps is None else int(n_taps)
    if n_taps < 1:
        raise InputError(f"n_taps must be >= 1, got {n_taps}")
    a = np.real(np.poly(zp)) if zp.size else np.array([1.0])

    def basis(f):
        zinv = np.exp(-2j * np.pi * np.asarray(f, float) / fs)
        den = np.polyval(a[::-1], zinv)  # A(z) = sum a_k z^-k
        return zinv[:, None] ** np.arange(n_taps)[None, :] / den[:, None]

    f_hf = hf_grid(hf_start, 0.5 * fs, n_hf)
    M_hf = basis(f_hf)
    M_band = basis(f_band) * P_band[:, None]
    bound = None if max_hf_gain_db is None else 10 ** (max_hf_gain_db / 20)
    if path_gain_db is not None:
        # both bounds as one: rows scaled by their own bound, all held to 1
        path_start = hf_start if path_start is None else float(path_start)
        if not 0 < path_start < 0.5 * fs:
            raise InputError(f"path_start {path_start:g} Hz must be in (0, Nyquist {0.5 * fs:g} Hz)")
        g_path = 10 ** (path_gain_db / 20)
        f_path = hf_grid(path_start, 0.5 * fs, n_hf)
        family = [plant] if path_plants is None else [
            as_plant(*q) if isinstance(q, tuple) else as_plant(q, 0.0) for q in path_plants]
        rows = [basis(f_path) * q.frequency_response(f_path)[:, None] / g_path for q in family]
        M_hf = np.vstack(rows + ([M_hf / bound] if bound is not None else []))
    dc_row = (np.ones(n_taps) / np.sum(a)) * plant.dc_gain if dc_gain else None
    scale = 1.0 / np.maximum(np.linalg.norm(np.vstack([M_band, M_hf]), axis=0), 1e-300)
    target = np.exp(-2j * np.pi * f_band * target_delay)

    def to_disc(x):
        b = np.asarray(x, float)
        sos = _ba_to_sos(b, a)
        return DiscreteCompensator(sos, fs, method="convex-discrete")

    def path_gain(D):
        f = hf_grid(path_start, 0.5 * fs, 2000)
        h = np.max([np.abs(D.frf(f) * q.frequency_response(f)) for q in family], axis=0)
        k = int(np.argmax(h))
        return float(h[k]), float(f[k])

    def dense_gain(y):
        D = to_disc(y * scale)
        if path_gain_db is None:
            return hf_gain(D, hf_start, fs=fs, n=2000)[0]
        ratio = path_gain(D)[0] / g_path
        return max(ratio, hf_gain(D, hf_start, fs=fs, n=2000)[0] / bound) if bound is not None else ratio

    what = "discrete convex design"
    try:
        y = _solve_with_bound(M_band * scale, target, weight, M_hf * scale, None if dc_row is None else dc_row * scale,
                              1.0, bound if path_gain_db is None else 1.0, objective, solver, dense_gain, what)
    except InputError as exc:
        if path_gain_db is None:
            raise
        raise InputError(f"path_gain_db = {path_gain_db:g} dB above {path_start:g} Hz together with max_hf_gain_db = "
                         f"{max_hf_gain_db} dB cannot be met by the {what} with these poles (in units of the "
                         f"bounds: {exc})") from None
    D = to_disc(y * scale)
    g, f_at = hf_gain(D, hf_start, fs=fs, n=2000)
    res = residuals(f_band, D.frf(f_band) * P_band, (lo, hi), target_delay)
    D.info = {
        "band_hz": [lo, hi],
        "objective": objective,
        "structure": "FIR" if zp.size == 0 else "IIR (fixed matched poles)",
        "n_taps": n_taps,
        "n_poles": int(zp.size),
        "on": "measured FRF" if frf is not None else "model",
        "hf_start_hz": hf_start,
        "max_hf_gain_db": max_hf_gain_db,
        "hf_gain_db": 20 * math.log10(g),
        "hf_gain_at_hz": f_at,
        "equivalent_delay_ms": res.delay_ms,
        "residuals": res.as_dict(),
    }
    if path_gain_db is not None:
        gp, fp = path_gain(D)
        D.info.update({"path_gain_db": 20 * math.log10(gp), "path_gain_at_hz": fp, "path_start_hz": path_start,
                       "max_path_gain_db": path_gain_db})
    return D


def _ba_to_sos(b, a):
    """Sections of ``B(z)/A(z)`` (coefficients in powers of z^-1), zeros from the numerator's roots."""
    nb, na = b.size, a.size
    n = max(nb, na)
    b = np.r_[b, np.zeros(n - nb)]
    a = np.r_[a, np.zeros(n - na)]
    z, p, k = signal.tf2zpk(b, a)
    # tf2zpk drops trailing-zero roots consistently; restore equal counts with roots at the origin
    m = max(z.size, p.size)
    z = np.r_[z, np.zeros(m - z.size)]
    p = np.r_[p, np.zeros(m - p.size)]
    return signal.zpk2sos(real_poly_roots(z), real_poly_roots(p), k)

