"""What the simulated cards share: channel checks, the watchdog latch in twin time, pacing, closing.

:class:`SimulatedCardBase` is a base of :class:`~rths_runtime.twin.card.TwinCard`
and :class:`~rths_runtime.twin.hydraulic.HydraulicCard`.  Both count twin time
``_t`` from the clock's start and advance it in ``read_sample``; the watchdog
counts twin time from the last :meth:`~SimulatedCardBase.watchdog_start` /
:meth:`~SimulatedCardBase.watchdog_reload` (made at the time of the last sample
read), and once it has expired every write is refused with
:data:`WATCHDOG_EXPIRED_CODE` until :meth:`~SimulatedCardBase.watchdog_clear`,
as on Quanser hardware.  When it expires is each card's own business (substep
or sample resolution): it compares ``_wd_deadline`` with its time and calls its
``_expire``.
"""

from __future__ import annotations

import math
import time

from ..card import Card, CardError

__all__ = ["WATCHDOG_EXPIRED_CODE", "SimulatedCardBase", "check_channels"]

WATCHDOG_EXPIRED_CODE = 1164
"""Error code of a write refused because the watchdog has expired (twin's own code)."""


def check_channels(name, channels, n_channels):
    """Channel numbers as ints, each in ``0..n_channels - 1``.

    Parameters
    ----------
    name : str
        Call named in the error message.
    channels : sequence of int
        The channels.
    n_channels : int
        Channels the card has.

    Returns
    -------
    list of int

    Raises
    ------
    CardError
        A channel that is not an int in range.
    """
    try:
        chans = [int(c) for c in channels]
    except (TypeError, ValueError) as exc:
        raise CardError(f"{name}: channels must be a sequence of ints, got {channels!r}") from exc
    for c, raw in zip(chans, channels):
        if isinstance(raw, bool) or c != raw or not 0 <= c < n_channels:
            raise CardError(f"{name}: channel {raw!r} is not one of 0..{n_channels - 1}")
    return chans


class SimulatedCardBase(Card):
    """Watchdog latch, pacing and close of a simulated card (see the module docstring).

    A subclass calls :meth:`_init_watchdog` in its constructor, keeps ``_t``
    (twin time, s), ``_ticks``, ``period``, ``paced``, ``_wall0`` and
    ``overruns``, sets ``ao_range_v`` (its D/A range, +/- V) and defines
    ``_check_open`` and ``_chans(name, channels)`` (checked channel list).
    """

    def _init_watchdog(self, n_channels):
        self._wd_timeout = None
        self._wd_deadline = math.inf
        self._wd_expired = False
        self._wd_ao = {c: 0.0 for c in range(n_channels)}
        self._wd_do = {}
        self._closed = False
        self._running = False

    def _check_writable(self, call):
        if self._wd_expired:
            raise CardError(f"{call}: the watchdog has expired; call watchdog_clear first", WATCHDOG_EXPIRED_CODE)

    def _open_clock(self, frequency, ai_channels, enc_channels, di_channels):
        """Checks of ``start_clock``: the card open and stopped, the rate, the channel lists (kept); the rate."""
        self._check_open()
        if self._running:
            raise CardError("start_clock: the clock is already running; call stop_clock first")
        try:
            frequency = float(frequency)
        except (TypeError, ValueError) as exc:
            raise CardError(f"start_clock: frequency must be a number in Hz, got {frequency!r}") from exc
        if not (math.isfinite(frequency) and 0 < frequency <= 1.0e5):
            raise CardError(f"start_clock: frequency {frequency!r} Hz is not in (0, 1e5]")
        self._ai_ch = self._chans("start_clock ai_channels", ai_channels)
        self._enc_ch = self._chans("start_clock enc_channels", enc_channels)
        self._di_ch = self._chans("start_clock di_channels", di_channels)
        return frequency

    def _begin_clock(self):
        """Twin time of the clock's start, tick count 0, the first read pending, the wall clock's origin."""
        self._t_start = self._t
        self._ticks = 0
        self._first = True
        self._running = True
        self._wall0 = time.perf_counter()

    def _write_do(self, channels, states):
        """``write_digital``'s checks, then the states into the pending outputs ``_do``."""
        self._check_open()
        chans = self._chans("write_digital", channels)
        states = list(states)
        if len(states) != len(chans):
            raise CardError(f"write_digital: {len(chans)} channels but {len(states)} states")
        self._check_writable("write_digital")
        for ch, s in zip(chans, states):
            if s not in (0, 1) or isinstance(s, float):
                raise CardError(f"write_digital: DO{ch} state must be 0 or 1, got {s!r}")
        for ch, s in zip(chans, states):
            self._do[ch] = int(s)

    def _pace(self):
        """Paced mode: sleep to the sample's wall-clock time; a sample more than a period late is an overrun."""
        target = self._wall0 + self._ticks * self.period
        now = time.perf_counter()
        if now < target:
            time.sleep(target - now)
        elif now - target > self.period:
            self.overruns += 1

    def stop_clock(self):
        """Stop the sample clock (safe when not started); twin time stops with it."""
        self._running = False

    def watchdog_set_expiration_state(self, ao_channels, volts, do_channels, states):
        """Outputs forced when the watchdog expires (default: all AO 0 V, DO unchanged).

        Parameters
        ----------
        ao_channels : sequence of int
            AO channels.
        volts : sequence of float
            Their expiration values, V, within +/- ``ao_range_v``.
        do_channels : sequence of int
            DO channels.
        states : sequence of int
            Their expiration states (0/1).
        """
        self._check_open()
        aoc = self._chans("watchdog_set_expiration_state ao_channels", ao_channels)
        doc = self._chans("watchdog_set_expiration_state do_channels", do_channels)
        volts, states = list(volts), list(states)
        if len(volts) != len(aoc) or len(states) != len(doc):
            raise CardError("watchdog_set_expiration_state: channel and value counts differ")
        limit = self.ao_range_v
        for ch, v in zip(aoc, volts):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not -limit <= v <= limit:
                raise CardError(f"watchdog_set_expiration_state: AO{ch} value {v!r} is outside +/-{limit:g} V")
            self._wd_ao[ch] = float(v)
        for ch, s in zip(doc, states):
            if s not in (0, 1):
                raise CardError(f"watchdog_set_expiration_state: DO{ch} state must be 0 or 1, got {s!r}")
            self._wd_do[ch] = int(s)

    def watchdog_start(self, timeout):
        """Arm the watchdog: it expires ``timeout`` s (> 0) of twin time after the last reload."""
        self._check_open()
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not (
                math.isfinite(timeout) and timeout > 0):
            raise CardError(f"watchdog_start: timeout must be a positive number of seconds, got {timeout!r}")
        self._wd_timeout = float(timeout)
        self._wd_deadline = self._t + self._wd_timeout
        self._wd_expired = False

    def watchdog_reload(self):
        """Reload the watchdog; False if it had already expired, True otherwise (also when not armed)."""
        self._check_open()
        if self._wd_expired:
            return False
        if self._wd_timeout is not None:
            self._wd_deadline = self._t + self._wd_timeout
        return True

    def watchdog_clear(self):
        """Clear an expired watchdog and disarm it; outputs can be written again."""
        self._check_open()
        self._wd_expired = False
        self._wd_timeout = None
        self._wd_deadline = math.inf

    def close(self):
        """Release the card (safe to call twice)."""
        self._running = False
        self._closed = True

    @property
    def t(self):
        """Twin time of the last sample (s)."""
        return self._t

    @property
    def watchdog_expired(self):
        """Whether the watchdog has expired and not been cleared."""
        return self._wd_expired
