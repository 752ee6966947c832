"""A damaged run record (a CRC error mid-record, a cut or corrupt tail) is read as far as it is intact and
says where it is damaged and how much was lost; every command that reads records states it once, and
``--strict`` refuses it with exit 2 and no output written."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

from rths_design.cli import main as rths_main
from rths_design.io import RecordError as DesignRecordError
from rths_design.io import load_record
from rths_runtime.cli import main as runtime_main
from rths_runtime.log import RecordDamageWarning, RecordError, RecordWriter, read_record
from rths_runtime.loops.command import CommandError, load_command

FS = 1000.0
N = 4000
FLUSH = 0.05  # 50 samples per data chunk


def _write(path, n=N, close=True):
    """A playback-like record: table_cmd a smooth sweep, table_pos the command lagged by 3 samples, plus noise."""
    k = np.arange(n)
    t = k / FS
    cmd = 0.003 * np.sin(np.pi * t / t[-1]) ** 2 * np.sin(2 * np.pi * (1 + 4 * t) * t)
    pos = np.r_[np.zeros(3), cmd[:-3]] + 1e-6 * np.random.default_rng(1).standard_normal(n)
    w = RecordWriter(path, ["t", "table_cmd", "table_pos"], ["s", "m", "m"], FS, {"rig": "twin:table"},
                     flush_period=FLUSH)
    for j in range(n):
        w.append([t[j], cmd[j], pos[j]])
    if close:
        w.close({"tripped": False})
    return cmd, pos


def _chunk_offsets(data, kind=b"DATA"):
    """Offsets of every chunk of ``kind`` (walking the framing)."""
    import struct

    out, pos = [], 12
    while pos < len(data):
        k, length = struct.unpack_from("<4sI", data, pos)
        if k == kind:
            out.append(pos)
        pos += 8 + length + 4
    return out


def _damage(path, chunks):
    """Flip one payload byte in each of the data chunks numbered ``chunks`` (0-based)."""
    data = bytearray(path.read_bytes())
    offsets = _chunk_offsets(bytes(data))
    for c in chunks:
        data[offsets[c] + 8 + 8 + 17] ^= 0x40
    path.write_bytes(bytes(data))
    return offsets


@pytest.fixture
def damaged(tmp_path):
    """A 4 s record whose chunks 30..33 (samples 1500..1699) are corrupt: the 52 % case of issue 14 had
    everything after the first bad chunk dropped; here only those 200 samples are lost."""
    path = tmp_path / "r.rec"
    cmd, pos = _write(path)
    offsets = _damage(path, [30, 31, 32, 33])
    return path, cmd, pos, offsets


def test_the_reader_says_where_and_how_much(damaged):
    path, cmd, pos, offsets = damaged
    rec = read_record(path)
    assert rec.partial and rec.closed and not rec.truncated and rec.samples == N
    (d,) = rec.damage  # four adjacent corrupt chunks are one damaged span
    assert d["offset"] == offsets[30] and d["bytes"] == offsets[34] - offsets[30]
    assert (d["first_sample"], d["samples"], d["exact"], d["tail"]) == (1500, 200, True, False)
    assert d["t"] == pytest.approx(1.5) and d["seconds"] == pytest.approx(0.2)
    assert rec.lost_samples == 200 and rec.read_fraction == pytest.approx(0.95)
    got = np.frombuffer(rec.channels["table_cmd"], dtype=float)
    assert np.all(np.isnan(got[1500:1700]))
    np.testing.assert_array_equal(got[:1500], cmd[:1500])
    np.testing.assert_array_equal(got[1700:], cmd[1700:])  # recovered after the damage, at their own times
    assert rec.damage_text() == (f"{path}: damaged record: 1 damaged span, first at byte {offsets[30]} "
                                 f"(t = 1.500 s); 200 samples (0.200 s, 5.0 % of the run) lost, the lost samples "
                                 f"inside the record read as NaN")
    with pytest.raises(RecordError, match=r"r\.rec: damaged record.*refused \(strict\)"):
        read_record(path, strict=True)


def test_a_corrupt_tail_is_counted_from_the_summary_or_estimated(tmp_path):
    path = tmp_path / "tail.rec"
    _write(path)
    data = bytearray(path.read_bytes())
    last = _chunk_offsets(bytes(data))[-1]
    data[last + 30] ^= 1  # the last data chunk (samples 3950..3999), the summary after it intact
    path.write_bytes(bytes(data))
    rec = read_record(path)
    (d,) = rec.damage
    assert rec.closed and d["tail"] and d["exact"] and d["samples"] == 50 and d["first_sample"] == 3950
    assert rec.samples == 3950 and rec.written_samples == 4000
    cut = tmp_path / "cut.rec"  # a crash mid-chunk: no summary, the loss estimated from the bytes left
    cut.write_bytes(bytes(path.read_bytes())[:last + 100])
    rec = read_record(cut)
    (d,) = rec.damage
    assert rec.truncated and not rec.closed and d["tail"] and not d["exact"]
    assert d["samples"] == math.ceil(100 / 24) and "about 5 samples" in rec.damage_text()


def test_a_record_cut_at_a_chunk_boundary_is_not_damaged_but_not_closed(tmp_path):
    path = tmp_path / "r.rec"
    _write(path, close=False)
    rec = read_record(path)
    assert not rec.partial and not rec.closed and rec.damage == [] and rec.damage_text() == ""


@pytest.mark.parametrize("header, fragment", [
    ({"fs": float("nan")}, "header fs: expected a finite positive number of Hz, found nan"),
    ({"fs": -1000.0}, "header fs: expected a finite positive number"),
    ({"fs": True}, "header fs: expected a finite positive number of Hz, found True"),
    ({"channels": ["a", "a", "b"]}, "header channels: expected a list of distinct names"),
    ({"units": ["s"]}, "header units: expected 3 unit strings"),
    ({"metadata": [1]}, "header metadata: expected a JSON object"),
])
def test_a_header_that_checks_but_says_nonsense_is_refused(tmp_path, header, fragment):
    """The CRC says the header is as written; what it says must still make sense (fs = NaN is not a rate)."""
    import struct
    import zlib

    path = tmp_path / "h.rec"
    _write(path, n=100)
    data = path.read_bytes()
    (length,) = struct.unpack_from("<I", data, 16)
    head = json.loads(data[20:20 + length])
    head.update(header)
    payload = json.dumps(head).encode()
    chunk = b"HEAD" + struct.pack("<I", len(payload)) + payload + struct.pack("<I", zlib.crc32(b"HEAD" + payload))
    path.write_bytes(data[:12] + chunk + data[20 + length + 4:])
    with pytest.raises(RecordError) as info:
        read_record(path)
    assert fragment in str(info.value) and "h.rec" in str(info.value)


# ------------------------------------------------------------- the design side ---


def test_load_record_keeps_the_longest_intact_run_and_warns(damaged):
    path, cmd, pos, _ = damaged
    with pytest.warns(RecordDamageWarning, match="kept samples 1700 to 4000 .57.5 %, the longest intact run"):
        rec = load_record(path)
    assert rec.partial and rec.n == 2300 and rec.t0 == pytest.approx(1.7)
    np.testing.assert_array_equal(rec["table_cmd"], cmd[1700:])
    assert rec.metadata["damage"]["kept"] == [1700, 4000] and rec.metadata["damage"]["read_fraction"] == 0.95
    assert rec.damage[0]["samples"] == 200 and rec.select(["table_pos"]).damage == rec.damage
    with pytest.raises(DesignRecordError, match="refused"):
        load_record(path, strict=True)


def test_an_intact_record_is_not_partial(tmp_path):
    path = tmp_path / "ok.rec"
    cmd, _ = _write(path, n=500)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rec = load_record(path)
    assert not rec.partial and rec.damage == [] and "damage" not in rec.metadata
    np.testing.assert_array_equal(rec["table_cmd"], cmd)


def _one_warning_line(err, prog):
    lines = [ln for ln in err.strip().splitlines() if "warning" in ln]
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: warning: ") and "damaged record" in lines[0], err
    return lines[0]


def test_rths_frf_states_the_damage_once_and_strict_refuses(damaged, tmp_path, capsys):
    path, _, _, _ = damaged
    out = tmp_path / "frf.json"
    argv = ["frf", str(path), "--input", "table_cmd", "--output", "table_pos", "--nperseg", "512", "-o", str(out)]
    assert rths_main(argv) == 0
    line = _one_warning_line(capsys.readouterr().err, "rths frf")
    assert "200 samples (0.200 s, 5.0 % of the run) lost" in line and "kept samples 1700 to 4000" in line
    assert out.exists()
    out.unlink()
    assert rths_main(argv + ["--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rths frf: error: ") and "refused (strict)" in err[0]
    assert not out.exists()


@pytest.mark.parametrize("argv", [
    ["evaluate", "{rec}", "--reference", "{ok}"],
    ["bundle", "--realization", "1", "--building", "{building}", "--split", "1", "--delays-from", "{rec}",
     "-o", "{out}"],
    ["cart", "{rec}", "--mass", "0.65", "-o", "{out}"],
    ["run", "--excitation", "{rec}", "--rig", "twin:table", "-o", "{out}"],
])
def test_the_other_record_readers_refuse_with_strict(damaged, tmp_path, capsys, argv):
    path, _, _, _ = damaged
    ok = tmp_path / "ok.rec"
    _write(ok, n=500)
    building = tmp_path / "b.json"
    from rths_design.sysid.building import ShearBuilding

    ShearBuilding(np.array([2.5, 2.3]), np.array([1200.0, 1100.0]), np.array([1.2, 1.1])).to_json(building)
    out = tmp_path / "bundle.json"
    args = [a.format(rec=path, ok=ok, building=building, out=out) for a in argv] + ["--strict"]
    assert rths_main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "damaged record" in err[0] and "refused (strict)" in err[0], err
    assert not out.exists()


def test_evaluate_refuses_a_damaged_record_whose_intact_run_is_not_its_start(damaged, tmp_path, capsys):
    path, _, _, _ = damaged
    assert rths_main(["evaluate", str(path), "--reference", str(path)]) == 2
    err = capsys.readouterr().err
    assert "evaluate compares whole runs" in err and "starts at sample 1700" in err


# ------------------------------------------------------------- replaying a record ---


def test_a_damaged_record_replays_its_intact_start_with_a_warning(damaged):
    path, cmd, _, _ = damaged
    with pytest.warns(RecordDamageWarning, match="replaying its intact start, samples 0 to 1500"):
        command = load_command(path)
    assert command.table_cmd == cmd[:1500].tolist()
    with pytest.raises(CommandError, match="refused"):
        load_command(path, strict=True)


def test_rths_runtime_run_strict_refuses_a_damaged_replay_before_anything_moves(damaged, tmp_path, capsys):
    path, _, _, _ = damaged
    out = tmp_path / "replay.rec"
    assert runtime_main(["run", "--rig", "twin:table", "--command", str(path), "-o", str(out), "--strict"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "refused (strict)" in err[0] and not out.exists()


def test_rths_runtime_run_replays_the_intact_start_and_says_so_once(damaged, tmp_path, capsys):
    path, cmd, _, _ = damaged
    out = tmp_path / "replay.rec"
    assert runtime_main(["run", "--rig", "twin:table", "--command", str(path), "-o", str(out)]) == 0
    line = _one_warning_line(capsys.readouterr().err, "rths_runtime run")
    assert "replaying its intact start, samples 0 to 1500 (37.5 %)" in line
    replay = load_record(out)
    assert replay.n == 1500
    np.testing.assert_array_equal(replay["table_cmd"], cmd[:1500])
