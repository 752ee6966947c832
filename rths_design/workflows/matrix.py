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

from rths_design.workflows.common import FS, floor_errors

__all__ = ["VARIATION", "unit_spec", "weighed_masses", "identify_unit", "matrix_motion", "run_cell"]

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


def identify_unit(seed, out, *, variation=VARIATION, full_s=600.0, calibrate=True, log=print):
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
    drive = identify_cart(seed, variation, masses["cart"], delays["sensor"], gains["floor1_acc"])
    log(f"unit {seed}: Realization 2 bundle")
    design = realization2_design(building, out, seed=seed, cart_drive=drive,
                                 bundle_options={"rig_floor_mass": masses["floor"], "cart_mass": masses["cart"],
                                                 "sensor_gain": gains["floor1_acc"]})
    margin = design.loop.margin()
    info = {"seed": seed, "variation": variation, "masses": masses, "modes": ident.modes,
            "building_parameters": params, "delays": {k: float(v) for k, v in delays.items()},
            "r1_trim": float(residual), "r2_margin": float(margin.tau), "cart_drive": drive,
            "gains": gains, "calibrated": bool(calibrate)}
    info_path.write_text(json.dumps(info, indent=1, default=float))
    return dict(info, building=building, r1=r1, r2=design.bundle)


def identify_cart(seed, variation, mass, sensor_delay, floor_gain, duration=30.0):
    """The cart drive of unit ``seed`` as ``rths cart --mass`` fits it: cart-drive excitation on ``bottom``.

    Parameters
    ----------
    seed : int
        The unit's seed.
    variation : float
        Its variation.
    mass : float
        The weighed cart, kg.
    sensor_delay : float
        The identified accelerometer delay, s.
    floor_gain : float
        The floor-1 accelerometer's identified sensitivity (its reading is divided by it).
    duration : float
        Length of the excitation, s.

    Returns
    -------
    dict
        The :class:`~rths_design.sysid.cart.CartDriveModel` fields, ``damping`` and the fit's ``r2``.
    """
    from rths_design.compensation.twin_check import record_run
    from rths_design.sysid.cart import cart_drive_test_signal, identify_drive

    cmd = cart_drive_test_signal(duration=duration, seed=seed).displacement
    run = record_run("bottom", np.zeros(cmd.size), cmd, seed=seed, variation=variation)
    _, report = identify_drive(run["cart_volts"], run["cart1_pos"], FS, np.asarray(run["floor1_acc"]) / floor_gain,
                               mass=mass, sensor_delay=sensor_delay)
    return {k: float(v) for k, v in report.items() if isinstance(v, (int, float))}


def _true_stories(seed, variation):
    """The unit's true two-story building (diagnostics only: the fit's parameter errors)."""
    from rths_design.sysid.building import ShearBuilding
    from rths_runtime.twin.card import TwinCard

    p = TwinCard(config="full", fs=FS, seed=seed, variation=variation).params
    m1, m2 = p.full_floor_masses()
    return ShearBuilding((m1, m2), (p.k1, p.k2), (p.c1, p.c2))


def matrix_motion(index, duration=30.0):
    """The matrix's ground motion ``index``: a seeded Kanai-Tajimi motion (always available).

    Parameters
    ----------
    index : int
        Motion number (its seed).
    duration : float
        Length, s.

    Returns
    -------
    label : str
    xg : numpy.ndarray
        Table displacement at scale 1, m.
    """
    from rths_design.io import kanai_tajimi, motion_to_table_command

    motion = kanai_tajimi(duration=duration, seed=int(index))
    return f"Kanai-Tajimi seed {index}", motion_to_table_command(motion, fs=FS, band=(0.25, 20.0), pad=2.0).displacement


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


def run_cell(seed, motion, out, *, variation=VARIATION, full_s=600.0, calibrate=True, r2_scale=None, log=print):
    """One cell: unit ``seed`` (identified once, cached), ground motion ``motion``, both realizations.

    One scale for both realizations (98 % of the largest Realization 1's
    pre-run check accepts, or ``r2_scale``), so one full test is the
    reference of both.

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
        The scale of the motion (default: 98 % of the largest one Realization 1's pre-run check accepts).
    log : callable
        One-line progress messages.

    Returns
    -------
    dict
        ``scale``, per realization ``r1``/``r2``: ``floors`` (the accelerometers),
        ``true`` (the twin's truth, diagnostics), ``lag_s``; ``unit`` (modes,
        margin, masses).
    """
    from rths_design.errors import RthsError
    from rths_design.evaluation import lab_errors
    from rths_runtime.errors import TestError
    from rths_design.lab import play
    from rths_design.workflows.common import run_rths

    out = Path(out) / f"unit{seed}"
    unit = identify_unit(seed, out, variation=variation, full_s=full_s, calibrate=calibrate, log=log)
    label, xg = matrix_motion(motion)
    scale = _largest_scale(unit["r1"], xg) if r2_scale is None else float(r2_scale)
    xs = xg * scale
    name = f"quake{motion}"
    ref, _ = play(unit_spec("full", variation), xs, FS, out / f"{name}_full.rec", seed=seed, truth=True)
    cell = {"unit": seed, "motion": label, "scale": float(scale),
            "unit_info": {k: unit[k] for k in ("masses", "modes", "delays", "r1_trim", "r2_margin", "gains")}}
    for key, config in (("r1", "top"), ("r2", "bottom")):
        bundle = unit[key]
        try:
            rec, summary = run_rths(unit_spec(config, variation), bundle, xs, out / f"{name}_{key}.rec", seed=seed)
        except TestError as exc:  # the pre-run check refused the motion: nothing ran
            cell[key] = {"tripped": False, "refused": True, "reason": str(exc)}
            log(f"unit {seed} {label} {key}: refused: {exc}")
            continue
        except RthsError as exc:
            cell[key] = {"tripped": True, "reason": str(exc)}
            log(f"unit {seed} {label} {key}: {exc}")
            continue
        floors, lag = lab_errors(ref, rec, gains=unit["gains"])
        raw, _ = lab_errors(ref, rec, gains=unit["gains"], align=False)
        cell[key] = {"floors": floors, "unaligned": raw, "lag_s": lag,
                     "true": _true_errors(ref, rec, bundle, lag), "tripped": bool(summary.get("tripped"))}
        log(f"unit {seed} {label} {key}: NRMSE " + ", ".join(
            f"{ch} {100 * r['nrmse']:.2f} %" for ch, r in floors.items()) + f" (lag {1e3 * lag:+.2f} ms; unaligned "
            + ", ".join(f"{100 * r['nrmse']:.2f} %" for r in raw.values()) + "; true "
            + ", ".join(f"{100 * r['nrmse']:.2f} %" for r in cell[key]["true"].values()) + ")")
    return cell
