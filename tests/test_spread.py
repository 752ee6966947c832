"""The identification's reported spreads against independent truth (synthetic records of known parameters)."""

import json

import numpy as np
import pytest

from rths_design.sysid.cart import CartDriveModel
from rths_design.sysid.spread import (DRIVE_FLOORS, bundle_uncertainty, drive_spread, t_quantile)

FS = 1000.0
TRUE = {"force_per_volt": 1.8, "damping": 10.5, "coulomb": 0.3}
MASS = 0.64
LATENCY = 0.5 / FS  # the hold of _drive_record


def _drive_record(seed, duration=30.0, pos_noise=2e-6):
    """A cart of known drive under a random voltage: ``m x'' = a V - b x' - F_c sign(x')`` (fine Euler steps)."""
    rng = np.random.default_rng(seed)
    n = int(duration * FS)
    from scipy import signal

    sos = signal.butter(2, 6.0, fs=FS, output="sos")
    volts = signal.sosfilt(sos, rng.standard_normal(n)) * 6.0
    a, b, fc = TRUE["force_per_volt"], TRUE["damping"], TRUE["coulomb"]
    sub, x, v = 10, 0.0, 0.0
    h = 1.0 / (FS * sub)
    pos = np.empty(n)
    for k in range(n):
        pos[k] = x  # sampled, then the voltage held over the sample: a latency of half a sample
        for _ in range(sub):
            f = a * volts[k] - b * v - fc * np.tanh(v / 1e-4)
            v += h * f / MASS
            x += h * v
    # the encoder's noise on the position
    return volts, pos + pos_noise * rng.standard_normal(n)


def test_t_quantile_is_the_gaussian_one_for_many_dof():
    assert t_quantile(3.0, 10 ** 6) == pytest.approx(3.0, rel=1e-4)
    assert t_quantile(3.0, 5) > 3.0


def test_drive_spread_covers_the_error_over_seeds():
    """The reported spread covers |identified - truth| with a margin of 2 on every seed.

    The statistical bound alone does not always: the fit's smoothing and differences bias the force per volt
    by about -0.2 % on this record (a method error no segment spread sees), which is what the floor is for.
    """
    from rths_design.sysid.cart import CartDriveFit

    for seed in range(8):
        volts, pos = _drive_record(seed)
        out = drive_spread(volts, pos, FS, mass=MASS, latency=LATENCY, sensor_delay=0.0)
        fit = CartDriveFit(mass=MASS, latency=LATENCY).fit(volts, pos, FS).model_
        got = {"drive_alpha": fit.force_per_volt, "drive_beta": fit.damping, "drive_coulomb": fit.coulomb}
        for key, name in (("drive_alpha", "force_per_volt"), ("drive_beta", "damping"), ("drive_coulomb", "coulomb")):
            err = abs(got[key] / TRUE[name] - 1.0)
            stat = out["sources"][key]["statistic"]
            assert out[key] == max(stat, DRIVE_FLOORS[key])
            assert out[key] >= 2.0 * err, (seed, key, out[key], err)


def test_drive_spread_needs_three_segments():
    volts, pos = _drive_record(0, duration=2.0)
    with pytest.raises(Exception):
        drive_spread(volts, pos, FS, mass=MASS, latency=0.0, sensor_delay=0.0, segments=2)


def test_cart_document_carries_its_uncertainty(tmp_path):
    """CART.json keeps the fit's spreads; the runtime's reader of the same file accepts them."""
    from rths_runtime.cli import load_cart_drive

    m = CartDriveModel(MASS, 1.8, 8.4, 2.1, 0.3, 0.0)
    m.uncertainty = {"drive_alpha": 0.01, "drive_beta": 0.012, "drive_coulomb": 0.05, "sources": {}}
    path = tmp_path / "cart.json"
    m.to_json(path)
    back = CartDriveModel.from_json(path)
    assert back.uncertainty["drive_beta"] == 0.012
    assert load_cart_drive(path)["force_per_volt"] == 1.8
    plain = CartDriveModel(MASS, 1.8, 8.4, 2.1, 0.3, 0.0)
    assert "uncertainty" not in json.loads(plain.to_json())


def test_bundle_uncertainty_names_every_source():
    cart = {"drive_alpha": 0.01, "drive_beta": 0.02, "drive_coulomb": 0.05, "fit": "cart.json",
            "sources": {"drive_beta": {"source": "identified", "fit": "drive_spread"}}}
    building = {"response": 0.031, "sensor_gain": {"floor1_acc": 0.005, "floor2_acc": 0.006}, "fit": "b.json"}
    out = bundle_uncertainty(cart=cart, building=building, channel="floor1_acc",
                             noise=(0.02, {"source": "identified", "record": "r.rec"}))
    assert out["sensor_gain"] == 0.005 and out["response"] == 0.031 and out["accel_noise"] == 0.02
    assert set(out["sources"]) == {"drive_alpha", "drive_beta", "drive_coulomb", "response", "sensor_gain",
                                   "accel_noise"}
    assert out["sources"]["drive_beta"]["document"] == "cart.json"
    assert bundle_uncertainty() is None
