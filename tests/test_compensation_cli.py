"""``rths compensate`` end to end, the bundle it writes, and its one-line errors."""

import json

import numpy as np
import pytest
from scipy import signal

from rths_design.cli import main
from rths_design.compensation import as_plant
from rths_design.sysid.plant import DelayedPlant
from rths_runtime.bundle import load_bundle
from rths_runtime.errors import BundleError

from _compensation_plants import actuator, nonminimum_phase, second_order


def _write_fit(path, G, tau, inp="table_cmd", out="table_pos"):
    doc = {"schema": "rths.fit/1", "num": np.asarray(G.num[0][0], float).tolist(),
           "den": np.asarray(G.den[0][0], float).tolist(), "delay": tau, "band": [0.5, 10.0],
           "input": inp, "output": out, "report": {"source": "blwn_table.npz"}}
    path.write_text(json.dumps(doc))
    return path


@pytest.fixture
def fit_file(tmp_path):
    return _write_fit(tmp_path / "fit.json", *actuator())


@pytest.mark.parametrize("method", ["inverse", "convex"])
def test_compensate_writes_a_bundle_the_runtime_loads(tmp_path, fit_file, method, capsys):
    out = tmp_path / "comp.json"
    code = main(["compensate", str(fit_file), "--fs", "1000", "--band", "0", "10", "--method", method,
                 "--max-hf-gain", "20", "-o", str(out), "--json", "--plot", str(tmp_path / "c.png")])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["hf_gain_db"] <= 20.0 + 1e-6
    assert (tmp_path / "c.png").stat().st_size > 1000
    b = load_bundle(out, fs=1000.0, kind="filter")
    spec = b.filters["table_cmd"]
    assert spec.input == {"name": "table_cmd", "unit": "m"} and spec.output == spec.input
    assert spec.provenance["source_record"] == "blwn_table.npz"
    assert spec.provenance["design"]["band_hz"] == [0.0, 10.0]
    # runtime filter == scipy on the stored sections
    x = np.random.default_rng(0).normal(size=500)
    np.testing.assert_allclose(b.make_filter("table_cmd").run(x.tolist()), signal.sosfilt(np.array(spec.sos), x),
                               rtol=0, atol=1e-12 * max(1.0, np.abs(signal.sosfilt(np.array(spec.sos), x)).max()))
    # the residuals reported are those of the stored discrete filter on the fitted plant
    fit = DelayedPlant.load(fit_file)
    f = np.linspace(0.01, 10.0, 200)
    _, h = signal.sosfreqz(np.array(spec.sos), worN=f, fs=1000.0)
    worst = np.max(np.abs(h * as_plant(fit.tf, fit.delay).frequency_response(f) - 1))
    assert summary["residuals_discrete"]["worst_error"] == pytest.approx(worst, rel=1e-6)
    if method == "convex":
        assert summary["residuals"]["worst_error"] <= summary["reference_inverse"]["worst_error"] * (1 + 1e-6)


def test_sensor_compensator_uses_the_output_channel(tmp_path, capsys):
    fit = _write_fit(tmp_path / "s.json", second_order(50.0, 0.7), 0.001, inp="floor1_true", out="floor1_acc")
    out = tmp_path / "s_comp.json"
    assert main(["compensate", str(fit), "--fs", "1000", "--band", "0", "10", "--max-hf-gain", "12",
                 "--apply-to", "sensor", "-o", str(out)]) == 0
    assert "floor1_acc (m/s^2)" in capsys.readouterr().out
    assert load_bundle(out).filters["floor1_acc"].input["unit"] == "m/s^2"


def _one_line_error(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("rths compensate: error: ")
    return err


def test_band_past_nyquist_is_one_line(tmp_path, fit_file, capsys):
    err = _one_line_error(capsys, ["compensate", str(fit_file), "--fs", "100", "--band", "0", "60",
                                   "-o", str(tmp_path / "x.json")])
    assert "past the Nyquist frequency 50 Hz" in err


def test_unstable_fit_is_one_line(tmp_path, capsys):
    import control as ct

    fit = _write_fit(tmp_path / "bad.json", ct.tf([1.0], [1.0, -3.0]), 0.0)
    err = _one_line_error(capsys, ["compensate", str(fit), "--fs", "1000", "--band", "0", "10",
                                   "-o", str(tmp_path / "x.json")])
    assert "unstable or marginal pole(s) 3" in err


def test_unmeetable_gain_bound_is_one_line(tmp_path, fit_file, capsys):
    err = _one_line_error(capsys, ["compensate", str(fit_file), "--fs", "1000", "--band", "0", "10",
                                   "--max-hf-gain", "-10", "-o", str(tmp_path / "x.json")])
    assert "cannot be met" in err and "short by" in err


def test_zoh_needs_explicit_permission(tmp_path, fit_file, capsys):
    err = _one_line_error(capsys, ["compensate", str(fit_file), "--fs", "1000", "--band", "0", "10",
                                   "--max-hf-gain", "20", "--discretization", "zoh", "-o", str(tmp_path / "x.json")])
    assert "zoh" in err and "allow_zoh" in err


def test_corrupt_fit_file_is_one_line(tmp_path, capsys):
    bad = tmp_path / "broken.json"
    bad.write_text("{not json")
    err = _one_line_error(capsys, ["compensate", str(bad), "--fs", "1000", "--band", "0", "10",
                                   "-o", str(tmp_path / "x.json")])
    assert "broken.json: not valid JSON" in err


def test_tampered_bundle_from_cli_is_refused(tmp_path, fit_file, capsys):
    out = tmp_path / "comp.json"
    assert main(["compensate", str(fit_file), "--fs", "1000", "--band", "0", "10", "--max-hf-gain", "20",
                 "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    doc["filters"]["table_cmd"]["sos"][0][0] += 1e-9
    out.write_text(json.dumps(doc))
    with pytest.raises(BundleError, match="comp.json: SHA-256 seal does not match"):
        load_bundle(out)


def test_rhp_zero_fit_reports_reflection(tmp_path, capsys):
    fit = _write_fit(tmp_path / "nmp.json", *nonminimum_phase())
    # the reflected all-pass's lag is not reached within 0.5 dB / 3 deg at 30 dB: accepted explicitly
    assert main(["compensate", str(fit), "--fs", "1000", "--band", "0", "10", "--max-hf-gain", "30",
                 "--accept-tolerance", "-o", str(tmp_path / "n.json"), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["rhp"] == "reflect"
    assert summary["tolerance"]["met"] is False and summary["tolerance"]["accepted"] is True
    assert load_bundle(tmp_path / "n.json").filters["table_cmd"].provenance["design"]["tolerance"]["accepted"]
