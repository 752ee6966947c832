"""Records: uniformly sampled multichannel time histories, read and written in several formats.

A :class:`Record` holds channels sampled together at one rate.  Readers:

* the runtime's native crash-safe record (:mod:`rths_runtime.log`), recognized
  by its magic bytes whatever the extension; its summary, clean-close and
  truncation flags go into ``metadata``;
* CSV with a header row (convention below);
* ``.npz``, our own (one array per channel, ``fs`` and ``t``, a JSON ``__meta__``);
* ``.mat`` (MATLAB v5 via :func:`scipy.io.loadmat`): QuaRC "To File" matrices,
  plain variables, a struct of them, or Simulink's "Structure With Time"
  (``time`` and ``signals(i).values``, named by ``signals(i).label``), in
  :mod:`rths_design.io.mat_format`.  MATLAB v7.3 (HDF5) is unsupported.

A damaged native record keeps its longest intact run of samples and says
what it lost (``Record.damage``, ``Record.partial``, ``metadata["damage"]``
and a :class:`rths_runtime.log.RecordDamageWarning`); ``strict=True``
refuses it.  What a damaged ``.npz``, CSV or ``.mat`` file makes the parsers
below raise becomes a :class:`RecordError` naming the file.

Writers (:func:`save_record`): CSV, ``.npz`` and ``.mat``.

CSV convention
--------------
* Lines starting with ``#`` before the header are comments.  ``# fs: 1000``
  (or ``# fs = 1000``) gives the sample rate in Hz; ``# key: value`` lines
  are kept as metadata (values parsed as JSON when they are JSON).
* The header row names the columns; a unit may follow in brackets,
  ``table_cmd [m]``.  Without a unit the channel's unit is ``""``.
* A column named ``t`` or ``time`` (any case) is the time in s; its steps
  must be uniform (relative deviation below ``TIME_TOLERANCE``) and, if a
  ``# fs`` comment is also present, agree with it.  Without a time column
  the ``# fs`` comment is required and time starts at 0.
* Every other field must be a number: a missing or non-numeric field is an
  error naming the line (1-based, as an editor counts) and the column.

Conventions
-----------
``Record.t`` is ``t0 + arange(n) / fs`` (s); channels are 1-D float64 in SI
units (the units dict says which).  A time vector read from a file must be
uniform, else the reader raises: records are never resampled silently.
"""

from __future__ import annotations

import csv
import json
import math
import re
import struct
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rths_runtime.jsonio import dumps

from rths_design.errors import InputError

__all__ = ["Record", "RecordError", "load_record", "save_record", "TIME_TOLERANCE", "TIME_NAMES"]

#: Largest accepted deviation of a time step from the mean step, relative to it.
TIME_TOLERANCE = 1e-3
#: Column/variable names recognized as time (compared case-insensitively).
TIME_NAMES = ("t", "time")


class RecordError(InputError):
    """A record file cannot be read or a record is inconsistent."""


#: What a damaged .npz, .csv or .mat file makes the parsers under the readers raise.
_DAMAGED = (ValueError, TypeError, KeyError, IndexError, AttributeError, EOFError, OSError, UnicodeError,
            zipfile.BadZipFile, zlib.error, struct.error, OverflowError)


@dataclass
class Record:
    """Channels sampled together at a uniform rate.

    Parameters
    ----------
    fs : float
        Sample rate, Hz.
    channels : dict of str -> ndarray
        Name -> 1-D float64 array, SI units; all the same length.
    units : dict of str -> str, optional
        Name -> unit string (``"m"``, ``"m/s^2"``); missing names get ``""``.
    metadata : dict, optional
        Free-form JSON-compatible metadata (source, parameters, ...).
    events : list, optional
        Events during the record (e.g. interlock trips), as the runtime logs them.
    t0 : float, optional
        Time of the first sample, s (default 0).
    damage : list of dict, optional
        What a damaged native record lost (:attr:`rths_runtime.log.Record.damage`:
        ``offset``, ``bytes``, ``first_sample``, ``t``, ``samples``, ``seconds``,
        ``exact``, ``tail``); empty for an intact file.  The channels then hold
        the longest run of intact samples and ``metadata["damage"]`` says which
        (``kept``: first and last-plus-one sample index, ``read_fraction``, ``text``).
    """

    fs: float
    channels: dict
    units: dict = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    t0: float = 0.0
    damage: list = field(default_factory=list)

    def __post_init__(self):
        fs = float(self.fs)
        if not (math.isfinite(fs) and fs > 0):
            raise RecordError(f"record: fs must be a positive number of Hz, got {self.fs!r}")
        self.fs = fs
        chans = {}
        lengths = {}
        for name, values in self.channels.items():
            arr = np.asarray(values, dtype=np.float64)
            if arr.ndim != 1:
                raise RecordError(f"record: channel '{name}' must be 1-D, got shape {arr.shape}")
            chans[str(name)] = arr
            lengths[str(name)] = arr.size
        if len(set(lengths.values())) > 1:
            desc = ", ".join(f"{k}={v}" for k, v in lengths.items())
            raise RecordError(f"record: channels have unequal lengths ({desc})")
        self.channels = chans
        units = self.units or {}
        self.units = {name: str(units.get(name, "")) for name in chans}
        self.metadata = dict(self.metadata or {})
        self.events = list(self.events or [])
        self.t0 = float(self.t0)
        self.damage = list(self.damage or [])

    @property
    def partial(self):
        """True when the file this record was read from was damaged (see ``damage``)."""
        return bool(self.damage)

    @property
    def n(self):
        """Number of samples per channel."""
        return next(iter(self.channels.values())).size if self.channels else 0

    @property
    def t(self):
        """Sample times, s: ``t0 + arange(n) / fs``."""
        return self.t0 + np.arange(self.n) / self.fs

    @property
    def duration(self):
        """``n / fs``, s."""
        return self.n / self.fs

    def channel(self, name):
        """Return channel ``name``; an unknown name raises listing the available ones.

        Parameters
        ----------
        name : str
            Channel name.

        Returns
        -------
        ndarray
            The channel's samples (SI units).
        """
        try:
            return self.channels[name]
        except KeyError:
            where = f" in {self.metadata['source']}" if "source" in self.metadata else ""
            raise RecordError(
                f"unknown channel '{name}'{where}; available: {', '.join(self.channels) or '(none)'}"
            ) from None

    def __getitem__(self, name):
        return self.channel(name)

    def select(self, names):
        """Return a new record with only ``names`` (unknown names raise, listing the available ones).

        Parameters
        ----------
        names : iterable of str
            Channels to keep, in the order the new record lists them.

        Returns
        -------
        Record
            Same ``fs``, ``t0``, metadata and events; the kept channels'
            arrays are shared with this record, not copied.

        Raises
        ------
        RecordError
            When a name is not a channel of this record.
        """
        chans = {name: self.channel(name) for name in names}
        return Record(self.fs, chans, {n: self.units[n] for n in names}, self.metadata, self.events, self.t0,
                      self.damage)


# ----------------------------------------------------------------- loading ---


def load_record(path, channels=None, mapping=None, strict=False):
    """Read a record from a file, choosing the reader by extension.

    Parameters
    ----------
    path : str or Path
        ``.csv``, ``.npz``, ``.mat`` or a native runtime record.
    channels : list of str, optional
        Keep only these channels; an unknown one raises, listing those available.
    mapping : dict, optional
        ``.mat`` only: variable name -> channel name (plain vectors) or list of
        channel names (rows 2.. of a QuaRC "To File" matrix, whose row 1 is time).
    strict : bool
        Refuse a damaged native record instead of keeping its longest intact
        run of samples (``Record.damage`` and ``metadata["damage"]`` say what
        was lost; a :class:`rths_runtime.log.RecordDamageWarning` states it).

    Returns
    -------
    Record
        With ``metadata["source"]`` set to the path.

    Raises
    ------
    RecordError
        The file is missing, empty, of unknown type or malformed; the message
        names the file and the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise RecordError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise RecordError(f"{path}: empty file")
    suffix = path.suffix.lower()
    readers = {".csv": _read_csv, ".npz": _read_npz, ".mat": lambda p: _mat().read_mat(p, mapping)}
    if _is_native(path):
        record = _read_native(path, strict)
    elif suffix in readers:
        try:
            record = readers[suffix](path)
        except RecordError:
            raise
        except _DAMAGED as exc:  # what a damaged file makes the format's own parser raise
            first = str(exc).splitlines()[0] if str(exc) else ""
            raise RecordError(f"{path}: not a readable {suffix} record ({type(exc).__name__}"
                              f"{': ' + first[:120] if first else ''})") from None
    else:
        raise RecordError(f"{path}: unknown record extension '{path.suffix}' "
                          f"(known: .csv, .npz, .mat, or a native rths record with any extension)")
    if record.n == 0:
        raise RecordError(f"{path}: record has no samples")
    # The file just read is the source, whatever an earlier copy's metadata said.
    record.metadata["source"] = str(path)
    if channels is not None:
        missing = [c for c in channels if c not in record.channels]
        if missing:
            raise RecordError(
                f"{path}: unknown channel '{missing[0]}'; available: {', '.join(record.channels)}"
            )
        record = record.select(channels)
    return record


def _is_native(path):
    """True when ``path`` starts with the runtime record's magic bytes (any extension)."""
    try:
        from rths_runtime.log import MAGIC
    except ImportError:  # pragma: no cover - the runtime ships with the package
        return False
    with open(path, "rb") as handle:
        return handle.read(len(MAGIC)) == MAGIC


def _intact_runs(samples, damage):
    """``(start, stop)`` sample ranges a damaged record holds intact (outside its NaN-filled gaps)."""
    runs, k = [], 0
    for d in damage:
        if d["tail"] or not d["samples"]:
            continue
        if d["first_sample"] > k:
            runs.append((k, d["first_sample"]))
        k = d["first_sample"] + d["samples"]
    if samples > k:
        runs.append((k, samples))
    return runs


def _read_native(path, strict=False):
    import warnings

    from rths_runtime import log

    try:
        raw = log.read_record(str(path), strict=strict)
    except (ValueError, OSError, KeyError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecordError(message if str(path) in message else f"{path}: {message}") from exc
    data = {name: np.frombuffer(values, dtype=np.float64).copy() if len(values) else np.zeros(0)
            for name, values in raw.channels.items()}
    # The runtime logs its run time as a channel 't'; in a Record time is t0 + k / fs.
    t = data.pop("t", None)
    kept = (0, raw.samples)
    if raw.damage:
        runs = _intact_runs(raw.samples, raw.damage) or [(0, 0)]
        kept = max(runs, key=lambda r: r[1] - r[0])  # the first of the longest
        data = {name: values[kept[0]:kept[1]] for name, values in data.items()}
    t0 = float(t[kept[0]]) if t is not None and kept[1] > kept[0] else kept[0] / raw.fs
    meta = dict(raw.metadata or {})
    # How the run ended is part of what the record says: keep it visible.
    meta.update(summary=raw.summary, closed=raw.closed, truncated=raw.truncated,
                start_time=raw.header.get("start_time"))
    if raw.damage:
        text = (f"{raw.damage_text()}; kept samples {kept[0]} to {kept[1]} "
                f"({100 * (kept[1] - kept[0]) / max(1, raw.written_samples):.1f} %, the longest intact run)")
        meta["damage"] = {"spans": raw.damage, "kept": list(kept), "read_fraction": raw.read_fraction, "text": text}
        warnings.warn(text, log.RecordDamageWarning, stacklevel=3)
    record = _build(path, raw.fs, data, raw.units, meta, list(raw.events), t0)
    record.damage = list(raw.damage)
    return record


def _build(path, fs, channels, units, metadata, events=(), t0=0.0):
    """Make a Record, turning inconsistencies into messages that name ``path``."""
    try:
        return Record(fs, channels, units, metadata, list(events), t0)
    except RecordError as exc:
        raise RecordError(f"{path}: {str(exc).removeprefix('record: ')}") from None


def _fs_from_time(path, t, declared=None):
    """Sample rate from a time vector, checking it is uniform (and matches ``declared``)."""
    t = np.asarray(t, dtype=float).ravel()
    if t.size < 2:
        raise RecordError(f"{path}: time has {t.size} sample(s); need at least 2 to know the rate")
    steps = np.diff(t)
    dt = (t[-1] - t[0]) / (t.size - 1)
    if not dt > 0:
        raise RecordError(f"{path}: time does not increase")
    worst = int(np.argmax(np.abs(steps - dt)))
    if abs(steps[worst] - dt) > TIME_TOLERANCE * dt:
        raise RecordError(
            f"{path}: non-uniform time: step {worst + 1} is {steps[worst]:.6g} s, mean step {dt:.6g} s"
        )
    fs = 1.0 / dt
    if declared is not None and abs(fs - declared) > TIME_TOLERANCE * declared:
        raise RecordError(f"{path}: time column gives fs = {fs:.6g} Hz but the file declares {declared:.6g} Hz")
    return fs, float(t[0])


# --------------------------------------------------------------------- CSV ---

_UNIT_RE = re.compile(r"^\s*(.*?)\s*\[(.*)\]\s*$")
_COMMENT_RE = re.compile(r"^#\s*([A-Za-z_][\w.-]*)\s*[:=]\s*(.*?)\s*$")


def _split_header(label):
    match = _UNIT_RE.match(label)
    if match:
        return match.group(1), match.group(2).strip()
    return label.strip(), ""


def _read_csv(path):
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.splitlines()
    meta, declared_fs, header_index = {}, None, None
    for i, line in enumerate(lines):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            match = _COMMENT_RE.match(stripped)
            if match:
                key, value = match.group(1), match.group(2)
                if key.lower() == "fs":
                    try:
                        declared_fs = float(value)
                    except ValueError:
                        raise RecordError(f"{path}: line {i + 1}: fs '{value}' is not a number") from None
                else:
                    try:
                        meta[key] = json.loads(value)
                    except ValueError:
                        meta[key] = value
            continue
        header_index = i
        break
    if header_index is None:
        raise RecordError(f"{path}: empty file (no header row)")
    header = next(csv.reader([lines[header_index]]))
    names, units = zip(*(_split_header(h) for h in header))
    if any(not n for n in names):
        raise RecordError(f"{path}: line {header_index + 1}: empty column name in header")
    if len(set(names)) != len(names):
        raise RecordError(f"{path}: line {header_index + 1}: duplicate column names")
    rows = []
    for lineno, row in enumerate(csv.reader(lines[header_index + 1:]), start=header_index + 2):
        if not row or all(not f.strip() for f in row):
            continue
        if len(row) != len(names):
            raise RecordError(f"{path}: line {lineno}: {len(row)} fields, header has {len(names)}")
        values = []
        for name, field_ in zip(names, row):
            value = field_.strip()
            if not value:
                raise RecordError(f"{path}: line {lineno}, column '{name}': missing value")
            try:
                number = float(value)
            except ValueError:
                raise RecordError(f"{path}: line {lineno}, column '{name}': '{value}' is not a number") from None
            if not math.isfinite(number):
                raise RecordError(f"{path}: line {lineno}, column '{name}': '{value}' is not finite")
            values.append(number)
        rows.append(values)
    if not rows:
        raise RecordError(f"{path}: no data rows after the header")
    data = np.array(rows, dtype=float)
    time_col = next((j for j, n in enumerate(names) if n.lower() in TIME_NAMES), None)
    if time_col is not None:
        fs, t0 = _fs_from_time(path, data[:, time_col], declared_fs)
    elif declared_fs is not None:
        fs, t0 = declared_fs, 0.0
    else:
        raise RecordError(f"{path}: no time column ('t' or 'time') and no '# fs: <Hz>' comment")
    channels = {n: data[:, j] for j, n in enumerate(names) if j != time_col}
    unit_map = {n: u for j, (n, u) in enumerate(zip(names, units)) if j != time_col}
    events = meta.pop("events", [])
    return _build(path, fs, channels, unit_map, meta, events if isinstance(events, list) else [], t0)


def _write_csv(record, path):
    clash = [n for n in record.channels if n.lower() in TIME_NAMES]
    if clash:
        raise RecordError(f"{path}: channel name '{clash[0]}' is reserved for time in CSV records")
    with open(path, "w", newline="", encoding="utf-8") as handle:
        handle.write(f"# fs: {record.fs!r}\n")
        for key, value in record.metadata.items():
            if key == "source":
                continue
            handle.write(f"# {key}: {dumps(value, default=str)}\n")
        if record.events:
            handle.write(f"# events: {dumps(record.events, default=str)}\n")
        writer = csv.writer(handle)
        names = list(record.channels)
        writer.writerow(["t [s]"] + [f"{n} [{record.units[n]}]" if record.units[n] else n for n in names])
        columns = [record.t] + [record.channels[n] for n in names]
        for row in zip(*columns):
            writer.writerow([repr(float(v)) for v in row])


# --------------------------------------------------------------------- NPZ ---

_NPZ_RESERVED = ("fs", "t", "__meta__")


def _read_npz(path):
    try:
        with open(path, "rb") as handle, np.load(handle, allow_pickle=False) as data:  # closed even if np.load fails
            arrays = {key: data[key] for key in data.files}
    except _DAMAGED as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise RecordError(f"{path}: not a readable .npz file ({first[:120]})") from None
    meta = {}
    if "__meta__" in arrays:
        try:
            meta = json.loads(str(arrays["__meta__"]))
        except ValueError:
            raise RecordError(f"{path}: __meta__ is not valid JSON") from None
    channels = {k: np.ravel(v) for k, v in arrays.items() if k not in _NPZ_RESERVED}
    declared = float(np.ravel(arrays["fs"])[0]) if "fs" in arrays else None
    if "t" in arrays:
        fs, t0 = _fs_from_time(path, arrays["t"], declared)
        if channels and np.ravel(arrays["t"]).size != next(iter(channels.values())).size:
            raise RecordError(f"{path}: unequal lengths: 't' has {np.ravel(arrays['t']).size} samples, channels "
                              f"{next(iter(channels.values())).size}")
    elif declared is not None:
        fs, t0 = declared, 0.0
    else:
        raise RecordError(f"{path}: no 't' array and no 'fs'")
    if not channels:
        raise RecordError(f"{path}: no channels")
    return _build(path, fs, channels, meta.get("units", {}), meta.get("metadata", {}), meta.get("events", []), t0)


def _write_npz(record, path):
    meta = {"units": record.units, "metadata": _without_source(record.metadata), "events": record.events}
    arrays = dict(record.channels)
    clash = [n for n in arrays if n in _NPZ_RESERVED]
    if clash:
        raise RecordError(f"{path}: channel name '{clash[0]}' is reserved in .npz records")
    arrays.update(fs=np.float64(record.fs), t=record.t,
                  __meta__=np.array(dumps(meta, default=str)))
    np.savez(path, **arrays)


# ------------------------------------------------------------------- saving ---


def save_record(record, path):
    """Write ``record`` to ``path``; the format follows the extension.

    Parameters
    ----------
    record : Record
        The record to write.
    path : str or Path
        ``.csv`` (convention in the module docstring), ``.npz`` or ``.mat`` (v5:
        column vectors ``t`` and one per channel, ``fs``, a ``units`` struct and
        ``metadata_json``/``events_json`` strings).

    Returns
    -------
    Path
        The path written (atomically: a temporary file in its folder, then renamed).
    """
    path = Path(path)
    writers = {".csv": _write_csv, ".npz": _write_npz, ".mat": lambda r, p: _mat().write_mat(r, p)}
    writer = writers.get(path.suffix.lower())
    if writer is None:
        raise RecordError(f"{path}: unknown record extension '{path.suffix}' for writing "
                          f"(known: {', '.join(writers)})")
    if path.suffix.lower() == ".npz" and path.suffix != ".npz":
        raise RecordError(f"{path}: write .npz records with a lower-case extension (numpy appends '.npz')")
    from rths_runtime.atomic import atomic_path

    try:
        with atomic_path(path) as tmp:  # a reader never sees half a record; an error leaves none
            writer(record, Path(tmp))
    except RecordError as exc:
        raise RecordError(str(exc).replace(str(tmp), str(path))) from None
    return path


def _without_source(metadata):
    # "source" names the file a record was read from; a written file is its own source.
    return {k: v for k, v in metadata.items() if k != "source"}



def _mat():
    from rths_design.io import mat_format  # imports this module: loaded on first use

    return mat_format
