"""What each identification step reports of its own error: the spreads the runtime's pre-run check uses.

The preflight (:func:`rths_runtime.loops.preflight.preflight`) predicts a
test's peaks with the relative spreads of the identified parts
(``uncertainty`` in the bundle, keys of
:data:`rths_runtime.loops.preflight.UNCERTAINTY_DEFAULTS`).  Each step here
states a bound with a stated statistical meaning, and a floor under it,
because a fit's statistics do not contain a structural model error:

* the cart drive (:func:`drive_spread`): the drive is fitted again on
  ``DRIVE_SEGMENTS`` contiguous segments of its record; the spread of the
  segment estimates over the square root of their number is the standard
  error of the whole-record estimate, correlated residuals included (the
  residual covariance of the least squares is not: the smoothing correlates
  neighbouring residuals).  The bound is the Student-t quantile of
  ``CONFIDENCE`` standard deviations (two-sided 99.73 %) with
  ``segments - 1`` degrees of freedom times that error, relative to the
  estimate, and never below :data:`DRIVE_FLOORS`;
* the building (:func:`building_spread`): ``response`` is the largest, over
  the floors, rms relative complex error between the fitted model's
  transfer function (with its sensor gains) and the measured FRF over the
  fit band (the FRF estimate's own noise included, so it is not smaller
  than the model's error), never below :data:`RESPONSE_FLOOR`;
  ``sensor_gain`` is ``CONFIDENCE`` standard errors of the loop
  accelerometer's sensitivity: the floor's gain relative to the table's
  (weighted least squares of the measured FRF on the model's, the reduced
  chi-square of the fit as the residual variance) and the table
  accelerometer's calibration on the encoder (the coherence-weighted
  magnitude's standard error over the calibration band's independent bins),
  in quadrature, never below :data:`SENSOR_GAIN_FLOOR`;
* the accelerometer's noise is measured, not bounded
  (:func:`rths_design.sysid.noise.accel_noise_from_record`).

The floors are argued in ``docs/rths-loops.md`` (the preflight paragraph):
on the twin's units 1-5 (variation 0.1) the drive fit's errors against the
unit's truth are at most 0.3 % (force per volt), 0.35 % (damping) and 1.2 %
(Coulomb), the loop accelerometer's 0.02 %; each floor is about three times
the largest of those, and the drive's also covers the test's departure from
the identification conditions (heating, the cart's position on its track),
which no fit on one record sees.
"""

from __future__ import annotations

import math

import numpy as np

from rths_design.errors import InputError

__all__ = ["DRIVE_SEGMENTS", "DRIVE_FLOORS", "RESPONSE_FLOOR", "SENSOR_GAIN_FLOOR", "CONFIDENCE",
           "drive_spread", "building_spread", "bundle_uncertainty", "identified_uncertainty", "t_quantile"]

#: Standard deviations of every stated bound (the preflight's ``CONFIDENCE``: two-sided 99.73 % for a Gaussian).
CONFIDENCE = 3.0
#: Contiguous segments the cart-drive record is split into for the segment spread.
DRIVE_SEGMENTS = 6
#: Smallest relative spreads of the drive parameters (force per volt, damping, Coulomb friction).
DRIVE_FLOORS = {"drive_alpha": 0.01, "drive_beta": 0.01, "drive_coulomb": 0.05}
#: Smallest relative response spread (the hybrid test's peaks against the identified reference's).
RESPONSE_FLOOR = 0.03
#: Smallest relative spread of the loop accelerometer's sensitivity.
SENSOR_GAIN_FLOOR = 0.005
_DRIVE_KEYS = (("drive_alpha", "force_per_volt"), ("drive_beta", "damping"), ("drive_coulomb", "coulomb"))


def t_quantile(confidence, dof):
    """Student-t quantile with the two-sided coverage of ``confidence`` Gaussian standard deviations.

    Parameters
    ----------
    confidence : float
        Standard deviations (3: 99.73 %).
    dof : int
        Degrees of freedom (>= 1).

    Returns
    -------
    float
    """
    from scipy.stats import t

    return float(t.ppf(1.0 - 0.5 * math.erfc(confidence / math.sqrt(2.0)), dof))


def drive_spread(volts, position, fs, floor_acc=None, *, mass, latency, sensor_delay, segments=DRIVE_SEGMENTS,
                 confidence=CONFIDENCE):
    """Relative spreads of the cart drive's force per volt, damping and Coulomb friction, from its record.

    Parameters
    ----------
    volts, position : array_like
        Motor voltage (V) and cart position relative to its floor (m), as
        :func:`rths_design.sysid.cart.identify_drive` takes them.
    fs : float
        Sample rate, Hz.
    floor_acc : array_like, optional
        The floor's acceleration, m/s^2 (divided by its sensitivity).
    mass, latency, sensor_delay : float
        The fit's mass (kg), voltage-to-force latency (s) and floor accelerometer delay (s).
    segments : int
        Contiguous segments (>= 3) fitted apart.
    confidence : float
        Standard deviations of the bound.

    Returns
    -------
    dict
        ``drive_alpha``, ``drive_beta``, ``drive_coulomb`` (relative
        spreads, each the larger of the statistical bound and its floor) and
        ``sources`` per key: the method, the statistical bound, the floor,
        the segments used and the segment estimates.
    """
    from rths_design.sysid.cart import CartDriveFit

    u = np.asarray(volts, float)
    x = np.asarray(position, float)
    af = None if floor_acc is None else np.asarray(floor_acc, float)
    if int(segments) != segments or segments < 3:
        raise InputError(f"segments must be an integer >= 3, got {segments!r}")

    def fit(sl):
        f = CartDriveFit(mass=mass, latency=latency, floor_acc_delay=sensor_delay)
        f.fit(u[sl], x[sl], fs, None if af is None else af[sl])
        return [f.model_.force_per_volt, f.model_.damping, f.model_.coulomb]

    whole = np.asarray(fit(slice(None)))
    edges = np.linspace(0, u.size, int(segments) + 1).astype(int)
    parts = []
    for a, b in zip(edges[:-1], edges[1:]):
        try:
            parts.append(fit(slice(a, b)))
        except InputError:
            continue  # a segment too short or too slow to fit: fewer segments
    if len(parts) < 3:
        raise InputError(f"drive_spread: only {len(parts)} of {segments} segments of the {u.size / fs:g} s record "
                         f"could be fitted (at least 3): record a longer cart-drive test")
    parts = np.asarray(parts)
    k = len(parts)
    se = parts.std(axis=0, ddof=1) / math.sqrt(k)
    tq = t_quantile(confidence, k - 1)
    out, sources = {}, {}
    for i, (key, name) in enumerate(_DRIVE_KEYS):
        stat = float(tq * se[i] / abs(whole[i])) if whole[i] != 0 else float("inf")
        out[key] = max(stat, DRIVE_FLOORS[key])
        sources[key] = {"source": "identified", "fit": "drive_spread", "parameter": name,
                        "method": f"{confidence:g}-sigma Student-t bound (dof {k - 1}) of the standard error over "
                                  f"{k} contiguous segment fits, relative; floor {DRIVE_FLOORS[key]:g}",
                        "statistic": stat, "floor": DRIVE_FLOORS[key], "segments": parts[:, i].tolist()}
    out["sources"] = sources
    return out


def _relative_gain_se(model, gain, h, var, freq):
    """Standard error of a gain ``g`` of ``h = g H_model`` by weighted least squares (relative to ``g``)."""
    hm = model * gain
    w2 = 1.0 / np.maximum(var, (1e-6 * np.abs(h)) ** 2)
    resid = h - hm
    dof = max(1, 2 * h.size - 1)
    s2 = max(1.0, float(np.sum(w2 * np.abs(resid) ** 2)) / dof)  # never below the FRF's own variance
    return math.sqrt(s2 / float(np.sum(w2 * np.abs(model) ** 2))) / abs(gain)


def building_spread(fit, frf, record=None, channel=None, confidence=CONFIDENCE):
    """The building fit's ``response`` spread and the loop accelerometer's ``sensor_gain`` spread.

    Parameters
    ----------
    fit : rths_design.sysid.building.ShearBuildingFit
        A done fit (``report_``, ``model_``, ``gains_``).
    frf : FRF
        The FRFs it was fitted to (outputs in floor order, with ``variance``).
    record : object, optional
        The playback record (``table_pos``, ``table_acc``) that calibrated the
        table accelerometer (:func:`rths_design.sysid.delays.accelerometer_gains`).
    channel : str, optional
        The loop accelerometer (an output of ``frf``); default every output.
    confidence : float
        Standard deviations of the sensor-gain bound.

    Returns
    -------
    dict
        ``response`` (relative), ``sensor_gain`` (channel -> relative
        spread) and ``sources``.
    """
    from rths_design.sysid.modal import merge_frfs

    frf = merge_frfs(frf)
    band = getattr(fit, "band", None)
    if band is not None:
        frf = frf.select(band=band)
    rep = fit.report_
    errors = [math.hypot(math.log(10.0) / 20.0 * db, math.radians(deg))
              for db, deg in zip(rep["rms_db"], rep["rms_deg"])]
    response = max(max(errors), RESPONSE_FLOOR)
    model = fit.model_.frequency_response(frf.freq)
    var = (np.asarray(frf.variance) if frf.variance is not None
           else (0.01 * np.abs(frf.response)) ** 2)  # without a variance: 1 % per bin, stated
    table_se, table_note = _table_gain_se(record)
    gains, gsrc = {}, {}
    for i, name in enumerate(frf.outputs):
        if channel is not None and name != channel:
            continue
        rel = _relative_gain_se(model[i], float(fit.gains_[i]), np.asarray(frf.response[i]), var[i], frf.freq)
        stat = confidence * math.hypot(rel, table_se)
        gains[name] = max(stat, SENSOR_GAIN_FLOOR)
        gsrc[name] = {"source": "identified", "fit": "building_spread",
                      "method": f"{confidence:g} standard errors: the gain relative to the table's (weighted least "
                                f"squares on the model's FRF) and {table_note}, in quadrature; floor "
                                f"{SENSOR_GAIN_FLOOR:g}", "statistic": stat, "relative_se": rel,
                      "table_se": table_se, "floor": SENSOR_GAIN_FLOOR}
    return {"response": response, "sensor_gain": gains,
            "sources": {"response": {"source": "identified", "fit": "building_spread",
                                     "method": "largest rms relative complex error of the model's FRF against the "
                                               f"measured one over the fit band; floor {RESPONSE_FLOOR:g}",
                                     "statistic": max(errors), "per_floor": errors, "floor": RESPONSE_FLOOR},
                        "sensor_gain": gsrc}}


def _table_gain_se(record, band=(1.0, 4.0), nperseg=8192):
    """Relative standard error of the table accelerometer's calibration, and how it was found."""
    if record is None:
        return 0.0, "the table accelerometer not calibrated (the gain is relative to it)"
    from rths_design.sysid.delays import _encoder_acceleration, _h1

    pos = np.asarray(record["table_pos"], float)
    h = _h1(_encoder_acceleration(pos, record.fs), np.asarray(record["table_acc"], float), record.fs, nperseg, band)
    mag = np.abs(np.asarray(h.response[0]))
    coh = np.ones(mag.size) if h.coherence is None else np.asarray(h.coherence[0])
    g0 = float(np.sum(coh * mag) / np.sum(coh))
    n = mag.size
    se = float(np.sqrt(np.sum(coh * (mag - g0) ** 2) / np.sum(coh) / max(1, n - 1))) / g0
    return se, f"the table accelerometer's calibration on the encoder ({n} bins in {band[0]:g}-{band[1]:g} Hz)"


def bundle_uncertainty(*, cart=None, building=None, channel=None, noise=None):
    """A bundle's ``uncertainty`` from the fit documents' reported spreads, with the provenance of each.

    Parameters
    ----------
    cart : dict, optional
        The cart drive fit's ``uncertainty`` (:func:`drive_spread`; a
        CART.json's ``uncertainty``), with ``fit`` naming its file.
    building : dict, optional
        :func:`building_spread`'s result (a MODEL.json's ``uncertainty``).
    channel : str, optional
        The loop accelerometer: its ``sensor_gain`` spread is taken.
    noise : (float, dict), optional
        The accelerometer's noise and its source (:func:`rths_design.sysid.noise.accel_noise_from_record`).

    Returns
    -------
    dict or None
        The spreads found and ``sources``; None when nothing was reported
        (the preflight's stated defaults apply, and it says so).
    """
    out, sources = {}, {}
    if cart:
        for key, _ in _DRIVE_KEYS:
            if isinstance(cart.get(key), (int, float)):
                out[key] = float(cart[key])
                sources[key] = dict((cart.get("sources") or {}).get(key) or {"source": "identified"})
                if cart.get("fit"):
                    sources[key]["document"] = str(cart["fit"])
    if building:
        doc = building.get("fit")
        if isinstance(building.get("response"), (int, float)):
            out["response"] = float(building["response"])
            sources["response"] = dict((building.get("sources") or {}).get("response") or {"source": "identified"})
        gains = building.get("sensor_gain") or {}
        if channel in gains:
            out["sensor_gain"] = float(gains[channel])
            sources["sensor_gain"] = dict(((building.get("sources") or {}).get("sensor_gain") or {}).get(channel)
                                          or {"source": "identified"}, channel=channel)
        for key in ("response", "sensor_gain"):
            if key in sources and doc:
                sources[key]["document"] = str(doc)
    if noise is not None:
        out["accel_noise"] = float(noise[0])
        sources["accel_noise"] = dict(noise[1])
    if not out:
        return None
    out["sources"] = sources
    return out


def identified_uncertainty(*, building_fit=None, frf=None, calibration_record=None, drive=None, noise_record=None,
                           channel="floor1_acc", names=None):
    """:func:`bundle_uncertainty` straight from the fits (the workflows' path; ``rths bundle`` reads documents).

    Parameters
    ----------
    building_fit, frf, calibration_record : optional
        The building fit, its FRFs and the record that calibrated the table
        accelerometer (:func:`building_spread`).
    drive : dict, optional
        The drive fit's spreads (:func:`drive_spread`, ``CartDriveModel.uncertainty``).
    noise_record : object, optional
        A record that reads ``channel`` (its settle: the accelerometer's noise).
    channel : str
        The loop accelerometer.
    names : dict, optional
        ``building``, ``cart``, ``noise``: the files the parts came from, recorded.

    Returns
    -------
    dict or None
    """
    from rths_design.sysid.noise import accel_noise_from_record

    names = dict(names or {})
    building = None
    if building_fit is not None and frf is not None:
        building = dict(building_spread(building_fit, frf, calibration_record, channel=channel),
                        fit=names.get("building"))
    noise = None
    if noise_record is not None and channel in noise_record.channels:
        value, source = accel_noise_from_record(noise_record, channel)
        noise = (value, dict(source, record=names.get("noise"), channel=channel))
    cart = dict(drive, fit=names.get("cart")) if drive else None
    return bundle_uncertainty(cart=cart, building=building, channel=channel, noise=noise)
