"""The command lines' argument parsing (standard library only): one-line errors, the files a command names.

* :class:`ArgumentParser` -- argparse's errors as one line, ``PROG: error: OPTION: MESSAGE``, exit 2
  (no usage block), unrecognized arguments named by the subcommand they follow;
* :func:`declare_files` -- a subcommand says which options name files it reads and writes;
* :func:`check_files` -- :func:`rths_runtime.cli.run_cli` checks them before the command runs: an input
  that exists must be a readable file (a folder is not reported as missing), and an output must not be
  one of the inputs (same path or hard link) nor another output, nor a folder.

``rths`` (:mod:`rths_design.cli`) and ``python -m rths_runtime`` (:mod:`rths_runtime.cli`) share them.
"""

from __future__ import annotations

import argparse

__all__ = ["ArgumentParser", "declare_files", "check_files"]

_EXIT_INPUT = 2  # rths_runtime.cli.EXIT_INPUT: bad input


class ArgumentParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` whose errors are one line, ``PROG: error: OPTION: MESSAGE``, exit 2.

    The usage is not printed (``--help`` shows it); ``argument --x: ...``
    reads ``--x: ...``, the source first as in
    :func:`rths_runtime.validate.message`.  Subparsers inherit the class.

    Parameters
    ----------
    *args, **kwargs
        Those of ``argparse.ArgumentParser`` (``prog``, ``description``, ...).
    """

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.set_defaults(_prog=self.prog)  # the deepest subcommand's name wins: it is parsed last

    def parse_args(self, args=None, namespace=None):
        """Parse ``args`` into ``namespace``; unrecognized arguments are named by the subcommand they follow."""
        parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            prog = getattr(parsed, "_prog", None) or self.prog
            self.exit(_EXIT_INPUT, f"{prog}: error: unrecognized arguments: {' '.join(extras)}\n")
        return parsed

    def error(self, message):
        """Print ``message`` as one line on stderr and exit 2; ``message`` is argparse's text."""
        text = " ".join(str(message).split())
        text = text.removeprefix("argument ")
        self.exit(_EXIT_INPUT, f"{self.prog}: error: {text}\n")


def declare_files(p, inputs=(), outputs=(), extra=None):
    """Say which options of parser ``p`` name files it reads and writes, for :func:`check_files`.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    inputs, outputs : iterable of (str, str)
        ``(dest, label)``: the attribute of the parsed arguments (a path, a
        list of paths or None) and how the message names it (``"-o"``, or
        ``""`` for a positional).
    extra : callable, optional
        ``extra(args) -> (inputs, outputs)``, further ``(label, path)``
        pairs computed from the arguments (``ROLE=FILE`` items).
    """
    def files(args):
        def pairs(spec):
            out = []
            for dest, label in spec:
                value = getattr(args, dest, None)
                for path in value if isinstance(value, (list, tuple)) else [value]:
                    if path not in (None, ""):
                        out.append((label, path))
            return out

        ins, outs = pairs(inputs), pairs(outputs)
        if extra is not None:
            more_in, more_out = extra(args)
            ins, outs = ins + list(more_in), outs + list(more_out)
        return ins, outs

    p.set_defaults(_files=files)


def check_files(args):
    """Check the files the parsed ``args`` name (:func:`declare_files`) before the command runs.

    Every input that exists must be a readable file, not a folder (a missing one is
    left to its reader, which names it in its own order); every output must differ from the
    inputs and the other outputs (:func:`rths_runtime.validate.check_outputs`);
    a ``--plot`` output must name a figure format.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments; nothing is checked without a ``_files`` default.

    Raises
    ------
    rths_runtime.validate.ValidationError
        The first problem, in one line.
    """
    from rths_runtime.validate import check_outputs, figure_file, input_file

    files = getattr(args, "_files", None)
    if files is None:
        return
    inputs, outputs = files(args)
    for label, path in inputs:
        input_file(path, label or None, missing_ok=True)
    check_outputs(outputs, inputs)
    for label, path in outputs:
        if label == "--plot":
            figure_file(path, label)
