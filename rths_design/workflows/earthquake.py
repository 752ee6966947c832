"""An earthquake on the full structure (twin ``full``), and the comparison of a realization's record with it.

Step 3 of the demo.  The motion is a real record when a folder of records is
given (:data:`PREFERRED_MOTIONS` first), else a seeded Kanai-Tajimi motion
(:func:`rths_design.io.kanai_tajimi`: Kanai-Tajimi spectrum, Jennings
envelope); it is scaled to :data:`FIT_FRACTION` of the largest scale the
table allows (as ``rths motion --fit-table``).  The full test's record is the
reference the realizations are compared with (:func:`compare_to_reference`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rths_design.workflows.common import FS, check_run, pyplot, run_entry, save_figure

__all__ = ["PREFERRED_MOTIONS", "FIT_FRACTION", "EarthquakeRun", "pick_motion", "play_earthquake",
           "compare_to_reference", "step_earthquake"]

#: Record file names tried in order for the earthquake step.
PREFERRED_MOTIONS = (
    "RSN1106_Kobe1995_KJMA_000_PEER-NGA.AT2",
    "Kobe1995_NishiAkashi_090_PEER_NIS090.AT2",
)
#: Fraction of the largest feasible scale played, as ``rths motion --fit-table``.
FIT_FRACTION = 0.9


@dataclass
class EarthquakeRun:
    """What :func:`play_earthquake` computed.

    Attributes
    ----------
    motion : GroundMotion
        The motion (at its own scale).
    source : str
        Its file, or the stand-in's description.
    max_scale, scale : float
        Largest scale the table allows, and the scale played.
    command : TableCommand
        The table command at ``scale``.
    record_path : Path
        The record.
    record : rths_design.io.Record
        The full test's record (the realizations' reference).
    run : dict
        The run's summary.
    """

    motion: object
    source: str
    max_scale: float
    scale: float
    command: object
    record_path: object
    record: object
    run: dict


def pick_motion(motions_dir, log=print):
    """The earthquake of the demo: the first of :data:`PREFERRED_MOTIONS` found, any AT2 record, or Kanai-Tajimi.

    Parameters
    ----------
    motions_dir : str or Path or None
        Folder of real ground-motion records.
    log : callable
        One-line progress messages.

    Returns
    -------
    motion : GroundMotion
    source : str
        The record's path, or the stand-in's description.
    """
    from rths_design.io import kanai_tajimi, load_ground_motion

    if motions_dir is not None:
        folder = Path(motions_dir)
        for name in PREFERRED_MOTIONS:
            if (folder / name).is_file():
                log(f"  ground motion: {name}")
                return load_ground_motion(folder / name), str(folder / name)
        files = sorted(p for p in folder.glob("*.AT2"))
        if files:
            log(f"  ground motion: {files[0].name}")
            return load_ground_motion(files[0]), str(files[0])
    log("  ground motion: seeded Kanai-Tajimi (no folder of records given)")
    return kanai_tajimi(duration=30.0, seed=0), "kanai_tajimi(duration=30, seed=0)"


def play_earthquake(motion, source, out, *, seed=0, log=print):
    """Play ``motion`` on twin ``full`` at :data:`FIT_FRACTION` of the largest scale the table allows.

    Parameters
    ----------
    motion : GroundMotion
        The motion.
    source : str
        Where it came from (recorded in the metadata).
    out : Path
        Folder of the record (``earthquake_full.rec``).
    seed : int
        Seed of the twin.
    log : callable
        One-line progress messages.

    Returns
    -------
    EarthquakeRun
    """
    from rths_design.io import feasibility, motion_to_table_command
    from rths_design.lab import play

    unit = motion_to_table_command(motion, fs=FS, scale=1.0, pad=3.0)
    max_scale = feasibility(unit).max_scale
    scale = FIT_FRACTION * max_scale
    cmd = motion_to_table_command(motion, fs=FS, scale=scale, pad=3.0)
    log(f"  {motion.name}: largest feasible scale {max_scale:.3g}, playing at {scale:.3g}")
    path = out / "earthquake_full.rec"
    record, run = play("twin:full", cmd.displacement, FS, path, seed=seed,
                       metadata={"demo_step": "earthquake_full", "motion": source, "scale": scale})
    check_run(run, f"{motion.name} on twin:full")
    return EarthquakeRun(motion, source, max_scale, scale, cmd, path, record, run)


def _plot_time_history(record, path, title):
    plt = pyplot()
    t = record.t
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    axes[0].plot(t, 1e3 * record["table_cmd"], lw=0.8, label="command")
    axes[0].plot(t, 1e3 * record["table_pos"], lw=0.8, label="measured")
    axes[0].set_ylabel("table (mm)")
    axes[0].legend(fontsize=8)
    axes[0].set_title(title)
    axes[1].plot(t, record["table_acc"], lw=0.6)
    axes[1].set_ylabel("table acc (m/s$^2$)")
    axes[2].plot(t, record["floor1_acc"], lw=0.6, label="floor 1")
    axes[2].plot(t, record["floor2_acc"], lw=0.6, label="floor 2")
    axes[2].set_ylabel("floor acc (m/s$^2$)")
    axes[2].set_xlabel("time (s)")
    axes[2].legend(fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    save_figure(fig, path)


def step_earthquake(ctx):
    """Step 3: an earthquake on twin ``full`` at 90 % of the largest scale the table allows.

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps; sets
        ``results["motion"]`` and ``results["reference"]`` (the full test's
        record, motion, scale and table command).

    Returns
    -------
    section : dict
        Its summary section (see :mod:`rths_design.workflows.demo` for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    motion, source = pick_motion(ctx.motions_dir, ctx.log)
    ctx.results["motion"] = motion
    eq = play_earthquake(motion, source, ctx.out, seed=ctx.seed, log=ctx.log)
    record, run, scale, max_scale, cmd = eq.record, eq.run, eq.scale, eq.max_scale, eq.command
    # the full-test reference the realizations' steps compare with (same motion, same scale)
    ctx.results["reference"] = {"record": record, "motion": motion, "scale": scale, "command": cmd}
    section = {
        "motion": motion.name, "source": source, "pga_record_ms2": float(motion.pga),
        "max_feasible_scale": float(max_scale), "scale": float(scale),
        "command_peaks": {k: float(v) for k, v in cmd.peaks.items()},
        "peak_table_acc": float(np.max(np.abs(record["table_acc"]))),
        "peak_floor1_acc": float(np.max(np.abs(record["floor1_acc"]))),
        "peak_floor2_acc": float(np.max(np.abs(record["floor2_acc"]))),
        "max_tracking_error_m": float(np.max(np.abs(record["table_pos"] - record["table_cmd"]))),
        "overruns": run.get("overruns"), "tripped": bool(run.get("tripped")),
        "interlock_events": run.get("events", []),
        "record": str(eq.record_path),
        "runs": [run_entry(f"{motion.name} on twin:full", run)],
    }
    section["tables"] = [{
        "title": f"{motion.name} at scale {scale:.3g} (largest feasible {max_scale:.3g})",
        "columns": ["quantity", "value", "unit"],
        "rows": [["record PGA", section["pga_record_ms2"], "m/s^2"],
                 ["peak table acceleration", section["peak_table_acc"], "m/s^2"],
                 ["peak floor 1 acceleration", section["peak_floor1_acc"], "m/s^2"],
                 ["peak floor 2 acceleration", section["peak_floor2_acc"], "m/s^2"],
                 ["peak table tracking error", 1e3 * section["max_tracking_error_m"], "mm"]]}]
    _plot_time_history(record, ctx.out / "earthquake_full.png",
                       f"Twin full: {motion.name} at scale {scale:.3g}")
    return section, {"earthquake_full": "earthquake_full.png"}


def compare_to_reference(ctx, record, name, title):
    """NRMSE and peak errors per floor against the full test, with a figure beside it.

    For a realization run with the reference's motion and scale
    (``ctx.results["reference"]``, set by :func:`step_earthquake`):
    :func:`rths_design.evaluation.evaluate_records` on ``floor1_acc`` and
    ``floor2_acc`` (both low-passed at 20 Hz, zero phase; NRMSE =
    rms(error) / rms(reference), peak error = |peak - reference peak| /
    reference peak) and a time-history figure of each floor over the
    reference.

    Parameters
    ----------
    ctx : DemoContext
        With ``results["reference"]``.
    record : rths_design.io.Record
        The realization's record (floor channels as absolute accelerations, m/s^2).
    name : str
        Figure name (the file is ``ctx.out / f"{name}.png"``).
    title : str
        Figure and table title.

    Returns
    -------
    table : dict
        A section table (``title``, ``columns``, ``rows``: floor, NRMSE, peak error,
        max error, peak, reference peak).
    evaluation : dict
        The per-floor numbers (for the section).
    figures : dict
        ``{name: file name}``.
    """
    from rths_design.errors import RthsError
    from rths_design.evaluation import RESPONSE_CHANNELS, evaluate_records

    ref = ctx.results.get("reference")
    if ref is None:
        raise RthsError("compare_to_reference: no full-test reference (run step_earthquake first)")
    ev = evaluate_records(record, ref["record"], channels=RESPONSE_CHANNELS)
    rows = [[ch, r["nrmse"], r["peak_error"], r["max_error"], r["peak"], r["reference_peak"]]
            for ch, r in ev.responses.items()]
    table = {"title": f"{title}: errors per floor against the full test (low-passed at "
                      f"{ev.lowpass_hz:g} Hz)",
             "columns": ["floor", "NRMSE", "peak error", "max error / ref. peak", "peak (m/s^2)",
                         "reference peak (m/s^2)"], "rows": rows}
    plt = pyplot()
    n = min(len(record.t), len(ref["record"].t))
    fig, axes = plt.subplots(len(RESPONSE_CHANNELS), 1, figsize=(8, 5.5), sharex=True)
    for ax, ch in zip(axes, RESPONSE_CHANNELS):
        ax.plot(ref["record"].t[:n], ref["record"][ch][:n], lw=0.8, color="0.4", label="full test (reference)")
        ax.plot(record.t[:n], record[ch][:n], lw=0.8, label=title)
        ax.set_ylabel(f"{ch} (m/s$^2$)")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{title} beside the full test")
    axes[-1].set_xlabel("time (s)")
    save_figure(fig, ctx.out / f"{name}.png")
    return table, {ch: dict(r) for ch, r in ev.responses.items()}, {name: f"{name}.png"}
