"""Modal identification and shear-building models on synthetic buildings with
known answers (the twin's nominal 1.32 / 3.58 Hz, 1.2-1.5 % damping)."""

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import optimize, signal

from rths_design.errors import InputError
from rths_design.sysid.building import ShearBuilding, ShearBuildingFit, story_matrix
from rths_design.sysid.frf_estimation import estimate_frf
from rths_design.sysid.modal import ModalFit, merge_frfs, peak_picking

MASSES = np.array([2.0, 1.6])
FREQS = np.array([1.32, 3.58])
ZETA = np.array([0.012, 0.015])


def _stiffness_for(masses, freqs):
    def resid(logk):
        return ShearBuilding(masses, np.exp(logk), np.zeros(masses.size)).modes()["undamped_freq_hz"] - freqs

    return np.exp(optimize.least_squares(resid, np.log(np.full(masses.size, 300.0))).x)


@pytest.fixture(scope="module")
def building():
    return ShearBuilding.from_modal_damping(MASSES, _stiffness_for(MASSES, FREQS), ZETA)


def _simulate(model, duration=600.0, fs=200.0, noise=0.005, seed=0):
    """BLWN base acceleration (10 Hz) through the model, with sensor noise on all channels."""
    rng = np.random.default_rng(seed)
    n = int(duration * fs)
    b, a = signal.butter(4, 10.0, fs=fs)
    xg = signal.lfilter(b, a, rng.standard_normal(n))
    xg *= 0.5 / xg.std()
    ss = model.state_space()
    dsys = signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), 1 / fs, method="bilinear")
    ys = []
    for i in range(model.n_stories):
        num, den = signal.ss2tf(dsys[0], dsys[1], dsys[2][i:i + 1], dsys[3][i:i + 1])
        ys.append(signal.lfilter(num[0], den, xg) + noise * rng.standard_normal(n))
    return xg + noise * rng.standard_normal(n), np.array(ys), fs


@pytest.fixture(scope="module")
def records(building):
    return _simulate(building)


@pytest.fixture(scope="module")
def lpm_frf(records):
    x, ys, fs = records
    return estimate_frf(x, ys, fs, method="lpm", band=(0.3, 8.0), input_name="xg_acc",
                        output_names=["floor1_acc", "floor2_acc"])


def test_building_truth_is_what_we_asked_for(building):
    modes = building.modes()
    np.testing.assert_allclose(modes["freq_hz"], FREQS, rtol=1e-3)
    np.testing.assert_allclose(modes["damping"], ZETA, rtol=1e-6)


def test_state_space_is_eq_6_5_and_matches_frequency_response(building):
    ss = building.state_space()
    n = building.n_stories
    m_inv_k = np.diag(1 / building.masses) @ story_matrix(building.stiffness)
    np.testing.assert_allclose(ss.A[n:, :n], -m_inv_k)
    np.testing.assert_allclose(ss.B.ravel(), np.r_[np.zeros(n), -np.ones(n)])
    np.testing.assert_allclose(ss.C, ss.A[n:, :])
    f = np.linspace(0.2, 8, 50)
    h_ct = np.squeeze(ss(2j * np.pi * f))
    np.testing.assert_allclose(building.frequency_response(f), h_ct, rtol=1e-10)
    wn, zeta, _ = control.damp(ss, doprint=False)
    np.testing.assert_allclose(np.sort(wn)[::2] / (2 * np.pi), building.modes()["freq_hz"], rtol=1e-9)


@pytest.mark.parametrize("masses, split", [([2.0, 1.6], 1), ([1.5, 1.2, 1.0], 1), ([1.5, 1.2, 1.0], 2)])
def test_substructures_coupled_reproduce_the_full_building(masses, split):
    """Bottom (R1 form) and top (R2 form) closed through V_s and x_s''a give
    the full model's floor accelerations."""
    m = np.array(masses)
    model = ShearBuilding(m, np.linspace(400, 250, m.size), np.linspace(0.9, 0.3, m.size))
    bottom, top = model.substructure(split)
    assert bottom.ninputs == 2 and bottom.noutputs == 2
    assert top.ninputs == 1 and top.noutputs == m.size - split + 1
    bottom = control.ss(bottom.A, bottom.B, bottom.C, bottom.D, inputs=["xg", "Vs"], outputs=["xs", "as"],
                        name="bottom")
    top_out = [f"a{i}" for i in range(split + 1, m.size + 1)] + ["Vs"]
    top = control.ss(top.A, top.B, top.C, top.D, inputs=["as"], outputs=top_out, name="top")
    closed = control.interconnect([bottom, top], inplist=["xg"], outlist=["as"] + top_out[:-1],
                                  ignore_outputs=["xs"])  # x_s drives the table in R1, not used here
    f = np.linspace(0.3, 8, 60)
    h_full = model.frequency_response(f)[split - 1:]
    h_sub = np.squeeze(closed(2j * np.pi * f), axis=1)
    np.testing.assert_allclose(h_sub, h_full, rtol=1e-8, atol=1e-10)
    assert np.allclose(np.sort_complex(closed.poles()), np.sort_complex(model.state_space().poles()))


def test_paper_two_story_substructure_matrices(building):
    """The 1-story parts have the paper's A1/C1 and A2/B2/C2 entries (B1, D1 up
    to the V_s sign convention documented in the module)."""
    k1, k2 = building.stiffness
    c1, c2 = building.damping
    m1, m2 = building.masses
    bottom, top = building.substructure(1)
    np.testing.assert_allclose(bottom.A, [[0, 1], [-k1 / m1, -c1 / m1]])
    np.testing.assert_allclose(bottom.C, [[1, 0], [-k1 / m1, -c1 / m1]])
    np.testing.assert_allclose(bottom.B, [[0, 0], [-1, -1 / m1]])
    np.testing.assert_allclose(top.A, [[0, 1], [-k2 / m2, -c2 / m2]])
    np.testing.assert_allclose(top.B, [[0], [-1]])
    np.testing.assert_allclose(top.C[0], [-k2 / m2, -c2 / m2])
    np.testing.assert_allclose(top.C[1], m2 * top.C[0])  # V_s = m2 x2''a


def test_modal_fit_on_lpm_frf_recovers_modes(building, lpm_frf):
    fit = ModalFit(n_modes=2).fit(lpm_frf)
    truth = building.modes()
    got_f = np.array([m.freq_hz for m in fit.modes_])
    got_z = np.array([m.damping for m in fit.modes_])
    np.testing.assert_allclose(got_f, truth["freq_hz"], rtol=5e-3)
    np.testing.assert_allclose(got_z, truth["damping"], rtol=0.05)
    shapes = np.column_stack([m.shape for m in fit.modes_])
    np.testing.assert_allclose(shapes, truth["shapes"], atol=0.02)
    # Peak picking on the full-resolution FRF agrees as a cross-check.
    for m in fit.modes_:
        assert m.peak_freq_hz == pytest.approx(m.freq_hz, rel=0.01)
        assert m.peak_damping == pytest.approx(m.damping, rel=0.3)


def test_welch_half_power_damping_is_biased_by_leakage(building, records):
    """Why the modal path uses LPM + poles: a typical Welch FRF (20 s Hann
    segments, 60 averages) widens the 1.2 %-damped first mode badly."""
    x, ys, fs = records
    welch = estimate_frf(x, ys, fs, nperseg=4096, band=(0.3, 8.0))
    (f1, z1), _ = peak_picking(welch, 2)
    assert z1 > 1.5 * building.modes()["damping"][0]


def test_shear_building_fit_with_masses(building, lpm_frf):
    fit = ShearBuildingFit(n_stories=2, masses=MASSES).fit(lpm_frf)
    np.testing.assert_allclose(fit.model_.stiffness, building.stiffness, rtol=5e-3)
    np.testing.assert_allclose(fit.model_.damping, building.damping, rtol=0.05)
    assert max(fit.report_["rms_db"]) < 1.0


def test_shear_building_fit_with_one_known_mass(building, lpm_frf):
    fit = ShearBuildingFit(n_stories=2, known_mass=(1, MASSES[0]), damping="rayleigh").fit(
        [lpm_frf.select("floor1_acc"), lpm_frf.select("floor2_acc")])
    np.testing.assert_allclose(fit.model_.masses, MASSES, rtol=0.01)
    np.testing.assert_allclose(fit.model_.stiffness, building.stiffness, rtol=0.01)
    np.testing.assert_allclose(fit.model_.modes()["freq_hz"], building.modes()["freq_hz"], rtol=5e-3)


def test_from_modal_damping_hits_targets_for_three_stories():
    m = np.array([1.5, 1.2, 1.0])
    k = np.array([600.0, 500.0, 400.0])
    model = ShearBuilding.from_modal_damping(m, k, [0.01, 0.02, 0.03])
    np.testing.assert_allclose(model.modes()["damping"], [0.01, 0.02, 0.03], rtol=1e-6)


def test_json_roundtrip(tmp_path, building):
    path = tmp_path / "b.json"
    building.to_json(path)
    back = ShearBuilding.from_json(path)
    np.testing.assert_allclose(back.stiffness, building.stiffness)
    np.testing.assert_allclose(back.damping, building.damping)


def test_bad_inputs(building, lpm_frf):
    with pytest.raises(InputError, match="exactly one of"):
        ShearBuildingFit(n_stories=2).fit(lpm_frf)
    with pytest.raises(InputError, match="one FRF output per floor"):
        ShearBuildingFit(n_stories=3, masses=[1, 1, 1]).fit(lpm_frf)
    with pytest.raises(InputError, match="split must be"):
        building.substructure(2)
    with pytest.raises(InputError, match="masses must be positive"):
        ShearBuilding([1.0, 0.0], [1.0, 1.0], [0.0, 0.0])
    with pytest.raises(InputError, match="same frequency grid"):
        merge_frfs([lpm_frf, lpm_frf.select(band=(1, 2))])


@settings(max_examples=15, deadline=None)
@given(n=st.integers(2, 4), data=st.data())
def test_property_any_split_reproduces_full_model(n, data):
    """For random buildings and every split, bottom and top parts closed
    through V_s and x_s''a have the full model's poles."""
    floats = st.floats(0.5, 5.0)
    m = np.array(data.draw(st.lists(floats, min_size=n, max_size=n)))
    k = 100 * np.array(data.draw(st.lists(floats, min_size=n, max_size=n)))
    c = 0.2 * np.array(data.draw(st.lists(floats, min_size=n, max_size=n)))
    model = ShearBuilding(m, k, c)
    # Characteristic polynomials: insensitive to the order of nearly equal poles.
    full_poly = np.real(np.poly(model.state_space().poles()))
    for split in range(1, n):
        bottom, top = model.substructure(split)
        b = control.ss(bottom.A, bottom.B, bottom.C, bottom.D, inputs=["xg", "Vs"], outputs=["xs", "as"])
        t = control.ss(top.A, top.B, top.C, top.D, inputs=["as"],
                       outputs=[f"a{i}" for i in range(split + 1, n + 1)] + ["Vs"])
        closed = control.interconnect([b, t], inplist=["xg"], outlist=["as"], ignore_outputs=["xs"] + [
            f"a{i}" for i in range(split + 1, n + 1)])
        np.testing.assert_allclose(np.real(np.poly(closed.poles())), full_poly, rtol=1e-7)
