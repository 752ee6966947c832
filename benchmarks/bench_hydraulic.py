"""Benchmark: the servo-hydraulic loop at its 4096 Hz rate (feed-forward plus feedback, per sample).

Run: ``python benchmarks/bench_hydraulic.py`` (from the repository root).

Workloads:

* the compensator step the runtime runs per sample on the actuator
  (:class:`rths_runtime.loops.actuator.ActuatorStep`): a 20th-order feed-forward
  (10 second-order sections, the order ``rths compensate`` exports for the actuator: 20 Laguerre functions)
  on the desired displacement plus a 3rd-order feedback (2 sections) on the
  tracking error.  Target: under 10 % of the 244 us period.  Baseline,
  measured in the same run: the same two recursions written per sample with
  numpy arrays.
* the whole loop through the one runner on :class:`rths_runtime.rig.hydraulic.HydraulicRig`
  and the twin's :class:`~rths_runtime.twin.hydraulic.HydraulicCard` (read, interlocks,
  step, write, record row; the twin's plant update included), per sample.
  Target: under the 244 us period (the loop keeps up with 4096 Hz on this
  machine); baseline: the twin card's read and write alone.
"""

from __future__ import annotations

import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

from bench_filters import _numpy_step  # noqa: E402  (the same numpy per-sample baseline)
from rths_runtime.dsp import SosFilter  # noqa: E402
from rths_runtime.loops.actuator import ActuatorStep  # noqa: E402
from rths_runtime.loops.runner import run_loop  # noqa: E402
from rths_runtime.rig.hydraulic import HydraulicRig  # noqa: E402
from rths_runtime.twin.hydraulic import HydraulicCard  # noqa: E402

FS = 4096.0
PERIOD_US = 1e6 / FS
N = 40_000


class _S:
    __slots__ = ("act_pos",)


def _filters():
    ff = signal.butter(20, 200.0, fs=FS, output="sos")
    fb = signal.butter(3, 150.0, fs=FS, output="sos")
    return ff, fb


def run_runtime(r, y):
    ff, fb = _filters()
    step = ActuatorStep(r.tolist(), SosFilter(ff.tolist()), SosFilter(fb.tolist()))
    s = _S()
    ys = y.tolist()
    out = [0.0] * len(ys)
    sample = step.sample
    t0 = time.perf_counter()
    for k, v in enumerate(ys):
        s.act_pos = v
        out[k] = sample(k, s)[0]
    return (time.perf_counter() - t0) / len(ys), np.array(out)


def run_numpy(r, y):
    ff, fb = _filters()
    z1, z2 = np.zeros((ff.shape[0], 2)), np.zeros((fb.shape[0], 2))
    out = np.zeros(r.size)
    t0 = time.perf_counter()
    for k in range(r.size):
        out[k] = _numpy_step(ff, z1, r[k]) + _numpy_step(fb, z2, r[k] - y[k])
    return (time.perf_counter() - t0) / r.size, out


def run_loop_cost(n=20_000):
    t = np.arange(n) / FS
    cmd = (1e-3 * np.sin(2 * np.pi * 2.0 * t) * np.minimum(1.0, t)).tolist()
    ff, fb = _filters()
    rig = HydraulicRig(HydraulicCard(), settle=0.01)
    step = ActuatorStep(cmd, SosFilter(ff.tolist()), SosFilter(fb.tolist()))
    rig.start()
    t0 = time.perf_counter()
    out = run_loop(rig, step, n, section="playback")
    loop = (time.perf_counter() - t0) / n
    card = HydraulicCard()
    card.start_clock(FS, [0, 1], [], [])
    t0 = time.perf_counter()
    for _ in range(n):
        card.read_sample()
        card.write_analog([0], [0.0])
        card.watchdog_reload()
    return loop, (time.perf_counter() - t0) / n, out


def rows():
    """Measure and return the figures as dicts (the ``python -m benchmarks`` protocol).

    Returns
    -------
    list of dict
        ``name``, ``target``, ``measured``, ``unit``, ``baseline``, ``ratio``, ``met``.
    """
    rng = np.random.default_rng(0)
    r = rng.normal(size=N) * 1e-3
    y = r + rng.normal(size=N) * 1e-5
    t_rt, u = run_runtime(r, y)
    t_np, _ = run_numpy(r[: N // 5], y[: N // 5])
    ff, fb = _filters()
    err = float(np.max(np.abs(u - (signal.sosfilt(ff, r) + signal.sosfilt(fb, r - y)))))
    loop, card, out = run_loop_cost()
    target_step = 0.1 * PERIOD_US
    return [
        {"name": "FF (10 SOS) + FB (2 SOS) step per sample at 4096 Hz, runtime (baseline: numpy per-sample)",
         "target": f"< {target_step:.1f} us", "measured": t_rt * 1e6, "unit": "us", "baseline": t_np * 1e6,
         "ratio": t_rt / t_np, "met": t_rt * 1e6 < target_step},
        {"name": "max |runtime FF+FB - scipy.sosfilt|", "target": "< 1e-12", "measured": err, "unit": "m",
         "baseline": None, "ratio": None, "met": err < 1e-12},
        {"name": "hydraulic loop per sample: rig + FF/FB step + twin card (baseline: the card alone)",
         "target": f"< {PERIOD_US:.0f} us", "measured": loop * 1e6, "unit": "us", "baseline": card * 1e6,
         "ratio": loop / card, "met": loop * 1e6 < PERIOD_US and not out["tripped"]},
    ]


def main():
    """Print the table; exit code 0 when every target is met."""
    table = rows()
    w = max(len(r["name"]) for r in table)
    print(f"{'case':<{w}}  {'target':>10}  {'measured':>10}  {'baseline':>10}  ratio")
    for r in table:
        base = f"{r['baseline']:.2f}" if r["baseline"] is not None else "-"
        ratio = f"{r['ratio']:.3f}" if r["ratio"] is not None else "-"
        print(f"{r['name']:<{w}}  {r['target']:>10}  {r['measured']:>10.3g}  {base:>10}  {ratio}  {r['unit']}")
    return 0 if all(r["met"] is not False for r in table) else 1


if __name__ == "__main__":
    sys.exit(main())
