"""Worst-case delay margin under parametric uncertainty.

Parameters are given as ranges ``{name: (lo, hi)}``.  The worst case of an
objective (for instance the delay *headroom* of a Realization 2 loop,
:class:`Realization2Headroom`: exact
margin minus the delays present, in s) is searched in three stages, because
Monte Carlo alone is optimistic (it rarely lands on corners where margins are
smallest):

1. every vertex of the box (``2^k`` points),
2. a full grid of ``grid`` points per axis (``grid^k``), plus ``samples``
   uniform Monte Carlo points, which also give the distribution,
3. bounded local optimization (Powell, in coordinates scaled to [0, 1]) from the
   best ``starts`` points found so far.

Stages 1-2 run through any :class:`concurrent.futures.Executor` (chunks of
points per task): a local process pool by default, or a Dask distributed
cluster via ``client.get_executor()`` when a ``client`` is given.  The
objective must be picklable (a module-level function).
"""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from rths_design.errors import InputError
from rths_design.stability._lti import check_finite
from rths_design.stability.margin import delay_margin_tf

__all__ = ["WorstCase", "worst_case", "Realization2Headroom", "R2_PARAMETERS", "bench_study"]

#: Names understood by :class:`Realization2Headroom`, with units.
R2_PARAMETERS = {
    "k1": "N/m, bottom story stiffness", "c1": "N s/m, bottom story damping",
    "m2": "kg, numerical top mass", "k2": "N/m, numerical top stiffness",
    "c2": "N s/m, numerical top damping", "rig_floor_mass": "kg, floor 1 on the rig",
    "cart_mass": "kg, m_AMD", "cart_hz": "Hz, cart tracking bandwidth (1st order)",
    "sensor_hz": "Hz, accelerometer bandwidth (1st order)",
    "sensor": "s, sensor delay", "actuator": "s, actuator delay",
    "computation": "s, computation delay",
}


@dataclass(frozen=True)
class WorstCase:
    """Result of :func:`worst_case`.

    Attributes
    ----------
    value : float
        Smallest objective found (s for margins).
    params : dict
        Parameters at the worst case.
    stages : dict
        Smallest value found by each stage: ``vertices``, ``grid``,
        ``monte_carlo``, ``local``.
    samples : ndarray
        Objective at the Monte Carlo points (the distribution); empty if none.
    quantiles : dict
        0.01, 0.05, 0.5 quantiles of ``samples``.
    evaluations : int
        Objective evaluations in total.
    """

    value: float
    params: dict
    stages: dict
    samples: np.ndarray = field(repr=False)
    quantiles: dict
    evaluations: int


class Realization2Headroom:
    """Picklable objective: delay headroom (s) of a Realization 2 loop.

    Parameters
    ----------
    structure : Stories or ShearBuilding
        Nominal reference building (identified).
    **base
        Nominal keyword arguments of :func:`rths_design.stability.realization2`:
        ``rig_floor_mass`` and ``cart_mass`` (kg, weighed; required unless
        every call's parameters give them), ``cart``, ``sensor``,
        ``compensator``, ``mass_compensator``, ``delays``, ``mass_correction``,
        ``cart_mode``, ``top``).

    Notes
    -----
    Called with a dict of :data:`R2_PARAMETERS`, it overrides the nominal
    values: ``k1, c1, m2, k2, c2`` the stories, ``cart_hz``/``sensor_hz``
    replace the cart/sensor part by a first-order lag of that bandwidth, and
    ``sensor``, ``actuator``, ``computation`` the delays.  Returns the exact
    margin minus the delays present; ``-inf`` for a neutral loop.
    """

    def __init__(self, structure, **base):
        if structure is None:
            raise InputError("structure: the Realization 2 headroom needs the reference building (identified)")
        self.structure = structure
        self.base = base

    def __call__(self, params: dict) -> float:
        import control as ct

        from rths_design.stability.loops import realization2
        from rths_design.stability.structure import Stories

        unknown = set(params) - set(R2_PARAMETERS)
        if unknown:
            raise InputError(f"params: unknown parameter(s) {sorted(unknown)}; known: "
                             f"{', '.join(R2_PARAMETERS)}")
        st = self.structure
        m = list(st.masses); k = list(st.stiffness); c = list(st.damping)
        k[0] = params.get("k1", k[0]); c[0] = params.get("c1", c[0])
        if len(m) > 1:
            m[1] = params.get("m2", m[1]); k[1] = params.get("k2", k[1])
            c[1] = params.get("c2", c[1])
        kw = dict(self.base)
        kw["delays"] = dict(kw.get("delays") or {})
        for name in ("sensor", "actuator", "computation"):
            if name in params:
                kw["delays"][name] = params[name]
        for name in ("rig_floor_mass", "cart_mass"):
            if name in params:
                kw[name] = params[name]
            if kw.get(name) is None:
                raise InputError(f"{name}: the Realization 2 headroom needs it (kg, weighed): give it to "
                                 "Realization2Headroom or as an uncertain parameter")
        if "cart_hz" in params:
            kw["cart"] = _first_order(params["cart_hz"], ct)
        if "sensor_hz" in params:
            kw["sensor"] = _first_order(params["sensor_hz"], ct)
        present = float(sum(kw["delays"].values()))
        fast = _r2_polynomials(m, k, c, kw) if len(m) == 2 and kw.get("top") is None else None
        if fast is not None:
            res = delay_margin_tf(*fast, tau_max=1.0)
        else:
            for name in ("cart", "sensor", "compensator"):
                if isinstance(kw.get(name), tuple):
                    kw[name] = ct.tf(*kw[name])
            loop = realization2(Stories(tuple(m), tuple(k), tuple(c)), **kw)
            res = loop.margin(tau_max=1.0)
        if res.neutral:
            return -math.inf
        return res.tau - present


def _poly_part(x):
    """(num, den) of a part, or None when it is not a continuous SISO transfer function."""
    import control as ct

    if x is None:
        return np.ones(1), np.ones(1)
    if isinstance(x, (int, float, np.floating)):
        return np.array([float(x)]), np.ones(1)
    if isinstance(x, tuple) and len(x) == 2:
        return np.asarray(x[0], float), np.asarray(x[1], float)
    if isinstance(x, ct.TransferFunction) and x.dt in (0, None) and x.ninputs == x.noutputs == 1:
        return (np.asarray(x.num[0][0], float), np.asarray(x.den[0][0], float))
    return None


def _r2_polynomials(m, k, c, kw):
    """``(num, den)`` of the Realization 2 open loop ``s^2 Q / P`` with a one-story top.

    Same physics as :func:`rths_design.stability.realization2`:
    ``Q = (m2 N2 + beta) G K H`` with ``m2 N2 = m2 (c2 s + k2) / (m2 s^2 + c2 s + k2)``
    and ``P = M_r s^2 + c1 s + k1``.  None when a part is not a polynomial ratio.
    """
    km = kw.get("mass_compensator", None)
    parts = [_poly_part(kw.get(name)) for name in ("cart", "compensator", "sensor")]
    mass_parts = [parts[0], parts[1] if km is None else _poly_part(km), parts[2]]
    if any(p is None for p in parts + mass_parts):
        return None
    mode = kw.get("cart_mode", "force")
    if mode not in ("force", "position"):
        return None
    Mr, m_amd = float(kw["rig_floor_mass"]), float(kw["cart_mass"])
    mc = kw.get("mass_correction", "dm")
    if isinstance(mc, str):
        table = {"dm": m[0] - Mr, "paper": -m_amd, "none": 0.0}
        if mc not in table:
            return None
        beta = table[mc]
    else:
        beta = float(mc)
    if mode == "force":
        beta += m_amd
        Mr -= m_amd
    m2, c2, k2 = m[1], c[1], k[1]
    # Q = m2 (c2 s + k2) / dS * G K H + beta G Km H over the common denominator
    n_top, n_mass, den = np.array([m2 * c2, m2 * k2]), np.array([beta]), np.array([m2, c2, k2])
    d_top, d_mass = np.ones(1), np.ones(1)
    for (pn, pd), (qn, qd) in zip(parts, mass_parts):
        n_top, d_top = np.convolve(n_top, pn), np.convolve(d_top, pd)
        n_mass, d_mass = np.convolve(n_mass, qn), np.convolve(d_mass, qd)
    num = _padd(np.convolve(n_top, d_mass), np.convolve(np.convolve(n_mass, den), d_top))
    den = np.convolve(np.convolve(den, d_top), d_mass)
    return np.convolve([1.0, 0.0, 0.0], num), np.convolve([Mr, c[0], k[0]], den)


def _padd(a, b):
    """Sum of two coefficient arrays (highest power first)."""
    n = max(a.size, b.size)
    out = np.zeros(n)
    out[n - a.size:] += a
    out[n - b.size:] += b
    return out


def _first_order(f_hz, ct):
    """``(num, den)`` of a unit-gain first-order lag with bandwidth ``f_hz`` (Hz)."""
    if f_hz is None:
        return None
    w = 2 * math.pi * float(f_hz)
    return (np.array([w]), np.array([1.0, w]))


def _evaluate_chunk(objective, names, rows):
    return [float(objective(dict(zip(names, row)))) for row in rows]


def _check_ranges(ranges):
    if not ranges:
        raise InputError("ranges: need at least one uncertain parameter")
    names, lo, hi = [], [], []
    for name, pair in ranges.items():
        vals = np.asarray(check_finite(f"ranges[{name}]", pair), float)
        if vals.shape != (2,) or vals[0] > vals[1]:
            raise InputError(f"ranges[{name}]: need (lo, hi) with lo <= hi, got {vals.tolist()}")
        names.append(name); lo.append(vals[0]); hi.append(vals[1])
    return names, np.array(lo), np.array(hi)


def worst_case(ranges: dict, objective, *, grid: int = 3,
               samples: int = 0, starts: int = 2, local: bool = True, executor=None,
               client=None, chunk: int = 250, seed: int = 0) -> WorstCase:
    """Worst case of ``objective`` over a box of parameters.

    Parameters
    ----------
    ranges : dict
        ``{name: (lo, hi)}`` in the parameter's unit.
    objective : callable
        ``objective(params: dict) -> float``; picklable (e.g. a
        :class:`Realization2Headroom`).
    grid : int
        Grid points per axis (>= 2; 2 repeats the vertices).
    samples : int
        Uniform Monte Carlo points (>= 0), which give the distribution.
    starts : int
        Local optimizations, from the best points of stages 1-2.
    local : bool
        Run stage 3.
    executor : concurrent.futures.Executor, optional
        Where stages 1-2 run; default a local ``ProcessPoolExecutor`` (2 workers).
    client : dask.distributed.Client, optional
        Use the Dask cluster (``client.get_executor()``) instead.
    chunk : int
        Points per task.
    seed : int
        Monte Carlo seed.

    Returns
    -------
    WorstCase
    """
    names, lo, hi = _check_ranges(ranges)
    k = len(names)
    if int(grid) < 2 or int(samples) < 0 or int(chunk) < 1:
        raise InputError(f"grid must be >= 2, samples >= 0, chunk >= 1; got {grid}, "
                         f"{samples}, {chunk}")
    vertices = np.array(list(itertools.product(*zip(lo, hi))))
    axes = [np.linspace(a, b, int(grid)) for a, b in zip(lo, hi)]
    grid_pts = np.array(list(itertools.product(*axes)))
    rng = np.random.default_rng(seed)
    mc = lo + (hi - lo) * rng.random((int(samples), k))
    stage_of = np.concatenate([np.zeros(len(vertices), int), np.ones(len(grid_pts), int),
                               2 * np.ones(len(mc), int)])
    points = np.vstack([vertices, grid_pts, mc]) if len(mc) else np.vstack([vertices, grid_pts])
    values = _run(objective, names, points, executor, client, int(chunk))
    stages = {"vertices": float(values[stage_of == 0].min()),
              "grid": float(values[stage_of == 1].min()),
              "monte_carlo": float(values[stage_of == 2].min()) if len(mc) else math.nan}
    best = int(np.argmin(values))
    worst_val, worst_x = float(values[best]), points[best]
    evaluations = len(points)
    if local and k:
        span = np.where(hi > lo, hi - lo, 1.0)
        order = np.argsort(values)[: int(starts)]
        local_best = math.inf
        for idx in order:
            def f(u):
                x = lo + span * np.clip(u, 0.0, 1.0)
                return float(objective(dict(zip(names, x))))
            res = minimize(f, (points[idx] - lo) / span, method="Powell",
                           bounds=[(0.0, 1.0)] * k, options={"xtol": 1e-4, "ftol": 1e-10,
                                                              "maxfev": 200})
            evaluations += int(res.nfev)
            if res.fun < local_best:
                local_best = float(res.fun)
            if res.fun < worst_val:
                worst_val, worst_x = float(res.fun), lo + span * np.clip(res.x, 0, 1)
        stages["local"] = local_best
    samples_vals = values[stage_of == 2]
    quant = ({str(q): float(np.quantile(samples_vals, q)) for q in (0.01, 0.05, 0.5)}
             if samples_vals.size else {})
    return WorstCase(worst_val, dict(zip(names, map(float, worst_x))), stages, samples_vals,
                     quant, evaluations)


def _run(objective, names, points, executor, client, chunk):
    chunks = [points[i:i + chunk] for i in range(0, len(points), chunk)]
    own = None
    if client is not None:
        executor = client.get_executor()
    elif executor is None:
        own = executor = cf.ProcessPoolExecutor(max_workers=2)
    try:
        futures = [executor.submit(_evaluate_chunk, objective, names, c.tolist()) for c in chunks]
        out = []
        for fut in futures:   # keep the order of the points
            out.extend(fut.result())
    finally:
        if own is not None:
            own.shutdown()
    return np.asarray(out, float)


def bench_study(objective, n_per_axis: int = 10):
    """Benchmark: worst case over four parameters, ``n_per_axis^4`` grid points.

    Prints the target (10^4 points under 10 s on 2 cores), the time measured,
    and a serial single-process baseline (the mean time per point of a
    ``4^4 = 256``-point grid run in this process) extrapolated to the same
    number of evaluations.

    Parameters
    ----------
    objective : Realization2Headroom
        The loop studied (the benchmark uses the nominal twin's,
        :func:`rths_design.workflows.twin_truth.twin_realization2_headroom`).
    n_per_axis : int
        Grid points per parameter axis (>= 2) over ``k1`` (N/m),
        ``rig_floor_mass`` (kg), ``cart_hz`` (Hz) and ``sensor`` (delay, s);
        the default 10 gives the target's 10^4 points, plus the 16 vertices
        and one local refinement.

    Returns
    -------
    WorstCase
        The study's result (:func:`worst_case` of ``objective``, headroom in s).
    """
    import time

    ranges = {"k1": (400.0, 520.0), "rig_floor_mass": (2.3, 2.7), "cart_hz": (60.0, 200.0),
              "sensor": (0.0, 0.002)}
    t0 = time.perf_counter()
    serial = [objective(dict(zip(ranges, row)))
              for row in itertools.product(*[np.linspace(a, b, 4) for a, b in ranges.values()])]
    t_serial = (time.perf_counter() - t0) / len(serial)
    t0 = time.perf_counter()
    res = worst_case(ranges, objective, grid=n_per_axis, samples=0, local=True, starts=1)
    elapsed = time.perf_counter() - t0
    n = res.evaluations
    print("worst-case study, four uncertain parameters, process pool (2 workers)")
    print(f"{'points':>8}{'time (s)':>12}{'target (s)':>12}{'serial est. (s)':>17}{'speed-up':>10}")
    print(f"{n:>8}{elapsed:>12.2f}{10.0:>12.1f}{t_serial * n:>17.2f}"
          f"{t_serial * n / elapsed:>10.2f}")
    print(f"worst headroom {1e3 * res.value:.3f} ms at {res.params}; stages "
          + ", ".join(f"{k} {1e3 * v:.3f} ms" for k, v in res.stages.items() if v == v))
    return res
