"""Crash-safe recording of every run (standard library only).

A record is one binary file: a fixed preamble, then length-prefixed chunks,
each closed by a CRC-32, written with ``os.write`` (so what was written is in
the kernel's page cache and survives the process being killed).  A reader
accepts every intact chunk, skips a corrupt or incomplete one and
resynchronizes on the next intact chunk, reporting each damaged span
(where, how much was lost).  The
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

from rths_runtime.errors import RuntimeFault, StatedWarning
from rths_runtime.jsonio import dumps

__all__ = [
    "MAGIC",
    "VERSION",
    "MAX_FLUSH_PERIOD",
    "RecordError",
    "RecordDamageWarning",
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


class RecordDamageWarning(StatedWarning):
    """A damaged record was read in part (the message is :meth:`Record.damage_text` and what was kept)."""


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
        Sample ``k`` is always at ``k / fs``: samples lost in a damaged span
        that intact chunks follow are NaN (``damage`` says where).
    units : dict
        Channel name -> unit string.
    events : list of dict
        Events in order (``t``, ``kind``, ``message`` and their data).
    summary : dict or None
        The SUMM chunk, None if the run did not close the record.
    closed : bool
        True when the record ends with its SUMM chunk (clean close).
    truncated : bool
        True when bytes after the last intact chunk were ignored.
    samples : int
        Number of samples per channel (NaN-filled gaps included).
    damage : list of dict
        One entry per damaged span (corrupt or incomplete chunks), in file
        order: ``offset`` and ``bytes`` (where in the file, how long),
        ``first_sample`` and ``t`` (s) of the first sample it concerns,
        ``samples`` and ``seconds`` lost, ``exact`` (False when the loss is
        estimated from the span's size: a damaged tail with no intact chunk
        after it), ``tail`` (True for a span that runs to the end of the file).
    """

    def __init__(self, path, header, channels, events, summary, closed, truncated, samples, damage=()):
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
        self.damage = list(damage)

    @property
    def partial(self):
        """True when part of the file was damaged or cut (see ``damage``)."""
        return bool(self.damage)

    @property
    def lost_samples(self):
        """Samples per channel lost in damaged spans (estimated for a damaged tail)."""
        return sum(d["samples"] for d in self.damage)

    @property
    def written_samples(self):
        """Samples the run wrote: those read plus those lost (estimated for a damaged tail)."""
        return self.samples + sum(d["samples"] for d in self.damage if d["tail"])

    @property
    def read_fraction(self):
        """Samples read intact over samples written; 1.0 for an intact record."""
        written = self.written_samples
        return 1.0 if written == 0 else (written - self.lost_samples) / written

    def damage_text(self):
        """One line: where the record is damaged and how much was lost ('' when intact).

        Returns
        -------
        str
            ``"<path>: damaged record: N span(s), first at byte B (t = T s); S samples
            (X s, P % of the run) lost, the rest read"``.
        """
        if not self.damage:
            return ""
        first = self.damage[0]
        lost = self.lost_samples
        about = "" if all(d["exact"] for d in self.damage) else "about "
        total = self.written_samples
        pct = 100.0 * lost / total if total else 100.0
        spans = len(self.damage)
        return (f"{self.path}: damaged record: {spans} damaged span{'s' if spans > 1 else ''}, first at byte "
                f"{first['offset']} (t = {first['t']:.3f} s); {about}{lost} samples ({lost / self.fs:.3f} s, "
                f"{pct:.1f} % of the run) lost"
                + (", the lost samples inside the record read as NaN" if any(not d["tail"] and d["samples"]
                                                                          for d in self.damage) else ""))

    def t(self):
        """Sample times, s (``k / fs``), as a list."""
        return [k / self.fs for k in range(self.samples)]


def _intact_at(data, pos):
    """``(kind, payload, end)`` of an intact chunk at ``pos``, or None."""
    n = len(data)
    if pos + _CHUNK_HEAD.size + _CRC.size > n:
        return None
    kind, length = _CHUNK_HEAD.unpack_from(data, pos)
    end = pos + _CHUNK_HEAD.size + length + _CRC.size
    if kind not in _KINDS or end > n:
        return None
    payload = data[pos + _CHUNK_HEAD.size : end - _CRC.size]
    (crc,) = _CRC.unpack_from(data, end - _CRC.size)
    if crc != zlib.crc32(kind + payload):
        return None
    return kind, payload, end


def _next_intact(data, pos):
    """Offset of the first intact chunk after ``pos`` (resynchronization), or None."""
    n = len(data)
    while True:
        hits = [h for h in (data.find(k, pos + 1) for k in _KINDS) if h >= 0]
        if not hits:
            return None
        pos = min(hits)
        if pos + _CHUNK_HEAD.size + _CRC.size > n:
            return None
        if _intact_at(data, pos) is not None:
            return pos


def _chunks(data, start):
    """Yield ``("chunk", offset, kind, payload)`` for intact chunks and ``("damage", offset, end)`` for
    each damaged span between them (the reader resynchronizes on the next intact chunk)."""
    pos = start
    n = len(data)
    while pos < n:
        got = _intact_at(data, pos)
        if got is not None:
            kind, payload, end = got
            yield "chunk", pos, kind, payload
            pos = end
            continue
        nxt = _next_intact(data, pos)
        yield "damage", pos, n if nxt is None else nxt
        if nxt is None:
            return
        pos = nxt


def _json_object(path, kind, payload, offset):
    try:
        obj = json.loads(payload)
    except (ValueError, UnicodeDecodeError, RecursionError):
        raise RecordError(f"{path}: {kind} chunk at byte {offset} is not valid JSON") from None
    if not isinstance(obj, dict):
        raise RecordError(f"{path}: {kind} chunk at byte {offset} is not a JSON object")
    return obj


def _check_header(path, header):
    """The HEAD chunk's fields: channel names, one unit each, a finite positive rate, metadata an object."""
    names, units, fs = header.get("channels"), header.get("units"), header.get("fs")
    if not (isinstance(names, list) and names and all(isinstance(c, str) and c for c in names)
            and len(set(names)) == len(names)):
        raise RecordError(f"{path}: header channels: expected a list of distinct names, found {names!r}"[:200])
    if not (isinstance(units, list) and len(units) == len(names) and all(isinstance(u, str) for u in units)):
        raise RecordError(f"{path}: header units: expected {len(names)} unit strings, found {units!r}"[:200])
    if isinstance(fs, bool) or not isinstance(fs, (int, float)) or not (math.isfinite(fs) and fs > 0):
        raise RecordError(f"{path}: header fs: expected a finite positive number of Hz, found {fs!r}")
    if not isinstance(header.get("metadata", {}), dict):
        raise RecordError(f"{path}: header metadata: expected a JSON object, found {header['metadata']!r}"[:200])


def read_record(path, strict=False):
    """Read a record written by :class:`RecordWriter`, reporting any damaged chunk.

    A corrupt or incomplete chunk is skipped and the reader resynchronizes on
    the next intact chunk (its kind, length and CRC-32 all check): the
    samples of a lost DATA chunk are NaN, so every sample keeps its time
    ``k / fs``, and ``Record.damage`` says where the damage is and how much
    was lost (``Record.damage_text()`` in one line).

    Parameters
    ----------
    path : str or os.PathLike
    strict : bool
        Refuse a damaged record (any entry in ``damage``) instead of reading
        its intact part.

    Returns
    -------
    Record

    Raises
    ------
    RecordError
        When the file is missing, is not a record, has an unsupported version,
        its header is damaged or inconsistent, a chunk that checks is not what
        its kind says, or (``strict``) any part of it is damaged; the message
        names the file.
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
    nch = 0
    damage = []  # [offset, end, first_sample, samples or None]
    for item in _chunks(data, _PREAMBLE.size):
        if item[0] == "damage":
            _, offset, stop = item
            damage.append([offset, stop, len(flat) // nch if nch else 0, None])
            continue
        _, offset, kind, payload = item
        last_kind = kind
        if kind == b"HEAD":
            if header is not None or offset != _PREAMBLE.size:
                raise RecordError(f"{path}: a second header chunk at byte {offset}")
            header = _json_object(path, "HEAD", payload, offset)
            _check_header(path, header)
            nch = len(header["channels"])
        elif header is None:
            raise RecordError(f"{path}: record header missing or damaged (the first intact chunk is "
                              f"{kind.decode()} at byte {offset})")
        elif kind == b"DATA":
            if len(payload) < _INDEX.size or (len(payload) - _INDEX.size) % (8 * nch):
                raise RecordError(f"{path}: data chunk at byte {offset} holds {len(payload)} bytes, not a sample "
                                  f"index and whole samples of {nch} channels")
            (first,) = _INDEX.unpack_from(payload, 0)
            have = len(flat) // nch
            gap = first - have
            if gap and not (damage and damage[-1][3] is None and gap > 0):
                raise RecordError(f"{path}: data chunk at byte {offset} starts at sample {first}, expected {have}")
            if damage and damage[-1][3] is None:
                damage[-1][3] = gap
                flat.extend(array("d", [math.nan]) * (gap * nch))
            block = array("d")
            block.frombytes(payload[_INDEX.size :])
            if sys.byteorder == "big":  # pragma: no cover
                block.byteswap()
            flat.extend(block)
        elif kind == b"EVNT":
            events.append(_json_object(path, "EVNT", payload, offset))
        elif kind == b"SUMM":
            summary = _json_object(path, "SUMM", payload, offset)
    if header is None:
        raise RecordError(f"{path}: record header missing or damaged")
    names = header["channels"]
    samples = len(flat) // nch
    written = summary.get("samples") if summary else None
    info = []
    for offset, stop, first, lost in damage:
        tail = lost is None
        exact = not tail
        if tail:  # no data chunk after it: the summary says how many were written, else estimate from size
            later = any(d[3] is None for d in damage if d[0] > offset)
            if not later and isinstance(written, int) and not isinstance(written, bool) and written >= samples:
                lost, exact = written - samples, True
            else:
                lost = -(-(stop - offset) // (8 * nch))
        info.append({"offset": offset, "bytes": stop - offset, "first_sample": first, "t": first / header["fs"],
                     "samples": lost, "seconds": lost / header["fs"], "exact": exact, "tail": tail})
    channels = {name: flat[j::nch] for j, name in enumerate(names)}
    rec = Record(path, header, channels, events, summary, last_kind == b"SUMM",
                 bool(damage) and damage[-1][1] == len(data), samples, info)
    if strict and rec.damage:
        raise RecordError(f"{rec.damage_text()}; refused (strict)")
    return rec
