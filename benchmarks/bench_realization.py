"""Benchmark: the Realization 2 per-sample step, and a 60 s Realization 2 test on the twin.

Run: ``python benchmarks/bench_realization.py`` (from the repository root).

Workload 1 (per sample): :class:`rths_runtime.realizations.Realization2Step`
with two 4th-order compensators (numerical-input and mass-path roles, two
second-order sections each), the numerical top story with its prediction row,
the drift filter (the cart's integration), then the runner's checks (cart
stroke, instability detector).  Targets: median <= 5 us and 99.9th percentile
<= 30 us per sample, and at least 5 times faster than the baseline measured in
the same run: the straightforward numpy version of the same step (state
vectors and matrices as ndarrays, ``A @ z + B u`` per sample).  Both versions
are checked to give the same outputs.

The step is timed as the runtime runs it in the lab (``rths run --realtime``,
``run_test(realtime=True)``): garbage collector off and SCHED_FIFO priority
where the OS allows it (the notes say which).  On this shared 2-core machine
the 99.9th percentile at normal priority measures the other jobs (14-83 us
between consecutive runs: a preemption lands on more than 0.1 % of 100 000
back-to-back samples); it is printed too, without a target.

Workload 2: a 60 s Realization 2 test at 1 kHz on the twin ``bottom``
(BLWN), recorded, wall time; target < 5 s.
"""

from __future__ import annotations

import gc
import json
import math
import pathlib
import statistics
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

from rths_design.export import build_test_bundle  # noqa: E402
from rths_design.sysid.building import ShearBuilding  # noqa: E402
from rths_design.sysid.excitation import blwn  # noqa: E402
from rths_runtime import rig as R  # noqa: E402
from rths_runtime.realizations import _Realtime as RealtimeSection  # noqa: E402  (the runtime's own)
from rths_runtime.realizations import InstabilityDetector, Realization2Step, loads_test_bundle, run_test  # noqa: E402
from rths_runtime.twin.card import TwinCard  # noqa: E402
from rths_runtime.twin.params import TwinParams  # noqa: E402

FS = 1000.0
N = 100_000
TARGET_MEDIAN_US = 5.0
TARGET_P999_US = 30.0
TARGET_SPEEDUP = 5.0
TARGET_RUN_S = 5.0


def _bundle():
    p = TwinParams()
    m1, m2 = p.full_floor_masses()
    b = ShearBuilding([m1, m2], [p.k1, p.k2], [p.c1, p.c2])
    sos = signal.butter(4, 60.0, fs=FS, output="sos").tolist()  # unity DC, falling gain above the band
    entry = {"sos": sos, "input": {"name": "floor1_acc", "unit": "m/s^2"},
             "output": {"name": "floor1_acc", "unit": "m/s^2"}}
    doc = build_test_bundle(2, b, 1, FS, delays={"sensor": 0.0045},
                            compensators={"floor1_acc": dict(entry), "mass": dict(entry)})
    return loads_test_bundle(json.dumps(doc))


class NumpyStep:
    """The same per-sample step written with numpy arrays (the baseline)."""

    def __init__(self, bundle):
        num = bundle.document["numerical"]
        self.A, self.B = np.array(num["A"]), np.array(num["B"])
        rows = num["outputs"]
        self.cv, self.dv = np.array(rows["Vs_cmd"]["C"]), np.array(rows["Vs_cmd"]["D"])
        self.z = np.zeros(self.A.shape[0])
        drift = bundle.cart["drift"]
        self.Ad, self.Bd = np.array(drift["A"]), np.array(drift["B"])
        self.rows = {k: (np.array(v["C"]), np.array(v["D"])) for k, v in drift["outputs"].items()}
        self.zd = np.zeros(self.Ad.shape[0])
        self.sos = [np.array(bundle.compensators[r]["sos"]) for r in ("floor1_acc", "mass")]
        self.zi = [np.zeros((s.shape[0], 2)) for s in self.sos]
        self.p = bundle.parameters
        self.cart = bundle.cart

    def _sos(self, j, x):
        sos, zi = self.sos[j], self.zi[j]
        for i in range(sos.shape[0]):
            b0, b1, b2, _, a1, a2 = sos[i]
            y = b0 * x + zi[i, 0]
            zi[i, 0] = b1 * x - a1 * y + zi[i, 1]
            zi[i, 1] = b2 * x - a2 * y
            x = y
        return x

    def step(self, a1):
        a1n, a1m = self._sos(0, a1), self._sos(1, a1)
        u = np.array([a1n])
        self.z = self.A @ self.z + self.B @ u
        vs = float(self.cv @ self.z + self.dv @ u)
        a_rel = (vs + self.p["dm"] * a1m) / self.p["m_amd"]
        ud = np.array([a_rel])
        self.zd = self.Ad @ self.zd + self.Bd @ ud
        x = float(self.rows["x"][0] @ self.zd + self.rows["x"][1] @ ud)
        v = float(self.rows["v"][0] @ self.zd + self.rows["v"][1] @ ud)
        a_w = float(self.rows["a"][0] @ self.zd + self.rows["a"][1] @ ud)
        force = self.p["m_amd"] * (a1m + a_w)
        c = self.cart
        volts = (force + c["damping"] * v + c["coulomb"] * math.tanh(v / c["v_smooth"])) / c["force_per_volt"]
        if abs(x) > R.CART_STROKE:
            raise RuntimeError("stroke")
        return x, volts


def _time_plain(bundle, inputs):
    step = Realization2Step(bundle)
    det = InstabilityDetector(FS, **bundle.detector)
    limit = R.CART_STROKE
    clock = time.perf_counter_ns
    times = [0] * len(inputs)
    outs = []
    for k, a in enumerate(inputs):
        t0 = clock()
        x, volts = step.step(a)
        if abs(x) > limit:
            raise RuntimeError("stroke")
        det.update(step.energy, 1e-3)
        times[k] = clock() - t0
        if k < 2000:
            outs.append((x, volts))
    return times, outs


def _time_numpy(bundle, inputs):
    step = NumpyStep(bundle)
    det = InstabilityDetector(FS, **bundle.detector)
    clock = time.perf_counter_ns
    times = [0] * len(inputs)
    outs = []
    for k, a in enumerate(inputs):
        t0 = clock()
        x, volts = step.step(a)
        det.update(0.0, 1e-3)
        times[k] = clock() - t0
        if k < 2000:
            outs.append((x, volts))
    return times, outs


def _pct(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


def _measure():
    """Time the step (real-time section, and at normal priority) and the 60 s twin test."""
    bundle = _bundle()
    rng = np.random.default_rng(0)
    t = np.arange(N) / FS
    # a floor acceleration inside the cart's stroke: a 1.5 Hz sine plus sensor-like noise
    inputs = (0.05 * np.sin(2 * np.pi * 1.5 * t) + 0.005 * rng.standard_normal(N)).tolist()
    with RealtimeSection(True) as rt:
        plain, out_p = _time_plain(bundle, inputs)
        base, out_n = _time_numpy(bundle, inputs[: N // 5])
    gc.collect()
    gc.disable()
    try:
        normal, _ = _time_plain(bundle, inputs)
    finally:
        gc.enable()
    assert np.allclose(out_p, out_n, rtol=1e-9, atol=1e-12), "the numpy baseline disagrees"
    xg = blwn(60, fs=FS, seed=3, rms_acc=0.03)
    with tempfile.TemporaryDirectory() as tmp:
        card = TwinCard(config="bottom", fs=FS, seed=0)
        # 2 s of bias averaging: with less the cart drifts to its stroke limit (docs/rths-loops.md)
        rig = R.Rig(card, "bottom", fs=FS, settle=2.0, gains=bundle.rig_gains())
        t0 = time.perf_counter()
        summary = run_test(rig, bundle, xg, recorder=pathlib.Path(tmp) / "r2.rec")
        wall = time.perf_counter() - t0
    return {"median": statistics.median(plain) / 1e3, "p999": _pct(plain, 0.999) / 1e3,
            "p999_normal": _pct(normal, 0.999) / 1e3, "p999_np": _pct(base, 0.999) / 1e3,
            "median_np": statistics.median(base) / 1e3, "wall": wall, "summary": summary,
            "notes": ["GC off"] + rt.notes}


def rows():
    """Measure and return the figures as dicts (the ``python -m benchmarks`` protocol).

    Returns
    -------
    list of dict
        ``name``, ``target`` (text), ``measured``, ``unit``, ``baseline`` (same unit, or None),
        ``ratio`` (measured / baseline, or None), ``met`` (bool, or None if informational).
    """
    m = _measure()
    s = m["summary"]
    timed = ", ".join(m["notes"])
    # a run that tripped did not last 60 s: its wall time says nothing
    ran = not s["tripped"]
    return [
        {"name": f"R2 step median, two 4th-order compensators ({timed}; baseline: numpy step)",
         "target": f"<= {TARGET_MEDIAN_US:g} us", "measured": m["median"], "unit": "us",
         "baseline": m["median_np"], "ratio": m["median"] / m["median_np"], "met": m["median"] <= TARGET_MEDIAN_US},
        {"name": "R2 step 99.9th percentile (baseline: numpy step's)", "target": f"<= {TARGET_P999_US:g} us",
         "measured": m["p999"], "unit": "us", "baseline": m["p999_np"], "ratio": m["p999"] / m["p999_np"],
         "met": m["p999"] <= TARGET_P999_US},
        {"name": "R2 step 99.9th percentile at normal priority (other jobs' preemptions)", "target": "-",
         "measured": m["p999_normal"], "unit": "us", "baseline": None, "ratio": None, "met": None},
        {"name": "R2 step speed-up over numpy (median)", "target": f">= {TARGET_SPEEDUP:g}x",
         "measured": m["median_np"] / m["median"], "unit": "x", "baseline": None, "ratio": None,
         "met": m["median_np"] / m["median"] >= TARGET_SPEEDUP},
        {"name": f"60 s R2 test on the twin, wall time (baseline: real time; tripped: {s['tripped']})",
         "target": f"< {TARGET_RUN_S:g} s", "measured": m["wall"], "unit": "s", "baseline": 60.0,
         "ratio": m["wall"] / 60.0, "met": ran and m["wall"] < TARGET_RUN_S},
    ]


def main():
    """Print the table; exit code 0 when every target is met."""
    table = rows()
    print("Realization 2 benchmark (one run; baseline = numpy per-sample version of the same step)")
    w = max(len(r["name"]) for r in table)
    print(f"{'case':<{w}}  {'target':>10}  {'measured':>10}  {'baseline':>10}  {'ratio':>8}  met")
    for r in table:
        base = f"{r['baseline']:.2f}" if r["baseline"] is not None else "-"
        ratio = f"{r['ratio']:.3f}" if r["ratio"] is not None else "-"
        met = "-" if r["met"] is None else ("yes" if r["met"] else "NO")
        print(f"{r['name']:<{w}}  {r['target']:>10}  {r['measured']:>10.2f}  {base:>10}  {ratio:>8}  {met}")
    ok = all(r["met"] is not False for r in table)
    print("all targets met" if ok else "some targets NOT met")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
