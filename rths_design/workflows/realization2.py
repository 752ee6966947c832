"""Realization 2 on twin ``bottom`` (proposed by the paper) against the full test, and its delay margin on the twin.

Step 8 of the demo.  The physical bottom story stands on the table, the
identified top story is numerical, its shear applied by cart 1 (the standard
path: ``mass=auto`` convex mass-path compensator, 0.2 Hz drift filter, 30 s
start-up bias average, the cart force loop).  :func:`realization2_design`
builds the bundle and the loop model of the same identified parts (the test
matrix's; the demo runs the campaign's ``r2.json`` and :func:`drive_loop`
models it); the test is compared with the
full twin played with the same table command (BLWN modes and peaks, the
paper's earthquakes scaled by the pre-run check), and the drive model's
predicted delay margin is checked on the twin (:func:`onset_check`): the
free vibration decays with extra floor-1 sensor delay at
:data:`ONSET_FACTORS` ``[0]`` of it, diverges at ``[1]``, and a run with
:data:`DETECTOR_DELAY` shows the instability detector stopping a diverging
test.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from rths_design.workflows.common import (FS, MOTION_BAND, MOTION_PAD, PAPER, aligned_numerical, fit_rths_scale,
                                          floor_errors, ground_acceleration, compare_modes, paper_earthquakes, plot_frfs,
                                          plot_pair, run_entry, run_rths)

__all__ = ["ONSET_FACTORS", "DETECTOR_DELAY", "GROWTH_THRESHOLD", "Realization2Design", "realization2_design", "drive_loop",
           "energy_growth", "run_delayed", "onset_check", "realization2_floors", "step_realization2"]

#: Extra floor-1 accelerometer delays of the onset check, as fractions of the predicted margin.
ONSET_FACTORS = (0.9, 1.1)
#: Extra floor-1 accelerometer delay of the detector check (s): about 2.5 times the margin.
DETECTOR_DELAY = 0.02
#: Envelope growth rate (1/s) of the free-vibration energy above which a run counts as diverging
#: (as tests/test_realization2.py judges the onset: bounded friction limit cycles stay below it).
GROWTH_THRESHOLD = 0.05


@dataclass
class Realization2Design:
    """What :func:`realization2_design` computed.

    Attributes
    ----------
    bundle : TestBundle
        The bundle, loaded (written to ``bundles/r2_test.json``).
    document : dict
        Its document.
    loop : LoopModel
        The drive model of its loop (:func:`rths_design.stability.realization2`, ``cart_mode="drive"``).
    cart_source : str
        Where the cart drive came from.
    alternatives : dict
        Label -> delay margin of the same loop with another mass path
        (uncompensated ``K_m = 1``, first-order lead).
    """

    bundle: object
    document: dict
    loop: object
    cart_source: str
    alternatives: dict


def realization2_design(building, out, *, seed=0, cart_drive=None, accelerometers=None, bundle_options=None):
    """Realization 2 bundle from the identified parts, and the drive model of its loop from the same parts.

    The sensor delay is the identified one (``delays_from_record`` on the
    Realization 1 step's playback record ``out/r1_delays.rec``, table
    accelerometer against the encoder's second difference; played again when
    that file is absent); the cart drive is ``cart_drive`` (the compensation
    step's ``CartDriveFit``), or without it the datasheet model (nominal,
    no Coulomb friction).  The masses are the weighed ones of
    ``bundle_options`` (required: ``rig_floor_mass``, and ``cart_mass``
    unless the drive fit's mass is taken).  The loop model
    (:func:`rths_design.stability.realization2`, ``cart_mode="drive"``) is
    built from the identified building's bottom story, that drive and the
    accelerometer model of the identified delay: the twin's parameters are
    not used.  Defaults otherwise (``mass=auto``, 0.2 Hz drift filter).

    Parameters
    ----------
    building : ShearBuilding
        The identified reference structure.
    out : Path
        Output folder (``r1_delays.rec``, ``bundles/r2_test.json``).
    seed : int
        Seed of the playback and the twin.
    cart_drive : dict, optional
        Identified cart drive (the :class:`~rths_design.sysid.cart.CartDriveModel` fields).
    accelerometers : dict, optional
        The floor-1 and cart accelerometers identified from a cart-drive
        record (:func:`rths_design.sysid.cart.cart_accelerometer_fit`:
        ``floor_delay``, ``delay``, ``gain``, with ``record``): the floor's
        delay then replaces the table accelerometer's as the loop's sensor
        delay, and with ``bundle_options["force_loop"]`` the cart's delay and
        sensitivity go to the force loop.
    bundle_options : dict
        More keyword arguments of :func:`rths_design.bundles.build_test_bundle`: the weighed
        ``rig_floor_mass`` (required) and ``cart_mass``, ``compensators``, ``washout_hz``...

    Returns
    -------
    Realization2Design
    """
    from rths_design.bundles import build_test_bundle
    from rths_design.io import load_record
    from rths_design.lab import play
    from rths_design.sysid.cart import CartDriveModel
    from rths_design.sysid.delays import delays_from_record
    from rths_design.sysid.excitation import blwn
    from rths_runtime.bundle import load_test_bundle, write_test_bundle

    path = out / "r1_delays.rec"
    if path.is_file():
        record = load_record(path)
    else:
        record, _ = play("twin:top", blwn(20.0, fs=FS, seed=seed + 11), FS, path, seed=seed)
    sensor = float(delays_from_record(record)["sensor"])
    sensor_source = {"source": "identified", "record": str(path), "fit": "delays_from_record (table accelerometer)"}
    acc = dict(accelerometers or {})
    if acc:  # the floor-1 accelerometer's own delay (the table's differs by up to 10 % on another unit)
        sensor = float(acc["floor_delay"])
        sensor_source = {"source": "identified", "record": str(acc.get("record")), "fit": "cart_accelerometer_fit"}
    if cart_drive is not None:
        cart = CartDriveModel(**{f.name: float(cart_drive[f.name]) for f in fields(CartDriveModel)})
        source = "identified (compensation step, CartDriveFit)"
    else:
        cart = None  # build_test_bundle takes the datasheet's (nominal, said so in the bundle)
        source = "datasheet (nominal, no Coulomb friction)"
    options = dict(bundle_options or {})
    comps = dict({"mass": "auto"}, **options.pop("compensators", {}))
    identified = {"delays.sensor": sensor_source,
                  **{k: {"source": "identified", "fit": "the identification step's shear building"}
                     for k in ("stories", "m2", "m1_reference")}}
    if cart is not None:
        identified.update({f"cart.{k}": {"source": "identified", "fit": "the compensation step's CartDriveFit"}
                           for k in ("force_per_volt", "damping", "coulomb")})
    if acc and options.get("force_loop"):
        options.setdefault("cart_sensor_delay", float(acc["delay"]))
        options.setdefault("cart_sensor_gain", float(acc["gain"]))
        identified.update({f"cart.force_loop.sensor_{k}": {"source": "identified", "record": str(acc.get("record")),
                                                            "fit": "cart_accelerometer_fit"} for k in ("delay", "gain")})
    options["sources"] = dict(identified, **options.get("sources", {}))
    doc = build_test_bundle(2, building, 1, FS, delays={"sensor": sensor}, compensators=comps, cart=cart, **options)
    (out / "bundles").mkdir(exist_ok=True)
    path = write_test_bundle(out / "bundles" / "r2_test.json", doc)
    loop, others = drive_loop(doc, building)
    return Realization2Design(load_test_bundle(path, fs=FS), doc, loop, source, others)


def drive_loop(document, building, cart=None):
    """The drive model of a Realization 2 bundle's loop, with the rig's parts as identified.

    The controller is the bundle's (compensators, numerical top story, drift
    filter, gains, force loop); the plant (:class:`~rths_design.stability.CartPlant`)
    is the rig as identified: the weighed plate and cart masses the bundle
    states (kg), the bottom story's stiffness (N/m) and dashpot (N s/m) of the
    identified building, the drive's force per volt (N/V) and velocity damping
    (N s/m) of the cart-drive fit, and the accelerometers' low-passes from
    their identified delays and sensitivities.  Its margin is the tolerable
    extra delay on the floor-1 accelerometer (s).

    Parameters
    ----------
    document : dict
        The Realization 2 test bundle's document (``TestBundle.document``).
    building : ShearBuilding
        The identified building (the campaign's ``building.json``).
    cart : CartDriveModel, optional
        The identified cart drive (the campaign's ``cart.json``); default the
        bundle's own (``cart.force_per_volt``, ``cart.damping``: the drive it was
        designed with).

    Returns
    -------
    loop : DriveLoop
        :func:`rths_design.stability.realization2` with ``cart_mode="drive"``.
    alternatives : dict
        Label -> :class:`~rths_design.stability.DelayMargin` of the same loop with the mass path
        uncompensated (``K_m = 1``) and with the first-order lead (``mass=lead``).
    """
    import inspect

    from rths_design.bundles import UNIT_SOS, build_test_bundle, filter_entry
    from rths_design.compensation.mass_path import mass_path_lead
    from rths_design.stability import CartPlant, realization2
    from rths_runtime import rig as R

    par = document["parameters"]
    alpha, beta = ((float(document["cart"]["force_per_volt"]), float(document["cart"]["damping"])) if cart is None
                   else (float(cart.force_per_volt), float(cart.damping)))
    sensor = float(document["delays"]["sensor"])
    zeta = 0.7  # the accelerometer model of build_test_bundle (sensor_model)
    plant = CartPlant(floor_mass=float(par["p"]), cart_mass=float(par["m_amd"]), k1=float(building.stiffness[0]),
                      c1=float(building.damping[0]), force_per_volt=alpha,
                      damping=beta, sensor_hz=2 * zeta / sensor / (2 * np.pi), sensor_zeta=zeta,
                      velocity_filter_hz=R.VELOCITY_FILTER_HZ, sensor_gain=float(par.get("sensor_gain", 1.0)),
                      **_cart_sensor(document["cart"].get("force_loop"), zeta))
    loop = realization2(cart_mode="drive", bundle=document, plant=plant)
    # the same bundle with another mass path only (what realization2_design compares): the cost of compensation
    fs = float(document["fs"])
    # the lead `rths bundle --compensator mass=lead` would design (its default high-frequency gain)
    gain = inspect.signature(build_test_bundle).parameters["mass_lead_gain"].default
    lead = mass_path_lead(sensor + float(document["delays"].get("actuator", 0.0)), fs, gain)
    alternatives = {}
    for label, sos in (("uncompensated (K_m = 1)", UNIT_SOS), ("first-order lead (mass=lead)", lead)):
        alt = dict(document, compensators=dict(document["compensators"],
                                               mass=filter_entry(sos, "floor1_acc", "m/s^2")))
        alternatives[label] = realization2(cart_mode="drive", bundle=alt, plant=plant).margin()
    return loop, alternatives


def _cart_sensor(loop, zeta):
    """The cart accelerometer of ``loop`` (``cart.force_loop``) with damping ``zeta`` as CartPlant fields; {} if none."""
    if not loop:
        return {}
    return {"cart_sensor_hz": 2 * zeta / float(loop["sensor_delay"]) / (2 * np.pi), "cart_sensor_zeta": zeta,
            "cart_sensor_gain": float(loop.get("sensor_gain", 1.0))}


def energy_growth(energy, start, window=1.0):
    """Least-squares slope (1/s) of the log of per-window peak energy from sample ``start`` on.

    Parameters
    ----------
    energy : array_like
        Energy per sample (the record's ``num_energy``).
    start : int
        First sample judged.
    window : float
        Window of each peak, s.

    Returns
    -------
    float
    """
    n = int(round(window * FS))
    e = np.asarray(energy, float)[int(start):]
    peaks = np.log(np.maximum([e[k:k + n].max() for k in range(0, e.size - n + 1, n)], 1e-300))
    return float(np.polyfit(window * np.arange(peaks.size), peaks, 1)[0])


def run_delayed(bundle, xg, delay, path, *, seed=0):
    """Realization 2 on twin ``bottom`` with ``delay`` s added to the floor-1 accelerometer (ai1).

    A trip is a result here, not an error.

    Parameters
    ----------
    bundle : TestBundle
        The Realization 2 bundle.
    xg : array_like
        Table displacement, m.
    delay : float
        Extra sensor delay, s.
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
    from rths_runtime.loops import open_test_rig, run_test

    rig = open_test_rig("twin:bottom", bundle, seed=seed)
    rig.card.inject("delay", "ai1", value=float(delay))
    try:
        summary = run_test(rig, bundle, list(map(float, xg)), recorder=str(path))
    finally:
        rig.card.close()
    return load_record(path), summary


def onset_check(bundle, margin, out, *, seed=0, log=print):
    """Free vibration with extra sensor delay at :data:`ONSET_FACTORS` of the margin, and the detector run.

    Parameters
    ----------
    bundle : TestBundle
        The Realization 2 bundle.
    margin : float
        The predicted delay margin, s.
    out : Path
        Folder of the records (``r2_onset_<factor>.rec``, ``r2_detector.rec``).
    seed : int
        Seed of the excitations and the twin.
    log : callable
        One-line progress messages.

    Returns
    -------
    rows : list of dict
        Per factor: the delay, the energy growth and the verdict.
    detector : dict
        The detector run: whether the instability detector stopped it before the limits.
    runs : list of dict
        Run-log entries.
    """
    from rths_design.sysid.excitation import blwn
    from rths_runtime import rig as R

    # full length in quick mode too: near the margin the decay is slow (a few 0.01 /s), shorter tails misjudge it
    forced, free = 10.0, 20.0
    xg = np.concatenate([blwn(forced, fs=FS, seed=seed + 3, rms_acc=0.03), np.zeros(int(free * FS))])
    xg = xg * min(1.0, fit_rths_scale(bundle, xg))  # as a lab would: the preflight's scale (linear: same verdict)
    # judged on the tail: the loop's own dynamics, 2 s after the table came to rest
    start = int((forced + 2.0) * FS)
    rows, runs = [], []
    for factor in ONSET_FACTORS:
        delay = factor * margin
        rec, s = run_delayed(bundle, xg, delay, out / f"r2_onset_{factor:g}.rec", seed=seed)
        energy = rec["num_energy"]
        growth = energy_growth(energy, start) if energy.size >= start + 3 * FS else None
        diverging = bool(s.get("tripped")) or (growth is not None and growth > GROWTH_THRESHOLD)
        rows.append({"factor": factor, "delay_ms": 1e3 * delay, "growth_per_s": growth,
                     "tripped": bool(s.get("tripped")), "reason": s.get("reason"), "diverging": diverging,
                     "decays": bool(not s.get("tripped") and growth is not None and growth < 0.0),
                     "peak_cart1_pos_m": s.get("peaks", {}).get("cart1_pos")})
        runs.append(run_entry(f"Realization 2 onset, extra delay {factor:g} x margin", s))
        log(f"  extra sensor delay {1e3 * delay:.2f} ms ({factor:g} x margin): energy growth "
            f"{growth if growth is None else f'{growth:+.3f} /s'}"
            f"{', stopped: ' + str(s.get('reason')) if s.get('tripped') else ''}")
    xd = np.concatenate([blwn(forced, fs=FS, seed=seed + 5, rms_acc=0.03), np.zeros(int(10.0 * FS))])
    xd = xd * min(1.0, fit_rths_scale(bundle, xd))
    _, s = run_delayed(bundle, xd, DETECTOR_DELAY, out / "r2_detector.rec", seed=seed)
    peaks = s.get("peaks", {})
    detector = {"delay_ms": 1e3 * DETECTOR_DELAY, "tripped": bool(s.get("tripped")), "reason": s.get("reason"),
                "by_detector": bool(s.get("tripped")) and str(s.get("reason", "")).startswith("instability"),
                "peak_cart1_pos_m": peaks.get("cart1_pos"), "cart_stroke_m": R.CART_STROKE,
                "peak_table_pos_m": peaks.get("table_pos"), "table_stroke_m": R.TABLE_SOFT_STROKE}
    detector["before_limits"] = bool(detector["by_detector"] and peaks.get("cart1_pos", np.inf) < R.CART_STROKE
                                     and peaks.get("table_pos", np.inf) < R.TABLE_SOFT_STROKE)
    runs.append(run_entry(f"Realization 2 detector check, extra delay {1e3 * DETECTOR_DELAY:g} ms", s))
    log(f"  extra sensor delay {1e3 * DETECTOR_DELAY:g} ms: {s.get('reason')}; cart peak "
        f"{1e3 * peaks.get('cart1_pos', float('nan')):.1f} mm (stroke {1e3 * R.CART_STROKE:g} mm)")
    return rows, detector, runs


def realization2_floors(rec, bundle):
    """Realization 2's floors: (true, measured) ``{floor1_acc, floor2_acc}``; floor 2 is the numerical story.

    Parameters
    ----------
    rec : rths_design.io.Record
        A Realization 2 record (with the twin's true signals).
    bundle : TestBundle
        Its bundle.

    Returns
    -------
    true, measured : dict
        Channel -> signal, m/s^2.
    """
    lag = rec.metadata.get("test", {}).get("num_time_lag", 0.0)
    t = rec.t - rec.t[0]
    true = {"floor1_acc": rec["true_floor1_acc"], "floor2_acc": np.interp(t + lag, t, rec["num_a2"])}
    measured = {"floor1_acc": rec["floor1_acc"], "floor2_acc": aligned_numerical(rec, bundle, "num_a2")}
    return true, measured


def step_realization2(ctx):
    """Step 8: Realization 2 on twin ``bottom`` (proposed by the paper): BLWN, earthquakes, margin and onset.

    The physical bottom story on the table, the identified top story numerical,
    its shear applied by cart 1, with the campaign step's bundle ``r2.json``
    (the standard path: ``mass=auto`` compensator, 0.2 Hz drift filter, 30 s
    start-up bias average, the cart force loop with the fitted accelerometers),
    against the full twin played with the same table command.  The predicted
    delay margin (extra delay on the floor-1 accelerometer, s) is that of the
    bundle's drive model with the campaign's identified building and cart drive
    (:func:`drive_loop`); it is
    checked on the twin at :data:`ONSET_FACTORS` of it, and a run with
    :data:`DETECTOR_DELAY` shows the instability detector stopping a diverging test.

    Parameters
    ----------
    ctx : DemoContext
        Output folder and options; the campaign's bundle, building and cart drive are under
        ``ctx.out / "campaign"``.

    Returns
    -------
    section : dict
        Its summary section: modes and peaks against the full test, NRMSE and
        peak errors per floor for each earthquake, the predicted margin and
        the onset and detector checks; only ``skipped`` (the reason) when the
        campaign made no ``r2.json``.
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    from rths_design.io import motion_to_table_command
    from rths_design.lab import play
    from rths_design.sysid.building import ShearBuilding
    from rths_design.sysid.cart import CartDriveModel
    from rths_design.sysid.excitation import blwn
    from rths_design.workflows.demo_campaign import CAMPAIGN_DIR, campaign_bundle, campaign_missing
    from rths_runtime.loops import R2_SETTLE

    skipped = campaign_missing(ctx, "r2.json", "building.json", "cart.json")
    if skipped:  # the campaign stopped before it: its own section says why
        ctx.log(f"  {skipped}")
        return {"skipped": skipped}, {}

    # the bundle the documented workflow made (the campaign step's `rths bundle --realization 2 --force-loop`:
    # weighed masses, identified drive and accelerometers), and its drive model from the campaign's identified
    # building and cart drive: the margin the onset check tests is that bundle's
    bundle, bundle_path = campaign_bundle(ctx, "r2.json")
    folder = ctx.out / CAMPAIGN_DIR
    cart_path = folder / "cart.json"
    loop, other_margins = drive_loop(bundle.document, ShearBuilding.from_json(folder / "building.json"),
                                              CartDriveModel.from_json(cart_path))
    drive_source = f"identified ({cart_path}, rths cart)"
    ctx.log(f"  {bundle_path}: weighed floor 1 plate {float(bundle.parameters['p']):.3f} kg, cart "
            f"{float(bundle.parameters['m_amd']):.3f} kg")
    margin = loop.margin()
    for label, m in other_margins.items():
        ctx.log(f"  predicted margin with the mass path {label}: {1e3 * m.tau:.2f} ms")
    ctx.log(f"  sensor delay {1e3 * bundle.delays['sensor']:.2f} ms, washout {bundle.cart['washout_hz']:g} Hz, cart "
            f"drive {drive_source}; predicted margin (extra floor-1 sensor delay) {1e3 * margin.tau:.2f} ms at "
            f"{margin.omega / (2 * np.pi):.2f} Hz")
    # BLWN: the same table motion on the full structure and on the hybrid one
    xg = blwn(40.0 if ctx.quick else 60.0, fs=FS, seed=ctx.seed + 3, rms_acc=0.05)
    xg = xg * min(1.0, fit_rths_scale(bundle, xg))  # scaled to what the preflight accepts, as a lab runs it
    full, _ = play("twin:full", xg, FS, ctx.out / "r2_blwn_full.rec", seed=ctx.seed, truth=True)
    hyb, run = run_rths("twin:bottom", bundle, xg, ctx.out / "r2_blwn.rec", seed=ctx.seed)
    true, _ = realization2_floors(hyb, bundle)
    ag = ground_acceleration(xg)
    f_full, f_hyb, modes = compare_modes(ag, {"floor1": full["true_floor1_acc"], "floor2": full["true_floor2_acc"]},
                                         {"floor1": true["floor1_acc"], "floor2": true["floor2_acc"]})
    blwn_err = floor_errors(full, true, prefix="true_")
    ctx.log("  BLWN: modes " + ", ".join(f"{m['freq_hz']:.3f} Hz ({100 * m['freq_error']:+.2f} %)" for m in modes)
            + f"; NRMSE floor 1 {100 * blwn_err['floor1_acc']['nrmse']:.1f} %, floor 2 "
              f"{100 * blwn_err['floor2_acc']['nrmse']:.1f} %")
    plot_frfs([("full test", f_full, "-"), ("Realization 2", f_hyb, "--")], ctx.out / "r2_frf.png",
               "Realization 2 (bottom story physical) against the full test", PAPER["full_modes_hz"])
    figures = {"r2_frf": "r2_frf.png"}
    runs = [run_entry("Realization 2 BLWN on twin:bottom", run)]
    quakes = []
    for k, (label, motion, source) in enumerate(paper_earthquakes(ctx.motions_dir)):
        xq = motion_to_table_command(motion, fs=FS, band=MOTION_BAND[2], pad=MOTION_PAD).displacement
        if ctx.quick:
            xq = xq[:int(20.0 * FS)] * np.minimum(1.0, np.linspace(20.0, 0.0, min(xq.size, int(20.0 * FS))))
        scale = fit_rths_scale(bundle, xq)
        xs = xq * scale
        name = f"r2_quake{k + 1}"
        ref, _ = play("twin:full", xs, FS, ctx.out / f"{name}_full.rec", seed=ctx.seed, truth=True)
        rec, r = run_rths("twin:bottom", bundle, xs, ctx.out / f"{name}.rec", seed=ctx.seed)
        true, measured = realization2_floors(rec, bundle)
        per_floor = floor_errors(ref, true, prefix="true_")
        meas = floor_errors(ref, measured)
        quakes.append({"motion": label, "source": source, "scale": float(scale), "floors": per_floor,
                       "floors_measured": meas, "overruns": r.get("overruns"), "tripped": bool(r.get("tripped")),
                       "peak_cart1_pos_m": r.get("peaks", {}).get("cart1_pos")})
        runs.append(run_entry(f"Realization 2 {label} on twin:bottom", r))
        plot_pair(ctx.out / f"{name}.png", ref, measured, f"Realization 2, {label} (scale {scale:.3g})")
        figures[name] = f"{name}.png"
        ctx.log(f"  {label} (scale {scale:.3g}): NRMSE floor 1 {100 * per_floor['floor1_acc']['nrmse']:.2f} %, "
                f"floor 2 {100 * per_floor['floor2_acc']['nrmse']:.2f} % (true accelerations); measured "
                f"{100 * meas['floor1_acc']['nrmse']:.2f} %, {100 * meas['floor2_acc']['nrmse']:.2f} %")
    onset, detector, onset_runs = onset_check(bundle, margin.tau, ctx.out, seed=ctx.seed, log=ctx.log)
    runs += onset_runs
    section = {
        "bundle": str(bundle_path), "sensor_delay_ms": 1e3 * bundle.delays["sensor"],
        "washout_hz": bundle.cart["washout_hz"], "settle_s": R2_SETTLE,
        "weighed_kg": {"floor_plate": float(bundle.parameters["p"]), "cart": float(bundle.parameters["m_amd"])},
        "modes": modes, "blwn_floors": blwn_err, "earthquakes": quakes,
        "margin": {"predicted_ms": 1e3 * margin.tau, "omega_hz": margin.omega / (2 * np.pi),
                   "neutral": bool(margin.neutral), "cart_drive": drive_source,
                   "compensator": "mass=auto (mass_path_compensator)",
                   "alternatives_ms": {k: 1e3 * m.tau for k, m in other_margins.items()},
                   "model": "realization2(cart_mode='drive', bundle=r2.json, plant=CartPlant of the campaign's "
                            "building.json and cart.json) (realization2.drive_loop)"},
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

