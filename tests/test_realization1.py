"""Realization 1 on the twin ``top``: accuracy against the fully physical ``full`` twin, safety, Quanser double.

The reference for every comparison is the ``full`` twin played open loop with
the same ground motion, previewed by the identified table lag (so that in both
tests the table follows the ground motion at the same time: "under the same
table motion").  Accelerations compared are the twin's true absolute floor
accelerations (its ``truth()``), the numerical floor's from the record aligned
by the record's stated ``num_time_lag``; NRMSE is ``rms(e)/rms(ref)`` after a
zero-phase 20 Hz low-pass of both (:func:`rths_design.evaluation.lowpassed_nrmse`).
"""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import quanser_double as qd
from rths_design.bundles import build_test_bundle
from rths_design.evaluation import frf_peaks, lowpassed_nrmse
from rths_design.io import load_record
from rths_design.stability import realization1
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.delays import delays_from_record, trim_loop_delay
from rths_design.sysid.excitation import blwn
from rths_runtime import rig as R
from rths_runtime.log import read_record
from rths_runtime.bundle import TestError, loads_test_bundle
from rths_runtime.loops import check_test_feasible, open_test_rig, playback_command, run_playback, run_test
from rths_runtime.twin.card import TwinCard
from rths_runtime.twin.params import TwinParams

FS = 1000.0
EARTHQUAKES = ("Kobe1995_NishiAkashi_090_PEER_NIS090.AT2", "Northridge1994_Arleta_360_PEER_ARL360.AT2",
               "CapeMendocino1992_CapeMendocino_000_PEER_CPM000.AT2")


class TruthCard(TwinCard):
    """Twin card that logs the true floor accelerations at every sample it returns."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.log = []

    def read_sample(self):
        out = super().read_sample()
        tr = self.truth()
        self.log.append((tr["floor1_acc"], tr["floor2_acc"], tr["table_pos"]))
        return out

    def last(self, n):
        return np.asarray(self.log[-n:])


def reference_building():
    """The twin's fully physical structure (its own ground truth), as a shear building."""
    p = TwinParams()
    m1, m2 = p.full_floor_masses()
    return ShearBuilding([m1, m2], [p.k1, p.k2], [p.c1, p.c2])


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    """Identify the delays open loop, run a short trial, trim, and build the final bundle."""
    tmp = tmp_path_factory.mktemp("r1")
    building = reference_building()
    rig = R.Rig(TwinCard(config="top", fs=FS, seed=5), "top", fs=FS, settle=0.2)
    run_playback(rig, list(blwn(20, fs=FS, seed=11, rms_acc=0.5)), recorder=tmp / "ident.rec")
    delays = delays_from_record(load_record(tmp / "ident.rec"))
    trial = loads_test_bundle(json.dumps(build_test_bundle(1, building, 1, FS, delays=dict(delays))))
    rig = R.Rig(TwinCard(config="top", fs=FS, seed=6), "top", fs=FS, settle=0.2)
    run_test(rig, trial, blwn(30, fs=FS, seed=4, rms_acc=0.2), recorder=tmp / "trial.rec")
    rec = read_record(tmp / "trial.rec")
    residual = trim_loop_delay(np.asarray(rec.channels["num_ag"]), np.asarray(rec.channels["floor2_acc"]), FS,
                               realization1(building))
    final = dict(delays, sensor=delays["sensor"] + residual)
    doc = build_test_bundle(1, building, 1, FS, delays=final)
    return {"bundle": loads_test_bundle(json.dumps(doc)), "delays": delays, "residual": residual, "tmp": tmp}


def run_pair(design, xg, seed=0):
    """The ``full`` reference and the Realization 1 test under the same motion; true accelerations."""
    bundle = design["bundle"]
    n = len(xg)
    full_card = TruthCard(config="full", fs=FS, seed=seed)
    full = run_playback(R.Rig(full_card, "full", fs=FS, settle=0.2),
                        playback_command(xg, FS, lead=bundle.delays["actuator"]))
    assert not full["tripped"], full["reason"]
    card = TruthCard(config="top", fs=FS, seed=seed)
    path = design["tmp"] / "r1.rec"
    summary = run_test(R.Rig(card, "top", fs=FS, settle=0.2), bundle, xg, recorder=path)
    assert not summary["tripped"], summary["reason"]
    rec = read_record(path)
    t = np.arange(n) / FS
    lag = rec.metadata["test"]["num_time_lag"]
    num_a1 = np.interp(t + lag, t, np.asarray(rec.channels["num_a1"]))
    return full_card.last(n), card.last(n), num_a1, rec


def test_identified_delays_are_physical(design):
    # the twin's accelerometers are 50 Hz, zeta 0.7 low-passes: 2 zeta / wn = 4.46 ms at low frequency
    assert design["delays"]["sensor"] == pytest.approx(2 * 0.7 / (2 * np.pi * 50), rel=0.1)
    assert 0.0 < design["delays"]["table"] < 1.5e-3
    assert abs(design["residual"]) < 1e-3  # the trim is a fraction of a sample


def test_blwn_modes_and_peaks_match_the_full_twin(design):
    xg = blwn(50, fs=FS, seed=3, rms_acc=0.2)
    full, top, num_a1, rec = run_pair(design, xg)
    ag = np.zeros_like(xg)
    ag[1:-1] = np.diff(xg, 2) * FS * FS
    bands = ((0.8, 2.0), (2.8, 4.5))
    modes = TwinCard(config="full", fs=FS).true_modes().frequencies
    for ref_y, y in ((full[:, 1], top[:, 1]), (full[:, 0], num_a1)):
        ref_peaks = frf_peaks(ag, ref_y, FS, bands)
        peaks = frf_peaks(ag, y, FS, bands)
        for (f_ref, db_ref), (f, db), f_true in zip(ref_peaks, peaks, modes):
            assert f == pytest.approx(f_ref, rel=0.01)
            assert abs(db - db_ref) < 1.0
            assert f_ref == pytest.approx(f_true, rel=0.02)  # the reference itself is the twin's structure
    assert rec.closed and {"num_x1", "num_Vs", "num_a1", "num_energy"} <= set(rec.channels)


@pytest.mark.shared
@pytest.mark.parametrize("name", EARTHQUAKES)
def test_earthquakes_within_5_percent_nrmse(design, ground_motions_dir, name):
    from rths_design.io.ground_motion import load_ground_motion, motion_to_table_command

    gm = load_ground_motion(ground_motions_dir / name)
    xg = motion_to_table_command(gm, fs=FS, band=(0.25, 20.0), pad=2.0).displacement
    scale = 1.0
    for _ in range(4):  # "scaled to fit": the pre-run check names the largest scale
        try:
            check_test_feasible(design["bundle"], xg * scale)
            break
        except TestError as exc:
            scale *= 0.95 * float(re.search(r"largest scale that passes is ([0-9.e+-]+)", str(exc)).group(1))
    full, top, num_a1, _ = run_pair(design, xg * scale)
    e1 = lowpassed_nrmse(num_a1, full[:, 0], FS)
    e2 = lowpassed_nrmse(top[:, 1], full[:, 1], FS)
    print(f"{name}: scale {scale:.3g}, NRMSE floor 1 {e1:.2%}, floor 2 {e2:.2%}")
    assert e1 < 0.05 and e2 < 0.05, f"{name}: NRMSE floor 1 {e1:.3%}, floor 2 {e2:.3%}"


def test_sign_of_the_story_shear_reproduces_the_full_structure():
    # Independent check of the sign derivation (docs/rths-loops.md): close the
    # numerical bottom story's V_s input with the top story's base shear
    # V_s = m2 a2 = m2 N2 a1 and compare with the two-story building's own FRF.
    b = reference_building()
    bottom, _ = b.substructure(1)
    m, k, c = b.masses, b.stiffness, b.damping
    f = np.linspace(0.5, 8.0, 40)
    s = 2j * np.pi * f
    A, B, C, D = (np.asarray(x) for x in (bottom.A, bottom.B, bottom.C, bottom.D))
    n2 = (c[1] * s + k[1]) / (m[1] * s ** 2 + c[1] * s + k[1])
    full = b.frequency_response(f)[0]
    for sign, close in ((1.0, True), (-1.0, False)):
        a1 = np.empty(f.size, complex)
        for i, si in enumerate(s):
            G = C @ np.linalg.solve(si * np.eye(2) - A, B) + D  # [x1; a1] per [ag; Vs]
            a1[i] = G[1, 0] / (1.0 - sign * G[1, 1] * m[1] * n2[i])
        assert np.allclose(a1, full, rtol=1e-9) is close


def test_a_diverging_loop_is_stopped_by_the_detector_before_a_limit(design, tmp_path):
    # 12 ms of extra sensor delay on floor 2 (ai2) is far past the loop's margin
    card = TwinCard(config="top", fs=FS, seed=2)
    card.inject("delay", "ai2", value=0.012)
    rig = R.Rig(card, "top", fs=FS, settle=0.2)
    summary = run_test(rig, design["bundle"], blwn(40, fs=FS, seed=8, rms_acc=0.1), recorder=tmp_path / "div.rec")
    assert summary["tripped"] and summary["reason"].startswith("instability"), summary["reason"]
    assert summary["peaks"]["table_pos"] < rig.limits.table_stroke
    assert summary["detector_rate"] > 1.0
    rec = read_record(tmp_path / "div.rec")
    assert any(e["kind"] == "interlock" and e["trip"] == "instability" for e in rec.events)


def test_the_whole_runtime_path_on_the_quanser_double(monkeypatch, tmp_path):
    # The double's floors are rigid with its table and its sensors have no lag:
    # a bundle with no delay compensation (the twin's would over-compensate it).
    bundle = loads_test_bundle(json.dumps(build_test_bundle(1, reference_building(), 1, FS)))
    design = {"bundle": bundle}
    qd.install(monkeypatch)
    rig = open_test_rig("quanser", design["bundle"], settle=0.1)
    hil = qd.HIL.instances[-1]
    hil.plant = qd.Plant(payload=R.PAYLOAD_MASS["top"])
    xg = blwn(3, fs=FS, seed=1, rms_acc=0.1, taper=0.5, highpass=0.5)
    lines = []
    summary = run_test(rig, design["bundle"], xg, recorder=tmp_path / "q.rec", status=lines.append)
    rig.card.close()
    assert len(lines) == len(xg) // 100 + 1 and lines[-1].endswith("| done")
    assert lines[0].startswith("t    0.10 s | stroke") and "| overruns " in lines[0] and "floor2" in lines[0]
    assert not summary["tripped"], summary["reason"]
    assert summary["samples"] == len(xg)
    assert dict(hil.calls)["task_start"] == (qd.Clock.HARDWARE_CLOCK_0, FS, qd.HIL.INFINITE)
    assert hil.counts["watchdog_reload"] == len(xg) and hil.counts["watchdog_clear"] == 1
    assert not hil.open and hil.do[R.DO_AMP_ENABLE] == 0
    rec = read_record(tmp_path / "q.rec")
    assert rec.metadata["card"] == "quanser:q8_usb:0" and rec.metadata["configuration"] == "top"
    # the double's floors are rigid with the table: V_s = m2 a_table, checked against the record
    vs = np.asarray(rec.channels["num_Vs"])
    a2 = np.asarray(rec.channels["floor2_acc"])
    assert np.allclose(vs, design["bundle"].parameters["m2"] * a2, rtol=1e-12, atol=1e-12)


def test_rig_configuration_must_match_the_realization(design):
    with pytest.raises(TestError, match="does not match the bundle's Realization 1"):
        open_test_rig("twin:full", design["bundle"])
