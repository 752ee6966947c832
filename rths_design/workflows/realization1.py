"""Realization 1 on twin ``top`` (the paper's test) against the full test.

Step 7 of the demo.  The numerical bottom story drives the table; the
physical top story is the twin's ``top`` unit.  :func:`realization1_bundle`
(the test matrix's; the demo runs the campaign's ``r1.json``, made the same
way by ``rths bundle``) takes its delays from a short open-loop playback
(:func:`rths_design.sysid.delays.delays_from_record`) and the residual loop
delay of a trial run, trimmed against the building's loop model
(:func:`rths_design.sysid.delays.trim_loop_delay`).  The test is then
compared with the full twin under the same motion: BLWN modes and peaks
(paper Fig. 6.6) and the paper's earthquakes (Figs. 6.7-6.9), NRMSE per
floor on the true and on the measured accelerations.
"""

from __future__ import annotations

import json

import numpy as np

from rths_design.workflows.common import (FS, MOTION_BAND, MOTION_PAD, PAPER, aligned_numerical, compare_modes,
                                          fit_rths_scale, floor_errors, ground_acceleration, paper_earthquakes,
                                          plot_frfs, plot_pair, run_entry, run_rths)

__all__ = ["realization1_bundle", "step_realization1"]


def realization1_bundle(building, out, *, seed=0, variation=0.0, bundle_options=None):
    """Delays from a short playback, a trial run trimmed against the building's loop model, the final bundle.

    Parameters
    ----------
    building : ShearBuilding
        The identified reference structure.
    out : Path
        Output folder: ``r1_delays.rec``, ``r1_trial.rec`` and ``bundles/r1_test.json``.
    seed : int
        Seed of the excitations and the twin.
    variation : float
        The twin unit's variation (0: the nominal twin).
    bundle_options : dict, optional
        More keyword arguments of :func:`rths_design.bundles.build_test_bundle` (``sensor_gain``: the
        floor-2 accelerometer's identified sensitivity, also applied to the trial's record).

    Returns
    -------
    bundle : TestBundle
        The final bundle, loaded.
    delays : dict
        The open-loop delays (``table``, ``sensor``, s).
    residual : float
        The trimmed residual loop delay added to ``sensor``, s.
    """
    from rths_design.bundles import build_test_bundle
    from rths_design.lab import play
    from rths_design.stability import realization1
    from rths_design.sysid.delays import delays_from_record, trim_loop_delay
    from rths_design.sysid.excitation import blwn
    from rths_runtime.bundle import load_test_bundle, loads_test_bundle, write_test_bundle

    spec = "twin:top" + (f":variation={variation:g}" if variation else "")
    record, _ = play(spec, blwn(20.0, fs=FS, seed=seed + 11), FS, out / "r1_delays.rec", seed=seed)
    delays = delays_from_record(record)
    options = dict(bundle_options or {})
    trial = loads_test_bundle(json.dumps(build_test_bundle(1, building, 1, FS, delays=dict(delays), **options)))
    rec, _ = run_rths(spec, trial, blwn(30.0, fs=FS, seed=seed + 4, rms_acc=0.2), out / "r1_trial.rec",
                      seed=seed)
    gain = float(options.get("sensor_gain") or 1.0)
    residual = trim_loop_delay(rec["num_ag"], rec["floor2_acc"] / gain, FS, realization1(building))
    final = dict(delays, sensor=delays["sensor"] + residual)
    (out / "bundles").mkdir(exist_ok=True)
    path = write_test_bundle(out / "bundles" / "r1_test.json", build_test_bundle(1, building, 1, FS, delays=final, **options))
    return load_test_bundle(path, fs=FS), delays, residual


def step_realization1(ctx):
    """Step 7: Realization 1 on twin ``top`` (the paper's test): BLWN FRF and earthquakes against the full test.

    The bundle is the campaign step's ``r1.json`` (delays from the top
    story's BLWN record, trimmed on a trial run: ``rths bundle --trim-from``),
    so the demo's hybrid tests run what the documented workflow made; the
    trim is its sensor delay less the trial bundle's (s).

    Parameters
    ----------
    ctx : DemoContext
        Output folder and options; the campaign's bundles are under ``ctx.out / "campaign"``.

    Returns
    -------
    section : dict
        Its summary section: delays, modes and peaks against the full test,
        NRMSE and peak errors per floor for each earthquake; only ``skipped``
        (the reason) when the campaign made no ``r1.json``.
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    from rths_design.io import motion_to_table_command
    from rths_design.lab import play
    from rths_design.sysid.excitation import blwn
    from rths_runtime.loops.preflight import playback_command

    from rths_design.workflows.demo_campaign import campaign_bundle, campaign_missing

    out, seed = ctx.out, ctx.seed
    skipped = campaign_missing(ctx, "r1.json", "r1_trial.json")
    if skipped:  # the campaign stopped before it: its own section says why
        ctx.log(f"  {skipped}")
        return {"skipped": skipped}, {}
    # the bundle the documented workflow made (the campaign step's `rths bundle --trim-from`), not one of its own
    bundle, path = campaign_bundle(ctx, "r1.json")
    trial, _ = campaign_bundle(ctx, "r1_trial.json")
    delays = {k: float(v) for k, v in bundle.delays.items()}
    residual = delays["sensor"] - float(trial.delays["sensor"])
    ctx.log(f"  {path}: delays table {1e3 * delays['actuator']:.2f} ms, sensor {1e3 * delays['sensor']:.2f} ms, "
            f"trim {1e3 * residual:+.2f} ms")
    # BLWN: the same ground motion on the full structure and on the hybrid one (paper Fig. 6.6)
    xg = blwn(60.0 if ctx.quick else 240.0, fs=FS, seed=seed + 3, rms_acc=0.2)
    lead = bundle.delays["actuator"]
    full, _ = play("twin:full", playback_command(xg, FS, lead=lead), FS, out / "r1_blwn_full.rec", seed=seed)
    hyb, run = run_rths("twin:top", bundle, xg, out / "r1_blwn.rec", seed=seed)
    ag = ground_acceleration(xg)
    f_full, f_hyb, modes = compare_modes(ag, {"floor1": full["floor1_acc"], "floor2": full["floor2_acc"]},
                                         {"floor1": aligned_numerical(hyb, bundle, "num_a1"),
                                          "floor2": hyb["floor2_acc"]})
    plot_frfs([("full test", f_full, "-"), ("Realization 1", f_hyb, "--")], out / "r1_frf.png",
              "Realization 1 (top story physical) against the full test", PAPER["full_modes_hz"])
    # earthquakes (paper Figs. 6.7-6.9)
    quakes, figures = [], {"r1_frf": "r1_frf.png"}
    for k, (label, motion, source) in enumerate(paper_earthquakes(ctx.motions_dir)):
        xg = motion_to_table_command(motion, fs=FS, band=MOTION_BAND[1], pad=MOTION_PAD).displacement
        scale = fit_rths_scale(bundle, xg)
        xs = xg * scale
        name = f"r1_quake{k + 1}"
        ref, _ = play("twin:full", playback_command(xs, FS, lead=lead), FS, out / f"{name}_full.rec",
                      seed=seed, truth=True)
        rec, r = run_rths("twin:top", bundle, xs, out / f"{name}.rec", seed=seed)
        # the method's accuracy: the twin's true accelerations (numerical floor 1 aligned to physical time)
        lag = rec.metadata.get("test", {}).get("num_time_lag", 0.0)
        t = rec.t - rec.t[0]
        per_floor = floor_errors(ref, {"floor1_acc": np.interp(t + lag, t, rec["num_a1"]),
                                       "floor2_acc": rec["true_floor2_acc"]}, prefix="true_")
        # what the lab sees: the accelerometers of both tests, sensor noise included
        measured = floor_errors(ref, {"floor1_acc": aligned_numerical(rec, bundle, "num_a1"),
                                      "floor2_acc": rec["floor2_acc"]})
        quakes.append({"motion": label, "source": source, "scale": float(scale), "floors": per_floor,
                       "floors_measured": measured, "overruns": r.get("overruns"),
                       "tripped": bool(r.get("tripped"))})
        plot_pair(out / f"{name}.png", ref, {"floor1_acc": aligned_numerical(rec, bundle, "num_a1"),
                                             "floor2_acc": rec["floor2_acc"]},
                  f"Realization 1, {label} (scale {scale:.3g})")
        figures[name] = f"{name}.png"
        ctx.log(f"  {label}: NRMSE floor 1 {100 * per_floor['floor1_acc']['nrmse']:.2f} %, "
                f"floor 2 {100 * per_floor['floor2_acc']['nrmse']:.2f} % (true accelerations); measured "
                f"{100 * measured['floor1_acc']['nrmse']:.2f} %, {100 * measured['floor2_acc']['nrmse']:.2f} %")
    section = {
        "delays_ms": {k: 1e3 * v for k, v in delays.items()}, "trim_ms": 1e3 * residual,
        "bundle": str(path), "modes": modes, "earthquakes": quakes,
        "nrmse_definition": "rms(error)/rms(reference) of absolute floor accelerations, both zero-phase "
                            "low-passed at 20 Hz; floor 1 is the numerical story, floor 2 the physical one; "
                            "'floors' on the twin's true accelerations, 'floors_measured' on the "
                            "accelerometers of both tests (sensor noise included)",
        "runs": [run_entry("Realization 1 BLWN on twin:top", run)],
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
