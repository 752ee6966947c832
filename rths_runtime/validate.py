"""The one validation layer at the user boundary (standard library only).

Every check made on a value that came from a user (a command-line option, a
field of a file, an argument of a public function) raises
:class:`ValidationError` with one message template::

    SOURCE: NAME: expected WHAT, found WHAT

``SOURCE`` is the file or the option the value came from and ``NAME`` the
field inside it (either may be absent: an option is its own source).  For
example ``--max-hf-gain: expected a finite number, found nan`` or
``fit.json: num: expected finite numbers, found inf``.

The functions return the checked value (converted: :func:`finite` gives a
``float``, :func:`integer` an ``int``), so a boundary reads
``fs = positive(fs, "fs", source=path)``.  Booleans are never numbers
(JSON ``true`` is not a delay of 1 s).  :func:`option` turns a check into an
``argparse`` ``type=``, so a bad option fails while the command line is
parsed, before anything runs; :func:`input_file` and :func:`check_outputs`
check the files a command reads and writes (a directory is not a file, an
output that is one of the inputs is refused).

:data:`MAX_SAMPLES` bounds the length of any signal a command generates, so
an absurd duration is refused before memory is allocated.
"""

from __future__ import annotations

import argparse
import math
import numbers
import os
from pathlib import Path

from rths_runtime.errors import RuntimeFault

__all__ = ["ValidationError", "message", "fail", "describe", "finite", "positive", "nonnegative", "in_range",
           "integer", "choice", "mapping", "finite_list", "sample_count", "option", "input_file",
           "check_outputs", "figure_file", "same_file", "MAX_SAMPLES", "FIGURE_FORMATS"]

#: Largest number of samples a command generates (2.8 h at 1 kHz, 80 MB per float64 channel).
MAX_SAMPLES = 10_000_000


#: Extensions a figure can be written as (matplotlib's savefig formats).
FIGURE_FORMATS = ("png", "pdf", "svg", "svgz", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp", "pgf")


class ValidationError(RuntimeFault, ValueError):
    """A value from a user failed a check; the message follows :func:`message`."""


def describe(value):
    """How a found value is shown in a message: numbers as numbers, text quoted, containers by kind.

    Parameters
    ----------
    value : object
        The value found.

    Returns
    -------
    str
    """
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, str):
        return repr(value) if len(value) <= 40 else repr(value[:37] + "...")
    if isinstance(value, dict):
        return "a JSON object" if value else "an empty object"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}" if value else "an empty list"
    return f"a {type(value).__name__}"


def message(expected, found, *, name=None, source=None):
    """The one message template: ``SOURCE: NAME: expected WHAT, found WHAT``.

    Parameters
    ----------
    expected : str
        What was expected (``"a finite number > 0"``).
    found : str
        What was found, already described (:func:`describe`).
    name : str, optional
        The field or parameter.
    source : str or os.PathLike, optional
        The file or option it came from.

    Returns
    -------
    str
    """
    where = ": ".join(str(p) for p in (source, name) if p not in (None, ""))
    return f"{where}: expected {expected}, found {found}" if where else f"expected {expected}, found {found}"


def fail(expected, found, *, name=None, source=None, described=False):
    """Raise :class:`ValidationError` with :func:`message` (``found`` is a value, described here).

    Parameters
    ----------
    expected : str
        What was expected.
    found : object
        The value found (passed through :func:`describe`).
    name : str, optional
        The field or parameter.
    source : str or os.PathLike, optional
        The file or option.
    described : bool
        ``found`` is already text to show as it is (``"6000 dB"``).

    Raises
    ------
    ValidationError
        Always.
    """
    raise ValidationError(message(expected, found if described else describe(found), name=name, source=source))


def _is_number(value):
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _bounds_text(lo, hi, lo_open, hi_open):
    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {lo:g}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {hi:g}")
    return " and ".join(parts)


def finite(value, name=None, *, lo=None, hi=None, lo_open=False, hi_open=False, source=None, unit=None):
    """A finite real number (not a bool, not text), optionally within bounds.

    Parameters
    ----------
    value : object
        The value to check (int, float or a numpy scalar).
    name : str, optional
        The field or parameter, for the message.
    lo, hi : float, optional
        Bounds.
    lo_open, hi_open : bool
        Whether ``lo``/``hi`` themselves are excluded.
    source : str or os.PathLike, optional
        The file or option, for the message.
    unit : str, optional
        Unit said after the bounds in the message (``"s"``).

    Returns
    -------
    float

    Raises
    ------
    ValidationError
        Not a number, not finite, or out of bounds.
    """
    bounds = _bounds_text(lo, hi, lo_open, hi_open)
    expected = "a finite number" + (f" {bounds}" if bounds else "") + (f" {unit}" if unit and bounds else "")
    if not _is_number(value):
        fail(expected, value, name=name, source=source)
    x = float(value)
    if not math.isfinite(x):
        fail(expected, x, name=name, source=source)
    if lo is not None and (x < lo or (lo_open and x == lo)):
        fail(expected, value, name=name, source=source)
    if hi is not None and (x > hi or (hi_open and x == hi)):
        fail(expected, value, name=name, source=source)
    return x


def positive(value, name=None, *, hi=None, source=None, unit=None):
    """``value`` as a finite number > 0 and <= ``hi``; ``name``, ``source``, ``unit`` as in :func:`finite`."""
    return finite(value, name, lo=0.0, lo_open=True, hi=hi, source=source, unit=unit)


def nonnegative(value, name=None, *, hi=None, source=None, unit=None):
    """``value`` as a finite number >= 0 and <= ``hi``; ``name``, ``source``, ``unit`` as in :func:`finite`."""
    return finite(value, name, lo=0.0, hi=hi, source=source, unit=unit)


def in_range(value, lo, hi, name=None, *, source=None, unit=None):
    """A finite number in the closed interval [``lo``, ``hi``].

    Parameters
    ----------
    value : object
        The value to check.
    lo, hi : float
        Bounds (inclusive).
    name : str, optional
        The field or parameter.
    source : str or os.PathLike, optional
        The file or option.
    unit : str, optional
        Unit in the message.

    Returns
    -------
    float
    """
    return finite(value, name, lo=lo, hi=hi, source=source, unit=unit)


def integer(value, name=None, *, lo=None, hi=None, source=None):
    """A whole number (an int, or a float with no fraction; not a bool), optionally within bounds.

    Parameters
    ----------
    value : object
        The value to check.
    name : str, optional
        The field or parameter.
    lo, hi : int, optional
        Bounds (inclusive).
    source : str or os.PathLike, optional
        The file or option.

    Returns
    -------
    int
    """
    bounds = _bounds_text(lo, hi, False, False)
    expected = "an integer" + (f" {bounds}" if bounds else "")
    if not _is_number(value) or not math.isfinite(float(value)) or float(value) != int(float(value)):
        fail(expected, value, name=name, source=source)
    n = int(float(value))
    if (lo is not None and n < lo) or (hi is not None and n > hi):
        fail(expected, value, name=name, source=source)
    return n


def choice(value, options, name=None, *, source=None):
    """One of ``options``.

    Parameters
    ----------
    value : object
        The value to check.
    options : iterable
        The allowed values.
    name : str, optional
        The field or parameter.
    source : str or os.PathLike, optional
        The file or option.

    Returns
    -------
    object
        ``value``.
    """
    options = list(options)
    if not any(value == o and isinstance(value, bool) == isinstance(o, bool) for o in options):
        fail("one of " + ", ".join(describe(o) for o in options), value, name=name, source=source)
    return value


def mapping(value, name=None, *, source=None):
    """A JSON object (a dict).

    Parameters
    ----------
    value : object
        The value to check.
    name : str, optional
        The field or parameter.
    source : str or os.PathLike, optional
        The file or option.

    Returns
    -------
    dict
    """
    if not isinstance(value, dict):
        fail("a JSON object", value, name=name, source=source)
    return value


def finite_list(values, name=None, *, source=None, min_length=1):
    """A list of finite numbers (at least ``min_length``), as floats.

    Parameters
    ----------
    values : object
        The value to check (a list or tuple; numpy arrays via ``tolist``).
    name : str, optional
        The field or parameter.
    source : str or os.PathLike, optional
        The file or option.
    min_length : int
        Fewest entries accepted.

    Returns
    -------
    list of float
    """
    if hasattr(values, "tolist") and not isinstance(values, (list, tuple)):
        values = values.tolist()
    if not isinstance(values, (list, tuple)) or len(values) < min_length:
        fail(f"a list of at least {min_length} finite number(s)", values, name=name, source=source)
    out = []
    for v in values:
        if not _is_number(v) or not math.isfinite(float(v)):
            fail("finite numbers", v, name=name, source=source)
        out.append(float(v))
    return out


def sample_count(duration, fs, name="--duration", *, source=None, limit=MAX_SAMPLES):
    """The number of samples of ``duration`` seconds at ``fs``, refused beyond ``limit`` before allocating.

    Parameters
    ----------
    duration : float
        Length, s (finite, > 0).
    fs : float
        Sample rate, Hz (finite, > 0).
    name : str
        What the duration is called in the message.
    source : str, optional
        The file or option.
    limit : int
        Most samples accepted (default :data:`MAX_SAMPLES`).

    Returns
    -------
    int
        ``round(duration * fs)``.
    """
    duration = positive(duration, name, source=source, unit="s")
    fs = positive(fs, "fs" if source else "--fs", source=source, unit="Hz")
    n = duration * fs
    if n > limit:
        fail(f"at most {limit} samples ({limit / fs:g} s at {fs:g} Hz)", duration, name=name, source=source)
    return int(round(n))


def option(check, **bounds):
    """An ``argparse`` ``type=`` that parses a number and applies ``check`` (:func:`finite`, ...).

    The parser's error then reads ``--max-hf-gain: expected a finite number,
    found nan`` (with :class:`rths_runtime.cli.ArgumentParser`).

    Parameters
    ----------
    check : callable
        :func:`finite`, :func:`positive`, :func:`nonnegative` or :func:`integer`.
    **bounds
        Keywords of ``check`` (``lo``, ``hi``, ``unit``, ...).

    Returns
    -------
    callable
        ``type(text) -> float or int``; raises ``argparse.ArgumentTypeError``.
    """
    def parse(text):
        """The option's value, checked.

        Parameters
        ----------
        text : str
            The option's text on the command line.

        Returns
        -------
        float or int
            Raises ``argparse.ArgumentTypeError`` (one line) when the check fails.
        """
        try:
            value = float(text) if check is not integer else (int(text) if text.strip().lstrip("+-").isdigit()
                                                              else float(text))
        except ValueError:
            value = text
        try:
            return check(value, **bounds)
        except ValidationError as exc:
            raise argparse.ArgumentTypeError(str(exc).removeprefix(": ")) from None

    parse.__name__ = check.__name__
    return parse


def input_file(path, option=None, *, directory=False, missing_ok=False):
    """Check that ``path`` exists and is a file (or, with ``directory``, a folder) that can be read.

    Parameters
    ----------
    path : str or os.PathLike
        The path given.
    option : str, optional
        The option it was given to (the message's source is ``OPTION PATH``).
    directory : bool
        Expect a folder instead of a file.
    missing_ok : bool
        Let a path that does not exist pass (its reader reports it).

    Returns
    -------
    str
        ``path`` as a string.

    Raises
    ------
    ValidationError
        No such path (unless ``missing_ok``), a folder where a file is expected (or the reverse), or not
        readable.
    """
    path = os.fspath(path)
    source = _labelled(option, path)
    want = "a folder" if directory else "a file"
    if not os.path.exists(path):
        if missing_ok:  # the reader names a missing file in its own words, in the order it reads them
            return path
        raise ValidationError(message(want, "no such file or folder", source=source))
    if os.path.isdir(path) != directory:
        raise ValidationError(message(want, "a folder" if not directory else "a file", source=source))
    if not os.access(path, os.R_OK):
        raise ValidationError(message(f"{want} that can be read", "no read permission", source=source))
    return path


def _labelled(option, path):
    """``--opt PATH``, ``ROLE=PATH`` for an option ending in ``=``, or ``PATH`` alone."""
    if not option:
        return path
    return f"{option}{path}" if option.endswith("=") else f"{option} {path}"


def same_file(a, b):
    """Whether paths ``a`` and ``b`` name one file: the same resolved path, or the same inode (hard links).

    Parameters
    ----------
    a, b : str or os.PathLike
        Paths; either may not exist.

    Returns
    -------
    bool
    """
    try:
        if os.path.samefile(a, b):
            return True
    except OSError:
        pass
    return Path(a).resolve() == Path(b).resolve()


def check_outputs(outputs, inputs=()):
    """Refuse outputs that would destroy an input, or that cannot be written as files.

    Every output must differ from every input (:func:`same_file`) and from
    the other outputs, must not be an existing folder, and its folder must
    exist.

    Parameters
    ----------
    outputs : iterable of (str, str)
        ``(option, path)`` of each file the command writes (``("-o", "a.json")``).
    inputs : iterable of (str, str)
        ``(option or "", path)`` of each file it reads (a positional's option is ``""``).

    Raises
    ------
    ValidationError
        The first problem found.
    """
    outputs = [(opt, os.fspath(p)) for opt, p in outputs if p not in (None, "")]
    inputs = [(opt, os.fspath(p)) for opt, p in inputs if p not in (None, "")]
    for i, (opt, path) in enumerate(outputs):
        source = f"{opt} {path}"
        for in_opt, in_path in inputs:
            if same_file(path, in_path):
                what = f"the input {_labelled(in_opt, in_path)}"
                raise ValidationError(message("an output apart from the inputs", f"{what} (it would be destroyed)",
                                              source=source))
        for other_opt, other in outputs[:i]:
            if same_file(path, other):
                raise ValidationError(message("a file of its own", f"the same file as {other_opt} {other}",
                                              source=source))
        if os.path.isdir(path):
            raise ValidationError(message("a file to write", "a folder", source=source))
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise ValidationError(message("a file in an existing folder", f"no folder {folder}", source=source))


def figure_file(path, option="--plot"):
    """Check that ``path`` names a figure format :data:`FIGURE_FORMATS` by its extension.

    Parameters
    ----------
    path : str or os.PathLike
        The figure to write.
    option : str
        The option it was given to.

    Returns
    -------
    str
        ``path`` as a string.
    """
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lstrip(".").lower()
    if ext not in FIGURE_FORMATS:
        raise ValidationError(message("a figure file ending in ." + ", .".join(FIGURE_FORMATS[:4]) + ", ...",
                                      repr("." + ext) if ext else "no extension", source=f"{option} {path}"))
    return path
