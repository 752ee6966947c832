"""Discretization of compensators into second-order sections.

Methods (``T = 1/fs``):

* ``"tustin"``: ``s = K (z - 1)/(z + 1)`` with ``K = w0 / tan(w0 T / 2)``
  (pre-warped so the discrete response equals the continuous one exactly at
  ``prewarp_hz``, by default the band's upper edge); ``K = 2/T`` without
  pre-warping (``prewarp_hz=0``).
* ``"matched"``: poles and zeros mapped by ``z = exp(s T)``, the zeros a
  strictly proper ``C`` lacks placed at ``z = -1``, gain matched at DC.
* ``"foh"``: first-order (triangle) hold equivalent, via the state space
  (``scipy.signal.cont2discrete``); poles map exactly, zeros come from the
  discrete Rosenbrock pencil, gain matched at DC.
* ``"zoh"``: zero-order hold.  It adds about half a sample of lag and
  distorts the band of a compensator, so it is refused unless
  ``allow_zoh=True``.

The result is always in second-order sections (``scipy.signal.sosfilt``
convention).  The deviation of the discrete from the continuous response over
the band is computed and reported: largest gain error (dB), phase error
(degrees) and relative complex error ``|C_d(e^{jwT}) / C(jw) - 1|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from rths_design.compensation.plant import cascade_realization, ss_zpk
from rths_design.compensation.verify import band_grid
from rths_design.errors import InputError
from rths_design.sysid.plant import real_poly_roots, zpk_eval

__all__ = ["METHODS", "DiscreteCompensator", "discretize", "deviation"]

METHODS = ("tustin", "matched", "foh", "zoh")


@dataclass
class DiscreteCompensator:
    """A discrete compensator in second-order sections.

    Attributes
    ----------
    sos : ndarray, shape (n_sections, 6)
        Sections, ``scipy.signal.sosfilt`` convention.
    fs : float
        Sample rate, Hz.
    method : str
        How it was obtained (``"tustin"``, ``"matched"``, ``"foh"``,
        ``"zoh"``, ``"convex-discrete"``).
    info : dict
        Design facts and the band deviation (plain JSON).
    """

    sos: np.ndarray
    fs: float
    method: str
    info: dict = field(default_factory=dict)

    def frf(self, f_hz):
        """``C_d(exp(j 2 pi f / fs))`` at ``f_hz`` (Hz).

        Parameters
        ----------
        f_hz : float or array_like of float
            Frequencies, Hz (any value; the response is periodic in ``fs``).

        Returns
        -------
        numpy.ndarray of complex
            Frequency response, one value per frequency, in the
            compensator's output-per-input units.
        """
        _, h = signal.sosfreqz(self.sos, worN=np.asarray(f_hz, float), fs=self.fs)
        return h

    @property
    def poles(self):
        """Poles in the z-plane."""
        return signal.sos2zpk(self.sos)[1]

    def is_stable(self):
        """True when every pole lies strictly inside the unit circle."""
        return bool(np.all(np.abs(self.poles) < 1.0))

    def sos_list(self):
        """Sections as plain nested lists of floats (for the bundle)."""
        return [[float(v) for v in row] for row in self.sos]


def deviation(C, D, band, n=200):
    """Deviation of the discrete ``D`` from the continuous ``C`` over ``band`` (Hz).

    Parameters
    ----------
    C : Compensator
        Continuous design (anything with ``frf(f_hz)`` returning ``C(j 2 pi f)``).
    D : DiscreteCompensator
        Its discretization (anything with ``frf(f_hz)`` on the unit circle).
    band : (float, float)
        Band edges ``(lo, hi)``, Hz; compared on :func:`band_grid`, which
        excludes DC.
    n : int
        Number of linearly spaced comparison frequencies.

    Returns
    -------
    dict
        ``gain_db`` (largest ``|20 log10 |D/C||``), ``phase_deg`` (largest
        ``|angle(D/C)|``, degrees), ``relative`` (largest ``|D/C - 1|``).
    """
    f = band_grid(band, n)
    r = D.frf(f) / C.frf(f)
    return {
        "gain_db": float(np.max(np.abs(20 * np.log10(np.abs(r))))),
        "phase_deg": float(np.max(np.abs(np.degrees(np.angle(r))))),
        "relative": float(np.max(np.abs(r - 1.0))),
    }


def _dc_gain_match(zd, pd, c_dc):
    shape = zpk_eval(zd, pd, 1.0, 1.0)
    return float(np.real(c_dc / shape))


def _tustin(C, fs, prewarp_hz):
    if prewarp_hz:
        w0 = 2 * np.pi * prewarp_hz
        fs_eff = w0 / math.tan(w0 / (2 * fs)) / 2.0
    else:
        fs_eff = fs
    return signal.bilinear_zpk(C.z, C.p, C.k, fs_eff)


def _matched(C, fs):
    zd = np.exp(np.asarray(C.z) / fs)
    pd = np.exp(np.asarray(C.p) / fs)
    extra = len(C.p) - len(C.z)
    zd = np.r_[zd, -np.ones(max(extra, 0))]
    return zd, pd, _dc_gain_match(zd, pd, zpk_eval(C.z, C.p, C.k, 0.0))


def _hold(C, fs, method):
    A, B = cascade_realization(C.p)
    n = A.shape[0]
    # Output map of C in the cascade basis: solve for (c, d) from C's response at n + 1 points.
    s_pts = 2j * np.pi * np.geomspace(0.05, 5.0, n + 1) * (np.abs(C.p).max() / (2 * np.pi))
    phi = np.linalg.solve(s_pts[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (s_pts.size, n, 1)))[:, :, 0]
    M = np.hstack([phi, np.ones((s_pts.size, 1))])
    h = zpk_eval(C.z, C.p, C.k, s_pts)
    x = np.linalg.lstsq(np.vstack([M.real, M.imag]), np.r_[h.real, h.imag], rcond=None)[0]
    c, d = x[:n][None, :], np.array([[x[n]]])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, c, d), 1.0 / fs, method=method)
    zd, pd, _ = ss_zpk(Ad, Bd, Cd, Dd, s_ref=np.exp(2j * np.pi * 0.01))
    # the pencil can miss zeros at the origin of z; pad so that counts match
    m = max(zd.size, pd.size)
    zd = np.r_[zd, np.zeros(m - zd.size)]
    c_dc = zpk_eval(C.z, C.p, C.k, 0.0)
    return zd, pd, _dc_gain_match(zd, pd, c_dc)


def discretize(C, fs, band, *, method="tustin", prewarp_hz=None, allow_zoh=False):
    """Discretize a continuous :class:`~rths_design.compensation.verify.Compensator` into sections.

    Parameters
    ----------
    C : Compensator
        Continuous compensator (stable poles).
    fs : float
        Sample rate, Hz.
    band : (float, float)
        Band over which the deviation is reported, Hz (below Nyquist).
    method : {"tustin", "matched", "foh", "zoh"}
        See the module notes.
    prewarp_hz : float, optional
        Tustin pre-warping frequency, Hz (default: the band's upper edge;
        0 for none).
    allow_zoh : bool
        Required to use ``"zoh"``.

    Returns
    -------
    DiscreteCompensator
        ``info["deviation"]`` holds the band deviation from ``C``.

    Raises
    ------
    InputError
        Unknown method, zoh without ``allow_zoh``, band past Nyquist, or a
        prewarp frequency at or past Nyquist.
    """
    if method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "zoh" and not allow_zoh:
        raise InputError("method 'zoh' is refused for a compensator: a zero-order hold adds half a sample of lag "
                         "and distorts the band; use tustin, matched or foh, or pass allow_zoh=True")
    fs = float(fs)
    lo, hi = band
    if hi >= 0.5 * fs:
        raise InputError(f"band {lo:g}-{hi:g} Hz reaches past the Nyquist frequency {0.5 * fs:g} Hz")
    if method == "tustin":
        prewarp_hz = hi if prewarp_hz is None else float(prewarp_hz)
        if not 0.0 <= prewarp_hz < 0.5 * fs:
            raise InputError(f"prewarp_hz must be in [0, {0.5 * fs:g}) Hz, got {prewarp_hz:g}")
        zd, pd, kd = _tustin(C, fs, prewarp_hz)
    elif method == "matched":
        zd, pd, kd = _matched(C, fs)
    else:
        zd, pd, kd = _hold(C, fs, method)
    sos = signal.zpk2sos(real_poly_roots(zd), real_poly_roots(pd), kd)
    D = DiscreteCompensator(sos, fs, method)
    if not D.is_stable():
        raise InputError(f"the {method} discretization of the compensator is unstable (poles outside |z| < 1)")
    D.info = dict(C.info)
    D.info.update({
        "continuous_method": C.method,
        "discretization": method,
        "prewarp_hz": prewarp_hz if method == "tustin" else None,
        "deviation": deviation(C, D, (lo, hi)),
    })
    return D
