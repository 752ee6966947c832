"""Feed-forward plus feedback for a displacement-controlled actuator, designed on an identified plant.

The model-based feed-forward/feedback class of the RTHS benchmark's
controllers: the command is

    u = F r + K (r - y)

with ``r`` the desired and ``y`` the measured displacement, ``F`` a causal
approximation of the inverse of the identified path ``P(s) = G(s) exp(-s tau)``
over the band, and ``K`` an outer PI loop (with a lag pole instead of a pure
integrator and a roll-off) on the tracking error.  The tracking error is
``(1 - P F) / (1 + P K) r``: the feedback divides what the feed-forward
misses by the loop's return difference, which is large at low frequency.

Design (everything on the identified plant, never on a model's truth)
---------------------------------------------------------------------
* ``F`` (:func:`design_feedforward`): a constant plus ``n`` Laguerre
  functions with pole ``2 pi f_a``, Tustin-discretized (their responses are
  evaluated at the warped frequencies, so the design is exact for the
  discrete filter), the coefficients minimizing the
  worst ``|P F - 1|`` over the band subject to ``|F| <= max_hf_gain`` from
  ``hf_start`` to Nyquist: a second-order cone program (cvxpy), exact for the
  discrete filter evaluated against the identified ``P`` (whose FRF is that of
  the sampled path).
* ``K`` (:func:`design_feedback`): ``kp (s + wi) / (s + wl)`` times a
  second-order roll-off at ``rolloff_hz``, discretized by Tustin; for each
  crossover of a grid, ``kp`` puts the loop's crossover there and ``wi`` a
  third of it; the highest crossover kept has, on the identified loop
  ``K P``, a phase margin of ``min_phase_margin`` and a gain margin of
  ``min_gain_margin``, and a crossover inside the fit's band.
* Margins (:func:`loop_margins`): gain and phase margins (python-control's
  ``stability_margins`` on the loop's frequency response over a dense grid),
  and the exact delay margin (:func:`rths_design.stability.delay_margin`) of
  the continuous loop ``K(s) G(s)``, reported beside the delay already in the
  loop (the fit's ``tau``): the headroom is their difference.

The result (:class:`FeedForwardFeedback`) exports as a filter bundle of two
filters (:meth:`FeedForwardFeedback.bundle_document`): the feed-forward
``act_cmd -> act_cmd`` and the feedback ``act_error -> act_cmd``, which the
runtime runs per sample (:mod:`rths_runtime.loops.actuator`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from rths_design.errors import InputError

__all__ = ["FeedForwardFeedback", "design_feedforward", "design_feedback", "loop_margins", "design_ffb",
           "laguerre_basis", "laguerre_sos", "closed_loop_model_margin", "FFB_HF_CEILING_DB", "N_TERMS"]

#: Laguerre functions of the feed-forward besides its constant (10 sections).  On the servo-hydraulic plant
#: (0-20 Hz, feedback crossover 12 Hz) 20 functions reach 0.29 dB / 1.9 deg at a 28 dB bound where 10 reach
#: 0.44 dB / 3.4 deg, the bound holding from the band's edge up (so no gain hides in the transition region).
N_TERMS = 20
#: Highest bound on the feed-forward's gain above the band (dB) the automatic trade-off of the feed-forward
#: plus feedback design may choose.  The desired displacement of an RTHS loop is computed, not measured: its
#: noise is the numerical substructure's response to the force sensor's, which falls with frequency.  On the
#: benchmark loop (El Centro, case 1) every criterion improves up to a 38 dB bound and the loop diverges at 40.
FFB_HF_CEILING_DB = 30.0
_STEP_DB = 2.0
_BISECT = 5


def _warped(f, fs):
    """The continuous frequency (rad/s) whose Tustin image at ``fs`` is ``f`` (Hz): ``2 fs tan(pi f / fs)``."""
    return 2.0 * fs * np.tan(np.pi * np.asarray(f, float) / fs)


def laguerre_basis(f, fs, pole, n):
    """Responses of 1 and the ``n`` Laguerre functions ``sqrt(2 p) / (s + p) ((s - p) / (s + p))^i``, discretized.

    Evaluated at the warped frequency, so each column is the exact response of
    the function's Tustin discretization at ``fs``.

    Parameters
    ----------
    f : array_like
        Frequencies, Hz.
    fs : float
        Loop rate, Hz.
    pole : float
        ``p``, rad/s.
    n : int
        Functions besides the constant.

    Returns
    -------
    ndarray, shape (len(f), n + 1), complex
    """
    s = 1j * _warped(f, fs)
    first = math.sqrt(2.0 * pole) / (s + pole)
    allpass = (s - pole) / (s + pole)
    return np.column_stack([np.ones_like(s)] + [first * allpass ** i for i in range(n)])


def laguerre_sos(coef, pole, fs):
    """Second-order sections of ``c0 + sum_i c_i L_i``, Tustin-discretized (:func:`laguerre_basis`).

    The continuous transfer function is factored in the normalized variable
    ``sigma = s / p``, where its numerator
    ``c0 (sigma + 1)^n + sqrt(2 / p) sum_i c_i (sigma - 1)^i (sigma + 1)^(n-1-i)``
    is well scaled; the n-fold pole ``-p`` is known exactly (never a root
    found); each root then maps by the bilinear transform.

    Parameters
    ----------
    coef : array_like
        ``[c0, c1, ..., cn]``.
    pole : float
        ``p``, rad/s.
    fs : float
        Loop rate, Hz.

    Returns
    -------
    ndarray, shape (ceil(n / 2), 6)
    """
    coef = np.asarray(coef, float)
    n = coef.size - 1
    up, down = np.poly1d([1.0, 1.0]), np.poly1d([1.0, -1.0])
    num = coef[0] * (up ** n).coeffs
    for i, ci in enumerate(coef[1:]):
        num = np.polyadd(num, math.sqrt(2.0 / pole) * ci * (down ** i * up ** (n - 1 - i)).coeffs)
    num = np.atleast_1d(np.trim_zeros(num, "f"))
    zeros = pole * np.roots(num)
    # H(s) = num(s / p) / (s / p + 1)^n = k prod(s - z) / prod(s + p), with k = num[0] p^(n - m)
    k = float(num[0]) * pole ** (n - (num.size - 1))
    zd, pd, kd = signal.bilinear_zpk(zeros, np.full(n, -pole), k, fs)
    return signal.zpk2sos(zd, pd, kd)


def design_feedforward(plant, fs, band, *, max_hf_gain_db=30.0, hf_start=None, pole_hz=40.0, n_terms=N_TERMS,
                       n_grid=200, feedback=None):
    """The feed-forward ``F``: minimax ``|(1 - P F) / (1 + P K)|`` over the band, ``|F|`` bounded above ``hf_start``.

    Parameters
    ----------
    plant : DelayedPlant
        The identified path (its ``frequency_response`` is the sampled path's FRF).
    fs : float
        Loop rate, Hz.
    band : (float, float)
        Band, Hz.
    max_hf_gain_db : float
        Bound on ``|F|`` from ``hf_start`` to Nyquist, dB.
    hf_start : float, optional
        Where the bound starts, Hz (default twice the band's upper edge).
    pole_hz : float
        Laguerre pole, Hz.
    n_terms : int
        Laguerre functions besides the constant.
    n_grid : int
        Band frequencies.
    feedback : ndarray, optional
        SOS of the loop's ``K``: the error minimized is then the closed
        loop's tracking error ``(1 - P F) / (1 + P K)`` (without it, ``K = 0``).

    Returns
    -------
    sos : ndarray
        Second-order sections of ``F``.
    info : dict
        ``worst_error`` (the worst tracking error over the band, a fraction of ``r``), ``hf_gain_db``,
        ``max_hf_gain_db``, ``hf_start``, ``pole_hz``, ``n_terms``.
    """
    import cvxpy as cp

    lo, hi = float(band[0]), float(band[1])
    hf_start = 2.0 * hi if hf_start is None else float(hf_start)
    if not (0.0 <= lo < hi < hf_start < fs / 2):
        raise InputError(f"band {band!r} and hf_start {hf_start!r} Hz must satisfy 0 <= lo < hi < hf_start < fs/2")
    pole = 2.0 * math.pi * pole_hz
    fb = np.linspace(lo, hi, n_grid)
    # the bound holds from the band's edge up: the transition region below hf_start included
    fh = np.concatenate([np.linspace(hi, hf_start, 60, endpoint=False), np.geomspace(hf_start, 0.999 * fs / 2, 300)])
    p = plant.frequency_response(fb)
    s = np.ones_like(p)
    if feedback is not None:
        _, k = signal.sosfreqz(feedback, worN=fb, fs=fs)
        s = 1.0 / (1.0 + p * k)
    W = (s * p)[:, None] * laguerre_basis(fb, fs, pole, n_terms)
    H = laguerre_basis(fh, fs, pole, n_terms)
    c = cp.Variable(n_terms + 1)
    worst = cp.Variable()
    fmax = 10.0 ** (max_hf_gain_db / 20.0)
    cons = [cp.norm(cp.vstack([W.real @ c - s.real, W.imag @ c - s.imag]), 2, axis=0) <= worst,
            cp.norm(cp.vstack([H.real @ c, H.imag @ c]), 2, axis=0) <= fmax]
    cp.Problem(cp.Minimize(worst), cons).solve()
    if c.value is None:
        raise InputError(f"feed-forward: the design problem has no solution (bound {max_hf_gain_db:g} dB above "
                         f"{hf_start:g} Hz)")
    sos = laguerre_sos(np.asarray(c.value, float), pole, fs)
    fd = np.geomspace(hf_start, 0.999 * fs / 2, 2000)
    _, h = signal.sosfreqz(sos, worN=fd, fs=fs)
    return sos, {"worst_error": float(worst.value), "hf_gain_db": float(20 * np.log10(np.abs(h).max())),
                 "max_hf_gain_db": float(max_hf_gain_db), "hf_start": hf_start, "pole_hz": float(pole_hz),
                 "n_terms": int(n_terms)}


def _pi_tf(kp, wi, wl, wr):
    """Continuous ``kp (s + wi) / (s + wl) * wr^2 / (s^2 + 2 0.7 wr s + wr^2)`` as (num, den)."""
    num = kp * wr ** 2 * np.array([1.0, wi])
    den = np.polymul([1.0, wl], [1.0, 1.4 * wr, wr ** 2])
    return num, den


def _tustin_sos(num, den, fs):
    nd, dd, _ = signal.cont2discrete((num, den), 1.0 / fs, method="bilinear")
    return signal.tf2sos(np.ravel(nd), np.ravel(dd))


def loop_margins(plant, num, den, fs, f_max=None):
    """Gain, phase and delay margins of the loop ``K P`` closed around ``P``.

    Parameters
    ----------
    plant : DelayedPlant
        Identified path.
    num, den : array_like
        Continuous ``K(s)``; the loop's frequency response uses its Tustin
        discretization at ``fs``.
    fs : float
        Loop rate, Hz.
    f_max : float, optional
        Highest frequency of the grid, Hz (default Nyquist).

    Returns
    -------
    dict
        ``gain_margin_db``, ``phase_margin_deg``, ``crossover_hz`` (python-control's
        ``stability_margins`` on the frequency response), ``delay_margin_ms``
        (exact, :func:`rths_design.stability.delay_margin` of ``K(s) G(s)``),
        ``loop_delay_ms`` (the fit's ``tau``), ``headroom_ms``.
    """
    import control

    from rths_design.stability import delay_margin

    f = np.geomspace(0.01, f_max or 0.999 * fs / 2, 6000)
    nd, dd, _ = signal.cont2discrete((num, den), 1.0 / fs, method="bilinear")
    _, k = signal.freqz(np.ravel(nd), np.ravel(dd), worN=f, fs=fs)
    L = k * plant.frequency_response(f)
    frd = control.frd(L, 2 * np.pi * f)
    gm, pm, _, wpc, wgc, _ = control.stability_margins(frd)
    Lc = control.tf(num, den) * plant.tf
    dm = delay_margin(Lc)
    tau = float(plant.delay)
    return {"gain_margin_db": float(20 * np.log10(gm)) if np.isfinite(gm) else math.inf,
            "phase_margin_deg": float(pm), "crossover_hz": float(wgc / 2 / np.pi),
            "phase_crossover_hz": float(wpc / 2 / np.pi) if np.isfinite(wpc) else math.nan,
            "delay_margin_ms": 1e3 * float(dm.tau), "loop_delay_ms": 1e3 * tau,
            "headroom_ms": 1e3 * (float(dm.tau) - tau)}


def design_feedback(plant, fs, *, min_phase_margin=50.0, min_gain_margin=6.0, lag_hz=0.02, rolloff_hz=150.0,
                    crossovers=None):
    """The outer loop ``K``: the highest crossover of the grid meeting the margins on the identified loop.

    Parameters
    ----------
    plant : DelayedPlant
        Identified path.
    fs : float
        Loop rate, Hz.
    min_phase_margin : float
        Degrees.
    min_gain_margin : float
        dB.
    lag_hz : float
        The lag pole (instead of an integrator), Hz.
    rolloff_hz : float
        Corner of the second-order roll-off, Hz.
    crossovers : sequence of float, optional
        Candidate crossovers, Hz (default 0.5 to 20 Hz, never above the fit's band).

    Returns
    -------
    sos : ndarray
        ``K`` discretized (Tustin).
    info : dict
        ``kp``, ``wi`` (rad/s), ``lag_hz``, ``rolloff_hz``, ``num``, ``den``
        (continuous) and the margins (:func:`loop_margins`).

    Raises
    ------
    InputError
        No candidate meets the margins.
    """
    top = min(20.0, float(plant.band[1]))
    grid = np.geomspace(0.5, top, 16) if crossovers is None else np.asarray(crossovers, float)
    best = None
    wl, wr = 2 * np.pi * lag_hz, 2 * np.pi * rolloff_hz
    for fc in grid:
        wc = 2 * np.pi * fc
        wi = wc / 3.0
        _, k1 = signal.freqs(*_pi_tf(1.0, wi, wl, wr), worN=[wc])
        kp = 1.0 / abs(k1[0] * plant.frequency_response([fc])[0])
        num, den = _pi_tf(kp, wi, wl, wr)
        m = loop_margins(plant, num, den, fs)
        if m["phase_margin_deg"] >= min_phase_margin and m["gain_margin_db"] >= min_gain_margin \
                and m["headroom_ms"] > 0 and m["crossover_hz"] <= top:
            best = (fc, kp, wi, num, den, m)
    if best is None:
        raise InputError(f"feedback: no crossover in {grid[0]:.3g}-{grid[-1]:.3g} Hz gives {min_phase_margin:g} deg "
                         f"and {min_gain_margin:g} dB of margin on the identified loop")
    fc, kp, wi, num, den, m = best
    info = {"kp": float(kp), "wi": float(wi), "ki": float(kp * wi), "lag_hz": float(lag_hz),
            "rolloff_hz": float(rolloff_hz), "num": num.tolist(), "den": den.tolist(), "target_crossover_hz": fc}
    info.update(m)
    return _tustin_sos(num, den, fs), info


@dataclass
class FeedForwardFeedback:
    """A designed feed-forward plus feedback compensator (see the module docstring).

    Attributes
    ----------
    fs : float
        Loop rate, Hz.
    band : (float, float)
        Band, Hz.
    feedforward : ndarray
        SOS of ``F``.
    feedback : ndarray
        SOS of ``K``.
    info : dict
        ``feedforward`` and ``feedback`` design details, ``margins`` and the
        ``predicted`` closed-loop errors over the band on the identified
        plant (``gain_db``, ``phase_deg``: worst; ``tolerance_met``).
    """

    fs: float
    band: tuple
    feedforward: np.ndarray
    feedback: np.ndarray
    info: dict = field(default_factory=dict)

    def tracking_frf(self, plant, f):
        """Predicted ``y / r = P (F + K) / (1 + P K)`` at ``f`` (Hz) on ``plant``."""
        _, hf = signal.sosfreqz(self.feedforward, worN=np.asarray(f, float), fs=self.fs)
        _, hk = signal.sosfreqz(self.feedback, worN=np.asarray(f, float), fs=self.fs)
        p = plant.frequency_response(f)
        return p * (hf + hk) / (1.0 + p * hk)

    def bundle_document(self, provenance=None):
        """The sealed filter bundle: ``act_cmd`` (feed-forward) and ``act_feedback`` (``act_error -> act_cmd``).

        Parameters
        ----------
        provenance : dict, optional
            Top-level provenance (fit file, record, the choice of design, ...).

        Returns
        -------
        dict
        """
        from rths_design.compensation.export import compensator_bundle
        from rths_runtime.jsonio import jsonable

        def entry(sos, src, part):
            design = dict(self.info[part], tolerance=self.info.get("tolerance"), method="feedforward+feedback")
            return {"sos": [[float(v) for v in row] for row in sos], "input": {"name": src, "unit": "m"},
                    "output": {"name": "act_cmd", "unit": "m"},
                    "provenance": jsonable({"design": design}, nonfinite=str)}

        prov = {"method": "feedforward+feedback", "band_hz": list(self.band), "margins": self.info["margins"],
                "predicted": self.info["predicted"], "tolerance": self.info.get("tolerance"),
                "tradeoff": self.info.get("tradeoff")}
        prov.update(provenance or {})
        return compensator_bundle({"act_cmd": entry(self.feedforward, "act_cmd", "feedforward"),
                                   "act_feedback": entry(self.feedback, "act_error", "feedback")},
                                  self.fs, prov)


def closed_loop_model_margin(fit_errors, sensitivity, band):
    """How far the fit's own error can move the predicted closed loop: ``max |S| |P / P_fit - 1|`` over the band.

    The closed loop ``T = P (F + K) / (1 + P K)`` moves, to first order, by
    ``dT / T = S dP / P`` (``S = 1 / (1 + P K)``): the fit's relative error at
    each frequency, weighted by the loop's sensitivity there.

    Parameters
    ----------
    fit_errors : dict or None
        The fit report's ``errors`` (``freq_hz``, ``gain_db``, ``phase_deg``: model over data).
    sensitivity : callable
        ``f_hz -> S`` of the designed loop on the fit.
    band : (float, float)
        Band, Hz.

    Returns
    -------
    (float, float, str) or None
        Gain (dB) and phase (deg) margins and what they were taken over; None without ``fit_errors`` points
        in the band.
    """
    if not isinstance(fit_errors, dict):
        return None
    f = np.asarray(fit_errors.get("freq_hz", []), float)
    inside = (f >= band[0]) & (f <= band[1])
    if inside.sum() < 2:
        return None
    ratio = 10.0 ** (np.asarray(fit_errors["gain_db"], float)[inside] / 20.0) \
        * np.exp(1j * np.radians(np.asarray(fit_errors["phase_deg"], float)[inside]))
    d = float(np.max(np.abs(sensitivity(f[inside])) * np.abs(1.0 / ratio - 1.0)))
    return (float(20 * np.log10(1.0 + d)), float(np.degrees(np.arcsin(min(1.0, d)))),
            f"the fit's error at {int(inside.sum())} points of the band, times |S|")


def design_ffb(plant, fs, band, *, tolerance=(0.5, 3.0), max_hf_gain_db=None, hf_ceiling_db=FFB_HF_CEILING_DB,
               hf_start=None, n_terms=N_TERMS, **feedback_options):
    """Design ``K`` then ``F`` on the identified ``plant``, with the automatic trade-off, and gate the prediction.

    Without ``max_hf_gain_db`` the feed-forward's bound is the least in
    ``[0, hf_ceiling_db]`` (a 2 dB grid, then bisection) whose predicted
    closed-loop band error plus the fit's margin
    (:func:`closed_loop_model_margin`; the fit report's largest errors when it
    has no per-frequency errors) meets the tolerance; when none does, the best
    reached.  The prediction is :func:`rths_design.compensation.verify.residuals`
    of ``y / r`` over the band, as the feed-forward-only design's.

    Parameters
    ----------
    plant : DelayedPlant
        Identified path (``act_cmd -> act_pos``).
    fs : float
        Loop rate, Hz.
    band : (float, float)
        Band, Hz.
    tolerance : (float, float)
        dB and degrees the predicted closed-loop error must meet over the band.
    max_hf_gain_db : float, optional
        The user's bound on ``|F|`` from the band's edge up, dB (None: the automatic trade-off).
    hf_ceiling_db : float
        Highest bound the automatic trade-off may choose, dB.
    hf_start : float, optional
        :func:`design_feedforward`'s ``hf_start``.
    n_terms : int
        Laguerre functions of ``F``.
    **feedback_options
        Passed to :func:`design_feedback`.

    Returns
    -------
    FeedForwardFeedback
        ``info["tolerance"]`` is the record the bundle keeps (as the feed-forward-only design's), ``info["front"]``
        the bounds tried.

    Raises
    ------
    InputError
        No feedback meets the margins, or the loop's phase crossover (where its gain margin is) lies beyond
        the fit's band.
    """
    from rths_design.compensation.verify import band_grid, residuals

    fb, fb_info = design_feedback(plant, fs, **feedback_options)
    top, wpc = float(plant.band[1]), fb_info.get("phase_crossover_hz", math.nan)
    if math.isfinite(wpc) and wpc > top:
        raise InputError(f"feedback: the loop's phase crossover {wpc:.1f} Hz, where its gain margin is, lies beyond "
                         f"the fit's band (up to {top:g} Hz): refit up to at least {math.ceil(1.25 * wpc)} Hz")
    lo, hi = float(band[0]), float(band[1])
    tol = (float(tolerance[0]), float(tolerance[1]))
    f = band_grid((lo, hi), 400)
    p = plant.frequency_response(f)

    def sens(fr):
        _, k = signal.sosfreqz(fb, worN=np.asarray(fr, float), fs=fs)
        return 1.0 / (1.0 + plant.frequency_response(fr) * k)

    m = closed_loop_model_margin(plant.report.get("errors"), sens, (lo, hi))
    if m is None:
        m = (max(0.0, float(plant.report.get("max_db") or 0.0)), max(0.0, float(plant.report.get("max_deg") or 0.0)),
             "the fit's largest error over its band")
    _, k = signal.sosfreqz(fb, worN=f, fs=fs)
    cache = {}

    def at(bound):
        key = round(float(bound), 6)
        if key not in cache:
            ff, ff_info = design_feedforward(plant, fs, (lo, hi), max_hf_gain_db=bound, hf_start=hf_start,
                                             feedback=fb, n_terms=n_terms)
            _, hf = signal.sosfreqz(ff, worN=f, fs=fs)
            res = residuals(f, p * (hf + k) / (1.0 + p * k), (lo, hi))
            meets = res.gain_db + m[0] <= tol[0] and res.phase_deg + m[1] <= tol[1]
            cache[key] = (ff, ff_info, res, meets)
        return cache[key]

    if max_hf_gain_db is not None:
        bound, source = float(max_hf_gain_db), "user"
    else:
        source, bound, prev = "automatic", None, None
        for b in list(np.arange(0.0, hf_ceiling_db, _STEP_DB)) + [float(hf_ceiling_db)]:
            if at(b)[3]:
                bound = float(b)
                if prev is not None:
                    a = prev
                    for _ in range(_BISECT):
                        mid = 0.5 * (a + bound)
                        a, bound = (a, mid) if at(mid)[3] else (mid, bound)
                break
            prev = b
        if bound is None:  # the best reached up to the ceiling
            bound = min(cache, key=lambda b: (max(cache[b][2].gain_db / tol[0], cache[b][2].phase_deg / tol[1]), b))
    ff, ff_info, res, met = at(bound)
    out = FeedForwardFeedback(float(fs), (lo, hi), ff, fb)
    margins = {key: fb_info[key] for key in ("gain_margin_db", "phase_margin_deg", "crossover_hz", "delay_margin_ms",
                                             "loop_delay_ms", "headroom_ms")}
    margins["phase_crossover_hz"] = wpc
    predicted = {"gain_db": res.gain_db, "phase_deg": res.phase_deg, "delay_ms": res.delay_ms,
                 "worst_error": res.worst_error}
    front = [{"bound_db": b, "hf_gain_db": v[1]["hf_gain_db"], "gain_db": v[2].gain_db, "phase_deg": v[2].phase_deg,
              "delay_ms": v[2].delay_ms, "meets": bool(v[3]), "method": "feedforward+feedback"}
             for b, v in sorted(cache.items())]
    record = {"gain_db": tol[0], "phase_deg": tol[1], "band_hz": [lo, hi], "predicted": predicted,
              "on": "closed loop (feed-forward plus feedback) on the fitted plant",
              "model_margin": {"gain_db": m[0], "phase_deg": m[1], "over": m[2]},
              "met": bool(met), "accepted": False}
    out.info = {"feedforward": ff_info, "feedback": fb_info, "margins": margins,
                "predicted": dict(predicted, tolerance=list(tol), tolerance_met=bool(met)),
                "tolerance": record,
                "tradeoff": {"bound_source": source, "bound_db": bound, "ceiling_db": float(hf_ceiling_db)
                             if source == "automatic" else bound, "front": front}}
    return out
