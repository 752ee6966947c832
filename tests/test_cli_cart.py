"""The cart on the command line: excite, identify its drive (``rths cart``), play it with the drive's
feed-forward and a compensator (``rths run --cart --compensator``), and verify the compensated FRF as the
issue asks: ``rths run`` applies the exported filter, the result goes through ``rths frf``.  Bad input
is a one-line error with exit 2 and nothing run."""

import dataclasses
import json

import pytest

from rths_design.cli import main
from rths_design.compensation.verify import residuals
from rths_design.io import load_record
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.cart import cart_drive_test_signal
from rths_design.workflows.twin_truth import weigh
from rths_runtime import rig as R
from rths_runtime.loops import run_playback
from rths_runtime.twin.card import TwinCard
from rths_runtime.twin.params import TwinParams

#: What the lab's scale reads for the nominal twin's cart with its weights (kg): ``rths cart --mass``.
CART_KG = f"{weigh()['cart']:.6g}"


def _ok(capsys, argv):
    code = main(argv)
    out = capsys.readouterr()
    assert code == 0, out.err
    return out.out


def _fails_cleanly(capsys, argv, *fragments):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own errors (a missing or clashing option)
        code = exc.code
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
    assert main(["cart", str(tmp / "drive.rec"), "--mass", CART_KG, "-o", str(tmp / "cart.json")]) == 0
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
    _fails_cleanly(capsys, ["cart", str(d / "drive.rec"), "--cart", "2", "--mass", CART_KG, "-o",
                            str(tmp_path / "c.json")], "ao2")
    # the cart's mass is weighed and given, never defaulted
    _fails_cleanly(capsys, ["cart", str(d / "drive.rec"), "-o", str(tmp_path / "c.json")], "--mass", "required")
    # a floor accelerometer's sensitivity out of range, given twice, or absent from the building
    base = ["cart", str(d / "drive.rec"), "--mass", CART_KG, "-o", str(tmp_path / "c.json")]
    _fails_cleanly(capsys, base + ["--sensor-gain", "3"], "--sensor-gain", "(0.5, 2)")
    (tmp_path / "b.json").write_text(json.dumps(ShearBuilding([3.0, 2.5], [470.0, 630.0], [1.5, 1.0]).to_dict()))
    _fails_cleanly(capsys, base + ["--sensor-gain", "1.1", "--gains", str(tmp_path / "b.json")], "not allowed with")
    _fails_cleanly(capsys, base + ["--gains", str(tmp_path / "b.json")], "--gains", "floor1_acc")
    assert not (tmp_path / "c.json").exists()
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


def test_rths_cart_divides_the_floor_accelerometer_by_its_sensitivity(tmp_path, capsys):
    # A twin whose floor-1 accelerometer reads 20 % high: the fit's inertial term m a_floor is then 20 % too
    # large. Given the sensitivity (--sensor-gain, or --gains MODEL.json as rths building --sensor-gains writes
    # it), the fit recovers the twin's true drive; without it, it does not.
    gain = 1.2
    p = dataclasses.replace(TwinParams(), accel_gain=(1.0, gain, 1.0))
    cmd = cart_drive_test_signal(duration=30.0, seed=0).displacement
    rig = R.Rig(TwinCard(config="bottom", fs=1000.0, params=p), "bottom", fs=1000.0)
    summary = run_playback(rig, [0.0] * cmd.size, recorder=str(tmp_path / "drive.rec"),
                           cart_cmd=list(map(float, cmd)))
    assert not summary["tripped"], summary["reason"]
    doc = dict(ShearBuilding([3.0, 2.5], [470.0, 630.0], [1.5, 1.0]).to_dict(),
               sensor_gains={"gains": {"floor1_acc": gain, "floor2_acc": 1.0}, "sources": {}})
    (tmp_path / "building.json").write_text(json.dumps(doc))
    true = {"force_per_volt": p.cart_force_per_volt,
            "damping": p.cart_viscous + p.cart_force_per_volt * p.cart_emf_per_speed}
    errors = {}
    # the floor accelerometer's delay held at this twin's (its 50 Hz, zeta 0.7 sensor), so that only the
    # sensitivity differs between the cases (the record also reads cart1_acc: without --sensor-delay the delay
    # would be fitted, and that fit needs the sensitivity too)
    delay = ["--sensor-delay", f"{2 * p.accel_zeta[1] / (2 * 3.141592653589793 * p.accel_bandwidth[1]):.9g}"]
    for name, extra in (("nominal", []), ("given", ["--sensor-gain", str(gain)]),
                        ("building", ["--gains", str(tmp_path / "building.json")])):
        out = _ok(capsys, ["cart", str(tmp_path / "drive.rec"), "--mass", f"{weigh(p)['cart']:.6g}", "-o",
                           str(tmp_path / f"cart_{name}.json"), "--json"] + delay + extra)
        assert json.loads(out)["floor_acc_gain"]["value"] == (1.0 if name == "nominal" else gain)
        m = json.loads((tmp_path / f"cart_{name}.json").read_text())
        errors[name] = {"force_per_volt": m["force_per_volt"] / true["force_per_volt"] - 1,
                        "damping": (m["back_emf"] + m["viscous"]) / true["damping"] - 1}
    # measured: nominal +3.1 % / +1.5 %, given +0.02 % / -0.35 %
    assert errors["given"] == errors["building"]
    for key in ("force_per_volt", "damping"):
        assert abs(errors["given"][key]) < 0.01, errors
        assert abs(errors["nominal"][key]) > 3 * abs(errors["given"][key]), errors


def test_rths_cart_fits_the_cart_and_floor_accelerometers_of_another_unit(tmp_path, capsys):
    # A twin unit with unit-to-unit variation: its cart accelerometer's sensitivity and bandwidth and its floor-1
    # accelerometer's bandwidth are its own. The cart-drive record reads cart1_acc and floor1_acc, so rths cart
    # fits them (cart_accelerometer_fit) and writes them to CART.json, which the runtime still reads; checked
    # against the unit's truth: a second-order sensor's group delay 2 zeta / w_n.
    spec, seed = "twin:bottom:variation=0.1", 1
    p = TwinCard(config="bottom", fs=1000.0, seed=seed, variation=0.1).params
    assert p.cart_accel_bandwidth[0] != 50.0 and p.accel_bandwidth[1] != 50.0  # not the nominal sensors
    _ok(capsys, ["excite", "cart-drive", "--duration", "30", "--seed", str(seed), "-o", str(tmp_path / "d.npz")])
    _ok(capsys, ["run", "--rig", spec, "--seed", str(seed), "--excitation", str(tmp_path / "d.npz"), "-o",
                 str(tmp_path / "d.rec")])
    # the floor accelerometer's sensitivity as the building fit identifies it (here the unit's own)
    out = _ok(capsys, ["cart", str(tmp_path / "d.rec"), "--mass", f"{weigh(p)['cart']:.6g}", "--sensor-gain",
                       f"{p.accel_gain[1]:.6g}", "-o", str(tmp_path / "cart.json"), "--json"])
    acc = json.loads((tmp_path / "cart.json").read_text())["accelerometers"]
    delay = lambda hz, zeta: 2 * zeta / (2 * 3.141592653589793 * hz)  # noqa: E731
    # measured: gain -0.02 %, cart delay -0.04 ms, floor delay +0.02 ms
    assert acc["gain"] == pytest.approx(p.cart_accel_gain[0], rel=0.002)
    assert acc["delay"] == pytest.approx(delay(p.cart_accel_bandwidth[0], p.cart_accel_zeta[0]), abs=1e-4)
    assert acc["floor_delay"] == pytest.approx(delay(p.accel_bandwidth[1], p.accel_zeta[1]), abs=1e-4)
    assert acc["cart_channel"] == "cart1_acc" and acc["floor_channel"] == "floor1_acc"
    summary = json.loads(out)
    assert summary["accelerometers"] == acc
    # the drive's inertial term read the floor through that fitted delay
    assert summary["model"]["floor_acc_delay_ms"] == pytest.approx(1e3 * acc["floor_delay"], rel=1e-12)
    from rths_design.sysid.cart import CartDriveModel
    from rths_runtime.cli import load_cart_drive

    assert load_cart_drive(tmp_path / "cart.json")["mass"] == pytest.approx(weigh(p)["cart"], rel=1e-5)
    assert CartDriveModel.from_json(tmp_path / "cart.json").accelerometers == acc
    # the printed summary names the fitted numbers
    text = _ok(capsys, ["cart", str(tmp_path / "d.rec"), "--mass", f"{weigh(p)['cart']:.6g}", "--sensor-gain",
                        f"{p.accel_gain[1]:.6g}", "--sensor-delay", "0.0045", "-o", str(tmp_path / "c2.json")])
    assert f"cart1_acc gain {acc['gain']:.5g}" in text and "delay 4.500 ms (given)" in text
    assert json.loads((tmp_path / "c2.json").read_text())["accelerometers"] == acc
