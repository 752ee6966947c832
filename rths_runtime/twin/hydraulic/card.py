"""The simulated DAQ card on the servo-hydraulic actuator (see :mod:`rths_runtime.twin.hydraulic`)."""

from __future__ import annotations

import math

import numpy as np

from ...card import CardError
from ...errors import TwinError
from ..watchdog import SimulatedCardBase, check_channels
from .plant import (AO_COMMAND, AI_DISPLACEMENT, AI_FORCE, CONVERTER_BITS, DISPLACEMENT_M_PER_V, FORCE_N_PER_V, FS,
                    NOISE_V, RANGE_V, STATES, HydraulicParams, discretize)

__all__ = ["HydraulicCard"]

_N_CHANNELS = 8
_LSB = 2.0 * RANGE_V / 2**CONVERTER_BITS
_CODE_MIN, _CODE_MAX = -(2 ** (CONVERTER_BITS - 1)), 2 ** (CONVERTER_BITS - 1) - 1
_NOISE_BLOCK = 4096


def _check_channels(name, channels):
    return check_channels(name, channels, _N_CHANNELS)


def _adc(volts):
    """18-bit A/D over +/- RANGE_V: nearest code, saturating at the rails."""
    code = math.floor(volts / _LSB + 0.5)
    code = _CODE_MIN if code < _CODE_MIN else _CODE_MAX if code > _CODE_MAX else code
    return code * _LSB


class HydraulicCard(SimulatedCardBase):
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
    ao_range_v = RANGE_V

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
        self._init_watchdog(_N_CHANNELS)
        self._t = 0.0
        self._ticks = 0
        self._t_start = 0.0
        self._ao = [0.0] * _N_CHANNELS
        self._ao_active = [0.0] * _N_CHANNELS
        self._do = [0] * _N_CHANNELS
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

    @staticmethod
    def _chans(name, channels):
        return _check_channels(name, channels)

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
        self._check_writable("write_analog")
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
        self._write_do(channels, states)

    def start_clock(self, frequency, ai_channels, enc_channels, di_channels):
        """Start the sample clock and the reader task.

        Parameters
        ----------
        frequency : float
            Sample rate (Hz); another rate than ``fs`` re-discretizes the plant.
        ai_channels, enc_channels, di_channels : sequence of int
            Channels returned by :meth:`read_sample`, in this order.
        """
        frequency = self._open_clock(frequency, ai_channels, enc_channels, di_channels)
        if frequency != self.fs:
            self._build(frequency)
        self._ai_out = [0.0] * len(self._ai_ch)
        self._enc_out = [0] * len(self._enc_ch)
        self._di_out = [0] * len(self._di_ch)
        self._begin_clock()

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
            self._pace()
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

    # --- twin-only API ----------------------------------------------------------------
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
