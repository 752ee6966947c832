"""Realization 2's accelerometers identified from a cart-drive record, and the force loop's sensitivity.

Independent truths: accelerometers simulated here as continuous second-order low-passes (``scipy.signal.lsim``
of the analytic transfer function, not the project's ``sensor_model``) with a known sensitivity, fed a known
cart acceleration (an analytic multisine) and a floor acceleration of a resonant floor; and, for the force
loop, the identity "a reading ``g a`` with sensitivity ``g`` is the reading ``a`` with sensitivity 1".
Measured effect on the twin (unit 2, variation 0.1): docs/rths-loops.md, "Cart force loop".
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import signal

from rths_design.bundles import build_test_bundle
from rths_design.errors import InputError
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.cart import CartDriveModel, cart_accelerometer_fit
from rths_runtime.bundle import loads_test_bundle
from rths_runtime.loops import Realization2Step

FS = 1000.0


def _accelerometer(hz, zeta, gain, t, a):
    w = 2 * np.pi * hz
    _, y, _ = signal.lsim(([gain * w * w], [1.0, 2 * zeta * w, w * w]), a, t)
    return y


def _record(cart_hz, cart_gain, floor_hz, floor_gain, duration=40.0, seed=0):
    """Cart position (m), cart and floor accelerometer readings (m/s^2) of a cart driven on a resonant floor."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration * FS)) / FS
    freqs = np.arange(0.5, 8.0, 0.05)
    amp = 0.5 / np.sqrt(freqs.size)
    phases = rng.uniform(0, 2 * np.pi, freqs.size)
    w = 2 * np.pi * freqs
    x = np.sum((amp / w[:, None] ** 2) * np.sin(w[:, None] * t + phases[:, None]), axis=0)
    xdd = -np.sum(amp * np.sin(w[:, None] * t + phases[:, None]), axis=0)
    # the floor answers the cart's reaction through its own resonance (2 Hz, 5 % damping)
    wf = 2 * np.pi * 2.0
    _, af, _ = signal.lsim(([-0.3, 0.0, 0.0], [1.0, 2 * 0.05 * wf, wf * wf]), xdd, t)
    cart = _accelerometer(cart_hz, 0.7, cart_gain, t, xdd + af)
    floor = _accelerometer(floor_hz, 0.7, floor_gain, t, af)
    return x, cart, floor


@pytest.mark.parametrize("cart_hz, cart_gain, floor_hz, floor_gain", [(50.0, 1.0, 50.0, 1.0),
                                                                      (52.0, 1.017, 45.0, 0.984),
                                                                      (46.0, 0.985, 54.0, 1.012)])
def test_cart_accelerometer_fit_finds_both_delays_and_the_cart_sensitivity(cart_hz, cart_gain, floor_hz,
                                                                           floor_gain):
    x, cart, floor = _record(cart_hz, cart_gain, floor_hz, floor_gain)
    fit = cart_accelerometer_fit(cart, x, floor, FS, floor_gain=floor_gain)
    delay = lambda hz: 2 * 0.7 / (2 * np.pi * hz)  # noqa: E731 - a second-order low-pass's DC group delay
    assert fit["gain"] == pytest.approx(cart_gain, rel=5e-4)
    assert fit["delay"] == pytest.approx(delay(cart_hz), abs=2e-5)
    assert fit["floor_delay"] == pytest.approx(delay(floor_hz), abs=2e-5)
    # the floor's delay is told from the cart's: 0.6 ms apart on the second case, found to 20 us
    assert fit["rms_residual"] < 0.01


def test_cart_accelerometer_fit_refuses_bad_input():
    x, cart, floor = _record(50.0, 1.0, 50.0, 1.0, duration=12.0)
    with pytest.raises(InputError, match="same length"):
        cart_accelerometer_fit(cart[:-1], x, floor, FS)
    with pytest.raises(InputError, match="floor_gain"):
        cart_accelerometer_fit(cart, x, floor, FS, floor_gain=3.0)
    with pytest.raises(InputError, match="too short"):
        cart_accelerometer_fit(cart[:5000], x[:5000], floor[:5000], FS)


def _bundle(**extra):
    building = ShearBuilding((3.15, 2.45), (462.0, 620.0), (1.47, 0.73))
    drive = CartDriveModel(0.65, 1.8, 8.5, 2.2, 0.3)
    return loads_test_bundle(json.dumps(build_test_bundle(
        2, building, 1, FS, delays={"sensor": 0.0045}, compensators={"mass": "auto"}, cart=drive,
        rig_floor_mass=1.8, cart_mass=0.65, force_loop=True, cart_sensor_delay=0.0043, **extra)))


def test_cart_sensor_gain_divides_the_force_loop_reading():
    """A force loop told the cart accelerometer's sensitivity g: reading g a_c is the loop reading a_c at g = 1."""
    nominal = Realization2Step(_bundle())
    scaled = Realization2Step(_bundle(cart_sensor_gain=1.017))
    rng = np.random.default_rng(1)
    for a1, v, x, ac in 0.2 * rng.standard_normal((2000, 4)):
        assert scaled.step(a1, v, x, 1.017 * ac) == pytest.approx(nominal.step(a1, v, x, ac), rel=1e-9, abs=1e-12)
        assert scaled.f_corr == pytest.approx(nominal.f_corr, rel=1e-9, abs=1e-12)


def test_cart_sensor_gain_is_recorded_and_checked():
    doc = _bundle(cart_sensor_gain=0.99).document
    assert doc["cart"]["force_loop"]["sensor_gain"] == 0.99
    assert doc["provenance"]["sources"]["cart.force_loop.sensor_gain"] == {"source": "given",
                                                                           "argument": "cart_sensor_gain"}
    assert _bundle().document["provenance"]["sources"]["cart.force_loop.sensor_gain"]["source"] == "nominal"
    with pytest.raises(InputError, match="cart_sensor_gain"):
        _bundle(cart_sensor_gain=2.5)
