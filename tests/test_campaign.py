"""``rths campaign``: the documented workflow end to end, its state file, pauses, resumes and refusals.

* On the twin (one unit: variation 0.1, seed 3, quick settings) the campaign
  runs through without a pause; its files are the ones the single commands
  write (the same command run by hand gives the same bytes), the state file's
  digests are the files', the weighing is the twin's own (twin_truth.weigh),
  the identified modes are the unit's (its eigen-analysis), and a hybrid run
  the pre-run check refuses is a stopped step with the check's own message and
  largest passing scale, not a crash (a motion scaled past the check, injected).
* Each realization plays its own motion: filtered to its band
  (``MOTION_BAND``: the cart's 0.5 Hz) and scaled by ``rths motion
  --fit-bundle`` to its own bundle's pre-run check, against a reference full
  test of that same motion; Realization 2 through the CLI within 10 %.
* Through the CLI alone the campaign reaches the test matrix's accuracy on
  that unit: the accelerometers calibrated by ``rths building --sensor-gains
  --calibrate-from`` (against the twin's own sensitivities), the loop's given
  to the bundle with its provenance, and ``rths evaluate --gains`` putting
  Realization 1 within 5 % of the unit's own full test on both floors.
* On the lab's rig (the Quanser SDK double, and the twin behind a rig spec
  that is not the twin's so every lab pause happens): it pauses before
  anything moves that needs the lab, resumes where it stopped, skips the steps
  whose files are unchanged (their mtimes kept), reruns a step whose output is
  missing, and refuses options that conflict with the state file.
"""

import json
import os
import shutil

import pytest

import quanser_double
from rths_design.cli import main
from rths_design.workflows import campaign as cp

RIG = ["--rig", "twin", "--variation", "0.1", "--seed", "3", "--quick"]


def _state(folder):
    return json.loads((folder / cp.STATE_FILE).read_text())


@pytest.fixture(scope="module")
def twin_campaign(tmp_path_factory):
    folder = tmp_path_factory.mktemp("campaign") / "c"
    code = main(["campaign", *RIG, "-o", str(folder)])
    return folder, code, _state(folder)


def test_the_twin_runs_through_without_a_pause(twin_campaign):
    folder, code, state = twin_campaign
    assert state["status"] in ("done", "refused")
    assert "pending" not in state
    assert code == (0 if state["status"] == "done" else 2)
    for step in state["order"]:
        rec = state["steps"][step]
        assert rec["status"] in ("done", "refused", "blocked"), (step, rec)
        if rec["status"] == "blocked":  # only what needs a refused run's record
            assert all(state["steps"]["run_" + m.removesuffix(".rec")]["status"] == "refused" for m in rec["missing"])
    for step in ("run_full", "building", "bundle_r1", "run_r1_quake0", "cart", "bundle_r2", "reference_quake0",
                 "evaluate_r1_quake0", "motion_r2_quake0", "run_r2_quake0", "reference_r2_quake0",
                 "evaluate_r2_quake0"):
        assert state["steps"][step]["status"] == "done", step


def test_outputs_are_the_single_commands_files(twin_campaign, tmp_path):
    folder, _, state = twin_campaign
    for step in state["order"]:
        rec = state["steps"][step]
        for name, sha in rec.get("outputs", {}).items():
            assert cp.digest(folder / name) == sha, (step, name)
    # the documented command run by hand on the campaign's record writes the same bytes
    argv = state["steps"]["frf_full"]["argv"]
    mine = [str(tmp_path / "frf_full.json") if a == str(folder / "frf_full.json") else a for a in argv]
    mine = [a for a in mine if not a.endswith("frf_full.png") and a != "--plot"]
    assert main(mine) == 0
    assert cp.digest(tmp_path / "frf_full.json") == state["steps"]["frf_full"]["outputs"]["frf_full.json"]
    argv = state["steps"]["building"]["argv"]
    assert main([str(tmp_path / "b.json") if a == str(folder / "building.json") else a for a in argv]) == 0
    assert cp.digest(tmp_path / "b.json") == cp.digest(folder / "building.json")


def test_the_twin_weighs_and_identifies_its_own_unit(twin_campaign):
    from rths_design.workflows.twin_truth import weigh
    from rths_runtime.twin.card import TwinCard

    folder, _, state = twin_campaign
    card = TwinCard(config="full", seed=3, variation=0.1)
    read = weigh(card.params)
    assert state["masses"]["floor"]["kg"] == read["floor"] and state["masses"]["cart"]["kg"] == read["cart"]
    assert all("twin's weighing" in m["source"] for m in state["masses"].values())
    assert "--known-mass 2 " + f"{state['masses']['top']['kg']:g}" in state["steps"]["building"]["command"]
    truth = card.true_modes().frequencies
    found = [m["freq_hz"] for m in state["results"]["modes"]]
    assert found == pytest.approx(sorted(truth)[:2], rel=5e-3)  # 120 s of BLWN: a few tenths of a percent
    # the bundle's masses are the weighed ones, and says so
    r2 = json.loads((folder / "r2.json").read_text())
    assert r2["provenance"]["sources"]["p"]["option"] == "--floor-mass"


def test_the_cli_calibrates_the_accelerometers_of_the_unit(twin_campaign):
    from rths_runtime.twin.card import TwinCard

    folder, _, state = twin_campaign
    building = json.loads((folder / "building.json").read_text())
    gains = building["sensor_gains"]["gains"]
    true = TwinCard(config="full", seed=3, variation=0.1).params.accel_gain  # the unit's own, unseen by the CLI
    for ch, g in zip(("table_acc", "floor1_acc", "floor2_acc"), true):
        assert gains[ch] == pytest.approx(g, rel=1e-3), ch  # 120 s of BLWN; the spread is +/-2 %
    assert building["sensor_gains"]["sources"]["table_acc"]["record"] == str(folder / "blwn_full.rec")
    for name, channel in (("r1.json", "floor2_acc"), ("r2.json", "floor1_acc")):
        bundle = json.loads((folder / name).read_text())
        assert bundle["parameters"]["sensor_gain"] == gains[channel]
        source = bundle["provenance"]["sources"]["sensor_gain"]
        assert source["source"] == "identified" and source["channel"] == channel
        assert source["fit"] == str(folder / "building.json")
    assert "--gains" in state["steps"]["evaluate_r1_quake0"]["argv"]


def test_realization1_through_the_cli_meets_the_target(twin_campaign):
    """Issue 12: Realization 1 within 5 % on both floors, accelerometers, against the same unit's full test."""
    folder, _, state = twin_campaign
    summary = state["steps"]["evaluate_r1_quake0"]["summary"]
    assert summary["realization"] == 1 and summary["gains"]
    assert set(summary["responses"]) == {"floor1_acc", "floor2_acc"}  # the numerical floor is judged too
    for ch, r in state["results"]["r1_quake0"].items():
        assert r <= 0.05, f"Realization 1 {ch}: NRMSE {100 * r:.2f} %"
    # the figure is the library's one lab comparison (rths_design.evaluation), not a copy of it
    from rths_design.evaluation import evaluate_records
    from rths_design.io import load_record

    rec, ref = load_record(folder / "r1_quake0.rec"), load_record(folder / "reference_quake0.rec")
    calibrated = evaluate_records(rec, ref, gains=summary["gains"])
    assert {ch: r["nrmse"] for ch, r in calibrated.responses.items()} == state["results"]["r1_quake0"]


def test_realization2_through_the_cli_meets_the_target(twin_campaign):
    """Issue 12: Realization 2 within 10 % on both floors, accelerometers, against the same unit's full test."""
    folder, _, state = twin_campaign
    summary = state["steps"]["evaluate_r2_quake0"]["summary"]
    assert summary["realization"] == 2 and summary["gains"]
    assert state["steps"]["evaluate_r2_quake0"]["inputs"].keys() >= {"reference_r2_quake0.rec"}
    for ch, r in state["results"]["r2_quake0"].items():
        assert r <= 0.10, f"Realization 2 {ch}: NRMSE {100 * r:.2f} %"


def test_each_realization_plays_its_own_band_at_its_own_check(twin_campaign):
    from rths_design.cli.motion import BUNDLE_FRACTION
    from rths_design.io import load_record
    from rths_design.workflows.common import MOTION_BAND
    from rths_runtime.bundle import load_test_bundle
    from rths_runtime.loops.preflight import preflight

    folder, _, state = twin_campaign
    for r, name in ((1, "quake0.npz"), (2, "r2_quake0.npz")):
        rec = load_record(folder / name)
        assert rec.metadata["band"] == list(MOTION_BAND[r])
        # at BUNDLE_FRACTION of the bundle's check (or of the table's, whichever is smaller)
        check = preflight(load_test_bundle(folder / f"r{r}.json"), [float(v) for v in rec["table_cmd"]])
        assert check.accepted and check.max_scale >= 1 / BUNDLE_FRACTION * (1 - 2e-3), (r, check.max_scale)
        assert r == 1 or check.max_scale == pytest.approx(1 / BUNDLE_FRACTION, rel=2e-3)


def test_motion_fit_bundle_is_the_checks_scale_and_refuses_a_bad_bundle(twin_campaign, tmp_path, capsys):
    from rths_design.cli.motion import BUNDLE_FRACTION, FIT_FRACTION

    folder, _, _ = twin_campaign
    out = tmp_path / "m.npz"
    argv = ["motion", "kanai-tajimi", "--seed", "4", "--band", "0.5", "20"]
    assert main([*argv, "--fit-bundle", str(folder / "r2.json"), "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    check = summary["bundle_check"]
    assert check["binding"] == "cart_stroke" and check["fraction"] == BUNDLE_FRACTION
    assert summary["scale"] == pytest.approx(min(BUNDLE_FRACTION * check["max_scale"],
                                                 FIT_FRACTION * summary["feasibility"]["max_scale"] * summary["scale"]),
                                             rel=1e-9)
    (tmp_path / "bad.json").write_text("{}")
    code = main([*argv, "--fit-bundle", str(tmp_path / "bad.json"), "-o", str(tmp_path / "n.npz")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "bad.json" in err and "Traceback" not in err
    assert not (tmp_path / "n.npz").exists()


def test_a_refused_run_is_a_stopped_step_with_the_preflight_message(twin_campaign, tmp_path, monkeypatch):
    """Fault injected: Realization 2's motion written at 1.5 times what its check accepts; nothing moves."""
    import rths_design.cli.motion as motion_cli
    from rths_design.io import load_record
    from rths_runtime.bundle import load_test_bundle
    from rths_runtime.loops.preflight import preflight

    folder = tmp_path / "c"
    shutil.copytree(twin_campaign[0], folder)
    state_file = folder / cp.STATE_FILE  # the copy's commands name the copy's files: only what changed reruns
    state_file.write_text(state_file.read_text().replace(str(twin_campaign[0]), str(folder)))
    os.remove(folder / "r2_quake0.npz")
    fit = motion_cli._bundle_scale

    def inflated(path, displacement, fs):  # the fault: Realization 2's check read 1.5 times too lenient
        check = fit(path, displacement, fs)
        if str(path).endswith("r2.json"):
            check.max_scale *= 1.5
        return check

    monkeypatch.setattr(motion_cli, "_bundle_scale", inflated)
    stale = (folder / "r2_quake0.rec").read_bytes()  # the earlier run's record: kept, never evaluated again
    assert main(["campaign", *RIG, "-o", str(folder)]) == 2
    state = _state(folder)
    assert state["status"] == "refused" and state["refused"] == ["run_r2_quake0"]
    for step in state["refused"]:
        rec = state["steps"][step]
        bundle = load_test_bundle(folder / rec["argv"][rec["argv"].index("--bundle") + 1])
        xg = [float(v) for v in load_record(folder / rec["argv"][rec["argv"].index("--motion") + 1]).channel("table_cmd")]
        plan = preflight(bundle, xg)
        assert not plan.accepted and rec["message"] == plan.message()
        assert rec["max_scale"] == pytest.approx(plan.max_scale)
        assert rec["max_scale"] == pytest.approx(1 / (1.5 * motion_cli.BUNDLE_FRACTION), rel=2e-3)
    assert (folder / "r2_quake0.rec").read_bytes() == stale  # nothing moved, nothing overwritten
    assert state["steps"]["evaluate_r2_quake0"] == {"status": "blocked", "missing": ["r2_quake0.rec"]}
    assert state["steps"]["evaluate_r1_quake0"]["status"] == "done"
    assert state["results"]["r2_quake0"]["max_scale"] == rec["max_scale"]


def test_rerun_skips_everything_and_conflicts_are_refused(twin_campaign, capsys):
    folder, _, state = twin_campaign
    mtimes = {p.name: p.stat().st_mtime_ns for p in folder.iterdir() if p.name != cp.STATE_FILE}
    main(["campaign", *RIG, "-o", str(folder)])
    out = capsys.readouterr().out
    assert out.count("skipped") == sum(state["steps"][s]["status"] == "done" for s in state["order"])
    assert {p.name: p.stat().st_mtime_ns for p in folder.iterdir() if p.name != cp.STATE_FILE} == mtimes
    for options, word in ((["--variation", "0.2"], "--variation"), (["--seed", "4"], "--seed"),
                          (["--floor-mass", "2.0"], "--floor-mass"), (["--motion", "kanai-tajimi:5"], "--motion")):
        assert main(["campaign", "--rig", "twin", "-o", str(folder), *options]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "conflicts" in err and word in err
    assert main(["campaign", "--rig", "quanser", "-o", str(folder)]) == 2
    assert "--rig quanser conflicts" in capsys.readouterr().err
    assert _state(folder)["steps"] == _state(folder)["steps"]


@pytest.mark.parametrize("rig", ["twin:top", "quanser:full:0", "sim"])
def test_a_rig_spec_with_a_configuration_is_refused(tmp_path, capsys, rig):
    assert main(["campaign", "--rig", rig, "-o", str(tmp_path / "c")]) == 2
    assert "chooses each step's configuration" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


def test_quanser_pauses_before_anything_moves(tmp_path, monkeypatch, capsys):
    hil = quanser_double.install(monkeypatch)
    monkeypatch.setitem(cp.QUICK, "blwn_s", 4.0)  # the double runs in Python: a short record
    from rths_runtime.card import QuanserCard

    # the double has no hardware clock: wall-clock overruns of a loaded test machine are no deadline
    monkeypatch.setattr(QuanserCard, "has_deadline", False)
    folder = tmp_path / "lab"
    assert main(["campaign", "--rig", "quanser", "--quick", "-o", str(folder)]) == 0
    out = capsys.readouterr().out
    state = _state(folder)
    assert state["status"] == "paused" and state["pending"]["step"] == "run_full"
    assert "PAUSED before run_full: " + cp.MOUNT["full"] in out
    assert hil.HIL.instances == [] and (folder / "blwn.npz").is_file() and not (folder / "blwn_full.rec").exists()
    # the lab mounted it and reran: the run happens on the card, the excitation is not written again
    before = (folder / "blwn.npz").stat().st_mtime_ns
    assert main(["campaign", "--rig", "quanser", "-o", str(folder), "--until", "run_full"]) == 0
    state = _state(folder)
    assert state["status"] == "stopped" and state["mounted"] == "full"
    assert len(hil.HIL.instances) == 1 and (folder / "blwn_full.rec").is_file()
    assert (folder / "blwn.npz").stat().st_mtime_ns == before
    assert state["steps"]["run_full"]["summary"]["samples"] == 4000


def test_lab_flow_pauses_for_every_action_and_resumes(tmp_path, monkeypatch, capsys):
    # the twin behind a lab rig spec: every pause of the lab happens, and the steps really run
    monkeypatch.setattr(cp.Settings, "spec", lambda self, config: f"twin:{config}")
    monkeypatch.setitem(cp.QUICK, "blwn_s", 40.0)  # what is tested is the flow, not the identification
    folder = tmp_path / "lab"
    lab = ["campaign", "--rig", "quanser:7", "--quick", "-o", str(folder)]
    assert main(lab) == 0
    assert _state(folder)["pending"]["step"] == "run_full"
    assert main(lab) == 0  # mounted: BLWN, FRF, modes; then the top floor must be weighed
    state = _state(folder)
    assert state["pending"]["step"] == "weigh_top" and "--top-mass KG" in state["pending"]["instruction"]
    assert [k for k in state["order"] if state["steps"].get(k, {}).get("status") == "done"] == [
        "excite_blwn", "run_full", "frf_full", "modal_full"]
    assert main(lab) == 0  # rerun without the mass: the same pause, nothing run again
    assert _state(folder)["pending"]["step"] == "weigh_top"
    capsys.readouterr()
    assert main([*lab, "--top-mass", "2.503"]) == 0  # building, then the top story alone must be mounted
    state = _state(folder)
    assert state["pending"] == {"step": "run_top", "action": "mount", "config": "top",
                                "instruction": cp.MOUNT["top"]}
    assert state["masses"]["top"] == {"kg": 2.503, "source": "weighed by the lab", "option": "--top-mass"}
    assert "--known-mass 2 2.503" in state["steps"]["building"]["command"]
    mtimes = {p.name: p.stat().st_mtime_ns for p in folder.iterdir() if p.name != cp.STATE_FILE}
    # a missing output reruns its step; the same bytes again leave the steps that read it skipped
    os.remove(folder / "frf_full.json")
    assert main([*lab, "--until", "run_top"]) == 0
    out = capsys.readouterr().out
    assert "rths frf" in out and "modal_full: done, its files unchanged: skipped" in out
    assert "building: done, its files unchanged: skipped" in out
    state = _state(folder)
    assert state["status"] == "stopped" and state["steps"]["run_top"]["status"] == "done"
    now = {p.name: p.stat().st_mtime_ns for p in folder.iterdir() if p.name != cp.STATE_FILE}
    assert {k: v for k, v in now.items() if k in mtimes and k not in ("frf_full.json", "frf_full.png")} == {
        k: v for k, v in mtimes.items() if k not in ("frf_full.json", "frf_full.png")}
    # a changed mass conflicts with the recorded one
    assert main([*lab, "--top-mass", "2.6"]) == 2
    assert "--top-mass 2.6 conflicts with the 2.503 kg" in capsys.readouterr().err
