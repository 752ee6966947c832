"""Records: round trips through every writable format, the readers' conventions, and bad input."""

import struct

import numpy as np
import pytest
import scipy.io
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from rths_design.errors import InputError
from rths_design.io import Record, RecordError, load_record, save_record


def _record(n=257, fs=1000.0, t0=0.0, seed=1):
    rng = np.random.default_rng(seed)
    return Record(
        fs,
        {"table_cmd": rng.normal(size=n) * 1e-3, "table_acc": rng.normal(size=n)},
        {"table_cmd": "m", "table_acc": "m/s^2"},
        {"excitation": {"kind": "blwn", "seed": 3}, "note": "x"},
        [{"t": 0.1, "kind": "mark", "message": "hello"}],
        t0,
    )


def _one_line_naming(exc_info, path):
    message = str(exc_info.value)
    assert "\n" not in message
    assert str(path) in message
    return message


@pytest.mark.parametrize("suffix", [".csv", ".npz", ".mat"])
def test_round_trip_keeps_samples_rate_units_metadata(tmp_path, suffix):
    rec = _record(t0=0.25)
    path = save_record(rec, tmp_path / f"r{suffix}")
    back = load_record(path)
    assert back.fs == pytest.approx(rec.fs, rel=1e-12)
    assert back.t0 == pytest.approx(rec.t0, abs=1e-12)
    assert set(back.channels) == set(rec.channels)
    for name in rec.channels:
        np.testing.assert_array_equal(back.channels[name], rec.channels[name])
        assert back.units[name] == rec.units[name]
        assert back.channels[name].dtype == np.float64
    assert back.metadata["excitation"] == rec.metadata["excitation"]
    assert back.events == rec.events
    np.testing.assert_allclose(back.t, rec.t, rtol=0, atol=1e-12)
    assert back.metadata["source"] == str(path)
    copy = load_record(save_record(back, tmp_path / f"copy{suffix}"))
    assert copy.metadata["source"] == str(tmp_path / f"copy{suffix}")


@settings(max_examples=25, deadline=None)
@given(
    values=hnp.arrays(np.float64, st.integers(2, 40), elements=st.floats(-1e6, 1e6, allow_nan=False)),
    fs=st.sampled_from([1.0, 100.0, 512.0, 1000.0, 2000.0]),
    suffix=st.sampled_from([".csv", ".npz"]),
)
def test_round_trip_property(tmp_path_factory, values, fs, suffix):
    path = tmp_path_factory.mktemp("rt") / f"p{suffix}"
    save_record(Record(fs, {"x": values}, {"x": "m"}), path)
    back = load_record(path)
    np.testing.assert_array_equal(back.channels["x"], values)
    assert back.fs == pytest.approx(fs, rel=1e-9)


def test_csv_fs_comment_without_time_column(tmp_path):
    path = tmp_path / "a.csv"
    path.write_text("# fs: 200\n# operator: \"me\"\na [m],b\n1,2\n3,4\n5,6\n")
    rec = load_record(path)
    assert rec.fs == 200.0
    np.testing.assert_array_equal(rec.t, [0.0, 0.005, 0.01])
    np.testing.assert_array_equal(rec["a"], [1, 3, 5])
    assert rec.units == {"a": "m", "b": ""}
    assert rec.metadata["operator"] == "me"


def test_csv_time_column_gives_rate_and_start(tmp_path):
    path = tmp_path / "a.csv"
    path.write_text("Time,x\n2.0,1\n2.5,2\n3.0,3\n")
    rec = load_record(path)
    assert rec.fs == pytest.approx(2.0)
    assert rec.t0 == pytest.approx(2.0)
    assert list(rec.channels) == ["x"]


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("t,x,y\n0,1,2\n0.1,,3\n", "line 3, column 'x': missing value"),
        ("t,x,y\n0,1,2\n0.1,1,abc\n", "line 3, column 'y': 'abc' is not a number"),
        ("t,x\n0,1\n0.1,1,5\n", "line 3: 3 fields, header has 2"),
        ("x,y\n0,1\n1,2\n", "no time column"),
        ("t,x\n0,1\n0.1,2\n0.3,3\n", "non-uniform time"),
        ("# fs: 100\n", "empty file"),
        ("t,x\n", "no data rows"),
        ("# fs: 10\nt,x\n0,1\n0.01,2\n", "declares"),
    ],
)
def test_csv_bad_input_one_line_naming_file(tmp_path, text, fragment):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        load_record(path)
    assert fragment in _one_line_naming(info, path)


def test_empty_file_and_unknown_extension(tmp_path):
    empty = tmp_path / "e.csv"
    empty.write_bytes(b"")
    with pytest.raises(RecordError, match="empty file") as info:
        load_record(empty)
    _one_line_naming(info, empty)
    odd = tmp_path / "r.xyz"
    odd.write_text("1,2\n")
    with pytest.raises(RecordError, match="unknown record extension '.xyz'"):
        load_record(odd)
    with pytest.raises(RecordError, match="unknown record extension"):
        save_record(_record(), tmp_path / "r.xyz")
    with pytest.raises(RecordError, match="no such file"):
        load_record(tmp_path / "missing.csv")


def test_unknown_channel_lists_available(tmp_path):
    path = save_record(_record(), tmp_path / "r.npz")
    with pytest.raises(RecordError) as info:
        load_record(path, channels=["floor1_acc"])
    message = _one_line_naming(info, path)
    assert "'floor1_acc'" in message and "table_cmd" in message and "table_acc" in message
    rec = load_record(path, channels=["table_acc"])
    assert list(rec.channels) == ["table_acc"]
    with pytest.raises(RecordError, match="available: table_acc"):
        rec.channel("table_cmd")


def test_unequal_lengths_rejected():
    with pytest.raises(RecordError, match="unequal lengths"):
        Record(100.0, {"a": np.zeros(3), "b": np.zeros(4)})


# --------------------------------------------------------------------- .mat ---


def test_mat_quarc_to_file_matrix_with_mapping(tmp_path):
    fs, n = 500.0, 100
    t = np.arange(n) / fs
    rows = np.vstack([t, np.sin(t), np.cos(t)])  # QuaRC "To File": row 1 time, then one row per signal
    path = tmp_path / "quarc.mat"
    scipy.io.savemat(path, {"data": rows})
    rec = load_record(path, mapping={"data": ["table_cmd", "table_pos"]})
    assert rec.fs == pytest.approx(fs)
    np.testing.assert_allclose(rec["table_cmd"], np.sin(t))
    np.testing.assert_allclose(rec["table_pos"], np.cos(t))
    default = load_record(path)
    assert list(default.channels) == ["data_1", "data_2"]
    with pytest.raises(RecordError, match="needs 2 channel names"):
        load_record(path, mapping={"data": ["only_one"]})


def test_mat_plain_variables_and_struct(tmp_path):
    t = np.arange(50) / 100.0
    plain = tmp_path / "plain.mat"
    scipy.io.savemat(plain, {"time": t, "x": 2 * t, "y": 3 * t})
    rec = load_record(plain, mapping={"x": "table_cmd"})
    assert rec.fs == pytest.approx(100.0)
    np.testing.assert_allclose(rec["table_cmd"], 2 * t)
    np.testing.assert_allclose(rec["y"], 3 * t)
    packed = tmp_path / "struct.mat"
    scipy.io.savemat(packed, {"run": {"t": t, "a": np.cos(t)}})
    rec = load_record(packed)
    np.testing.assert_allclose(rec["a"], np.cos(t))


@pytest.mark.parametrize(
    "variables, fragment",
    [
        ({"x": np.arange(5.0), "y": np.arange(5.0)}, "no time"),
        ({"t": np.arange(5.0), "x": np.arange(5.0), "y": np.arange(4.0)}, "unequal lengths"),
        ({"t": np.array([0, 0.1, 0.3, 0.4]), "x": np.arange(4.0)}, "non-uniform time"),
    ],
)
def test_mat_bad_input(tmp_path, variables, fragment):
    path = tmp_path / "bad.mat"
    scipy.io.savemat(path, variables)
    with pytest.raises(RecordError) as info:
        load_record(path)
    assert fragment in _one_line_naming(info, path)


def test_mat_v73_is_reported_unsupported(tmp_path):
    # A v7.3 file is HDF5 behind a MATLAB header whose version field is 0x0200.
    path = tmp_path / "v73.mat"
    header = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Sat Dec 12 2026 HDF5 schema 1.00 ."
    path.write_bytes(header.ljust(116, b" ") + b"\0" * 8 + struct.pack("<H", 0x0200) + b"IM" + b"\0" * 512)
    with pytest.raises(RecordError) as info:
        load_record(path)
    assert "v7.3 (HDF5) files are unsupported" in _one_line_naming(info, path)


# ------------------------------------------------------------------- native ---


def test_native_record_read_through_runtime_reader(tmp_path):
    from rths_runtime.log import RecordWriter

    path = tmp_path / "run.rec"
    fs = 1000.0
    k = np.arange(300)
    samples = np.column_stack([0.5 + k / fs, k * 1e-4, np.sin(k / 10)])
    with RecordWriter(path, ["t", "table_cmd", "table_acc"], ["s", "m", "m/s^2"], fs, {"rig": "twin:table"}) as writer:
        for row in samples:
            writer.append(list(row))
        writer.event(0.1, "note", "halfway")
    rec = load_record(path)
    assert rec.fs == fs
    np.testing.assert_array_equal(rec["table_cmd"], samples[:, 1])
    np.testing.assert_array_equal(rec["table_acc"], samples[:, 2])
    assert "t" not in rec.channels and rec.t0 == 0.5  # the runtime's time channel becomes Record.t
    assert rec.units == {"table_cmd": "m", "table_acc": "m/s^2"}
    assert rec.metadata["rig"] == "twin:table" and rec.metadata["closed"] is True
    assert rec.events[0]["message"] == "halfway"
    # Same bytes under another name: recognized by content, not extension.
    other = tmp_path / "run.bin"
    other.write_bytes(path.read_bytes())
    assert load_record(other).n == 300


def test_native_record_with_torn_tail_keeps_complete_chunks(tmp_path):
    from rths_runtime.log import RecordWriter

    path = tmp_path / "torn.rec"
    writer = RecordWriter(path, ["x"], ["m"], 100.0, flush_period=0.05)
    for k in range(20):
        writer.append([float(k)])
    writer.flush()
    data = path.read_bytes()  # what a crash right now would leave, before the summary chunk
    writer.close()
    path.write_bytes(data + b"DATA\xff\xff")  # plus a chunk cut short
    from rths_runtime.log import RecordDamageWarning

    with pytest.warns(RecordDamageWarning, match="torn.rec: damaged record: 1 damaged span, first at byte"):
        rec = load_record(path)
    np.testing.assert_array_equal(rec["x"], np.arange(20.0))
    assert rec.metadata["closed"] is False and rec.metadata["truncated"] is True
    assert rec.partial and rec.damage[0]["tail"] and rec.damage[0]["first_sample"] == 20


def test_mat_simulink_structure_with_time(tmp_path):
    t = np.arange(40) / 1000.0
    # A 1x2 struct array, as Simulink's To Workspace block writes it (a structured array for savemat).
    signals = np.zeros((1, 2), dtype=[("values", object), ("label", object), ("dimensions", object)])
    signals[0, 0] = (np.sin(t).reshape(-1, 1), "table_cmd", 1.0)
    signals[0, 1] = (np.column_stack([t, 2 * t]), "", 2.0)
    path = tmp_path / "sim.mat"
    scipy.io.savemat(path, {"logs": {"time": t, "signals": signals, "blockName": "model/To Workspace"}})
    rec = load_record(path)
    assert rec.fs == pytest.approx(1000.0)
    np.testing.assert_allclose(rec["table_cmd"], np.sin(t))
    np.testing.assert_allclose(rec["signals_3"], 2 * t)
