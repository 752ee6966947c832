"""Shear-building stories: the reference structure of a test, its base shear and its FRF.

Floor 1 is at the bottom; displacements are relative to the ground (table),
accelerations absolute, SI units.  The story shear of the part above a floor
is ``V_s = sum_i m_i a_i`` (paper eq. 6.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rths_design.errors import InputError
from rths_design.stability._lti import check_finite
from rths_design.sysid.building import story_matrix

__all__ = ["Stories", "reference_frf"]


@dataclass(frozen=True)
class Stories:
    """Shear-building stories, floor 1 at the bottom (SI units).

    Compatible with :class:`rths_design.sysid.building.ShearBuilding` (same
    attribute names), which can be passed wherever a ``Stories`` is accepted.

    Attributes
    ----------
    masses : tuple of float
        Floor masses (kg).
    stiffness : tuple of float
        Story stiffnesses (N/m).
    damping : tuple of float
        Story dashpots (N s/m).
    """

    masses: tuple
    stiffness: tuple
    damping: tuple

    def __post_init__(self):
        n = len(self.masses)
        for name in ("masses", "stiffness", "damping"):
            vals = np.asarray(check_finite(name, getattr(self, name)), float)
            if vals.size != n:
                raise InputError(f"{name}: need {n} values (one per story), got {vals.size}")
            if np.any(vals < 0) or (name != "damping" and np.any(vals <= 0)):
                raise InputError(f"{name}: must be positive, got {vals.tolist()}")
            object.__setattr__(self, name, tuple(float(v) for v in vals))


def _as_stories(obj, name="structure") -> Stories:
    if isinstance(obj, Stories):
        return obj
    try:
        return Stories(tuple(np.ravel(obj.masses)), tuple(np.ravel(obj.stiffness)),
                       tuple(np.ravel(obj.damping)))
    except AttributeError as exc:
        raise InputError(f"{name}: expected Stories or an object with masses, stiffness, "
                         f"damping; got {type(obj).__name__}") from exc


def _shear_transfer(top: Stories) -> tuple:
    """Base absolute acceleration -> base shear ``V_s = sum m_i a_i`` (N per m/s^2)."""
    m = np.asarray(top.masses); k = np.asarray(top.stiffness); c = np.asarray(top.damping)
    n = m.size
    K = story_matrix(k); C = story_matrix(c)
    Minv = np.diag(1.0 / m)
    lower = np.hstack([-Minv @ K, -Minv @ C])           # absolute accelerations
    A = np.vstack([np.hstack([np.zeros((n, n)), np.eye(n)]), lower])
    B = np.concatenate([np.zeros(n), -np.ones(n)])[:, None]
    Cout = np.vstack([m @ lower, lower])
    return A, B, Cout, np.zeros((n + 1, 1))


def reference_frf(structure, f_hz) -> dict:
    """Floor accelerations per unit ground acceleration of the physical building.

    Parameters
    ----------
    structure : Stories
        The building.
    f_hz : array_like
        Frequencies (Hz).

    Returns
    -------
    dict
        ``floor1``, ``floor2``, ... complex arrays (-).
    """
    st = _as_stories(structure)
    f = np.asarray(check_finite("f_hz", f_hz), float)
    m = np.asarray(st.masses)
    K = story_matrix(st.stiffness); C = story_matrix(st.damping)
    out = {f"floor{i + 1}": np.empty(f.size, complex) for i in range(m.size)}
    for j, fj in enumerate(f):
        s = 2j * np.pi * fj
        # relative x: (M s^2 + C s + K) x = -M 1 a_g; absolute a = s^2 x + a_g
        x = np.linalg.solve(np.diag(m) * s ** 2 + C * s + K, -m)
        a = s ** 2 * x + 1.0
        for i in range(m.size):
            out[f"floor{i + 1}"][j] = a[i]
    return out
