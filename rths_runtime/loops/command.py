"""The command file the runtime plays, read with the standard library only.

The design side writes excitations and table commands as ``.npz`` records
(``rths excite``, ``rths motion``: :func:`rths_design.io.save_record`); the
lab PC has no numpy, so this module reads them with :mod:`zipfile` and the
``.npy`` header parsed by :func:`ast.literal_eval` (never unpickling).  An
earlier run's record (:mod:`rths_runtime.log`, recognized by its magic bytes
whatever the extension) is read too: it replays its ``table_cmd`` only.

What is accepted (anything else is a one-line :class:`CommandError` naming
the file; the format is in ``docs/record-format.md``):

* arrays little-endian float64 (``<f8``), 1-D (channels, ``t``) or 0-d
  (``fs``); ``__meta__`` a 0-d little-endian unicode string (``<U``) holding
  JSON with ``units``, ``metadata`` and ``events``;
* the rate from ``fs``, or from a uniform ``t`` (relative step deviation at
  most :data:`TIME_TOLERANCE`), the two agreeing when both are given, and
  equal to the rate the caller asks for (the bundle's);
* a ``table_cmd`` channel and/or one of ``cart1_cmd``, ``cart2_cmd`` (m,
  the cart's position relative to its floor), all the same length, non-empty,
  finite, in ``m`` (or without a unit) and starting within
  :data:`START_TOLERANCE` of 0.

Example
-------
>>> from rths_runtime.loops.command import load_command
>>> cmd = load_command("blwn.npz", fs=1000.0)      # doctest: +SKIP
>>> cmd.fs, len(cmd.table_cmd), cmd.cart_cmd       # doctest: +SKIP
(1000.0, 30000, None)
"""

from __future__ import annotations

import ast
import json
import math
import os
import struct
import sys
import zipfile
from array import array
from dataclasses import dataclass, field

from rths_runtime import log as _log
from rths_runtime.errors import RuntimeFault

__all__ = ["CommandError", "Command", "load_command", "read_npz", "COMMAND_CHANNELS", "START_TOLERANCE",
           "TIME_TOLERANCE"]

#: Channels a command file may drive: the table, a free cart relative to its floor, or a servo-hydraulic
#: actuator's desired displacement (m).
COMMAND_CHANNELS = ("table_cmd", "cart1_cmd", "cart2_cmd", "act_cmd")
#: m; a command must start within this of 0 (a step is a set-point trip).
START_TOLERANCE = 1e-5
#: Largest relative deviation of a time step from the mean step (as :mod:`rths_design.io` reads).
TIME_TOLERANCE = 1e-3

_NPY_MAGIC = b"\x93NUMPY"
_RESERVED = ("fs", "t", "__meta__")


class CommandError(RuntimeFault, ValueError):
    """A command file is unreadable or unfit to play; the message names the file."""


@dataclass
class Command:
    """What to play: the table command and, optionally, a free cart's, at one rate.

    Parameters
    ----------
    fs : float
        Loop rate, Hz.
    table_cmd : list of float
        Table displacement command, m, one value per sample.
    metadata : dict, optional
        Copied into the run record's header (where the command came from).
    cart_cmd : list of float, optional
        Position command of cart ``cart`` relative to its floor, m.
    cart : int
        The cart ``cart_cmd`` drives.
    source : str, optional
        The file the command came from (error messages name it).
    act_cmd : list of float, optional
        Desired displacement of a servo-hydraulic actuator, m (a file with
        ``act_cmd`` drives the actuator only: ``table_cmd`` is then zeros).
    """

    fs: float
    table_cmd: object
    metadata: dict = field(default_factory=dict)
    cart_cmd: object = None
    cart: int = 1
    source: str | None = None
    act_cmd: object = None


def _fail(path, message):
    raise CommandError(f"{path}: {message}")


def _parse_npy(path, name, data):
    """``(descr, shape, payload)`` of one ``.npy`` member, refusing what the runtime does not read."""
    if data[:6] != _NPY_MAGIC or len(data) < 10:
        _fail(path, f"array '{name}' is not a .npy array")
    major = data[6]
    if major == 1:
        (hlen,), start = struct.unpack_from("<H", data, 8), 10
    elif major in (2, 3):
        if len(data) < 12:
            _fail(path, f"array '{name}' has a truncated header")
        (hlen,), start = struct.unpack_from("<I", data, 8), 12
    else:
        _fail(path, f"array '{name}' has .npy version {major}, not 1, 2 or 3")
    try:
        header = ast.literal_eval(data[start:start + hlen].decode("utf-8" if major == 3 else "latin-1"))
        descr, fortran, shape = header["descr"], header["fortran_order"], tuple(header["shape"])
    except (ValueError, SyntaxError, KeyError, TypeError, UnicodeDecodeError, MemoryError, RecursionError):
        _fail(path, f"array '{name}' has an unreadable .npy header")
    if not isinstance(descr, str) or not all(isinstance(d, int) and d >= 0 for d in shape) or len(shape) > 1 \
            or (fortran and len(shape) > 1):
        _fail(path, f"array '{name}' is {descr!r} with shape {shape}; the runtime reads 1-D arrays only")
    return descr, shape, data[start + hlen:]


def _floats(path, name, descr, shape, payload):
    if descr != "<f8":
        _fail(path, f"array '{name}' is {descr!r} with shape {shape}; the runtime reads little-endian float64 "
                    f"('<f8') 1-D arrays only")
    n = shape[0] if shape else 1
    if len(payload) != 8 * n:
        _fail(path, f"array '{name}' has {len(payload)} data bytes, its header says {8 * n}")
    values = array("d")
    values.frombytes(payload)
    if sys.byteorder == "big":  # pragma: no cover
        values.byteswap()
    return values


def _text(path, name, descr, shape, payload):
    if not (descr.startswith("<U") and descr[2:].isdigit()) or shape != ():
        _fail(path, f"array '{name}' is {descr!r} with shape {shape}; expected a little-endian string ('<U')")
    if len(payload) != 4 * int(descr[2:]):
        _fail(path, f"array '{name}' has {len(payload)} data bytes, its header says {4 * int(descr[2:])}")
    try:
        return payload.decode("utf-32-le").rstrip("\x00")
    except UnicodeDecodeError:
        _fail(path, f"array '{name}' is not valid UTF-32 text")


def read_npz(path, names=None):
    """Read float64 channels of an ``.npz`` record without numpy.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npz`` file (as :func:`rths_design.io.save_record` writes it).
    names : iterable of str, optional
        Channels to read (default: every array that is not ``fs``, ``t`` or
        ``__meta__``); only these, ``fs``, ``t`` and ``__meta__`` are
        decoded, so an unused array of another type does no harm.

    Returns
    -------
    arrays : dict
        Name -> ``array('d')`` for the channels read, plus ``t`` when present.
    fs : float or None
        The ``fs`` array's value, Hz (None without one).
    meta : dict
        The JSON of ``__meta__`` (``units``, ``metadata``, ``events``), ``{}`` without one.
    members : list of str
        Every array name in the file.

    Raises
    ------
    CommandError
        The file is missing, not a zip of ``.npy`` arrays, or an array read is
        not what the runtime reads (see the module docstring).
    """
    path = os.fspath(path)
    try:
        with zipfile.ZipFile(path) as z:
            members = z.infolist()
            # numpy writes .npy members only: another name is a damaged directory (a member lost unread)
            odd = [i.filename for i in members if not i.filename.endswith(".npy")]
            if odd:
                _fail(path, f"member {odd[0]!r}: expected a .npy array (NAME.npy), found another name")
            entries = {i.filename[:-4]: i.filename for i in members}
            if len(entries) != len(members):
                _fail(path, "two members of the same name (a damaged zip directory)")
            for info in members:  # opening checks the member's own header against the directory (its name)
                z.open(info).close()
            wanted = [n for n in entries if n not in _RESERVED] if names is None else list(names)
            arrays, fs, meta = {}, None, {}
            for name in [n for n in wanted if n in entries] + [n for n in ("t", "fs", "__meta__") if n in entries]:
                descr, shape, payload = _parse_npy(path, name, z.read(entries[name]))
                if name == "__meta__":
                    try:
                        meta = json.loads(_text(path, name, descr, shape, payload))
                    except ValueError:
                        _fail(path, "__meta__ is not valid JSON")
                    if not isinstance(meta, dict):
                        _fail(path, "__meta__ is not a JSON object")
                elif name == "fs":
                    values = _floats(path, name, descr, shape, payload)
                    if len(values) != 1:
                        _fail(path, f"'fs' has {len(values)} values, expected 1")
                    fs = values[0]
                else:
                    if not shape:
                        _fail(path, f"array '{name}' is a scalar; expected a 1-D channel")
                    arrays[name] = _floats(path, name, descr, shape, payload)
    except FileNotFoundError:
        _fail(path, "no such file")
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, NotImplementedError) as exc:
        _fail(path, f"not a readable .npz file ({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})")
    return arrays, fs, meta, sorted(entries)


def _rate(path, fs, t):
    """The file's sample rate from its ``fs`` and/or ``t`` (checked uniform and consistent)."""
    if t is not None:
        if len(t) < 2:
            _fail(path, f"time has {len(t)} sample(s); need at least 2 to know the rate")
        dt = (t[-1] - t[0]) / (len(t) - 1)
        if not dt > 0:
            _fail(path, "time does not increase")
        for k in range(1, len(t)):
            if abs(t[k] - t[k - 1] - dt) > TIME_TOLERANCE * dt:
                _fail(path, f"non-uniform time: step {k} is {t[k] - t[k - 1]:.6g} s, mean step {dt:.6g} s")
        rate = 1.0 / dt
        if fs is not None and abs(rate - fs) > TIME_TOLERANCE * fs:
            _fail(path, f"time gives fs = {rate:.6g} Hz but the file declares {fs:.6g} Hz")
        return rate if fs is None else fs
    if fs is None:
        _fail(path, "no 't' array and no 'fs'")
    return fs


def _read_native(path, strict=False):
    """Channels, rate, units and metadata of a run record; a damaged one replays its intact start only."""
    import warnings

    try:
        rec = _log.read_record(path, strict=strict)
    except _log.RecordError as exc:
        raise CommandError(str(exc).splitlines()[0]) from None
    channels = rec.channels
    if rec.damage:
        keep = rec.damage[0]["first_sample"]  # a command is played from its start, without holes
        if keep == 0:
            _fail(path, f"{rec.damage_text().removeprefix(path + ': ')}; nothing intact before the first damage "
                        f"to replay")
        channels = {name: values[:keep] for name, values in channels.items()}
        warnings.warn(f"{rec.damage_text()}; replaying its intact start, samples 0 to {keep} "
                      f"({100 * keep / rec.written_samples:.1f} %)", _log.RecordDamageWarning, stacklevel=3)
    return channels, rec.fs, rec.units, rec.metadata


def load_command(path, fs=None, strict=False):
    """Read and check the command to play from an ``.npz`` record or an earlier run's record.

    Parameters
    ----------
    path : str or os.PathLike
        ``.npz`` record with ``table_cmd`` and/or ``cart1_cmd``/``cart2_cmd``
        (m), or a run record (its ``table_cmd`` replays; its cart commands
        were what that run's loop commanded, not an excitation).
    fs : float, optional
        Rate the command must have, Hz (the bundle's); default: the file's.
    strict : bool
        Refuse a damaged run record; without it the record's intact start
        (before its first damaged chunk) replays, with a
        :class:`rths_runtime.log.RecordDamageWarning`.

    Returns
    -------
    Command
        ``metadata`` is ``{"command": {"path", "format", "metadata"}}``;
        ``table_cmd`` is all zeros when the file drives a cart only.

    Raises
    ------
    CommandError
        One line naming the file: unreadable, no command channel, both carts,
        unequal lengths, empty, not finite, not in m, not starting at 0, or at
        another rate than ``fs``.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as handle:
            native = handle.read(len(_log.MAGIC)) == _log.MAGIC
    except FileNotFoundError:
        _fail(path, "no such file")
    except OSError as exc:
        _fail(path, f"cannot read ({exc.strerror})")
    if native:
        channels, rate, units, meta = _read_native(path, strict)
        members = sorted(channels)
        carts = []
    else:
        channels, declared, info, members = read_npz(path, COMMAND_CHANNELS)
        rate = _rate(path, declared, channels.pop("t", None))
        units, meta = info.get("units", {}), info.get("metadata", {})
        if not isinstance(units, dict):
            _fail(path, "__meta__ units is not a JSON object")
        # a record of an earlier run (it has the encoder) replays its table command only
        carts = [] if "table_pos" in members else [c for c in (1, 2) if f"cart{c}_cmd" in channels]
    if not (isinstance(rate, float) and math.isfinite(rate) and rate > 0):
        _fail(path, f"sample rate {rate!r} Hz is not a finite positive number")
    if len(carts) > 1:
        _fail(path, "has both cart1_cmd and cart2_cmd; one cart per run")
    names = (["table_cmd"] if "table_cmd" in channels else []) + [f"cart{c}_cmd" for c in carts]
    if "act_cmd" in channels:
        if names:
            _fail(path, f"has act_cmd and {', '.join(names)}: an actuator command plays alone")
        names = ["act_cmd"]
    if not names:
        _fail(path, f"no {', '.join(COMMAND_CHANNELS[:3])} channel (or {COMMAND_CHANNELS[3]} for a servo-hydraulic "
                    f"actuator) to play (it has: {', '.join(members) or 'none'})")
    commands = {}
    for name in names:
        values = channels[name]
        unit = units.get(name, "")
        if unit not in ("m", ""):
            _fail(path, f"{name} is in '{unit}', expected m")
        if not len(values):
            _fail(path, f"{name} is empty")
        for k, v in enumerate(values):
            if not math.isfinite(v):
                _fail(path, f"{name}[{k}] = {v!r} is not finite")
        if abs(values[0]) > START_TOLERANCE:
            _fail(path, f"{name} starts at {1e3 * values[0]:.3g} mm; it must start at 0 "
                        f"(within {1e3 * START_TOLERANCE:g} mm)")
        commands[name] = values.tolist()
    lengths = {len(v) for v in commands.values()}
    if len(lengths) > 1:
        _fail(path, "unequal lengths: " + ", ".join(f"{k} {len(v)}" for k, v in commands.items()))
    if fs is not None and abs(rate - fs) > 1e-9 * fs:
        _fail(path, f"the command is at {rate:g} Hz, the bundle runs at {fs:g} Hz")
    n = lengths.pop()
    command = Command(rate, commands.get("table_cmd", [0.0] * n), source=path,
                      metadata={"command": {"path": path, "format": "rths-record" if native else "npz",
                                            "metadata": meta}})
    if "act_cmd" in commands:
        command.act_cmd = commands["act_cmd"]
    if carts:
        command.cart, command.cart_cmd = carts[0], commands[f"cart{carts[0]}_cmd"]
    return command
