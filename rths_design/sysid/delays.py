"""Delays of the test loop: open-loop table and sensor delays, the table's in-band overshoot, the residual loop delay.

All spectral estimates are the project's one H1 estimator
(:func:`rths_design.sysid.frf_estimation.estimate_frf`, Welch, Hann window, half
overlap).  Conventions:

* A delay is positive when the output lags the input, in seconds, taken from
  the phase slope of the FRF over a band: ``angle H(j w) = -w tau``.
* ``delays_from_record`` names them as the bundle does (``table``: command
  index to encoder position; ``sensor``: an accelerometer behind the truth,
  here the encoder's second difference).
* ``trim_loop_delay`` takes the loop model as an argument (a Realization 1
  loop of :func:`rths_design.stability.realization1`), so identification
  does not depend on the stability layer.
"""

from __future__ import annotations

import numpy as np

from rths_design.errors import InputError
from rths_design.sysid.frf_estimation import estimate_frf

__all__ = ["estimate_delay", "delays_from_record", "accelerometer_gains", "sensor_calibration", "read_sensor_gains",
           "table_overshoot", "trim_loop_delay"]


def _h1(u, y, fs, nperseg, band=None):
    """The H1 estimate of ``y / u`` (Welch, ``nperseg`` samples a segment) over ``band`` (Hz)."""
    return estimate_frf(np.asarray(u, float), np.asarray(y, float), fs, method="welch", estimator="H1",
                        nperseg=nperseg, band=band)


def estimate_delay(u, y, fs, band=(0.5, 10.0), nperseg=4096):
    """Pure delay of ``y`` behind ``u`` from the phase slope of their FRF.

    Parameters
    ----------
    u, y : array_like
        Input and output, same length, sample rate ``fs``.
    fs : float
        Hz.
    band : (float, float)
        Frequencies used for the fit, Hz.
    nperseg : int
        Welch segment length.

    Returns
    -------
    float
        Delay, s: minus the least-squares slope of the unwrapped H1 phase
        against angular frequency (coherence-weighted).
    """
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    if u.shape != y.shape or u.size < 2 * nperseg:
        raise InputError(f"estimate_delay: need two equal-length signals of at least {2 * nperseg} samples")
    frf = _h1(u, y, fs, nperseg, band)
    if frf.freq.size < 3:
        raise InputError(f"estimate_delay: band {band} Hz holds fewer than 3 frequencies")
    phase = np.unwrap(np.angle(frf.response[0]))
    w = 2 * np.pi * frf.freq
    slope = np.polyfit(w, phase, 1, w=np.sqrt(np.clip(frf.coherence[0], 1e-6, 1.0)))[0]
    return float(-slope)


def delays_from_record(record, band=(0.5, 10.0)):
    """Table and accelerometer delays from an open-loop playback record.

    Parameters
    ----------
    record : object
        From :func:`rths_design.io.load_record`, with ``table_cmd``,
        ``table_pos`` and ``table_acc``.
    band : (float, float)
        Fit band, Hz.

    Returns
    -------
    dict
        ``table`` (s, command index to encoder position) and ``sensor`` (s,
        the accelerometer behind the encoder's second difference; the floor
        accelerometers are the same model as the table's).
    """
    fs = record.fs
    ch = record.channels
    for name in ("table_cmd", "table_pos", "table_acc"):
        if name not in ch:
            raise InputError(f"{getattr(record, 'path', 'record')}: lacks the channel {name!r}")
    cmd, pos, acc = (np.asarray(ch[n], float) for n in ("table_cmd", "table_pos", "table_acc"))
    enc_acc = _encoder_acceleration(pos, fs)
    return {"table": estimate_delay(cmd, pos, fs, band), "sensor": estimate_delay(enc_acc, acc, fs, band)}


def _encoder_acceleration(pos, fs):
    """Second difference of an encoder position, m/s^2 (0 at both ends)."""
    acc = np.zeros_like(pos)
    acc[1:-1] = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) * fs * fs
    return acc


def accelerometer_gains(record, floor_gains=None, band=(1.0, 4.0), nperseg=8192):
    """Sensitivities of the accelerometers relative to their nominal ones, from a playback record.

    The table accelerometer's is the magnitude of its FRF against the
    encoder's second difference (an acceleration without sensor error) over
    ``band``, well below the sensor's bandwidth where its dynamics are flat to
    1e-4; a floor accelerometer's is that times its gain relative to the
    table's, which the building fit finds
    (``ShearBuildingFit(sensor_gains=True).gains_``).

    Parameters
    ----------
    record : object
        From :func:`rths_design.io.load_record`, with ``table_pos`` and ``table_acc``.
    floor_gains : dict, optional
        Floor channel -> its gain relative to ``table_acc`` (the building fit's).
    band : (float, float)
        Band of the magnitude average, Hz.
    nperseg : int
        Welch segment length.

    Returns
    -------
    dict
        ``table_acc`` and each channel of ``floor_gains`` -> sensitivity
        relative to the nominal (1: as the rig's constants say).
    """
    fs = record.fs
    for name in ("table_pos", "table_acc"):
        if name not in record.channels:
            raise InputError(f"{getattr(record, 'path', 'record')}: lacks the channel {name!r}")
    pos = np.asarray(record["table_pos"], float)
    frf = _h1(_encoder_acceleration(pos, fs), np.asarray(record["table_acc"], float), fs, nperseg, band)
    coh = np.ones(frf.freq.size) if frf.coherence is None else np.asarray(frf.coherence[0])
    g0 = float(np.sum(coh * np.abs(frf.response[0])) / np.sum(coh))
    out = {"table_acc": g0}
    for name, rel in (floor_gains or {}).items():
        out[name] = g0 * float(rel)
    return out


def sensor_calibration(relative, record=None, *, fit=None, record_name=None):
    """The ``sensor_gains`` block of a building document: each accelerometer's sensitivity and where it came from.

    Parameters
    ----------
    relative : dict
        Floor channel -> its gain relative to the FRFs' input ``table_acc``
        (``ShearBuildingFit(sensor_gains=True).gains_``).
    record : object, optional
        A playback record with ``table_pos`` and ``table_acc``
        (:func:`accelerometer_gains` calibrates the table accelerometer on its
        encoder); without it the table accelerometer is taken at its nominal
        sensitivity and the floors' gains are relative to it.
    fit : dict, optional
        What fitted the relative gains (recorded as given).
    record_name : str, optional
        The record's file, recorded.

    Returns
    -------
    dict
        ``gains`` (channel -> sensitivity relative to the nominal, 1: as the
        rig's constants say), ``relative_to_table`` and ``sources`` (per
        channel: ``identified`` with the record or fit, or ``nominal``).
    """
    relative = {str(k): float(v) for k, v in relative.items()}
    fit_source = dict(fit or {}, source="identified")
    if record is None:
        gains = dict({"table_acc": 1.0}, **relative)
        sources = {"table_acc": {"source": "nominal", "note": "not calibrated: the floors' gains are relative to "
                                                             "the table accelerometer's"}}
    else:
        gains = accelerometer_gains(record, relative)
        sources = {"table_acc": {"source": "identified", "record": record_name,
                                 "fit": "accelerometer_gains: its FRF against the encoder's second difference, 1-4 Hz"}}
    for name in relative:
        sources[name] = dict(fit_source, relative_to="table_acc")
    return {"gains": gains, "relative_to_table": relative, "sources": sources}


def read_sensor_gains(document, source="building"):
    """The accelerometers' sensitivities of a building document (:func:`sensor_calibration`), None without them.

    Parameters
    ----------
    document : dict
        A building document (``rths building -o``), parsed.
    source : str
        Its name, for messages.

    Returns
    -------
    (dict, dict) or None
        ``gains`` (channel -> sensitivity relative to the nominal) and the
        block's ``sources``; None when the document has no block.
    """
    block = document.get("sensor_gains") if isinstance(document, dict) else None
    if block is None:
        return None
    gains = block.get("gains") if isinstance(block, dict) else None
    if not isinstance(gains, dict) or not gains:
        raise InputError(f"{source}: malformed sensor_gains (expected {{'gains': {{CHANNEL: GAIN}}, ...}})")
    out = {}
    for name, value in gains.items():
        if not (isinstance(value, (int, float)) and np.isfinite(value) and 0.5 < value < 2.0):
            raise InputError(f"{source}: sensor_gains.gains.{name} must be a sensitivity in (0.5, 2), got {value!r}")
        out[str(name)] = float(value)
    return out, dict(block.get("sources") or {})


def table_overshoot(cmd, pos, fs, band=(0.5, 10.0), nperseg=4096):
    """Coefficient ``g`` of the table's in-band gain ``|G(j w)| = 1 + g w^2`` (s^2), by least squares.

    The position loop with velocity feed-forward overshoots in the band like
    a second-order system well above it; sending ``x - g x''`` instead of
    ``x`` cancels it to first order (acceleration feed-forward).

    Parameters
    ----------
    cmd, pos : array_like
        Table command and encoder position, m.
    fs : float
        Hz.
    band : (float, float)
        Fit band, Hz.
    nperseg : int
        Welch segment length.

    Returns
    -------
    float
        ``g``, s^2.
    """
    frf = _h1(cmd, pos, fs, nperseg, band)
    w2 = (2 * np.pi * frf.freq) ** 2
    mag = np.abs(frf.response[0])
    return float(np.sum(w2 * (mag - 1.0)) / np.sum(w2 * w2))


def trim_loop_delay(ground_acc, floor_acc, fs, loop, floor=2, band=(0.8, 6.0), span=0.003, nperseg=8192,
                    reference=None, method="time", cutoff=20.0):
    """Residual loop delay of a Realization 1 trial run.

    The delays the bundle compensates are identified open loop (table and
    sensor separately); what is left over in the closed loop (a fraction of a
    sample of timing, the table's in-band dynamics) shows as a shift of the
    second mode and of its damping.  The loop model ``loop`` gives how a
    residual delay ``d`` (``d < 0``: over-compensation) changes the floor's
    response, ``M(d)``, and ``d`` is fitted so that the trial matches the
    target:

    * ``method="time"`` (default): the loop model's response ``M(d) a_g`` to
      the trial's own ground acceleration (a linear convolution) against the
      trial's measured floor acceleration, both low-passed at ``cutoff``:
      least squares in time, the NRMSE the test is judged by, so the modes'
      peaks weigh as much as they do in the response.  The ``d`` at which
      the model reproduces the trial is the residual the trial had.
    * ``method="frf"``: least squares on the log of the complex ratio of
      Welch FRFs, against ``M(0)`` or a measured FRF of the reference
      structure (``reference``).  Measured on the twin this is ill-conditioned:
      Welch segments (8 s) are wider than the modes' half-power bands
      (0.03 Hz), and the answer moves from -0.9 to +0.5 ms with the segment
      length and band while the earthquakes' NRMSE optimum stays at
      -0.4 ms; kept for comparison.

    Parameters
    ----------
    ground_acc, floor_acc : array_like
        Ground acceleration the numerical story was driven with and a floor's
        absolute acceleration (m/s^2), from a trial run (BLWN), as recorded:
        both lag the truth by the sensor delay.
    fs : float
        Hz.
    loop : object
        The Realization 1 loop model of the test's (identified) reference
        structure, ``rths_design.stability.realization1(building)``: its
        ``frf(f_hz, tau=d)`` gives ``{"floor1": ..., "floor2": ...}``, the
        floors' response per unit ground acceleration at a total loop delay
        ``d`` (s).
    floor : int
        Which floor's acceleration ``floor_acc`` is (1 or 2).
    band : (float, float)
        ``method="frf"``: frequencies used, Hz.
    span : float
        Residual delays searched in ``[-span, span]``, s.
    nperseg : int
        ``method="frf"``: Welch segment length.
    reference : (array_like, array_like), optional
        ``method="frf"``: ground and the same floor's acceleration of the
        reference structure's own test (m/s^2).
    method : {"time", "frf"}
        See above.
    cutoff : float
        ``method="time"``: low-pass of the comparison, Hz.

    Returns
    -------
    float
        The residual delay, s: add it to ``delays.sensor``.
    """
    from scipy import fft, optimize

    if method not in ("time", "frf"):
        raise InputError(f"method must be 'time' or 'frf', got {method!r}")
    if reference is not None and method != "frf":
        raise InputError("trim_loop_delay: a measured reference is used by method='frf' only")
    if not callable(getattr(loop, "frf", None)):
        raise InputError(f"loop: expected a Realization 1 loop model (rths_design.stability.realization1), "
                         f"got {type(loop).__name__}")
    key = f"floor{floor}"
    if method == "time":
        ag = np.asarray(ground_acc, float)
        y = np.asarray(floor_acc, float)
        if ag.shape != y.shape or ag.ndim != 1 or ag.size < 16:
            raise InputError(f"ground_acc and floor_acc must be 1-D of equal length, got {ag.shape}, {y.shape}")
        n = ag.size
        # padding covers the lightly damped modes' decay (1/(zeta w) ~ 10 s): the products are linear convolutions
        length = fft.next_fast_len(4 * n)
        f = fft.rfftfreq(length, 1.0 / fs)
        keep = (f > 0) & (f <= cutoff)
        AG = fft.rfft(ag, length)[keep]
        spec = np.zeros(f.size, complex)

        def inverse(values):
            spec[keep] = values
            return fft.irfft(spec, length)[:n]

        y_lp = inverse(fft.rfft(y, length)[keep])

        def cost(d):
            return float(np.sum((y_lp - inverse(loop.frf(f[keep], tau=d)[key] * AG)) ** 2))
    else:
        f, H = _coherent_frf(ground_acc, floor_acc, fs, band, nperseg)
        base = loop.frf(f, tau=0.0)[key]
        if reference is not None:
            _, target = _coherent_frf(reference[0], reference[1], fs, band, nperseg, freqs=f)
        else:
            target = base

        def cost(d):
            change = loop.frf(f, tau=d)[key] / base
            return float(np.sum(np.abs(np.log(H / (target * change))) ** 2))

    res = optimize.minimize_scalar(cost, bounds=(-span, span), method="bounded", options={"xatol": 1e-6})
    return float(res.x)


def _coherent_frf(u, y, fs, band, nperseg, freqs=None):
    """H1 of ``y / u`` at the lines of ``band`` whose coherence exceeds 0.9, or at the lines ``freqs``."""
    frf = _h1(u, y, fs, nperseg, band)
    f, H = frf.freq, frf.response[0]
    if freqs is not None:
        idx = np.searchsorted(f, freqs)
        return f[idx], H[idx]
    sel = frf.coherence[0] > 0.9
    if sel.sum() < 5:
        raise InputError("trim_loop_delay: fewer than 5 coherent frequencies in the band; run a longer trial")
    return f[sel], H[sel]
