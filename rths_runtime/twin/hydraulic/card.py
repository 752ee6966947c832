"""The simulated DAQ card on the servo-hydraulic actuator (see :mod:`rths_runtime.twin.hydraulic`)."""

from __future__ import annotations

import math
import time

import numpy as np

from ...card import Card, CardError
from ...errors import TwinError
from ..card import WATCHDOG_EXPIRED_CODE
from .plant import (AO_COMMAND, AI_DISPLACEMENT, AI_FORCE, CONVERTER_BITS, DISPLACEMENT_M_PER_V, FORCE_N_PER_V, FS,
                    NOISE_V, RANGE_V, STATES, HydraulicParams, discretize)

__all__ = ["HydraulicCard"]

_N_CHANNELS = 8
_LSB = 2.0 * RANGE_V / 2**CONVERTER_BITS
_CODE_MIN, _CODE_MAX = -(2 ** (CONVERTER_BITS - 1)), 2 ** (CONVERTER_BITS - 1) - 1
_NOISE_BLOCK = 4096


def _check_channels(name, channels):
    try:
        chans = [int(c) for c in channels]
    except (TypeError, ValueError) as exc:
        raise CardError(f"{name}: channels must be a sequence of ints, got {channels!r}") from exc
    for c, raw in zip(chans, channels):
        if isinstance(raw, bool) or c != raw or not 0 <= c < _N_CHANNELS:
            raise CardError(f"{name}: channel {raw!r} is not one of 0..{_N_CHANNELS - 1}")
    return chans


def _adc(volts):
    """18-bit A/D over +/- RANGE_V: nearest code, saturating at the rails."""
    code = math.floor(volts / _LSB + 0.5)
    code = _CODE_MIN if code < _CODE_MIN else _CODE_MAX if code > _CODE_MAX else code
    return code * _LSB


class HydraulicCard(Card):
    """Simulated DAQ on the benchmark's servo-hydraulic actuator and specimen (see the module docstring).

    Parameters
    ----------
    params : HydraulicParams or None
        Plant (default the paper's nominal, ``gain=1``).
    fs : float
        Sample rate (Hz) the plant is discretized for; :meth:`start_clock` at
        another rate re-discretizes.
    seed : int
        Seed of the measurement noise.
    noise_v : float
        RMS noise on each transducer, V (0 disables it).
    latency : int
        0: an AO write acts from the tick of the last read; 1 (default, as the
        table twin): from the next tick.
    paced : bool
        Pace :meth:`read_sample` to the wall clock; late samples count in
        ``overruns``.

    Attributes
    ----------
    params : HydraulicParams
        The plant.
    overruns : int
        Paced mode: samples returned more than one period late.
    """

    name = "hydraulic"

    def __init__(self, params=None, fs=FS, seed=0, noise_v=NOISE_V, latency=1, paced=False):
        params = HydraulicParams() if params is None else params
        if not isinstance(params, HydraulicParams):
            raise TwinError(f"params: expected a HydraulicParams, got {type(params).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise TwinError(f"seed: expected a non-negative int, got {seed!r}")
        if isinstance(noise_v, bool) or not isinstance(noise_v, (int, float)) or not noise_v >= 0:
            raise TwinError(f"noise_v: expected a non-negative number of volts, got {noise_v!r}")
        if latency not in (0, 1) or isinstance(latency, bool):
            raise TwinError(f"latency: expected 0 or 1 sample, got {latency!r}")
        self.params = params
        self.seed = seed
        self.noise_v = float(noise_v)
        self.latency = latency
        self.paced = bool(paced)
        self.has_deadline = self.paced
        self.overruns = 0
        self._rng = np.random.default_rng(seed)
        self._noise_rows = []
        self._noise_i = 0
        self._closed = False
        self._running = False
        self._t = 0.0
        self._ticks = 0
        self._t_start = 0.0
        self._ao = [0.0] * _N_CHANNELS
        self._ao_active = [0.0] * _N_CHANNELS
        self._do = [0] * _N_CHANNELS
        self._wd_timeout = None
        self._wd_deadline = math.inf
        self._wd_expired = False
        self._wd_ao = {c: 0.0 for c in range(_N_CHANNELS)}
        self._wd_do = {}
        self._x = np.zeros(len(STATES))
        self._ai_ch, self._enc_ch, self._di_ch = [], [], []
        self._build(fs)

    def _build(self, fs):
        self._ad, bd, self._c, _ = discretize(self.params, fs)
        self._bd = bd[:, 0].copy()
        self.fs = float(fs)
        self.period = 1.0 / self.fs

    def _check_open(self):
        if self._closed:
            raise CardError("hydraulic card: the card is closed")

    def _noise(self):
        if self._noise_i >= len(self._noise_rows):
            self._noise_rows = (self._rng.standard_normal((_NOISE_BLOCK, 2)) * self.noise_v).tolist()
            self._noise_i = 0
        row = self._noise_rows[self._noise_i]
        self._noise_i += 1
        return row

    def _expire(self):
        self._wd_expired = True
        self._wd_deadline = math.inf
        for ch, v in self._wd_ao.items():
            self._ao[ch] = self._ao_active[ch] = v
        for ch, s in self._wd_do.items():
            self._do[ch] = s

    # --- Card interface ---------------------------------------------------------
    def set_encoder_counts(self, channels, counts):
        """Accept an encoder reset (no encoder is wired: every encoder reads 0).

        Parameters
        ----------
        channels : sequence of int
            Encoder channels (0..7).
        counts : sequence of int
            New readings (ignored).
        """
        self._check_open()
        chans = _check_channels("set_encoder_counts", channels)
        if len(list(counts)) != len(chans):
            raise CardError(f"set_encoder_counts: {len(chans)} channels but {len(list(counts))} counts")

    def read_digital(self, channels):
        """Read digital inputs (none is wired: all read 0).

        Parameters
        ----------
        channels : sequence of int
            DI channels (0..7).

        Returns
        -------
        list of int
            0 per channel.
        """
        self._check_open()
        return [0 for _ in _check_channels("read_digital", channels)]

    def write_analog(self, channels, volts):
        """Write AO ``channels`` (V), 18-bit quantized; AO0 is the displacement command.

        Parameters
        ----------
        channels : sequence of int
            AO channels (0..7).
        volts : sequence of float
            Values within +/- :data:`RANGE_V`; AO0 commands
            ``DISPLACEMENT_M_PER_V * V`` m.

        Raises
        ------
        CardError
            A value outside the range or non-finite, a bad channel, or the
            watchdog has expired.
        """
        self._check_open()
        chans = _check_channels("write_analog", channels)
        volts = list(volts)
        if len(volts) != len(chans):
            raise CardError(f"write_analog: {len(chans)} channels but {len(volts)} values")
        if self._wd_expired:
            raise CardError("write_analog: the watchdog has expired; call watchdog_clear first",
                            WATCHDOG_EXPIRED_CODE)
        codes = []
        for ch, v in zip(chans, volts):
            try:
                ok = -RANGE_V <= v <= RANGE_V  # False for NaN
                code = math.floor(float(v) / _LSB + 0.5) if ok else 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise CardError(f"write_analog: AO{ch} value {v!r} is outside +/-{RANGE_V} V")
            codes.append(min(code, _CODE_MAX))
        for ch, code in zip(chans, codes):
            self._ao[ch] = code * _LSB

    def write_digital(self, channels, states):
        """Write DO ``channels`` (kept; no line is wired).

        Parameters
        ----------
        channels : sequence of int
            DO channels (0..7).
        states : sequence of int
            0 or 1 per channel.
        """
        self._check_open()
        chans = _check_channels("write_digital", channels)
        states = list(states)
        if len(states) != len(chans):
            raise CardError(f"write_digital: {len(chans)} channels but {len(states)} states")
        if self._wd_expired:
            raise CardError("write_digital: the watchdog has expired; call watchdog_clear first",
                            WATCHDOG_EXPIRED_CODE)
        for ch, s in zip(chans, states):
            if s not in (0, 1) or isinstance(s, float):
                raise CardError(f"write_digital: DO{ch} state must be 0 or 1, got {s!r}")
        for ch, s in zip(chans, states):
            self._do[ch] = int(s)

    def start_clock(self, frequency, ai_channels, enc_channels, di_channels):
        """Start the sample clock and the reader task.

        Parameters
        ----------
        frequency : float
            Sample rate (Hz); another rate than ``fs`` re-discretizes the plant.
        ai_channels, enc_channels, di_channels : sequence of int
            Channels returned by :meth:`read_sample`, in this order.
        """
        self._check_open()
        if self._running:
            raise CardError("start_clock: the clock is already running; call stop_clock first")
        try:
            frequency = float(frequency)
        except (TypeError, ValueError) as exc:
            raise CardError(f"start_clock: frequency must be a number in Hz, got {frequency!r}") from exc
        if not (math.isfinite(frequency) and 0 < frequency <= 1.0e5):
            raise CardError(f"start_clock: frequency {frequency!r} Hz is not in (0, 1e5]")
        self._ai_ch = _check_channels("start_clock ai_channels", ai_channels)
        self._enc_ch = _check_channels("start_clock enc_channels", enc_channels)
        self._di_ch = _check_channels("start_clock di_channels", di_channels)
        if frequency != self.fs:
            self._build(frequency)
        self._ai_out = [0.0] * len(self._ai_ch)
        self._enc_out = [0] * len(self._enc_ch)
        self._di_out = [0] * len(self._di_ch)
        self._t_start = self._t
        self._ticks = 0
        self._first = True
        self._running = True
        self._wall0 = time.perf_counter()

    def read_sample(self):
        """Advance the plant to the next tick and read it (see the module docstring).

        Returns
        -------
        ai : list of float
            Volts, 18-bit quantized: AI0 displacement, AI1 force, others 0.
        enc : list of int
            0 counts per channel.
        di : list of int
            0 per channel.
        """
        self._check_open()
        if not self._running:
            raise CardError("read_sample: the clock is not running; call start_clock first")
        if self._first:
            self._first = False
            if self._wd_deadline <= self._t:
                self._expire()
            self._ao_active[AO_COMMAND] = self._ao[AO_COMMAND]
        else:
            if self.latency == 0:
                self._ao_active[AO_COMMAND] = self._ao[AO_COMMAND]
            r = DISPLACEMENT_M_PER_V * self._ao_active[AO_COMMAND]
            self._x = self._ad @ self._x + self._bd * r
            self._ticks += 1
            self._t = self._t_start + self._ticks * self.period
            if self._wd_deadline <= self._t + 1e-12 * self.period:
                self._expire()
            self._ao_active[AO_COMMAND] = self._ao[AO_COMMAND]
        self._sample()
        if self.paced:
            target = self._wall0 + self._ticks * self.period
            now = time.perf_counter()
            if now < target:
                time.sleep(target - now)
            elif now - target > self.period:
                self.overruns += 1
        return self._ai_out, self._enc_out, self._di_out

    def _sample(self):
        x = self._x
        disp = float(x[3]) / DISPLACEMENT_M_PER_V
        force = float(x[2]) / FORCE_N_PER_V
        noise = self._noise()
        for slot, ch in enumerate(self._ai_ch):
            if ch == AI_DISPLACEMENT:
                self._ai_out[slot] = _adc(disp + noise[0])
            elif ch == AI_FORCE:
                self._ai_out[slot] = _adc(force + noise[1])
            else:
                self._ai_out[slot] = 0.0

    def stop_clock(self):
        """Stop the sample clock (safe when not started); twin time stops with it."""
        self._running = False

    def watchdog_set_expiration_state(self, ao_channels, volts, do_channels, states):
        """Outputs forced when the watchdog expires (default: all AO 0 V, i.e. command 0 m).

        Parameters
        ----------
        ao_channels : sequence of int
            AO channels.
        volts : sequence of float
            Their expiration values (V).
        do_channels : sequence of int
            DO channels.
        states : sequence of int
            Their expiration states (0/1).
        """
        self._check_open()
        aoc = _check_channels("watchdog_set_expiration_state ao_channels", ao_channels)
        doc = _check_channels("watchdog_set_expiration_state do_channels", do_channels)
        volts, states = list(volts), list(states)
        if len(volts) != len(aoc) or len(states) != len(doc):
            raise CardError("watchdog_set_expiration_state: channel and value counts differ")
        for ch, v in zip(aoc, volts):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not -RANGE_V <= v <= RANGE_V:
                raise CardError(f"watchdog_set_expiration_state: AO{ch} value {v!r} is outside +/-{RANGE_V} V")
            self._wd_ao[ch] = float(v)
        for ch, s in zip(doc, states):
            if s not in (0, 1):
                raise CardError(f"watchdog_set_expiration_state: DO{ch} state must be 0 or 1, got {s!r}")
            self._wd_do[ch] = int(s)

    def watchdog_start(self, timeout):
        """Arm the watchdog: it expires ``timeout`` s of twin time after the last reload.

        Parameters
        ----------
        timeout : float
            Seconds (> 0).
        """
        self._check_open()
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not (
                math.isfinite(timeout) and timeout > 0):
            raise CardError(f"watchdog_start: timeout must be a positive number of seconds, got {timeout!r}")
        self._wd_timeout = float(timeout)
        self._wd_deadline = self._t + self._wd_timeout
        self._wd_expired = False

    def watchdog_reload(self):
        """Reload the watchdog.

        Returns
        -------
        bool
            False if it had already expired; True otherwise (also when not armed).
        """
        self._check_open()
        if self._wd_expired:
            return False
        if self._wd_timeout is not None:
            self._wd_deadline = self._t + self._wd_timeout
        return True

    def watchdog_clear(self):
        """Clear an expired watchdog and disarm it; outputs can be written again."""
        self._check_open()
        self._wd_expired = False
        self._wd_timeout = None
        self._wd_deadline = math.inf

    def close(self):
        """Release the card (safe to call twice)."""
        self._running = False
        self._closed = True

    # --- twin-only API ----------------------------------------------------------------
    @property
    def t(self):
        """Twin time of the last sample (s)."""
        return self._t

    @property
    def watchdog_expired(self):
        """Whether the watchdog has expired and not been cleared."""
        return self._wd_expired

    def truth(self):
        """True physical signals at the last sample (SI units, before noise and quantization).

        Returns
        -------
        dict
            ``time`` (s), ``command`` (m, the latched AO0 command),
            ``displacement`` (m), ``velocity`` (m/s), ``force`` (N, on the
            specimen), ``q`` (servo-valve output, N/s), ``watchdog_expired``.
        """
        x = self._x
        return {
            "time": self._t,
            "command": DISPLACEMENT_M_PER_V * self._ao_active[AO_COMMAND],
            "displacement": float(x[3]),
            "velocity": float(x[4]),
            "force": float(x[2]),
            "q": float(x[0]),
            "watchdog_expired": bool(self._wd_expired),
        }
