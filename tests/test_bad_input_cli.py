"""Bad input at the command line (issue 14, the CLI half): every refusal is one line, exit 2, nothing written.

Each case runs ``rths ...`` in process on a folder of valid inputs and asserts:

* exit code 2 and exactly one line on stderr, ``rths COMMAND...: error: ...``, no traceback;
* the line names the option or the file and what was wrong (fragments per case);
* the folder is unchanged: the same names (no output, no temporary file left behind), and every input
  file with the same bytes and modification time.

Cases cover all twelve commands (``demo`` aside): argparse's own errors, numbers that are not finite or out
of range (NaN turning a bound off, a negative delay, an absurd duration refused before allocating), an
output that is one of the inputs (same path, hard link), a folder or a missing file given as an input,
files whose contents are wrong for the role they are given (a list as a cart model, coherence 7, negative
frequencies, ``true`` as a delay, a compensator in mm, a table compensator for a sensor role, a fit whose
error is infinite or whose compensator would be degenerate), and figures that cannot be written (which
must leave no main output behind).  The format fuzzing of records and bundles is in another file.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from rths_design.cli import main
from rths_design.io import Record, save_record
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.frf import FRF
from rths_runtime.atomic import atomic_paths
from rths_runtime.bundle import filter_bundle, write_bundle
from rths_runtime.validate import (
    MAX_SAMPLES, ValidationError, check_outputs, finite, input_file, integer, message, option, sample_count,
)

COMMANDS = ("building", "bundle", "cart", "compensate", "evaluate", "excite", "fit", "frf", "modal", "motion",
            "run", "stability")
UNIT_SOS = [[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]]


# ----------------------------------------------------------------- inputs ---


def _fit_doc(num, den, inp="table_cmd", out="table_pos", delay=0.002):
    return {"schema": "rths.fit/1", "num": num, "den": den, "delay": delay, "band": [0.5, 10.0], "input": inp,
            "output": out, "report": {"source": "blwn.npz"}}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """A folder of valid inputs for every command, and the variants that must be refused."""
    d = tmp_path_factory.mktemp("bad_input")
    fs, n = 200.0, 200 * 60
    rng = np.random.default_rng(0)
    truth = ShearBuilding.from_modal_damping([2.0, 1.6], [292.35, 380.96], [0.012, 0.015])
    b, a = signal.butter(4, 10.0, fs=fs)
    xg = signal.lfilter(b, a, rng.standard_normal(n))
    ss = truth.state_space()
    disc = signal.cont2discrete((ss.A, ss.B, ss.C, ss.D), 1 / fs, method="bilinear")
    chans = {"table_acc": xg}
    for i in range(2):
        num, den = signal.ss2tf(disc[0], disc[1], disc[2][i:i + 1], disc[3][i:i + 1])
        chans[f"floor{i + 1}_acc"] = signal.lfilter(num[0], den, xg) + 1e-3 * rng.standard_normal(n)
    save_record(Record(fs, chans, {k: "m/s^2" for k in chans}), d / "rec.npz")
    truth.to_json(d / "building.json")
    assert main(["frf", str(d / "rec.npz"), "--input", "table_acc", "--output", "floor1_acc", "floor2_acc",
                 "-o", str(d / "frf.json")]) == 0
    frf = json.loads((d / "frf.json").read_text())
    (d / "coh7.json").write_text(json.dumps(dict(frf, coherence=[[7.0] + c[1:] for c in frf["coherence"]])))
    (d / "negf.json").write_text(json.dumps(dict(frf, freq=[-1.0] + frf["freq"][1:])))
    f = np.linspace(0.5, 10.0, 60)
    h = 1 / (1 + 1j * f / 5)
    h[10] = 0.0  # a zero of the data: the fit's dB error is infinite there
    FRF(f, h, np.ones((1, 60)), np.full((1, 60), 1e-4), "table_cmd", ["table_pos"], fs=1000.0).to_json(
        d / "zero_frf.json")
    w = 2 * np.pi * 30
    (d / "fit.json").write_text(json.dumps(_fit_doc([1.0], [1 / w ** 2, 1.4 / w, 1.0])))
    (d / "fit_inf.json").write_text(json.dumps(_fit_doc([1.0], [1 / w ** 2, 1.4 / w, 1.0])).replace(
        '"delay": 0.002', '"delay": Infinity'))
    (d / "fit_tiny.json").write_text(json.dumps(_fit_doc([1e-300], [1.0, 1.0])))
    (d / "fit_huge.json").write_text(json.dumps(_fit_doc([1e300], [1.0, 1e300])))
    (d / "fit_zero.json").write_text(json.dumps(_fit_doc([0.0], [1.0, 1.0])))
    (d / "fit_bad_delay.json").write_text(json.dumps(_fit_doc([1.0], [0.01, 1.0], delay=True)))
    (d / "loop.json").write_text(json.dumps({"realization": "open_loop",
                                             "open_loop": {"num": [2.0], "den": [0.01, 1.0]},
                                             "delays": {"sensor": 0.001}}))
    (d / "loop_true.json").write_text(json.dumps({"realization": "open_loop",
                                                  "open_loop": {"num": [2.0], "den": [0.01, 1.0]},
                                                  "delays": {"sensor": True}}))
    (d / "loop_r_true.json").write_text(json.dumps({"realization": True, "structure": "building.json"}))
    (d / "cart_list.json").write_text(json.dumps(["rths.cart_drive/1", 1.0]))
    (d / "cart_str.json").write_text(json.dumps("rths.cart_drive/1"))
    for name, unit, signal_name in (("comp.json", "m", "table_cmd"), ("comp_mm.json", "mm", "table_cmd")):
        write_bundle(d / name, filter_bundle(1000.0, {signal_name: {
            "sos": UNIT_SOS, "input": {"name": signal_name, "unit": unit},
            "output": {"name": signal_name, "unit": unit}}}))
    assert main(["excite", "blwn", "--duration", "10", "-o", str(d / "exc.npz")]) == 0
    assert main(["excite", "cart-drive", "--duration", "12", "-o", str(d / "drive.npz")]) == 0
    t = np.arange(5000) / 1000.0
    save_record(Record(1000.0, {"ao1": np.sin(2 * np.pi * t), "cart1_pos": 0.01 * np.sin(2 * np.pi * t)},
                       {"ao1": "V", "cart1_pos": "m"}), d / "cartrun.npz")
    tt = np.arange(2000) * 0.01
    np.savetxt(d / "motion.txt", np.column_stack([tt, 0.5 * np.sin(2 * np.pi * tt) * np.exp(-0.2 * tt)]))
    os.link(d / "rec.npz", d / "rec_link.npz")
    os.link(d / "exc.npz", d / "exc_link.npz")
    (d / "folder").mkdir()
    return d


def _snapshot(folder):
    """Every path under ``folder`` with its bytes' digest and modification time."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(folder))] = (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime_ns)
        else:
            out[str(p.relative_to(folder))] = "folder"
    return out


def _argv(data, argv):
    """``@name`` (and ``ROLE=@name``) becomes a path in the data folder."""
    return [str(data / a[1:]) if a.startswith("@") else a.replace("=@", f"={data}/") for a in argv]


def _refused(capsys, data, argv, *fragments):
    """``rths argv`` exits 2 with one line naming every fragment, and leaves the data folder as it was."""
    before = _snapshot(data)
    argv = _argv(data, argv)
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's errors exit from parse_args, as argparse does
        code = exc.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert lines[0].startswith(f"rths {argv[0]}") and ": error: " in lines[0], lines[0]
    for fragment in fragments:
        assert str(fragment).replace("@", str(data) + "/") in lines[0], (fragment, lines[0])
    assert _snapshot(data) == before, "a file was written, changed or left behind"
    return lines[0]


# ------------------------------------------------ argparse: one line, exit 2 ---

MISSING = {
    "building": ["building"], "bundle": ["bundle"], "cart": ["cart"], "compensate": ["compensate"],
    "evaluate": ["evaluate"], "excite": ["excite"], "fit": ["fit"], "frf": ["frf"], "modal": ["modal"],
    "motion": ["motion"], "run": ["run"], "stability": ["stability"],
}


@pytest.mark.parametrize("command", COMMANDS)
def test_missing_arguments_are_one_line(command, data, capsys):
    _refused(capsys, data, MISSING[command], "required")


#: A valid command line of each command (refused only for what a case adds).
VALID = {
    "building": ["building", "@frf.json", "--stories", "2", "--mass", "2", "1.6"],
    "bundle": ["bundle", "--realization", "1", "--building", "@building.json", "--split", "1", "-o", "@x.json"],
    "cart": ["cart", "@cartrun.npz", "--mass", "0.65", "-o", "@x.json"],
    "compensate": ["compensate", "@fit.json", "--fs", "1000", "--band", "0", "10", "-o", "@x.json"],
    "evaluate": ["evaluate", "@rec.npz", "--reference", "@rec.npz"],
    "excite": ["excite", "blwn", "--duration", "10", "-o", "@x.npz"],
    "fit": ["fit", "@frf.json", "--zeros", "0", "--poles", "4", "-o", "@x.json"],
    "frf": ["frf", "@rec.npz", "--input", "table_acc", "--output", "floor1_acc", "-o", "@x.json"],
    "modal": ["modal", "@frf.json", "--modes", "2"],
    "motion": ["motion", "kanai-tajimi"],
    "run": ["run", "--rig", "twin:table", "--excitation", "@exc.npz", "-o", "@x.rec"],
    "stability": ["stability", "@loop.json"],
}


@pytest.mark.parametrize("command", COMMANDS)
def test_unknown_option_is_one_line(command, data, capsys):
    _refused(capsys, data, VALID[command] + ["--no-such-option"], "unrecognized arguments: --no-such-option")


@pytest.mark.parametrize("argv, fragments", [
    (["frf", "@rec.npz", "--input", "table_acc", "--output", "floor1_acc", "--estimator", "H9", "-o", "@x.json"],
     ["--estimator", "invalid choice"]),
    (["fit", "@frf.json", "--zeros", "one", "--poles", "2", "-o", "@x.json"], ["--zeros", "expected an integer"]),
    (["excite", "cart-drive", "--cart", "3", "-o", "@x.npz"], ["--cart", "invalid choice"]),
])
def test_argparse_values_are_one_line(argv, fragments, data, capsys):
    _refused(capsys, data, argv, *fragments)


# ------------------------------------------- numbers: finite and in range ---

FRF_ARGS = ["frf", "@rec.npz", "--input", "table_acc", "--output", "floor1_acc", "-o", "@x.json"]
FIT_ARGS = ["fit", "@frf.json", "--zeros", "0", "--poles", "4", "--outputs", "floor1_acc", "-o", "@x.json"]
COMP_ARGS = ["compensate", "@fit.json", "--fs", "1000", "--band", "0", "10", "-o", "@x.json"]
BUNDLE_ARGS = ["bundle", "--realization", "1", "--building", "@building.json", "--split", "1", "-o", "@x.json"]
RUN_ARGS = ["run", "--rig", "twin:table", "--excitation", "@exc.npz", "-o", "@x.rec"]
CART_ARGS = ["cart", "@cartrun.npz", "--mass", "0.65", "-o", "@x.json"]


@pytest.mark.parametrize("argv, fragments", [
    (FRF_ARGS + ["--delay", "nan"], ["--delay", "expected a finite number >= 0", "found nan"]),
    (FRF_ARGS + ["--delay", "-0.01"], ["--delay", ">= 0"]),
    (FRF_ARGS + ["--delay", "100"], ["--delay", "shorter than the record"]),
    (FRF_ARGS + ["--overlap", "1"], ["--overlap", "< 1"]),
    (FRF_ARGS + ["--band", "5", "1"], ["--band", "LO < HI", "5 1"]),
    (FRF_ARGS + ["--band", "nan", "5"], ["--band", "finite"]),
    (FRF_ARGS + ["--nperseg", "1.5"], ["--nperseg", "integer"]),
    (FIT_ARGS + ["--max-delay", "nan"], ["--max-delay", "> 0"]),
    (FIT_ARGS + ["--delay", "-1"], ["--delay", ">= 0"]),
    (FIT_ARGS + ["--delay", "soon"], ["--delay", "auto, none or a number of seconds"]),
    (FIT_ARGS + ["--zeros", "-1"], ["--zeros", ">= 0"]),
    (COMP_ARGS + ["--max-hf-gain", "nan"], ["--max-hf-gain", "expected a finite number, found nan"]),
    (COMP_ARGS + ["--max-hf-gain", "inf"], ["--max-hf-gain", "found inf"]),
    (COMP_ARGS + ["--target-delay", "-50"], ["--target-delay", ">= 0", "-50"]),
    (COMP_ARGS + ["--hf-start", "0"], ["--hf-start", "> 0"]),
    (["compensate", "@fit.json", "--fs", "inf", "--band", "0", "10", "-o", "@x.json"], ["--fs", "found inf"]),
    (["excite", "blwn", "--duration", "1e9", "-o", "@x.npz"], ["--duration", f"at most {MAX_SAMPLES} samples"]),
    (["excite", "blwn", "--duration", "30", "--fs", "1e9", "-o", "@x.npz"], ["--duration", "samples"]),
    (["excite", "blwn", "--duration", "nan", "-o", "@x.npz"], ["--duration", "> 0"]),
    (["excite", "blwn", "--duration", "30", "--rms", "-1", "-o", "@x.npz"], ["--rms", "> 0"]),
    (["excite", "cart-drive", "--duration", "1e9", "-o", "@x.npz"], ["--duration", "samples"]),
    (["motion", "kanai-tajimi", "--duration", "1e9", "-o", "@x.npz"], ["--duration", "samples"]),
    (["motion", "kanai-tajimi", "--fs", "1e9", "-o", "@x.npz"], ["--fs", "samples"]),
    (["motion", "kanai-tajimi", "--scale", "nan"], ["--scale", "finite"]),
    (["motion", "kanai-tajimi", "--time-scale", "0"], ["--time-scale", "> 0"]),
    (RUN_ARGS + ["--scale", "nan"], ["--scale", "finite"]),
    (RUN_ARGS + ["--seed", "1.5"], ["--seed"]),
    (BUNDLE_ARGS + ["--fs", "nan"], ["--fs", "> 0"]),
    (BUNDLE_ARGS + ["--split", "0"], ["--split", ">= 1"]),
    (BUNDLE_ARGS + ["--delay", "sensor=nan"], ["--delay sensor", "found nan"]),
    (BUNDLE_ARGS + ["--delay", "sensor=-0.001"], ["--delay sensor", ">= 0"]),
    (CART_ARGS + ["--sensor-delay", "nan"], ["--sensor-delay", "found nan"]),
    (CART_ARGS + ["--mass", "0"], ["--mass", "> 0"]),
    (CART_ARGS + ["--latency", "-1"], ["--latency", ">= 0"]),
    (["building", "@frf.json", "--stories", "2", "--mass", "nan", "1.6", "-o", "@x.json"], ["--mass", "nan"]),
    (["building", "@frf.json", "--stories", "0", "-o", "@x.json"], ["--stories", ">= 1"]),
    (["modal", "@frf.json", "--modes", "0"], ["--modes", ">= 1"]),
    (["evaluate", "@rec.npz", "--reference", "@rec.npz", "--lowpass", "nan"], ["--lowpass", "> 0"]),
    (["stability", "@loop.json", "--scale", "nan"], ["--scale", "> 0"]),
])
def test_numbers_must_be_finite_and_in_range(argv, fragments, data, capsys):
    _refused(capsys, data, argv, *fragments)


# ------------------------------------------ an output must not be an input ---

SAME = {
    "frf": ["frf", "@rec.npz", "--input", "table_acc", "--output", "floor1_acc", "-o", "@rec.npz"],
    "fit": ["fit", "@frf.json", "--zeros", "0", "--poles", "4", "-o", "@frf.json"],
    "compensate": ["compensate", "@fit.json", "--fs", "1000", "--band", "0", "10", "-o", "@fit.json"],
    "building": ["building", "@frf.json", "--stories", "2", "--mass", "2", "1.6", "-o", "@frf.json"],
    "bundle": ["bundle", "--realization", "1", "--building", "@building.json", "--split", "1", "-o",
               "@building.json"],
    "bundle-compensator": BUNDLE_ARGS[:-2] + ["--compensator", "table=@comp.json", "-o", "@comp.json"],
    "cart": ["cart", "@cartrun.npz", "--mass", "0.65", "-o", "@cartrun.npz"],
    "motion": ["motion", "@motion.txt", "-o", "@motion.txt"],
    "run": ["run", "--rig", "twin:table", "--excitation", "@exc.npz", "-o", "@exc.npz"],
    "run-compensator": RUN_ARGS[:-2] + ["--compensator", "@comp.json", "-o", "@comp.json"],
    "frf-hard-link": ["frf", "@rec.npz", "--input", "table_acc", "--output", "floor1_acc", "-o",
                      "@rec_link.npz"],
    "run-hard-link": ["run", "--rig", "twin:table", "--excitation", "@exc.npz", "-o", "@exc_link.npz"],
    "frf-dotted-path": ["frf", "@rec.npz", "--input", "table_acc", "--output", "floor1_acc", "-o",
                        "@folder/../rec.npz"],
    "frf-plot": FRF_ARGS + ["--plot", "@rec.npz"],
    "fit-plot": FIT_ARGS + ["--plot", "@frf.json"],
    "compensate-plot": COMP_ARGS + ["--plot", "@fit.json"],
    "stability-plot": ["stability", "@loop.json", "--plot", "@loop.json"],
    "frf-plot-is-output": FRF_ARGS + ["--plot", "@x.json"],
}


@pytest.mark.parametrize("case", list(SAME))
def test_output_that_is_an_input_is_refused(case, data, capsys):
    line = _refused(capsys, data, SAME[case], "expected")
    assert "the input" in line or "the same file as" in line or "a figure file" in line, line


def test_python_m_rths_runtime_refuses_output_equal_to_its_command(data, capsys):
    from rths_runtime.cli import main as runtime_main

    before = _snapshot(data)
    code = runtime_main(["run", "--rig", "twin:table", "--command", str(data / "exc.npz"), "-o",
                         str(data / "exc_link.npz")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("rths_runtime run: error: -o ")
    assert "the input --command" in err[0] and _snapshot(data) == before


def test_runtime_argparse_errors_are_one_line(capsys):
    from rths_runtime.cli import main as runtime_main

    with pytest.raises(SystemExit) as info:
        runtime_main(["run", "--rig"])
    err = capsys.readouterr().err.strip().splitlines()
    assert info.value.code == 2 and len(err) == 1 and err[0].startswith("rths_runtime run: error: ")


# ------------------------------------------------ inputs: files that exist ---

INPUTS = {
    "frf": ["frf", "PATH", "--input", "table_acc", "--output", "floor1_acc", "-o", "@x.json"],
    "fit": ["fit", "PATH", "--zeros", "0", "--poles", "2", "-o", "@x.json"],
    "compensate": ["compensate", "PATH", "--fs", "1000", "--band", "0", "10", "-o", "@x.json"],
    "building": ["building", "PATH", "--stories", "2", "--mass", "2", "1.6", "-o", "@x.json"],
    "modal": ["modal", "PATH", "--modes", "2"],
    "evaluate": ["evaluate", "@rec.npz", "--reference", "PATH"],
    "stability": ["stability", "PATH"],
    "motion": ["motion", "PATH"],
    "run": ["run", "--rig", "twin:table", "--excitation", "PATH", "-o", "@x.rec"],
    "bundle": ["bundle", "--realization", "1", "--building", "PATH", "--split", "1", "-o", "@x.json"],
    "cart": ["cart", "PATH", "--mass", "0.65", "-o", "@x.json"],
    "run-cart": ["run", "--rig", "twin:bottom", "--excitation", "@drive.npz", "--cart", "PATH", "-o", "@x.rec"],
}


@pytest.mark.parametrize("case", list(INPUTS))
def test_a_folder_is_not_reported_as_missing(case, data, capsys):
    argv = [str(data / "folder") if a == "PATH" else a for a in INPUTS[case]]
    _refused(capsys, data, argv, "folder", "expected a file, found a folder")


@pytest.mark.parametrize("case", list(INPUTS))
def test_a_missing_input_is_named(case, data, capsys):
    argv = [str(data / "nothing.json") if a == "PATH" else a for a in INPUTS[case]]
    line = _refused(capsys, data, argv, "nothing.json")
    assert "no such file" in line.lower(), line  # the reader's words: "no such file", "cannot read (No such ...)"


@pytest.mark.parametrize("argv", [
    ["excite", "blwn", "--duration", "10", "-o", "@folder"],
    ["frf", "@rec.npz", "--input", "table_acc", "--output", "floor1_acc", "-o", "@folder"],
    ["frf", "@rec.npz", "--input", "table_acc", "--output", "floor1_acc", "-o", "@no_folder/x.json"],
])
def test_an_output_must_be_a_file_in_a_folder(argv, data, capsys):
    _refused(capsys, data, argv, "-o")


# ------------------------------------------ contents wrong for their role ---

@pytest.mark.parametrize("argv, fragments", [
    (BUNDLE_ARGS[:2] + ["2"] + BUNDLE_ARGS[3:-2] + ["--floor-mass", "1.85", "--cart", "@cart_list.json", "-o",
                                                   "@x.json"], ["cart_list.json", "cart drive model"]),
    (BUNDLE_ARGS[:2] + ["2"] + BUNDLE_ARGS[3:-2] + ["--floor-mass", "1.85", "--cart", "@cart_str.json", "-o",
                                                   "@x.json"], ["cart_str.json", "cart drive model"]),
    (["run", "--rig", "twin:bottom", "--excitation", "@drive.npz", "--cart", "@cart_list.json", "-o", "@x.rec"],
     ["cart_list.json"]),
    (["run", "--rig", "twin:bottom", "--excitation", "@drive.npz", "--cart", "@cart_str.json", "-o", "@x.rec"],
     ["cart_str.json"]),
    (["fit", "@coh7.json", "--zeros", "0", "--poles", "2", "-o", "@x.json"],
     ["coh7.json: coherence: expected values in [0, 1], found 7"]),
    (["modal", "@coh7.json", "--modes", "2"], ["coh7.json", "coherence"]),
    (["building", "@coh7.json", "--stories", "2", "--mass", "2", "1.6", "-o", "@x.json"], ["coh7.json"]),
    (["fit", "@negf.json", "--zeros", "0", "--poles", "2", "-o", "@x.json"],
     ["negf.json: freq: expected finite frequencies > 0 Hz", "found -1"]),
    (["modal", "@negf.json", "--modes", "2"], ["negf.json", "freq"]),
    (["fit", "@zero_frf.json", "--zeros", "0", "--poles", "1", "-o", "@x.json"],
     ["zero_frf.json", "rms_db", "expected a finite fit error", "found inf"]),
    (["compensate", "@fit_inf.json", "--fs", "1000", "--band", "0", "10", "-o", "@x.json"],
     ["fit_inf.json", "strict JSON", "Infinity"]),
    (["compensate", "@fit_tiny.json", "--fs", "1000", "--band", "0", "10", "-o", "@x.json"],
     ["fit_tiny.json", "design: expected a compensator"]),
    (["compensate", "@fit_huge.json", "--fs", "1000", "--band", "0", "10", "-o", "@x.json"], ["fit_huge.json"]),
    (["compensate", "@fit_zero.json", "--fs", "1000", "--band", "0", "10", "-o", "@x.json"],
     ["fit_zero.json", "proper transfer function"]),
    (["compensate", "@fit_bad_delay.json", "--fs", "1000", "--band", "0", "10", "-o", "@x.json"],
     ["fit_bad_delay.json", "delay", "found True"]),
    (COMP_ARGS + ["--unit", "mm"], ["--unit", "an SI unit", "'mm'"]),
    (COMP_ARGS + ["--unit", "m/s^2"], ["--unit", "m, the unit of table_cmd"]),
    (BUNDLE_ARGS[:-2] + ["--compensator", "table=@comp_mm.json", "-o", "@x.json"],
     ["comp_mm.json", "expected table_cmd or table_pos in m", "'mm'"]),
    (BUNDLE_ARGS[:-2] + ["--compensator", "floor2_acc=@comp.json", "-o", "@x.json"],
     ["comp.json", "expected floor2_acc in m/s^2 (role 'floor2_acc')", "'table_cmd'"]),
    (["stability", "@loop_true.json"], ["loop_true.json: delays.sensor", "found true"]),
    (["stability", "@loop_r_true.json"], ["loop_r_true.json", "realization", "True"]),
    (CART_ARGS + ["--sensor-delay", "2"], ["--sensor-delay", "at most 0.5 s", "5 s record"]),
    (CART_ARGS + ["--latency", "0.6"], ["--latency", "at most 0.5 s"]),
])
def test_contents_wrong_for_their_role_are_refused(argv, fragments, data, capsys):
    _refused(capsys, data, argv, *fragments)


# ------------------------------------- figures: before or with the output ---

@pytest.mark.parametrize("argv", [
    FRF_ARGS + ["--plot", "@x.wav"],
    FIT_ARGS + ["--plot", "@x.wav"],
    COMP_ARGS + ["--plot", "@x.wav"],
    ["stability", "@loop.json", "--plot", "@x.wav"],
    FRF_ARGS + ["--plot", "@no_folder/x.png"],
    FIT_ARGS + ["--plot", "@no_folder/x.png"],
    COMP_ARGS + ["--plot", "@no_folder/x.png"],
])
def test_a_figure_that_cannot_be_written_leaves_no_output(argv, data, capsys):
    _refused(capsys, data, argv, "--plot")


@pytest.mark.parametrize("command", ["frf", "fit"])
def test_a_figure_failing_while_drawn_leaves_no_output(command, data, capsys, monkeypatch):
    # the figure is drawn after the document is ready: its failure must not leave the document written
    def broken(self, path=None, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(FRF, "plot", broken)
    argv = (FRF_ARGS if command == "frf" else FIT_ARGS) + ["--plot", "@x.png"]
    _refused(capsys, data, argv, "No space left on device")


def test_a_valid_command_still_writes_both(data, tmp_path, capsys):
    out, png = tmp_path / "f.json", tmp_path / "f.png"
    assert main(["frf", str(data / "rec.npz"), "--input", "table_acc", "--output", "floor1_acc", "-o", str(out),
                 "--plot", str(png)]) == 0
    assert FRF.from_json(out).outputs == ["floor1_acc"] and png.stat().st_size > 1000
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.json", "f.png"]  # no temporary file left
    assert capsys.readouterr().err == ""


# ------------------------------------------------- the validation layer ---

@pytest.mark.parametrize("value, kwargs, found", [
    (float("nan"), {}, "found nan"),
    (True, {}, "found true"),
    ("1.0", {}, "found '1.0'"),
    ([1.0], {}, "found a list of 1"),
    (-1.0, {"lo": 0.0}, "expected a finite number >= 0, found -1.0"),
    (0.0, {"lo": 0.0, "lo_open": True}, "> 0"),
    (2.0, {"hi": 1.0, "hi_open": True}, "< 1"),
])
def test_finite_refuses_with_the_one_template(value, kwargs, found):
    with pytest.raises(ValidationError) as info:
        finite(value, "delay", source="loop.json", **kwargs)
    text = str(info.value)
    assert text.startswith("loop.json: delay: expected ") and found in text


def test_message_template_and_accepted_values():
    assert message("a finite number", "nan", name="gain", source="--x") == "--x: gain: expected a finite number, found nan"
    assert finite(np.float64(2.5), "x") == 2.5 and isinstance(finite(3, "x"), float)
    assert integer(4.0, "n") == 4 and option(integer, lo=0)("7") == 7
    with pytest.raises(ValidationError, match="expected an integer"):
        integer(True, "n")
    assert sample_count(10.0, 1000.0) == 10_000
    with pytest.raises(ValidationError, match="at most"):
        sample_count(MAX_SAMPLES + 1.0, 1.0)


def test_files_checks(tmp_path):
    a = tmp_path / "a.txt"
    a.write_text("x")
    os.link(a, tmp_path / "b.txt")
    assert input_file(a) == str(a)
    with pytest.raises(ValidationError, match="found a folder"):
        input_file(tmp_path)
    with pytest.raises(ValidationError, match="the input --in"):
        check_outputs([("-o", tmp_path / "b.txt")], [("--in", a)])
    check_outputs([("-o", tmp_path / "c.txt")], [("--in", a)])  # a new file beside the input is fine


def test_atomic_paths_are_all_or_none(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.png"
    a.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_paths(a, b) as (ta, tb):
            Path(ta).write_text("new")
            raise RuntimeError("the figure failed")
    assert a.read_text() == "old" and not b.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]
    with atomic_paths(a, None, b) as (ta, tn, tb):
        assert tn is None and Path(ta).suffix == ".json" and Path(tb).suffix == ".png"
        Path(ta).write_text("new")
        Path(tb).write_text("png")
    assert a.read_text() == "new" and b.read_text() == "png"
    assert oct(a.stat().st_mode & 0o777) == oct(0o644)
