"""Checks made on a playback before the rig is opened (standard library only).

Everything a run can know offline is checked here, before the card is opened
and so before the amplifier can be enabled; each failure is one line naming
the file and what was expected:

* the loop rate (:func:`check_loop_rate`): the hardware watchdog
  (``WATCHDOG_TIMEOUT``) must span at least :data:`WATCHDOG_PERIODS` sample
  periods, so one late sample does not expire it;
* a compensator's role and units (:func:`check_filter_role`): the signal it
  was designed on must be the command's (a table compensator never filters a
  cart command) and both its input and output units the command's (m);
* the filtered command over its whole length (:func:`check_command_range`):
  the filter is run over the command offline and the result checked against
  the rig's set-point limits (table stroke, velocity, acceleration; cart
  stroke);
* the configuration (:func:`free_carts`): a cart command needs its cart free.
"""

from __future__ import annotations

from rths_runtime import rig as _rig
from rths_runtime.errors import TestError
from rths_runtime.loops.preflight import check_feasible
from rths_runtime.rig.rig import _CONFIG

__all__ = ["WATCHDOG_PERIODS", "PlayCheckError", "check_loop_rate", "signal_role", "check_filter_role",
           "check_command_range", "free_carts"]

#: Sample periods the hardware watchdog must span (one late sample must not expire it).
WATCHDOG_PERIODS = 2


class PlayCheckError(TestError):
    """A playback would fail on the rig; found before anything moves (the message names the file)."""


def check_loop_rate(fs, source="the command"):
    """Refuse a loop rate the rig cannot run: the watchdog must span :data:`WATCHDOG_PERIODS` periods.

    Parameters
    ----------
    fs : float
        Loop rate, Hz.
    source : str
        The file the rate comes from (the message names it).

    Returns
    -------
    float
        ``fs``.

    Raises
    ------
    PlayCheckError
        ``fs`` below ``WATCHDOG_PERIODS / WATCHDOG_TIMEOUT`` (400 Hz with the 5 ms watchdog).
    """
    low = WATCHDOG_PERIODS / _rig.WATCHDOG_TIMEOUT
    if not fs >= low:
        raise PlayCheckError(f"{source}: fs: expected a loop rate >= {low:g} Hz (the {1e3 * _rig.WATCHDOG_TIMEOUT:g} "
                             f"ms hardware watchdog must span {WATCHDOG_PERIODS} sample periods), found {fs:g} Hz")
    return fs


def signal_role(name):
    """What a signal belongs to: ``"table"``, ``"cart1"``, ``"cart2"``, or the name itself.

    Parameters
    ----------
    name : str
        A channel name (``table_cmd``, ``cart1_pos``, ``floor1_acc``...).

    Returns
    -------
    str
    """
    for role in ("table", "cart1", "cart2"):
        if name == role or name.startswith(role + "_"):
            return role
    return name


def check_filter_role(spec, target, source, unit="m"):
    """Refuse a filter designed for another signal than ``target`` or in other units than the command's.

    Parameters
    ----------
    spec : rths_runtime.bundle.FilterSpec
        The filter (its ``input`` and ``output`` signals: ``name``, ``unit``).
    target : str
        ``"table"`` or ``"cartN"``: what the filter is about to filter.
    source : str
        The filter bundle's file.
    unit : str
        The command's unit.

    Raises
    ------
    PlayCheckError
        The filter's signals belong to another role, or their units are not ``unit``.
    """
    for what in ("input", "output"):
        sig = getattr(spec, what)
        name, sig_unit = sig.get("name", ""), sig.get("unit", "")
        if signal_role(name) != target:
            raise PlayCheckError(f"{source}: filter {spec.name!r} {what}: expected a {target} signal "
                                 f"({target}_cmd or {target}_pos), found {name!r}")
        if sig_unit != unit:
            raise PlayCheckError(f"{source}: filter {spec.name!r} {what} {name}: expected unit {unit!r} (the "
                                 f"command's), found {sig_unit!r}")


def check_command_range(command, source, limits=None, what="command"):
    """Check a (filtered) command over its whole length against the rig's set-point limits.

    Parameters
    ----------
    command : rths_runtime.loops.command.Command
        ``table_cmd`` and, optionally, ``cart_cmd`` (m) at ``fs``.
    source : str
        Where the command comes from, for the message.
    limits : rths_runtime.rig.TripLimits, optional
        The rig's limits (default :class:`~rths_runtime.rig.TripLimits`).
    what : str
        What the command is in the message (``"command"``, ``"compensated command"``).

    Returns
    -------
    dict
        The table's peaks (``stroke``, ``velocity``, ``acceleration``, SI) and ``cart_stroke`` (m).

    Raises
    ------
    PlayCheckError
        A sample not finite, or a peak beyond its limit (the message gives the largest scale that fits).
    """
    lim = limits or _rig.TripLimits()
    try:
        peaks = check_feasible(command.table_cmd, command.fs, lim, stroke_margin=0.0)
    except TestError as exc:
        raise PlayCheckError(f"{source}: {what} table_cmd: {str(exc).removeprefix('motion: table ')}") from None
    cart = command.cart_cmd or ()
    for k, v in enumerate(cart):
        if not v == v or abs(v) == float("inf"):
            raise PlayCheckError(f"{source}: {what} cart{command.cart}_cmd[{k}]: expected a finite number, found {v!r}")
    peak = max((abs(v) for v in cart), default=0.0)
    if peak > lim.cart_stroke:
        raise PlayCheckError(f"{source}: {what} cart{command.cart}_cmd peak {peak:.4g} m exceeds the cart stroke "
                             f"+/-{lim.cart_stroke:.4g} m; the scale must be at most {lim.cart_stroke / peak:.3g} "
                             f"times this one")
    return dict(peaks, cart_stroke=peak)


def free_carts(spec):
    """The carts free to move in the configuration of rig spec ``spec`` (``twin:bottom`` -> ``(1,)``).

    Parameters
    ----------
    spec : str
        ``twin[:CONFIG]`` or ``quanser[:CONFIG[:ID]]`` (default configuration ``full``).

    Returns
    -------
    tuple of int or None
        None for an unknown configuration (the rig's own check names it).
    """
    parts = str(spec).split(":")
    config = parts[1] if len(parts) > 1 and parts[1] else "full"
    return tuple(_CONFIG[config]["carts"]) if config in _CONFIG else None
