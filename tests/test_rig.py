"""The rig layer: servo design, calibration, channel maps, and every interlock by fault injection.

Interlocks run on two cards: the Quanser card over the test double of
``quanser.hardware`` (tests/quanser_double.py) and, when it is present, the
simulated twin (``rths_runtime.twin.card.TwinCard``).  Both take faults through
the same ``inject(kind, channel, at, duration, value)`` call.
"""

from __future__ import annotations

import importlib.util
import math

import control
import numpy as np
import pytest

import quanser_double as qd
from rths_runtime import rig as R
from rths_runtime.card import CardError
from rths_runtime.errors import InterlockTrip
from rths_runtime.log import read_record

FS = 1000.0
SETTLE = 0.05
HAVE_TWIN = importlib.util.find_spec("rths_runtime.twin.card") is not None
BACKENDS = ["double", pytest.param("twin", marks=pytest.mark.skipif(not HAVE_TWIN, reason="twin card not available"))]


class Spy:
    """Wraps a card and keeps every analog/digital write that reached it."""

    def __init__(self, card):
        self._card = card
        self.ao_log = []
        self.do_log = []

    def __getattr__(self, name):
        return getattr(self._card, name)

    def write_analog(self, channels, volts):
        self._card.write_analog(channels, volts)
        self.ao_log.append(list(volts))

    def write_digital(self, channels, states):
        self._card.write_digital(channels, states)
        self.do_log.append(dict(zip(channels, states)))


def make_card(backend, config, monkeypatch, paced=False):
    """A card of the backend plus its fault injector (twin time = double time = s since start_clock)."""
    if backend == "double":
        qd.install(monkeypatch)
        from rths_runtime.card import QuanserCard

        card = QuanserCard()
        hil = qd.HIL.instances[-1]
        hil.plant = qd.Plant(payload=R.PAYLOAD_MASS[config])
        return card, hil.inject
    from rths_runtime.twin.card import TwinCard

    card = TwinCard(config=config, fs=FS, seed=0, paced=paced)
    return card, card.inject


def smooth(t, amp=0.005, period=1.0):
    """A start-at-rest command: amp * sin^2(pi t / period), m."""
    return amp * math.sin(math.pi * t / period) ** 2


# --- servo design against python-control ---------------------------------------


@pytest.mark.parametrize("config", R.CONFIGURATIONS)
def test_table_gains_meet_quanser_spec(config):
    """Rigid mass + designed PD (derivative on the measurement): 2 % overshoot, 0.025 s peak time."""
    kp, kd = R.design_table_gains(R.PAYLOAD_MASS[config])
    mass = R.TABLE_STAGE_MASS + R.PAYLOAD_MASS[config]
    b = R.TABLE_FORCE_PER_AMP / mass
    loop = control.tf([b * kp], [1.0, b * kd, b * kp])
    info = control.step_info(loop, T=np.linspace(0, 0.2, 20001))
    assert info["Overshoot"] == pytest.approx(2.0, abs=0.01)
    assert info["PeakTime"] == pytest.approx(0.025, abs=2e-5)


def test_cart_gains_place_the_poles():
    kp, kd = R.design_cart_gains()
    m, b, c = R.CART_DESIGN_MASS, R.CART_FORCE_PER_VOLT, R.CART_DAMPING
    wn, zeta, _ = control.damp(control.tf([b * kp], [m, c + b * kd, b * kp]), doprint=False)
    assert wn[0] == pytest.approx(2 * math.pi * R.CART_LOOP_HZ, rel=1e-9)
    assert zeta[0] == pytest.approx(R.CART_LOOP_ZETA, rel=1e-9)


def test_cart_constants_from_motor_data():
    # force per volt and back-EMF damping from the AMD-2's motor, gearbox and pinion
    ktg = R.CART_MOTOR_KT * R.CART_GEARBOX
    assert R.CART_FORCE_PER_VOLT == pytest.approx(ktg / (R.CART_MOTOR_RM * R.CART_PINION_RADIUS))
    assert R.CART_DAMPING - R.CART_VISCOUS == pytest.approx(ktg**2 / (R.CART_MOTOR_RM * R.CART_PINION_RADIUS**2))


def test_design_input_errors():
    with pytest.raises(R.RigError, match="overshoot"):
        R.second_order_from_overshoot(0.0, 0.025)
    with pytest.raises(R.RigError, match="payload"):
        R.design_table_gains(-1.0)
    with pytest.raises(R.RigError, match="below the cart's own damping"):
        R.design_cart_gains(zeta=0.05)


# --- construction ------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"config": "roof"}, "config must be one of table, full, top, bottom, got 'roof'"),
        ({"fs": -1.0}, "fs must be"),
        ({"limits": {"table_strok": 0.05}}, r"limits: unknown key\(s\) \['table_strok'\]"),
        ({"limits": {"table_stroke": 0.2}}, "exceeds the mechanical stroke"),
        ({"limits": {"cart_voltage": -1.0}}, "cart_voltage must be a positive"),
        ({"gains": {"table_kp": math.nan}}, "table_kp must be"),
        ({"gains": [1, 2]}, "gains must be None, a Gains or a dict"),
        ({"settle": -0.1}, "settle must be"),
        ({"clock": 3.0}, "clock must be a callable"),
    ],
)
def test_bad_parameters_name_themselves(kwargs, match):
    args = {"card": None, "config": "full"}
    args.update(kwargs)
    with pytest.raises(R.RigError, match=match):
        R.Rig(**args)


@pytest.mark.parametrize(
    "config, ai, enc, ao",
    [
        ("table", [0], [0], [0]),
        ("full", [0, 1, 2], [0, 1, 2], [0]),
        ("top", [0, 2], [0, 2], [0]),
        ("bottom", [0, 1, 3], [0, 1], [0, 1]),  # AI3: the free cart's accelerometer
    ],
)
def test_channel_map(config, ai, enc, ao):
    rig = R.Rig(None, config)
    assert (rig.ai_channels, rig.enc_channels, rig.ao_channels) == (ai, enc, ao)
    assert rig.di_channels == [0, 1, 2, 3]
    names, units = rig.record_layout()
    assert len(names) == len(units) == len(set(names))
    for required in ("table_cmd", "table_pos", "table_acc", "ai0", "enc0", "di3", "ao0", "do1"):
        assert required in names
    assert [f"floor{f}_acc" in names for f in (1, 2)] == [1 in rig.floors, 2 in rig.floors]


# --- calibration and tracking on the double (its plant is the ground truth) --------


def test_calibration_bias_and_zeroing(monkeypatch):
    card, _ = make_card("double", "bottom", monkeypatch)
    hil = qd.HIL.instances[-1]
    hil.plant.x[0] = 0.0123  # table off-centre before start: zeroing makes that 0
    hil.plant.x[1] = -0.02
    rig = R.Rig(card, "bottom", settle=SETTLE)
    rig.start()
    try:
        bias = hil.plant.acc_bias
        assert rig._bias == pytest.approx([bias[0], bias[1], bias[3]], abs=1e-12)  # AI0, AI1, AI3 (cart 1)
        truth = []
        for k in range(400):
            s = rig.read()
            assert s.k == k and s.t == pytest.approx(k / FS)
            truth.append((s.table_pos, hil.plant.x[0] - 0.0123, s.table_acc, hil.plant.a[0],
                          s.floor1_acc, s.cart1_pos, hil.plant.x[1] + 0.02, s.cart1_acc,
                          hil.plant.a[0] + hil.plant.a[1]))
            rig.write(smooth(s.t, 0.004, 0.4), cart1_ref=smooth(s.t, 0.01, 0.4))
    finally:
        rig.shutdown()
    arr = np.array(truth)
    assert np.max(np.abs(arr[:, 0] - arr[:, 1])) <= R.TABLE_M_PER_COUNT
    # sign and scale: the -1 g/V table sensor reads +acc as -V, the rig undoes it
    np.testing.assert_allclose(arr[:, 2], arr[:, 3], atol=1e-12)
    np.testing.assert_allclose(arr[:, 4], arr[:, 3], atol=1e-12)
    assert np.max(np.abs(arr[:, 5] - arr[:, 6])) <= R.CART_M_PER_COUNT
    # the cart's accelerometer (AI3): the cart's absolute acceleration, floor's plus its own, bias removed
    np.testing.assert_allclose(arr[:, 7], arr[:, 8], atol=1e-12)
    assert np.max(np.abs(arr[:, 8] - arr[:, 3])) > 0.1  # the cart did accelerate relative to its floor
    assert np.max(np.abs(arr[:, 3])) > 0.5  # the table did accelerate


def test_servos_track_on_the_double(monkeypatch):
    card, _ = make_card("double", "bottom", monkeypatch)
    rig = R.Rig(card, "bottom", settle=SETTLE)
    err_t, err_c = 0.0, 0.0
    with rig:
        for _ in range(1500):
            s = rig.read()
            ref = smooth(s.t, 0.01, 1.0)
            cref = smooth(s.t, 0.02, 1.0)
            err_t = max(err_t, abs(ref - s.table_pos))
            err_c = max(err_c, abs(cref - s.cart1_pos))
            rig.write(ref, cart1_ref=cref)
    # a 10 mm, 1 Hz move: the PD with velocity feed-forward keeps within 2 % (0.2 mm)
    assert err_t < 2e-4
    assert err_c < 2e-3  # the slower cart loop: within 10 % of its 20 mm move
    assert rig.tripped is None


def test_shutdown_is_safe_and_idempotent(monkeypatch):
    card, _ = make_card("double", "bottom", monkeypatch)
    hil = qd.HIL.instances[-1]
    rig = R.Rig(card, "bottom", settle=SETTLE)
    rig.start()
    assert hil.do[R.DO_AMP_ENABLE] == 1 and hil.wd_timeout == R.WATCHDOG_TIMEOUT
    assert hil.wd_ao_state == {0: 0.0, 1: 0.0} and hil.wd_do_state == {1: 0}
    for _ in range(30):
        s = rig.read()
        rig.write(smooth(s.t), 0.002 * s.t, 0.0, 0.1)
    rig.shutdown()
    rig.shutdown()
    assert hil.ao == {0: 0.0, 1: 0.0} and hil.do[R.DO_AMP_ENABLE] == 0
    assert hil.task is None and hil.wd_timeout is None
    assert hil.counts["task_stop"] == 1


# --- interlocks by fault injection ----------------------------------------------------

AT = SETTLE + 0.1  # card time of the fault (s since its clock started)


def _refs(kind):
    """Per-sample references (table, cart1, cart1_ff) for a case, as a function of t."""
    if kind == "ref_velocity":
        return lambda t: (0.001 if t >= 0.1 else 0.0, 0.0, 0.0)
    if kind == "ref_acceleration":
        return lambda t: (max(0.0, t - 0.1) * 0.05, 0.0, 0.0)
    if kind == "nonfinite_ref":
        return lambda t: (math.nan if t >= 0.1 else smooth(t), 0.0, 0.0)
    if kind == "table_stroke_ref":  # checked before the set-point rate limits
        return lambda t: (0.08 if t >= 0.1 else 0.0, 0.0, 0.0)
    if kind == "cart_stroke_ref":
        return lambda t: (0.0, 0.085 if t >= 0.1 else 0.0, 0.0)
    if kind == "cart_voltage":
        return lambda t: (0.0, smooth(t, 0.01, 0.5), 0.0)
    return lambda t: (smooth(t), 0.0, 0.0)


# name: (inject arguments or None, rig kwargs, expected trip kind, expected channel)
CASES = {
    "table_stroke": (("dropout", "enc0", AT, math.inf, round(0.075 / R.TABLE_M_PER_COUNT)), {},
                     "table_stroke", "table_pos"),
    "table_stroke_ref": (None, {}, "table_stroke", "table_cmd"),
    "cart_stroke_ref": (None, {}, "cart_stroke", "cart1_cmd"),
    "cart_stroke": (("dropout", "enc1", AT, math.inf, round(0.085 / R.CART_M_PER_COUNT)), {},
                    "cart_stroke", "cart1_pos"),
    "table_acc": (("bias", "ai0", AT, math.inf, 4.0), {}, "table_acc", "table_acc"),
    "floor_acc": (("bias", "ai2", AT, math.inf, 5.0), {}, "floor_acc", "floor2_acc"),
    "cart_acc": (("bias", "ai3", AT, math.inf, 5.0), {}, "cart_acc", "cart1_acc"),  # the free cart's sensor
    "cart_nonfinite_sensor": (("nonfinite", "ai3", AT, math.inf, None), {}, "nonfinite", "ai3"),
    "table_current": (None, {"limits": {"table_current": 0.03}}, "table_current", "table_current"),
    "cart_voltage": (None, {"limits": {"cart_voltage": 0.5}}, "cart_voltage", "ao1"),
    "ref_velocity": (None, {}, "ref_velocity", "table_cmd"),
    "ref_acceleration": (None, {}, "ref_acceleration", "table_cmd"),
    "limit_switch_1": (("limit_switch", 1, AT, math.inf, None), {}, "limit_switch", "di1"),
    "limit_switch_2": (("limit_switch", 2, AT, math.inf, None), {}, "limit_switch", "di2"),
    "amp_fault": (("amp_fault", None, AT, math.inf, None), {}, "amp_fault", "di3"),
    "nonfinite_sensor": (("nonfinite", "ai1", AT, math.inf, None), {}, "nonfinite", "ai1"),
    "nonfinite_ref": (None, {}, "nonfinite", "table_cmd"),
    "watchdog_stall": (("stall", None, AT, 0.02, None), {}, "watchdog", "watchdog"),
    "overrun": (None, {"clock": "slow"}, "overrun", "loop_time"),
}


class SlowClock:
    """perf_counter-like clock that, after ``after`` samples, makes each read-to-write take 3 ms."""

    def __init__(self, after):
        self.after = after
        self.calls = 0
        self.now = 0.0

    def __call__(self):
        self.calls += 1
        slow = self.calls > 2 * self.after
        self.now += 0.003 if (slow and self.calls % 2 == 0) else 1e-5
        return self.now


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_interlock_trips_safely(backend, case, monkeypatch, tmp_path):
    inject, kwargs, kind, channel = CASES[case]
    kwargs = dict(kwargs)
    if kwargs.get("clock") == "slow":
        kwargs["clock"] = SlowClock(after=100)
    config = "bottom" if case.startswith("cart_") and case != "cart_stroke" else "full"
    # An overrun needs a deadline: the twin paced to the wall clock has one.
    card, injector = make_card(backend, config, monkeypatch, paced=(case == "overrun"))
    spy = Spy(card)
    path = tmp_path / f"{case}.rec"
    rig = R.Rig(spy, config, fs=FS, settle=SETTLE, recorder=path, **kwargs)
    refs = _refs(case)
    if inject is not None:
        fault_kind, ch, at, duration, value = inject
        injector(fault_kind, channel=ch, at=at, duration=duration, value=value)
    try:
        rig.start()
        with pytest.raises(InterlockTrip) as info:
            for _ in range(int(0.6 * FS)):
                s = rig.read()
                table, cart1, ff = refs(s.t)
                rig.write(table, cart1_ref=cart1, cart1_ff=ff)
        after_trip_ao = len(spy.ao_log)
    finally:
        rig.shutdown()
        card.close()
    exc = info.value
    assert "\n" not in str(exc) and str(exc).startswith("interlock tripped at t = ")
    assert exc.reason.startswith(kind + ":"), exc.reason
    assert exc.record == str(path)
    trip = rig.tripped
    assert (trip["trip"], trip["channel"]) == (kind, channel)
    if case == "overrun":  # every sample from t = 0.1 s overruns; the (max+1)-th trips
        assert trip["t"] == pytest.approx(0.1 + rig.limits.max_overruns / FS)
        assert rig.overruns == rig.limits.max_overruns + 1
    elif case not in ("table_current", "cart_voltage"):  # those trip whenever the command grows
        assert 0.1 - 1.5 / FS <= trip["t"] <= 0.1 + 1.5 / FS  # at the fault, not before, not late
    # outputs zero and amplifier disabled: the last writes that reached the card
    assert spy.ao_log[-1] == [0.0] * len(rig.ao_channels)
    assert spy.do_log[-1] == {R.DO_AMP_ENABLE: 0}
    assert after_trip_ao == len(spy.ao_log) - 1  # shutdown wrote zeros once more
    rec = read_record(path)
    assert rec.closed and rec.summary["tripped"] and rec.summary["trip"]["trip"] == kind
    events = [e for e in rec.events if e["kind"] == "interlock"]
    assert len(events) == 1 and events[0]["message"] == exc.reason and events[0]["channel"] == channel
    t = rec.channels["t"]
    assert list(t) == [k / FS for k in range(rec.samples)]  # every sample once, no gap
    ramp = [k for k in range(rec.samples) if t[k] > trip["t"] + 0.5 / FS]
    if kind == "watchdog":
        assert not ramp  # the hardware already forced 0 V: no ramp, outputs zeroed at once
    else:
        n = round(R.TRIP_RAMP_TIME * FS)
        assert len(ramp) == n
        # the documented ramp law: hold the trip position with PD authority fading
        # linearly to 0, saturated at the amplifier peak
        g = rig.gains
        ch = rec.channels
        for j, k in enumerate(ramp):
            scale = 1.0 - (j + 1) / n
            pd = g.table_kp * (ch["table_cmd"][k] - ch["table_pos"][k]) - g.table_kd * ch["table_vel"][k]
            peak = rig.limits.table_current
            want = max(-peak, min(peak, scale * pd))
            assert ch["table_current"][k] == pytest.approx(want, rel=1e-12, abs=1e-12)
            assert ch["ao0"][k] == pytest.approx(want / R.TABLE_AMP_GAIN, rel=1e-12, abs=1e-12)
            assert ch["table_cmd"][k] == ch["table_cmd"][ramp[0]]  # reference held
        assert all(ch[f"ao{c}"][ramp[-1]] == 0.0 for c in rig.ao_channels)
    assert rec.channels["do1"][0] == 1.0


def test_no_running_on_after_a_trip(monkeypatch):
    card, _ = make_card("double", "table", monkeypatch)
    rig = R.Rig(card, "table", settle=SETTLE)
    rig.start()
    rig.read()
    with pytest.raises(InterlockTrip):
        rig.write(0.01)  # a 10 mm step: 10 m/s reference velocity
    with pytest.raises(R.RigError, match="tripped or is shut down"):
        rig.read()
    rig.shutdown()


def test_locked_cart_reference_trips(monkeypatch):
    card, _ = make_card("double", "top", monkeypatch)
    rig = R.Rig(card, "top", settle=SETTLE)
    with pytest.raises(InterlockTrip, match="cart 2 is not free in configuration 'top'"):
        with rig:
            s = rig.read()
            rig.write(0.0, cart2_ref=0.001)


def test_fault_during_settle_trips_before_enabling(monkeypatch):
    card, inject = make_card("double", "full", monkeypatch)
    hil = qd.HIL.instances[-1]
    inject("amp_fault", at=0.01)
    rig = R.Rig(card, "full", settle=SETTLE)
    with pytest.raises(InterlockTrip, match="amp_fault: amplifier fault di3 is active"):
        rig.start()
    rig.shutdown()
    assert hil.do[R.DO_AMP_ENABLE] == 0 and hil.counts.get("watchdog_start", 0) == 0


# --- property: the set-point checks trip exactly where numpy's differences say ----------

from hypothesis import example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=25, deadline=None)
@given(amp=st.floats(1e-4, 0.02), hz=st.floats(0.2, 25.0))
@example(amp=0.005, hz=1.0)  # well inside: no trip
@example(amp=0.02, hz=20.0)  # velocity 1.26 m/s at the peak slope
@example(amp=0.01, hz=16.0)  # acceleration 2 A (pi f)^2 = 50 m/s^2 at once, velocity 0.5 m/s
def test_setpoint_limits_trip_where_differences_exceed(amp, hz):
    n = 300
    cmd = np.array([amp * math.sin(math.pi * hz * k / FS) ** 2 for k in range(n)])
    vel = np.diff(cmd, prepend=0.0) * FS
    acc = np.diff(vel, prepend=0.0) * FS
    over_v = np.abs(vel) > R.TABLE_VEL_LIMIT
    over_a = np.abs(acc) > R.TABLE_ACC_LIMIT
    first = np.flatnonzero(over_v | over_a)
    with pytest.MonkeyPatch.context() as mp:  # fresh per example (a fixture would be shared)
        card, _ = make_card("double", "table", mp)
        # measured-acceleration trips are another test's business: only the set-point checks here
        rig = R.Rig(card, "table", settle=0.002, limits={"table_acc": 1e4})
        try:
            rig.start()
            tripped_at = None
            try:
                for k in range(n):
                    rig.read()
                    rig.write(float(cmd[k]))
            except InterlockTrip:
                tripped_at = k
        finally:
            rig.shutdown()
    if first.size == 0:
        assert tripped_at is None
    else:
        k = int(first[0])
        assert tripped_at == k
        assert rig.tripped["trip"] == ("ref_velocity" if over_v[k] else "ref_acceleration")


@pytest.mark.parametrize("backend", BACKENDS)
def test_real_overruns_trip(backend, monkeypatch):
    """An outer loop that really computes for 1.5 ms per 1 ms sample trips on the wall clock."""
    import time

    card, _ = make_card(backend, "table", monkeypatch, paced=True)
    rig = R.Rig(card, "table", settle=SETTLE, limits={"max_overruns": 5})
    with pytest.raises(InterlockTrip, match=r"overrun: 6 deadline overruns \(more than 5\)"):
        with rig:
            for k in range(200):
                s = rig.read()
                if k >= 50:
                    end = time.perf_counter() + 0.0015
                    while time.perf_counter() < end:  # busy: a sleep could oversleep arbitrarily
                        pass
                rig.write(smooth(s.t))
    card.close()
    assert rig.overruns == 6 and rig.max_compute > 1.5e-3
    # at the latest on the 6th slow sample (k = 55); earlier only if the OS stalled a fast one
    assert rig.tripped["t"] <= 55 / FS


def test_card_dying_during_the_ramp_is_reported(monkeypatch, tmp_path):
    card, inject = make_card("double", "table", monkeypatch)
    hil = qd.HIL.instances[-1]
    rig = R.Rig(card, "table", settle=SETTLE, recorder=tmp_path / "dying.rec")
    inject("limit_switch", 1, at=SETTLE + 0.01)
    rig.start()
    real_write = hil.write_analog

    def write_or_die(*args):
        if rig.tripped is not None:  # from the trip on, the card refuses every write
            raise qd.HILError(-5)
        real_write(*args)

    monkeypatch.setattr(hil, "write_analog", write_or_die)
    with pytest.raises(InterlockTrip, match=r"limit_switch: .*outputs could not be zeroed: .*HIL error -5"):
        for _ in range(100):
            s = rig.read()
            rig.write(smooth(s.t))
    with pytest.raises(CardError):
        rig.shutdown()  # still refused: shutdown says so, after stopping the clock
    assert hil.task is None and hil.wd_timeout is None
    kinds = [e["kind"] for e in read_record(tmp_path / "dying.rec").events]
    assert kinds == ["start", "interlock", "card_error", "card_error"]


def test_unpaced_twin_counts_overruns_without_tripping():
    """Unpaced, the twin has no deadline: slow samples are counted, the run goes on."""
    from rths_runtime.twin.card import TwinCard

    card = TwinCard(config="table", fs=FS, seed=0, paced=False)
    rig = R.Rig(card, "table", settle=SETTLE, limits={"max_overruns": 2}, clock=SlowClock(after=20))
    with rig:
        for _ in range(100):
            s = rig.read()
            rig.write(smooth(s.t))
    card.close()
    assert rig.overruns > 2 and rig.tripped is None


def test_drive_law_inverts_and_keeps_the_feed_forward_numbers():
    alpha, beta, fc, vs = R.CART_FORCE_PER_VOLT, R.CART_DAMPING, 0.3, 1e-3
    for force, v in ((0.8, 0.05), (-1.2, -0.2), (0.0, 0.0), (0.3, 2e-4)):
        volts = R.drive_voltage(force, v, alpha, beta, fc, vs)
        # the expression the runtime's feed-forward evaluated before the law had one home, bit for bit
        assert volts == (force + beta * v + fc * math.tanh(v / vs)) / alpha
        assert R.drive_force(volts, v, alpha, beta, fc, vs) == pytest.approx(force, abs=1e-12)
    # positive volts push the cart towards positive positions; motion against it is braked
    assert R.drive_force(1.0, 0.0, alpha, beta) == alpha
    assert R.drive_force(0.0, 0.1, alpha, beta, fc) == pytest.approx(-0.1 * beta - fc)
    assert R.drive_voltage(0.0, -0.1, alpha, beta, fc, v_smooth=0.0) == pytest.approx((-0.1 * beta - fc) / alpha)
    # element-wise on arrays (the design side's identification)
    v = np.array([-0.1, 0.0, 0.1])
    np.testing.assert_allclose(R.drive_force(np.ones(3), v, alpha, beta, fc, bias=0.2),
                               alpha - beta * v - fc * np.sign(v) + 0.2)
    np.testing.assert_allclose(R.drive_voltage(np.ones(3), v, alpha, beta, fc),
                               (1.0 + beta * v + fc * np.tanh(v / R.V_SMOOTH)) / alpha)
