"""Linear part of the twin: mechanics plus accelerometer filters, discretized.

State vector ``X = [q, q', s]``: generalized positions ``q`` (m; the stage and
floors absolute, free carts relative to their floor, order of
:func:`~rths_runtime.twin.structure.assemble_mechanics`), their velocities (m/s),
and for each accelerometer that has a body to sense two filter states
``(y, y')``: ``y`` is the sensor's analog output in volts, following

    y'' + 2 zeta w y' + w^2 y = w^2 g a,

with ``a`` the body's absolute acceleration (m/s^2), ``g`` its sensitivity
(V per m/s^2, negative for the table's -1 g/V sensor), ``w = 2 pi f_c``.

Input vector ``u``: one generalized force per actuated coordinate (N): the
total force on the stage from the motor, its Coulomb friction and end stops,
and for each free cart the force between cart and floor from the motor's
voltage term, Coulomb friction and end stops.  Everything linear (columns,
dashpots, viscous friction, back-EMF through the voltage amplifier) is in the
state matrix; everything else arrives through ``u`` and is held over one
integration substep, over which the linear part is integrated exactly
(``X+ = Ad X + Bd u``).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from .. import rig
from .structure import assemble_mechanics, config_layout

__all__ = ["Plant", "SENSED_BODY", "discretize_zoh", "nonlinear_specs", "nonlinear_forces"]

SENSED_BODY = {0: "table", 1: "floor1", 2: "floor2", 3: "cart1", 4: "cart2"}
"""Which body accelerometer AI0 .. AI4 sits on (AI3, AI4: the carts, sensed when free)."""


def discretize_zoh(a, b, h):
    """Exact discretization of ``x' = a x + b u`` with ``u`` held over ``h``.

    Parameters
    ----------
    a : array_like, shape (n, n)
        Continuous-time state matrix (1/s).
    b : array_like, shape (n, m)
        Continuous-time input matrix.
    h : float
        Step (s), > 0.

    Returns
    -------
    ad : numpy.ndarray, shape (n, n)
        ``exp(a h)``.
    bd : numpy.ndarray, shape (n, m)
        ``integral_0^h exp(a s) ds @ b``.

    Notes
    -----
    One :func:`scipy.linalg.expm` of the block matrix:
    ``expm([[a, b], [0, 0]] h) = [[ad, bd], [0, I]]``.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = a.shape[0], b.shape[1]
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a * h
    block[:n, n:] = b * h
    e = scipy.linalg.expm(block)
    return e[:n, :n].copy(), e[:n, n:].copy()


class Plant:
    """Continuous and discretized linear model of one configuration.

    Parameters
    ----------
    params : TwinParams
        Physical parameters (already varied, if at all).
    config : str
        One of ``rths_runtime.rig.CONFIGURATIONS``.
    h : float
        Integration substep (s).

    Attributes
    ----------
    dofs : list of str
        Generalized coordinates, ``"table"`` first.
    n : int
        Number of coordinates; ``q`` is ``X[:n]``, ``q'`` is ``X[n:2n]``.
    nx : int
        Length of the state vector.
    inputs : list of str
        Names of the input forces (columns of ``B``): ``"table"``, free carts.
    filter_index : dict
        AI channel -> index of its output ``y`` in ``X`` (channels whose body
        exists).
    A, B : numpy.ndarray
        Continuous-time matrices.
    Ad, Bd : numpy.ndarray
        Exact discretization over ``h``.
    acc_rows : dict
        Body name (``"table"``, ``"floor1"``, ``"floor2"``, ``"cart1"``,
        ``"cart2"``) -> ``(c, d)`` with the absolute acceleration
        ``c @ X + d @ u`` (m/s^2), for bodies that move.
    """

    def __init__(self, params, config, h):
        layout = config_layout(config)
        dofs, mass, damp, stiff = assemble_mechanics(params, config)
        self.dofs = dofs
        self.inputs = ["table", *layout.free_carts]
        n = self.n = len(dofs)
        m = len(self.inputs)
        minv = np.linalg.inv(mass)
        force = np.zeros((n, m))
        for j, name in enumerate(self.inputs):
            force[dofs.index(name), j] = 1.0
        # q'' = -Minv K q - Minv C q' + Minv F u
        acc_q, acc_v, acc_u = -minv @ stiff, -minv @ damp, minv @ force
        sensed = [ch for ch, body in SENSED_BODY.items() if body in dofs]
        self.filter_index = {ch: 2 * n + 2 * i for i, ch in enumerate(sensed)}
        nx = self.nx = 2 * n + 2 * len(sensed)
        a = np.zeros((nx, nx))
        b = np.zeros((nx, m))
        a[:n, n:2 * n] = np.eye(n)
        a[n:2 * n, :n] = acc_q
        a[n:2 * n, n:2 * n] = acc_v
        b[n:2 * n] = acc_u
        self.acc_rows = {}
        for i, name in enumerate(dofs):
            c_row = np.zeros(nx)
            c_row[:n], c_row[n:2 * n] = acc_q[i], acc_v[i]
            d_row = acc_u[i].copy()
            if name.startswith("cart"):
                f = dofs.index("floor" + name[-1])
                c_row[:n] += acc_q[f]
                c_row[n:2 * n] += acc_v[f]
                d_row += acc_u[f]
            self.acc_rows[name] = (c_row, d_row)
        for ch, iy in self.filter_index.items():
            bandwidth, zeta, multiplier, _, _ = params.accelerometer(ch)
            w = 2.0 * math.pi * bandwidth
            nominal = (rig.TABLE_ACCEL_SENS if ch == 0 else rig.FLOOR_ACCEL_SENS if ch <= 2
                       else rig.CART_ACCEL_SENS)
            gain = nominal * multiplier
            c_row, d_row = self.acc_rows[SENSED_BODY[ch]]
            a[iy, iy + 1] = 1.0
            a[iy + 1, iy] = -w * w
            a[iy + 1, iy + 1] = -2.0 * zeta * w
            a[iy + 1] += w * w * gain * c_row
            b[iy + 1] += w * w * gain * d_row
        self.A, self.B = a, b
        self.h = h
        self.Ad, self.Bd = discretize_zoh(a, b, h)

    def motion(self, x, u):
        """Positions, velocities and absolute accelerations of every body (SI).

        Parameters
        ----------
        x : numpy.ndarray
            State ``X``.
        u : numpy.ndarray
            Input forces (N), in the order of :attr:`inputs`.

        Returns
        -------
        dict of str to float
            ``<body>_pos``, ``<body>_vel``, ``<body>_acc`` for ``table``,
            ``floor1``, ``floor2``, ``cart1``, ``cart2`` (floors absolute, carts
            relative to their floor except ``acc``, absolute).  An absent
            floor reads NaN, an absent cart 0; a locked cart has its floor's
            acceleration.
        """
        out = {}
        for body in ("table", "floor1", "floor2", "cart1", "cart2"):
            if body in self.dofs:
                c, d = self.acc_rows[body]
                out[f"{body}_pos"] = float(x[self.pos(body)])
                out[f"{body}_vel"] = float(x[self.vel(body)])
                out[f"{body}_acc"] = float(c @ x + d @ u)
            else:
                absent = math.nan if body.startswith("floor") else 0.0
                for q in ("pos", "vel", "acc"):
                    out[f"{body}_{q}"] = absent
        for cart in ("cart1", "cart2"):
            floor = "floor" + cart[-1]
            if cart not in self.dofs and floor in self.dofs:
                out[f"{cart}_acc"] = out[f"{floor}_acc"]  # a locked cart moves with its floor
        return out

    def pos(self, name):
        """Index in ``X`` of the position of a coordinate.

        Parameters
        ----------
        name : str
            Coordinate name (``"table"``, ``"floor1"``, ...).

        Returns
        -------
        int
        """
        return self.dofs.index(name)

    def vel(self, name):
        """Index in ``X`` of the velocity of a coordinate.

        Parameters
        ----------
        name : str
            Coordinate name (``"table"``, ``"floor1"``, ...).

        Returns
        -------
        int
        """
        return self.n + self.dofs.index(name)


def nonlinear_specs(plant, params):
    """The nonlinear forces' specs, one per plant input: table, then each free cart.

    Parameters
    ----------
    plant : Plant
        The linear model.
    params : TwinParams
        Friction and end stops.

    Returns
    -------
    list of tuple
        ``(slot, ip, iv, F_c, stop, k_s, c_s)``: where the force goes in the
        integrator's work vector (``nx + j``), the indices of the coordinate's
        position and velocity in ``X``, Coulomb friction (N), the end-stop
        position (m, symmetric), stop stiffness (N/m) and damping (N s/m).
    """
    p = params
    nx = plant.nx
    specs = []
    for j, name in enumerate(plant.inputs):
        if name == "table":
            spec = (nx + j, plant.pos(name), plant.vel(name), p.table_coulomb, rig.TABLE_STROKE,
                    p.table_stop_stiffness, p.table_stop_damping)
        else:
            spec = (nx + j, plant.pos(name), plant.vel(name), p.cart_coulomb, 0.5 * p.cart_travel,
                    p.cart_stop_stiffness, p.cart_stop_damping)
        specs.append(spec)
    return specs


def nonlinear_forces(specs, drive, w, inv_vs):
    """Write each input's total force into ``w[slot]``: drive, Coulomb friction, end stop.

    ``u = F_drive - F_c tanh(v / v_s)``, plus beyond a stop the one-sided
    spring-dashpot ``-k_s (x -/+ stop) - c_s v`` while it pushes back.

    Parameters
    ----------
    specs : list of tuple
        From :func:`nonlinear_specs`.
    drive : sequence of float
        Amplifier drive forces (N), in the plant's input order.
    w : numpy.ndarray
        Work vector ``[X, u]``: positions and velocities are read from it,
        the forces written into its ``u`` part.
    inv_vs : float
        ``1 / friction_velocity``, s/m.
    """
    tanh = math.tanh
    for i, (slot, ip, iv, fc, stop, ks, cs) in enumerate(specs):
        pos = w[ip]
        vel = w[iv]
        f = drive[i] - fc * tanh(vel * inv_vs)
        if pos > stop:
            fs = -ks * (pos - stop) - cs * vel
            if fs < 0.0:
                f += fs
        elif pos < -stop:
            fs = -ks * (pos + stop) - cs * vel
            if fs > 0.0:
                f += fs
        w[slot] = f
