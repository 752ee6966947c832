"""Realization 2's onset on the matrix's twin units against the delay margin the stability tools predict (issue 12).

The onset is found as the demo's check (:func:`rths_design.workflows.realization2.onset_check`) judges it: an
extra delay injected on the floor-1 accelerometer (the twin's ``inject("delay", "ai1")``, sub-sample), 10 s of
BLWN at the pre-run check's scale, then 20 s with the table at rest; a run diverges when it trips or when the
free vibration's energy envelope grows (:func:`~rths_design.workflows.realization2.energy_growth` from 2 s
after the table stops, > 0 /s).  The onset is bisected in :data:`STEPS` steps between :data:`BRACKET` times the
prediction.  Independent truths: the twin units themselves (their onsets) and, for the linear model's own
check, the twin's true floor, cart drive and accelerometer (:func:`rths_design.workflows.twin_truth.twin_cart_plant`).

Long (about 3 minutes per test after the units' identification): ``make test-long`` (``RTHS_MATRIX=1``).
``make test`` keeps the nominal twin's cheap check (tests/test_realization2.py: decays at 0.9 times the
prediction, grows at 1.1 times).
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

UNITS = (1, 2, 3, 4, 5)
#: Fractions of the prediction that bracket the onset, and the number of bisection steps (0.7 % of it at the end).
BRACKET, STEPS = (0.7, 1.15), 6
#: Issue 12: the onset within 5 % of the prediction, and never more than 5 % below it.
TOLERANCE = 0.05

pytestmark = [pytest.mark.long,
              pytest.mark.skipif(not os.environ.get("RTHS_MATRIX"),
                                 reason="the matrix's units (5 twin units, ~8 minutes): set RTHS_MATRIX=1")]


def _unit(seed, base):
    from rths_design.workflows.matrix import identify_unit

    # the folder of tests/test_campaign_matrix.py's long tests: a unit is identified once per session
    return identify_unit(seed, base / "matrix" / f"unit{seed}", log=lambda s: None)


def _free_vibration(bundle, seed):
    """The demo's onset excitation at the pre-run check's scale, and the first judged sample."""
    from rths_design.sysid.excitation import blwn
    from rths_design.workflows.common import FS, fit_rths_scale

    xg = np.concatenate([blwn(10.0, fs=FS, seed=seed + 3, rms_acc=0.03), np.zeros(int(20.0 * FS))])
    return xg * min(1.0, fit_rths_scale(bundle, xg)), int(12.0 * FS)


def _diverges(bundle, params, seed, xg, start, delay, path):
    """One run on twin ``bottom`` of the unit ``params`` with ``delay`` s more on the floor-1 accelerometer."""
    from rths_design.io import load_record
    from rths_design.workflows.common import FS
    from rths_design.workflows.realization2 import energy_growth
    from rths_runtime import rig as R
    from rths_runtime.loops import R2_SETTLE, run_test
    from rths_runtime.twin.card import TwinCard

    card = TwinCard(config="bottom", fs=FS, seed=seed, params=params)
    card.inject("delay", "ai1", value=float(delay))
    rig = R.Rig(card, "bottom", fs=FS, settle=R2_SETTLE, gains=bundle.rig_gains(), limits=bundle.rig_limits())
    try:
        summary = run_test(rig, bundle, list(map(float, xg)), recorder=str(path))
    finally:
        card.close()
    energy = load_record(path)["num_energy"]
    return bool(summary.get("tripped")) or energy_growth(energy, start) > 0.0


def _onset(bundle, params, seed, predicted, path):
    """Bisected onset (s) between :data:`BRACKET` times ``predicted``; the bracket's ends are checked."""
    xg, start = _free_vibration(bundle, seed)
    lo, hi = (f * predicted for f in BRACKET)
    assert not _diverges(bundle, params, seed, xg, start, lo, path), f"diverges at {BRACKET[0]} x the prediction"
    assert _diverges(bundle, params, seed, xg, start, hi, path), f"no divergence at {BRACKET[1]} x the prediction"
    for _ in range(STEPS):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if _diverges(bundle, params, seed, xg, start, mid, path) else (mid, hi)
    return 0.5 * (lo + hi)


def _unit_params(seed):
    from rths_design.workflows.matrix import VARIATION
    from rths_runtime.twin.card import TwinCard

    return TwinCard(config="bottom", fs=1000.0, seed=seed, variation=VARIATION).params


def test_onset_on_every_unit_within_5_percent_of_the_predicted_margin(tmp_path_factory, tmp_path):
    base = tmp_path_factory.getbasetemp()
    errors = {}
    for seed in UNITS:
        unit = _unit(seed, base)
        predicted = float(unit["r2_margin"])  # the stability tools, from the identified parts
        onset = _onset(unit["r2"], _unit_params(seed), seed, predicted, tmp_path / "onset.rec")
        errors[seed] = onset / predicted - 1.0
        print(f"unit {seed}: predicted {1e3 * predicted:.3f} ms, onset {1e3 * onset:.3f} ms, "
              f"{100 * errors[seed]:+.1f} %")
    assert all(abs(e) <= TOLERANCE for e in errors.values()), errors


def test_linear_model_predicts_the_onset_without_friction_on_every_unit(tmp_path_factory, tmp_path):
    # The drive model is linear and leaves the cart's Coulomb friction out: with the friction removed from the
    # twin unit and from the bundle's feed-forward, its margin on the unit's true floor, drive and accelerometer
    # must give the twin's onset (measured: -0.8 % to +3.4 % on units 1-5).
    from rths_design.stability import realization2
    from rths_design.workflows.twin_truth import twin_cart_plant
    from rths_runtime.bundle import loads_test_bundle
    from rths_runtime.bundle.seal import seal

    base = tmp_path_factory.getbasetemp()
    errors = {}
    for seed in UNITS:
        unit = _unit(seed, base)
        params = dataclasses.replace(_unit_params(seed), cart_coulomb=0.0)
        doc = json.loads(json.dumps(unit["r2"].document))
        doc["cart"]["coulomb"] = 0.0
        bundle = loads_test_bundle(json.dumps(seal(doc)))
        predicted = realization2(cart_mode="drive", bundle=doc, plant=twin_cart_plant(params)).margin().tau
        onset = _onset(bundle, params, seed, predicted, tmp_path / "onset.rec")
        errors[seed] = onset / predicted - 1.0
        print(f"unit {seed}, no friction: predicted on the true plant {1e3 * predicted:.3f} ms, onset "
              f"{1e3 * onset:.3f} ms, {100 * errors[seed]:+.1f} %")
    assert all(abs(e) <= TOLERANCE for e in errors.values()), errors
