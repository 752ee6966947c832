"""The ``rths`` command line.

Each subcommand lives in its own module in this package and exposes
``register(subparsers)``, which adds its parser and sets ``func`` (called with
the parsed arguments; returns an exit code or None, and a dict to print with
``--json`` via :func:`emit`).  Modules are found automatically.

Errors: anything derived from :class:`rths_design.errors.RthsError`,
``ValueError``, ``OSError`` or the runtime's errors is printed as one line,
``rths <command>: error: <message>``, with exit code 2; ``--debug`` shows the
traceback instead (:func:`rths_runtime.cli.run_cli`, shared with
``python -m rths_runtime``).  Option errors are one line too
(:class:`rths_runtime.cli.ArgumentParser`), numbers are checked as they are
parsed (:func:`rths_runtime.validate.option`), and the files a command reads
and writes are checked before it runs (:func:`rths_runtime.cli.declare_files`):
no input that is a folder, no output that is one of the inputs.
"""

from __future__ import annotations

import importlib
import importlib.util
import pkgutil
import sys
import warnings

from rths_runtime.cli import emit  # the one --json/text printer, shared with the runtime

__all__ = ["main", "build_parser", "emit", "restate_warnings", "DESIGN_STACK"]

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
    from rths_runtime.cli import ArgumentParser

    parser = ArgumentParser(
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

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        code = run_cli(build_parser(), argv, "rths", (RthsError,))
    if code != 2:  # an error is its one line alone
        restate_warnings(caught, f"rths {_command(argv)}".rstrip())
    return code


def _command(argv):
    words = sys.argv[1:] if argv is None else list(argv)
    return next((w for w in words if not w.startswith("-")), "")


def restate_warnings(caught, prog):
    """Print caught warnings as ours: one line each, ``PROG: warning: MESSAGE``, the same message once.

    Numerical warnings (numpy's ``RuntimeWarning``) are counted into one line
    instead of numpy's two per occurrence; the commands check what they write
    for finiteness themselves.

    Parameters
    ----------
    caught : list of warnings.WarningMessage
        From ``warnings.catch_warnings(record=True)``.
    prog : str
        The command, for the prefix (``"rths fit"``).
    """
    numeric, seen = [], []
    for w in caught:
        text = " ".join(str(w.message).split())
        if issubclass(w.category, RuntimeWarning):
            numeric.append(text)
        elif text not in seen:
            seen.append(text)
    for text in seen:
        print(f"{prog}: warning: {text}", file=sys.stderr)
    if numeric:
        kinds = sorted(set(numeric), key=numeric.index)
        print(f"{prog}: warning: {len(numeric)} numerical warning(s) in the computation: "
              f"{'; '.join(kinds[:3])}{'; ...' if len(kinds) > 3 else ''}", file=sys.stderr)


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
