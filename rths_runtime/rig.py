"""The Shake Table II + AMD-2 rig above the card: channel map, calibration,
inner servo loops and interlocks, all in SI units.

The constants below are the rig's nominal facts (Quanser's public setup files
and the paper; see docs/twin.md for sources).  The twin models the same
hardware and takes its nominal values from here; unit-to-unit variation in the
twin perturbs *its* copy, never these.
"""

from __future__ import annotations

import math

G = 9.80665  # standard gravity, m/s^2

# --- channel map (Quanser's model for the Q8-USB) ---------------------------
ENC_TABLE, ENC_CART1, ENC_CART2 = 0, 1, 2
AI_TABLE_ACC, AI_FLOOR1_ACC, AI_FLOOR2_ACC = 0, 1, 2
AO_TABLE, AO_CART1, AO_CART2 = 0, 1, 2
DO_AMP_ENABLE = 1
DI_HOME, DI_LIMIT_LEFT, DI_LIMIT_RIGHT, DI_AMP_FAULT = 0, 1, 2, 3
AO_RANGE_V = 10.0  # Q8-USB analog outputs, +/- V
AI_RANGE_V = 10.0  # Q8-USB analog inputs, +/- V
ADC_BITS = 16
DAC_BITS = 16

# --- Shake Table II ----------------------------------------------------------
TABLE_STAGE_MASS = 7.74  # kg
TABLE_STROKE = 0.0762  # m, +/- from centre (mechanical travel)
TABLE_SCREW_LEAD = 0.0127  # m/rev
TABLE_ENCODER_CPR = 8192  # counts/rev (quadrature)
TABLE_M_PER_COUNT = TABLE_SCREW_LEAD / TABLE_ENCODER_CPR  # 1.5503e-6 m/count
TABLE_MOTOR_KT = 0.36  # N m/A
TABLE_FORCE_PER_AMP = TABLE_MOTOR_KT * 2.0 * math.pi / TABLE_SCREW_LEAD  # N/A, ideal screw
TABLE_AMP_GAIN = 1.5  # A/V: current command per AO volt (assumed: +/-10 V spans the 15 A peak)
TABLE_AMP_PEAK_CURRENT = 15.0  # A
TABLE_ACC_LIMIT = 2.5 * G  # m/s^2, Quanser's cap on the set-point
TABLE_ACCEL_SENS = -1.0 / G  # V per m/s^2 (table accelerometer reads -1 g/V)

# --- AMD-2 cart (inertial shaker) --------------------------------------------
CART_MASS = 0.39  # kg, bare cart
CART_WEIGHT_MASS = 0.13  # kg per added weight
CART_MOTOR_RM = 2.6  # ohm
CART_MOTOR_KT = 0.00768  # N m/A (= Km in V s/rad)
CART_GEARBOX = 3.71
CART_PINION_RADIUS = 6.35e-3  # m
CART_VISCOUS = 3.0  # N s/m
CART_M_PER_COUNT = 2.2749e-5  # m/count
CART_STROKE = 0.08  # m, software limit (+/-)
CART_TRAVEL = 0.19  # m, mechanical travel between end stops
CART_AMP_GAIN = 1.0  # V/V (VoltPAQ)
CART_AMP_LIMIT_V = 10.0  # V
FLOOR_ACCEL_SENS = 1.0 / G  # V per m/s^2 (floor accelerometers read 1 g/V)
FLOOR_ACCEL_RANGE = 5.0 * G  # m/s^2

# --- timing ------------------------------------------------------------------
DEFAULT_RATE = 1000.0  # Hz
WATCHDOG_TIMEOUT = 0.005  # s; outputs go to 0 V when it expires

CONFIGURATIONS = ("table", "full", "top", "bottom")

# =============================================================================
# Everything below builds on the constants above: the rig layer.
# =============================================================================

import time  # noqa: E402  (kept below the constants block, which stays first)
from dataclasses import asdict, dataclass, fields  # noqa: E402

from rths_runtime.card import CardError  # noqa: E402
from rths_runtime.errors import InterlockTrip, RuntimeFault  # noqa: E402

__all__ = [
    # nominal facts (top of the module)
    "G", "CONFIGURATIONS", "DEFAULT_RATE", "WATCHDOG_TIMEOUT",
    "ENC_TABLE", "ENC_CART1", "ENC_CART2", "AI_TABLE_ACC", "AI_FLOOR1_ACC", "AI_FLOOR2_ACC",
    "AO_TABLE", "AO_CART1", "AO_CART2", "DO_AMP_ENABLE",
    "DI_HOME", "DI_LIMIT_LEFT", "DI_LIMIT_RIGHT", "DI_AMP_FAULT", "AO_RANGE_V", "AI_RANGE_V",
    "TABLE_STAGE_MASS", "TABLE_STROKE", "TABLE_M_PER_COUNT", "TABLE_FORCE_PER_AMP", "TABLE_AMP_GAIN",
    "TABLE_AMP_PEAK_CURRENT", "TABLE_ACC_LIMIT", "TABLE_ACCEL_SENS",
    "CART_MASS", "CART_WEIGHT_MASS", "CART_M_PER_COUNT", "CART_STROKE", "CART_TRAVEL",
    "CART_AMP_GAIN", "CART_AMP_LIMIT_V", "FLOOR_ACCEL_SENS", "FLOOR_ACCEL_RANGE",
    # rig layer
    "CART_DESIGN_MASS",
    "RigError",
    "Limits",
    "Gains",
    "Sample",
    "Rig",
    "design_table_gains",
    "design_cart_gains",
    "second_order_from_overshoot",
    "PAYLOAD_MASS",
    "CART_FORCE_PER_VOLT",
    "CART_DAMPING",
    "TABLE_VEL_LIMIT",
    "TABLE_SOFT_STROKE",
    "TRIP_RAMP_TIME",
    "SETTLE_TIME",
]

# --- rig-layer parameters (assumptions stated with their reason) -------------
#: m/s; Quanser's Shake Table II product sheet: 66.5 cm/s peak velocity
#: (same figure as rths_design.limits).  Set-point velocity limit.
TABLE_VEL_LIMIT = 0.665
#: m; soft stroke limit on the measured table position and on its reference,
#: 4 mm inside the mechanical end of travel, so that it trips before the limit
#: switches (2 mm inside) rather than on the same sample; commands designed by
#: rths_design.limits keep 5 mm clear.
TABLE_SOFT_STROKE = TABLE_STROKE - 0.004
#: kg carried by the stage in each configuration, for the servo design only:
#: one story unit is its base (0.68 kg), floor plate (1.85 kg, derived from
#: the paper's frequencies in rths_runtime/twin/params.py) and a cart with two
#: weights (0.65 kg), about 3.2 kg.  The loop tolerates a wrong guess: the
#: peak time scales with sqrt(mass), stability is kept.
PAYLOAD_MASS = {"table": 0.0, "full": 6.4, "top": 3.2, "bottom": 3.2}
#: N/V: stall force of the AMD-2 cart per amplifier volt, Kt Kg / (Rm r).
CART_FORCE_PER_VOLT = CART_AMP_GAIN * CART_MOTOR_KT * CART_GEARBOX / (CART_MOTOR_RM * CART_PINION_RADIUS)
#: N s/m: viscous damping plus back-EMF damping of the cart, c + Kt Km Kg^2 / (Rm r^2).
CART_DAMPING = CART_VISCOUS + CART_MOTOR_KT**2 * CART_GEARBOX**2 / (CART_MOTOR_RM * CART_PINION_RADIUS**2)
#: kg; cart mass assumed for the cart servo design (two added weights, as
#: in the twin's story units).
CART_DESIGN_MASS = CART_MASS + 2 * CART_WEIGHT_MASS
#: Hz and damping ratio of the cart position loop: fast enough to follow the
#: 0-10 Hz band with compensation, slow enough that a 1 cm error asks ~4 V.
CART_LOOP_HZ = 6.0
CART_LOOP_ZETA = 0.7
#: Quanser's table position-loop specification: 2 % overshoot, 0.025 s peak time.
TABLE_OVERSHOOT = 0.02
TABLE_PEAK_TIME = 0.025
#: Hz; corner of the first-order low-pass on the encoder-difference velocity:
#: well above the table loop's ~32 Hz crossover (about 9 deg of lag there).
VELOCITY_FILTER_HZ = 200.0
#: s; after a trip, commands are ramped linearly to zero over this time while
#: the table holds the position where it tripped (50 samples at 1 kHz).
TRIP_RAMP_TIME = 0.05
#: s; accelerometer bias averaging time at start, outputs at 0 V.
SETTLE_TIME = 0.5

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
_CART_ENC = {1: ENC_CART1, 2: ENC_CART2}
_CART_AO = {1: AO_CART1, 2: AO_CART2}
_DI_CHANNELS = (DI_HOME, DI_LIMIT_LEFT, DI_LIMIT_RIGHT, DI_AMP_FAULT)


class RigError(RuntimeFault, ValueError):
    """A rig parameter is invalid (the message names it)."""


def second_order_from_overshoot(overshoot, peak_time):
    """Damping ratio and natural frequency of the second-order prototype.

    Parameters
    ----------
    overshoot : float
        Fractional step overshoot, 0 < overshoot < 1 (0.02 for 2 %).
    peak_time : float
        Time of the step-response peak, s (> 0).

    Returns
    -------
    zeta, wn : float
        ``zeta = -ln(OS) / sqrt(pi^2 + ln(OS)^2)`` and
        ``wn = pi / (peak_time sqrt(1 - zeta^2))`` (rad/s), for
        ``wn^2 / (s^2 + 2 zeta wn s + wn^2)``.
    """
    if not 0.0 < overshoot < 1.0:
        raise RigError(f"overshoot must be in (0, 1), got {overshoot!r}")
    if not peak_time > 0.0:
        raise RigError(f"peak_time must be > 0 s, got {peak_time!r}")
    lo = math.log(overshoot)
    zeta = -lo / math.sqrt(math.pi**2 + lo**2)
    wn = math.pi / (peak_time * math.sqrt(1.0 - zeta**2))
    return zeta, wn


def design_table_gains(payload=0.0, overshoot=TABLE_OVERSHOOT, peak_time=TABLE_PEAK_TIME):
    """PD gains of the table position loop, current out (A per m, A per m/s).

    The stage plus payload is a rigid mass ``M`` driven by the force
    ``TABLE_FORCE_PER_AMP * i``.  With ``i = kp e + kd de/dt`` (``e = r - x``,
    the derivative of the reference being the velocity feed-forward), the
    closed loop's characteristic polynomial is ``s^2 + (Kf kd / M) s + Kf kp / M``,
    matched to the prototype of :func:`second_order_from_overshoot`:
    ``kp = M wn^2 / Kf`` and ``kd = 2 zeta wn M / Kf``.

    Parameters
    ----------
    payload : float
        Mass carried by the stage, kg (>= 0).
    overshoot, peak_time : float
        Specification (default Quanser's: 2 %, 0.025 s).

    Returns
    -------
    kp, kd : float
        A/m and A s/m.
    """
    if not payload >= 0.0:
        raise RigError(f"payload must be >= 0 kg, got {payload!r}")
    zeta, wn = second_order_from_overshoot(overshoot, peak_time)
    mass = TABLE_STAGE_MASS + payload
    return mass * wn**2 / TABLE_FORCE_PER_AMP, 2.0 * zeta * wn * mass / TABLE_FORCE_PER_AMP


def design_cart_gains(mass=CART_DESIGN_MASS, hz=CART_LOOP_HZ, zeta=CART_LOOP_ZETA):
    """PD gains of a cart position loop, volts out (V per m, V per m/s).

    Plant ``m x'' = b u - c x'`` (``b = CART_FORCE_PER_VOLT``, ``c = CART_DAMPING``);
    with ``u = kp e + kd de/dt`` the characteristic polynomial is
    ``m s^2 + (c + b kd) s + b kp``, matched to ``wn = 2 pi hz`` and ``zeta``:
    ``kp = m wn^2 / b`` and ``kd = (2 zeta wn m - c) / b``.

    Parameters
    ----------
    mass : float
        Moving cart mass, kg (> 0).
    hz : float
        Closed-loop natural frequency, Hz (> 0).
    zeta : float
        Closed-loop damping ratio (> 0); must exceed the plant's own damping.

    Returns
    -------
    kp, kd : float
        V/m and V s/m.
    """
    if not (mass > 0.0 and hz > 0.0 and zeta > 0.0):
        raise RigError(f"cart design needs mass, hz, zeta > 0, got {mass!r}, {hz!r}, {zeta!r}")
    wn = 2.0 * math.pi * hz
    kd = (2.0 * zeta * wn * mass - CART_DAMPING) / CART_FORCE_PER_VOLT
    if kd < 0.0:
        raise RigError(f"cart design: zeta={zeta} is below the cart's own damping at {hz} Hz")
    return mass * wn**2 / CART_FORCE_PER_VOLT, kd


@dataclass
class Limits:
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
    cart_stroke: float = CART_STROKE
    table_current: float = TABLE_AMP_PEAK_CURRENT
    cart_voltage: float = CART_AMP_LIMIT_V
    max_overruns: int = 20
    overrun_factor: float = 1.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise RigError(f"limit {f.name} must be a positive finite number, got {v!r}")
        if self.table_stroke > TABLE_STROKE:
            raise RigError(f"limit table_stroke = {self.table_stroke} m exceeds the mechanical stroke {TABLE_STROKE} m")
        if self.cart_stroke > CART_TRAVEL / 2:
            raise RigError(f"limit cart_stroke = {self.cart_stroke} m exceeds half the cart travel {CART_TRAVEL / 2} m")
        if self.table_current > TABLE_AMP_GAIN * AO_RANGE_V or self.cart_voltage > CART_AMP_GAIN * AO_RANGE_V:
            raise RigError("limits table_current/cart_voltage exceed what the +/-10 V DAC can command")


@dataclass
class Gains:
    """Servo gains.

    Attributes
    ----------
    table_kp, table_kd : float
        Table PD to current: A/m and A s/m.
    cart_kp, cart_kd : float
        Cart PD to volts: V/m and V s/m.
    """

    table_kp: float
    table_kd: float
    cart_kp: float
    cart_kd: float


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
    cart1_pos, cart2_pos : float
        Cart positions relative to their floor, m.
    ai, enc, di : list
        The card's raw lists for this sample (volts, counts, 0/1), in the
        order of ``Rig.ai_channels``, ``Rig.enc_channels``, ``Rig.di_channels``.
    """

    __slots__ = ("k", "t", "table_pos", "table_vel", "table_acc", "floor1_acc", "floor2_acc",
                 "cart1_pos", "cart2_pos", "cart1_vel", "cart2_vel", "ai", "enc", "di")

    def __init__(self):
        nan = math.nan
        self.k = -1
        self.t = nan
        self.table_pos = self.table_vel = self.table_acc = nan
        self.floor1_acc = self.floor2_acc = nan
        self.cart1_pos = self.cart2_pos = self.cart1_vel = self.cart2_vel = nan
        self.ai = self.enc = self.di = ()


def _isfinite(x):
    return x - x == 0.0  # False for NaN and +/-inf; cheaper than a call per value


class Rig:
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
    limits : Limits or dict, optional
        Interlock limits; a dict overrides fields of the default :class:`Limits`.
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

    def __init__(self, card, config, fs=DEFAULT_RATE, limits=None, gains=None, recorder=None,
                 settle=SETTLE_TIME, ramp_time=TRIP_RAMP_TIME, clock=time.perf_counter, metadata=None):
        if config not in _CONFIG:
            raise RigError(f"config must be one of {', '.join(CONFIGURATIONS)}, got {config!r}")
        if isinstance(fs, bool) or not (isinstance(fs, (int, float)) and math.isfinite(fs) and fs > 0):
            raise RigError(f"fs must be a positive number of Hz, got {fs!r}")
        for name, value in (("settle", settle), ("ramp_time", ramp_time)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise RigError(f"{name} must be a finite number of s >= 0, got {value!r}")
        if not callable(clock):
            raise RigError(f"clock must be a callable returning seconds, got {clock!r}")
        self.card = card
        self.config = config
        self.fs = float(fs)
        self.limits = _make(Limits, limits, "limits")
        self.gains = _make(Gains, gains, "gains", self._default_gains(config))
        self.settle = float(settle)
        self.ramp_time = float(ramp_time)
        self._clock = clock
        self._metadata = dict(metadata or {})
        self._recorder_spec = recorder
        self.recorder = None
        layout = _CONFIG[config]
        self.floors = layout["floors"]
        self.carts = layout["carts"]  # free carts, driven by the rig
        self.cart_encoders = layout["cart_enc"]  # carts whose position is read (free or locked)
        self.ai_channels = [AI_TABLE_ACC] + [_FLOOR_AI[f] for f in self.floors]
        self.enc_channels = [ENC_TABLE] + [_CART_ENC[c] for c in layout["cart_enc"]]
        self.di_channels = list(_DI_CHANNELS)
        self.ao_channels = [AO_TABLE] + [_CART_AO[c] for c in self.carts]
        self._ao = [0.0] * len(self.ao_channels)
        self._sens = [TABLE_ACCEL_SENS] + [FLOOR_ACCEL_SENS] * len(self.floors)
        self._bias = [0.0] * len(self.ai_channels)
        # index of each signal in the card's lists (None: absent in this configuration)
        self._ai_floor = {f: 1 + i for i, f in enumerate(self.floors)}
        self._enc_cart = {c: 1 + i for i, c in enumerate(layout["cart_enc"])}
        self._ao_cart = {c: 1 + i for i, c in enumerate(self.carts)}
        self._ai_floor_t = tuple(self._ai_floor.items())  # per-sample loops iterate these
        self._enc_cart_t = tuple(self._enc_cart.items())
        dt = 1.0 / self.fs
        self._dt = dt
        self._has_deadline = bool(getattr(card, "has_deadline", True))
        self._vel_a = math.exp(-2.0 * math.pi * VELOCITY_FILTER_HZ * dt)
        self.sample = Sample()
        self.events = []
        self.overruns = 0
        self.max_compute = 0.0
        self.tripped = None
        self.samples = 0
        self._k = 0
        self._started = False
        self._shut = False
        self._amp_on = False
        self._ref = 0.0
        self._ref_vel = 0.0
        self._cart_ref = {1: 0.0, 2: 0.0}
        self._cart_ff = {1: 0.0, 2: 0.0}
        self._t_read = 0.0
        self._recorded = -1
        self._current = 0.0
        self._table_cmd = 0.0
        self.names, self.units = self.record_layout()
        self._row = [0.0] * len(self.names)

    @property
    def started(self):
        """True once :meth:`start` has been called."""
        return self._started

    def attach_recorder(self, recorder):
        """Set where the run is recorded; only before :meth:`start`.

        Parameters
        ----------
        recorder : str, os.PathLike or RecordWriter
            As the ``recorder`` argument of :class:`Rig`.
        """
        if self._started:
            raise RigError("recorder: attach it before the rig is started")
        self._recorder_spec = recorder

    @staticmethod
    def _default_gains(config):
        tkp, tkd = design_table_gains(PAYLOAD_MASS[config])
        ckp, ckd = design_cart_gains()
        return Gains(tkp, tkd, ckp, ckd)

    # --- recording layout ------------------------------------------------------
    def record_layout(self):
        """Channel names and units of the rig's per-sample record row.

        Returns
        -------
        names, units : list of str
            Calibrated SI channels (DESIGN.md names), the servo's internal
            signals, then the raw card channels (``ai0``, ``enc0``, ``di3``,
            ``ao0``, ``do1``...).
        """
        names = ["t", "table_cmd", "table_pos", "table_vel", "table_acc", "table_current", "loop_time"]
        units = ["s", "m", "m", "m/s", "m/s^2", "A", "s"]
        for f in self.floors:
            names.append(f"floor{f}_acc")
            units.append("m/s^2")
        for c in sorted(self._enc_cart):
            names += [f"cart{c}_cmd", f"cart{c}_pos", f"cart{c}_ff"]
            units += ["m", "m", "V"]
        names += [f"ai{c}" for c in self.ai_channels] + [f"enc{c}" for c in self.enc_channels]
        units += ["V"] * len(self.ai_channels) + ["count"] * len(self.enc_channels)
        names += [f"di{c}" for c in self.di_channels] + [f"ao{c}" for c in self.ao_channels]
        units += ["1"] * len(self.di_channels) + ["V"] * len(self.ao_channels)
        names.append(f"do{DO_AMP_ENABLE}")
        units.append("1")
        return names, units

    def _fill_row(self, loop_time):
        s = self.sample
        r = self._row
        r[0] = s.t
        r[1] = self._table_cmd
        r[2] = s.table_pos
        r[3] = s.table_vel
        r[4] = s.table_acc
        r[5] = self._current
        r[6] = loop_time
        i = 7
        for f in self.floors:
            r[i] = s.floor1_acc if f == 1 else s.floor2_acc
            i += 1
        for c in sorted(self._enc_cart):
            r[i] = self._cart_ref[c]
            r[i + 1] = s.cart1_pos if c == 1 else s.cart2_pos
            r[i + 2] = self._cart_ff[c]
            i += 3
        for seq in (s.ai, s.enc, s.di, self._ao):
            for v in seq:
                r[i] = v
                i += 1
        r[i] = 1.0 if self._amp_on else 0.0
        return r

    def _record(self, loop_time):
        if self.recorder is not None:
            self.recorder.append(self._fill_row(loop_time))
            self._recorded = self.sample.k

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
        for _ in range(n):
            ai, enc, di = card.read_sample()
            self._check_flags(ai, di, -self.settle)
            for j, v in enumerate(ai):
                sums[j] += v / self._sens[j]
        self._bias = [x / n for x in sums]
        s = self.sample
        s.table_pos = enc[0] * TABLE_M_PER_COUNT
        s.table_vel = 0.0
        for c, j in self._enc_cart.items():
            setattr(s, f"cart{c}_pos", enc[j] * CART_M_PER_COUNT)
            setattr(s, f"cart{c}_vel", 0.0)
        self._ref = 0.0
        bias = {f"ai{c}": b for c, b in zip(self.ai_channels, self._bias)}
        self._event(0.0, "start", f"settled {n} samples; accelerometer bias removed (m/s^2) {bias}",
                    bias=bias, settle_samples=n)
        card.write_digital([DO_AMP_ENABLE], [1])
        self._amp_on = True
        card.watchdog_start(WATCHDOG_TIMEOUT)
        return self

    def _open_recorder(self):
        spec = self._recorder_spec
        if spec is None:
            return
        from rths_runtime.log import RecordWriter  # the rig works without recording

        if isinstance(spec, RecordWriter):
            if spec.channels != self.names:
                raise RigError(f"recorder {spec.path}: channels differ from Rig.record_layout()")
            self.recorder = spec
            return
        self.recorder = RecordWriter(spec, self.names, self.units, self.fs, self.run_metadata())

    def run_metadata(self):
        """Run description for a record header (rig, configuration, rates, versions, seed, limits, gains)."""
        import platform

        try:
            from importlib.metadata import version

            rths_version = version("rths")
        except Exception:  # not installed (running from a source tree)
            rths_version = "unknown"
        meta = {
            "rig": "Quanser Shake Table II + AMD-2",
            "card": getattr(self.card, "name", type(self.card).__name__),
            "configuration": self.config,
            "fs": self.fs,
            "watchdog_timeout": WATCHDOG_TIMEOUT,
            "seed": getattr(self.card, "seed", None),
            "limits": asdict(self.limits),
            "gains": asdict(self.gains),
            "start_time_unix": time.time(),
            "versions": {"rths": rths_version, "python": platform.python_version()},
        }
        meta.update(self._metadata)
        return meta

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
        for c in self._enc_cart:
            v = s.cart1_pos if c == 1 else s.cart2_pos
            if abs(v) > lim.cart_stroke:
                self._trip("cart_stroke", f"cart{c}_pos", v, lim.cart_stroke, "m")
        return s

    def _check_flags(self, ai, di, t):
        for j, v in enumerate(ai):
            if not _isfinite(v):
                self._trip("nonfinite", f"ai{self.ai_channels[j]}", v, None, "V", t=t)
        if di[1] or di[2]:
            ch = DI_LIMIT_LEFT if di[1] else DI_LIMIT_RIGHT
            self._trip("limit_switch", f"di{ch}", 1, None, "", t=t)
        if di[3]:
            self._trip("amp_fault", f"di{DI_AMP_FAULT}", 1, None, "", t=t)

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

    # --- trips and shutdown ------------------------------------------------------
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
                self._event(self.sample.t, "stop", "outputs at 0 V, amplifier disabled (DO1 = 0)")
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
    """Build a Limits/Gains from None, an instance, or a dict of overrides."""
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
