"""The cart's drift filter as a cascade of first-order lags: O(order) products, the same filter as scipy makes it.

The reference is scipy.signal's own state-space form of ``D(s)`` (written
out here from its definition, not from the design code): held input, outputs
read at the held interval's middle, as the runtime reads them.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from rths_design.compensation.mass_path import drift_filter
from rths_runtime.dsp import DiscreteModel

CASES = [(1000.0, 0.2, 7, 3), (4096.0, 0.2, 7, 3), (1000.0, 0.1, 4, 2), (4096.0, 0.05, 7, 3)]


def _polynomials(washout_hz, order, zeros):
    """``D(s) = 1 - L(s) / (s + w)^N``: the numerator is ``(s + w)^N`` without its ``zeros`` lowest terms."""
    den = np.poly([-2 * math.pi * washout_hz] * order)
    num = den.copy()
    num[order + 1 - zeros:] = 0.0
    return {"x": num[:-2], "v": num[:-1], "a": num}, den


def _scipy_half_step(washout_hz, fs, order, zeros):
    """Per output, the discrete system ``u[k] -> y((k + 1/2) T)`` with ``u`` held (scipy's tf2ss and zoh)."""
    nums, den = _polynomials(washout_hz, order, zeros)
    out = {}
    for name, num in nums.items():
        A, B, C, D = signal.tf2ss(num, den)
        Ah, Bh, _, _, _ = signal.cont2discrete((A, B, C, D), 0.5 / fs, method="zoh")
        out[name] = (Ah @ Ah, Ah @ Bh + Bh, C @ Ah, C @ Bh + D)
    return out


def _runtime(d, u):
    m = DiscreteModel(d)
    y = np.empty((len(u), 3))
    for k, uk in enumerate(u):
        m.advance(uk)
        y[k] = m.output("x"), m.output("v"), m.output("a")
    return y


@pytest.mark.parametrize("fs, washout_hz, order, zeros", CASES)
def test_the_cascade_costs_two_products_a_state_and_keeps_its_states_at_the_input_size(fs, washout_hz, order,
                                                                                        zeros):
    d = drift_filter(washout_hz, fs, order, zeros)
    A, B = np.array(d["A"]), np.array(d["B"])
    p = math.exp(-2 * math.pi * washout_hz / fs)
    assert np.count_nonzero(A) == 2 * order - 1 and np.count_nonzero(B) == 1
    assert np.allclose(np.diag(A), p, rtol=1e-15) and np.allclose(np.diag(A, -1), 1 - p, rtol=1e-12)
    assert B[0, 0] == pytest.approx(1 - p, rel=1e-12)
    # unit-DC-gain lags: a unit step keeps every state in [0, 1]
    m = DiscreteModel(d)
    for _ in range(int(20 * fs)):
        m.advance(1.0)
        assert 0.0 <= min(m.z) and max(m.z) <= 1.0 + 1e-12


@pytest.mark.parametrize("fs, washout_hz, order, zeros", CASES)
def test_the_cascade_is_scipys_state_space_filter_in_time(fs, washout_hz, order, zeros):
    d = drift_filter(washout_hz, fs, order, zeros)
    n = int(10 * fs)
    impulse = np.zeros(n)
    impulse[0] = 1.0
    noise = np.random.default_rng(0).standard_normal(n)
    ref = _scipy_half_step(washout_hz, fs, order, zeros)
    for u in (impulse, noise):
        got = _runtime(d, u.tolist())
        for j, name in enumerate("xva"):
            _, want, _ = signal.dlsim((*ref[name], 1.0 / fs), u)
            want = want[:, 0]
            # rounding: the two realizations' coefficients and 10 s of recursion, some 1e-13 of the peak
            assert np.max(np.abs(got[:, j] - want)) <= 1e-10 * np.max(np.abs(want)), name


@pytest.mark.parametrize("fs, washout_hz, order, zeros", CASES)
def test_the_cascade_is_scipys_state_space_filter_in_frequency(fs, washout_hz, order, zeros):
    d = drift_filter(washout_hz, fs, order, zeros)
    A, B = np.array(d["A"]), np.array(d["B"])
    ref = _scipy_half_step(washout_hz, fs, order, zeros)
    f = np.geomspace(0.01, 0.49 * fs, 300)
    z = np.exp(2j * np.pi * f / fs)
    for name, (Ad, Bd, Cd, Dd) in ref.items():
        row = d["outputs"][name]
        C, D = np.array(row["C"]), row["D"][0]
        # the runtime reads C z[k+1] + D u[k]: H(z) = z C (zI - A)^-1 B + D
        got = np.array([zk * C @ np.linalg.solve(zk * np.eye(len(A)) - A, B[:, 0]) + D for zk in z])
        # scipy's realization's resolvent (its dfreqresp goes through a polynomial: a 7-fold pole near z = 1 there
        # is lost to rounding)
        want = np.array([(Cd @ np.linalg.solve(zk * np.eye(len(Ad)) - Ad, Bd))[0, 0] + Dd[0, 0] for zk in z])
        assert np.max(np.abs(got - want)) <= 1e-10 * np.max(np.abs(want)), name
        band = (f > 0.5) & (f < 20.0)  # the test's band: close pointwise, not only near the peak
        assert np.max(np.abs(got[band] / want[band] - 1)) <= 1e-9, name
