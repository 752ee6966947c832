"""The twin's sensors and converters: ADC/DAC, encoders, accelerometer noise, path delays.

The 16-bit converters span +/- ``rig.AI_RANGE_V`` / ``rig.AO_RANGE_V``
(nearest code, saturating at the rails); encoders read whole counts of
``rig.TABLE_M_PER_COUNT`` / ``rig.CART_M_PER_COUNT``.  Each accelerometer's
analog output is a state of the plant (:mod:`rths_runtime.twin.model`); the
card adds its bias and white noise, clips floor sensors at their range, then
quantizes.  :class:`PathDelay` and :func:`path_delays` are the ground truth of
each path's timing (docs/twin.md, "Path delays").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import rig
from .faults import N_CHANNELS, actuator_delay, delay_on

__all__ = ["PathDelay", "path_delays", "adc", "AccelNoise", "ai_specs", "ai_volts", "encoder_count", "read_sensors",
           "digital_lines", "state_at", "DAC_LSB", "ADC_LSB", "CODE_MIN", "CODE_MAX", "ENC_SCALE"]

DAC_LSB = 2.0 * rig.AO_RANGE_V / 2**rig.DAC_BITS
"""One DAC code, V."""
ADC_LSB = 2.0 * rig.AI_RANGE_V / 2**rig.ADC_BITS
"""One ADC code, V."""
CODE_MIN, CODE_MAX = -(2 ** (rig.ADC_BITS - 1)), 2 ** (rig.ADC_BITS - 1) - 1
ENC_SCALE = {0: rig.TABLE_M_PER_COUNT, 1: rig.CART_M_PER_COUNT, 2: rig.CART_M_PER_COUNT}
"""Encoder channel -> m per count."""
_NOISE_BLOCK = 4096


@dataclass(frozen=True)
class PathDelay:
    """Ground-truth timing of one twin path (see :func:`path_delays`).

    All times in seconds.  The *pure* (transport) delay is the part whose
    frequency response is exactly ``exp(-s tau)``; a sensor's filter is a
    rational part, reported beside it and never folded into it.

    Attributes
    ----------
    path : str
        ``"table"``, ``"cart1"``, ``"cart2"`` (actuator: AO volts written after
        the read of sample ``k`` to the body's motion) or ``"ai0"``..``"ai2"``
        (sensor: the body's absolute acceleration to the AI reading).
    output : str or None
        The AO channel driving an actuator path (``"ao0"``..), None for a sensor.
    sensor : str
        The channel reading the path (``"enc0"``.., ``"ai0"``..).
    latch : float
        Output latch: the value written after the read at tick ``t_k`` is
        latched at ``t_{k+1}``, one sample ``T`` (0 for a sensor path).
    hold : float
        Zero-order hold, ``T / 2``: ``(1 - exp(-s T)) / (s T)`` has exactly the
        phase of ``exp(-s T / 2)`` (its magnitude, ``sinc``, is 0.006 dB down
        at 20 Hz and 1 kHz); 0 for a sensor path (read at the tick, no hold).
    actuator_extra : float
        Injected ``delay`` fault on the AO channel active at the queried time.
    sensor_extra : float
        Injected ``delay`` fault on the reading channel active at that time.
    pure : float
        ``latch + hold + actuator_extra + sensor_extra``: the series
        transport delay from the AO write (or the body's acceleration) to the
        reading.
    filter_hz, filter_zeta : float or None
        Accelerometer low-pass ``w^2 / (s^2 + 2 zeta w s + w^2)``,
        ``w = 2 pi filter_hz`` (None for an actuator path).
    filter_group_delay : float
        That filter's group delay at DC, ``2 zeta / w`` (0 for an actuator
        path): what a delay fitted to a low band absorbs from it.
    """

    path: str
    output: str | None
    sensor: str
    latch: float
    hold: float
    actuator_extra: float
    sensor_extra: float
    pure: float
    filter_hz: float | None = None
    filter_zeta: float | None = None
    filter_group_delay: float = 0.0


def adc(volts):
    """16-bit ADC over +/- ``rig.AI_RANGE_V``: nearest code, saturating at the rails.

    Parameters
    ----------
    volts : float
        Analog input, V (NaN and +/-inf pass through unchanged).

    Returns
    -------
    float
        The quantized reading, V.
    """
    if volts != volts or volts in (math.inf, -math.inf):
        return volts
    code = math.floor(volts / ADC_LSB + 0.5)
    code = CODE_MIN if code < CODE_MIN else CODE_MAX if code > CODE_MAX else code
    return code * ADC_LSB


class AccelNoise:
    """White noise of the accelerometers, drawn in blocks (one row per sample).

    Parameters
    ----------
    rng : numpy.random.Generator
        The card's noise generator (AI0, AI1, AI2).
    scale : sequence of float
        RMS noise of AI0, AI1, AI2, V per sample.
    cart_rng : numpy.random.Generator, optional
        A generator of its own for the carts' accelerometers (AI3, AI4), so that
        AI0-AI2 draw the same noise with or without them.
    cart_scale : sequence of float
        RMS noise of AI3, AI4, V per sample.
    """

    def __init__(self, rng, scale, cart_rng=None, cart_scale=(0.0, 0.0)):
        self._rng = rng
        self._scale = scale
        self._cart_rng = cart_rng
        self._cart_scale = cart_scale
        self._rows = []
        self._i = 0

    def row(self):
        """The next sample's noise.

        Returns
        -------
        list of float
            V, for AI0 .. AI4 (AI3, AI4 zero without ``cart_rng``).
        """
        if self._i >= len(self._rows):
            block = self._rng.standard_normal((_NOISE_BLOCK, 3)) * np.asarray(self._scale)
            carts = np.zeros((_NOISE_BLOCK, 2))
            if self._cart_rng is not None:
                carts = self._cart_rng.standard_normal((_NOISE_BLOCK, 2)) * np.asarray(self._cart_scale)
            self._rows = np.hstack([block, carts]).tolist()
            self._i = 0
        row = self._rows[self._i]
        self._i += 1
        return row


def ai_specs(plant, params):
    """Per-AI-channel conversion spec: ``(state index or -1, bias V, noise index or -1, clip V)``.

    Parameters
    ----------
    plant : Plant
        The linear model (its ``filter_index``: which AI has a sensed body).
    params : TwinParams
        Sensor bias, gain and range.

    Returns
    -------
    dict of int to tuple
        For channels 0..7; channels without a sensor read 0 V.
    """
    p = params
    sens_limit = {ch: p.floor_accel_range * rig.FLOOR_ACCEL_SENS * p.accel_gain[ch] for ch in (1, 2)}
    for ch in (3, 4):  # the carts' accelerometers: the floors' type
        sens_limit[ch] = rig.CART_ACCEL_RANGE * rig.CART_ACCEL_SENS * p.accelerometer(ch)[2]
    spec = {}
    for ch in range(N_CHANNELS):
        if ch <= 4:
            spec[ch] = (plant.filter_index.get(ch, -1), p.accelerometer(ch)[4], ch, sens_limit.get(ch, math.inf))
        else:
            spec[ch] = (-1, 0.0, -1, math.inf)
    return spec


def ai_volts(spec, x, noise):
    """Analog voltage of one AI channel before the ADC: sensor state, bias and noise, clipped.

    Parameters
    ----------
    spec : tuple
        The channel's entry of :func:`ai_specs`.
    x : sequence of float
        The state ``X``.
    noise : sequence of float
        This sample's :meth:`AccelNoise.row`.

    Returns
    -------
    float
        V.
    """
    iy, bias, inoise, limit = spec
    v = x[iy] if iy >= 0 else 0.0
    if inoise >= 0:
        v += bias + noise[inoise]
    if v > limit:
        v = limit
    elif v < -limit:
        v = -limit
    return v


def encoder_count(index, scale, x):
    """Raw count of one encoder: its coordinate over the count size, rounded (0 without a body).

    Parameters
    ----------
    index : int
        Index of the coordinate's position in ``X`` (-1: no body).
    scale : float
        m per count.
    x : sequence of float
        The state ``X``.

    Returns
    -------
    int
    """
    return math.floor(x[index] / scale + 0.5) if index >= 0 else 0


def read_sensors(ai_specs, enc_specs, x, noise, offsets, ai, enc):
    """Fill ``ai`` and ``enc`` with the readings (fault-free fast path of ``ai_volts``, ``adc``, ``encoder_count``).

    Parameters
    ----------
    ai_specs : sequence of tuple
        :func:`ai_specs` entries of the reader task's AI channels, in order.
    enc_specs : sequence of tuple
        ``(channel, index in X or -1, m per count)`` of the reader task's encoders, in order.
    x : list of float
        The state ``X`` (a list: faster per element than an array).
    noise : sequence of float
        This sample's :meth:`AccelNoise.row`.
    offsets : sequence of int
        Encoder counter offset per channel (set by ``set_encoder_counts``).
    ai : list of float
        AI readings, V, overwritten.
    enc : list of int
        Encoder readings, counts, overwritten.
    """
    lsb, floor = ADC_LSB, math.floor
    for slot, (iy, bias, inoise, limit) in enumerate(ai_specs):
        v = x[iy] if iy >= 0 else 0.0
        if inoise >= 0:
            v += bias + noise[inoise]
        if v > limit:
            v = limit
        elif v < -limit:
            v = -limit
        code = floor(v / lsb + 0.5)
        code = CODE_MIN if code < CODE_MIN else CODE_MAX if code > CODE_MAX else code
        ai[slot] = code * lsb
    for slot, (ch, i, scale) in enumerate(enc_specs):
        enc[slot] = (floor(x[i] / scale + 0.5) if i >= 0 else 0) - offsets[ch]


def digital_lines(table_pos, params, amp_fault):
    """DI0..DI3 from the table position and the amplifier fault.

    Parameters
    ----------
    table_pos : float
        Table stage position, m.
    params : TwinParams
        ``home_band`` and ``limit_margin``.
    amp_fault : bool
        The amplifier fault line.

    Returns
    -------
    tuple of int
        ``(home, limit left (-), limit right (+), amplifier fault)``, 0/1.
    """
    beyond = rig.TABLE_STROKE - params.limit_margin
    return (1 if abs(table_pos) < params.home_band else 0, 1 if table_pos < -beyond else 0,
            1 if table_pos > beyond else 0, 1 if amp_fault else 0)


def state_at(history, x, h, tau):
    """State at time ``tau`` (s) from the substep history, linearly interpolated.

    Parameters
    ----------
    history : collections.deque of (float, numpy.ndarray)
        ``(t, X)`` after each substep, ascending.
    x : numpy.ndarray
        The current state (returned for ``tau`` at or after the last entry).
    h : float
        Substep, s.
    tau : float
        Time, s.

    Returns
    -------
    numpy.ndarray
    """
    hist = history
    if not hist or tau >= hist[-1][0]:
        return x
    if tau <= hist[0][0]:
        return hist[0][1]
    i = len(hist) - 1 - int((hist[-1][0] - tau) / h)
    i = max(1, min(i, len(hist) - 1))
    while i > 1 and hist[i - 1][0] > tau:
        i -= 1
    while i < len(hist) - 1 and hist[i][0] < tau:
        i += 1
    (ta, xa), (tb, xb) = hist[i - 1], hist[i]
    frac = (tau - ta) / (tb - ta) if tb > ta else 1.0
    return xa + frac * (xb - xa)


def path_delays(faults, t, period, params, free_carts, sensed_channels):
    """Pure (transport) delay of each actuator and sensor path, from the timing model.

    Actuator paths (``"table"``; ``"cart1"``/``"cart2"`` when free) run
    from the AO value written after the read of sample ``k`` (tick
    ``t_k``) to the body's motion read on its encoder: one sample of
    output latch, half a sample of zero-order hold, and the injected
    ``delay`` faults on the AO and encoder channels.  Sensor paths
    (``"ai0"``..``"ai4"``, for the bodies present) run from the body's
    absolute acceleration to the AI reading: no latch and no hold (read
    at the tick), the injected ``delay`` on the AI channel as the pure
    part, and the accelerometer's 2nd-order low-pass as a separate
    rational part with its DC group delay ``2 zeta / w``.  Encoder
    quantization, noise and the 16-bit converters add no delay.

    Parameters
    ----------
    faults : list of Fault
        The card's schedule (a fault is active over ``[at, at + duration)``).
    t : float
        Twin time at which injected delays are judged, s.
    period : float
        Sample period, s.
    params : TwinParams
        Accelerometer bandwidths and damping.
    free_carts : sequence of str
        The configuration's free carts.
    sensed_channels : iterable of int
        AI channels whose body exists.

    Returns
    -------
    dict of str to PathDelay
        Keyed by path name.

    Notes
    -----
    The table and cart servo loops close around the actuator delay, so
    the position *reference* to position response of a loop is
    ``N / (M s^2 exp(s tau) + N)``, not a rational part times
    ``exp(-s tau)``: well inside the loop bandwidth the delay enters only
    at order ``(w / w_n)^2 w tau`` (see docs/twin.md, "Path delays").
    The open-loop path (AO volts to position) carries it exactly.
    """
    out = {}
    actuators = [("table", 0)] + [(cart, int(cart[-1])) for cart in free_carts]
    for name, ch in actuators:
        act = actuator_delay(faults, ch, t)
        sen = delay_on(faults, "enc", ch, t)
        out[name] = PathDelay(name, f"ao{ch}", f"enc{ch}", period, 0.5 * period, act, sen,
                              period + 0.5 * period + act + sen)
    p = params
    for ch in sorted(sensed_channels):
        sen = delay_on(faults, "ai", ch, t)
        bandwidth, zeta = p.accelerometer(ch)[:2]
        w = 2.0 * math.pi * bandwidth
        out[f"ai{ch}"] = PathDelay(f"ai{ch}", None, f"ai{ch}", 0.0, 0.0, 0.0, sen, sen, bandwidth, zeta,
                                   2.0 * zeta / w)
    return out
