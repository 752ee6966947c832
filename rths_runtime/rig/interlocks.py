"""The rig's interlocks: the trip limits and the trip sequence.

:class:`TripLimits` holds the limits that trip the rig; :class:`Interlocks`
(a base class of :class:`~rths_runtime.rig.rig.Rig`) checks the card's flags
and, on any trip, records the event, ramps the commands to zero holding the
present positions, disables the amplifier and raises
:class:`~rths_runtime.errors.InterlockTrip`.  The per-sample limit checks
themselves are inline in ``Rig.read`` and ``Rig.write`` (the hot path); the
list of interlocks is in docs/interlocks.md.
"""

import math
from dataclasses import dataclass, fields

from rths_runtime.card import CardError
from rths_runtime.errors import InterlockTrip, RigError

from .constants import (AO_RANGE_V, CART_AMP_GAIN, CART_AMP_LIMIT_V, CART_STROKE, CART_TRAVEL, DI_AMP_FAULT,
                        DI_LIMIT_LEFT, DI_LIMIT_RIGHT, DO_AMP_ENABLE, CART_ACCEL_RANGE, FLOOR_ACCEL_RANGE, TABLE_ACC_LIMIT,
                        TABLE_AMP_GAIN, TABLE_AMP_PEAK_CURRENT, TABLE_SOFT_STROKE, TABLE_STROKE, TABLE_VEL_LIMIT,
                        WATCHDOG_TIMEOUT)

__all__ = ["TripLimits", "Interlocks", "check_limits"]


@dataclass
class TripLimits:
    """Interlock limits (all symmetric, SI).  Exceeding any one trips the rig.

    Attributes
    ----------
    table_stroke : float
        Measured table position and its reference, m.
    table_ref_vel : float
        Reference velocity (first difference), m/s.
    table_ref_acc : float
        Reference acceleration (second difference), m/s^2.
    table_acc : float
        Measured table acceleration, m/s^2 (20 % above the set-point cap).
    floor_acc : float
        Measured floor accelerations, m/s^2 (inside the sensors' +/-5 g).
    cart_acc : float
        Measured absolute accelerations of the free carts, m/s^2 (inside the
        cart accelerometers' +/-5 g).
    cart_stroke : float
        Measured cart positions relative to their floor and their references, m.
    table_current : float
        Table amplifier current command, A (the amplifier's peak).
    cart_voltage : float
        Cart motor voltage command including feed-forward, V.
    max_overruns : int
        Deadline overruns tolerated in one run; one more trips.
    overrun_factor : float
        A sample overruns when read-to-write compute time exceeds this many periods.
    """

    table_stroke: float = TABLE_SOFT_STROKE
    table_ref_vel: float = TABLE_VEL_LIMIT
    table_ref_acc: float = TABLE_ACC_LIMIT
    table_acc: float = 1.2 * TABLE_ACC_LIMIT
    floor_acc: float = 0.9 * FLOOR_ACCEL_RANGE
    cart_acc: float = 0.9 * CART_ACCEL_RANGE
    cart_stroke: float = CART_STROKE
    table_current: float = TABLE_AMP_PEAK_CURRENT
    cart_voltage: float = CART_AMP_LIMIT_V
    max_overruns: int = 20
    overrun_factor: float = 1.0

    def __post_init__(self):
        check_limits(self, (("table_stroke", TABLE_STROKE, "m", "the mechanical stroke"),
                            ("cart_stroke", CART_TRAVEL / 2, "m", "half the cart travel")))
        if self.table_current > TABLE_AMP_GAIN * AO_RANGE_V or self.cart_voltage > CART_AMP_GAIN * AO_RANGE_V:
            raise RigError("limits table_current/cart_voltage exceed what the +/-10 V DAC can command")


def check_limits(limits, caps):
    """Check a limits dataclass: every field a positive finite number (not a bool), none past its hardware cap.

    The validation shared by :class:`TripLimits` and
    :class:`~rths_runtime.rig.hydraulic.HydraulicLimits`.

    Parameters
    ----------
    limits : dataclass instance
        Its fields are the limits (SI).
    caps : iterable of (str, float, str, str)
        ``(field, cap, unit, what)``: the field may not exceed ``cap``
        (in ``unit``); ``what`` names the cap in the message.

    Raises
    ------
    RigError
        Naming the first field that is not a positive finite number, or past its cap.
    """
    for f in fields(limits):
        v = getattr(limits, f.name)
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise RigError(f"limit {f.name} must be a positive finite number, got {v!r}")
    for name, cap, unit, what in caps:
        v = getattr(limits, name)
        if v > cap:
            raise RigError(f"limit {name} = {v} {unit} exceeds {what} {cap} {unit}")


def _isfinite(x):
    return x - x == 0.0  # False for NaN and +/-inf; cheaper than a call per value


class Interlocks:
    """The flag checks and the trip sequence of :class:`~rths_runtime.rig.rig.Rig` (its base class).

    Uses the rig's state: ``card``, ``limits``, ``gains``, ``sample``, ``fs``,
    the output list and its channel maps, and the rig's ``_calibrate`` and
    ``_record``.  :meth:`_init_state` sets the part of it every rig shares.
    """

    def _init_state(self, card, fs, settle, ramp_time, clock, metadata, recorder, channels, sample, velocity_hz):
        """Check the run's arguments, then set the state every rig shares (the card's channel map is data).

        ``channels`` maps ``"ai"``, ``"enc"``, ``"di"``, ``"ao"`` to the
        card's channel numbers; ``sample`` is the rig's reused sample object;
        ``velocity_hz`` the corner of the velocity estimates' filter, Hz.  The
        other arguments are the rig's constructor arguments of the same name.
        """
        if isinstance(fs, bool) or not (isinstance(fs, (int, float)) and math.isfinite(fs) and fs > 0):
            raise RigError(f"fs must be a positive number of Hz, got {fs!r}")
        for name, value in (("settle", settle), ("ramp_time", ramp_time)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise RigError(f"{name} must be a finite number of s >= 0, got {value!r}")
        if not callable(clock):
            raise RigError(f"clock must be a callable returning seconds, got {clock!r}")
        self.card = card
        self.fs = float(fs)
        self.settle = float(settle)
        self.ramp_time = float(ramp_time)
        self._clock = clock
        self._metadata = dict(metadata or {})
        self._recorder_spec = recorder
        self.recorder = None
        self.ai_channels = list(channels["ai"])
        self.enc_channels = list(channels["enc"])
        self.di_channels = list(channels["di"])
        self.ao_channels = list(channels["ao"])
        self._ao = [0.0] * len(self.ao_channels)
        self._dt = 1.0 / self.fs
        self._has_deadline = bool(getattr(card, "has_deadline", True))
        self._vel_a = math.exp(-2.0 * math.pi * velocity_hz * self._dt)
        self.sample = sample
        self.events = []
        self.overruns = 0
        self.max_compute = 0.0
        self.tripped = None
        self.samples = 0
        self._k = 0
        self._started = False
        self._shut = False
        self._amp_on = False  # "outputs live": the trip ramps the commands only then
        self._t_read = 0.0
        self._recorded = -1

    def _check_flags(self, ai, di, t):
        for j, v in enumerate(ai):
            if not _isfinite(v):
                self._trip("nonfinite", f"ai{self.ai_channels[j]}", v, None, "V", t=t)
        if di[1] or di[2]:
            ch = DI_LIMIT_LEFT if di[1] else DI_LIMIT_RIGHT
            self._trip("limit_switch", f"di{ch}", 1, None, "", t=t)
        if di[3]:
            self._trip("amp_fault", f"di{DI_AMP_FAULT}", 1, None, "", t=t)


    def _event(self, t, kind, message, **data):
        event = {"t": t, "kind": kind, "message": message}
        event.update(data)
        self.events.append(event)
        if self.recorder is not None and not self.recorder.closed:
            self.recorder.event(t, kind, message, **data)
        return event

    def _watchdog_trip(self):
        self._trip("watchdog", "watchdog", WATCHDOG_TIMEOUT, WATCHDOG_TIMEOUT, "s",
                   why="the hardware watchdog expired (the loop stalled); outputs were forced to 0 V")

    def _trip(self, kind, channel, value, limit, unit, t=None, why=None):
        if t is None:
            t = self.sample.t
        if why is None:
            if limit is None:
                why = f"{channel} = {value!r}{' ' + unit if unit else ''}"
                why += " is not finite" if kind == "nonfinite" else " is active"
                if kind in ("limit_switch", "amp_fault"):
                    why = f"{'limit switch' if kind == 'limit_switch' else 'amplifier fault'} {channel} is active"
            else:
                why = f"{channel} = {value:.6g} {unit} exceeds the limit +/-{limit:.6g} {unit}"
        reason = f"{kind}: {why}"
        if self._started and self._recorded != self.sample.k and self.sample.k >= 0:
            self._record(0.0)  # the sample that tripped, with the outputs still applied
        self.tripped = self._event(t, "interlock", reason, trip=kind, channel=channel,
                                   value=value, limit=limit, unit=unit)
        if kind != "watchdog" and self._amp_on:
            try:
                self._ramp()
            except CardError as exc:  # the card failed mid-ramp: zero what we still can
                self._event(t, "card_error", f"ramp aborted: {exc}")
        try:
            self._safe_outputs()
        except CardError as exc:  # the hardware watchdog remains the last line of defence
            self._event(t, "card_error", f"could not zero the outputs: {exc}")
            reason += f" (and the outputs could not be zeroed: {exc})"
        path = self.recorder.path if self.recorder is not None else None
        raise InterlockTrip(reason, t=t, record=path)

    def trip(self, kind, channel, value, limit, unit, why=None):
        """Trip the rig from an outer loop's own safety check (e.g. an instability detector).

        Does exactly what a rig interlock does: records the event, ramps the
        commands to zero, disables the amplifier and raises.

        Parameters
        ----------
        kind : str
            Trip type recorded in the event, e.g. ``"instability"``.
        channel : str
            Signal that tripped, e.g. ``"num_energy"``.
        value : float
            Its value at the trip, in ``unit``.
        limit : float or None
            The limit it passed, in ``unit`` (None when there is no single limit).
        unit : str
            SI unit of ``value`` and ``limit``.
        why : str, optional
            One-line explanation; default built from the other fields.

        Raises
        ------
        InterlockTrip
            Always, after the outputs are safe.
        """
        self._trip(kind, channel, value, limit, unit, why=why)

    def _ramp(self):
        """Hold the present positions with PD authority fading linearly to 0."""
        card = self.card
        g = self.gains
        s = self.sample
        n = max(1, int(round(self.ramp_time * self.fs)))
        hold = s.table_pos
        hold_cart = {c: (s.cart1_pos if c == 1 else s.cart2_pos) for c in self._ao_cart}
        peak = self.limits.table_current
        vpeak = self.limits.cart_voltage
        ao = self._ao
        for j in range(1, n + 1):
            scale = 1.0 - j / n
            ai, enc, di = card.read_sample()
            self._k = s.k + 1  # the next sample index, whether or not write() counted the last one
            self._calibrate(ai, enc, di)
            # Saturation is acceptable here (and only here): the command is
            # going to zero anyway and the trip is already recorded.
            i = scale * (g.table_kp * (hold - s.table_pos) - g.table_kd * s.table_vel)
            i = max(-peak, min(peak, i)) if _isfinite(i) else 0.0
            self._current = i
            self._table_cmd = hold
            ao[0] = i / TABLE_AMP_GAIN
            for c, k in self._ao_cart.items():
                x, v = (s.cart1_pos, s.cart1_vel) if c == 1 else (s.cart2_pos, s.cart2_vel)
                u = scale * (g.cart_kp * (hold_cart[c] - x) - g.cart_kd * v)
                ao[k] = max(-vpeak, min(vpeak, u)) if _isfinite(u) else 0.0
                self._cart_ref[c] = hold_cart[c]
                self._cart_ff[c] = 0.0
            card.write_analog(self.ao_channels, ao)
            ok = card.watchdog_reload()
            self._record(0.0)
            if not ok:
                break
        self.samples = self._k + 1

    def _safe_outputs(self):
        """Zero every output and disable the amplifier, clearing an expired watchdog if needed."""
        card = self.card
        zeros = [0.0] * len(self.ao_channels)
        for i in range(len(self._ao)):
            self._ao[i] = 0.0
        self._current = 0.0
        try:
            card.write_analog(self.ao_channels, zeros)
            card.write_digital([DO_AMP_ENABLE], [0])
        except CardError:
            # An expired watchdog locks the outputs (already at its 0 V / disabled
            # expiration state); clear it and write the safe state explicitly.
            card.watchdog_clear()
            card.write_analog(self.ao_channels, zeros)
            card.write_digital([DO_AMP_ENABLE], [0])
        self._amp_on = False
