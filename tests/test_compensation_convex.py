"""Convex optimal compensators: optimality against the analytic inverse, constraints, data-driven design."""

import math

import numpy as np
import pytest
from scipy import signal

from rths_design.compensation import (
    as_plant, design_convex, design_convex_discrete, design_inverse, kautz_poles, laguerre_poles, residuals,
)
from rths_design.compensation.verify import band_grid
from rths_design.errors import InputError

from _compensation_plants import BAND, FS, actuator, nonminimum_phase, sensor, slow_actuator


def _ctl_eval(tf, f_hz):
    return np.array([complex(tf(2j * math.pi * f)) for f in np.atleast_1d(f_hz)])


@pytest.mark.parametrize("plant, bound", [(actuator, 12.0), (sensor, 12.0), (nonminimum_phase, 30.0),
                                          (slow_actuator, 20.0)])
def test_convex_meets_or_beats_inverse_under_same_bound(plant, bound):
    G, tau = plant()
    X = design_convex(G, tau, BAND, fs=FS, max_hf_gain_db=bound)
    inv = design_inverse(G, tau, BAND, fs=FS, max_hf_gain_db=bound)
    f = band_grid(BAND, 200)
    P = as_plant(G, tau).frequency_response(f)
    worst_convex = np.max(np.abs(X.frf(f) * P - 1))
    worst_inverse = np.max(np.abs(inv.frf(f) * P - 1))
    assert worst_convex <= worst_inverse * (1 + 1e-6)
    assert X.info["reference"]["worst_error"] == pytest.approx(worst_inverse, rel=1e-9)
    # same bound, checked independently with python-control on a dense grid and at infinity
    g = np.abs(_ctl_eval(X.tf, np.geomspace(X.info["hf_start_hz"], 1e5, 3000)))
    assert 20 * np.log10(max(g.max(), X.hf_limit)) <= bound + 1e-4
    assert X.is_stable()
    # DC constraint C(0) G(0) = 1
    assert complex(X.tf(0.0) * G(0.0)) == pytest.approx(1.0, abs=1e-6)


def test_convex_meets_tolerances_where_inverse_does_not():
    G, tau = actuator()
    X = design_convex(G, tau, BAND, fs=FS, max_hf_gain_db=12.0)
    r = X.info["residuals"]
    assert r["gain_db"] < 0.5 and r["phase_deg"] < 3.0 and abs(r["delay_ms"]) < 0.5
    assert X.info["reference"]["phase_deg"] > 3.0  # the analytic inverse misses 3 deg under this bound


def test_weighted_objective_minimizes_least_squares_error():
    G, tau = actuator()
    worst = design_convex(G, tau, BAND, max_hf_gain_db=12.0, objective="worst")
    ls = design_convex(G, tau, BAND, max_hf_gain_db=12.0, objective="weighted")
    f = band_grid(BAND, 200)
    P = as_plant(G, tau).frequency_response(f)

    def sse(C):
        return np.sum(np.abs(C.frf(f) * P - 1) ** 2)

    def wc(C):
        return np.max(np.abs(C.frf(f) * P - 1))

    assert sse(ls) <= sse(worst) * (1 + 1e-6)
    assert wc(worst) <= wc(ls) * (1 + 1e-6)


def test_design_on_measured_frf():
    G, tau = actuator()
    rng = np.random.default_rng(4)
    f = np.linspace(0.1, 12.0, 120)
    H = as_plant(G, tau).frequency_response(f) * (1 + 0.003 * (rng.normal(size=f.size) + 1j * rng.normal(size=f.size)))
    X = design_convex(G, tau, BAND, max_hf_gain_db=12.0, frf=(f, H))
    assert X.info["on"] == "measured FRF"
    inside = f <= BAND[1]
    res = residuals(f[inside], X.frf(f[inside]) * H[inside], BAND)
    assert res.worst_error == pytest.approx(X.info["residuals"]["worst_error"], rel=1e-9)
    assert res.gain_db < 0.5 and res.phase_deg < 3.0


def test_laguerre_and_kautz_bases():
    G, tau = sensor()
    for poles in (laguerre_poles(60.0, 4), kautz_poles(60.0, 0.7, 2)):
        X = design_convex(G, tau, BAND, max_hf_gain_db=12.0, poles=poles)
        assert X.info["poles_from"] == "given"
        # repeated poles are only defined to ~sqrt(eps) as eigenvalues: compare the polynomials
        np.testing.assert_allclose(np.real(np.poly(X.p)), np.real(np.poly(poles)), rtol=1e-6)
        assert X.info["residuals"]["phase_deg"] < 3.0


def test_target_delay_is_easier_than_unity_and_is_kept():
    G, tau = slow_actuator()
    td = 0.005
    unity = design_convex(G, tau, BAND, max_hf_gain_db=12.0)
    delayed = design_convex(G, tau, BAND, max_hf_gain_db=12.0, target_delay=td)
    assert delayed.info["residuals"]["worst_error"] < unity.info["residuals"]["worst_error"]
    f = band_grid(BAND, 200)  # the design's own grid
    H = delayed.frf(f) * as_plant(G, tau).frequency_response(f)
    assert residuals(f, H, BAND, target_delay=td).worst_error == pytest.approx(
        delayed.info["residuals"]["worst_error"], rel=1e-9)
    # relative to unity, the equivalent delay is the target plus the residual one (phase is linear in td)
    assert residuals(f, H, BAND).delay_ms == pytest.approx(
        td * 1e3 + residuals(f, H, BAND, target_delay=td).delay_ms, abs=1e-9)


def test_infeasible_bound_reports_lowest_achievable():
    G, tau = slow_actuator()
    with pytest.raises(InputError, match=r"cannot be met by the convex design with these poles: the lowest "
                                         r"achievable is -?\d+\.\d+ dB \(short by \d+\.\d+ dB\)"):
        design_convex(G, tau, BAND, max_hf_gain_db=-40.0, poles=laguerre_poles(40.0, 3))


def test_discrete_fir_variant_meets_bound_to_nyquist():
    G, tau = sensor()
    D = design_convex_discrete(G, tau, BAND, FS, n_taps=16, max_hf_gain_db=12.0)
    _, h = signal.sosfreqz(D.sos, worN=np.linspace(D.info["hf_start_hz"], FS / 2, 5000), fs=FS)
    assert 20 * np.log10(np.abs(h).max()) <= 12.0 + 1e-3
    r = D.info["residuals"]
    assert r["gain_db"] < 0.5 and r["phase_deg"] < 3.0
    assert D.is_stable() and D.info["structure"] == "FIR"


def test_discrete_iir_variant_with_inverse_poles():
    G, tau = actuator()
    D = design_convex_discrete(G, tau, BAND, FS, poles="inverse", max_hf_gain_db=12.0)
    f = band_grid(BAND, 100)
    H = D.frf(f) * as_plant(G, tau).frequency_response(f)
    assert residuals(f, H, BAND).phase_deg < 3.0
    _, h = signal.sosfreqz(D.sos, worN=[0.0], fs=FS)
    assert abs(h[0] * complex(G(0.0)) - 1) < 1e-6


def _chebyshev_centre_problem():
    """min t s.t. |x - c_k| <= t for three points c_k: the circumcentre of a right triangle, t its half hypotenuse."""
    import cvxpy as cp

    x, t = cp.Variable(2), cp.Variable()
    points = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]])
    return cp.Problem(cp.Minimize(t), [cp.norm(x - c, 2) <= t for c in points]), x, t


def test_solver_ladder_moves_on_when_clarabel_stalls(monkeypatch):
    """A rung that raises (Clarabel's InsufficientProgress) is passed over; the next one's answer is exact."""
    import cvxpy as cp

    from rths_design.compensation import convex

    tried = []
    solve = cp.Problem.solve

    def stalls_first(self, *args, **kwargs):
        tried.append(kwargs)
        if len(tried) == 1:
            raise cp.SolverError("Solver 'CLARABEL' failed.")
        return solve(self, *args, **kwargs)

    monkeypatch.setattr(cp.Problem, "solve", stalls_first)
    prob, x, t = _chebyshev_centre_problem()
    assert convex.solve(prob) == cp.OPTIMAL
    assert tried[1] == dict(solver=cp.CLARABEL, **convex.SOLVER_LADDER[1][1])
    # without equilibration Clarabel stops about 2e-4 from the centre here: the callers check on their own grid
    assert x.value == pytest.approx([2.0, 1.5], abs=1e-3) and t.value == pytest.approx(2.5, abs=1e-3)


def test_solver_ladder_raises_when_every_rung_fails(monkeypatch):
    import cvxpy as cp

    from rths_design.compensation import convex

    def fails(self, *args, **kwargs):
        raise cp.SolverError("failed")

    monkeypatch.setattr(cp.Problem, "solve", fails)
    with pytest.raises(cp.SolverError):
        convex.solve(_chebyshev_centre_problem()[0])
    # a named solver is tried alone
    calls = []
    monkeypatch.setattr(cp.Problem, "solve", lambda self, *a, **k: calls.append(k) or fails(self))
    with pytest.raises(cp.SolverError):
        convex.solve(_chebyshev_centre_problem()[0], "SCS")
    assert calls == [{"solver": "SCS"}]
