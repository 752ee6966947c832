"""The demo workflow (quick form) on the twin: figures, summary.json, report.html, bundles,
checked against the twin's own ground truth and against independent methods."""

import contextlib
import io
import json
import re
from pathlib import Path

import pytest

from rths_design.cli import main

SHARED = Path(__file__).resolve().parents[1] / ".." / "shared"
MOTIONS = SHARED / "data" / "ground_motions"


def _strict(text):
    """json.loads that refuses NaN and Infinity (summary.json must be strict JSON)."""
    def refuse(name):
        raise ValueError(f"non-standard JSON constant {name}")
    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo") / "out"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["demo", "--quick", "-o", str(out)])
    lines = buf.getvalue()
    summary = _strict((out / "summary.json").read_text())
    return code, out, summary, lines


def test_quick_demo_runs_and_writes_every_figure(demo):
    code, out, summary, lines = demo
    assert code == 0
    assert list(summary["steps"])[0] == "campaign"  # the documented workflow first: later steps run its bundles
    assert set(summary["steps"]) == {"campaign", "blwn_full", "blwn_top", "earthquake_full", "compensation",
                                     "stability", "realization1", "realization2", "highrise"}
    for name in summary["figures"].values():
        assert (out / name).stat().st_size > 10_000
    assert "Kanai-Tajimi" in lines  # no folder given: the stochastic stand-in


def test_campaign_runs_through_the_command_line_and_its_bundles_are_the_tests(demo):
    """The first step is `rths campaign --rig twin` as a user types it; Realization 1 and 2 run its bundles."""
    code, out, summary, lines = demo
    steps = summary["steps"]
    camp = steps["campaign"]
    assert camp["command"] == f"rths campaign --rig twin --seed 0 -o {out / 'campaign'} --quick"
    assert camp["exit_code"] == 0 and camp["status"] == "done" and camp["refused"] == []
    state = json.loads((out / "campaign" / "campaign.json").read_text())
    assert camp["steps_done"] == camp["steps_total"] == len(state["order"])
    # the section is the state file's: modes, each test's scale and NRMSE per floor as `rths evaluate` gave them
    assert [m["freq_hz"] for m in camp["modes"]] == [m["freq_hz"] for m in state["results"]["modes"]]
    assert [t["test"] for t in camp["tests"]] == ["r1_quake0", "r2_quake0"]
    for t in camp["tests"]:
        assert t["status"] == "done" and 0 < t["scale"]
        assert t["floor1_nrmse"] == state["results"][t["test"]]["floor1_acc"]
        assert t["floor2_nrmse"] == state["results"][t["test"]]["floor2_acc"]
    titles = [t["title"] for t in camp["tables"]]
    assert len(titles) == 3 and "campaign.json" in titles[2]
    assert [row[0] for row in camp["tables"][2]["rows"]] == state["order"]
    assert "campaign done" in lines and "r2_quake0 kanai-tajimi" in lines
    # the demo's hybrid tests run the campaign's bundles, and the R2 margin is that bundle's drive model
    assert steps["realization1"]["bundle"] == str(out / "campaign" / "r1.json")
    assert steps["realization2"]["bundle"] == str(out / "campaign" / "r2.json")
    r2 = json.loads((out / "campaign" / "r2.json").read_text())
    assert steps["realization2"]["sensor_delay_ms"] == pytest.approx(1e3 * r2["delays"]["sensor"])
    assert not (out / "bundles" / "r1_test.json").exists() and not (out / "bundles" / "r2_test.json").exists()


def test_a_refused_campaign_step_is_reported_not_raised(tmp_path, monkeypatch):
    """A run the pre-run check refuses is a row of the section (exit 2), not a crash of the demo."""
    import sys

    import rths_design.cli
    from rths_design.report import _cell
    from rths_design.workflows.demo import DemoContext
    from rths_design.workflows.demo_campaign import step_campaign

    state = {"settings": {"motions": ["kanai-tajimi:0"]}, "status": "refused", "refused": ["run_r2_quake0"],
             "order": ["motion_quake0", "run_r1_quake0", "motion_r2_quake0", "run_r2_quake0"],
             "steps": {"motion_quake0": {"status": "done", "command": "rths motion ...", "summary": {"scale": 0.4}},
                       "run_r1_quake0": {"status": "done", "command": "rths run ...", "summary": {"overruns": 0}},
                       "motion_r2_quake0": {"status": "done", "command": "rths motion ...",
                                            "summary": {"scale": 0.08}},
                       "run_r2_quake0": {"status": "refused", "command": "rths run ...",
                                         "message": "cart_stroke above its limit", "max_scale": 0.5}},
             "results": {"r1_quake0": {"floor1_acc": 0.01, "floor2_acc": 0.02},
                         "r2_quake0": {"refused": "cart_stroke above its limit", "max_scale": 0.5}}}

    def refused_campaign(argv):  # what `rths campaign` leaves when a run is refused: its state, exit 2
        folder = Path(argv[argv.index("-o") + 1])
        folder.mkdir(parents=True)
        (folder / "campaign.json").write_text(json.dumps(state))
        print("rths campaign: error: run_r2_quake0 refused by the pre-run check", file=sys.stderr)
        return 2

    monkeypatch.setattr(rths_design.cli, "main", refused_campaign)
    lines = []
    section, _ = step_campaign(DemoContext(out=tmp_path, log=lines.append))
    assert section["exit_code"] == 2 and section["status"] == "refused" and section["refused"] == ["run_r2_quake0"]
    r1, r2 = section["tests"]
    assert r1["status"] == "done" and r1["floor2_nrmse"] == 0.02 and r1["scale"] == 0.4
    assert r2["status"].startswith("refused: cart_stroke") and r2["floor1_nrmse"] is None
    assert section["tables"][0]["rows"][1][-1].startswith("REFUSED: cart_stroke")
    assert [row[1] for row in section["tables"][2]["rows"]] == ["done", "done", "done", "REFUSED"]
    assert any("refused by the pre-run check" in line for line in lines)  # its stderr is in the demo's log
    assert 'class="bad"' in _cell(r2["status"].upper()) and 'class="bad"' not in _cell("tripped")


def test_hybrid_steps_are_skipped_when_the_campaign_made_no_bundle(tmp_path):
    """A campaign stopped before its bundles: the Realization steps say so in their sections, the demo goes on."""
    from rths_design.workflows.demo import DemoContext
    from rths_design.workflows.realization1 import step_realization1
    from rths_design.workflows.realization2 import step_realization2

    ctx = DemoContext(out=tmp_path, log=lambda line: None,
                      results={"campaign": {"state": {"status": "tripped"}, "code": 3}})
    for step, name in ((step_realization1, "r1.json"), (step_realization2, "r2.json")):
        section, figures = step(ctx)
        assert figures == {} and section["skipped"].startswith(f"skipped: the campaign made no {name}")
        assert "campaign tripped, exit 3" in section["skipped"]


def test_modes_and_building_match_the_twin(demo):
    from rths_design.workflows.twin_truth import twin_structure
    from rths_design.sysid.building import ShearBuilding

    _, out, summary, _ = demo
    full = summary["steps"]["blwn_full"]["modes"]
    top = summary["steps"]["blwn_top"]["modes"]
    # identified against the twin's own eigen-analysis: within 1 % (issue target)
    assert [abs(m["freq_error"]) < 0.01 for m in full + top] == [True, True, True]
    truth, _ = twin_structure()
    model = ShearBuilding.from_json(out / "building.json")
    assert model.masses[1] == pytest.approx(truth.masses[1])  # the known mass is kept
    # the unknown floor mass and both stiffnesses come from the FRFs alone
    assert model.masses[0] == pytest.approx(truth.masses[0], rel=0.02)
    assert list(model.stiffness) == pytest.approx(list(truth.stiffness), rel=0.02)


def test_earthquake_fits_the_table(demo):
    eq = demo[2]["steps"]["earthquake_full"]
    assert not eq["tripped"] and 0 < eq["scale"] < eq["max_feasible_scale"]


def test_compensation_bundles_load_and_compensation_helps(demo):
    from rths_runtime.bundle import load_bundle

    _, out, summary, _ = demo
    comp = summary["steps"]["compensation"]["channels"]
    assert set(comp) == {"table_pos", "table_acc", "floor1_acc", "floor2_acc", "cart1_pos"}
    for ch, c in comp.items():
        filt = load_bundle(c["bundle"], fs=1000.0).make_filter(ch)
        assert filt.step(0.0) == 0.0  # a linear filter at rest stays at rest
        # measured, not predicted: the compensated path lags far less than the raw one (the cart, with its
        # drive feed-forward, is inside the tolerance raw: there compensation must still not make it worse)
        raw = c["uncompensated"]["phase_deg"]
        assert c["compensated"]["phase_deg"] < (0.5 * raw if raw > 3.0 else raw), ch
    for ch in ("table_pos", "table_acc", "cart1_pos"):  # the tolerance, as in test_compensation_twin
        assert comp[ch]["meets_tolerance"], (ch, comp[ch]["compensated"])


def test_stability_margins_agree_with_the_closed_loop_spectrum(demo):
    loops = demo[2]["steps"]["stability"]["loops"]
    assert set(loops) == {"realization1", "realization2"}
    for real, pair in loops.items():
        for label, s in pair.items():
            # two independent methods: crossing-based exact intervals, collocation roots
            damping = [z for _, z in s["modes_hz_zeta"]]
            assert damping, (real, label)
            assert (min(damping) > 0) == s["stable_at_present_delay"], (real, label, damping)
            if s["stable_at_present_delay"]:
                lo, hi = s["interval"]
                hi = float("inf") if hi == "inf" else hi
                assert lo <= s["delay_present"] < hi
                assert s["headroom"] == pytest.approx(hi - s["delay_present"])
        assert not pair["compensated"]["margin"]["neutral"]  # sensor roll-off keeps |L(j inf)| < 1


def test_feasibility_is_consistent_with_the_earthquake_step(demo):
    steps = demo[2]["steps"]
    feas = steps["stability"]["feasibility"]
    assert [f["motion"] for f in feas] == [steps["earthquake_full"]["motion"]]
    f = feas[0]
    assert f["table_max_scale"] == pytest.approx(steps["earthquake_full"]["max_feasible_scale"])
    assert f["max_scale"] == min(f["table_max_scale"], f["cart_max_scale"]) > 0


def test_report_is_self_contained_and_has_the_paper_comparison(demo):
    _, out, summary, _ = demo
    html = (out / "report.html").read_text()
    assert len(re.findall(r"<img ", html)) == len(summary["figures"])
    assert re.findall(r"""(?:src|href)=["'](?!data:)""", html) == []  # no external asset
    assert "<script" not in html
    assert "pending" in html  # Realization 1 measured on the twin: a later step
    assert "3.74" in html and "2.47" in html


def test_missing_motions_folder_is_one_line_exit_2(tmp_path, capsys):
    assert main(["demo", "--motions", str(tmp_path / "nope"), "-o", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--motions" in err[0] and "no such folder" in err[0]


@pytest.mark.skipif(not MOTIONS.is_dir(), reason="../shared/data/ground_motions is absent")
def test_real_record_is_picked_when_a_folder_is_given():
    from rths_design.workflows.earthquake import PREFERRED_MOTIONS, pick_motion

    lines = []
    motion, source = pick_motion(MOTIONS, lines.append)
    assert Path(source).name == PREFERRED_MOTIONS[0]
    assert motion.pga > 1.0  # Kobe KJMA: about 8 m/s^2


def test_compare_to_reference_measures_a_known_error(demo, tmp_path):
    from rths_design.workflows.demo import DemoContext
    from rths_design.workflows.earthquake import compare_to_reference
    from rths_design.io import load_record
    from rths_design.io.records import Record

    ref = load_record(demo[1] / "earthquake_full.rec")
    ctx = DemoContext(out=tmp_path, results={"reference": {"record": ref}})
    # a response 10 % too large on every floor: NRMSE and peak error are exactly 0.1 (linear low-pass)
    scaled = Record(ref.fs, {ch: 1.1 * ref[ch] for ch in ("floor1_acc", "floor2_acc")})
    table, ev, figures = compare_to_reference(ctx, scaled, "r_test", "scaled copy")
    for ch in ("floor1_acc", "floor2_acc"):
        assert ev[ch]["nrmse"] == pytest.approx(0.1, rel=1e-9)
        assert ev[ch]["peak_error"] == pytest.approx(0.1, rel=1e-9)
    assert [row[0] for row in table["rows"]] == ["floor1_acc", "floor2_acc"]
    assert (tmp_path / figures["r_test"]).stat().st_size > 10_000
    same, _, _ = compare_to_reference(ctx, ref, "r_same", "itself")
    assert all(row[1] == 0.0 for row in same["rows"])


def test_realization1_reproduces_the_full_test(demo):
    """Realization 1 on twin top against the full twin under the same motion (issue targets:
    modes within 1 %, peaks within 1 dB; the quick run's short records are enough for both)."""
    r1 = demo[2]["steps"]["realization1"]
    for m in r1["modes"]:
        assert abs(m["freq_error"]) < 0.01, m
        assert abs(m["floor2_peak_error_db"]) < 1.0 and abs(m["floor1_peak_error_db"]) < 1.0, m
    assert r1["earthquakes"] and all(not q["tripped"] for q in r1["earthquakes"])
    assert demo[2]["paper"] if "paper" in demo[2] else True


def test_realization2_reproduces_the_full_test_and_its_margin_holds(demo):
    """Realization 2 on twin bottom against the full twin under the same table motion (issue targets: modes
    within 1 %); the drive model's margin checked on the twin as tests/test_realization2.py judges it."""
    from rths_design.workflows.realization2 import GROWTH_THRESHOLD, ONSET_FACTORS
    from rths_runtime import rig as R

    steps = demo[2]["steps"]
    r2 = steps["realization2"]
    assert r2["washout_hz"] == pytest.approx(0.2) and r2["settle_s"] == pytest.approx(30.0)  # the standard path
    assert all(not run["tripped"] for run in r2["runs"][:1 + len(r2["earthquakes"])])  # BLWN and earthquakes
    assert len(r2["modes"]) == 2
    for m in r2["modes"]:
        assert abs(m["freq_error"]) < 0.01, m
    assert r2["earthquakes"] and all(not q["tripped"] and 0 < q["scale"] for q in r2["earthquakes"])
    for q in r2["earthquakes"]:
        assert q["peak_cart1_pos_m"] < R.CART_STROKE
        assert set(q["floors"]) == set(q["floors_measured"]) == {"floor1_acc", "floor2_acc"}
    # the onset: the free vibration decays at 0.9 x the predicted margin, diverges (or is stopped) at 1.1 x
    assert 5.0 < r2["margin"]["predicted_ms"] < 15.0 and not r2["margin"]["neutral"]
    below, above = r2["onset"]
    assert (below["factor"], above["factor"]) == ONSET_FACTORS
    assert below["delay_ms"] == pytest.approx(0.9 * r2["margin"]["predicted_ms"])
    assert not below["tripped"] and below["growth_per_s"] < 0.0, below
    assert above["tripped"] or above["growth_per_s"] > GROWTH_THRESHOLD, above
    det = r2["detector"]
    assert det["by_detector"] and det["reason"].startswith("instability"), det
    assert det["peak_cart1_pos_m"] < R.CART_STROKE and det["peak_table_pos_m"] < R.TABLE_SOFT_STROKE
    assert {"r2_frf", "r2_quake1"} <= set(r2["figures"])
    # the step supplies the report's tables and the paper comparison
    assert len(r2["tables"]) == 4 and [p["key"] for p in r2["paper"]] == ["r2_mode_1_hz", "r2_mode_2_hz"]
    # the mass-path compensation costs margin (the price of its accuracy): K_m = 1 tolerates the most delay
    alt = r2["margin"]["alternatives_ms"]
    assert alt["uncompensated (K_m = 1)"] > alt["first-order lead (mass=lead)"] > 0.9 * r2["margin"]["predicted_ms"]


def test_highrise_top_has_more_modes_and_a_stroke_check(demo):
    rows = demo[2]["steps"]["highrise"]["buildings"]
    two, tall = rows
    assert tall["stories"] == 6 and tall["modes_hz"][0] < two["modes_hz"][0]  # taller: softer first mode
    assert all(0 < f["max_scale"] for r in rows for f in r["feasibility"])


def test_a_campaign_of_other_settings_in_the_demo_folder_is_started_afresh(tmp_path):
    """The demo resumes its own campaign and removes one the campaign's resume check would refuse."""
    from types import SimpleNamespace

    from rths_design.workflows import demo_campaign as dc
    from rths_design.workflows.campaign import STATE_FILE, Campaign

    folder = tmp_path / dc.CAMPAIGN_DIR
    logged = []
    ctx = SimpleNamespace(out=tmp_path, seed=0, quick=True, motions_dir=None, log=logged.append)
    Campaign.open(folder, "twin", seed=0, quick=True, log=lambda s: None).save()
    dc._fresh_folder(folder, ctx)
    assert (folder / STATE_FILE).is_file() and not logged
    Campaign.open(folder, "twin", seed=0, quick=True, log=lambda s: None).save()
    dc._fresh_folder(folder, SimpleNamespace(**dict(vars(ctx), seed=4)))
    assert not folder.exists() and "conflicts" in logged[0]
