"""Issue-level checks of the lab bench on the twin: identification figures, an
earthquake that fits the table, and one scaled past the limits that trips the
table interlock cleanly."""

import json

import numpy as np
import pytest

from rths_design.cli import main
from rths_design.io import feasibility, load_ground_motion, load_record, motion_to_table_command
from rths_runtime.errors import InterlockTrip
from rths_runtime.loops import open_rig, run_playback

KOBE = "RSN1106_Kobe1995_KJMA_000_PEER-NGA.AT2"


def test_earthquake_fit_table_runs_on_full_without_trip(ground_motions_dir, tmp_path, capsys):
    cmd = tmp_path / "kobe.npz"
    rec = tmp_path / "kobe.rec"
    assert main(["motion", str(ground_motions_dir / KOBE), "--fit-table", "-o", str(cmd)]) == 0
    capsys.readouterr()
    assert main(["run", "--rig", "twin:full", "--excitation", str(cmd), "-o", str(rec), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert not summary["tripped"]
    assert [e for e in summary["events"] if e["kind"] == "interlock"] == []
    record = load_record(rec)
    # the table really moved the structure: the floors respond at several times the table's peak acceleration
    assert np.max(np.abs(record["floor2_acc"])) > 2 * np.max(np.abs(record["table_acc"]))


def test_earthquake_past_the_limits_trips_the_table_interlock(ground_motions_dir, tmp_path):
    motion = load_ground_motion(ground_motions_dir / KOBE)
    unit = motion_to_table_command(motion, fs=1000.0, scale=1.0, pad=2.0)
    scale = 1.5 * feasibility(unit).max_scale
    cmd = motion_to_table_command(motion, fs=1000.0, scale=scale, pad=2.0)
    assert not feasibility(cmd).feasible  # the design side would refuse it; the runtime must stop it too
    path = tmp_path / "over.rec"
    rig = open_rig("twin:full", fs=1000.0, seed=0, recorder=str(path))
    try:
        with pytest.raises(InterlockTrip) as info:
            run_playback(rig, cmd.displacement.tolist(), raise_on_trip=True)
        truth = rig.card.truth()
    finally:
        rig.card.close()
    # the soft stroke limit on the reference acts before the stage reaches the limit switches
    assert info.value.reason.split(":")[0] == "table_stroke"
    # the stage stopped inside its stroke, short of the limit switches
    assert abs(truth["table_pos"]) < 0.0742
    record = load_record(path)
    assert record.metadata["closed"]
    assert record.metadata["summary"]["tripped"]
    # outputs ramped to exactly 0 V, then the amplifier disabled
    assert record["ao0"][-1] == 0.0
    assert record.events[-1]["kind"] == "stop" and "amplifier disabled" in record.events[-1]["message"]
