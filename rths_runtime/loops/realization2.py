"""Realization 2 (paper sect. 6.3.5, twin ``bottom``): the measured floor 1 drives the numerical top story.

The table plays ``x_g``; the measured floor-1 absolute acceleration drives
the numerical top story, whose shear ``V_s`` and the mass bookkeeping give
the cart force ``F = V_s + (m_AMD + dm) a1`` (relative acceleration ``(V_s +
dm a1) / m_AMD``); the force is fed forward as a voltage with back-EMF and
Coulomb friction compensated (:func:`rths_runtime.rig.drive.drive_voltage`),
and a weak position loop on the washed-out double integral keeps the cart
centred.  Timing and derivations: ``docs/rths-loops.md``.  Standard library
only.

:meth:`Realization2Step.step` is written once, for a reader, with the blocks
of :mod:`rths_runtime.dsp`; what runs in the loop is the straight-line form
:func:`rths_runtime.dsp.unroll.unroll` generates from that same method with
the bundle's coefficients (``Realization2Step(bundle).source`` prints it),
under a quarter of the plain step's cost, and equal to it sample by sample.
"""

from __future__ import annotations

import types

from rths_runtime.dsp.sos import SosFilter
from rths_runtime.dsp.statespace import DiscreteModel
from rths_runtime.dsp.unroll import unroll
from rths_runtime.errors import TestError
from rths_runtime.rig.drive import V_SMOOTH, drive_voltage

__all__ = ["Realization2Step"]

#: A compensator role the bundle leaves empty: the identity section.
_IDENTITY = [[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]]
#: A bundle without ``cart.force_loop``: the force loop's filters output 0 (feed-forward only).
_ZERO = [[0.0, 0.0, 0.0, 1.0, 0.0, 0.0]]


def _lag_weights(samples):
    """Linear-interpolation weights of ``x_k, x_{k-1}, x_{k-2}`` for a delay of ``samples`` (0 to 2)."""
    n = min(int(samples), 1)
    frac = samples - n
    w = [0.0, 0.0, 0.0]
    w[n] += 1.0 - frac
    w[n + 1] += frac
    return {"lag0": w[0], "lag1": w[1], "lag2": w[2]}


class Realization2Step:
    """One sample of Realization 2: measured ``a1`` in, cart reference and feed-forward voltage out.

    Parameters
    ----------
    bundle : TestBundle
        Realization-2 bundle.
    unrolled : bool
        Run the straight-line form generated from :meth:`step` (default);
        False keeps the plain method.  The generated text is :attr:`source`
        (None for the plain method).

    Notes
    -----
    Per sample (:meth:`step`): the reading is divided by the accelerometer's
    identified sensitivity (``parameters.sensor_gain``, 1 if absent), then
    ``a1n = K_n(a1)`` feeds the numerical top
    story, whose shear ``V_s`` is predicted at the force's application time
    (row ``Vs_cmd``); ``a1m = K_m(a1)`` (mass-path compensator, bounded
    high-frequency gain); a role without a compensator is the identity.  The
    relative acceleration the mass bookkeeping asks for, ``a_rel = (V_s + dm
    a1m) / m_AMD``, goes through the drift filter ``D(s)`` of the bundle's
    ``cart.drift`` (by default ``1 - (21 w^5 s^2 + 7 w^6 s + w^7) / (s +
    w)^7``, ``w = 2 pi washout_hz``), whose outputs are the cart's relative
    position ``x_ref = D a_rel / s^2``, velocity ``v_ref`` and acceleration
    ``a_w = D a_rel``; ``D - 1`` is fifth order in ``w / omega`` inside the
    band (a first- or second-order washout would add a lead of about ``2 w /
    omega``), and ``x_ref`` has a zero at ``s = 0``: a constant bias in
    ``a_rel`` leaves no cart offset.  The cart force ``F = m_AMD (a1m + a_w)`` (in the band
    ``V_s + (m_AMD + dm) a1m``) is fed forward as ``(F + beta v + F_c tanh(v /
    v_s)) / alpha`` volts, ``v`` the measured cart velocity (``cart.velocity
    = "encoder"``: the back-EMF and viscous damping, ten times the story's
    own, are cancelled where they act) or the planned ``v_ref``
    ("command"); the rig's position loop keeps the cart on ``x_ref``.

    With the bundle's ``cart.force_loop`` the force the cart applies is
    measured and tracked (an inner loop around the feed-forward): the cart's
    accelerometer gives ``m_AMD a_c``, the force on the floor whatever the
    drive; the force asked for is ``F_cmd = F + alpha u_PD`` (the rig's PD in
    newtons, computed as the rig computes it); ``e = H_d(z) z^-1 F_cmd -
    m_AMD a_c`` compares the reading that force should give (the reference
    sections ``H_d``, fed the previous sample's ``F_cmd``: latch, hold and
    accelerometer) with the reading, and the controller's correction
    ``F_corr = C(z) e`` is added to ``F`` before the voltage is computed
    (``rths_design.compensation.force_loop``).  The position the rig's PD
    follows is then the drift filter's ``x`` (``x_plan``) delayed by the
    loop's ``position_lag`` (the latch and hold: the cart is where the plan
    puts it only once the force has acted; without the lag the PD fights
    that delay with a force in phase with ``F``, a mass error on the floor).
    Attributes after a step
    (SI): ``a1n``, ``a1m``, ``a2``, ``Vs``, ``force``, ``a_rel``,
    ``v_rel``, ``x_ref``, ``x_plan``, ``volts``, ``energy``, ``f_cmd``, ``f_corr``,
    ``f_meas`` (``m_AMD a_c``), ``f_expected`` (N).
    """

    def __init__(self, bundle, unrolled=True):
        if bundle.realization != 2:
            raise TestError(f"{bundle.source}: is a Realization {bundle.realization} bundle, not 2")
        p, cart = bundle.parameters, bundle.cart
        self.model = bundle.model()
        self.drift = DiscreteModel(cart["drift"])
        self.num_comp = bundle.make_filter("floor1_acc") or SosFilter(_IDENTITY)
        self.mass_comp = bundle.make_filter("mass") or SosFilter(_IDENTITY)
        loop = cart.get("force_loop")
        self.force_ref = SosFilter(loop["reference"] if loop else _ZERO)
        self.force_comp = SosFilter(loop["controller"] if loop else _ZERO)
        for name in ("Vs_cmd", "floor2_acc", "u", "w"):
            self.model.row(name)  # refused here, not at the first sample
        for name in ("x", "v", "a"):
            self.drift.row(name)
        constants = {
            "m2": float(p["m2"]),
            # the floor-1 accelerometer's identified sensitivity (1: nominal)
            "inv_gain": 1.0 / float(p.get("sensor_gain", 1.0)),
            "m_amd": float(p["m_amd"]),
            "dm": float(p["dm"]),
            "k2": float(bundle.document["numerical"]["stories"]["stiffness"][0]),
            "alpha": float(cart["force_per_volt"]),
            "damping": float(cart["damping"]),
            "coulomb": float(cart["coulomb"]),
            "v_smooth": float(cart["v_smooth"]) or V_SMOOTH,
            "use_encoder": cart.get("velocity", "command") == "encoder",
            "force_loop": loop is not None,
            # the position reference the rig's PD follows, delayed by the force's latch and hold (force loop)
            **_lag_weights(float(loop.get("position_lag", 0.0)) * float(bundle.fs) if loop else 0.0),
            "fs": float(bundle.fs),
            "cart_kp": float(cart["cart_kp"]),
            "cart_kd": float(cart["cart_kd"]),
        }
        for name, value in constants.items():
            setattr(self, name, value)
        self.a1n = self.a1m = self.a2 = self.Vs = self.force = self.a_rel = 0.0
        self.v_rel = self.x_ref = self.volts = self.energy = 0.0
        self.f_cmd = self.f_corr = self.f_meas = self.f_expected = 0.0
        self.x_plan = self.x_plan1 = self.x_plan2 = 0.0
        self.source = None
        if unrolled:
            blocks = {"model": self.model, "drift": self.drift, "num_comp": self.num_comp,
                      "mass_comp": self.mass_comp, "force_ref": self.force_ref, "force_comp": self.force_comp}
            try:
                fast, self.source = unroll(Realization2Step.step, blocks, constants)
            except OSError:  # no source file to read (a frozen install): the plain step, same results
                return
            self.step = types.MethodType(fast, self)

    def step(self, a1, v_cart=0.0, x_cart=0.0, a_cart=0.0):
        """Advance one sample.

        Parameters
        ----------
        a1 : float
            Measured floor-1 absolute acceleration, m/s^2.
        v_cart : float
            Measured cart velocity relative to the floor (the rig's filtered
            encoder difference), m/s; used for the back-EMF and friction
            compensation when the bundle's ``cart.velocity`` is "encoder",
            and by the force loop's copy of the rig's PD.
        x_cart : float
            Measured cart position relative to the floor, m (force loop).
        a_cart : float
            Measured cart absolute acceleration (``cart1_acc``), m/s^2
            (force loop; not read without one).

        Returns
        -------
        tuple of float
            ``(x_ref, volts)``: cart position reference relative to the floor
            (m) and feed-forward voltage (V).
        """
        a1 = a1 * self.inv_gain
        a1n = self.num_comp.step(a1)
        a1m = self.mass_comp.step(a1)
        self.model.advance(a1n)
        vs = self.model.output("Vs_cmd")
        a_rel = (vs + self.dm * a1m) / self.m_amd
        self.drift.advance(a_rel)
        x_plan = self.drift.output("x")
        v_rel = self.drift.output("v")
        force = self.m_amd * (a1m + self.drift.output("a"))
        v = v_cart if self.use_encoder else v_rel
        if self.force_loop:
            # where the cart is when the force of this plan has acted (the loop's latch and hold later)
            x_ref = self.lag0 * x_plan + self.lag1 * self.x_plan1 + self.lag2 * self.x_plan2
            self.x_plan2 = self.x_plan1
            self.x_plan1 = x_plan
            # the force applied (m_AMD a_c) against the reading the force asked for should give
            f_meas = self.m_amd * a_cart
            f_expected = self.force_ref.step(self.f_cmd)
            f_corr = self.force_comp.step(f_expected - f_meas)
        else:
            x_ref = x_plan
            f_meas = f_expected = f_corr = 0.0
        u_pd = self.cart_kp * (x_ref - x_cart) + self.cart_kd * ((x_ref - self.x_ref) * self.fs - v_cart)
        f_cmd = force + self.alpha * u_pd
        volts = drive_voltage(force + f_corr, v, self.alpha, self.damping, self.coulomb, self.v_smooth)
        uu = self.model.output("u")
        ww = self.model.output("w")
        self.a2 = self.model.output("floor2_acc")
        self.energy = 0.5 * (self.k2 * uu * uu + self.m2 * ww * ww)
        self.a1n = a1n
        self.a1m = a1m
        self.Vs = vs
        self.force = force
        self.a_rel = a_rel
        self.v_rel = v_rel
        self.x_ref = x_ref
        self.x_plan = x_plan
        self.volts = volts
        self.f_cmd = f_cmd
        self.f_corr = f_corr
        self.f_meas = f_meas
        self.f_expected = f_expected
        return x_ref, volts
