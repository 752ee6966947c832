"""The servo-hydraulic actuator through the public path: rig layer, CLI identification, feed-forward plus feedback.

Truths used: the plant's exact discretization (``hydraulic.discretize``) for
what the rig records; scipy's ``sosfilt`` for what the runtime computes per
sample; the benchmark's published criteria (paper Table 3) and the sample
controller run in the same loop for the judged design; the FRF measured on
the twin (the lab's view: the displacement transducer) for the verification.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from rths_runtime.errors import InterlockTrip
from rths_runtime.loops.actuator import ActuatorStep
from rths_runtime.loops.runner import run_loop
from rths_runtime.rig.hydraulic import DISPLACEMENT_M_PER_V, HydraulicRig
from rths_runtime.twin import hydraulic
from rths_runtime.twin.hydraulic import HydraulicCard

FS = 4096.0
EL_CENTRO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ground_motions" / \
    "ImperialValley1940_ElCentro_NS_180_PEER_IELC180.AT2"
needs_record = pytest.mark.skipif(not EL_CENTRO.is_file(),
                                  reason=f"needs the El Centro record {EL_CENTRO} (../shared is absent)")


def _rths(*args, cwd):
    proc = subprocess.run([sys.executable, "-c", "from rths_design.cli import main; raise SystemExit(main())", *args],
                          cwd=cwd, capture_output=True, text=True, timeout=600)
    return proc


def _sine(n, amp=1e-3, f=2.0):
    t = np.arange(n) / FS
    return (amp * np.sin(2 * np.pi * f * t) * np.minimum(1.0, t / 0.5)).tolist()


# ----------------------------------------------------------------- rig layer ---

def test_rig_records_the_actuator_at_4096_hz_as_the_plant_moves(tmp_path):
    card = HydraulicCard(noise_v=0.0)
    rig = HydraulicRig(card, settle=0.01)
    cmd = _sine(4096)
    out = run_loop(rig, ActuatorStep(cmd), len(cmd), section="playback", recorder=tmp_path / "r.rec")
    from rths_runtime.log import read_record

    rec = read_record(out["record"])
    assert rec.fs == FS and not out["tripped"]
    for name in ("act_cmd", "act_pos", "act_vel", "act_force"):
        assert len(rec.channels[name]) == len(cmd)
    # truth: the plant's exact ZOH model, the command written at k acting over [t_{k+1}, t_{k+2})
    ad, bd, c, _ = hydraulic.discretize(hydraulic.HydraulicParams(), FS)
    lsb = 2 * 3.8 / 2**18
    # what the plant sees: the volts written (ao0) on the card's 18-bit D/A grid
    u = np.concatenate([[0.0], DISPLACEMENT_M_PER_V * lsb * np.floor(np.asarray(rec.channels["ao0"])[:-1] / lsb + 0.5)])
    x = np.zeros(5)
    pos, force = [], []
    for k in range(len(cmd)):
        pos.append(x[3])
        force.append(x[2])
        x = ad @ x + bd[:, 0] * u[k]
    assert np.max(np.abs(np.asarray(rec.channels["act_pos"]) - pos)) <= DISPLACEMENT_M_PER_V * lsb
    assert np.max(np.abs(np.asarray(rec.channels["act_force"]) - force)) <= 1096.0 * lsb + 1e-9
    assert np.allclose(rec.channels["act_cmd"], cmd, atol=DISPLACEMENT_M_PER_V * lsb)


@pytest.mark.parametrize("cmd, trip", [
    ([0.0] * 100 + [i * 5e-5 for i in range(200)], "stroke"),     # ramp past 7 mm at 0.2 m/s
    ([0.0] * 100 + [1e-4] * 100, "ref_velocity"),                  # a 0.1 mm step: 0.41 m/s
])
def test_command_interlocks_trip_and_ramp_to_zero(cmd, trip, tmp_path):
    rig = HydraulicRig(HydraulicCard(noise_v=0.0), settle=0.01)
    out = run_loop(rig, ActuatorStep(cmd), len(cmd), section="playback", recorder=tmp_path / "r.rec")
    assert out["tripped"] and out["reason"].startswith(trip + ":")
    from rths_runtime.log import read_record

    written = np.asarray(read_record(out["record"]).channels["act_cmd"])
    tail = written[-int(rig.ramp_time * FS):]
    assert tail[-1] == 0.0 and np.all(np.abs(np.diff(tail)) <= abs(tail[0]) / len(tail) * 1.01)  # linear to 0 m


def test_a_clipped_load_cell_trips():
    # 3.6 mm on the 1.19e6 N/m specimen is 4.3 kN: beyond the load cell's 3.8 V x 1096 N/V = 4165 N
    n = 8192
    t = np.arange(n) / FS
    cmd = (3.6e-3 * np.sin(np.pi * np.minimum(t, 1.0) / 2.0) ** 2).tolist()
    rig = HydraulicRig(HydraulicCard(noise_v=0.0), settle=0.01)
    with pytest.raises(InterlockTrip, match="sensor_range: ai1 .act_force.*A/D rail"):
        run_loop(rig, ActuatorStep(cmd), n, section="playback", raise_on_trip=True)


def test_the_step_runs_feedforward_and_feedback_per_sample_as_scipy_does():
    from rths_runtime.dsp import SosFilter

    f = signal.butter(2, 30, fs=FS, output="sos")
    k = signal.butter(1, [1, 100], btype="band", fs=FS, output="sos")
    rig = HydraulicRig(HydraulicCard(), settle=0.01)
    cmd = _sine(2048)
    step = ActuatorStep(cmd, SosFilter(f), SosFilter(k))
    written, measured = [], []
    orig = step.sample

    def spy(i, s):
        measured.append(s.act_pos)
        out = orig(i, s)
        written.append(out[0])
        return out

    step.sample = spy
    run_loop(rig, step, len(cmd), section="playback")
    expected = signal.sosfilt(f, cmd) + signal.sosfilt(k, np.asarray(cmd) - np.asarray(measured))
    assert np.max(np.abs(np.asarray(written) - expected)) < 1e-12


# ------------------------------------------------------- the public CLI path ---

@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """excite, run, frf, fit, compensate (DEFAULT options), verifying run, frf: the CLI at 4096 Hz (cached per module).

    Issue 13's first Done-when line: the default ``rths compensate`` delivers a compensator that meets
    0.5 dB / 3 deg over 0-20 Hz (here the feed-forward plus feedback, since the feed-forward alone cannot
    within its ceiling) or says it cannot; the tests below judge it on the twin and in the benchmark loop.
    """
    d = tmp_path_factory.mktemp("hydraulic")
    steps = [
        ("excite", "blwn", "--duration", "60", "--fs", "4096", "--cutoff", "100", "--rms", "8", "--highpass", "8",
         "--channel", "act_cmd", "-o", "blwn.npz"),
        ("run", "--rig", "twin:hydraulic", "--excitation", "blwn.npz", "-o", "blwn.rec"),
        ("frf", "blwn.rec", "--input", "act_cmd", "--output", "act_pos", "--nperseg", "16384", "--band", "0.5", "100",
         "-o", "frf.json"),
        ("fit", "frf.json", "--zeros", "0", "--poles", "5", "--delay", "auto", "--band", "0.5", "80", "-o",
         "fit.json"),
        ("compensate", "fit.json", "--fs", "4096", "--band", "0", "20", "-o", "ffb.json", "--json"),
        ("excite", "blwn", "--duration", "60", "--fs", "4096", "--cutoff", "20", "--rms", "0.7", "--highpass", "3",
         "--seed", "1", "--channel", "act_cmd", "-o", "verify.npz"),
        ("run", "--rig", "twin:hydraulic", "--excitation", "verify.npz", "--compensator", "ffb.json", "-o",
         "verify.rec"),
        ("frf", "verify.rec", "--input", "act_desired", "--output", "act_pos", "--nperseg", "16384", "--band", "0.5",
         "20", "-o", "verify.json"),
    ]
    out = {"dir": d}
    for args in steps:
        proc = _rths(*args, cwd=d)
        assert proc.returncode == 0, f"rths {' '.join(args)}: {proc.stderr}"
        if args[0] == "compensate":
            out["compensate"] = json.loads(proc.stdout)
        if args[0] == "run" and "--compensator" in args:
            out["run_stderr"] = proc.stderr
    return out


def _band_errors(path):
    d = json.loads(Path(path).read_text())
    h = np.ravel(np.asarray(d["response_real"]) + 1j * np.asarray(d["response_imag"]))
    return float(np.abs(20 * np.log10(np.abs(h))).max()), float(np.abs(np.angle(h, deg=True)).max())


def test_cli_design_meets_the_tolerance_predicted_and_measured(session):
    summary = session["compensate"]
    pred = summary["predicted"]
    assert pred["tolerance_met"] and pred["gain_db"] <= 0.5 and pred["phase_deg"] <= 3.0
    m = summary["margins"]
    assert m["phase_margin_deg"] >= 50 and m["gain_margin_db"] >= 6 and m["headroom_ms"] > 0
    # measured on the twin through the runtime's per-sample loop, desired -> transducer
    gain, phase = _band_errors(session["dir"] / "verify.json")
    assert gain <= 0.5 and phase <= 3.0


def test_default_design_says_what_it_chose_and_why_and_rths_run_prints_it(session):
    from rths_runtime.bundle import load_bundle

    summary = session["compensate"]
    choice = summary["choice"]
    # the feed-forward alone misses the tolerance within its ceiling: the bundle says so, with its figures
    assert choice["chosen"] == "feedforward+feedback" and choice["tolerance_met"] is True
    ff_only = choice["feedforward_only"]
    assert ff_only["met"] is False and ff_only["predicted"]["phase_deg"] > 3.0
    # the automatic trade-off: the least bound meeting the tolerance, up to the ceiling
    trade = summary["tradeoff"]
    assert trade["bound_source"] == "automatic" and trade["bound_db"] <= trade["ceiling_db"]
    below = [p for p in trade["front"] if p["bound_db"] < trade["bound_db"]]
    assert below and not any(p["meets"] for p in below)
    b = load_bundle(session["dir"] / "ffb.json", fs=FS)
    assert b.provenance["choice"]["chosen"] == "feedforward+feedback"
    tol = b.filters["act_cmd"].provenance["design"]["tolerance"]
    assert tol["met"] is True and tol["accepted"] is False
    p = tol["predicted"]
    line = [ln for ln in session["run_stderr"].splitlines() if ln.startswith("compensator ")]
    assert line and f"predicted {p['gain_db']:.2f} dB / {p['phase_deg']:.2f} deg" in line[0]
    assert "feed-forward + feedback" in line[0] and line[0].endswith("met")


def test_cli_feedback_refuses_an_unreachable_tolerance(session):
    d = session["dir"]
    proc = _rths("compensate", "fit.json", "--fs", "4096", "--band", "0", "20", "--feedback", "--max-hf-gain", "6",
                 "-o", "tight.json", cwd=d)
    assert proc.returncode == 2 and "misses the tolerance" in proc.stderr and "would reach it: --max-hf-gain" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
    assert not (d / "tight.json").exists()


def test_default_refuses_in_one_line_with_what_each_design_reaches(session):
    d = session["dir"]
    proc = _rths("compensate", "fit.json", "--fs", "4096", "--band", "0", "20", "--max-hf-gain", "16",
                 "-o", "tight.json", cwd=d)
    assert proc.returncode == 2 and not (d / "tight.json").exists()
    first = proc.stderr.splitlines()[0]
    assert first.startswith("rths compensate: error: no design meets the tolerance 0.5 dB / 3 deg over 0-20 Hz")
    assert "feed-forward alone: " in first and "feed-forward plus feedback: " in first
    assert "--max-hf-gain" in first and "(with feedback)" in first
    # the feed-forward alone on request: refused, with its own figures
    proc = _rths("compensate", "fit.json", "--fs", "4096", "--band", "0", "20", "--no-feedback", "-o", "ff.json",
                 cwd=d)
    assert proc.returncode == 2 and not (d / "ff.json").exists()
    assert "outside the tolerance" in proc.stderr.splitlines()[0]


def _controller(session):
    from rths_runtime.bundle import load_bundle

    from rths_design.workflows import hydraulic_benchmark as hb

    b = load_bundle(session["dir"] / "ffb.json", fs=FS)
    ff = np.asarray(b.filters["act_cmd"].sos)
    fb = np.asarray(b.filters["act_feedback"].sos)
    return hb.feedforward_feedback(ff, fb, "parallel")


@pytest.mark.shared
@needs_record
def test_identified_ffb_beats_the_sample_controller_on_el_centro_case_1(session):
    from rths_design.workflows import hydraulic_benchmark as hb

    ground = hb.ground_acceleration(EL_CENTRO, scale=0.4, fs=FS, pad=10.0)
    run = hb.simulate_benchmark(ground, _controller(session), case=1, latency=1, histories=False)
    sample = hb.simulate_benchmark(ground, None, case=1, latency=1, histories=False)
    pub = hb.PUBLISHED[1]
    for j in ("J1", "J2", "J3"):
        assert run.criteria[j] < pub[j] and run.criteria[j] < sample.criteria[j], j
    assert not run.diverged


@pytest.mark.long
@pytest.mark.shared
@needs_record
def test_identified_ffb_is_stable_and_better_on_20_perturbed_plants_in_every_case(session):
    from rths_design.workflows import hydraulic_benchmark as hb

    ground = hb.ground_acceleration(EL_CENTRO, scale=0.4, fs=FS, pad=10.0)
    plants = hydraulic.perturbed_plants(20, seed=0)
    ctrl = _controller(session)
    for case in (1, 2, 3, 4):
        runs = hb.simulate_benchmark(ground, ctrl, case=case, params=plants, latency=1, histories=False)
        assert not any(r.diverged for r in runs)
        for j in ("J1", "J2", "J3"):
            assert max(r.criteria[j] for r in runs) < hb.PUBLISHED[case][j], (case, j)
            assert all(math.isfinite(r.criteria[j]) for r in runs)
