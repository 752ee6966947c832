"""A servo-hydraulic actuator with a specimen above the card: channel map, interlocks, :class:`HydraulicRig`.

The second actuator class of the project, the plant of the RTHS benchmark
(Silva et al. 2020, Mechanical Systems and Signal Processing 134, Section 3.4,
simulated by :class:`rths_runtime.twin.hydraulic.HydraulicCard`).  The
actuator's own servo (a unity displacement loop through the servo-valve) is
part of the plant, so the rig writes a *desired displacement* and reads what
the actuator did; it adds no inner loop of its own.

Channel map (the card's calls, :mod:`rths_runtime.card`)
--------------------------------------------------------
* AO0 :data:`AO_COMMAND`: the desired displacement, ``V = r / DISPLACEMENT_M_PER_V``
  (7.89 mm/V, the displacement transducer's gain, so a volt written and a volt
  read mean the same displacement), within +/- :data:`RANGE_V`.
* AI0 :data:`AI_DISPLACEMENT`: the displacement transducer, ``x = DISPLACEMENT_M_PER_V V``.
* AI1 :data:`AI_FORCE`: the load cell between actuator and specimen,
  ``f = FORCE_N_PER_V V`` (1096 N/V), its offset at start removed.

Records (SI): ``act_cmd`` (m, the desired displacement written), ``act_pos`` (m),
``act_vel`` (m/s, a filtered difference of ``act_pos``), ``act_force`` (N), then
``loop_time`` and the raw ``ai0``, ``ai1``, ``ao0``.

Interlocks (each trips with a one-line reason; see docs/interlocks.md)
---------------------------------------------------------------------
* the command: non-finite, beyond the stroke (:data:`STROKE`, +/-7 mm), or
  its first difference beyond the velocity limit (:data:`VELOCITY_LIMIT`, 300 mm/s);
* the measurements: non-finite, displacement beyond the stroke, estimated
  velocity beyond the velocity limit, force beyond the actuator's capacity
  (:data:`FORCE_LIMIT`, 8900 N), or a reading at its A/D rail (the value is
  clipped there, so the rig no longer knows it: +/-3.8 V is 4165 N on the load
  cell, below the capacity);
* the card's watchdog (:data:`~rths_runtime.rig.WATCHDOG_TIMEOUT`), and deadline overruns.

On a trip the command ramps linearly from its last value to 0 over
``ramp_time`` (0 is the specimen unloaded), then AO0 is held at 0 V.

Rig specs (:func:`open_hydraulic_rig`): ``twin:hydraulic`` (the simulated
actuator, :class:`~rths_runtime.twin.hydraulic.HydraulicCard` at the run's
rate) and ``quanser:hydraulic[:ID]`` (a Q8-USB wired with the channel map
above; documented, not exercised without the hardware).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass

from rths_runtime.card import CardError
from rths_runtime.errors import RigError

from .constants import SETTLE_TIME, TRIP_RAMP_TIME, WATCHDOG_TIMEOUT
from .interlocks import _isfinite, check_limits
from .rig import Rig, _make

__all__ = ["FS", "RANGE_V", "CONVERTER_BITS", "DISPLACEMENT_M_PER_V", "FORCE_N_PER_V", "FORCE_LIMIT", "STROKE",
           "VELOCITY_LIMIT", "AO_COMMAND", "AI_DISPLACEMENT", "AI_FORCE", "VELOCITY_FILTER_HZ", "START_TOLERANCE",
           "HydraulicLimits", "HydraulicSample", "HydraulicRig", "open_hydraulic_rig", "check_command"]

FS = 4096.0
"""Sample rate of the benchmark's controller and converters, Hz (paper Section 3.4)."""
RANGE_V = 3.8
"""D/A and A/D range, +/- V (paper Section 3.4)."""
CONVERTER_BITS = 18
"""D/A and A/D resolution, bits (paper Section 3.4)."""
DISPLACEMENT_M_PER_V = 7.89e-3
"""Displacement transducer gain, m/V (7.89 mm/V, paper Section 3.4); also the command's scale."""
FORCE_N_PER_V = 1096.0
"""Load cell gain, N/V (paper Section 3.4)."""
FORCE_LIMIT = 8900.0
"""Actuator force capacity, N (paper Section 3.4)."""
STROKE = 7.0e-3
"""Actuator stroke, +/- m (paper Section 3.4)."""
VELOCITY_LIMIT = 0.3
"""Actuator velocity limit, m/s (300 mm/s, paper Section 3.4)."""
AO_COMMAND = 0
"""AO channel of the displacement command."""
AI_DISPLACEMENT = 0
"""AI channel of the displacement transducer."""
AI_FORCE = 1
"""AI channel of the load cell."""
VELOCITY_FILTER_HZ = 50.0
"""Corner of the first-order filter of the velocity estimate, Hz (keeps the transducer's noise,
0.002 V x 7.89 mm/V differenced at 4096 Hz, near 0.02 m/s RMS)."""
START_TOLERANCE = 1.0e-4
"""m; the actuator must be within this of 0 at start (the command starts at 0)."""

_RAIL_V = RANGE_V * (1.0 - 1e-5)
#: The card's channels, by kind (the channel map above).
_CHANNELS = {"ai": (AI_DISPLACEMENT, AI_FORCE), "enc": (), "di": (), "ao": (AO_COMMAND,)}


@dataclass
class HydraulicLimits:
    """Interlock limits of the actuator (symmetric, SI); exceeding any one trips the rig.

    Attributes
    ----------
    stroke : float
        Command and measured displacement, m.
    velocity : float
        Command's first difference and the estimated velocity, m/s.
    force : float
        Measured force, N.
    max_overruns : int
        Deadline overruns tolerated in one run; one more trips.
    overrun_factor : float
        A sample overruns when its read-to-write time exceeds this many periods.
    """

    stroke: float = STROKE
    velocity: float = VELOCITY_LIMIT
    force: float = FORCE_LIMIT
    max_overruns: int = 20
    overrun_factor: float = 1.0

    def __post_init__(self):
        check_limits(self, (("stroke", STROKE, "m", "the actuator's"), ("velocity", VELOCITY_LIMIT, "m/s",
                            "the actuator's"), ("force", FORCE_LIMIT, "N", "the actuator's")))


class HydraulicSample:
    """One calibrated sample, overwritten in place by :meth:`HydraulicRig.read`.

    Attributes
    ----------
    k : int
        Sample index since the run started.
    t : float
        Run time ``k / fs``, s.
    act_pos : float
        Actuator displacement, m.
    act_vel : float
        Its filtered difference, m/s.
    act_force : float
        Force on the specimen, N (offset at start removed).
    ai, enc, di : list
        The card's raw lists for this sample.
    """

    __slots__ = ("k", "t", "act_pos", "act_vel", "act_force", "ai", "enc", "di")

    def __init__(self):
        self.k = -1
        self.t = self.act_pos = self.act_vel = self.act_force = math.nan
        self.ai = self.enc = self.di = ()


def check_command(cmd, fs, limits=None):
    """Check a desired-displacement command against the actuator's stroke and velocity before anything moves.

    Parameters
    ----------
    cmd : sequence of float
        Desired displacement, m, one value per sample.
    fs : float
        Its rate, Hz.
    limits : HydraulicLimits, optional
        Default the actuator's.

    Raises
    ------
    RigError
        Names the first violation (non-finite, stroke, velocity).
    """
    lim = limits or HydraulicLimits()
    prev = 0.0
    for k, x in enumerate(cmd):
        if not _isfinite(x):
            raise RigError(f"act_cmd[{k}] = {x!r} is not finite")
        if abs(x) > lim.stroke:
            raise RigError(f"act_cmd peak {1e3 * abs(x):.4g} mm (sample {k}) exceeds the actuator's stroke "
                           f"+/-{1e3 * lim.stroke:.4g} mm")
        v = (x - prev) * fs
        if abs(v) > lim.velocity:
            raise RigError(f"act_cmd velocity {v:.4g} m/s (sample {k}) exceeds the actuator's limit "
                           f"+/-{lim.velocity:.4g} m/s")
        prev = x


class HydraulicRig(Rig):
    """The servo-hydraulic actuator and specimen above a :class:`~rths_runtime.card.Card` (see the module docstring).

    It is a :class:`~rths_runtime.rig.Rig` for the one runner
    (:func:`rths_runtime.loops.runner.run_loop`): the same recording, events,
    trip sequence and shutdown, with its own channels, calibration and interlocks.

    Parameters
    ----------
    card : Card
        The DAQ card (never closed by the rig).
    fs : float
        Loop rate, Hz (4096 by default, the benchmark's).
    limits : HydraulicLimits or dict, optional
        Interlock limits; a dict overrides fields of the default.
    recorder : str, os.PathLike or RecordWriter, optional
        Where to record the run (as for :class:`~rths_runtime.rig.Rig`).
    settle : float
        Time averaged at start for the load cell's offset, s (command 0).
    ramp_time : float
        Duration of the command's ramp to 0 after a trip, s.
    clock : callable
        Monotonic clock in s for the compute time.
    metadata : dict, optional
        Extra run description for the record header.
    """

    config = "hydraulic"
    peak_channels = ("act_pos", "act_force")
    floors = ()
    carts = ()
    cart_encoders = ()
    stop_message = "command at 0 m (AO0 = 0 V)"

    def __init__(self, card, fs=FS, limits=None, recorder=None, settle=SETTLE_TIME, ramp_time=TRIP_RAMP_TIME,
                 clock=time.perf_counter, metadata=None):
        self._init_state(card, fs, settle, ramp_time, clock, metadata, recorder, _CHANNELS, HydraulicSample(),
                         VELOCITY_FILTER_HZ)
        self.limits = _make(HydraulicLimits, limits, "limits")
        self.gains = None
        self._force_offset = 0.0
        self._cmd = 0.0
        self.names, self.units = self.record_layout()
        self._row = [0.0] * len(self.names)

    def record_layout(self):
        """Channel names and units of the rig's record row (see the module docstring).

        Returns
        -------
        names, units : list of str
        """
        return (["t", "act_cmd", "act_pos", "act_vel", "act_force", "loop_time", "ai0", "ai1", "ao0"],
                ["s", "m", "m", "m/s", "N", "s", "V", "V", "V"])

    def _fill_row(self, loop_time):
        s = self.sample
        r = self._row
        r[0], r[1], r[2], r[3], r[4], r[5] = s.t, self._cmd, s.act_pos, s.act_vel, s.act_force, loop_time
        r[6], r[7] = s.ai
        r[8] = self._ao[0]
        return r

    def run_metadata(self):
        """Run description for a record header (rig, card, rate, limits, the channel map)."""
        meta = {
            "rig": "servo-hydraulic actuator with specimen (RTHS benchmark plant)",
            "card": getattr(self.card, "name", type(self.card).__name__),
            "configuration": self.config,
            "fs": self.fs,
            "watchdog_timeout": WATCHDOG_TIMEOUT,
            "seed": getattr(self.card, "seed", None),
            "limits": asdict(self.limits),
            "channels": {"ao0": f"act_cmd, {DISPLACEMENT_M_PER_V} m/V", "ai0": f"act_pos, {DISPLACEMENT_M_PER_V} m/V",
                         "ai1": f"act_force, {FORCE_N_PER_V} N/V"},
            "start_time_unix": time.time(),
        }
        meta.update(self._metadata)
        return meta

    def start(self):
        """Command 0, watchdog expiration state 0 V, clock started, load-cell offset averaged, watchdog armed.

        Raises
        ------
        RigError
            The actuator is not at 0 (within :data:`START_TOLERANCE`) at start.
        """
        if self._started:
            raise RigError("start: the rig is already started")
        self._started = True
        self._open_recorder()
        card = self.card
        card.write_analog(self.ao_channels, [0.0])
        card.watchdog_set_expiration_state(self.ao_channels, [0.0], [], [])
        card.start_clock(self.fs, self.ai_channels, self.enc_channels, self.di_channels)
        n = max(1, int(round(self.settle * self.fs)))
        total = pos = 0.0
        for _ in range(n):
            ai, _, _ = card.read_sample()
            self._check_ai(ai, -self.settle)
            total += ai[1] * FORCE_N_PER_V
            pos += ai[0] * DISPLACEMENT_M_PER_V
        self._force_offset = total / n
        if abs(pos / n) > START_TOLERANCE:
            raise RigError(f"start: the actuator is at {1e3 * pos / n:.3g} mm, not at 0 (within "
                           f"{1e3 * START_TOLERANCE:g} mm): the command starts at 0")
        s = self.sample
        s.act_pos, s.act_vel = ai[0] * DISPLACEMENT_M_PER_V, 0.0
        self._event(0.0, "start", f"settled {n} samples; load-cell offset {self._force_offset:.4g} N removed",
                    force_offset=self._force_offset, settle_samples=n)
        self._amp_on = True
        card.watchdog_start(WATCHDOG_TIMEOUT)
        return self

    def _check_ai(self, ai, t):
        for j, v in enumerate(ai):
            if not _isfinite(v):
                self._trip("nonfinite", f"ai{self.ai_channels[j]}", v, None, "V", t=t)
            if abs(v) >= _RAIL_V:
                name = ("act_pos", "act_force")[j]
                self._trip("sensor_range", f"ai{self.ai_channels[j]}", v, RANGE_V, "V", t=t,
                           why=f"ai{self.ai_channels[j]} ({name}) = {v:.6g} V is at the A/D rail +/-{RANGE_V} V: "
                               f"the reading is clipped")

    def _check_flags(self, ai, di, t):
        self._check_ai(ai, t)

    def _calibrate(self, ai, enc, di):
        s = self.sample
        s.k = self._k
        s.t = self._k / self.fs
        s.ai, s.enc, s.di = ai, enc, di
        x = ai[0] * DISPLACEMENT_M_PER_V
        a = self._vel_a
        s.act_vel = a * s.act_vel + (1.0 - a) * (x - s.act_pos) * self.fs
        s.act_pos = x
        s.act_force = ai[1] * FORCE_N_PER_V - self._force_offset

    def read(self):
        """Block on the card's clock and return the calibrated :class:`HydraulicSample` (reused).

        Raises
        ------
        InterlockTrip
            A reading non-finite or at its rail, or displacement, velocity or force beyond its limit.
        """
        if self.tripped is not None or self._shut:
            raise RigError("read: the rig has tripped or is shut down; make a new rig to run again")
        ai, enc, di = self.card.read_sample()
        self._t_read = self._clock()
        self._calibrate(ai, enc, di)
        s = self.sample
        self._check_ai(ai, s.t)
        lim = self.limits
        if abs(s.act_pos) > lim.stroke:
            self._trip("stroke", "act_pos", s.act_pos, lim.stroke, "m")
        if abs(s.act_vel) > lim.velocity:
            self._trip("velocity", "act_vel", s.act_vel, lim.velocity, "m/s")
        if abs(s.act_force) > lim.force:
            self._trip("force", "act_force", s.act_force, lim.force, "N")
        return s

    def write(self, act_ref):
        """Write this sample's desired displacement (m) to AO0 and reload the watchdog.

        Parameters
        ----------
        act_ref : float
            Desired actuator displacement, m.

        Raises
        ------
        InterlockTrip
            Non-finite, beyond the stroke, a first difference beyond the
            velocity limit, expired watchdog, or too many overruns.
        """
        lim = self.limits
        if not _isfinite(act_ref):
            self._trip("nonfinite", "act_cmd", act_ref, None, "")
        if abs(act_ref) > lim.stroke:
            self._trip("stroke", "act_cmd", act_ref, lim.stroke, "m")
        vel = (act_ref - self._cmd) * self.fs
        if abs(vel) > lim.velocity:
            self._trip("ref_velocity", "act_cmd", vel, lim.velocity, "m/s")
        self._cmd = act_ref
        self._ao[0] = act_ref / DISPLACEMENT_M_PER_V
        self._write_outputs(self._ao)

    def _ramp(self):
        """The command from its last value to 0, linearly over ``ramp_time``."""
        card = self.card
        s = self.sample
        start = self._cmd if _isfinite(self._cmd) else 0.0
        n = max(1, int(round(self.ramp_time * self.fs)))
        for j in range(1, n + 1):
            ai, enc, di = card.read_sample()
            self._k = s.k + 1
            self._calibrate(ai, enc, di)
            self._cmd = start * (1.0 - j / n)
            self._ao[0] = self._cmd / DISPLACEMENT_M_PER_V
            card.write_analog(self.ao_channels, self._ao)
            ok = card.watchdog_reload()
            self._record(0.0)
            if not ok:
                break
        self.samples = self._k + 1

    def _safe_outputs(self):
        """AO0 at 0 V (the command 0 m), clearing an expired watchdog if needed."""
        self._ao[0] = 0.0
        self._cmd = 0.0
        try:
            self.card.write_analog(self.ao_channels, [0.0])
        except CardError:
            self.card.watchdog_clear()
            self.card.write_analog(self.ao_channels, [0.0])
        self._amp_on = False

    def summary(self):
        """Run statistics: samples, overruns, worst compute time (s), events, trip."""
        out = super().summary()
        out["limits"] = asdict(self.limits)
        return out


def open_hydraulic_rig(spec, fs=FS, seed=0, paced=False, **rig_kwargs):
    """Make the card and the :class:`HydraulicRig` a spec names.

    Parameters
    ----------
    spec : str
        ``"twin:hydraulic"`` (the simulated actuator) or ``"quanser:hydraulic[:ID]"``.
    fs : float
        Loop rate, Hz.
    seed : int
        Twin's noise seed.
    paced : bool
        Twin only: pace samples to the wall clock.
    **rig_kwargs
        Passed to :class:`HydraulicRig` (``limits``, ``recorder``, ``metadata``...).

    Returns
    -------
    HydraulicRig
        Not started; close ``rig.card`` when done.
    """
    parts = spec.split(":") if isinstance(spec, str) else []
    if len(parts) == 2 and parts == ["twin", "hydraulic"]:
        from rths_runtime.twin.hydraulic import HydraulicCard  # numpy: only when the twin is asked for

        card = HydraulicCard(fs=fs, seed=seed, paced=paced)
    elif 2 <= len(parts) <= 3 and parts[:2] == ["quanser", "hydraulic"]:
        from rths_runtime.card import QuanserCard

        card = QuanserCard("q8_usb", parts[2] if len(parts) > 2 else "0")
    else:
        raise RigError(f"rig spec must be 'twin:hydraulic' or 'quanser:hydraulic[:ID]', got {spec!r}")
    meta = {"spec": spec, "seed": seed if parts[0] == "twin" else None, "paced": paced if parts[0] == "twin" else True}
    meta.update(rig_kwargs.pop("metadata", None) or {})
    try:
        return HydraulicRig(card, fs=fs, metadata=meta, **rig_kwargs)
    except BaseException:
        card.close()
        raise
