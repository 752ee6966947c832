"""Physical parameters of the twin (:class:`TwinParams`) and their unit-to-unit variation.

All quantities are SI (kg, N/m, N s/m, N, V, A, Hz, s).  Nominal values of the
rig (stage mass, screw, motors, sensors) come from :mod:`rths_runtime.rig`;
the story units (floor plate, story stiffnesses and dampers) are *derived*
from the paper's measured frequencies and damping ratios, see
:mod:`rths_runtime.twin.structure`.

Unknown rig quantities (table friction, end-stop stiffness, screw efficiency,
sensor noise and bias) are assumptions, marked as such below and in
``docs/twin.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .. import rig
from ..errors import TwinError
from .structure import Structure, solve_story_damping, solve_story_units

__all__ = ["TwinParams", "VARIATION_WEIGHTS", "MAX_VARIATION"]

MAX_VARIATION = 0.3
"""Largest accepted ``variation``; keeps every perturbed parameter positive."""

# Relative half-range of each field per unit of ``variation``: a field f becomes
# f * (1 + w * variation * u), u ~ U[-1, 1].  Friction and damping are the least
# known, sensor gains the best calibrated.
VARIATION_WEIGHTS = {
    "plate_mass": 0.5,
    "base_mass": 0.5,
    "cart_mass": 0.2,
    "stage_mass": 0.5,
    "k1": 1.0,
    "k2": 1.0,
    "c1": 2.0,
    "c2": 2.0,
    "table_viscous": 2.0,
    "table_coulomb": 3.0,
    "cart_viscous": 2.0,
    "cart_coulomb": 3.0,
    "screw_efficiency": 0.5,
    "force_per_amp": 0.5,
    "amp_gain": 0.5,
    "cart_rm": 1.0,
    "cart_kt": 0.5,
    "cart_km": 0.5,
    "accel_gain": 0.2,
    "accel_bandwidth": 1.0,
    "cart_accel_gain": 0.2,
    "cart_accel_bandwidth": 1.0,
}
#: Fields added to :data:`VARIATION_WEIGHTS` after the others (the carts' accelerometers): drawn after them, so
#: that a seed gives every earlier field the same unit it gave before these sensors existed.
_LATER_FIELDS = ("cart_accel_bandwidth", "cart_accel_gain")


@dataclass(frozen=True)
class TwinParams:
    """Physical parameters of the simulated rig (SI units).

    Fields left ``None`` (``plate_mass``, ``k1``, ``k2``, ``c1``, ``c2``) are
    derived in ``__post_init__`` from the targets ``f_full``, ``f_top``,
    ``zeta_full1``, ``zeta_top`` and the masses ``base_mass``, ``cart_mass`` (see
    :mod:`rths_runtime.twin.structure`); give them explicitly to override.  ``dataclasses.replace``
    keeps already derived fields: use :meth:`with_targets` to change a target
    and re-derive.

    Parameters
    ----------
    f_full : tuple of float
        Target natural frequencies of the ``full`` structure (Hz).
    f_top : float
        Target natural frequency of the top story alone (Hz).
    zeta_full1 : float
        Target damping ratio of the first ``full`` mode (-).
    zeta_top : float
        Target damping ratio of the top story alone (-).
    base_mass : float
        Base plate of a story unit (kg); floor 1 carries the upper one.
    cart_mass : float
        AMD-2 cart with two added weights (kg), locked or free.
    added_mass : float
        Static mass added on floor 1 in the ``bottom`` configuration (kg).
    plate_mass, k1, k2, c1, c2 : float or None
        Floor plate (kg), story stiffnesses (N/m), story dampers (N s/m).
    stage_mass : float
        Table stage (kg).
    rotor_inertia : float
        Table motor rotor inertia (kg m^2), reflected through the screw as
        ``J (2 pi / lead)^2``; 0 by default (Quanser's stage mass is taken as
        the whole moving mass; assumption).
    screw_efficiency : float
        Ball-screw efficiency (-), assumption (typical 0.85-0.95).
    force_per_amp : float
        Ideal screw force per motor amp (N/A).
    amp_gain, amp_peak_current : float
        Table amplifier current per volt (A/V) and its saturation (A).
    amp_fault_hold : float
        Current demand held at or beyond the peak for this long (s) latches
        an amplifier fault (DI3); it clears when DO1 is cycled 0 -> 1.
    table_viscous, table_coulomb : float
        Stage friction: viscous (N s/m) and Coulomb (N); assumptions.
    table_stop_stiffness, table_stop_damping : float
        End stops beyond +/- ``rig.TABLE_STROKE`` (N/m, N s/m).
    cart_rm, cart_kt, cart_km, cart_gearbox, cart_pinion : float
        Cart DC motor: resistance (ohm), torque constant (N m/A), back-EMF
        constant (V s/rad), gear ratio (-), pinion radius (m).
    cart_viscous, cart_coulomb : float
        Cart friction relative to its floor (N s/m, N).
    cart_travel : float
        Mechanical travel between the cart end stops (m).
    cart_stop_stiffness, cart_stop_damping : float
        Cart end stops (N/m, N s/m).
    cart_amp_gain, cart_amp_limit : float
        VoltPAQ gain (V/V) and output saturation (V).
    friction_velocity : float
        Coulomb friction is ``-F_c tanh(v / friction_velocity)`` (m/s): the
        smoothing keeps the fixed-step integration stable near v = 0.
    accel_bandwidth, accel_zeta, accel_gain : tuple of float
        Accelerometers AI0, AI1, AI2: 2nd-order low-pass natural frequency
        (Hz), damping (-), and multiplier of the nominal sensitivity (-).
    accel_noise, accel_bias : tuple of float
        White noise (V rms per sample) and bias (V) of AI0, AI1, AI2;
        assumptions.
    cart_accel_bandwidth, cart_accel_zeta, cart_accel_gain, cart_accel_noise, cart_accel_bias : tuple of float
        The same for the accelerometers on cart 1 and cart 2 (AI3, AI4; the
        floors' sensor type, 1 g/V, +/-5 g), read when the cart is free.
    floor_accel_range : float
        Floor accelerometers saturate at +/- this acceleration (m/s^2).
    home_band : float
        DI0 reads 1 while ``|table_pos| < home_band`` (m).
    limit_margin : float
        DI1/DI2 read 1 beyond ``-/+ (TABLE_STROKE - limit_margin)`` (m).
    """

    f_full: tuple = (1.32, 3.58)
    f_top: float = 2.47
    zeta_full1: float = 0.012
    zeta_top: float = 0.010
    base_mass: float = 0.68
    cart_mass: float = rig.CART_MASS + 2 * rig.CART_WEIGHT_MASS
    added_mass: float = 0.0
    plate_mass: float | None = None
    k1: float | None = None
    k2: float | None = None
    c1: float | None = None
    c2: float | None = None
    stage_mass: float = rig.TABLE_STAGE_MASS
    rotor_inertia: float = 0.0
    screw_efficiency: float = 0.9
    force_per_amp: float = rig.TABLE_FORCE_PER_AMP
    amp_gain: float = rig.TABLE_AMP_GAIN
    amp_peak_current: float = rig.TABLE_AMP_PEAK_CURRENT
    amp_fault_hold: float = 1.0
    table_viscous: float = 30.0
    table_coulomb: float = 5.0
    table_stop_stiffness: float = 2.0e6
    table_stop_damping: float = 3.0e3
    cart_rm: float = rig.CART_MOTOR_RM
    cart_kt: float = rig.CART_MOTOR_KT
    cart_km: float = rig.CART_MOTOR_KT
    cart_gearbox: float = rig.CART_GEARBOX
    cart_pinion: float = rig.CART_PINION_RADIUS
    cart_viscous: float = rig.CART_VISCOUS
    cart_coulomb: float = 0.3
    cart_travel: float = rig.CART_TRAVEL
    cart_stop_stiffness: float = 2.0e4
    cart_stop_damping: float = 70.0
    cart_amp_gain: float = rig.CART_AMP_GAIN
    cart_amp_limit: float = rig.CART_AMP_LIMIT_V
    friction_velocity: float = 1.0e-3
    accel_bandwidth: tuple = (50.0, 50.0, 50.0)
    accel_zeta: tuple = (0.7, 0.7, 0.7)
    accel_gain: tuple = (1.0, 1.0, 1.0)
    accel_noise: tuple = (0.002, 0.002, 0.002)
    accel_bias: tuple = (0.003, -0.002, 0.002)
    cart_accel_bandwidth: tuple = (50.0, 50.0)
    cart_accel_zeta: tuple = (0.7, 0.7)
    cart_accel_gain: tuple = (1.0, 1.0)
    cart_accel_noise: tuple = (0.002, 0.002)
    cart_accel_bias: tuple = (-0.001, 0.0025)
    floor_accel_range: float = rig.FLOOR_ACCEL_RANGE
    home_band: float = 0.5e-3
    limit_margin: float = 2.0e-3

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, list):
                object.__setattr__(self, f.name, tuple(value))
                value = tuple(value)
            if value is None:
                continue
            items = value if isinstance(value, tuple) else (value,)
            for item in items:
                if not isinstance(item, (int, float)) or not math.isfinite(item):
                    raise TwinError(f"TwinParams.{f.name}: expected finite numbers, got {value!r}")
                if item < 0 and f.name not in ("accel_bias", "cart_accel_bias"):
                    raise TwinError(f"TwinParams.{f.name}: must be >= 0, got {value!r}")
        for name in ("accel_bandwidth", "accel_zeta", "accel_gain", "accel_noise", "accel_bias"):
            if len(getattr(self, name)) != 3:
                raise TwinError(f"TwinParams.{name}: expected 3 values (AI0, AI1, AI2)")
        for name in ("cart_accel_bandwidth", "cart_accel_zeta", "cart_accel_gain", "cart_accel_noise",
                     "cart_accel_bias"):
            if len(getattr(self, name)) != 2:
                raise TwinError(f"TwinParams.{name}: expected 2 values (AI3 on cart 1, AI4 on cart 2)")
        if len(self.f_full) != 2:
            raise TwinError(f"TwinParams.f_full: expected 2 frequencies, got {self.f_full!r}")
        if self.plate_mass is None or self.k1 is None or self.k2 is None:
            p, k1, k2 = solve_story_units(self.f_full, self.f_top, self.base_mass, self.cart_mass)
            object.__setattr__(self, "plate_mass", p if self.plate_mass is None else self.plate_mass)
            object.__setattr__(self, "k1", k1 if self.k1 is None else self.k1)
            object.__setattr__(self, "k2", k2 if self.k2 is None else self.k2)
        if self.c1 is None or self.c2 is None:
            m1, m2 = self.full_floor_masses()
            c1, c2 = solve_story_damping(m1, m2, self.k1, self.k2, self.zeta_full1, self.zeta_top)
            object.__setattr__(self, "c1", c1 if self.c1 is None else self.c1)
            object.__setattr__(self, "c2", c2 if self.c2 is None else self.c2)
        for name in ("plate_mass", "k1", "k2", "stage_mass", "cart_mass", "cart_rm", "cart_pinion",
                     "friction_velocity", "cart_travel"):
            if getattr(self, name) <= 0:
                raise TwinError(f"TwinParams.{name}: must be > 0, got {getattr(self, name)!r}")
        if min(self.accel_bandwidth) <= 0 or min(self.accel_zeta) <= 0:
            raise TwinError("TwinParams.accel_bandwidth / accel_zeta: must be > 0")
        if min(self.cart_accel_bandwidth) <= 0 or min(self.cart_accel_zeta) <= 0:
            raise TwinError("TwinParams.cart_accel_bandwidth / cart_accel_zeta: must be > 0")

    # --- derived quantities -------------------------------------------------
    def accelerometer(self, ch):
        """The accelerometer on AI channel ``ch`` (0 table, 1-2 floors, 3-4 carts).

        Parameters
        ----------
        ch : int
            AI channel, 0..4.

        Returns
        -------
        tuple of float
            ``(bandwidth Hz, zeta, gain multiplier, noise V rms, bias V)``.
        """
        if 0 <= ch <= 2:
            return (self.accel_bandwidth[ch], self.accel_zeta[ch], self.accel_gain[ch], self.accel_noise[ch],
                    self.accel_bias[ch])
        if ch in (3, 4):
            i = ch - 3
            return (self.cart_accel_bandwidth[i], self.cart_accel_zeta[i], self.cart_accel_gain[i],
                    self.cart_accel_noise[i], self.cart_accel_bias[i])
        raise TwinError(f"accelerometer: no accelerometer on AI{ch} (AI0-AI4)")

    def with_targets(self, **changes):
        """Copy with ``changes`` applied and the story units re-derived.

        Parameters
        ----------
        **changes
            Field values to change (for example ``f_top=2.5``).

        Returns
        -------
        TwinParams
        """
        derived = {"plate_mass": None, "k1": None, "k2": None, "c1": None, "c2": None}
        derived.update(changes)
        return dataclasses.replace(self, **derived)

    def full_floor_masses(self):
        """Floor masses of the ``full`` configuration, carts locked (kg).

        Returns
        -------
        tuple of float
            ``(m1, m2) = (p + m_c + m_base, p + m_c)``.
        """
        m2 = self.plate_mass + self.cart_mass
        return m2 + self.base_mass, m2

    @property
    def table_moving_mass(self):
        """Stage plus reflected rotor inertia (kg), without riders."""
        return self.stage_mass + self.rotor_inertia * (2.0 * math.pi / rig.TABLE_SCREW_LEAD) ** 2

    @property
    def cart_force_per_volt(self):
        """Cart motor force per volt at standstill, ``Kg Kt / (Rm r)`` (N/V)."""
        return self.cart_gearbox * self.cart_kt / (self.cart_rm * self.cart_pinion)

    @property
    def cart_emf_per_speed(self):
        """Cart back-EMF per relative speed, ``Kg Km / r`` (V s/m)."""
        return self.cart_gearbox * self.cart_km / self.cart_pinion

    def structure(self, config):
        """The configuration's structure on a fixed base (see :class:`Structure`).

        Parameters
        ----------
        config : str
            One of ``rths_runtime.rig.CONFIGURATIONS``.

        Returns
        -------
        Structure
        """
        return Structure.build(self, config)

    def varied(self, variation, rng):
        """Seeded unit-to-unit perturbation of the physical parameters.

        Each field ``f`` in :data:`VARIATION_WEIGHTS` becomes
        ``f * (1 + w_f * variation * u)`` with ``u ~ U[-1, 1]`` drawn from
        ``rng`` (tuples get one draw per element).  The story units are
        derived from the nominal targets first, then perturbed, so the
        frequencies move with the masses and stiffnesses.

        Parameters
        ----------
        variation : float
            Relative size, 0 <= variation <= ``MAX_VARIATION``.
        rng : numpy.random.Generator
            Source of the draws.

        Returns
        -------
        TwinParams
        """
        if not (isinstance(variation, (int, float)) and 0.0 <= variation <= MAX_VARIATION):
            raise TwinError(f"variation: expected a number in [0, {MAX_VARIATION}], got {variation!r}")
        changes = {}
        for name in sorted(VARIATION_WEIGHTS, key=lambda n: (n in _LATER_FIELDS, n)):
            weight = VARIATION_WEIGHTS[name]
            value = getattr(self, name)
            if isinstance(value, tuple):
                draws = rng.uniform(-1.0, 1.0, size=len(value))
                changes[name] = tuple(float(v * (1.0 + weight * variation * d)) for v, d in zip(value, draws))
            else:
                changes[name] = float(value * (1.0 + weight * variation * rng.uniform(-1.0, 1.0)))
        return dataclasses.replace(self, **changes)
