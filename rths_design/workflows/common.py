"""What the workflows share: the loop rate, the paper's figures, run bookkeeping, the RTHS runs and the plots.

Every workflow runs tests on the twin (or the rig) through the same Python
API a user has: :func:`rths_design.lab.play` for open-loop playback and
:func:`run_rths` for a hybrid test from a whole-test bundle.  Conventions:

* ``FS`` (1 kHz) is the loop rate of every run; signals are in SI units.
* A run's summary (``play``'s or the runtime's) is judged by
  :func:`check_run` (a trip is an error unless a workflow expects one) and
  recorded for the report's run log by :func:`run_entry`.
* Errors against a reference are :func:`rths_design.evaluation.response_errors`
  (both signals low-passed at 20 Hz, zero phase), per floor.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["FS", "ACTUATOR_LATENCY", "MOTION_BAND", "MOTION_PAD", "PAPER", "PAPER_EARTHQUAKES", "check_run", "relative", "run_entry",
           "pyplot", "plot_frfs", "plot_pair", "paper_earthquakes", "fit_rths_scale", "run_rths",
           "aligned_numerical", "ground_acceleration", "modes_and_peaks", "compare_modes", "floor_errors",
           "save_figure"]

#: Loop rate of every run, Hz.
FS = 1000.0
#: Command latency of the twin and the rig: one sample latched plus half a sample of hold (s).
ACTUATOR_LATENCY = 1.5 / FS
#: Band (Hz) a ground motion is filtered to before a hybrid test, per realization
#: (:func:`rths_design.io.motion_to_table_command`; ``rths motion --band``).  Realization 1: the table's
#: stroke.  Realization 2: the cart's.  The cart applies the top story's shear, which below the first mode
#: is the top mass riding on the table, ``m2 a_g``, and the cart must move ``(m2 + dm) / m_AMD - 1`` (about
#: 4) times the table's displacement to apply it (measured: a cart peak 9-14 times the table's, the drift
#: filter's corner adding its overshoot).  On the matrix's motions 68-85 % of the cart's motion is below 0.5 Hz, where the
#: floors' accelerations have 0-2 % of their power, so the 0.25 Hz corner spent the stroke on what the test is
#: not judged by and the pre-run check accepted only 0.04-0.06 of the motion, a scale at which the
#: accelerometers' noise is 5-9 % of the floors' response.  With 0.5 Hz it accepts 1.9-2.5 times more
#: (docs/workflow.md).  The reference full test plays the same filtered motion.
MOTION_BAND = {1: (0.25, 20.0), 2: (0.5, 20.0)}
#: Quiet time before and after a test's motion, s.
MOTION_PAD = 2.0
#: Figures the paper reports (Hz): the two-story structure, the top story
#: alone, and Realization 1's second mode (to be compared with 3.58 Hz).
PAPER = {"full_modes_hz": [1.32, 3.58], "top_mode_hz": 2.47, "r1_second_mode_hz": 3.74}
#: The paper's three earthquakes (Figs. 6.7-6.9), by file name in a folder of records.
PAPER_EARTHQUAKES = (
    ("Kobe 1995", "Kobe1995_NishiAkashi_090_PEER_NIS090.AT2"),
    ("Northridge 1994", "Northridge1994_Arleta_360_PEER_ARL360.AT2"),
    ("Cape Mendocino 1992", "CapeMendocino1992_CapeMendocino_000_PEER_CPM000.AT2"),
)


def check_run(run, what):
    """Raise when a run stopped early (it tripped).

    Parameters
    ----------
    run : dict
        The run's summary (``tripped``, ``reason``).
    what : str
        The run, for the message.
    """
    from rths_design.errors import RthsError

    if run.get("tripped"):
        raise RthsError(f"{what}: the run stopped early: {run.get('reason')}")


def relative(a, b):
    """Relative error ``(a - b) / b``.

    Parameters
    ----------
    a, b : float
        Value and reference (non-zero).

    Returns
    -------
    float
    """
    return float((a - b) / b)


def run_entry(name, run):
    """A run-log entry of the report: ``{"name", "tripped", "overruns", "events", "reason"}``.

    Parameters
    ----------
    name : str
        What was run.
    run : dict
        The run's summary.

    Returns
    -------
    dict
    """
    return {"name": name, "tripped": bool(run.get("tripped")), "overruns": run.get("overruns"),
            "events": list(run.get("events", []) or []), "reason": run.get("reason")}


def pyplot():
    """``matplotlib.pyplot`` on the non-interactive Agg backend (figures go to files)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path, dpi=100):
    """Lay out the figure ``fig``, write it to ``path`` at ``dpi`` dots per inch and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)


def plot_frfs(frfs, path, title, paper_lines):
    """Bode figure with coherence of several FRFs, with the paper's frequencies marked.

    Parameters
    ----------
    frfs : list of (str, FRF, str)
        Label, estimate (:class:`rths_design.sysid.frf.FRF`) and matplotlib line style.
    path : str or Path
        Figure file.
    title : str
        Figure title.
    paper_lines : sequence of float
        Frequencies marked by dotted lines, Hz.
    """
    plt = pyplot()
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]})
    for label, frf, style in frfs:
        for i, name in enumerate(frf.outputs):
            mag = 20 * np.log10(np.abs(frf.response[i]))
            line, = axes[0].semilogx(frf.freq, mag, style, lw=1, label=f"{name} ({label})")
            axes[1].semilogx(frf.freq, np.degrees(np.angle(frf.response[i])), style, lw=1, color=line.get_color())
            if frf.coherence is not None:
                axes[2].semilogx(frf.freq, frf.coherence[i], style, lw=1, color=line.get_color())
    for f in paper_lines:
        for ax in axes[:2]:
            ax.axvline(f, color="0.6", ls=":", lw=1)
    axes[0].set_ylabel("|H| (dB)")
    axes[0].set_title(title)
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("phase (deg)")
    axes[2].set_ylabel("coherence")
    axes[2].set_xlabel("frequency (Hz)")
    axes[2].set_xlim(0.3, 30)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    save_figure(fig, path)


def plot_pair(path, reference, floors, title):
    """Time histories of each floor of an RTHS test over the full test's.

    Parameters
    ----------
    path : str or Path
        Figure file.
    reference : rths_design.io.Record
        The full test.
    floors : dict
        Channel -> the RTHS test's signal (m/s^2).
    title : str
        Figure title.
    """
    plt = pyplot()
    fig, axes = plt.subplots(len(floors), 1, figsize=(8, 5.5), sharex=True)
    for ax, (ch, y) in zip(np.atleast_1d(axes), floors.items()):
        n = min(reference.n, len(y))
        t = reference.t[:n] - reference.t[0]
        ax.plot(t, reference[ch][:n], lw=0.8, color="0.4", label="full test")
        ax.plot(t, np.asarray(y)[:n], lw=0.8, ls="--", label="RTHS")
        ax.set_ylabel(f"{ch} (m/s$^2$)")
        ax.grid(True, alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=8)
    np.atleast_1d(axes)[0].set_title(title)
    np.atleast_1d(axes)[-1].set_xlabel("time (s)")
    save_figure(fig, path)


def paper_earthquakes(motions_dir):
    """``(label, motion, source)`` for the paper's earthquakes found in a folder, or one Kanai-Tajimi stand-in.

    Parameters
    ----------
    motions_dir : str or Path or None
        Folder of real ground-motion records (:data:`PAPER_EARTHQUAKES` by file name).

    Returns
    -------
    list of (str, GroundMotion, str)
    """
    from rths_design.io import kanai_tajimi, load_ground_motion

    folder = Path(motions_dir) if motions_dir is not None else None
    found = [(label, folder / name) for label, name in PAPER_EARTHQUAKES
             if folder is not None and (folder / name).is_file()]
    if found:
        return [(label, load_ground_motion(path), str(path)) for label, path in found]
    return [("Kanai-Tajimi (seed 0)", kanai_tajimi(duration=30.0, seed=0), "kanai_tajimi(duration=30, seed=0)")]


def fit_rths_scale(bundle, xg, fraction=1.0):
    """The largest scale of ``xg`` the runtime's preflight accepts (times ``fraction``).

    The preflight solves for it itself (:attr:`rths_runtime.loops.preflight.Preflight.max_scale`: the motion
    at that scale passes, at ``1 + SCALE_RTOL`` times it does not), so a test is played at it as it is.

    Parameters
    ----------
    bundle : TestBundle
        The loaded whole-test bundle.
    xg : array_like
        Ground (table) displacement at scale 1, m.
    fraction : float
        Of the largest passing scale (1: the preflight's own margin is the margin).

    Returns
    -------
    float
        0 when no scale passes (the bias and noise alone fill a stroke).
    """
    from rths_runtime.loops.preflight import preflight

    return fraction * float(preflight(bundle, [float(v) for v in np.asarray(xg, float)]).max_scale)


def run_rths(spec, bundle, xg, path, *, seed=0):
    """One RTHS test: ``(record, summary)``, the record with the twin's true signals; raises when it tripped.

    Parameters
    ----------
    spec : str
        Rig, e.g. ``"twin:top"``.
    bundle : TestBundle
        The loaded whole-test bundle.
    xg : array_like
        Ground (table) displacement, m.
    path : str or Path
        Record file written.
    seed : int
        Seed of the twin.

    Returns
    -------
    record : rths_design.io.Record
    summary : dict
    """
    from rths_design.io import load_record
    from rths_design.lab import attach_truth, log_truth
    from rths_runtime.loops import open_test_rig, run_test

    path = Path(path)
    rig = open_test_rig(spec, bundle, seed=seed)
    log = log_truth(rig.card)
    try:
        summary = run_test(rig, bundle, list(map(float, xg)), recorder=str(path))
    finally:
        rig.card.close()
    check_run(summary, f"{path.stem} on {spec}")
    return attach_truth(load_record(path), log), summary


def aligned_numerical(record, bundle, name):
    """A numerical floor's acceleration, shifted to carry the same lag as a measured accelerometer.

    The runtime records ``num_*`` signals ``num_time_lag`` behind the physical
    time; the accelerometers read ``bundle.delays["sensor"]`` behind it.

    Parameters
    ----------
    record : rths_design.io.Record
        An RTHS test's record.
    bundle : TestBundle
        Its bundle.
    name : str
        The numerical channel (``num_a1``, ``num_a2``).

    Returns
    -------
    numpy.ndarray
    """
    from rths_design.evaluation import numerical_floor

    return numerical_floor(record, name, sensor_delay=bundle.delays.get("sensor", 0.0))


def ground_acceleration(xg, fs=FS):
    """Second difference of a ground displacement, m/s^2 (0 at both ends).

    Parameters
    ----------
    xg : numpy.ndarray
        Displacement, m.
    fs : float
        Sample rate, Hz.

    Returns
    -------
    numpy.ndarray
    """
    ag = np.zeros_like(xg)
    ag[1:-1] = np.diff(xg, 2) * fs * fs
    return ag


def modes_and_peaks(ag, outputs, bands):
    """Modes (LPM + poles) and H1 peak levels of the FRFs from ``ag`` to each output.

    Parameters
    ----------
    ag : numpy.ndarray
        Ground acceleration, m/s^2.
    outputs : dict
        Name -> floor acceleration, m/s^2.
    bands : sequence of (float, float)
        One search band per mode, Hz.

    Returns
    -------
    frf : FRF
        The LPM estimate.
    modes : list of Mode
    peaks : dict
        Name -> :func:`rths_design.evaluation.frf_peaks`.
    """
    from rths_design.evaluation import frf_peaks
    from rths_design.sysid.frf_estimation import estimate_frf
    from rths_design.sysid.modal import ModalFit

    frf = estimate_frf(ag, outputs, FS, input_name="ground_acc", method="lpm", band=(0.2, 30.0))
    modes = ModalFit(n_modes=len(bands), band=(0.5, 6.0)).fit(frf).modes_
    peaks = {name: frf_peaks(ag, y, FS, bands) for name, y in outputs.items()}
    return frf, modes, peaks


def compare_modes(ag, full, hybrid, bands=((0.8, 2.0), (2.8, 4.5))):
    """A hybrid test's modes and FRF peaks against the full test's (:func:`modes_and_peaks` of each), per mode.

    Parameters
    ----------
    ag : numpy.ndarray
        Ground acceleration, m/s^2.
    full, hybrid : dict
        Floor name (``floor1``, ...) -> floor acceleration of the full and of the hybrid test, m/s^2.
    bands : sequence of (float, float)
        One search band per mode, Hz.

    Returns
    -------
    frf_full, frf_hybrid : FRF
        The LPM estimates.
    modes : list of dict
        Per mode: ``mode``, ``freq_hz`` and ``full_freq_hz`` (Hz), ``freq_error`` (relative), ``damping`` and
        ``full_damping``, and per floor ``{floor}_peak_db``, ``{floor}_full_peak_db``, ``{floor}_peak_error_db`` (dB).
    """
    f_full, m_full, p_full = modes_and_peaks(ag, full, bands)
    f_hyb, m_hyb, p_hyb = modes_and_peaks(ag, hybrid, bands)
    modes = []
    for j, (a, b) in enumerate(zip(m_hyb, m_full)):
        row = {"mode": j + 1, "freq_hz": a.freq_hz, "full_freq_hz": b.freq_hz,
               "freq_error": relative(a.freq_hz, b.freq_hz), "damping": a.damping, "full_damping": b.damping}
        for floor in hybrid:
            row[f"{floor}_peak_db"] = p_hyb[floor][j][1]
            row[f"{floor}_full_peak_db"] = p_full[floor][j][1]
            row[f"{floor}_peak_error_db"] = p_hyb[floor][j][1] - p_full[floor][j][1]
        modes.append(row)
    return f_full, f_hyb, modes


def floor_errors(reference, floors, prefix=""):
    """NRMSE and peak errors of each floor signal against the reference record's ``prefix + channel``.

    Parameters
    ----------
    reference : rths_design.io.Record
        The full test.
    floors : dict
        Channel -> signal, m/s^2.
    prefix : str
        ``"true_"`` compares with the reference's true accelerations.

    Returns
    -------
    dict
        Channel -> :func:`rths_design.evaluation.response_errors`.
    """
    from rths_design.evaluation import response_errors

    n = min(reference.n, *(len(v) for v in floors.values()))
    return {ch: response_errors(np.asarray(y)[:n], reference[prefix + ch][:n], FS) for ch, y in floors.items()}
