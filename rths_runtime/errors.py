"""Runtime errors and the warnings the command line states (standard library only)."""

import contextlib
import sys
import warnings

__all__ = ["StatedWarning", "stated_warnings", "RuntimeFault", "BundleError", "RigError", "TwinError", "TestError",
           "InterlockTrip"]


class StatedWarning(UserWarning):
    """A warning the command line states once, in one line on stderr (``PROG COMMAND: warning: ...``)."""


class RuntimeFault(Exception):
    """Base class of errors the runtime reports to the user in one line."""


class BundleError(RuntimeFault, ValueError):
    """A bundle is malformed, tampered with, or does not fit this loop."""


class RigError(RuntimeFault, ValueError):
    """A rig parameter is invalid (the message names it)."""


class TwinError(RuntimeFault, ValueError):
    """Bad twin configuration, parameter or fault specification."""


class TestError(RuntimeFault, ValueError):
    """A test input (bundle, motion, scale, rig) is invalid; the message names it."""

    __test__ = False  # not a pytest test class despite its name


class InterlockTrip(RuntimeFault):
    """A run ended because an interlock tripped.  ``reason`` says which.

    The message is ``interlock tripped at t = <t> s: <reason>; record saved
    to <record>`` (the time and record parts only when given).

    Parameters
    ----------
    reason : str
        Which interlock and why, as ``"<kind>: <detail>"`` (for example
        ``"table_stroke: table_pos = 0.0731 m exceeds the limit +/-0.0722 m"``).
    t : float, optional
        Run time of the sample that tripped, s (``k / fs`` from the start of
        the run).
    record : str, optional
        Path of the run's record, saved with the tripping sample and event.
    """

    def __init__(self, reason: str, t: float | None = None, record: str | None = None):
        where = f" at t = {t:.3f} s" if t is not None else ""
        saved = f"; record saved to {record}" if record else ""
        super().__init__(f"interlock tripped{where}: {reason}{saved}")
        self.reason = reason
        self.t = t
        self.record = record


@contextlib.contextmanager
def stated_warnings(prefix):
    """State each :class:`~rths_runtime.errors.StatedWarning` raised inside once, as ``PREFIX: warning: TEXT``.

    Parameters
    ----------
    prefix : str
        ``"<prog> <command>"``; other warnings are shown as Python shows them.
    """
    seen = set()
    with warnings.catch_warnings():
        warnings.simplefilter("always", StatedWarning)
        shown = warnings.showwarning

        def show(message, category, filename, lineno, file=None, line=None):
            if not issubclass(category, StatedWarning):
                return shown(message, category, filename, lineno, file, line)
            text = str(message).splitlines()[0] if str(message) else category.__name__
            if text not in seen:
                seen.add(text)
                print(f"{prefix}: warning: {text}", file=sys.stderr)

        warnings.showwarning = show
        yield
