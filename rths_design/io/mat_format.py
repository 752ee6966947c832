"""MATLAB v5 records for :mod:`rths_design.io.records` (read with :func:`scipy.io.loadmat`, written with savemat).

Read: QuaRC "To File" matrices (row 1 time, one row per signal), plain
variables, a struct of them, or Simulink's "Structure With Time" (``time`` and
``signals(i).values``, named by ``signals(i).label``).  Written: column
vectors ``t`` and one per channel, ``fs``, a ``units`` struct and
``metadata_json``/``events_json`` strings.  MATLAB v7.3 (HDF5) is unsupported.
"""

from __future__ import annotations

import json
import math
import re
import struct
import zlib
from pathlib import Path

import numpy as np

from rths_runtime.jsonio import dumps

from rths_design.io.records import TIME_NAMES, TIME_TOLERANCE, RecordError, _build, _fs_from_time, _without_source

__all__ = ["read_mat", "write_mat", "check_structure"]

# MAT v5 data types: code -> item size (bytes); 14 miMATRIX and 15 miCOMPRESSED hold elements
_ITEM = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1, 17: 2, 18: 4}
_MATRIX, _COMPRESSED = 14, 15
_NUMERIC_CLASSES = range(6, 16)  # double ... uint64
_CHAR, _CELL, _STRUCT, _SPARSE = 4, 1, 2, 5
_MAX_INFLATED = 1 << 30  # bytes a compressed element may expand to
_MAX_DEPTH = 32


class _Bad(Exception):
    pass


def check_structure(path):
    """Walk a MAT v5 file's tags with the standard library before scipy parses it.

    Every element's type must be a MAT v5 type, its size must fit in its parent, a matrix's dimensions must
    agree with its data, and its class must be one records use (numeric, char, logical, cell, struct,
    sparse); compressed elements are inflated (at most 1 GiB) and walked too.  A MATLAB v7.3 (HDF5) file is
    left to scipy, which names it.

    Parameters
    ----------
    path : Path
        The ``.mat`` file.

    Raises
    ------
    RecordError
        The first element that does not check, with its byte offset.
    """
    data = Path(path).read_bytes()
    if len(data) >= 128 and data[:10] == b"MATLAB 7.3":
        return
    if len(data) < 128 or data[126:128] not in (b"IM", b"MI"):
        raise RecordError(f"{path}: not a MATLAB v5 file (no v5 header)")
    e = "<" if data[126:128] == b"IM" else ">"
    if struct.unpack_from(e + "H", data, 124)[0] != 0x0100:
        raise RecordError(f"{path}: not a MATLAB v5 file (header version is not 0x0100)")
    try:
        _elements(data, 128, len(data), e, 0, top=True)
    except _Bad as exc:
        raise RecordError(f"{path}: damaged MATLAB file: {exc}") from None


def _tag(data, pos, end, e):
    """``(type, nbytes, payload start, next element)`` of the element at ``pos``."""
    if pos + 8 > end:
        raise _Bad(f"element at byte {pos} is cut short")
    word, nbytes = struct.unpack_from(e + "II", data, pos)
    if word >> 16:  # small data element: type and size in one word, data in the next four bytes
        kind, nbytes = word & 0xFFFF, word >> 16
        if nbytes > 4:
            raise _Bad(f"small element at byte {pos} claims {nbytes} bytes")
        return kind, nbytes, pos + 4, pos + 8
    start = pos + 8
    stop = start + nbytes
    if stop > end:
        raise _Bad(f"element at byte {pos} claims {nbytes} bytes, {end - start} are left")
    pad = stop + (-nbytes % 8) if kind_is_padded(word) else stop
    return word, nbytes, start, min(pad, end)


def kind_is_padded(kind):
    """Whether elements of ``kind`` are padded to 8 bytes (all but miCOMPRESSED)."""
    return kind != _COMPRESSED


def _elements(data, pos, end, e, depth, top=False, count=None):
    """Walk the elements in ``data[pos:end]`` (``count`` of them, or to the end); return the next offset."""
    if depth > _MAX_DEPTH:
        raise _Bad(f"elements nested deeper than {_MAX_DEPTH} at byte {pos}")
    seen = 0
    while pos < end and (count is None or seen < count):
        if top and end - pos < 8 and not any(data[pos:end]):
            break  # trailing padding
        kind, nbytes, start, nxt = _tag(data, pos, end, e)
        if kind == _COMPRESSED:
            if not top:
                raise _Bad(f"compressed element at byte {pos} inside a matrix")
            z = zlib.decompressobj()
            try:
                inner = z.decompress(data[start:start + nbytes], _MAX_INFLATED)
            except zlib.error as exc:
                raise _Bad(f"compressed element at byte {pos} does not inflate ({exc})") from None
            if z.unconsumed_tail:
                raise _Bad(f"compressed element at byte {pos} inflates beyond {_MAX_INFLATED} bytes")
            _elements(inner, 0, len(inner), e, depth + 1, top=True)
        elif kind == _MATRIX:
            if nbytes:
                _matrix(data, start, start + nbytes, e, depth + 1)
        elif not top and kind in _ITEM:
            pass
        else:
            raise _Bad(f"element at byte {pos} has type {kind}, not a MAT v5 {'variable' if top else 'type'}")
        pos = nxt
        seen += 1
    if count is not None and seen < count:
        raise _Bad(f"{count} elements expected before byte {end}, found {seen}")
    return pos


def _data(data, pos, end, e, what, types, items=None):
    kind, nbytes, start, nxt = _tag(data, pos, end, e)
    if kind not in types:
        raise _Bad(f"{what} at byte {pos} has type {kind}")
    if items is not None and nbytes != items * _ITEM[kind]:
        raise _Bad(f"{what} at byte {pos} holds {nbytes} bytes for {items} values of {_ITEM[kind]} bytes")
    return data[start:start + nbytes], kind, nxt


def _matrix(data, pos, end, e, depth):
    flags, _, pos = _data(data, pos, end, e, "array flags", (6,), 2)
    cls, cplx = struct.unpack_from(e + "I", flags)[0] & 0xFF, bool(struct.unpack_from(e + "I", flags)[0] & 0x800)
    dims, kind, pos = _data(data, pos, end, e, "dimensions", (5,))
    if len(dims) < 8 or len(dims) % 4:
        raise _Bad(f"dimensions before byte {pos} are not two or more int32")
    shape = struct.unpack(e + f"{len(dims) // 4}i", dims)
    if min(shape) < 0:
        raise _Bad(f"dimensions {shape} before byte {pos} are negative")
    n = math.prod(shape)
    if n > end:  # a value takes at least one byte
        raise _Bad(f"dimensions {shape} before byte {pos} exceed the file")
    _, _, pos = _data(data, pos, end, e, "array name", (1, 2))
    if cls in _NUMERIC_CLASSES:
        numeric = (1, 2, 3, 4, 5, 6, 7, 9, 12, 13)
        for part in ("real part", "imaginary part")[:1 + cplx]:
            _, _, pos = _data(data, pos, end, e, part, numeric, n)
    elif cls == _CHAR:
        _, kind, pos = _data(data, pos, end, e, "characters", (1, 2, 4, 16, 17, 18))
    elif cls == _CELL:
        _elements(data, pos, end, e, depth, count=n)
    elif cls == _STRUCT:
        length, _, pos = _data(data, pos, end, e, "field name length", (5,), 1)
        width = struct.unpack(e + "i", length)[0]
        names, _, pos = _data(data, pos, end, e, "field names", (1,))
        if width <= 0 or len(names) % width:
            raise _Bad(f"field names before byte {pos} are not whole names of {width} bytes")
        _elements(data, pos, end, e, depth, count=n * (len(names) // width))
    elif cls == _SPARSE:
        _elements(data, pos, end, e, depth)
    else:
        raise _Bad(f"matrix before byte {pos} is of MATLAB class {cls}, not one a record holds")

_MAT_RESERVED = ("fs", "units", "metadata_json", "events_json")


def read_mat(path, mapping=None):
    """Read a MATLAB v5 record (see the module docstring); ``mapping`` names variables' channels.

    Parameters
    ----------
    path : Path
        The ``.mat`` file.
    mapping : dict, optional
        Variable name -> channel name, or list of names for a QuaRC matrix's rows 2...

    Returns
    -------
    rths_design.io.Record
    """
    import scipy.io

    mapping = dict(mapping or {})
    check_structure(path)  # scipy's C reader trusts the file's tags: a damaged one can crash the process
    try:
        data = scipy.io.loadmat(str(path), squeeze_me=False, struct_as_record=False, mat_dtype=True)
    except NotImplementedError:
        raise RecordError(f"{path}: MATLAB v7.3 (HDF5) files are unsupported; save with save(..., '-v7')") from None
    except Exception as exc:  # noqa: BLE001 - scipy's reader raises a zoo of types (MatReadError among them)
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecordError(f"{path}: not a readable MATLAB v5 file ({first[:120]})") from None
    variables = {k: v for k, v in data.items() if not k.startswith("__")}
    if not variables:
        raise RecordError(f"{path}: no variables")
    try:
        meta, units, events = _mat_meta(variables)
    except ValueError:
        raise RecordError(f"{path}: metadata_json/events_json is not valid JSON") from None
    declared = float(np.ravel(variables["fs"])[0]) if "fs" in variables else None
    variables = {k: v for k, v in variables.items() if k not in _MAT_RESERVED}
    structs = {k: v for k, v in variables.items() if _is_struct(v)}
    if len(structs) == 1 and len(variables) == 1:
        name, struct = next(iter(structs.items()))
        variables = {f: getattr(struct[0, 0], f) for f in struct[0, 0]._fieldnames}
    time_name = next((k for k in variables if k.lower() in TIME_NAMES), None)
    channels, times = {}, []
    for name, value in variables.items():
        if _is_signals(value):
            channels.update(_simulink_signals(name, value, mapping))
            continue
        if name == time_name or _is_struct(value) or not np.issubdtype(np.asarray(value).dtype, np.number):
            continue
        arr = np.asarray(value, dtype=float)
        if arr.ndim == 2 and min(arr.shape) >= 2:
            matrix = arr if arr.shape[0] <= arr.shape[1] else arr.T  # QuaRC: one row per signal
            times.append((name, matrix[0]))
            labels = mapping.get(name) or [f"{name}_{i}" for i in range(1, matrix.shape[0])]
            if isinstance(labels, str) or len(labels) != matrix.shape[0] - 1:
                raise RecordError(
                    f"{path}: mapping for '{name}' needs {matrix.shape[0] - 1} channel names, got {labels!r}"
                )
            channels.update({label: matrix[i + 1] for i, label in enumerate(labels)})
        else:
            channels[mapping.get(name, name)] = arr.ravel()
    if time_name is not None:
        times.insert(0, (time_name, np.asarray(variables[time_name], dtype=float).ravel()))
    if not channels:
        raise RecordError(f"{path}: no numeric signals found")
    lengths = {k: v.size for k, v in channels.items()}
    if len(set(lengths.values())) > 1:
        desc = ", ".join(f"{k}={v}" for k, v in lengths.items())
        raise RecordError(f"{path}: signals have unequal lengths ({desc})")
    if times:
        ref_name, ref = times[0]
        for other_name, other in times[1:]:
            if other.size != ref.size or not np.allclose(other, ref, rtol=0, atol=TIME_TOLERANCE / 10 * (ref[1] - ref[0])):
                raise RecordError(f"{path}: time of '{other_name}' differs from '{ref_name}'")
        if ref.size != next(iter(lengths.values())):
            raise RecordError(f"{path}: unequal lengths: time '{ref_name}' has {ref.size} samples, "
                              f"signals {next(iter(lengths.values()))}")
        fs, t0 = _fs_from_time(path, ref, declared)
    elif declared is not None:
        fs, t0 = declared, 0.0
    else:
        raise RecordError(f"{path}: no time: need a 't'/'time' vector, a 'fs' scalar, or a QuaRC matrix with time in row 1")
    return _build(path, fs, channels, units, meta, events, t0)


def _is_struct(value):
    return isinstance(value, np.ndarray) and value.dtype == object and value.size == 1 and hasattr(
        value.flat[0], "_fieldnames")


def _entries(value):
    """The structs of a struct array, or of a cell array of 1x1 structs."""
    return [v.flat[0] if isinstance(v, np.ndarray) and v.size == 1 else v for v in value.flat]


def _is_signals(value):
    """A Simulink "Structure With Time" ``signals`` field: struct (array) with ``values``."""
    return (isinstance(value, np.ndarray) and value.dtype == object and value.size >= 1
            and all(hasattr(v, "_fieldnames") and "values" in v._fieldnames for v in _entries(value)))


def _simulink_signals(name, value, mapping):
    """Channels of ``signals(i).values`` (N x k); named by ``label``, else ``<name>_<i>``."""
    out = {}
    labels = mapping.get(name)
    columns = []
    for entry in _entries(value):
        values = np.asarray(entry.values, dtype=float)
        values = values.reshape(values.shape[0], -1) if values.ndim > 1 else values.reshape(-1, 1)
        label = str(np.ravel(entry.label)[0]) if "label" in entry._fieldnames and np.size(entry.label) else ""
        for j in range(values.shape[1]):
            columns.append((label if label and values.shape[1] == 1 else "", values[:, j]))
    if labels is not None and (isinstance(labels, str) or len(labels) != len(columns)):
        raise RecordError(f"mapping for '{name}' needs {len(columns)} channel names, got {labels!r}")
    for i, (label, column) in enumerate(columns):
        out[labels[i] if labels else (label or f"{name}_{i + 1}")] = column
    return out


def _mat_meta(variables):
    meta, units, events = {}, {}, []
    if "metadata_json" in variables:
        meta = json.loads(str(np.ravel(variables["metadata_json"])[0]))
    if "events_json" in variables:
        events = json.loads(str(np.ravel(variables["events_json"])[0]))
    if "units" in variables and _is_struct(variables["units"]):
        struct = variables["units"].flat[0]
        units = {f: str(np.ravel(getattr(struct, f))[0]) if np.size(getattr(struct, f)) else ""
                 for f in struct._fieldnames}
    return meta, units, events


def write_mat(record, path):
    """Write ``record`` as a MATLAB v5 file (see the module docstring).

    Parameters
    ----------
    record : rths_design.io.Record
        The record.
    path : Path
        The ``.mat`` file.
    """
    import scipy.io

    bad = [n for n in record.channels if n in _MAT_RESERVED or n.lower() in TIME_NAMES
           or not re.fullmatch(r"[A-Za-z]\w{0,62}", n)]
    if bad:
        raise RecordError(f"{path}: channel name '{bad[0]}' is not usable as a MATLAB variable")
    out = {name: values.reshape(-1, 1) for name, values in record.channels.items()}
    out["t"] = record.t.reshape(-1, 1)
    out["fs"] = np.float64(record.fs)
    out["units"] = {n: u for n, u in record.units.items()}
    out["metadata_json"] = dumps(_without_source(record.metadata), default=str)
    out["events_json"] = dumps(record.events, default=str)
    scipy.io.savemat(str(path), out, format="5", oned_as="column")
