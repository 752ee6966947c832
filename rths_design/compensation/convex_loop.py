"""Convex design of the discrete compensator itself, never worse than the analytic inverse where it counts.

:func:`design_convex_loop` starts from the discretized analytic inverse ``D_inv(z) = B_inv(z) / A(z)``
(the filter that would be written) and optimises the numerator over the same denominator, directly in
z (so what is optimised is what runs, no discretization step after it):

    minimise    max_i |D(e^{jw_i T}) P(jw_i) - e^{-jw_i t_d}|                   band frequencies
    subject to  |D P - e^{-jw t_d}| <= |D_inv P - e^{-jw t_d}|   at every frequency of the transition
                                                                  region, band edge to hf_start
                sqrt(sum_k S_j(f_k) |D P - e^{-jw_k t_d}|^2) <= the same for D_inv, for every command
                                                                  spectrum S_j of the family (the loop's
                                                                  tracking error, 0 to Nyquist)
                |D(e^{jwT})| <= bound   for hf_start <= f <= fs / 2
                D(1) G(0) = 1

The family ``S_j`` is the default command's spectrum (:func:`rths_design.compensation.tracking.command_spectrum`,
an 8th-order Butterworth low-pass) with corners :data:`COMMAND_CORNERS` times the band edge, from the band
edge down to a 64th of it, every half octave.  The squared tracking error is linear in the spectrum, so the optimum
tracks no worse than ``D_inv`` for every command whose spectrum is a non-negative mix of these: white noise
over the band as well as a ground motion's displacement, whose power is at a fraction of the band (a
worst-case optimum without these constraints spreads its error evenly over the band and loses to the
inverse on such a command, where the inverse is nearly exact).  ``D_inv`` is a feasible point, so the optimum
can only match or beat it.  Pointwise dominance over the whole band would pin the numerator to the
inverse's Taylor match at DC and leave no room to improve.  The numerator is written in the basis
``(1 - z^-1)^k (1 + z^-1)^(N - k)`` (the Tustin image of ``s^k``), which stays well conditioned when the
poles crowd ``z = 1`` at a high sample rate.
"""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
from scipy import signal

from rths_design.compensation.convex import _ba_to_sos, solve
from rths_design.compensation.discretize import DiscreteCompensator
from rths_design.compensation.tracking import command_spectrum, loop_error
from rths_design.compensation.verify import band_grid, hf_gain, hf_grid, residuals

__all__ = ["design_convex_loop", "loop_family", "COMMAND_CORNERS"]

_TIGHTEN = 5
#: Corners of the loop's command family, as fractions of the band's upper edge.
COMMAND_CORNERS = tuple(2.0 ** (-k / 2) for k in range(13))


def _numerator_basis(N):
    """Ascending z^-1 coefficients of ``(1 - z^-1)^k (1 + z^-1)^(N - k)``, k = 0..N, as rows."""
    rows = []
    for k in range(N + 1):
        c = np.array([1.0])
        for _ in range(k):
            c = np.convolve(c, [1.0, -1.0])
        for _ in range(N - k):
            c = np.convolve(c, [1.0, 1.0])
        rows.append(c)
    return np.array(rows)


def loop_family(band, fs, n=300):
    """Frequencies (Hz) and weights of the loop's command family (:data:`COMMAND_CORNERS`).

    Parameters
    ----------
    band : (float, float)
        Band, Hz.
    fs : float
        Sample rate, Hz.
    n : int
        About the number of frequencies (linear to 4 times the band edge, geometric to Nyquist).

    Returns
    -------
    f : numpy.ndarray
        Frequencies, Hz.
    family : list of numpy.ndarray
        For each corner, the command's power times bandwidth at ``f``, summing to 1.
    """
    lo, hi = band
    f = np.unique(np.r_[np.linspace(hi * 1e-3, 4.0 * hi, n // 2), np.geomspace(hi * 1e-3, 0.5 * fs, n // 2)])
    df = np.gradient(f)
    family = [command_spectrum(f, (lo, hi * c)) * df for c in COMMAND_CORNERS]
    return f, [w / w.sum() for w in family]


def design_convex_loop(plant, band, fs, D_ref, *, max_hf_gain_db, hf_start, target_delay=0.0, solver=None,
                       n_band=120, n_transition=40, n_hf=200, n_loop=300):
    """Discrete convex compensator over ``D_ref``'s poles, no worse than ``D_ref`` (see the module notes).

    Parameters
    ----------
    plant : DelayedPlant
        Checked plant (``as_plant``), the model the design is judged on.
    band : (float, float)
        Band, Hz.
    fs : float
        Sample rate, Hz.
    D_ref : DiscreteCompensator
        The reference (the discretized analytic inverse); its denominator is kept.
    max_hf_gain_db : float or None
        Bound on ``|D|`` from ``hf_start`` to Nyquist, dB.
    hf_start : float
        Start of the bounded region, Hz (the transition region is band edge to ``hf_start``).
    target_delay : float
        Target delay, s.
    solver : str, optional
        cvxpy solver (default: :data:`rths_design.compensation.convex.SOLVER_LADDER`).
    n_band, n_transition, n_hf, n_loop : int
        Grid sizes (band, transition region, bounded region, loop error).

    Returns
    -------
    D : DiscreteCompensator or None
        The optimum, or None when the solver fails or its result does not improve on ``D_ref``.
    note : str
        What happened (the improvement, or why there is none).
    """
    lo, hi = band
    fs = float(fs)
    _, pz, _ = signal.sos2zpk(D_ref.sos)
    a = np.real(np.poly(pz))
    N = a.size - 1
    basis_rows = _numerator_basis(N)

    def basis(f):
        zinv = np.exp(-2j * np.pi * np.asarray(f, float) / fs)
        den = np.polyval(a[::-1], zinv)
        powers = zinv[:, None] ** np.arange(N + 1)[None, :]
        return (powers @ basis_rows.T) / den[:, None]

    f_b = band_grid((lo, hi), n_band)
    f_t = np.linspace(hi, hf_start, n_transition + 2)[1:-1] if hf_start > hi else np.zeros(0)
    f_l, family = loop_family((lo, hi), fs, n_loop)
    w_l = family[0]
    f_h = hf_grid(hf_start, 0.5 * fs, n_hf)

    def tgt(f):
        return np.exp(-2j * np.pi * f * target_delay)

    P_b, P_t, P_l = (plant.frequency_response(f) for f in (f_b, f_t, f_l))
    e_ref_b = np.abs(D_ref.frf(f_b) * P_b - tgt(f_b))
    e_ref_t = np.abs(D_ref.frf(f_t) * P_t - tgt(f_t))
    H_ref_l = D_ref.frf(f_l) * P_l
    L_refs = [loop_error(H_ref_l, w, f_l, target_delay) for w in family]
    L_ref = L_refs[0]
    M_b, M_t, M_l, M_h = basis(f_b) * P_b[:, None], basis(f_t) * P_t[:, None], basis(f_l) * P_l[:, None], basis(f_h)
    dc_row = basis(np.array([0.0]))[0].real * plant.dc_gain
    scale = 1.0 / np.maximum(np.linalg.norm(np.vstack([M_b, M_l, M_h]), axis=0), 1e-300)
    bound = None if max_hf_gain_db is None else 10 ** (max_hf_gain_db / 20)
    sws = [np.sqrt(w) for w in family]
    # a little inside the bound, so that the dense check between grid points rarely needs a second solve
    grid_bound = None if bound is None else bound * (1 - 2e-3)

    def to_disc(y):
        b = (y * scale) @ basis_rows
        return DiscreteCompensator(_ba_to_sos(b, a), fs, method="convex")

    for _ in range(_TIGHTEN):
        x = cp.Variable(N + 1)
        t = cp.Variable()

        def err(M, target):
            Ms = M * scale
            return cp.vstack([Ms.real @ x - target.real, Ms.imag @ x - target.imag])

        cons = [(dc_row * scale) @ x == 1.0,
                cp.norm(err(M_b, tgt(f_b)), 2, axis=0) <= t,
                ]
        for sw, L_j in zip(sws, L_refs):
            cons.append(cp.norm(cp.hstack([cp.multiply(sw, (M_l * scale).real @ x - tgt(f_l).real),
                                           cp.multiply(sw, (M_l * scale).imag @ x - tgt(f_l).imag)]), 2) <= L_j)
        if f_t.size:
            cons.append(cp.norm(err(M_t, tgt(f_t)), 2, axis=0) <= e_ref_t)
        if bound is not None:
            Mh = M_h * scale
            cons.append(cp.norm(cp.vstack([Mh.real @ x, Mh.imag @ x]), 2, axis=0) <= grid_bound)
        prob = cp.Problem(cp.Minimize(t), cons)
        try:
            solve(prob, solver)
        except cp.SolverError as exc:
            return None, f"the convex solver failed ({exc})"
        if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or x.value is None:
            return None, f"the convex problem was not solved (status {prob.status})"
        D = to_disc(np.asarray(x.value))
        if bound is None:
            break
        g = hf_gain(D, hf_start, fs=fs, n=2000)[0]
        if g <= bound:
            break
        grid_bound = grid_bound * bound / g * (1 - 1e-4)
    else:
        return None, "the convex result could not be made to meet the gain bound between grid points"
    if not D.is_stable():
        return None, "the convex result is unstable"
    # judge the result as written, with small slack for the solver's accuracy
    e_b = np.abs(D.frf(f_b) * P_b - tgt(f_b))
    H_l = D.frf(f_l) * P_l
    Ls = [loop_error(H_l, w, f_l, target_delay) for w in family]
    L = Ls[0]
    # "no worse" to the solver's accuracy: 1e-4 relative, 1e-6 absolute (a ten-thousandth of a per cent)
    if e_b.max() > e_ref_b.max() * (1 + 1e-6) or any(a > b * (1 + 1e-4) + 1e-6 for a, b in zip(Ls, L_refs)):
        return None, (f"the convex optimum does not improve on the inverse (band {e_b.max():.4g} vs "
                      f"{e_ref_b.max():.4g}, loop {L:.4g} vs {L_ref:.4g})")
    g, f_at = hf_gain(D, hf_start, fs=fs, n=2000)
    res = residuals(f_b, D.frf(f_b) * P_b, (lo, hi), target_delay)
    D.info = {
        "band_hz": [lo, hi],
        "structure": "IIR over the discretized inverse's poles, numerator optimised in z",
        "n_poles": int(N),
        "hf_start_hz": hf_start,
        "max_hf_gain_db": max_hf_gain_db,
        "hf_gain_db": 20 * math.log10(g) if g > 0 else -math.inf,
        "hf_gain_at_hz": f_at,
        "equivalent_delay_ms": res.delay_ms,
        "residuals": res.as_dict(),
        "transition_hz": [hi, hf_start],
        "worst_error_vs_inverse": [float(e_b.max()), float(e_ref_b.max())],
        "loop_error_vs_inverse": [L, L_ref],
    }
    return D, (f"convex: worst band error {e_b.max():.4f} (inverse {e_ref_b.max():.4f}), loop error on the model "
               f"{100 * L:.2f} % (inverse {100 * L_ref:.2f} %)")
