"""n-story shear-building models (paper eq. 6.4-6.6) and their identification.

Model
-----
Lumped masses ``m_i`` on story columns of stiffness ``k_i`` and viscous story
dashpots ``c_i`` (story 1 at the bottom, between the base and floor 1)::

    M x'' + C x' + K x = -M 1 x_g''

``x`` are floor displacements relative to the moving base (m), ``K`` and ``C``
tridiagonal in the story form of eq. 6.4.  (The paper prints the right-hand
side as ``-M Lambda x_g''`` with ``Lambda = [-1, -1]^T`` but its state-space
``B = [0; Lambda]`` is the standard ``-M 1 x_g''`` written here.)

State space (eq. 6.5-6.6): ``z = [x; x']``, ``u = x_g''``,
``y = [x_1''a .. x_n''a]`` (absolute floor accelerations, m/s^2),
``A = [[0, I], [-M^-1 K, -M^-1 C]]``, ``B = [0; -1]``,
``C = [-M^-1 K, -M^-1 C]``, ``D = 0``.

Substructures for a split after floor ``s`` (1 <= s < n):

* bottom (Realization 1, sect. 6.3.4 form): floors 1..s with stories 1..s,
  inputs ``[x_g'', V_s]``, outputs ``[x_s, x_s''a]``; ``V_s`` is the story shear
  of the part above, ``sum_{i>s} m_i x_i''a`` (N).  Floor s's equilibrium,
  ``m_s x_s''a = -(story forces below) - V_s``, puts ``-1/m_s`` in ``B`` and
  ``D``; the paper's table shows ``+1/m_1``, which only holds with the opposite
  sign convention for ``V_s`` (eq. 6.3, ``x_AMD'' = V_s/m_AMD - x_1''a``,
  matches the sign used here).
* top (Realization 2, sect. 6.3.5 form): floors s+1..n with stories s+1..n,
  states relative to floor s, input ``x_s''a``, outputs
  ``[x_{s+1}''a .. x_n''a, V_s]``.

Damping: story dashpots ``c_i`` are kept because they survive any split
(a modal or Rayleigh matrix does not decompose into stories).  "Modal" and
"Rayleigh" damping are targets for the modal damping ratios from which the
``c_i`` are solved (:meth:`ShearBuilding.from_modal_damping`), as the paper
does ("modal damping is applied to determine the viscous damping
coefficients").
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, optimize

from rths_design.errors import InputError
from rths_design.sysid._document import JsonDocument

__all__ = ["ShearBuilding", "ShearBuildingFit", "story_matrix"]


def story_matrix(values):
    """Tridiagonal story-form matrix of eq. 6.4 from story values ``v_i``.

    ``S[i, i] = v_i + v_{i+1}``, ``S[i, i+1] = S[i+1, i] = -v_{i+1}``
    (``v_{n+1} = 0``).  Used for both stiffness and damping.

    Parameters
    ----------
    values : array_like (n,)
        Story values (N/m or N s/m).

    Returns
    -------
    ndarray (n, n)
    """
    v = np.asarray(values, float)
    n = v.size
    s = np.diag(v + np.append(v[1:], 0.0))
    for i in range(n - 1):
        s[i, i + 1] = s[i + 1, i] = -v[i + 1]
    return s


def _positive(values, name, n=None):
    a = np.atleast_1d(np.asarray(values, float))
    if a.ndim != 1 or (n is not None and a.size != n):
        raise InputError(f"{name} must be {n} values (one per story), got shape {a.shape}")
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise InputError(f"{name} must be finite and non-negative, got {a.tolist()}")
    return a


@dataclass
class ShearBuilding(JsonDocument):
    """Shear building with story masses, column stiffnesses and story dashpots.

    Attributes
    ----------
    masses : ndarray (n,)
        Floor masses ``m_i``, kg (floor 1 at the bottom).
    stiffness : ndarray (n,)
        Story stiffnesses ``k_i``, N/m (story i connects floor i-1 to i).
    damping : ndarray (n,)
        Story dashpots ``c_i``, N s/m.
    """

    masses: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray

    def __post_init__(self):
        self.masses = _positive(self.masses, "masses")
        n = self.masses.size
        if np.any(self.masses <= 0):
            raise InputError(f"masses must be positive, got {self.masses.tolist()}")
        self.stiffness = _positive(self.stiffness, "stiffness", n)
        if np.any(self.stiffness <= 0):
            raise InputError(f"stiffness must be positive, got {self.stiffness.tolist()}")
        self.damping = _positive(self.damping, "damping", n)

    @property
    def n_stories(self):
        """Number of stories."""
        return self.masses.size

    # -- matrices ------------------------------------------------------------
    def mass_matrix(self):
        """``M = diag(m)``, kg."""
        return np.diag(self.masses)

    def stiffness_matrix(self):
        """``K`` in story form, N/m."""
        return story_matrix(self.stiffness)

    def damping_matrix(self):
        """``C`` in story form, N s/m."""
        return story_matrix(self.damping)

    def state_space(self):
        """Eq. 6.5-6.6: ground acceleration in, absolute floor accelerations out.

        Returns
        -------
        control.StateSpace
            States ``[x_1..x_n, x_1'..x_n']`` (m, m/s, relative to the base),
            input ``xg_acc`` (m/s^2), outputs ``floor{i}_acc`` (m/s^2).
        """
        import control

        n = self.n_stories
        minv = np.diag(1.0 / self.masses)
        lower = np.hstack([-minv @ self.stiffness_matrix(), -minv @ self.damping_matrix()])
        a = np.vstack([np.hstack([np.zeros((n, n)), np.eye(n)]), lower])
        b = np.concatenate([np.zeros(n), -np.ones(n)])[:, None]
        return control.ss(a, b, lower, np.zeros((n, 1)), inputs=["xg_acc"],
                          outputs=[f"floor{i + 1}_acc" for i in range(n)],
                          states=[f"x{i + 1}" for i in range(n)] + [f"v{i + 1}" for i in range(n)])

    def frequency_response(self, f_hz):
        """Base acceleration to absolute floor accelerations, complex (n, n_f).

        ``H(w) = 1 + w^2 (K - w^2 M + j w C)^-1 M 1``.

        Parameters
        ----------
        f_hz : array_like
            Frequencies, Hz.
        """
        w = 2.0 * np.pi * np.atleast_1d(np.asarray(f_hz, float))
        return _building_response(self.masses, self.stiffness, self.damping, w)

    def substructure(self, split):
        """Numerical substructures for a split after floor ``split``.

        Parameters
        ----------
        split : int
            Number of floors in the bottom part, ``1 <= split < n``.

        Returns
        -------
        bottom : control.StateSpace
            Realization 1 form: states ``[x_1..x_s, x_1'..x_s']``, inputs
            ``[xg_acc, Vs]`` (m/s^2, N), outputs ``[x_s, x_s''a]`` (m, m/s^2).
        top : control.StateSpace
            Realization 2 form: states relative to floor ``s``, input
            ``floor{s}_acc`` (absolute, m/s^2), outputs the absolute
            accelerations of floors s+1..n and ``Vs`` (N).
        """
        import control

        n = self.n_stories
        if int(split) != split or not 1 <= split < n:
            raise InputError(f"split must be an integer in 1..{n - 1} for {n} stories, got {split}")
        s = int(split)
        m, k, c = self.masses, self.stiffness, self.damping
        # Bottom part: stories 1..s; the shear of the part above acts on floor s.
        mb, kb, cb = m[:s], k[:s], c[:s]
        minv = np.diag(1.0 / mb)
        lower = np.hstack([-minv @ story_matrix(kb), -minv @ story_matrix(cb)])
        a = np.vstack([np.hstack([np.zeros((s, s)), np.eye(s)]), lower])
        e_s = np.zeros(s)
        e_s[-1] = 1.0
        b = np.column_stack([np.concatenate([np.zeros(s), -np.ones(s)]),
                             np.concatenate([np.zeros(s), -e_s / mb[-1]])])
        c_out = np.vstack([np.concatenate([e_s, np.zeros(s)]), lower[-1]])
        d_out = np.array([[0.0, 0.0], [0.0, -1.0 / mb[-1]]])
        bottom = control.ss(a, b, c_out, d_out, inputs=["xg_acc", "Vs"],
                            outputs=[f"x{s}", f"floor{s}_acc"],
                            states=[f"x{i + 1}" for i in range(s)] + [f"v{i + 1}" for i in range(s)])
        # Top part: stories s+1..n on a base moving with floor s.
        mt, kt, ct = m[s:], k[s:], c[s:]
        nt = n - s
        minv = np.diag(1.0 / mt)
        lower = np.hstack([-minv @ story_matrix(kt), -minv @ story_matrix(ct)])
        a = np.vstack([np.hstack([np.zeros((nt, nt)), np.eye(nt)]), lower])
        b = np.concatenate([np.zeros(nt), -np.ones(nt)])[:, None]
        c_out = np.vstack([lower, mt @ lower])
        top = control.ss(a, b, c_out, np.zeros((nt + 1, 1)), inputs=[f"floor{s}_acc"],
                         outputs=[f"floor{i + 1}_acc" for i in range(s, n)] + ["Vs"],
                         states=[f"u{i + 1}" for i in range(s, n)] + [f"w{i + 1}" for i in range(s, n)])
        return bottom, top

    def modes(self):
        """Complex eigen-analysis of the damped model.

        Returns
        -------
        dict
            ``freq_hz`` (undamped natural frequencies ``|lambda| / 2 pi``),
            ``damping`` (``-Re lambda / |lambda|``), ``shapes`` (n x n_modes,
            real parts of the displacement eigenvectors normalized to a largest
            component of +1), ``undamped_freq_hz`` (from ``K, M`` alone),
            sorted by frequency.
        """
        ss = self.state_space()
        lam, vec = linalg.eig(ss.A)
        pos = lam.imag > 0
        lam, vec = lam[pos], vec[: self.n_stories, pos]
        order = np.argsort(np.abs(lam))
        lam, vec = lam[order], vec[:, order]
        shapes = np.empty(vec.shape)
        for j in range(vec.shape[1]):
            v = vec[:, j] / vec[np.argmax(np.abs(vec[:, j])), j]
            shapes[:, j] = v.real
        w2 = linalg.eigh(self.stiffness_matrix(), self.mass_matrix(), eigvals_only=True)
        return {"freq_hz": np.abs(lam) / (2 * np.pi), "damping": -lam.real / np.abs(lam),
                "shapes": shapes, "undamped_freq_hz": np.sqrt(w2) / (2 * np.pi)}

    # -- construction --------------------------------------------------------
    @classmethod
    def from_modal_damping(cls, masses, stiffness, zeta):
        """Story dashpots whose modes have damping ratios ``zeta``.

        Parameters
        ----------
        masses, stiffness : array_like (n,)
            kg, N/m.
        zeta : float or array_like (n,)
            Target damping ratio of each mode (low to high frequency).

        Returns
        -------
        ShearBuilding

        Notes
        -----
        The classical modal damping matrix ``M Phi diag(2 zeta w) Phi^T M``
        is projected onto story form by least squares, then the ``c_i`` are
        refined so the damped model's ratios match ``zeta`` (exactly when the
        n equations in n unknowns have a non-negative solution).
        """
        m = _positive(masses, "masses")
        k = _positive(stiffness, "stiffness", m.size)
        z = np.broadcast_to(np.asarray(zeta, float), (m.size,)).copy()
        if np.any(z < 0) or np.any(z >= 1) or not np.all(np.isfinite(z)):
            raise InputError(f"zeta must be damping ratios in [0, 1), got {z.tolist()}")
        w2, phi = linalg.eigh(story_matrix(k), np.diag(m))
        w = np.sqrt(w2)
        mm = np.diag(m)
        c_modal = mm @ phi @ np.diag(2 * z * w) @ phi.T @ mm
        c0 = _project_story(c_modal)

        def resid(logc):
            zz = cls(m, k, np.exp(logc)).modes()["damping"]
            return zz - z

        c0 = np.maximum(c0, 1e-6 * np.max(np.abs(c0)) + 1e-12)
        sol = optimize.least_squares(resid, np.log(c0), xtol=1e-14, ftol=1e-14, gtol=1e-14)
        return cls(m, k, np.exp(sol.x))

    # -- JSON (schema rths.shear_building/1, SI units; to_dict, to_json, from_dict, from_json from JsonDocument)
    SCHEMA = "rths.shear_building/1"
    KIND = "shear building"

    @classmethod
    def _from_fields(cls, d):
        return cls(d["masses"], d["stiffness"], d["damping"])


def _project_story(mat):
    """Least-squares story values ``v`` with ``story_matrix(v) ~ mat``."""
    n = mat.shape[0]
    cols = [story_matrix(np.eye(n)[i]).ravel() for i in range(n)]
    return np.linalg.lstsq(np.column_stack(cols), mat.ravel(), rcond=None)[0]


def _building_response(m, k, c, w):
    mm = np.diag(m)
    dyn = story_matrix(k)[None] - (w ** 2)[:, None, None] * mm[None] + 1j * w[:, None, None] * story_matrix(c)[None]
    x = np.linalg.solve(dyn, np.broadcast_to(m, (w.size, m.size))[..., None].astype(complex))[..., 0]
    return (1.0 + (w ** 2)[:, None] * x).T


# --------------------------------------------------------------------------
# identification
# --------------------------------------------------------------------------
@dataclass(kw_only=True, eq=False)
class ShearBuildingFit:
    """Fit a shear building to base-to-floor acceleration FRFs.

    Parameters
    ----------
    n_stories : int
        Number of stories (one FRF output per floor, bottom floor first).
    masses : array_like (n,), optional
        All floor masses, kg (then only stiffness and damping are fitted).
    known_mass : (int, float), optional
        ``(floor, kg)`` with floor counted from 1: one known mass, the others
        are identified from the mode shapes.  Exactly one of ``masses`` and
        ``known_mass`` is required: base-to-floor acceleration ratios only
        fix ``k / m`` ratios, not the mass scale.
    damping : {"modal", "rayleigh"}
        Targets for the modal damping ratios: the identified ratios
        (``modal``), or the Rayleigh curve ``zeta = a / (2 w) + b w / 2``
        fitted to them (``rayleigh``; needs at least two modes).
    band : (float, float), optional
        Band of the modal fit and refinement, Hz.
    refine : bool
        After the modal construction, refine stiffness, free masses and story
        dashpots by weighted nonlinear least squares on the complex FRFs.
    modal_options : dict, optional
        Options for :class:`rths_design.sysid.modal.ModalFit`.
    sensor_gains : bool
        Also fit one gain per output: the floor accelerometer's sensitivity
        relative to the input's (``H_measured = g_i H_model``).  A floor
        accelerometer 1 % off its nominal sensitivity biases the building by
        tenths of a percent and, fed back in a hybrid loop, moves its modes by
        as much: with 1-2 % damping a 10-20 % response error.  The gains are
        identifiable because the poles and the first floor's anti-resonance fix
        the model (one mass known) and the residues' size then fixes the gains.

    Attributes
    ----------
    model_ : ShearBuilding
    modes_ : list of Mode
        Identified modes the model was built from.
    report_ : dict
        ``rms_db``/``rms_deg`` of model vs data per output, the model's
        modes, the identified modes.
    gains_ : numpy.ndarray
        Per output, the fitted sensor gain relative to the input's (ones
        without ``sensor_gains``).
    """

    n_stories: int
    masses: object = None  # array_like
    known_mass: tuple | None = None
    damping: str = "modal"
    band: tuple | None = None
    refine: bool = True
    modal_options: dict | None = None
    sensor_gains: bool = False

    def fit(self, frfs):
        """Fit from one FRF with n outputs or a list of FRFs (outputs in floor order).

        Parameters
        ----------
        frfs : FRF or list of FRF
            Base acceleration to absolute floor accelerations, bottom floor first.

        Returns
        -------
        self
        """
        from rths_design.sysid.modal import ModalFit, merge_frfs

        n = int(self.n_stories)
        if n != self.n_stories or n < 1:
            raise InputError(f"n_stories must be a positive integer, got {self.n_stories}")
        frf = merge_frfs(frfs)
        if frf.n_outputs != n:
            raise InputError(f"{n} stories need one FRF output per floor, got {frf.n_outputs} "
                             f"({frf.outputs})")
        if (self.masses is None) == (self.known_mass is None):
            raise InputError("give exactly one of masses (all floors) and known_mass (floor, kg)")
        if self.damping not in ("modal", "rayleigh"):
            raise InputError(f"damping must be 'modal' or 'rayleigh', got {self.damping!r}")
        if self.band is not None:
            frf = frf.select(band=self.band)
        opts = dict(self.modal_options or {})
        modal = ModalFit(n_modes=n, **opts).fit(frf)
        self.modes_ = modal.modes_
        w = np.array([2 * np.pi * md.freq_hz for md in self.modes_])
        zeta = np.array([md.damping for md in self.modes_])
        shapes = np.column_stack([md.shape for md in self.modes_])
        m, k, free = self._mass_stiffness(w, shapes)
        if self.damping == "rayleigh":
            if n < 2:
                raise InputError("rayleigh damping needs at least two modes")
            a_r = np.column_stack([1 / (2 * w), w / 2])
            ab = np.linalg.lstsq(a_r, zeta, rcond=None)[0]
            zeta = a_r @ ab
        model = ShearBuilding.from_modal_damping(m, k, np.clip(zeta, 1e-5, 0.99))
        gains = np.ones(n)
        if self.refine:
            model, gains = _refine(model, frf, free, self.damping, modal_delay=modal.fit_.result_.delay,
                                   sensor_gains=bool(self.sensor_gains))
        self.model_ = model
        self.gains_ = gains
        self.report_ = _building_report(model, frf, self.modes_, gains)
        return self

    def _mass_stiffness(self, w, shapes):
        """Masses and stiffnesses from ``K phi = w^2 M phi`` (linear in k, m)."""
        n = int(self.n_stories)
        if self.masses is not None:
            m = _positive(self.masses, "masses", n)
            if np.any(m <= 0):
                raise InputError(f"masses must be positive, got {m.tolist()}")
            free = np.zeros(n, bool)
        else:
            try:
                floor, value = self.known_mass
                floor, value = int(floor), float(value)
            except (TypeError, ValueError) as exc:
                raise InputError(f"known_mass must be (floor, kg), got {self.known_mass!r}") from exc
            if not 1 <= floor <= n or not value > 0:
                raise InputError(f"known_mass floor must be in 1..{n} and mass positive, got {self.known_mass}")
            m = None
            free = np.ones(n, bool)
            free[floor - 1] = False
        # Unknowns: k (n) then the free masses; rows: K(k) phi_r - w_r^2 M phi_r = 0.
        rows, rhs = [], []
        for r in range(shapes.shape[1]):
            phi = shapes[:, r]
            kcols = np.column_stack([story_matrix(np.eye(n)[i]) @ phi for i in range(n)])
            if m is not None:
                rows.append(kcols)
                rhs.append(w[r] ** 2 * m * phi)
            else:
                mcols = -w[r] ** 2 * np.diag(phi)
                rows.append(np.hstack([kcols, mcols[:, free]]))
                rhs.append(w[r] ** 2 * value * phi * (~free))
        sol = np.linalg.lstsq(np.vstack(rows), np.concatenate(rhs), rcond=None)[0]
        k = sol[:n]
        if m is None:
            m = np.empty(n)
            m[~free] = value
            m[free] = sol[n:]
        if np.any(k <= 0) or np.any(m <= 0):
            raise InputError("identified mode shapes are not those of a shear building (non-positive "
                             f"stiffness or mass: k={np.round(k, 3).tolist()}, m={np.round(m, 4).tolist()})")
        return m, k, free


def _refine(model, frf, free_mass, damping_mode, modal_delay=0.0, sensor_gains=False):
    """Weighted complex least squares of the building response on the FRFs."""
    w = frf.omega
    h = frf.response * np.exp(2j * np.pi * frf.freq * modal_delay)
    if frf.variance is not None:
        wt = 1.0 / np.sqrt(np.maximum(frf.variance, (1e-6 * np.abs(frf.response)) ** 2))
    else:
        wt = 1.0 / np.abs(frf.response)
    n = model.n_stories
    m_fixed = model.masses.copy()

    n_free = int(np.count_nonzero(free_mass))

    def unpack(x):
        k = np.exp(x[:n])
        c = np.exp(x[n:2 * n])
        m = m_fixed.copy()
        m[free_mass] = np.exp(x[2 * n:2 * n + n_free])
        g = np.exp(x[2 * n + n_free:]) if sensor_gains else np.ones(h.shape[0])
        return m, k, c, g

    def resid(x):
        m, k, c, g = unpack(x)
        r = wt * (g[:, None] * _building_response(m, k, c, w) - h)
        return np.concatenate([r.real.ravel(), r.imag.ravel()])

    x0 = np.concatenate([np.log(model.stiffness), np.log(np.maximum(model.damping, 1e-9)),
                         np.log(model.masses[free_mass])] + ([np.zeros(h.shape[0])] if sensor_gains else []))
    sol = optimize.least_squares(resid, x0, x_scale=1.0, xtol=1e-10, ftol=1e-10, max_nfev=400)
    m, k, c, g = unpack(sol.x)
    return ShearBuilding(m, k, c), np.asarray(g, float)


def _building_report(model, frf, modes, gains=None):
    resp = model.frequency_response(frf.freq) * (1.0 if gains is None else np.asarray(gains)[:, None])
    ratio = resp / frf.response
    err_db = 20 * np.log10(np.abs(ratio))
    err_deg = np.degrees(np.angle(ratio))
    mm = model.modes()
    return {"rms_db": np.sqrt(np.mean(err_db ** 2, axis=1)).tolist(),
            "rms_deg": np.sqrt(np.mean(err_deg ** 2, axis=1)).tolist(),
            "model_freq_hz": mm["freq_hz"].tolist(), "model_damping": mm["damping"].tolist(),
            "identified_freq_hz": [md.freq_hz for md in modes],
            "identified_damping": [md.damping for md in modes],
            "masses": model.masses.tolist(), "stiffness": model.stiffness.tolist(),
            "damping": model.damping.tolist(),
            "sensor_gains": (np.ones(len(frf.outputs)) if gains is None else np.asarray(gains)).tolist()}
