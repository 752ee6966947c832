"""Evaluation of a test against a reference: tracking and response errors.

The criteria follow the RTHS benchmark problem of Silva, Gomez, Maghareh,
Dyke and Spencer (2020, Mechanical Systems and Signal Processing 134): the
tracking delay between a command and its measurement, normalized RMS and
peak tracking errors, and normalized RMS and peak errors of the responses
against a reference test (here: the fully physical test, or the full twin).

Conventions
-----------
* ``nrmse(x, ref) = rms(x - ref) / rms(ref)`` (dimensionless; 0.05 is 5 %),
  on the signals as given; :func:`lowpassed_nrmse` is the same after the
  zero-phase low-pass below (the one the response criteria use).
* Before response errors are taken, both signals are low-passed at
  ``lowpass_hz`` (default 20 Hz, twice the 0-10 Hz compensation band) with a
  zero-phase 4th-order Butterworth filter (``scipy.signal.sosfiltfilt``), so
  sensor noise above the band does not count as error.  The cutoff is stated
  in every result.
* Tracking delay: the lag (s) maximizing the cross-correlation of the
  measured against the commanded signal, refined to a fraction of a sample by
  band-limited interpolation of the correlation (from the zero-padded cross
  spectrum); positive means the measurement lags.
* Resonance peaks (:func:`frf_peaks`) are read off the project's H1 FRF
  estimate (:func:`rths_design.sysid.frf_estimation.estimate_frf`, Welch).
* A hybrid test (a record whose metadata names its Realization) is compared
  as a lab compares it (:func:`lab_errors`): on the accelerometers, each
  divided by its identified sensitivity when ``gains`` are given; the
  numerical floor (``num_a1``/``num_a2``) shifted to the accelerometers' lag;
  and the whole test aligned on the reference by its measured table motion
  (:func:`table_alignment`), since the full test is played without the
  hybrid loop's preview.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, signal

from rths_design.errors import InputError

__all__ = [
    "nrmse",
    "lowpassed_nrmse",
    "frf_peaks",
    "lowpass",
    "tracking_delay",
    "tracking_errors",
    "response_errors",
    "evaluate_records",
    "numerical_floor",
    "table_alignment",
    "shifted",
    "lab_errors",
    "Evaluation",
    "RESPONSE_CHANNELS",
    "LOWPASS_HZ",
]

#: Absolute floor accelerations compared between a test and its reference.
RESPONSE_CHANNELS = ("floor1_acc", "floor2_acc")
#: Hz; twice the compensation band.
LOWPASS_HZ = 20.0
#: (command, measured) pairs whose tracking is evaluated when both are present.
TRACKING_PAIRS = (("table_cmd", "table_pos"), ("cart1_cmd", "cart1_pos"), ("cart2_cmd", "cart2_pos"))


def _signal(x, name):
    a = np.asarray(x, dtype=float)
    if a.ndim != 1 or a.size < 8:
        raise InputError(f"{name} must be a 1-D signal of at least 8 samples, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{name} has non-finite values")
    return a


def lowpass(x, fs, cutoff=LOWPASS_HZ, order=4):
    """Zero-phase Butterworth low-pass of ``x`` sampled at ``fs`` Hz, cutoff in Hz.

    Parameters
    ----------
    x : array_like
        Signal (any unit), sampled at ``fs``, filtered along its last axis.
    fs : float
        Sample rate, Hz.
    cutoff : float
        Butterworth cutoff (-3 dB of one pass), Hz, in ``(0, fs / 2)``.
        Filtering forward and backward squares the magnitude, so the result
        is -6 dB at ``cutoff``, with zero phase everywhere.
    order : int
        Order of the one-pass Butterworth design (the forward-backward
        filter has twice the roll-off).

    Returns
    -------
    numpy.ndarray
        The filtered signal, same shape and unit as ``x``.
    """
    if not 0 < cutoff < fs / 2:
        raise InputError(f"low-pass cutoff {cutoff} Hz must lie in (0, {fs / 2}) Hz")
    sos = signal.butter(order, cutoff, fs=fs, output="sos")
    return signal.sosfiltfilt(sos, x)


def nrmse(x, ref):
    """Normalized RMS error ``rms(x - ref) / rms(ref)`` of the signals as given (no filtering).

    Parameters
    ----------
    x, ref : array_like
        Signals of equal length (any unit, the same for both).

    Returns
    -------
    float

    Examples
    --------
    >>> nrmse([1.0, -1.0], [1.0, -1.0])
    0.0
    """
    x = np.asarray(x, float)
    ref = np.asarray(ref, float)
    if x.shape != ref.shape:
        raise InputError(f"signals have different lengths: {x.size} and {ref.size}")
    r = np.sqrt(np.mean(ref ** 2))
    if r == 0:
        raise InputError("reference signal is identically zero; its NRMSE is undefined")
    return float(np.sqrt(np.mean((x - ref) ** 2)) / r)


def lowpassed_nrmse(x, ref, fs, lowpass_hz=LOWPASS_HZ):
    """Normalized RMS error ``rms(e) / rms(ref)`` after a zero-phase low-pass of both signals.

    The response criterion (:func:`response_errors`' ``nrmse``): both are
    filtered by :func:`lowpass` first, so sensor noise above the band does
    not count as error.

    Parameters
    ----------
    x, ref : array_like
        Same length, same sample rate, 1-D, finite, at least 8 samples
        (absolute accelerations, m/s^2).
    fs : float
        Sample rate, Hz.
    lowpass_hz : float
        Cutoff of the 4th-order Butterworth low-pass applied forward-backward
        to both, Hz (20 Hz: twice the compensation band).

    Returns
    -------
    float
    """
    return nrmse(lowpass(_signal(x, "signal"), fs, lowpass_hz), lowpass(_signal(ref, "reference"), fs, lowpass_hz))


def tracking_delay(command, measured, fs, max_lag=0.1):
    """Delay of ``measured`` behind ``command`` by cross-correlation, s.

    Parameters
    ----------
    command, measured : array_like
        Commanded and measured signals (same unit), sampled at ``fs``.
    fs : float
        Sample rate, Hz.
    max_lag : float
        Largest delay searched either way, s.

    Returns
    -------
    float
        Delay in s (positive: the measurement lags), to a fraction of a sample.
    """
    c = _signal(command, "command") - np.mean(command)
    m = _signal(measured, "measured") - np.mean(measured)
    if c.size != m.size:
        raise InputError(f"command and measured have different lengths: {c.size} and {m.size}")
    n_lag = max(1, min(int(round(max_lag * fs)), c.size - 2))
    # Zero-padded cross-spectrum: the correlation at any real lag is its
    # band-limited interpolation, so the peak is refined without a parabola's
    # bias on the broad peaks of low-pass signals.
    n_fft = int(2 ** np.ceil(np.log2(2 * c.size)))
    cross = np.conj(np.fft.rfft(c, n_fft)) * np.fft.rfft(m, n_fft)
    xc = np.fft.irfft(cross, n_fft)
    lags = np.r_[np.arange(0, n_lag + 1), np.arange(-n_lag, 0)]
    i = int(lags[np.argmax(xc[lags])])
    f = np.fft.rfftfreq(n_fft)
    weight = np.where((f == 0) | (f == 0.5), 1.0, 2.0)

    def neg_corr(lag):
        return -float(np.sum(weight * (cross * np.exp(2j * np.pi * f * lag)).real))

    best = optimize.minimize_scalar(neg_corr, bounds=(i - 1.0, i + 1.0), method="bounded",
                                    options={"xatol": 1e-6})
    return float(best.x / fs)


def tracking_errors(command, measured, fs):
    """Benchmark tracking criteria of a command/measurement pair.

    Parameters
    ----------
    command : array_like
        Commanded signal, 1-D, finite, at least 8 samples, not identically
        zero (e.g. ``table_cmd``, m).
    measured : array_like
        Its measurement, same length and unit (e.g. ``table_pos``, m).
    fs : float
        Sample rate of both, Hz.

    Returns
    -------
    dict
        ``delay_s`` (cross-correlation), ``nrmse`` (rms error / rms command),
        ``peak_error`` (max |error| / max |command|).
    """
    c = _signal(command, "command")
    m = _signal(measured, "measured")
    peak = np.max(np.abs(c))
    if peak == 0:
        raise InputError("command is identically zero; tracking errors are undefined")
    return {
        "delay_s": tracking_delay(c, m, fs),
        "nrmse": nrmse(m, c),
        "peak_error": float(np.max(np.abs(m - c)) / peak),
    }


def response_errors(response, reference, fs, lowpass_hz=LOWPASS_HZ):
    """Response criteria of one signal against its reference.

    Both are low-passed at ``lowpass_hz`` (zero phase) first.

    Parameters
    ----------
    response : array_like
        Response of the test, 1-D, finite, at least 8 samples (e.g.
        ``floor2_acc``, m/s^2).
    reference : array_like
        The same channel from the reference test, same length and unit; its
        filtered peak must not be zero.
    fs : float
        Sample rate of both, Hz.
    lowpass_hz : float
        Cutoff of the zero-phase low-pass applied to both, Hz (see
        :func:`lowpass`), in ``(0, fs / 2)``.

    Returns
    -------
    dict
        ``nrmse``, ``peak_error`` (|peak - reference peak| / reference peak),
        ``max_error`` (max |error| / reference peak), the two peaks, and the
        ``lowpass_hz`` used.
    """
    x = lowpass(_signal(response, "response"), fs, lowpass_hz)
    r = lowpass(_signal(reference, "reference"), fs, lowpass_hz)
    if x.size != r.size:
        raise InputError(f"response and reference have different lengths: {x.size} and {r.size}")
    peak_r = float(np.max(np.abs(r)))
    peak_x = float(np.max(np.abs(x)))
    return {
        "nrmse": nrmse(x, r),
        "peak_error": abs(peak_x - peak_r) / peak_r,
        "max_error": float(np.max(np.abs(x - r)) / peak_r),
        "peak": peak_x,
        "reference_peak": peak_r,
        "lowpass_hz": float(lowpass_hz),
    }


def frf_peaks(u, y, fs, bands, nperseg=16384):
    """Resonance peaks of the H1 FRF ``y/u``: frequency (Hz, parabolic interpolation of ln|H|) and level (dB).

    Parameters
    ----------
    u, y : array_like
        Input and output.
    fs : float
        Hz.
    bands : sequence of (float, float)
        One search band per mode, Hz.
    nperseg : int
        Welch segment length.

    Returns
    -------
    list of (float, float)
    """
    from rths_design.sysid.frf_estimation import estimate_frf

    frf = estimate_frf(np.asarray(u, float), np.asarray(y, float), fs, method="welch", estimator="H1",
                       nperseg=nperseg)
    f, mag = frf.freq, np.abs(frf.response[0])
    df = 1.0 / (nperseg * (1.0 / fs))  # the line spacing, as numpy.fft.rfftfreq computes it
    out = []
    for lo, hi in bands:
        sel = np.flatnonzero((f > lo) & (f < hi))
        if sel.size < 3:
            raise InputError(f"frf_peaks: band ({lo}, {hi}) Hz holds fewer than 3 frequencies")
        i = int(sel[np.argmax(mag[sel])])
        y0, y1, y2 = np.log(mag[i - 1:i + 2])
        shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
        peak = y1 - 0.25 * (y0 - y2) * shift
        out.append((float(f[i] + shift * df), float(20 * np.log10(np.e) * peak)))
    return out


@dataclass
class Evaluation:
    """Result of :func:`evaluate_records`.

    Attributes
    ----------
    tracking : dict
        Per tracked pair (``"table_cmd->table_pos"``): delay, NRMSE, peak error.
    responses : dict
        Per response channel: NRMSE, peak errors against the reference.
    samples : int
        Samples compared (the shorter record's length).
    lowpass_hz : float
        Cutoff applied to responses before comparing.
    realization : int
        The test's Realization (0: not a hybrid test).
    alignment_s : float or None
        A hybrid test's lag behind the reference, s (:func:`table_alignment`), removed before comparing.
    gains : dict
        The accelerometer sensitivities the measured channels were divided by.
    """

    tracking: dict = field(default_factory=dict)
    responses: dict = field(default_factory=dict)
    samples: int = 0
    lowpass_hz: float = LOWPASS_HZ
    realization: int = 0
    alignment_s: float | None = None
    gains: dict = field(default_factory=dict)

    def to_dict(self):
        """Plain-JSON dictionary."""
        return {"tracking": self.tracking, "responses": self.responses, "samples": self.samples,
                "lowpass_hz": self.lowpass_hz, "realization": self.realization, "alignment_s": self.alignment_s,
                "gains": self.gains,
                "nrmse_definition": "rms(x - ref) / rms(ref), both zero-phase low-passed at lowpass_hz"}


def evaluate_records(record, reference, channels=RESPONSE_CHANNELS, lowpass_hz=LOWPASS_HZ, *, gains=None,
                     align=True):
    """Tracking of ``record`` and its responses against ``reference``.

    Parameters
    ----------
    record, reference : rths_design.io.Record
        The test and the reference test (same sample rate, same excitation,
        aligned at their first sample).
    channels : sequence of str
        Response channels compared; those absent from either record are skipped,
        but at least one must be in both (a hybrid test's numerical floor counts).
    lowpass_hz : float
        Zero-phase low-pass applied to responses before comparing, Hz.
    gains : dict, optional
        Accelerometer channel -> its identified sensitivity relative to the
        nominal: the channel is divided by it in both records.
    align : bool
        A hybrid test: align it on the reference by the measured table motion
        (:func:`lab_errors`).

    Returns
    -------
    Evaluation
    """
    if abs(record.fs - reference.fs) > 1e-9 * reference.fs:
        raise InputError(f"records have different sample rates: {record.fs} Hz and {reference.fs} Hz")
    n = min(record.n, reference.n)
    gains = _check_gains(gains)
    out = Evaluation(samples=int(n), lowpass_hz=float(lowpass_hz), realization=_realization(record), gains=gains)
    for cmd, meas in TRACKING_PAIRS:
        if cmd in record.channels and meas in record.channels and np.any(record[cmd] != 0):
            out.tracking[f"{cmd}->{meas}"] = tracking_errors(record[cmd], record[meas], record.fs)
    if out.realization:
        floors = [ch for ch in RESPONSE_CHANNELS if ch in channels]
        if not floors:
            raise InputError(f"a Realization {out.realization} test is compared on {', '.join(RESPONSE_CHANNELS)}: "
                             f"the channels must name at least one of them, got {list(channels)}")
        errors, lag = lab_errors(reference, record, gains=gains, align=align, lowpass_hz=lowpass_hz)
        out.responses = {ch: errors[ch] for ch in floors}
        out.alignment_s = lag
        return out
    shared = [c for c in channels if c in record.channels and c in reference.channels]
    if not shared:
        raise InputError(f"no response channel of {list(channels)} is in both records")
    for c in shared:
        g = gains.get(c, 1.0)
        out.responses[c] = response_errors(np.asarray(record[c][:n]) / g, np.asarray(reference[c][:n]) / g,
                                           record.fs, lowpass_hz)
    return out


#: Per Realization, the numerical floor's (accelerometer channel, record channel) and the physical floor.
_NUMERICAL = {1: ("floor1_acc", "num_a1"), 2: ("floor2_acc", "num_a2")}
_PHYSICAL = {1: "floor2_acc", 2: "floor1_acc"}


def _check_gains(gains):
    out = {}
    for name, value in dict(gains or {}).items():
        g = float(value)
        if not (np.isfinite(g) and 0.5 < g < 2.0):
            raise InputError(f"gains: {name}'s sensitivity must be in (0.5, 2), got {value!r}")
        out[str(name)] = g
    return out


def _realization(record):
    """The Realization of a hybrid test's record (its metadata), 0 for any other record."""
    r = (record.metadata or {}).get("test", {}).get("realization", 0)
    return int(r) if r in (1, 2) else 0


def _test_channel(record, name):
    if name not in record.channels:
        raise InputError(f"{getattr(record, 'path', 'record')}: a Realization {_realization(record)} test record "
                         f"lacks {name!r}")
    return np.asarray(record[name], float)


def numerical_floor(record, name, sensor_delay=None):
    """A numerical floor's acceleration, shifted to carry the same lag as a measured accelerometer.

    The runtime records ``num_*`` signals ``num_time_lag`` behind the
    physical time (the record's ``test`` metadata); the accelerometers read
    ``sensor_delay`` behind it (default the test's ``delays.sensor``).

    Parameters
    ----------
    record : rths_design.io.Record
        A hybrid test's record.
    name : str
        The numerical channel (``num_a1``, ``num_a2``).
    sensor_delay : float, optional
        The accelerometers' delay, s.

    Returns
    -------
    numpy.ndarray
        m/s^2, at the record's samples.
    """
    test = (record.metadata or {}).get("test", {})
    if sensor_delay is None:
        sensor_delay = test.get("delays", {}).get("sensor", 0.0)
    lag = test.get("num_time_lag", 0.0) - sensor_delay
    t = record.t - record.t[0]
    return np.interp(t + lag, t, _test_channel(record, name))


def table_alignment(reference, record):
    """Lag (s) of a hybrid test's ground motion behind the reference's, from the measured table motions.

    In the full test the ground is the measured table position; in Realization
    2 too; in Realization 1 the table carries ``x_g + x_1``, so the ground is
    the measured table position less the numerical ``x_1`` (aligned to
    physical time).  Both are what a lab records.

    Parameters
    ----------
    reference, record : rths_design.io.Record
        The full test and the hybrid test.

    Returns
    -------
    float
        Lag, s (positive: the hybrid test's ground comes later).
    """
    n = min(reference.n, record.n)
    ground = _test_channel(record, "table_pos")
    if _realization(record) == 1:
        lag = record.metadata.get("test", {}).get("num_time_lag", 0.0)
        t = record.t - record.t[0]
        ground = ground - np.interp(t + lag, t, _test_channel(record, "num_x1"))
    if "table_pos" not in reference.channels:
        raise InputError("the reference record lacks 'table_pos': the tests are aligned on their table motion")
    return tracking_delay(np.asarray(reference["table_pos"], float)[:n], ground[:n], record.fs)


def shifted(signal, lag, fs):
    """``signal`` moved ``lag`` s earlier (linear interpolation; the end held).

    Parameters
    ----------
    signal : array_like
        Samples at ``fs``.
    lag : float
        s.
    fs : float
        Hz.

    Returns
    -------
    numpy.ndarray
    """
    x = np.asarray(signal, float)
    t = np.arange(x.size) / fs
    return np.interp(t + lag, t, x)


def lab_errors(reference, record, *, gains=None, align=True, lowpass_hz=LOWPASS_HZ):
    """Per floor, NRMSE and peak errors of a hybrid test against the full test, on what a lab measures.

    The physical floor is its accelerometer, the numerical one the record's
    ``num_a1``/``num_a2`` (:func:`numerical_floor`); every measured
    acceleration, in both records, is divided by its sensitivity in
    ``gains`` (the numerical floor is in true units); the test is moved by
    its lag behind the reference (:func:`table_alignment`) and both are
    compared by :func:`response_errors`.

    Parameters
    ----------
    reference : rths_design.io.Record
        The full test (played with the same ground motion).
    record : rths_design.io.Record
        The hybrid test (its metadata names its Realization).
    gains : dict, optional
        Accelerometer channel -> identified sensitivity relative to the nominal.
    align : bool
        Align the hybrid test on the reference's measured table motion.
    lowpass_hz : float
        Zero-phase low-pass of both before comparing, Hz.

    Returns
    -------
    errors : dict
        ``floor1_acc`` and ``floor2_acc`` -> :func:`response_errors`.
    lag : float
        The alignment applied, s.
    """
    realization = _realization(record)
    if not realization:
        raise InputError(f"{getattr(record, 'path', 'record')}: not a hybrid test's record (no Realization in its "
                         f"metadata)")
    if abs(record.fs - reference.fs) > 1e-9 * reference.fs:
        raise InputError(f"records have different sample rates: {record.fs} Hz and {reference.fs} Hz")
    gains = _check_gains(gains)
    missing = [ch for ch in RESPONSE_CHANNELS if ch not in reference.channels]
    if missing:
        raise InputError(f"the reference record lacks {', '.join(missing)}: a hybrid test is compared with the full "
                         f"structure's test, both floors")
    numerical, physical = _NUMERICAL[realization], _PHYSICAL[realization]
    floors = {numerical[0]: numerical_floor(record, numerical[1]),
              physical: _test_channel(record, physical) / gains.get(physical, 1.0)}
    lag = table_alignment(reference, record) if align else 0.0
    n = min(reference.n, record.n)
    out = {}
    for ch in RESPONSE_CHANNELS:
        ref = np.asarray(reference[ch], float)[:n] / gains.get(ch, 1.0)
        out[ch] = response_errors(shifted(floors[ch], lag, record.fs)[:n], ref, record.fs, lowpass_hz)
    return out, float(lag)
