"""Compensators as objects, and residuals of a compensated path over the band.

Conventions
-----------
* A compensator ``C`` is placed in series with the plant ``P``; the
  compensated path is ``C(jw) P(jw)`` and its target is ``exp(-jw t_d)``
  (``t_d`` the chosen target delay, 0 for unity).
* Residuals are taken over the band frequencies only: gain in dB
  (``20 log10 |H|``), phase error in degrees (``angle(H exp(jw t_d))``, wrapped
  to (-180, 180]), the worst complex error ``|H - exp(-jw t_d)|`` and the
  equivalent delay, the least-squares slope (through the origin) of the
  unwrapped residual phase against ``w``: ``tau_eq = -sum(w phi) / sum(w^2)``,
  positive for a lag.
* The high-frequency gain of a compensator is ``max |C(j 2 pi f)|`` over
  ``f >= hf_start`` up to infinity (continuous) or up to Nyquist (discrete).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from rths_design.compensation.plant import tf_of_zpk
from rths_design.errors import InputError
from rths_design.sysid.frf_estimation import FRFEstimator
from rths_design.sysid.plant import zpk_eval

__all__ = [
    "Compensator",
    "Residuals",
    "residuals",
    "band_grid",
    "hf_grid",
    "hf_gain",
    "measured_compensated_frf",
]


def band_grid(band, n=200):
    """Frequencies of a band for design and residuals.

    Parameters
    ----------
    band : (float, float)
        Band edges, Hz.
    n : int
        Number of points.

    Returns
    -------
    ndarray
        ``n`` linearly spaced frequencies, Hz, starting at ``max(lo, hi/1000)``
        (DC itself is excluded: designs constrain it separately).
    """
    lo, hi = band
    lo = max(lo, hi * 1e-3)
    return np.linspace(lo, hi, n)


def hf_grid(hf_start, f_top, n=400):
    """Log-spaced frequencies from ``hf_start`` to ``f_top`` (Hz) for the high-frequency gain check.

    Parameters
    ----------
    hf_start : float
        Lowest frequency, Hz (> 0: the grid is geometric).
    f_top : float
        Highest frequency, Hz; raised to ``1.0001 hf_start`` when it is not
        above ``hf_start``, so the grid is never empty or reversed.
    n : int
        Number of points.

    Returns
    -------
    numpy.ndarray
        ``n`` geometrically spaced frequencies, Hz, both ends included.
    """
    return np.geomspace(hf_start, max(f_top, hf_start * 1.0001), n)


@dataclass
class Compensator:
    """A continuous-time compensator in zero-pole-gain form, with how it was designed.

    Attributes
    ----------
    z, p : ndarray of complex
        Zeros and poles, rad/s (poles in the open left half-plane).
    k : float
        Leading-coefficient gain: ``C(s) = k prod(s - z) / prod(s - p)``.
    method : str
        ``"inverse"``, ``"convex"``, ``"manual"`` or ``"auto"``.
    info : dict
        Design facts (plant delay compensated, right-half-plane handling,
        prediction order, pole radius, ...), plain JSON.
    """

    z: np.ndarray
    p: np.ndarray
    k: float
    method: str = "manual"
    info: dict = field(default_factory=dict)

    def frf(self, f_hz):
        """``C(j 2 pi f)`` at ``f_hz`` (Hz).

        Parameters
        ----------
        f_hz : float or array_like of float
            Frequencies, Hz.

        Returns
        -------
        numpy.ndarray of complex
            ``k prod(j 2 pi f - z) / prod(j 2 pi f - p)``, one value per
            frequency.
        """
        return zpk_eval(self.z, self.p, self.k, 2j * np.pi * np.asarray(f_hz, float))

    @property
    def tf(self):
        """The compensator as a control.TransferFunction."""
        return tf_of_zpk(self.z, self.p, self.k)

    @property
    def hf_limit(self):
        """``|C(j inf)|``: 0 when strictly proper, ``|k|`` when biproper, inf when improper."""
        if len(self.z) < len(self.p):
            return 0.0
        return abs(self.k) if len(self.z) == len(self.p) else np.inf

    def is_stable(self):
        """True when every pole has a negative real part."""
        return bool(np.all(np.real(self.p) < 0.0))


@dataclass
class Residuals:
    """Residual error of a compensated path over the band.

    Attributes
    ----------
    gain_db : float
        Largest ``|20 log10 |H||`` over the band, dB.
    phase_deg : float
        Largest ``|phase error|`` over the band, degrees.
    delay_ms : float
        Equivalent delay (least-squares phase slope), ms; positive = lag.
    worst_error : float
        Largest ``|H - target|`` over the band (relative, since the target has unit gain).
    f_worst : float
        Frequency of ``worst_error``, Hz.
    """

    gain_db: float
    phase_deg: float
    delay_ms: float
    worst_error: float
    f_worst: float

    def as_dict(self):
        """Plain-float dict (for JSON)."""
        return {k: float(v) for k, v in asdict(self).items()}

    def __str__(self):
        return (f"gain {self.gain_db:.3f} dB, phase {self.phase_deg:.2f} deg, "
                f"delay {self.delay_ms:.3f} ms, worst |error| {self.worst_error:.4f} at {self.f_worst:.2f} Hz")


def residuals(f_hz, H, band, target_delay=0.0):
    """Residuals of the compensated response ``H`` over ``band``.

    Parameters
    ----------
    f_hz : array_like
        Frequencies of ``H``, Hz (any order; those inside the band are used).
    H : array_like of complex
        Compensated response ``C P`` at ``f_hz``.
    band : (float, float)
        Band edges, Hz.
    target_delay : float
        Target delay ``t_d``, s.

    Returns
    -------
    Residuals
    """
    f = np.asarray(f_hz, float)
    H = np.asarray(H, complex)
    lo, hi = band
    inside = (f >= lo) & (f <= hi) & (f > 0.0)
    if inside.sum() < 2:
        raise InputError(f"need at least 2 frequencies inside the band {lo:g}-{hi:g} Hz, got {inside.sum()}")
    order = np.argsort(f[inside])
    f, H = f[inside][order], H[inside][order]
    w = 2 * np.pi * f
    r = H * np.exp(1j * w * target_delay)
    err = np.abs(r - 1.0)
    # unwrap from the lowest band frequency, where the residual phase is near zero
    phi = np.unwrap(np.angle(r))
    i_worst = int(np.argmax(err))
    return Residuals(
        gain_db=float(np.max(np.abs(20 * np.log10(np.abs(r))))),
        phase_deg=float(np.max(np.abs(np.degrees(np.angle(r))))),
        delay_ms=float(-np.sum(w * phi) / np.sum(w * w) * 1e3),
        worst_error=float(err[i_worst]),
        f_worst=float(f[i_worst]),
    )


def hf_gain(C, hf_start, fs=None, n=400):
    """Largest ``|C|`` at and above ``hf_start`` (Hz); returns ``(gain, f_at)`` with ``f_at`` in Hz.

    Parameters
    ----------
    C : Compensator or DiscreteCompensator
        Without ``fs``: a :class:`Compensator`, checked up to infinity (a grid
        up to 1000 times its largest pole or zero frequency, and the limit
        ``|C(j inf)|``).  With ``fs``: anything with ``frf(f_hz)`` (Hz), checked
        up to Nyquist.
    hf_start : float
        Lower edge of the checked region, Hz (> 0).
    fs : float, optional
        Sample rate of a discrete ``C``, Hz; the check then stops at
        ``fs / 2``.
    n : int
        Number of log-spaced grid points.

    Returns
    -------
    gain : float
        Largest ``|C|`` found, linear (not dB).
    f_at : float
        Where it was found, Hz; ``inf`` when the limit ``|C(j inf)|`` is the
        largest.
    """
    if fs is not None:
        f = hf_grid(hf_start, 0.5 * fs, n)
        g = np.abs(C.frf(f))
        i = int(np.argmax(g))
        return float(g[i]), float(f[i])
    radii = np.abs(np.concatenate([C.z, C.p, [2 * np.pi * hf_start]]))
    f = hf_grid(hf_start, 1000.0 * radii.max() / (2 * np.pi), n)
    g = np.abs(C.frf(f))
    i = int(np.argmax(g))
    if C.hf_limit > g[i]:
        return float(C.hf_limit), float("inf")
    return float(g[i]), float(f[i])


def measured_compensated_frf(u, y, fs, band, target_delay=0.0, nperseg=None):
    """Estimate the FRF of a compensated run and its residuals over ``band``.

    Parameters
    ----------
    u : array_like
        Signal before the compensator: the desired command, or the true
        quantity for a sensor.
    y : array_like
        Compensated result: the measured response, or the compensated sensor signal.
    fs : float
        Sample rate, Hz.
    band : (float, float)
        Band of the residuals, Hz.
    target_delay : float
        Target delay, s.
    nperseg : int, optional
        Welch segment length, samples (default: 8 s of data, or the whole
        record if shorter).

    Returns
    -------
    f : ndarray
        The estimate's frequencies inside ``band``, Hz (DC and lines without
        input power left out).
    H : ndarray of complex
        Measured compensated FRF at ``f``: the H1 estimate of
        :class:`~rths_design.sysid.frf_estimation.FRFEstimator` (Welch, Hann
        window, half overlap).
    res : Residuals
        Over the band.
    """
    if nperseg is None:
        nperseg = min(np.size(u), int(8 * fs))
    frf = FRFEstimator(nperseg=nperseg, band=band).fit(u, y, fs).frf_
    f, H = frf.freq, frf.response[0]
    return f, H, residuals(f, H, band, target_delay)
