"""Run tests on the rig or the twin from design-side code (notebooks, demo).

A thin layer over :mod:`rths_runtime.loops`: open the rig named by a spec, play
a table command open loop into a record file, and load that record back as a
:class:`rths_design.io.Record`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["play", "log_truth", "attach_truth", "TRUTH_CHANNELS"]

#: Twin ground-truth signals :func:`log_truth` keeps, and their record names.
TRUTH_CHANNELS = {"floor1_acc": "true_floor1_acc", "floor2_acc": "true_floor2_acc", "table_pos": "true_table_pos"}


def log_truth(card):
    """Log the twin's true floor accelerations and table position at every sample the card returns.

    The twin knows what its sensors only estimate; comparing tests on the
    truth measures the method without sensor noise (the measured channels
    stay in the record for the lab view).

    Parameters
    ----------
    card : rths_runtime.twin.card.TwinCard
        The twin's card (before the run starts).

    Returns
    -------
    list of tuple
        Filled during the run with one ``(floor1_acc, floor2_acc, table_pos)``
        tuple per sample read (settling included: take the last ``n``), SI.
    """
    log = []
    read = card.read_sample
    truth = card.truth

    def read_sample():
        out = read()
        tr = truth()
        log.append((tr["floor1_acc"], tr["floor2_acc"], tr["table_pos"]))
        return out

    card.read_sample = read_sample
    return log


def attach_truth(record, log):
    """Add the last ``record.n`` entries of a :func:`log_truth` log to ``record`` as ``true_*`` channels.

    Parameters
    ----------
    record : rths_design.io.Record
        The run's record (modified in place and returned).
    log : list of tuple
        From :func:`log_truth`.

    Returns
    -------
    rths_design.io.Record
    """
    rows = np.asarray(log[-record.n:], float)
    for j, name in enumerate(TRUTH_CHANNELS.values()):
        record.channels[name] = rows[:, j].copy()
        record.units[name] = "m" if name.endswith("pos") else "m/s^2"
    return record


def play(spec, table_cmd, fs, path, *, seed=0, paced=False, metadata=None, status=None, rig_options=None,
         truth=False):
    """Play a table displacement command open loop and return the run's record.

    Parameters
    ----------
    spec : str
        ``"twin:CONFIG"`` or ``"quanser[:CONFIG[:ID]]"`` (see
        :func:`rths_runtime.loops.open_rig`).
    table_cmd : array_like
        Table displacement command, m, one value per sample at ``fs``; starts at 0.
    fs : float
        Loop rate, Hz.
    path : str or Path
        Record file to write (the runtime's crash-safe format).
    seed : int
        Twin's random seed.
    paced : bool
        Twin only: pace the loop to the wall clock.
    metadata : dict, optional
        Extra metadata stored in the record.
    status : callable, optional
        Called with a one-line status string about ten times a second.
    rig_options : dict, optional
        Extra keyword arguments of :class:`rths_runtime.rig.Rig`.
    truth : bool
        Twin only: add the twin's true floor accelerations and table position
        as ``true_*`` channels of the returned record (not of the file).

    Returns
    -------
    record : rths_design.io.Record
        The recorded run (``record.metadata`` holds the run summary when the
        runtime stores one).
    summary : dict
        The runtime's summary: samples, peaks, overruns, interlock events, tripped.
    """
    from rths_design.io import load_record
    from rths_runtime.loops import open_rig, run_playback

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    rig = open_rig(spec, fs=fs, seed=seed, paced=paced, recorder=str(path), metadata=dict(metadata or {}),
                   **dict(rig_options or {}))
    log = log_truth(rig.card) if truth else None
    try:
        summary = run_playback(rig, np.asarray(table_cmd, dtype=float).tolist(), status=status)
    finally:
        rig.card.close()
    record = load_record(path)
    return (attach_truth(record, log) if truth else record), summary
