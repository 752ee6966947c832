"""The one JSON helper of the project (standard library only).

Every file and printout the project writes as JSON goes through
:func:`jsonable`, which makes a value strict JSON without importing numpy:

- dicts, lists and tuples are converted element by element (tuples become
  lists; dict keys that JSON cannot hold become ``str``);
- numpy arrays and scalars are recognised by duck typing (``.tolist()``,
  then ``.item()``), so arrays become nested lists and ``np.float64`` a
  ``float``;
- complex numbers become ``[real, imag]``;
- ``NaN``, ``inf`` and ``-inf`` become ``None`` (JSON ``null``);
- paths (``os.PathLike``) become ``str``.

:func:`dumps` is :func:`json.dumps` of :func:`jsonable` with ``allow_nan=False``;
:func:`write_json` writes atomically: a temporary file in the target folder,
then :func:`os.replace`, so a reader never sees a half-written file.

Example
-------
>>> dumps({"gain": float("nan"), "poles": (1, 2)})
'{"gain": null, "poles": [1, 2]}'
"""

from __future__ import annotations

import json
import math
import os
import tempfile

__all__ = ["jsonable", "dumps", "write_json"]

_KEY_TYPES = (str, int, float, bool)


def _finite(value, nonfinite):
    if math.isfinite(value):
        return value
    return nonfinite(value) if callable(nonfinite) else nonfinite


def jsonable(obj, *, nonfinite=None, default=None):
    """Return ``obj`` made of dict, list, str, int, float, bool and None only.

    Parameters
    ----------
    obj : object
        Nested dicts, lists, tuples, Python and numpy scalars, numpy arrays,
        complex numbers and paths.
    nonfinite : object or callable, optional
        What ``NaN``, ``inf`` and ``-inf`` become: the value itself (default
        None, JSON ``null``), or, when callable, ``nonfinite(x)`` of the float.
    default : callable, optional
        Called with any other object; its result is converted in turn.  When
        None (default) such an object raises :class:`TypeError`.

    Returns
    -------
    object
        A value that ``json.dumps(..., allow_nan=False)`` accepts, provided
        ``nonfinite`` is itself JSON.

    Raises
    ------
    TypeError
        For an object that is none of the above and no ``default`` is given.
    ValueError
        For a container that contains itself.
    """
    path = set()  # ids of the containers being converted: a cycle is an error, as in json.dumps

    def nested(x, items):
        if id(x) in path:
            raise ValueError("circular reference")
        path.add(id(x))
        try:
            return items()
        finally:
            path.discard(id(x))

    def conv(x):
        if x is None or isinstance(x, bool):
            return x
        if isinstance(x, str):
            return str(x)
        if isinstance(x, int):
            return int(x)
        if isinstance(x, float):
            return _finite(float(x), nonfinite)
        if isinstance(x, dict):
            return nested(x, lambda: {(k if isinstance(k, _KEY_TYPES) or k is None else str(conv(k))): conv(v)
                                      for k, v in x.items()})
        if isinstance(x, (list, tuple)):
            return nested(x, lambda: [conv(v) for v in x])
        if isinstance(x, complex):
            return [_finite(x.real, nonfinite), _finite(x.imag, nonfinite)]
        if hasattr(x, "tolist"):  # numpy array or scalar
            y = x.tolist()
            if y is not x:
                return conv(y)
        if hasattr(x, "item"):
            return conv(x.item())
        if isinstance(x, os.PathLike):
            return os.fspath(x)
        if default is not None:
            return conv(default(x))
        raise TypeError(f"not JSON serializable: {type(x).__name__}")

    return conv(obj)


def dumps(obj, *, indent=None, nonfinite=None, default=None, **kwargs):
    """Strict JSON text of ``jsonable(obj)``.

    Parameters
    ----------
    obj : object
        Any value :func:`jsonable` accepts.
    indent : int, optional
        Passed to :func:`json.dumps` (None: one line).
    nonfinite : object or callable, optional
        See :func:`jsonable`.
    default : callable, optional
        See :func:`jsonable`.
    **kwargs
        Further :func:`json.dumps` keywords (``sort_keys``, ``separators``).

    Returns
    -------
    str
    """
    return json.dumps(jsonable(obj, nonfinite=nonfinite, default=default), indent=indent,
                      allow_nan=False, **kwargs)


def write_json(path, obj, *, indent=2, nonfinite=None, default=None, **kwargs):
    """Write ``dumps(obj)`` plus a newline to ``path`` atomically.

    The text goes to a temporary file in the folder of ``path``, which then
    replaces ``path`` with :func:`os.replace`; on any error the temporary
    file is removed and ``path`` is untouched.

    Parameters
    ----------
    path : str or os.PathLike
        Target file; its folder must exist.
    obj : object
        Any value :func:`jsonable` accepts.
    indent : int, optional
        Indentation (default 2; None writes one line).
    nonfinite : object or callable, optional
        See :func:`jsonable`.
    default : callable, optional
        See :func:`jsonable`.
    **kwargs
        Further :func:`json.dumps` keywords.

    Returns
    -------
    str
        The text written.
    """
    text = dumps(obj, indent=indent, nonfinite=nonfinite, default=default, **kwargs) + "\n"
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a written result is for everyone to read
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return text
