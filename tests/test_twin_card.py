"""Twin card: card semantics, conversions, latency, momentum, faults, watchdog."""

import dataclasses
import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rths_runtime import rig
from rths_runtime.card import CardError
from rths_runtime.twin import TwinCard, TwinError, TwinParams
from rths_runtime.twin.card import WATCHDOG_EXPIRED_CODE

LSB = 20.0 / 65536


def _open(config="full", fs=1000.0, ai=(0, 1, 2), enc=(0, 1, 2), di=(0, 1, 2, 3), **kw):
    card = TwinCard(config, fs=fs, **kw)
    card.write_digital([rig.DO_AMP_ENABLE], [1])
    card.start_clock(fs, list(ai), list(enc), list(di))
    return card


def _lockin(x, f, fs):
    """Complex amplitude of the f-Hz component of x (integer number of periods)."""
    t = np.arange(len(x)) / fs
    return 2.0 * np.mean(x * np.exp(-2j * np.pi * f * t))


def test_dac_range_and_bad_writes_raise():
    card = _open()
    for bad in (10.0001, -10.5, math.nan, math.inf):
        with pytest.raises(CardError, match="AO0"):
            card.write_analog([0], [bad])
    with pytest.raises(CardError, match="channel"):
        card.write_analog([8], [0.0])
    with pytest.raises(CardError, match="DO1"):
        card.write_digital([1], [2])
    card.write_analog([0], [10.0])  # the rail itself is inside the range


@settings(max_examples=60, deadline=None)
@given(volts=st.one_of(st.floats(-10.0, 10.0), st.sampled_from([-10.0, 10.0, 0.5 * LSB, -0.5 * LSB])))
def test_dac_quantization_property(volts):
    card = _open("table")
    card.write_analog([0], [volts])
    card.read_sample()
    out = card.truth()["table_current"] / rig.TABLE_AMP_GAIN
    code = out / LSB
    assert abs(code - round(code)) < 1e-6 and -32768 <= round(code) <= 32767  # a 16-bit code
    # nearest code, except +10 V itself, which takes the top code (one LSB below)
    assert abs(out - volts) <= (LSB if volts > 10.0 - 0.5 * LSB else 0.5 * LSB) + 1e-12


def test_dac_is_16_bit_quantized():
    card = _open("table")
    volts = 0.123456789
    card.write_analog([0], [volts])
    card.read_sample()
    code_v = round(volts / LSB) * LSB
    assert card.truth()["table_current"] == pytest.approx(rig.TABLE_AMP_GAIN * code_v, rel=1e-12)
    assert card.truth()["table_current"] != pytest.approx(rig.TABLE_AMP_GAIN * volts, rel=1e-7)


def test_adc_and_encoder_quantization():
    card = _open("table", ai=(0, 1, 2, 5))
    card.set_encoder_counts([0], [0])
    for k in range(300):
        ai, enc, _ = card.read_sample()
        card.write_analog([0], [0.5 if k < 100 else -0.5])
        for v in ai:
            assert abs(v / LSB - round(v / LSB)) < 1e-9
        assert all(isinstance(n, int) for n in enc)
        assert enc[0] == round(card.truth()["table_pos"] / rig.TABLE_M_PER_COUNT)
    assert ai[3] == 0.0  # an unconnected input reads 0 V
    assert enc[1] == enc[2] == 0  # carts absent: their encoders read 0
    assert abs(enc[0]) > 100
    before = round(card.truth()["table_pos"] / rig.TABLE_M_PER_COUNT)
    card.set_encoder_counts([0], [12])
    after = card.read_sample()[1][0]
    assert after == 12 + round(card.truth()["table_pos"] / rig.TABLE_M_PER_COUNT) - before


def test_accelerometers_read_sensitivity_noise_and_bias():
    card = _open("table")
    p = card.params
    readings = np.array([list(card.read_sample()[0]) for _ in range(4000)])
    # table at rest: each channel is bias + white noise
    n = len(readings)
    np.testing.assert_allclose(readings.mean(axis=0), p.accel_bias, atol=5 * max(p.accel_noise) / n**0.5 + LSB)
    np.testing.assert_allclose(readings.std(axis=0), p.accel_noise, rtol=0.1)


def test_determinism_for_a_seed():
    def run(seed):
        card = _open("bottom", seed=seed, variation=0.05)
        out = []
        for k in range(400):
            ai, enc, di = card.read_sample()
            out.append((tuple(ai), tuple(enc), tuple(di)))
            card.write_analog([0, 1], [0.3 * math.sin(0.05 * k), 2.0 * math.sin(0.02 * k)])
        return out

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_one_sample_output_latency():
    card = _open("table")
    for _ in range(5):
        card.read_sample()
    card.write_analog([0], [1.0])  # written after the read of sample k = 4
    card.read_sample()  # tick 5: latched now, has not acted yet
    truth = card.truth()
    assert truth["table_current"] == pytest.approx(rig.TABLE_AMP_GAIN * round(1.0 / LSB) * LSB)
    assert truth["table_pos"] == 0.0 and truth["table_vel"] == 0.0
    card.read_sample()  # tick 6: acted over one period
    truth = card.truth()
    p = card.params
    force = p.screw_efficiency * p.force_per_amp * truth["table_current"] - p.table_coulomb
    assert truth["table_vel"] == pytest.approx(force / p.table_moving_mass * 1e-3, rel=0.05)


def test_outputs_need_the_amplifier_enable():
    card = TwinCard("table")
    card.start_clock(1000.0, [0], [0], [3])
    card.write_analog([0], [2.0])
    for _ in range(50):
        card.read_sample()
    assert card.truth()["table_pos"] == 0.0 and card.truth()["table_current"] == 0.0
    card.write_digital([1], [1])
    for _ in range(50):
        card.read_sample()
    assert card.truth()["table_pos"] > 1e-4


def test_cart_reaction_conserves_momentum():
    # no external horizontal force: frictionless stage, table motor off
    params = dataclasses.replace(TwinParams(), table_viscous=0.0, table_coulomb=0.0)
    card = _open("bottom", params=params)
    p = card.params
    masses = {"table": p.table_moving_mass + p.base_mass, "floor1": p.plate_mass + p.added_mass,
              "cart": p.cart_mass}
    cart_momentum = []
    for k in range(1500):
        card.read_sample()
        card.write_analog([1], [4.0 * math.sin(2 * math.pi * 2.0 * k / 1000.0)])
        t = card.truth()
        total = (masses["table"] * t["table_vel"] + masses["floor1"] * t["floor1_vel"]
                 + masses["cart"] * (t["floor1_vel"] + t["cart1_vel"]))
        cart_momentum.append(abs(masses["cart"] * (t["floor1_vel"] + t["cart1_vel"])))
        assert abs(total) < 1e-12 + 1e-7 * max(cart_momentum)
        # centre of mass stays where it was
        com = (masses["table"] * t["table_pos"] + masses["floor1"] * t["floor1_pos"]
               + masses["cart"] * (t["floor1_pos"] + t["cart1_pos"]))
        assert abs(com) < 1e-9
        # motor force: Kg Kt / (Rm r) (V - Kg Km v / r)
        expected = p.cart_force_per_volt * (t["cart1_voltage"] - p.cart_emf_per_speed * t["cart1_vel"])
        assert t["cart1_force"] == pytest.approx(expected, rel=1e-12, abs=1e-12)
    assert max(cart_momentum) > 0.02  # the cart really moved: ~0.1 m/s
    assert abs(card.truth()["cart1_pos"]) > 1e-3


def test_cart_stroke_end_stops_hold():
    card = _open("bottom")
    for _ in range(3000):
        card.read_sample()
        card.write_analog([1], [6.0])
    pos = card.truth()["cart1_pos"]
    assert 0.5 * rig.CART_TRAVEL < pos < 0.5 * rig.CART_TRAVEL + 2e-3
    assert card.read_sample()[1][1] == round(pos / rig.CART_M_PER_COUNT)


def test_bias_dropout_nonfinite_faults():
    ref, card = _open("top", seed=2), _open("top", seed=2)
    card.inject("bias", "ai2", at=0.01, duration=0.01, value=0.25)
    card.inject("dropout", "ai0", at=0.03, duration=0.01)
    card.inject("dropout", "enc0", at=0.03, duration=0.01, value=77)
    card.inject("nonfinite", 1, at=0.05, duration=0.005, value="inf")
    card.inject("nonfinite", "ai2", at=0.05, duration=0.005)
    held = None
    for k in range(70):
        a, b = ref.read_sample(), card.read_sample()
        t = card.t
        (ai_r, enc_r, _), (ai, enc, _) = a, b
        for c in (ref, card):
            c.write_analog([0], [0.5 * math.sin(0.3 * k)])
        if 0.01 <= t < 0.02:
            assert ai[2] - ai_r[2] == pytest.approx(0.25, abs=LSB)
        elif 0.03 <= t < 0.04:
            held = ai[0] if held is None else held
            assert enc[0] == 77 and ai[0] == held
        elif 0.05 <= t < 0.055:
            assert ai[1] == math.inf and math.isnan(ai[2])
        else:
            assert list(ai) == list(ai_r) and list(enc) == list(enc_r)
    # dropout with no value holds the last reading before the window
    card = _open("top")
    card.inject("dropout", "ai0", at=0.01, duration=0.02)
    seen = []
    for k in range(40):
        ai = card.read_sample()[0]
        card.write_analog([0], [0.5 * math.sin(0.3 * k)])
        seen.append((card.t, ai[0]))
    before = [v for t, v in seen if t < 0.01][-1]
    during = {v for t, v in seen if 0.01 <= t < 0.03}
    assert during == {before}
    assert len({v for t, v in seen if t >= 0.03}) > 3


def test_limit_switch_and_amp_fault_faults():
    card = _open("table")
    card.inject("limit_switch", 2, at=0.005, duration=0.005)
    card.inject("amp_fault", at=0.02, duration=0.01)
    for _ in range(40):
        _, _, di = card.read_sample()
        card.write_analog([0], [1.0])
        t = card.t
        assert di[rig.DI_LIMIT_RIGHT] == (1 if 0.005 <= t < 0.01 else 0)
        assert di[rig.DI_LIMIT_LEFT] == 0
        assert di[rig.DI_AMP_FAULT] == (1 if 0.02 <= t < 0.03 else 0)
        truth = card.truth()
        if 0.02 <= t < 0.03:
            assert truth["table_current"] == 0.0 and not truth["amp_enabled"]
        elif t > 0.002:
            assert truth["table_current"] > 1.0


def test_real_limit_switch_and_held_current_fault():
    hold = 0.05
    card = _open("table", params=dataclasses.replace(TwinParams(), amp_fault_hold=hold))
    for _ in range(1500):
        _, _, di = card.read_sample()
        assert not di[rig.DI_AMP_FAULT]
        card.write_analog([0], [9.9])  # 14.85 A: below the 15 A limit, held for 1.5 s
    assert card.truth()["table_pos"] > rig.TABLE_STROKE - 2e-3 and di[rig.DI_LIMIT_RIGHT] == 1
    # resting on the end stop: penetration ~ force / stop stiffness (~1 mm)
    assert card.truth()["table_pos"] < rig.TABLE_STROKE + 2e-3
    assert di[rig.DI_LIMIT_LEFT] == 0 and di[rig.DI_HOME] == 0
    # in current limit (10 V = 15 A) for longer than the hold time: latched fault
    n = 0
    card.write_analog([0], [-10.0])
    while not card.read_sample()[2][rig.DI_AMP_FAULT]:
        card.write_analog([0], [-10.0])
        n += 1
    assert n == pytest.approx(hold * card.fs, abs=2)
    assert card.truth()["table_current"] == 0.0
    card.write_digital([1], [0])
    card.read_sample()
    card.write_digital([1], [1])
    card.write_analog([0], [0.0])
    assert card.read_sample()[2][rig.DI_AMP_FAULT] == 0  # cycling the enable clears it


def test_watchdog_expiry_forces_outputs():
    card = _open("table")
    card.watchdog_set_expiration_state([0], [0.0], [1], [0])
    card.watchdog_start(0.005)
    for _ in range(10):
        card.read_sample()
        assert card.watchdog_reload()
        card.write_analog([0], [1.0])
    assert card.truth()["table_current"] > 1.0
    for _ in range(6):  # loop stops reloading
        card.read_sample()
    assert card.watchdog_expired
    truth = card.truth()
    assert truth["table_current"] == 0.0 and not truth["amp_enabled"]
    assert card.watchdog_reload() is False
    with pytest.raises(CardError) as err:
        card.write_analog([0], [1.0])
    assert err.value.error_code == WATCHDOG_EXPIRED_CODE
    card.watchdog_clear()
    card.write_digital([1], [1])
    card.write_analog([0], [1.0])
    card.read_sample()
    assert card.truth()["table_current"] > 1.0


def test_stall_expires_the_watchdog():
    card = _open("table")
    card.watchdog_start(0.005)
    card.inject("stall", at=0.1, duration=0.02)
    times = []
    for _ in range(150):
        card.read_sample()
        times.append(card.t)
        if card.watchdog_reload():
            card.write_analog([0], [0.5])
        else:
            break
    gaps = np.diff(times)
    assert gaps.max() == pytest.approx(0.021, abs=1e-9)
    assert times[-1] == pytest.approx(0.12, abs=1.5e-3)
    assert card.missed_samples == 20
    assert card.watchdog_expired and card.truth()["table_current"] == 0.0


def _sine_run(card, channel_index, f, n, amp=0.4):
    fs = card.fs
    out = []
    for k in range(n):
        ai, _, _ = card.read_sample()
        out.append(ai[channel_index])
        card.write_analog([0], [amp * math.sin(2 * math.pi * f * k / fs)])
    return np.array(out)


@pytest.mark.parametrize("delay", [0.37e-3, 1.37e-3, 4.1e-3])
@pytest.mark.parametrize("path", ["ai0", "ao0"])
def test_fractional_delay_shifts_phase(path, delay):
    f, fs = 20.0, 1000.0
    ref = _sine_run(_open("table", ai=(0,)), 0, f, 2000)
    card = _open("table", ai=(0,))
    card.inject("delay", path, value=delay)
    got = _sine_run(card, 0, f, 2000)
    tail = slice(1000, 2000)  # 20 whole periods after the start transient
    lag = np.angle(_lockin(ref[tail], f, fs) / _lockin(got[tail], f, fs))
    # not rounded to samples (1 ms) nor to substeps (0.25 ms): within 1 us
    assert lag / (2 * np.pi * f) == pytest.approx(delay, abs=1e-6)
    assert abs(_lockin(got[tail], f, fs)) == pytest.approx(abs(_lockin(ref[tail], f, fs)), rel=0.01)


def _enc_run(delay):
    card = _open("table", enc=(0,))
    if delay:
        card.inject("delay", "enc0", at=0.05, value=delay)
    counts = []
    for k in range(200):
        counts.append(card.read_sample()[1][0])
        card.write_analog([0], [0.1 * math.sin(2 * math.pi * 5 * k / 1000.0)])
    return counts


def test_encoder_delay_reads_the_past_position():
    ref, whole, half = _enc_run(0.0), _enc_run(2e-3), _enc_run(2.5e-3)
    assert whole[:50] == ref[:50]
    assert all(whole[k] == ref[k - 2] for k in range(52, 200))  # the physics is unchanged
    for k in range(53, 200):
        lo, hi = sorted((ref[k - 2], ref[k - 3]))
        assert lo - 1 <= half[k] <= hi + 1
    assert sum(half[k] not in (ref[k - 2], ref[k - 3]) for k in range(53, 200)) > 100


@pytest.mark.parametrize("config, floors, carts", [
    ("table", (), ()), ("full", (1, 2), ()), ("top", (2,), ()), ("bottom", (1,), (1,))])
def test_channel_map_per_configuration(config, floors, carts):
    card = _open(config, seed=5)
    ai_log, acc_log = [], []
    for k in range(1000):
        ai, enc, _ = card.read_sample()
        truth = card.truth()
        ai_log.append(list(ai))
        acc_log.append([truth["floor1_acc"], truth["floor2_acc"]])
        cart = 2.0 * math.sin(2 * math.pi * 2 * k / 1000.0)  # ~4 cm strokes, clear of the end stops
        card.write_analog([0, 1, 2], [0.2 * math.sin(2 * math.pi * 3 * k / 1000.0), cart, cart])
    ai_log, acc_log = np.array(ai_log), np.array(acc_log)
    for ch in (1, 2):
        if ch in floors:
            # AI ch reads floor ch through its 1 g/V sensor (50 Hz low-pass: ~4 ms lag at 3 Hz)
            assert np.corrcoef(ai_log[200:, ch], acc_log[200:, ch - 1])[0, 1] > 0.95
            gain = np.std(ai_log[200:, ch]) / np.std(acc_log[200:, ch - 1])
            assert gain == pytest.approx(rig.FLOOR_ACCEL_SENS, rel=0.05)
        else:
            assert np.all(np.isnan(acc_log[:, ch - 1]))
            assert np.std(ai_log[:, ch]) == pytest.approx(card.params.accel_noise[ch], rel=0.15)
        if ch in carts:
            assert enc[ch] == round(truth[f"cart{ch}_pos"] / rig.CART_M_PER_COUNT) and abs(enc[ch]) > 100
        else:
            assert enc[ch] == 0 and truth[f"cart{ch}_pos"] == 0.0


def test_bad_fault_specifications_raise():
    card = TwinCard()
    with pytest.raises(TwinError, match="kind"):
        card.inject("meltdown")
    with pytest.raises(TwinError, match="channel"):
        card.inject("delay", "ao7", value=1e-3)
    with pytest.raises(TwinError, match="exceeds"):
        card.inject("delay", "ai0", value=1.0)
    with pytest.raises(TwinError, match="duration"):
        card.inject("stall", at=0.1)
    with pytest.raises(TwinError, match="limit_switch"):
        card.inject("limit_switch", 3)


def test_clock_and_lifecycle_errors():
    card = TwinCard()
    with pytest.raises(CardError, match="start_clock"):
        card.read_sample()
    card.start_clock(1000.0, [0], [0], [0])
    with pytest.raises(CardError, match="already running"):
        card.start_clock(1000.0, [0], [0], [0])
    card.stop_clock()
    card.stop_clock()
    card.close()
    card.close()
    with pytest.raises(CardError, match="closed"):
        card.write_analog([0], [0.0])
    with pytest.raises(TwinError, match="config"):
        TwinCard("attic")
    for kwargs, name in (({"fs": "fast"}, "fs"), ({"fs": -5.0}, "fs"), ({"seed": -1}, "seed"),
                         ({"substeps": 0}, "substeps"), ({"params": {"k1": 1.0}}, "params")):
        with pytest.raises(TwinError, match=name):
            TwinCard("full", **kwargs)


def test_paced_mode_follows_the_wall_clock():
    card = TwinCard("table", paced=True)
    card.start_clock(1000.0, [0], [0], [0])
    start = time.perf_counter()
    for _ in range(60):
        card.read_sample()
    assert time.perf_counter() - start >= 0.059


def test_start_clock_at_another_rate_rediscretizes():
    card = TwinCard("table", fs=1000.0)
    card.write_digital([1], [1])
    card.write_analog([0], [0.5])
    card.start_clock(500.0, [0], [0], [])
    assert card.fs == 500.0 and card.substeps == 8 and card.h == pytest.approx(2.5e-4)
    times = []
    for _ in range(11):
        card.read_sample()
        times.append(card.t)
    assert np.allclose(np.diff(times), 2e-3)
    # same physics as a card built for 500 Hz
    ref = TwinCard("table", fs=500.0)
    ref.write_digital([1], [1])
    ref.write_analog([0], [0.5])
    ref.start_clock(500.0, [0], [0], [])
    for _ in range(11):
        ref.read_sample()
    assert card.truth()["table_pos"] == pytest.approx(ref.truth()["table_pos"], rel=1e-12)


def test_cart_accelerometer_reads_the_free_carts_absolute_acceleration():
    # AI3 on the free cart of ``bottom``: the cart's true absolute acceleration (truth(), floor's plus the cart's
    # own) through the accelerometer's 2nd-order low-pass (scipy's lsim of that filter as the independent
    # reference), plus its bias and noise, at 1 g/V.
    from scipy import signal

    fs = 1000.0
    card = _open("bottom", fs=fs, ai=(1, 3), enc=(0, 1), seed=2)
    p = card.params
    bandwidth, zeta, _, noise, bias = p.accelerometer(3)
    volts, truth = [], []
    for k in range(3000):
        ai, _, _ = card.read_sample()
        volts.append(ai[1])
        truth.append(card.truth()["cart1_acc"])
        card.write_analog([rig.AO_CART1], [2.0 * math.sin(2 * math.pi * 3.0 * (k + 1) / fs)])
    w = 2 * math.pi * bandwidth
    t = np.arange(len(truth)) / fs
    _, expected, _ = signal.lsim(([w * w], [1.0, 2 * zeta * w, w * w]), np.asarray(truth), t)
    measured = np.asarray(volts) / rig.CART_ACCEL_SENS
    err = measured[500:] - expected[500:] - bias / rig.CART_ACCEL_SENS
    assert np.std(expected[500:]) > 1.0  # the cart did shake
    assert abs(np.mean(err)) < 0.01 and np.std(err) < 1.5 * noise / rig.CART_ACCEL_SENS + 0.02 * np.std(expected)


def test_cart_accelerometers_leave_the_other_channels_and_draws_unchanged(monkeypatch):
    # The carts' sensors have their own noise stream and their variation is drawn after every other field: a seed
    # gives AI0-AI2 the same noise and every earlier field the same unit as a twin without them.
    from rths_runtime.twin import params as params_mod

    varied = TwinCard("bottom", seed=7, variation=0.1).params
    without = {k: v for k, v in params_mod.VARIATION_WEIGHTS.items() if not k.startswith("cart_accel")}
    monkeypatch.setattr(params_mod, "VARIATION_WEIGHTS", without)
    before = TwinCard("bottom", seed=7, variation=0.1).params
    for f in dataclasses.fields(before):
        if not f.name.startswith("cart_accel"):
            assert getattr(varied, f.name) == getattr(before, f.name), f.name
    assert varied.cart_accel_bandwidth != before.cart_accel_bandwidth  # and the carts' sensors do vary
    a = _open("bottom", ai=(0, 1), seed=3)
    b = _open("bottom", ai=(0, 1, 3), seed=3)
    for _ in range(50):
        assert a.read_sample()[0] == b.read_sample()[0][:2]
