"""Two-delay stability map: curves are exact crossings; counts agree with 1-delay margins."""


import control as ct
import numpy as np
import pytest

from rths_design.errors import InputError
from rths_design.stability import delay_margin
from rths_design.stability.twodelay import crossing_curves, plot_two_delay_map, two_delay_map

L1 = ct.tf([0.3], [1.0, 0.05, 1.0])
L2 = ct.tf([0.2], [1.0, 0.05, 1.0])


def test_curve_points_are_imaginary_roots():
    w = np.linspace(0.5, 1.5, 400)
    curves = crossing_curves(L1, L2, w, tau1_max=8.0, tau2_max=8.0)
    assert curves
    for c in curves:
        for t1, t2, om in c[:: max(1, len(c) // 5)]:
            s = 1j * om
            val = 1 + L1(s) * np.exp(-s * t1) + L2(s) * np.exp(-s * t2)
            assert abs(val) < 1e-9


def test_map_counts_match_single_delay_margins(tmp_path):
    res = two_delay_map(L1, L2, tau1_max=1.0, tau2_max=1.0, n1=6, n2=6, N=20)
    # tau2 = 0 axis: 1 + L2 + L1 e^{-s tau1}, i.e. the open loop L1 / (1 + L2)
    axis = delay_margin(ct.minreal(L1 / (1 + L2), verbose=False))
    for i, t1 in enumerate(res.tau1):
        expect_stable = t1 < axis.tau
        assert (res.unstable[0, i] == 0) == expect_stable, t1
    # diagonal tau1 = tau2: one delay on L1 + L2
    diag = delay_margin(ct.minreal(L1 + L2, verbose=False))
    for k in range(res.tau1.size):
        assert (res.unstable[k, k] == 0) == (res.tau1[k] < diag.tau)
    assert res.unstable.min() == 0 and res.unstable.max() >= 2
    fig = plot_two_delay_map(res, tmp_path / "map.png")
    assert (tmp_path / "map.png").stat().st_size > 1000
    fig.clf()


def test_bad_window():
    with pytest.raises(InputError, match="tau1_max"):
        two_delay_map(L1, L2, tau1_max=0.0, tau2_max=1.0)


def test_realization2_paths_sum_and_diagonal():
    from rths_design.stability.loops import realization2
    from rths_design.workflows.twin_truth import twin_structure

    st, budget = twin_structure()
    loop = realization2(st, rig_floor_mass=budget["plate"] + budget["cart"], cart_mass=budget["cart"],
                        cart=ct.tf([1.0], [1 / (2 * np.pi * 60), 1.0]))
    La, Lb = loop.path_loops()
    w = np.array([3.0, 22.5, 300.0])
    L = loop.open_loop()
    for x in w:
        total = complex(np.asarray(La(1j * x)).squeeze() + np.asarray(Lb(1j * x)).squeeze())
        assert total == pytest.approx(complex(np.asarray(L(1j * x)).squeeze()), rel=1e-10)
    tau = loop.margin().tau
    curves = crossing_curves(La, Lb, np.linspace(22.3, 22.8, 20001), tau1_max=0.02,
                             tau2_max=0.02)
    pts = np.vstack(curves)
    k = np.argmin(np.abs(pts[:, 0] - pts[:, 1]))
    # where the curve meets the diagonal tau1 = tau2 it is the one-delay margin
    assert pts[k, 0] == pytest.approx(tau, rel=1e-3)
