"""What every bundle shares: the schema version, the canonical form and its SHA-256 seal, reading and parsing.

The seal is the SHA-256 of the canonical JSON of the document without its
``sha256`` key: ``json.dumps(doc, sort_keys=True, separators=(",", ":"),
ensure_ascii=True, allow_nan=False)`` encoded as UTF-8.  Any top-level key a
kind adds is covered by the seal automatically.  Parsing uses
:func:`json.loads` only (no ``eval``, no pickle, no imports named by the
file) and refuses ``NaN`` and ``Infinity``, so a bundle can never execute
code nor carry a non-finite number.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from rths_runtime.errors import BundleError

__all__ = ["SCHEMA_VERSION", "FS_RTOL", "MAX_BYTES", "canonical_json", "digest", "seal", "fail", "check_schema",
           "check_seal", "read_bundle_text", "parse_bundle_json", "plain_json"]

SCHEMA_VERSION = 1
#: Relative tolerance on the sample rate when checking a bundle against the loop's rate.
FS_RTOL = 1e-9
#: Largest bundle file read, bytes (a filter bundle is a few kB).
MAX_BYTES = 16 * 1024 * 1024


def canonical_json(document):
    """Canonical JSON text of ``document`` without its ``sha256`` key (the text that is hashed).

    Parameters
    ----------
    document : dict
        Bundle document of plain JSON values (dicts, lists, str, finite
        int/float, bool, None); a ``sha256`` key, if present, is left out.

    Returns
    -------
    str
        ``json.dumps`` with sorted keys, no whitespace (``","`` and ``":"``
        separators) and ASCII-only escapes.

    Raises
    ------
    ValueError
        When a number is not finite.
    TypeError
        When a value is not plain JSON (e.g. a numpy scalar).
    """
    body = {k: v for k, v in document.items() if k != "sha256"}
    return json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


def digest(document):
    """Lowercase hex SHA-256 of the UTF-8 :func:`canonical_json` of ``document``.

    Parameters
    ----------
    document : dict
        Bundle document (its ``sha256`` key, if any, is left out).

    Returns
    -------
    str
    """
    return hashlib.sha256(canonical_json(document).encode("utf-8")).hexdigest()


def seal(document):
    """Return a copy of ``document`` with its ``sha256`` seal set.

    Parameters
    ----------
    document : dict
        Bundle document of plain JSON values; an existing ``sha256`` key is
        replaced.  It is not modified (the copy is shallow).

    Returns
    -------
    dict
        The document with ``sha256`` set to :func:`digest` of its other keys.
    """
    out = dict(document)
    out.pop("sha256", None)
    out["sha256"] = digest(out)
    return out


def fail(source, message):
    """Raise the one-line :class:`~rths_runtime.errors.BundleError` ``"<source>: <message>"``.

    Parameters
    ----------
    source : str
        File name or ``"<string>"``.
    message : str
        What is wrong.
    """
    raise BundleError(f"{source}: {message}")


def check_schema(document, source):
    """Refuse anything but a JSON object of this runtime's schema version.

    Parameters
    ----------
    document : object
        The parsed document.
    source : str
        Name used in messages.
    """
    if not isinstance(document, dict):
        fail(source, "a bundle must be a JSON object")
    schema = document.get("schema")
    if isinstance(schema, bool) or schema != SCHEMA_VERSION:
        fail(source, f"unknown schema {schema!r} (this runtime reads schema {SCHEMA_VERSION})")


def check_seal(document, source):
    """Refuse a document whose ``sha256`` seal is missing or does not match its content.

    Parameters
    ----------
    document : dict
        The parsed document.
    source : str
        Name used in messages.
    """
    stored = document.get("sha256")
    if not isinstance(stored, str):
        fail(source, "has no 'sha256' seal")
    if stored != digest(document):
        fail(source, "SHA-256 seal does not match the content (corrupted or edited by hand)")


def read_bundle_text(path):
    """The UTF-8 text of a bundle file, refused when unreadable, too large or not UTF-8.

    Parameters
    ----------
    path : str or pathlib.Path
        The bundle file.

    Returns
    -------
    str
    """
    source = str(path)
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise BundleError(f"{source}: cannot read ({exc.strerror or exc})") from None
    if len(raw) > MAX_BYTES:
        raise BundleError(f"{source}: {len(raw)} bytes is larger than the {MAX_BYTES}-byte limit for a bundle")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise BundleError(f"{source}: not UTF-8 text") from None


def _reject_constant(name):
    raise ValueError(f"non-finite number {name} is not allowed")


def _finite_float(text):
    value = float(text)
    if value in (float("inf"), float("-inf")):  # 1e999: a number JSON has, a float has not
        raise ValueError(f"number {text[:40]} overflows a float")
    return value


def parse_bundle_json(text, source):
    """Parse bundle JSON text (no ``NaN``/``Infinity``); a one-line BundleError when it is not JSON.

    Parameters
    ----------
    text : str
        The JSON text.
    source : str
        Name used in messages.

    Returns
    -------
    object
        The parsed document (not yet checked).
    """
    try:
        return json.loads(text, parse_constant=_reject_constant, parse_float=_finite_float)
    except (ValueError, RecursionError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BundleError(f"{source}: not valid bundle JSON ({first})") from None


def plain_json(document, source):
    """``document`` after a JSON round trip, so what is sealed is exactly what a reader will parse.

    Parameters
    ----------
    document : dict
        A new document (numbers must be plain finite Python numbers).
    source : str
        Name used in messages (``"<new bundle>"``).

    Returns
    -------
    dict
    """
    try:
        return json.loads(json.dumps(document, allow_nan=False))
    except (TypeError, ValueError) as exc:
        raise BundleError(f"{source}: not plain finite JSON: {exc}") from exc
