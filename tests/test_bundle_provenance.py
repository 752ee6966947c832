"""Every physical number of a bundle is identified or given, and the bundle says which (``provenance.sources``).

Realization 2 needs the weighed floor plate and cart masses (API arguments, ``rths bundle --floor-mass
--cart-mass``): without them a bundle is refused with a one-line error naming the option; a cart mass that
disagrees with the mass the cart drive was fitted with is refused; nothing of the twin is read.  The checks
of the numbers are against independent arithmetic on the inputs (the weighed masses and the building).
"""

from __future__ import annotations

import json

import pytest

from rths_design.bundles import CART_MASS_TOLERANCE, FORCE_LOOP_KEYS, SOURCE_KINDS, build_test_bundle, physical_keys
from rths_design.cli import main
from rths_design.errors import InputError
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.cart import CartDriveModel
from rths_design.workflows.twin_truth import twin_structure, weigh

FS = 1000.0
WEIGHED = weigh()


def _building():
    st, _ = twin_structure()
    return ShearBuilding(list(st.masses), list(st.stiffness), list(st.damping))


def _r2(**kw):
    args = dict(delays={"sensor": 0.0045}, compensators={"mass": "auto"}, rig_floor_mass=WEIGHED["floor"],
                cart_mass=WEIGHED["cart"])
    args.update(kw)
    return build_test_bundle(2, _building(), 1, FS, **args)


def _fitted_cart(mass):
    """An identified drive (the datasheet's numbers perturbed, as a fit returns them) fitted with ``mass``."""
    nominal = CartDriveModel.nominal(n_weights=2)
    return CartDriveModel(mass, 1.04 * nominal.force_per_volt, 0.97 * nominal.back_emf, nominal.viscous, 0.21)


def _assert_every_number_has_a_source(doc):
    srcs = doc["provenance"]["sources"]
    keys = set(physical_keys(doc["realization"]))
    if doc.get("cart", {}).get("force_loop"):  # the cart accelerometer the force loop reads
        keys |= set(FORCE_LOOP_KEYS)
    assert set(srcs) == keys
    assert set(doc["parameters"]) <= keys
    assert {f"delays.{k}" for k in doc["delays"]} <= keys
    for key, entry in srcs.items():
        assert entry["source"] in SOURCE_KINDS, key
        if entry["source"] == "nominal":
            assert entry["note"], key  # a nominal value says which documented constant it is


# --- the API --------------------------------------------------------------------------------

@pytest.mark.parametrize("drop, match", [("rig_floor_mass", "rig_floor_mass: .*--floor-mass KG"),
                                         ("cart_mass", "cart_mass: .*--cart-mass KG"),
                                         ("delays", "delays.sensor: .*--delay sensor=")])
def test_realization2_refuses_a_missing_physical_number(drop, match):
    with pytest.raises(InputError, match=match):
        _r2(**{drop: None})


@pytest.mark.parametrize("value", [0.0, -0.3, float("nan"), float("inf"), "heavy"])
def test_a_bad_mass_is_refused(value):
    with pytest.raises(InputError, match="rig_floor_mass: "):
        _r2(rig_floor_mass=value)


def test_the_masses_given_are_the_masses_used_and_named():
    doc = _r2()
    par, b = doc["parameters"], _building()
    assert par["p"] == WEIGHED["floor"] and par["m_amd"] == WEIGHED["cart"]
    assert par["m1_reference"] == b.masses[0] and par["m2"] == b.masses[1]
    assert par["dm"] == pytest.approx(b.masses[0] - WEIGHED["floor"] - WEIGHED["cart"], abs=1e-12)
    assert doc["cart"]["model"]["mass"] == WEIGHED["cart"]
    _assert_every_number_has_a_source(doc)
    srcs = doc["provenance"]["sources"]
    assert srcs["p"] == {"source": "given", "argument": "rig_floor_mass"}
    assert srcs["m_amd"] == {"source": "given", "argument": "cart_mass"}
    assert srcs["dm"]["source"] == "derived"
    # no drive given: the datasheet's, and the bundle says so
    assert {srcs[f"cart.{k}"]["source"] for k in ("force_per_volt", "damping", "coulomb")} == {"nominal"}
    assert srcs["delays.actuator"]["source"] == "nominal" and "1.5 / fs" in srcs["delays.actuator"]["note"]


def test_another_unit_changes_the_bundle_not_the_twin():
    """The numbers follow what was weighed: a heavier floor gives a smaller dm, nothing else assumed."""
    heavy = _r2(rig_floor_mass=WEIGHED["floor"] + 0.05)["parameters"]
    base = _r2()["parameters"]
    assert heavy["p"] - base["p"] == pytest.approx(0.05, abs=1e-12)
    assert base["dm"] - heavy["dm"] == pytest.approx(0.05, abs=1e-12)


def test_the_cart_mass_rule():
    m = 0.66
    # the drive fit's mass is the cart mass when none is weighed separately
    doc = _r2(cart_mass=None, cart=_fitted_cart(m))
    assert doc["parameters"]["m_amd"] == m
    assert doc["provenance"]["sources"]["m_amd"]["argument"] == "cart"
    assert doc["cart"]["force_per_volt"] == pytest.approx(1.04 * CartDriveModel.nominal(2).force_per_volt)
    # a weighed mass within the tolerance is used; beyond it, refused
    inside = m * (1 + 0.5 * CART_MASS_TOLERANCE)
    assert _r2(cart_mass=inside, cart=_fitted_cart(m))["parameters"]["m_amd"] == inside
    with pytest.raises(InputError, match=r"cart_mass: .* disagrees .* \(rths cart RECORD --mass KG\)"):
        _r2(cart_mass=m * (1 + 2 * CART_MASS_TOLERANCE), cart=_fitted_cart(m))


def test_sources_are_checked():
    doc = _r2(sources={"m_amd": {"source": "given", "option": "--cart-mass"}})
    assert doc["provenance"]["sources"]["m_amd"] == {"source": "given", "option": "--cart-mass"}
    with pytest.raises(InputError, match="sources: unknown key 'm_and'"):
        _r2(sources={"m_and": {"source": "given"}})
    with pytest.raises(InputError, match="sources.p: expected"):
        _r2(sources={"p": {"source": "guessed"}})
    with pytest.raises(InputError, match="sources.p: a nominal value needs a 'note'"):
        _r2(sources={"p": {"source": "nominal"}})


def test_realization1_names_its_sources_too():
    doc = build_test_bundle(1, _building(), 1, FS, delays={"sensor": 0.004})
    _assert_every_number_has_a_source(doc)
    srcs = doc["provenance"]["sources"]
    assert srcs["delays.sensor"] == {"source": "given", "argument": "delays"}
    assert srcs["delays.actuator"]["source"] == "nominal"
    assert srcs["m2"]["argument"] == "building"


# --- the command line -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """building.json, a cart fit and a playback record of the twin's top unit (delays identified from it)."""
    from rths_design.lab import play
    from rths_design.sysid.excitation import blwn

    tmp = tmp_path_factory.mktemp("provenance")
    _building().to_json(tmp / "building.json")
    _fitted_cart(0.65).to_json(tmp / "cart.json")
    play("twin:top", blwn(10.0, fs=FS, seed=5), FS, tmp / "blwn_top.rec", seed=0)
    return tmp


def _bundle(files, *extra):
    return main(["bundle", "--realization", "2", "--building", str(files / "building.json"), "--split", "1",
                 "--compensator", "mass=auto", *extra, "-o", str(files / "r2.json"), "--json"])


@pytest.mark.parametrize("extra, option", [
    (["--delay", "sensor=0.0045", "--cart-mass", "0.65"], "--floor-mass"),
    (["--delay", "sensor=0.0045", "--floor-mass", "1.853"], "--cart-mass"),
    (["--delay", "sensor=0.0045", "--floor-mass", "0", "--cart-mass", "0.65"], "--floor-mass"),
    (["--delay", "sensor=0.0045", "--floor-mass", "1.853", "--cart-mass", "0.70", "--cart", "cart.json"],
     "--cart-mass 0.7 kg disagrees"),
    (["--floor-mass", "1.853", "--cart-mass", "0.65"], "--delay sensor="),
])
def test_cli_refuses_realization2_without_the_masses(files, capsys, extra, option):
    extra = [str(files / e) if e == "cart.json" else e for e in extra]
    assert _bundle(files, *extra) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("rths bundle: error:") and option in err
    assert "Traceback" not in err


def test_cli_refuses_masses_for_realization1(files, capsys):
    assert main(["bundle", "--realization", "1", "--building", str(files / "building.json"), "--split", "1",
                 "--floor-mass", "1.853", "-o", str(files / "r1.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--floor-mass: only Realization 2" in err


def test_cli_bundle_names_every_source(files, capsys):
    rec = files / "blwn_top.rec"
    assert _bundle(files, "--delays-from", str(rec), "--floor-mass", str(WEIGHED["floor"]), "--cart-mass",
                   "0.652", "--cart", str(files / "cart.json")) == 0
    summary = json.loads(capsys.readouterr().out)
    doc = json.loads((files / "r2.json").read_text())
    _assert_every_number_has_a_source(doc)
    srcs = doc["provenance"]["sources"]
    assert summary["sources"] == srcs
    assert srcs["p"] == {"source": "given", "option": "--floor-mass"}
    assert srcs["m_amd"]["option"] == "--cart-mass" and srcs["m_amd"]["fit_mass"]["kg"] == 0.65
    assert srcs["m2"] == dict(srcs["stories"]) and srcs["m2"]["fit"] == str(files / "building.json")
    # a CART.json without the accelerometers block: floor 1's delay is the table accelerometer's, assumed, said
    # so; and no force loop unless asked for, since its cart accelerometer would be assumed too
    assert srcs["delays.sensor"] == {"source": "identified", "record": str(rec), "fit": "delays_from_record",
                                     "note": srcs["delays.sensor"]["note"]}
    assert "assumed for floor 1" in srcs["delays.sensor"]["note"]
    assert "force_loop" not in doc["cart"]
    assert _bundle(files, "--delays-from", str(rec), "--floor-mass", str(WEIGHED["floor"]), "--cart-mass",
                   "0.652", "--cart", str(files / "cart.json"), "--force-loop") == 0
    summary = json.loads(capsys.readouterr().out)
    doc = json.loads((files / "r2.json").read_text())
    _assert_every_number_has_a_source(doc)
    srcs = doc["provenance"]["sources"]
    # asked for on an unidentified cart accelerometer: the floor's delay and the nominal sensitivity, said so
    assert srcs["cart.force_loop.sensor_gain"]["source"] == "nominal"
    assert srcs["cart.force_loop.sensor_delay"]["source"] == "derived"
    assert doc["cart"]["force_loop"]["sensor_gain"] == 1.0
    assert doc["cart"]["force_loop"]["sensor_delay"] == doc["delays"]["sensor"]
    assert all(srcs[f"cart.{k}"] == {"source": "identified", "fit": str(files / "cart.json")}
               for k in ("force_per_volt", "damping", "coulomb"))
    # what is left nominal is said (the card's documented latency among it); nothing weighed, fitted or
    # identified is
    assert summary["nominal"] == sorted(k for k, v in srcs.items() if v["source"] == "nominal")
    assert "delays.actuator" in summary["nominal"]
    assert not set(summary["nominal"]) & {"p", "m_amd", "dm", "m2", "m1_reference", "stories", "delays.sensor",
                                          "cart.force_per_volt", "cart.damping", "cart.coulomb"}
    assert doc["parameters"]["m_amd"] == 0.652 and doc["parameters"]["p"] == WEIGHED["floor"]
    # the cart mass from the cart fit alone, said so
    assert _bundle(files, "--delays-from", str(rec), "--floor-mass", str(WEIGHED["floor"]), "--cart",
                   str(files / "cart.json")) == 0
    out = capsys.readouterr().out
    doc = json.loads((files / "r2.json").read_text())
    assert doc["parameters"]["m_amd"] == 0.65
    assert doc["provenance"]["sources"]["m_amd"] == {"source": "given", "fit": str(files / "cart.json"),
                                                     "note": "the moving mass rths cart was given (--mass)"}
    assert "m_amd" not in json.loads(out)["nominal"]


def test_cli_text_says_what_is_nominal(files, capsys):
    assert main(["bundle", "--realization", "2", "--building", str(files / "building.json"), "--split", "1",
                 "--compensator", "mass=auto", "--delay", "sensor=0.0045", "--floor-mass", "1.853", "--cart-mass",
                 "0.65", "-o", str(files / "r2n.json")]) == 0
    text = capsys.readouterr().out
    assert "nominal" in text and "cart.force_per_volt: Quanser AMD-2 datasheet" in text


#: What ``rths cart`` writes when its record reads the cart's and the floor's accelerometers
#: (``cart_accelerometer_fit``): numbers unlike the table's delay, so that each one's use shows.
ACCELEROMETERS = {"gain": 1.012, "delay": 0.0043, "floor_delay": 0.0049, "rms_residual": 0.009,
                  "band_hz": [0.5, 10.0], "fit": "cart_accelerometer_fit", "record": "drive.rec",
                  "cart_channel": "cart1_acc", "floor_channel": "floor1_acc"}


@pytest.fixture(scope="module")
def fitted_cart(files):
    cart = _fitted_cart(0.65)
    cart.accelerometers = dict(ACCELEROMETERS)
    cart.to_json(files / "cart_acc.json")
    return files / "cart_acc.json"


def test_cli_bundle_uses_the_cart_accelerometers_fit(files, fitted_cart, capsys):
    rec = files / "blwn_top.rec"
    assert _bundle(files, "--delays-from", str(rec), "--floor-mass", str(WEIGHED["floor"]), "--cart",
                   str(fitted_cart)) == 0
    capsys.readouterr()
    doc = json.loads((files / "r2.json").read_text())
    _assert_every_number_has_a_source(doc)
    srcs = doc["provenance"]["sources"]
    entry = {"source": "identified", "fit": str(fitted_cart), "method": "cart_accelerometer_fit",
             "record": "drive.rec"}
    # floor 1's own delay replaces the table accelerometer's; the force loop reads the fitted cart accelerometer
    assert doc["delays"]["sensor"] == ACCELEROMETERS["floor_delay"]
    assert srcs["delays.sensor"] == dict(entry, channel="floor1_acc")
    loop = doc["cart"]["force_loop"]
    assert loop["sensor_delay"] == ACCELEROMETERS["delay"] and loop["sensor_gain"] == ACCELEROMETERS["gain"]
    assert srcs["cart.force_loop.sensor_delay"] == srcs["cart.force_loop.sensor_gain"] == dict(entry,
                                                                                              channel="cart1_acc")
    assert doc["provenance"]["accelerometers"]["cart"] == str(fitted_cart)
    # the same bundle as the API builds with those numbers (what rths_design.workflows.matrix.identify_unit passes)
    api = _r2(delays={"sensor": ACCELEROMETERS["floor_delay"]}, cart=CartDriveModel.from_json(fitted_cart),
              cart_mass=None, force_loop=True, cart_sensor_delay=ACCELEROMETERS["delay"],
              cart_sensor_gain=ACCELEROMETERS["gain"])
    for key in ("delays", "parameters", "cart", "compensators", "numerical"):
        assert doc[key] == api[key], key


def test_cli_bundle_force_loop_option_and_precedence(files, fitted_cart, capsys):
    base = ["--floor-mass", str(WEIGHED["floor"]), "--cart", str(fitted_cart)]
    # --no-force-loop: the feed-forward alone; floor 1's fitted delay is still the loop's sensor delay
    assert _bundle(files, *base, "--no-force-loop") == 0
    capsys.readouterr()
    doc = json.loads((files / "r2.json").read_text())
    _assert_every_number_has_a_source(doc)
    assert "force_loop" not in doc["cart"] and doc["delays"]["sensor"] == ACCELEROMETERS["floor_delay"]
    # a delay given on the command line wins over the fit
    assert _bundle(files, *base, "--delay", "sensor=0.0045") == 0
    capsys.readouterr()
    doc = json.loads((files / "r2.json").read_text())
    assert doc["delays"]["sensor"] == 0.0045
    assert doc["provenance"]["sources"]["delays.sensor"] == {"source": "given", "option": "--delay sensor"}
    assert doc["cart"]["force_loop"]["sensor_delay"] == ACCELEROMETERS["delay"]
    # Realization 1 has no force loop
    assert main(["bundle", "--realization", "1", "--building", str(files / "building.json"), "--split", "1",
                 "--delay", "sensor=0.004", "--force-loop", "-o", str(files / "r1.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--force-loop: only Realization 2" in err


@pytest.mark.parametrize("key, value", [("gain", 3.0), ("delay", -0.001), ("floor_delay", "fast"),
                                        ("floor_delay", None)])
def test_cli_bundle_refuses_a_damaged_accelerometers_block(files, capsys, key, value):
    d = dict(_fitted_cart(0.65).to_dict(), accelerometers=dict(ACCELEROMETERS, **{key: value}))
    (files / "cart_bad.json").write_text(json.dumps(d))
    assert _bundle(files, "--floor-mass", str(WEIGHED["floor"]), "--cart", str(files / "cart_bad.json")) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"accelerometers.{key}" in err and "Traceback" not in err
