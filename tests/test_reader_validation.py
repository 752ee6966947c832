"""Every file reader validates what it reads (finite, in range, consistent grids and units): the cases of
issue 14 (``fs = NaN`` in a record, negative frequency grids and coherence 7 in an FRF file, ``true`` where a
number belongs) refused in one line naming the file, by the reader itself, whatever calls it."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.io

from rths_design.errors import RthsError
from rths_design.io import Record, load_ground_motion, load_record, save_record
from rths_runtime.errors import RuntimeFault
from rths_runtime.loops.command import load_command

FS = 1000.0


def _refused(call, path, fragment):
    with pytest.raises((RthsError, RuntimeFault)) as info:
        call(path)
    text = str(info.value)
    assert path.name in text and fragment in text and "\n" not in text, text
    return text


def _npz(path, **arrays):
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("fs, fragment", [(np.nan, "nan"), (np.inf, "inf"), (-FS, "-1000"), (0.0, "0")])
@pytest.mark.parametrize("reader", [load_record, load_command], ids=["load_record", "load_command"])
def test_an_npz_rate_that_is_not_a_rate_is_refused(tmp_path, reader, fs, fragment):
    path = _npz(tmp_path / "c.npz", table_cmd=np.zeros(10), fs=np.float64(fs))
    _refused(reader, path, fragment)


@pytest.mark.parametrize("line", ["# fs: nan", "# fs: inf", "# fs: -5", "# fs: 0"])
def test_a_csv_rate_that_is_not_a_rate_is_refused(tmp_path, line):
    path = tmp_path / "r.csv"
    path.write_text(f"{line}\ntable_cmd [m]\n0\n0.001\n")
    _refused(load_record, path, "fs")


def test_a_mat_rate_that_is_not_a_rate_is_refused(tmp_path):
    path = tmp_path / "r.mat"
    scipy.io.savemat(path, {"table_cmd": np.zeros((5, 1)), "fs": np.float64(np.nan)})
    _refused(load_record, path, "fs")


@pytest.mark.parametrize("row", ["0.02 inf", "0.02 nan", "inf 0.1"])
def test_a_two_column_motion_with_a_non_finite_value_is_refused(tmp_path, row):
    path = tmp_path / "m.txt"
    path.write_text("0.00 0.0\n0.01 0.1\n" + row + "\n0.03 0.0\n")
    _refused(load_ground_motion, path, "expected finite t and a")


def _frf_file(tmp_path, **change):
    from rths_design.sysid.frf import FRF

    f = np.linspace(0.5, 50.0, 20)
    d = FRF(f, 1.0 / (1 + 1j * f / 10.0), np.full(20, 0.9), None, "table_cmd", ["table_pos"], fs=FS).to_dict()
    d.update(change)
    path = tmp_path / "frf.json"
    path.write_text(json.dumps(d))
    return path


@pytest.mark.parametrize("change, fragment", [
    ({"freq": list(np.linspace(-5.0, 50.0, 20))}, "freq: expected finite frequencies > 0 Hz"),
    ({"freq": list(np.linspace(50.0, 0.5, 20))}, "strictly increasing"),
    ({"coherence": [[7.0] + [0.9] * 19]}, "coherence: expected values in [0, 1], found 7"),
    ({"freq": list(np.linspace(0.5, 900.0, 20))}, "up to the Nyquist frequency 500 Hz"),
])
def test_the_frf_reader_refuses_grids_and_values_no_estimator_gives(tmp_path, change, fragment):
    from rths_design.sysid.frf import FRF

    _refused(lambda p: FRF.from_json(p), _frf_file(tmp_path, **change), fragment)


@pytest.mark.parametrize("content", ["[1, 2]", '"mass"', "7", "null"])
def test_a_cart_drive_that_is_not_an_object_is_refused_by_both_readers(tmp_path, content):
    from rths_design.sysid.cart import CartDriveModel
    from rths_runtime.cli import load_cart_drive

    path = tmp_path / "cart.json"
    path.write_text(content)
    _refused(load_cart_drive, path, "not an rths cart drive model")
    _refused(CartDriveModel.from_json, path, "cart")


def test_a_cart_drive_with_true_as_a_number_is_refused(tmp_path):
    from rths_runtime.cli import CART_DRIVE_SCHEMA, load_cart_drive

    path = tmp_path / "cart.json"
    path.write_text(json.dumps({"schema": CART_DRIVE_SCHEMA, "mass": True, "force_per_volt": 1.7, "back_emf": 4.5,
                                "viscous": 3.0, "coulomb": 0.4}))
    _refused(load_cart_drive, path, "mass must be a finite number, got True")


def test_a_record_written_with_fs_nan_cannot_even_be_written():
    with pytest.raises(RthsError, match="fs must be a positive number"):
        save_record(Record(np.nan, {"x": np.zeros(3)}), "x.npz")


# ------------------------------------------------- what the fuzzer found (kept as regressions) ---


def test_a_mat_file_with_a_corrupt_type_tag_is_refused_not_a_crash(tmp_path):
    """scipy 1.17's loadmat dies of a segmentation fault on this file; the tag walk refuses it first."""
    path = save_record(Record(FS, {"table_cmd": np.zeros(8)}, {"table_cmd": "m"}, {"note": "fuzz"}), tmp_path / "r.mat")
    data = bytearray(path.read_bytes())
    name = data.index(b"metadata_json")
    tag = name + 16  # the element after the 13-byte name, padded to 16: the JSON text's type and size
    assert data[tag] == 16  # miUTF8
    data[tag + 1] = 1  # type 16 -> 272, no MAT type (scipy.io.loadmat of this file: SIGSEGV, checked by hand)
    path.write_bytes(bytes(data))
    text = _refused(load_record, path, "damaged MATLAB file")
    assert f"byte {tag}" in text and "type 272" in text


@pytest.mark.parametrize("cut", [10, 100, 400, -30, -1])
@pytest.mark.parametrize("reader", [load_record, load_command], ids=["load_record", "load_command"])
def test_a_truncated_npz_is_one_line(tmp_path, reader, cut):
    good = _npz(tmp_path / "good.npz", table_cmd=np.zeros(50), fs=np.float64(FS))
    path = tmp_path / "cut.npz"
    path.write_bytes(good.read_bytes()[:cut])
    _refused(reader, path, "npz")


def test_an_npz_member_renamed_in_the_zip_directory_is_refused(tmp_path):
    """A flipped byte in the central directory renamed __meta__.npy: its metadata would have been lost unread."""
    path = save_record(Record(FS, {"table_cmd": np.zeros(5)}, {"table_cmd": "m"}, {"excitation": {"kind": "x"}}),
                       tmp_path / "c.npz")
    data = bytearray(path.read_bytes())
    central = data.rindex(b"__meta__.npy")  # the directory's copy of the name, after the members
    data[central] ^= 1
    path.write_bytes(bytes(data))
    _refused(load_command, path, "differ")


def test_a_bundle_number_that_overflows_a_float_is_refused(tmp_path):
    from rths_runtime.bundle import filter_bundle, load_bundle, write_bundle

    spec = {"sos": [[0.5, 0.25, 0.0, 1.0, -0.25, 0.0]], "input": {"name": "table_cmd", "unit": "m"},
            "output": {"name": "table_cmd", "unit": "m"}, "provenance": {}}
    path = write_bundle(tmp_path / "b.json", filter_bundle(FS, {"table": spec}))
    path.write_text(path.read_text().replace("-0.25", "-0.25e999", 1))
    _refused(load_bundle, path, "overflows a float")
