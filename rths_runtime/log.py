"""Crash-safe recording of every run (standard library only).

A record is one binary file: a fixed preamble, then length-prefixed chunks,
each closed by a CRC-32, written with ``os.write`` (so what was written is in
the kernel's page cache and survives the process being killed).  A reader
accepts every complete chunk and ignores a truncated or corrupt tail.  The
format is documented in ``docs/record-format.md``.

Layout (all integers little-endian)::

    preamble  MAGIC (8 bytes) | version (uint32)
    chunk     kind (4 ASCII bytes) | payload length (uint32) | payload | crc32(kind + payload) (uint32)

    HEAD  JSON: format, version, channels, units, fs, byteorder, start_time, metadata
    DATA  first sample index (uint64) | float64 samples, row-major (sample x channel)
    EVNT  JSON: t (s), kind, message, and any extra data
    SUMM  JSON summary; written by :meth:`RecordWriter.close`, its presence means a clean close

Data are buffered in an ``array('d')`` and written at least every
``flush_period`` seconds of *run time* (``samples / fs``; at most 0.1 s), so
killing the process loses at most that much of the tail.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import struct
import sys
import zlib
from array import array

from rths_runtime.errors import RuntimeFault
from rths_runtime.jsonio import dumps

__all__ = [
    "MAGIC",
    "VERSION",
    "MAX_FLUSH_PERIOD",
    "RecordError",
    "RecordWriter",
    "Record",
    "read_record",
]

MAGIC = b"\x89RTHSREC"  # high bit first byte: a text-mode transfer corrupts it visibly
VERSION = 1
#: s of run time; the crash-loss bound the format promises.
MAX_FLUSH_PERIOD = 0.1

_PREAMBLE = struct.Struct("<8sI")
_CHUNK_HEAD = struct.Struct("<4sI")
_CRC = struct.Struct("<I")
_INDEX = struct.Struct("<Q")
_KINDS = (b"HEAD", b"DATA", b"EVNT", b"SUMM")


class RecordError(RuntimeFault, ValueError):
    """A record file cannot be written or read (the message names the file)."""


def _json(obj):
    # Strict JSON: NaN and inf become null; an object JSON has no form for is written as its str().
    return dumps(obj, default=str).encode()


def _chunk(kind, payload):
    return _CHUNK_HEAD.pack(kind, len(payload)) + payload + _CRC.pack(zlib.crc32(kind + payload))


class RecordWriter:
    """Append-only, crash-safe writer of one run record.

    Parameters
    ----------
    path : str or os.PathLike
        File to create (an existing file is replaced).
    channels : sequence of str
        Channel names, one per column (the project names, see docs/architecture.md).
    units : sequence of str
        Unit of each channel (``"m"``, ``"m/s^2"``, ``"V"``, ``"count"``, ...).
    fs : float
        Sample rate, Hz (> 0).
    metadata : dict, optional
        JSON-serializable run description (rig, configuration, versions, seed...).
    flush_period : float
        Longest run time kept in memory, s (0 < flush_period <= 0.1).

    Notes
    -----
    :meth:`append` costs one ``array.extend`` per sample; every
    ``ceil(flush_period * fs)``-th call writes a DATA chunk.  Events are written
    at once (after the pending data, to keep the order).
    """

    def __init__(self, path, channels, units, fs, metadata=None, flush_period=0.05):
        self.path = os.fspath(path)
        channels = [str(c) for c in channels]
        units = [str(u) for u in units]
        if not channels:
            raise RecordError(f"{self.path}: channels must not be empty")
        if len(set(channels)) != len(channels):
            raise RecordError(f"{self.path}: duplicate channel names in {channels}")
        if len(units) != len(channels):
            raise RecordError(f"{self.path}: {len(units)} units for {len(channels)} channels")
        if not (isinstance(fs, (int, float)) and math.isfinite(fs) and fs > 0):
            raise RecordError(f"{self.path}: fs must be a positive finite number of Hz, got {fs!r}")
        if not 0 < flush_period <= MAX_FLUSH_PERIOD:
            raise RecordError(f"{self.path}: flush_period must be in (0, {MAX_FLUSH_PERIOD}] s, got {flush_period!r}")
        self.channels = channels
        self.units = units
        self.fs = float(fs)
        self._nch = len(channels)
        self._flush_every = max(1, math.ceil(flush_period * self.fs))
        self._buf = array("d")
        self._pending = 0
        self.samples = 0  # appended so far
        self.closed = False
        header = {
            "format": "rths-record",
            "version": VERSION,
            "channels": channels,
            "units": units,
            "fs": self.fs,
            "byteorder": "little",
            "start_time": _dt.datetime.now(_dt.timezone.utc).isoformat(),
            "metadata": metadata or {},
        }
        try:
            head = _json(header)
        except (TypeError, ValueError) as exc:
            raise RecordError(f"{self.path}: metadata is not JSON-serializable ({exc})") from exc
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_BINARY", 0), 0o644)
        except OSError as exc:
            raise RecordError(f"{self.path}: cannot create record ({exc.strerror})") from exc
        self._write(_PREAMBLE.pack(MAGIC, VERSION) + _chunk(b"HEAD", head))

    def _write(self, data):
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]

    def append(self, values):
        """Append one sample: ``values`` has one float per channel, in channel order.

        Parameters
        ----------
        values : sequence of float
            One value per channel, in the order and units given to the
            constructor (the card's lists may be passed directly; they are
            copied into the buffer).

        Raises
        ------
        RecordError
            When the number of values differs from the number of channels, or
            the record is already closed (the sample would be lost).
        """
        if self.closed:
            raise RecordError(f"{self.path}: record is closed; a sample appended now would be lost")
        if len(values) != self._nch:
            raise RecordError(f"{self.path}: sample has {len(values)} values for {self._nch} channels")
        self._buf.extend(values)
        self._pending += 1
        self.samples += 1
        if self._pending >= self._flush_every:
            self.flush()

    def flush(self):
        """Write the buffered samples as one DATA chunk (no-op when none)."""
        if not self._pending or self.closed:
            return
        buf = self._buf
        if sys.byteorder == "big":  # pragma: no cover - the format is little-endian
            buf = array("d", buf)
            buf.byteswap()
        first = self.samples - self._pending
        self._write(_chunk(b"DATA", _INDEX.pack(first) + buf.tobytes()))
        del self._buf[:]
        self._pending = 0

    def event(self, t, kind, message, **data):
        """Record an event at run time ``t`` (s) of type ``kind`` with a one-line ``message``.

        The pending samples are written first, so the event follows the data
        it refers to in the file.

        Parameters
        ----------
        t : float
            Run time of the event, s (``k / fs`` of the sample it concerns).
        kind : str
            Event type, e.g. ``"interlock"``, ``"stop"``, ``"card_error"``.
        message : str
            One-line human-readable description.
        **data
            Extra JSON fields stored with the event (values JSON cannot
            represent are stored as their ``str``).

        Raises
        ------
        RecordError
            When the writer is already closed.
        """
        if self.closed:
            raise RecordError(f"{self.path}: event after close")
        self.flush()
        body = {"t": t, "kind": str(kind), "message": str(message)}
        body.update(data)
        self._write(_chunk(b"EVNT", _json(body)))

    def close(self, summary=None):
        """Flush, write the SUMM chunk (``summary`` dict, may be empty) and close.  Idempotent.

        Parameters
        ----------
        summary : dict, optional
            JSON run summary for the SUMM chunk, whose presence marks a clean
            close; ``"samples"`` (the number appended) is added unless given.
            Ignored when the writer is already closed.
        """
        if self.closed:
            return
        try:
            self.flush()
            body = dict(summary or {})
            body.setdefault("samples", self.samples)
            self._write(_chunk(b"SUMM", _json(body)))
        finally:
            self.closed = True
            os.close(self._fd)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


class Record:
    """A record read back by :func:`read_record`.

    Attributes
    ----------
    path : str
    header : dict
        The HEAD chunk (``channels``, ``units``, ``fs``, ``start_time``, ``metadata``).
    fs : float
        Sample rate, Hz.
    channels : dict
        Channel name -> ``array('d')`` of samples, in SI (see ``units``).
    units : dict
        Channel name -> unit string.
    events : list of dict
        Events in order (``t``, ``kind``, ``message`` and their data).
    summary : dict or None
        The SUMM chunk, None if the run did not close the record.
    closed : bool
        True when the record ends with its SUMM chunk (clean close).
    truncated : bool
        True when bytes after the last complete chunk were ignored.
    samples : int
        Number of samples per channel.
    """

    def __init__(self, path, header, channels, events, summary, closed, truncated, samples):
        self.path = path
        self.header = header
        self.fs = float(header["fs"])
        self.channels = channels
        self.units = dict(zip(header["channels"], header["units"]))
        self.metadata = header.get("metadata", {})
        self.events = events
        self.summary = summary
        self.closed = closed
        self.truncated = truncated
        self.samples = samples

    def t(self):
        """Sample times, s (``k / fs``), as a list."""
        return [k / self.fs for k in range(self.samples)]


def _chunks(data, start, path):
    """Yield ``(kind, payload)`` of complete, intact chunks; stop at a bad tail."""
    pos = start
    n = len(data)
    while pos < n:
        if pos + _CHUNK_HEAD.size > n:
            return pos
        kind, length = _CHUNK_HEAD.unpack_from(data, pos)
        end = pos + _CHUNK_HEAD.size + length + _CRC.size
        if kind not in _KINDS or end > n:
            return pos
        payload = data[pos + _CHUNK_HEAD.size : end - _CRC.size]
        (crc,) = _CRC.unpack_from(data, end - _CRC.size)
        if crc != zlib.crc32(kind + payload):
            return pos
        yield kind, payload
        pos = end
    return pos


def read_record(path):
    """Read a record written by :class:`RecordWriter`, tolerating a truncated tail.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Record

    Raises
    ------
    RecordError
        When the file is missing, is not a record, has an unsupported version,
        or its header is unreadable (the message names the file).
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as exc:
        raise RecordError(f"{path}: cannot read record ({exc.strerror})") from exc
    if len(data) < _PREAMBLE.size or data[:8] != MAGIC:
        raise RecordError(f"{path}: not an rths record (bad magic)")
    _, version = _PREAMBLE.unpack_from(data, 0)
    if version != VERSION:
        raise RecordError(f"{path}: record version {version} is not supported (this reader knows {VERSION})")
    header = None
    flat = array("d")
    events = []
    summary = None
    last_kind = None
    gen = _chunks(data, _PREAMBLE.size, path)
    end = _PREAMBLE.size
    while True:
        try:
            kind, payload = next(gen)
        except StopIteration as stop:
            end = stop.value
            break
        last_kind = kind
        if kind == b"HEAD":
            header = json.loads(payload)
        elif header is None:
            raise RecordError(f"{path}: chunk {kind.decode()} before the header")
        elif kind == b"DATA":
            (first,) = _INDEX.unpack_from(payload, 0)
            nch = len(header["channels"])
            if first * nch != len(flat):
                raise RecordError(f"{path}: data chunk starts at sample {first}, expected {len(flat) // nch}")
            block = array("d")
            block.frombytes(payload[_INDEX.size :])
            if sys.byteorder == "big":  # pragma: no cover
                block.byteswap()
            flat.extend(block)
        elif kind == b"EVNT":
            events.append(json.loads(payload))
        elif kind == b"SUMM":
            summary = json.loads(payload)
    if header is None:
        raise RecordError(f"{path}: record header missing or truncated")
    names = header["channels"]
    nch = len(names)
    samples = len(flat) // nch
    channels = {name: flat[j::nch] for j, name in enumerate(names)}
    return Record(path, header, channels, events, summary, last_kind == b"SUMM", end < len(data), samples)
