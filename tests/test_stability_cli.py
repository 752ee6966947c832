"""``rths stability``: text and JSON summaries, figure, one-line errors."""

import json

import pytest

from rths_design.cli import main
from rths_design.stability.loopfile import load_loop
from rths_design.stability.loops import realization2
from rths_design.workflows.twin_truth import twin_structure

import control as ct

#: The twin's structure (the truth) and its weighed floor-1 masses, as a loop file names them.
ST, BUDGET = twin_structure()
STRUCTURE = {"masses": list(ST.masses), "stiffness": list(ST.stiffness), "damping": list(ST.damping)}
MASSES = {"rig_floor_mass": BUDGET["plate"] + BUDGET["cart"], "cart_mass": BUDGET["cart"]}


def _write(tmp_path, doc, name="loop.json"):
    path = tmp_path / name
    path.write_text(json.dumps(doc))
    return path


def test_open_loop_json_summary(tmp_path, capsys):
    path = _write(tmp_path, {"realization": "open_loop",
                             "open_loop": {"num": [0.3], "den": [1, 0.05, 1]},
                             "delays": {"computation": 0.1}})
    assert main(["stability", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["margin"]["tau"] == pytest.approx(0.1676821, abs=5e-8)
    assert out["headroom"] == pytest.approx(out["margin"]["tau"] - 0.1, rel=1e-12)
    assert len(out["margin"]["stable_intervals"]) == 3
    assert out["psi"]["sensitivity"] == "low"


def test_realization2_text_plot_and_worst_case(tmp_path, capsys):
    doc = {"schema": "rths.loop/1", "realization": 2, "structure": STRUCTURE, **MASSES,
           "actuator": {"num": [1.0], "den": [0.0016, 1.0]},
           "delays": {"sensor": 0.001},
           "uncertainty": {"ranges": {"k1": [440, 480], "sensor": [0.0, 0.001]}, "grid": 2}}
    path = _write(tmp_path, doc)
    fig = tmp_path / "sa.png"
    assert main(["stability", str(path), "--plot", str(fig)]) == 0
    text = capsys.readouterr().out
    assert "critical delay" in text and "PSI" in text and "worst-case headroom" in text
    assert fig.stat().st_size > 1000
    ref = realization2(ST, cart=ct.tf([1.0], [0.0016, 1.0]), delays={"sensor": 0.001}, **MASSES)
    spec = load_loop(path)
    assert spec.loop.margin().tau == pytest.approx(ref.margin().tau, rel=1e-12)


def test_fit_part_adds_its_delay(tmp_path):
    fit = _write(tmp_path, {"schema": "rths.fit/1", "num": [1.0], "den": [0.002, 1.0],
                            "delay": 0.0005, "input": "cart1_cmd", "output": "cart1_pos"},
                 "fit.json")
    path = _write(tmp_path, {"realization": 2, "structure": STRUCTURE, **MASSES, "actuator": {"fit": fit.name},
                             "delays": {"actuator": 0.001}})
    spec = load_loop(path)
    assert spec.delays["actuator"] == pytest.approx(0.0015)
    assert spec.loop.tau == pytest.approx(0.0015)


@pytest.mark.parametrize("doc, match", [
    ({"realization": 3}, "realization must be"),
    ({"realization": 2, "delays": {"sensr": 0.001}}, "unknown delay name 'sensr'"),
    ({"realization": 2, "delays": {"sensor": "fast"}}, "delays.sensor: expected a finite number >= 0, found 'fast'"),
    ({"realization": 2, "delays": {"sensor": True}}, "delays.sensor: expected a finite number >= 0, found true"),
    ({"realization": 2, "delays": {"actuator": -0.001}}, "delays.actuator: expected a finite number >= 0"),
    ({"realization": 2, "tau_max": 0}, "tau_max: expected a finite number > 0, found 0"),
    ({"realization": 2, "cart_mass": True}, "cart_mass: expected a finite number > 0, found true"),
    ({"realization": "open_loop", "open_loop": {"num": [True], "den": [1, 1]}}, "open_loop.num: expected a finite "
                                                                                  "number, found true"),
    ({"realization": "open_loop", "open_loop": {"num": "1", "den": [1, 1]}}, "open_loop.num/den: expected lists"),
    ({"realization": "open_loop", "open_loop": {"num": [1], "den": [1, 1], "dt": True}}, "open_loop.dt: expected"),
    ({"realization": "open_loop", "open_loop": {"num": [1, 0, 0], "den": [1, 1]}}, "improper"),
    ({"realization": "open_loop", "open_loop": {"num": [-1, 0], "den": [1, 1]}},
     "algebraic loop"),
    ({"realization": 2, "colour": "red"}, "unknown key"),
    ({"realization": 2, "structure": {"masses": [1.0]}}, "structure needs"),
    ({"realization": 2, "structure": "twin"}, "structure 'twin' is not a design input"),
    ({"realization": 2}, "structure: Realization 2 needs the reference building"),
    ({"realization": 1}, "structure: Realization 1 needs the reference building"),
    ({"realization": 2, "structure": STRUCTURE, "cart_mass": 0.65}, "rig_floor_mass: Realization 2 needs"),
    ({"realization": 2, "structure": STRUCTURE, "rig_floor_mass": 2.5}, "cart_mass: Realization 2 needs"),
])
def test_bad_files_one_line_exit_2(tmp_path, capsys, doc, match):
    path = _write(tmp_path, doc)
    assert main(["stability", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and match in err and err.startswith("rths stability: error:")


def test_missing_file(tmp_path, capsys):
    assert main(["stability", str(tmp_path / "nope.json")]) == 2
    assert "cannot read" in capsys.readouterr().err
