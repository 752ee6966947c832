"""Periodic random-phase multisines and swept sines, as displacement commands.

Both return an :class:`Excitation` whose ``displacement`` (m) is what the
table (or a cart) is commanded to do, and whose ``acceleration`` (m/s^2) is
the designed acceleration.  The BLWN generator is in
:mod:`rths_design.sysid.excitation`.

Multisine
---------
``a(t) = sum_k A_k cos(2 pi k t / T + phi_k)`` over the lines ``k / T`` in
the band, flat amplitude ``A_k`` (a flat acceleration spectrum), random
phases ``phi_k`` from a seeded generator.  The displacement is its exact
periodic double integral ``-A_k / (2 pi f_k)^2`` per line (the band excludes
DC), so one period repeats seamlessly and an FRF from whole periods is
leakage-free (:class:`rths_design.sysid.frf.FRFEstimator` with
``method="periodic"``, ``period=excitation.period``).  The crest factor
``max|a| / rms(a)`` is lowered towards ``crest_factor`` by iterative clipping
(Van der Ouderaa et al., 1988): clip, keep the phases of the excited lines,
restore their amplitudes, repeat.

Taper: the first period is faded in with a raised-cosine ramp (that period is
the transient the periodic estimator discards, ``n_transient=1``) and a
fade-out of ``fade`` s is appended after the last full period, so the command
starts and ends at rest; the appended tail is shorter than a period and is
ignored by the estimator.

Swept sine
----------
``d(t) = D(t) sin(phi(t))`` with instantaneous frequency from ``f0`` to ``f1``
(linear or logarithmic in time) and envelope ``D = A / (2 pi f(t))^2`` so the
acceleration amplitude is about ``A``, with raised-cosine tapers at both ends.

Every command is checked against the actuator's limits
(:mod:`rths_design.limits`): never clipped, an InputError says which limit is
exceeded and by how much.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from rths_runtime.validate import sample_count

from rths_design.errors import InputError
from rths_design.limits import TABLE_LIMITS, check_peaks, peaks_of

__all__ = ["Excitation", "multisine", "swept_sine", "check_limits"]


@dataclass
class Excitation:
    """An excitation command and its description.

    Attributes
    ----------
    displacement : ndarray
        Command, m.
    acceleration : ndarray
        Designed acceleration (second derivative of the command), m/s^2.
    fs : float
        Sample rate, Hz.
    kind : str
        ``"multisine"`` or ``"swept_sine"``.
    period : int or None
        Samples per period (multisine).
    n_periods : int or None
        Full periods in the command (multisine, fade-in period included).
    lines_hz : ndarray or None
        Excited frequency lines, Hz (multisine).
    crest_factor : float
        ``max|a| / rms(a)`` of one period (multisine) or of the whole sweep.
    feasibility : rths_design.limits.Feasibility
        Peaks against the actuator's limits.
    meta : dict
        Generation parameters.
    """

    displacement: np.ndarray
    acceleration: np.ndarray
    fs: float
    kind: str
    period: int | None = None
    n_periods: int | None = None
    lines_hz: np.ndarray | None = None
    crest_factor: float = 0.0
    feasibility: object = None
    meta: dict = field(default_factory=dict)

    @property
    def t(self):
        """Sample times, s."""
        return np.arange(self.displacement.size) / self.fs


def check_limits(displacement, fs, limits=TABLE_LIMITS, what="command"):
    """Raise InputError if a displacement command exceeds ``limits``.

    Parameters
    ----------
    displacement : array_like
        Command, m.
    fs : float
        Sample rate, Hz.
    limits : rths_design.limits.MotionLimits
        Actuator limits (default the table's).
    what : str
        Name used in the message (the parameter to change).

    Returns
    -------
    rths_design.limits.Feasibility
        When feasible.
    """
    report = check_peaks(peaks_of(displacement, fs), limits)
    if not report.feasible:
        key = report.binding
        raise InputError(
            f"{what}: {key} peak {report.peaks[key]:.4g} exceeds the {limits.name}'s limit "
            f"{report.limits[key]:.4g} (SI units) by {100 * (report.ratios[key] - 1):.3g} %; scale the "
            f"amplitude by at most {report.max_scale:.3g}")
    return report


def _positive(name, value):
    value = float(value)
    if not (np.isfinite(value) and value > 0):
        raise InputError(f"{name} must be a positive number, got {value!r}")
    return value


def _ramp(n):
    return 0.5 * (1.0 - np.cos(np.pi * np.arange(n) / max(n, 1)))


def multisine(*, fs=1000.0, period=20.0, n_periods=6, band=(0.5, 10.0), rms_acc=0.5, crest_factor=None,
              seed=0, fade=1.0, clip_iterations=200, limits=TABLE_LIMITS):
    """Periodic random-phase multisine, flat in acceleration over ``band``.

    Parameters
    ----------
    fs : float
        Sample rate, Hz.
    period : float
        Period, s (frequency resolution ``1 / period``); rounded to samples.
    n_periods : int
        Full periods (the first is faded in and meant to be discarded).
    band : (float, float)
        Excited band, Hz, ``0 < lo < hi <= fs / 2``.
    rms_acc : float
        RMS acceleration of a steady period, m/s^2.
    crest_factor : float, optional
        Target crest factor of the acceleration (``sqrt(2)`` is a single sine);
        None keeps the random phases.  An InputError if iterative clipping
        cannot reach it.
    seed : int
        Seed of the random phases.
    fade : float
        Fade-out appended after the last period, s (shorter than a period).
    clip_iterations : int
        Maximum clipping iterations.
    limits : rths_design.limits.MotionLimits
        Actuator limits the command must respect.

    Returns
    -------
    Excitation
    """
    fs = _positive("fs", fs)
    n = int(round(_positive("period", period) * fs))
    rms_acc = _positive("rms_acc", rms_acc)
    if int(n_periods) != n_periods or n_periods < 2:
        raise InputError(f"n_periods must be an integer >= 2, got {n_periods}")
    sample_count(period * n_periods, fs, "period * n_periods")  # refused before anything is allocated
    lo, hi = (float(b) for b in band)
    if not 0 < lo < hi:
        raise InputError(f"band must satisfy 0 < lo < hi (Hz), got {band}")
    if hi > fs / 2:
        raise InputError(f"band upper edge {hi} Hz is past the Nyquist frequency {fs / 2} Hz")
    n_fade = int(round(float(fade) * fs))
    if not 0 <= n_fade < n:
        raise InputError(f"fade must be in [0, period) s, got {fade}")
    f = np.fft.rfftfreq(n, 1.0 / fs)
    lines = np.flatnonzero((f >= lo) & (f <= hi) & (f > 0) & (f < fs / 2))
    if lines.size == 0:
        raise InputError(f"band {band} Hz holds no line of a {n / fs} s period")
    rng = np.random.default_rng(seed)
    spec = np.zeros(f.size, complex)
    spec[lines] = np.exp(2j * np.pi * rng.random(lines.size))
    a = np.fft.irfft(spec, n)
    cf = _crest(a)
    if crest_factor is not None:
        target = float(crest_factor)
        if not target >= np.sqrt(2) - 1e-12:
            raise InputError(f"crest_factor must be at least sqrt(2) (a pure sine), got {crest_factor}")
        best = a
        # Clipping exactly at the target settles just above it; the clip ratio
        # creeps down whenever an iteration stops improving.
        ratio = target
        for _ in range(int(clip_iterations)):
            if cf <= target:
                break
            level = ratio * np.sqrt(np.mean(a ** 2))
            clipped = np.fft.rfft(np.clip(a, -level, level))
            spec = np.zeros(f.size, complex)
            spec[lines] = np.exp(1j * np.angle(clipped[lines]))
            a = np.fft.irfft(spec, n)
            c = _crest(a)
            if c < _crest(best) - 1e-4:
                best = a
            else:
                ratio = max(np.sqrt(2), ratio * 0.99)
            cf = c
        a = best
        cf = _crest(a)
        if cf > target * (1 + 1e-9):
            raise InputError(f"crest_factor {target} not reached for this band: best {cf:.3f} after "
                             f"{clip_iterations} clipping iterations")
    scale = rms_acc / np.sqrt(np.mean(a ** 2))
    a *= scale
    aspec = np.fft.rfft(a)
    dspec = np.zeros_like(aspec)
    dspec[lines] = -aspec[lines] / (2 * np.pi * f[lines]) ** 2
    d_period = np.fft.irfft(dspec, n)
    n_periods = int(n_periods)
    d = np.tile(d_period, n_periods)
    acc = np.tile(a, n_periods)
    d[:n] *= _ramp(n)
    acc[:n] *= _ramp(n)  # designed shape; the true second derivative differs during the fade
    if n_fade:
        d = np.concatenate([d, d_period[:n_fade] * _ramp(n_fade)[::-1]])
        acc = np.concatenate([acc, a[:n_fade] * _ramp(n_fade)[::-1]])
    report = check_limits(d, fs, limits, what="rms_acc")
    return Excitation(d, acc, fs, "multisine", n, n_periods, f[lines], float(cf), report,
                      {"band": [lo, hi], "rms_acc": rms_acc, "seed": seed, "fade": fade})


def _crest(a):
    return float(np.max(np.abs(a)) / np.sqrt(np.mean(a ** 2)))


def swept_sine(*, fs=1000.0, f0=0.5, f1=10.0, duration=60.0, amp_acc=0.5, method="log", taper=2.0,
               limits=TABLE_LIMITS):
    """Swept sine with acceleration amplitude about ``amp_acc``.

    Parameters
    ----------
    fs : float
        Sample rate, Hz.
    f0, f1 : float
        Start and end frequency, Hz (``0 < f0``, ``f1 <= fs / 2``; either order).
    duration : float
        Length, s.
    amp_acc : float
        Acceleration amplitude, m/s^2.
    method : {"log", "linear"}
        Frequency law in time.
    taper : float
        Raised-cosine taper at each end, s.
    limits : rths_design.limits.MotionLimits
        Actuator limits.

    Returns
    -------
    Excitation
    """
    fs = _positive("fs", fs)
    f0 = _positive("f0", f0)
    f1 = _positive("f1", f1)
    if max(f0, f1) > fs / 2:
        raise InputError(f"f1 {max(f0, f1)} Hz is past the Nyquist frequency {fs / 2} Hz")
    duration = _positive("duration", duration)
    amp = _positive("amp_acc", amp_acc)
    if method not in ("log", "linear"):
        raise InputError(f"method must be 'log' or 'linear', got {method!r}")
    n = int(round(duration * fs))
    n_taper = int(round(float(taper) * fs))
    if not 0 <= 2 * n_taper < n:
        raise InputError(f"taper {taper} s must be non-negative and shorter than half the duration")
    t = np.arange(n) / fs
    if method == "linear" or f0 == f1:
        finst = f0 + (f1 - f0) * t / duration
        phase = 2 * np.pi * (f0 * t + 0.5 * (f1 - f0) * t ** 2 / duration)
    else:
        k = np.log(f1 / f0) / duration
        finst = f0 * np.exp(k * t)
        phase = 2 * np.pi * f0 * (np.exp(k * t) - 1) / k
    env = amp / (2 * np.pi * finst) ** 2
    if n_taper:
        env[:n_taper] *= _ramp(n_taper)
        env[n - n_taper:] *= _ramp(n_taper)[::-1]
    d = env * np.sin(phase)
    acc = np.gradient(np.gradient(d, 1 / fs), 1 / fs)
    report = check_limits(d, fs, limits, what="amp_acc")
    return Excitation(d, acc, fs, "swept_sine", crest_factor=_crest(acc), feasibility=report,
                      meta={"f0": f0, "f1": f1, "method": method, "amp_acc": amp, "taper": taper})
