"""The accelerometers' noise at rest, from a record: what the runtime's bias estimate and the loops inherit.

Every run of the rig averages the accelerometers at rest before the amplifier
is enabled (the settle) and records, in its ``start`` event, the bias it
removed and the noise about it (rms per sample, m/s^2).  The residual bias a
test starts with is that noise over the square root of the settle's samples,
and the noise itself reaches a Realization 2 test's cart through the drift
filter: the runtime's pre-run check
(:func:`rths_runtime.loops.preflight.preflight`) takes both from the bundle's
``uncertainty.accel_noise``, which :func:`accel_noise_from_record` reads.
Records written before the rig recorded the noise fall back on the noise
floor of the channel's spectrum well above the structure's and the sensor's
bands (:func:`noise_floor`).
"""

from __future__ import annotations

import numpy as np

from rths_design.errors import InputError

__all__ = ["FLOOR_CHANNEL", "NOISE_BAND", "accel_noise_from_record", "noise_floor"]

#: The card's analog input of each measured acceleration channel (rths_runtime.rig's channel map).
FLOOR_CHANNEL = {"table_acc": "ai0", "floor1_acc": "ai1", "floor2_acc": "ai2"}
#: Hz, as fractions of the Nyquist frequency: the band whose spectrum level is taken as the white noise floor.
NOISE_BAND = (0.4, 0.9)


def noise_floor(signal, fs, band=NOISE_BAND):
    """White-noise level of a signal from its spectrum in a band well above its content (rms per sample).

    Parameters
    ----------
    signal : array_like
        The measured channel.
    fs : float
        Sample rate, Hz.
    band : tuple of float
        Band as fractions of ``fs / 2`` where the signal is only noise.

    Returns
    -------
    float
        ``sqrt(median one-sided PSD in the band * fs / 2)``, the rms per
        sample of white noise of that level.
    """
    from scipy.signal import welch

    y = np.asarray(signal, float)
    if y.size < 256:
        raise InputError(f"noise_floor: {y.size} samples are too few (at least 256)")
    f, pxx = welch(y, fs=fs, nperseg=min(4096, y.size))
    keep = (f >= band[0] * fs / 2) & (f <= band[1] * fs / 2)
    return float(np.sqrt(np.median(pxx[keep]) * fs / 2))


def accel_noise_from_record(record, channel="floor1_acc"):
    """An accelerometer's noise at rest (m/s^2 rms per sample) and where it came from.

    Parameters
    ----------
    record : rths_design.io.Record
        A run of the rig with ``channel`` (its settle is the measurement).
    channel : str
        ``floor1_acc`` (Realization 2's loop sensor), ``floor2_acc`` or ``table_acc``.

    Returns
    -------
    value : float
        m/s^2 rms per sample.
    source : dict
        ``{"source": "identified", "record": ..., "method": ...}``: the
        settle's rms about the removed bias (the ``start`` event), or the
        spectrum's noise floor for a record without it.

    Raises
    ------
    InputError
        The record lacks the channel.
    """
    if channel not in FLOOR_CHANNEL:
        raise InputError(f"accel_noise_from_record: channel must be one of {', '.join(FLOOR_CHANNEL)}, got {channel!r}")
    if channel not in record.channels:
        raise InputError(f"{record.metadata.get('source', 'record')}: lacks {channel!r}; give a record of a run "
                         f"that reads that accelerometer")
    ai = FLOOR_CHANNEL[channel]
    for event in record.events:
        if isinstance(event, dict) and event.get("kind") == "start" and ai in (event.get("noise") or {}):
            return float(event["noise"][ai]), {"source": "identified", "method": f"settle rms of {ai} at rest",
                                               "samples": event.get("settle_samples")}
    return noise_floor(record.channels[channel], record.fs), {
        "source": "identified", "method": f"spectrum noise floor of {channel} in {NOISE_BAND[0]:g}-{NOISE_BAND[1]:g} "
                                          f"x Nyquist"}
