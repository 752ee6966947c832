"""What the subcommands share: their ``register`` (:func:`subcommand`); output options, reading FRFs and
records, finishing.

An identification subcommand's options end with :func:`add_output_options`
(``-o``, an optional ``--plot``, ``--json``); its handler reads its inputs
with :func:`load_frfs` or :func:`load_record` and ends with :func:`finish`
(write the document, print the summary or the text).
"""

from __future__ import annotations

from rths_design.cli import emit
from rths_runtime.validate import finite, integer, nonnegative, option, positive

__all__ = ["subcommand", "add_output_options", "add_strict_option", "load_frfs", "load_record", "finish", "check_band", "write_outputs",
           "NUMBER", "POSITIVE", "NONNEGATIVE", "COUNT", "HERTZ"]

#: ``type=`` of options: any finite number; > 0; >= 0; an integer >= 1; a frequency >= 0 (Hz).
NUMBER = option(finite)
POSITIVE = option(positive)
NONNEGATIVE = option(nonnegative)
COUNT = option(integer, lo=1)
HERTZ = option(nonnegative, unit="Hz")


def subcommand(name, doc, help, arguments, run, inputs=(), outputs=()):
    """The ``register(subparsers)`` function of a subcommand module.

    ``register = subcommand("evaluate", __doc__, "one line", _arguments, _run)``
    at the end of a module gives :func:`rths_design.cli.build_parser` what it
    calls.

    Parameters
    ----------
    name : str
        The subcommand (``rths NAME``).
    doc : str
        The module's docstring; its first line is the command's description.
    help : str
        The command's line in ``rths --help``.
    arguments : callable
        ``arguments(parser)`` adds the positionals and options.
    run : callable
        The handler, called with the parsed arguments; returns the exit code.
    inputs, outputs : iterable of (str, str)
        ``(dest, option)`` of the files the command reads and writes, checked
        before it runs (:func:`rths_runtime.cli.declare_files`).

    Returns
    -------
    callable
        ``register(subparsers)``, which adds the subparser and sets ``func``.
    """
    def register(subparsers):
        p = subparsers.add_parser(name, help=help, description=doc.splitlines()[0])
        arguments(p)
        p.set_defaults(func=run)
        if inputs or outputs:
            from rths_runtime.cli import declare_files

            declare_files(p, inputs, outputs)
        return p

    register.__doc__ = f"""Add ``{name}`` to the ``rths`` parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The object returned by ``ArgumentParser.add_subparsers`` in
        :func:`rths_design.cli.build_parser`.

    Returns
    -------
    argparse.ArgumentParser
        The subcommand's parser (``func`` set to its handler).
    """
    return register


def add_output_options(p, output=None, *, json_help="print a JSON summary on stdout", plot_help=None,
                       required=True, flags=("-o", "--output"), dest="output"):
    """Add ``-o FILE`` (optional), ``--plot FILE`` (optional) and ``--json``, in that order.

    Parameters
    ----------
    p : argparse.ArgumentParser
        The subcommand's parser.
    output : (str, str), optional
        ``(metavar, help)`` of the file written; None adds no ``-o``.
    json_help : str
        Help of ``--json``.
    plot_help : str, optional
        Help of ``--plot FILE``; None adds no ``--plot``.
    required : bool
        Whether ``-o`` is required.
    flags : tuple of str
        Option strings of the output file.
    dest : str
        Attribute the output file is stored in.
    """
    if output is not None:
        metavar, help_ = output
        p.add_argument(*flags, dest=dest, required=required, default=None, metavar=metavar, help=help_)
    if plot_help is not None:
        p.add_argument("--plot", metavar="FILE", default=None, help=plot_help)
    p.add_argument("--json", action="store_true", help=json_help)


def add_strict_option(p):
    """Add ``--strict``: refuse a damaged record instead of reading its intact part (and warning once).

    Parameters
    ----------
    p : argparse.ArgumentParser
        A subcommand that reads records.
    """
    p.add_argument("--strict", action="store_true", help="refuse a damaged record (exit 2) instead of reading its intact part")


def load_frfs(paths):
    """Read FRF files (``rths frf`` output).

    Parameters
    ----------
    paths : list of str
        FRF JSON files.

    Returns
    -------
    list of rths_design.sysid.frf.FRF
    """
    from rths_design.sysid.frf import FRF

    return [FRF.from_json(path) for path in paths]


def load_record(path, channels=(), hint="", strict=False):
    """Read a record (any format :func:`rths_design.io.load_record` reads) that must have ``channels``.

    Parameters
    ----------
    path : str
        Record file.
    channels : iterable of str
        Channels it must have.
    hint : str
        Appended to the message when one is missing (what record to give).
    strict : bool
        Refuse a damaged native record (``--strict``) instead of reading its intact part.

    Returns
    -------
    rths_design.io.Record
    """
    from rths_design.errors import InputError
    from rths_design.io import load_record as load

    record = load(path, strict=strict)
    for name in channels:
        if name not in record.channels:
            raise InputError(f"{path}: lacks {name!r}{hint}")
    return record


def check_band(band, option="--band", *, nyquist=None):
    """``(lo, hi)`` of a ``--band LO HI`` option: finite, 0 <= lo < hi (and hi <= ``nyquist``); None passes.

    Parameters
    ----------
    band : sequence of two floats or None
        The option's values.
    option : str
        The option's name, for the message.
    nyquist : float, optional
        Upper limit of ``hi``, Hz.

    Returns
    -------
    tuple of float or None
    """
    from rths_runtime.validate import fail

    if band is None:
        return None
    lo, hi = (nonnegative(v, option, unit="Hz") for v in band)
    if not lo < hi:
        fail("LO < HI", f"{lo:g} {hi:g}", source=option, described=True)
    if nyquist is not None and hi > nyquist:
        fail(f"HI <= {nyquist:g} Hz", f"{hi:g} (past the Nyquist frequency {nyquist:g} Hz)", source=option,
             described=True)
    return lo, hi


def write_outputs(*outputs):
    """Write every output atomically, all or none: each ``(path, writer)`` is ``writer(temporary_path)``.

    Nothing is renamed into place unless every writer succeeded, so a figure
    that fails leaves no document behind (:func:`rths_runtime.atomic.atomic_paths`).

    Parameters
    ----------
    *outputs : (str or None, callable)
        Target path (None: skipped) and the function that writes it.
    """
    from rths_runtime.atomic import atomic_paths

    outputs = [(p, w) for p, w in outputs if p not in (None, "")]
    with atomic_paths(*(p for p, _ in outputs)) as tmps:
        for tmp, (_, writer) in zip(tmps, outputs):
            writer(tmp)


def finish(args, summary, text, document=None, path=None):
    """Write ``document`` to ``path`` (when both are given), then print ``summary`` or ``text``.

    Parameters
    ----------
    args : argparse.Namespace
        Parsed arguments (``--json`` picks the summary).
    summary : dict
        Machine-readable result.
    text : str
        Human-readable result.
    document : object with ``to_json(path)``, optional
        What the command identified.
    path : str, optional
        Where to write it.

    Returns
    -------
    int
        Exit code 0.
    """
    if document is not None and path:
        write_outputs((path, document.to_json))
    emit(args, summary, text)
    return 0
