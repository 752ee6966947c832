"""Rational (continuous-time) transfer-function fits of FRFs, with pure delay.

Model, for each output ``i`` (common poles across outputs)::

    H_i(s) = N_i(s) / D(s) * exp(-s tau),   deg N_i = n_zeros, deg D = n_poles

fitted over a band to minimize ``sum |w (H_model - H_meas)|^2`` with weights
``w = 1 / sqrt(variance)`` (inverse-variance: the maximum-likelihood criterion
for the complex Gaussian errors of the estimate; ``variance`` follows from the
coherence for Welch FRFs).

Algorithm
---------
1. Linearized start: Sanathanan-Koerner iterations (Levy's linearization
   reweighted by the previous denominator) on frequencies scaled by the
   band's upper edge, for a fixed delay; with ``delay="auto"`` a coarse grid
   of delays is scanned with this linear step.
2. Unstable start poles are reflected into the left half-plane.  With
   ``n_starts > 1`` several delay starts (local minima of the scan) and a
   second start with real poles spread over the band are refined, and the
   lowest cost wins.
3. Nonlinear least squares (scipy.optimize.least_squares) over the poles and
   the delay, with the numerators eliminated by linear least squares
   (variable projection).  The denominator is a product of quadratics
   ``s^2 + a s + b`` (and one ``s + c`` for odd orders) with ``a, b, c > 0``
   parameterized by their logarithms, so every pole stays in the open left
   half-plane throughout.

Why the delay form: a delay fitted with poles and zeros only shows up as
right-half-plane zeros near ``2 / tau`` (the Pade zero), and the inverse of
such a fit is unstable.  Without a delay term the report says so
(``report["hint"]``) and estimates the absorbed delay.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from rths_design.errors import InputError
from rths_design.sysid._rational import delay_starts, refine, spread_den, unscale
from rths_design.sysid.frf import FRF
from rths_design.sysid.plant import DelayedPlant

__all__ = ["RationalFit", "fit_frf"]


def _fmt_roots(roots):
    return ", ".join(f"{r.real:.4g}{r.imag:+.4g}j" if r.imag else f"{r.real:.4g}" for r in roots)


# --------------------------------------------------------------------------
# the fitter
# --------------------------------------------------------------------------
@dataclass(kw_only=True, eq=False)
class RationalFit:
    """Fit ``N(s)/D(s) exp(-s tau)`` to an FRF (scikit-learn style).

    Parameters
    ----------
    n_zeros : int
        Numerator degree (``0 <= n_zeros <= n_poles``).
    n_poles : int
        Denominator degree (>= 0; 0 with ``delay="auto"`` is a gain-and-delay
        fit, the usual model of a sensor path).
    band : (float, float), optional
        Band of the fit, Hz; default the whole FRF.
    delay : None, "auto" or float
        ``None``/"none": no delay term; a float: fixed delay (s); ``"auto"``:
        estimated in ``[0, max_delay]``.
    max_delay : float
        Upper bound of the estimated delay, s (default 0.05).
    weighting : {"variance", "relative", "none"}
        ``1/sqrt(variance)`` (falls back to ``relative`` when the FRF has no
        variance), ``1/|H|`` (fits relative error, i.e. dB and phase), or 1.
    sk_iterations : int
        Sanathanan-Koerner iterations of the linear start.
    max_nfev : int
        Evaluation budget of the nonlinear refinement (0 skips it).
    n_starts : int
        Number of delay starts (default 1: the best grid point only).  With
        ``delay="auto"`` the nonlinear refinement starts from the
        ``n_starts`` best local minima of the delay scan; with
        ``n_starts > 1`` each start is refined both from the linearized
        denominator and from real poles spread over the band, and the lowest
        cost is kept.  The cost is multimodal in the delay when a servo's
        phase and a delay trade off, and the linearized start can put a
        lightly damped pair where the data have an integrator; order
        selection (:func:`scan_orders`) compares costs and needs the best fit
        of each order.

    Attributes
    ----------
    results_ : list of DelayedPlant
        One per output (common poles and delay).
    result_ : DelayedPlant
        ``results_[0]``.
    """

    n_zeros: int
    n_poles: int
    band: tuple | None = None
    delay: float | str | None = None
    max_delay: float = 0.05
    weighting: str = "variance"
    sk_iterations: int = 12
    max_nfev: int = 400
    n_starts: int = 1

    # -- checks --------------------------------------------------------------
    def _check(self, frf, outputs):
        if not isinstance(frf, FRF):
            raise InputError(f"fit needs an FRF object, got {type(frf).__name__}")
        m, n = self.n_zeros, self.n_poles
        if int(n) != n or n < 0:
            raise InputError(f"n_poles must be an integer >= 0, got {n}")
        if int(m) != m or not 0 <= m <= n:
            raise InputError(f"n_zeros must be an integer in 0..n_poles={n}, got {m}")
        if isinstance(self.n_starts, bool) or int(self.n_starts) != self.n_starts or self.n_starts < 1:
            raise InputError(f"n_starts must be an integer >= 1, got {self.n_starts!r}")
        if self.weighting not in ("variance", "relative", "none"):
            raise InputError(f"weighting must be 'variance', 'relative' or 'none', got {self.weighting!r}")
        delay = self.delay
        if isinstance(delay, str):
            if delay.lower() == "none":
                delay = None
            elif delay.lower() != "auto":
                raise InputError(f"delay must be None, 'auto' or seconds, got {delay!r}")
            else:
                delay = "auto"
        elif delay is not None:
            delay = float(delay)
            if not np.isfinite(delay) or delay < 0:
                raise InputError(f"delay must be a non-negative number of seconds, got {delay}")
        sel = frf.select(outputs=outputs, band=self.band)
        if np.any(sel.freq <= 0):
            sel = sel.select(band=(np.min(sel.freq[sel.freq > 0]), sel.freq[-1]))
        n_par = (int(m) + 1) * sel.n_outputs + int(n) + (1 if delay == "auto" else 0)
        if n_par > sel.freq.size:
            raise InputError(f"the fit has {n_par} parameters but the band has only {sel.freq.size} "
                             "frequency points")
        if not np.all(np.isfinite(sel.response)):
            raise InputError("the FRF contains NaN or inf in the band")
        return sel, delay

    def _weights(self, frf):
        mag = np.abs(frf.response)
        mag = np.where(mag > 0, mag, np.max(mag) if np.max(mag) > 0 else 1.0)
        if self.weighting == "none":
            return np.ones_like(mag)
        if self.weighting == "variance" and frf.variance is not None:
            var = np.where(np.isfinite(frf.variance), frf.variance, np.inf)
            # A floor keeps a perfectly coherent point from taking all the weight.
            var = np.maximum(var, (1e-6 * mag) ** 2)
            return 1.0 / np.sqrt(var)
        return 1.0 / mag

    # -- fit -----------------------------------------------------------------
    def fit(self, frf, outputs=None):
        """Fit the FRF (all outputs, or ``outputs``) with common poles.

        Parameters
        ----------
        frf : FRF
            Measured response.
        outputs : str or list, optional
            Outputs to fit; default all.

        Returns
        -------
        self
        """
        t0 = time.perf_counter()
        sel, delay = self._check(frf, outputs)
        w0 = 2.0 * np.pi * sel.freq[-1]  # frequency scale: band edge -> 1
        s = 1j * sel.omega / w0
        h = sel.response
        wt = self._weights(sel)
        m, n = int(self.n_zeros), int(self.n_poles)
        tau_max = float(self.max_delay)

        if delay == "auto":
            starts = delay_starts(s, h, wt, m, n, w0, tau_max, int(self.n_starts), self.sk_iterations)
        else:
            starts = [0.0 if delay is None else delay]
        # With several starts, each delay start is also refined from real
        # poles spread over the band: the linearized start can place a
        # lightly damped pair where the data have an integrator.
        dens = [None] if self.n_starts == 1 or n == 0 else [None, spread_den(s, n)]
        best = None
        for tau0 in starts:
            for den0 in dens:
                trial = refine(s, h, wt, m, n, tau0, w0, delay == "auto", tau_max, den0, self.sk_iterations,
                               self.max_nfev)
                if best is None or trial[0] < best[0]:
                    best = trial
        cost, den, nums, tau_n = best
        tau = float(tau_n / w0)
        elapsed = time.perf_counter() - t0
        self.results_ = [self._result(sel, i, nums[i], den, w0, tau, delay, cost, elapsed)
                         for i in range(sel.n_outputs)]
        self.result_ = self.results_[0]
        return self

    def _result(self, sel, i, num_n, den_n, w0, tau, delay_mode, cost, elapsed):
        import control

        # Undo the frequency scaling: coefficient of s^k is c_k / w0^k.
        num = unscale(num_n, w0)
        den = unscale(den_n, w0)
        num, den = num / den[0], den / den[0]
        tf = control.tf(num, den)
        res = DelayedPlant(tf, tau, (float(sel.freq[0]), float(sel.freq[-1])), {}, sel.input, sel.outputs[i])
        model = res.frequency_response(sel.freq)
        ratio = model / sel.response[i]
        err_db = 20.0 * np.log10(np.abs(ratio))
        err_deg = np.degrees(np.angle(ratio))
        zeros = res.zeros
        rhp = zeros[zeros.real >= 0]
        # Delay an all-pass built from the RHP zeros would stand for: its group
        # delay at DC, sum of 2 Re(z) / |z|^2 (2 / z for a real zero, the Pade
        # zero of exp(-s tau)).
        implied = float(np.sum(2.0 * rhp.real / np.abs(rhp) ** 2)) if rhp.size else 0.0
        hint = ""
        if rhp.size and delay_mode is None:
            hint = (f"right-half-plane zeros {_fmt_roots(rhp)} rad/s look like an absorbed delay of about "
                    f"{implied * 1e3:.3g} ms (sum of 2 Re z / |z|^2); the inverse of this fit is unstable: "
                    "refit with delay='auto'")
        elif rhp.size:
            hint = "right-half-plane zeros remain with the delay term: the rational part is non-minimum-phase"
        res.report.update({
            "rms_db": float(np.sqrt(np.mean(err_db ** 2))), "max_db": float(np.max(np.abs(err_db))),
            "rms_deg": float(np.sqrt(np.mean(err_deg ** 2))), "max_deg": float(np.max(np.abs(err_deg))),
            "poles": res.poles, "zeros": zeros, "dc_gain": float(np.real(np.polyval(num, 0) / np.polyval(den, 0)))
            if den[-1] != 0 else float("inf"),
            "delay": tau, "delay_mode": "none" if delay_mode is None else
            ("auto" if delay_mode == "auto" else "fixed"),
            "minimum_phase": bool(not rhp.size), "rhp_zeros": rhp, "implied_delay": implied, "hint": hint,
            "n_points": int(sel.freq.size), "n_zeros": int(self.n_zeros), "n_poles": int(self.n_poles),
            "band": [float(sel.freq[0]), float(sel.freq[-1])], "weighting": self.weighting,
            "cost": cost, "time_s": elapsed,
            # signed model / data error at each fitted frequency: what a design over a sub-band may rely on
            "errors": {"freq_hz": sel.freq.tolist(), "gain_db": err_db.tolist(), "phase_deg": err_deg.tolist()},
        })
        return res


def fit_frf(frf, n_zeros, n_poles, **kwargs):
    """Shortcut: ``RationalFit(n_zeros=..., n_poles=..., **kwargs).fit(frf)``.

    Parameters
    ----------
    frf : FRF
        Measured response.
    n_zeros, n_poles : int
        Numerator and denominator degrees.
    **kwargs :
        ``outputs`` for :meth:`RationalFit.fit`, the rest for :class:`RationalFit`.

    Returns
    -------
    DelayedPlant or list of DelayedPlant
        One result for a single-output FRF, else one per output.
    """
    outputs = kwargs.pop("outputs", None)
    fitter = RationalFit(n_zeros=n_zeros, n_poles=n_poles, **kwargs).fit(frf, outputs)
    return fitter.result_ if len(fitter.results_) == 1 else fitter.results_
