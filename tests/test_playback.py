"""Open-loop playback: the whole QuanserCard + rig + playback path on the test double, and on the twin."""

from __future__ import annotations

import importlib.util
import math
import sys

import numpy as np
import pytest

import quanser_double as qd
from rths_runtime import rig as R
from rths_runtime.card import CardError
from rths_runtime.errors import InterlockTrip
from rths_runtime.log import read_record
from rths_runtime.loops import PlaybackError, open_rig, run_playback

FS = 1000.0
HAVE_TWIN = importlib.util.find_spec("rths_runtime.twin.card") is not None
needs_twin = pytest.mark.skipif(not HAVE_TWIN, reason="twin card (rths_runtime.twin.card) not available")


def command(n, amp=0.01, hz=1.0):
    """Start-at-rest, end-at-rest table command: amp * sin^2(pi hz t), m."""
    return [amp * math.sin(math.pi * hz * k / FS) ** 2 for k in range(n)]


def test_quanser_path_on_the_double(monkeypatch, tmp_path):
    qd.install(monkeypatch)
    rig = open_rig("quanser:bottom", fs=FS, settle=0.1)
    hil = qd.HIL.instances[-1]
    assert (hil.card_type, hil.card_identifier) == ("q8_usb", "0")
    hil.plant = qd.Plant(payload=R.PAYLOAD_MASS["bottom"])
    lines = []
    cmd = command(2000)
    path = tmp_path / "play.rec"
    summary = run_playback(rig, cmd, recorder=path, status=lines.append)
    rig.card.close()
    # clock: the settle period plus one sample per command value, on hardware clock 0
    assert hil.counts["task_read"] == 100 + 2000
    start = dict(hil.calls)["task_start"]
    assert start == (qd.Clock.HARDWARE_CLOCK_0, FS, qd.HIL.INFINITE)
    # watchdog: armed with the rig's timeout, reloaded every sample, cleared at the end
    assert dict(hil.calls)["watchdog_start"] == (R.WATCHDOG_TIMEOUT,)
    assert hil.counts["watchdog_reload"] == 2000 and hil.counts["watchdog_clear"] == 1
    assert not hil.open and hil.ao == {0: 0.0, 1: 0.0} and hil.do[R.DO_AMP_ENABLE] == 0
    # the summary against the double's own truth and the record
    assert summary["samples"] == 2000 and not summary["tripped"] and summary["reason"] is None
    assert summary["peaks"]["table_pos"] == pytest.approx(0.01, abs=2e-4)
    assert summary["max_tracking_error"] < 2e-4
    assert len(lines) == 21 and lines[-1].endswith("| done") and "stroke" in lines[0]
    rec = read_record(path)
    assert rec.closed and rec.samples == 2000 and rec.metadata["configuration"] == "bottom"
    assert rec.metadata["card"] == "quanser:q8_usb:0"
    assert list(rec.channels["table_cmd"]) == cmd
    assert rec.summary["playback"]["samples"] == 2000
    assert max(abs(v) for v in rec.channels["table_pos"]) == summary["peaks"]["table_pos"]
    for name in ("table_pos", "table_acc", "floor1_acc", "cart1_pos", "cart1_cmd",
                 "ai0", "ai1", "enc0", "enc1", "di0", "di3", "ao0", "ao1", "do1"):
        assert name in rec.channels
    assert rec.units["table_acc"] == "m/s^2" and rec.units["enc0"] == "count"


def test_card_error_mid_run_still_leaves_the_rig_safe(monkeypatch, tmp_path):
    qd.install(monkeypatch)
    rig = open_rig("quanser:table", fs=FS, settle=0.01)
    hil = qd.HIL.instances[-1]

    def status(line):
        hil.fail["task_read"] = -5  # the card dies after the first status line

    with pytest.raises(CardError, match="HIL error -5"):
        run_playback(rig, command(1000), recorder=tmp_path / "dead.rec", status=status)
    assert hil.ao == {0: 0.0} and hil.do[R.DO_AMP_ENABLE] == 0 and hil.task is None
    rec = read_record(tmp_path / "dead.rec")
    assert rec.closed and rec.summary["playback"] == {"samples": 100, "aborted": True}


@pytest.mark.parametrize(
    "cmd, match",
    [
        ([], "table_cmd is empty"),
        ([0.0, math.nan], r"table_cmd\[1\] = nan is not finite"),
        ([0.0, "x"], "table_cmd must be a sequence of numbers"),
    ],
)
def test_bad_commands(cmd, match):
    with pytest.raises(PlaybackError, match=match):
        run_playback(None, cmd)


@pytest.mark.parametrize("spec", ["", "twin:roof", "nidaq", "twin:full:extra", "quanser:full:0:x"])
def test_bad_rig_specs(spec):
    with pytest.raises(PlaybackError, match="rig spec"):
        open_rig(spec)


def test_quanser_without_sdk(monkeypatch):
    monkeypatch.setitem(sys.modules, "quanser", None)
    with pytest.raises(CardError, match="Quanser SDK"):
        open_rig("quanser")


@needs_twin
@pytest.mark.parametrize("config", ["table", "full", "top", "bottom"])
def test_playback_on_the_twin_tracks(config, tmp_path):
    rig = open_rig(f"twin:{config}", fs=FS, seed=1, settle=0.1)
    truth = []
    cmd = command(1500, amp=0.01, hz=1.0)
    lines = []

    def status(line):
        truth.append(rig.card.truth()["table_pos"])
        lines.append(line)

    summary = run_playback(rig, cmd, recorder=tmp_path / "twin.rec", status=status)
    rig.card.close()
    assert not summary["tripped"], summary["reason"]
    rec = read_record(tmp_path / "twin.rec")
    pos = np.array(rec.channels["table_pos"])
    # the twin's true stage position agrees with the encoder (quantization and zeroing)
    sampled = pos[99::100][: len(truth)]
    assert np.max(np.abs(sampled - np.array(truth[: len(sampled)]))) < 5 * R.TABLE_M_PER_COUNT
    # the servo follows the 10 mm command (friction and the payload's sway included)
    assert summary["max_tracking_error"] < 1e-3
    assert summary["peaks"]["table_pos"] == pytest.approx(0.01, abs=5e-4)
    assert rec.metadata["seed"] == 1 and rec.metadata["configuration"] == config
    assert set(summary["peaks"]) == {"table_pos", "table_acc"} | {f"floor{f}_acc" for f in rig.floors} | {
        f"cart{c}_pos" for c in rig.cart_encoders}


@needs_twin
def test_playback_trip_is_reported_and_recorded(tmp_path):
    rig = open_rig("twin:full", fs=FS, settle=0.05)
    rig.card.inject("limit_switch", channel=2, at=0.05 + 0.3)
    summary = run_playback(rig, command(1000), recorder=tmp_path / "trip.rec")
    rig.card.close()
    assert summary["tripped"] and summary["reason"].startswith("limit_switch: limit switch di2")
    assert summary["samples"] == 300
    rec = read_record(tmp_path / "trip.rec")
    assert rec.closed and rec.summary["playback"]["tripped"]
    assert [e["kind"] for e in rec.events] == ["start", "interlock", "stop"]
    assert rec.samples == 300 + 1 + round(R.TRIP_RAMP_TIME * FS)  # run, tripping sample, ramp


@needs_twin
def test_raise_on_trip(tmp_path):
    rig = open_rig("twin:table", fs=FS, settle=0.05)
    rig.card.inject("amp_fault", at=0.1)
    with pytest.raises(InterlockTrip, match="amp_fault"):
        run_playback(rig, command(500), raise_on_trip=True)
    rig.card.close()


def test_cart_feedforward_matches_the_drive_models_inverse():
    # independent reference: rths_design's numpy inverse model on the backward differences of the reference
    from rths_design.sysid.cart import CartDriveModel
    from rths_runtime.loops import CartFeedForward

    drive = CartDriveModel(0.65, 1.73, 7.7, 3.0, 0.3)
    fs = 1000.0
    rng = np.random.default_rng(4)
    ref = np.cumsum(rng.normal(scale=1e-5, size=500))
    floor = rng.normal(scale=0.1, size=500)
    ff = CartFeedForward(drive.mass, drive.force_per_volt, drive.damping, drive.coulomb, fs)
    got = [ff.step(float(r), float(a)) for r, a in zip(ref, floor)]
    padded = np.r_[0.0, 0.0, ref]
    v = np.diff(padded)[1:] * fs
    acc = np.diff(padded, 2) * fs * fs
    assert np.allclose(got, drive.feedforward(acc + floor, v), rtol=1e-12, atol=1e-12)


def test_cart_playback_refuses_bad_input():
    from rths_runtime.loops import CartFeedForward
    from rths_runtime.twin.card import TwinCard

    with pytest.raises(PlaybackError, match="force_per_volt"):
        CartFeedForward(0.65, 0.0, 10.0, 0.3, 1000.0)
    rig = R.Rig(TwinCard(config="bottom", fs=1000.0), "bottom", fs=1000.0)
    with pytest.raises(PlaybackError, match="samples but table_cmd"):
        run_playback(rig, [0.0] * 10, cart_cmd=[0.0] * 9)
    with pytest.raises(PlaybackError, match="cart 2 is not free"):
        run_playback(rig, [0.0] * 10, cart_cmd=[0.0] * 10, cart=2)
    assert not rig.started  # nothing moved


def test_quanser_cart_playback_with_the_drive_feedforward(monkeypatch):
    # the double's cart is linear (force per volt b, damping c, no friction) on a rigid floor: with its exact
    # parameters the feed-forward leaves the PD loop almost nothing to correct
    from rths_runtime.loops import CartFeedForward

    qd.install(monkeypatch)
    errors = {}
    t = np.arange(3000) / FS
    cart = (0.01 * np.sin(2 * np.pi * 2.0 * t) * np.minimum(1.0, t / 0.5) ** 2).tolist()
    for label in ("PD only", "with feed-forward"):
        rig = open_rig("quanser:bottom", fs=FS, settle=0.1)
        hil = qd.HIL.instances[-1]
        hil.plant = plant = qd.Plant(payload=R.PAYLOAD_MASS["bottom"])
        ff = CartFeedForward(plant.cart_mass, plant.cart_b, plant.cart_c, 0.0, FS) if label != "PD only" else None
        pos = []
        real_read = rig.read

        def read():
            s = real_read()
            pos.append(s.cart1_pos)
            return s

        rig.read = read
        summary = run_playback(rig, [0.0] * len(cart), cart_cmd=cart, cart_ff=ff)
        rig.card.close()
        assert not summary["tripped"], summary["reason"]
        assert hil.counts["watchdog_reload"] == len(cart)
        # position read at sample k answers the reference written one sample (latch) and a half (hold) before
        errors[label] = max(abs(p - c) for p, c in zip(pos[2:], cart[:-2]))
    # measured: 1.48 mm with the PD loop alone, 0.28 mm with the feed-forward (what is left is the 1.5-sample
    # latency the feed-forward does not predict, 0.19 mm at 2 Hz and 10 mm, and the encoder's 22.7 um)
    assert errors["with feed-forward"] < 0.3 * errors["PD only"], errors
