"""The RTHS benchmark loop on the servo-hydraulic plant: judge any controller by the benchmark's criteria.

The virtual RTHS of Silva, Gomez, Maghareh, Dyke and Spencer, "Benchmark
control problem for real-time hybrid simulation", Mechanical Systems and
Signal Processing 134 (2020) (below: *the paper*), rebuilt on
:mod:`rths_runtime.twin.hydraulic`:

* **Reference structure** (paper Section 2): a three-story frame condensed to
  3 DOF, stiffness :data:`REFERENCE_STIFFNESS`, equal floor masses and modal
  damping per case (:data:`CASES`); ``C = M Phi diag(2 zeta w) Phi^T M`` with
  mass-normalized modes ``Phi``.
* **Partition**: the specimen (``me``, ``ce``, ``ke`` of the plant) is part of
  floor 1; the numerical substructure is ``M - me e1 e1^T``,
  ``C - ce e1 e1^T``, ``K - ke e1 e1^T``, driven by the ground acceleration
  (through the full ``M``) and by the measured specimen force on floor 1.
* **Loop**, at ``fs`` (4096 Hz), sample ``k``: the A/D reads the plant's
  displacement and force (sensor gains, noise, 18-bit quantization over
  +/- 3.8 V, as :class:`~rths_runtime.twin.hydraulic.HydraulicCard`); the
  numerical substructure's floor-1 displacement at ``t_k`` is the desired
  displacement; the controller maps (desired, measured) displacement to the
  command, which the D/A quantizes (and clips at its rails) and holds over
  ``[t_k, t_{k+1})`` (``latency=0``, the published simulation's timing) or
  ``[t_{k+1}, t_{k+2})`` (``latency=1``, the cards' convention).  The plant
  advances by its exact zero-order-hold discretization; the numerical
  substructure by its exact discretization with the measured force held and
  the ground acceleration linear between samples.  The reference structure is
  discretized the same way (without the loop).
* **Criteria** (the paper's, with its Table 3): ``J1`` the lag maximizing the
  cross-correlation of desired and measured actuator displacement
  (:func:`rths_design.evaluation.tracking_delay`, to a fraction of a sample;
  the package reports whole samples rounded to 0.1 ms), ``J2`` RMS tracking
  error over RMS desired, ``J3`` peak tracking error over peak desired
  (:func:`rths_design.evaluation.tracking_errors`), ``J4`` RMS of the measured
  floor-1 displacement minus the reference's over the RMS reference (the
  package uses the measured actuator displacement there).  ``J2``-``J4`` are
  ratios (0.104 is 10.4 %).

Controllers are discrete (at ``fs``) and map ``[desired, measured]`` to the
command (m): a 2-input state space, or a single-input filter (SOS or state
space) applied to the desired displacement alone (pure feed-forward), or the
combination :func:`feedforward_feedback` builds.  :func:`sample_controller`
is the paper's sample controller (Section 5; the lead's coefficients as stored
in the benchmark's package).

The ground motion is El Centro at scale 0.4 (Table 3); :data:`EL_CENTRO`
names the record used (the older PEER processing of El Centro Array #9, 180),
:func:`ground_acceleration` puts any accelerogram on the loop's time grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg
from scipy import signal

from rths_design.errors import InputError
from rths_design.evaluation import nrmse, tracking_errors
from rths_design.io import GroundMotion, load_ground_motion
from rths_runtime.twin import hydraulic
from rths_runtime.twin.hydraulic import HydraulicParams

__all__ = ["REFERENCE_STIFFNESS", "CASES", "PUBLISHED", "EL_CENTRO", "SAMPLE_PI", "SAMPLE_LEAD", "BenchmarkRun",
           "reference_structure", "sample_controller", "feedforward_feedback", "controller_state_space",
           "ground_acceleration", "criteria", "simulate_benchmark"]

REFERENCE_STIFFNESS = np.array([
    [26054883.88, -23133938.88, 5937035.46],
    [-23133938.88, 32560774.19, -14419970.78],
    [5937035.46, -14419970.78, 9267275.51],
])
"""Condensed stiffness of the reference structure, N/m, all cases (paper Section 2)."""
CASES = {1: (1000.0, 0.05), 2: (1100.0, 0.04), 3: (1300.0, 0.03), 4: (1000.0, 0.03)}
"""Case -> (floor mass, kg, the same on every floor; modal damping ratio) (paper Section 2)."""
PUBLISHED = {
    1: {"J1": 4.6e-3, "J2": 0.104, "J3": 0.115, "J4": 0.361},
    2: {"J1": 4.6e-3, "J2": 0.098, "J3": 0.111, "J4": 0.331},
    3: {"J1": 4.6e-3, "J2": 0.091, "J3": 0.102, "J4": 0.499},
    4: {"J1": 4.6e-3, "J2": 0.105, "J3": 0.113, "J4": 0.726},
}
"""The sample controller's published criteria on El Centro at scale 0.4 (paper Table 3); J1 in s."""
EL_CENTRO = "ImperialValley1940_ElCentro_NS_180_PEER_IELC180.AT2"
"""File name of the El Centro record used for the published comparison (PEER, Array #9, 180, dt 0.01 s)."""
SAMPLE_PI = (2.0, 95.0)
"""Sample controller's outer-loop PI ``Kp + Ki / s`` on the tracking error (paper Section 5)."""
SAMPLE_LEAD = ((50.83, 8570.4), (1.0, 8570.4))
"""Sample controller's feed-forward phase lead ``(50.83 s + 8570.4) / (s + 8570.4)`` (paper Section 5)."""


@dataclass
class BenchmarkRun:
    """One benchmark run: criteria and time histories.

    Attributes
    ----------
    case : int
        Reference-structure case (1-4).
    params : HydraulicParams
        The plant.
    fs : float
        Loop rate, Hz.
    J1 : float
        Tracking delay, s.
    J2, J3, J4 : float
        RMS and peak tracking errors, RMS floor-1 error (ratios).
    peak_force, peak_displacement, peak_velocity : float
        Largest true actuator force (N), displacement (m), velocity (m/s),
        to compare with the actuator's limits.
    saturated : bool
        Whether a converter reached its rails: the D/A command, or the A/D of
        displacement or force (the force counts also when it is not clipped,
        see ``clip_force`` of :func:`simulate_benchmark`).
    diverged : bool
        The loop diverged (non-finite signals); ``J1``-``J4`` are then inf.
    t : ndarray or None
        Sample times, s (histories below are None when not kept).
    desired, measured : ndarray or None
        Desired and measured actuator displacement, m.
    command : ndarray or None
        Command after the D/A, m.
    force : ndarray or None
        Measured specimen force, N.
    floors : ndarray or None
        RTHS floor displacements (numerical substructure), m, shape (N, 3).
    reference : ndarray or None
        Reference structure's floor displacements, m, shape (N, 3).
    """

    case: int
    params: HydraulicParams
    fs: float
    J1: float
    J2: float
    J3: float
    J4: float
    peak_force: float
    peak_displacement: float
    peak_velocity: float
    saturated: bool
    diverged: bool = False
    t: np.ndarray | None = field(default=None, repr=False)
    desired: np.ndarray | None = field(default=None, repr=False)
    measured: np.ndarray | None = field(default=None, repr=False)
    command: np.ndarray | None = field(default=None, repr=False)
    force: np.ndarray | None = field(default=None, repr=False)
    floors: np.ndarray | None = field(default=None, repr=False)
    reference: np.ndarray | None = field(default=None, repr=False)

    @property
    def criteria(self):
        """``{"J1": s, "J2": ..., "J3": ..., "J4": ...}``."""
        return {"J1": self.J1, "J2": self.J2, "J3": self.J3, "J4": self.J4}


def reference_structure(case):
    """Mass, damping and stiffness matrices of the reference structure of ``case``.

    Parameters
    ----------
    case : int
        1, 2, 3 or 4 (:data:`CASES`).

    Returns
    -------
    M, C, K : ndarray, shape (3, 3)
        kg, N s/m, N/m; ``C`` gives every mode the case's damping ratio.
    """
    if case not in CASES or isinstance(case, bool):
        raise InputError(f"case: expected one of {sorted(CASES)}, got {case!r}")
    mass, zeta = CASES[case]
    M = mass * np.eye(3)
    K = REFERENCE_STIFFNESS.copy()
    w2, phi = scipy.linalg.eigh(K, M)  # mass-normalized: phi^T M phi = I
    C = M @ phi @ np.diag(2.0 * zeta * np.sqrt(w2)) @ phi.T @ M
    return M, C, K


# ----------------------------------------------------------------- controllers ---

def _siso(part, fs, name):
    """A single-input single-output discrete part as (A, B, C, D) arrays."""
    if part is None:
        return None
    if isinstance(part, (int, float)) and not isinstance(part, bool):
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[float(part)]])
    a, b, c, d = controller_state_space(part, fs, name=name)
    if b.shape[1] != 1:
        raise InputError(f"{name}: expected a single-input filter, got {b.shape[1]} inputs")
    return a, b, c, d


def _sos_ss(sos):
    """Cascade of biquads (transposed direct form II) as one state space."""
    a = np.zeros((0, 0))
    b = np.zeros((0, 1))
    c = np.zeros((1, 0))
    d = np.array([[1.0]])
    for b0, b1, b2, a0, a1, a2 in sos:
        b0, b1, b2, a1, a2 = b0 / a0, b1 / a0, b2 / a0, a1 / a0, a2 / a0
        sa = np.array([[-a1, 1.0], [-a2, 0.0]])
        sb = np.array([[b1 - a1 * b0], [b2 - a2 * b0]])
        sc = np.array([[1.0, 0.0]])
        sd = np.array([[b0]])
        n = a.shape[0]  # series: section after the cascade so far
        a = np.block([[a, np.zeros((n, 2))], [sb @ c, sa]])
        b = np.vstack([b, sb @ d])
        c = np.hstack([sd @ c, sc])
        d = sd @ d
    return a, b, c, d


def controller_state_space(controller, fs=hydraulic.FS, name="controller"):
    """A discrete controller as ``(A, B, C, D)`` arrays.

    Parameters
    ----------
    controller : array_like or tuple or LTI
        Second-order sections (shape ``(n, 6)``, ``scipy.signal`` layout), a
        tuple ``(A, B, C, D)``, or a discrete ``control`` / ``scipy.signal``
        system (its ``dt`` must be ``1 / fs``).  One input: the desired
        displacement; two inputs: ``[desired, measured]``.
    fs : float
        Loop rate, Hz.
    name : str
        Name used in error messages.

    Returns
    -------
    A, B, C, D : ndarray
        ``B`` has 1 or 2 columns, ``C`` one row.
    """
    if isinstance(controller, tuple) and len(controller) == 4:
        mats = controller
    elif hasattr(controller, "A") and hasattr(controller, "B"):
        dt = getattr(controller, "dt", None)
        if dt is None or dt is False or dt == 0:
            raise InputError(f"{name}: expected a discrete-time system, got a continuous one")
        if dt is not True and not math.isclose(float(dt), 1.0 / fs, rel_tol=1e-9):
            raise InputError(f"{name}: sampled at {1.0 / float(dt):g} Hz, the loop runs at {fs:g} Hz")
        mats = (controller.A, controller.B, controller.C, controller.D)
    elif hasattr(controller, "num") or hasattr(controller, "to_ss"):
        import control  # a transfer function: realize it

        return controller_state_space(control.ss(controller), fs, name)
    else:
        sos = np.asarray(controller, dtype=float)
        if sos.ndim != 2 or sos.shape[1] != 6 or sos.shape[0] < 1:
            raise InputError(f"{name}: expected SOS (n, 6), (A, B, C, D) or a discrete system, got {controller!r}")
        mats = _sos_ss(sos)
    a, b, c, d = (np.atleast_2d(np.asarray(m, dtype=float)) for m in mats)
    n = a.shape[0] if a.size else 0
    a = a.reshape(n, n)
    b = b.reshape(n, -1) if n else np.zeros((0, d.shape[1]))
    c = c.reshape(-1, n) if n else np.zeros((d.shape[0], 0))
    if c.shape[0] != 1 or d.shape != (1, b.shape[1]) or b.shape[1] not in (1, 2):
        raise InputError(f"{name}: expected one output and 1 or 2 inputs, got B {b.shape}, C {c.shape}, D {d.shape}")
    if not all(np.all(np.isfinite(m)) for m in (a, b, c, d)):
        raise InputError(f"{name}: has non-finite coefficients")
    return a, b, c, d


def feedforward_feedback(feedforward=None, feedback=None, form="series", fs=hydraulic.FS):
    """Two-input controller ``[desired, measured] -> command`` from a feed-forward and a feedback part.

    Parameters
    ----------
    feedforward : array_like or tuple or LTI or float or None
        ``F``, single input (see :func:`controller_state_space`); None: 1 in
        the series form, absent in the parallel form.
    feedback : array_like or tuple or LTI or float or None
        ``K``, single input; None: no feedback, the command is ``F desired``.
    form : {"series", "parallel"}
        ``"series"``: ``u = K (F desired - measured)`` (the sample
        controller); ``"parallel"``: ``u = F desired + K (desired - measured)``.
    fs : float
        Loop rate, Hz.

    Returns
    -------
    tuple of ndarray
        ``(A, B, C, D)`` with two inputs.
    """
    if form not in ("series", "parallel"):
        raise InputError(f"form: expected 'series' or 'parallel', got {form!r}")
    f = _siso(feedforward, fs, "feedforward")
    k = _siso(feedback, fs, "feedback")
    if f is None:
        f = _siso(1.0 if form == "series" or k is None else 0.0, fs, "feedforward")
    af, bf, cf, df = f
    if k is None:
        return af, np.hstack([bf, np.zeros_like(bf)]), cf, np.hstack([df, [[0.0]]])
    ak, bk, ck, dk = k
    nf, nk = af.shape[0], ak.shape[0]
    if form == "series":
        a = np.block([[af, np.zeros((nf, nk))], [bk @ cf, ak]])
        b = np.block([[bf, np.zeros((nf, 1))], [bk @ df, -bk]])
        c = np.hstack([dk @ cf, ck])
        d = np.hstack([dk @ df, -dk])
    else:
        a = scipy.linalg.block_diag(af, ak)
        b = np.block([[bf, np.zeros((nf, 1))], [bk, -bk]])
        c = np.hstack([cf, ck])
        d = np.hstack([df + dk, -dk])
    return a, b, c, d


def _tustin(num, den, fs):
    numd, dend, _ = signal.cont2discrete((np.asarray(num, float), np.asarray(den, float)), 1.0 / fs,
                                         method="bilinear")
    return signal.tf2ss(np.ravel(numd), np.ravel(dend))


def sample_controller(fs=hydraulic.FS):
    """The paper's sample controller: PI ``2 + 95/s`` on ``lead * desired - measured``.

    Both parts (:data:`SAMPLE_PI`, :data:`SAMPLE_LEAD`) are discretized by
    Tustin at ``fs`` (paper Section 5).

    Parameters
    ----------
    fs : float
        Loop rate, Hz.

    Returns
    -------
    tuple of ndarray
        ``(A, B, C, D)``, inputs ``[desired, measured]``, output the command (m).
    """
    kp, ki = SAMPLE_PI
    pi = _tustin([kp, ki], [1.0, 0.0], fs)
    lead = _tustin(*SAMPLE_LEAD, fs)
    return feedforward_feedback(lead, pi, "series", fs)


# ----------------------------------------------------------------- ground motion ---

def ground_acceleration(motion, scale=0.4, fs=hydraulic.FS, pad=10.0):
    """An accelerogram on the loop's grid: linear interpolation, scaled, zeros appended.

    Parameters
    ----------
    motion : GroundMotion or str or Path
        The record (a path is read with :func:`rths_design.io.load_ground_motion`).
    scale : float
        Amplitude scale (0.4 in the benchmark's Table 3).
    fs : float
        Loop rate, Hz.
    pad : float
        Seconds of zero acceleration appended (the free vibration that follows).

    Returns
    -------
    t : ndarray
        Sample times from 0, s.
    acc : ndarray
        Ground acceleration, m/s^2.
    """
    if isinstance(motion, (str, Path)):
        motion = load_ground_motion(motion)
    if not isinstance(motion, GroundMotion):
        raise InputError(f"motion: expected a GroundMotion or a path, got {type(motion).__name__}")
    if not (math.isfinite(scale) and math.isfinite(pad) and pad >= 0):
        raise InputError(f"scale and pad must be finite (pad >= 0), got {scale!r}, {pad!r}")
    n = int(math.floor((motion.duration + pad) * fs)) + 1
    t = np.arange(n) / fs
    acc = np.interp(t, motion.t, scale * np.asarray(motion.acc, float), right=0.0)
    return t, acc


# ----------------------------------------------------------------- simulation ---

def _foh(a, b, dt):
    """Exact discretization for inputs linear between samples: ``x+ = Ad x + G1 u_k + G2 (u_{k+1} - u_k)``."""
    n, m = b.shape
    aug = np.zeros((n + 2 * m, n + 2 * m))
    aug[:n, :n], aug[:n, n:n + m], aug[n:n + m, n + m:] = a * dt, b * dt, np.eye(m)
    e = scipy.linalg.expm(aug)
    return e[:n, :n], e[:n, n:n + m], e[:n, n + m:]


def _reference(case, acc, fs):
    """Floor displacements of the reference structure, exact (ground acceleration linear between samples)."""
    M, C, K = reference_structure(case)
    mi = np.linalg.inv(M)
    a = np.block([[np.zeros((3, 3)), np.eye(3)], [-mi @ K, -mi @ C]])
    b = np.zeros((6, 1))
    b[3:, 0] = -1.0
    ad, g1, g2 = _foh(a, b, 1.0 / fs)
    lam, v = np.linalg.eig(ad)
    vi = np.linalg.inv(v)
    du = np.diff(acc, append=0.0)
    w = np.outer(acc, vi @ g1[:, 0]) + np.outer(du, vi @ g2[:, 0])  # (N, 6) modal inputs
    z = np.empty_like(w)
    for i, li in enumerate(lam):
        z[:, i] = signal.lfilter([0.0, 1.0], [1.0, -li], w[:, i])
    return (z @ v.T).real[:, :3]


def criteria(desired, measured, reference_floor1, fs=hydraulic.FS):
    """Benchmark criteria J1-J4 of one run (see the module docstring).

    Parameters
    ----------
    desired, measured : array_like
        Desired and measured actuator displacement, m.
    reference_floor1 : array_like
        The reference structure's floor-1 displacement, m.
    fs : float
        Sample rate, Hz.

    Returns
    -------
    dict
        ``J1`` (s), ``J2``, ``J3``, ``J4`` (ratios).
    """
    tr = tracking_errors(desired, measured, fs)
    return {"J1": tr["delay_s"], "J2": tr["nrmse"], "J3": tr["peak_error"],
            "J4": nrmse(measured, reference_floor1)}


def simulate_benchmark(ground, controller=None, case=1, params=None, fs=hydraulic.FS, latency=0,
                       noise_v=hydraulic.NOISE_V, seed=0, quantize=True, clip_force=False, histories=True):
    """Run the benchmark RTHS loop (see the module docstring) and its criteria.

    Parameters
    ----------
    ground : tuple or GroundMotion or str or Path
        ``(t, acc)`` on the loop's grid (from :func:`ground_acceleration`), or
        a record, then used at scale 0.4 with 10 s of zeros appended.
    controller : array_like or tuple or LTI or None
        Discrete controller at ``fs`` (see :func:`controller_state_space`);
        default :func:`sample_controller`.
    case : int
        Reference-structure case, 1-4.
    params : HydraulicParams or sequence of HydraulicParams or None
        The plant, default the paper's nominal (``gain=1``; the published
        figures need ``gain=hydraulic.PACKAGE_GAIN``).  A sequence runs every
        plant in one vectorized loop.
    fs : float
        Loop rate, Hz.
    latency : int
        0: the command acts over ``[t_k, t_{k+1})`` (the published timing);
        1: over ``[t_{k+1}, t_{k+2})`` (the cards' convention).
    noise_v : float
        RMS noise of each transducer, V.
    seed : int
        Seed of the noise (with several plants, one stream for all of them).
    quantize : bool
        Quantize the converters (18 bit; the rails clip either way).
    clip_force : bool
        Clip the force reading at the A/D's rails, +/- 3.8 V x 1096 N/V =
        +/- 4165 N, as :class:`~rths_runtime.twin.hydraulic.HydraulicCard`
        does.  Off by default: the published figures are not reproduced with
        it (case 3's specimen force reaches 8.2 kN; clipped, its J4 is 74 %
        against the published 49.9 %).
    histories : bool
        Keep the time histories (about 15 MB per plant and minute of record).

    Returns
    -------
    BenchmarkRun or list of BenchmarkRun
        One run per plant (a list when ``params`` is a sequence).
    """
    if latency not in (0, 1) or isinstance(latency, bool):
        raise InputError(f"latency: expected 0 or 1 sample, got {latency!r}")
    t, acc = ground if isinstance(ground, tuple) else ground_acceleration(ground, fs=fs)
    t, acc = np.asarray(t, float), np.asarray(acc, float)
    if t.shape != acc.shape or t.ndim != 1 or t.size < 16:
        raise InputError("ground: expected time and acceleration of the same length (>= 16 samples)")
    if not math.isclose(t[1] - t[0], 1.0 / fs, rel_tol=1e-6):
        raise InputError(f"ground: sampled at {1.0 / (t[1] - t[0]):g} Hz, the loop runs at {fs:g} Hz")
    single = params is None or isinstance(params, HydraulicParams)
    plants = [params or HydraulicParams()] if single else list(params)
    if not plants or not all(isinstance(p, HydraulicParams) for p in plants):
        raise InputError("params: expected a HydraulicParams or a non-empty sequence of them")
    ac, bc, cc, dc = controller_state_space(sample_controller(fs) if controller is None else controller, fs)
    if bc.shape[1] == 1:  # feed-forward only
        bc, dc = np.hstack([bc, np.zeros_like(bc)]), np.hstack([dc, [[0.0]]])
    M, C, K = reference_structure(case)
    reference = _reference(case, acc, fs)
    out = _loop(plants, (ac, bc, cc, dc), M, C, K, acc, fs, latency, noise_v, seed, quantize, clip_force,
                histories)
    runs = []
    for i, p in enumerate(plants):
        desired, measured = out["desired"][:, i], out["measured"][:, i]
        if out["diverged"][i]:
            j = dict.fromkeys(("J1", "J2", "J3", "J4"), math.inf)
        else:
            j = criteria(desired, measured, reference[:, 0], fs)
        kept = dict(t=t, desired=desired, measured=measured, command=out["command"][:, i],
                    force=out["force"][:, i], floors=out["floors"][:, i, :], reference=reference) if histories else {}
        peak_force, peak_displacement, peak_velocity = (float(v) for v in out["peaks"][i])
        runs.append(BenchmarkRun(case=case, params=p, fs=fs, **j, peak_force=peak_force,
                                 peak_displacement=peak_displacement, peak_velocity=peak_velocity,
                                 saturated=bool(out["saturated"][i]), diverged=bool(out["diverged"][i]), **kept))
    return runs[0] if single else runs


def _loop(plants, ctrl, M, C, K, acc, fs, latency, noise_v, seed, quantize, clip_force, keep):
    """The vectorized sample loop over ``len(plants)`` plants; returns the recorded arrays.

    The state of plant ``i`` is ``w = [plant (5), numerical substructure (6), controller (nc), inputs (5)]``
    with inputs ``[applied command, measured displacement, measured force, ground acceleration, its
    increment]``; one product ``z+ = F w`` advances all three parts.
    """
    ac, bc, cc, dc = ctrl
    npl, nc, n = len(plants), ac.shape[0], acc.size
    ip, inum, ictl = slice(0, 5), slice(5, 11), slice(11, 11 + nc)
    nz = 11 + nc
    i_u, i_xm, i_fm, i_g = nz, nz + 1, nz + 2, nz + 3
    F = np.zeros((npl, nz, nz + 5))
    for i, p in enumerate(plants):
        ad, bd, _, _ = hydraulic.discretize(p, fs)
        F[i, ip, ip], F[i, ip, i_u] = ad, bd[:, 0]
        mi = np.linalg.inv(M - np.diag([p.me, 0.0, 0.0]))
        a = np.block([[np.zeros((3, 3)), np.eye(3)],
                      [-mi @ (K - np.diag([p.ke, 0.0, 0.0])), -mi @ (C - np.diag([p.ce, 0.0, 0.0]))]])
        b = np.zeros((6, 2))
        b[3:, 0] = -mi @ M @ np.ones(3)
        b[3:, 1] = -mi[:, 0]
        adn, g1, g2 = _foh(a, b, 1.0 / fs)
        F[i, inum, inum], F[i, inum, i_fm] = adn, g1[:, 1]
        F[i, inum, i_g], F[i, inum, i_g + 1] = g1[:, 0], g2[:, 0]
        F[i, ictl, ictl], F[i, ictl, 5], F[i, ictl, i_xm] = ac, bc[:, 0], bc[:, 1]  # desired: floor 1
    # converters: readings in codes of ``lsb`` volts, clipped at the rails (force: only with clip_force)
    bits = hydraulic.CONVERTER_BITS
    lsb = 2.0 * hydraulic.RANGE_V / 2**bits
    cmin, cmax = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
    lo = np.array([cmin, cmin if clip_force else -np.inf])
    hi = np.array([cmax, cmax if clip_force else np.inf])
    sens = np.array([hydraulic.DISPLACEMENT_M_PER_V, hydraulic.FORCE_N_PER_V])
    to_code, from_code = 1.0 / (sens * lsb), sens * lsb
    # the command in D/A codes is c_u . w (the D term on the measured displacement included)
    c_u = np.zeros(nz + 5)
    c_u[ictl], c_u[5], c_u[i_xm] = cc[0], dc[0, 0], dc[0, 1]
    c_u /= hydraulic.DISPLACEMENT_M_PER_V * lsb
    u_lsb = hydraulic.DISPLACEMENT_M_PER_V * lsb
    rounding = 0.5 if quantize else 0.0
    floor = np.floor if quantize else (lambda x, out: x)
    rng = np.random.default_rng(seed)
    block = 4096
    desired = np.empty((n, npl))
    measured = np.empty((n, npl, 2))
    command = np.empty((n, npl))
    floors = np.empty((n, npl, 3)) if keep else None
    top, bottom = np.zeros((npl, 3)), np.zeros((npl, 3))
    w = np.zeros((npl, nz + 5))
    z = np.zeros((npl, nz, 1))
    ground = np.column_stack([acc, np.diff(acc, append=0.0)])
    u_prev = np.zeros(npl)
    with np.errstate(over="ignore", invalid="ignore"):  # a diverging loop is reported, not warned about
        for k in range(n):
            j = k % block
            if j == 0:
                noise = rng.standard_normal((block, npl, 2)) * (noise_v / lsb) + rounding
            code = w[:, 3:1:-1] * to_code  # plant displacement and force, in codes
            code += noise[j]
            floor(code, out=code)
            np.minimum(code, hi, out=code)
            np.maximum(code, lo, out=code)
            code *= from_code
            w[:, i_xm:i_fm + 1] = code
            u = w @ c_u
            u += rounding
            floor(u, out=u)
            np.minimum(u, cmax, out=u)
            np.maximum(u, cmin, out=u)
            u *= u_lsb
            desired[k], measured[k], command[k] = w[:, 5], code, u
            if keep:
                floors[k] = w[:, 5:8]
            np.maximum(top, w[:, 2:5], out=top)
            np.minimum(bottom, w[:, 2:5], out=bottom)
            w[:, i_u] = u if latency == 0 else u_prev
            u_prev = u
            w[:, i_g:] = ground[k]
            np.matmul(F, w[:, :, None], out=z)
            w[:, :nz] = z[:, :, 0]
    peaks = np.maximum(top, -bottom)
    diverged = ~(np.all(np.isfinite(measured), axis=(0, 2)) & np.all(np.isfinite(desired), axis=0)
                 & np.all(np.isfinite(peaks), axis=1))
    rail = hydraulic.RANGE_V * (1.0 - 1e-6)
    with np.errstate(invalid="ignore"):
        saturated = (np.any(np.abs(command) / hydraulic.DISPLACEMENT_M_PER_V >= rail, axis=0)
                     | np.any(np.abs(measured / sens) >= rail, axis=(0, 2)))
    return {"desired": desired, "measured": measured[:, :, 0], "command": command, "force": measured[:, :, 1],
            "floors": floors, "peaks": peaks, "saturated": saturated | diverged, "diverged": diverged}
