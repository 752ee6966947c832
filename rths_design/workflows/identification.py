"""Identification of the structure on the twin: BLWN on ``full`` and ``top``, modes and the shear-building model.

Steps 1 and 2 of the demo.  A band-limited white noise (BLWN, 0-10 Hz, 0.5
m/s^2 RMS) is played on the table; the FRFs from table acceleration to the
floor accelerations are estimated by the local polynomial method (LPM, full
record resolution, so the ~1 % damped modes are not smeared by a Welch
window) with a Welch H1 estimate beside it for the figure; the modes are
fitted (:class:`rths_design.sysid.modal.ModalFit`) and compared with the
twin's own eigen-analysis and the paper (1.32 and 3.58 Hz; 2.47 Hz for the
top story alone).  On ``full`` the two-story shear building is fitted with
the top floor's mass known (paper Fig. 6.5) and saved as ``building.json``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rths_design.workflows.common import FS, PAPER, check_run, plot_frfs, pyplot, relative, run_entry, save_figure

__all__ = ["TwinIdentification", "identify_modes", "identify_twin", "fit_building", "step_blwn_full",
           "step_blwn_top"]


@dataclass
class TwinIdentification:
    """What :func:`identify_twin` computed.

    Attributes
    ----------
    config : str
        Twin configuration.
    duration : float
        BLWN length, s.
    record_path : Path
        The playback record.
    record : rths_design.io.Record
        The playback record, loaded.
    run : dict
        The run's summary.
    frf, welch : FRF
        LPM and Welch H1 estimates, table acceleration to the floors.
    modal : ModalFit
        The fitted modes.
    modes : list of dict
        Per mode: identified and true frequency (Hz) and damping, their
        relative errors, peak frequency and shape.
    """

    config: str
    duration: float
    record_path: object
    record: object
    run: dict
    frf: object
    welch: object
    modal: object
    modes: list

    def section(self, seed):
        """The summary section of the identification run.

        Parameters
        ----------
        seed : int
            Seed of the excitation and the twin (recorded).

        Returns
        -------
        dict
        """
        return {
            "config": self.config, "duration_s": self.duration, "seed": seed, "record": str(self.record_path),
            "overruns": self.run.get("overruns"), "tripped": bool(self.run.get("tripped")),
            "table_acc_rms": float(np.std(self.record["table_acc"])),
            "modes": self.modes,
            "runs": [run_entry(f"BLWN on twin:{self.config}", self.run)],
        }


def identify_modes(record, outputs, n_modes, band):
    """LPM and Welch H1 FRFs from table acceleration to ``outputs``, and the modes fitted to the LPM one.

    Parameters
    ----------
    record : rths_design.io.Record
        A playback record with ``table_acc`` and the outputs.
    outputs : list of str
        Floor acceleration channels.
    n_modes : int
        Modes fitted.
    band : (float, float)
        Band of the modal fit, Hz.

    Returns
    -------
    frf, welch : FRF
    modal : ModalFit
    """
    from rths_design.sysid.frf_estimation import estimate_frf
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


def identify_twin(config, outputs, n_modes, band, duration, out, *, seed=0, log=print, variation=0.0):
    """BLWN on a twin configuration, its FRFs and modes against the twin's eigen-analysis.

    Parameters
    ----------
    config : str
        Twin configuration (``"full"``, ``"top"``).
    outputs : list of str
        Floor acceleration channels.
    n_modes : int
        Modes fitted.
    band : (float, float)
        Band of the modal fit, Hz.
    duration : float
        BLWN length, s.
    out : Path
        Folder of the record (``blwn_<config>.rec``).
    seed : int
        Seed of the excitation and the twin.
    log : callable
        One-line progress messages.
    variation : float
        The twin unit's variation (``TwinCard(variation=..., seed=seed)``; 0: the nominal twin).

    Returns
    -------
    TwinIdentification
    """
    from rths_design.lab import play
    from rths_design.sysid.excitation import blwn
    from rths_runtime.twin.card import TwinCard

    cmd = blwn(duration, fs=FS, cutoff=10.0, rms_acc=0.5, seed=seed)
    log(f"  BLWN {duration:.0f} s on twin:{config}")
    path = out / f"blwn_{config}.rec"
    spec = f"twin:{config}" + (f":variation={variation:g}" if variation else "")
    record, run = play(spec, cmd, FS, path, seed=seed, metadata={"demo_step": f"blwn_{config}"})
    check_run(run, f"BLWN on twin:{config}")
    frf, welch, modal = identify_modes(record, outputs, n_modes, band)
    truth = TwinCard(config=config, fs=FS, seed=seed, variation=variation).true_modes()
    true_f = [float(f) for f in truth.frequencies]
    true_z = [float(z) for z in truth.damping]
    modes = []
    for j, md in enumerate(modal.modes_):
        modes.append({
            "mode": j + 1,
            "freq_hz": md.freq_hz, "damping": md.damping,
            "true_freq_hz": true_f[j], "true_damping": true_z[j],
            "freq_error": relative(md.freq_hz, true_f[j]),
            "damping_error": relative(md.damping, true_z[j]),
            "peak_freq_hz": md.peak_freq_hz,
            "shape": [float(v) for v in md.shape],
        })
    return TwinIdentification(config, duration, path, record, run, frf, welch, modal, modes)


def _mode_table(modes, paper):
    rows = [[f"{m['mode']}", m["freq_hz"], m["true_freq_hz"], 100 * m["freq_error"], p,
             100 * relative(m["freq_hz"], p), m["damping"], m["true_damping"], 100 * m["damping_error"]]
            for m, p in zip(modes, paper)]
    return {"title": "Modes: identified against the twin's eigen-analysis and the paper",
            "columns": ["mode", "identified (Hz)", "twin truth (Hz)", "error (%)", "paper (Hz)",
                        "vs paper (%)", "damping", "true damping", "damping error (%)"],
            "rows": rows}


def fit_building(frf, log=print, known_mass=None, truth=None, sensor_gains=False):
    """Two-story shear building from the full FRFs, top floor's mass known (weighed; default the twin's m2).

    Parameters
    ----------
    frf : FRF
        Table acceleration to both floor accelerations (twin ``full``).
    log : callable
        One-line progress messages.
    known_mass : float, optional
        The top floor's weighed mass, kg (default the nominal twin's).
    truth : ShearBuilding, optional
        The unit's true structure the parameters are compared with (default the nominal twin's).
    sensor_gains : bool
        Also fit each floor accelerometer's gain relative to the table's (``fit.gains_``).

    Returns
    -------
    fit : ShearBuildingFit
        The fit (``fit.model_`` is the :class:`~rths_design.sysid.building.ShearBuilding`).
    params : list of dict
        Per parameter: identified and twin value, unit, relative error.
    """
    from rths_design.workflows.twin_truth import twin_structure
    from rths_design.sysid.building import ShearBuildingFit

    if truth is None:
        truth, _ = twin_structure()
    m2 = float(truth.masses[1] if known_mass is None else known_mass)
    # the top floor (plate and locked cart) can be weighed; the bottom floor's share of the
    # columns and the upper unit's base cannot, so m1 is identified from the mode shapes
    fit = ShearBuildingFit(n_stories=2, known_mass=(2, m2), band=(0.5, 6.0), sensor_gains=sensor_gains).fit(frf)
    model = fit.model_
    log(f"  shear building: m1 {model.masses[0]:.3f} kg, k1 {model.stiffness[0]:.1f} N/m, "
        f"k2 {model.stiffness[1]:.1f} N/m")
    params = []
    for name, got, true, unit in (
            [("m1", model.masses[0], truth.masses[0], "kg"), ("m2 (known)", model.masses[1], truth.masses[1], "kg")]
            + [(f"k{i + 1}", model.stiffness[i], truth.stiffness[i], "N/m") for i in range(2)]
            + [(f"c{i + 1}", model.damping[i], truth.damping[i], "N s/m") for i in range(2)]):
        params.append({"name": name, "identified": float(got), "twin": float(true), "unit": unit,
                       "error": relative(got, true)})
    return fit, params


def _plot_building(frf, model, path):
    """Paper Fig. 6.5: measured FRFs against the fitted shear building."""
    plt = pyplot()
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
    save_figure(fig, path)


def step_blwn_full(ctx):
    """Step 1: BLWN on twin ``full``, modes and the shear-building model (``building.json``).

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps; sets
        ``results["building"]`` and ``results["full_modes"]``.

    Returns
    -------
    section : dict
        Its summary section (see :mod:`rths_design.workflows.demo` for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    duration = 120.0 if ctx.quick else 600.0
    ident = identify_twin("full", ["floor1_acc", "floor2_acc"], 2, (0.5, 6.0), duration, ctx.out, seed=ctx.seed,
                          log=ctx.log)
    frf, welch, section = ident.frf, ident.welch, ident.section(ctx.seed)
    section["paper_error"] = [relative(m["freq_hz"], p) for m, p in zip(section["modes"], PAPER["full_modes_hz"])]
    fit, params = fit_building(frf, ctx.log)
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
    plot_frfs([("LPM", frf, "-"), ("Welch H1", welch, ":")], ctx.out / "frf_full.png",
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
        Its summary section (see :mod:`rths_design.workflows.demo` for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    duration = 90.0 if ctx.quick else 300.0
    ident = identify_twin("top", ["floor2_acc"], 1, (0.5, 6.0), duration, ctx.out, seed=ctx.seed, log=ctx.log)
    frf, welch, section = ident.frf, ident.welch, ident.section(ctx.seed)
    section["paper_error"] = relative(section["modes"][0]["freq_hz"], PAPER["top_mode_hz"])
    section["tables"] = [_mode_table(section["modes"], [PAPER["top_mode_hz"]])]
    m = section["modes"][0]
    section["paper"] = [{"key": "top_mode_hz", "quantity": "top story alone", "paper": PAPER["top_mode_hz"],
                         "measured": m["freq_hz"], "reference": m["true_freq_hz"], "unit": "Hz",
                         "note": "reference: the twin's eigen-analysis"}]
    plot_frfs([("LPM", frf, "-"), ("Welch H1", welch, ":")], ctx.out / "frf_top.png",
              "Twin top: table acceleration to floor 2 acceleration", [PAPER["top_mode_hz"]])
    return section, {"frf_top": "frf_top.png"}
