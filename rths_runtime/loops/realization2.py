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
about a fifth of the plain step's cost, and equal to it sample by sample.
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
    Per sample (:meth:`step`): ``a1n = K_n(a1)`` feeds the numerical top
    story, whose shear ``V_s`` is predicted at the force's application time
    (row ``Vs_cmd``); ``a1m = K_m(a1)`` (mass-path compensator, bounded
    high-frequency gain); a role without a compensator is the identity.  The
    relative acceleration the mass bookkeeping asks for, ``a_rel = (V_s + dm
    a1m) / m_AMD``, goes through the drift filter ``D(s) = s^2 (s^2 + 4 w s +
    6 w^2) / (s + w)^4`` (``w = 2 pi washout_hz``), whose outputs are the
    cart's relative position ``x_ref = D a_rel / s^2``, velocity ``v_ref`` and
    acceleration ``a_w = D a_rel``; ``D - 1 = -(4 w^3 s + w^4) / (s + w)^4`` is
    third order in ``w / omega`` inside the band, so the drift control adds no
    damping there (a first- or second-order washout would add a lead of about
    ``2 w / omega``), while a constant bias in ``a_rel`` only offsets the cart
    by ``6 b / w^2``.  The cart force ``F = m_AMD (a1m + a_w)`` (in the band
    ``V_s + (m_AMD + dm) a1m``) is fed forward as ``(F + beta v + F_c tanh(v /
    v_s)) / alpha`` volts, ``v`` the measured cart velocity (``cart.velocity
    = "encoder"``: the back-EMF and viscous damping, ten times the story's
    own, are cancelled where they act) or the planned ``v_ref``
    ("command"); the rig's position loop keeps the cart on ``x_ref``.
    Attributes after a step (SI): ``a1n``, ``a1m``, ``a2``, ``Vs``,
    ``force``, ``a_rel``, ``v_rel``, ``x_ref``, ``volts``, ``energy``.
    """

    def __init__(self, bundle, unrolled=True):
        if bundle.realization != 2:
            raise TestError(f"{bundle.source}: is a Realization {bundle.realization} bundle, not 2")
        p, cart = bundle.parameters, bundle.cart
        self.model = bundle.model()
        self.drift = DiscreteModel(cart["drift"])
        self.num_comp = bundle.make_filter("floor1_acc") or SosFilter(_IDENTITY)
        self.mass_comp = bundle.make_filter("mass") or SosFilter(_IDENTITY)
        for name in ("Vs_cmd", "floor2_acc", "u", "w"):
            self.model.row(name)  # refused here, not at the first sample
        for name in ("x", "v", "a"):
            self.drift.row(name)
        constants = {
            "m2": float(p["m2"]),
            "m_amd": float(p["m_amd"]),
            "dm": float(p["dm"]),
            "k2": float(bundle.document["numerical"]["stories"]["stiffness"][0]),
            "alpha": float(cart["force_per_volt"]),
            "damping": float(cart["damping"]),
            "coulomb": float(cart["coulomb"]),
            "v_smooth": float(cart["v_smooth"]) or V_SMOOTH,
            "use_encoder": cart.get("velocity", "command") == "encoder",
        }
        for name, value in constants.items():
            setattr(self, name, value)
        self.a1n = self.a1m = self.a2 = self.Vs = self.force = self.a_rel = 0.0
        self.v_rel = self.x_ref = self.volts = self.energy = 0.0
        self.source = None
        if unrolled:
            blocks = {"model": self.model, "drift": self.drift, "num_comp": self.num_comp,
                      "mass_comp": self.mass_comp}
            try:
                fast, self.source = unroll(Realization2Step.step, blocks, constants)
            except OSError:  # no source file to read (a frozen install): the plain step, same results
                return
            self.step = types.MethodType(fast, self)

    def step(self, a1, v_cart=0.0):
        """Advance one sample.

        Parameters
        ----------
        a1 : float
            Measured floor-1 absolute acceleration, m/s^2.
        v_cart : float
            Measured cart velocity relative to the floor (the rig's filtered
            encoder difference), m/s; used for the back-EMF and friction
            compensation when the bundle's ``cart.velocity`` is "encoder".

        Returns
        -------
        tuple of float
            ``(x_ref, volts)``: cart position reference relative to the floor
            (m) and feed-forward voltage (V).
        """
        a1n = self.num_comp.step(a1)
        a1m = self.mass_comp.step(a1)
        self.model.advance(a1n)
        vs = self.model.output("Vs_cmd")
        a_rel = (vs + self.dm * a1m) / self.m_amd
        self.drift.advance(a_rel)
        x_ref = self.drift.output("x")
        v_rel = self.drift.output("v")
        force = self.m_amd * (a1m + self.drift.output("a"))
        v = v_cart if self.use_encoder else v_rel
        volts = drive_voltage(force, v, self.alpha, self.damping, self.coulomb, self.v_smooth)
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
        self.volts = volts
        return x_ref, volts
