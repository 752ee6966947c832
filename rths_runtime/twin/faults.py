"""Fault and delay schedule of the twin card (``TwinCard.inject``).

A fault is active while ``at <= t < at + duration`` in twin time ``t`` (s):
sensor faults are judged at the sample's tick time, actuator delays at each
integration substep.  Kinds and channels:

=============  ==========================================  ===================
kind           channel                                     value
=============  ==========================================  ===================
delay          "ai0".."ai4", "enc0".."enc2" (sensor paths),  extra delay (s),
               "ao0".."ao2" (actuator paths)                 0 .. MAX_DELAY_S
bias           "ai0".."ai7" or 0..7                          volts added
dropout        "ai0".."ai7", "enc0".."enc7" (int: AI)        None (hold last
                                                             reading) or the
                                                             constant to read
nonfinite      "ai0".."ai7" or 0..7                          None/"nan", "inf",
                                                             "-inf" or a float
limit_switch   1 or 2 (DI1 / DI2), or "di1"/"di2"            unused
amp_fault      None                                        unused
stall          None                                        unused; ``duration``
                                                             is the stall (s)
=============  ==========================================  ===================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import TwinError

__all__ = ["Fault", "make_fault", "KINDS", "MAX_DELAY_S", "N_CHANNELS", "delay_on", "actuator_delay",
           "amp_fault_injected", "limit_switch_forced", "dropout", "ai_faults", "piecewise_mean",
           "delayed_ao"]

KINDS = ("delay", "bias", "dropout", "nonfinite", "limit_switch", "amp_fault", "stall")
MAX_DELAY_S = 0.02
"""Largest injectable extra delay (s): 20 samples at 1 kHz."""
N_CHANNELS = 8
"""Channels per kind on the Q8-USB (AI, AO, ENC, DI, DO)."""

_SENSOR_DELAY = ("ai0", "ai1", "ai2", "ai3", "ai4", "enc0", "enc1", "enc2")
_ACTUATOR_DELAY = ("ao0", "ao1", "ao2")


@dataclass
class Fault:
    """One scheduled fault.

    Attributes
    ----------
    kind : str
        One of :data:`KINDS`.
    path : str or None
        ``"ai"``, ``"enc"``, ``"ao"`` or ``"di"`` (None for amp_fault, stall).
    channel : int or None
        Channel number on that path.
    at, end : float
        Active window ``[at, end)`` in twin time (s).
    value : float or None
        Kind-specific value (see the module docstring).
    held : float or int or None
        Dropout: the reading captured when the window opened.
    done : bool
        Stall: already executed.
    """

    kind: str
    path: str | None
    channel: int | None
    at: float
    end: float
    value: float | None = None
    held: float | int | None = field(default=None)
    done: bool = False

    def active(self, t):
        """Whether the fault is active.

        Parameters
        ----------
        t : float
            Twin time (s).

        Returns
        -------
        bool
        """
        return self.at <= t < self.end


def _number(name, value, *, minimum=None, allow_inf=False):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TwinError(f"inject: {name} must be a number, got {value!r}")
    value = float(value)
    if math.isnan(value) or (math.isinf(value) and not allow_inf):
        raise TwinError(f"inject: {name} must be finite, got {value!r}")
    if minimum is not None and value < minimum:
        raise TwinError(f"inject: {name} must be >= {minimum}, got {value!r}")
    return value


def _split(kind, channel, default_path, allowed_paths):
    if isinstance(channel, bool):
        raise TwinError(f"inject({kind!r}): channel must be a string like 'ai1' or an int, got {channel!r}")
    if isinstance(channel, int):
        path, number = default_path, channel
    elif isinstance(channel, str):
        name = channel.strip().lower()
        path = name.rstrip("0123456789")
        digits = name[len(path):]
        if not digits:
            raise TwinError(f"inject({kind!r}): channel {channel!r} has no channel number")
        number = int(digits)
    else:
        raise TwinError(f"inject({kind!r}): channel must be a string like 'ai1' or an int, got {channel!r}")
    if path not in allowed_paths or not 0 <= number < N_CHANNELS:
        raise TwinError(
            f"inject({kind!r}): channel {channel!r} is not one of the paths {', '.join(allowed_paths)} 0..7")
    return path, number


def make_fault(kind, channel=None, at=0.0, duration=math.inf, value=None):
    """Validate an ``inject`` call and build the :class:`Fault`.

    Parameters
    ----------
    kind : str
        One of :data:`KINDS`.
    channel : str or int or None
        See the module docstring.
    at : float
        Start in twin time (s), >= 0.
    duration : float
        Length of the window (s), > 0; may be inf except for ``stall``.
    value : float or str or None
        See the module docstring.

    Returns
    -------
    Fault
    """
    if kind not in KINDS:
        raise TwinError(f"inject: kind {kind!r} is not one of {', '.join(KINDS)}")
    at = _number("at", at, minimum=0.0)
    duration = _number("duration", duration, minimum=0.0, allow_inf=kind != "stall")
    if duration <= 0.0:
        raise TwinError(f"inject({kind!r}): duration must be > 0, got {duration!r}")
    end = at + duration
    if kind == "delay":
        if channel not in _SENSOR_DELAY + _ACTUATOR_DELAY:
            raise TwinError(
                f"inject('delay'): channel must be one of {', '.join(_SENSOR_DELAY + _ACTUATOR_DELAY)}, "
                f"got {channel!r}")
        path, number = _split(kind, channel, "ai", ("ai", "enc", "ao"))
        delay = _number("value (delay, s)", value, minimum=0.0)
        if delay > MAX_DELAY_S:
            raise TwinError(f"inject('delay'): value {delay!r} s exceeds the largest delay {MAX_DELAY_S} s")
        return Fault(kind, path, number, at, end, delay)
    if kind == "bias":
        path, number = _split(kind, channel, "ai", ("ai",))
        return Fault(kind, path, number, at, end, _number("value (bias, V)", value))
    if kind == "dropout":
        path, number = _split(kind, channel, "ai", ("ai", "enc"))
        if value is not None:
            value = _number("value (dropout level)", value)
            if path == "enc":
                if value != int(value):
                    raise TwinError(f"inject('dropout'): an encoder reads whole counts, got {value!r}")
                value = int(value)
        return Fault(kind, path, number, at, end, value)
    if kind == "nonfinite":
        path, number = _split(kind, channel, "ai", ("ai",))
        table = {None: math.nan, "nan": math.nan, "inf": math.inf, "+inf": math.inf, "-inf": -math.inf}
        if isinstance(value, str) or value is None:
            key = value.strip().lower() if isinstance(value, str) else None
            if key not in table:
                raise TwinError(f"inject('nonfinite'): value must be 'nan', 'inf' or '-inf', got {value!r}")
            level = table[key]
        elif isinstance(value, float) and not math.isfinite(value):
            level = value
        else:
            raise TwinError(f"inject('nonfinite'): value must be non-finite, got {value!r}")
        return Fault(kind, path, number, at, end, level)
    if kind == "limit_switch":
        path, number = _split(kind, channel, "di", ("di",))
        if number not in (1, 2):
            raise TwinError(f"inject('limit_switch'): channel must be 1 or 2 (DI1, DI2), got {channel!r}")
        return Fault(kind, path, number, at, end)
    if channel is not None:
        raise TwinError(f"inject({kind!r}): takes no channel, got {channel!r}")
    return Fault(kind, None, None, at, end)


# --- what the scheduled faults do at a time t (the card asks these) ----------------
def delay_on(faults, path, channel, t):
    """Injected delay on a sensor channel at ``t``: the first active ``delay`` fault wins.

    Parameters
    ----------
    faults : list of Fault
        The card's schedule, in injection order.
    path : str
        ``"ai"``, ``"enc"`` or ``"ao"``.
    channel : int
        Channel number.
    t : float
        Twin time, s.

    Returns
    -------
    float
        Seconds (0 when none is active).
    """
    for f in faults:
        if f.kind == "delay" and f.path == path and f.channel == channel and f.active(t):
            return f.value
    return 0.0


def actuator_delay(faults, channel, t):
    """Injected delay on an AO channel at ``t`` as the drive applies it: the last active fault wins.

    Parameters
    ----------
    faults : list of Fault
        The card's schedule, in injection order.
    channel : int
        AO channel.
    t : float
        Twin time, s.

    Returns
    -------
    float
        Seconds (0 when none is active).
    """
    value = 0.0
    for f in faults:
        if f.kind == "delay" and f.path == "ao" and f.channel == channel and f.active(t):
            value = f.value
    return value


def amp_fault_injected(faults, t):
    """Whether an injected ``amp_fault`` is active at ``t``.

    Parameters
    ----------
    faults : list of Fault
        The card's schedule.
    t : float
        Twin time, s.

    Returns
    -------
    bool
    """
    return any(f.kind == "amp_fault" and f.active(t) for f in faults)


def limit_switch_forced(faults, channel, t):
    """Whether a ``limit_switch`` fault forces DI ``channel`` at ``t``.

    Parameters
    ----------
    faults : list of Fault
        The card's schedule.
    channel : int
        DI channel (1 or 2).
    t : float
        Twin time, s.

    Returns
    -------
    bool
    """
    return any(f.kind == "limit_switch" and f.channel == channel and f.active(t) for f in faults)


def dropout(faults, path, channel, value, t, last):
    """A reading with an active ``dropout`` applied (held or forced), else ``value``.

    Parameters
    ----------
    faults : list of Fault
        The card's schedule; a dropout captures its held value on first use.
    path : str
        ``"ai"`` or ``"enc"``.
    channel : int
        Channel number.
    value : float or int
        The reading without the fault.
    t : float
        Twin time, s.
    last : float or int or None
        The previous reading of the channel (None before the first).

    Returns
    -------
    float or int
    """
    for f in faults:
        if f.kind == "dropout" and f.path == path and f.channel == channel:
            if f.active(t):
                if f.held is None:
                    f.held = f.value if f.value is not None else (last if last is not None else value)
                return f.held
    return value


def ai_faults(faults, channel, value, t, last):
    """An AI reading (V) with the active ``bias``, ``dropout`` and ``nonfinite`` faults applied.

    Parameters
    ----------
    faults : list of Fault
        The card's schedule.
    channel : int
        AI channel.
    value : float
        The reading without faults, V.
    t : float
        Twin time, s.
    last : float or None
        The previous reading of the channel (None before the first).

    Returns
    -------
    float
    """
    for f in faults:
        if f.path == "ai" and f.channel == channel and f.kind == "bias" and f.active(t):
            value += f.value
    value = dropout(faults, "ai", channel, value, t, last)
    for f in faults:
        if f.kind == "nonfinite" and f.channel == channel and f.active(t):
            return f.value
    return value


def piecewise_mean(history, a, b):
    """Mean over ``[a, b)`` of a piecewise-constant signal ``[(t_i, v_i), ...]`` (v_i from t_i on).

    Used for a delayed actuator path: the drive over a substep is the mean of
    the AO history shifted by the delay.

    Parameters
    ----------
    history : sequence of (float, float)
        Breakpoints ``(t_i, v_i)``, ascending in time.
    a, b : float
        Interval, s (``b > a``).

    Returns
    -------
    float
    """
    total = 0.0
    for i, (t_i, v_i) in enumerate(history):
        t_next = history[i + 1][0] if i + 1 < len(history) else math.inf
        lo = a if i == 0 else max(a, t_i)
        hi = min(b, t_next)
        if hi > lo:
            total += v_i * (hi - lo)
    return total / (b - a)


def delayed_ao(faults, ao, history, tau, h):
    """AO0..AO2 over the substep ``[tau, tau + h)`` with the active actuator ``delay`` faults applied.

    A delayed channel drives with the mean of its AO history over the
    substep shifted back by the delay (:func:`piecewise_mean`).

    Parameters
    ----------
    faults : list of Fault
        The card's schedule, in injection order (a later fault on the same
        channel wins).
    ao : sequence of float
        Latched AO values, V, indexed by channel.
    history : iterable of (float, tuple)
        ``(t, (AO0, AO1, AO2))`` each time the latched AO changed, ascending.
    tau : float
        Start of the substep, s.
    h : float
        Substep, s.

    Returns
    -------
    list of float
        AO0..AO2, V.
    """
    out = list(ao[:3])
    hist = list(history)
    for f in faults:
        if f.kind == "delay" and f.path == "ao" and f.active(tau):
            series = [(t_i, v[f.channel]) for t_i, v in hist]
            out[f.channel] = piecewise_mean(series, tau - f.value, tau - f.value + h)
    return out
