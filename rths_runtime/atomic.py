"""Atomic writes (standard library only): a reader never sees a half-written file, an error leaves none.

A file is written to a temporary file in its target folder (same extension,
so writers that infer the format from it, ``numpy.savez`` and
``matplotlib``'s ``savefig``, behave as for the real name), which then
replaces the target with :func:`os.replace`.  On any error the temporary file
is removed and the target is untouched.

* :func:`atomic_path` -- a context manager yielding the temporary path;
* :func:`atomic_paths` -- several outputs as one transaction: nothing is
  renamed into place unless every writer succeeded (a figure that cannot be
  drawn leaves no JSON behind);
* :func:`atomic_write` -- ``writer(temporary_path)`` in one call.

Example
-------
>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> with atomic_path(folder / "a.txt") as tmp:
...     _ = pathlib.Path(tmp).write_text("done")
>>> (folder / "a.txt").read_text()
'done'
"""

from __future__ import annotations

import contextlib
import os
import tempfile

__all__ = ["atomic_path", "atomic_paths", "atomic_write", "temporary_name"]


def temporary_name(path):
    """A new, empty temporary file beside ``path`` with the same extension; its name.

    Parameters
    ----------
    path : str or os.PathLike
        The target; its folder must exist.

    Returns
    -------
    str
        Path of the temporary file (created, mode 0600).
    """
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    _, ext = os.path.splitext(base)
    fd, tmp = tempfile.mkstemp(prefix="." + base + ".", suffix=".tmp" + ext, dir=folder)
    os.close(fd)
    return tmp


def _discard(tmp):
    try:
        os.unlink(tmp)
    except OSError:
        pass


@contextlib.contextmanager
def atomic_paths(*paths, mode=0o644):
    """Temporary paths for ``paths`` (None entries stay None), renamed into place together on success.

    Parameters
    ----------
    *paths : str or os.PathLike or None
        Targets; None (an output not asked for) yields None.
    mode : int
        Permissions of the written files (default 0644: results are for
        everyone to read).

    Yields
    ------
    list of str or None
        One temporary path per target.
    """
    tmps = []
    try:
        for p in paths:
            tmps.append(None if p is None else temporary_name(p))
        yield tmps
        for tmp, p in zip(tmps, paths):
            if tmp is not None:
                os.chmod(tmp, mode)
        for tmp, p in zip(tmps, paths):
            if tmp is not None:
                os.replace(tmp, os.fspath(p))
    finally:
        for tmp in tmps:
            if tmp is not None and os.path.exists(tmp):
                _discard(tmp)


@contextlib.contextmanager
def atomic_path(path, mode=0o644):
    """A temporary path for ``path``, renamed onto it when the block ends without an error.

    Parameters
    ----------
    path : str or os.PathLike
        Target file.
    mode : int
        Permissions of the written file.

    Yields
    ------
    str
        The temporary path to write to.
    """
    with atomic_paths(path, mode=mode) as (tmp,):
        yield tmp


def atomic_write(path, writer, mode=0o644):
    """Call ``writer(temporary_path)`` and move the result onto ``path``; return ``writer``'s result.

    Parameters
    ----------
    path : str or os.PathLike
        Target file.
    writer : callable
        Writes the file given its path.
    mode : int
        Permissions of the written file.

    Returns
    -------
    object
        What ``writer`` returned.
    """
    with atomic_path(path, mode=mode) as tmp:
        return writer(tmp)
