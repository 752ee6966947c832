"""``python -m rths_runtime run`` in process, on the Quanser double: the command reader (.npz without numpy),
playbacks with compensators and the cart feed-forward, test bundles, exit codes, one-line errors; and
``rths run`` running the same rig code (the same record for the same command)."""

from __future__ import annotations

import json
import math
import zipfile

import numpy as np
import pytest

import quanser_double
from rths_design.cli import main as rths_main
from rths_design.io import Record, load_record, save_record
from rths_runtime import log
from rths_runtime import bundle as B
from rths_runtime.bundle import filter_bundle, write_bundle, write_test_bundle
from rths_runtime.cli import CART_DRIVE_SCHEMA, load_cart_drive, main
from rths_runtime.loops.command import CommandError, load_command, read_npz

FS = 1000.0


@pytest.fixture
def fake_quanser(monkeypatch):
    return quanser_double.install(monkeypatch)


def _command(n=2000, amp=0.004, hz=2.0):
    t = np.arange(n) / FS
    return amp * np.sin(np.pi * t / (n / FS)) ** 2 * np.sin(2 * np.pi * hz * t)


def _npz(path, fs=FS, **channels):
    return save_record(Record(fs, channels, {k: "m" for k in channels}, {"excitation": {"kind": "test"}}), path)


def _fails_cleanly(capsys, argv, *fragments):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rths_runtime run: error: "), err
    for fragment in fragments:
        assert str(fragment) in lines[0], (fragment, lines[0])
    return lines[0]


# --------------------------------------------------------------- the reader ---


def test_the_reader_gives_what_numpy_wrote(tmp_path):
    d = _command()
    cmd = load_command(_npz(tmp_path / "c.npz", table_cmd=d), fs=FS)
    assert cmd.fs == FS and cmd.cart_cmd is None and cmd.table_cmd == d.tolist()
    assert cmd.metadata["command"] == {"path": str(tmp_path / "c.npz"), "format": "npz",
                                       "metadata": {"excitation": {"kind": "test"}}}
    # compressed, without fs (rate from t), a cart only
    np.savez_compressed(tmp_path / "z.npz", cart2_cmd=d, t=np.arange(d.size) / 500.0)
    cmd = load_command(tmp_path / "z.npz")
    assert cmd.fs == pytest.approx(500.0) and cmd.cart == 2 and cmd.cart_cmd == d.tolist()
    assert cmd.table_cmd == [0.0] * d.size
    # a .npy v2 header and unused arrays of other types are fine
    with zipfile.ZipFile(tmp_path / "v2.npz", "w") as z:
        for name, value in (("table_cmd", d), ("fs", np.float64(FS)), ("count", np.arange(3))):
            with z.open(f"{name}.npy", "w") as f:
                np.lib.format.write_array(f, np.asarray(value), version=(2, 0))
    arrays, fs, meta, members = read_npz(tmp_path / "v2.npz", ["table_cmd"])
    assert fs == FS and meta == {} and members == ["count", "fs", "table_cmd"] and list(arrays) == ["table_cmd"]
    with pytest.raises(CommandError, match="array 'count' is '<i8'"):
        read_npz(tmp_path / "v2.npz")  # every array asked for
    assert load_command(tmp_path / "v2.npz").table_cmd == d.tolist()


def test_a_run_record_replays_its_table_command(tmp_path):
    path = tmp_path / "old.rec"
    with log.RecordWriter(path, ["t", "table_cmd", "table_pos", "cart1_cmd"], ["s", "m", "m", "m"], FS) as w:
        for k in range(50):
            w.append([k / FS, 1e-4 * k, 0.0, 0.001 * k])
    cmd = load_command(path, fs=FS)
    assert cmd.cart_cmd is None and cmd.table_cmd == pytest.approx([1e-4 * k for k in range(50)])
    assert cmd.metadata["command"]["format"] == "rths-record"


def _bad(tmp_path, name, **arrays):
    path = tmp_path / name
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("make, fragment", [
    (lambda p: _bad(p, "a.npz", table_cmd=np.zeros((3, 2)), fs=FS), "shape (3, 2); the runtime reads 1-D"),
    (lambda p: _bad(p, "b.npz", table_cmd=np.zeros(3, ">f8"), fs=FS), "'>f8'"),
    (lambda p: _bad(p, "c.npz", table_cmd=np.zeros(3, "f4"), fs=FS), "'<f4'"),
    (lambda p: _bad(p, "d.npz", table_cmd=np.zeros(3, "i8"), fs=FS), "'<i8'"),
    (lambda p: _bad(p, "e.npz", table_cmd=np.r_[0.0, np.nan], fs=FS), "table_cmd[1] = nan is not finite"),
    (lambda p: _bad(p, "f.npz", table_cmd=np.r_[0.01, 0.0], fs=FS), "must start at 0"),
    (lambda p: _bad(p, "g.npz", table_cmd=np.zeros(0), fs=FS), "table_cmd is empty"),
    (lambda p: _bad(p, "h.npz", floor1_acc=np.zeros(3), fs=FS), "no table_cmd, cart1_cmd, cart2_cmd channel"),
    (lambda p: _bad(p, "i.npz", cart1_cmd=np.zeros(3), cart2_cmd=np.zeros(3), fs=FS), "both cart1_cmd and"),
    (lambda p: _bad(p, "j.npz", table_cmd=np.zeros(3), cart1_cmd=np.zeros(4), fs=FS), "unequal lengths"),
    (lambda p: _bad(p, "k.npz", table_cmd=np.zeros(3)), "no 't' array and no 'fs'"),
    (lambda p: _bad(p, "l.npz", table_cmd=np.zeros(3), t=np.r_[0, 1, 3] / FS), "non-uniform time"),
    (lambda p: _bad(p, "m.npz", table_cmd=np.zeros(3), t=np.arange(3) / FS, fs=500.0), "declares 500 Hz"),
    (lambda p: save_record(Record(FS, {"table_cmd": np.zeros(3)}, {"table_cmd": "mm"}), p / "n.npz"),
     "table_cmd is in 'mm', expected m"),
    (lambda p: _bad(p, "o.npz", table_cmd=np.array([None, 1.0], dtype=object), fs=FS), "'|O'"),
    (lambda p: (p / "p.npz").write_text("not a zip") and p / "p.npz", "not a readable .npz file"),
    (lambda p: p / "missing.npz", "no such file"),
])
def test_the_reader_refuses_in_one_line(tmp_path, make, fragment):
    path = make(tmp_path)
    with pytest.raises(CommandError) as info:
        load_command(path)
    message = str(info.value)
    assert message.startswith(f"{path}: ") and fragment in message and "\n" not in message


def test_a_command_at_another_rate_than_the_bundle_is_refused(tmp_path):
    with pytest.raises(CommandError, match="the command is at 1000 Hz, the bundle runs at 500 Hz"):
        load_command(_npz(tmp_path / "c.npz", table_cmd=_command()), fs=500.0)


# ----------------------------------------------------------------- the CLI ---


def _lead():
    k, wz, wp = 2 * FS, 2 * math.pi * 20.0, 2 * math.pi * 40.0
    a0 = 1 + k / wp
    return {"sos": [[(1 + k / wz) / a0, (1 - k / wz) / a0, 0.0, 1.0, (1 - k / wp) / a0, 0.0]],
            "input": {"name": "table_cmd", "unit": "m"}, "output": {"name": "table_cmd", "unit": "m"},
            "provenance": {}}


def test_playback_with_a_compensator_on_the_double(tmp_path, capsys, fake_quanser):
    cmd = _npz(tmp_path / "c.npz", table_cmd=_command())
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"table": _lead()}))
    rec = tmp_path / "r.rec"
    assert main(["run", "--rig", "quanser:table", "--command", str(cmd), "--compensator", str(comp),
                 "-o", str(rec), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["samples"] == 2000 and not summary["tripped"] and summary["record"] == str(rec)
    r = load_record(rec)
    assert r.metadata["compensator"]["filter"] == "table" and r.metadata["command_line"]["rig"] == "quanser:table"
    assert not np.allclose(r["table_cmd"], load_record(cmd)["table_cmd"], atol=1e-6)  # the lead changed it
    assert np.max(np.abs(r["table_pos"] - r["table_cmd"])) < 1e-3


def test_a_test_bundle_runs_and_a_trip_exits_3(tmp_path, capsys, fake_quanser, monkeypatch):
    cmd = _npz(tmp_path / "c.npz", table_cmd=_command())
    bundle = write_test_bundle(tmp_path / "t.json", B.test_bundle_document(FS, 0, "table",
                                                                        compensators={"table": _lead()}))
    assert main(["run", "--rig", "quanser:table", "--bundle", str(bundle), "--command", str(cmd), "-o",
                 str(tmp_path / "ok.rec")]) == 0
    out = capsys.readouterr().out
    assert "2000 samples" in out and "Realization 0" in out
    assert load_record(tmp_path / "ok.rec").metadata["test"]["realization"] == 0
    original = fake_quanser.HIL.task_read

    def task_read(self, *args):  # the left limit switch closes 1 s into the run
        if self.t > 1.0:
            self.di_state[1] = 1
        return original(self, *args)

    monkeypatch.setattr(fake_quanser.HIL, "task_read", task_read)
    rec = tmp_path / "trip.rec"
    assert main(["run", "--rig", "quanser:table", "--bundle", str(bundle), "--command", str(cmd), "-o",
                 str(rec)]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rths_runtime run: interlock tripped: ") and str(rec) in err[0]
    assert 0 < load_record(rec).n < 2000


def test_bad_input_is_one_line_and_nothing_runs(tmp_path, capsys, fake_quanser):
    good = _npz(tmp_path / "c.npz", table_cmd=_command())
    out = str(tmp_path / "r.rec")
    _fails_cleanly(capsys, ["run", "--rig", "quanser:table", "--command", str(tmp_path / "no.npz"), "-o", out],
                   "no.npz: no such file")
    big = _npz(tmp_path / "big.npz", table_cmd=np.r_[0.0, 0.02, 0.0])
    _fails_cleanly(capsys, ["run", "--rig", "quanser:table", "--command", str(big), "-o", out],
                   "big.npz: table_cmd:", "exceeds the limit")
    cart = _npz(tmp_path / "cart.npz", cart1_cmd=np.r_[0.0, 0.05, 0.09, 0.05, 0.0])
    _fails_cleanly(capsys, ["run", "--rig", "quanser:bottom", "--command", str(cart), "-o", out],
                   "cart1_cmd peak 0.09 m exceeds the cart stroke")
    _fails_cleanly(capsys, ["run", "--rig", "quanser:full", "--command", str(_npz(tmp_path / "c1.npz",
                                                                                   cart1_cmd=_command())),
                            "-o", out], "cart1_cmd needs cart 1 free")
    _fails_cleanly(capsys, ["run", "--rig", "shaker:full", "--command", str(good), "-o", out], "rig spec")
    _fails_cleanly(capsys, ["run", "--rig", "quanser:table", "--command", str(good), "--cart",
                            str(tmp_path / "none.json"), "-o", out], "no cart command")
    _fails_cleanly(capsys, ["run", "--rig", "quanser:table", "--command", str(good), "--bundle",
                            str(tmp_path / "none.json"), "-o", out], "none.json")
    assert not (tmp_path / "r.rec").exists()
    with pytest.raises(CommandError):
        main(["--debug", "run", "--rig", "quanser:table", "--command", str(big), "-o", out])
    assert main([]) == 2
    with pytest.raises(SystemExit) as info:
        main(["run", "--rig", "quanser:table", "-o", out])  # --command is required: argparse's exit 2
    assert info.value.code == 2


def test_the_cart_drive_reader(tmp_path):
    drive = {"schema": CART_DRIVE_SCHEMA, "mass": 0.65, "force_per_volt": 1.7, "back_emf": 4.5, "viscous": 3.0,
             "coulomb": 0.4}
    (tmp_path / "d.json").write_text(json.dumps(drive))
    d = load_cart_drive(tmp_path / "d.json")
    assert d["mass"] == 0.65 and d["bias"] == 0.0 and "schema" not in d
    for change, fragment in (({"schema": "x"}, "not an rths cart drive model"), ({"mass": -1.0}, "mass"),
                             ({"coulomb": float("nan")}, "coulomb must be a finite number"),
                             ({"extra": 1.0}, "unknown fields ['extra']")):
        (tmp_path / "b.json").write_text(json.dumps(dict(drive, **change)))
        with pytest.raises(CommandError) as info:
            load_cart_drive(tmp_path / "b.json")
        assert fragment in str(info.value)


def test_rths_run_and_the_runtime_run_the_same_rig_code(tmp_path, capsys, fake_quanser):
    cmd = _npz(tmp_path / "c.npz", table_cmd=_command())
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"table": _lead()}))
    common = ["--rig", "quanser:table", "--compensator", str(comp)]
    assert rths_main(["run", "--excitation", str(cmd), "-o", str(tmp_path / "a.rec"), *common]) == 0
    assert main(["run", "--command", str(cmd), "-o", str(tmp_path / "b.rec"), *common]) == 0
    a, b = load_record(tmp_path / "a.rec"), load_record(tmp_path / "b.rec")
    assert set(a.channels) == set(b.channels)
    for name in set(a.channels) - {"loop_time"}:  # the compute time per sample is the wall clock's
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert a.metadata["compensator"] == b.metadata["compensator"]
