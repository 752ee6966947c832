"""Whole-test bundles (build, validate, load), the per-sample building blocks, the detector, and the CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from rths_design.bundles import build_test_bundle
from rths_design.cli import main
from rths_design.compensation.mass_path import (DEFAULT_WASHOUT_HZ, MASS_BAND, MASS_HF_START, drift_filter,
                                                drift_polynomials, mass_path_compensator,
                                                mass_path_lead, sensor_model)
from rths_design.compensation.statespace import prediction_row
from rths_design.errors import InputError
from rths_design.stability import realization1
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.delays import trim_loop_delay
from rths_design.sysid.excitation import blwn
from rths_runtime import rig as R
from rths_runtime.errors import BundleError
from rths_runtime.log import read_record
from rths_runtime.bundle import TestError, load_test_bundle, loads_test_bundle, write_test_bundle
from rths_runtime.dsp import DiscreteModel, InstabilityDetector
from rths_runtime.loops import ground_from_displacement, run_test
from rths_runtime.twin.card import TwinCard
from rths_runtime.twin.params import TwinParams
from rths_design.workflows.twin_truth import weigh

FS = 1000.0
#: The nominal twin's floor plate and cart as a lab weighs them (the masses a Realization 2 bundle needs).
WEIGHED = weigh()
MASSES = {"rig_floor_mass": WEIGHED["floor"], "cart_mass": WEIGHED["cart"]}


def building():
    p = TwinParams()
    m1, m2 = p.full_floor_masses()
    return ShearBuilding([m1, m2], [p.k1, p.k2], [p.c1, p.c2])


@pytest.fixture(scope="module")
def r1_doc():
    return build_test_bundle(1, building(), 1, FS, delays={"sensor": 0.004, "actuator": 0.0005})


@pytest.fixture(scope="module")
def r2_doc():
    return build_test_bundle(2, building(), 1, FS, delays={"sensor": 0.0045}, compensators={"mass": "auto"},
                             **MASSES)


# --- bundle: round trip and refusals -----------------------------------------------

def test_round_trip_and_seal(tmp_path, r1_doc):
    path = write_test_bundle(tmp_path / "r1.json", r1_doc)
    b = load_test_bundle(path, fs=FS)
    assert b.realization == 1 and b.configuration == "top" and b.fs == FS
    assert b.document["numerical"]["discretization"]["method"] == "zoh"
    assert b.parameters["m2"] == pytest.approx(TwinParams().full_floor_masses()[1])
    text = path.read_text().replace('"realization": 1', '"realization": 2')
    (tmp_path / "edited.json").write_text(text)
    with pytest.raises(BundleError, match="edited.json: .*seal"):
        load_test_bundle(tmp_path / "edited.json")


def test_a_bundle_for_another_loop_rate_is_refused(tmp_path, r1_doc):
    path = write_test_bundle(tmp_path / "r1.json", r1_doc)
    with pytest.raises(BundleError, match=r"r1.json: sample rate 1000 Hz differs from the loop's 500 Hz"):
        load_test_bundle(path, fs=500.0)


def test_bad_documents_name_the_problem(r1_doc):
    from rths_runtime.bundle import seal

    def broken(**changes):
        doc = json.loads(json.dumps(r1_doc))
        for key, value in changes.items():
            doc[key] = value
        return json.dumps(seal(doc))

    with pytest.raises(BundleError, match="runs on configuration 'top'"):
        loads_test_bundle(broken(configuration="bottom"))
    with pytest.raises(BundleError, match="compensator role 'mass' is not used by Realization 1"):
        loads_test_bundle(broken(compensators={"mass": {"sos": [[1, 0, 0, 1, 0, 0]], "input": {"name": "a", "unit":
                                                       "m/s^2"}, "output": {"name": "a", "unit": "m/s^2"}}}))
    unstable = json.loads(json.dumps(r1_doc["numerical"]))
    unstable["A"] = [[1.001, 0.0], [0.0, 0.5]]
    with pytest.raises(BundleError, match="numerical.A is not stable"):
        loads_test_bundle(broken(numerical=unstable))
    with pytest.raises(BundleError, match="the compensator for role 'table' is missing"):
        loads_test_bundle(broken(required_roles=["table"]))


def test_realization2_needs_the_mass_path_compensator():
    with pytest.raises(InputError, match="needs a compensator for role 'mass'"):
        build_test_bundle(2, building(), 1, FS, delays={"sensor": 0.0045}, **MASSES)


def test_a_mass_path_gain_at_or_above_one_is_refused():
    with pytest.raises(InputError, match="high-frequency loop gain"):
        build_test_bundle(2, building(), 1, FS, delays={"sensor": 0.0045}, compensators={"mass": "lead"},
                          mass_lead_gain=1.5, **MASSES)


def test_infeasible_scale_is_refused_before_any_motion(r1_doc):
    card = TwinCard(config="top", fs=FS)
    rig = R.Rig(card, "top", fs=FS, settle=0.05)
    # the whole-test preflight names the binding limit and the largest passing scale
    with pytest.raises(TestError, match=r"table stroke would reach .* the largest scale that passes is 0\.\d+ times"):
        run_test(rig, loads_test_bundle(json.dumps(r1_doc)), 4.0 * blwn(20, fs=FS, seed=1, rms_acc=0.5))
    assert not rig.started and card.t == 0.0  # the twin never advanced: nothing moved


# --- building blocks against independent references -----------------------------------

def test_discrete_model_matches_scipy(r1_doc):
    num = r1_doc["numerical"]
    model = DiscreteModel(num)
    b = building()
    bottom, _ = b.substructure(1)
    ad, bd, _, _, _ = signal.cont2discrete((bottom.A, bottom.B, bottom.C, bottom.D), 1 / FS, method="zoh")
    rng = np.random.default_rng(0)
    u = rng.standard_normal((500, 2))
    _, _, x = signal.dlsim((ad, bd, np.eye(2), np.zeros((2, 2)), 1 / FS), u)
    for k in range(500):
        model.u[0], model.u[1] = u[k]
        model.advance()
        if k + 1 < 500:
            assert model.z == pytest.approx(list(x[k + 1]), rel=1e-9, abs=1e-15)


@settings(max_examples=25, deadline=None)
@given(h=st.floats(-0.01, 0.01), f=st.floats(0.2, 8.0))
def test_prediction_row_predicts_the_free_and_forced_response(h, f):
    # x' = A x + B u with u constant: exact solution from the matrix exponential of the augmented system
    w = 2 * np.pi * f
    A = np.array([[0.0, 1.0], [-w * w, -0.1 * w]])
    B = np.array([[0.0], [1.0]])
    x0 = np.array([0.3, -0.2])
    u = 0.7
    cp, dp = prediction_row(A, B, [1.0, 0.0], [0.0], h)
    sol = _integrate(A, B, x0, u, h)  # an ODE solver, independent of the matrix exponential
    assert cp @ x0 + dp[0] * u == pytest.approx(sol[0], rel=1e-7, abs=1e-10)


def _integrate(A, B, x0, u, h):
    from scipy.integrate import solve_ivp

    if h == 0:
        return x0
    res = solve_ivp(lambda t, x: A @ x + B[:, 0] * u, (0, h), x0, rtol=1e-11, atol=1e-13)
    return res.y[:, -1]


def test_drift_filter_is_unity_in_the_band_and_bounded_for_a_bias():
    d = drift_filter(DEFAULT_WASHOUT_HZ, FS)
    m = DiscreteModel(d)
    w = 2 * np.pi * 1.32
    t = np.arange(60000) / FS
    out = np.empty((t.size, 2))
    for k, tk in enumerate(t):
        m.u[0] = math.sin(w * tk)
        m.advance()
        out[k] = m.output("v"), m.output("a")
    tail = slice(40000, None)
    # D(s) = 1 - (21 wc^5 s^2 + 7 wc^6 s + wc^7) / (s + wc)^7 written out here, independent of the design code
    wc = 2 * np.pi * DEFAULT_WASHOUT_HZ
    s = 1j * w
    dj = 1 - (21 * wc ** 5 * s ** 2 + 7 * wc ** 6 * s + wc ** 7) / (s + wc) ** 7
    assert abs(dj - 1) < 0.002  # 0.15 % at 1.32 Hz, about 21 (wc / w)^5
    # the held input lags its samples by half a sample, the outputs are read at the held interval's middle
    a_exact = np.abs(dj) * np.sin(w * t[tail] + np.angle(dj))
    v_exact = -np.abs(dj) * np.cos(w * t[tail] + np.angle(dj)) / w
    assert np.max(np.abs(out[tail, 1] - a_exact)) < 1e-3
    assert np.max(np.abs(out[tail, 0] - v_exact)) < 1e-3 / w
    # a constant input (a bias left after the settle): the step response of x = D / s^2 (scipy, continuous), a
    # transient of 5.5 / wc^2 times it at most, then no offset
    bias = DiscreteModel(d)
    x = np.empty(150000)
    for k in range(x.size):
        bias.u[0] = 1e-3
        bias.advance()
        x[k] = bias.output("x")
    _, ref = signal.step(([1, 7 * wc, 21 * wc ** 2, 35 * wc ** 3, 35 * wc ** 4, 0], np.poly([-wc] * 7)),
                         T=np.arange(x.size) / FS)
    assert np.max(np.abs(x)) == pytest.approx(1e-3 * np.max(np.abs(ref)), rel=1e-3)
    assert np.max(np.abs(ref)) == pytest.approx(5.51 / wc ** 2, rel=0.01)
    assert abs(x[-1]) < 1e-6 * np.max(np.abs(x))


def test_drift_filter_generalizes_the_fourth_order_form():
    # order 4 with 2 zeros is the former D(s) = s^2 (s^2 + 4 w s + 6 w^2) / (s + w)^4: a bias offsets by 6 / w^2
    num, den = drift_polynomials(0.1, order=4, zeros=2)
    wc = 2 * np.pi * 0.1
    assert np.allclose(num, np.polymul([1, 0, 0], [1, 4 * wc, 6 * wc * wc]), rtol=1e-12)
    assert np.allclose(den, np.poly([-wc] * 4), rtol=1e-12)
    bias = DiscreteModel(drift_filter(0.1, FS, order=4, zeros=2))
    for _ in range(150000):
        bias.u[0] = 1e-3
        bias.advance()
    assert bias.output("x") == pytest.approx(6e-3 / wc ** 2, rel=1e-3)
    with pytest.raises(InputError, match="zeros < order"):
        drift_polynomials(0.1, order=3, zeros=3)


def test_mass_path_lead_matches_its_continuous_design():
    sos = mass_path_lead(0.006, FS, 1.15)
    t2 = 0.006 / 0.15
    t1 = 1.15 * t2
    f = np.array([0.5, 2.0, 5.0])
    _, h = signal.sosfreqz(sos, worN=f, fs=FS)
    s = 2j * np.pi * f
    assert np.allclose(h, (1 + s * t1) / (1 + s * t2), rtol=2e-3)
    _, hn = signal.sosfreqz(sos, worN=[FS / 2 * 0.999], fs=FS)
    assert abs(hn[0]) == pytest.approx(1.15, rel=1e-3)


def test_sensor_model_has_the_identified_delay_and_unit_dc_gain():
    tau = 0.00446
    H = sensor_model(tau, 0.7)
    w = 2 * np.pi * np.array([0.1, 0.5])
    h = np.array([complex(H(1j * x)) for x in w])
    assert np.allclose(np.abs(h), 1.0, atol=1e-6)
    assert np.allclose(-np.angle(h) / w, tau, rtol=1e-3)  # group delay 2 zeta / w_n at low frequency
    assert complex(sensor_model(0.0)(1j * 100.0)) == 1.0


def _path(sos, f, sensor, tau_a):
    _, h = signal.sosfreqz(np.asarray(sos), worN=f, fs=FS)
    s = 2j * np.pi * f
    return h * np.array([complex(sensor(x)) for x in s]) * np.exp(-s * tau_a)


def test_mass_path_compensator_beats_the_lead_under_the_same_loop_gain_bound():
    sensor_delay, tau_a, bound = 2 * 0.7 / (2 * np.pi * 50), 1.5 / FS, 1.3
    sensor = sensor_model(sensor_delay)
    sos, info = mass_path_compensator(sensor_delay, tau_a, FS, bound)
    band = np.linspace(*MASS_BAND, 400)
    hf = np.linspace(MASS_HF_START, FS / 2, 4000)
    err = np.abs(_path(sos, band, sensor, tau_a) - 1)
    assert err.max() == pytest.approx(info["residuals"]["worst_error"], rel=0.05)
    assert np.abs(_path(sos, hf, sensor, tau_a)).max() <= bound * (1 + 1e-4)
    # robust: the bound holds for an accelerometer MASS_SENSOR_SPREAD faster than modelled (a faster sensor
    # rolls off later, under the compensator's rising gain)
    from rths_design.compensation.mass_path import MASS_SENSOR_SPREAD

    fast = sensor_model(sensor_delay / (1 + MASS_SENSOR_SPREAD))
    assert np.abs(_path(sos, hf, fast, tau_a)).max() <= bound * (1 + 1e-4)
    assert np.abs(_path(sos, np.array([1e-4]), sensor, tau_a))[0] == pytest.approx(1.0, abs=1e-6)
    # the first-order lead at the same high-frequency gain (|K H_s| <= |K| <= 1.3): 3 to 10 times the error
    lead = mass_path_lead(sensor_delay + tau_a, FS, bound)
    err_lead = np.abs(_path(lead, band, sensor, tau_a) - 1)
    assert err_lead.max() > 3 * err.max()
    assert err.max() < 0.04  # measured 0.035 (0.029 without the sensor spread)


def _delayed_r1(b, ag, lag, sub=20):
    """Realization 1 with a residual delay on the story shear, integrated independently of the loop model.

    Numerical bottom story ``m1 a1 = -k1 x1 - c1 v1 - V_s(t - tau)`` and the
    top story ``m2 a2 = -k2 (x2 - x1) - c2 (v2 - v1)``, ``V_s = m2 a2``
    (eq. 6.1), in coordinates relative to the ground; exact steps of
    ``h = 1 / (sub fs)`` with the ground acceleration interpolated linearly
    between its samples and ``V_s`` held over each step ``lag`` steps late,
    so ``tau = (lag + 1/2) h``.  Returns the floor-2 absolute acceleration
    at the samples' times and ``tau``.
    """
    from scipy import linalg

    (m1, m2), (k1, k2), (c1, c2) = b.masses, b.stiffness, b.damping
    a2_row = [k2 / m2, -k2 / m2, c2 / m2, -c2 / m2]  # x1, x2, v1, v2
    A = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-k1 / m1, 0, -c1 / m1, 0], a2_row], float)
    B = np.array([[0, 0], [0, 0], [-1, -1 / m1], [-1, 0]], float)  # inputs: ground acceleration, delayed V_s
    h = 1.0 / (FS * sub)
    aug = np.zeros((6, 6))
    aug[:4, :4], aug[:4, 4:] = A, B
    e = linalg.expm(aug * h)
    Ad, Bd = e[:4, :4].tolist(), e[:4, 4:].tolist()
    vs = [0.0] * (lag + 1)
    x = [0.0, 0.0, 0.0, 0.0]
    out = np.zeros(len(ag))
    nxt = np.r_[ag[1:], ag[-1]]
    for k in range(len(ag)):
        out[k] = sum(c * v for c, v in zip(a2_row, x))
        for j in range(sub):
            vs.append(m2 * sum(c * v for c, v in zip(a2_row, x)))
            g = ag[k] + (nxt[k] - ag[k]) * (j + 0.5) / sub
            u0, u1 = g, vs[-1 - lag]
            x = [sum(Ad[i][n] * x[n] for n in range(4)) + Bd[i][0] * u0 + Bd[i][1] * u1 for i in range(4)]
    return out, (lag + 0.5) * h


@pytest.mark.parametrize("lag", [0, 12])
def test_trim_recovers_a_known_residual_delay(lag):
    b = building()
    ag = blwn(20, fs=FS, seed=2, rms_acc=0.2)
    a2, tau = _delayed_r1(b, ag, lag)
    assert trim_loop_delay(ag, a2, FS, realization1(b)) == pytest.approx(tau, abs=1e-5)


def test_trim_refuses_a_reference_for_the_time_method():
    ag = blwn(5, fs=FS, seed=2)
    with pytest.raises(InputError, match="method='frf' only"):
        trim_loop_delay(ag, ag, FS, realization1(building()), reference=(ag, ag))


def test_ground_shift_interpolates_exactly_for_a_line():
    x = [0.001 * k * k for k in range(50)]  # constant second difference 0.002 * fs^2
    ag, ahead = ground_from_displacement(x, FS, lag=0.0025, lead=0.0015)
    assert ag[20] == pytest.approx(0.002 * FS * FS)
    assert ahead[20] == pytest.approx(0.001 * 21.5 ** 2, rel=1e-3)  # linear interpolation of a parabola


# --- detector -----------------------------------------------------------------------------

def test_detector_trips_on_exponential_growth_only():
    fs = 1000.0
    grow = InstabilityDetector(fs)
    t = np.arange(20000) / fs
    e_ref = 1e-3 * np.ones_like(t)
    tripped = [grow.update(1e-3 * math.exp(1.5 * tk), 1e-3) for tk in t]
    assert any(tripped) and grow.rate == pytest.approx(1.5, rel=0.05)
    steady = InstabilityDetector(fs)
    rng = np.random.default_rng(1)
    assert not any(steady.update(1e-3 * (1 + 0.5 * rng.random()), r) for r in e_ref)
    # the build-up of a stable resonance from rest (energy ~ t^2 against a steady reference) never trips
    build = InstabilityDetector(fs)
    assert not any(build.update(1e-3 * min(1.0, (tk / 8.0) ** 2) * 50, 1e-3) for tk in t)


# --- command line ----------------------------------------------------------------------------

def test_cli_bundle_and_run(tmp_path, capsys):
    model = tmp_path / "building.json"
    building().to_json(model)
    out = tmp_path / "r1.json"
    assert main(["bundle", "--realization", "1", "--building", str(model), "--split", "1", "--delay", "sensor=0.004",
                 "--delay", "actuator=0.0005", "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["delays"] == {"sensor": 0.004, "actuator": 0.0005}
    assert load_test_bundle(out).realization == 1
    motion = tmp_path / "m.npz"
    assert main(["excite", "blwn", "--duration", "6", "--rms", "0.1", "-o", str(motion)]) == 0
    rec = tmp_path / "run.rec"
    assert main(["run", "--rig", "twin:top", "--bundle", str(out), "--motion", str(motion), "-o", str(rec)]) == 0
    err = capsys.readouterr().err
    # before it runs: the preflight's predicted peaks against the limits and the largest passing scale
    assert "preflight: predicted peaks" in err and "table_stroke" in err and "accepted: the largest scale" in err
    r = read_record(rec)
    assert r.closed and r.samples == 6000 and "num_x1" in r.channels and r.metadata["test"]["realization"] == 1
    capsys.readouterr()
    # bad input: one line, exit 2, nothing run
    assert main(["run", "--rig", "twin:full", "--bundle", str(out), "--motion", str(motion), "-o",
                 str(tmp_path / "x.rec")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not match the bundle's Realization 1" in err[0]
    assert main(["run", "--rig", "twin:top", "--bundle", str(out), "--motion", str(motion), "--scale", "40", "-o",
                 str(tmp_path / "y.rec")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "the largest scale that passes is" in err[0]
    assert not (tmp_path / "y.rec").exists()
    assert main(["bundle", "--realization", "2", "--building", str(model), "--split", "1", "--delay",
                 "sensor=0.0045", "--floor-mass", str(WEIGHED["floor"]), "--cart-mass", str(WEIGHED["cart"]), "-o",
                 str(tmp_path / "r2.json")]) == 2
    assert "compensator for role 'mass'" in capsys.readouterr().err


def test_paced_twin_keeps_the_wall_clock(r1_doc):
    import time

    bundle = loads_test_bundle(json.dumps(r1_doc))
    from rths_runtime.loops import open_test_rig

    rig = open_test_rig("twin", bundle, paced=True, settle=0.05)
    t0 = time.perf_counter()
    summary = run_test(rig, bundle, [0.0] * 500)
    wall = time.perf_counter() - t0
    rig.card.close()
    assert not summary["tripped"] and summary["samples"] == 500
    assert wall >= 0.5  # 500 samples at 1 kHz, paced, after a 50 ms settle
    assert summary["overruns"] <= rig.limits.max_overruns


def test_cli_refuses_a_compensator_made_for_another_rate(tmp_path, capsys):
    from rths_runtime.bundle import filter_bundle, write_bundle

    model = tmp_path / "building.json"
    building().to_json(model)
    comp = tmp_path / "table500.json"
    write_bundle(comp, filter_bundle(500.0, {"table": {"sos": [[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]],
                                                      "input": {"name": "table_cmd", "unit": "m"},
                                                      "output": {"name": "table_cmd", "unit": "m"}}}))
    code = main(["bundle", "--realization", "1", "--building", str(model), "--split", "1", "--compensator",
                 f"table={comp}", "-o", str(tmp_path / "b.json")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "sample rate 500 Hz differs from the loop's 1000 Hz" in err[0]
    assert not (tmp_path / "b.json").exists()
    code = main(["bundle", "--realization", "1", "--building", str(model), "--split", "1", "--compensator",
                 f"mass={comp}", "-o", str(tmp_path / "b.json")])
    assert code == 2 and "role 'mass' is not used by Realization 1" in capsys.readouterr().err
