"""Crash-safe records: round trip, truncated tails, bad files, and SIGKILL mid-run."""

from __future__ import annotations

import math
import mmap
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from array import array
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rths_runtime.log import MAGIC, MAX_FLUSH_PERIOD, RecordError, RecordWriter, read_record

REPO = Path(__file__).resolve().parents[1]


def _write(path, n, fs=1000.0, channels=("t", "table_pos", "ai0"), flush_period=0.05, close=True):
    w = RecordWriter(path, channels, ["s", "m", "V"][: len(channels)], fs, {"configuration": "full", "seed": 3},
                     flush_period=flush_period)
    for k in range(n):
        w.append([k / fs, 1e-3 * k, -float(k)][: len(channels)])
        if k == n // 2:
            w.event(k / fs, "interlock", "table_stroke: test", value=0.07, limit=0.0742)
    if close:
        w.close({"tripped": False})
    return w


def test_round_trip_columns_events_summary(tmp_path):
    path = tmp_path / "run.rec"
    _write(path, 1234)
    rec = read_record(path)
    assert rec.closed and not rec.truncated
    assert rec.samples == 1234 and rec.fs == 1000.0
    assert rec.units == {"t": "s", "table_pos": "m", "ai0": "V"}
    assert rec.metadata == {"configuration": "full", "seed": 3}
    assert isinstance(rec.channels["t"], array)
    assert list(rec.channels["ai0"]) == [-float(k) for k in range(1234)]
    assert rec.channels["table_pos"][1000] == pytest.approx(1.0)
    assert rec.t()[617] == pytest.approx(0.617)
    assert [e["kind"] for e in rec.events] == ["interlock"]
    assert rec.events[0]["t"] == pytest.approx(0.617) and rec.events[0]["limit"] == 0.0742
    assert rec.summary == {"tripped": False, "samples": 1234}


def test_nonfinite_samples_survive(tmp_path):
    w = RecordWriter(tmp_path / "n.rec", ["a"], ["1"], 10.0)
    for v in (math.nan, math.inf, -math.inf, 1.5):
        w.append([v])
    w.close()
    a = read_record(tmp_path / "n.rec").channels["a"]
    assert math.isnan(a[0]) and a[1] == math.inf and a[2] == -math.inf and a[3] == 1.5


@settings(max_examples=40, deadline=None)
@given(cut=st.integers(min_value=0, max_value=10**6))
def test_any_truncation_reads_a_prefix(tmp_path_factory, cut):
    """Cutting the file anywhere after the header leaves a readable prefix of the samples."""
    d = tmp_path_factory.mktemp("trunc")
    full = d / "full.rec"
    _write(full, 700, flush_period=0.01)
    data = full.read_bytes()
    head_end = data.index(b"DATA")  # preamble + header chunk
    cut = head_end + cut % (len(data) - head_end + 1)
    part = d / "part.rec"
    part.write_bytes(data[:cut])
    rec = read_record(part)
    assert rec.closed == (cut == len(data))
    ends = _chunk_ends(data)
    assert rec.truncated == (cut not in ends)
    n = rec.samples
    # whole chunks only: the samples of the last complete chunk before the cut
    assert n == max(count for end, count in ends.items() if end <= cut)
    assert list(rec.channels["ai0"]) == [-float(k) for k in range(n)]


def _chunk_ends(data):
    """Map the byte offset after each chunk to the samples complete at that point."""
    ends, pos, samples = {12: 0}, 12, 0
    while pos < len(data):
        kind, length = struct.unpack_from("<4sI", data, pos)
        if kind == b"DATA":
            samples += (length - 8) // (8 * 3)
        pos += 8 + length + 4
        ends[pos] = samples
    return ends


def test_corrupt_chunk_is_reported_and_the_chunks_after_it_recovered(tmp_path):
    """A CRC error mid-record loses that chunk only (its samples NaN, their times kept), and says so."""
    path = tmp_path / "c.rec"
    _write(path, 300, flush_period=0.05)
    data = bytearray(path.read_bytes())
    second = data.index(b"DATA", data.index(b"DATA") + 4)
    data[second + 40] ^= 0xFF  # flip bits inside the second data chunk's payload (samples 50..99)
    path.write_bytes(bytes(data))
    rec = read_record(path)
    assert rec.samples == 300 and rec.closed and not rec.truncated and rec.partial
    (d,) = rec.damage
    assert d["offset"] == second and d["first_sample"] == 50 and d["samples"] == 50 and d["exact"]
    assert d["t"] == pytest.approx(0.050) and d["seconds"] == pytest.approx(0.050) and not d["tail"]
    ai0 = rec.channels["ai0"]
    assert all(math.isnan(v) for v in ai0[50:100])
    assert list(ai0[:50]) + list(ai0[100:]) == [-float(k) for k in range(50)] + [-float(k) for k in range(100, 300)]
    assert rec.read_fraction == pytest.approx(250 / 300)
    text = rec.damage_text()
    assert f"byte {second}" in text and "50 samples (0.050 s, 16.7 % of the run) lost" in text and "c.rec" in text
    with pytest.raises(RecordError, match="damaged record.*refused"):
        read_record(path, strict=True)


def test_bad_files_name_the_file(tmp_path):
    missing = tmp_path / "missing.rec"
    with pytest.raises(RecordError, match="missing.rec: cannot read"):
        read_record(missing)
    text = tmp_path / "text.rec"
    text.write_text("t,table_pos\n0,0\n")
    with pytest.raises(RecordError, match="text.rec: not an rths record"):
        read_record(text)
    future = tmp_path / "future.rec"
    future.write_bytes(MAGIC + struct.pack("<I", 99))
    with pytest.raises(RecordError, match="version 99"):
        read_record(future)
    headless = tmp_path / "headless.rec"
    headless.write_bytes(MAGIC + struct.pack("<I", 1) + b"HEA")
    with pytest.raises(RecordError, match="header missing"):
        read_record(headless)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"channels": []}, "channels must not be empty"),
        ({"channels": ["a", "a"], "units": ["m", "m"]}, "duplicate"),
        ({"units": ["m"]}, "1 units for 2 channels"),
        ({"fs": 0.0}, "fs must be"),
        ({"fs": math.nan}, "fs must be"),
        ({"flush_period": 0.5}, "flush_period"),
        ({"metadata": {"x": object()}}, None),
    ],
)
def test_bad_writer_parameters(tmp_path, kwargs, match):
    args = {"channels": ["a", "b"], "units": ["m", "V"], "fs": 100.0}
    args.update(kwargs)
    if match is None:  # arbitrary objects are stored as their str: metadata never blocks a run
        RecordWriter(tmp_path / "w.rec", **args).close()
        assert "object" in read_record(tmp_path / "w.rec").metadata["x"]
        return
    with pytest.raises(RecordError, match=match):
        RecordWriter(tmp_path / "w.rec", **args)


def test_append_checks_width(tmp_path):
    w = RecordWriter(tmp_path / "w.rec", ["a", "b"], ["m", "V"], 100.0)
    with pytest.raises(RecordError, match="1 values for 2 channels"):
        w.append([1.0])
    w.close()


def test_flush_bound_without_close(tmp_path):
    """Without close, at most flush_period * fs samples are still in memory."""
    fs = 1000.0
    path = tmp_path / "open.rec"
    w = _write(path, 1234, fs=fs, flush_period=MAX_FLUSH_PERIOD, close=False)
    rec = read_record(path)
    assert not rec.closed
    assert 0 <= w.samples - rec.samples <= MAX_FLUSH_PERIOD * fs
    w.close()


_CHILD = textwrap.dedent(
    """
    import mmap, os, struct, sys, time
    from rths_runtime.log import RecordWriter
    path, progress, fs = sys.argv[1], sys.argv[2], float(sys.argv[3])
    fd = os.open(progress, os.O_RDWR)
    mm = mmap.mmap(fd, 8)
    w = RecordWriter(path, ["k", "t"], ["1", "s"], fs, {"test": "sigkill"}, flush_period=0.1)
    row = [0.0, 0.0]
    t0 = time.perf_counter()
    k = 0
    while True:
        # paced schedule: sample k is appended at t0 + k / fs
        while time.perf_counter() < t0 + k / fs:
            time.sleep(0.0002)
        row[0] = float(k)
        row[1] = k / fs
        w.append(row)
        k += 1
        mm[:8] = struct.pack("<q", k)  # samples appended so far; shared pages survive SIGKILL
    """
)


@pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs SIGKILL (POSIX)")
def test_sigkill_loses_at_most_100_ms(tmp_path):
    fs = 1000.0
    path = tmp_path / "killed.rec"
    progress = tmp_path / "progress"
    progress.write_bytes(b"\0" * 8)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    child = subprocess.Popen([sys.executable, "-c", _CHILD, str(path), str(progress), str(fs)], env=env)
    try:
        deadline = time.monotonic() + 20.0
        with open(progress, "r+b") as f:
            mm = mmap.mmap(f.fileno(), 8)
            while struct.unpack("<q", mm[:8])[0] < 1.2 * fs and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.037)  # kill at an arbitrary phase of the flush cycle
            os.kill(child.pid, signal.SIGKILL)
            child.wait(timeout=10)
            appended = struct.unpack("<q", mm[:8])[0]
            mm.close()
    finally:
        if child.poll() is None:
            child.kill()
    assert child.returncode == -signal.SIGKILL
    assert appended >= 1.2 * fs, "child did not reach 1.2 s of samples"
    rec = read_record(path)
    assert not rec.closed and rec.summary is None
    assert rec.metadata == {"test": "sigkill"}
    lost = appended - rec.samples
    # the child may be killed between append and the progress store: one sample of slack
    assert -1 <= lost <= MAX_FLUSH_PERIOD * fs, f"lost {lost} samples ({lost / fs * 1e3:.1f} ms)"
    assert list(rec.channels["k"]) == [float(k) for k in range(rec.samples)]


def test_append_after_close_is_refused_not_lost(tmp_path):
    from rths_runtime.log import RecordError, RecordWriter

    w = RecordWriter(tmp_path / "r.rec", ["a"], ["m"], 1000.0)
    w.append([1.0])
    w.close()
    with pytest.raises(RecordError, match="record is closed"):
        w.append([2.0])
