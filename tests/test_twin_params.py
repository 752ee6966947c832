"""Twin parameters: derivation of the story units, eigen-analysis, variation."""

import dataclasses
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.signal
from hypothesis import given, settings
from hypothesis import strategies as st

from rths_runtime.twin import TwinCard, TwinError, TwinParams
from rths_runtime.twin.model import discretize_zoh
from rths_runtime.twin.params import MAX_VARIATION, VARIATION_WEIGHTS
from rths_runtime.twin.structure import assemble_mechanics


def _undamped_hz(mass, stiff):
    w2 = scipy.linalg.eigh(stiff, mass, eigvals_only=True)
    return np.sqrt(w2[w2 > 1e-9]) / (2 * np.pi)


def test_defaults_reproduce_paper_frequencies():
    p = TwinParams()
    full = p.structure("full").modes()
    top = p.structure("top").modes()
    np.testing.assert_allclose(full.undamped, [1.32, 3.58], rtol=1e-12)
    np.testing.assert_allclose(top.undamped, [2.47], rtol=1e-12)
    # damped natural frequencies |lambda| differ from the undamped ones by O(zeta^2)
    np.testing.assert_allclose(full.frequencies, [1.32, 3.58], rtol=1e-3)
    np.testing.assert_allclose(full.damping[0], TwinParams().zeta_full1, rtol=1e-6)
    np.testing.assert_allclose(top.damping, [TwinParams().zeta_top], rtol=1e-9)
    assert np.all((full.damping > 0.01) & (full.damping < 0.02))  # light damping, 1-2 %
    assert 0.01 <= full.damping[1] <= 0.025


def test_derived_masses_match_design_figures():
    p = TwinParams()
    m1, m2 = p.full_floor_masses()
    assert m2 / m1 == pytest.approx(0.786, abs=5e-4)
    assert p.cart_mass == pytest.approx(0.65)
    # (m_AMD + dm) / m1_rig: R2's high-frequency loop gain, about 0.7 (docs/stability.md)
    assert (p.cart_mass + p.base_mass) / p.plate_mass == pytest.approx(0.72, abs=0.005)
    # independent check of the closed form: full eigenvalues from the matrices
    np.testing.assert_allclose(_undamped_hz(np.diag([m1, m2]),
                                            np.array([[p.k1 + p.k2, -p.k2], [-p.k2, p.k2]])),
                               [1.32, 3.58], rtol=1e-10)


@settings(max_examples=40, deadline=None)
@given(f1=st.floats(0.8, 2.0), ratio=st.floats(2.6, 4.0), base=st.floats(0.3, 1.5), cart=st.floats(0.2, 1.0))
def test_overridden_targets_give_consistent_parameters(f1, ratio, base, cart):
    f2 = f1 * ratio
    # pick f_top so that mu = 0.75: w1^2 + w2^2 = a + 1.75 b, a b = w1^2 w2^2
    w1s, w2s = (2 * math.pi * f1) ** 2, (2 * math.pi * f2) ** 2
    s, prod = w1s + w2s, w1s * w2s
    b = (s + math.sqrt(s * s - 4 * 1.75 * prod)) / (2 * 1.75)
    f_top = math.sqrt(b) / (2 * math.pi)
    try:
        p = TwinParams().with_targets(f_full=(f1, f2), f_top=f_top, base_mass=base, cart_mass=cart)
    except TwinError as exc:
        assert "plate" in str(exc)  # only a non-positive floor plate may be refused here
        assert 0.75 * base / 0.25 - cart <= 0
        return
    np.testing.assert_allclose(p.structure("full").modes().undamped, [f1, f2], rtol=1e-9)
    np.testing.assert_allclose(p.structure("top").modes().undamped, [f_top], rtol=1e-9)


def test_impossible_targets_are_refused_with_the_parameter_name():
    with pytest.raises(TwinError, match="f_full"):
        TwinParams(f_full=(1.32, 3.58), f_top=1.0)
    with pytest.raises(TwinError, match="stage_mass"):
        TwinParams(stage_mass=-1.0)
    with pytest.raises(TwinError, match="accel_bandwidth"):
        TwinParams(accel_bandwidth=(50.0, 50.0))
    with pytest.raises(TwinError, match="config"):
        TwinParams().structure("roof")


@pytest.mark.parametrize("config", ["full", "top", "bottom"])
def test_modes_match_scipy_state_space_eigenvalues(config):
    s = TwinParams().structure(config)
    n = len(s.dofs)
    a = np.block([[np.zeros((n, n)), np.eye(n)],
                  [-np.linalg.solve(s.M, s.K), -np.linalg.solve(s.M, s.C)]])
    lam = scipy.linalg.eigvals(a)
    lam = lam[lam.imag > 1e-9]
    lam = lam[np.argsort(np.abs(lam))]
    modes = s.modes()
    np.testing.assert_allclose(modes.frequencies, np.abs(lam) / (2 * np.pi), rtol=1e-10)
    np.testing.assert_allclose(modes.damping, -lam.real / np.abs(lam), rtol=1e-8)


def test_full_mode_shapes_are_eigenvectors():
    s = TwinParams().structure("full")
    modes = s.modes()
    for j, f in enumerate(modes.undamped):
        w2 = (2 * np.pi * f) ** 2
        phi = np.linalg.solve(s.M, s.K) @ modes.shapes[:, j]
        # lightly damped: complex shapes are real to O(zeta)
        np.testing.assert_allclose(phi, w2 * modes.shapes[:, j], atol=0.05 * w2)
    assert modes.shapes[0, 0] * modes.shapes[1, 0] > 0  # first mode: floors in phase
    assert modes.shapes[0, 1] * modes.shapes[1, 1] < 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_variation_stays_within_stated_ranges(seed):
    nominal = TwinParams()
    card = TwinCard("full", seed=seed, variation=0.1)
    varied = card.params
    changed = 0
    for name, weight in VARIATION_WEIGHTS.items():
        a, b = np.atleast_1d(getattr(nominal, name)), np.atleast_1d(getattr(varied, name))
        assert np.all(np.abs(b / a - 1) <= weight * 0.1 + 1e-12), name
        changed += int(np.any(b != a))
    assert changed == len(VARIATION_WEIGHTS)
    # eigen-analysis follows the varied masses and stiffnesses
    m1, m2 = varied.full_floor_masses()
    ref = _undamped_hz(np.diag([m1, m2]), np.array([[varied.k1 + varied.k2, -varied.k2],
                                                    [-varied.k2, varied.k2]]))
    np.testing.assert_allclose(card.true_modes().undamped, ref, rtol=1e-10)
    assert not np.allclose(ref, [1.32, 3.58], rtol=1e-4)


def test_variation_is_seeded():
    a = TwinCard("top", seed=7, variation=0.05).params
    b = TwinCard("top", seed=7, variation=0.05).params
    c = TwinCard("top", seed=8, variation=0.05).params
    assert a == b
    assert a != c
    with pytest.raises(TwinError, match="variation"):
        TwinCard("top", variation=MAX_VARIATION + 0.1)


def test_assembled_mechanics_locked_and_free_carts():
    p = TwinParams(added_mass=0.68)
    dofs, mass, _, _ = assemble_mechanics(p, "bottom")
    assert dofs == ["table", "floor1", "cart1"]
    # total mass on the floor coordinate is floor body + free cart
    assert mass[1, 1] == pytest.approx(p.plate_mass + 0.68 + p.cart_mass)
    dofs, mass, _, _ = assemble_mechanics(p, "full")
    assert mass[1, 1] == pytest.approx(sum(p.full_floor_masses()) - mass[2, 2])
    assert dataclasses.replace(p, k1=500.0).k1 == 500.0


def test_zoh_matches_scipy():
    rng = np.random.default_rng(3)
    rng.standard_normal((7, 7))  # keeps the draws below as they were
    a = rng.standard_normal((5, 5)) - 3 * np.eye(5)
    b = rng.standard_normal((5, 2))
    ad, bd = discretize_zoh(a, b, 1e-3)
    ref = scipy.signal.cont2discrete((a, b, np.eye(5), np.zeros((5, 2))), 1e-3, method="zoh")
    np.testing.assert_allclose(ad, ref[0], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(bd, ref[1], rtol=1e-10, atol=1e-16)
