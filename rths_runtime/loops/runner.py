"""The one outer loop every run uses: read, interlocks, step, write, record, status.

:func:`run_loop` drives a *loop step* on a :class:`~rths_runtime.rig.Rig`
for a given number of samples.  Per sample: ``rig.read()`` (the sensor
interlocks), ``step.sample(k, s)`` (the computation), the instability
detector when there is one, ``rig.write(...)`` (the servo, the command
interlocks and the record row), the peaks, and a status line every
:data:`STATUS_PERIOD` s.  A trip, whichever layer raises it, ends the loop
with a summary; any other error still shuts the rig down before it
propagates.  All safety limits are the rig's interlocks; the runner adds only
the detector, which trips through :meth:`~rths_runtime.rig.Rig.trip`.

A loop step is any object with

``sample(k, s)``
    Compute sample ``k`` from the rig's :class:`~rths_runtime.rig.Sample`
    ``s`` and return the positional arguments of
    :meth:`~rths_runtime.rig.Rig.write` (``table_ref, cart1_ref,
    cart2_ref, cart1_ff, cart2_ff``; as many as it drives).
``channels``
    ``(record channel, attribute, SI unit)`` of the signals the step
    records: the record's row gets ``attribute`` of the step (a dotted name
    reaches into a part of it) under ``channel``, by name.
``peaks``
    ``(summary name, attribute)`` of computed signals whose absolute peak
    the summary reports beside the measured ones (e.g. the numerical
    floor's acceleration).
``energy``
    J; read when the run has an instability detector.
``summary(samples)``
    Extra entries of the run's summary (a dict), given the number of
    samples completed (written).

The attribute getters are built once at start (:func:`operator.attrgetter`),
so a sample costs no name building and no dict.
"""

from __future__ import annotations

import gc
import os
from operator import attrgetter

from rths_runtime.errors import InterlockTrip
from rths_runtime.log import RecordWriter

__all__ = ["STATUS_PERIOD", "RealtimeSection", "status_line", "run_loop"]

#: s of run time between two status lines.
STATUS_PERIOD = 0.1


def status_line(t, peaks, overruns, extra=""):
    """One-line live status.

    Parameters
    ----------
    t : float
        Run time, s.
    peaks : dict
        Absolute peaks so far (SI): ``table_pos`` (shown in mm), ``cartN_pos``
        (mm, when non-zero) and the ``*_acc`` accelerations (m/s^2, when
        non-zero); on a servo-hydraulic actuator ``act_pos`` (mm) and
        ``act_force`` (N).
    overruns : int
        Deadline overruns so far.
    extra : str
        Appended (for example ``" | done"``).

    Returns
    -------
    str
    """
    if "act_pos" in peaks:  # a servo-hydraulic actuator: stroke and force
        return (f"t {t:7.2f} s | stroke {1e3 * peaks['act_pos']:6.2f} mm | force {peaks.get('act_force', 0.0):7.0f} N "
                f"| overruns {overruns}{extra}")
    acc = " ".join(f"{k.split('_')[0]} {v:.2f}" for k, v in peaks.items() if k.endswith("_acc") and v > 0.0)
    carts = " ".join(f"{k.split('_')[0]} {1e3 * v:.1f} mm" for k, v in peaks.items() if k.startswith("cart") and v > 0)
    return (f"t {t:7.2f} s | stroke {1e3 * peaks.get('table_pos', 0.0):6.2f} mm{' | ' + carts if carts else ''} "
            f"| acc (m/s^2) {acc} | overruns {overruns}{extra}")


class RealtimeSection:
    """Garbage collector off and, optionally, real-time priority for the loop's duration (a context manager).

    Parameters
    ----------
    realtime : bool
        Ask for SCHED_FIFO priority 50 where the OS allows it; :attr:`notes`
        says what was obtained.
    """

    def __init__(self, realtime):
        self.realtime = realtime
        self.notes = []
        self._gc = gc.isenabled()

    def __enter__(self):
        gc.collect()
        gc.disable()  # a collection pause is a few ms: longer than a sample
        if self.realtime and hasattr(os, "sched_setscheduler"):
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
                self.notes.append("SCHED_FIFO priority 50")
            except (OSError, AttributeError) as exc:
                self.notes.append(f"real-time priority not available ({exc})")
        return self

    def __exit__(self, *exc):
        if self._gc:
            gc.enable()
        if self.realtime and hasattr(os, "sched_setscheduler"):
            try:
                os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
            except (OSError, AttributeError):
                pass
        return False


def _getter(names):
    """A function of one object returning the tuple of its attributes ``names`` (dotted names allowed)."""
    if not names:
        return lambda obj: ()
    if len(names) == 1:
        get = attrgetter(names[0])
        return lambda obj: (get(obj),)
    return attrgetter(*names)


class _StepRecord(RecordWriter):
    """The rig's record row followed by the step's channels, filled by name when the rig appends a row.

    The rig fills its own row (:meth:`~rths_runtime.rig.Rig.record_layout`)
    and calls :meth:`append`; the step's attributes are read then, so a
    trip's ramp samples keep the last computed values.
    """

    def __init__(self, path, rig, step, metadata):
        names = [c for c, _, _ in step.channels]
        units = [u for _, _, u in step.channels]
        super().__init__(path, list(rig.names) + names, list(rig.units) + units, rig.fs, metadata)
        self._values = _getter([a for _, a, _ in step.channels])
        self._step = step
        self._n_rig = len(rig.names)
        self._row = [0.0] * (self._n_rig + len(names))

    def append(self, values):
        row = self._row
        row[:self._n_rig] = values
        row[self._n_rig:] = self._values(self._step)
        super().append(row)


def _attach_record(rig, step, recorder, metadata):
    """Record the run: the rig's own record, or the rig's row plus the step's channels and the metadata."""
    if isinstance(recorder, RecordWriter) or (not step.channels and metadata is None):
        rig.attach_recorder(recorder)
        return
    meta = rig.run_metadata()
    meta.update(metadata or {})
    rig.recorder = _StepRecord(recorder, rig, step, meta)


def run_loop(rig, step, n, *, section, recorder=None, metadata=None, status=None, raise_on_trip=False,
             realtime=False, detector=None, reference_energy=None, summary=None):
    """Run ``n`` samples of a loop step on the rig, record them and summarize the run.

    Parameters
    ----------
    rig : Rig
        Started or not (it is started here if needed); always shut down
        before returning.
    step : object
        The loop step (see the module docstring).
    n : int
        Samples to run.
    section : str
        Key of the run's summary in the record (``"playback"``, ``"test"``).
    recorder : str, os.PathLike or RecordWriter, optional
        Record of the run; a path gets the rig's channels plus the step's.
    metadata : dict, optional
        Extra record-header metadata (with a path ``recorder``).
    status : callable, optional
        Called with a one-line status every :data:`STATUS_PERIOD` s of run
        time and once at the end.
    raise_on_trip : bool
        Re-raise the :class:`~rths_runtime.errors.InterlockTrip` after the
        summary is recorded (default: return the summary with ``tripped``).
    realtime : bool
        Ask for real-time scheduling (:class:`RealtimeSection`).
    detector : InstabilityDetector, optional
        Fed ``step.energy`` and ``reference_energy[k]`` every sample; trips
        the rig (``"instability"``) when it fires.
    reference_energy : sequence of float, optional
        J, one per sample (with ``detector``).
    summary : dict, optional
        Entries added to the summary (e.g. the realization).

    Returns
    -------
    dict
        ``samples``, ``duration`` (s), ``peaks`` (absolute, SI: every
        measured channel and the step's ``peaks``), ``overruns``,
        ``max_compute`` (s), ``tripped``, ``reason``, ``realtime`` (notes),
        the step's and the caller's entries, ``detector_rate`` (1/s, with a
        detector), ``events`` and ``record`` (path or None).
    """
    if recorder is not None:
        _attach_record(rig, step, recorder, metadata)
    measured = list(rig.peak_channels)
    names = measured + [name for name, _ in step.peaks]
    measured_values = _getter(measured)
    computed_values = _getter([attr for _, attr in step.peaks])
    n_measured = len(measured)
    peaks = [0.0] * len(names)
    every = max(1, int(round(STATUS_PERIOD * rig.fs)))
    trip = None
    reason = None
    done = 0
    completed = False
    rt = RealtimeSection(realtime)
    try:
        with rt:
            try:
                if not rig.started:
                    rig.start()
                read, write, sample = rig.read, rig.write, step.sample
                for k in range(n):
                    s = read()
                    out = sample(k, s)
                    if detector is not None and detector.update(step.energy, reference_energy[k]):
                        rig.trip("instability", "num_energy", step.energy, None, "J",
                                 f"numerical substructure energy grows at {detector.rate:.3g} 1/s against the "
                                 f"input (limit {detector.growth_rate:.3g} 1/s)")
                    write(*out)
                    done = k + 1
                    for i, v in enumerate(measured_values(s)):
                        v = abs(v)
                        if v > peaks[i]:
                            peaks[i] = v
                    for i, v in enumerate(computed_values(step), n_measured):
                        v = abs(v)
                        if v > peaks[i]:
                            peaks[i] = v
                    if status is not None and done % every == 0:
                        status(status_line(s.t, dict(zip(names, peaks)), rig.overruns))
            except InterlockTrip as exc:
                trip = exc
                reason = exc.reason
            completed = True
    finally:
        if not completed:  # a card error or an interrupt: still leave the rig safe
            rig.shutdown(summary={section: {"samples": done, "aborted": True}})
    out = {
        "samples": done,
        "duration": done / rig.fs,
        "peaks": dict(zip(names, peaks)),
        "overruns": rig.overruns,
        "max_compute": rig.max_compute,
        "tripped": trip is not None,
        "reason": reason,
    }
    out.update(step.summary(done))
    out.update(summary or {})
    if detector is not None:
        out["detector_rate"] = detector.rate
    out["realtime"] = rt.notes
    try:
        rig.shutdown(summary={section: out})
    finally:
        out["events"] = list(rig.events)
        out["record"] = rig.recorder.path if rig.recorder is not None else None
    if status is not None:
        status(status_line(done / rig.fs, out["peaks"], rig.overruns, f" | TRIPPED: {reason}" if reason else " | done"))
    if trip is not None and raise_on_trip:
        raise trip
    return out
