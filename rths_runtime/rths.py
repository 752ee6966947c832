"""Outer loops on the rig: open-loop playback of a table command (and of a free cart's).

The RTHS loops (Realization 1 and 2) are in :mod:`rths_runtime.realizations`;
all use the same split per-sample API of :class:`rths_runtime.rig.Rig`
(``read`` then ``write``).
"""

from __future__ import annotations

import math

from rths_runtime import rig as _rig
from rths_runtime.errors import InterlockTrip, RuntimeFault

__all__ = ["PlaybackError", "CartFeedForward", "open_rig", "run_playback", "status_line", "STATUS_PERIOD"]

#: s of run time between two status-callback calls.
STATUS_PERIOD = 0.1

_PEAK_FIELDS = ("table_pos", "table_acc", "floor1_acc", "floor2_acc", "cart1_pos", "cart2_pos")


class PlaybackError(RuntimeFault, ValueError):
    """A playback input (command, rig spec) is invalid; the message names it."""


def open_rig(spec, fs=_rig.DEFAULT_RATE, seed=0, paced=False, **rig_kwargs):
    """Make a card and a :class:`~rths_runtime.rig.Rig` from a short spec.

    Parameters
    ----------
    spec : str
        ``"twin[:CONFIG]"`` (the simulated twin, default configuration
        ``full``) or ``"quanser[:CONFIG[:ID]]"`` (a Q8-USB through the Quanser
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
    if kind == "twin" and len(parts) <= 2:
        from rths_runtime.twin.card import TwinCard  # numpy: only when the twin is asked for

        card = TwinCard(config=config, fs=fs, seed=seed, paced=paced)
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


def status_line(t, peaks, overruns):
    """One-line live status.

    Parameters
    ----------
    t : float
        Run time, s.
    peaks : dict
        Absolute peaks so far: ``table_pos`` (m, shown in mm) and the
        accelerations ``table_acc``, ``floor1_acc``, ``floor2_acc`` (m/s^2).
    overruns : int
        Deadline overruns so far.

    Returns
    -------
    str
    """
    acc = " ".join(
        f"{name.split('_')[0]} {peaks[name]:.2f}" for name in ("table_acc", "floor1_acc", "floor2_acc")
        if peaks.get(name, 0.0) > 0.0
    )
    return (f"t {t:7.2f} s | stroke {1e3 * peaks['table_pos']:6.2f} mm | acc (m/s^2) {acc} "
            f"| overruns {overruns}")


class CartFeedForward:
    """Model-based feed-forward voltage of a cart's position loop, one sample at a time.

    ``V = (m (a_ref + a_floor) + beta v_ref + F_c tanh(v_ref / v_s)) / alpha``
    with ``v_ref``, ``a_ref`` the backward differences of the written
    reference and ``a_floor`` the measured absolute acceleration of the
    cart's floor (its inertia: the cart's own reaction moves the floor).
    With the identified drive (``rths_design.sysid.cart.CartDriveFit``) the
    rig's PD loop only corrects what the model misses; on the twin this takes
    the cart's tracking from 2.4 dB / 57 deg to 0.3 dB / 2.2 deg over 0.5-10 Hz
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
        return (self.mass * (a + floor_acc) + self.damping * v + self.coulomb * math.tanh(v / self.v_smooth)) \
            / self.alpha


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


def run_playback(rig, table_cmd, recorder=None, status=None, raise_on_trip=False, cart_cmd=None, cart=1,
                 cart_ff=None):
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
        Called with a one-line status string every ``STATUS_PERIOD`` s of run
        time and once at the end.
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

    Returns
    -------
    dict
        ``samples``, ``duration`` (s), ``peaks`` (absolute peaks: m and m/s^2,
        per SI channel present), ``max_tracking_error`` (m), ``overruns``,
        ``max_compute`` (s), ``events``, ``tripped`` (bool), ``reason`` (str
        or None), ``record`` (path or None).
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
    floor_field = f"floor{cart}_acc"
    if recorder is not None:
        rig.attach_recorder(recorder)
    peaks = {name: 0.0 for name in _PEAK_FIELDS}
    fields = [f for f in _PEAK_FIELDS if f.startswith("table")]
    fields += [f"floor{f}_acc" for f in rig.floors] + [f"cart{c}_pos" for c in rig.cart_encoders]
    every = max(1, int(round(STATUS_PERIOD * rig.fs)))
    err_peak = 0.0
    reason = None
    trip = None
    n = 0
    completed = False
    try:
        try:
            if not rig.started:
                rig.start()
            for k, ref in enumerate(cmd):
                s = rig.read()
                if ccmd is None:
                    rig.write(ref)
                else:
                    c = ccmd[k]
                    ff = cart_ff.step(c, getattr(s, floor_field)) if cart_ff is not None else 0.0
                    if cart == 1:
                        rig.write(ref, cart1_ref=c, cart1_ff=ff)
                    else:
                        rig.write(ref, cart2_ref=c, cart2_ff=ff)
                n = k + 1
                e = abs(ref - s.table_pos)
                if e > err_peak:
                    err_peak = e
                for name in fields:
                    v = abs(getattr(s, name))
                    if v > peaks[name]:
                        peaks[name] = v
                if status is not None and n % every == 0:
                    status(status_line(s.t, peaks, rig.overruns))
        except InterlockTrip as exc:
            trip = exc
            reason = exc.reason
        completed = True
    finally:
        if not completed:  # a card error or an interrupt: still leave the rig safe
            rig.shutdown(summary={"playback": {"samples": n, "aborted": True}})
    summary = {
        "samples": n,
        "duration": n / rig.fs,
        "peaks": {k: peaks[k] for k in fields},
        "max_tracking_error": err_peak,
        "overruns": rig.overruns,
        "max_compute": rig.max_compute,
        "tripped": trip is not None,
        "reason": reason,
    }
    try:
        rig.shutdown(summary={"playback": summary})
    finally:
        summary["events"] = list(rig.events)
        summary["record"] = rig.recorder.path if rig.recorder is not None else None
    if status is not None:
        status(status_line(n / rig.fs, peaks, rig.overruns) + (f" | TRIPPED: {reason}" if reason else " | done"))
    if trip is not None and raise_on_trip:
        raise trip
    return summary
