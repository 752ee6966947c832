"""Ground motions: reading accelerograms, a stochastic model, and conversion to table commands.

Readers (:func:`load_ground_motion`)
------------------------------------
* PEER AT2, every header variant met in practice: NGA-West2
  (``NPTS =   7500 , DT =   .020 SEC ,`` or ``NPTS=   1991, DT=   .0100 SEC``),
  the older PEER database (``NPTS=  1500, DT= .02000 SEC``) and the inverted
  ``4096    0.0100    NPTS, DT``; any line endings (``\\r\\r\\n`` included).
  Values are in g and converted to m/s^2.
* Headerless two-column text ``t a`` (whitespace or comma separated; lines
  starting with ``#`` or ``%`` are comments), in m/s^2 by default or in g
  with ``units="g"``.

Conversion to a table command (:func:`motion_to_table_command`)
---------------------------------------------------------------
The steps, in order (every one linear in the amplitude, so peaks scale
linearly with ``scale``):

1. Time scaling (similitude with acceleration scale 1): the model's time is
   the prototype's divided by ``time_scale``, accelerations are unchanged, so
   velocities scale by ``1/time_scale`` and displacements by ``1/time_scale^2``
   and every frequency is multiplied by ``time_scale``.
2. Amplitude scaling by ``scale``.
3. Baseline correction: the least-squares straight line is removed from the
   acceleration.
4. Cosine taper of ``taper`` s at both ends, then ``pad`` s of zeros at both
   ends (room for the filter's and integration's transients).
5. Band-limiting to ``band`` (Hz, in model time): Butterworth band-pass as
   second-order sections applied forward and backward
   (:func:`scipy.signal.sosfiltfilt`, zero phase, squared magnitude).
6. Resampling to the loop rate ``fs``: polyphase (:func:`scipy.signal.resample_poly`)
   when the rate ratio is a small rational, else a cubic spline of the
   band-limited signal.
7. Double integration in the frequency domain on a zero-padded FFT,
   ``D(f) = -A(f) / (2 pi f)^2`` with the zero-frequency bin removed, minus
   the straight line through its end points (a line carries no
   acceleration; this pins both ends to 0).  No drift: the high-pass of
   step 5 has already removed what a displacement cannot follow.
8. Cosine taper of the displacement over the padding so the command starts
   and ends at rest at 0.

The returned command's velocity and acceleration are recomputed from the
displacement samples by backward differences from rest
(:func:`rths_design.limits.command_derivatives`, the runtime's own set-point
checks): they are what the table is actually asked to do.

Stochastic motion (:func:`kanai_tajimi`)
----------------------------------------
Stationary Kanai-Tajimi noise modulated by the Jennings-Housner-Tsai envelope
(quadratic rise to ``t1``, plateau to ``t2``, exponential decay ``exp(-c (t - t2))``).
The two-sided power spectral density of the stationary part is
``S(w) = S0 (wg^4 + 4 zg^2 wg^2 w^2) / ((wg^2 - w^2)^2 + 4 zg^2 wg^2 w^2)``
in (m/s^2)^2 s/rad, with ``w`` in rad/s.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np
from rths_runtime.rig import G
from rths_runtime.validate import sample_count

from rths_design.errors import InputError
from rths_design.limits import TABLE_LIMITS, check_peaks, command_derivatives, peaks_of

__all__ = [
    "GroundMotion",
    "GroundMotionError",
    "TableCommand",
    "load_ground_motion",
    "motion_to_table_command",
    "feasibility",
    "kanai_tajimi",
    "kanai_tajimi_psd",
    "jennings_envelope",
]


class GroundMotionError(InputError):
    """A ground-motion file cannot be read, or conversion parameters are invalid."""


@dataclass
class GroundMotion:
    """A uniformly sampled ground acceleration.

    Attributes
    ----------
    name : str
        Short name (the file's stem, or the generator's name).
    dt : float
        Sample interval, s.
    acc : ndarray
        Ground acceleration, m/s^2.
    source : dict
        Where it came from: ``path``, ``format``, header lines, original units, parameters.
    """

    name: str
    dt: float
    acc: np.ndarray
    source: dict = field(default_factory=dict)

    @property
    def npts(self):
        """Number of samples."""
        return int(self.acc.size)

    @property
    def t(self):
        """Sample times, s, starting at 0."""
        return np.arange(self.npts) * self.dt

    @property
    def duration(self):
        """``npts * dt``, s."""
        return self.npts * self.dt

    @property
    def pga(self):
        """Peak ground acceleration, m/s^2 (absolute value)."""
        return float(np.max(np.abs(self.acc)))

    @property
    def pga_signed(self):
        """The sample of largest magnitude, with its sign, m/s^2."""
        return float(self.acc[int(np.argmax(np.abs(self.acc)))])


# ----------------------------------------------------------------- reading ---

_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[EeDd][-+]?\d+)?"
_HEADER_PATTERNS = (
    re.compile(rf"NPTS\s*=\s*(\d+)\s*,?\s*DT\s*=\s*({_NUM})", re.IGNORECASE),
    re.compile(rf"^\s*(\d+)\s+({_NUM})\s+NPTS\s*,\s*DT", re.IGNORECASE),
)
_AT2_HEADER_SCAN = 8  # the NPTS/DT line is the 4th in every known variant; allow some slack


def load_ground_motion(path, units="m/s^2"):
    """Read a ground acceleration from a PEER AT2 file or two-column text.

    Parameters
    ----------
    path : str or Path
        The file.  AT2 is recognized by its NPTS/DT header line (any extension).
    units : {"m/s^2", "g"}, optional
        Units of a two-column file's acceleration column (AT2 files say their
        own units in the header).

    Returns
    -------
    GroundMotion
        Acceleration in m/s^2.

    Raises
    ------
    GroundMotionError
        Missing/empty file, truncated AT2 (with expected and found counts),
        non-numeric values, non-uniform time; the message names the file.
    """
    path = Path(path)
    if units not in ("m/s^2", "g"):
        raise GroundMotionError(f"units: expected 'm/s^2' or 'g', got {units!r}")
    if not path.is_file():
        raise GroundMotionError(f"{path}: no such file")
    text = path.read_bytes().decode("latin-1")
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        raise GroundMotionError(f"{path}: empty file")
    for index, line in enumerate(lines[:_AT2_HEADER_SCAN]):
        for pattern in _HEADER_PATTERNS:
            match = pattern.search(line)
            if match:
                return _read_at2(path, lines, index, int(match.group(1)), _float(match.group(2)))
    return _read_two_column(path, lines, units)


def _float(token):
    return float(token.replace("D", "E").replace("d", "e"))


def _read_at2(path, lines, header_index, npts, dt):
    header = lines[:header_index + 1]
    if not dt > 0 or npts <= 0:
        raise GroundMotionError(f"{path}: header gives NPTS={npts}, DT={dt}; both must be positive")
    units_line = " ".join(header).upper()
    if "UNITS OF G" not in units_line and not re.search(r"\bIN G\b|\(G\)", units_line):
        raise GroundMotionError(f"{path}: AT2 header does not say the values are in g")
    values = []
    for lineno, line in enumerate(lines[header_index + 1:], start=header_index + 2):
        for token in line.split():
            try:
                values.append(_float(token))
            except ValueError:
                raise GroundMotionError(
                    f"{path}: non-blank line {lineno}: '{token}' is not a number") from None
    if len(values) < npts:
        raise GroundMotionError(f"{path}: truncated AT2: header says NPTS={npts}, found {len(values)} values")
    if len(values) > npts:
        raise GroundMotionError(f"{path}: AT2 has {len(values)} values but the header says NPTS={npts}")
    acc = np.asarray(values, dtype=float) * G
    if not np.all(np.isfinite(acc)):
        raise GroundMotionError(f"{path}: non-finite acceleration values")
    source = {"path": str(path), "format": "PEER AT2", "header": [h.strip() for h in header],
              "units": "g", "npts": npts, "dt": dt}
    return GroundMotion(path.stem, dt, acc, source)


def _read_two_column(path, lines, units):
    rows = []
    for lineno, line in enumerate(lines, start=1):
        if line.lstrip().startswith(("#", "%")):
            continue  # comment lines (as MATLAB and numpy.savetxt write them)
        fields = line.replace(",", " ").split()
        if len(fields) != 2:
            raise GroundMotionError(
                f"{path}: non-blank line {lineno}: expected 2 columns (t, a) or an AT2 NPTS/DT header, "
                f"got {len(fields)} fields")
        try:
            rows.append((_float(fields[0]), _float(fields[1])))
        except ValueError:
            raise GroundMotionError(f"{path}: non-blank line {lineno}: '{line.strip()}' is not two numbers") from None
    data = np.asarray(rows, dtype=float)
    if data.shape[0] < 2:
        raise GroundMotionError(f"{path}: need at least 2 samples, found {data.shape[0]}")
    t, a = data[:, 0], data[:, 1]
    if not np.all(np.isfinite(data)):
        k = int(np.argmax(~np.all(np.isfinite(data), axis=1)))
        raise GroundMotionError(f"{path}: sample {k + 1}: expected finite t and a, found {data[k].tolist()}")
    steps = np.diff(t)
    dt = (t[-1] - t[0]) / (t.size - 1)
    if not dt > 0:
        raise GroundMotionError(f"{path}: time column does not increase")
    worst = int(np.argmax(np.abs(steps - dt)))
    if abs(steps[worst] - dt) > 1e-3 * dt:
        raise GroundMotionError(f"{path}: non-uniform time: step {worst + 1} is {steps[worst]:.6g} s, "
                                f"mean {dt:.6g} s")
    acc = a * (G if units == "g" else 1.0)
    source = {"path": str(path), "format": "two-column text", "units": units, "t0": float(t[0])}
    return GroundMotion(path.stem, float(dt), acc, source)


# ------------------------------------------------------------- conversion ---


@dataclass
class TableCommand:
    """A table displacement command made from a ground motion.

    Attributes
    ----------
    fs : float
        Loop rate, Hz.
    displacement : ndarray
        Table displacement command, m.
    velocity, acceleration : ndarray
        Its backward-difference derivatives, m/s and m/s^2 (what the table is asked to do).
    ground_acc : ndarray
        The scaled, time-scaled ground acceleration resampled to ``fs`` (before
        band-limiting; padded with zeros like the command), m/s^2.
    peaks : dict
        Absolute peaks ``displacement`` (m), ``velocity`` (m/s), ``acceleration`` (m/s^2).
    scale, time_scale : float
        Amplitude and time scaling used.
    band : tuple of float
        Band-pass corners, Hz (model time).
    pad : float
        Zero padding at each end, s.
    name : str
        Name of the ground motion it was made from.
    """

    fs: float
    displacement: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    ground_acc: np.ndarray
    peaks: dict
    scale: float
    time_scale: float
    band: tuple
    pad: float
    name: str = ""

    @property
    def t(self):
        """Sample times, s, starting at 0."""
        return np.arange(self.displacement.size) / self.fs


def _positive(name, value):
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise GroundMotionError(f"{name}: must be a positive number, got {value!r}")
    return value


def _cosine_ramp(n):
    """Rising half-cosine of ``n`` samples from 0 to (almost) 1, zero slope at 0."""
    return 0.5 * (1.0 - np.cos(np.pi * np.arange(n) / max(n, 1)))


def _taper(x, n):
    y = x.copy()
    n = min(n, x.size // 2)
    if n > 0:
        ramp = _cosine_ramp(n)
        y[:n] *= ramp
        y[-n:] *= ramp[::-1]
    return y


def _resample(x, fs_in, fs_out):
    """Resample a band-limited signal from ``fs_in`` to ``fs_out`` (Hz)."""
    from scipy import interpolate, signal

    ratio = Fraction(fs_out / fs_in).limit_denominator(200)
    if abs(float(ratio) - fs_out / fs_in) <= 1e-9 * fs_out / fs_in and max(ratio.numerator, ratio.denominator) <= 5000:
        return signal.resample_poly(x, ratio.numerator, ratio.denominator)
    n_out = int(round(x.size * fs_out / fs_in))
    spline = interpolate.CubicSpline(np.arange(x.size) / fs_in, x)
    return spline(np.clip(np.arange(n_out) / fs_out, 0.0, (x.size - 1) / fs_in))


def _integrate_twice(a, fs):
    """Displacement whose second derivative is ``a`` minus its mean, by FFT (no drift)."""
    n = int(2 ** math.ceil(math.log2(2 * a.size)))
    spectrum = np.fft.rfft(a, n)
    omega = 2.0 * np.pi * np.fft.rfftfreq(n, 1.0 / fs)
    spectrum[0] = 0.0
    spectrum[1:] /= -(omega[1:] ** 2)
    d = np.fft.irfft(spectrum, n)[: a.size]
    # The periodic solution is defined up to a straight line (zero mean over the
    # FFT length, not zero at the ends); a line has no acceleration, so removing
    # the one through the end points pins both ends to 0 without changing d''.
    return d - (d[0] + (d[-1] - d[0]) * np.linspace(0.0, 1.0, d.size))


def motion_to_table_command(motion, fs=1000.0, scale=1.0, time_scale=1.0, band=(0.1, 20.0),
                            taper=1.0, pad=None, order=4):
    """Turn a ground motion into a table displacement command at the loop rate.

    Parameters
    ----------
    motion : GroundMotion
        The ground acceleration (m/s^2).
    fs : float, optional
        Loop rate of the command, Hz (default 1000).
    scale : float, optional
        Amplitude factor on the acceleration (default 1; negative flips the sign).
    time_scale : float, optional
        Time compression factor (> 0): model time = prototype time / time_scale,
        accelerations unchanged (see the module docstring).
    band : (float, float), optional
        Band-pass corners in Hz of model time (default 0.1-20 Hz).  The upper
        corner must lie below the time-scaled record's Nyquist frequency.
    taper : float, optional
        Cosine taper at both ends of the record, s of model time (default 1).
    pad : float, optional
        Zeros added at each end, s (default ``1.5 / band[0]``).
    order : int, optional
        Butterworth order of each band edge before the forward-backward pass (default 4).

    Returns
    -------
    TableCommand
        Displacement (m), achieved velocity and acceleration and their peaks.
    """
    from scipy import signal

    fs = _positive("fs", fs)
    time_scale = _positive("time_scale", time_scale)
    scale = float(scale)
    if not math.isfinite(scale):
        raise GroundMotionError(f"scale: must be finite, got {scale!r}")
    lo, hi = (float(b) for b in band)
    fs_model = time_scale / motion.dt
    if not 0 < lo < hi:
        raise GroundMotionError(f"band: need 0 < low < high, got ({lo}, {hi}) Hz")
    nyquist = min(fs_model, fs) / 2.0
    if hi >= nyquist:
        raise GroundMotionError(
            f"band: upper corner {hi} Hz must be below the Nyquist frequency {nyquist:.4g} Hz "
            f"(record dt {motion.dt} s, time_scale {time_scale}, fs {fs} Hz)")
    pad = 1.5 / lo if pad is None else float(pad)
    if pad < 0 or taper < 0:
        raise GroundMotionError(f"pad and taper must be >= 0, got pad={pad}, taper={taper}")

    a = scale * np.asarray(motion.acc, dtype=float)
    a = signal.detrend(a, type="linear")
    a = _taper(a, int(round(taper * fs_model)))
    n_pad = int(round(pad * fs_model))
    a = np.concatenate([np.zeros(n_pad), a, np.zeros(n_pad)])
    raw = np.concatenate([np.zeros(n_pad), scale * motion.acc, np.zeros(n_pad)])
    sos = signal.butter(order, [lo, hi], btype="bandpass", fs=fs_model, output="sos")
    a_band = signal.sosfiltfilt(sos, a)
    a_fs = _resample(a_band, fs_model, fs)
    d = _integrate_twice(a_fs, fs)
    d = _taper(d, int(round(pad * fs)))
    d[0] = d[-1] = 0.0
    v, acc = command_derivatives(d, fs)
    ground = _resample(raw, fs_model, fs)[: d.size]
    if ground.size < d.size:
        ground = np.concatenate([ground, np.zeros(d.size - ground.size)])
    peaks = peaks_of(d, fs)
    return TableCommand(fs, d, v, acc, ground, peaks, scale, time_scale, (lo, hi), pad, motion.name)


def feasibility(command, limits=TABLE_LIMITS):
    """Check a table command against the table's limits.

    Parameters
    ----------
    command : TableCommand
        From :func:`motion_to_table_command`.
    limits : rths_design.limits.MotionLimits, optional
        Default: the table's (stroke minus margin, velocity and acceleration limits).

    Returns
    -------
    rths_design.limits.Feasibility
        Each peak, its ratio to the limit, the binding limit and the largest
        feasible scale ``command.scale / max(peak / limit)`` (exact: the
        conversion is linear in ``scale``).
    """
    return check_peaks(command.peaks, limits, scale=command.scale)


# ------------------------------------------------------------- stochastic ---


def kanai_tajimi_psd(omega, s0, omega_g, zeta_g):
    """Two-sided Kanai-Tajimi power spectral density.

    Parameters
    ----------
    omega : array_like
        Circular frequency, rad/s.
    s0 : float
        Bedrock white-noise intensity, (m/s^2)^2 s/rad (two-sided).
    omega_g : float
        Ground filter frequency, rad/s.
    zeta_g : float
        Ground filter damping ratio.

    Returns
    -------
    ndarray
        S(omega), (m/s^2)^2 s/rad; the variance is the integral over (-inf, inf).
    """
    w2 = np.asarray(omega, dtype=float) ** 2
    num = omega_g ** 4 + 4.0 * zeta_g ** 2 * omega_g ** 2 * w2
    den = (omega_g ** 2 - w2) ** 2 + 4.0 * zeta_g ** 2 * omega_g ** 2 * w2
    return s0 * num / den


def jennings_envelope(t, t1, t2, c):
    """Jennings-Housner-Tsai envelope: (t/t1)^2, then 1 until t2, then exp(-c (t - t2)).

    Parameters
    ----------
    t : array_like
        Time, s.
    t1, t2 : float
        End of the rise and end of the plateau, s (0 < t1 <= t2).
    c : float
        Decay rate, 1/s.

    Returns
    -------
    ndarray
        Envelope values in [0, 1].
    """
    t = np.asarray(t, dtype=float)
    return np.where(t < t1, (t / t1) ** 2, np.where(t <= t2, 1.0, np.exp(-c * (t - t2))))


def kanai_tajimi(duration=20.0, dt=0.005, omega_g=5.0 * math.pi, zeta_g=0.6, s0=None, pga=None,
                 envelope=(2.0, 8.0, 0.4), seed=0):
    """A seeded Kanai-Tajimi ground acceleration with an envelope.

    Parameters
    ----------
    duration : float, optional
        Length, s (default 20).
    dt : float, optional
        Sample interval, s (default 0.005).
    omega_g : float, optional
        Ground filter frequency, rad/s (default 5 pi: 2.5 Hz, a firm soil).
    zeta_g : float, optional
        Ground filter damping (default 0.6).
    s0 : float, optional
        Two-sided bedrock intensity, (m/s^2)^2 s/rad.  Default: chosen so that
        the stationary RMS is 1 m/s^2 when ``pga`` is not given.
    pga : float, optional
        If given, the result is scaled to this peak, m/s^2 (the spectrum's shape stays).
    envelope : (t1, t2, c) or None, optional
        Jennings envelope parameters (s, s, 1/s); None for the stationary process.
    seed : int, optional
        Seed of :func:`numpy.random.default_rng`.

    Returns
    -------
    GroundMotion
        Acceleration in m/s^2; ``source`` holds the parameters.

    Notes
    -----
    Gaussian white noise of two-sided intensity ``s0`` (variance ``2 pi s0 / dt``)
    is shaped by ``sqrt(S(w) / s0)`` in the frequency domain (a circular,
    zero-phase filter: the stationary part has exactly the KT spectrum in
    expectation), then multiplied by the envelope.
    """
    duration = _positive("duration", duration)
    dt = _positive("dt", dt)
    omega_g = _positive("omega_g", omega_g)
    zeta_g = _positive("zeta_g", zeta_g)
    n = sample_count(duration, 1.0 / dt, "duration")  # refused before anything is allocated
    if n < 4:
        raise GroundMotionError(f"duration: {duration} s at dt {dt} s gives fewer than 4 samples")
    if s0 is None:
        # Variance of the KT process over (-inf, inf) is pi s0 wg (1 + 4 zg^2) / (2 zg).
        s0 = 2.0 * zeta_g / (math.pi * omega_g * (1.0 + 4.0 * zeta_g ** 2))
    s0 = _positive("s0", s0)
    rng = np.random.default_rng(seed)
    white = rng.standard_normal(n) * math.sqrt(2.0 * math.pi * s0 / dt)
    omega = 2.0 * np.pi * np.fft.rfftfreq(n, dt)
    shaped = np.fft.irfft(np.fft.rfft(white) * np.sqrt(kanai_tajimi_psd(omega, 1.0, omega_g, zeta_g)), n)
    t = np.arange(n) * dt
    if envelope is not None:
        t1, t2, c = (float(e) for e in envelope)
        if not (0 < t1 <= t2 and c >= 0):
            raise GroundMotionError(f"envelope: need 0 < t1 <= t2 and c >= 0, got {envelope!r}")
        shaped = shaped * jennings_envelope(t, t1, t2, c)
    if pga is not None:
        shaped = shaped * (_positive("pga", pga) / np.max(np.abs(shaped)))
    params = {"format": "Kanai-Tajimi", "omega_g": omega_g, "zeta_g": zeta_g, "s0": s0, "pga": pga,
              "envelope": list(envelope) if envelope is not None else None, "seed": seed,
              "duration": duration, "dt": dt}
    return GroundMotion(f"kanai-tajimi-seed{seed}", dt, shaped, params)
