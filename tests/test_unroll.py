"""The unroller folds what the bundle's constants decide: a feature left off costs the generated step nothing.

The readable step stays the one source of truth: each generated form is run
against it sample by sample.
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest
from scipy import signal

from rths_design.bundles import build_test_bundle
from rths_design.sysid.building import ShearBuilding
from rths_runtime.bundle import loads_test_bundle
from rths_runtime.bundle.seal import seal
from rths_runtime.dsp import DiscreteModel, SosFilter, UnrollError, unroll
from rths_runtime.loops import Realization2Step
from rths_runtime.twin.params import TwinParams

FS = 1000.0


class _Switch:
    """A readable step with a feature a constant switches on or off, as Realization2Step's force loop."""

    def __init__(self, on):
        self.f = SosFilter([[0.2, 0.3, 0.1, 1.0, -0.5, 0.1]])
        self.g = SosFilter([[0.5, 0.5, 0.0, 1.0, 0.0, 0.0]])
        self.m = DiscreteModel({"A": [[0.9, 0.0], [0.1, 0.8]], "B": [[1.0], [0.0]],
                                "outputs": {"y": {"C": [1.0, 0.0], "D": [0.0]}}})
        self.on = on
        self.k = 0.0 if not on else 2.0
        self.last = 0.0

    def step(self, x):
        y = self.f.step(x)
        self.m.advance(y)
        out = self.m.output("y")
        if self.on:
            extra = self.g.step(out)
            self.last = out
        else:
            extra = 0.0
        fb = self.k * self.last + 1.0 * out
        return (out + extra if self.on else out) + fb


def _blocks(s):
    return {"f": s.f, "g": s.g, "m": s.m}


@pytest.mark.parametrize("on", [False, True])
def test_a_branch_the_constants_decide_is_folded_and_equals_the_readable_step(on):
    plain, fast = _Switch(on), _Switch(on)
    fn, source = unroll(_Switch.step, _blocks(fast), {"on": on, "k": fast.k})
    assert "self.f" not in source and "self.m" not in source and " if " not in source.split('"""')[2]
    if not on:
        # the feature's filter is neither run nor bound, its zero gain multiplies nothing, 1.0 * out is out
        assert "_g_" not in source and "self.last" not in source and "0.0 *" not in source
        assert "1.0 * out" not in source
    else:
        assert "_g_s" in source and "2.0 * self.last" in source
    rng = np.random.default_rng(3)
    for x in rng.normal(size=300).tolist():
        assert fn(fast, x) == plain.step(x)
    assert fast.f.state == plain.f.state and fast.g.state == plain.g.state and fast.m.z == plain.m.z


def test_a_block_under_a_test_the_constants_do_not_decide_is_refused():
    class Live(_Switch):
        def step(self, x):
            if x > 0:
                return self.f.step(x)
            return x

    s = Live(True)
    with pytest.raises(UnrollError, match="compound statement"):
        unroll(Live.step, _blocks(s), {"k": 2.0})


_CALLS = []


def _record(x):
    _CALLS.append(x)
    return x


def test_a_zero_product_with_a_call_keeps_the_call():
    class Side(_Switch):
        def step(self, x):
            return x + self.k * _record(x)

    s = Side(False)
    fn, source = unroll(Side.step, _blocks(s), {"k": 0.0})
    assert "0.0 * _record(x)" in source
    _CALLS.clear()
    assert fn(s, 1.5) == 1.5 and _CALLS == [1.5]


def _r2_document():
    p = TwinParams()
    m1, m2 = p.full_floor_masses()
    b = ShearBuilding([m1, m2], [p.k1, p.k2], [p.c1, p.c2])
    sos = signal.butter(4, 60.0, fs=FS, output="sos").tolist()
    entry = {"sos": sos, "input": {"name": "floor1_acc", "unit": "m/s^2"},
             "output": {"name": "floor1_acc", "unit": "m/s^2"}}
    return build_test_bundle(2, b, 1, FS, delays={"sensor": 0.0045},
                             compensators={"floor1_acc": dict(entry), "mass": dict(entry)},
                             rig_floor_mass=p.plate_mass, cart_mass=p.cart_mass)


@pytest.fixture(scope="module")
def r2_document():
    return _r2_document()


def _run_both(bundle, n=2000, seed=4):
    fast, plain = Realization2Step(bundle), Realization2Step(bundle, unrolled=False)
    rng = np.random.default_rng(seed)
    for a1, v, x, ac in (0.2 * rng.standard_normal((n, 4))).tolist():
        assert fast.step(a1, v, x, ac) == pytest.approx(plain.step(a1, v, x, ac), rel=1e-12, abs=1e-15)
        assert (fast.f_cmd, fast.energy, fast.a2) == pytest.approx((plain.f_cmd, plain.energy, plain.a2),
                                                                   rel=1e-12, abs=1e-18)
    return fast


def test_r2_step_without_the_force_loop_has_no_force_loop_code(r2_document):
    bundle = loads_test_bundle(json.dumps(r2_document))
    assert bundle.cart.get("force_loop") is None
    fast = _run_both(bundle)
    body = fast.source.split('"""')[2]
    for name in ("force_ref", "force_comp", "a_cart", "x_plan1", "x_plan2", "m_amd", "lag"):
        assert name not in body, name
    assert "0.0 *" not in body and "1.0 *" not in body and " if " not in body
    assert "f_meas = f_expected = f_corr = 0.0" in body and "x_ref = x_plan" in body
    # the drift filter's cascade: two products a state, not a dense 7 x 7 update
    advance = [line for line in body.splitlines() if line.strip().startswith("_drift_n")]
    assert len(advance) == 7 and all(line.count("*") <= 2 for line in advance)


def test_a_bundle_with_a_dense_drift_filter_still_loads_and_runs_alike(r2_document):
    # bundles written before the drift filter became a cascade carry a dense realization of the same D(s):
    # the schema is unchanged, so they load; their step is the same filter (to rounding), only slower
    doc = copy.deepcopy(r2_document)
    drift = doc["cart"]["drift"]
    A, B = np.array(drift["A"]), np.array(drift["B"])
    rng = np.random.default_rng(7)
    T = np.linalg.qr(rng.normal(size=A.shape))[0] @ np.diag(rng.uniform(0.5, 2.0, A.shape[0]))  # a dense basis
    Ti = np.linalg.inv(T)
    drift["A"], drift["B"] = (T @ A @ Ti).tolist(), (T @ B).tolist()
    for row in drift["outputs"].values():
        row["C"] = (np.array(row["C"]) @ Ti).tolist()
    dense = loads_test_bundle(json.dumps(seal(doc)))
    chain = loads_test_bundle(json.dumps(r2_document))
    fast_dense = _run_both(dense, n=500)
    assert sum(line.strip().startswith("_drift_n") for line in fast_dense.source.splitlines()) == 7
    a, b = Realization2Step(dense), Realization2Step(chain)
    xs = []
    for a1 in (0.05 * np.sin(2 * math.pi * 1.5 * np.arange(5000) / FS)).tolist():
        xs.append((a.step(a1), b.step(a1)))
    got = np.array(xs)  # (sample, realization, x_ref / volts)
    scale = np.max(np.abs(got[:, 1]), axis=0)
    assert np.all(np.max(np.abs(got[:, 0] - got[:, 1]), axis=0) <= 1e-9 * scale)
