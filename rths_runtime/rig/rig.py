"""The rig above the card: :class:`Rig` (calibration, inner servo loops, recording) and :class:`Sample`.

All in SI units.  The nominal facts are in :mod:`.constants`, the servo design
in :mod:`.servo`, the interlocks in :mod:`.interlocks` (docs/interlocks.md).
"""

import math
import time
from dataclasses import asdict, fields

from rths_runtime.card import CardError
from rths_runtime.errors import RigError

from .constants import (AI_TABLE_ACC, AI_FLOOR1_ACC, AI_FLOOR2_ACC, AI_CART1_ACC, AI_CART2_ACC, AO_CART1, AO_CART2, AO_TABLE, CART_AMP_GAIN,
                        CART_ACCEL_SENS, CART_M_PER_COUNT, CONFIGURATIONS, DEFAULT_RATE, DI_AMP_FAULT, DI_HOME, DI_LIMIT_LEFT,
                        DI_LIMIT_RIGHT, DO_AMP_ENABLE, ENC_CART1, ENC_CART2, ENC_TABLE, FLOOR_ACCEL_SENS,
                        PAYLOAD_MASS, SETTLE_TIME, TABLE_ACCEL_SENS, TABLE_AMP_GAIN, TABLE_M_PER_COUNT,
                        TRIP_RAMP_TIME, VELOCITY_FILTER_HZ, WATCHDOG_TIMEOUT)
from .interlocks import Interlocks, TripLimits, _isfinite
from .recording import Recording
from .servo import Gains, design_cart_gains, design_table_gains

__all__ = ["Rig", "Sample"]

# Which floors, which carts (free to move), and which card channels each
# configuration uses.  In "full" (the fully physical two-story test) both carts
# are locked, in "top" (one floor = floor 2) cart 2 is locked; a locked cart's
# encoder is still read (a moving "locked" cart is a fault worth seeing) but
# its motor is not driven.  "bottom" (one floor = floor 1) has cart 1 free.
_CONFIG = {
    "table": {"floors": (), "carts": (), "cart_enc": ()},
    "full": {"floors": (1, 2), "carts": (), "cart_enc": (1, 2)},
    "top": {"floors": (2,), "carts": (), "cart_enc": (2,)},
    "bottom": {"floors": (1,), "carts": (1,), "cart_enc": (1,)},
}
_FLOOR_AI = {1: AI_FLOOR1_ACC, 2: AI_FLOOR2_ACC}
_CART_AI = {1: AI_CART1_ACC, 2: AI_CART2_ACC}  # read for the free carts: a locked cart moves with its floor
_CART_ENC = {1: ENC_CART1, 2: ENC_CART2}
_CART_AO = {1: AO_CART1, 2: AO_CART2}
_DI_CHANNELS = (DI_HOME, DI_LIMIT_LEFT, DI_LIMIT_RIGHT, DI_AMP_FAULT)


class Sample:
    """One calibrated sample, overwritten in place by :meth:`Rig.read`.

    Every value is in SI units; channels a configuration lacks are NaN.

    Attributes
    ----------
    k : int
        Sample index since the run started (after the settle period).
    t : float
        Run time ``k / fs``, s.
    table_pos, table_vel : float
        Table position (m, encoder) and its filtered velocity estimate (m/s).
    cart1_vel, cart2_vel : float
        Filtered cart velocity estimates relative to their floor, m/s.
    table_acc, floor1_acc, floor2_acc : float
        Absolute accelerations, m/s^2, bias removed.
    cart1_acc, cart2_acc : float
        Absolute accelerations of the free carts (their accelerometers),
        m/s^2, bias removed; NaN for a cart that is locked or absent.
    cart1_pos, cart2_pos : float
        Cart positions relative to their floor, m.
    ai, enc, di : list
        The card's raw lists for this sample (volts, counts, 0/1), in the
        order of ``Rig.ai_channels``, ``Rig.enc_channels``, ``Rig.di_channels``.
    """

    __slots__ = ("k", "t", "table_pos", "table_vel", "table_acc", "floor1_acc", "floor2_acc",
                 "cart1_acc", "cart2_acc", "cart1_pos", "cart2_pos", "cart1_vel", "cart2_vel", "ai", "enc", "di")

    def __init__(self):
        nan = math.nan
        self.k = -1
        self.t = nan
        self.table_pos = self.table_vel = self.table_acc = nan
        self.floor1_acc = self.floor2_acc = nan
        self.cart1_acc = self.cart2_acc = nan
        self.cart1_pos = self.cart2_pos = self.cart1_vel = self.cart2_vel = nan
        self.ai = self.enc = self.di = ()


class Rig(Interlocks, Recording):
    """The Shake Table II + AMD-2 rig above a :class:`~rths_runtime.card.Card`.

    Parameters
    ----------
    card : Card
        The DAQ card (Quanser or twin); the rig never closes it.
    config : str
        One of ``CONFIGURATIONS``: ``"table"`` (bare table), ``"full"`` (two
        stories, both carts locked), ``"top"`` (one floor = floor 2, cart 2
        locked) or ``"bottom"`` (one floor = floor 1, cart 1 free).
    fs : float
        Loop rate, Hz.
    limits : TripLimits or dict, optional
        Interlock limits; a dict overrides fields of the default
        :class:`~rths_runtime.rig.interlocks.TripLimits`.
    gains : Gains or dict, optional
        Servo gains; default from :func:`design_table_gains` (with
        ``PAYLOAD_MASS[config]``) and :func:`design_cart_gains`; a dict
        overrides some of them.
    recorder : str, os.PathLike or rths_runtime.log.RecordWriter, optional
        Where to record the run: a path (the rig creates the writer at
        :meth:`start` with :meth:`record_layout`'s channels) or a writer made
        with those channels.  The rig closes it in :meth:`shutdown`.
    settle : float
        Bias-averaging time at start, s (outputs at 0 V, amplifier disabled).
    ramp_time : float
        Duration of the ramp to zero after a trip, s.
    clock : callable
        Monotonic clock in s used to measure compute time (injectable for tests).
    metadata : dict, optional
        Extra run description copied into the record header.

    Notes
    -----
    Per sample an outer loop calls :meth:`read` (blocks on the card's clock)
    then :meth:`write`.  Positions are relative to the encoders' zero at
    :meth:`start`; accelerations are absolute, bias removed; commands are SI
    (table current in A, cart voltages in V) until the card boundary.  Any
    interlock records an event, ramps the commands to zero over ``ramp_time``
    holding the present positions, disables the amplifier and raises
    :class:`~rths_runtime.errors.InterlockTrip`.
    """

    #: What :meth:`shutdown` records the outputs were left at.
    stop_message = "outputs at 0 V, amplifier disabled (DO1 = 0)"

    def __init__(self, card, config, fs=DEFAULT_RATE, limits=None, gains=None, recorder=None,
                 settle=SETTLE_TIME, ramp_time=TRIP_RAMP_TIME, clock=time.perf_counter, metadata=None):
        if config not in _CONFIG:
            raise RigError(f"config must be one of {', '.join(CONFIGURATIONS)}, got {config!r}")
        layout = _CONFIG[config]
        self.config = config
        self.floors = layout["floors"]
        self.carts = layout["carts"]  # free carts, driven by the rig
        self.cart_encoders = layout["cart_enc"]  # carts whose position is read (free or locked)
        channels = {"ai": [AI_TABLE_ACC] + [_FLOOR_AI[f] for f in self.floors] + [_CART_AI[c] for c in self.carts],
                    "enc": [ENC_TABLE] + [_CART_ENC[c] for c in layout["cart_enc"]],
                    "di": _DI_CHANNELS, "ao": [AO_TABLE] + [_CART_AO[c] for c in self.carts]}
        self._init_state(card, fs, settle, ramp_time, clock, metadata, recorder, channels, Sample(), VELOCITY_FILTER_HZ)
        self.limits = _make(TripLimits, limits, "limits")
        self.gains = _make(Gains, gains, "gains", self._default_gains(config))
        self._sens = ([TABLE_ACCEL_SENS] + [FLOOR_ACCEL_SENS] * len(self.floors)
                      + [CART_ACCEL_SENS] * len(self.carts))
        self._bias = [0.0] * len(self.ai_channels)
        # index of each signal in the card's lists (None: absent in this configuration)
        self._ai_floor = {f: 1 + i for i, f in enumerate(self.floors)}
        self._ai_cart = {c: 1 + len(self.floors) + i for i, c in enumerate(self.carts)}
        self._enc_cart = {c: 1 + i for i, c in enumerate(layout["cart_enc"])}
        self._ao_cart = {c: 1 + i for i, c in enumerate(self.carts)}
        self._ai_floor_t = tuple(self._ai_floor.items())  # per-sample loops iterate these
        self._ai_cart_t = tuple(self._ai_cart.items())
        self._enc_cart_t = tuple(self._enc_cart.items())
        self._ref = 0.0
        self._ref_vel = 0.0
        self._cart_ref = {1: 0.0, 2: 0.0}
        self._cart_ff = {1: 0.0, 2: 0.0}
        self._current = 0.0
        self._table_cmd = 0.0
        self.names, self.units = self.record_layout()
        self._row = [0.0] * len(self.names)

    @property
    def peak_channels(self):
        """The measured channels whose absolute peaks a run's summary reports (Sample attributes)."""
        return (["table_pos", "table_acc"] + [f"floor{f}_acc" for f in self.floors]
                + [f"cart{c}_pos" for c in self.cart_encoders])

    @property
    def started(self):
        """True once :meth:`start` has been called."""
        return self._started

    @staticmethod
    def _default_gains(config):
        tkp, tkd = design_table_gains(PAYLOAD_MASS[config])
        ckp, ckd = design_cart_gains()
        return Gains(tkp, tkd, ckp, ckd)

    # --- start -------------------------------------------------------------------
    def start(self):
        """Zero outputs and encoders, arm the clock, remove accelerometer bias, enable.

        Sequence: outputs 0 V and amplifier disabled; encoders zeroed; watchdog
        expiration state set (all outputs 0 V, amplifier disabled); clock
        started; ``settle`` s of samples averaged for the accelerometer biases
        (a limit switch, amplifier fault or non-finite reading then trips);
        amplifier enabled; watchdog armed with ``WATCHDOG_TIMEOUT``.
        """
        if self._started:
            raise RigError("start: the rig is already started")
        self._started = True
        self._open_recorder()
        card = self.card
        zeros = [0.0] * len(self.ao_channels)
        card.write_analog(self.ao_channels, zeros)
        card.write_digital([DO_AMP_ENABLE], [0])
        card.set_encoder_counts(self.enc_channels, [0] * len(self.enc_channels))
        card.watchdog_set_expiration_state(self.ao_channels, zeros, [DO_AMP_ENABLE], [0])
        card.start_clock(self.fs, self.ai_channels, self.enc_channels, self.di_channels)
        n = max(1, int(round(self.settle * self.fs)))
        sums = [0.0] * len(self.ai_channels)
        squares = [0.0] * len(self.ai_channels)
        for _ in range(n):
            ai, enc, di = card.read_sample()
            self._check_flags(ai, di, -self.settle)
            for j, v in enumerate(ai):
                a = v / self._sens[j]
                sums[j] += a
                squares[j] += a * a
        self._bias = [x / n for x in sums]
        # the accelerometers' noise at rest (rms about the mean, m/s^2 per sample): what the bias estimate leaves
        noise = {f"ai{c}": math.sqrt(max(0.0, q / n - b * b)) for c, q, b in zip(self.ai_channels, squares, self._bias)}
        s = self.sample
        s.table_pos = enc[0] * TABLE_M_PER_COUNT
        s.table_vel = 0.0
        for c, j in self._enc_cart.items():
            setattr(s, f"cart{c}_pos", enc[j] * CART_M_PER_COUNT)
            setattr(s, f"cart{c}_vel", 0.0)
        self._ref = 0.0
        bias = {f"ai{c}": b for c, b in zip(self.ai_channels, self._bias)}
        self._event(0.0, "start", f"settled {n} samples; accelerometer bias removed (m/s^2) {bias}",
                    bias=bias, settle_samples=n, noise=noise)
        card.write_digital([DO_AMP_ENABLE], [1])
        self._amp_on = True
        card.watchdog_start(WATCHDOG_TIMEOUT)
        return self

    # --- per sample ------------------------------------------------------------
    def _calibrate(self, ai, enc, di):
        s = self.sample
        fs = self.fs
        a = self._vel_a
        b = 1.0 - a
        s.k = self._k
        s.t = self._k / fs  # exactly k / fs, as documented for records
        s.ai, s.enc, s.di = ai, enc, di
        x = enc[0] * TABLE_M_PER_COUNT
        s.table_vel = a * s.table_vel + b * (x - s.table_pos) * fs
        s.table_pos = x
        s.table_acc = ai[0] / TABLE_ACCEL_SENS - self._bias[0]
        for f, j in self._ai_floor_t:
            v = ai[j] / FLOOR_ACCEL_SENS - self._bias[j]
            if f == 1:
                s.floor1_acc = v
            else:
                s.floor2_acc = v
        for c, j in self._ai_cart_t:
            v = ai[j] / CART_ACCEL_SENS - self._bias[j]
            if c == 1:
                s.cart1_acc = v
            else:
                s.cart2_acc = v
        for c, j in self._enc_cart_t:
            x = enc[j] * CART_M_PER_COUNT
            if c == 1:
                s.cart1_vel = a * s.cart1_vel + b * (x - s.cart1_pos) * fs
                s.cart1_pos = x
            else:
                s.cart2_vel = a * s.cart2_vel + b * (x - s.cart2_pos) * fs
                s.cart2_pos = x

    def read(self):
        """Block on the card's clock and return the calibrated :class:`Sample` (reused).

        Raises
        ------
        InterlockTrip
            When a sensor is non-finite or beyond its limit, a limit switch
            is active or the amplifier reports a fault.
        """
        if self.tripped is not None or self._shut:
            raise RigError("read: the rig has tripped or is shut down; make a new Rig to run again")
        ai, enc, di = self.card.read_sample()
        self._t_read = self._clock()
        self._calibrate(ai, enc, di)
        s = self.sample
        self._check_flags(ai, di, s.t)
        lim = self.limits
        if abs(s.table_pos) > lim.table_stroke:
            self._trip("table_stroke", "table_pos", s.table_pos, lim.table_stroke, "m")
        if abs(s.table_acc) > lim.table_acc:
            self._trip("table_acc", "table_acc", s.table_acc, lim.table_acc, "m/s^2")
        for f in self.floors:
            v = s.floor1_acc if f == 1 else s.floor2_acc
            if abs(v) > lim.floor_acc:
                self._trip("floor_acc", f"floor{f}_acc", v, lim.floor_acc, "m/s^2")
        for c in self.carts:
            v = s.cart1_acc if c == 1 else s.cart2_acc
            if abs(v) > lim.cart_acc:
                self._trip("cart_acc", f"cart{c}_acc", v, lim.cart_acc, "m/s^2")
        for c in self._enc_cart:
            v = s.cart1_pos if c == 1 else s.cart2_pos
            if abs(v) > lim.cart_stroke:
                self._trip("cart_stroke", f"cart{c}_pos", v, lim.cart_stroke, "m")
        return s

    def write(self, table_ref, cart1_ref=0.0, cart2_ref=0.0, cart1_ff=0.0, cart2_ff=0.0):
        """Run the servo loops for this sample and write the card's outputs.

        Parameters
        ----------
        table_ref : float
            Table position reference, m (relative to the zero at start).
        cart1_ref, cart2_ref : float
            Cart position references relative to their floor, m (0 for a
            cart that is locked or absent in this configuration).
        cart1_ff, cart2_ff : float
            Additive cart feed-forward voltages, V.

        Raises
        ------
        InterlockTrip
            Non-finite or out-of-limit reference, reference velocity or
            acceleration beyond the set-point limits, command beyond the
            amplifier range, expired watchdog, or too many overruns.
        """
        s = self.sample
        lim = self.limits
        g = self.gains
        fs = self.fs
        self._table_cmd = table_ref
        if not (_isfinite(table_ref) and _isfinite(cart1_ref) and _isfinite(cart2_ref)
                and _isfinite(cart1_ff) and _isfinite(cart2_ff)):
            for name, v in (("table_cmd", table_ref), ("cart1_cmd", cart1_ref), ("cart2_cmd", cart2_ref),
                            ("cart1_ff", cart1_ff), ("cart2_ff", cart2_ff)):
                if not _isfinite(v):
                    self._trip("nonfinite", name, v, None, "")
        if abs(table_ref) > lim.table_stroke:
            self._trip("table_stroke", "table_cmd", table_ref, lim.table_stroke, "m")
        vel = (table_ref - self._ref) * fs
        acc = (vel - self._ref_vel) * fs
        if abs(vel) > lim.table_ref_vel:
            self._trip("ref_velocity", "table_cmd", vel, lim.table_ref_vel, "m/s")
        if abs(acc) > lim.table_ref_acc:
            self._trip("ref_acceleration", "table_cmd", acc, lim.table_ref_acc, "m/s^2")
        self._ref = table_ref
        self._ref_vel = vel
        current = g.table_kp * (table_ref - s.table_pos) + g.table_kd * (vel - s.table_vel)
        self._current = current
        if abs(current) > lim.table_current:
            self._trip("table_current", "table_current", current, lim.table_current, "A")
        ao = self._ao
        ao[0] = current / TABLE_AMP_GAIN
        self._cart_command(1, cart1_ref, cart1_ff, s.cart1_pos, s.cart1_vel)
        self._cart_command(2, cart2_ref, cart2_ff, s.cart2_pos, s.cart2_vel)
        self._write_outputs(ao)

    def _write_outputs(self, ao):
        """Write ``ao``, reload the watchdog, record the row and count the sample (the end of every write)."""
        lim = self.limits
        try:
            self.card.write_analog(self.ao_channels, ao)
        except CardError:
            # An expired watchdog locks the outputs, so the write fails before
            # the reload can report it: ask the watchdog which it was.
            if self.card.watchdog_reload():
                raise
            self._watchdog_trip()
        if not self.card.watchdog_reload():
            self._watchdog_trip()
        elapsed = self._clock() - self._t_read
        if elapsed > self.max_compute:
            self.max_compute = elapsed
        self._record(elapsed)
        self._k += 1
        self.samples = self._k
        if elapsed > lim.overrun_factor * self._dt:
            self.overruns += 1
            # Unpaced, the twin waits for the loop, so a slow sample misses no
            # deadline: counted, never a trip.
            if self.overruns > lim.max_overruns and self._has_deadline:
                self._trip("overrun", "loop_time", elapsed, lim.overrun_factor * self._dt, "s",
                           why=f"{self.overruns} deadline overruns (more than {lim.max_overruns})")

    def _cart_command(self, c, ref, ff, pos, vel):
        """Cart ``c``'s PD + feed-forward voltage into the output list (checks first)."""
        j = self._ao_cart.get(c)
        if j is None:
            if ref != 0.0 or ff != 0.0:
                self._trip("reference", f"cart{c}_cmd", ref, 0.0, "m",
                           why=f"cart {c} is not free in configuration {self.config!r}")
            return
        lim = self.limits
        if abs(ref) > lim.cart_stroke:
            self._trip("cart_stroke", f"cart{c}_cmd", ref, lim.cart_stroke, "m")
        ref_vel = (ref - self._cart_ref[c]) * self.fs
        self._cart_ref[c] = ref
        self._cart_ff[c] = ff
        u = self.gains.cart_kp * (ref - pos) + self.gains.cart_kd * (ref_vel - vel) + ff
        if abs(u) > lim.cart_voltage:
            self._trip("cart_voltage", f"ao{_CART_AO[c]}", u, lim.cart_voltage, "V")
        self._ao[j] = u / CART_AMP_GAIN

    def cart_voltage(self, c):
        """Cart ``c``'s motor voltage as last written, for drive identification.

        Parameters
        ----------
        c : int
            A free cart (1 or 2).

        Returns
        -------
        float
            V: PD plus feed-forward, at the amplifier's output (derived from the AO value, not stored).
        """
        return self._ao[self._ao_cart[c]] * CART_AMP_GAIN

    def summary(self):
        """Run statistics: samples, overruns, worst compute time (s), events, trip."""
        return {
            "samples": self.samples,
            "fs": self.fs,
            "configuration": self.config,
            "overruns": self.overruns,
            "max_compute": self.max_compute,
            "events": list(self.events),
            "tripped": self.tripped is not None,
            "trip": self.tripped,
        }

    def shutdown(self, summary=None):
        """Zero outputs, disable the amplifier, stop the clock, clear the watchdog, close the record.

        Always safe to call (use it in ``finally:``); idempotent.

        Parameters
        ----------
        summary : dict, optional
            Extra plain-JSON entries (for example the outer loop's statistics)
            merged over :meth:`summary` into the record's SUMM chunk; ignored
            on a second call and when the rig has no recorder.
        """
        if self._shut:
            return
        self._shut = True
        card = self.card
        try:
            if self._started:
                self._safe_outputs()
                # The last sample row still shows the amplifier enabled; the
                # record must say that the run ended with the outputs safe.
                self._event(self.sample.t, "stop", self.stop_message)
        finally:
            try:
                card.stop_clock()
            finally:
                try:
                    card.watchdog_clear()
                finally:
                    if self.recorder is not None:
                        body = self.summary()
                        body.update(summary or {})
                        self.recorder.close(body)

    def __enter__(self):
        if not self._started:
            try:
                self.start()
            except BaseException:
                self.shutdown()  # __exit__ is not called when __enter__ raises
                raise
        return self

    def __exit__(self, *exc):
        self.shutdown()
        return False


def _make(cls, spec, what, default=None):
    """Build a TripLimits/HydraulicLimits/Gains from None, an instance, or a dict of overrides."""
    if spec is None:
        return default if default is not None else cls()
    if isinstance(spec, cls):
        return spec
    if isinstance(spec, dict):
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(spec) - known)
        if unknown:
            raise RigError(f"{what}: unknown key(s) {unknown}; valid keys are {sorted(known)}")
        base = asdict(default) if default is not None else {}
        base.update(spec)
        if cls is Gains:
            for k, v in base.items():
                if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                    raise RigError(f"gains: {k} must be a finite number >= 0, got {v!r}")
        return cls(**base)
    raise RigError(f"{what} must be None, a {cls.__name__} or a dict, got {type(spec).__name__}")
