"""RTHS loop models: reference reproduction, margins, the paper's R1 shift, feasibility."""

import control as ct
import numpy as np
import pytest

from rths_design.errors import InputError
from rths_design.stability import rightmost_roots
from rths_design.stability.feasibility import cart_demand
from rths_design.stability import (Stories, continuous_equivalent, realization1, realization2,
                                   reference_frf)
from rths_design.workflows.twin_truth import twin_structure

F = np.linspace(0.2, 8.0, 300)
#: The twin's structure and floor-1 budget: the truth these loops are checked against.
ST, BUDGET = twin_structure()
#: Realization 2's weighed masses on the twin: floor 1 with the cart, and the cart (kg).
MASSES = {"rig_floor_mass": BUDGET["plate"] + BUDGET["cart"], "cart_mass": BUDGET["cart"]}


def r1(**kwargs):
    """Realization 1 of the twin's structure."""
    return realization1(ST, **kwargs)


def r2(structure=None, **kwargs):
    """Realization 2 of the twin's structure (or ``structure``) with the twin's weighed masses."""
    return realization2(ST if structure is None else structure, **dict(MASSES, **kwargs))


def _ref_modes(st):
    m = np.diag(st.masses)
    k = np.array([[st.stiffness[0] + st.stiffness[1], -st.stiffness[1]],
                  [-st.stiffness[1], st.stiffness[1]]])
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(m, k)).real)
    return np.sqrt(w2) / (2 * np.pi)


@pytest.mark.parametrize("build", [r1, r2])
def test_ideal_loops_reproduce_the_reference(build):
    st, _ = twin_structure()
    loop = build()
    ref = reference_frf(st, F)
    pred = loop.frf(F, tau=0.0)
    for key in ("floor1", "floor2"):
        np.testing.assert_allclose(pred[key], ref[key], rtol=1e-9)
    freqs = [f for f, _ in loop.modes(0.0)]
    np.testing.assert_allclose(freqs, _ref_modes(st), rtol=2e-3)  # damped vs undamped


def test_realization2_mass_bookkeeping():
    st, budget = twin_structure()
    ref = reference_frf(st, F)["floor1"]
    for mode in ("force", "position"):
        err = {}
        for mc in ("dm", "paper", "none"):
            pred = r2(mass_correction=mc, cart_mode=mode).frf(F, tau=0.0)["floor1"]
            err[mc] = np.max(np.abs(pred - ref)) / np.max(np.abs(ref))
        assert err["dm"] < 1e-9
        assert err["paper"] > 0.5 and err["none"] > 0.1
    # high-frequency loop gains (neutral type): force mode (m_AMD + dm) / (M_r - m_AMD),
    # about 0.7 (docs/stability.md); position mode dm / M_r
    Mr = budget["plate"] + budget["cart"]
    gains = {mode: float(np.asarray(r2(cart_mode=mode).open_loop().D).squeeze())
             for mode in ("force", "position")}
    assert gains["force"] == pytest.approx((budget["cart"] + budget["base"]) / budget["plate"],
                                           rel=1e-9)
    assert gains["position"] == pytest.approx(budget["base"] / Mr, rel=1e-9)
    # a mass compensator with high-frequency gain 1.5 makes the force-mode loop neutral
    assert r2(mass_compensator=1.5).margin().neutral


def test_loop_margin_is_exact_root_of_delta():
    loop = r2()
    res = loop.margin()
    s = 1j * res.omega
    P = np.polyval(np.asarray(loop.P.num[0][0], float), s)
    Q = complex(np.asarray(loop.Q(s)).squeeze())
    assert abs(P + s ** 2 * Q * np.exp(-s * res.tau)) < 1e-9 * abs(P)
    assert 1e-3 < res.tau < 0.05   # a few milliseconds


def test_headroom_subtracts_named_delays():
    base = r2().margin().tau
    loop = r2(delays={"sensor": 0.001, "computation": 0.001})
    assert loop.tau == pytest.approx(0.002)
    assert loop.headroom() == pytest.approx(base - 0.002, rel=1e-12)


def test_realization1_delay_lowers_damping_of_mode_two():
    loop = r1()
    z0 = loop.modes(0.0)[1][1]
    z1 = loop.modes(0.002)[1][1]
    assert z1 < z0
    tau = loop.margin().tau
    f2 = loop.modes(tau)[1]
    assert abs(f2[1]) < 1e-6   # undamped exactly at the margin


def test_realization1_paper_shift_explained_by_shear_overestimate():
    # the paper's second mode at 3.74 Hz (reference 3.58 Hz): a residual delay
    # alone lowers the frequency; an overestimated shear (the top unit's base
    # plate, 0.68 kg, counted in m2) raises it to about 3.73 Hz, and a small
    # residual delay lowers the damping (the higher peak)
    st, budget = twin_structure()
    plain = r1()
    for tau in np.linspace(0.0, plain.margin().tau, 4):
        assert plain.modes(tau)[1][0] < 3.6
    g = (st.masses[1] + budget["base"]) / st.masses[1]
    loop = r1(sensor=g, delays={"actuator": 0.002})
    f2, z2 = loop.modes()[1]
    assert f2 == pytest.approx(3.74, abs=0.05)
    assert z2 < r1(sensor=g).modes(0.0)[1][1]


def test_high_rise_top_and_reference():
    # four-story building: R2 with a three-story numerical top reproduces it
    st = Stories((3.0, 2.5, 2.5, 2.5), (460.0, 600.0, 600.0, 600.0), (1.8, 0.9, 0.9, 0.9))
    Mr = 2.2
    loop = r2(st, rig_floor_mass=Mr)
    ref = reference_frf(st, F)
    pred = loop.frf(F, tau=0.0)
    for key in ref:
        np.testing.assert_allclose(pred[key], ref[key], rtol=1e-8)


def test_discrete_compensator_equivalent():
    dt = 0.001
    Kd = ct.sample_system(ct.tf([1.0, 20.0], [1.0, 40.0]), dt, method="tustin")
    Kc = continuous_equivalent(Kd)
    w = np.array([1.0, 10.0, 60.0])
    ref = ct.tf([1.0, 20.0], [1.0, 40.0])
    np.testing.assert_allclose([complex(np.asarray(Kc(1j * x)).squeeze()) for x in w],
                               [complex(np.asarray(ref(1j * x)).squeeze()) for x in w],
                               rtol=1e-9)


def test_compensated_loop_margin_changes():
    # a lead compensator on the cart raises the margin of an actuator with lag
    G = ct.tf([1.0], [1 / (2 * np.pi * 15), 1.0])
    lag = r2(cart=G).margin().tau
    lead = r2(cart=G, compensator=ct.tf([1 / (2 * np.pi * 15), 1.0],
                                                  [1 / (2 * np.pi * 150), 1.0])).margin().tau
    assert lead > lag


def test_feasibility_scales_linearly(ground_motions_dir):
    from rths_design.io.ground_motion import load_ground_motion
    gm = load_ground_motion(ground_motions_dir /
                            "ImperialValley1940_ElCentro_NS_180_PEER_IELC180.AT2")
    loop = r2(delays={"sensor": 0.001})
    a = cart_demand(loop, gm.acc, gm.dt, scale=0.05)
    b = cart_demand(loop, gm.acc, gm.dt, scale=0.1)
    assert b.stroke == pytest.approx(2 * a.stroke, rel=1e-9)
    assert a.max_scale == pytest.approx(b.max_scale, rel=1e-9)
    at = cart_demand(loop, gm.acc, gm.dt, scale=a.max_scale)
    assert at.stroke <= at.stroke_limit * (1 + 1e-9) and at.voltage <= 10.0 * (1 + 1e-9)
    assert max(at.stroke / at.stroke_limit, at.voltage / 10.0) == pytest.approx(1.0, rel=1e-9)


@pytest.mark.parametrize("mode", ["force", "position"])
def test_feasibility_against_time_simulation(mode):
    # independent check of the stroke: simulate the delay-free corrected loop
    # in state space (python-control forced_response) for a short pulse
    loop = r2(cart_mode=mode)
    dt = 0.002
    t = np.arange(0, 40, dt)
    acc = np.sin(2 * np.pi * 1.0 * t) * np.exp(-((t - 10) / 3) ** 2)
    d = cart_demand(loop, acc, dt, tau=0.0, washout_hz=0.2)
    s = ct.tf("s")
    # the runtime's drift filter from its definition: D = 1 - (21 w^5 s^2 + 7 w^6 s + w^7) / (s + w)^7
    ww = 2 * np.pi * 0.2
    d_den = np.poly([-ww] * 7)
    d_num = d_den - np.array([0, 0, 0, 0, 0, 21 * ww ** 5, 7 * ww ** 6, ww ** 7])
    L = loop.open_loop()
    T = ct.feedback(ct.tf(1, 1), L)  # a1 = (c1 s + k1)/P / (1 + L) ag
    a1_tf = ct.tf([loop.c1, loop.k1], np.asarray(loop.P.num[0][0], float)) * T
    # relative cart acceleration per unit a1: Q / m_AMD, minus 1 in force mode
    rel = ct.tf(loop.Q) / MASSES["cart_mass"] - (1 if mode == "force" else 0)
    xc_tf = rel * a1_tf * ct.tf(d_num[:-2], d_den)  # x = D a_c / s^2
    y = ct.forced_response(ct.ss(ct.minreal(xc_tf, verbose=False)), t, acc).outputs
    assert d.stroke == pytest.approx(np.max(np.abs(y)), rel=2e-2)


@pytest.mark.parametrize("kwargs, match", [
    ({"delays": {"sensr": 0.001}}, "unknown delay name"),
    ({"delays": {"sensor": -0.001}}, "sensor"),
    ({"delays": {"sensor": float("nan")}}, "non-finite"),
    ({"mass_correction": "half"}, "mass_correction"),
    ({"cart": "fast"}, "cart"),
])
def test_bad_loop_input(kwargs, match):
    with pytest.raises(InputError, match=match):
        r2(**kwargs)


@pytest.mark.parametrize("missing", ["structure", "rig_floor_mass", "cart_mass"])
def test_realization2_takes_no_default_for_a_physical_number(missing):
    kwargs = dict(MASSES, structure=ST)
    kwargs[missing] = None
    with pytest.raises(InputError, match=f"^{missing}: Realization 2 needs"):
        realization2(kwargs.pop("structure"), **kwargs)


def test_loops_without_their_parts_are_refused():
    with pytest.raises(InputError, match="structure: Realization 1 needs the reference building"):
        realization1(None)
    with pytest.raises(TypeError):
        realization1()  # noqa: the structure is a required argument
    doc = {"realization": 2, "cart": {}, "fs": 1000.0}
    with pytest.raises(InputError, match="plant: cart_mode='drive' needs the rig's floor 1 and cart drive"):
        realization2(cart_mode="drive", bundle=doc)


def test_runtime_cart_servo_needs_compensation():
    # the runtime's 6 Hz cart servo: Realization 2 is unstable without delay;
    # an inverse compensator with a 100 Hz second-order roll-off restores a
    # margin of a few ms, checked against the spectral abscissa
    from rths_design.stability import cart_servo_tracking

    G = cart_servo_tracking()
    plain = r2(cart=G, cart_mode="position").margin()
    assert plain.rhp_at_zero > 0 and plain.tau == 0.0
    wf = 2 * np.pi * 100.0
    K = ct.tf(G.den[0][0], G.num[0][0]) * ct.tf([wf ** 2], [1, 2 * 0.7 * wf, wf ** 2])
    loop = r2(cart=G, compensator=K, cart_mode="position")
    comp = loop.margin()
    assert comp.rhp_at_zero == 0 and 1e-3 < comp.tau < 1e-2
    a, b = (rightmost_roots(loop.open_loop(), t, count=1, N=40)[0].real
            for t in (0.97 * comp.tau, 1.03 * comp.tau))
    assert a < 0 < b
