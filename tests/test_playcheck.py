"""A run that would fail on the rig is refused before the card is opened: loop rate, compensator roles and
units, the compensated command's range over the whole run.  Checked on the Quanser double, whose calls are
recorded: the amplifier enable is never written, no card is even opened, no record is written."""

from __future__ import annotations

import math

import numpy as np
import pytest

import quanser_double
from rths_design.io import Record, save_record
from rths_runtime import rig as R
from rths_runtime import bundle as B
from rths_runtime.bundle import filter_bundle, write_bundle, write_test_bundle
from rths_runtime.cli import main
from rths_runtime.loops.playcheck import PlayCheckError, check_loop_rate, free_carts, signal_role

FS = 1000.0


@pytest.fixture
def amp(monkeypatch):
    """The Quanser double, recording every amplifier-enable value written (the digital output DO1)."""
    hw = quanser_double.install(monkeypatch)
    enables = []
    original = hw.HIL.write_digital

    def write_digital(self, channels, num_channels, buffer):
        enables.extend(int(v) for c, v in zip(channels, buffer) if c == R.DO_AMP_ENABLE)
        return original(self, channels, num_channels, buffer)

    monkeypatch.setattr(hw.HIL, "write_digital", write_digital)
    return hw, enables


def _command(fs=FS, n=2000, amp=0.004, hz=2.0):
    t = np.arange(n) / fs
    return amp * np.sin(np.pi * t / (n / fs)) ** 2 * np.sin(2 * np.pi * hz * t)


def _npz(path, fs=FS, **channels):
    return str(save_record(Record(fs, channels, {k: "m" for k in channels}), path))


def _gain(k, name="table_cmd", unit="m", out=None):
    return {"sos": [[k, 0.0, 0.0, 1.0, 0.0, 0.0]], "input": {"name": name, "unit": unit},
            "output": {"name": out or name, "unit": unit}, "provenance": {}}


def _refused(capsys, amp, tmp_path, argv, *fragments):
    hw, enables = amp
    out = tmp_path / "r.rec"
    code = main(["run", *argv, "-o", str(out)])
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if " error: " in ln or "Traceback" in ln]
    assert code == 2 and len(err) == 1 and err[0].startswith("rths_runtime run: error: "), err
    for fragment in fragments:
        assert fragment in err[0], (fragment, err[0])
    assert enables == [] and hw.HIL.instances == []  # no card opened, the amplifier never enabled
    assert not out.exists()
    return err[0]


def test_a_100_hz_loop_is_refused_before_anything_moves(tmp_path, capsys, amp):
    cmd = _npz(tmp_path / "c100.npz", fs=100.0, table_cmd=_command(fs=100.0, n=300))
    line = _refused(capsys, amp, tmp_path, ["--rig", "quanser:table", "--command", cmd],
                    "c100.npz: fs: expected a loop rate >= 400 Hz", "found 100 Hz")
    assert "watchdog" in line


def test_the_same_loop_on_the_twin_exits_2_not_3(tmp_path, capsys):
    cmd = _npz(tmp_path / "c100.npz", fs=100.0, table_cmd=_command(fs=100.0, n=300))
    assert main(["run", "--rig", "twin:table", "--command", cmd, "-o", str(tmp_path / "r.rec")]) == 2
    assert "loop rate >= 400 Hz" in capsys.readouterr().err
    assert not (tmp_path / "r.rec").exists()


def test_the_rate_bound_is_the_watchdog_over_two_periods():
    assert check_loop_rate(400.0) == 400.0  # the watchdog spans exactly two 2.5 ms periods
    with pytest.raises(PlayCheckError, match="found 399.9 Hz"):
        check_loop_rate(399.9, "x.npz")
    with pytest.raises(PlayCheckError):
        check_loop_rate(math.nan, "x.npz")
    assert 2 / R.WATCHDOG_TIMEOUT == 400.0


def test_a_table_compensator_on_a_cart_command_is_refused(tmp_path, capsys, amp):
    cmd = _npz(tmp_path / "cart.npz", cart1_cmd=_command(amp=0.01))
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"lead": _gain(1.0)}))
    _refused(capsys, amp, tmp_path, ["--rig", "quanser:bottom", "--command", cmd, "--compensator", str(comp)],
             "comp.json: filter 'lead' input: expected a cart1 signal", "found 'table_cmd'")


def test_a_cart_filter_named_for_the_table_is_refused(tmp_path, capsys, amp):
    cmd = _npz(tmp_path / "c.npz", table_cmd=_command())
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"table": _gain(1.0, "cart1_cmd")}))
    _refused(capsys, amp, tmp_path, ["--rig", "quanser:table", "--command", cmd, "--compensator", str(comp)],
             "filter 'table' input: expected a table signal", "found 'cart1_cmd'")


@pytest.mark.parametrize("unit", ["mm", "m/s^2", ""])
def test_a_compensator_in_other_units_than_the_command_is_refused(tmp_path, capsys, amp, unit):
    cmd = _npz(tmp_path / "c.npz", table_cmd=_command())
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"table": _gain(1.0, unit=unit)}))
    _refused(capsys, amp, tmp_path, ["--rig", "quanser:table", "--command", cmd, "--compensator", str(comp)],
             f"input table_cmd: expected unit 'm' (the command's), found {unit!r}")


def test_a_compensated_command_beyond_the_stroke_is_refused(tmp_path, capsys, amp):
    # 40 mm peak, inside the 72 mm soft stroke; times 2.5 it is 100 mm
    d = 0.04 * np.sin(np.pi * np.arange(20000) / 20000) ** 2
    assert np.max(np.abs(d)) < R.TripLimits().table_stroke < 2.5 * np.max(np.abs(d))
    cmd = _npz(tmp_path / "c.npz", table_cmd=d)
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"table": _gain(2.5)}))
    line = _refused(capsys, amp, tmp_path, ["--rig", "quanser:table", "--command", cmd, "--compensator",
                                            str(comp)], "comp.json: compensated command table_cmd: stroke peak")
    assert "0.1 exceeds the limit" in line


def test_a_lead_whose_output_is_too_fast_is_refused(tmp_path, capsys, amp):
    # a 25 Hz, 0.3 mm sine is well within the set-point limits; a differentiating high-pass multiplies its
    # acceleration beyond the table's
    t = np.arange(4000) / FS
    d = 0.0003 * np.sin(np.pi * t / t[-1]) ** 2 * np.sin(2 * np.pi * 25 * t)
    acc = np.max(np.abs(np.diff(d, 2))) * FS**2
    assert acc < R.TripLimits().table_ref_acc
    k = 40.0  # y = k (x - x_prev): about |k * 2 sin(pi f / fs)| = 6.3 at 25 Hz
    diff = dict(_gain(1.0), sos=[[k, -k, 0.0, 1.0, 0.0, 0.0]])
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"table": diff}))
    _refused(capsys, amp, tmp_path, ["--rig", "quanser:table", "--command", _npz(tmp_path / "c.npz", table_cmd=d),
                                     "--compensator", str(comp)], "compensated command table_cmd:", "exceeds the limit")


def test_a_cart_compensator_beyond_the_cart_stroke_is_refused(tmp_path, capsys, amp):
    d = 0.05 * np.sin(np.pi * np.arange(4000) / 4000) ** 2  # 50 mm, inside the 80 mm; doubled 100 mm
    cmd = _npz(tmp_path / "cart.npz", cart1_cmd=d)
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"cart1": _gain(2.0, "cart1_cmd")}))
    _refused(capsys, amp, tmp_path, ["--rig", "quanser:bottom", "--command", cmd, "--compensator", str(comp)],
             "compensated command cart1_cmd peak 0.1 m exceeds the cart stroke")


def test_a_cart_command_on_a_locked_cart_is_refused_before_the_card_opens(tmp_path, capsys, amp):
    cmd = _npz(tmp_path / "cart.npz", cart1_cmd=_command(amp=0.01))
    _refused(capsys, amp, tmp_path, ["--rig", "quanser:full", "--command", cmd], "cart1_cmd needs cart 1 free",
             "configuration 'full' has no free cart")


def test_a_playback_bundle_whose_compensator_overdrives_is_refused(tmp_path, capsys, amp):
    d = 0.04 * np.sin(np.pi * np.arange(20000) / 20000) ** 2
    cmd = _npz(tmp_path / "c.npz", table_cmd=d)
    bundle = write_test_bundle(tmp_path / "t.json", B.test_bundle_document(FS, 0, "table",
                                                                         compensators={"table": _gain(2.5)}))
    _refused(capsys, amp, tmp_path, ["--rig", "quanser:table", "--bundle", str(bundle), "--command", cmd],
             "t.json: compensated command table_cmd: stroke peak")


def test_a_bundle_at_100_hz_is_refused(tmp_path, capsys, amp):
    cmd = _npz(tmp_path / "c.npz", fs=100.0, table_cmd=_command(fs=100.0, n=300))
    bundle = write_test_bundle(tmp_path / "t.json", B.test_bundle_document(100.0, 0, "table"))
    _refused(capsys, amp, tmp_path, ["--rig", "quanser:table", "--bundle", str(bundle), "--command", cmd],
             "t.json: fs: expected a loop rate >= 400 Hz")


def test_a_good_compensated_playback_still_enables_and_runs(tmp_path, capsys, amp):
    """The positive control: the checks pass a compensator that fits, and the amplifier is then enabled."""
    hw, enables = amp
    cmd = _npz(tmp_path / "c.npz", table_cmd=_command())
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"table_pos": _gain(1.2, out="table_cmd")}))
    assert main(["run", "--rig", "quanser:table", "--command", cmd, "--compensator", str(comp), "-o",
                 str(tmp_path / "ok.rec")]) == 0, capsys.readouterr().err
    assert 1 in enables and enables[-1] == 0  # enabled for the run, disabled at its end


@pytest.mark.parametrize("name, role", [("table_cmd", "table"), ("table_pos", "table"), ("table", "table"),
                                        ("cart1_cmd", "cart1"), ("cart2_pos", "cart2"), ("floor1_acc", "floor1_acc"),
                                        ("tablex", "tablex"), ("cart12_cmd", "cart12_cmd")])
def test_signal_roles(name, role):
    assert signal_role(name) == role


def test_free_carts_by_configuration():
    assert free_carts("twin:bottom") == (1,) and free_carts("quanser") == () and free_carts("twin:top") == ()
    assert free_carts("twin:nope") is None
