"""Inverse feedforward compensators by pole-zero placement.

From a fitted plant ``P(s) = G(s) exp(-s tau)`` the compensator is

    C(s) = G_mp(s)^-1 * R(s) * Q(s)

* ``G_mp^-1``: the exact inverse of the minimum-phase part.  Left-half-plane
  zeros of ``G`` become poles of ``C`` and the poles of ``G`` become zeros.
* ``R``: what is done with right-half-plane zeros ``z_r`` (they cannot become
  poles).  ``rhp="reflect"``: ``C`` gets the mirrored pole ``-conj(z_r)`` and
  the path keeps the all-pass ``prod (s - z_r) / (-s - conj(z_r))`` (unit gain,
  unit DC), whose low-frequency lag ``sum 2 Re(1/z_r)`` is added to the delay
  compensated by ``Q``.  ``rhp="zpetc"`` (zero-phase-error tracking):
  ``C`` gets the zero ``-conj(z_r)`` instead, so ``(s - z_r)(-s - conj z_r)``
  is real and positive on the axis (no phase error, a gain error of
  ``|jw - z_r|^2 / |z_r|^2``); the preview this needs is supplied by ``Q``'s
  poles, which keep ``C`` proper.
* ``Q(s) = N(s) / D(s)``: ``D`` holds ``n = m + r`` poles placed above the band
  (Butterworth pattern or a repeated real pole at radius ``w_f``), ``r`` being
  the relative degree left by ``G_mp^-1 R``, so ``C`` is biproper; ``N`` of
  degree ``m`` matches the Taylor series of ``exp(s T) D(s)`` to order
  ``m`` (``m = 1``: a phase lead; ``m >= 2``: polynomial prediction), with
  ``T = tau + all-pass lag - target delay``.  So ``Q = exp(s T) + O(s^(m+1))``:
  the delay and the lag of ``D`` itself are compensated within the band.

Unless given, ``m`` and ``w_f`` are chosen on a grid to minimise the worst
band error ``max |C P - exp(-jw t_d)|`` subject to the high-frequency gain bound
``max_{f >= hf_start} |C(j 2 pi f)| <= max_hf_gain_db`` (checked up to
infinity); the bound is a design input and is checked on the result.
"""

from __future__ import annotations

import math

import numpy as np

from rths_design.compensation.plant import as_plant, check_band
from rths_design.compensation.verify import Compensator, band_grid, hf_gain, residuals
from rths_design.errors import InputError
from rths_design.sysid.plant import real_poly_roots

__all__ = [
    "DEFAULT_MAX_HF_GAIN_DB",
    "design_inverse",
    "minimum_phase_inverse",
    "delay_compensator",
    "far_poles",
    "compensated_frf",
    "check_gain_bound",
]

#: Default bound on the compensator's gain above the band, dB.
DEFAULT_MAX_HF_GAIN_DB = 12.0
RHP_METHODS = ("reflect", "zpetc")
DELAY_METHODS = ("lead", "predict")
POLE_PATTERNS = ("butterworth", "real")


def minimum_phase_inverse(plant, rhp="reflect"):
    """Exact inverse of the minimum-phase part of ``plant``'s rational part.

    Parameters
    ----------
    plant : DelayedPlant
        Checked plant (see :func:`rths_design.compensation.plant.as_plant`).
    rhp : {"reflect", "zpetc"}
        Treatment of right-half-plane zeros (see the module notes).

    Returns
    -------
    z, p : ndarray of complex
        Zeros and poles of the inverse, rad/s.
    k : float
        Its leading-coefficient gain (``C(0) G(0) = 1`` exactly).
    lag : float
        Low-frequency lag left on the path by the treatment, s (the
        reflected all-pass's ``sum 2 Re(1/z_r)``; 0 for zpetc).
    """
    if rhp not in RHP_METHODS:
        raise InputError(f"rhp must be one of {', '.join(RHP_METHODS)}, got {rhp!r}")
    pz, pp, pk = plant.zpk
    zl = pz[pz.real < 0]
    zr = pz[pz.real > 0]
    sign = (-1.0) ** zr.size
    mirrored = -np.conj(zr)
    if rhp == "reflect":
        p = np.concatenate([zl, mirrored])
        z = pp.copy()
        k = 1.0 / (pk * sign)
        lag = float(np.sum(2.0 * np.real(1.0 / zr))) if zr.size else 0.0
    else:
        p = zl.copy()
        z = np.concatenate([pp, mirrored])
        k = sign / (pk * float(np.prod(np.abs(zr) ** 2)))
        lag = 0.0
    return z, p, float(np.real(k)), lag


def far_poles(n, radius, pattern="butterworth"):
    """Poles placed above the band.

    Parameters
    ----------
    n : int
        Number of poles.
    radius : float
        Their radius, rad/s.
    pattern : {"butterworth", "real"}
        Butterworth pattern (``radius exp(j pi (2k + n - 1) / (2n))``) or ``n`` poles at ``-radius``.

    Returns
    -------
    ndarray of complex
    """
    if pattern not in POLE_PATTERNS:
        raise InputError(f"pole_pattern must be one of {', '.join(POLE_PATTERNS)}, got {pattern!r}")
    if n == 0:
        return np.zeros(0, complex)
    if pattern == "real":
        return np.full(n, -float(radius), complex)
    k = np.arange(1, n + 1)
    return real_poly_roots(radius * np.exp(1j * np.pi * (2 * k + n - 1) / (2 * n)))


def delay_compensator(T, m, poles):
    """``Q(s) = N(s)/D(s)`` with ``N`` (degree ``m``) matching ``exp(sT) D(s)`` to order ``m``.

    Parameters
    ----------
    T : float
        Delay to compensate, s (negative values add delay).
    m : int
        Prediction order (1 = phase lead).
    poles : ndarray of complex
        Poles of ``D`` (rad/s, stable), ``D(0) = 1``.

    Returns
    -------
    z, p : ndarray of complex
        Zeros and poles of ``Q``, rad/s.
    k : float
        Leading-coefficient gain of ``Q``.
    """
    # D(s) = prod(1 - s/p), ascending coefficients
    d = np.array([1.0 + 0j])
    for pk in poles:
        d = np.convolve(d, [1.0, -1.0 / pk])
    d = np.real(d)
    e = np.array([T**j / math.factorial(j) for j in range(m + 1)])
    n_asc = np.convolve(e, d)[: m + 1]
    while n_asc.size > 1 and abs(n_asc[-1]) <= 1e-14 * np.max(np.abs(n_asc)):
        n_asc = n_asc[:-1]
    zeros = real_poly_roots(np.roots(n_asc[::-1])) if n_asc.size > 1 else np.zeros(0, complex)
    # N = n_top prod(s - z); D = prod(-1/p) prod(s - p)
    k = n_asc[-1] / np.real(np.prod(-1.0 / poles)) if poles.size else n_asc[-1]
    return zeros, np.asarray(poles, complex), float(np.real(k))


def compensated_frf(C, plant, f_hz, frf=None):
    """Predicted compensated response ``C(jw) P(jw)``.

    Parameters
    ----------
    C : Compensator or DiscreteCompensator
        The compensator.
    plant : DelayedPlant
        Checked plant (model ``G(jw) exp(-jw tau)``).
    f_hz : array_like
        Frequencies, Hz.
    frf : array_like of complex, optional
        Measured plant response at ``f_hz``, used instead of the model.

    Returns
    -------
    ndarray of complex
    """
    P = plant.frequency_response(f_hz) if frf is None else np.asarray(frf, complex)
    return C.frf(f_hz) * P


def check_gain_bound(C, max_hf_gain_db, hf_start, fs=None, what="compensator"):
    """Check a compensator's gain above the band against a bound.

    Parameters
    ----------
    C : Compensator or DiscreteCompensator
        The compensator.
    max_hf_gain_db : float or None
        Bound, dB; None only measures.
    hf_start : float
        Start of the bounded region, Hz.
    fs : float, optional
        Sample rate, Hz, for a discrete compensator (checked up to Nyquist).
    what : str
        Name used in the error message.

    Returns
    -------
    gain_db : float
        Largest gain at and above ``hf_start``, dB.
    f_at : float
        Where it occurs, Hz (inf for the biproper limit).

    Raises
    ------
    InputError
        When the bound is exceeded; the message says by how much.
    """
    g, f_at = hf_gain(C, hf_start, fs=fs)
    g_db = 20 * math.log10(g) if g > 0 else -math.inf
    if max_hf_gain_db is not None and g_db > max_hf_gain_db + 1e-9:
        where = "at infinity" if math.isinf(f_at) else f"at {f_at:.4g} Hz"
        raise InputError(
            f"max_hf_gain_db = {max_hf_gain_db:g} dB is not met by the {what}: "
            f"{g_db:.2f} dB {where} (over by {g_db - max_hf_gain_db:.2f} dB)")
    return g_db, f_at


def _candidate(core, T, m, radius, pattern):
    zc, pc, kc, _ = core
    r = len(zc) - len(pc)
    qz, qp, qk = delay_compensator(T, m, far_poles(m + r, radius, pattern))
    return np.concatenate([zc, qz]), np.concatenate([pc, qp]), kc * qk, qz, qp


def design_inverse(G, tau, band, *, fs=None, max_hf_gain_db=DEFAULT_MAX_HF_GAIN_DB, hf_start=None,
                   rhp="reflect", delay_method="predict", prediction_order=None, pole_radius_hz=None,
                   pole_pattern="butterworth", target_delay=0.0, frf=None, n_band=200):
    """Design the analytic inverse compensator of ``G(s) exp(-s tau)`` (see the module notes).

    Parameters
    ----------
    G : control.TransferFunction
        Fitted rational part (continuous, SISO, proper, stable).
    tau : float
        Fitted pure delay, s.
    band : (float, float)
        Compensation band, Hz.
    fs : float, optional
        Loop sample rate, Hz: the band must lie below Nyquist and the poles
        are kept below ``fs/4`` so they discretise faithfully.
    max_hf_gain_db : float or None
        Bound on ``|C|`` at and above ``hf_start``, dB; None for no bound.
    hf_start : float, optional
        Where "above the band" starts, Hz (default: twice the band's upper edge).
    rhp : {"reflect", "zpetc"}
        Treatment of right-half-plane zeros.
    delay_method : {"predict", "lead"}
        ``"lead"`` is prediction order 1 (a phase lead); ``"predict"`` uses
        ``prediction_order`` (chosen from 1-3 when None).
    prediction_order : int, optional
        Taylor order ``m`` of the delay compensation.
    pole_radius_hz : float, optional
        Radius of the placed poles, Hz (chosen on a grid when None).
    pole_pattern : {"butterworth", "real"}
        Pattern of the placed poles.
    target_delay : float
        Target delay of the compensated path, s (0: unity).
    frf : (array_like, array_like), optional
        Measured plant FRF ``(f_hz, H)``; residuals are also reported on it.
    n_band : int
        Number of band frequencies for the search and the residuals.

    Returns
    -------
    Compensator
        With ``info`` holding the design facts, including
        ``equivalent_delay_ms`` and ``residuals`` of the predicted path (and
        ``residuals_measured`` when ``frf`` is given).

    Raises
    ------
    InputError
        Bad plant or band (see ``as_plant``, ``check_band``), or a gain bound
        no candidate meets (the message gives the lowest gain reached).
    """
    plant = as_plant(G, tau)
    lo, hi = check_band(band, fs)
    hf_start = 2.0 * hi if hf_start is None else float(hf_start)
    if hf_start < hi:
        raise InputError(f"hf_start must be >= the band's upper edge {hi:g} Hz, got {hf_start:g} Hz")
    if fs is not None and hf_start >= 0.5 * fs:
        raise InputError(f"hf_start {hf_start:g} Hz must be below Nyquist {0.5 * fs:g} Hz")
    if delay_method not in DELAY_METHODS:
        raise InputError(f"delay_method must be one of {', '.join(DELAY_METHODS)}, got {delay_method!r}")
    if delay_method == "lead":
        orders = [1]
    elif prediction_order is None:
        orders = [1, 2, 3]
    else:
        if int(prediction_order) != prediction_order or not 1 <= prediction_order <= 6:
            raise InputError(f"prediction_order must be an integer 1-6, got {prediction_order!r}")
        orders = [int(prediction_order)]
    core = minimum_phase_inverse(plant, rhp)
    T = plant.delay + core[3] - float(target_delay)
    f_top = 0.25 * fs if fs is not None else 50.0 * hi
    if pole_radius_hz is not None:
        radii = [float(pole_radius_hz)]
        if radii[0] <= hi:
            raise InputError(f"pole_radius_hz must be above the band ({hi:g} Hz), got {radii[0]:g} Hz")
    else:
        radii = list(np.geomspace(1.5 * hi, max(f_top, 2.0 * hi), 48))
    f = band_grid((lo, hi), n_band)
    P = plant.frequency_response(f)
    target = np.exp(-2j * np.pi * f * target_delay)
    best, lowest_gain = None, math.inf
    for m in orders:
        for radius in radii:
            z, p, k, qz, qp = _candidate(core, T, m, 2 * np.pi * radius, pole_pattern)
            C = Compensator(z, p, k)
            g, _ = hf_gain(C, hf_start)
            lowest_gain = min(lowest_gain, g)
            if max_hf_gain_db is not None and 20 * math.log10(g) > max_hf_gain_db:
                continue
            err = float(np.max(np.abs(C.frf(f) * P - target)))
            if best is None or err < best[0]:
                best = (err, m, radius, C, qz, qp)
    if best is None:
        low_db = 20 * math.log10(lowest_gain)
        raise InputError(
            f"max_hf_gain_db = {max_hf_gain_db:g} dB cannot be met by the inverse: the lowest gain above "
            f"{hf_start:g} Hz it reaches is {low_db:.2f} dB (short by {low_db - max_hf_gain_db:.2f} dB); "
            "raise the bound, hf_start, or lower the prediction order")
    _, m, radius, C, qz, qp = best
    C.method = "inverse"
    g_db, f_at = check_gain_bound(C, max_hf_gain_db, hf_start, what="inverse")
    res = residuals(f, C.frf(f) * P, (lo, hi), target_delay)
    zr = plant.zpk[0][plant.zpk[0].real > 0]
    C.info = {
        "band_hz": [lo, hi],
        "plant_delay_s": plant.delay,
        "rhp": (rhp if zr.size else "none (minimum phase)"),
        "rhp_zeros_rad_s": [[float(v.real), float(v.imag)] for v in zr],
        "allpass_lag_s": core[3],
        "compensated_delay_s": T,
        "target_delay_s": float(target_delay),
        "delay_method": "lead" if m == 1 else "predict",
        "prediction_order": m,
        "pole_pattern": pole_pattern,
        "pole_radius_hz": float(radius),
        "hf_start_hz": hf_start,
        "max_hf_gain_db": max_hf_gain_db,
        "hf_gain_db": g_db,
        "hf_gain_at_hz": f_at,
        "equivalent_delay_ms": res.delay_ms,
        "residuals": res.as_dict(),
        # the placed (non-inverse) part Q, so it can be moved by hand or by auto_place
        "placed_zeros_rad_s": [[float(v.real), float(v.imag)] for v in qz],
        "placed_poles_rad_s": [[float(v.real), float(v.imag)] for v in qp],
    }
    if frf is not None:
        f_m, H_m = (np.asarray(a) for a in frf)
        C.info["residuals_measured"] = residuals(f_m, C.frf(f_m) * H_m, (lo, hi), target_delay).as_dict()
    return C

