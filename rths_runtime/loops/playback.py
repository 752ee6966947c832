"""Open-loop playback of a table command (and of a free cart's), and the rig a spec names.

:func:`run_playback` plays commands through the one runner
(:func:`rths_runtime.loops.runner.run_loop`) with a :class:`PlaybackStep`;
the same step plays the table part of a whole test of Realization 0
(:func:`rths_runtime.loops.testrun.run_test`).
"""

from __future__ import annotations

import math
from operator import attrgetter

from rths_runtime import rig as _rig
from rths_runtime.errors import RuntimeFault
from rths_runtime.rig.drive import drive_voltage

from .runner import run_loop

__all__ = ["PlaybackError", "CartFeedForward", "PlaybackStep", "open_rig", "run_playback"]


class PlaybackError(RuntimeFault, ValueError):
    """A playback input (command, rig spec) is invalid; the message names it."""


def _twin_variation(spec, option):
    """The ``variation=V`` option of a twin spec (0 without it); a :class:`PlaybackError` naming a bad one."""
    if option is None:
        return 0.0
    key, _, value = option.partition("=")
    try:
        variation = float(value) if key == "variation" else None
    except ValueError:
        variation = None
    if variation is None or not math.isfinite(variation) or variation < 0:
        raise PlaybackError(f"rig spec {spec!r}: the twin's option must be 'variation=V' with V >= 0 "
                            f"(a unit of the twin; its seed is the run's --seed), got {option!r}")
    return variation


def open_rig(spec, fs=_rig.DEFAULT_RATE, seed=0, paced=False, **rig_kwargs):
    """Make a card and a :class:`~rths_runtime.rig.Rig` from a short spec.

    Parameters
    ----------
    spec : str
        ``"twin[:CONFIG[:variation=V]]"`` (the simulated twin, default
        configuration ``full``; ``variation=V`` makes it another unit,
        ``TwinCard(variation=V, seed=seed)``: the same seed is the same unit in
        every configuration) or ``"quanser[:CONFIG[:ID]]"`` (a Q8-USB through the Quanser
        SDK, default ``full`` and card ``"0"``).  CONFIG is one of
        ``rig.CONFIGURATIONS``.
    fs : float
        Loop rate, Hz.
    seed : int
        Twin's random seed (recorded; ignored by the Quanser card).
    paced : bool
        Twin only: pace samples to the wall clock (the Quanser card is always
        paced by its hardware clock).
    **rig_kwargs
        Passed to :class:`~rths_runtime.rig.Rig` (``limits``, ``gains``,
        ``recorder``, ``settle``...).

    Returns
    -------
    Rig
        Not started; its ``card`` attribute is the card (close it when done).
    """
    if not isinstance(spec, str) or not spec:
        raise PlaybackError(f"rig spec must be 'twin[:CONFIG]' or 'quanser[:CONFIG[:ID]]', got {spec!r}")
    parts = spec.split(":")
    kind = parts[0]
    config = parts[1] if len(parts) > 1 and parts[1] else "full"
    if config not in _rig.CONFIGURATIONS:
        raise PlaybackError(f"rig spec {spec!r}: configuration must be one of {', '.join(_rig.CONFIGURATIONS)}")
    if kind == "twin" and len(parts) <= 3:
        variation = _twin_variation(spec, parts[2] if len(parts) > 2 else None)
        from rths_runtime.twin.card import TwinCard  # numpy: only when the twin is asked for

        card = TwinCard(config=config, fs=fs, seed=seed, paced=paced, variation=variation)
    elif kind == "quanser" and len(parts) <= 3:
        from rths_runtime.card import QuanserCard

        card = QuanserCard("q8_usb", parts[2] if len(parts) > 2 else "0")
    else:
        raise PlaybackError(f"rig spec must be 'twin[:CONFIG]' or 'quanser[:CONFIG[:ID]]', got {spec!r}")
    meta = {"spec": spec, "seed": seed if kind == "twin" else None, "paced": paced if kind == "twin" else True}
    meta.update(rig_kwargs.pop("metadata", None) or {})
    try:
        return _rig.Rig(card, config, fs=fs, metadata=meta, **rig_kwargs)
    except BaseException:
        card.close()
        raise


class CartFeedForward:
    """Model-based feed-forward voltage of a cart's position loop, one sample at a time.

    ``V = (m (a_ref + a_floor) + beta v_ref + F_c tanh(v_ref / v_s)) / alpha``
    (the drive law :func:`rths_runtime.rig.drive.drive_voltage`) with
    ``v_ref``, ``a_ref`` the backward differences of the written reference
    and ``a_floor`` the measured absolute acceleration of the cart's floor
    (its inertia: the cart's own reaction moves the floor).  With the
    identified drive (``rths_design.sysid.cart.CartDriveFit``) the rig's PD
    loop only corrects what the model misses; on the twin this takes the
    cart's tracking from 2.4 dB / 57 deg to 0.3 dB / 2.2 deg over 0.5-10 Hz
    (docs/compensation.md).

    Parameters
    ----------
    mass : float
        Moving cart mass, kg.
    force_per_volt : float
        ``alpha``, N/V.
    damping : float
        ``beta``, back-EMF plus viscous, N s/m.
    coulomb : float
        ``F_c``, N.
    fs : float
        Loop rate, Hz.
    v_smooth : float
        ``v_s``, m/s.
    """

    __slots__ = ("mass", "alpha", "damping", "coulomb", "v_smooth", "fs", "_r1", "_r2")

    def __init__(self, mass, force_per_volt, damping, coulomb, fs, v_smooth=1e-3):
        values = {"mass": mass, "force_per_volt": force_per_volt, "damping": damping, "coulomb": coulomb,
                  "fs": fs, "v_smooth": v_smooth}
        for name, v in values.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v)) or v < 0 or (
                    v == 0 and name in ("mass", "force_per_volt", "fs", "v_smooth")):
                raise PlaybackError(f"cart feed-forward: {name} must be a finite number > 0 (>= 0 for damping "
                                    f"and coulomb), got {v!r}")
        self.mass, self.alpha, self.damping = float(mass), float(force_per_volt), float(damping)
        self.coulomb, self.fs, self.v_smooth = float(coulomb), float(fs), float(v_smooth)
        self._r1 = self._r2 = 0.0

    def step(self, ref, floor_acc):
        """Feed-forward voltage for this sample.

        Parameters
        ----------
        ref : float
            The cart's position reference written this sample, m.
        floor_acc : float
            Measured absolute acceleration of the cart's floor, m/s^2.

        Returns
        -------
        float
            Volts, to pass as the rig's ``cartN_ff``.
        """
        fs = self.fs
        v = (ref - self._r1) * fs
        a = (ref - 2.0 * self._r1 + self._r2) * fs * fs
        self._r2 = self._r1
        self._r1 = ref
        return drive_voltage(self.mass * (a + floor_acc), v, self.alpha, self.damping, self.coulomb, self.v_smooth)


def _validate_command(table_cmd, name="table_cmd"):
    try:
        cmd = [float(x) for x in table_cmd]
    except (TypeError, ValueError) as exc:
        raise PlaybackError(f"{name} must be a sequence of numbers (m): {exc}") from exc
    if not cmd:
        raise PlaybackError(f"{name} is empty")
    for k, x in enumerate(cmd):
        if not math.isfinite(x):
            raise PlaybackError(f"{name}[{k}] = {x!r} is not finite")
    return cmd


class _TrackingError:
    """The ``max_tracking_error`` bookkeeping of a playback step (the base of :class:`PlaybackStep` and the actuator's).

    A step computes sample ``k``'s command before the rig writes it, and a run
    can stop in between: :meth:`_track` takes each sample's error and counts
    the one before (written by then); :meth:`summary` counts the last one only
    when it was written.
    """

    def __init__(self):
        self._peak = 0.0  # over the samples before the last one computed
        self._last = 0.0  # the last one's error, counted once it is written
        self._k = -1

    def _track(self, k, error):
        """Sample ``k``'s tracking ``error`` (m, >= 0); the previous sample's counts from now on."""
        if self._last > self._peak:
            self._peak = self._last
        self._last = error
        self._k = k

    def summary(self, samples):
        """``max_tracking_error`` (m) over the first ``samples`` samples (those written).

        Parameters
        ----------
        samples : int
            Samples completed.

        Returns
        -------
        dict
        """
        peak = self._peak
        if samples > self._k >= 0 and self._last > peak:
            peak = self._last
        return {"max_tracking_error": peak}


class PlaybackStep(_TrackingError):
    """Open-loop playback as a loop step of :func:`~rths_runtime.loops.runner.run_loop`.

    Parameters
    ----------
    table_cmd : list of float
        Table position command, m, one value per sample.
    table_filter : SosFilter, optional
        Table compensator the command goes through.
    cart_cmd : list of float, optional
        Position command of cart ``cart`` relative to its floor, m, as long as
        ``table_cmd``.
    cart : int
        Which cart ``cart_cmd`` drives (1 or 2).
    cart_ff : CartFeedForward, optional
        Feed-forward voltage of the cart's position loop.

    Notes
    -----
    Records nothing of its own; reports ``max_tracking_error`` (m), the
    largest ``|table reference - measured table position|`` over the
    samples written.
    """

    channels = ()
    peaks = ()

    def __init__(self, table_cmd, table_filter=None, cart_cmd=None, cart=1, cart_ff=None):
        self.cmd = table_cmd
        self.table_filter = table_filter
        self.cart_cmd = cart_cmd
        self.cart = cart
        self.cart_ff = cart_ff
        self._floor_acc = attrgetter(f"floor{cart}_acc")
        super().__init__()

    def sample(self, k, s):
        """Table (and cart) references of sample ``k``; see the module docstring of the runner.

        Parameters
        ----------
        k : int
            Sample index.
        s : Sample
            The rig's reading of this sample.

        Returns
        -------
        tuple
            Arguments of :meth:`~rths_runtime.rig.Rig.write`.
        """
        ref = self.cmd[k]
        if self.table_filter is not None:
            ref = self.table_filter.step(ref)
        self._track(k, abs(ref - s.table_pos))
        if self.cart_cmd is None:
            return (ref,)
        c = self.cart_cmd[k]
        ff = self.cart_ff.step(c, self._floor_acc(s)) if self.cart_ff is not None else 0.0
        return (ref, c, 0.0, ff, 0.0) if self.cart == 1 else (ref, 0.0, c, 0.0, ff)


def run_playback(rig, table_cmd, recorder=None, status=None, raise_on_trip=False, cart_cmd=None, cart=1,
                 cart_ff=None, realtime=False):
    """Play a table displacement command (and a free cart's position command) open loop on the rig.

    Parameters
    ----------
    rig : Rig
        A rig, started or not (it is started here if needed and always shut
        down before returning).
    table_cmd : sequence of float
        Table position command, m, one value per sample at ``rig.fs``; it
        should start at rest at 0 (a step is a set-point-limit trip).
    recorder : str, os.PathLike or RecordWriter, optional
        Record of the run (every calibrated and raw channel, commands and
        events); overrides the rig's own ``recorder``.
    status : callable, optional
        Called with a one-line status string every
        :data:`~rths_runtime.loops.runner.STATUS_PERIOD` s of run time and
        once at the end.
    raise_on_trip : bool
        Re-raise the :class:`~rths_runtime.errors.InterlockTrip` after the
        summary is recorded (default: return the summary with ``tripped``).
    cart_cmd : sequence of float, optional
        Position command of cart ``cart`` relative to its floor, m, as long as
        ``table_cmd``; the cart must be free in the rig's configuration.
    cart : int
        Which cart ``cart_cmd`` drives (1 or 2).
    cart_ff : CartFeedForward, optional
        Feed-forward voltage for the cart's position loop, from the cart's
        reference and its floor's measured acceleration.
    realtime : bool
        Ask for real-time scheduling during the loop
        (:class:`~rths_runtime.loops.runner.RealtimeSection`).

    Returns
    -------
    dict
        ``samples``, ``duration`` (s), ``peaks`` (absolute peaks: m and m/s^2,
        per SI channel present), ``max_tracking_error`` (m), ``overruns``,
        ``max_compute`` (s), ``events``, ``tripped`` (bool), ``reason`` (str
        or None), ``record`` (path or None), ``realtime`` (notes).
    """
    cmd = _validate_command(table_cmd)
    ccmd = None
    if cart_cmd is not None:
        ccmd = _validate_command(cart_cmd, f"cart{cart}_cmd")
        if len(ccmd) != len(cmd):
            raise PlaybackError(f"cart{cart}_cmd has {len(ccmd)} samples but table_cmd has {len(cmd)}")
        if cart not in rig.carts:
            raise PlaybackError(f"cart {cart} is not free in configuration {rig.config!r} (free: "
                                f"{list(rig.carts) or 'none'})")
        if abs(ccmd[0]) > 1e-5:
            raise PlaybackError(f"cart{cart}_cmd starts at {1e3 * ccmd[0]:.3g} mm; it must start at rest at 0")
    elif cart_ff is not None:
        raise PlaybackError("cart_ff needs a cart_cmd")
    step = PlaybackStep(cmd, cart_cmd=ccmd, cart=cart, cart_ff=cart_ff)
    return run_loop(rig, step, len(cmd), section="playback", recorder=recorder, status=status,
                    raise_on_trip=raise_on_trip, realtime=realtime)
