"""Exact delay margins: known answers, neutral loops, MIMO, discrete, random cross-checks."""

import math

import control as ct
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.optimize import brentq

from rths_design.errors import InputError
from rths_design.stability import (delay_margin, discrete_delay_margin, psi, rightmost_roots,
                                   sample_loop, spectral_abscissa)

# m x'' + c x' + kn x + ke x(t - tau) = 0 with (1, 0.05, 1, 0.3), from the issue
SDOF = ct.tf([0.3], [1.0, 0.05, 1.0])
SDOF_MARGIN = 0.1676821
SDOF_INTERVALS = [(3.580, 5.690), (11.074, 11.212)]
# x' = A x + Ad x(t - h): det(sI - A - Ad z) = det(sI - A) det(I + L z), L = -(sI - A)^-1 Ad
A2 = np.array([[-2.0, 0.0], [0.0, -0.9]])
AD2 = np.array([[-1.0, 0.0], [-1.0, -1.0]])
MIMO = ct.ss(A2, -AD2, np.eye(2), np.zeros((2, 2)))
MIMO_MARGIN = 6.1725813712


def test_sdof_known_margin_and_intervals():
    res = delay_margin(SDOF)
    # the value is rounded to 7 decimals: match it to half a unit in the
    # last place, and the closed form (quadratic in w^2) to 1e-12 relative
    assert res.tau == pytest.approx(SDOF_MARGIN, abs=5e-8)
    m, c, kn, ke = 1.0, 0.05, 1.0, 0.3
    b, q = c ** 2 / m ** 2 - 2 * kn / m, (kn ** 2 - ke ** 2) / m ** 2
    w = math.sqrt((-b + math.sqrt(b * b - 4 * q)) / 2)
    phase = np.angle(-ke / (kn - m * w ** 2 + 1j * c * w)) % (2 * math.pi)
    assert res.omega == pytest.approx(w, rel=1e-12)
    assert res.tau == pytest.approx(phase / w, rel=1e-12)
    assert not res.neutral and res.rhp_at_zero == 0
    assert res.stable_intervals[0] == (0.0, res.tau)
    later = res.stable_intervals[1:]
    assert len(later) == 2
    for (lo, hi), (lo_ref, hi_ref) in zip(later, SDOF_INTERVALS):
        assert lo == pytest.approx(lo_ref, abs=5e-4)
        assert hi == pytest.approx(hi_ref, abs=5e-4)


def test_sdof_crossing_is_a_root_of_the_quasi_polynomial():
    res = delay_margin(SDOF)
    s = 1j * res.omega
    assert abs(s ** 2 + 0.05 * s + 1.0 + 0.3 * np.exp(-s * res.tau)) < 1e-12


def test_mimo_known_margin():
    res = delay_margin(MIMO)
    assert res.tau == pytest.approx(MIMO_MARGIN, rel=1e-10)
    # the root at j omega solves det(sI - A - Ad e^{-s h}) = 0
    s = 1j * res.omega
    assert abs(np.linalg.det(s * np.eye(2) - A2 - AD2 * np.exp(-s * res.tau))) < 1e-10


def test_stability_switches_match_spectral_abscissa():
    res = delay_margin(SDOF)
    probes = [0.05, 0.17, 2.0, 4.5, 8.0, 11.14, 11.5]
    sa = spectral_abscissa(SDOF, probes, N=40)
    for tau, a in zip(probes, sa):
        inside = any(lo < tau < hi for lo, hi in res.stable_intervals)
        assert (a < 0) == inside, (tau, a)


def test_delay_independent_stability():
    res = delay_margin(ct.tf([0.5], [1.0, 1.0]))  # |L| < 1 everywhere
    assert res.tau == math.inf and res.delay_independent
    assert res.stable_intervals == [(0.0, math.inf)]


def test_unstable_at_zero_real_root_never_stabilized():
    # s^2 + 0.1 s - 0.5 + 0 * ...: closed loop s^2 + 0.1 s + 1 - 1.5 has one real RHP root
    L = ct.tf([-1.5], [1.0, 0.1, 1.0])
    res = delay_margin(L)
    assert res.rhp_at_zero == 1 and res.tau == 0.0 and res.stable_intervals == []
    assert np.all(spectral_abscissa(L, [0.5, 2.0], N=30) > 0)


def test_unstable_at_zero_with_stabilizing_interval():
    # s^2 - 0.2 s + 1 + k e^{-s tau}: two RHP roots at tau = 0; delay stabilizes
    L = ct.tf([0.5], [1.0, -0.2, 1.0])
    res = delay_margin(L)
    assert res.rhp_at_zero == 2 and res.tau == 0.0
    assert res.stable_intervals, "delay should stabilize this loop on an interval"
    lo, hi = res.stable_intervals[0]
    mid = 0.5 * (lo + hi)
    assert spectral_abscissa(L, [mid], N=40)[0] < 0
    assert spectral_abscissa(L, [0.5 * lo], N=40)[0] > 0


def test_neutral_above_one_every_delay_unstable():
    L = ct.tf([1.2, 0.0, 1.0], [1.0, 0.4, 2.0])
    res = delay_margin(L)
    assert res.neutral and res.tau == 0.0 and res.gain_inf == pytest.approx(1.2)
    # roots of the neutral chain sit near Re s = ln(1.2) / tau > 0
    tau = 0.05
    roots = rightmost_roots(L, tau, count=3, N=60)
    assert roots[0].real == pytest.approx(math.log(1.2) / tau, rel=0.05)


def test_neutral_exactly_one_is_neutral():
    res = delay_margin(ct.tf([1.0, -1.0], [1.0, 1.0]))  # all-pass, |L| = 1
    assert res.neutral and res.tau == 0.0


def test_neutral_below_one_finite_crossings():
    L = ct.tf([0.5, 0.0, 3.0], [1.0, 0.4, 2.0])
    res = delay_margin(L)
    assert not res.neutral and 0 < res.tau < math.inf
    before, after = spectral_abscissa(L, [0.99 * res.tau, 1.01 * res.tau], N=40)
    assert before < 0 < after


def _freqresp(sys, w):
    """``L(j w)`` of a SISO state space, vectorized over ``w``."""
    A, B, C, D = (np.asarray(x, float) for x in (sys.A, sys.B, sys.C, sys.D))
    M = 1j * w[:, None, None] * np.eye(A.shape[0]) - A
    return (C @ np.linalg.solve(M, np.broadcast_to(B, (w.size,) + B.shape)))[:, 0, 0] + D[0, 0]


def _grid_crossings(sys, wmax=1e3, n=100001):
    """Independent truth: sign changes of |L(jw)| - 1 on a dense log grid + brentq."""
    w = np.logspace(-3, np.log10(wmax), n)
    g = np.abs(_freqresp(sys, w)) - 1.0
    out = []
    for i in np.flatnonzero(np.sign(g[:-1]) != np.sign(g[1:])):
        f = lambda x: abs(_freqresp(sys, np.array([x]))[0]) - 1.0
        out.append(brentq(f, w[i], w[i + 1], xtol=1e-14))
    return np.array(out)


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_random_siso_against_spectral_and_grid(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 7))
    sys = ct.rss(n, 1, 1, strictly_proper=bool(rng.integers(0, 2)))
    # random gain so |L| crosses 1, kept below the neutral limit
    sys = sys * float(rng.uniform(0.5, 5.0))
    if abs(sys.D[0, 0]) >= 0.9:
        sys = ct.ss(sys.A, sys.B, sys.C, 0.5 * np.sign(sys.D[0, 0]))
    if abs(1 + sys.D[0, 0]) < 1e-3:
        return
    res = delay_margin(sys)
    grid = _grid_crossings(sys)
    assert len(res.frequencies) == len(grid)
    np.testing.assert_allclose(res.frequencies, grid, rtol=1e-8)
    if res.rhp_at_zero == 0 and math.isfinite(res.tau) and res.tau > 1e-3:
        a, b = spectral_abscissa(sys, [0.98 * res.tau, 1.02 * res.tau], N=40)
        assert a < 0 < b


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_random_mimo_against_spectral(seed):
    rng = np.random.default_rng(seed)
    A = -np.diag(rng.uniform(0.5, 3.0, 3)) + 0.5 * rng.standard_normal((3, 3))
    if np.max(np.linalg.eigvals(A).real) > -0.1:
        A -= (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(3)
    B = rng.standard_normal((3, 2))
    C = rng.standard_normal((2, 3))
    D = 0.3 * rng.standard_normal((2, 2)) if seed % 2 else np.zeros((2, 2))
    sys = ct.ss(A, B, C, D)
    if abs(np.linalg.det(np.eye(2) + D)) < 1e-2 or max(abs(np.linalg.eigvals(D))) > 0.9:
        return
    res = delay_margin(sys)
    if res.rhp_at_zero == 0 and math.isfinite(res.tau) and res.tau > 1e-3:
        a, b = spectral_abscissa(sys, [0.98 * res.tau, 1.02 * res.tau], N=40)
        assert a < 0 < b
        s = 1j * res.omega
        det = np.linalg.det(np.eye(2) + sys(s) * np.exp(-s * res.tau))
        assert abs(det) < 1e-8
    elif res.rhp_at_zero == 0 and res.tau == math.inf:
        assert np.all(spectral_abscissa(sys, [0.5, 2.0, 10.0], N=40) < 0)


def test_discrete_margin_integer_delays_by_direct_poles():
    dt = 0.01
    Ld = sample_loop(SDOF, dt, computation_delay=0)
    res = discrete_delay_margin(Ld)
    # the ZOH adds about dt / 2 of delay to the continuous margin
    assert res.seconds == pytest.approx(SDOF_MARGIN - dt / 2, abs=1e-3)

    def stable(d):
        Ldd = Ld * ct.tf([1.0], [1.0] + [0.0] * d, dt) if d else Ld
        return bool(np.all(np.abs(ct.feedback(Ldd, 1).poles()) < 1.0))

    k = res.max_samples
    assert all(stable(d) for d in (0, k - 1, k)) and not stable(k + 1)


def test_sample_loop_computation_delay_counts():
    dt = 0.01
    a = discrete_delay_margin(sample_loop(SDOF, dt, computation_delay=0))
    b = discrete_delay_margin(sample_loop(SDOF, dt, computation_delay=2))
    assert b.samples == pytest.approx(a.samples - 2, abs=1e-6)


def test_psi_of_margin():
    res = delay_margin(SDOF)
    p = psi(res.tau)
    assert p.value == pytest.approx(math.log10(SDOF_MARGIN * 1e3), rel=1e-7)
    assert p.sensitivity == "low"
    assert psi(0.005).sensitivity == "high"
    assert psi(0.0).sensitivity == "unstable"
    assert psi(math.inf).sensitivity == "insensitive"


@pytest.mark.parametrize("bad, match", [
    (ct.tf([1.0, 0.0, 0.0], [1.0, 1.0]), "improper"),
    (ct.tf([-1.0, 0.0], [1.0, 1.0]), "algebraic loop"),
    (ct.tf([float("nan")], [1.0, 1.0]), "non-finite"),
    (np.eye(2), "expected a python-control"),
])
def test_bad_loops_raise_one_line(bad, match):
    with pytest.raises(InputError, match=match) as err:
        delay_margin(bad)
    assert "\n" not in str(err.value)


def test_bad_tau_max():
    with pytest.raises(InputError, match="tau_max"):
        delay_margin(SDOF, tau_max=-1.0)


def _independent_first_crossing_delay(L, w_lo=1e-1, w_hi=1e4, n=200_000):
    """Smallest crossing delay from a dense grid of |L(jw)| - 1 refined by brentq (reference only)."""
    from scipy.optimize import brentq

    w = np.logspace(np.log10(w_lo), np.log10(w_hi), n)
    g = np.abs(np.squeeze(L(1j * w))) - 1.0
    taus = []
    for i in np.flatnonzero(np.diff(np.sign(g))):
        wc = brentq(lambda x: abs(np.squeeze(L(1j * x))) - 1.0, w[i], w[i + 1], xtol=1e-14)
        taus.append(((np.pi + np.angle(np.squeeze(L(1j * wc)))) % (2 * np.pi)) / wc)
    return min(taus)


@pytest.mark.parametrize("max_hf_gain_db, kwargs", [
    (30, {"cart_mode": "position"}),
    (40, {"cart_mode": "position"}),
    (30, {"cart_mode": "position", "mass_correction": -0.65}),
    (30, {}),
])
def test_margin_of_non_minimal_compensated_loops(max_hf_gain_db, kwargs):
    """Regression: an inverse compensator cancelling the cart servo's poles makes the
    realization non-minimal; crossings from the factored form alone were off by up to
    15 % in |L| and overstated the margin (6.34 ms reported for a true 3.84 ms)."""
    from rths_design.compensation import design_inverse
    from rths_design.stability import cart_servo_tracking, realization2
    from rths_design.workflows.twin_truth import twin_structure

    st, budget = twin_structure()
    G = cart_servo_tracking()
    C = design_inverse(G, 1.5e-3, (0, 10), fs=1000.0, max_hf_gain_db=max_hf_gain_db)
    L = realization2(st, rig_floor_mass=budget["plate"] + budget["cart"], cart_mass=budget["cart"], cart=G,
                     compensator=C.tf, **kwargs).open_loop()
    m = delay_margin(L)
    assert abs(np.squeeze(L(1j * m.omega))) == pytest.approx(1.0, abs=1e-9)
    assert m.tau == pytest.approx(_independent_first_crossing_delay(L), rel=1e-9)
