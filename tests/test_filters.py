"""The runtime's second-order sections against scipy.signal (the reference)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import signal

from rths_runtime.dsp import DiscreteModel, FilterError, SosFilter, UnrollError, unroll


def _random_stable_sos(rng, n_sections):
    """Sections with random poles/zeros, poles inside |z| < 0.99, arbitrary gain."""
    rows = []
    for _ in range(n_sections):
        r = rng.uniform(0.0, 0.99)
        th = rng.uniform(0.0, math.pi)
        zr, zth = rng.uniform(0.0, 1.5), rng.uniform(0.0, math.pi)
        g = rng.normal()
        rows.append([g, -2 * g * zr * math.cos(zth), g * zr * zr, 1.0, -2 * r * math.cos(th), r * r])
    return rows


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_sections=st.integers(1, 4), n=st.integers(1, 300))
def test_sos_matches_scipy_sosfilt(seed, n_sections, n):
    rng = np.random.default_rng(seed)
    sos = _random_stable_sos(rng, n_sections)
    x = rng.normal(size=n) * 10.0 ** rng.uniform(-3, 3)
    ref = signal.sosfilt(np.array(sos), x)
    got = np.array(SosFilter(sos).run(x.tolist()))
    scale = max(1.0, float(np.max(np.abs(ref))))
    assert np.max(np.abs(got - ref)) <= 1e-12 * scale


def test_sos_state_layout_matches_scipy_zi():
    rng = np.random.default_rng(1)
    sos = _random_stable_sos(rng, 3)
    x = rng.normal(size=50)
    zi = rng.normal(size=(3, 2))
    ref, zf = signal.sosfilt(np.array(sos), x, zi=zi)
    f = SosFilter(sos)
    f.reset(zi.tolist())
    got = f.run(x.tolist())
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(f.state, zf, rtol=0, atol=1e-12)


def test_sos_dc_gain_matches_scipy():
    sos = _random_stable_sos(np.random.default_rng(2), 2)
    _, h = signal.sosfreqz(np.array(sos), worN=[0.0])
    assert SosFilter(sos).dc_gain() == pytest.approx(h[0].real, rel=1e-12)


@pytest.mark.parametrize("bad, match", [
    ([], "at least one section"),
    ([[1, 0, 0, 1, 0]], "6 coefficients"),
    ([[1, 0, 0, 2, 0, 0]], "a0 == 1"),
    ([[1, float("nan"), 0, 1, 0, 0]], r"sos\[0\]\[1\] must be finite"),
])
def test_sos_refuses_malformed(bad, match):
    with pytest.raises(FilterError, match=match):
        SosFilter(bad)


class _Toy:
    """A readable step over a filter and a model, for the unroller."""

    def __init__(self, sos, model):
        self.f = SosFilter(sos)
        self.m = DiscreteModel(model)
        self.gain = 0.5

    def step(self, x):
        y = self.f.step(x)
        self.m.advance(y, self.gain * x)
        return self.m.output("a") - self.gain * self.m.output("b")


def _toy_model(rng):
    return {"A": (0.3 * rng.normal(size=(3, 3))).tolist(), "B": rng.normal(size=(3, 2)).tolist(),
            "outputs": {k: {"C": rng.normal(size=3).tolist(), "D": rng.normal(size=2).tolist()} for k in "ab"}}


def test_unrolled_step_is_the_plain_step_to_the_bit():
    rng = np.random.default_rng(5)
    sos, model = _random_stable_sos(rng, 2), _toy_model(rng)
    plain, fast = _Toy(sos, model), _Toy(sos, model)
    fn, source = unroll(_Toy.step, {"f": fast.f, "m": fast.m}, {"gain": 0.5})
    assert "self.f" not in source and "self.m" not in source and "0.5 * x" in source
    for x in rng.normal(size=500).tolist():
        assert fn(fast, x) == plain.step(x)
    # the blocks keep their own state: both forms leave them alike
    assert fast.f.state == plain.f.state and fast.m.z == plain.m.z and fast.m.u == plain.m.u


def test_unroll_refuses_a_block_it_cannot_inline():
    class Other(_Toy):
        def step(self, x):
            f = self.f
            return f.step(x)

    rng = np.random.default_rng(6)
    toy = Other(_random_stable_sos(rng, 1), _toy_model(rng))
    with pytest.raises(UnrollError, match="not inlined"):
        unroll(Other.step, {"f": toy.f, "m": toy.m})
