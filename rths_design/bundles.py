"""Whole-test bundles from design objects: numerical substructure, compensators, delays, cart model.

:func:`build_test_bundle` turns an identified shear building
(:class:`rths_design.sysid.building.ShearBuilding`), a split, compensators
(filter bundles from ``rths compensate``) and the identified delays into the
runtime's whole-test bundle (schema in ``docs/rths-loops.md``).  Conventions:

* The numerical substructure is discretized exactly at the loop rate for
  inputs held over each sample (zero-order hold, ``expm`` of the augmented
  matrix) unless another method is asked for; the method is stated in the
  bundle.
* Every output row the runtime evaluates is ``C z[k+1] + D u[k]`` on the
  updated state; a row with horizon ``h`` predicts the output ``h`` seconds
  after the state's time with the last input held:
  ``C expm(A h)`` and ``C int_0^h expm(A s) ds B + D``.
* Delays (s): ``sensor`` is the lag of a measured acceleration behind the
  truth, ``actuator`` the lag from a command's sample index to its effect
  (table position, or the cart force: one sample of card latency plus half a
  sample of hold, ``1.5 / fs``).  The command rows predict over
  ``actuator - T/2 + sensor``; the recorded numerical signals are evaluated
  at the model's own time (horizon ``-T/2``), which is ``t_k - sensor``: an
  output with feed-through of the measured input (floor 1's acceleration in
  Realization 1 contains ``-V_s / m1``) has no causal value at ``t_k``.  The
  record states this lag (``test.num_time_lag``).

Every physical number of a bundle is identified from a named record or given
by the user (the floor plate and cart masses of Realization 2 are weighed and
required); ``provenance.sources`` names the source of each
(:data:`SOURCE_KINDS`; "nominal" only for documented rig constants, said so
in its ``note``).  Nothing of the twin is read here.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rths_design.compensation.mass_path import (DEFAULT_DRIFT_HZ, DEFAULT_WASHOUT_HZ, MASS_BAND, MASS_HF_START,
                                                MASS_LOOP_GAIN, MASS_SENSOR_SPREAD, MAX_NEUTRAL_GAIN, drift_filter,
                                                mass_path_compensator, mass_path_lead, path_hf_gain, sensor_model)
from rths_design.compensation.force_loop import FORCE_LOOP_HZ, force_loop_entry
from rths_design.compensation.statespace import discretize_model, prediction_row
from rths_design.errors import InputError
from rths_runtime import rig as _rig
from rths_runtime.errors import BundleError
from rths_runtime.bundle import CONFIG_OF, ROLES, test_bundle_document

__all__ = ["build_test_bundle", "filter_entry", "UNIT_SOS", "SOURCE_KINDS", "CART_MASS_TOLERANCE",
           "physical_keys"]

#: Kinds of source a bundle's ``provenance.sources`` entry may name.
SOURCE_KINDS = ("identified", "given", "nominal", "derived")
#: Largest relative disagreement between a given cart mass and the mass the cart drive was fitted with.
CART_MASS_TOLERANCE = 0.01

#: The identity filter (one pass-through section): ``K = 1``.
UNIT_SOS = [[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]]


def filter_entry(sos, channel, unit, provenance=None):
    """A compensator entry of a test bundle: the sections and the channel they filter.

    Parameters
    ----------
    sos : list of list of float
        Sections in ``scipy.signal.sosfilt`` convention.
    channel : str
        The channel filtered, in and out (e.g. ``"floor1_acc"`` for the mass path).
    unit : str
        Its SI unit (``"m"`` for positions, ``"m/s^2"`` for accelerations).
    provenance : dict, optional
        How the filter was designed.

    Returns
    -------
    dict
        ``{"input", "output", "sos"[, "provenance"]}`` as the bundle's
        ``compensators`` hold them.

    Examples
    --------
    >>> filter_entry(UNIT_SOS, "floor1_acc", "m/s^2")["input"]
    {'name': 'floor1_acc', 'unit': 'm/s^2'}
    """
    entry = {"input": {"name": channel, "unit": unit}, "output": {"name": channel, "unit": unit}, "sos": sos}
    if provenance is not None:
        entry["provenance"] = provenance
    return entry


def build_test_bundle(realization, building, split, fs=_rig.DEFAULT_RATE, *, delays=None, compensators=None,
                      method="zoh", rig_floor_mass=None, cart_mass=None, cart=None, washout_hz=DEFAULT_WASHOUT_HZ,
                      drift_hz=DEFAULT_DRIFT_HZ, mass_lead_gain=1.3, mass_loop_gain=MASS_LOOP_GAIN,
                      mass_sensor_spread=MASS_SENSOR_SPREAD, sensor_zeta=0.7, cart_velocity="command", limits=None,
                      detector=None, provenance=None, sources=None, sensor_gain=None, uncertainty=None,
                      force_loop=False, force_loop_hz=FORCE_LOOP_HZ, cart_sensor_delay=None, cart_sensor_gain=None):
    """Whole-test bundle document for Realization 1 or 2 from design objects.

    Parameters
    ----------
    realization : int
        1 (numerical bottom, twin/rig ``top``) or 2 (physical bottom, ``bottom``).
    building : ShearBuilding
        The reference structure (identified), story 1 at the bottom.
    split : int
        Floors in the bottom part.  Realization 1: the physical part is the
        one story above (``n - split == 1``); Realization 2: the physical part
        is story 1 (``split == 1``).
    fs : float
        Loop rate, Hz.
    delays : dict, optional
        ``sensor`` and ``actuator`` (s); default sensor 0, actuator 0 (R1) or
        ``1.5 / fs`` (R2, the card's latency plus the hold).
    compensators : dict, optional
        Role -> filter-bundle path or filter entry; R2's ``mass`` may be
        ``"auto"``: the convex-optimal mass-path compensator
        (:func:`~rths_design.compensation.mass_path.mass_path_compensator`)
        for the accelerometer (``sensor_model`` of ``sensor``, damping
        ``sensor_zeta``) and the ``actuator`` delay, at loop gain
        ``mass_loop_gain``; or ``"lead"``: a first-order lead
        (:func:`~rths_design.compensation.mass_path.mass_path_lead`) over
        ``sensor + actuator`` with gain ``mass_lead_gain``.
    method : str
        Discretization of the numerical substructure ("zoh" exact, default).
    rig_floor_mass : float
        R2 (required): the physical floor's plate mass ``p`` on the rig
        without the cart, kg, weighed.
    cart_mass : float, optional
        R2: ``m_AMD``, kg, weighed; default the mass ``cart`` was fitted with
        (required without ``cart``).  With both, they must agree to
        :data:`CART_MASS_TOLERANCE` (the drive's force per volt and damping
        were identified for the fit's mass); the given one is used.
    cart : CartDriveModel, optional
        R2: identified cart drive (default the datasheet's,
        :meth:`CartDriveModel.nominal`, recorded as "nominal").
    washout_hz, drift_hz : float
        R2: washout corner of the doubly integrated position and natural
        frequency of the weak cart position loop, Hz (defaults
        :data:`~rths_design.compensation.mass_path.DEFAULT_WASHOUT_HZ`, 0.1 Hz, which needs the 2 s start-up
        bias average :func:`rths_runtime.loops.open_test_rig` uses
        for Realization 2, and ``DEFAULT_DRIFT_HZ``).
    mass_lead_gain : float
        High-frequency gain of the ``mass=lead`` compensator.
    mass_loop_gain : float
        High-frequency loop gain ``(m_AMD + dm) / p |K_m H_s|`` of the
        ``mass=auto`` design (below ``MAX_NEUTRAL_GAIN``).
    mass_sensor_spread : float
        ``mass=auto``: the loop-gain bound also holds for an accelerometer
        this fraction faster than its model (``mass_path_compensator``).
    sensor_gain : float, optional
        The loop accelerometer's sensitivity relative to its nominal one
        (floor 2 in Realization 1, floor 1 in 2), identified
        (:func:`rths_design.sysid.delays.accelerometer_gains`); the runtime
        divides its reading by it before the loop uses it.  Default 1.
    sensor_zeta : float
        R2: damping of the floor accelerometer model
        (:func:`~rths_design.compensation.mass_path.sensor_model`)
        used by ``mass=auto`` and by the high-frequency loop-gain check.
    cart_velocity : {"encoder", "command"}
        R2: velocity used for the back-EMF and friction compensation.
    limits, detector, provenance : dict, optional
        Copied into the bundle.
    sources : dict, optional
        Where the physical numbers came from, ``{key: {"source": kind, ...}}``
        with ``kind`` in :data:`SOURCE_KINDS` and keys of
        :func:`physical_keys` (e.g. ``{"m_amd": {"source": "given", "option":
        "--cart-mass"}}``); a number passed without one is recorded as given
        through its argument.  Written to ``provenance.sources``.
    uncertainty : dict, optional
        What the identification reports of its spread, for the runtime's
        pre-run check (:func:`rths_runtime.loops.preflight.preflight`):
        ``accel_noise`` (the loop accelerometer's noise at rest, m/s^2 rms per
        sample, :func:`rths_design.sysid.noise.accel_noise_from_record`) and
        relative spreads (keys of ``UNCERTAINTY_DEFAULTS``), with ``sources``.
    force_loop : bool
        R2: close the cart force loop: ``m_AMD`` times the cart's measured
        absolute acceleration tracks the commanded force
        (:mod:`rths_design.compensation.force_loop`, bundle ``cart.force_loop``);
        False (default, for now: docs/rths-loops.md, "Cart force loop")
        keeps the feed-forward alone.
    force_loop_hz : float
        R2: that loop's crossover, Hz.
    cart_sensor_delay : float, optional
        R2: the cart accelerometer's delay, s; default the floor
        accelerometer's (``delays.sensor``: the same sensor type).  Identify
        it with :func:`rths_design.sysid.cart.cart_accelerometer_fit`.
    cart_sensor_gain : float, optional
        R2, force loop: the cart accelerometer's sensitivity relative to its
        nominal one (:func:`rths_design.sysid.cart.cart_accelerometer_fit`);
        default 1.  The loop tracks ``m_AMD`` times that reading, so a
        sensitivity 1.7 % high applies a force 1.7 % low (the twin's unit
        2 without sensor noise: 27 % NRMSE against 9 %): the loop's reference sections are scaled
        by it and its controller by its inverse, which is the reading divided
        by the sensitivity (the runtime is unchanged).

    Returns
    -------
    dict
        The sealed document (write it with
        :func:`rths_runtime.bundle.write_test_bundle`).
    """
    if realization not in (1, 2):
        raise InputError(f"realization must be 1 or 2, got {realization!r}")
    m, k, c = _stories(building)
    n = m.size
    if int(split) != split or not 1 <= split < n:
        raise InputError(f"split must be an integer in 1..{n - 1} for {n} stories, got {split!r}")
    if realization == 1 and n - split != 1:
        raise InputError(f"split: Realization 1 tests one physical story (the rig's top unit), so split must be "
                         f"{n - 1} for {n} stories, got {split}")
    if realization == 2 and split != 1:
        raise InputError(f"split: Realization 2 tests the physical bottom story, so split must be 1, got {split}")
    dt = 1.0 / fs
    d = {"sensor": 0.0, "actuator": 0.0 if realization == 1 else 1.5 * dt}
    given = dict(delays or {})
    delay_keys = {"actuator" if k == "table" and realization == 1 else k for k in given}
    acc_ff = float(given.pop("table_acc_ff", 0.0)) if realization == 1 else 0.0
    given.pop("table_acc_ff", None)
    table = given.pop("table", None)  # delays_from_record's name for the table lag
    if table is not None and realization == 1:
        given.setdefault("actuator", table)
    for key, value in given.items():
        if key not in d:
            raise InputError(f"delays: unknown delay {key!r} (known: sensor, actuator, table, table_acc_ff)")
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise InputError(f"delays.{key} must be a number of s >= 0, got {value!r}")
        d[key] = float(value)
    if not math.isfinite(acc_ff):
        raise InputError(f"delays.table_acc_ff must be finite, got {acc_ff!r}")
    comps = dict(compensators or {})
    auto_mass = comps.get("mass") if comps.get("mass") in ("auto", "lead") else None
    if auto_mass:
        del comps["mass"]
    entries = _load_compensators(comps, realization, fs)
    # A sensor compensator is taken to remove the sensor delay it was designed for.
    tau_s = 0.0 if ("floor2_acc" in entries if realization == 1 else "floor1_acc" in entries) else d["sensor"]
    tau_a = 0.0 if (realization == 1 and "table" in entries) else d["actuator"]
    h_cmd = tau_a - 0.5 * dt + tau_s
    h_rec = -0.5 * dt  # the model's own time, t_k - tau_s: an output with feed-through has no causal value later
    prov = {"tool": "rths bundle", "building": {"masses": m.tolist(), "stiffness": k.tolist(),
                                                 "damping": c.tolist()}, "split": int(split)}
    prov.update(provenance or {})
    if realization == 2 and "sensor" not in delay_keys:
        raise InputError("delays.sensor: Realization 2 needs the floor-1 accelerometer's delay (identify it: "
                         "rths bundle --delays-from RECORD, or give it: --delay sensor=SECONDS)")
    srcs = _default_sources(realization, delay_keys, cart is not None, cart_mass is not None, fs)
    s_gain = 1.0 if sensor_gain is None else float(sensor_gain)
    if not (math.isfinite(s_gain) and 0.5 < s_gain < 2.0):
        raise InputError(f"sensor_gain: the loop accelerometer's sensitivity relative to its nominal must be a "
                         f"number in (0.5, 2), got {sensor_gain!r}")
    srcs["sensor_gain"] = ({"source": "given", "argument": "sensor_gain"} if sensor_gain is not None else
                           {"source": "nominal", "note": "the accelerometer's nominal sensitivity (gain 1)"})
    srcs.update(_check_sources(sources, realization))
    prov["sources"] = srcs
    if realization == 1:
        numerical = _numerical_r1(building, split, fs, method, h_cmd, h_rec)
        params = {"m1": float(m[split - 1]), "m2": float(m[split]), "table_acc_ff": acc_ff, "sensor_gain": s_gain}
        return test_bundle_document(fs, 1, CONFIG_OF[1], numerical=numerical, parameters=params, delays=d,
                                    compensators=entries, limits=limits, detector=detector,
                                    channels={"measured": "floor2_acc", "command": "table_cmd"},
                                    provenance=prov, uncertainty=uncertainty)
    from rths_design.sysid.cart import CartDriveModel

    if rig_floor_mass is None:
        raise InputError("rig_floor_mass: Realization 2 needs the floor plate's mass on the rig without the cart, "
                         "weighed (rths bundle --floor-mass KG)")
    if cart_mass is None and cart is None:
        raise InputError("cart_mass: Realization 2 needs the cart's moving mass m_AMD, weighed (rths bundle "
                         "--cart-mass KG) or the one its drive fit was given (--cart CART.json)")
    p = _mass("rig_floor_mass", rig_floor_mass)
    m_amd = _mass("cart_mass", cart.mass if cart_mass is None else cart_mass)
    if cart is not None and abs(m_amd - float(cart.mass)) > CART_MASS_TOLERANCE * float(cart.mass):
        raise InputError(f"cart_mass: {m_amd:.4g} kg disagrees with the {float(cart.mass):.4g} kg the cart drive "
                         f"was fitted with by more than {100 * CART_MASS_TOLERANCE:g} %: refit the drive with the "
                         f"weighed mass (rths cart RECORD --mass KG)")
    drive = cart if cart is not None else CartDriveModel.nominal(n_weights=2)
    dm = float(m[0] - (p + m_amd))
    if dm < 0:
        raise InputError(f"building: floor 1 of the reference ({m[0]:.4g} kg) is lighter than the rig's floor plus "
                         f"cart ({p + m_amd:.4g} kg); the mass correction dm would be negative")
    sensor = sensor_model(d["sensor"], sensor_zeta)
    if auto_mass == "lead":
        sos = mass_path_lead(d["sensor"] + d["actuator"], fs, mass_lead_gain)
        entries["mass"] = filter_entry(sos, "floor1_acc", "m/s^2", provenance={
            "design": "first-order lead (1 + s T1)/(1 + s T2), Tustin", "delay": d["sensor"] + d["actuator"],
            "hf_gain": mass_lead_gain})
    elif auto_mass == "auto":
        if not 0 < mass_loop_gain < MAX_NEUTRAL_GAIN:
            raise InputError(f"mass_loop_gain must be in (0, {MAX_NEUTRAL_GAIN}), got {mass_loop_gain!r}")
        sos, info = mass_path_compensator(d["sensor"], d["actuator"], fs, mass_loop_gain * p / (m_amd + dm),
                                          sensor_zeta=sensor_zeta, sensor_spread=mass_sensor_spread)
        entries["mass"] = filter_entry(sos, "floor1_acc", "m/s^2", provenance={
            "design": "convex-optimal (mass_path_compensator): worst-case |K_m H_s exp(-s tau_a) - 1| over the band",
            "band_hz": list(MASS_BAND), "sensor_delay": d["sensor"], "sensor_zeta": sensor_zeta,
            "actuator_delay": d["actuator"], "loop_gain": mass_loop_gain, "sensor_spread": mass_sensor_spread,
            "worst_error": info["residuals"]["worst_error"], "noise_gain_db": info["hf_gain_db"]})
    if "mass" not in entries:
        raise InputError("Realization 2 needs a compensator for role 'mass' (the mass-correction path): give "
                         "--compensator mass=COMP.json, mass=auto or mass=lead")
    gain = path_hf_gain(entries["mass"]["sos"], fs, MASS_HF_START, sensor) * (m_amd + dm) / p / s_gain
    if gain >= MAX_NEUTRAL_GAIN:
        raise InputError(f"compensator 'mass': high-frequency loop gain (m_AMD + dm)/p |K_m H_s| = {gain:.3g} must "
                         f"stay below {MAX_NEUTRAL_GAIN} (neutral loop: every delay destabilizes it otherwise)")
    numerical = _numerical_r2(building, split, fs, method, h_cmd, h_rec)
    alpha = float(drive.force_per_volt)
    w = 2 * math.pi * drift_hz
    # with the force loop the drive's own damping of the cart's velocity error is tracked away: the PD damps alone
    kd = (2 * 0.7 * w * m_amd / alpha if force_loop
          else max(0.0, (2 * 0.7 * w * m_amd - float(drive.damping)) / alpha))
    cart_doc = {"force_per_volt": alpha, "damping": float(drive.damping), "coulomb": float(drive.coulomb),
                "v_smooth": 1e-3, "washout_hz": float(washout_hz), "cart_kp": m_amd * w * w / alpha,
                "cart_kd": kd, "drift": drift_filter(washout_hz, fs), "model": {"mass": m_amd},
                "velocity": cart_velocity}
    if force_loop:  # the applied force m_AMD cart1_acc tracks the commanded one (compensation/force_loop.py)
        c_delay = d["sensor"] if cart_sensor_delay is None else float(cart_sensor_delay)
        c_gain = 1.0 if cart_sensor_gain is None else float(cart_sensor_gain)
        if not (math.isfinite(c_gain) and 0.5 < c_gain < 2.0):
            raise InputError(f"cart_sensor_gain: the cart accelerometer's sensitivity relative to its nominal must "
                             f"be a number in (0.5, 2), got {cart_sensor_gain!r}")
        cart_doc["force_loop"] = force_loop_entry(
            drive, m_amd, c_delay, fs, crossover_hz=force_loop_hz, sensor_zeta=sensor_zeta,
            source={"source": "given", "argument": "cart_sensor_delay"} if cart_sensor_delay is not None else
            {"source": "delays.sensor", "note": "the floor accelerometer's delay (the cart carries the same type)"})
        loop = cart_doc["force_loop"]
        # the reading divided by the sensitivity: the reference (what the reading should be) times g, C over g
        loop["reference"][0][:3] = [c_gain * b for b in loop["reference"][0][:3]]
        loop["controller"][0][:3] = [b / c_gain for b in loop["controller"][0][:3]]
        loop["sensor_gain"] = c_gain
        srcs.setdefault("cart.force_loop.sensor_delay", {"source": "given", "argument": "cart_sensor_delay"}
                        if cart_sensor_delay is not None else
                        {"source": "derived", "from": "delays.sensor (the floor accelerometer's: the same type)"})
        srcs.setdefault("cart.force_loop.sensor_gain", {"source": "given", "argument": "cart_sensor_gain"}
                        if cart_sensor_gain is not None else
                        {"source": "nominal", "note": "the cart accelerometer's nominal sensitivity (gain 1)"})
    params = {"m2": float(m[1]), "m_amd": m_amd, "dm": dm, "p": p, "m1_reference": float(m[0]),
              "table_acc_ff": acc_ff, "sensor_gain": s_gain}
    prov["neutral_gain"] = gain
    return test_bundle_document(fs, 2, CONFIG_OF[2], numerical=numerical, parameters=params, delays=d,
                                compensators=entries, cart=cart_doc, limits=limits, detector=detector,
                                channels={"measured": "floor1_acc", "command": "cart1"},
                                required_roles=["mass"], provenance=prov, uncertainty=uncertainty)


def physical_keys(realization):
    """Names of a bundle's physical numbers, as ``provenance.sources`` keys them.

    Parameters
    ----------
    realization : int
        1 or 2.

    Returns
    -------
    tuple of str
        ``parameters`` keys (``m2``, ...), ``stories`` (the numerical
        substructure and reference), ``delays.NAME`` and, for Realization 2,
        ``cart.NAME`` (the drive's ``force_per_volt``, ``damping``, ``coulomb``).

    Examples
    --------
    >>> physical_keys(1)
    ('stories', 'm1', 'm2', 'table_acc_ff', 'sensor_gain', 'delays.sensor', 'delays.actuator')
    """
    if realization == 1:
        return ("stories", "m1", "m2", "table_acc_ff", "sensor_gain", "delays.sensor", "delays.actuator")
    return ("stories", "m2", "m1_reference", "p", "m_amd", "dm", "table_acc_ff", "sensor_gain", "delays.sensor",
            "delays.actuator",
            "cart.force_per_volt", "cart.damping", "cart.coulomb")


def _mass(name, value):
    try:
        kg = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a mass in kg, got {value!r}") from None
    if not (math.isfinite(kg) and kg > 0):
        raise InputError(f"{name}: must be a finite mass > 0 kg, got {value!r}")
    return kg


def _default_sources(realization, delay_keys, have_cart, have_cart_mass, fs):
    """``provenance.sources`` of the numbers as the arguments gave them (the CLI names files and options)."""
    building = {"source": "given", "argument": "building"}
    out = {"stories": dict(building)}
    for key in ("m1", "m2") if realization == 1 else ("m2", "m1_reference"):
        out[key] = dict(building)
    for key in ("sensor", "actuator"):
        if key in delay_keys:
            out[f"delays.{key}"] = {"source": "given", "argument": "delays"}
        elif key == "actuator" and realization == 2:
            out[f"delays.{key}"] = {"source": "nominal", "note": f"the card's one-sample latency plus half a sample "
                                                               f"of hold, 1.5 / fs = {1.5 / fs:.6g} s"}
        else:
            out[f"delays.{key}"] = {"source": "nominal", "note": "not identified: 0 s assumed"}
    if realization == 1:
        out["table_acc_ff"] = ({"source": "given", "argument": "delays"} if "table_acc_ff" in delay_keys
                               else {"source": "nominal", "note": "no table acceleration feed-forward (0)"})
        return out
    out["table_acc_ff"] = {"source": "nominal", "note": "Realization 2 has no table acceleration feed-forward (0)"}
    out["p"] = {"source": "given", "argument": "rig_floor_mass"}
    out["m_amd"] = ({"source": "given", "argument": "cart_mass"} if have_cart_mass else
                    {"source": "given", "argument": "cart", "note": "the moving mass the cart drive fit was given"})
    out["dm"] = {"source": "derived", "from": "m1_reference - p - m_amd"}
    drive = ({"source": "given", "argument": "cart"} if have_cart else
             {"source": "nominal", "note": "Quanser AMD-2 datasheet (CartDriveModel.nominal): motor, gearbox and "
                                           "pinion constants, viscous damping; no Coulomb friction"})
    for key in ("force_per_volt", "damping", "coulomb"):
        out[f"cart.{key}"] = dict(drive)
    return out


#: Realization 2 keys of ``provenance.sources`` present only with the force loop (its cart accelerometer).
FORCE_LOOP_KEYS = ("cart.force_loop.sensor_delay", "cart.force_loop.sensor_gain")


def _check_sources(sources, realization):
    known = physical_keys(realization) + (FORCE_LOOP_KEYS if realization == 2 else ())
    out = {}
    for key, entry in (sources or {}).items():
        if key not in known:
            raise InputError(f"sources: unknown key {key!r} for Realization {realization} (known: {', '.join(known)})")
        if not isinstance(entry, dict) or entry.get("source") not in SOURCE_KINDS:
            raise InputError(f"sources.{key}: expected {{'source': one of {', '.join(SOURCE_KINDS)}, ...}}, "
                             f"got {entry!r}")
        if entry["source"] == "nominal" and not entry.get("note"):
            raise InputError(f"sources.{key}: a nominal value needs a 'note' saying which documented constant it is")
        out[key] = dict(entry)
    return out


def _stories(building):
    try:
        m = np.asarray(building.masses, float).ravel()
        k = np.asarray(building.stiffness, float).ravel()
        c = np.asarray(building.damping, float).ravel()
    except AttributeError as exc:
        raise InputError(f"building: expected a ShearBuilding (masses, stiffness, damping), "
                         f"got {type(building).__name__}") from exc
    return m, k, c


def _rows(A, B, C, D, horizon):
    cp, dp = prediction_row(A, B, C, D, horizon)
    return {"C": [float(v) for v in cp], "D": [float(v) for v in dp], "horizon": float(horizon)}


def _numerical_r1(building, split, fs, method, h_cmd, h_rec):
    m, k, c = _stories(building)
    bottom, _ = building.substructure(split)
    A, B = np.asarray(bottom.A), np.asarray(bottom.B)
    Cc, Dc = np.asarray(bottom.C), np.asarray(bottom.D)
    Ad, Bd = discretize_model(A, B, fs, method)
    s = split
    e_v = np.zeros(2 * s)
    e_v[2 * s - 1] = 1.0
    dt = 1.0 / fs
    outputs = {
        "x_cmd": _rows(A, B, Cc[0], Dc[0], h_cmd),
        "floor1_acc": _rows(A, B, Cc[1], Dc[1], h_rec),
        "xdd_cmd": _rows(A, B, Cc[1], Dc[1] - np.array([1.0, 0.0]), h_cmd),
        "x": _rows(A, B, Cc[0], Dc[0], h_rec),
        "v": _rows(A, B, e_v, np.zeros(2), h_rec),
    }
    doc = _numerical_doc(Ad, Bd, ["xg_acc", "Vs"], [str(x) for x in bottom.state_labels], outputs, m, k, c,
                         split, fs, method, dt)
    doc["reference"] = _reference_doc(building, split, fs, method)
    return doc


def _numerical_r2(building, split, fs, method, h_cmd, h_rec):
    m, k, c = _stories(building)
    _, top = building.substructure(split)
    A, B = np.asarray(top.A), np.asarray(top.B)
    Cc, Dc = np.asarray(top.C), np.asarray(top.D)
    Ad, Bd = discretize_model(A, B, fs, method)
    nt = A.shape[0] // 2
    e_u = np.zeros(2 * nt)
    e_u[0] = 1.0
    e_w = np.zeros(2 * nt)
    e_w[nt] = 1.0
    outputs = {
        "Vs_cmd": _rows(A, B, Cc[-1], Dc[-1], h_cmd),
        "Vs": _rows(A, B, Cc[-1], Dc[-1], h_rec),
        "floor2_acc": _rows(A, B, Cc[0], Dc[0], h_rec),
        "u": _rows(A, B, e_u, [0.0], h_rec),
        "w": _rows(A, B, e_w, [0.0], h_rec),
    }
    doc = _numerical_doc(Ad, Bd, ["floor1_acc"], [str(x) for x in top.state_labels], outputs, m, k, c, split,
                         fs, method, 1.0 / fs)
    doc["reference"] = _reference_doc(building, split, fs, method)
    return doc


def _reference_doc(building, split, fs, method):
    """The whole reference building, discretized, with the rows the runtime's pre-run checks use."""
    m, _, _ = _stories(building)
    n = m.size
    full = building.state_space()
    A, B, C = np.asarray(full.A), np.asarray(full.B), np.asarray(full.C)
    Ad, Bd = discretize_model(A, B, fs, method)
    s = int(split)

    def unit(i):
        e = np.zeros(2 * n)
        e[i] = 1.0
        return e

    rows = {"x": unit(s - 1), "v": unit(n + s - 1), "u": unit(s) - unit(s - 1), "w": unit(n + s) - unit(n + s - 1),
            "a1": C[s - 1], "Vs": m[s:] @ C[s:]}
    return {"A": Ad.tolist(), "B": Bd.tolist(), "inputs": ["xg_acc"],
            "outputs": {k: {"C": [float(v) for v in r], "D": [0.0], "horizon": 0.0} for k, r in rows.items()}}


def _numerical_doc(Ad, Bd, inputs, states, outputs, m, k, c, split, fs, method, dt):
    return {
        "model": "shear_building",
        "split": int(split),
        "stories": {"masses": m.tolist(), "stiffness": k.tolist(), "damping": c.tolist()},
        "discretization": {"method": method, "fs": float(fs),
                           "note": "exact for inputs held over each sample" if method == "zoh" else "bilinear"},
        "inputs": inputs,
        "states": states,
        "A": Ad.tolist(),
        "B": Bd.tolist(),
        "outputs": outputs,
    }


def _load_compensators(compensators, realization, fs):
    """Role -> filter entry from ``{role: path or filter-bundle document or sos list}``."""
    from rths_runtime.bundle import load_bundle

    out = {}
    for role, spec in (compensators or {}).items():
        if role not in ROLES[realization]:
            raise InputError(f"compensator role {role!r} is not used by Realization {realization} "
                             f"(roles: {', '.join(ROLES[realization])})")
        if isinstance(spec, (str, Path)):
            try:
                fb = load_bundle(spec, fs=fs)
            except BundleError as exc:
                raise InputError(str(exc)) from None
            if role in fb.filters:
                name = role
            elif len(fb.filters) == 1:
                name = next(iter(fb.filters))
            else:
                raise InputError(f"{spec}: has filters {', '.join(sorted(fb.filters))} and none is named {role!r}; "
                                 f"the compensator role {role!r} is missing")
            entry = fb.document["filters"][name]
            out[role] = {"sos": entry["sos"], "input": entry["input"], "output": entry["output"],
                         "provenance": dict(entry.get("provenance", {}), file=str(spec), filter=name)}
        elif isinstance(spec, dict):
            out[role] = spec
        else:
            raise InputError(f"compensator {role!r}: expected a filter-bundle path or a filter entry")
        _check_role(role, out[role], spec)
    return out


#: The signal each compensator role filters: its channel names and SI unit.  A filter is accepted for a
#: role only when it records that signal as its input and output (a filter bundle records both).
ROLE_SIGNALS = {"table": (("table_cmd", "table_pos"), "m"), "floor1_acc": (("floor1_acc",), "m/s^2"),
                "floor2_acc": (("floor2_acc",), "m/s^2"), "mass": (("floor1_acc",), "m/s^2")}


def _check_role(role, entry, spec):
    """Refuse a filter whose recorded signal (name, unit) is not the one its role filters."""
    names, unit = ROLE_SIGNALS[role]
    source = str(spec) if isinstance(spec, (str, Path)) else f"compensator {role!r}"
    for side in ("input", "output"):
        sig = entry.get(side)
        if not isinstance(sig, dict) or sig.get("name") not in names or sig.get("unit") != unit:
            found = (f"{sig.get('name')!r} in {sig.get('unit')!r}" if isinstance(sig, dict) else repr(sig))
            raise InputError(f"{source}: {side}: expected {' or '.join(names)} in {unit} (role {role!r}), "
                             f"found {found}")
