"""A test double of ``quanser.hardware`` (Quanser's Python HIL wrapper).

It offers exactly the calls :class:`rths_runtime.card.QuanserCard` makes, with
Quanser's signatures, checks every argument the way the C layer would (channel
arrays ``uint32``, analog buffers ``float64``, encoder ``int32``, digital
``int8``, digital expiration states ``int32``; lengths equal to the counts),
records the calls, can raise :class:`HILError` on demand, and answers from a
small deterministic plant so the whole rig runs on it:

* table: a rigid mass driven by the amplifier current (``TABLE_AMP_GAIN`` A/V,
  ``TABLE_FORCE_PER_AMP`` N/A), no friction;
* carts: mass, motor force per volt and back-EMF plus viscous damping, moving
  relative to floors that are rigid with the table (no reaction on the table);
* sensors: encoders quantized, accelerometers with their sensitivities (table
  -1 g/V, floors 1 g/V, carts 1 g/V on AI3/AI4: the floor's acceleration plus
  the cart's own) plus a constant bias, digital inputs from ``di_state``;
* faults are scheduled with :meth:`HIL.inject`, a subset of the twin card's
  ``inject`` (same kinds, channels and values) so one test drives both;
* time advances by one period per ``task_read`` (plus ``stall`` seconds once if
  set), and the watchdog expires when more than its timeout of simulated time
  passes between reloads: it then forces the expiration states, refuses
  writes and ``watchdog_reload`` returns False until ``watchdog_clear``.

Install with :func:`install` (a pytest ``monkeypatch`` puts it in
``sys.modules`` as ``quanser`` and ``quanser.hardware``).
"""

from __future__ import annotations

import enum
import math
import sys
import types

import numpy as np

from rths_runtime import rig as R

__all__ = ["HIL", "HILError", "Clock", "DigitalState", "Plant", "install", "ERRORS"]

#: Codes and messages of the errors the double raises (negative like Quanser's).
ERRORS = {
    -1: "invalid argument",
    -2: "buffer dtype or length does not match the channel count",
    -3: "no task running",
    -4: "the watchdog has expired: outputs are locked until watchdog_clear",
    -5: "injected failure",
    -6: "card is closed",
}


class HILError(Exception):
    """Mirror of ``quanser.hardware.HILError``."""

    def __init__(self, error_code):
        super().__init__(error_code)
        self.error_code = error_code

    def get_error_message(self):
        return ERRORS.get(self.error_code, f"unknown error {self.error_code}")


class Clock(enum.IntEnum):
    SYSTEM_CLOCK_1 = -1
    HARDWARE_CLOCK_0 = 0
    HARDWARE_CLOCK_1 = 1


class DigitalState(enum.IntEnum):
    LOW = 0
    HIGH = 1
    TRISTATE = 2
    NO_CHANGE = 3


class Plant:
    """Deterministic rig physics behind the double (SI units, explicit Euler)."""

    def __init__(self, payload=0.0, cart_mass=R.CART_MASS + R.CART_WEIGHT_MASS, acc_bias=(0.05, -0.03, 0.02, 0.01, -0.04)):
        self.table_mass = R.TABLE_STAGE_MASS + payload
        self.cart_mass = cart_mass
        self.cart_b = R.CART_MOTOR_KT * R.CART_GEARBOX / (R.CART_MOTOR_RM * R.CART_PINION_RADIUS)
        self.cart_c = R.CART_VISCOUS + self.cart_b * R.CART_MOTOR_KT * R.CART_GEARBOX / R.CART_PINION_RADIUS
        self.acc_bias = list(acc_bias)  # m/s^2 on AI0..AI4, removed by the rig at start
        self.x = [0.0, 0.0, 0.0]  # table, cart1, cart2 (carts relative to their floor), m
        self.v = [0.0, 0.0, 0.0]
        self.a = [0.0, 0.0, 0.0]

    def step(self, ao, enabled, dt):
        """Advance by ``dt`` s with analog outputs ``ao`` (V, dict channel -> V)."""
        current = R.TABLE_AMP_GAIN * ao.get(R.AO_TABLE, 0.0) if enabled else 0.0
        self.a[0] = R.TABLE_FORCE_PER_AMP * current / self.table_mass
        for j, ch in ((1, R.AO_CART1), (2, R.AO_CART2)):
            self.a[j] = (self.cart_b * ao.get(ch, 0.0) - self.cart_c * self.v[j]) / self.cart_mass
        for j in range(3):
            self.v[j] += self.a[j] * dt
            self.x[j] += self.v[j] * dt

    def ai(self, ch):
        if ch == R.AI_TABLE_ACC:
            return R.TABLE_ACCEL_SENS * (self.a[0] + self.acc_bias[0])
        if ch in (R.AI_CART1_ACC, R.AI_CART2_ACC):  # the cart's absolute acceleration: its floor's plus its own
            j = 1 if ch == R.AI_CART1_ACC else 2
            return R.CART_ACCEL_SENS * (self.a[0] + self.a[j] + self.acc_bias[ch])
        return R.FLOOR_ACCEL_SENS * (self.a[0] + self.acc_bias[ch])

    def enc(self, ch):
        scale = R.TABLE_M_PER_COUNT if ch == R.ENC_TABLE else R.CART_M_PER_COUNT
        return int(math.floor(self.x[ch] / scale + 0.5))


def _check_channels(ch, n, what):
    if n == 0:
        if ch is not None and len(ch) != 0:
            raise HILError(-2)
        return []
    if not isinstance(ch, np.ndarray) or ch.dtype != np.uint32 or ch.ndim != 1 or len(ch) != n:
        raise HILError(-2)
    return [int(c) for c in ch]


def _check_buffer(buf, n, dtype):
    if n == 0:
        if buf is not None:
            raise HILError(-2)
        return
    if not isinstance(buf, np.ndarray) or buf.dtype != dtype or buf.ndim != 1 or len(buf) != n:
        raise HILError(-2)


class HIL:
    """Fake ``quanser.hardware.HIL`` with Quanser's method signatures."""

    INFINITE = -1
    #: Every instance made, so a test can inspect the one its card opened.
    instances: list = []

    def __init__(self, card_type=None, card_identifier="0"):
        self.card_type = card_type
        self.card_identifier = card_identifier
        self.calls = []  # (name, args) for every call except the per-sample ones
        self.counts = {}  # name -> number of calls
        self.fail = {}  # name -> error code to raise on the next call of that name
        self.plant = Plant()
        self.ao = {}
        self.do = {}
        self.di_state = {0: 0, 1: 0, 2: 0, 3: 0}
        self.enc_offset = {0: 0, 1: 0, 2: 0}
        self.t = 0.0
        self.stall = 0.0
        self.faults = []  # (kind, path, channel, at, end, value), see inject
        self.task = None
        self.wd_timeout = None
        self.wd_last = 0.0
        self.wd_expired = False
        self.wd_ao_state = {}
        self.wd_do_state = {}
        self.open = card_type is not None
        HIL.instances.append(self)

    _PER_SAMPLE = frozenset({"task_read", "write_analog", "watchdog_reload", "write_digital"})

    def _enter(self, name, *args):
        self.counts[name] = self.counts.get(name, 0) + 1
        if name not in self._PER_SAMPLE:
            self.calls.append((name, args))
        code = self.fail.pop(name, None)
        if code is not None:
            raise HILError(code)
        if not self.open and name != "close":
            raise HILError(-6)

    def close(self):
        self._enter("close")
        self.open = False

    def set_encoder_counts(self, channels, num_channels, buffer):
        self._enter("set_encoder_counts", channels.copy(), num_channels, buffer.copy())
        ch = _check_channels(channels, num_channels, "encoder")
        _check_buffer(buffer, num_channels, np.int32)
        for c, n in zip(ch, buffer):
            self.enc_offset[c] = int(n) - self.plant.enc(c)

    def read_digital(self, channels, num_channels, buffer):
        self._enter("read_digital", channels.copy(), num_channels)
        ch = _check_channels(channels, num_channels, "digital")
        _check_buffer(buffer, num_channels, np.int8)
        for i, c in enumerate(ch):
            buffer[i] = self.di_state.get(c, 0)

    def write_analog(self, channels, num_channels, buffer):
        self._enter("write_analog", channels, num_channels, buffer)
        ch = _check_channels(channels, num_channels, "analog")
        _check_buffer(buffer, num_channels, np.float64)
        if self.wd_expired:
            raise HILError(-4)
        for c, v in zip(ch, buffer):
            self.ao[c] = float(v)

    def write_digital(self, channels, num_channels, buffer):
        self._enter("write_digital", channels, num_channels, buffer)
        ch = _check_channels(channels, num_channels, "digital")
        _check_buffer(buffer, num_channels, np.int8)
        if self.wd_expired:
            raise HILError(-4)
        for c, v in zip(ch, buffer):
            self.do[c] = int(v)

    def task_create_reader(self, samples_in_buffer, analog_channels, num_analog_channels,
                           encoder_channels, num_encoder_channels, digital_channels,
                           num_digital_channels, other_channels, num_other_channels):
        self._enter("task_create_reader", samples_in_buffer, num_analog_channels,
                    num_encoder_channels, num_digital_channels, num_other_channels)
        if samples_in_buffer < 1:
            raise HILError(-1)
        self.task = {
            "ai": _check_channels(analog_channels, num_analog_channels, "analog"),
            "enc": _check_channels(encoder_channels, num_encoder_channels, "encoder"),
            "di": _check_channels(digital_channels, num_digital_channels, "digital"),
            "other": _check_channels(other_channels, num_other_channels, "other"),
            "running": False, "buffer": samples_in_buffer,
        }
        return self.task

    def task_start(self, task, clock, frequency, num_samples):
        self._enter("task_start", clock, frequency, num_samples)
        if task is not self.task or not isinstance(clock, Clock) or frequency <= 0:
            raise HILError(-1)
        task["running"] = True
        task["frequency"] = float(frequency)
        task["clock"] = clock
        task["num_samples"] = num_samples

    def task_read(self, task, num_samples, analog_buffer, encoder_buffer, digital_buffer, other_buffer):
        self._enter("task_read", num_samples)
        if task is not self.task or not task["running"]:
            raise HILError(-3)
        if num_samples != 1:
            raise HILError(-1)
        _check_buffer(analog_buffer, len(task["ai"]), np.float64)
        _check_buffer(encoder_buffer, len(task["enc"]), np.int32)
        _check_buffer(digital_buffer, len(task["di"]), np.int8)
        _check_buffer(other_buffer, len(task["other"]), np.float64)
        dt = 1.0 / task["frequency"]
        self.t += dt + self.stall
        if self.wd_timeout is not None and not self.wd_expired and self.t - self.wd_last > self.wd_timeout:
            self.wd_expired = True
            self.ao.update(self.wd_ao_state)
            self.do.update(self.wd_do_state)
        self.stall = 0.0
        self.plant.step(self.ao, self.do.get(R.DO_AMP_ENABLE, 0) == 1, dt)
        for i, c in enumerate(task["ai"]):
            analog_buffer[i] = self._fault("ai", c, self.plant.ai(c))
        for i, c in enumerate(task["enc"]):
            encoder_buffer[i] = self._fault("enc", c, self.plant.enc(c) + self.enc_offset[c])
        for i, c in enumerate(task["di"]):
            digital_buffer[i] = self._fault("di", c, self.di_state.get(c, 0))
        for f in self.faults:
            if f[0] == "stall" and f[3] <= self.t and not f[6]:
                f[6] = True
                self.stall = f[4] - f[3]  # the next tick comes that much late

    def _fault(self, path, channel, value):
        for kind, p, c, at, end, level, _ in self.faults:
            if p == path and c == channel and at <= self.t < end:
                if kind == "bias":
                    value += level
                else:  # dropout to a constant, nonfinite, limit switch, amplifier fault
                    value = level
        return value

    def inject(self, kind, channel=None, at=0.0, duration=math.inf, value=None):
        """Schedule a fault at simulated time ``at`` (s since the clock started), like the twin's."""
        if kind == "bias":
            entry = ["bias", "ai", int(str(channel).lstrip("ai")), at, at + duration, float(value)]
        elif kind == "dropout":
            path = "enc" if str(channel).startswith("enc") else "ai"
            entry = ["dropout", path, int(str(channel).lstrip("aienc")), at, at + duration, value]
        elif kind == "nonfinite":
            entry = ["nonfinite", "ai", int(str(channel).lstrip("ai")), at, at + duration,
                     math.nan if value is None else float(value)]
        elif kind == "limit_switch":
            entry = ["limit_switch", "di", int(str(channel).lstrip("di")), at, at + duration, 1]
        elif kind == "amp_fault":
            entry = ["amp_fault", "di", R.DI_AMP_FAULT, at, at + duration, 1]
        elif kind == "stall":
            entry = ["stall", None, None, at, at + duration, None]
        else:
            raise ValueError(f"the double does not simulate fault kind {kind!r}")
        self.faults.append(entry + [False])

    def task_stop(self, task):
        self._enter("task_stop")
        if task is not self.task:
            raise HILError(-3)
        task["running"] = False

    def task_delete(self, task):
        self._enter("task_delete")
        if task is not self.task:
            raise HILError(-3)
        self.task = None

    def watchdog_set_analog_expiration_state(self, channels, num_channels, buffer):
        self._enter("watchdog_set_analog_expiration_state", channels.copy(), num_channels, buffer.copy())
        ch = _check_channels(channels, num_channels, "analog")
        _check_buffer(buffer, num_channels, np.float64)
        self.wd_ao_state = {c: float(v) for c, v in zip(ch, buffer)}

    def watchdog_set_digital_expiration_state(self, channels, num_channels, buffer):
        self._enter("watchdog_set_digital_expiration_state", channels.copy(), num_channels, buffer.copy())
        ch = _check_channels(channels, num_channels, "digital")
        _check_buffer(buffer, num_channels, np.int32)
        if any(int(s) not in (DigitalState.LOW, DigitalState.HIGH) for s in buffer):
            raise HILError(-1)
        self.wd_do_state = {c: int(v) for c, v in zip(ch, buffer)}

    def watchdog_start(self, timeout):
        self._enter("watchdog_start", timeout)
        if not timeout > 0:
            raise HILError(-1)
        self.wd_timeout = float(timeout)
        self.wd_last = self.t

    def watchdog_reload(self):
        self._enter("watchdog_reload")
        if self.wd_timeout is None:
            raise HILError(-3)
        if self.wd_expired:
            return False
        self.wd_last = self.t
        return True

    def watchdog_clear(self):
        self._enter("watchdog_clear")
        self.wd_expired = False
        self.wd_timeout = None


def install(monkeypatch):
    """Put the double in ``sys.modules`` as ``quanser.hardware``; return the module."""
    HIL.instances = []
    hardware = types.ModuleType("quanser.hardware")
    for name in ("HIL", "HILError", "Clock", "DigitalState"):
        setattr(hardware, name, globals()[name])
    package = types.ModuleType("quanser")
    package.__path__ = []
    package.hardware = hardware
    monkeypatch.setitem(sys.modules, "quanser", package)
    monkeypatch.setitem(sys.modules, "quanser.hardware", hardware)
    return hardware
