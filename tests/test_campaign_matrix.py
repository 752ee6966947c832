"""The campaign on other units of the twin (issue 12): the test matrix, and the calibration it rests on.

Independent truths: a shear building's analytical FRF (the sensor-gain fit),
the twin's own parameters (the accelerometer sensitivities, read only to
judge the identified ones), and each unit's own full-structure test (the
reference of the hybrid tests, compared on the accelerometers as a lab sees
them).  The cell of the default run is one unit x one motion; the whole
matrix (5 units x 3 motions) is marked slow.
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
#: The whole matrix takes about 15 minutes: opt in with RTHS_MATRIX=1 (``make test`` runs one cell).
matrix = pytest.mark.skipif(not os.environ.get("RTHS_MATRIX"),
                            reason="the whole test matrix (5 units x 3 motions, ~15 min): set RTHS_MATRIX=1")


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


def _cell(seed, motion, folder, realizations=("r1", "r2")):
    from rths_design.workflows.matrix import run_cell

    return run_cell(seed, motion, folder, realizations=realizations, log=lambda s: None)


def _assert_r1(cell):
    r1 = cell["r1"]
    assert not r1.get("tripped") and not r1.get("refused"), r1.get("reason")
    for ch, r in r1["floors"].items():
        assert r["nrmse"] <= R1_TARGET, f"unit {cell['unit']} {cell['motion']} Realization 1 {ch}: {r['nrmse']:.3f}"


def test_realization1_on_another_unit(matrix_dir):
    """The default run's cell: unit 1, motion 0; Realization 1 within 5 % on both floors, accelerometers."""
    _assert_r1(_cell(1, 0, matrix_dir, ("r1",)))


@pytest.mark.long
@matrix
@pytest.mark.parametrize("motion", MOTIONS)
@pytest.mark.parametrize("seed", UNITS)
def test_realization1_matrix(seed, motion, tmp_path_factory):
    _assert_r1(_cell(seed, motion, tmp_path_factory.getbasetemp() / "matrix", ("r1",)))


@pytest.mark.long
@matrix
@pytest.mark.xfail(strict=True, reason="issue 12, not reached yet: Realization 2 on a varied unit is 9.6-19.3 % at the "
                                       "scales its pre-run check accepts, the accelerometers' noise dominating "
                                       "(docs/workflow.md, the test matrix)")
@pytest.mark.parametrize("seed", UNITS[:1])
def test_realization2_matrix(seed, tmp_path_factory):
    cell = _cell(seed, 0, tmp_path_factory.getbasetemp() / "matrix")
    r2 = cell["r2"]
    assert not r2.get("tripped") and not r2.get("refused"), r2.get("reason")
    for ch, r in r2["floors"].items():
        assert r["nrmse"] <= R2_TARGET, ch
