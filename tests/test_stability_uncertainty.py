"""Worst-case margins: stages find known minima; executors (threads, processes, Dask)."""

import concurrent.futures as cf
import math

import numpy as np
import pytest

from rths_design.errors import InputError
from rths_design.stability.uncertainty import Realization2Headroom, worst_case
from rths_design.workflows.twin_truth import twin_realization2_headroom, twin_structure

#: The nominal twin's Realization 2 loop, ideal cart and sensor, no delay.
realization2_headroom = twin_realization2_headroom()
ST, BUDGET = twin_structure()
MASSES = {"rig_floor_mass": BUDGET["plate"] + BUDGET["cart"], "cart_mass": BUDGET["cart"]}


def bowl(p):
    """Known interior minimum -1 at (0.3, -0.2)."""
    return (p["x"] - 0.3) ** 2 + (p["y"] + 0.2) ** 2 - 1.0


def saddle_corner(p):
    """On [-1, 1]^2 the minimum -1.1 is at the vertex (1, 1) only ((-1, -1) gives -0.9)."""
    return -(p["x"] * p["y"]) - 0.1 * p["x"]


def test_local_stage_finds_interior_minimum():
    with cf.ThreadPoolExecutor(2) as ex:
        res = worst_case({"x": (-1, 1), "y": (-1, 1)}, bowl, grid=4, samples=50, executor=ex)
    assert res.value == pytest.approx(-1.0, abs=1e-8)
    assert res.params["x"] == pytest.approx(0.3, abs=1e-3)
    assert res.params["y"] == pytest.approx(-0.2, abs=1e-3)
    assert res.stages["grid"] > res.value           # the grid alone misses it
    assert res.samples.size == 50 and "0.5" in res.quantiles


def test_vertex_minimum_beats_monte_carlo():
    with cf.ThreadPoolExecutor(2) as ex:
        res = worst_case({"x": (-1, 1), "y": (-1, 1)}, saddle_corner, grid=3, samples=30,
                         executor=ex, local=False)
    assert res.value == pytest.approx(-1.1)
    assert res.params == {"x": 1.0, "y": 1.0}
    assert res.stages["monte_carlo"] > res.stages["vertices"]


def test_realization2_worst_case_on_process_pool():
    ranges = {"k1": (420.0, 500.0), "sensor": (0.0, 0.001)}
    res = worst_case(ranges, realization2_headroom, grid=3, local=False)   # default: local process pool
    direct = min(realization2_headroom({"k1": k, "sensor": 0.001}) for k in (420.0, 460.0, 500.0))
    assert res.value == pytest.approx(direct, rel=1e-12)
    assert res.params["sensor"] == 0.001


def test_dask_local_cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, processes=False, dashboard_address=None) as cl, \
            distributed.Client(cl) as client:
        res = worst_case({"x": (-1, 1), "y": (-1, 1)}, bowl, grid=3, client=client,
                         local=False, chunk=2)
    assert res.value == pytest.approx(min(bowl({"x": x, "y": y})
                                          for x in (-1, 0, 1) for y in (-1, 0, 1)))


@pytest.mark.parametrize("ranges, match", [
    ({}, "at least one"),
    ({"x": (1.0, 0.0)}, "lo <= hi"),
    ({"x": (0.0, float("inf"))}, "non-finite"),
])
def test_bad_ranges(ranges, match):
    with pytest.raises(InputError, match=match):
        worst_case(ranges, bowl)


def test_unknown_r2_parameter():
    with pytest.raises(InputError, match="unknown parameter"):
        realization2_headroom({"k3": 1.0})


def test_the_headroom_takes_no_default_for_a_physical_number():
    with pytest.raises(InputError, match="structure: the Realization 2 headroom needs the reference building"):
        Realization2Headroom(None, **MASSES)
    with pytest.raises(InputError, match="cart_mass: the Realization 2 headroom needs it"):
        Realization2Headroom(ST, rig_floor_mass=MASSES["rig_floor_mass"])({"k1": 460.0})
    # an uncertain mass is a mass given
    partial = Realization2Headroom(ST, rig_floor_mass=MASSES["rig_floor_mass"])
    assert partial({"cart_mass": MASSES["cart_mass"]}) == realization2_headroom({})


@pytest.mark.parametrize("extra", [{}, {"cart_mode": "position"},
                                   {"mass_compensator": 0.8, "mass_correction": "paper"}])
def test_polynomial_fast_path_equals_loop_model(extra):
    import control as ct

    from rths_design.stability import realization2

    st = ST
    objective = Realization2Headroom(st, compensator=ct.tf([0.01, 1.0], [0.002, 1.0]),
                                     delays={"computation": 0.001}, **MASSES, **extra)
    rng = np.random.default_rng(0)
    for _ in range(4):
        p = {"k1": rng.uniform(420, 500), "m2": rng.uniform(2.3, 2.7),
             "cart_hz": rng.uniform(40, 150), "sensor": rng.uniform(0, 0.001)}
        fast = objective(p)
        wc = 2 * math.pi * p["cart_hz"]
        loop = realization2(type(st)((st.masses[0], p["m2"]), (p["k1"], st.stiffness[1]),
                                     st.damping),
                            cart=ct.tf([wc], [1, wc]),
                            compensator=ct.tf([0.01, 1.0], [0.002, 1.0]),
                            delays={"computation": 0.001, "sensor": p["sensor"]}, **MASSES, **extra)
        assert fast == pytest.approx(loop.margin().tau - loop.tau, rel=1e-9, abs=1e-12)
