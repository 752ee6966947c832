"""The main workflow on the simulated twin, end to end, in one call.

:func:`run_demo` is what ``make demo`` and ``rths demo`` run.  It runs the
steps of :data:`STEPS` in order; each step is a function of a
:class:`DemoContext` that runs tests on the twin exactly as a user would on
the rig (BLWN, FRFs, fits, compensators, loop models through their Python
API) and returns ``(section, figures)``: a plain-JSON summary section and a
``{name: file}`` dict of the figures it wrote under ``out/``.  Objects later
steps need (the identified building, the fits and compensators) go in
``ctx.results``: ``building`` (the identified ShearBuilding), ``fits`` and
``compensators`` (per channel: the fit ``G(s) e^{-s tau}`` and the exported
continuous compensator), ``motion`` and ``reference`` (the full-test record
of the earthquake, its motion, scale and table command, which
:func:`compare_to_reference` compares a realization's record with).
Appending a step means appending a :class:`Step` to the list; the report
(:mod:`rths_design.report`) renders any section.

Section conventions (all optional, read by the report):

* ``tables``: list of ``{"title", "columns", "rows"}`` (rows are lists of
  plain numbers or strings) shown as HTML tables;
* ``paper``: rows ``{"key", "quantity", "paper", "measured", "reference",
  "unit", "note"}`` of the comparison with the paper's own figures;
* ``runs``: ``{"name", "tripped", "overruns", "events"}`` of every run on the
  twin, for the run log (interlocks, overruns);
* ``figures``: the step's figure names, in display order.

Steps (the issue's numbering in brackets):

1. [1] BLWN on twin ``full``: H1/LPM FRFs from table acceleration to both
   floor accelerations, modes compared with the twin's eigen-analysis and the
   paper (1.32 Hz, 3.58 Hz), and the two-story shear-building model fitted
   with the top floor's mass known (paper Fig. 6.5), saved as
   ``building.json``.
2. [1] BLWN on twin ``top``: the top story alone (paper: 2.47 Hz).
3. An earthquake on twin ``full``, scaled to fit the table: a real record
   when a folder of records is given, else a seeded Kanai-Tajimi motion.
4. [2] Identification and compensation of the table (command -> position),
   the floor accelerometers and cart 1 on the twin
   (:func:`rths_design.compensation.twin_check.check_twin`): filter bundles
   under ``out/bundles/``, compensated against uncompensated FRFs.
5. [3] Stability of both realizations from the identified building and the
   step-4 fits and compensators: exact delay margins with and without
   compensation, PSI, neutral status, the Realization 2 delay maps and the
   largest feasible scale of each earthquake.
6. Realization 1 on twin ``top`` against the full test (:func:`step_realization1`).
7. [5] Realization 2 on twin ``bottom`` against the full test
   (:func:`step_realization2`): the standard path (``mass=auto`` lead, 0.1 Hz
   washout, 2 s start-up bias average), BLWN modes and peaks, the paper's
   earthquakes scaled by the pre-run check, the drive model's delay margin
   checked on the twin at 0.9 and 1.1 times it, and the instability detector
   stopping a diverging test.
8. A six-story numerical top in Realization 2 (:func:`step_highrise`).

Ground motions: the real records in ``motions_dir`` (never copied into the
project); without it the stochastic model of
:func:`rths_design.io.kanai_tajimi` (Kanai-Tajimi spectrum, Jennings
envelope, seeded) stands in.
"""

from __future__ import annotations

import contextlib
import json
import math
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Callable

import numpy as np

__all__ = ["run_demo", "PAPER", "PREFERRED_MOTIONS", "Step", "DemoContext", "STEPS", "plain", "TOLERANCE",
           "step_blwn_full", "step_blwn_top", "step_earthquake", "step_compensation", "step_stability",
           "step_realization2", "ONSET_FACTORS", "DETECTOR_DELAY", "GROWTH_THRESHOLD", "compare_to_reference"]

#: Figures the paper reports (Hz): the two-story structure, the top story
#: alone, and Realization 1's second mode (to be compared with 3.58 Hz).
PAPER = {"full_modes_hz": [1.32, 3.58], "top_mode_hz": 2.47, "r1_second_mode_hz": 3.74}

#: Record file names tried in order for the earthquake step.
PREFERRED_MOTIONS = (
    "RSN1106_Kobe1995_KJMA_000_PEER-NGA.AT2",
    "Kobe1995_NishiAkashi_090_PEER_NIS090.AT2",
)

FS = 1000.0
FIT_FRACTION = 0.9  # of the largest feasible scale, as `rths motion --fit-table`
#: Compensation tolerances of the issue over 0.5-10 Hz: dB, deg, ms.
TOLERANCE = {"gain_db": 0.5, "phase_deg": 3.0, "delay_ms": 0.5}
#: Command latency of the twin and the rig: one sample latched plus half a sample of hold (s).
ACTUATOR_LATENCY = 1.5 / FS


@dataclass
class DemoContext:
    """What every step sees.

    Attributes
    ----------
    out : Path
        Output folder (figures, records, bundles, ``summary.json``).
    motions_dir : Path or None
        Folder of real ground-motion records.
    quick : bool
        Shorter records (tests); accuracy targets assume full length.
    seed : int
        Seed of the excitations and the twin.
    log : callable
        One-line progress messages.
    results : dict
        Objects handed from one step to the next (not written to JSON).
    """

    out: Path
    motions_dir: Path | None = None
    quick: bool = False
    seed: int = 0
    log: Callable = print
    results: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Step:
    """One demo step.

    Attributes
    ----------
    key : str
        Key of its section in ``summary["steps"]``.
    title : str
        Heading in the log and the report.
    run : callable
        ``run(ctx) -> (section dict, {figure name: file name})``.
    """

    key: str
    title: str
    run: Callable


# --------------------------------------------------------------------------- helpers
def _frf_and_modes(record, outputs, n_modes, band):
    from rths_design.sysid.frf import estimate_frf
    from rths_design.sysid.modal import ModalFit

    # LPM keeps the full record resolution, so the ~1 % damped modes are not
    # smeared by a Welch window (see rths_design.sysid.modal).
    frf = estimate_frf(record["table_acc"], {o: record[o] for o in outputs}, record.fs,
                       input_name="table_acc", method="lpm", band=(0.2, 30.0))
    welch = estimate_frf(record["table_acc"], {o: record[o] for o in outputs}, record.fs,
                         input_name="table_acc", method="welch", estimator="H1", nperseg=2 ** 14,
                         band=(0.2, 30.0))
    modal = ModalFit(n_modes=n_modes, band=band).fit(frf)
    return frf, welch, modal


def _check_run(run, what):
    from rths_design.errors import RthsError

    if run.get("tripped"):
        raise RthsError(f"{what}: the run stopped early: {run.get('reason')}")


def _relative(a, b):
    return float((a - b) / b)


def _run_entry(name, run):
    return {"name": name, "tripped": bool(run.get("tripped")), "overruns": run.get("overruns"),
            "events": list(run.get("events", []) or []), "reason": run.get("reason")}


def plain(obj):
    """A JSON-safe copy: numpy scalars and arrays to Python, ``inf`` to "inf", ``nan`` to None.

    Parameters
    ----------
    obj : object
        Nested dicts, lists, tuples, numbers, strings, numpy values.

    Returns
    -------
    object
        Only dict, list, str, int, float, bool and None (strict JSON).
    """
    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [plain(v) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if math.isnan(v):
            return None
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return v
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    return str(obj)


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# --------------------------------------------------------------------------- step 1-2: BLWN
def _blwn(ctx, config, outputs, n_modes, band, duration):
    from rths_design.lab import play
    from rths_design.sysid.excitation import blwn
    from rths_runtime.twin.card import TwinCard

    out, seed = ctx.out, ctx.seed
    cmd = blwn(duration, fs=FS, cutoff=10.0, rms_acc=0.5, seed=seed)
    ctx.log(f"  BLWN {duration:.0f} s on twin:{config}")
    record, run = play(f"twin:{config}", cmd, FS, out / f"blwn_{config}.rec", seed=seed,
                       metadata={"demo_step": f"blwn_{config}"})
    _check_run(run, f"BLWN on twin:{config}")
    frf, welch, modal = _frf_and_modes(record, outputs, n_modes, band)
    truth = TwinCard(config=config, fs=FS, seed=seed).true_modes()
    true_f = [float(f) for f in truth.frequencies]
    true_z = [float(z) for z in truth.damping]
    modes = []
    for j, md in enumerate(modal.modes_):
        modes.append({
            "mode": j + 1,
            "freq_hz": md.freq_hz, "damping": md.damping,
            "true_freq_hz": true_f[j], "true_damping": true_z[j],
            "freq_error": _relative(md.freq_hz, true_f[j]),
            "damping_error": _relative(md.damping, true_z[j]),
            "peak_freq_hz": md.peak_freq_hz,
            "shape": [float(v) for v in md.shape],
        })
    section = {
        "config": config, "duration_s": duration, "seed": seed, "record": str(out / f"blwn_{config}.rec"),
        "overruns": run.get("overruns"), "tripped": bool(run.get("tripped")),
        "table_acc_rms": float(np.std(record["table_acc"])),
        "modes": modes,
        "runs": [_run_entry(f"BLWN on twin:{config}", run)],
    }
    return section, frf, welch


def _mode_table(modes, paper):
    rows = [[f"{m['mode']}", m["freq_hz"], m["true_freq_hz"], 100 * m["freq_error"], p,
             100 * _relative(m["freq_hz"], p), m["damping"], m["true_damping"], 100 * m["damping_error"]]
            for m, p in zip(modes, paper)]
    return {"title": "Modes: identified against the twin's eigen-analysis and the paper",
            "columns": ["mode", "identified (Hz)", "twin truth (Hz)", "error (%)", "paper (Hz)",
                        "vs paper (%)", "damping", "true damping", "damping error (%)"],
            "rows": rows}


def _fit_building(frf, log):
    """Two-story shear building from the full FRFs, top floor's mass known (the twin's m2)."""
    from rths_design.stability.loops import twin_structure
    from rths_design.sysid.building import ShearBuildingFit

    truth, _ = twin_structure()
    # the top floor (plate and locked cart) can be weighed; the bottom floor's share of the
    # columns and the upper unit's base cannot, so m1 is identified from the mode shapes
    fit = ShearBuildingFit(n_stories=2, known_mass=(2, truth.masses[1]), band=(0.5, 6.0)).fit(frf)
    model = fit.model_
    log(f"  shear building: m1 {model.masses[0]:.3f} kg, k1 {model.stiffness[0]:.1f} N/m, "
        f"k2 {model.stiffness[1]:.1f} N/m")
    params = []
    for name, got, true, unit in (
            [("m1", model.masses[0], truth.masses[0], "kg"), ("m2 (known)", model.masses[1], truth.masses[1], "kg")]
            + [(f"k{i + 1}", model.stiffness[i], truth.stiffness[i], "N/m") for i in range(2)]
            + [(f"c{i + 1}", model.damping[i], truth.damping[i], "N s/m") for i in range(2)]):
        params.append({"name": name, "identified": float(got), "twin": float(true), "unit": unit,
                       "error": _relative(got, true)})
    return fit, params


def _plot_building(frf, model, path):
    """Paper Fig. 6.5: measured FRFs against the fitted shear building."""
    plt = _plt()
    keep = (frf.freq >= 0.3) & (frf.freq <= 10.0)
    f = frf.freq[keep]
    H = model.frequency_response(f)
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i, name in enumerate(frf.outputs):
        line, = axes[0].semilogy(f, np.abs(frf.response[i][keep]), lw=0.8, alpha=0.7, label=f"{name} measured")
        axes[0].semilogy(f, np.abs(H[i]), "--", lw=1.5, color=line.get_color(), label=f"{name} model")
        axes[1].plot(f, np.degrees(np.angle(frf.response[i][keep])), lw=0.8, alpha=0.7, color=line.get_color())
        axes[1].plot(f, np.degrees(np.angle(H[i])), "--", lw=1.5, color=line.get_color())
    axes[0].set_ylabel("|a_floor / a_table|")
    axes[0].set_title("Shear-building model against the measured FRFs (paper Fig. 6.5)")
    axes[0].legend(fontsize=8)
    axes[1].set_ylabel("phase (deg)")
    axes[1].set_xlabel("frequency (Hz)")
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _plot_frfs(frfs, path, title, paper_lines):
    plt = _plt()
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
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def step_blwn_full(ctx):
    """Step 1: BLWN on twin ``full``, modes and the shear-building model (``building.json``).

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps.

    Returns
    -------
    section : dict
        Its summary section (see the module docstring for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    duration = 120.0 if ctx.quick else 600.0
    section, frf, welch = _blwn(ctx, "full", ["floor1_acc", "floor2_acc"], 2, (0.5, 6.0), duration)
    section["paper_error"] = [_relative(m["freq_hz"], p) for m, p in zip(section["modes"], PAPER["full_modes_hz"])]
    fit, params = _fit_building(frf, ctx.log)
    model = fit.model_
    model.to_json(ctx.out / "building.json")
    ctx.results["building"] = model
    ctx.results["full_modes"] = section["modes"]
    mm = model.modes()
    section["building"] = {"file": str(ctx.out / "building.json"), "parameters": params,
                           "model_freq_hz": [float(v) for v in mm["freq_hz"]],
                           "model_damping": [float(v) for v in mm["damping"]],
                           "rms_db": fit.report_["rms_db"], "rms_deg": fit.report_["rms_deg"]}
    section["tables"] = [
        _mode_table(section["modes"], PAPER["full_modes_hz"]),
        {"title": "Two-story shear building (top floor mass known) against the twin",
         "columns": ["parameter", "identified", "twin", "unit", "error (%)"],
         "rows": [[p["name"], p["identified"], p["twin"], p["unit"], 100 * p["error"]] for p in params]},
        {"title": "Model against measured FRFs, 0.5-6 Hz (RMS)",
         "columns": ["floor", "RMS error (dB)", "RMS error (deg)"],
         "rows": [[f"floor {i + 1}", d, g] for i, (d, g) in
                  enumerate(zip(fit.report_["rms_db"], fit.report_["rms_deg"]))]},
    ]
    section["paper"] = [
        {"key": f"full_mode_{m['mode']}_hz", "quantity": f"two-story structure, mode {m['mode']}",
         "paper": p, "measured": m["freq_hz"], "reference": m["true_freq_hz"], "unit": "Hz",
         "note": "reference: the twin's eigen-analysis"}
        for m, p in zip(section["modes"], PAPER["full_modes_hz"])]
    _plot_frfs([("LPM", frf, "-"), ("Welch H1", welch, ":")], ctx.out / "frf_full.png",
               "Twin full: table acceleration to floor accelerations", PAPER["full_modes_hz"])
    _plot_building(frf, model, ctx.out / "building_fit.png")
    return section, {"frf_full": "frf_full.png", "building_fit": "building_fit.png"}


def step_blwn_top(ctx):
    """Step 2: BLWN on twin ``top`` (the top story alone).

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps.

    Returns
    -------
    section : dict
        Its summary section (see the module docstring for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    duration = 90.0 if ctx.quick else 300.0
    section, frf, welch = _blwn(ctx, "top", ["floor2_acc"], 1, (0.5, 6.0), duration)
    section["paper_error"] = _relative(section["modes"][0]["freq_hz"], PAPER["top_mode_hz"])
    section["tables"] = [_mode_table(section["modes"], [PAPER["top_mode_hz"]])]
    m = section["modes"][0]
    section["paper"] = [{"key": "top_mode_hz", "quantity": "top story alone", "paper": PAPER["top_mode_hz"],
                         "measured": m["freq_hz"], "reference": m["true_freq_hz"], "unit": "Hz",
                         "note": "reference: the twin's eigen-analysis"}]
    _plot_frfs([("LPM", frf, "-"), ("Welch H1", welch, ":")], ctx.out / "frf_top.png",
               "Twin top: table acceleration to floor 2 acceleration", [PAPER["top_mode_hz"]])
    return section, {"frf_top": "frf_top.png"}


# --------------------------------------------------------------------------- step 3: earthquake
def _pick_motion(motions_dir, log):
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


def _plot_time_history(record, path, title):
    plt = _plt()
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
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def step_earthquake(ctx):
    """Step 3: an earthquake on twin ``full`` at 90 % of the largest scale the table allows.

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps.

    Returns
    -------
    section : dict
        Its summary section (see the module docstring for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    from rths_design.io import feasibility, motion_to_table_command
    from rths_design.lab import play

    motion, source = _pick_motion(ctx.motions_dir, ctx.log)
    ctx.results["motion"] = motion
    unit = motion_to_table_command(motion, fs=FS, scale=1.0, pad=3.0)
    max_scale = feasibility(unit).max_scale
    scale = FIT_FRACTION * max_scale
    cmd = motion_to_table_command(motion, fs=FS, scale=scale, pad=3.0)
    ctx.log(f"  {motion.name}: largest feasible scale {max_scale:.3g}, playing at {scale:.3g}")
    record, run = play("twin:full", cmd.displacement, FS, ctx.out / "earthquake_full.rec", seed=ctx.seed,
                       metadata={"demo_step": "earthquake_full", "motion": source, "scale": scale})
    _check_run(run, f"{motion.name} on twin:full")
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
        "record": str(ctx.out / "earthquake_full.rec"),
        "runs": [_run_entry(f"{motion.name} on twin:full", run)],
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


# --------------------------------------------------------------------------- step 4: compensation
@contextlib.contextmanager
def _capture_fits():
    """Collect the fits ``check_twin`` designs its compensators from, in call order.

    ``check_twin`` returns the fitted delay but not the fitted ``G(s)``; the
    stability step needs the very plant the compensators were designed for.
    Until it returns them (an additive ``"fit"`` entry, which :func:`_refit`
    already prefers), its module-level ``_fit`` is wrapped for the duration of
    the call and restored afterwards.
    """
    from rths_design.compensation import twin_check

    original, found = twin_check._fit, []

    def spy(*args, **kwargs):
        fit = original(*args, **kwargs)
        found.append(fit)
        return fit

    twin_check._fit = spy
    try:
        yield found
    finally:
        twin_check._fit = original


def _match_fits(results, captured):
    """Channel -> captured fit, checked against each channel's reported fit delay (else empty)."""
    channels = list(results)
    if len(captured) != len(channels):
        return {}
    out = dict(zip(channels, captured))
    ok = all(math.isclose(1e3 * out[ch].delay, results[ch]["fit_delay_ms"], rel_tol=1e-9, abs_tol=1e-12)
             for ch in channels)
    return out if ok else {}


def _refit(channel, entry):
    """The fit ``G(s) e^{-s tau}`` of a checked channel, from its identification FRF.

    ``check_twin`` keeps the identification run's measured FRF (``id``) but not
    the fit object.  Same orders and the same (fixed) delay as its fit, over
    the excited band only (:data:`~rths_design.compensation.twin_check.MEASURE_BAND`):
    that FRF has no variance to down-weight the unexcited lines above the
    BLWN cutoff, and a free delay there trades off against the poles (an
    undamped pair far above the band can fit the same phase and then fakes an
    instability in the loop models).
    """
    from rths_design.compensation.twin_check import CHANNELS, MEASURE_BAND
    from rths_design.sysid.fit import fit_frf
    from rths_design.sysid.frf import FRF

    if "fit" in entry:
        return entry["fit"]
    f, H = np.asarray(entry["id"]["f"]), np.asarray(entry["id"]["H_id"])
    keep = (f >= MEASURE_BAND[0]) & (f <= MEASURE_BAND[1])
    frf = FRF(f[keep], H[keep][None], input="u", outputs=[channel], fs=FS)
    n_zeros, n_poles = CHANNELS[channel][2]
    return fit_frf(frf, n_zeros, n_poles, delay=1e-3 * float(entry["fit_delay_ms"]), band=MEASURE_BAND)


def _fit_warnings(fit, band):
    """Lightly damped fitted poles (damping < 0.05) outside ``band`` (Hz): extrapolation artefacts.

    Such a pair fits the in-band phase as well as a delay does, but it puts a
    resonance where no data was taken, which the loop models then take at
    face value.
    """
    poles = np.roots(np.ravel(fit.tf.den[0][0]))
    out = []
    for p in poles[np.imag(poles) >= 0]:
        f_hz, zeta = abs(p) / (2 * np.pi), -p.real / abs(p)
        if zeta < 0.05 and not band[0] <= f_hz <= band[1]:
            out.append(f"pole at {f_hz:.1f} Hz with damping {zeta:.2g}, outside the identified "
                       f"{band[0]:g}-{band[1]:g} Hz")
    return out


def _meets(res):
    return bool(res["gain_db"] <= TOLERANCE["gain_db"] and res["phase_deg"] <= TOLERANCE["phase_deg"]
                and abs(res["delay_ms"]) < TOLERANCE["delay_ms"])


def step_compensation(ctx):
    """Step 4: identify and compensate table, accelerometers and cart 1; bundles under ``out/bundles``.

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps.

    Returns
    -------
    section : dict
        Its summary section (see the module docstring for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    from rths_design.compensation.twin_check import CHANNELS, check_twin

    duration = 15.0 if ctx.quick else 30.0
    bundles = ctx.out / "bundles"
    bundles.mkdir(parents=True, exist_ok=True)
    ctx.log(f"  BLWN {duration:.0f} s per run, identification + verification, channels "
            + ", ".join(CHANNELS))
    with _capture_fits() as captured:
        res = check_twin(seed=ctx.seed, duration=duration, workdir=bundles)
    exact = _match_fits(res, captured)
    fits, comps, channels, rows = {}, {}, {}, []
    for ch, r in res.items():
        fit = exact.get(ch) or _refit(ch, r)
        fits[ch], comps[ch] = fit, r["id"]["C_convex"]
        u, c = r["uncompensated"], r["compensated"]
        warnings = _fit_warnings(fit, (0.5, 10.0))
        for w in warnings:
            ctx.log(f"  {ch:<11} fit: {w}")
        channels[ch] = {
            "fit_warnings": warnings,
            "run": r["run"], "kind": CHANNELS[ch][1], "bundle": str(bundles / f"{ch}.json"),
            "fit_delay_ms": r["fit_delay_ms"], "fit_source": "check_twin" if ch in exact else "refit",
            "fit_rms_db": fit.report.get("rms_db"), "fit_rms_deg": fit.report.get("rms_deg"),
            "fit": {"num": np.ravel(fit.tf.num[0][0]), "den": np.ravel(fit.tf.den[0][0]), "delay_s": fit.delay},
            "compensator": {"zeros_rad_s": [[z.real, z.imag] for z in r["id"]["C_convex"].z],
                            "poles_rad_s": [[p.real, p.imag] for p in r["id"]["C_convex"].p],
                            "gain": r["id"]["C_convex"].k},
            "uncompensated": u, "compensated": c, "predicted": r["predicted"],
            "hf_gain_db": r["hf_gain_db"], "min_coherence": r["min_coherence"],
            "meets_tolerance": _meets(c),
        }
        rows.append([ch, CHANNELS[ch][1], u["gain_db"], u["phase_deg"], u["delay_ms"], c["gain_db"],
                     c["phase_deg"], c["delay_ms"], r["hf_gain_db"], r["min_coherence"],
                     "yes" if _meets(c) else "NO", "; ".join(warnings) or "-"])
        ctx.log(f"  {ch:<11} compensated {c['gain_db']:.2f} dB / {c['phase_deg']:.2f} deg / "
                f"{c['delay_ms']:.3f} ms ({'meets' if _meets(c) else 'misses'} the tolerance)")
    ctx.results["fits"], ctx.results["compensators"] = fits, comps
    drive = res.get("cart1_pos", {}).get("cart_drive")
    if drive is not None:
        ctx.results["cart_drive"] = drive
        ctx.log(f"  cart drive identified: {drive['force_per_volt']:.4g} N/V, damping {drive['damping']:.4g} N s/m, "
                f"Coulomb {drive['coulomb']:.3g} N (r^2 {drive['r2']:.4f})")
    section = {
        "duration_s": duration, "bundles": str(bundles), "tolerance": TOLERANCE,
        "band_hz": [0.5, 10.0], "channels": channels, "cart_drive": drive,
        "tables": [{"title": "Residuals over 0.5-10 Hz, measured on the twin (worst |gain| dB, worst "
                             "|phase| deg, fitted delay ms); tolerance +/-0.5 dB, +/-3 deg, |delay| < 0.5 ms",
                    "columns": ["channel", "kind", "uncomp. dB", "uncomp. deg", "uncomp. ms", "comp. dB",
                                "comp. deg", "comp. ms", "HF gain (dB)", "min coherence", "meets",
                                "fit warnings"],
                    "rows": rows}],
    }
    from rths_design.compensation.twin_check import plot_results

    plot_results(res, ctx.out / "compensation.png")
    return section, {"compensation": "compensation.png"}


# --------------------------------------------------------------------------- step 5: stability
def _loops(ctx):
    """Realization 1 and 2 loops, uncompensated and compensated, from the identified parts."""
    import control as ct

    from rths_design.stability import realization1, realization2

    building = ctx.results["building"]
    fits, comps = ctx.results["fits"], ctx.results["compensators"]
    G_t, H_2, H_1 = fits["table_pos"], fits["floor2_acc"], fits["floor1_acc"]
    d1 = {"actuator": G_t.delay, "sensor": H_2.delay}
    # Realization 2 drives the cart by force feed-forward (the runtime's): commanded -> applied
    # force is the voltage amplifier (gain 1) with the card's latency as its delay
    d2 = {"actuator": ACTUATOR_LATENCY, "sensor": H_1.delay}
    return {
        "realization1": {
            "uncompensated": realization1(building, table=G_t.tf, sensor=H_2.tf, delays=d1),
            # compensated sensing: the floor-2 compensator filters the measured acceleration
            "compensated": realization1(building, table=G_t.tf, sensor=ct.series(H_2.tf, comps["floor2_acc"].tf),
                                        compensator=comps["table_pos"].tf, delays=d1),
        },
        "realization2": {
            "uncompensated": realization2(building, cart=1.0, sensor=H_1.tf, delays=d2, cart_mode="force"),
            "compensated": realization2(building, cart=1.0, sensor=H_1.tf, compensator=comps["floor1_acc"].tf,
                                        delays=d2, cart_mode="force"),
        },
    }


def _loop_summary(loop):
    """Margin, the stable delay interval around the delay present, PSI and closed-loop modes.

    A compensated loop that predicts its delay can be unstable at zero delay
    (margin 0, PSI "unstable") and stable at the delay it was designed for:
    ``interval`` is the stable interval containing the delay present,
    ``headroom`` the delay that can still be added inside it (s, ``-inf``
    outside every interval) and ``slack`` the delay that can be removed.
    """
    from rths_design.stability import psi_from_margin

    m = loop.margin()
    p = psi_from_margin(m)
    present = loop.tau
    inside = [(lo, hi) for lo, hi in m.stable_intervals if lo <= present < hi]
    modes = [[float(f), float(z)] for f, z in loop.modes(f_max=FS / 2)]
    interval = inside[0] if inside else None
    return {"margin": m.as_dict(), "delays": dict(loop.delays), "delay_present": present,
            "stable_at_present_delay": interval is not None,
            "interval": list(interval) if interval else None,
            "headroom": interval[1] - present if interval else -math.inf,
            "slack": present - interval[0] if interval else -math.inf,
            "psi": {"value": p.value, "sensitivity": p.sensitivity},
            # every root below Nyquist: an instability of the compensated loops can sit far above
            # the structural modes (where the fits extrapolate beyond the identified band)
            "modes_hz_zeta": modes, "unstable_modes": [[f, z] for f, z in modes if z <= 0]}


def _plot_maps(loops, summaries, path, quick):
    """R2 maps: (sensor, actuator) delay plane from the exact intervals, and the two-path map."""
    from rths_design.stability import plot_two_delay_map, two_delay_map

    plt = _plt()
    comp = loops["realization2"]["compensated"]
    s = summaries["realization2"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    span = 1.5e-3 * max(1.0, 1e3 * max(v["margin"]["tau"] for v in s.values()
                                         if not isinstance(v["margin"]["tau"], str)))
    ts = np.linspace(0.0, span, 121)
    S, A = np.meshgrid(ts, ts)
    ax = axes[0]
    for (label, summ), color in zip(s.items(), ("tab:orange", "tab:blue")):
        stable = np.zeros_like(S, bool)
        for lo, hi in summ["margin"]["stable_intervals"]:
            hi = math.inf if hi == "inf" else hi
            stable |= (S + A >= lo) & (S + A < hi)
        ax.contour(1e3 * S, 1e3 * A, stable.astype(float), levels=[0.5], colors=color)
        ax.contourf(1e3 * S, 1e3 * A, stable.astype(float), levels=[0.5, 1.5], colors=[color], alpha=0.15)
        ax.plot([], [], color=color, label=f"{label}: stable below")
    d = comp.delays
    ax.plot(1e3 * d["sensor"], 1e3 * d["actuator"], "k*", ms=12, label="identified delays")
    ax.set_xlabel("sensor delay (ms)")
    ax.set_ylabel("actuator delay (ms)")
    ax.set_title("Realization 2: (sensor, actuator) delays\n(in series: the boundary is their sum)")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    L1, L2 = comp.path_loops()
    tmax = max(3 * comp.tau, 0.01)
    # root counts by collocation cost ~0.5 s a grid point for this loop: a coarse grid (3 x 3 in
    # the quick run), the exact crossing curves carry the boundaries between the regions
    n, N = (3, 16) if quick else (7, 16)
    with np.errstate(over="ignore", invalid="ignore"):  # Newton steps far into the left half-plane
        dmap = two_delay_map(L1, L2, tau1_max=tmax, tau2_max=tmax, n1=n, n2=n, N=N)
    plot_two_delay_map(dmap, ax=axes[1])
    info = {"tau_max_s": tmax, "grid": n, "collocation_degree": N,
            "unstable_points": int(np.count_nonzero(dmap.unstable)),
            "stable_at_zero_delays": bool(dmap.unstable[0, 0] == 0),
            "curve_points": int(sum(len(c) for c in dmap.curves))}
    axes[1].plot(1e3 * comp.tau, 1e3 * comp.tau, "k*", ms=12, label="both paths at the delay present")
    axes[1].legend(fontsize=8, loc="upper right")
    axes[1].set_xlabel("numerical-shear path delay (ms)")
    axes[1].set_ylabel("mass-correction path delay (ms)")
    axes[1].set_title("Realization 2, compensated: delay of each path\n(dots: crossing curves; "
                      "colour: unstable roots)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return info


def _motions_for_feasibility(ctx):
    from rths_design.io import load_ground_motion

    used = ctx.results.get("motion")
    if ctx.quick or ctx.motions_dir is None:
        return [used] if used is not None else []
    out = []
    for p in sorted(Path(ctx.motions_dir).iterdir()):
        if p.suffix.lower() in (".at2", ".dat", ".txt") and p.is_file():
            out.append(load_ground_motion(p))
    return out


def _feasibility(ctx, loop):
    """Largest scale of each earthquake: table limits and the Realization 2 cart demand."""
    from rths_design.io import feasibility, motion_to_table_command
    from rths_design.stability import cart_demand

    rows = []
    for motion in _motions_for_feasibility(ctx):
        cmd = motion_to_table_command(motion, fs=FS, scale=1.0, pad=3.0)
        table = feasibility(cmd)
        # the band-limited acceleration the table is asked for, decimated to 200 Hz (its content
        # ends at 20 Hz): 5x fewer FFT lines for the same linear response
        cart = cart_demand(loop, cmd.acceleration[::5], 5.0 / FS, scale=1.0)
        rows.append({"motion": motion.name, "pga_ms2": motion.pga, "table_max_scale": table.max_scale,
                     "table_binding": table.binding, "cart_max_scale": cart.max_scale,
                     "cart_stroke_at_1_m": cart.stroke, "cart_voltage_at_1_v": cart.voltage,
                     "max_scale": min(table.max_scale, cart.max_scale)})
    return rows


def _ms(x):
    """s -> ms, keeping the "inf" strings of :meth:`DelayMargin.as_dict`."""
    if isinstance(x, str):
        return x
    return 1e3 * x


def step_stability(ctx):
    """Step 5: margins, PSI, neutral status, R2 delay maps and earthquake feasibility.

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps.

    Returns
    -------
    section : dict
        Its summary section (see the module docstring for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    loops = _loops(ctx)
    summaries, rows = {}, []
    for real, pair in loops.items():
        summaries[real] = {}
        for label, loop in pair.items():
            s = _loop_summary(loop)
            summaries[real][label] = s
            m = s["margin"]
            tau = m["tau"]
            iv = s["interval"]
            rows.append([real, label, 1e3 * s["delay_present"], _ms(tau),
                         f"[{_ms(iv[0]):.4g}, {_ms(iv[1]):.4g})" if iv else "none",
                         _ms(s["headroom"]), "yes" if s["stable_at_present_delay"] else "NO", m["neutral"],
                         m["gain_inf"], s["psi"]["value"], s["psi"]["sensitivity"],
                         ", ".join(f"{f:.3f} Hz / {100 * z:.2f} %" for f, z in s["modes_hz_zeta"][:2]) or "-",
                         ", ".join(f"{f:.1f} Hz / {100 * z:.2f} %" for f, z in s["unstable_modes"]) or "none"])
            where = (f"stable on [{_ms(iv[0]):.3g}, {_ms(iv[1]):.3g}) ms, headroom {_ms(s['headroom']):.3g} ms"
                     if iv else "UNSTABLE at the delay present")
            ctx.log(f"  {real} {label}: margin {tau if isinstance(tau, str) else f'{1e3 * tau:.3f} ms'}, "
                    f"delay present {1e3 * s['delay_present']:.3f} ms ({where}), PSI {s['psi']['value']:.2f}")
    maps = _plot_maps(loops, summaries, ctx.out / "stability_map_r2.png", ctx.quick)
    feas = _feasibility(ctx, loops["realization2"]["compensated"])
    section = {"loops": summaries, "map": maps, "feasibility": feas,
               "assumptions": {
                   "structure": "identified shear building (building.json)",
                   "realization1": "table = table_pos fit, sensor = floor2_acc fit (compensated: times its "
                                   "compensator), compensator = table_pos compensator; delays = fitted delays",
                   "realization2": "cart_mode force, drive force = command (gain 1) after the card latency "
                                   f"{1e3 * ACTUATOR_LATENCY:.1f} ms; sensor = floor1_acc fit; compensator = "
                                   "floor1_acc compensator on both paths; mass correction dm"}}
    section["tables"] = [
        {"title": "Exact delay margins: margin = end of the first stable interval from zero delay; headroom = "
                  "delay that can be added inside the interval around the delay present; PSI = log10(margin / 1 ms)",
         "columns": ["loop", "", "delay present (ms)", "margin (ms)", "stable interval around it (ms)",
                     "headroom (ms)", "stable now",
                     "neutral", "|L(j inf)|", "PSI", "sensitivity", "structural modes at present delay",
                     "unstable roots (f / damping)"],
         "rows": rows},
        {"title": "Largest feasible scale of each earthquake (table limits; Realization 2 cart stroke "
                  "and voltage, compensated loop)",
         "columns": ["motion", "PGA (m/s^2)", "table max scale", "table binding", "cart max scale",
                     "largest scale"],
         "rows": [[r["motion"], r["pga_ms2"], r["table_max_scale"], r["table_binding"], r["cart_max_scale"],
                   r["max_scale"]] for r in feas]},
    ]
    r1 = summaries["realization1"]["compensated"]["modes_hz_zeta"]
    if len(r1) >= 2:
        section["paper"] = [{"key": "r1_second_mode_predicted_hz",
                             "quantity": "Realization 1 second mode, predicted by the loop model",
                             "paper": PAPER["r1_second_mode_hz"], "measured": r1[1][0],
                             "reference": PAPER["full_modes_hz"][1], "unit": "Hz",
                             "note": "prediction of the compensated loop model at the identified delays"
                                     + ("" if summaries["realization1"]["compensated"]["stable_at_present_delay"]
                                        else " (which the model finds unstable: see the margins)")
                                     + "; reference: the paper's full test"}]
    return section, {"stability_map_r2": "stability_map_r2.png"}


def compare_to_reference(ctx, record, name, title):
    """NRMSE and peak errors per floor against the full test, with a figure beside it.

    For the steps that run a realization with the reference's motion and
    scale (``ctx.results["reference"]``, set by :func:`step_earthquake`):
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
    plt = _plt()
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
    fig.tight_layout()
    fig.savefig(ctx.out / f"{name}.png", dpi=100)
    plt.close(fig)
    return table, {ch: dict(r) for ch, r in ev.responses.items()}, {name: f"{name}.png"}


# --------------------------------------------------------------------------- step 6: Realization 1
#: The paper's three earthquakes (Figs. 6.7-6.9), by file name in a folder of records.
PAPER_EARTHQUAKES = (
    ("Kobe 1995", "Kobe1995_NishiAkashi_090_PEER_NIS090.AT2"),
    ("Northridge 1994", "Northridge1994_Arleta_360_PEER_ARL360.AT2"),
    ("Cape Mendocino 1992", "CapeMendocino1992_CapeMendocino_000_PEER_CPM000.AT2"),
)


def _paper_earthquakes(ctx):
    """``(label, motion, source)`` for the paper's earthquakes, or one Kanai-Tajimi stand-in."""
    from rths_design.io import kanai_tajimi, load_ground_motion

    folder = Path(ctx.motions_dir) if ctx.motions_dir is not None else None
    found = [(label, folder / name) for label, name in PAPER_EARTHQUAKES
             if folder is not None and (folder / name).is_file()]
    if found:
        return [(label, load_ground_motion(path), str(path)) for label, path in found]
    return [("Kanai-Tajimi (seed 0)", kanai_tajimi(duration=30.0, seed=0), "kanai_tajimi(duration=30, seed=0)")]


def _fit_rths_scale(bundle, xg):
    """Largest scale (with 5 % margin) that the pre-run check accepts for a test of ``xg``."""
    import re

    from rths_runtime.realizations import TestError, check_test_feasible

    scale = 1.0
    for _ in range(6):
        try:
            check_test_feasible(bundle, (np.asarray(xg) * scale).tolist())
            return scale
        except TestError as exc:
            found = re.search(r"at most ([0-9.e+-]+)", str(exc))
            if found is None:
                raise
            scale *= 0.95 * float(found.group(1))
    raise RuntimeError("no feasible scale found in 6 tries")


def _run_rths(ctx, spec, bundle, xg, name):
    """One RTHS test on the twin: ``(record, summary)``; raises when it tripped."""
    from rths_design.io import load_record
    from rths_runtime.realizations import open_test_rig, run_test

    from rths_design.lab import attach_truth, log_truth

    path = ctx.out / f"{name}.rec"
    rig = open_test_rig(spec, bundle, seed=ctx.seed)
    log = log_truth(rig.card)
    try:
        summary = run_test(rig, bundle, list(map(float, xg)), recorder=str(path))
    finally:
        rig.card.close()
    _check_run(summary, f"{name} on {spec}")
    return attach_truth(load_record(path), log), summary


def _aligned_numerical(record, bundle, name):
    """A numerical floor's acceleration, shifted to carry the same lag as a measured accelerometer.

    The runtime records ``num_*`` signals ``num_time_lag`` behind the physical
    time; the accelerometers read ``bundle.delays["sensor"]`` behind it.
    """
    lag = record.metadata.get("test", {}).get("num_time_lag", 0.0) - bundle.delays.get("sensor", 0.0)
    t = record.t - record.t[0]
    return np.interp(t + lag, t, record[name])


def _r1_bundle(ctx):
    """Delays from a short playback, a trial run trimmed against the building's loop model, the final bundle."""
    import json

    from rths_design.export import build_test_bundle, delays_from_record, trim_loop_delay
    from rths_design.lab import play
    from rths_design.sysid.excitation import blwn
    from rths_runtime.realizations import load_test_bundle, loads_test_bundle, write_test_bundle

    building = ctx.results["building"]
    record, _ = play("twin:top", blwn(20.0, fs=FS, seed=ctx.seed + 11), FS, ctx.out / "r1_delays.rec",
                     seed=ctx.seed)
    delays = delays_from_record(record)
    trial = loads_test_bundle(json.dumps(build_test_bundle(1, building, 1, FS, delays=dict(delays))))
    rec, _ = _run_rths(ctx, "twin:top", trial, blwn(30.0, fs=FS, seed=ctx.seed + 4, rms_acc=0.2), "r1_trial")
    residual = trim_loop_delay(rec["num_ag"], rec["floor2_acc"], FS, building)
    final = dict(delays, sensor=delays["sensor"] + residual)
    (ctx.out / "bundles").mkdir(exist_ok=True)
    path = write_test_bundle(ctx.out / "bundles" / "r1_test.json",
                             build_test_bundle(1, building, 1, FS, delays=final))
    return load_test_bundle(path, fs=FS), delays, residual


def _modes_and_peaks(ag, outputs, bands):
    """Modes (LPM + poles) and H1 peak levels of the FRFs from ``ag`` to each output."""
    from rths_design.export import frf_peaks
    from rths_design.sysid.frf import estimate_frf
    from rths_design.sysid.modal import ModalFit

    frf = estimate_frf(ag, outputs, FS, input_name="ground_acc", method="lpm", band=(0.2, 30.0))
    modes = ModalFit(n_modes=len(bands), band=(0.5, 6.0)).fit(frf).modes_
    peaks = {name: frf_peaks(ag, y, FS, bands) for name, y in outputs.items()}
    return frf, modes, peaks


def step_realization1(ctx):
    """Step 6: Realization 1 on twin ``top`` (the paper's test): BLWN FRF and earthquakes against the full test.

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps (the identified building).

    Returns
    -------
    section : dict
        Its summary section: delays, modes and peaks against the full test,
        NRMSE and peak errors per floor for each earthquake.
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    from rths_design.io import motion_to_table_command
    from rths_design.lab import play
    from rths_design.sysid.excitation import blwn
    from rths_runtime.realizations import playback_command

    bundle, delays, residual = _r1_bundle(ctx)
    ctx.log(f"  delays: table {1e3 * delays['table']:.2f} ms, sensor {1e3 * delays['sensor']:.2f} ms, "
            f"trim {1e3 * residual:+.2f} ms")
    # BLWN: the same ground motion on the full structure and on the hybrid one (paper Fig. 6.6)
    xg = blwn(60.0 if ctx.quick else 240.0, fs=FS, seed=ctx.seed + 3, rms_acc=0.2)
    lead = bundle.delays["actuator"]
    full, _ = play("twin:full", playback_command(xg, FS, lead=lead), FS, ctx.out / "r1_blwn_full.rec", seed=ctx.seed)
    hyb, run = _run_rths(ctx, "twin:top", bundle, xg, "r1_blwn")
    ag = np.zeros_like(xg)
    ag[1:-1] = np.diff(xg, 2) * FS * FS
    bands = ((0.8, 2.0), (2.8, 4.5))
    f_full, m_full, p_full = _modes_and_peaks(ag, {"floor1": full["floor1_acc"], "floor2": full["floor2_acc"]},
                                              bands)
    f_hyb, m_hyb, p_hyb = _modes_and_peaks(ag, {"floor1": _aligned_numerical(hyb, bundle, "num_a1"),
                                                "floor2": hyb["floor2_acc"]}, bands)
    modes = []
    for j, (a, b) in enumerate(zip(m_hyb, m_full)):
        row = {"mode": j + 1, "freq_hz": a.freq_hz, "full_freq_hz": b.freq_hz,
               "freq_error": _relative(a.freq_hz, b.freq_hz), "damping": a.damping, "full_damping": b.damping}
        for floor in ("floor1", "floor2"):
            row[f"{floor}_peak_db"] = p_hyb[floor][j][1]
            row[f"{floor}_full_peak_db"] = p_full[floor][j][1]
            row[f"{floor}_peak_error_db"] = p_hyb[floor][j][1] - p_full[floor][j][1]
        modes.append(row)
    _plot_frfs([("full test", f_full, "-"), ("Realization 1", f_hyb, "--")], ctx.out / "r1_frf.png",
               "Realization 1 (top story physical) against the full test", PAPER["full_modes_hz"])
    # earthquakes (paper Figs. 6.7-6.9)
    quakes, figures = [], {"r1_frf": "r1_frf.png"}
    for k, (label, motion, source) in enumerate(_paper_earthquakes(ctx)):
        xg = motion_to_table_command(motion, fs=FS, band=(0.25, 20.0), pad=2.0).displacement
        scale = _fit_rths_scale(bundle, xg)
        xs = xg * scale
        name = f"r1_quake{k + 1}"
        ref, _ = play("twin:full", playback_command(xs, FS, lead=lead), FS, ctx.out / f"{name}_full.rec",
                      seed=ctx.seed, truth=True)
        rec, r = _run_rths(ctx, "twin:top", bundle, xs, name)
        # the method's accuracy: the twin's true accelerations (numerical floor 1 aligned to physical time)
        lag = rec.metadata.get("test", {}).get("num_time_lag", 0.0)
        t = rec.t - rec.t[0]
        per_floor = _floor_errors(ref, {"floor1_acc": np.interp(t + lag, t, rec["num_a1"]),
                                        "floor2_acc": rec["true_floor2_acc"]}, prefix="true_")
        # what the lab sees: the accelerometers of both tests, sensor noise included
        measured = _floor_errors(ref, {"floor1_acc": _aligned_numerical(rec, bundle, "num_a1"),
                                       "floor2_acc": rec["floor2_acc"]})
        quakes.append({"motion": label, "source": source, "scale": float(scale), "floors": per_floor,
                       "floors_measured": measured, "overruns": r.get("overruns"),
                       "tripped": bool(r.get("tripped"))})
        _plot_pair(ctx.out / f"{name}.png", ref, {"floor1_acc": _aligned_numerical(rec, bundle, "num_a1"),
                                                   "floor2_acc": rec["floor2_acc"]},
                   f"Realization 1, {label} (scale {scale:.3g})")
        figures[name] = f"{name}.png"
        ctx.log(f"  {label}: NRMSE floor 1 {100 * per_floor['floor1_acc']['nrmse']:.2f} %, "
                f"floor 2 {100 * per_floor['floor2_acc']['nrmse']:.2f} % (true accelerations); measured "
                f"{100 * measured['floor1_acc']['nrmse']:.2f} %, {100 * measured['floor2_acc']['nrmse']:.2f} %")
    section = {
        "delays_ms": {k: 1e3 * v for k, v in delays.items()}, "trim_ms": 1e3 * residual,
        "bundle": str(ctx.out / "bundles" / "r1_test.json"), "modes": modes, "earthquakes": quakes,
        "nrmse_definition": "rms(error)/rms(reference) of absolute floor accelerations, both zero-phase "
                            "low-passed at 20 Hz; floor 1 is the numerical story, floor 2 the physical one; "
                            "'floors' on the twin's true accelerations, 'floors_measured' on the "
                            "accelerometers of both tests (sensor noise included)",
        "runs": [_run_entry("Realization 1 BLWN on twin:top", run)],
    }
    section["tables"] = [
        {"title": "Realization 1 BLWN against the full test (paper Fig. 6.6)",
         "columns": ["mode", "RTHS (Hz)", "full (Hz)", "error (%)", "floor 1 peak error (dB)",
                     "floor 2 peak error (dB)"],
         "rows": [[m["mode"], m["freq_hz"], m["full_freq_hz"], 100 * m["freq_error"], m["floor1_peak_error_db"],
                   m["floor2_peak_error_db"]] for m in modes]},
        {"title": "Realization 1 earthquakes against the full test (NRMSE, 20 Hz low-pass; true "
                  "accelerations, and measured by the accelerometers of both tests)",
         "columns": ["motion", "scale", "floor 1 NRMSE (%)", "floor 2 NRMSE (%)", "floor 1 peak error (%)",
                     "floor 2 peak error (%)", "measured floor 1 NRMSE (%)", "measured floor 2 NRMSE (%)"],
         "rows": [[q["motion"], q["scale"], 100 * q["floors"]["floor1_acc"]["nrmse"],
                   100 * q["floors"]["floor2_acc"]["nrmse"], 100 * q["floors"]["floor1_acc"]["peak_error"],
                   100 * q["floors"]["floor2_acc"]["peak_error"],
                   100 * q["floors_measured"]["floor1_acc"]["nrmse"],
                   100 * q["floors_measured"]["floor2_acc"]["nrmse"]] for q in quakes]},
    ]
    section["paper"] = [{"key": "r1_second_mode_hz", "quantity": "Realization 1, second mode",
                         "paper": PAPER["r1_second_mode_hz"], "measured": modes[1]["freq_hz"],
                         "reference": modes[1]["full_freq_hz"], "unit": "Hz",
                         "note": "paper: 3.74 Hz against its full test's 3.58 Hz"}]
    return section, figures


def _floor_errors(reference, floors, prefix=""):
    """NRMSE and peak errors of each floor signal against the reference record's ``prefix + channel``."""
    from rths_design.evaluation import response_errors

    n = min(reference.n, *(len(v) for v in floors.values()))
    return {ch: response_errors(np.asarray(y)[:n], reference[prefix + ch][:n], FS) for ch, y in floors.items()}


def _plot_pair(path, reference, floors, title):
    plt = _plt()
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
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# --------------------------------------------------------------------------- step 7: Realization 2
#: Extra floor-1 accelerometer delays of the onset check, as fractions of the predicted margin.
ONSET_FACTORS = (0.9, 1.1)
#: Extra floor-1 accelerometer delay of the detector check (s): about 2.5 times the margin.
DETECTOR_DELAY = 0.02
#: Envelope growth rate (1/s) of the free-vibration energy above which a run counts as diverging
#: (as tests/test_realization2.py judges the onset: bounded friction limit cycles stay below it).
GROWTH_THRESHOLD = 0.05


def _r2_bundle(ctx):
    """Realization 2 bundle from the identified parts, and the drive model of its loop from the same parts.

    The sensor delay is the identified one (``delays_from_record`` on the
    Realization 1 step's playback record, table accelerometer against the
    encoder's second difference; played again when that file is absent); the
    cart drive is the one the compensation step identified
    (``check_twin``'s ``CartDriveFit``), or without it the datasheet model
    with the twin's Coulomb friction.  The loop model
    (:func:`rths_design.stability.realization2`, ``cart_mode="drive"``) is
    built from the identified building's bottom story, that drive and the
    accelerometer model of the identified delay: the twin's parameters are
    not used.  Defaults otherwise (``mass=auto``, 0.1 Hz washout).

    Returns
    -------
    bundle, doc, loop, source
        ``source`` names where the cart drive came from.
    """
    from rths_design.export import build_test_bundle, delays_from_record
    from rths_design.io import load_record
    from rths_design.lab import play
    from rths_design.stability.loops import CartPlant, realization2
    from rths_design.sysid.cart import CartDriveModel
    from rths_design.sysid.excitation import blwn
    from rths_runtime import rig as R
    from rths_runtime.realizations import load_test_bundle, write_test_bundle
    from rths_runtime.twin.params import TwinParams

    path = ctx.out / "r1_delays.rec"
    if path.is_file():
        record = load_record(path)
    else:
        record, _ = play("twin:top", blwn(20.0, fs=FS, seed=ctx.seed + 11), FS, path, seed=ctx.seed)
    sensor = float(delays_from_record(record)["sensor"])
    drive = ctx.results.get("cart_drive")
    if drive is not None:
        cart = CartDriveModel(**{f.name: float(drive[f.name]) for f in fields(CartDriveModel)})
        source = "identified (compensation step, CartDriveFit)"
    else:
        cart = CartDriveModel.nominal(n_weights=2)
        cart.coulomb = TwinParams().cart_coulomb
        source = "datasheet, twin Coulomb friction"
    building = ctx.results["building"]
    doc = build_test_bundle(2, building, 1, FS, delays={"sensor": sensor}, compensators={"mass": "auto"}, cart=cart)
    (ctx.out / "bundles").mkdir(exist_ok=True)
    path = write_test_bundle(ctx.out / "bundles" / "r2_test.json", doc)
    par = doc["parameters"]
    zeta = 0.7  # the accelerometer model of build_test_bundle (sensor_model)
    plant = CartPlant(floor_mass=float(par["p"]), cart_mass=float(par["m_amd"]), k1=float(building.stiffness[0]),
                      c1=float(building.damping[0]), force_per_volt=cart.force_per_volt, damping=cart.damping,
                      sensor_hz=2 * zeta / sensor / (2 * np.pi), sensor_zeta=zeta,
                      velocity_filter_hz=R.VELOCITY_FILTER_HZ)
    loop = realization2(cart_mode="drive", bundle=doc, plant=plant)
    # the same loop with the mass path uncompensated (K_m = 1) and with the first-order lead, for comparison
    io = {"input": {"name": "floor1_acc", "unit": "m/s^2"}, "output": {"name": "floor1_acc", "unit": "m/s^2"}}
    others = {}
    for label, comp in (("uncompensated (K_m = 1)", dict(io, sos=[[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]])),
                        ("first-order lead (mass=lead)", "lead")):
        alt = build_test_bundle(2, building, 1, FS, delays={"sensor": sensor}, compensators={"mass": comp},
                                cart=cart)
        others[label] = realization2(cart_mode="drive", bundle=alt, plant=plant).margin()
    return load_test_bundle(path, fs=FS), doc, loop, source, others


def _growth(energy, start, window=1.0):
    """Least-squares slope (1/s) of the log of per-window peak energy from sample ``start`` on."""
    n = int(round(window * FS))
    e = np.asarray(energy, float)[int(start):]
    peaks = np.log(np.maximum([e[k:k + n].max() for k in range(0, e.size - n + 1, n)], 1e-300))
    return float(np.polyfit(window * np.arange(peaks.size), peaks, 1)[0])


def _run_r2_delayed(ctx, bundle, xg, delay, name):
    """Realization 2 on twin ``bottom`` with ``delay`` s added to the floor-1 accelerometer (ai1).

    Returns ``(record, summary)``; a trip is a result here, not an error.
    """
    from rths_design.io import load_record
    from rths_runtime.realizations import open_test_rig, run_test

    path = ctx.out / f"{name}.rec"
    rig = open_test_rig("twin:bottom", bundle, seed=ctx.seed)
    rig.card.inject("delay", "ai1", value=float(delay))
    try:
        summary = run_test(rig, bundle, list(map(float, xg)), recorder=str(path))
    finally:
        rig.card.close()
    return load_record(path), summary


def _r2_onset(ctx, bundle, margin):
    """Free vibration with extra sensor delay at ``ONSET_FACTORS`` of the margin, and the detector run."""
    from rths_design.sysid.excitation import blwn
    from rths_runtime import rig as R

    # full length in quick mode too: near the margin the decay is slow (a few 0.01 /s), shorter tails misjudge it
    forced, free = 10.0, 20.0
    xg = np.concatenate([blwn(forced, fs=FS, seed=ctx.seed + 3, rms_acc=0.03), np.zeros(int(free * FS))])
    # judged on the tail: the loop's own dynamics, 2 s after the table came to rest
    start = int((forced + 2.0) * FS)
    rows, runs = [], []
    for factor in ONSET_FACTORS:
        delay = factor * margin
        rec, s = _run_r2_delayed(ctx, bundle, xg, delay, f"r2_onset_{factor:g}")
        energy = rec["num_energy"]
        growth = _growth(energy, start) if energy.size >= start + 3 * FS else None
        diverging = bool(s.get("tripped")) or (growth is not None and growth > GROWTH_THRESHOLD)
        rows.append({"factor": factor, "delay_ms": 1e3 * delay, "growth_per_s": growth,
                     "tripped": bool(s.get("tripped")), "reason": s.get("reason"), "diverging": diverging,
                     "decays": bool(not s.get("tripped") and growth is not None and growth < 0.0),
                     "peak_cart1_pos_m": s.get("peaks", {}).get("cart1_pos")})
        runs.append(_run_entry(f"Realization 2 onset, extra delay {factor:g} x margin", s))
        ctx.log(f"  extra sensor delay {1e3 * delay:.2f} ms ({factor:g} x margin): energy growth "
                f"{growth if growth is None else f'{growth:+.3f} /s'}"
                f"{', stopped: ' + str(s.get('reason')) if s.get('tripped') else ''}")
    xd = np.concatenate([blwn(forced, fs=FS, seed=ctx.seed + 5, rms_acc=0.03), np.zeros(int(10.0 * FS))])
    _, s = _run_r2_delayed(ctx, bundle, xd, DETECTOR_DELAY, "r2_detector")
    peaks = s.get("peaks", {})
    detector = {"delay_ms": 1e3 * DETECTOR_DELAY, "tripped": bool(s.get("tripped")), "reason": s.get("reason"),
                "by_detector": bool(s.get("tripped")) and str(s.get("reason", "")).startswith("instability"),
                "peak_cart1_pos_m": peaks.get("cart1_pos"), "cart_stroke_m": R.CART_STROKE,
                "peak_table_pos_m": peaks.get("table_pos"), "table_stroke_m": R.TABLE_SOFT_STROKE}
    detector["before_limits"] = bool(detector["by_detector"] and peaks.get("cart1_pos", np.inf) < R.CART_STROKE
                                     and peaks.get("table_pos", np.inf) < R.TABLE_SOFT_STROKE)
    runs.append(_run_entry(f"Realization 2 detector check, extra delay {1e3 * DETECTOR_DELAY:g} ms", s))
    ctx.log(f"  extra sensor delay {1e3 * DETECTOR_DELAY:g} ms: {s.get('reason')}; cart peak "
            f"{1e3 * peaks.get('cart1_pos', float('nan')):.1f} mm (stroke {1e3 * R.CART_STROKE:g} mm)")
    return rows, detector, runs


def _r2_floors(rec, bundle):
    """Realization 2's floors: (true, measured) ``{floor1_acc, floor2_acc}``; floor 2 is the numerical story."""
    lag = rec.metadata.get("test", {}).get("num_time_lag", 0.0)
    t = rec.t - rec.t[0]
    true = {"floor1_acc": rec["true_floor1_acc"], "floor2_acc": np.interp(t + lag, t, rec["num_a2"])}
    measured = {"floor1_acc": rec["floor1_acc"], "floor2_acc": _aligned_numerical(rec, bundle, "num_a2")}
    return true, measured


def step_realization2(ctx):
    """Step 7: Realization 2 on twin ``bottom`` (proposed by the paper): BLWN, earthquakes, margin and onset.

    The physical bottom story on the table, the identified top story numerical,
    its shear applied by cart 1 (the standard path: ``mass=auto`` lead, 0.1 Hz
    washout, 2 s start-up bias average), against the full twin played with the
    same table command.  The drive model's predicted delay margin (extra delay
    on the floor-1 accelerometer) is checked on the twin at
    :data:`ONSET_FACTORS` of it, and a run with :data:`DETECTOR_DELAY` shows the
    instability detector stopping a diverging test.

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps (the identified building).

    Returns
    -------
    section : dict
        Its summary section: modes and peaks against the full test, NRMSE and
        peak errors per floor for each earthquake, the predicted margin and
        the onset and detector checks.
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    from rths_design.io import motion_to_table_command
    from rths_design.lab import play
    from rths_design.sysid.excitation import blwn

    bundle, _, loop, drive_source, other_margins = _r2_bundle(ctx)
    margin = loop.margin()
    for label, m in other_margins.items():
        ctx.log(f"  predicted margin with the mass path {label}: {1e3 * m.tau:.2f} ms")
    ctx.log(f"  sensor delay {1e3 * bundle.delays['sensor']:.2f} ms, washout {bundle.cart['washout_hz']:g} Hz, cart "
            f"drive {drive_source}; predicted margin (extra floor-1 sensor delay) {1e3 * margin.tau:.2f} ms at "
            f"{margin.omega / (2 * np.pi):.2f} Hz")
    # BLWN: the same table motion on the full structure and on the hybrid one
    xg = blwn(40.0 if ctx.quick else 60.0, fs=FS, seed=ctx.seed + 3, rms_acc=0.05)
    full, _ = play("twin:full", xg, FS, ctx.out / "r2_blwn_full.rec", seed=ctx.seed, truth=True)
    hyb, run = _run_rths(ctx, "twin:bottom", bundle, xg, "r2_blwn")
    true, _ = _r2_floors(hyb, bundle)
    ag = np.zeros_like(xg)
    ag[1:-1] = np.diff(xg, 2) * FS * FS
    bands = ((0.8, 2.0), (2.8, 4.5))
    f_full, m_full, p_full = _modes_and_peaks(ag, {"floor1": full["true_floor1_acc"],
                                                   "floor2": full["true_floor2_acc"]}, bands)
    f_hyb, m_hyb, p_hyb = _modes_and_peaks(ag, {"floor1": true["floor1_acc"], "floor2": true["floor2_acc"]}, bands)
    modes = []
    for j, (a, b) in enumerate(zip(m_hyb, m_full)):
        row = {"mode": j + 1, "freq_hz": a.freq_hz, "full_freq_hz": b.freq_hz,
               "freq_error": _relative(a.freq_hz, b.freq_hz), "damping": a.damping, "full_damping": b.damping}
        for floor in ("floor1", "floor2"):
            row[f"{floor}_peak_db"] = p_hyb[floor][j][1]
            row[f"{floor}_full_peak_db"] = p_full[floor][j][1]
            row[f"{floor}_peak_error_db"] = p_hyb[floor][j][1] - p_full[floor][j][1]
        modes.append(row)
    blwn_err = _floor_errors(full, true, prefix="true_")
    ctx.log("  BLWN: modes " + ", ".join(f"{m['freq_hz']:.3f} Hz ({100 * m['freq_error']:+.2f} %)" for m in modes)
            + f"; NRMSE floor 1 {100 * blwn_err['floor1_acc']['nrmse']:.1f} %, floor 2 "
              f"{100 * blwn_err['floor2_acc']['nrmse']:.1f} %")
    _plot_frfs([("full test", f_full, "-"), ("Realization 2", f_hyb, "--")], ctx.out / "r2_frf.png",
               "Realization 2 (bottom story physical) against the full test", PAPER["full_modes_hz"])
    figures = {"r2_frf": "r2_frf.png"}
    runs = [_run_entry("Realization 2 BLWN on twin:bottom", run)]
    quakes = []
    for k, (label, motion, source) in enumerate(_paper_earthquakes(ctx)):
        xq = motion_to_table_command(motion, fs=FS, band=(0.25, 20.0), pad=2.0).displacement
        if ctx.quick:
            xq = xq[:int(20.0 * FS)] * np.minimum(1.0, np.linspace(20.0, 0.0, min(xq.size, int(20.0 * FS))))
        scale = _fit_rths_scale(bundle, xq)
        xs = xq * scale
        name = f"r2_quake{k + 1}"
        ref, _ = play("twin:full", xs, FS, ctx.out / f"{name}_full.rec", seed=ctx.seed, truth=True)
        rec, r = _run_rths(ctx, "twin:bottom", bundle, xs, name)
        true, measured = _r2_floors(rec, bundle)
        per_floor = _floor_errors(ref, true, prefix="true_")
        meas = _floor_errors(ref, measured)
        quakes.append({"motion": label, "source": source, "scale": float(scale), "floors": per_floor,
                       "floors_measured": meas, "overruns": r.get("overruns"), "tripped": bool(r.get("tripped")),
                       "peak_cart1_pos_m": r.get("peaks", {}).get("cart1_pos")})
        runs.append(_run_entry(f"Realization 2 {label} on twin:bottom", r))
        _plot_pair(ctx.out / f"{name}.png", ref, measured, f"Realization 2, {label} (scale {scale:.3g})")
        figures[name] = f"{name}.png"
        ctx.log(f"  {label} (scale {scale:.3g}): NRMSE floor 1 {100 * per_floor['floor1_acc']['nrmse']:.2f} %, "
                f"floor 2 {100 * per_floor['floor2_acc']['nrmse']:.2f} % (true accelerations); measured "
                f"{100 * meas['floor1_acc']['nrmse']:.2f} %, {100 * meas['floor2_acc']['nrmse']:.2f} %")
    onset, detector, onset_runs = _r2_onset(ctx, bundle, margin.tau)
    runs += onset_runs
    section = {
        "bundle": str(ctx.out / "bundles" / "r2_test.json"), "sensor_delay_ms": 1e3 * bundle.delays["sensor"],
        "washout_hz": bundle.cart["washout_hz"], "settle_s": _r2_settle(),
        "modes": modes, "blwn_floors": blwn_err, "earthquakes": quakes,
        "margin": {"predicted_ms": 1e3 * margin.tau, "omega_hz": margin.omega / (2 * np.pi),
                   "neutral": bool(margin.neutral), "cart_drive": drive_source,
                   "compensator": "mass=auto (mass_path_compensator)",
                   "alternatives_ms": {k: 1e3 * m.tau for k, m in other_margins.items()},
                   "model": "realization2(cart_mode='drive', bundle=..., plant=identified CartPlant)"},
        "onset": onset, "detector": detector,
        "nrmse_definition": "rms(error)/rms(reference) of absolute floor accelerations, both zero-phase "
                            "low-passed at 20 Hz; floor 1 is the physical story, floor 2 the numerical one; "
                            "'floors' on the twin's true accelerations, 'floors_measured' on the "
                            "accelerometers of both tests (sensor noise included); target 10 %",
        "runs": runs,
    }
    section["tables"] = [
        {"title": "Realization 2 BLWN against the full test (true accelerations)",
         "columns": ["mode", "RTHS (Hz)", "full (Hz)", "error (%)", "RTHS damping", "full damping",
                     "floor 1 peak error (dB)", "floor 2 peak error (dB)"],
         "rows": [[m["mode"], m["freq_hz"], m["full_freq_hz"], 100 * m["freq_error"], m["damping"],
                   m["full_damping"], m["floor1_peak_error_db"], m["floor2_peak_error_db"]] for m in modes]},
        {"title": "Realization 2 against the full test (NRMSE, 20 Hz low-pass; true accelerations, and measured "
                  "by the accelerometers of both tests; target 10 %)",
         "columns": ["motion", "scale", "floor 1 NRMSE (%)", "floor 2 NRMSE (%)", "floor 1 peak error (%)",
                     "floor 2 peak error (%)", "measured floor 1 NRMSE (%)", "measured floor 2 NRMSE (%)"],
         "rows": [["BLWN", 1.0, 100 * blwn_err["floor1_acc"]["nrmse"], 100 * blwn_err["floor2_acc"]["nrmse"],
                   100 * blwn_err["floor1_acc"]["peak_error"], 100 * blwn_err["floor2_acc"]["peak_error"], None, None]]
                 + [[q["motion"], q["scale"], 100 * q["floors"]["floor1_acc"]["nrmse"],
                     100 * q["floors"]["floor2_acc"]["nrmse"], 100 * q["floors"]["floor1_acc"]["peak_error"],
                     100 * q["floors"]["floor2_acc"]["peak_error"],
                     100 * q["floors_measured"]["floor1_acc"]["nrmse"],
                     100 * q["floors_measured"]["floor2_acc"]["nrmse"]] for q in quakes]},
        {"title": "Predicted delay margin (extra floor-1 sensor delay) of the identified loop's drive model, by "
                  "mass-path compensation: compensation buys accuracy with margin",
         "columns": ["mass path", "margin (ms)"],
         "rows": [["convex-optimal (mass=auto, used)", 1e3 * margin.tau]]
                 + [[k, 1e3 * m.tau] for k, m in other_margins.items()]},
        {"title": f"Delay margin predicted by the drive model ({1e3 * margin.tau:.2f} ms of extra floor-1 "
                  "sensor delay) against the twin: free-vibration energy growth after the table stops",
         "columns": ["extra delay (ms)", "x margin", "energy growth (1/s)", "stopped", "verdict",
                     "peak cart stroke (mm)"],
         "rows": [[o["delay_ms"], o["factor"], o["growth_per_s"], o["reason"] if o["tripped"] else "no",
                   "diverges" if o["diverging"] else ("decays" if o["decays"] else "bounded"),
                   None if o["peak_cart1_pos_m"] is None else 1e3 * o["peak_cart1_pos_m"]] for o in onset]
                 + [[detector["delay_ms"], detector["delay_ms"] / (1e3 * margin.tau), None,
                     detector["reason"] if detector["tripped"] else "no",
                     "stopped by the detector" if detector["by_detector"] else "NOT stopped by the detector",
                     None if detector["peak_cart1_pos_m"] is None else 1e3 * detector["peak_cart1_pos_m"]]]},
    ]
    section["paper"] = [{"key": f"r2_mode_{m['mode']}_hz", "quantity": f"Realization 2, mode {m['mode']} (twin)",
                         "paper": PAPER["full_modes_hz"][j], "measured": m["freq_hz"],
                         "reference": m["full_freq_hz"], "unit": "Hz",
                         "note": "the paper proposed Realization 2 without running it; paper: its full structure; "
                                 "reference: the full twin under the same motion"} for j, m in enumerate(modes)]
    return section, figures


def _r2_settle():
    from rths_runtime.realizations import R2_SETTLE

    return R2_SETTLE


# --------------------------------------------------------------------------- step 8: a high-rise top
#: Stories of the beyond-the-paper building: the physical bottom story plus numerical copies of story 2.
HIGHRISE_STORIES = 6


def step_highrise(ctx):
    """Step 8: Realization 2 with a numerical top of several stories (the paper's high-rise extension).

    A ``HIGHRISE_STORIES``-story shear building whose bottom story is the
    identified physical one and whose upper stories repeat the identified
    story 2: its modes, the exact delay margin of the Realization 2 loop with
    the identified sensor, and the cart stroke and voltage that decide the
    largest feasible scale of each earthquake (the stroke check).

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps (building, fits).

    Returns
    -------
    section : dict
        Its summary section.
    figures : dict
        Figure name -> file name under ``ctx.out`` (none).
    """
    from rths_design.stability import psi, realization2
    from rths_design.sysid.building import ShearBuilding

    b = ctx.results["building"]
    n = HIGHRISE_STORIES
    m, k, c = (np.asarray(v, float) for v in (b.masses, b.stiffness, b.damping))
    tall = ShearBuilding(np.r_[m[0], np.full(n - 1, m[1])], np.r_[k[0], np.full(n - 1, k[1])],
                         np.r_[c[0], np.full(n - 1, c[1])])
    H_1 = ctx.results["fits"]["floor1_acc"]
    loops = {}
    rows = []
    for label, structure in (("two-story (the paper)", b), (f"{n}-story", tall)):
        loop = realization2(structure, cart=1.0, sensor=H_1.tf, delays={"actuator": ACTUATOR_LATENCY,
                                                                        "sensor": H_1.delay}, cart_mode="force")
        loops[label] = loop
        margin = loop.margin()
        feas = _feasibility(ctx, loop)
        modes = structure.modes()
        rows.append({"building": label, "stories": len(structure.masses),
                     "modes_hz": [float(f) for f in modes["freq_hz"]][:4],
                     "margin_ms": 1e3 * margin.tau, "psi": psi(margin.tau) if margin.tau > 0 else None,
                     "neutral": bool(margin.neutral), "gain_inf": float(margin.gain_inf),
                     "feasibility": feas})
        freqs = ", ".join(f"{f:.2f}" for f in rows[-1]["modes_hz"])
        scales = ", ".join(f"{r['max_scale']:.3g}" for r in feas)
        ctx.log(f"  {label}: margin {1e3 * margin.tau:.2f} ms, first modes {freqs} Hz; largest scales {scales}")
    table_rows = []
    for r in rows:
        for f in r["feasibility"]:
            table_rows.append([r["building"], f["motion"], f["table_max_scale"], f["cart_max_scale"],
                               f["max_scale"], "cart" if f["cart_max_scale"] < f["table_max_scale"] else "table"])
    section = {
        "buildings": rows,
        "tables": [
            {"title": "Realization 2 with a numerical top: margins (identified floor-1 sensor, "
                      "uncompensated)",
             "columns": ["building", "stories", "first modes (Hz)", "delay margin (ms)", "|L(j inf)|"],
             "rows": [[r["building"], r["stories"], ", ".join(f"{f:.2f}" for f in r["modes_hz"]),
                       r["margin_ms"], r["gain_inf"]] for r in rows]},
            {"title": "The stroke check: largest feasible scale per earthquake",
             "columns": ["building", "motion", "table limit", "cart limit", "feasible scale", "binding"],
             "rows": table_rows},
        ],
    }
    return section, {}


#: The demo's steps, run in order; later steps (Realization 1 and 2 on the twin) append here.
STEPS = [
    Step("blwn_full", "Identification of the full two-story structure", step_blwn_full),
    Step("blwn_top", "Identification of the top story alone", step_blwn_top),
    Step("earthquake_full", "Earthquake on the full structure, scaled to fit the table", step_earthquake),
    Step("compensation", "Identification and compensation of table, accelerometers and cart", step_compensation),
    Step("stability", "Stability of Realizations 1 and 2", step_stability),
    Step("realization1", "Realization 1 on twin top against the full test", step_realization1),
    Step("realization2", "Realization 2 on twin bottom against the full test", step_realization2),
    Step("highrise", "Beyond the paper: Realization 2 with a six-story numerical top", step_highrise),
]


def run_demo(out="out", motions_dir=None, quick=False, seed=0, log=print, steps=None, report=True):
    """Run the workflow on the twin and write figures, ``summary.json`` and ``report.html``.

    Parameters
    ----------
    out : str or Path
        Output folder (created).
    motions_dir : str or Path, optional
        Folder of real ground-motion records (PEER AT2); without it a seeded
        Kanai-Tajimi motion stands in.
    quick : bool
        Shorter BLWN records (for tests); the accuracy targets assume the
        full-length runs.
    seed : int
        Seed of the excitations and the twin.
    log : callable
        Progress messages (one line each).
    steps : list of Step, optional
        Steps to run, in order (default :data:`STEPS`).
    report : bool
        Also write ``out/report.html`` (:func:`rths_design.report.write_report`).

    Returns
    -------
    dict
        The summary also written to ``out/summary.json`` (strict JSON:
        infinities as "inf").
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    lines = []

    def _log(line):
        lines.append(line)
        log(line)

    ctx = DemoContext(out=out, motions_dir=None if motions_dir is None else Path(motions_dir), quick=bool(quick),
                      seed=int(seed), log=_log)
    summary = {"schema": "rths.demo/1", "paper": PAPER, "fs_hz": FS, "quick": bool(quick), "steps": {},
               "figures": {}, "titles": {}, "log": lines}
    steps = STEPS if steps is None else steps
    for i, step in enumerate(steps):
        _log(f"{i + 1}/{len(steps)} {step.title.lower()}")
        t0 = time.perf_counter()
        section, figures = step.run(ctx)
        section["elapsed_s"] = time.perf_counter() - t0
        section["figures"] = list(figures)
        summary["steps"][step.key] = section
        summary["titles"][step.key] = step.title
        summary["figures"].update(figures)
        # written after every step: a failure later still leaves what was done
        _write_summary(summary, out, started)
    summary = _write_summary(summary, out, started)
    if report:
        from rths_design.report import write_report

        write_report(out, summary)
    return summary


def _write_summary(summary, out, started):
    summary["elapsed_s"] = time.perf_counter() - started
    doc = plain(summary)
    (out / "summary.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
    return doc
