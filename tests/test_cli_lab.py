"""The lab commands ``rths excite``, ``rths motion`` and ``rths run``, in process through
``rths_design.cli.main`` (plus one real subprocess): outputs loadable and within the table's limits,
and every bad input a one-line error naming the file and the problem, exit code 2, no traceback."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import scipy.io

import quanser_double
from rths_design.cli import main
from rths_design.io import Record, load_record, save_record
from rths_design.limits import TABLE_LIMITS, check_peaks, peaks_of


def _fails_cleanly(capsys, argv, *fragments):
    """Run ``rths argv``: exit 2, one stderr line containing every fragment, no traceback."""
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"rths {argv[0]}: error: ")
    for fragment in fragments:
        assert str(fragment) in lines[0], (fragment, lines[0])
    assert "Traceback" not in err
    return lines[0]


def test_console_script_help_runs_in_a_subprocess():
    script = shutil.which("rths", path=str(Path(sys.executable).parent))
    argv = [script, "--help"] if script else [sys.executable, "-c", "from rths_design.cli import _entry; _entry()",
                                               "--help"]
    out = subprocess.run(argv, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    for command in ("excite", "motion", "run"):
        assert command in out.stdout


@pytest.mark.parametrize("argv", [["excite"], ["excite", "blwn"], ["motion"], ["run"]])
def test_every_lab_subcommand_has_help(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv + ["--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith(f"usage: rths {' '.join(argv)}")


# ------------------------------------------------------------------ excite ---


def test_excite_blwn_defaults_write_a_feasible_table_cmd(tmp_path, capsys):
    path = tmp_path / "blwn.npz"
    assert main(["excite", "blwn", "--duration", "30", "--seed", "3", "-o", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    rec = load_record(path)
    assert rec.fs == 1000.0 and rec.n == 30000 and rec.units["table_cmd"] == "m"
    d = rec["table_cmd"]
    assert check_peaks(peaks_of(d, rec.fs)).feasible
    acc = np.diff(d, 2) * rec.fs ** 2
    assert np.sqrt(np.mean(acc[1000:-1000] ** 2)) == pytest.approx(0.5, rel=0.03)
    assert summary["excitation"]["cutoff"] == 10.0 and summary["feasibility"]["feasible"]


def test_excite_too_strong_and_bad_output(tmp_path, capsys):
    _fails_cleanly(capsys, ["excite", "blwn", "--duration", "30", "--rms", "4", "-o", str(tmp_path / "x.npz")],
                   "rms_acc", "exceeds", "would fit")
    bad = tmp_path / "x.wav"
    _fails_cleanly(capsys, ["excite", "blwn", "--duration", "10", "-o", str(bad)], bad, "unknown record extension")


# ------------------------------------------------------------------ motion ---


def test_motion_fit_table_writes_record_at_the_documented_fraction(tmp_path, capsys):
    from rths_design.cli.motion import FIT_FRACTION

    out = tmp_path / "kt.csv"
    assert main(["motion", "kanai-tajimi", "--seed", "2", "--fit-table", "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    rec = load_record(out)
    assert set(rec.channels) == {"table_cmd", "ground_acc"}
    report = check_peaks(peaks_of(rec["table_cmd"], rec.fs), TABLE_LIMITS)
    assert max(report.ratios.values()) == pytest.approx(FIT_FRACTION, rel=1e-3)
    assert summary["feasibility"]["max_scale"] == pytest.approx(summary["scale"] / FIT_FRACTION, rel=1e-9)


def test_motion_prints_pga_and_feasibility_for_a_real_record(ground_motions_dir, capsys):
    path = ground_motions_dir / "ImperialValley1940_ElCentro_NS_180_PEER_IELC180.AT2"
    assert main(["motion", str(path), "--scale", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "PGA 3.068 m/s^2 (0.3129 g)" in out and "scale 0.5 (PGA 1.534 m/s^2)" in out
    assert "largest feasible scale" in out and "binding limit: displacement" in out


def test_motion_infeasible_scale_writes_nothing(ground_motions_dir, tmp_path, capsys):
    path = ground_motions_dir / "RSN1063_Northridge1994_Rinaldi_228_PEER-NGA.AT2"
    out = tmp_path / "m.npz"
    _fails_cleanly(capsys, ["motion", str(path), "--scale", "1", "-o", str(out)],
                   "exceeds the largest feasible scale", "displacement")
    assert not out.exists()
    assert main(["motion", str(path), "--scale", "1"]) == 0  # without -o: a report, not an error
    assert "NOT feasible; binding limit: displacement" in capsys.readouterr().out


def test_motion_bad_files(tmp_path, capsys):
    cut = tmp_path / "cut.AT2"
    cut.write_text("A\nB\nUNITS OF G\nNPTS=  10, DT= .01 SEC\n .1 .2 .3\n")
    _fails_cleanly(capsys, ["motion", str(cut)], cut, "NPTS=10", "found 3")
    _fails_cleanly(capsys, ["motion", str(tmp_path / "none.AT2")], "none.AT2", "no such file")
    empty = tmp_path / "empty.dat"
    empty.write_text("")
    _fails_cleanly(capsys, ["motion", str(empty)], empty, "empty file")
    _fails_cleanly(capsys, ["motion", str(empty), "--seed", "3"], "--seed", "only for PATH = kanai-tajimi")


# --------------------------------------------------------------------- run ---


@pytest.fixture
def fake_quanser(monkeypatch):
    """The Quanser HIL test double in place of the SDK: the real card and rig code run on it."""
    return quanser_double.install(monkeypatch)


def _blwn_record(path, seconds=4.0):
    from rths_design.sysid.excitation import blwn

    return save_record(Record(1000.0, {"table_cmd": blwn(seconds, seed=1)}, {"table_cmd": "m"}), path)


def test_run_plays_table_cmd_and_keeps_a_loadable_record(tmp_path, capsys, fake_quanser):
    exc = _blwn_record(tmp_path / "ex.npz")
    out = tmp_path / "run.rec"
    assert main(["run", "--rig", "quanser:table", "--excitation", str(exc), "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["samples"] == 4000 and not summary["tripped"]
    rec = load_record(out)
    np.testing.assert_allclose(rec["table_cmd"], load_record(exc)["table_cmd"], rtol=0, atol=1e-15)
    # The servo follows the command (the double's plant is a rigid mass): well under a millimetre.
    assert np.max(np.abs(rec["table_pos"] - rec["table_cmd"])) < 1e-3
    assert rec.metadata["excitation"]["path"] == str(exc) and rec.metadata["closed"]


def test_run_interlock_trip_exits_nonzero_and_keeps_the_record(tmp_path, capsys, fake_quanser, monkeypatch):
    exc = _blwn_record(tmp_path / "ex.npz")
    out = tmp_path / "trip.rec"
    original = fake_quanser.HIL.task_read

    def task_read(self, *args):  # the left limit switch closes 1.5 s into the run
        if self.t > 1.5:
            self.di_state[1] = 1
        return original(self, *args)

    monkeypatch.setattr(fake_quanser.HIL, "task_read", task_read)
    code = main(["run", "--rig", "quanser:table", "--excitation", str(exc), "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 3
    assert len(err) == 1 and "interlock tripped" in err[0] and str(out) in err[0]
    rec = load_record(out)
    assert 0 < rec.n < 4000 and any("limit" in json.dumps(e) for e in rec.events)


def _csv(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "make, fragments",
    [
        (lambda p: _csv(p, "a.csv", "t,table_cmd\n0,0\n0.001,\n"), ["line 3, column 'table_cmd': missing value"]),
        (lambda p: _csv(p, "b.csv", "t,table_cmd\n0,0\n0.001,x1\n"), ["'x1' is not a number"]),
        (lambda p: _csv(p, "c.csv", "t,table_cmd\n0,0\n0.001,0\n0.003,0\n"), ["non-uniform time"]),
        (lambda p: _csv(p, "d.csv", ""), ["empty file"]),
        (lambda p: _csv(p, "e.txt", "t,table_cmd\n"), ["unknown record extension"]),
        (lambda p: _csv(p, "f.csv", "t,floor1_acc\n0,0\n0.001,0\n"), ["unknown channel 'table_cmd'", "floor1_acc"]),
        (lambda p: _csv(p, "g.csv", "t,table_cmd\n0,0.01\n0.001,0.01\n"), ["must start at 0"]),
        (lambda p: _csv(p, "h.csv", "# fs: 1000\ntable_cmd [mm]\n0\n1\n"), ["expected m"]),
        (lambda p: save_record(Record(1000.0, {"table_cmd": np.r_[0.0, 0.2, 0.0]}), p / "big.npz"),
         ["peak", "exceeds the table's limit", "scale it by at most"]),
        (lambda p: _mat(p / "nt.mat", {"table_cmd": np.zeros(5)}), ["no time"]),
        (lambda p: _mat(p / "ul.mat", {"t": np.arange(5.0), "table_cmd": np.zeros(4)}), ["unequal lengths"]),
        (lambda p: _v73(p / "h5.mat"), ["v7.3 (HDF5) files are unsupported"]),
    ],
)
def test_run_bad_excitation_files(tmp_path, capsys, make, fragments):
    path = make(tmp_path)
    _fails_cleanly(capsys, ["run", "--rig", "twin:table", "--excitation", str(path), "-o", str(tmp_path / "r.rec")],
                   path, *fragments)
    assert not (tmp_path / "r.rec").exists()


def _mat(path, variables):
    scipy.io.savemat(path, variables)
    return path


def _v73(path):
    """A file with MATLAB's v7.3 header (version field 0x0200, HDF5 behind it)."""
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, HDF5 schema 1.00 ."
    path.write_bytes(header.ljust(116, b" ") + b"\0" * 8 + b"\x00\x02" + b"IM" + b"\0" * 512)
    return path


def test_run_bad_rig_spec(tmp_path, capsys):
    exc = save_record(Record(1000.0, {"table_cmd": np.zeros(10)}, {"table_cmd": "m"}), tmp_path / "z.npz")
    _fails_cleanly(capsys, ["run", "--rig", "shaker:full", "--excitation", str(exc), "-o", str(tmp_path / "r.rec")],
                   "rig spec")


@pytest.mark.parametrize("ratio, trips", [(0.99, False), (1.01, True)])
def test_design_velocity_limit_is_the_runtime_interlock(fake_quanser, ratio, trips):
    """The design side's velocity peak (rths_design.limits) is the quantity the rig's set-point
    interlock checks: just under the limit plays, just over it trips on ref_velocity."""
    from rths_runtime.loops import open_rig, run_playback

    fs, f = 1000.0, 4.0
    t = np.arange(int(fs / f) + 1) / fs
    base = 1.0 - np.cos(2 * np.pi * f * t)  # one cycle from rest at 0 back to rest; velocity binds at 4 Hz
    report = check_peaks(peaks_of(base, fs), TABLE_LIMITS)
    assert report.binding == "velocity"
    cmd = np.concatenate([base * ratio * report.max_scale, np.zeros(200)])
    rig = open_rig("quanser:table", fs=fs)
    try:
        summary = run_playback(rig, cmd.tolist())
    finally:
        rig.card.close()
    assert summary["tripped"] is trips
    if trips:
        assert "ref_velocity" in json.dumps(summary["events"]) or "velocity" in summary["reason"]


def test_run_on_the_twin_is_seeded_and_records_the_floors(tmp_path, capsys):
    exc = _blwn_record(tmp_path / "ex.npz")
    records = []
    for name in ("a.rec", "b.rec"):
        out = tmp_path / name
        assert main(["run", "--rig", "twin:full", "--excitation", str(exc), "-o", str(out), "--seed", "4"]) == 0
        records.append(load_record(out))
    capsys.readouterr()
    a, b = records
    assert {"table_pos", "table_acc", "floor1_acc", "floor2_acc"} <= set(a.channels)
    np.testing.assert_array_equal(a["floor2_acc"], b["floor2_acc"])  # same seed, same run
    assert np.max(np.abs(a["table_pos"] - a["table_cmd"])) < 1e-3
    assert a.metadata["command_line"] == {"rig": "twin:full", "seed": 4, "paced": False}
