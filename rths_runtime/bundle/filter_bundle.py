"""The filter bundle: a versioned, sealed, plain-JSON table of compensator filters.

Loading uses :func:`json.loads` only (no ``eval``, no pickle, no imports named
by the file), so a bundle can never execute code.  A loaded bundle has been
checked for: a known ``schema`` and ``kind``, the loop's sample rate, finite
numbers, second-order sections in ``scipy.signal.sosfilt`` convention whose
poles lie strictly inside the unit circle, and an intact SHA-256 seal.  The
schema is documented in ``docs/bundle.md``.

Document layout (schema 1)::

    {
      "schema": 1,                       # integer, SCHEMA_VERSION
      "kind": "filter",                  # what the bundle describes (see KINDS)
      "fs": 1000.0,                      # sample rate, Hz
      "filters": {                       # name -> filter
        "table_cmd": {
          "input":  {"name": "table_cmd", "unit": "m"},
          "output": {"name": "table_cmd", "unit": "m"},
          "sos": [[b0, b1, b2, 1.0, a1, a2], ...],
          "provenance": {...}            # free JSON: source record, fit, band, residuals
        }
      },
      "provenance": {...},               # free JSON about the whole bundle
      "sha256": "<hex>"                  # seal, see below (same for every kind)
    }

The seal (``sha256``) and the canonical form are those of every bundle
(:mod:`rths_runtime.bundle.seal`).

Extending: a new kind adds its name and a validator to ``_KIND_VALIDATORS``;
the ``filters`` table, when present, is checked the same way for every kind.
"""

from __future__ import annotations

import cmath
import json
import math
from pathlib import Path

from rths_runtime.dsp.sos import SosFilter
from rths_runtime.errors import BundleError

from .seal import (FS_RTOL, SCHEMA_VERSION, check_schema, check_seal, fail, parse_bundle_json, plain_json,
                   read_bundle_text, seal)

__all__ = ["KINDS", "FilterSpec", "Bundle", "filter_bundle", "dumps_bundle", "write_bundle", "loads_bundle",
           "load_bundle"]


class FilterSpec:
    """One filter of a bundle: sections, sample rate, what it reads and writes.

    Parameters
    ----------
    name : str
        Key of the filter in the bundle.
    sos : tuple of tuple of float
        Second-order sections in ``scipy.signal.sosfilt`` convention.
    fs : float
        Sample rate, Hz.
    input, output : dict
        ``{"name": channel, "unit": SI unit}`` of the filtered and the
        produced signal.
    provenance : dict
        Free JSON describing where the filter came from.
    """

    __slots__ = ("name", "sos", "fs", "input", "output", "provenance")

    def __init__(self, name, sos, fs, input, output, provenance):  # noqa: A002 - schema field names
        self.name = name
        self.sos = sos
        self.fs = fs
        self.input = input
        self.output = output
        self.provenance = provenance

    def make(self):
        """A fresh :class:`rths_runtime.dsp.SosFilter` with zero state."""
        return SosFilter(self.sos)

    def __repr__(self):
        return (f"FilterSpec({self.name!r}, {len(self.sos)} sections, fs={self.fs} Hz, "
                f"{self.input['name']} -> {self.output['name']})")


class Bundle:
    """A loaded, checked bundle.

    Attributes
    ----------
    schema : int
        Schema version.
    kind : str
        Bundle kind (``"filter"``).
    fs : float
        Sample rate, Hz.
    filters : dict of str to FilterSpec
        The filters, by name.
    provenance : dict
        Top-level provenance.
    document : dict
        The whole parsed document (read-only by convention).
    source : str
        File name, or ``"<string>"``.
    """

    def __init__(self, document, source):
        self.document = document
        self.source = source
        self.schema = document["schema"]
        self.kind = document["kind"]
        self.fs = float(document["fs"])
        self.provenance = document.get("provenance", {})
        self.filters = {
            name: FilterSpec(name, _sos_tuple(spec["sos"]), self.fs, spec["input"], spec["output"],
                             spec.get("provenance", {}))
            for name, spec in document.get("filters", {}).items()
        }

    def make_filter(self, name):
        """A fresh :class:`SosFilter` for filter ``name``; BundleError if there is none.

        Parameters
        ----------
        name : str
            Key of the filter in the bundle's ``filters`` table (by
            convention the name of the signal it filters, e.g. ``"table_cmd"``).

        Returns
        -------
        SosFilter
            A new filter with zero state; each call gives an independent one.

        Raises
        ------
        rths_runtime.errors.BundleError
            When the bundle has no filter of that name; the message lists
            those it has.
        """
        try:
            return self.filters[name].make()
        except KeyError:
            raise BundleError(
                f"{self.source}: no filter named {name!r} (has: {', '.join(sorted(self.filters)) or 'none'})"
            ) from None

    def __repr__(self):
        return f"Bundle({self.source!r}, kind={self.kind!r}, fs={self.fs} Hz, filters={sorted(self.filters)})"


def _sos_tuple(rows):
    return tuple(tuple(float(v) for v in row) for row in rows)


# --- validation -----------------------------------------------------------------

def _check_number(source, value, where):
    # bool is an int subclass; true/false is never a valid coefficient.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(source, f"{where} must be a number, got {type(value).__name__}")
    if not math.isfinite(value):
        fail(source, f"{where} must be finite, got {value!r}")
    return float(value)


def _check_signal(source, value, where):
    if not isinstance(value, dict) or not isinstance(value.get("name"), str) or not isinstance(
            value.get("unit"), str):
        fail(source, f"{where} must be an object with string fields 'name' and 'unit'")
    if not value["name"]:
        fail(source, f"{where}.name must not be empty")


def _section_poles(a1, a2):
    """Roots of z^2 + a1 z + a2, the poles of one section (a0 = 1)."""
    disc = cmath.sqrt(a1 * a1 - 4.0 * a2)
    return (-a1 + disc) / 2.0, (-a1 - disc) / 2.0


def _fmt_pole(pole):
    return f"{pole.real:.6g}" if pole.imag == 0.0 else f"{pole.real:.6g}{pole.imag:+.6g}j"


def _check_sos(source, rows, where):
    if not isinstance(rows, list) or not rows:
        fail(source, f"{where} must be a non-empty list of sections")
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != 6:
            fail(source, f"{where}[{i}] must be a list of 6 coefficients [b0, b1, b2, a0, a1, a2]")
        b0, b1, b2, a0, a1, a2 = (_check_number(source, v, f"{where}[{i}][{j}]") for j, v in enumerate(row))
        if a0 != 1.0:
            fail(source, f"{where}[{i}] must have a0 == 1 (scipy sosfilt convention), got {a0!r}")
        for pole in _section_poles(a1, a2):
            if abs(pole) >= 1.0:
                fail(source, f"{where}[{i}] is unstable: pole {_fmt_pole(pole)} has |z| = {abs(pole):.6g} >= 1")


def _check_filters(source, filters):
    if not isinstance(filters, dict):
        fail(source, "'filters' must be an object mapping names to filters")
    for name, spec in filters.items():
        where = f"filters[{name!r}]"
        if not isinstance(spec, dict):
            fail(source, f"{where} must be an object")
        for key in ("sos", "input", "output"):
            if key not in spec:
                fail(source, f"{where} lacks the field {key!r}")
        _check_sos(source, spec["sos"], f"{where}.sos")
        _check_signal(source, spec["input"], f"{where}.input")
        _check_signal(source, spec["output"], f"{where}.output")
        if "provenance" in spec and not isinstance(spec["provenance"], dict):
            fail(source, f"{where}.provenance must be an object")


def _validate_filter_kind(source, document):
    if "filters" not in document:
        fail(source, "a 'filter' bundle needs a 'filters' object")
    if not document["filters"]:
        fail(source, "a 'filter' bundle needs at least one filter")


#: Kind name -> validator(source, document) for the parts specific to that kind.
_KIND_VALIDATORS = {"filter": _validate_filter_kind}
KINDS = tuple(_KIND_VALIDATORS)


def _validate(document, source, fs=None, kind=None, sealed=True):
    check_schema(document, source)
    doc_kind = document.get("kind")
    if doc_kind not in _KIND_VALIDATORS:
        fail(source, f"unknown kind {doc_kind!r} (known: {', '.join(KINDS)})")
    if kind is not None and doc_kind != kind:
        fail(source, f"is a {doc_kind!r} bundle, expected {kind!r}")
    if sealed:
        check_seal(document, source)
    bundle_fs = _check_number(source, document.get("fs", "missing"), "fs")
    if bundle_fs <= 0.0:
        fail(source, f"fs must be > 0 Hz, got {bundle_fs!r}")
    if fs is not None and abs(bundle_fs - fs) > FS_RTOL * abs(fs):
        fail(source, f"sample rate {bundle_fs:g} Hz differs from the loop's {fs:g} Hz")
    if "provenance" in document and not isinstance(document["provenance"], dict):
        fail(source, "'provenance' must be an object")
    if "filters" in document:
        _check_filters(source, document["filters"])
    _KIND_VALIDATORS[doc_kind](source, document)


# --- building and writing (design side calls these) --------------------------

def filter_bundle(fs, filters, provenance=None):
    """Build and seal a ``"filter"`` bundle document.

    Parameters
    ----------
    fs : float
        Sample rate, Hz.
    filters : dict of str to dict
        Name -> ``{"sos": [[...6 floats...], ...], "input": {"name", "unit"},
        "output": {"name", "unit"}, "provenance": {...}}``; numbers must be
        plain Python floats/ints (convert numpy values first).
    provenance : dict, optional
        Top-level provenance (free JSON).

    Returns
    -------
    dict
        The sealed document, already validated (BundleError if not valid).
    """
    document = {
        "schema": SCHEMA_VERSION,
        "kind": "filter",
        "fs": float(fs),
        "filters": filters,
        "provenance": provenance or {},
    }
    document = seal(plain_json(document, "<new bundle>"))
    _validate(document, "<new bundle>")
    return document


def dumps_bundle(document):
    """JSON text of a sealed document (indented, keys sorted), validated first.

    Parameters
    ----------
    document : dict
        Sealed bundle document (from :func:`filter_bundle` or :func:`seal`).

    Returns
    -------
    str
        JSON text, one-space indents, sorted keys, ending with a newline.

    Raises
    ------
    rths_runtime.errors.BundleError
        When the document fails the checks a loader makes (schema, kind,
        numbers, stable sections, seal).
    """
    _validate(document, "<bundle>")
    return json.dumps(document, indent=1, sort_keys=True, allow_nan=False) + "\n"


def write_bundle(path, document):
    """Validate ``document`` and write it to ``path`` (UTF-8 JSON).

    Parameters
    ----------
    path : str or pathlib.Path
        File to write; an existing file is replaced.  Nothing is written when
        validation fails.
    document : dict
        Sealed bundle document (see :func:`dumps_bundle`).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    rths_runtime.errors.BundleError
        When the document is not a valid sealed bundle.
    """
    text = dumps_bundle(document)
    _write_atomically(path, text)
    return Path(path)


def _write_atomically(path, text):
    from rths_runtime.atomic import atomic_path

    with atomic_path(path) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


# --- loading ------------------------------------------------------------------

def loads_bundle(text, fs=None, kind=None, source="<string>"):
    """Parse and check a bundle from JSON text.

    Parameters
    ----------
    text : str
        JSON text.
    fs : float, optional
        The loop's sample rate, Hz.
    kind : str, optional
        Expected kind.
    source : str
        Name used in messages (a file name).

    Returns
    -------
    Bundle
    """
    document = parse_bundle_json(text, source)
    _validate(document, source, fs=fs, kind=kind)
    return Bundle(document, source)


def load_bundle(path, fs=None, kind=None):
    """Load and check a bundle file.

    Parameters
    ----------
    path : str or pathlib.Path
        The bundle file.
    fs : float, optional
        The loop's sample rate, Hz; a bundle made for another rate is refused.
    kind : str, optional
        Expected kind (for example ``"filter"``).

    Returns
    -------
    Bundle

    Raises
    ------
    rths_runtime.errors.BundleError
        Unreadable, not JSON, unknown schema or kind, wrong sample rate,
        non-finite or malformed numbers, unstable sections, or a broken seal;
        the one-line message starts with the file name.
    """
    return loads_bundle(read_bundle_text(path), fs=fs, kind=kind, source=str(path))
