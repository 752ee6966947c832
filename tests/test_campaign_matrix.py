"""The campaign on other units of the twin (issue 12): the test matrix, and the calibration it rests on.

Independent truths: a shear building's analytical FRF (the sensor-gain fit),
the twin's own parameters (the accelerometer sensitivities, read only to
judge the identified ones), and each unit's own full-structure test (the
reference of the hybrid tests, compared on the accelerometers as a lab sees
them).  The cell of the default run is one unit x one motion, both
realizations; the whole matrix (5 units x 3 motions), the hybrid BLWN modes
of every unit and Realization 2 with the drive model off by 5 % are marked
long (``RTHS_MATRIX=1 make test-long``).
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from rths_design.sysid.building import ShearBuilding, ShearBuildingFit
from rths_design.sysid.frf import FRF

#: Accuracy targets of issue 12 (NRMSE, both floors, accelerometers, 20 Hz zero-phase).
R1_TARGET, R2_TARGET = 0.05, 0.10
UNITS, MOTIONS = (1, 2, 3, 4, 5), (0, 1, 2)
#: Issue 12: the hybrid tests' BLWN modes within 0.3 % of the full test's.
MODE_TOLERANCE = 0.003
#: The drive model's errors Realization 2 must stand (relative errors of alpha, beta) and the units it is judged on.
DRIVE_ERRORS, DRIVE_UNITS = ((0.0, 0.05), (0.0, -0.05), (0.05, 0.0), (-0.05, 0.0)), (1, 2, 3)
#: The whole matrix takes about 25 minutes: opt in with RTHS_MATRIX=1 (``make test`` runs one cell).
matrix = pytest.mark.skipif(not os.environ.get("RTHS_MATRIX"),
                            reason="the whole test matrix (5 units x 3 motions, ~25 min): set RTHS_MATRIX=1")


def _building_frf(model, gains, f, noise=0.0, seed=0):
    h = model.frequency_response(f) * np.asarray(gains)[:, None]
    rng = np.random.default_rng(seed)
    h = h * (1 + noise * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)))
    var = np.full(h.shape, (noise * np.abs(h)) ** 2 + 1e-12)
    return FRF(freq=f, response=h, coherence=np.ones(h.shape), variance=var, input="table_acc",
               outputs=["floor1_acc", "floor2_acc"], estimator="LPM", method="lpm", n_averages=1.0)


def test_building_fit_finds_the_floor_accelerometer_gains():
    """Floor sensors 1.6 % low and 2 % high: the free-gain fit recovers them and an unbiased building."""
    truth = ShearBuilding((3.15, 2.45), (462.0, 620.0), (1.47, 0.73))
    gains = (0.984, 1.020)
    frf = _building_frf(truth, gains, np.linspace(0.3, 10.0, 3000), noise=2e-3)
    fit = ShearBuildingFit(n_stories=2, known_mass=(2, 2.45), band=(0.5, 6.0), sensor_gains=True).fit(frf)
    np.testing.assert_allclose(fit.gains_, gains, rtol=5e-4)
    np.testing.assert_allclose(fit.model_.masses, truth.masses, rtol=1e-3)
    np.testing.assert_allclose(fit.model_.stiffness, truth.stiffness, rtol=1e-3)
    # without the free gains the model must fit H(0) = 1 and cannot match the data's 2 % offsets
    plain = ShearBuildingFit(n_stories=2, known_mass=(2, 2.45), band=(0.5, 6.0)).fit(frf)
    np.testing.assert_array_equal(plain.gains_, [1.0, 1.0])
    assert min(plain.report_["rms_db"]) > 5 * max(fit.report_["rms_db"])


def test_building_fit_gains_are_one_for_exact_sensors():
    truth = ShearBuilding((3.15, 2.45), (462.0, 620.0), (1.47, 0.73))
    frf = _building_frf(truth, (1.0, 1.0), np.linspace(0.3, 10.0, 3000))
    fit = ShearBuildingFit(n_stories=2, known_mass=(2, 2.45), band=(0.5, 6.0), sensor_gains=True).fit(frf)
    np.testing.assert_allclose(fit.gains_, 1.0, atol=1e-6)


def test_sensor_gain_divides_the_realization1_reading():
    """A bundle's sensor_gain g: reading g a gives the same loop as reading a with g = 1."""
    from rths_design.bundles import build_test_bundle
    from rths_runtime.bundle import loads_test_bundle
    from rths_runtime.loops.realization1 import Realization1Step

    building = ShearBuilding((3.15, 2.45), (462.0, 620.0), (1.47, 0.73))
    steps = {g: Realization1Step(loads_test_bundle(json.dumps(build_test_bundle(1, building, 1, 1000.0,
                                                                                sensor_gain=g))))
             for g in (None, 1.02)}
    rng = np.random.default_rng(0)
    for a2, ag in rng.standard_normal((200, 2)):
        ref_nominal = steps[None].step(a2, ag, 0.0)
        ref_gain = steps[1.02].step(1.02 * a2, ag, 0.0)
        assert ref_gain == pytest.approx(ref_nominal, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("gain", [0.0, -1.0, 3.0, float("nan")])
def test_bundle_refuses_a_sensor_gain_out_of_range(gain):
    from rths_design.bundles import build_test_bundle
    from rths_design.errors import InputError

    building = ShearBuilding((3.15, 2.45), (462.0, 620.0), (1.47, 0.73))
    with pytest.raises(InputError, match="sensor_gain"):
        build_test_bundle(1, building, 1, 1000.0, sensor_gain=gain)


@pytest.fixture(scope="module")
def matrix_dir(tmp_path_factory):
    """One folder for the module: a unit is identified once (``unit.json`` caches it)."""
    return tmp_path_factory.mktemp("matrix")


def test_accelerometer_gains_find_the_units_sensitivities(matrix_dir):
    """The identified sensitivities of a varied unit against the twin's own (its truth)."""
    from rths_design.workflows.matrix import VARIATION, identify_unit
    from rths_runtime.twin.card import TwinCard

    unit = identify_unit(1, matrix_dir / "unit1", log=lambda s: None)
    true = TwinCard(config="full", seed=1, variation=VARIATION).params.accel_gain
    for ch, g in zip(("table_acc", "floor1_acc", "floor2_acc"), true):
        assert unit["gains"][ch] == pytest.approx(g, rel=5e-4), ch


def test_cart_drive_record_finds_the_units_cart_and_floor_accelerometers(matrix_dir):
    """The cart accelerometer's sensitivity and delay and floor 1's own delay, against the twin's (its truth).

    The table accelerometer's delay, which Realization 2 used for floor 1 before, is 0.38 ms off on this unit
    (0.62 ms on unit 2): the fit must do better than that by an order of magnitude.
    """
    from rths_design.workflows.matrix import VARIATION, identify_unit
    from rths_runtime.twin.card import TwinCard

    unit = identify_unit(1, matrix_dir / "unit1", log=lambda s: None)
    p = TwinCard(config="bottom", seed=1, variation=VARIATION).params
    acc = unit["accelerometers"]
    assert acc["gain"] == pytest.approx(p.cart_accel_gain[0], rel=1e-3)
    assert acc["delay"] == pytest.approx(2 * p.cart_accel_zeta[0] / (2 * np.pi * p.cart_accel_bandwidth[0]), abs=5e-5)
    assert acc["floor_delay"] == pytest.approx(2 * p.accel_zeta[1] / (2 * np.pi * p.accel_bandwidth[1]), abs=5e-5)
    assert unit["r2"].delays["sensor"] == acc["floor_delay"]


def _cell(seed, motion, folder, realizations=("r1", "r2"), **options):
    from rths_design.workflows.matrix import run_cell

    return run_cell(seed, motion, folder, realizations=realizations, log=lambda s: None, **options)


def _assert_cell(cell, key, target):
    r = cell[key]
    print(f"unit {cell['unit']} {cell['motion']} {key} scale {r['scale']:.4g}: "
          + ", ".join(f"{ch} {100 * e['nrmse']:.2f} %" for ch, e in r.get("floors", {}).items()))
    assert not r.get("tripped") and not r.get("refused"), r.get("reason")
    for ch, e in r["floors"].items():
        assert e["nrmse"] <= target, f"unit {cell['unit']} {cell['motion']} {key} {ch}: {100 * e['nrmse']:.2f} %"


def test_one_cell_of_the_matrix(matrix_dir):
    """The default run's cell: unit 1, motion 0; Realization 1 within 5 %, Realization 2 within 10 %.

    Measured: Realization 1 2.18 / 1.85 %, Realization 2 6.61 / 5.93 % (floor 1 / floor 2, accelerometers).
    """
    cell = _cell(1, 0, matrix_dir)
    _assert_cell(cell, "r1", R1_TARGET)
    _assert_cell(cell, "r2", R2_TARGET)


@pytest.mark.long
@matrix
@pytest.mark.parametrize("seed", UNITS)
def test_the_matrix_through_rths_campaign(seed, tmp_path):
    """A unit's whole campaign through the CLI, the matrix's three motions: every test within its target.

    Measured (docs/workflow.md): Realization 1 1.40-3.89 %, Realization 2 4.71-7.85 % over units 1-5, none
    refused, none tripped.
    """
    from rths_design.cli import main
    from rths_design.workflows import campaign as cp

    motions = [a for m in MOTIONS for a in ("--motion", f"kanai-tajimi:{m}")]
    folder = tmp_path / f"unit{seed}"
    assert main(["campaign", "--rig", "twin", "--variation", "0.1", "--seed", str(seed), *motions,
                 "-o", str(folder)]) == 0
    state = json.loads((folder / cp.STATE_FILE).read_text())
    print(f"unit {seed}: " + "; ".join(f"{k} " + " / ".join(f"{100 * e:.2f}" for e in v.values()) + " %"
                                       for k, v in sorted(state["results"].items()) if k != "modes"))
    assert state["status"] == "done" and not state["refused"]
    for m in range(len(MOTIONS)):
        for key, target in (("r1", R1_TARGET), ("r2", R2_TARGET)):
            step = state["steps"][f"run_{key}_quake{m}"]
            assert step["status"] == "done" and not step["summary"].get("tripped"), step
            for ch, e in state["results"][f"{key}_quake{m}"].items():
                assert e <= target, f"unit {seed} motion {m} {key} {ch}: {100 * e:.2f} %"


@pytest.mark.long
@matrix
@pytest.mark.parametrize("seed", UNITS)
def test_hybrid_blwn_modes_of_every_unit(seed, tmp_path_factory):
    from rths_design.workflows.matrix import blwn_modes

    result = blwn_modes(seed, tmp_path_factory.getbasetemp() / "matrix", log=print)
    for key in ("r1", "r2"):
        assert len(result[key]["modes"]) == 2
        for m in result[key]["modes"]:
            assert abs(m["freq_error"]) <= MODE_TOLERANCE, (key, m)


@pytest.mark.long
@matrix
@pytest.mark.parametrize("drive_error", DRIVE_ERRORS)
@pytest.mark.parametrize("seed", DRIVE_UNITS)
def test_realization2_with_the_drive_model_off_by_five_percent(seed, drive_error, tmp_path_factory):
    cell = _cell(seed, 0, tmp_path_factory.getbasetemp() / "matrix", ("r2",), drive_error=drive_error)
    _assert_cell(cell, "r2", R2_TARGET)


#: Issue 12: the scale the pre-run check accepts is at least this fraction of the largest that runs without a trip.
PREFLIGHT_RATIO = 0.5


def _trips(unit, key, xg, scale, folder, seed):
    """Whether the hybrid test of ``scale`` times ``xg`` trips on the twin, its pre-run check bypassed."""
    from unittest import mock

    from rths_design.errors import RthsError
    from rths_design.workflows.common import run_rths
    from rths_design.workflows.matrix import VARIATION, unit_spec
    from rths_runtime.loops import preflight as pf

    def unchecked(bundle, x, limits=None, settle=None):  # the prediction the loop needs, without the refusal
        plan = pf.preflight(bundle, x, limits, settle)
        return {"reference": plan.reference, "preflight": plan}

    with mock.patch("rths_runtime.loops.testrun.check_test_feasible", unchecked):
        try:
            run_rths(unit_spec({"r1": "top", "r2": "bottom"}[key], VARIATION), unit[key], xg * scale,
                     folder / f"bisect_{key}_{scale:.6g}.rec", seed=seed)
        except RthsError as exc:
            print(f"  scale {scale:.4g}: {exc}")
            return True
    return False


@pytest.mark.long
@matrix
@pytest.mark.parametrize("key", ("r1", "r2"))
@pytest.mark.parametrize("seed", UNITS)
def test_the_preflight_keeps_back_at_most_half(seed, key, tmp_path_factory):
    """No trip at the accepted scale, and the accepted scale at least half the largest that runs without one.

    The largest scale without a trip is bisected on the twin (to 2 %) with the pre-run check bypassed, the
    motions of the matrix, each realization's band; the accepted scale is the check's ``max_scale``.
    """
    from rths_design.workflows.matrix import identify_unit, matrix_motion
    from rths_runtime.loops.preflight import preflight

    folder = tmp_path_factory.getbasetemp() / "matrix" / f"unit{seed}"
    unit = identify_unit(seed, folder, log=lambda s: None)
    for motion in MOTIONS:
        xg = np.asarray(matrix_motion(motion, realization=int(key[1]))[1])
        accepted = float(preflight(unit[key], list(map(float, xg))).max_scale)
        assert not _trips(unit, key, xg, accepted, folder, seed), f"unit {seed} motion {motion} {key}: tripped"
        low, high = accepted, 2 * accepted
        while not _trips(unit, key, xg, high, folder, seed):
            low, high = high, 2 * high
        while high / low > 1.02:
            mid = np.sqrt(low * high)
            low, high = (low, mid) if _trips(unit, key, xg, mid, folder, seed) else (mid, high)
        print(f"unit {seed} motion {motion} {key}: accepted {accepted:.4g}, largest without a trip {low:.4g}-"
              f"{high:.4g}, ratio {accepted / high:.3f}-{accepted / low:.3f}")
        assert accepted / high >= PREFLIGHT_RATIO, (seed, motion, key, accepted, low)
