"""Benchmark: the Realization 2 step, the whole loop per sample on the Quanser double, a 60 s test on the twin.

Run: ``python benchmarks/bench_realization.py`` (from the repository root).

Workload 1 (per sample): :class:`rths_runtime.loops.Realization2Step` with
two 4th-order compensators (numerical-input and mass-path roles, two
second-order sections each), the numerical top story with its prediction
rows, the drift filter (the cart's integration) and the drive law, then the
instability detector.  Timed: the step as it runs in the loop (the
straight-line form generated from the readable step at bundle load) and the
readable step itself, against the baseline measured in the same run: the
straightforward numpy version of the same step (state vectors and matrices
as ndarrays, ``A @ z + B u`` per sample).  All three are checked to give the
same outputs.  Targets: median <= 5 us and 99.9th percentile <= 30 us per
sample, and at least 5 times faster than numpy.

The step is timed as the runtime runs it in the lab (``run_test(realtime=True)``):
garbage collector off and SCHED_FIFO priority where the OS allows it (the
notes say which).  On this shared 2-core machine the 99.9th percentile at
normal priority measures the other jobs (14-83 us between consecutive runs:
a preemption lands on more than 0.1 % of 100 000 back-to-back samples); it is
printed too, without a target.

Workload 2 (per sample, the whole loop): 20 s of Realization 2 on the Quanser
double (``tests/quanser_double.py``: the real :class:`~rths_runtime.card.QuanserCard`
on a fake SDK with a small plant), through the one runner
(:func:`rths_runtime.loops.runner.run_loop`): read, interlocks, step,
detector, write, record; the median time between consecutive reads.  Baseline
in the same run: the same loop with the numpy step.  Target: inside the
1 ms period.

Workload 3: a 60 s Realization 2 test at 1 kHz on the twin ``bottom``
(BLWN), recorded, wall time; target < 5 s.
"""

from __future__ import annotations

import gc
import json
import pathlib
import statistics
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))  # the Quanser double

import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

import quanser_double as qd  # noqa: E402
from rths_design.bundles import build_test_bundle  # noqa: E402
from rths_design.sysid.building import ShearBuilding  # noqa: E402
from rths_design.sysid.excitation import blwn  # noqa: E402
from rths_runtime import rig as R  # noqa: E402
from rths_runtime.bundle import loads_test_bundle  # noqa: E402
from rths_runtime.dsp import InstabilityDetector  # noqa: E402
from rths_runtime.loops import (RealtimeSection, Realization2Step, ground_from_displacement, open_test_rig,  # noqa: E402
                                run_loop, run_test, simulate_reference)
from rths_runtime.loops.preflight import preflight  # noqa: E402
from rths_runtime.loops.testrun import _Realization2Loop  # noqa: E402  (the loop step run_test runs)
from rths_runtime.rig.drive import drive_voltage  # noqa: E402
from rths_runtime.twin.card import TwinCard  # noqa: E402
from rths_runtime.twin.params import TwinParams  # noqa: E402

FS = 1000.0
N = 100_000
TARGET_MEDIAN_US = 5.0
TARGET_P999_US = 30.0
TARGET_SPEEDUP = 5.0
TARGET_LOOP_US = 1e6 / FS
TARGET_RUN_S = 5.0
LOOP_S = 20.0


def _bundle():
    p = TwinParams()
    m1, m2 = p.full_floor_masses()
    b = ShearBuilding([m1, m2], [p.k1, p.k2], [p.c1, p.c2])
    sos = signal.butter(4, 60.0, fs=FS, output="sos").tolist()  # unity DC, falling gain above the band
    entry = {"sos": sos, "input": {"name": "floor1_acc", "unit": "m/s^2"},
             "output": {"name": "floor1_acc", "unit": "m/s^2"}}
    doc = build_test_bundle(2, b, 1, FS, delays={"sensor": 0.0045},
                            compensators={"floor1_acc": dict(entry), "mass": dict(entry)},
                            rig_floor_mass=p.plate_mass, cart_mass=p.cart_mass)
    return loads_test_bundle(json.dumps(doc))


class NumpyStep:
    """The same per-sample step written with numpy arrays (the baseline), with the same attributes."""

    def __init__(self, bundle):
        num = bundle.document["numerical"]
        self.A, self.B = np.array(num["A"]), np.array(num["B"])
        rows = [num["outputs"][k] for k in ("Vs_cmd", "floor2_acc", "u", "w")]  # all outputs: one product
        self.C, self.D = np.array([r["C"] for r in rows]), np.array([r["D"] for r in rows])
        self.z = np.zeros(self.A.shape[0])
        drift = bundle.cart["drift"]
        self.Ad, self.Bd = np.array(drift["A"]), np.array(drift["B"])
        drows = [drift["outputs"][k] for k in ("x", "v", "a")]
        self.Cd, self.Dd = np.array([r["C"] for r in drows]), np.array([r["D"] for r in drows])
        self.zd = np.zeros(self.Ad.shape[0])
        self.sos = [np.array(bundle.compensators[r]["sos"]) for r in ("floor1_acc", "mass")]
        self.zi = [np.zeros((s.shape[0], 2)) for s in self.sos]
        self.p = bundle.parameters
        self.cart = bundle.cart
        self.k2 = bundle.document["numerical"]["stories"]["stiffness"][0]
        self.a1n = self.a1m = self.a2 = self.Vs = self.force = self.a_rel = 0.0
        self.v_rel = self.x_ref = self.volts = self.energy = 0.0
        self.f_cmd = self.f_corr = self.f_meas = 0.0  # recorded by the runner; no force loop in this step

    def _sos(self, j, x):
        sos, zi = self.sos[j], self.zi[j]
        for i in range(sos.shape[0]):
            b0, b1, b2, _, a1, a2 = sos[i]
            y = b0 * x + zi[i, 0]
            zi[i, 0] = b1 * x - a1 * y + zi[i, 1]
            zi[i, 1] = b2 * x - a2 * y
            x = y
        return x

    def step(self, a1, v_cart=0.0, x_cart=0.0, a_cart=0.0):  # the runner's signature; no force loop here
        a1n, a1m = self._sos(0, a1), self._sos(1, a1)
        u = np.array([a1n])
        self.z = self.A @ self.z + self.B @ u
        vs, a2, uu, ww = (self.C @ self.z + self.D @ u).tolist()
        a_rel = (vs + self.p["dm"] * a1m) / self.p["m_amd"]
        ud = np.array([a_rel])
        self.zd = self.Ad @ self.zd + self.Bd @ ud
        x, v, a_w = (self.Cd @ self.zd + self.Dd @ ud).tolist()
        force = self.p["m_amd"] * (a1m + a_w)
        c = self.cart
        volts = drive_voltage(force, v, c["force_per_volt"], c["damping"], c["coulomb"], c["v_smooth"])
        self.energy = 0.5 * (self.k2 * uu * uu + self.p["m2"] * ww * ww)
        self.a1n, self.a1m, self.a2, self.Vs, self.force = float(a1n), float(a1m), a2, vs, force
        self.a_rel, self.v_rel, self.x_ref, self.volts = a_rel, v, x, volts
        return x, volts


def _time_step(step, bundle, inputs):
    """Per-sample ns of ``step`` plus the detector, and the first outputs."""
    det = InstabilityDetector(FS, **bundle.detector)
    run = step.step
    clock = time.perf_counter_ns
    times = [0] * len(inputs)
    outs = []
    for k, a in enumerate(inputs):
        t0 = clock()
        x, volts = run(a)
        det.update(step.energy, 1e-3)
        times[k] = clock() - t0
        if k < 2000:
            outs.append((x, volts, step.a2, step.energy))
    return times, outs


def _pct(values, q):
    s = sorted(values)
    return s[min(len(s) - 1, int(q * len(s)))]


class _Patch:
    """The one call of pytest's monkeypatch :func:`quanser_double.install` makes."""

    @staticmethod
    def setitem(mapping, key, value):
        mapping[key] = value


class _NumpyLoop(_Realization2Loop):
    """The loop step run_test runs, with the numpy step instead of the runtime's."""

    def __init__(self, bundle, x):
        super().__init__(bundle, x)
        self.step = NumpyStep(bundle)


def _time_loop(bundle, loop_class, xg, tmp):
    """Median us between consecutive reads of a Realization 2 run on the Quanser double, and its summary."""
    saved = {k: sys.modules.get(k) for k in ("quanser", "quanser.hardware")}
    qd.install(_Patch)
    try:
        # what is measured is the cost, not this shared machine's deadlines: overruns never trip here
        rig = open_test_rig("quanser", bundle, settle=0.1, limits={"max_overruns": 10 ** 9})
        qd.HIL.instances[-1].plant = qd.Plant(payload=R.PAYLOAD_MASS["bottom"])
        stamps = []
        read, clock = rig.read, time.perf_counter_ns

        def timed_read():
            s = read()
            stamps.append(clock())
            return s

        rig.read = timed_read
        e_ref = simulate_reference(bundle, ground_from_displacement(xg, FS)[0])["energy"]
        step = loop_class(bundle, xg)
        summary = run_loop(rig, step, len(xg), section="test", recorder=tmp / f"{loop_class.__name__}.rec",
                           metadata={}, detector=InstabilityDetector(FS, **bundle.detector), reference_energy=e_ref)
        rig.card.close()
    finally:
        for k, v in saved.items():
            if v is None:
                sys.modules.pop(k, None)
            else:
                sys.modules[k] = v
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    return statistics.median(gaps) / 1e3, summary


def _measure():
    """Time the step (three forms), the whole loop on the Quanser double and the 60 s twin test."""
    bundle = _bundle()
    rng = np.random.default_rng(0)
    t = np.arange(N) / FS
    # a floor acceleration inside the cart's stroke: a 1.5 Hz sine plus sensor-like noise
    inputs = (0.05 * np.sin(2 * np.pi * 1.5 * t) + 0.005 * rng.standard_normal(N)).tolist()
    with RealtimeSection(True) as rt:
        fast, out_f = _time_step(Realization2Step(bundle), bundle, inputs)
        plain, out_p = _time_step(Realization2Step(bundle, unrolled=False), bundle, inputs[: N // 5])
        base, out_n = _time_step(NumpyStep(bundle), bundle, inputs[: N // 5])
    gc.collect()
    gc.disable()
    try:
        normal, _ = _time_step(Realization2Step(bundle), bundle, inputs)
    finally:
        gc.enable()
    assert out_f == out_p, "the generated step differs from the readable one"
    assert np.allclose(out_f, out_n, rtol=1e-9, atol=1e-12), "the numpy baseline disagrees"
    xg = blwn(LOOP_S, fs=FS, seed=5, rms_acc=0.03).tolist()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        with RealtimeSection(False):
            loop_np, s_np = _time_loop(bundle, _NumpyLoop, xg, tmp)
            loop, s_loop = _time_loop(bundle, _Realization2Loop, xg, tmp)
        xg60 = blwn(60, fs=FS, seed=3, rms_acc=0.03)
        card = TwinCard(config="bottom", fs=FS, seed=0)
        # 2 s of bias averaging: with less the cart drifts to its stroke limit (docs/rths-loops.md)
        rig = R.Rig(card, "bottom", fs=FS, settle=2.0, gains=bundle.rig_gains())
        # scaled as a lab runs it: the largest scale the preflight accepts for this settle (it solves for it)
        xg60 = xg60 * min(1.0, preflight(bundle, xg60.tolist(), settle=2.0).max_scale)
        t0 = time.perf_counter()
        summary = run_test(rig, bundle, xg60, recorder=tmp / "r2.rec")
        wall = time.perf_counter() - t0
    return {"median": statistics.median(fast) / 1e3, "p999": _pct(fast, 0.999) / 1e3,
            "median_plain": statistics.median(plain) / 1e3,
            "p999_normal": _pct(normal, 0.999) / 1e3, "p999_np": _pct(base, 0.999) / 1e3,
            "median_np": statistics.median(base) / 1e3, "loop": loop, "loop_np": loop_np,
            "loop_ok": not (s_loop["tripped"] or s_np["tripped"]), "loop_reason": s_loop["reason"] or s_np["reason"],
            "wall": wall, "summary": summary, "notes": ["GC off"] + rt.notes}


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
    # a run that tripped did not last its whole duration: its times say nothing
    ran = not s["tripped"]
    loop_note = "" if m["loop_ok"] else f"; TRIPPED: {m['loop_reason']}"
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
        {"name": "R2 readable step (not unrolled) median (baseline: numpy step)", "target": "-",
         "measured": m["median_plain"], "unit": "us", "baseline": m["median_np"],
         "ratio": m["median_plain"] / m["median_np"], "met": None},
        {"name": f"R2 whole loop per sample on the Quanser double: read, interlocks, step, write, record "
                 f"(baseline: same loop, numpy step{loop_note})", "target": f"< {TARGET_LOOP_US:g} us",
         "measured": m["loop"], "unit": "us", "baseline": m["loop_np"], "ratio": m["loop"] / m["loop_np"],
         "met": m["loop_ok"] and m["loop"] < TARGET_LOOP_US},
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
