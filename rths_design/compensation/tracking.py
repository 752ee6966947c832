"""The compensated path in the test loop: a realistic command through the compensator and the plant.

A compensator is judged where it counts: the desired command ``r`` goes through the discrete compensator
``D`` and the delayed plant ``P``, and the tracking error is ``y - r`` delayed by the target delay.  The
normalized RMS tracking error is ``rms(y - r(t - t_d)) / rms(r)`` (0.039 is 3.9 %).

* :func:`command_spectrum` is the default command's power spectrum: band-limited white noise, white noise
  through a 4th-order Butterworth low-pass at the band's upper edge (the band is where the command has
  its power, so this is the command a band-limited design is meant for).  With it the loop's tracking
  error is exact in the frequency domain: ``sqrt(sum S |D P - e^{-jw t_d}|^2 / sum S)``
  (:func:`loop_error`), which is what the convex design constrains.
* :func:`simulate_series` plays a command in the time domain through ``D`` (sample by sample, the runtime's
  sections) and a plant given by its frequency response (the fitted ``G(jw) exp(-jw tau)``, applied by a
  zero-padded FFT: exact for a band-limited command, no Pade approximation of the delay), and
  :func:`tracking_error` returns the normalized RMS error.  :func:`blwn_command` is a seeded realization of
  the default command.

Units: Hz, s; the command in any unit (the error is a ratio).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from rths_design.errors import InputError

__all__ = ["command_spectrum", "loop_grid", "loop_error", "blwn_command", "simulate_series", "tracking_error"]

#: Order of the Butterworth low-pass shaping the default command.
COMMAND_ORDER = 8


def command_spectrum(f_hz, band):
    """Power spectrum (relative) of the default command: ``|B(j 2 pi f)|^2``, ``B`` a Butterworth at the band edge.

    Parameters
    ----------
    f_hz : array_like
        Frequencies, Hz.
    band : (float, float)
        Band, Hz; the low-pass corner is its upper edge.

    Returns
    -------
    numpy.ndarray
        ``1 / (1 + (f / f_c)^(2 n))``, n = :data:`COMMAND_ORDER`.
    """
    f = np.asarray(f_hz, float)
    return 1.0 / (1.0 + (f / float(band[1])) ** (2 * COMMAND_ORDER))


def loop_grid(band, fs, n=600):
    """Frequencies (Hz) and integration weights for :func:`loop_error`: 0 to Nyquist, dense where the command is.

    Parameters
    ----------
    band : (float, float)
        Band, Hz.
    fs : float
        Sample rate, Hz.
    n : int
        Number of points.

    Returns
    -------
    f : numpy.ndarray
        Frequencies, Hz (linear to 4 times the band edge, then geometric to Nyquist).
    w : numpy.ndarray
        ``S(f) df`` (trapezoid), normalized to sum to 1.
    """
    hi = float(band[1])
    top = min(4.0 * hi, 0.5 * fs)
    f = np.linspace(hi * 1e-3, top, int(0.8 * n))
    if top < 0.5 * fs:
        f = np.r_[f, np.geomspace(top, 0.5 * fs, n - f.size + 1)[1:]]
    df = np.gradient(f)
    w = command_spectrum(f, band) * df
    return f, w / w.sum()


def loop_error(H, weights, f_hz, target_delay=0.0):
    """Normalized RMS tracking error of a path with response ``H`` for the command spectrum in ``weights``.

    Parameters
    ----------
    H : array_like of complex
        Compensated path ``D P`` at ``f_hz``.
    weights : array_like
        Command power times bandwidth at ``f_hz``, summing to 1 (:func:`loop_grid`).
    f_hz : array_like
        Frequencies, Hz.
    target_delay : float
        Target delay, s.

    Returns
    -------
    float
        ``sqrt(sum w |H - exp(-jw t_d)|^2)``.
    """
    e = np.asarray(H, complex) - np.exp(-2j * np.pi * np.asarray(f_hz, float) * target_delay)
    return float(np.sqrt(np.sum(np.asarray(weights, float) * np.abs(e) ** 2)))


def blwn_command(fs, band, duration=30.0, seed=0):
    """A seeded realization of the default command: white noise through the Butterworth low-pass, unit RMS.

    Parameters
    ----------
    fs : float
        Sample rate, Hz.
    band : (float, float)
        Band, Hz (the corner is its upper edge).
    duration : float
        Length, s.
    seed : int
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    numpy.ndarray
        The command, one value per sample, with a 1 s cosine taper at both ends.
    """
    n = int(round(duration * fs))
    if n < 4 * fs:
        raise InputError(f"duration must be at least 4 s, got {duration!r}")
    sos = signal.butter(COMMAND_ORDER, float(band[1]), fs=fs, output="sos")
    x = signal.sosfilt(sos, np.random.default_rng(seed).standard_normal(n + int(fs)))[int(fs):]
    taper = np.ones(n)
    k = int(fs)
    taper[:k] = taper[-k:][::-1] = 0.5 - 0.5 * np.cos(np.pi * np.arange(k) / k)
    x = x * taper
    return x / np.sqrt(np.mean(x * x))


def simulate_series(D, plant_response, command, fs):
    """Play ``command`` through the discrete compensator ``D`` and a plant given by its frequency response.

    Parameters
    ----------
    D : DiscreteCompensator or None
        The compensator (its sections run by ``scipy.signal.sosfilt``); None for the plant alone.
    plant_response : callable
        ``f_hz -> P(j 2 pi f)`` (e.g. ``DelayedPlant.frequency_response``).
    command : array_like
        Desired command, one value per sample.
    fs : float
        Sample rate, Hz.

    Returns
    -------
    numpy.ndarray
        The plant's output, same length as ``command`` (from rest; the FFT is zero-padded by at least 2 s
        so the plant's response does not wrap around).
    """
    r = np.asarray(command, float)
    u = r if D is None else signal.sosfilt(D.sos, r)
    n = r.size + int(2 * fs)
    n_fft = 1 << int(np.ceil(np.log2(n)))
    f = np.fft.rfftfreq(n_fft, 1.0 / fs)
    P = np.asarray(plant_response(np.maximum(f, f[1] * 1e-3)), complex)
    P[0] = P[0].real
    if n_fft % 2 == 0:
        P[-1] = P[-1].real
    return np.fft.irfft(np.fft.rfft(u, n_fft) * P, n_fft)[: r.size]


def tracking_error(command, response, fs, target_delay=0.0):
    """Normalized RMS tracking error ``rms(y - r(t - t_d)) / rms(r)``.

    Parameters
    ----------
    command, response : array_like
        Desired command ``r`` and the plant's output ``y``, same length.
    fs : float
        Sample rate, Hz.
    target_delay : float
        Target delay, s (rounded to whole samples).

    Returns
    -------
    float
        The ratio (0.039 is 3.9 %).
    """
    r = np.asarray(command, float)
    y = np.asarray(response, float)
    k = int(round(target_delay * fs))
    ref = np.r_[np.zeros(k), r[: r.size - k]] if k else r
    return float(np.sqrt(np.mean((y - ref) ** 2) / np.mean(r * r)))
