"""Realization 2 with the cart drive as the runtime and the twin do it (``cart_mode="drive"``).

The cart's relative coordinate ``q`` is driven by the DC motor (force
``alpha V - beta q'``, ``beta`` back-EMF plus viscous) on the floor's mass
matrix; the volts are the runtime's feed-forward plus weak PD on the
drift-filtered reference, with the bundle's compensators, numerical model,
drift filter and gains, the output latch and hold as Pade sections and the
accelerometer's low-pass.  The loop is broken at an extra delay on the floor-1
accelerometer, so its margin is the tolerable extra sensor delay.  Model,
checks against the twin and what each part costs in margin: docs/stability.md,
"Loop models".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import control as ct
import numpy as np

from rths_design.errors import InputError
from rths_design.stability._lti import check_finite
from rths_design.stability.margin import DelayMargin, delay_margin
from rths_design.stability.parts import _series, continuous_equivalent
from rths_design.stability.spectrum import rightmost_roots

__all__ = ["CartPlant", "DriveLoop"]


@dataclass(frozen=True)
class CartPlant:
    """The rig's floor-1 mechanics and sensing for the faithful R2 model (SI units).

    Every field is the rig's: the masses weighed, the story and the drive
    identified (the twin's own values, for comparisons only, are
    :func:`rths_design.workflows.twin_truth.twin_cart_plant`).

    Attributes
    ----------
    floor_mass : float
        Floor-1 body without the free cart, ``p`` (kg).
    cart_mass : float
        Moving cart, ``m_c`` (kg).
    k1, c1 : float
        Bottom story stiffness (N/m) and dashpot (N s/m).
    force_per_volt : float
        Motor force per volt at standstill, ``alpha = Kg Kt / (Rm r)`` (N/V).
    damping : float
        Velocity damping of the cart relative to its floor, back-EMF plus
        viscous, ``beta = alpha Kg Km / r + c`` (N s/m).
    sensor_hz, sensor_zeta : float
        Floor accelerometer low-pass ``w^2 / (s^2 + 2 zeta w s + w^2)``
        (Hz, -); ``sensor_hz = inf`` means flat.
    velocity_filter_hz : float
        Corner of the rig's first-order low-pass on the encoder-difference
        velocity (Hz).
    cart_sensor_hz, cart_sensor_zeta : float or None
        The cart accelerometer's low-pass (Hz, -), read by the bundle's force
        loop (``cart.force_loop``); None: the floor accelerometer's values.
    sensor_gain : float
        The floor-1 accelerometer's sensitivity relative to its nominal one
        (the runtime divides its reading by the bundle's
        ``parameters.sensor_gain``).
    cart_sensor_gain : float
        The cart accelerometer's sensitivity relative to its nominal one (the
        bundle's force loop divides by ``cart.force_loop.sensor_gain``).
    """

    floor_mass: float
    cart_mass: float
    k1: float
    c1: float
    force_per_volt: float
    damping: float
    sensor_hz: float = math.inf
    sensor_zeta: float = 0.7
    velocity_filter_hz: float = 200.0
    cart_sensor_hz: float | None = None
    cart_sensor_zeta: float | None = None
    sensor_gain: float = 1.0
    cart_sensor_gain: float = 1.0


def _bundle_document(bundle):
    doc = getattr(bundle, "document", bundle)
    if not isinstance(doc, dict) or doc.get("realization") != 2 or "cart" not in doc:
        raise InputError("bundle: expected a Realization 2 test bundle (document or TestBundle)")
    return doc


def _dss(A, B, C, D, dt):
    return ct.ss(np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C), np.atleast_2d(D), dt)


def _after_update(A, B, C, D, dt):
    """Discrete block whose output is read after the state update, ``y_k = C z_k + D u_k``.

    With ``z_k = A z_{k-1} + B u_k`` and the state ``w_k = z_{k-1}``:
    ``w_{k+1} = A w_k + B u_k``, ``y_k = C A w_k + (C B + D) u_k``.
    """
    A, B, C, D = (np.atleast_2d(np.asarray(x, float)) for x in (A, B, C, D))
    return _dss(A, B, C @ A, C @ B + D, dt)


def _sos_block(sos, dt, name):
    if sos is None:
        return ct.ss([], [], [], [[1.0]])
    from scipy import signal

    num, den = signal.sos2tf(np.asarray(sos, float))
    return continuous_equivalent(ct.tf(num, den, dt), name)


@dataclass(frozen=True)
class DriveLoop:
    """Realization 2 with the runtime's cart drive, closed except at the injected sensor delay.

    Attributes
    ----------
    L : control.StateSpace
        Open loop (negative feedback) broken at the floor-1 accelerometer's
        extra delay: ``1 + L(s) e^{-s tau} = 0`` is the characteristic equation
        in that delay ``tau`` (s); every other delay (latch, hold, the sensor's
        filter) is inside ``L``.
    closed : control.StateSpace
        The loop with the sensor-path signal left open: input ``y`` (the
        controller's a1 reading, m/s^2) and ground acceleration ``ag``;
        outputs ``a1s`` (filtered measurement before the extra delay), ``a1``
        (true floor acceleration), ``q`` (cart position), ``u`` (volts).
    delays : dict
        Delays modelled inside ``L`` (s): ``actuator`` (latch plus hold).
    plant : CartPlant
        Mechanics used.
    """

    L: ct.StateSpace
    closed: ct.StateSpace = field(repr=False)
    delays: dict
    plant: CartPlant

    @property
    def tau(self) -> float:
        """Extra sensor delay already present (s): 0, the margin is the tolerable extra delay."""
        return 0.0

    def open_loop(self) -> ct.StateSpace:
        """The open loop ``L`` (negative feedback through the extra sensor delay)."""
        return self.L

    def margin(self, **kwargs) -> DelayMargin:
        """Exact margin of the extra floor-1 sensor delay (s); ``**kwargs`` go to :func:`delay_margin`."""
        return delay_margin(self.L, **kwargs)

    def headroom(self) -> float:
        """Extra sensor delay tolerated before instability (s)."""
        return self.margin().tau

    def rightmost(self, tau, count=6, N=40):
        """Rightmost closed-loop roots (1/s) with an extra sensor delay ``tau`` (s).

        Parameters
        ----------
        tau : float
            Extra sensor delay (s).
        count, N : int
            See :func:`rths_design.stability.rightmost_roots`.
        """
        return rightmost_roots(self.L, float(tau), count=count, N=N)

    def with_delay(self, tau, order=12) -> ct.StateSpace:
        """Closed loop with the extra sensor delay as cascaded Pade sections, for time simulation.

        Parameters
        ----------
        tau : float
            Extra sensor delay (s).
        order : int
            Number of first-order Pade sections.

        Returns
        -------
        control.StateSpace
            Input ``ag`` (m/s^2); outputs ``a1s``, ``a1``, ``q``, ``u``.
        """
        closed = self.closed
        if tau > 0:
            d = _allpass_delay(float(tau), int(order))
        else:
            d = ct.ss([], [], [], [[1.0]])
        d = ct.ss(d.A, d.B, d.C, d.D, inputs=["a1s"], outputs=["y"], name="extra_delay")
        return ct.interconnect([closed, d], inputs=["ag"], outputs=["a1s", "a1", "q", "u"])


def _drive_loop(bundle, plant, output_delay, pade_order):
    """Assemble :class:`DriveLoop` from the bundle's runtime parts and the rig's mechanics."""
    doc = _bundle_document(bundle)
    if not isinstance(plant, CartPlant):
        raise InputError("plant: cart_mode='drive' needs the rig's floor 1 and cart drive as a CartPlant (weighed "
                         "masses, identified story and drive), got " + type(plant).__name__)
    fs = float(doc["fs"])
    dt = 1.0 / fs
    par, cart, num = doc["parameters"], doc["cart"], doc["numerical"]
    m_amd, dm = float(par["m_amd"]), float(par["dm"])
    comps = doc.get("compensators", {})
    kn = _sos_block(comps.get("floor1_acc", {}).get("sos"), dt, "compensators.floor1_acc")
    km = _sos_block(comps["mass"]["sos"], dt, "compensators.mass")
    row = num["outputs"]["Vs_cmd"]
    model = continuous_equivalent(_after_update(num["A"], num["B"], row["C"], row["D"], dt), "numerical")
    dr = cart["drift"]
    outs = dr["outputs"]
    drift = continuous_equivalent(_after_update(dr["A"], dr["B"], np.vstack([outs[k]["C"] for k in "xva"]),
                                                np.vstack([outs[k]["D"] for k in "xva"]), dt), "cart.drift")
    # the rig: ref_vel = (r_k - r_{k-1}) fs, vel = a vel_{k-1} + (1 - a) (q_k - q_{k-1}) fs
    a = math.exp(-2 * math.pi * plant.velocity_filter_hz * dt)
    diff = continuous_equivalent(ct.tf([fs, -fs], [1.0, 0.0], dt), "ref_vel")
    vfilt = continuous_equivalent(ct.tf([(1 - a) * fs, -(1 - a) * fs], [1.0, -a], dt), "vel")
    alpha_hat, beta_hat = float(cart["force_per_volt"]), float(cart["damping"])
    kp, kd = float(cart["cart_kp"]), float(cart["cart_kd"])

    def named(sys, name, inputs, outputs):
        s = ct.ss(sys)
        return ct.ss(s.A, s.B, s.C, s.D, inputs=inputs, outputs=outputs, name=name)

    loop = cart.get("force_loop")
    lag = float(loop.get("position_lag", 0.0)) * fs if loop else 0.0
    n_lag = min(int(lag), 1)
    w_lag = np.zeros(3)
    w_lag[n_lag] += 1.0 - (lag - n_lag)
    w_lag[n_lag + 1] += lag - n_lag
    # the PD's reference: the plan x delayed by the force loop's position_lag (linear interpolation, as the runtime)
    pd_ref = continuous_equivalent(ct.tf(w_lag.tolist(), [1.0, 0.0, 0.0], dt), "cart.force_loop.position_lag")
    inv_gain = 1.0 / float(par.get("sensor_gain", 1.0))  # the runtime's division by the identified sensitivity
    blocks = [
        named(pd_ref, "pdref", ["xplan"], ["xref"]),
        named(ct.ss([], [], [], [[inv_gain]]), "gain", ["y"], ["yg"]),
        named(kn, "Kn", ["yg"], ["a1n"]),
        named(km, "Km", ["yg"], ["a1m"]),
        named(model, "top", ["a1n"], ["Vs"]),
        named(drift, "drift", ["a_rel"], ["xplan", "vref", "aw"]),
        named(diff, "refdiff", ["xref"], ["xref_d"]),
        named(vfilt, "velfilt", ["q"], ["qv"]),
        # a_rel = (V_s + dm a1m) / m_AMD ; F = m_AMD (a1m + a_w)
        named(ct.ss([], [], [], [[1 / m_amd, dm / m_amd]]), "book", ["Vs", "a1m"], ["a_rel"]),
        # u = kp (x_ref - q) + kd (ref_vel - vel) + (F + F_corr + beta^ v_ref) / alpha^  (Coulomb FF cancels the
        # friction exactly in this linear model; its mismatch is a bounded disturbance, not a loop gain)
        named(ct.ss([], [], [], [[kp, -kp, kd, -kd, m_amd / alpha_hat, m_amd / alpha_hat, beta_hat / alpha_hat,
                                  1 / alpha_hat]]),
              "volts", ["xref", "q", "xref_d", "qv", "a1m", "aw", "vref", "fcorr"], ["u"]),
    ]
    blocks += _force_loop_blocks(loop, plant, m_amd, alpha_hat, kp, kd, dt, named)
    if output_delay > 0:
        blocks.append(named(_allpass_delay(float(output_delay), int(pade_order)), "latch", ["u"], ["V"]))
    else:
        blocks.append(named(ct.ss([], [], [], [[1.0]]), "latch", ["u"], ["V"]))
    blocks.append(_floor_and_cart(plant))
    if math.isfinite(plant.sensor_hz):
        w = 2 * math.pi * plant.sensor_hz
        g = float(plant.sensor_gain)
        blocks.append(named(ct.tf([g * w * w], [1.0, 2 * plant.sensor_zeta * w, w * w]), "sensor", ["a1"], ["a1s"]))
    else:
        blocks.append(named(ct.ss([], [], [], [[float(plant.sensor_gain)]]), "sensor", ["a1"], ["a1s"]))
    closed = ct.interconnect(blocks, inputs=["y", "ag"], outputs=["a1s", "a1", "q", "u"], check_unused=False)
    g = ct.interconnect(blocks, inputs=["y"], outputs=["a1s"], check_unused=False)  # ag stays at 0
    # y = e^{-s tau} a1s closes a positive loop: 1 - G e^{-s tau} = 0, i.e. L = -G
    L = ct.ss(g.A, g.B, -g.C, -g.D)
    for label in "ABCD":
        check_finite(f"loop.{label}", getattr(L, label))
    return DriveLoop(L, closed, {"actuator": float(output_delay)}, plant)


def _force_loop_blocks(loop, plant, m_amd, alpha_hat, kp, kd, dt, named):
    """The runtime's cart force loop as blocks: ``F_corr = C(z) (z^-1 H_d(z) F_cmd - m_AMD a_c,meas)``.

    ``F_cmd = m_AMD (a1m + a_w) + alpha^ (kp (x_ref - q) + kd (ref_vel - vel))``
    (the feed-forward force and the rig's PD in newtons); the cart's
    accelerometer (``CartPlant.cart_sensor_hz``) reads the cart's absolute
    acceleration ``a_c``.  Without a loop in the bundle, ``F_corr = 0``.
    """
    if loop is None:
        return [named(ct.ss([], [], [], [[0.0]]), "fcorr0", ["a1m"], ["fcorr"])]
    from scipy import signal

    def discrete(sos, extra_delay):
        num, den = signal.sos2tf(np.asarray(sos, float))
        if extra_delay:
            den = np.concatenate([den, [0.0]])  # z^-1: the previous sample's command
        return ct.tf(num, den, dt)

    ref = continuous_equivalent(discrete(loop["reference"], True), "cart.force_loop.reference")
    ctrl = continuous_equivalent(discrete(loop["controller"], False), "cart.force_loop.controller")
    hz = plant.sensor_hz if plant.cart_sensor_hz is None else plant.cart_sensor_hz
    zeta = plant.sensor_zeta if plant.cart_sensor_zeta is None else plant.cart_sensor_zeta
    if math.isfinite(hz):
        w = 2 * math.pi * hz
        sensor = ct.tf([w * w * plant.cart_sensor_gain], [1.0, 2 * zeta * w, w * w])
    else:
        sensor = ct.ss([], [], [], [[float(plant.cart_sensor_gain)]])
    a = alpha_hat
    return [
        named(ct.ss([], [], [], [[m_amd, m_amd, a * kp, -a * kp, a * kd, -a * kd]]), "fcmd",
              ["a1m", "aw", "xref", "q", "xref_d", "qv"], ["fcmd"]),
        named(ref, "fref", ["fcmd"], ["fexp"]),
        named(sensor, "cart_sensor", ["ac"], ["acs"]),
        named(ct.ss([], [], [], [[1.0, -m_amd]]), "ferr", ["fexp", "acs"], ["ferr"]),
        named(ctrl, "fctrl", ["ferr"], ["fcorr"]),
    ]


def _allpass_delay(tau, n):
    """``exp(-s tau)`` as ``n`` first-order Pade sections ``(1 - s h) / (1 + s h)``, ``h = tau / (2 n)``.

    A cascade keeps the realization well scaled (one high-order Pade
    polynomial has coefficients ``tau^n`` and loses its poles to rounding);
    its magnitude is exactly 1 and its phase error about
    ``(w tau)^3 / (12 n^2)`` rad.
    """
    if n < 1:
        raise InputError(f"pade_order: need >= 1 section, got {n}")
    h = tau / (2.0 * n)
    # (1 - s h) / (1 + s h) = -1 + 2 / (1 + s h): x' = (u - x) / h, y = 2 x - u
    section = (np.array([[-1.0 / h]]), np.array([[1.0 / h]]), np.array([[2.0]]), np.array([[-1.0]]))
    out = section
    for _ in range(n - 1):
        out = _series(out, section)
    return ct.ss(*out)


def _floor_and_cart(plant):
    """Floor 1 with the free cart: inputs motor volts ``V`` and ground acceleration ``ag``.

    Coordinates ``x1`` (floor relative to the ground) and ``q`` (cart relative
    to the floor); mass matrix ``[[p + m_c, m_c], [m_c, m_c]]``, the motor force
    ``alpha V - beta q'`` acts on ``q`` (+ on the cart, - on the floor).
    Outputs the floor's absolute acceleration ``a1``, ``q`` and the cart's
    absolute acceleration ``ac = a1 + q''``.
    """
    p, mc = plant.floor_mass, plant.cart_mass
    M = np.array([[p + mc, mc], [mc, mc]])
    Mi = np.linalg.inv(M)
    K = np.array([[plant.k1, 0.0], [0.0, 0.0]])
    C = np.array([[plant.c1, 0.0], [0.0, plant.damping]])
    F = np.array([[0.0, -(p + mc)], [plant.force_per_volt, -mc]])   # columns: V, ag (inertial load)
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Mi @ K, -Mi @ C]])
    B = np.vstack([np.zeros((2, 2)), Mi @ F])
    acc = np.hstack([-Mi @ K, -Mi @ C])
    Cout = np.vstack([acc[0], [0.0, 1.0, 0.0, 0.0], acc[0] + acc[1]])
    d_a1 = (Mi @ F)[0] + np.array([0.0, 1.0])
    Dout = np.vstack([d_a1, [0.0, 0.0], d_a1 + (Mi @ F)[1]])
    return ct.ss(A, B, Cout, Dout, inputs=["V", "ag"], outputs=["a1", "q", "ac"], name="floor")
