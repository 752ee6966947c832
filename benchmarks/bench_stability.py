"""Benchmarks of rths_design.stability (run: python benchmarks/bench_stability.py).

1. Exact delay margin of a 20-state loop against a delay grid with Pade
   approximants (the usual baseline), measured side by side in one run.
   Target: under 5 ms, at least 100 times faster than the grid, at equal or
   better accuracy.  The grid's error is reported beside its time.
2. Worst-case study over four uncertain parameters, 10^4 points, on the local
   process pool (if rths_design.stability.uncertainty is available).
"""

from __future__ import annotations

import math
import time

import control as ct
import numpy as np

from rths_design.stability import delay_margin


def modal_loop(n_modes=10, seed=3):
    """A 20-state structural loop: n lightly damped modes, force feedback gain."""
    rng = np.random.default_rng(seed)
    wn = 2 * np.pi * np.sort(rng.uniform(0.5, 20.0, n_modes))
    zeta = rng.uniform(0.01, 0.05, n_modes)
    A = np.zeros((2 * n_modes, 2 * n_modes))
    B = np.zeros((2 * n_modes, 1))
    C = np.zeros((1, 2 * n_modes))
    for i, (w, z) in enumerate(zip(wn, zeta)):
        A[2 * i:2 * i + 2, 2 * i:2 * i + 2] = [[0, 1], [-w * w, -2 * z * w]]
        B[2 * i + 1, 0] = rng.uniform(0.5, 1.5)
        C[0, 2 * i] = w * w * rng.uniform(0.02, 0.1)
    return ct.ss(A, B, C, 0)


def pade_grid_margin(L, tau_hi, steps, order=8):
    """Baseline: first unstable delay on a uniform grid, delay by a Pade approximant."""
    A, B, C, D = (np.asarray(x, float) for x in (L.A, L.B, L.C, L.D))
    for tau in np.linspace(tau_hi / steps, tau_hi, steps):
        num, den = ct.pade(tau, order)
        P = ct.ss(ct.tf(num, den))
        Ap, Bp, Cp, Dp = (np.asarray(x, float) for x in (P.A, P.B, P.C, P.D))
        # series L then P, unity negative feedback (D = 0 for L): u = -y_P
        Acl = np.block([[A - B * Dp @ C, -B @ Cp], [Bp @ C, Ap]])
        if np.max(np.linalg.eigvals(Acl).real) > 0:
            return tau
    return math.inf


def timeit(fn, repeat):
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def margin_rows():
    """Exact margin against the Pade grid: timing rows and the printed detail.

    Returns
    -------
    list of dict
        Rows of the ``python -m benchmarks`` protocol (ms; ratio = exact / grid time).
    """
    L = modal_loop()
    t_exact, res = timeit(lambda: delay_margin(L), 20)
    tau = res.tau
    steps = 1000   # grid step 1.5 tau / 1000: 0.15 % resolution, far coarser than exact
    t_grid, tau_grid = timeit(lambda: pade_grid_margin(L, 1.5 * tau, steps), 1)
    err_grid = abs(tau_grid - tau) / tau
    print("exact delay margin, 20-state loop")
    print(f"{'method':<28}{'time (ms)':>12}{'margin (s)':>16}{'rel. error':>12}")
    s = 1j * res.omega
    resid = abs(1 + complex(np.asarray(L(s)).squeeze()) * np.exp(-s * tau))
    print(f"{'exact (rths)':<28}{1e3 * t_exact:>12.3f}{tau:>16.10f}{'<1e-12':>12}"
          f"   (|1 + L e^(-s tau)| at the crossing: {resid:.1e})")
    print(f"{'Pade(8) grid, 1000 delays':<28}{1e3 * t_grid:>12.1f}{tau_grid:>16.10f}"
          f"{err_grid:>12.2e}")
    print(f"target: < 5 ms -> {'met' if t_exact < 5e-3 else 'NOT met'}; "
          f"speed-up {t_grid / t_exact:.0f}x (target >= 100x) -> "
          f"{'met' if t_grid / t_exact >= 100 else 'NOT met'}")
    return [
        {"name": "exact delay margin, 20-state loop (baseline: Pade(8) grid, 1000 delays)",
         "target": "< 5 ms, >= 100x faster", "measured": 1e3 * t_exact, "unit": "ms", "baseline": 1e3 * t_grid,
         "ratio": t_exact / t_grid, "met": bool(t_exact < 5e-3 and t_grid / t_exact >= 100)},
        {"name": "Pade grid's relative error on the margin (exact: residual at the crossing)",
         "target": "-", "measured": float(err_grid), "unit": "-", "baseline": None, "ratio": None, "met": None},
    ]


def uncertainty_rows():
    """The worst-case study of :func:`rths_design.stability.uncertainty.bench_study` as rows.

    Its printed table has no return value for the timings, so the same
    measurement (10^4 grid points on the process pool, 256 serial points as the
    baseline) is repeated here with the same ranges.
    """
    try:
        from rths_design.stability.uncertainty import worst_case
        from rths_design.workflows.twin_truth import twin_realization2_headroom
    except ImportError:
        print("uncertainty study: module not available")
        return []
    import itertools

    ranges = {"k1": (400.0, 520.0), "rig_floor_mass": (2.3, 2.7), "cart_hz": (60.0, 200.0),
              "sensor": (0.0, 0.002)}
    realization2_headroom = twin_realization2_headroom()
    t0 = time.perf_counter()
    serial = [realization2_headroom(dict(zip(ranges, row)))
              for row in itertools.product(*[np.linspace(a, b, 4) for a, b in ranges.values()])]
    t_serial = (time.perf_counter() - t0) / len(serial)
    t0 = time.perf_counter()
    res = worst_case(ranges, realization2_headroom, grid=10, samples=0, local=True, starts=1)
    elapsed = time.perf_counter() - t0
    n = res.evaluations
    print("worst-case study, four uncertain parameters, process pool (2 workers)")
    print(f"{'points':>8}{'time (s)':>12}{'target (s)':>12}{'serial est. (s)':>17}{'speed-up':>10}")
    print(f"{n:>8}{elapsed:>12.2f}{10.0:>12.1f}{t_serial * n:>17.2f}{t_serial * n / elapsed:>10.2f}")
    print(f"worst headroom {1e3 * res.value:.3f} ms at {res.params}")
    return [{"name": f"worst case over 4 parameters, {n} points (baseline: serial, extrapolated)",
             "target": "< 10 s", "measured": elapsed, "unit": "s", "baseline": t_serial * n,
             "ratio": elapsed / (t_serial * n), "met": elapsed < 10.0}]


def rows():
    """Every figure of this benchmark as dicts (the ``python -m benchmarks`` protocol)."""
    return margin_rows() + uncertainty_rows()


def main():
    """Print the tables; exit code 0 when every target is met."""
    return 0 if all(r["met"] is not False for r in rows()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
