"""The benchmark RTHS loop on the servo-hydraulic plant (rths_design.workflows.hydraulic_benchmark).

Independent checks of its parts (reference structure, sample controller, SOS realization, the loop's
wiring against the simulated card driven by a loop written here with python-control and scipy), then the
published figures of the sample controller (Silva et al. 2020, Table 3) on El Centro at scale 0.4.

Tolerances on Table 3, and why:

* J1 within 0.25 ms, about one sample at 4096 Hz: the package reports the best whole-sample lag rounded to
  0.1 ms (19 samples = 4.64 ms prints 4.6), ours is refined to a fraction of a sample.
* J2 within 3 % (relative): the RMS error is set by the loop's tracking and, for about 0.25 points of its
  10 %, by the measurement noise; other noise seeds move it by less than 0.1 %.
* J3 and J4 within 10 %: the peak error carries the peak of the noise (other seeds move J3 by about
  0.3 points) and depends on the record's processing near its peak; J4 depends steeply on the structure's
  damping (case 3: 3 % -> 3.5 % of damping moves J4 from 58 % to 46 %) and on the record's spectrum.
  Case 3 misses both (J3 -10.5 %, J4 +17 %) with either El Centro record: marked as known discrepancies,
  strict, so that a fix shows.
"""

import math
import warnings
from functools import lru_cache
from pathlib import Path

import control
import numpy as np
import pytest
from scipy import signal

from rths_design.errors import InputError
from rths_design.workflows import hydraulic_benchmark as hb
from rths_runtime.twin import hydraulic as hy
from rths_runtime.twin.hydraulic import HydraulicCard, HydraulicParams

FS = hy.FS
T = 1.0 / FS
EL_CENTRO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ground_motions" / hb.EL_CENTRO
needs_record = pytest.mark.skipif(not EL_CENTRO.is_file(),
                                  reason=f"needs the El Centro record {EL_CENTRO} (../shared is absent)")


def _short_ground(seconds=2.0):
    t = np.arange(int(seconds * FS)) / FS
    return t, 0.5 * np.sin(2 * np.pi * 3.5 * t) * np.sin(np.pi * t / seconds) ** 2


@pytest.mark.parametrize("case", [1, 2, 3, 4])
def test_reference_structure_has_the_cases_masses_and_modal_damping(case):
    M, C, K = hb.reference_structure(case)
    mass, zeta = hb.CASES[case]
    np.testing.assert_array_equal(M, mass * np.eye(3))
    np.testing.assert_array_equal(K, hb.REFERENCE_STIFFNESS)
    w2, phi = np.linalg.eig(np.linalg.solve(M, K))
    phi = phi / np.sqrt(np.diag(phi.T @ M @ phi))
    modal = phi.T @ C @ phi
    np.testing.assert_allclose(np.diag(modal), 2 * zeta * np.sqrt(w2), rtol=1e-9)
    np.testing.assert_allclose(modal - np.diag(np.diag(modal)), 0, atol=1e-9 * np.abs(modal).max())


def test_sample_controller_is_pi_on_lead_minus_measured():
    a, b, c, d = hb.sample_controller(FS)
    lead = control.c2d(control.tf([50.83, 8570.4], [1, 8570.4]), T, method="tustin")
    pi = control.c2d(control.tf([2.0, 95.0], [1.0, 0.0]), T, method="tustin")
    z = np.exp(2j * np.pi * np.array([0.1, 1.0, 5.0, 20.0, 200.0]) * T)
    ours = control.ss(a, b, c, d, T)(z)
    np.testing.assert_allclose(ours[0, 0], pi(z) * lead(z), rtol=1e-9)
    np.testing.assert_allclose(ours[0, 1], -pi(z), rtol=1e-9)


def test_sos_and_transfer_function_controllers_are_realized_exactly():
    sos = signal.butter(4, 30.0, fs=FS, output="sos")
    a, b, c, d = hb.controller_state_space(sos, FS)
    f = np.array([1.0, 10.0, 30.0, 100.0])
    _, h = signal.sosfreqz(sos, worN=f, fs=FS)
    ours = control.ss(a, b, c, d, T)(np.exp(2j * np.pi * f * T))
    np.testing.assert_allclose(ours, h, rtol=1e-9)
    tf = control.c2d(control.tf([1.0], [0.01, 1.0]), T)
    a, b, c, d = hb.feedforward_feedback(sos, tf, form="parallel")
    z = np.exp(2j * np.pi * f * T)
    two = control.ss(a, b, c, d, T)(z)
    np.testing.assert_allclose(two[0, 0], h + tf(z), rtol=1e-9)
    np.testing.assert_allclose(two[0, 1], -tf(z), rtol=1e-9)


def test_bad_controllers_are_refused():
    with pytest.raises(InputError, match="discrete"):
        hb.controller_state_space(control.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), FS)
    with pytest.raises(InputError, match="1000 Hz"):
        hb.controller_state_space(control.c2d(control.tf([1.0], [1.0, 1.0]), 1e-3), FS)
    with pytest.raises(InputError, match="inputs"):
        hb.controller_state_space((np.zeros((1, 1)), np.zeros((1, 3)), np.zeros((1, 1)), np.zeros((1, 3))), FS)
    with pytest.raises(InputError, match="SOS"):
        hb.controller_state_space(np.ones((2, 5)), FS)


def test_reference_response_is_the_exact_lsim():
    t, acc = _short_ground()
    run = hb.simulate_benchmark(ground=(t, acc), case=2, noise_v=0.0)
    M, C, K = hb.reference_structure(2)
    mi = np.linalg.inv(M)
    a = np.block([[np.zeros((3, 3)), np.eye(3)], [-mi @ K, -mi @ C]])
    b = np.vstack([np.zeros((3, 1)), -np.ones((3, 1))])
    _, y, _ = signal.lsim((a, b, np.hstack([np.eye(3), np.zeros((3, 3))]), np.zeros((3, 1))), acc, t)
    np.testing.assert_allclose(run.reference, y, atol=1e-8 * np.abs(y).max())


def _card_loop(p, t, acc, latency):
    """The benchmark loop written independently, through the simulated card."""
    M, C, K = hb.reference_structure(1)
    mn, cn, kn = (M - np.diag([p.me, 0, 0]), C - np.diag([p.ce, 0, 0]), K - np.diag([p.ke, 0, 0]))
    mi = np.linalg.inv(mn)
    a = np.block([[np.zeros((3, 3)), np.eye(3)], [-mi @ kn, -mi @ cn]])
    b_ground = np.vstack([np.zeros((3, 1)), -(mi @ M @ np.ones((3, 1)))])
    b_force = np.vstack([np.zeros((3, 1)), -mi[:, :1]])
    out = np.hstack([np.eye(3), np.zeros((3, 3))])
    _, x_ground, _ = signal.lsim((a, b_ground, out, np.zeros((3, 1))), acc, t)  # linear between samples
    forced = control.c2d(control.ss(a, b_force, out, np.zeros((3, 1))), T, method="zoh")
    lead = control.ss(control.c2d(control.tf([50.83, 8570.4], [1, 8570.4]), T, method="tustin"))
    pi = control.ss(control.c2d(control.tf([2.0, 95.0], [1.0, 0.0]), T, method="tustin"))
    xf, xl, xp = np.zeros(6), np.zeros(lead.nstates), np.zeros(pi.nstates)
    card = HydraulicCard(params=p, noise_v=0.0, latency=latency)
    card.start_clock(FS, [hy.AI_DISPLACEMENT, hy.AI_FORCE], [], [])
    desired, measured, command = [], [], []
    for k in range(t.size):
        (vx, vf), _, _ = card.read_sample()
        xm, fm = vx * hy.DISPLACEMENT_M_PER_V, vf * hy.FORCE_N_PER_V
        xd = x_ground[k, 0] + (forced.C @ xf)[0]
        r = (lead.C @ xl + lead.D[:, 0] * xd)[0]
        xl = lead.A @ xl + lead.B[:, 0] * xd
        e = r - xm
        u = (pi.C @ xp + pi.D[:, 0] * e)[0]
        xp = pi.A @ xp + pi.B[:, 0] * e
        card.write_analog([hy.AO_COMMAND], [u / hy.DISPLACEMENT_M_PER_V])
        xf = forced.A @ xf + forced.B[:, 0] * fm
        desired.append(xd)
        measured.append(xm)
        command.append(u)
    return np.array(desired), np.array(measured), np.array(command)


@pytest.mark.parametrize("latency", [0, 1])
def test_loop_equals_the_card_driven_by_an_independent_loop(latency):
    t, acc = _short_ground()
    p = HydraulicParams(gain=hy.PACKAGE_GAIN)
    desired, measured, command = _card_loop(p, t, acc, latency)
    run = hb.simulate_benchmark(ground=(t, acc), case=1, params=p, noise_v=0.0, latency=latency,
                                clip_force=True)  # the card's load cell reads at most 4165 N
    assert np.abs(measured).max() > 3e-3 and run.peak_force > hy.RANGE_V * hy.FORCE_N_PER_V  # clipped
    lsb_m = 2 * hy.RANGE_V / 2**hy.CONVERTER_BITS * hy.DISPLACEMENT_M_PER_V
    np.testing.assert_allclose(run.desired, desired, atol=2 * lsb_m)
    np.testing.assert_allclose(run.measured, measured, atol=2 * lsb_m)
    np.testing.assert_allclose(run.command[:-1], command[:-1], atol=2 * lsb_m)  # the D/A codes


def test_a_diverging_controller_is_reported_without_warnings():
    t, acc = _short_ground(1.0)
    unstable = (np.array([[2.0]]), np.array([[1.0, 0.0]]), np.array([[1.0]]), np.array([[0.0, 0.0]]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run = hb.simulate_benchmark((t, acc), unstable, noise_v=0.0)
    assert run.diverged and run.saturated and math.isinf(run.J2)


def test_feedforward_only_controller_runs_open_loop():
    t, acc = _short_ground()
    run = hb.simulate_benchmark((t, acc), np.array([[1.0, 0, 0, 1.0, 0, 0]]), noise_v=0.0)
    np.testing.assert_allclose(run.command, np.floor(run.desired / hy.DISPLACEMENT_M_PER_V
                                                     / (7.6 / 2**18) + 0.5) * (7.6 / 2**18)
                               * hy.DISPLACEMENT_M_PER_V, atol=1e-12)
    assert 0.015 < run.J1 < 0.035  # the plant's own lag: about 25 ms at low frequency


@lru_cache(maxsize=None)
def _published_run(case):
    ground = hb.ground_acceleration(EL_CENTRO, scale=0.4, fs=FS, pad=10.0)
    return hb.simulate_benchmark(ground=ground, case=case, params=HydraulicParams(gain=hy.PACKAGE_GAIN),
                                 histories=False)


TOLERANCE = {"J2": 0.03, "J3": 0.10, "J4": 0.10}
KNOWN = {(3, "J3"): "peak error 9.1 % against 10.2 % with either El Centro record",
         (3, "J4"): "58 % against 49.9 %: J4 moves by 13 points per 0.5 % of damping in case 3"}


@needs_record
@pytest.mark.shared
@pytest.mark.slow
@pytest.mark.parametrize("case", [1, 2, 3, 4])
@pytest.mark.parametrize("name", ["J1", "J2", "J3", "J4"])
def test_sample_controller_reproduces_table_3(case, name, request):
    if (case, name) in KNOWN:
        request.applymarker(pytest.mark.xfail(reason=KNOWN[case, name], strict=True))
    run = _published_run(case)
    published = hb.PUBLISHED[case][name]
    if name == "J1":
        assert abs(run.J1 - published) <= 0.25e-3
    else:
        assert getattr(run, name) == pytest.approx(published, rel=TOLERANCE[name])


@needs_record
@pytest.mark.shared
@pytest.mark.slow
def test_twenty_perturbed_plants_stay_stable_and_within_the_actuator_limits():
    ground = hb.ground_acceleration(EL_CENTRO, scale=0.4, fs=FS, pad=10.0)
    runs = hb.simulate_benchmark(ground=ground, case=1, params=hy.perturbed_plants(20, seed=0), histories=False)
    assert len(runs) == 20
    for run in runs:
        assert not run.diverged
        assert 4.0e-3 < run.J1 < 6.0e-3 and run.J2 < 0.15 and run.J4 < 0.5
        assert run.peak_force < hy.FORCE_LIMIT
        assert run.peak_displacement < hy.STROKE and run.peak_velocity < hy.VELOCITY_LIMIT
    assert len({round(run.J2, 6) for run in runs}) == 20  # each plant its own
