"""The twin's amplifiers: the table's current amplifier and the carts' VoltPAQ.

AO0 commands the table amplifier's current ``i = TABLE_AMP_GAIN * V``
(saturating at the peak current), force ``screw_efficiency * force_per_amp *
i``.  AO1/AO2 command the VoltPAQ (gain, saturation), motor force ``Kg Kt /
(Rm r) (V - Kg Km q' / r)`` on the cart and its opposite on the floor; the
back-EMF term ``-Kg^2 Kt Km / (Rm r^2) q'`` is linear and lives in the plant's
state matrix (:mod:`rths_runtime.twin.model`), so the drive force computed
here is the voltage term only.  All amplifiers drive only while DO1 = 1 and no
amplifier fault is present; when they do not drive, the table current is 0
and the VoltPAQ outputs 0 V (the back-EMF still brakes a free cart).  An
amplifier fault (DI3 = 1) is either injected or latched when the table current
demand stays at or beyond the peak (the amplifier in current limit) for
``amp_fault_hold`` seconds; a latched fault clears when DO1 is cycled 0 -> 1.
"""

from __future__ import annotations

from .. import rig

__all__ = ["Amplifiers"]


class Amplifiers:
    """The table and cart amplifiers of one twin card, with the enable line and the fault latch.

    Parameters
    ----------
    params : TwinParams
        The card's (varied) parameters.
    free_carts : sequence of str
        The configuration's free carts (``"cart1"``...), in the plant's input order.

    Attributes
    ----------
    enabled : bool
        The amplifiers drive (DO1 = 1 and no fault).
    latched, injected : bool
        Amplifier fault latched by the current-limit hold / injected.
    sat_time : float
        How long the table current demand has been at or beyond the peak, s.
    drive : list of float
        Drive forces from the latched outputs (N): the table's, then each free
        cart's voltage term (the plant's input order).
    """

    def __init__(self, params, free_carts):
        self.params = params
        self.free_carts = tuple(free_carts)
        self.enabled = False
        self.latched = False
        self.injected = False
        self.sat_time = 0.0
        self.drive = []

    @property
    def fault(self):
        """Whether the amplifier fault line (DI3) is active."""
        return self.latched or self.injected

    def table_current(self, volts, enabled):
        """Table amplifier current for an AO0 value.

        Parameters
        ----------
        volts : float
            AO0, V.
        enabled : bool
            Whether the amplifier drives.

        Returns
        -------
        float
            A, saturated at the peak current (0 when not enabled).
        """
        p = self.params
        if not enabled:
            return 0.0
        return max(-p.amp_peak_current, min(p.amp_peak_current, p.amp_gain * volts))

    def table_force(self, volts, enabled):
        """Table motor force on the stage (N) for AO0 ``volts`` (V), zero unless ``enabled``."""
        p = self.params
        return p.screw_efficiency * p.force_per_amp * self.table_current(volts, enabled)

    def cart_volts(self, volts, enabled):
        """VoltPAQ output voltage for a cart's AO value.

        Parameters
        ----------
        volts : float
            AO1 or AO2, V.
        enabled : bool
            Whether the amplifier drives.

        Returns
        -------
        float
            V at the motor, saturated (0 when not enabled).
        """
        p = self.params
        if not enabled:
            return 0.0
        return max(-p.cart_amp_limit, min(p.cart_amp_limit, p.cart_amp_gain * volts))

    def forces(self, ao, enabled):
        """Drive forces for the AO values ``ao`` (AO0, AO1, AO2...).

        Parameters
        ----------
        ao : sequence of float
            AO values, V, indexed by channel.
        enabled : bool
            Whether the amplifiers drive.

        Returns
        -------
        list of float
            N, in the plant's input order (table, free carts).
        """
        drive = [self.table_force(ao[rig.AO_TABLE], enabled)]
        for cart in self.free_carts:
            drive.append(self.params.cart_force_per_volt * self.cart_volts(ao[int(cart[-1])], enabled))
        return drive

    def update(self, ao, do_enable):
        """Set :attr:`enabled` and :attr:`drive` from the latched outputs.

        Parameters
        ----------
        ao : sequence of float
            Latched AO values, V, indexed by channel.
        do_enable : int
            Latched DO1 (amplifier enable), 0/1.
        """
        self.enabled = do_enable == 1 and not (self.latched or self.injected)
        self.drive = self.forces(ao, self.enabled)

    def clear_latch(self):
        """DO1 rose 0 -> 1: clear a latched fault and the saturation timer."""
        self.latched = False
        self.sat_time = 0.0

    def hold_check(self, ao_table, period):
        """Count the time the table current demand sits at the peak; latch a fault when too long.

        Parameters
        ----------
        ao_table : float
            Latched AO0, V.
        period : float
            Time since the last check, s (one sample).

        Returns
        -------
        bool
            True when a fault was just latched (the caller then calls :meth:`update`).
        """
        p = self.params
        if self.enabled and abs(p.amp_gain * ao_table) >= p.amp_peak_current:
            self.sat_time += period
            if self.sat_time >= p.amp_fault_hold:
                self.latched = True
                return True
        else:
            self.sat_time = 0.0
        return False

    def signals(self, ao, cart_vel):
        """The amplifiers' true outputs, for ``TwinCard.truth``.

        Parameters
        ----------
        ao : sequence of float
            Latched AO values, V, indexed by channel.
        cart_vel : dict of str to float
            Velocity of each free cart relative to its floor, m/s.

        Returns
        -------
        dict of str to float
            ``table_current`` (A), ``table_force`` (N, on the stage) and for
            ``cart1``/``cart2``: ``_voltage`` (V, amplifier output),
            ``_current`` (A), ``_force`` (N, motor force on the cart, its
            opposite on the floor); 0 for a cart that is not free.
        """
        p = self.params
        out = {"table_current": self.table_current(ao[rig.AO_TABLE], self.enabled)}
        out["table_force"] = p.screw_efficiency * p.force_per_amp * out["table_current"]
        for cart in ("cart1", "cart2"):
            if cart in self.free_carts:
                volts = self.cart_volts(ao[int(cart[-1])], self.enabled)
                emf = p.cart_emf_per_speed * cart_vel[cart]
                out[f"{cart}_voltage"] = volts
                out[f"{cart}_current"] = (volts - emf) / p.cart_rm
                out[f"{cart}_force"] = p.cart_force_per_volt * (volts - emf)
            else:
                out[f"{cart}_voltage"] = out[f"{cart}_current"] = out[f"{cart}_force"] = 0.0
        return out
