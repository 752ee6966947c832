"""The simulated twin card: the rig's physics behind the :class:`~rths_runtime.card.Card` calls.

The card answers like the Q8-USB on the Shake Table II + AMD-2 rig: volts on
AI/AO, whole counts on the encoders, 0/1 on the digital lines, with the
channel map and conversions of :mod:`rths_runtime.rig`.  Its parts:
:mod:`~rths_runtime.twin.amplifiers` (AO0 table current, AO1/AO2 VoltPAQ, DO1
enable, DI3 fault), :mod:`~rths_runtime.twin.sensors` (converters, encoders,
noise, path delays), :mod:`~rths_runtime.twin.faults` (the fault schedule) and
:mod:`~rths_runtime.twin.model` (linear plant, nonlinear forces).

Timing convention
-----------------
Twin time starts at 0 and advances only inside :meth:`TwinCard.read_sample`,
by one sample period ``T = 1/fs`` per call, in ``substeps`` fixed
integration steps ``h = T / substeps``.  Call ``k`` (k = 0, 1, ... after
:meth:`TwinCard.start_clock`) returns the sensors at tick ``t_k = t_0 + k T``.
Outputs (AO and DO) written after the read of sample ``k`` are latched by the
card at tick ``k + 1`` and act on the rig over ``[t_{k+1}, t_{k+2})``: a
one-sample I/O latency on top of the zero-order hold, so ``u_k`` first shows
in the sample read at tick ``k + 2``.  Outputs written before the first read
act from tick 0.  The watchdog counts twin time from the last
``watchdog_start``/``watchdog_reload``, which happen at the time of the last
sample read, and expires at substep resolution.

Writes while the watchdog has expired raise :class:`CardError` (code
``WATCHDOG_EXPIRED_CODE``), as on Quanser hardware, until ``watchdog_clear``.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from .. import rig
from ..card import CardError
from ..errors import TwinError
from .amplifiers import Amplifiers
from .faults import (MAX_DELAY_S, N_CHANNELS, ai_faults, amp_fault_injected, delay_on, delayed_ao, dropout,
                     limit_switch_forced, make_fault)
from .model import Plant, nonlinear_forces, nonlinear_specs
from .params import TwinParams
from .sensors import (CODE_MAX, DAC_LSB, ENC_SCALE, AccelNoise, PathDelay, adc, ai_specs, ai_volts, digital_lines,
                      encoder_count, path_delays, read_sensors, state_at)
from .structure import config_layout
from .watchdog import WATCHDOG_EXPIRED_CODE, SimulatedCardBase, check_channels

__all__ = ["TwinCard", "PathDelay", "WATCHDOG_EXPIRED_CODE", "MAX_SUBSTEP"]

MAX_SUBSTEP = 2.5e-4
"""Default integration substep bound (s): keeps the stiff end stops stable."""


class TwinCard(SimulatedCardBase):
    """Simulated Q8-USB on the Shake Table II + AMD-2 rig.

    Parameters
    ----------
    config : str
        ``"table"``, ``"full"``, ``"top"`` or ``"bottom"`` (see docs/twin.md).
    fs : float
        Sample rate (Hz) for which the model is discretized;
        :meth:`start_clock` at another rate re-discretizes.
    seed : int
        Seed of the card's own generators (variation, sensor noise).
    params : TwinParams or None
        Explicit parameters; default ``TwinParams()``.
    variation : float
        Unit-to-unit perturbation size, 0 .. ``params.MAX_VARIATION``
        (see :meth:`TwinParams.varied`).
    paced : bool
        Pace :meth:`read_sample` to the wall clock (``time.perf_counter``);
        late samples count in ``overruns``.
    substeps : int or None
        Integration substeps per sample; default the smallest number >= 4
        giving a substep <= ``MAX_SUBSTEP``.

    Attributes
    ----------
    seed : int
        The seed (recorded in run metadata by the rig layer).
    params : TwinParams
        Effective (varied) parameters.
    nominal_params : TwinParams
        Parameters before variation.
    overruns : int
        Paced mode: samples returned more than one period late.
    missed_samples : int
        Samples skipped by injected stalls.
    """

    name = "twin"
    ao_range_v = rig.AO_RANGE_V

    def __init__(self, config="full", fs=1000.0, seed=0, params=None, variation=0.0, paced=False,
                 substeps=None):
        config_layout(config)
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise TwinError(f"seed: expected a non-negative int, got {seed!r}")
        if params is None:
            params = TwinParams()
        if not isinstance(params, TwinParams):
            raise TwinError(f"params: expected a TwinParams, got {type(params).__name__}")
        if substeps is not None and (isinstance(substeps, bool) or not isinstance(substeps, int)
                                     or substeps < 1):
            raise TwinError(f"substeps: expected a positive int or None, got {substeps!r}")
        self.config = config
        self.seed = seed
        self._layout = config_layout(config)
        # a third stream for the carts' accelerometers: the first two are what they were without them
        var_seq, noise_seq, cart_noise_seq = np.random.SeedSequence(seed).spawn(3)
        self.nominal_params = params
        self.params = params.varied(variation, np.random.default_rng(var_seq)) if variation else params
        self._noise = AccelNoise(np.random.default_rng(noise_seq), self.params.accel_noise,
                                 np.random.default_rng(cart_noise_seq), self.params.cart_accel_noise)
        self.paced = bool(paced)
        self.has_deadline = self.paced  # unpaced, the twin waits for the loop: no deadline
        self._substeps_arg = substeps
        self.overruns = 0
        self.missed_samples = 0
        self._init_watchdog(N_CHANNELS)
        self._t = 0.0
        # outputs: pending (written) and active (latched at the last tick)
        self._ao = [0.0] * N_CHANNELS
        self._do = [0] * N_CHANNELS
        self._ao_active = [0.0] * N_CHANNELS
        self._do_active = [0] * N_CHANNELS
        self._dirty = False
        self._enc_offset = [0] * N_CHANNELS
        self._amps = Amplifiers(self.params, self._layout.free_carts)
        self._faults = []
        self._chan_cache = {}
        self._ao_delay = False
        self._sensor_delay = False
        self._ao_hist = None
        self._x_hist = None
        self._x = None
        if isinstance(fs, bool) or not isinstance(fs, (int, float)):
            raise TwinError(f"fs: expected a positive sample rate in Hz, got {fs!r}")
        self._build(float(fs))
        self._update_drive()

    # --- construction -------------------------------------------------------
    def _build(self, fs):
        if not (math.isfinite(fs) and fs > 0):
            raise TwinError(f"fs: expected a positive sample rate in Hz, got {fs!r}")
        p = self.params
        self.fs = fs
        self.period = 1.0 / fs
        ns = self._substeps_arg or max(4, math.ceil(self.period / MAX_SUBSTEP - 1e-9))
        self.substeps = ns
        self.h = self.period / ns
        plant = self._plant = Plant(p, self.config, self.h)
        nx, nu = plant.nx, len(plant.inputs)
        self._nx = nx
        self._adb = np.ascontiguousarray(np.hstack([plant.Ad, plant.Bd]))
        old = self._x
        self._wa = np.zeros(nx + nu)
        self._wb = np.zeros(nx + nu)
        if old is not None:
            self._wa[:nx] = old[:nx]
        self._x = self._wa
        self._nl = nonlinear_specs(plant, p)
        self._inv_vs = 1.0 / p.friction_velocity
        self._i_table_pos = plant.pos("table")
        self._enc_index = {0: plant.pos("table")}
        for cart in self._layout.free_carts:
            self._enc_index[int(cart[-1])] = plant.pos(cart)
        self._ai_spec = ai_specs(plant, p)

    # --- helpers --------------------------------------------------------------
    def _chans(self, name, channels):
        """Validated channel list, memoized per channel tuple (writes come every sample)."""
        try:
            return self._chan_cache[tuple(channels)]
        except (KeyError, TypeError):
            pass
        chans = check_channels(name, channels, N_CHANNELS)
        if len(self._chan_cache) < 256:
            self._chan_cache[tuple(channels)] = chans
        return chans

    def _check_open(self):
        if self._closed:
            raise CardError("twin card: the card is closed")

    def _update_drive(self):
        """Amplifier outputs from the latched AO/DO and the fault state."""
        self._amps.update(self._ao_active, self._do_active[rig.DO_AMP_ENABLE])

    def _latch(self):
        """Tick: outputs written since the last tick take effect; amplifier fault state."""
        if self._dirty:
            rising = self._do[rig.DO_AMP_ENABLE] == 1 and self._do_active[rig.DO_AMP_ENABLE] != 1
            self._ao_active[:] = self._ao
            self._do_active[:] = self._do
            if rising:
                self._amps.clear_latch()
            self._dirty = False
            if self._ao_hist is not None:
                self._ao_hist.append((self._t, tuple(self._ao_active[:3])))
            self._update_drive()
        if self._faults:
            injected = amp_fault_injected(self._faults, self._t)
            if injected != self._amps.injected:
                self._amps.injected = injected
                self._update_drive()

    def _expire(self, t):
        self._wd_expired = True
        self._wd_deadline = math.inf
        for ch, v in self._wd_ao.items():
            self._ao[ch] = self._ao_active[ch] = v
        for ch, s in self._wd_do.items():
            self._do[ch] = self._do_active[ch] = s
        if self._ao_hist is not None:
            self._ao_hist.append((t, tuple(self._ao_active[:3])))
        self._update_drive()

    def _advance(self):
        """Integrate one sample period with the latched outputs."""
        ns, h, nx = self.substeps, self.h, self._nx
        adb, w, w2 = self._adb, self._wa, self._wb
        nl, inv_vs, amps, forces = self._nl, self._inv_vs, self._amps, nonlinear_forces
        t0 = self._t
        general = self._ao_delay or self._sensor_delay or self._wd_deadline <= t0 + self.period
        drive = amps.drive
        for j in range(ns):
            if general:
                tau = t0 + j * h
                if tau >= self._wd_deadline:
                    self._expire(tau)
                drive = (amps.forces(delayed_ao(self._faults, self._ao_active, self._ao_hist, tau, h), amps.enabled)
                         if self._ao_delay else amps.drive)
            forces(nl, drive, w, inv_vs)
            np.dot(adb, w, out=w2[:nx])
            w, w2 = w2, w
            if self._x_hist is not None:
                self._x_hist.append((t0 + (j + 1) * h, w[:nx].copy()))
        self._wa, self._wb = w, w2
        self._x = w
        self._ticks += 1
        self._t = self._t_start + self._ticks * self.period
        if amps.hold_check(self._ao_active[rig.AO_TABLE], self.period):
            self._update_drive()

    def _enc_raw(self, ch, x):
        i = self._enc_index.get(ch)
        return 0 if i is None else encoder_count(i, ENC_SCALE[ch], x)

    def _digital(self, ch, x, t):
        if ch in (rig.DI_LIMIT_LEFT, rig.DI_LIMIT_RIGHT) and limit_switch_forced(self._faults, ch, t):
            return 1
        fault = self._amps.latched or amp_fault_injected(self._faults, t)
        return digital_lines(x[self._i_table_pos], self.params, fault)[ch] if ch < 4 else 0

    def _sample(self):
        """Fill the reader buffers at the current tick (fast path: no faults scheduled)."""
        if self._faults:
            return self._sample_faulty()
        xl = self._w_list()
        read_sensors(self._ai_sel, self._enc_sel, xl, self._noise.row(), self._enc_offset, self._ai_out, self._enc_out)
        if self._di_ch:
            di = self._di_out
            lines = digital_lines(xl[self._i_table_pos], self.params, self._amps.latched)
            for slot, ch in enumerate(self._di_ch):
                di[slot] = lines[ch] if ch < 4 else 0

    def _w_list(self):
        return self._x[:self._nx].tolist()

    def _sample_faulty(self):
        """Fill the reader buffers at the current tick, applying scheduled faults."""
        x, t = self._x, self._t
        noise = self._noise.row()
        ai, enc, di = self._ai_out, self._enc_out, self._di_out
        for slot, ch in enumerate(self._ai_ch):
            xs = x
            if self._sensor_delay:
                d = delay_on(self._faults, "ai", ch, t)
                if d:
                    xs = state_at(self._x_hist, self._x, self.h, t - d)
            v = ai_volts(self._ai_spec[ch], xs, noise)
            v = ai_faults(self._faults, ch, v, t, ai[slot] if self._ticks else None)
            ai[slot] = adc(v)
        for slot, ch in enumerate(self._enc_ch):
            xs = x
            if self._sensor_delay:
                d = delay_on(self._faults, "enc", ch, t)
                if d:
                    xs = state_at(self._x_hist, self._x, self.h, t - d)
            n = self._enc_raw(ch, xs) - self._enc_offset[ch]
            enc[slot] = dropout(self._faults, "enc", ch, n, t, enc[slot] if self._ticks else None)
        for slot, ch in enumerate(self._di_ch):
            di[slot] = self._digital(ch, x, t)

    # --- Card interface ---------------------------------------------------------
    def set_encoder_counts(self, channels, counts):
        """Set encoder counters (0..7) so that they read ``counts`` at the current position."""
        self._check_open()
        chans = self._chans("set_encoder_counts", channels)
        counts = list(counts)
        if len(counts) != len(chans):
            raise CardError(f"set_encoder_counts: {len(chans)} channels but {len(counts)} counts")
        for ch, n in zip(chans, counts):
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
                raise CardError(f"set_encoder_counts: counts must be ints, got {n!r} for channel {ch}")
            self._enc_offset[ch] = self._enc_raw(ch, self._x) - int(n)

    def read_digital(self, channels):
        """Read DI channels (0..7) now: DI0 home, DI1/DI2 limit left (-) / right (+), DI3 amplifier fault."""
        self._check_open()
        return [self._digital(ch, self._x, self._t) for ch in self._chans("read_digital", channels)]

    def write_analog(self, channels, volts):
        """Write AO channels (0..7; AO0 table, AO1/AO2 carts), V: 16-bit DAC codes, latched at the next tick.

        A value outside +/- ``rig.AO_RANGE_V`` or non-finite, a bad channel,
        or an expired watchdog raises :class:`CardError`.
        """
        self._check_open()
        chans = self._chans("write_analog", channels)
        volts = list(volts)
        if len(volts) != len(chans):
            raise CardError(f"write_analog: {len(chans)} channels but {len(volts)} values")
        self._check_writable("write_analog")
        codes = []
        for ch, v in zip(chans, volts):
            try:
                ok = -rig.AO_RANGE_V <= v <= rig.AO_RANGE_V  # False for NaN
                code = math.floor(float(v) / DAC_LSB + 0.5) if ok else 0
            except (TypeError, ValueError):
                ok = False
            if not ok:
                raise CardError(f"write_analog: AO{ch} value {v!r} is outside +/-{rig.AO_RANGE_V} V")
            codes.append(code if code <= CODE_MAX else CODE_MAX)
        for ch, code in zip(chans, codes):
            self._ao[ch] = code * DAC_LSB
        self._dirty = True

    def write_digital(self, channels, states):
        """Write DO channels (0..7; DO1 enables the amplifiers), 0/1, latched at the next tick."""
        self._write_do(channels, states)
        self._dirty = True

    def start_clock(self, frequency, ai_channels, enc_channels, di_channels):
        """Start the sample clock and the reader task; a rate other than the card's ``fs`` re-discretizes."""
        frequency = self._open_clock(frequency, ai_channels, enc_channels, di_channels)
        if frequency != self.fs:
            self._build(frequency)
        self._ai_sel = [self._ai_spec[ch] for ch in self._ai_ch]  # conversion specs of the reader's channels
        self._enc_sel = [(ch, self._enc_index.get(ch, -1), ENC_SCALE.get(ch, 1.0)) for ch in self._enc_ch]
        self._ai_out = [0.0] * len(self._ai_ch)
        self._enc_out = [0] * len(self._enc_ch)
        self._di_out = [0] * len(self._di_ch)
        self._begin_clock()

    def read_sample(self):
        """Advance the twin to the next tick and read it (see the module docstring).

        Returns ``(ai, enc, di)``: volts 16-bit quantized (NaN/inf only under
        injected faults), counts, 0/1.
        """
        self._check_open()
        if not self._running:
            raise CardError("read_sample: the clock is not running; call start_clock first")
        if self._first:
            self._first = False
        else:
            self._advance()
        self._latch()
        for f in self._faults:
            if f.kind == "stall" and not f.done and self._t >= f.at:
                f.done = True
                skipped = int(round((f.end - f.at) * self.fs))
                for _ in range(skipped):
                    self._advance()
                    self._latch()
                self.missed_samples += skipped
        self._sample()
        if self.paced:
            self._pace()
        return self._ai_out, self._enc_out, self._di_out

    # --- twin-only API ----------------------------------------------------------------
    @property
    def plant(self):
        """The linear model in use (:class:`~rths_runtime.twin.model.Plant`), for inspection."""
        return self._plant

    def inject(self, kind, channel=None, at=0.0, duration=math.inf, value=None):
        """Schedule a fault in twin time (see :mod:`rths_runtime.twin.faults`).

        Parameters
        ----------
        kind : str
            ``"delay"``, ``"bias"``, ``"dropout"``, ``"nonfinite"``,
            ``"limit_switch"``, ``"amp_fault"`` or ``"stall"``.
        channel : str or int or None
            Path and channel, e.g. ``"ai1"``, ``"enc0"``, ``"ao0"``, or 1/2
            for a limit switch.
        at : float
            Start (s of twin time).
        duration : float
            Length (s); inf by default (not for ``stall``).
        value : float or str or None
            Delay (s), bias (V), dropout level, non-finite kind.

        Returns
        -------
        Fault
            The scheduled fault.
        """
        self._check_open()
        fault = make_fault(kind, channel, at, duration, value)
        self._faults.append(fault)
        if kind == "delay" and fault.path == "ao":
            self._ao_delay = True
            if self._ao_hist is None:
                depth = int(MAX_DELAY_S * self.fs) + 4
                self._ao_hist = deque([(self._t, tuple(self._ao_active[:3]))], maxlen=depth)
        if kind == "delay" and fault.path in ("ai", "enc"):
            self._sensor_delay = True
            if self._x_hist is None:
                depth = (int(MAX_DELAY_S * self.fs) + 4) * self.substeps
                self._x_hist = deque([(self._t, self._x[:self._nx].copy())], maxlen=depth)
        return fault

    def truth(self):
        """True physical signals at the last sample (SI units).

        Returns
        -------
        dict
            ``time`` (s); ``table_pos``, ``table_vel``, ``table_acc``;
            ``floor1_*``/``floor2_*`` (``pos``, ``vel``, ``acc``, absolute;
            NaN when the floor is absent); ``cart1_*``/``cart2_*``
            (``pos``, ``vel`` relative to the floor, ``acc`` absolute; 0 for
            a locked or absent cart); ``table_current`` (A),
            ``table_force`` (N, motor force on the stage); ``cartN_voltage``
            (V, amplifier output), ``cartN_current`` (A), ``cartN_force``
            (N, motor force on the cart, its opposite on the floor);
            ``amp_enabled`` and ``watchdog_expired`` (bool).  Accelerations
            are right limits: with the outputs latched at this tick.
        """
        plant, amps = self._plant, self._amps
        w = np.array(self._x)
        nonlinear_forces(self._nl, amps.drive, w, self._inv_vs)
        x, u = w[:self._nx], w[self._nx:]
        out = {"time": self._t}
        out.update(plant.motion(x, u))
        out.update(amps.signals(self._ao_active, {cart: out[f"{cart}_vel"] for cart in amps.free_carts}))
        out["amp_enabled"] = bool(amps.enabled)
        out["watchdog_expired"] = bool(self._wd_expired)
        return out

    def path_delays(self, t=None):
        """Pure (transport) delay of each actuator and sensor path, from the timing model.

        See :func:`rths_runtime.twin.sensors.path_delays` for what each path
        includes (latch, hold, injected delays, the accelerometers' filters).

        Parameters
        ----------
        t : float or None
            Twin time (s) at which injected delays are judged (a fault is
            active over ``[at, at + duration)``); default the current time.

        Returns
        -------
        dict of str to PathDelay
            Keyed by path name.
        """
        t = self._t if t is None else float(t)
        return path_delays(self._faults, t, self.period, self.params, self._layout.free_carts,
                           self._plant.filter_index)

    def true_modes(self):
        """Modes of the configuration's structure on a fixed base (table held).

        Locked carts count in their floor's mass; the free cart of ``bottom``
        is a degree of freedom with its viscous and back-EMF damping.

        Returns
        -------
        rths_runtime.twin.structure.Modes
        """
        return self.params.structure(self.config).modes()
