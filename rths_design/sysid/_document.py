"""The JSON documents of sysid (FRF, fit, shear building, cart drive): one mechanism.

A document class sets :attr:`JsonDocument.SCHEMA` (the ``schema`` field,
e.g. ``"rths.frf/1"``) and :attr:`JsonDocument.KIND` (its name in messages),
and implements ``_to_fields`` (its fields as a dict; a dataclass gets them by
default) and ``_from_fields`` (an instance from such a dict).  The mixin
provides ``to_dict``, ``to_json``, ``from_dict`` and ``from_json`` on top,
writing through :mod:`rths_runtime.jsonio` (strict JSON, NaN and inf as
``null``, files replaced atomically).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from rths_runtime.jsonio import dumps, jsonable, write_json

from rths_design.errors import InputError

__all__ = ["JsonDocument", "read_json"]


def read_json(text_or_path, kind):
    """Parse JSON text, or the JSON file at a path.

    Parameters
    ----------
    text_or_path : str or Path
        JSON text (starting with ``{`` or ``[``) or a file path.
    kind : str
        What the document is, for error messages.

    Returns
    -------
    obj : object
        The parsed JSON.
    source : str
        The file name, or ``kind`` for text.

    Raises
    ------
    InputError
        Naming the file, for an unreadable, binary or malformed file.
    """
    if isinstance(text_or_path, Path) or not str(text_or_path).lstrip().startswith(("{", "[")):
        source = str(text_or_path)
        try:
            text = Path(text_or_path).read_text()
        except OSError as exc:
            raise InputError(f"{source}: cannot read ({exc.strerror})") from exc
        except UnicodeDecodeError as exc:
            raise InputError(f"{source}: not valid JSON (binary file, expected an rths {kind})") from exc
    else:
        source, text = kind, str(text_or_path)
    try:
        return json.loads(text, parse_constant=_no_constant), source
    except _NonStandard as exc:
        raise InputError(f"{source}: expected strict JSON (numbers finite), found {exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{source}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc


class _NonStandard(ValueError):
    pass


def _no_constant(name):
    raise _NonStandard(name)


class JsonDocument:
    """Mixin: ``to_dict``/``to_json``/``from_dict``/``from_json`` of a schema-tagged document."""

    #: Value of the document's ``schema`` field.
    SCHEMA = ""
    #: Name of the document in error messages ("not an rths <KIND>").
    KIND = ""
    #: Indentation of :meth:`to_json` (None: one line).
    JSON_INDENT = 1

    def _to_fields(self):
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def _from_fields(cls, d):  # pragma: no cover - every document defines it
        raise NotImplementedError

    def to_dict(self):
        """Plain-JSON dictionary: ``schema`` first, then the fields (arrays as lists).

        Returns
        -------
        dict
        """
        return jsonable({"schema": self.SCHEMA, **self._to_fields()})

    def to_json(self, path=None):
        """Serialize to JSON text; also write it to ``path`` if given (atomically, newline-terminated).

        Parameters
        ----------
        path : str or Path, optional
            File to write.

        Returns
        -------
        str
        """
        if path is None:
            return dumps(self.to_dict(), indent=self.JSON_INDENT)
        return write_json(path, self.to_dict(), indent=self.JSON_INDENT).rstrip("\n")

    @classmethod
    def from_dict(cls, d, source=None):
        """Inverse of :meth:`to_dict`; InputError naming ``source`` if malformed.

        Parameters
        ----------
        d : dict
            As written by :meth:`to_dict`.
        source : str, optional
            Name used in error messages (default the document's kind).
        """
        source = cls.KIND if source is None else source
        if not isinstance(d, dict) or d.get("schema") != cls.SCHEMA:
            raise InputError(f"{source}: not an rths {cls.KIND} (expected schema '{cls.SCHEMA}')")
        try:
            return cls._from_fields(d)
        except InputError as exc:  # a checked field: the message already says which, what and found
            message = str(exc)
            prefix = f"{cls.KIND} "
            raise InputError(f"{source}: {message.removeprefix(prefix)}") from exc
        except (KeyError, TypeError, ValueError) as exc:  # an InputError of the constructor too
            what = f"missing {exc}" if isinstance(exc, KeyError) else str(exc)
            raise InputError(f"{source}: malformed {cls.KIND} ({what})") from exc

    @classmethod
    def from_json(cls, text_or_path):
        """Read from JSON text or a path to a JSON file.

        Parameters
        ----------
        text_or_path : str or Path
            JSON text (starting with ``{``) or a file path.
        """
        d, source = read_json(text_or_path, cls.KIND)
        return cls.from_dict(d, source)
