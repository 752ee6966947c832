"""Fuzzing every file format rths reads: random truncations and byte flips of a valid file.

Each reader must either load the damaged file cleanly or raise the package's own one-line error (a
subclass of :class:`rths_design.errors.RthsError` or :class:`rths_runtime.errors.RuntimeFault`) whose
message names the file: never another exception, never a silently wrong result.  "Not silently wrong" is
checked against independent truth:

* checksummed formats (run records: CRC-32 per chunk; ``.npz``: the zip's CRC-32 per member; sealed
  filter and test bundles: SHA-256) must give the original content, or, for a run record, say it is
  partial and give the original samples wherever it claims them intact;
* formats without a checksum (CSV, MATLAB ``.mat``, the sysid JSON documents, cart drive, loop files,
  AT2 and two-column ground motions) cannot tell a changed digit from the original, so what a clean
  load gives must equal an independent decoding of the damaged bytes (``json.loads``, ``scipy.io.loadmat``,
  a token count), never something else, and satisfy the format's invariants (finite, in range).

The in-suite budget is small (``MAX_EXAMPLES`` per case).  ``RTHS_FUZZ_SECONDS=600`` turns every case into
a share of a 10-minute campaign (repeated hypothesis runs with fresh seeds until its share is spent).
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rths_design.errors import RthsError
from rths_runtime.errors import RuntimeFault, StatedWarning

FS = 1000.0
MAX_EXAMPLES = int(os.environ.get("RTHS_FUZZ_EXAMPLES", "12"))
CAMPAIGN_SECONDS = float(os.environ.get("RTHS_FUZZ_SECONDS", "0"))
G = 9.80665


@dataclass
class Format:
    """A file format: ``make(folder) -> path`` writes a valid file, ``load(path)`` reads it with the reader
    under test, ``verify(loaded, original, bad_bytes, good_bytes)`` asserts a clean load is not silently wrong."""

    make: Callable
    load: Callable
    verify: Callable
    suffix: str = ""


FORMATS: dict[str, Format] = {}


def fmt(name, make, load):
    def register(verify):
        FORMATS[name] = Format(make, load, verify)
        return verify
    return register


def _signal(n, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    return 0.004 * np.sin(np.pi * t / t[-1]) ** 2 * np.sin(2 * np.pi * 3 * t) + 1e-5 * rng.standard_normal(n) * (t > 0)


def _same(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b))))


# ------------------------------------------------------------ run records ---


def _make_rec(d):
    from rths_runtime.log import RecordWriter

    path = d / "run.rec"
    x = _signal(600)
    with RecordWriter(path, ["t", "table_cmd", "ai0"], ["s", "m", "V"], FS, {"rig": "twin:table"},
                      flush_period=0.02) as w:
        for k in range(600):
            w.append([k / FS, x[k], -float(k)])
            if k in (150, 450):
                w.event(k / FS, "note", f"at {k}", k=k)
    return path


def _load_rec_runtime(path):
    from rths_runtime.log import read_record

    return read_record(path)


@fmt("record.rec (runtime read_record)", _make_rec, _load_rec_runtime)
def _verify_rec_runtime(rec, orig, bad, good):
    assert rec.header == orig.header
    assert rec.samples <= orig.samples
    gaps = [(d["first_sample"], d["first_sample"] + d["samples"]) for d in rec.damage if not d["tail"]]
    for name, values in rec.channels.items():
        want = orig.channels[name]
        for k, v in enumerate(values):
            if any(a <= k < b for a, b in gaps):
                assert math.isnan(v), (name, k)
            else:
                assert v == want[k], (name, k, v, want[k])
    assert all(e in orig.events for e in rec.events)
    assert rec.summary in (None, orig.summary)
    if not rec.partial:  # an intact prefix: either all of it, closed, or visibly not closed
        assert rec.closed == (rec.samples == orig.samples and rec.summary == orig.summary)
        assert bad == good[:len(bad)]
    else:
        assert rec.damage_text() and rec.read_fraction < 1.0 or rec.lost_samples == 0


def _load_rec_design(path):
    from rths_design.io import load_record

    return load_record(path)


@fmt("record.rec (rths_design load_record)", _make_rec, _load_rec_design)
def _verify_rec_design(rec, orig, bad, good):
    assert rec.fs == orig.fs and set(rec.channels) == set(orig.channels)
    start = rec.metadata.get("damage", {}).get("kept", [0])[0]
    assert rec.partial == ("damage" in rec.metadata)
    assert rec.t0 == pytest.approx(orig.t0 + start / FS, abs=1e-12)
    for name in orig.channels:
        assert _same(rec[name], orig[name][start:start + rec.n]), name
    if not rec.partial and rec.n < orig.n:
        assert rec.metadata["closed"] is False


# ------------------------------------------------------------ .npz records ---


def _make_npz(d):
    from rths_design.io import Record, save_record

    return save_record(Record(FS, {"table_cmd": _signal(400)}, {"table_cmd": "m"}, {"excitation": {"kind": "x"}}),
                       d / "cmd.npz")


def _load_npz_runtime(path):
    from rths_runtime.loops.command import load_command

    return load_command(path)


@fmt("command.npz (runtime load_command)", _make_npz, _load_npz_runtime)
def _verify_npz_runtime(cmd, orig, bad, good):
    assert cmd.fs == orig.fs and cmd.table_cmd == orig.table_cmd and cmd.cart_cmd == orig.cart_cmd
    assert cmd.metadata["command"]["metadata"] == orig.metadata["command"]["metadata"]


def _load_npz_design(path):
    from rths_design.io import load_record

    return load_record(path)


@fmt("command.npz (rths_design load_record)", _make_npz, _load_npz_design)
def _verify_npz_design(rec, orig, bad, good):
    assert rec.fs == orig.fs and rec.t0 == orig.t0 and rec.units == orig.units
    assert set(rec.channels) == set(orig.channels) and all(_same(rec[n], orig[n]) for n in orig.channels)
    assert {k: v for k, v in rec.metadata.items() if k != "source"} == \
        {k: v for k, v in orig.metadata.items() if k != "source"}


# ------------------------------------------------------- CSV and .mat records ---


def _make_csv(d):
    from rths_design.io import Record, save_record

    n = 60
    return save_record(Record(FS, {"table_cmd": _signal(n), "table_acc": np.cos(np.arange(n) / 7.0)},
                              {"table_cmd": "m", "table_acc": "m/s^2"}, {"note": "fuzz"}), d / "rec.csv")


def _data_lines(text):
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    return lines[1:]  # after the header row


@fmt("record.csv (load_record)", _make_csv, _load_npz_design)
def _verify_csv(rec, orig, bad, good):
    rows = _data_lines(bad.decode("utf-8", errors="replace"))
    good_rows = _data_lines(good.decode())
    assert rec.n == len(rows)  # no row dropped or invented
    assert math.isfinite(rec.fs) and rec.fs > 0
    for name, values in rec.channels.items():
        assert np.all(np.isfinite(values)), name
    same_names = set(rec.channels) == set(orig.channels)
    for i, row in enumerate(rows):  # a row whose text is intact reads as it was written
        if same_names and i < len(good_rows) and row == good_rows[i]:
            for name in orig.channels:
                assert rec[name][i] == orig[name][i], (name, i)


def _make_mat(d):
    from rths_design.io import Record, save_record

    return save_record(Record(FS, {"table_cmd": _signal(80)}, {"table_cmd": "m"}, {"note": "fuzz"}), d / "rec.mat")


@fmt("record.mat (load_record)", _make_mat, _load_npz_design)
def _verify_mat(rec, orig, bad, good):
    import io

    import scipy.io

    raw = scipy.io.loadmat(io.BytesIO(bad), squeeze_me=False, struct_as_record=False, mat_dtype=True)
    assert math.isfinite(rec.fs) and rec.fs > 0
    for name, values in rec.channels.items():  # what the file holds, nothing else
        if name in raw:
            assert _same(values, np.asarray(raw[name], float).ravel()), name
    lengths = {v.size for v in rec.channels.values()}
    assert len(lengths) == 1


def _make_mat_compressed(d):
    import scipy.io

    path = d / "zrec.mat"
    scipy.io.savemat(path, {"table_cmd": _signal(80).reshape(-1, 1), "fs": FS, "note": "fuzz"}, do_compression=True)
    return path


@fmt("record.mat compressed (load_record)", _make_mat_compressed, _load_npz_design)
def _verify_mat_compressed(rec, orig, bad, good):
    _verify_mat(rec, orig, bad, good)


# --------------------------------------------------------------- bundles ---


def _lead_sos():
    k, wz, wp = 2 * FS, 2 * math.pi * 20.0, 2 * math.pi * 40.0
    a0 = 1 + k / wp
    return [[(1 + k / wz) / a0, (1 - k / wz) / a0, 0.0, 1.0, (1 - k / wp) / a0, 0.0]]


def _make_filter_bundle(d):
    from rths_runtime.bundle import filter_bundle, write_bundle

    spec = {"sos": _lead_sos(), "input": {"name": "table_cmd", "unit": "m"},
            "output": {"name": "table_cmd", "unit": "m"}, "provenance": {"fit": "x.json"}}
    return write_bundle(d / "comp.json", filter_bundle(FS, {"table": spec}, {"by": "fuzz"}))


def _load_filter_bundle(path):
    from rths_runtime.bundle import load_bundle

    return load_bundle(path)


@fmt("filter bundle (load_bundle)", _make_filter_bundle, _load_filter_bundle)
def _verify_filter_bundle(b, orig, bad, good):
    assert b.fs == orig.fs and sorted(b.filters) == sorted(orig.filters)
    for name, spec in b.filters.items():
        o = orig.filters[name]
        assert spec.sos == o.sos and spec.input == o.input and spec.output == o.output


def _make_test_bundle(d):
    from rths_runtime import bundle as B

    spec = {"sos": _lead_sos(), "input": {"name": "table_cmd", "unit": "m"},
            "output": {"name": "table_cmd", "unit": "m"}, "provenance": {}}
    return B.write_test_bundle(d / "test.json", B.test_bundle_document(FS, 0, "table", compensators={"table": spec}))


def _load_test_bundle(path):
    from rths_runtime.bundle import load_test_bundle

    return load_test_bundle(path)


@fmt("test bundle (load_test_bundle)", _make_test_bundle, _load_test_bundle)
def _verify_test_bundle(b, orig, bad, good):
    assert b.document == orig.document


# ------------------------------------------------------- sysid documents ---


def _json_equal(loaded_dict, bad):
    """The loaded document, written back, says what the damaged file says (field by field)."""
    ref = json.loads(bad)
    for key, value in loaded_dict.items():
        if key in ref:
            assert _loose(value) == _loose(ref[key]), key


def _loose(v):
    if isinstance(v, dict):
        return {k: _loose(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_loose(x) for x in v]
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    return v


def _make_fit(d):
    import control

    from rths_design.sysid.plant import DelayedPlant

    p = DelayedPlant(control.tf([1.2e4], [1.0, 150.0, 1.2e4]), 0.0042, (0.5, 40.0), {"source": "r.rec"},
                     "table_cmd", "table_pos")
    path = d / "fit.json"
    p.to_json(path)
    return path


def _load_fit(path):
    from rths_design.sysid.plant import DelayedPlant

    return DelayedPlant.load(path)


@fmt("fit rths.fit/1 (DelayedPlant.load)", _make_fit, _load_fit)
def _verify_fit(p, orig, bad, good):
    assert math.isfinite(p.delay) and p.delay >= 0
    _json_equal(p.to_dict(), bad)


def _make_frf(d):
    from rths_design.sysid.frf import FRF

    f = np.linspace(0.5, 50.0, 40)
    h = 1.0 / (1 + 1j * f / 10.0)
    path = d / "frf.json"
    FRF(f, h, np.clip(0.9 + 0.001 * f, 0, 1), None, "table_cmd", ["table_pos"], fs=FS).to_json(path)
    return path


def _load_frf(path):
    from rths_design.sysid.frf import FRF

    return FRF.from_json(Path(path))


@fmt("FRF rths.frf/1 (FRF.from_json)", _make_frf, _load_frf)
def _verify_frf(frf, orig, bad, good):
    assert np.all(np.isfinite(frf.freq)) and frf.freq[0] > 0 and np.all(np.diff(frf.freq) > 0)
    if frf.coherence is not None:
        assert np.all((frf.coherence >= 0) & (frf.coherence <= 1 + 1e-9))
    _json_equal(frf.to_dict(), bad)


def _make_cart(d):
    from rths_design.sysid.cart import CartDriveModel

    path = d / "cart.json"
    CartDriveModel(0.65, 1.72, 4.5, 3.0, 0.4, 0.01).to_json(path)
    return path


def _load_cart_runtime(path):
    from rths_runtime.cli import load_cart_drive

    return load_cart_drive(path)


@fmt("cart drive (runtime load_cart_drive)", _make_cart, _load_cart_runtime)
def _verify_cart_runtime(d, orig, bad, good):
    assert d["mass"] > 0 and d["force_per_volt"] > 0 and all(math.isfinite(v) for v in d.values())
    _json_equal(d, bad)


def _load_cart_design(path):
    from rths_design.sysid.cart import CartDriveModel

    return CartDriveModel.from_json(Path(path))


@fmt("cart drive (CartDriveModel.from_json)", _make_cart, _load_cart_design)
def _verify_cart_design(m, orig, bad, good):
    assert m.mass > 0 and m.force_per_volt > 0
    _json_equal(m.to_dict(), bad)


def _make_building(d):
    from rths_design.sysid.building import ShearBuilding

    path = d / "building.json"
    ShearBuilding(np.array([2.5, 2.3]), np.array([1200.0, 1100.0]), np.array([1.2, 1.1])).to_json(path)
    return path


def _load_building(path):
    from rths_design.sysid.building import ShearBuilding

    return ShearBuilding.from_json(Path(path))


@fmt("building rths.shear_building/1 (ShearBuilding.from_json)", _make_building, _load_building)
def _verify_building(b, orig, bad, good):
    assert np.all(b.masses > 0) and np.all(b.stiffness > 0) and np.all(b.damping >= 0)
    _json_equal(b.to_dict(), bad)


# ------------------------------------------------------------ loop files ---


def _make_loop(d):
    path = d / "loop.json"
    path.write_text(json.dumps({"schema": "rths.loop/1", "realization": "open_loop",
                                "open_loop": {"num": [-0.7], "den": [0.01, 1.0]},
                                "delays": {"sensor": 0.0015, "actuator": 0.002}, "tau_max": 0.05}, indent=1))
    return path


def _load_loop(path):
    from rths_design.stability.loopfile import load_loop

    return load_loop(path)


@fmt("loop file (rths stability load_loop)", _make_loop, _load_loop)
def _verify_loop(spec, orig, bad, good):
    ref = json.loads(bad)
    assert spec.delays == {k: float(v) for k, v in ref["delays"].items()}
    assert all(v >= 0 for v in spec.delays.values())
    assert spec.tau_max == (None if ref.get("tau_max") is None else float(ref["tau_max"]))


# ------------------------------------------------------- ground motions ---


def _make_at2(d):
    path = d / "quake.AT2"
    values = 0.05 * np.sin(np.arange(40) / 3.0)
    lines = ["PEER NGA STRONG MOTION DATABASE RECORD", "FUZZ 1999, STATION, 000",
             "ACCELERATION TIME SERIES IN UNITS OF G", "NPTS=   40, DT=   .0100 SEC"]
    lines += ["  ".join(f"{v: .7E}" for v in values[i:i + 5]) for i in range(0, 40, 5)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _load_motion(path):
    from rths_design.io import load_ground_motion

    return load_ground_motion(path)


def _tokens(text):
    return [float(t.replace("D", "E").replace("d", "e")) for t in text.split()]


@fmt("ground motion AT2 (load_ground_motion)", _make_at2, _load_motion)
def _verify_at2(gm, orig, bad, good):
    import re

    text = bad.decode("latin-1")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    i = next(i for i, ln in enumerate(lines) if re.search(r"NPTS", ln, re.IGNORECASE))
    values = _tokens(" ".join(lines[i + 1:]))
    assert np.all(np.isfinite(gm.acc)) and gm.dt > 0
    assert _same(gm.acc, np.asarray(values) * G)  # every value of the file, in m/s^2, nothing else


def _make_two_column(d):
    path = d / "quake.txt"
    t = np.arange(30) * 0.01
    path.write_text("# t [s], a [m/s^2]\n" + "".join(f"{a:.6f} {b:.6e}\n" for a, b in zip(t, np.sin(t * 9))))
    return path


@fmt("ground motion two-column (load_ground_motion)", _make_two_column, _load_motion)
def _verify_two_column(gm, orig, bad, good):
    rows = [ln for ln in bad.decode("latin-1").splitlines() if ln.strip() and not ln.lstrip().startswith(("#", "%"))]
    data = np.array([_tokens(r.replace(",", " ")) for r in rows])
    assert np.all(np.isfinite(gm.acc)) and gm.dt > 0
    assert _same(gm.acc, data[:, 1])
    assert gm.dt == pytest.approx((data[-1, 0] - data[0, 0]) / (len(data) - 1), rel=1e-12)


# ------------------------------------------------------------- the fuzzer ---


def _mutate(good, mutation, draw):
    n = len(good)
    if mutation == "truncate":
        return good[:draw(st.integers(0, n - 1))]
    data = bytearray(good)
    for _ in range(draw(st.integers(1, 3))):
        data[draw(st.integers(0, n - 1))] ^= draw(st.integers(1, 255))
    return bytes(data)


def _check_error(exc, path):
    assert isinstance(exc, (RthsError, RuntimeFault)), f"{type(exc).__name__}: {exc}"
    text = str(exc)
    assert text and "\n" not in text.strip(), text
    assert path.name in text, text


def _fuzz_once(fmt_, d, good, original, mutation, data):
    bad = _mutate(good, mutation, data.draw)
    path = d / ("damaged" + fmt_.suffix)
    path.write_bytes(bad)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a raw numpy/scipy warning is a leak too
        warnings.simplefilter("ignore", StatedWarning)  # ours, stated once by the command line
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        try:
            loaded = fmt_.load(path)
        except (RthsError, RuntimeFault) as exc:
            _check_error(exc, path)
            return
        except Exception as exc:  # noqa: BLE001 - any other exception is the failure this test looks for
            raise AssertionError(f"{type(exc).__name__} on a damaged file: {exc}") from exc
    fmt_.verify(loaded, original, bad, good)


CASES = [(name, mutation) for name in FORMATS for mutation in ("truncate", "flip")]


@pytest.mark.parametrize("name, mutation", CASES, ids=[f"{n}-{m}" for n, m in CASES])
def test_a_damaged_file_loads_faithfully_or_fails_in_one_line(tmp_path_factory, name, mutation):
    f = FORMATS[name]
    d = tmp_path_factory.mktemp("fuzz")
    source = Path(f.make(d))
    f.suffix = source.suffix
    good = source.read_bytes()
    original = f.load(source)
    f.verify(original, original, good, good)  # the verifier accepts the intact file

    @settings(max_examples=MAX_EXAMPLES, deadline=None, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
    @given(data=st.data())
    def fuzz(data):
        _fuzz_once(f, d, good, original, mutation, data)

    if CAMPAIGN_SECONDS <= 0:
        fuzz()
        return
    end = time.monotonic() + CAMPAIGN_SECONDS / len(CASES)
    while time.monotonic() < end:
        fuzz()


def test_every_documented_format_is_fuzzed():
    """The formats of docs/record-format.md and docs/bundle.md and the readers of the package are all here."""
    kinds = " ".join(FORMATS)
    for needle in (".rec", ".npz", ".csv", ".mat", "filter bundle", "test bundle", "rths.fit/1", "rths.frf/1",
                   "cart drive", "building", "loop file", "AT2", "two-column"):
        assert needle in kinds, needle
    assert len(CASES) >= 30
