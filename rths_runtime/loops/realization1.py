"""Realization 1 (paper sect. 6.3.4, twin ``top``): the measured top floor drives the numerical bottom story.

The measured top-floor absolute acceleration gives ``V_s = m2 a2``; the
numerical bottom story ``m1 x1'' + c1 x1' + k1 x1 = -m1 xg'' - V_s`` (the top
story pulls floor 1 with ``+k2 (x2 - x1) + c2 (v2 - v1) = -m2 a2``, so ``V_s``
enters with a minus sign; the paper's ``+1/m1`` holds only with the opposite
sign of ``V_s``) is advanced one sample; the table is sent ``x1 + x_g``.

Timing: a measured signal read at sample ``k`` shows the true signal at
``t_k - tau_s`` (sensor delay); the numerical model holds its inputs over each
sample, so its state after the update at ``k`` represents true time ``t_k +
T/2 - tau_s``.  The outputs needed at other times are *predicted* with the
model itself (prediction rows computed by the design side): the command at
``t_k + tau_a`` (``tau_a``: actuator delay from a command index to its
effect) and the recorded numerical signals at ``t_k``; the ground input is
taken at ``t_k - tau_s`` so that both of the model's inputs refer to the same
time.  Derivations: ``docs/rths-loops.md``.  Standard library only.
"""

from __future__ import annotations

from rths_runtime.dsp.statespace import row_value
from rths_runtime.errors import TestError

__all__ = ["Realization1Step"]


class Realization1Step:
    """One sample of Realization 1: measured ``a2`` in, table reference out.

    Parameters
    ----------
    bundle : TestBundle
        Realization-1 bundle.

    Notes
    -----
    Per sample (``step``): ``a2c = K_s(a2 / g)`` (``g`` the accelerometer's
    identified sensitivity ``parameters.sensor_gain``, 1 if absent; ``K_s`` the
    sensor compensator, identity if none), ``V_s = m2 a2c``; the model input is ``[xg''(t_k - tau_s),
    V_s]``; after the update the table reference is ``x_g(t_k + tau_a) +
    x1(t_k + tau_a)``, the latter predicted by the model (row ``x_cmd``), then
    the table compensator ``K_t`` if the bundle has one.  Attributes after a
    step hold the numerical signals of that sample (SI): ``x1``, ``v1``, ``a1``
    (absolute, at ``t_k``), ``Vs``, ``a2c``, ``ref``, ``energy`` (J).
    """

    __slots__ = ("model", "m2", "m1", "k1", "inv_gain", "sensor", "table", "x1", "v1", "a1", "Vs", "a2c", "ref", "energy",
                 "acc_ff", "_x_cmd", "_xdd_cmd", "_a1", "_x", "_v")

    def __init__(self, bundle):
        if bundle.realization != 1:
            raise TestError(f"{bundle.source}: is a Realization {bundle.realization} bundle, not 1")
        self.model = bundle.model()
        self.m2 = float(bundle.parameters["m2"])
        self.m1 = float(bundle.parameters["m1"])
        self.k1 = float(bundle.document["numerical"]["stories"]["stiffness"][0])
        # the floor-2 accelerometer's identified sensitivity (1: nominal)
        self.inv_gain = 1.0 / float(bundle.parameters.get("sensor_gain", 1.0))
        self.sensor = bundle.make_filter("floor2_acc")
        self.table = bundle.make_filter("table")
        self.acc_ff = float(bundle.parameters.get("table_acc_ff", 0.0))
        self._x_cmd = self.model.row("x_cmd")
        self._xdd_cmd = self.model.row("xdd_cmd")
        self._a1 = self.model.row("floor1_acc")
        self._x = self.model.row("x")
        self._v = self.model.row("v")
        self.x1 = self.v1 = self.a1 = self.Vs = self.a2c = self.ref = self.energy = 0.0

    def step(self, a2, ag, xg_ahead, ag_ahead=0.0):
        """Advance one sample.

        Parameters
        ----------
        a2 : float
            Measured top-floor absolute acceleration, m/s^2.
        ag : float
            Ground acceleration at ``t_k - tau_s``, m/s^2.
        xg_ahead : float
            Ground displacement at ``t_k + tau_a``, m.
        ag_ahead : float
            Ground acceleration at ``t_k + tau_a``, m/s^2 (for the table's
            acceleration feed-forward ``- g (x_g'' + x1'')``).

        Returns
        -------
        float
            Table position reference, m.
        """
        a2 = a2 * self.inv_gain
        a2c = self.sensor.step(a2) if self.sensor is not None else a2
        vs = self.m2 * a2c
        model = self.model
        u = model.u
        u[0] = ag
        u[1] = vs
        model.advance()
        z = model.z
        c, d = self._x_cmd
        ref = xg_ahead + row_value(c, z, d, u)
        if self.acc_ff:
            c, d = self._xdd_cmd
            ref -= self.acc_ff * (ag_ahead + row_value(c, z, d, u))
        if self.table is not None:
            ref = self.table.step(ref)
        c, d = self._a1
        self.a1 = row_value(c, z, d, u)
        c, d = self._x
        x1 = self.x1 = row_value(c, z, d, u)
        c, d = self._v
        v1 = self.v1 = row_value(c, z, d, u)
        self.Vs = vs
        self.a2c = a2c
        self.ref = ref
        self.energy = 0.5 * (self.m1 * v1 * v1 + self.k1 * x1 * x1)
        return ref
