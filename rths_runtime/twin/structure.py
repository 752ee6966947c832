"""The structure of the twin: story-unit derivation, mechanics of each configuration, modes.

All quantities are SI.  :func:`assemble_mechanics` builds the rig's mass,
damping and stiffness matrices (table stage plus the configuration's floors
and free carts); :class:`Structure` is the same on a fixed base and
:meth:`Structure.modes` its complex eigen-analysis; :func:`solve_story_units`
and :func:`solve_story_damping` derive the story units that
:class:`~rths_runtime.twin.params.TwinParams` leaves ``None``.

Derivation of the story units
-----------------------------
Two identical story units (base plate ``m_base``, columns, floor plate ``p``)
are stacked; a cart ``m_c`` is locked on each floor and floor 1 also carries
the upper unit's base.  So ``m2 = p + m_c`` and ``m1 = p + m_c + m_base``.
With ``a = k1/m1``, ``b = k2/m2`` and ``mu = m2/m1``, the eigenvalues of
``M^-1 K`` of the two-story shear building satisfy

    w1^2 w2^2 = a b,        w1^2 + w2^2 = a + b (1 + mu).

The top story alone on the table has ``w_top^2 = b``.  Hence, from the targets
(1.32 Hz, 3.58 Hz and 2.47 Hz in the paper), ``b = w_top^2``,
``a = w1^2 w2^2 / b`` and ``mu = (w1^2 + w2^2 - a) / b - 1`` (0.786).  From
``mu = (p + m_c) / (p + m_c + m_base)``: ``p = mu m_base / (1 - mu) - m_c``,
then ``k1 = a m1`` and ``k2 = b m2``.  With the cart carrying two weights
(``m_c = 0.65 kg``) and ``m_base = 0.68 kg`` this gives ``p = 1.853 kg``,
``k1 = 460 N/m``, ``k2 = 603 N/m``.

Damping is per story (a dashpot ``c_i`` parallel to each story's columns, as
in the paper's eq. 6.4; it is the only choice that keeps every substructuring
split exact on a moving base).  Two dashpots cannot set three damping ratios:
``c2 = 2 zeta_top sqrt(k2 m2)`` gives the top story alone 1.0 %, and ``c1`` is
solved so that the first ``full`` mode has 1.2 % (modal projection, then a few
fixed-point corrections against the exact complex eigenvalue).  The second
``full`` mode then has 1.8 %: all three inside the 1-2 % of light damping.
(Setting the ``full`` modes to 1.5 % and 1.2 % would leave the top story alone
at 0.3 %.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .. import rig
from ..errors import TwinError

__all__ = ["Structure", "Modes", "Layout", "solve_story_units", "solve_story_damping", "assemble_mechanics",
           "config_layout"]


def solve_story_units(f_full, f_top, base_mass, cart_mass):
    """Floor plate and story stiffnesses from the target frequencies.

    Parameters
    ----------
    f_full : tuple of float
        ``full`` natural frequencies (Hz), ascending.
    f_top : float
        Top story alone (Hz).
    base_mass, cart_mass : float
        Story-unit base plate and locked cart (kg).

    Returns
    -------
    tuple of float
        ``(p, k1, k2)``: floor plate (kg), stiffnesses (N/m).

    Notes
    -----
    See the module docstring: ``b = w_top^2``, ``a = w1^2 w2^2 / b``,
    ``mu = (w1^2 + w2^2 - a)/b - 1``, ``p = mu m_base/(1 - mu) - m_c``.
    """
    w1s, w2s = ((2.0 * math.pi * f) ** 2 for f in f_full)
    b = (2.0 * math.pi * f_top) ** 2
    a = w1s * w2s / b
    mu = (w1s + w2s - a) / b - 1.0
    if not 0.0 < mu < 1.0:
        raise TwinError(
            f"TwinParams.f_full/f_top: targets {tuple(f_full)} Hz and {f_top} Hz need a mass ratio "
            f"m2/m1 = {mu:.3f}, which must lie in (0, 1)")
    plate = mu * base_mass / (1.0 - mu) - cart_mass
    if plate <= 0.0:
        raise TwinError(
            f"TwinParams.base_mass/cart_mass: the targets give a floor plate of {plate:.3f} kg (must be > 0)")
    m2 = plate + cart_mass
    m1 = m2 + base_mass
    return plate, a * m1, b * m2


def _two_story_matrices(m1, m2, k1, k2, c1, c2):
    mass = np.diag([m1, m2])
    stiff = np.array([[k1 + k2, -k2], [-k2, k2]])
    damp = np.array([[c1 + c2, -c2], [-c2, c2]])
    return mass, damp, stiff


def solve_story_damping(m1, m2, k1, k2, zeta_full1, zeta_top, iterations=4):
    """Story dampers ``(c1, c2)`` from the damping of the first ``full`` mode and of the top story.

    Parameters
    ----------
    m1, m2 : float
        ``full`` floor masses (kg); ``m2`` is also the top story's floor alone.
    k1, k2 : float
        Story stiffnesses (N/m).
    zeta_full1 : float
        Damping ratio of the first ``full`` mode (-).
    zeta_top : float
        Damping ratio of the top story alone on a fixed base (-).
    iterations : int
        Fixed-point corrections of ``c1`` against the exact complex eigenvalue.

    Returns
    -------
    tuple of float
        ``(c1, c2)`` in N s/m.

    Notes
    -----
    ``c2 = 2 zeta_top sqrt(k2 m2)`` exactly (one degree of freedom).  ``c1``
    starts from the modal projection ``zeta_1 = (c1 phi_11^2 + c2 (phi_21 -
    phi_11)^2) / (2 w_1 phi_1' M phi_1)`` and is corrected with the exact
    damped eigenvalue.  The second ``full`` mode's damping follows (1.8 % with
    the defaults): per-story dashpots have only two parameters for three
    damping ratios, and they are kept because they are the paper's model
    (eq. 6.4) and make every substructuring split exact.
    """
    c2 = 2.0 * zeta_top * math.sqrt(k2 * m2)
    mass, _, stiff = _two_story_matrices(m1, m2, k1, k2, 0.0, 0.0)
    w2, phi = np.linalg.eig(np.linalg.solve(mass, stiff))
    i = int(np.argmin(w2.real))
    w1, phi1 = math.sqrt(w2.real[i]), phi.real[:, i]
    modal_mass = float(phi1 @ mass @ phi1)
    aim = zeta_full1
    c1 = 0.0
    for _ in range(iterations + 1):
        c1 = (2.0 * w1 * modal_mass * aim - c2 * (phi1[1] - phi1[0]) ** 2) / phi1[0] ** 2
        if c1 < 0:
            raise TwinError(
                f"TwinParams.zeta_full1/zeta_top: {zeta_full1} and {zeta_top} need a negative story damper c1")
        _, damp, _ = _two_story_matrices(m1, m2, k1, k2, c1, c2)
        achieved = Structure(("floor1", "floor2"), mass, damp, stiff, "full").modes().damping[0]
        aim += zeta_full1 - achieved
    return float(c1), float(c2)


@dataclass(frozen=True)
class Modes:
    """Modal properties from the complex eigen-analysis of a structure.

    Attributes
    ----------
    frequencies : numpy.ndarray
        Natural frequencies ``|lambda| / 2 pi`` of the oscillatory modes (Hz),
        ascending.
    damping : numpy.ndarray
        Damping ratios ``-Re(lambda) / |lambda|`` (-).
    shapes : numpy.ndarray, shape (n_dof, n_modes)
        Displacement part of each eigenvector, rotated to be real where
        possible and scaled to a largest component of +1.
    undamped : numpy.ndarray
        Frequencies of ``M^-1 K`` without damping (Hz), ascending, zero
        frequencies (free carts) excluded.
    real_poles : numpy.ndarray
        Non-oscillatory poles (1/s), e.g. a free cart's relative motion.
    dofs : tuple of str
        Names of the degrees of freedom (rows of ``shapes``).
    """

    frequencies: np.ndarray
    damping: np.ndarray
    shapes: np.ndarray
    undamped: np.ndarray
    real_poles: np.ndarray
    dofs: tuple


@dataclass(frozen=True)
class Structure:
    """Mass, damping and stiffness of a configuration's structure on a fixed base.

    The table is held fixed (the base).  Floors are absolute coordinates
    (equal to relative ones on a fixed base); a free cart is a coordinate
    relative to its floor, its damping the viscous friction plus the motor's
    back-EMF through the VoltPAQ (``Kg^2 Kt Km / (Rm r^2)``), with no
    stiffness; a locked cart is part of its floor's mass.

    Attributes
    ----------
    dofs : tuple of str
        ``"floor1"``, ``"floor2"``, ``"cart1"`` in that order, as present.
    M, C, K : numpy.ndarray
        Mass (kg), damping (N s/m), stiffness (N/m) matrices.
    config : str
        The configuration.
    """

    dofs: tuple
    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    config: str

    @classmethod
    def build(cls, params, config):
        """Assemble the structure of ``config`` from ``params``.

        It is the rig's mechanical model (:func:`assemble_mechanics`) with the
        table row and column removed, so the two can never disagree.

        Parameters
        ----------
        params : TwinParams
        config : str
            One of ``rths_runtime.rig.CONFIGURATIONS``.

        Returns
        -------
        Structure
        """
        dofs, mass, damp, stiff = assemble_mechanics(params, config)
        return cls(tuple(dofs[1:]), mass[1:, 1:], damp[1:, 1:], stiff[1:, 1:], config)

    def modes(self):
        """Complex eigen-analysis of ``M q'' + C q' + K q = 0``.

        Returns
        -------
        Modes
        """
        n = len(self.dofs)
        if n == 0:
            empty = np.zeros(0)
            return Modes(empty, empty, np.zeros((0, 0)), empty, empty, self.dofs)
        minv = np.linalg.inv(self.M)
        a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ self.K, -minv @ self.C]])
        lam, vec = np.linalg.eig(a)
        osc = np.flatnonzero(lam.imag > 1e-9)
        osc = osc[np.argsort(np.abs(lam[osc]))]
        shapes = np.zeros((n, osc.size))
        for j, i in enumerate(osc):
            v = vec[:n, i]
            v = v * np.exp(-1j * np.angle(v[np.argmax(np.abs(v))]))
            shapes[:, j] = v.real / np.max(np.abs(v.real))
        real = np.sort(lam[np.abs(lam.imag) <= 1e-9].real)
        w2 = np.linalg.eigvals(minv @ self.K).real
        undamped = np.sort(np.sqrt(w2[w2 > 1e-12])) / (2.0 * math.pi)
        return Modes(
            frequencies=np.abs(lam[osc]) / (2.0 * math.pi),
            damping=-lam[osc].real / np.abs(lam[osc]),
            shapes=shapes,
            undamped=undamped,
            real_poles=real,
            dofs=self.dofs,
        )


@dataclass(frozen=True)
class Layout:
    """Which bodies exist in a configuration.

    Attributes
    ----------
    floors : tuple of str
        Floors present, bottom first.
    free_carts : tuple of str
        Carts free to move (relative coordinates); others are locked or absent.
    riders : bool
        Whether a story unit's base rides on the stage.
    """

    floors: tuple
    free_carts: tuple
    riders: bool


_LAYOUTS = {
    "table": Layout((), (), False),
    "full": Layout(("floor1", "floor2"), (), True),
    "top": Layout(("floor2",), (), True),
    "bottom": Layout(("floor1",), ("cart1",), True),
}


def assemble_mechanics(params, config):
    """Mass, damping and stiffness of the rig: table stage plus the configuration.

    Coordinates: ``"table"`` (stage, absolute, m), floors (absolute, m), free
    carts (relative to their floor, m).  A locked cart counts in its floor's
    mass; floor 1 carries the upper unit's base when floor 2 stands on it; in
    ``bottom`` it carries ``added_mass`` and the free cart 1.  The lower
    unit's base rides on the stage.  Generalized forces: the force on the
    stage, and for a free cart the force between cart and floor (+ on the
    cart, - on the floor), which is the generalized force of its relative
    coordinate.

    Parameters
    ----------
    params : TwinParams
    config : str
        One of ``rths_runtime.rig.CONFIGURATIONS``.

    Returns
    -------
    dofs : list of str
        ``"table"`` first, then ``"floor1"``, ``"floor2"``, ``"cart1"``,
        ``"cart2"`` as present.
    M, C, K : numpy.ndarray
        Mass (kg), damping (N s/m), stiffness (N/m).
    """
    p = params
    layout = config_layout(config)
    dofs = ["table", *layout.floors, *layout.free_carts]
    idx = {d: i for i, d in enumerate(dofs)}
    n = len(dofs)
    mass, damp, stiff = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
    mass[0, 0] = p.table_moving_mass + (p.base_mass if layout.riders else 0.0)
    damp[0, 0] = p.table_viscous
    for floor in layout.floors:
        i = idx[floor]
        cart = "cart" + floor[-1]
        body = p.plate_mass
        if cart not in layout.free_carts:
            body += p.cart_mass
        if floor == "floor1" and "floor2" in layout.floors:
            body += p.base_mass
        if floor == "floor1" and config == "bottom":
            body += p.added_mass
        mass[i, i] += body
        below = idx["floor1"] if floor == "floor2" and "floor1" in layout.floors else 0
        k, c = (p.k1, p.c1) if floor == "floor1" else (p.k2, p.c2)
        for a, b, sign in ((i, i, 1.0), (below, below, 1.0), (i, below, -1.0), (below, i, -1.0)):
            stiff[a, b] += sign * k
            damp[a, b] += sign * c
    for cart in layout.free_carts:
        i, f = idx[cart], idx["floor" + cart[-1]]
        mass[f, f] += p.cart_mass
        mass[i, i] += p.cart_mass
        mass[i, f] += p.cart_mass
        mass[f, i] += p.cart_mass
        damp[i, i] += p.cart_viscous + p.cart_force_per_volt * p.cart_emf_per_speed
    return dofs, mass, damp, stiff


def config_layout(config):
    """The :class:`Layout` of ``config``.

    Parameters
    ----------
    config : str
        One of ``rths_runtime.rig.CONFIGURATIONS``.

    Returns
    -------
    Layout
    """
    if config not in _LAYOUTS or config not in rig.CONFIGURATIONS:
        raise TwinError(f"config: expected one of {', '.join(rig.CONFIGURATIONS)}, got {config!r}")
    return _LAYOUTS[config]
