"""Benchmark: per-sample cost of the runtime's SOS filters.

Run: ``python benchmarks/bench_filters.py`` (from the repository root).

Workload: two 4th-order filters (two second-order sections each), as a
compensated command and a compensated sensor channel in one loop, stepped one
sample at a time with plain floats.  Target: under 20 us per sample for both
(2 % of a 1 kHz loop period).  Baseline, measured in the same run: the
straightforward numpy version of the same per-sample recursion (state arrays,
``sos`` as an ndarray, one DF-II-transposed update per section), which is what
one would write without the runtime's precomputed plain-float form.  The
result is also checked against ``scipy.signal.sosfilt``.
"""

from __future__ import annotations

import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

from rths_runtime.dsp import SosFilter  # noqa: E402

TARGET_US = 20.0
N = 50_000
FS = 1000.0


def _numpy_step(sos, zi, x):
    """One sample through ``sos`` with numpy arrays (the baseline)."""
    for i in range(sos.shape[0]):
        b0, b1, b2, _, a1, a2 = sos[i]
        y = b0 * x + zi[i, 0]
        zi[i, 0] = b1 * x - a1 * y + zi[i, 1]
        zi[i, 1] = b2 * x - a2 * y
        x = y
    return x


def run_runtime(sos1, sos2, x):
    f1, f2 = SosFilter(sos1.tolist()), SosFilter(sos2.tolist())
    s1, s2 = f1.step, f2.step
    xs = x.tolist()
    out1, out2 = [0.0] * len(xs), [0.0] * len(xs)
    t0 = time.perf_counter()
    for k, v in enumerate(xs):
        out1[k] = s1(v)
        out2[k] = s2(v)
    return (time.perf_counter() - t0) / len(xs), np.array(out1), np.array(out2)


def run_numpy(sos1, sos2, x):
    z1, z2 = np.zeros((sos1.shape[0], 2)), np.zeros((sos2.shape[0], 2))
    out1, out2 = np.zeros(x.size), np.zeros(x.size)
    t0 = time.perf_counter()
    for k in range(x.size):
        out1[k] = _numpy_step(sos1, z1, x[k])
        out2[k] = _numpy_step(sos2, z2, x[k])
    return (time.perf_counter() - t0) / x.size, out1, out2


def rows():
    """Measure and return the figures as dicts (the ``python -m benchmarks`` protocol).

    Returns
    -------
    list of dict
        ``name``, ``target`` (text), ``measured``, ``unit``, ``baseline`` (same unit, or None),
        ``ratio`` (measured / baseline, or None), ``met`` (bool, or None if informational).
    """
    sos1 = signal.butter(4, 40.0, fs=FS, output="sos")
    sos2 = signal.cheby1(4, 0.5, 60.0, fs=FS, output="sos")
    x = np.random.default_rng(0).normal(size=N)
    t_rt, y1, y2 = run_runtime(sos1, sos2, x)
    t_np, _, _ = run_numpy(sos1, sos2, x[: N // 5])
    err = max(np.max(np.abs(y1 - signal.sosfilt(sos1, x))), np.max(np.abs(y2 - signal.sosfilt(sos2, x))))
    return [
        {"name": "two 4th-order SOS per sample, runtime (baseline: numpy per-sample)",
         "target": f"< {TARGET_US:.0f} us", "measured": t_rt * 1e6, "unit": "us", "baseline": t_np * 1e6,
         "ratio": t_rt / t_np, "met": t_rt * 1e6 < TARGET_US},
        {"name": "max |runtime - scipy.sosfilt|", "target": "< 1e-12", "measured": float(err), "unit": "-",
         "baseline": None, "ratio": None, "met": bool(err < 1e-12)},
    ]


def main():
    """Print the table; exit code 0 when every target is met."""
    table = rows()
    w = max(len(r["name"]) for r in table)
    print(f"{'case':<{w}}  {'target':>10}  {'measured':>10}  {'baseline':>10}  ratio")
    for r in table:
        base = f"{r['baseline']:.2f}" if r["baseline"] is not None else "-"
        ratio = f"{r['ratio']:.3f}" if r["ratio"] is not None else ""
        print(f"{r['name']:<{w}}  {r['target']:>10}  {r['measured']:>10.3g}  {base:>10}  {ratio}  {r['unit']}")
    ok = all(r["met"] for r in table)
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
