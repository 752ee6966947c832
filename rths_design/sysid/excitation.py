"""Excitation signals for system identification, as table displacement commands.

Band-limited white noise (BLWN)
-------------------------------
:func:`blwn` returns a table displacement command (m) whose second
derivative, the table acceleration, is Gaussian white noise band-limited to
``cutoff``:

* Synthesis in the frequency domain over the whole record (circular, so the
  noise is periodic and its double integral exact): the spectrum of seeded
  Gaussian white noise is multiplied by an ideal low-pass at ``cutoff`` and by
  the magnitude of a 2nd-order Butterworth high-pass at ``highpass`` (zero
  phase), then divided by ``-(2 pi f)^2`` with the zero-frequency bin removed.
* The high-pass is what keeps the displacement bounded: a flat acceleration
  spectrum down to 0 Hz would need unbounded displacement.  With a 2nd-order
  corner the displacement spectrum is flat below ``highpass`` and falls as
  f^-4 above; the acceleration spectrum is flat within 0.3 dB above
  ``2 * highpass``.
* A cosine taper of ``taper`` s at both ends of the displacement makes the
  command start and end at rest at 0.
* The amplitude is set so that the RMS of the command's second difference
  (:func:`rths_design.limits.command_derivatives`) over the untapered interior
  equals ``rms_acc`` (m/s^2).
* The command is checked against the table's limits (usable stroke, velocity,
  acceleration; :mod:`rths_design.limits`); if it does not fit, the error says
  by how much and which ``rms_acc`` would fit.
"""

from __future__ import annotations

import math

import numpy as np
from rths_runtime.validate import sample_count

from rths_design.errors import InputError
from rths_design.limits import TABLE_LIMITS, check_peaks, command_derivatives, peaks_of

__all__ = ["blwn", "BLWN_HIGHPASS"]

#: Hz; default high-pass corner of the BLWN acceleration (below the paper's
#: first mode at 1.32 Hz, high enough that 0.5 m/s^2 RMS stays well inside the
#: table's stroke).
BLWN_HIGHPASS = 0.5


def _check_positive(name, value):
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise InputError(f"{name}: must be a positive number, got {value!r}")
    return value


def _blwn_shape(n, fs, cutoff, highpass):
    """Amplitude mask of the acceleration spectrum on the ``rfft`` grid of ``n`` samples."""
    f = np.fft.rfftfreq(n, 1.0 / fs)
    ratio4 = (f / highpass) ** 4
    hp = np.sqrt(ratio4 / (1.0 + ratio4))  # |2nd-order Butterworth high-pass|
    return f, np.where(f <= cutoff, hp, 0.0)


def blwn(duration, fs=1000.0, cutoff=10.0, rms_acc=0.5, seed=0, taper=1.0, highpass=BLWN_HIGHPASS,
         limits=TABLE_LIMITS):
    """Band-limited white-noise table displacement command.

    Parameters
    ----------
    duration : float
        Length of the command, s.
    fs : float, optional
        Sample rate, Hz (default 1000).
    cutoff : float, optional
        Upper edge of the flat acceleration band, Hz (default 10); below ``fs / 2``.
    rms_acc : float, optional
        RMS of the table acceleration over the untapered interior, m/s^2 (default 0.5).
    seed : int, optional
        Seed of :func:`numpy.random.default_rng`; the same seed gives the same command.
    taper : float, optional
        Cosine taper at each end, s (default 1).
    highpass : float, optional
        Corner of the 2nd-order high-pass that bounds the displacement, Hz
        (default :data:`BLWN_HIGHPASS`); below ``cutoff``.
    limits : rths_design.limits.MotionLimits, optional
        Limits the command must respect (default: the table's).

    Returns
    -------
    ndarray
        Table displacement command, m, ``round(duration * fs)`` samples.

    Raises
    ------
    InputError
        Bad parameters, or a command that exceeds a limit (the message gives the
        excess and the largest ``rms_acc`` that fits).
    """
    duration = _check_positive("duration", duration)
    fs = _check_positive("fs", fs)
    cutoff = _check_positive("cutoff", cutoff)
    rms_acc = _check_positive("rms_acc", rms_acc)
    highpass = _check_positive("highpass", highpass)
    taper = float(taper)
    if cutoff >= fs / 2:
        raise InputError(f"cutoff: {cutoff} Hz must be below the Nyquist frequency {fs / 2} Hz")
    if highpass >= cutoff:
        raise InputError(f"highpass: {highpass} Hz must be below cutoff {cutoff} Hz")
    n = sample_count(duration, fs, "duration")  # refused before anything is allocated
    n_taper = int(round(taper * fs))
    if taper < 0 or n - 2 * n_taper < int(fs / highpass):
        raise InputError(
            f"duration: {duration} s leaves too little untapered signal after two tapers of {taper} s "
            f"(need at least one period of the high-pass corner, {1 / highpass:.3g} s)")

    rng = np.random.default_rng(seed)
    f, mask = _blwn_shape(n, fs, cutoff, highpass)
    spectrum = np.fft.rfft(rng.standard_normal(n)) * mask
    spectrum[0] = 0.0
    spectrum[1:] /= -((2.0 * np.pi * f[1:]) ** 2)
    d = np.fft.irfft(spectrum, n)
    if n_taper > 0:
        ramp = 0.5 * (1.0 - np.cos(np.pi * np.arange(n_taper) / n_taper))
        d[:n_taper] *= ramp
        d[n - n_taper:] *= ramp[::-1]
    d[0] = 0.0

    acc = command_derivatives(d, fs)[1]
    interior = acc[n_taper:n - n_taper]
    d *= rms_acc / float(np.sqrt(np.mean(interior ** 2)))
    _check_limits(d, fs, rms_acc, limits)
    return d


def _check_limits(d, fs, rms_acc, limits):
    report = check_peaks(peaks_of(d, fs), limits)
    if report.feasible:
        return
    key = report.binding
    unit = {"displacement": ("mm", 1e3), "velocity": ("mm/s", 1e3), "acceleration": ("m/s^2", 1.0)}[key]
    peak, lim = report.peaks[key] * unit[1], report.limits[key] * unit[1]
    what = "usable stroke" if key == "displacement" else f"{key} limit"
    raise InputError(
        f"rms_acc: BLWN {key} peak {peak:.4g} {unit[0]} exceeds the {limits.name}'s {what} "
        f"{lim:.4g} {unit[0]} by {peak - lim:.3g} {unit[0]}; rms_acc <= {rms_acc * report.max_scale:.3g} "
        f"m/s^2 would fit (or raise highpass)")
