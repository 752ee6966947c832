"""The campaign on another unit of the twin: one cell of the test matrix (a unit, a ground motion).

A lab gets one rig, never the nominal twin.  :func:`identify_unit` runs the
identification part of the campaign on a twin unit (``TwinCard(variation=V,
seed=S)``: the same seed is the same unit in every configuration) with the
workflows of the demo: BLWN on ``full`` (modes, the shear building with the
top floor's weighed mass), the sensor and table delays and Realization 1's
trimmed bundle on ``top``, the compensation step (cart drive) on ``bottom``,
and Realization 2's bundle with the weighed plate and cart masses.  Nothing
of the twin's truth reaches a bundle: the masses a lab weighs are read from
the unit (:func:`weighed_masses`), as a lab reads a scale.

:func:`blwn_modes` plays one BLWN on the unit's full structure and on each
hybrid test and compares their identified modes (what a lab fits from the
accelerometers and the table command).

:func:`run_cell` plays a ground motion on the unit's full structure (the
reference, the documented ``rths run --excitation``: no lead), on
Realization 1 and on Realization 2, and
:func:`rths_design.evaluation.lab_errors` (what ``rths evaluate`` runs)
compares each with the reference on what a lab measures: the accelerometers
(the numerical floor from the record), both tests aligned on their measured
table motion, NRMSE after a zero-phase 20 Hz low-pass.  The
twin's true signals are kept beside as diagnostics.

Everything is cached as records and JSON under the cell's folder, so a cell
run twice only evaluates.
"""

from __future__ import annotations

import json
from dataclasses import replace as dataclass_replace
from pathlib import Path

import numpy as np

from rths_design.workflows.common import FS, MOTION_BAND, MOTION_PAD, floor_errors

__all__ = ["VARIATION", "unit_spec", "weighed_masses", "identify_unit", "matrix_motion", "run_cell", "blwn_modes"]

#: Unit-to-unit variation of the matrix's twin units (issue 12).
VARIATION = 0.1


def unit_spec(config, variation):
    """The rig spec of a twin unit: ``twin:CONFIG[:variation=V]``.

    Parameters
    ----------
    config : str
        Twin configuration.
    variation : float
        Unit-to-unit variation (0: the nominal twin).

    Returns
    -------
    str
    """
    return f"twin:{config}" + (f":variation={variation:g}" if variation else "")


def weighed_masses(seed, variation):
    """What a lab weighs on the unit (:func:`rths_design.workflows.twin_truth.weigh`), and the top floor ``m2``, kg.

    Parameters
    ----------
    seed : int
        The unit's seed.
    variation : float
        Its variation.

    Returns
    -------
    dict
        ``floor`` (bottom floor without the cart), ``cart``, ``base`` and ``m2``
        (the top floor with its locked cart: plate and cart weighed).
    """
    from rths_design.workflows.twin_truth import weigh
    from rths_runtime.twin.card import TwinCard

    params = TwinCard(config="full", fs=FS, seed=seed, variation=variation).params
    masses = weigh(params)
    top = weigh(dataclass_replace(params, added_mass=0.0))
    return dict(masses, m2=round(top["floor"] + top["cart"], 9))


def identify_unit(seed, out, *, variation=VARIATION, full_s=600.0, calibrate=True, force_loop=True, drive_error=None,
                  log=print):
    """The identification part of the campaign on a unit: building, Realization 1 and 2 bundles.

    Parameters
    ----------
    seed : int
        The unit's seed (twin and excitations).
    out : Path
        The unit's folder (records, ``building.json``, ``bundles/``).
    variation : float
        Unit-to-unit variation.
    full_s : float
        BLWN length on ``full``, s.
    calibrate : bool
        Identify the accelerometers' sensitivities (the building fit's
        per-floor gains, the table accelerometer against the encoder) and
        give the loop's to the bundles; without it the nominal ones are used.
    force_loop : bool
        Realization 2 with the cart force loop (``build_test_bundle(force_loop=True)``),
        its cart accelerometer's delay and sensitivity identified.
    drive_error : (float, float), optional
        A what-if: relative errors put on the identified drive model's force
        per volt ``alpha`` and damping ``beta`` before Realization 2's bundle
        is designed (the force loop's robustness to the drive model).
    log : callable
        One-line progress messages.

    Returns
    -------
    dict
        ``gains`` (each accelerometer's identified sensitivity), ``building`` (ShearBuilding), ``r1`` and ``r2`` (TestBundle), ``r2_margin``
        (s, the stability tools' prediction from the identified parts), ``modes``
        (identified against the unit's eigen-analysis), ``masses``, ``delays``.
    """
    from rths_design.sysid.building import ShearBuilding
    from rths_design.sysid.delays import accelerometer_gains
    from rths_design.sysid.spread import identified_uncertainty
    from rths_design.workflows.identification import fit_building, identify_twin
    from rths_design.workflows.realization1 import realization1_bundle
    from rths_design.workflows.realization2 import realization2_design
    from rths_runtime.bundle import load_test_bundle

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    masses = weighed_masses(seed, variation)
    info_path = out / "unit.json"
    if info_path.is_file():
        info = json.loads(info_path.read_text())
        return dict(info, building=ShearBuilding.from_json(out / "building.json"),
                    r1=load_test_bundle(out / "bundles" / "r1_test.json", fs=FS),
                    r2=load_test_bundle(out / "bundles" / "r2_test.json", fs=FS))
    log(f"unit {seed}: BLWN {full_s:g} s on full")
    ident = identify_twin("full", ["floor1_acc", "floor2_acc"], 2, (0.5, 6.0), full_s, out, seed=seed,
                          log=log, variation=variation)
    fit, params = fit_building(ident.frf, log=log, known_mass=masses["m2"], truth=_true_stories(seed, variation),
                               sensor_gains=calibrate)
    building = fit.model_
    building.to_json(out / "building.json")
    gains = accelerometer_gains(ident.record, {"floor1_acc": fit.gains_[0], "floor2_acc": fit.gains_[1]})
    if not calibrate:
        gains = {ch: 1.0 for ch in gains}
    log(f"unit {seed}: accelerometer gains " + ", ".join(f"{ch} {g:.4f}" for ch, g in gains.items()))
    log(f"unit {seed}: Realization 1 bundle")
    r1, delays, residual = realization1_bundle(building, out, seed=seed, variation=variation,
                                               bundle_options={"sensor_gain": gains["floor2_acc"]})
    log(f"unit {seed}: cart drive")
    drive, accelerometers = identify_cart(seed, variation, masses["cart"], gains["floor1_acc"], out)
    if drive_error is not None:
        d_alpha, d_beta = map(float, drive_error)
        beta = (drive["back_emf"] + drive["viscous"]) * (1 + d_beta)
        drive = dict(drive, force_per_volt=drive["force_per_volt"] * (1 + d_alpha), viscous=beta - drive["back_emf"],
                     damping=beta, error={"alpha": d_alpha, "beta": d_beta})
        log(f"unit {seed}: drive model off by alpha {100 * d_alpha:+g} %, beta {100 * d_beta:+g} % (what-if)")
    log(f"unit {seed}: cart accelerometer gain {accelerometers['gain']:.4f}, delay "
        f"{1e3 * accelerometers['delay']:.3f} ms; floor-1 accelerometer delay {1e3 * accelerometers['floor_delay']:.3f} ms")
    log(f"unit {seed}: Realization 2 bundle")
    design = realization2_design(building, out, seed=seed, cart_drive=drive, accelerometers=accelerometers,
                                 bundle_options={"rig_floor_mass": masses["floor"], "cart_mass": masses["cart"],
                                                 "sensor_gain": gains["floor1_acc"], "force_loop": bool(force_loop),
                                                 "uncertainty": identified_uncertainty(
                                                     building_fit=fit, frf=ident.frf, calibration_record=ident.record,
                                                     drive=drive.get("uncertainty"), noise_record=ident.record,
                                                     names={"building": str(out / "building.json"),
                                                            "cart": str(out / "cart_drive.rec"),
                                                            "noise": "the BLWN record of full"})})
    margin = design.loop.margin()
    info = {"seed": seed, "variation": variation, "masses": masses, "modes": ident.modes,
            "building_parameters": params, "delays": {k: float(v) for k, v in delays.items()},
            "r1_trim": float(residual), "r2_margin": float(margin.tau), "cart_drive": drive,
            "accelerometers": accelerometers, "gains": gains, "calibrated": bool(calibrate),
            "force_loop": bool(force_loop), "drive_error": drive_error}
    info_path.write_text(json.dumps(info, indent=1, default=float))
    return dict(info, building=building, r1=r1, r2=design.bundle)


def identify_cart(seed, variation, mass, floor_gain, out, duration=30.0):
    """The cart drive and the floor-1 and cart accelerometers of unit ``seed``, from one cart-drive record.

    The cart-drive excitation is played on ``bottom`` (``rths excite
    cart-drive``, ``rths run --excitation``: the record ``out/cart_drive.rec``
    has every channel); :func:`~rths_design.sysid.cart.cart_accelerometer_fit`
    gives the cart accelerometer's sensitivity and delay and the floor-1
    accelerometer's own delay (not the table's), and the drive is fitted as
    ``rths cart --mass`` fits it with that floor delay.

    Parameters
    ----------
    seed : int
        The unit's seed.
    variation : float
        Its variation.
    mass : float
        The weighed cart, kg.
    floor_gain : float
        The floor-1 accelerometer's identified sensitivity (its reading is divided by it).
    out : Path
        The unit's folder.
    duration : float
        Length of the excitation, s.

    Returns
    -------
    drive : dict
        The :class:`~rths_design.sysid.cart.CartDriveModel` fields, ``damping``, the fit's ``r2`` and its
        reported spreads (``uncertainty``, :func:`~rths_design.sysid.spread.drive_spread`).
    accelerometers : dict
        :func:`~rths_design.sysid.cart.cart_accelerometer_fit`'s result with the ``record``.
    """
    from rths_design.io import load_record
    from rths_design.sysid.cart import cart_accelerometer_fit, cart_drive_test_signal, identify_drive
    from rths_runtime import rig as R
    from rths_runtime.loops import open_rig, run_playback

    path = Path(out) / "cart_drive.rec"
    if not path.is_file():
        cmd = cart_drive_test_signal(duration=duration, seed=seed).displacement
        rig = open_rig(unit_spec("bottom", variation), fs=FS, seed=seed, recorder=str(path))
        try:
            run_playback(rig, [0.0] * cmd.size, cart_cmd=list(map(float, cmd)), cart=1)
        finally:
            rig.card.close()
    rec = load_record(path)
    acc = cart_accelerometer_fit(rec["cart1_acc"], rec["cart1_pos"], rec["floor1_acc"], FS, floor_gain=floor_gain)
    model, report = identify_drive(rec["ao1"] * R.CART_AMP_GAIN, rec["cart1_pos"], FS,
                                   np.asarray(rec["floor1_acc"]) / floor_gain, mass=mass, sensor_delay=acc["floor_delay"])
    return (dict({k: float(v) for k, v in report.items() if isinstance(v, (int, float))},
                 uncertainty=model.uncertainty),
            dict(acc, record=str(path)))


def _true_stories(seed, variation):
    """The unit's true two-story building (diagnostics only: the fit's parameter errors)."""
    from rths_design.sysid.building import ShearBuilding
    from rths_runtime.twin.card import TwinCard

    p = TwinCard(config="full", fs=FS, seed=seed, variation=variation).params
    m1, m2 = p.full_floor_masses()
    return ShearBuilding((m1, m2), (p.k1, p.k2), (p.c1, p.c2))


def matrix_motion(index, duration=30.0, realization=1):
    """The matrix's ground motion ``index``: a seeded Kanai-Tajimi motion (always available).

    Parameters
    ----------
    index : int
        Motion number (its seed).
    duration : float
        Length, s.
    realization : int
        The test it is prepared for: filtered to its
        :data:`~rths_design.workflows.common.MOTION_BAND` (what ``rths motion
        --band`` does in the campaign).

    Returns
    -------
    label : str
    xg : numpy.ndarray
        Table displacement at scale 1, m.
    """
    from rths_design.io import kanai_tajimi, motion_to_table_command

    motion = kanai_tajimi(duration=duration, seed=int(index))
    band = MOTION_BAND[realization]
    return (f"Kanai-Tajimi seed {index}",
            motion_to_table_command(motion, fs=FS, band=band, pad=MOTION_PAD).displacement)


def _what_if_folder(seed, unit_folder, drive_error, **options):
    """The folder of a what-if on unit ``seed``: beside its own, with its identification records (not rerun)."""
    import shutil

    identify_unit(seed, unit_folder, **options)
    folder = unit_folder.with_name(f"{unit_folder.name}_alpha{drive_error[0]:+g}_beta{drive_error[1]:+g}")
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("blwn_full.rec", "r1_delays.rec", "r1_trial.rec", "cart_drive.rec"):
        if not (folder / name).exists():
            shutil.copy(unit_folder / name, folder / name)
    return folder


def _true_errors(reference, record, bundle, lag):
    from rths_design.evaluation import shifted

    lag_num = record.metadata.get("test", {}).get("num_time_lag", 0.0)
    t = record.t - record.t[0]
    numerical = {1: ("floor1_acc", "num_a1"), 2: ("floor2_acc", "num_a2")}[bundle.realization]
    physical = {1: "floor2_acc", 2: "floor1_acc"}[bundle.realization]
    floors = {numerical[0]: np.interp(t + lag_num, t, record[numerical[1]]), physical: record["true_" + physical]}
    return floor_errors(reference, {ch: shifted(y, lag, FS) for ch, y in floors.items()}, prefix="true_")


def _largest_scale(bundle, xg):
    """98 % of the largest scale the pre-run check (:func:`rths_runtime.loops.preflight.preflight`) accepts."""
    from rths_runtime.loops.preflight import preflight

    return 0.98 * float(preflight(bundle, list(map(float, xg))).max_scale)


def run_cell(seed, motion, out, *, variation=VARIATION, full_s=600.0, calibrate=True, r2_scale=None,
             force_loop=True, drive_error=None, realizations=("r1", "r2"), log=print):
    """One cell: unit ``seed`` (identified once, cached), ground motion ``motion``, both realizations.

    Each realization plays the motion filtered to its own band
    (:data:`~rths_design.workflows.common.MOTION_BAND`: 0.5 Hz for the
    cart) at its own scale, 98 % of the largest its pre-run check accepts
    (Realization 2's cart stroke allows about a sixth of Realization 1's),
    each against the unit's full test of that motion.

    Parameters
    ----------
    seed : int
        The unit's seed.
    motion : int
        The ground motion (:func:`matrix_motion`).
    out : Path
        The matrix folder (``unit<seed>/`` under it).
    variation : float
        Unit-to-unit variation.
    full_s : float
        BLWN length on ``full``, s.
    calibrate : bool
        Identify and apply the accelerometers' sensitivities (:func:`identify_unit`).
    r2_scale : float, optional
        Realization 2's scale of the motion (default: 98 % of the largest one its pre-run check accepts).
    force_loop : bool
        Realization 2 with the cart force loop (:func:`identify_unit`).
    drive_error : (float, float), optional
        Relative errors on the identified drive's ``alpha`` and ``beta``
        (:func:`identify_unit`); the unit is then identified in
        ``unit<seed>_alpha<A>_beta<B>/`` from the unit's own records.
    realizations : sequence of str
        Which to run: ``"r1"``, ``"r2"``.
    log : callable
        One-line progress messages.

    Returns
    -------
    dict
        ``scale`` (Realization 1's), per realization ``r1``/``r2``: ``scale``, ``floors`` (the accelerometers),
        ``true`` (the twin's truth, diagnostics), ``lag_s``; ``unit`` (modes,
        margin, masses).
    """
    from rths_design.errors import RthsError
    from rths_design.evaluation import lab_errors
    from rths_runtime.errors import TestError
    from rths_design.lab import play
    from rths_design.workflows.common import run_rths

    out = Path(out) / f"unit{seed}"
    if drive_error is not None:
        out = _what_if_folder(seed, out, drive_error, variation=variation, full_s=full_s, log=log)
    unit = identify_unit(seed, out, variation=variation, full_s=full_s, calibrate=calibrate, force_loop=force_loop,
                         drive_error=drive_error, log=log)
    label, xg = matrix_motion(motion)
    xgs = {"r1": xg, "r2": matrix_motion(motion, realization=2)[1]}
    scale = _largest_scale(unit["r1"], xg)
    scales = {"r1": scale}
    if "r2" in realizations:
        scales["r2"] = _largest_scale(unit["r2"], xgs["r2"]) if r2_scale is None else float(r2_scale)
    name = f"quake{motion}"
    cell = {"unit": seed, "motion": label, "scale": float(scale),
            "unit_info": {k: unit.get(k) for k in ("masses", "modes", "delays", "r1_trim", "r2_margin", "gains",
                                                   "accelerometers")}}
    for key, config in (("r1", "top"), ("r2", "bottom")):
        if key not in realizations:
            continue
        bundle = unit[key]
        xs = xgs[key] * scales[key]
        band = MOTION_BAND[int(key[1])]
        full_name = f"{name}_full.rec" if key == "r1" else f"{name}_full_r2_{band[0]:g}Hz_{scales[key]:.6g}.rec"
        ref, _ = play(unit_spec("full", variation), xs, FS, out / full_name, seed=seed, truth=True)
        try:
            rec, summary = run_rths(unit_spec(config, variation), bundle, xs, out / f"{name}_{key}.rec", seed=seed)
        except TestError as exc:  # the pre-run check refused the motion: nothing ran
            cell[key] = {"scale": float(scales[key]), "tripped": False, "refused": True, "reason": str(exc)}
            log(f"unit {seed} {label} {key}: refused: {exc}")
            continue
        except RthsError as exc:
            cell[key] = {"scale": float(scales[key]), "tripped": True, "reason": str(exc)}
            log(f"unit {seed} {label} {key}: {exc}")
            continue
        floors, lag = lab_errors(ref, rec, gains=unit["gains"])
        raw, _ = lab_errors(ref, rec, gains=unit["gains"], align=False)
        cell[key] = {"scale": float(scales[key]), "floors": floors, "unaligned": raw, "lag_s": lag,
                     "true": _true_errors(ref, rec, bundle, lag), "tripped": bool(summary.get("tripped"))}
        log(f"unit {seed} {label} {key}: NRMSE " + ", ".join(
            f"{ch} {100 * r['nrmse']:.2f} %" for ch, r in floors.items()) + f" (lag {1e3 * lag:+.2f} ms; unaligned "
            + ", ".join(f"{100 * r['nrmse']:.2f} %" for r in raw.values()) + "; true "
            + ", ".join(f"{100 * r['nrmse']:.2f} %" for r in cell[key]["true"].values()) + ")")
    return cell


#: BLWN of :func:`blwn_modes`: length (s) and RMS ground acceleration at scale 1 (m/s^2) per realization (each
#: then scaled to 98 % of what its pre-run check accepts).
MODES_BLWN = {"duration": 240.0, "rms_acc": {"r1": 0.2, "r2": 0.05}}


def blwn_modes(seed, out, *, variation=VARIATION, full_s=600.0, log=print):
    """The hybrid tests' modes against the unit's full test, from one BLWN each (a lab's FRF check).

    The same table command (:func:`rths_design.sysid.excitation.blwn`,
    :data:`MODES_BLWN`, at 98 % of the largest scale the test's pre-run check
    accepts) is played on the unit's full structure and as the hybrid test;
    both are identified from the command's ground acceleration to the floors
    (:func:`rths_design.workflows.common.compare_modes`: the physical floor's
    accelerometer, the numerical floor moved to the accelerometers' lag).

    Parameters
    ----------
    seed : int
        The unit's seed.
    out : Path
        The matrix folder (``unit<seed>/`` under it).
    variation : float
        Unit-to-unit variation.
    full_s : float
        BLWN length of the identification on ``full`` (:func:`identify_unit`), s.
    log : callable
        One-line progress messages.

    Returns
    -------
    dict
        Per realization ``r1``/``r2``: ``scale`` and ``modes`` (per mode the
        hybrid's and the full test's frequency, Hz, ``freq_error`` relative,
        and damping ratios).
    """
    from rths_design.lab import play
    from rths_design.sysid.excitation import blwn
    from rths_design.workflows.common import aligned_numerical, compare_modes, ground_acceleration, run_rths

    folder = Path(out) / f"unit{seed}"
    unit = identify_unit(seed, folder, variation=variation, full_s=full_s, log=log)
    result = {}
    for key, config, numerical, physical in (("r1", "top", "floor1", "floor2"), ("r2", "bottom", "floor2", "floor1")):
        bundle = unit[key]
        xg = blwn(MODES_BLWN["duration"], fs=FS, seed=seed + 3, rms_acc=MODES_BLWN["rms_acc"][key])
        scale = _largest_scale(bundle, xg)
        xs = xg * scale
        full, _ = play(unit_spec("full", variation), xs, FS, folder / f"blwn_{key}_full_{scale:.6g}.rec", seed=seed)
        hyb, _ = run_rths(unit_spec(config, variation), bundle, xs, folder / f"blwn_{key}.rec", seed=seed)
        floors = {physical: hyb[f"{physical}_acc"], numerical: aligned_numerical(hyb, bundle, f"num_a{numerical[-1]}")}
        _, _, modes = compare_modes(ground_acceleration(xs),
                                    {"floor1": full["floor1_acc"], "floor2": full["floor2_acc"]},
                                    {"floor1": floors["floor1"], "floor2": floors["floor2"]})
        result[key] = {"scale": float(scale), "modes": [{k: float(m[k]) for k in ("freq_hz", "full_freq_hz", "freq_error",
                                                                                   "damping", "full_damping")}
                                                        for m in modes]}
        log(f"unit {seed} BLWN {key} (scale {scale:.3g}): modes " + ", ".join(
            f"{m['freq_hz']:.4f} Hz ({100 * m['freq_error']:+.3f} %)" for m in modes))
    return result
