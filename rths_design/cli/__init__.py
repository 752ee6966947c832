"""The ``rths`` command line.

Each subcommand lives in its own module in this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with
the parsed arguments; returns an exit code or None, and a dict to print with
``--json`` via :func:`emit`).  Modules are found automatically.

Errors: anything derived from :class:`rths_design.errors.RthsError`,
``ValueError``, ``OSError`` or the runtime's errors is printed as one line,
``rths <command>: error: <message>``, with exit code 2; ``--debug`` shows the
traceback instead (:func:`rths_runtime.cli.run_cli`, shared with
``python -m rths_runtime``).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import pkgutil
import sys

from rths_runtime.jsonio import dumps

__all__ = ["main", "build_parser", "emit", "DESIGN_STACK"]

#: Import names of the design stack (the ``design`` extra of the package); ``rths`` needs them all, the
#: runtime (``python -m rths_runtime``) none.
DESIGN_STACK = ("numpy", "scipy", "control", "cvxpy", "matplotlib")


def build_parser():
    """The ``rths`` argument parser with every subcommand module registered.

    Every module of this package whose name does not start with ``_`` is
    imported and its ``register(subparsers)`` called, in alphabetical order.

    Returns
    -------
    argparse.ArgumentParser
        Parser with the global ``--debug`` flag and one subparser per
        subcommand; parsed arguments carry ``command`` (the subcommand's name,
        or None) and the subcommand's ``func``.
    """
    parser = argparse.ArgumentParser(
        prog="rths",
        description="Real-time hybrid substructuring: design toolbox and runtime.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        module = importlib.import_module(f"{__name__}.{info.name}")
        module.register(sub)
    return parser


def emit(args, summary: dict, text: str | None = None):
    """Print ``summary`` as JSON when ``--json`` was given, else ``text``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments of the subcommand; JSON is printed when it has a
        true ``json`` attribute.
    summary : dict
        Machine-readable result, printed as indented strict JSON on stdout
        (:func:`rths_runtime.jsonio.jsonable`: numpy scalars and arrays become
        plain numbers and lists, complex numbers ``[real, imag]``, NaN and inf
        ``null``).
    text : str, optional
        Human-readable result, printed otherwise (nothing when None or empty).
    """
    if getattr(args, "json", False):
        print(dumps(summary, indent=2))
    elif text:
        print(text)


def main(argv=None):
    """Run the ``rths`` command line.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code: the subcommand's (0 when it returns None), 2 for a user
        error (printed as one line ``rths <command>: error: <message>`` on
        stderr, or raised with ``--debug``) or when no subcommand is given,
        130 when interrupted.
    """
    from rths_design.errors import RthsError
    from rths_runtime.cli import run_cli

    return run_cli(build_parser(), argv, "rths", (RthsError,))


def _entry():  # console script
    missing = [name for name in DESIGN_STACK if importlib.util.find_spec(name) is None]
    if missing:  # a runtime-only install (the lab PC): one line, no traceback
        print(f"rths: the design stack is not installed (missing {', '.join(missing)}): "
              f"pip install 'rths[design]'; the runtime alone runs as python -m rths_runtime run",
              file=sys.stderr)
        sys.exit(2)
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
