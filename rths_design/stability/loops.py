"""RTHS loop models built from parts: Realization 1 and Realization 2.

Displacements ``x_i`` are relative to the ground (table), accelerations
``a_i`` absolute, ``a_g`` the ground acceleration, SI units.  Both
realizations lead to one characteristic quasi-polynomial

    Delta(s) = P(s) + s^2 Q(s) exp(-s tau),

so the open loop broken at the delay is ``L = s^2 Q / P`` under negative
feedback (the convention of :func:`rths_design.stability.delay_margin`) and the
floor-1 response is ``a1 / a_g = (c1 s + k1) / Delta(s)``.

* Realization 1 (:func:`realization1`): numerical bottom story, physical top
  on the table; ``P = m1 s^2 + c1 s + k1``, ``Q = m2 N2 G K H`` with ``N2``
  the top story's transfer from base to absolute acceleration.
* Realization 2 (:func:`realization2`): physical bottom story, numerical top,
  the shear applied by the cart, whose relative-acceleration command is
  ``(V_s + beta a1) / m_AMD``; ``beta = dm = m1 - M_r``, the mass present in
  the reference floor but absent on the rig, makes the floor reproduce the
  reference (paper eq. 6.3 is ``beta = -m_AMD``).  The cart modes "force"
  (the runtime's), "position" and "drive"
  (:mod:`rths_design.stability.driveloop`) differ in how the cart's own
  inertia enters ``P`` and ``Q``, hence in the neutral-type loop gain
  ``L(j inf)``.

Named delays (``sensor``, ``actuator``, ``computation``) act in series in this
single loop, so the loop delay is their sum.  Derivations, the values for the
twin and the checks: docs/stability.md, "Loop models"; the mass bookkeeping:
docs/rths-loops.md, "Realization 2".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import control as ct
import numpy as np

from rths_design.errors import InputError
from rths_design.stability._lti import check_finite
from rths_design.stability.driveloop import _bundle_document, _drive_loop
from rths_design.stability.margin import DelayMargin, delay_margin
from rths_design.stability.parts import (_arrays, _delays, _eval_matrix, _parallel, _part, _row,
                                         _series, _static)
from rths_design.stability.spectrum import rightmost_roots
from rths_design.stability.structure import Stories, _as_stories, _shear_transfer

__all__ = ["RTHSLoop", "realization1", "realization2"]


@dataclass(frozen=True)
class RTHSLoop:
    """One RTHS loop: ``Delta(s) = P(s) + s^2 Q(s) e^{-s tau}``.

    Attributes
    ----------
    name : str
        "realization1" or "realization2".
    P : control.TransferFunction
        Delay-free part (N/m): ``m s^2 + c1 s + k1``.
    Q : control.StateSpace
        Delayed path (kg): shear per unit floor-1 acceleration.
    delays : dict
        Named delays present in the loop (s).
    c1, k1 : float
        Floor-1 story dashpot (N s/m) and stiffness (N/m).
    reference : Stories
        The fully physical structure the test should reproduce.
    top_path : control.StateSpace
        Floor-1 acceleration -> accelerations of the floors above, through the
        parts between them (R1: compensator, table; R2: sensor, numerical top),
        delays excluded.
    q_paths : tuple of control.StateSpace
        R2 only: ``Q`` split into the numerical-top path ``S G K H`` and the
        mass path ``beta' G K_m H`` (their sum is ``Q``).
    cart_mode : str
        R2: "force" or "position" (see :func:`realization2`).
    cart_mass : float or None
        R2: the weighed cart ``m_AMD`` the loop was built with (kg); None for R1.
    """

    name: str
    P: ct.TransferFunction
    Q: ct.StateSpace
    delays: dict
    c1: float
    k1: float
    reference: Stories = field(repr=False)
    top_path: ct.StateSpace = field(repr=False)
    q_paths: tuple = field(repr=False, default=())
    cart_mode: str = "position"
    cart_mass: float | None = None

    @property
    def tau(self) -> float:
        """Total delay in the loop (s): the sum of the named delays."""
        return float(sum(self.delays.values()))

    def open_loop(self) -> ct.StateSpace:
        """``L = s^2 Q / P`` broken at the delay (negative feedback).

        ``s^2 / P = 1/m - (c1 s + k1) / (m P)`` is realized as a biproper
        second-order block and put in series with ``Q``.
        """
        return self._over_p(self.Q)

    def path_loops(self):
        """Open loops ``(L1, L2)`` of the two R2 paths, ``L1 + L2 = L``.

        With the shear path delayed by ``tau1`` and the mass correction by
        ``tau2`` the characteristic equation is
        ``1 + L1 e^{-s tau1} + L2 e^{-s tau2} = 0``, the input of
        :func:`rths_design.stability.two_delay_map`.

        Returns
        -------
        tuple of control.StateSpace
        """
        if not self.q_paths:
            raise InputError(f"loop: {self.name} has a single delayed path")
        return tuple(self._over_p(q) for q in self.q_paths)

    def _over_p(self, Q):
        m = float(np.asarray(self.P.num[0][0], float)[0])
        c, k = self.c1, self.k1
        sp = (np.array([[0.0, 1.0], [-k / m, -c / m]]), np.array([[0.0], [1.0]]),
              np.array([[-k / m, -c / m]]) / m, np.array([[1.0 / m]]))
        return ct.ss(*_series(_arrays(Q), sp))

    def margin(self, **kwargs) -> DelayMargin:
        """Exact delay margin of the total delay (s); ``**kwargs`` go to :func:`delay_margin`."""
        return delay_margin(self.open_loop(), **kwargs)

    def headroom(self) -> float:
        """Delay that can still be added before instability (s): margin minus ``tau``."""
        return self.margin().tau - self.tau

    def frf(self, f_hz, tau=None) -> dict:
        """Predicted floor accelerations per unit ground acceleration.

        Parameters
        ----------
        f_hz : array_like
            Frequencies (Hz).
        tau : float, optional
            Total loop delay (s); default :attr:`tau`.

        Returns
        -------
        dict
            ``floor1``, ``floor2``, ... complex arrays (-); floors above 1 are
            the top part's response to the actual floor-1 motion (R2: the
            numerical top driven by the measured, delayed a1).
        """
        f = np.asarray(check_finite("f_hz", f_hz), float)
        tau = self.tau if tau is None else float(tau)
        s = 2j * np.pi * f
        P = np.polyval(np.asarray(self.P.num[0][0], float), s) / np.polyval(
            np.asarray(self.P.den[0][0], float), s)
        Q = _eval_matrix(self.Q, s)[0]
        a1 = (self.c1 * s + self.k1) / (P + s ** 2 * Q * np.exp(-s * tau))
        out = {"floor1": a1}
        path = _eval_matrix(self.top_path, s)   # delays of the path to the top part
        for i in range(path.shape[0]):
            out[f"floor{i + 2}"] = path[i] * np.exp(-s * self._top_delay()) * a1
        return out

    def _top_delay(self) -> float:
        if self.name == "realization1":
            return self.delays.get("actuator", 0.0)
        return self.delays.get("sensor", 0.0)

    def modes(self, tau=None, *, f_max=20.0, N=40):
        """Modal frequencies (Hz) and damping ratios (-) of the closed loop.

        Parameters
        ----------
        tau : float, optional
            Total loop delay (s); default :attr:`tau`.
        f_max : float
            Only roots below this frequency (Hz) are returned.
        N : int
            Collocation degree.

        Returns
        -------
        list of (float, float)
            ``(frequency, damping)`` pairs sorted by frequency.
        """
        tau = self.tau if tau is None else float(tau)
        L = self.open_loop()
        roots = rightmost_roots(L, tau, count=2 * L.nstates + 10, N=N)
        out = []
        for r in roots:
            if r.imag > 0 and abs(r) / (2 * np.pi) < f_max:
                out.append((abs(r) / (2 * np.pi), -r.real / abs(r)))
        return sorted(out)


def realization1(structure, *, table=None, sensor=None, compensator=None,
                 delays=None) -> RTHSLoop:
    """Realization 1: numerical bottom story, physical top story on the table.

    Parameters
    ----------
    structure : Stories or ShearBuilding
        Reference building (two or more stories; stories above the first are
        the physical part), identified.
    table : float or control.LTI, optional
        Table position tracking (commanded -> achieved displacement), default 1.
    sensor : float or control.LTI, optional
        Top-floor acceleration sensing (true -> measured), default 1.
    compensator : float or control.LTI, optional
        Table command compensator (continuous or discrete), default 1.
    delays : dict, optional
        Named delays (s): ``sensor``, ``actuator``, ``computation``.

    Returns
    -------
    RTHSLoop
    """
    if structure is None:
        raise InputError("structure: Realization 1 needs the reference building (identified, rths building)")
    ref = _as_stories(structure)
    if len(ref.masses) < 2:
        raise InputError("structure: Realization 1 needs at least two stories")
    top = Stories(ref.masses[1:], ref.stiffness[1:], ref.damping[1:])
    shear = _shear_transfer(top)
    G, H, K = _part(table, "table"), _part(sensor, "sensor"), _part(compensator, "compensator")
    Q = _series(_series(_series(_row(shear, 0), G), K), H)
    P = ct.tf([ref.masses[0], ref.damping[0], ref.stiffness[0]], [1.0])
    tp = _series(_series(K, G), shear)   # floors above 1 follow the table
    top_path = ct.ss(tp[0], tp[1], tp[2][1:], tp[3][1:])
    return RTHSLoop("realization1", P, ct.ss(*Q), _delays(delays), ref.damping[0],
                    ref.stiffness[0], ref, top_path)


def realization2(structure=None, *, rig_floor_mass=None, cart_mass=None, cart=None,
                 sensor=None, compensator=None, mass_compensator=None, delays=None,
                 mass_correction="dm", cart_mode="force", top=None, bundle=None, plant=None,
                 output_delay=None, pade_order=6):
    """Realization 2: physical bottom story, numerical top, shear by the cart.

    Parameters
    ----------
    structure : Stories or ShearBuilding
        Reference building, identified (required except in "drive" mode);
        floor 1's mass is the reference ``m1`` (locked cart and upper base
        included).
    rig_floor_mass : float
        Floor-1 mass on the rig including the moving cart, ``M_r`` (kg),
        weighed (required except in "drive" mode).
    cart_mass : float
        ``m_AMD`` (kg), weighed (required except in "drive" mode).
    cart : float or control.LTI, optional
        Transfer-system dynamics, default 1: in "force" mode commanded ->
        applied cart drive force, in "position" mode commanded -> achieved
        relative acceleration (e.g. :func:`cart_servo_tracking`).
    sensor : float or control.LTI, optional
        Floor-1 acceleration sensing, default 1.
    compensator : float or control.LTI, optional
        Compensator of the shear path (continuous or discrete), default 1.
    mass_compensator : float or control.LTI, optional
        Compensator of the mass path (the runtime's ``K_m``); default the same
        as ``compensator``.
    delays : dict, optional
        Named delays (s).
    mass_correction : {"dm", "paper", "none"} or float
        ``beta`` in the relative-acceleration command ``(V_s + beta a1) / m_AMD``:
        "dm" uses ``m1 - M_r`` (the mass present in the reference floor but
        absent on the rig, which reproduces the reference), "paper"
        ``-m_AMD`` (eq. 6.3), "none" 0, or a number (kg).
    cart_mode : {"force", "position", "drive"}
        "force" (the runtime's: the drive force ``F = V_s + (m_AMD + beta) a1``
        is fed forward, so the floor feels only ``-F`` and the cart's inertia
        goes through the delayed path: ``P = (M_r - m_AMD) s^2 + c1 s + k1``,
        ``Q = (S + m_AMD + beta) G K H``); "position" (a stiff relative-position
        servo: the cart rides with the floor, ``P = M_r s^2 + c1 s + k1``,
        ``Q = (S + beta) G K H``).  Without delay and with ideal parts both
        give the same closed loop.  "drive": the runtime's cart drive built
        from ``bundle`` (see Notes).
    top : Stories, optional
        Numerical top stories (any number, the high-rise extension); default
        the reference's stories above floor 1.
    bundle : dict or TestBundle, optional
        "drive" mode only (required there): the Realization 2 test bundle
        (its document or the runtime's loaded ``TestBundle``) whose parts the
        runtime runs (compensators, numerical model with its
        prediction row, drift filter, feed-forward constants, PD gains).
    plant : CartPlant
        "drive" mode (required there): the rig's floor, cart drive and
        sensing (weighed masses, identified story and drive).
    output_delay : float, optional
        "drive" mode: output latch plus zero-order hold (s), default ``1.5 /
        fs``, ``pade_order`` first-order Pade sections inside the loop.
    pade_order : int
        "drive" mode: number of those sections.

    Returns
    -------
    RTHSLoop or DriveLoop
        ``DriveLoop`` for ``cart_mode="drive"``.

    Notes
    -----
    ``cart_mode="drive"`` models what the runtime and the twin do: the
    DC-motor drive, the voltage feed-forward with the bundle's constants, the
    weak PD on the drift-filtered reference, the latch and hold and the
    accelerometer's low-pass (:mod:`rths_design.stability.driveloop`; the
    parts are listed in docs/stability.md, "Loop models").  Its margin is that
    of an extra delay on the floor-1 accelerometer (the twin's injected
    ``delay`` fault on ai1).
    """
    if cart_mode == "drive":
        if bundle is None:
            raise InputError("bundle: cart_mode='drive' needs the Realization 2 test bundle")
        doc = _bundle_document(bundle)
        od = 1.5 / float(doc["fs"]) if output_delay is None else float(check_finite("output_delay", output_delay))
        if od < 0:
            raise InputError(f"output_delay: must be >= 0 s, got {od}")
        return _drive_loop(doc, plant, od, pade_order)
    if cart_mode not in ("force", "position"):
        raise InputError(f"cart_mode: unknown {cart_mode!r}; use force, position or drive")
    for name, value, what in (("structure", structure, "the reference building (identified, rths building)"),
                              ("rig_floor_mass", rig_floor_mass, "floor 1 on the rig with the cart, kg (weighed)"),
                              ("cart_mass", cart_mass, "the moving cart m_AMD, kg (weighed)")):
        if value is None:
            raise InputError(f"{name}: Realization 2 needs {what}")
    ref = _as_stories(structure)
    m_amd = float(check_finite("cart_mass", cart_mass))
    Mr = float(check_finite("rig_floor_mass", rig_floor_mass))
    m_floor = Mr - m_amd if cart_mode == "force" else Mr
    if m_amd <= 0 or m_floor <= 0:
        raise InputError(f"cart_mass and rig_floor_mass must be > 0 kg with rig_floor_mass > "
                         f"cart_mass, got {m_amd}, {Mr}")
    top_st = _as_stories(top, "top") if top is not None else Stories(
        ref.masses[1:], ref.stiffness[1:], ref.damping[1:])
    if not top_st.masses:
        raise InputError("top: Realization 2 needs at least one numerical story")
    if isinstance(mass_correction, str):
        table = {"dm": ref.masses[0] - Mr, "paper": -m_amd, "none": 0.0}
        if mass_correction not in table:
            raise InputError(f"mass_correction: unknown {mass_correction!r}; use dm, paper, "
                             "none or a mass in kg")
        beta = table[mass_correction]
    else:
        beta = float(check_finite("mass_correction", mass_correction))
    if cart_mode == "force":
        beta += m_amd   # the cart's own inertia is commanded, not carried
    shear = _shear_transfer(top_st)
    G, H = _part(cart, "cart"), _part(sensor, "sensor")
    K = _part(compensator, "compensator")
    Km = K if mass_compensator is None else _part(mass_compensator, "mass_compensator")
    q_top = _series(_series(_series(_row(shear, 0), G), K), H)
    q_fix = _series(_series(_series(_static(beta), G), Km), H)
    P = ct.tf([m_floor, ref.damping[0], ref.stiffness[0]], [1.0])
    tp = _series(H, shear)  # numerical floors see the measured a1
    top_path = ct.ss(tp[0], tp[1], tp[2][1:], tp[3][1:])
    return RTHSLoop("realization2", P, ct.ss(*_parallel(q_top, q_fix)), _delays(delays),
                    ref.damping[0], ref.stiffness[0], ref, top_path,
                    (ct.ss(*q_top), ct.ss(*q_fix)), cart_mode, m_amd)
