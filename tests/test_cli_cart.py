"""The cart on the command line: excite, identify its drive (``rths cart``), play it with the drive's
feed-forward and a compensator (``rths run --cart --compensator``), and verify the compensated FRF as the
issue asks: ``rths run`` applies the exported filter, the result goes through ``rths frf``.  Bad input
is a one-line error with exit 2 and nothing run."""

import json

import pytest

from rths_design.cli import main
from rths_design.compensation.verify import residuals
from rths_design.io import load_record
from rths_runtime.twin.params import TwinParams


def _ok(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    assert code == 0, out.err
    return out.out


def _fails_cleanly(capsys, argv, *fragments):
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """``rths excite cart-drive`` played on twin bottom, identified by ``rths cart``."""
    tmp = tmp_path_factory.mktemp("cart")
    assert main(["excite", "cart-drive", "--duration", "30", "-o", str(tmp / "drive.npz")]) == 0
    assert main(["run", "--rig", "twin:bottom", "--excitation", str(tmp / "drive.npz"), "-o",
                 str(tmp / "drive.rec")]) == 0
    assert main(["cart", str(tmp / "drive.rec"), "-o", str(tmp / "cart.json")]) == 0
    return tmp


def test_rths_cart_identifies_the_twins_drive(drive):
    m = json.loads((drive / "cart.json").read_text())
    p = TwinParams()
    assert m["force_per_volt"] == pytest.approx(p.cart_force_per_volt, rel=0.01)
    assert m["back_emf"] + m["viscous"] == pytest.approx(p.cart_viscous + p.cart_force_per_volt
                                                         * p.cart_emf_per_speed, rel=0.01)
    assert m["coulomb"] == pytest.approx(p.cart_coulomb, rel=0.05)


@pytest.mark.slow
def test_compensated_cart_measured_through_the_cli(drive, capsys):
    d = drive
    _ok(capsys, ["excite", "blwn", "--duration", "30", "--channel", "cart1_cmd", "--rms", "1.0", "--seed", "1",
                 "-o", str(d / "id.npz")])
    _ok(capsys, ["run", "--rig", "twin:bottom", "--excitation", str(d / "id.npz"), "--cart", str(d / "cart.json"),
                 "-o", str(d / "id.rec")])
    _ok(capsys, ["frf", str(d / "id.rec"), "--input", "cart1_cmd", "--output", "cart1_pos", "--nperseg", "4000",
                 "--band", "0.5", "10", "-o", str(d / "frf.json")])
    _ok(capsys, ["fit", str(d / "frf.json"), "--zeros", "1", "--poles", "2", "--delay", "auto", "--band", "0.5",
                 "10", "-o", str(d / "fit.json")])
    _ok(capsys, ["compensate", str(d / "fit.json"), "--fs", "1000", "--band", "0", "10", "--max-hf-gain", "12",
                 "-o", str(d / "comp.json")])
    _ok(capsys, ["excite", "blwn", "--duration", "30", "--channel", "cart1_cmd", "--rms", "1.0", "--seed", "2",
                 "-o", str(d / "ver.npz")])
    results = {}
    for name, extra in (("raw", []), ("compensated", ["--compensator", str(d / "comp.json")])):
        _ok(capsys, ["run", "--rig", "twin:bottom", "--excitation", str(d / "ver.npz"), "--cart",
                     str(d / "cart.json"), "-o", str(d / f"{name}.rec")] + extra)
        # the FRF from the desired command (the excitation) to the cart's encoder
        rec = load_record(d / f"{name}.rec")
        rec.channels["desired"] = load_record(d / "ver.npz").channel("cart1_cmd")
        rec.units["desired"] = "m"
        from rths_design.sysid.frf_estimation import frf_from_record

        frf = frf_from_record(rec, "desired", ["cart1_pos"], nperseg=4000)
        results[name] = residuals(frf.freq, frf.response[0], (0.5, 10.0)).as_dict()
        if name == "compensated":
            assert rec.metadata["compensator"]["command"] == "cart"
    # measured: raw (feed-forward, no compensator) 0.30 dB / 2.4 deg / 0.52 ms; compensated 0.12 dB / 1.3 deg / 0.06 ms
    c = results["compensated"]
    assert c["gain_db"] <= 0.5 and c["phase_deg"] <= 3.0 and abs(c["delay_ms"]) < 0.5, results
    assert abs(results["raw"]["delay_ms"]) > 2 * abs(c["delay_ms"]), results


def test_cart_bad_input_is_one_line_and_nothing_moves(drive, tmp_path, capsys):
    d = drive
    # a cart command on a configuration without a free cart
    _fails_cleanly(capsys, ["run", "--rig", "twin:full", "--excitation", str(d / "drive.npz"), "-o",
                            str(tmp_path / "x.rec")], "cart1_cmd needs cart 1 free")
    assert not (tmp_path / "x.rec").exists()
    # --cart without a cart command
    assert main(["excite", "blwn", "--duration", "5", "-o", str(tmp_path / "t.npz")]) == 0
    capsys.readouterr()
    _fails_cleanly(capsys, ["run", "--rig", "twin:bottom", "--excitation", str(tmp_path / "t.npz"), "--cart",
                            str(d / "cart.json"), "-o", str(tmp_path / "y.rec")], "no cart command")
    # a tampered drive model
    bad = json.loads((d / "cart.json").read_text())
    bad["force_per_volt"] = -1.0
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    _fails_cleanly(capsys, ["run", "--rig", "twin:bottom", "--excitation", str(d / "drive.npz"), "--cart",
                            str(tmp_path / "bad.json"), "-o", str(tmp_path / "z.rec")], "force_per_volt")
    # rths cart on a record without the cart's channels
    _fails_cleanly(capsys, ["cart", str(d / "drive.rec"), "--cart", "2", "-o", str(tmp_path / "c.json")], "ao2")
    # a cart excitation beyond the cart's stroke
    _fails_cleanly(capsys, ["excite", "blwn", "--duration", "20", "--channel", "cart1_cmd", "--rms", "3.0", "-o",
                            str(tmp_path / "big.npz")], "cart")


def test_a_run_record_replays_its_table_command_only(drive, tmp_path, capsys):
    # an earlier run's record carries cart1_cmd (what its loop commanded): replayed on the full structure,
    # only its table command plays (the reference test of a Realization 2 run)
    assert main(["excite", "blwn", "--duration", "5", "-o", str(tmp_path / "t.npz")]) == 0
    assert main(["run", "--rig", "twin:bottom", "--excitation", str(tmp_path / "t.npz"), "-o",
                 str(tmp_path / "b.rec")]) == 0
    capsys.readouterr()
    _ok(capsys, ["run", "--rig", "twin:full", "--excitation", str(tmp_path / "b.rec"), "-o", str(tmp_path / "f.rec")])
    f = load_record(tmp_path / "f.rec")
    if "cart1_cmd" in f.channels:  # the full structure's locked carts are recorded, and stay at 0
        assert not f.channel("cart1_cmd").any()
    assert abs(f.channel("table_cmd") - load_record(tmp_path / "b.rec").channel("table_cmd")).max() == 0.0
