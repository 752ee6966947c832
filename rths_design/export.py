"""Whole-test bundles from design objects: numerical substructure, compensators, delays, cart model.

:func:`build_test_bundle` turns an identified shear building
(:class:`rths_design.sysid.building.ShearBuilding`), a split, compensators
(filter bundles from ``rths compensate``) and the identified delays into the
runtime's whole-test bundle (:mod:`rths_runtime.realizations`, schema in
``docs/rths-loops.md``).  Conventions:

* The numerical substructure is discretized exactly at the loop rate for
  inputs held over each sample (zero-order hold, ``expm`` of the augmented
  matrix) unless another method is asked for; the method is stated in the
  bundle.
* Every output row the runtime evaluates is ``C z[k+1] + D u[k]`` on the
  updated state; a row with horizon ``h`` predicts the output ``h`` seconds
  after the state's time with the last input held:
  ``C expm(A h)`` and ``C int_0^h expm(A s) ds B + D``.
* Delays (s): ``sensor`` is the lag of a measured acceleration behind the
  truth, ``actuator`` the lag from a command's sample index to its effect
  (table position, or the cart force: one sample of card latency plus half a
  sample of hold, ``1.5 / fs``).  The command rows predict over
  ``actuator - T/2 + sensor``; the recorded numerical signals are evaluated
  at the model's own time (horizon ``-T/2``), which is ``t_k - sensor``: an
  output with feed-through of the measured input (floor 1's acceleration in
  Realization 1 contains ``-V_s / m1``) has no causal value at ``t_k``.  The
  record states this lag (``test.num_time_lag``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy import linalg, signal

from rths_design.errors import InputError
from rths_runtime import rig as _rig
from rths_runtime.errors import BundleError
from rths_runtime.realizations import CONFIG_OF, ROLES, test_bundle_document

__all__ = [
    "DEFAULT_WASHOUT_HZ",
    "DEFAULT_DRIFT_HZ",
    "MAX_NEUTRAL_GAIN",
    "discretize_model",
    "prediction_row",
    "estimate_delay",
    "delays_from_record",
    "mass_path_lead",
    "mass_path_compensator",
    "sensor_model",
    "drift_filter",
    "hf_gain",
    "build_test_bundle",
    "table_overshoot",
    "trim_loop_delay",
    "nrmse",
    "frf_peaks",
]

#: Hz; corner ``w / 2 pi`` of the cart's drift filter ``D(s) = s^2 (s^2 + 4 w s + 6 w^2) / (s + w)^4``.
#: 0.1 Hz rather than 0.2 Hz: the in-band error ``4 (w / omega)^3`` is 8 times smaller and mode 1's added
#: damping nearly vanishes (twin NRMSE 6-13 % instead of ~20 %), but a bias ``b`` in the cart's relative
#: acceleration offsets it by ``6 b / w^2``, 4 times more: the rig must average the accelerometer bias
#: for about 2 s at start (``rths_runtime.realizations.R2_SETTLE``), see docs/rths-loops.md.
DEFAULT_WASHOUT_HZ = 0.1
#: Hz; natural frequency of the weak cart position loop that removes drift.
DEFAULT_DRIFT_HZ = 0.3
#: Largest accepted high-frequency loop gain of the Realization 2 mass path.
MAX_NEUTRAL_GAIN = 0.95
#: High-frequency loop gain ``(m_AMD + dm) / p |K_m H_s|`` the automatic mass-path compensator is designed to.
MASS_LOOP_GAIN = 0.93
#: Band (Hz) over which the automatic mass-path compensator is optimal: it holds both modes (1.32, 3.58 Hz).
MASS_BAND = (0.1, 5.0)
#: Bound on the automatic mass-path compensator's own gain (dB): the accelerometer noise it passes to the cart.
MASS_NOISE_GAIN_DB = 20.0
#: Above this frequency (Hz) the mass path counts as high frequency (twice :data:`MASS_BAND`'s upper edge).
MASS_HF_START = 10.0
#: The automatic mass-path compensator's loop-gain bound also holds for an accelerometer this much faster.
MASS_SENSOR_SPREAD = 0.1


def discretize_model(A, B, fs, method="zoh"):
    """Discretize ``x' = A x + B u`` at ``fs``.

    Parameters
    ----------
    A, B : array_like
        Continuous matrices (n x n, n x m).
    fs : float
        Sample rate, Hz.
    method : {"zoh", "tustin"}
        ``"zoh"``: exact for inputs held over each sample (the default);
        ``"tustin"``: bilinear (trapezoidal) rule.

    Returns
    -------
    Ad, Bd : ndarray
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    if method == "zoh":
        Ad, Bd = _transition(A, B, 1.0 / fs)
        return Ad, Bd
    if method == "tustin":
        Ad, Bd, _, _, _ = signal.cont2discrete((A, B, np.eye(A.shape[0]), np.zeros_like(B)), 1.0 / fs,
                                               method="bilinear")
        return Ad, Bd
    raise InputError(f"discretization method must be 'zoh' or 'tustin', got {method!r}")


def _transition(A, B, h):
    """``expm(A h)`` and ``int_0^h expm(A s) ds B`` (any sign of ``h``) from one augmented ``expm``."""
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    e = linalg.expm(aug * h)
    return e[:n, :n], e[:n, n:]


def prediction_row(A, B, C, D, horizon):
    """Row ``(C', D')`` that predicts ``C x + D u`` ``horizon`` s ahead with ``u`` held.

    Parameters
    ----------
    A, B : array_like
        Continuous model.
    C, D : array_like
        Output row (n,) and feed-through (m,).
    horizon : float
        s; may be negative (a look back).

    Returns
    -------
    C_pred, D_pred : ndarray
        ``C expm(A h)`` and ``C int_0^h expm(A s) ds B + D``.
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    phi, gam = _transition(A, B, float(horizon))
    C = np.asarray(C, float).ravel()
    return C @ phi, C @ gam + np.asarray(D, float).ravel()


def estimate_delay(u, y, fs, band=(0.5, 10.0), nperseg=4096):
    """Pure delay of ``y`` behind ``u`` from the phase slope of their FRF.

    Parameters
    ----------
    u, y : array_like
        Input and output, same length, sample rate ``fs``.
    fs : float
        Hz.
    band : (float, float)
        Frequencies used for the fit, Hz.
    nperseg : int
        Welch segment length.

    Returns
    -------
    float
        Delay, s: minus the least-squares slope of the unwrapped H1 phase
        against angular frequency (coherence-weighted).
    """
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    if u.shape != y.shape or u.size < 2 * nperseg:
        raise InputError(f"estimate_delay: need two equal-length signals of at least {2 * nperseg} samples")
    f, puy = signal.csd(u, y, fs=fs, nperseg=nperseg)
    _, puu = signal.welch(u, fs=fs, nperseg=nperseg)
    _, coh = signal.coherence(u, y, fs=fs, nperseg=nperseg)
    sel = (f >= band[0]) & (f <= band[1])
    if sel.sum() < 3:
        raise InputError(f"estimate_delay: band {band} Hz holds fewer than 3 frequencies")
    phase = np.unwrap(np.angle(puy[sel] / puu[sel]))
    w = 2 * np.pi * f[sel]
    slope = np.polyfit(w, phase, 1, w=np.sqrt(np.clip(coh[sel], 1e-6, 1.0)))[0]
    return float(-slope)


def delays_from_record(record, band=(0.5, 10.0)):
    """Table and accelerometer delays from an open-loop playback record.

    Parameters
    ----------
    record : object
        From :func:`rths_design.io.load_record`, with ``table_cmd``,
        ``table_pos`` and ``table_acc``.
    band : (float, float)
        Fit band, Hz.

    Returns
    -------
    dict
        ``table`` (s, command index to encoder position) and ``sensor`` (s,
        the accelerometer behind the encoder's second difference; the floor
        accelerometers are the same model as the table's).
    """
    fs = record.fs
    ch = record.channels
    for name in ("table_cmd", "table_pos", "table_acc"):
        if name not in ch:
            raise InputError(f"{getattr(record, 'path', 'record')}: lacks the channel {name!r}")
    cmd, pos, acc = (np.asarray(ch[n], float) for n in ("table_cmd", "table_pos", "table_acc"))
    enc_acc = np.zeros_like(pos)
    enc_acc[1:-1] = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) * fs * fs
    return {"table": estimate_delay(cmd, pos, fs, band), "sensor": estimate_delay(enc_acc, acc, fs, band)}


def table_overshoot(cmd, pos, fs, band=(0.5, 10.0), nperseg=4096):
    """Coefficient ``g`` of the table's in-band gain ``|G(j w)| = 1 + g w^2`` (s^2), by least squares.

    The position loop with velocity feed-forward overshoots in the band like
    a second-order system well above it; sending ``x - g x''`` instead of
    ``x`` cancels it to first order (acceleration feed-forward).

    Parameters
    ----------
    cmd, pos : array_like
        Table command and encoder position, m.
    fs : float
        Hz.
    band : (float, float)
        Fit band, Hz.
    nperseg : int
        Welch segment length.

    Returns
    -------
    float
        ``g``, s^2.
    """
    f, puy = signal.csd(cmd, pos, fs=fs, nperseg=nperseg)
    _, puu = signal.welch(cmd, fs=fs, nperseg=nperseg)
    sel = (f >= band[0]) & (f <= band[1])
    w2 = (2 * np.pi * f[sel]) ** 2
    mag = np.abs(puy[sel] / puu[sel])
    return float(np.sum(w2 * (mag - 1.0)) / np.sum(w2 * w2))


def mass_path_lead(delay, fs, max_gain):
    """First-order lead ``(1 + s T1) / (1 + s T2)`` for the Realization 2 mass path, as one SOS row.

    Parameters
    ----------
    delay : float
        Delay to compensate at low frequency, s (``T1 - T2``).
    fs : float
        Loop rate, Hz (Tustin discretization).
    max_gain : float
        High-frequency gain ``T1 / T2`` (> 1): the neutral loop gain is this
        times ``(m_AMD + dm) / p``, which must stay below 1.

    Returns
    -------
    list of list of float
        ``[[b0, b1, 0, 1, a1, 0]]`` in ``scipy.signal.sosfilt`` convention.
    """
    if not delay > 0 or not max_gain > 1:
        raise InputError(f"mass_path_lead: need delay > 0 s and max_gain > 1, got {delay!r}, {max_gain!r}")
    t2 = delay / (max_gain - 1.0)
    t1 = max_gain * t2
    k = 2.0 * fs
    b0, b1 = (1 + k * t1), (1 - k * t1)
    a0, a1 = (1 + k * t2), (1 - k * t2)
    return [[b0 / a0, b1 / a0, 0.0, 1.0, a1 / a0, 0.0]]


def sensor_model(delay, zeta=0.7):
    """Floor accelerometer model ``w^2 / (s^2 + 2 zeta w s + w^2)`` with DC group delay ``delay``.

    The capacitive floor accelerometers (and the twin's) are second-order
    low-passes; their delay in the band is ``2 zeta / w``, which is what
    :func:`delays_from_record` identifies, so ``w = 2 zeta / delay``.

    Parameters
    ----------
    delay : float
        Identified sensor delay, s (>= 0); 0 gives a flat sensor (gain 1).
    zeta : float
        Damping ratio of the low-pass (> 0; 0.7 on the twin).

    Returns
    -------
    control.TransferFunction
        Continuous, unit DC gain.

    Examples
    --------
    >>> import numpy as np
    >>> H = sensor_model(2 * 0.7 / (2 * np.pi * 50))
    >>> round(float(np.sqrt(H.den[0][0][-1]) / (2 * np.pi)), 6)
    50.0
    """
    import control as ct

    if not (math.isfinite(delay) and delay >= 0) or not (math.isfinite(zeta) and zeta > 0):
        raise InputError(f"sensor_model: need delay >= 0 s and zeta > 0, got {delay!r}, {zeta!r}")
    if delay == 0:
        return ct.tf([1.0], [1.0], dt=0)
    w = 2.0 * zeta / delay
    return ct.tf([w * w], [1.0, 2.0 * zeta * w, w * w])


def mass_path_compensator(sensor_delay, actuator_delay, fs, max_path_gain, *, sensor_zeta=0.7, band=MASS_BAND,
                          hf_start=MASS_HF_START, noise_gain_db=MASS_NOISE_GAIN_DB, pole_hz=100.0, n_poles=3,
                          sensor_spread=MASS_SENSOR_SPREAD):
    """Convex-optimal mass-path compensator ``K_m`` for Realization 2 (``mass=auto``).

    The mass path feeds the measured floor acceleration back as the cart's
    inertial force ``(m_AMD + dm) K_m a1``; the path it must cancel is the
    accelerometer ``H_s`` (:func:`sensor_model`) and the cart's force delay
    ``exp(-s actuator_delay)``.  With ``n_poles`` fixed real poles at
    ``pole_hz`` (matched), the numerator minimises the worst-case error
    ``|K_m H_s exp(-s tau_a) - 1|`` over ``band`` subject to unit DC gain,
    ``|K_m H_s| <= max_path_gain`` from ``hf_start`` to Nyquist (the
    neutral-loop bound: the loop gain there is ``(m_AMD + dm) / p`` times
    this) and ``|K_m| <= noise_gain_db`` there
    (:func:`rths_design.compensation.design_convex_discrete`).

    A phase error ``phi`` of this path at a mode acts as a damper
    ``(m_AMD + dm) omega phi`` on the floor and a gain error as a mass, so the
    band error matters more than for an open-loop compensator.  Against the
    first-order lead (:func:`mass_path_lead`) with the same loop gain bound the
    error at 3.58 Hz drops from 5.6 % / -1.6 deg to 1.1 % / -1.0 deg (the
    lead's gain rises through the band; -0.7 deg without ``sensor_spread``),
    because the sensor's roll-off above 50 Hz leaves room for ``K_m`` to rise
    there instead.

    Parameters
    ----------
    sensor_delay, actuator_delay : float
        s; the sensor delay sets the accelerometer model.
    fs : float
        Loop rate, Hz.
    max_path_gain : float
        Bound on ``|K_m H_s|`` above ``hf_start`` (linear, > 1).
    sensor_zeta : float
        Damping of the accelerometer model.
    band : (float, float)
        Hz.
    hf_start : float
        Hz.
    noise_gain_db : float
        Bound on ``|K_m|`` above ``hf_start``, dB.
    pole_hz : float
        The fixed poles' frequency, Hz.
    n_poles : int
        Number of fixed poles (the numerator has ``n_poles + 2`` taps).
    sensor_spread : float
        The path bound also holds for a sensor up to this fraction faster
        than the model (``|K_m|`` rises where the sensor rolls off, so a
        faster sensor than modelled raises the loop gain: with 0 a sensor
        10 % faster already takes the loop gain from 0.93 to 1.10, neutral
        and unstable at any delay).  A slower sensor only lowers it.

    Returns
    -------
    sos : list of list of float
        Sections in ``scipy.signal.sosfilt`` convention.
    info : dict
        The design's residuals and gains (``design_convex_discrete``'s ``info``).
    """
    from rths_design.compensation.convex import design_convex_discrete, laguerre_poles

    if not max_path_gain > 1:
        raise InputError(f"mass_path_compensator: max_path_gain must be > 1, got {max_path_gain!r}")
    if not (math.isfinite(sensor_spread) and 0 <= sensor_spread < 1):
        raise InputError(f"mass_path_compensator: sensor_spread must be in [0, 1), got {sensor_spread!r}")
    fast = sensor_model(sensor_delay / (1.0 + sensor_spread), sensor_zeta)
    D = design_convex_discrete(sensor_model(sensor_delay, sensor_zeta), float(actuator_delay), band, fs,
                               poles=laguerre_poles(pole_hz, n_poles), n_taps=n_poles + 2,
                               max_hf_gain_db=noise_gain_db, hf_start=hf_start,
                               path_gain_db=20 * math.log10(max_path_gain), path_start=hf_start,
                               path_plants=[(fast, float(actuator_delay))])
    return [list(map(float, row)) for row in np.asarray(D.sos)], D.info


def drift_filter(washout_hz, fs):
    """The cart's drift filter as a discrete state-space block (relative acceleration in).

    ``D(s) = s^2 (s^2 + 4 w s + 6 w^2) / (s + w)^4`` with ``w = 2 pi
    washout_hz``: ``D - 1 = -(4 w^3 s + w^4) / (s + w)^4``, so inside the band
    it differs from 1 only at third order in ``w / omega`` (no added damping),
    and a constant input offsets the position by ``6 / w^2`` times it.
    Outputs: ``x = D / s^2`` (m per m/s^2), ``v = D / s``, ``a = D``;
    discretized exactly for a held input (zero-order hold).

    Parameters
    ----------
    washout_hz : float
        Corner ``w / 2 pi``, Hz.
    fs : float
        Loop rate, Hz.

    Returns
    -------
    dict
        ``{"A", "B", "outputs": {"x", "v", "a"}}`` for the bundle's ``cart.drift``.
    """
    if not 0 < washout_hz < fs / 2:
        raise InputError(f"washout_hz must be in (0, fs/2), got {washout_hz!r}")
    w = 2 * math.pi * washout_hz
    num = [1.0, 4 * w, 6 * w * w]
    den = np.poly([-w] * 4)
    # controllable canonical form of x = num/den a; v = s x, a = s^2 x
    A = np.zeros((4, 4))
    A[:3, 1:] = np.eye(3)
    A[3, :] = -den[1:][::-1]
    B = np.zeros((4, 1))
    B[3, 0] = 1.0
    cx = np.array([num[2], num[1], num[0], 0.0])
    cv = np.array([0.0, num[2], num[1], num[0]])
    # s^2 x = s * (cv . z): shift once more, using z4' = -den z + a
    ca = np.array([0.0, 0.0, num[2], num[1]]) + num[0] * A[3, :]
    da = num[0] * 1.0
    Ad, Bd = discretize_model(A, B, fs, "zoh")
    dt = 1.0 / fs
    out = {}
    for name, c, d in (("x", cx, 0.0), ("v", cv, 0.0), ("a", ca, da)):
        cp, dp = prediction_row(A, B, c, [d], -0.5 * dt)  # held input: evaluate at the interval's middle
        out[name] = {"C": [float(v) for v in cp], "D": [float(v) for v in dp], "horizon": -0.5 * dt}
    return {"A": Ad.tolist(), "B": Bd.tolist(), "outputs": out, "washout_hz": float(washout_hz),
            "form": "s^2 (s^2 + 4 w s + 6 w^2) / (s + w)^4"}


def hf_gain(sos, fs, f_lo, sensor=None):
    """Largest gain of a discrete filter (times a sensor model) above a frequency.

    Parameters
    ----------
    sos : array_like
        Sections in ``scipy.signal.sosfilt`` convention.
    fs : float
        Sample rate, Hz.
    f_lo : float
        Lowest frequency considered, Hz (up to Nyquist).
    sensor : control.LTI, optional
        Continuous sensor ahead of the filter (:func:`sensor_model`); its
        magnitude multiplies the filter's.

    Returns
    -------
    float
        ``max |K(e^{j w T}) H_s(j w)|`` (-).
    """
    f = np.linspace(f_lo, fs / 2, 2000)
    _, h = signal.sosfreqz(np.asarray(sos, float), worN=f, fs=fs)
    g = np.abs(h)
    if sensor is not None:
        g = g * np.abs(np.asarray(sensor(2j * np.pi * f), complex).ravel())
    return float(np.max(g))


def _stories(building):
    try:
        m = np.asarray(building.masses, float).ravel()
        k = np.asarray(building.stiffness, float).ravel()
        c = np.asarray(building.damping, float).ravel()
    except AttributeError as exc:
        raise InputError(f"building: expected a ShearBuilding (masses, stiffness, damping), "
                         f"got {type(building).__name__}") from exc
    return m, k, c


def _rows(A, B, C, D, horizon):
    cp, dp = prediction_row(A, B, C, D, horizon)
    return {"C": [float(v) for v in cp], "D": [float(v) for v in dp], "horizon": float(horizon)}


def _numerical_r1(building, split, fs, method, h_cmd, h_rec):
    m, k, c = _stories(building)
    bottom, _ = building.substructure(split)
    A, B = np.asarray(bottom.A), np.asarray(bottom.B)
    Cc, Dc = np.asarray(bottom.C), np.asarray(bottom.D)
    Ad, Bd = discretize_model(A, B, fs, method)
    s = split
    e_v = np.zeros(2 * s)
    e_v[2 * s - 1] = 1.0
    dt = 1.0 / fs
    outputs = {
        "x_cmd": _rows(A, B, Cc[0], Dc[0], h_cmd),
        "floor1_acc": _rows(A, B, Cc[1], Dc[1], h_rec),
        "xdd_cmd": _rows(A, B, Cc[1], Dc[1] - np.array([1.0, 0.0]), h_cmd),
        "x": _rows(A, B, Cc[0], Dc[0], h_rec),
        "v": _rows(A, B, e_v, np.zeros(2), h_rec),
    }
    doc = _numerical_doc(Ad, Bd, ["xg_acc", "Vs"], [str(x) for x in bottom.state_labels], outputs, m, k, c,
                         split, fs, method, dt)
    doc["reference"] = _reference_doc(building, split, fs, method)
    return doc


def _numerical_r2(building, split, fs, method, h_cmd, h_rec):
    m, k, c = _stories(building)
    _, top = building.substructure(split)
    A, B = np.asarray(top.A), np.asarray(top.B)
    Cc, Dc = np.asarray(top.C), np.asarray(top.D)
    Ad, Bd = discretize_model(A, B, fs, method)
    nt = A.shape[0] // 2
    e_u = np.zeros(2 * nt)
    e_u[0] = 1.0
    e_w = np.zeros(2 * nt)
    e_w[nt] = 1.0
    outputs = {
        "Vs_cmd": _rows(A, B, Cc[-1], Dc[-1], h_cmd),
        "Vs": _rows(A, B, Cc[-1], Dc[-1], h_rec),
        "floor2_acc": _rows(A, B, Cc[0], Dc[0], h_rec),
        "u": _rows(A, B, e_u, [0.0], h_rec),
        "w": _rows(A, B, e_w, [0.0], h_rec),
    }
    doc = _numerical_doc(Ad, Bd, ["floor1_acc"], [str(x) for x in top.state_labels], outputs, m, k, c, split,
                         fs, method, 1.0 / fs)
    doc["reference"] = _reference_doc(building, split, fs, method)
    return doc


def _reference_doc(building, split, fs, method):
    """The whole reference building, discretized, with the rows the runtime's pre-run checks use."""
    m, _, _ = _stories(building)
    n = m.size
    full = building.state_space()
    A, B, C = np.asarray(full.A), np.asarray(full.B), np.asarray(full.C)
    Ad, Bd = discretize_model(A, B, fs, method)
    s = int(split)

    def unit(i):
        e = np.zeros(2 * n)
        e[i] = 1.0
        return e

    rows = {"x": unit(s - 1), "v": unit(n + s - 1), "u": unit(s) - unit(s - 1), "w": unit(n + s) - unit(n + s - 1),
            "a1": C[s - 1], "Vs": m[s:] @ C[s:]}
    return {"A": Ad.tolist(), "B": Bd.tolist(), "inputs": ["xg_acc"],
            "outputs": {k: {"C": [float(v) for v in r], "D": [0.0], "horizon": 0.0} for k, r in rows.items()}}


def _numerical_doc(Ad, Bd, inputs, states, outputs, m, k, c, split, fs, method, dt):
    return {
        "model": "shear_building",
        "split": int(split),
        "stories": {"masses": m.tolist(), "stiffness": k.tolist(), "damping": c.tolist()},
        "discretization": {"method": method, "fs": float(fs),
                           "note": "exact for inputs held over each sample" if method == "zoh" else "bilinear"},
        "inputs": inputs,
        "states": states,
        "A": Ad.tolist(),
        "B": Bd.tolist(),
        "outputs": outputs,
    }


def _load_compensators(compensators, realization, fs):
    """Role -> filter entry from ``{role: path or filter-bundle document or sos list}``."""
    from rths_runtime.bundle import load_bundle

    out = {}
    for role, spec in (compensators or {}).items():
        if role not in ROLES[realization]:
            raise InputError(f"compensator role {role!r} is not used by Realization {realization} "
                             f"(roles: {', '.join(ROLES[realization])})")
        if isinstance(spec, (str, Path)):
            try:
                fb = load_bundle(spec, fs=fs)
            except BundleError as exc:
                raise InputError(str(exc)) from None
            if role in fb.filters:
                name = role
            elif len(fb.filters) == 1:
                name = next(iter(fb.filters))
            else:
                raise InputError(f"{spec}: has filters {', '.join(sorted(fb.filters))} and none is named {role!r}; "
                                 f"the compensator role {role!r} is missing")
            entry = fb.document["filters"][name]
            out[role] = {"sos": entry["sos"], "input": entry["input"], "output": entry["output"],
                         "provenance": dict(entry.get("provenance", {}), file=str(spec), filter=name)}
        elif isinstance(spec, dict):
            out[role] = spec
        else:
            raise InputError(f"compensator {role!r}: expected a filter-bundle path or a filter entry")
        unit = "m" if role == "table" else "m/s^2"
        out[role]["input"] = {"name": out[role]["input"]["name"], "unit": unit}
        out[role]["output"] = {"name": out[role]["output"]["name"], "unit": unit}
    return out


def build_test_bundle(realization, building, split, fs=_rig.DEFAULT_RATE, *, delays=None, compensators=None,
                      method="zoh", rig_floor_mass=None, cart_mass=None, cart=None, washout_hz=DEFAULT_WASHOUT_HZ,
                      drift_hz=DEFAULT_DRIFT_HZ, mass_lead_gain=1.3, mass_loop_gain=MASS_LOOP_GAIN,
                      mass_sensor_spread=MASS_SENSOR_SPREAD, sensor_zeta=0.7, cart_velocity="command", limits=None,
                      detector=None, provenance=None):
    """Whole-test bundle document for Realization 1 or 2 from design objects.

    Parameters
    ----------
    realization : int
        1 (numerical bottom, twin/rig ``top``) or 2 (physical bottom, ``bottom``).
    building : ShearBuilding
        The reference structure (identified), story 1 at the bottom.
    split : int
        Floors in the bottom part.  Realization 1: the physical part is the
        one story above (``n - split == 1``); Realization 2: the physical part
        is story 1 (``split == 1``).
    fs : float
        Loop rate, Hz.
    delays : dict, optional
        ``sensor`` and ``actuator`` (s); default sensor 0, actuator 0 (R1) or
        ``1.5 / fs`` (R2, the card's latency plus the hold).
    compensators : dict, optional
        Role -> filter-bundle path or filter entry; R2's ``mass`` may be
        ``"auto"``: the convex-optimal mass-path compensator
        (:func:`mass_path_compensator`) for the accelerometer
        (:func:`sensor_model` of ``sensor``, damping ``sensor_zeta``) and
        the ``actuator`` delay, at loop gain ``mass_loop_gain``; or
        ``"lead"``: a first-order lead (:func:`mass_path_lead`) over
        ``sensor + actuator`` with gain ``mass_lead_gain``.
    method : str
        Discretization of the numerical substructure ("zoh" exact, default).
    rig_floor_mass : float, optional
        R2: the physical floor's plate mass ``p`` on the rig without the cart, kg
        (default the twin's nominal plate).
    cart_mass : float, optional
        R2: ``m_AMD`` (default the cart with two weights).
    cart : CartDriveModel, optional
        R2: identified cart drive (default the datasheet's,
        :meth:`CartDriveModel.nominal` with two weights).
    washout_hz, drift_hz : float
        R2: washout corner of the doubly integrated position and natural
        frequency of the weak cart position loop, Hz (defaults
        :data:`DEFAULT_WASHOUT_HZ`, 0.1 Hz, which needs the 2 s start-up
        bias average :func:`rths_runtime.realizations.open_test_rig` uses
        for Realization 2, and :data:`DEFAULT_DRIFT_HZ`).
    mass_lead_gain : float
        High-frequency gain of the ``mass=lead`` compensator.
    mass_loop_gain : float
        High-frequency loop gain ``(m_AMD + dm) / p |K_m H_s|`` of the
        ``mass=auto`` design (below :data:`MAX_NEUTRAL_GAIN`).
    mass_sensor_spread : float
        ``mass=auto``: the loop-gain bound also holds for an accelerometer
        this fraction faster than its model (:func:`mass_path_compensator`).
    sensor_zeta : float
        R2: damping of the floor accelerometer model (:func:`sensor_model`)
        used by ``mass=auto`` and by the high-frequency loop-gain check.
    cart_velocity : {"encoder", "command"}
        R2: velocity used for the back-EMF and friction compensation.
    limits, detector, provenance : dict, optional
        Copied into the bundle.

    Returns
    -------
    dict
        The sealed document (write it with
        :func:`rths_runtime.realizations.write_test_bundle`).
    """
    if realization not in (1, 2):
        raise InputError(f"realization must be 1 or 2, got {realization!r}")
    m, k, c = _stories(building)
    n = m.size
    if int(split) != split or not 1 <= split < n:
        raise InputError(f"split must be an integer in 1..{n - 1} for {n} stories, got {split!r}")
    if realization == 1 and n - split != 1:
        raise InputError(f"split: Realization 1 tests one physical story (the rig's top unit), so split must be "
                         f"{n - 1} for {n} stories, got {split}")
    if realization == 2 and split != 1:
        raise InputError(f"split: Realization 2 tests the physical bottom story, so split must be 1, got {split}")
    dt = 1.0 / fs
    d = {"sensor": 0.0, "actuator": 0.0 if realization == 1 else 1.5 * dt}
    given = dict(delays or {})
    acc_ff = float(given.pop("table_acc_ff", 0.0)) if realization == 1 else 0.0
    given.pop("table_acc_ff", None)
    table = given.pop("table", None)  # delays_from_record's name for the table lag
    if table is not None and realization == 1:
        given.setdefault("actuator", table)
    for key, value in given.items():
        if key not in d:
            raise InputError(f"delays: unknown delay {key!r} (known: sensor, actuator, table, table_acc_ff)")
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
            raise InputError(f"delays.{key} must be a number of s >= 0, got {value!r}")
        d[key] = float(value)
    if not math.isfinite(acc_ff):
        raise InputError(f"delays.table_acc_ff must be finite, got {acc_ff!r}")
    comps = dict(compensators or {})
    auto_mass = comps.get("mass") if comps.get("mass") in ("auto", "lead") else None
    if auto_mass:
        del comps["mass"]
    entries = _load_compensators(comps, realization, fs)
    # A sensor compensator is taken to remove the sensor delay it was designed for.
    tau_s = 0.0 if ("floor2_acc" in entries if realization == 1 else "floor1_acc" in entries) else d["sensor"]
    tau_a = 0.0 if (realization == 1 and "table" in entries) else d["actuator"]
    h_cmd = tau_a - 0.5 * dt + tau_s
    h_rec = -0.5 * dt  # the model's own time, t_k - tau_s: an output with feed-through has no causal value later
    prov = {"tool": "rths bundle", "building": {"masses": m.tolist(), "stiffness": k.tolist(),
                                                 "damping": c.tolist()}, "split": int(split)}
    prov.update(provenance or {})
    if realization == 1:
        numerical = _numerical_r1(building, split, fs, method, h_cmd, h_rec)
        params = {"m1": float(m[split - 1]), "m2": float(m[split]), "table_acc_ff": acc_ff}
        return test_bundle_document(fs, 1, CONFIG_OF[1], numerical=numerical, parameters=params, delays=d,
                                    compensators=entries, limits=limits, detector=detector,
                                    channels={"measured": "floor2_acc", "command": "table_cmd"},
                                    provenance=prov)
    from rths_design.sysid.cart import CartDriveModel
    from rths_runtime.twin.params import TwinParams

    nominal = TwinParams()
    p = float(nominal.plate_mass if rig_floor_mass is None else rig_floor_mass)
    m_amd = float(_rig.CART_DESIGN_MASS if cart_mass is None else cart_mass)
    drive = cart if cart is not None else CartDriveModel.nominal(n_weights=2)
    dm = float(m[0] - (p + m_amd))
    if not (p > 0 and m_amd > 0):
        raise InputError(f"rig_floor_mass and cart_mass must be > 0 kg, got {p!r}, {m_amd!r}")
    if dm < 0:
        raise InputError(f"building: floor 1 of the reference ({m[0]:.4g} kg) is lighter than the rig's floor plus "
                         f"cart ({p + m_amd:.4g} kg); the mass correction dm would be negative")
    sensor = sensor_model(d["sensor"], sensor_zeta)
    io = {"input": {"name": "floor1_acc", "unit": "m/s^2"}, "output": {"name": "floor1_acc", "unit": "m/s^2"}}
    if auto_mass == "lead":
        sos = mass_path_lead(d["sensor"] + d["actuator"], fs, mass_lead_gain)
        entries["mass"] = dict(io, sos=sos, provenance={"design": "first-order lead (1 + s T1)/(1 + s T2), Tustin",
                                                        "delay": d["sensor"] + d["actuator"],
                                                        "hf_gain": mass_lead_gain})
    elif auto_mass == "auto":
        if not 0 < mass_loop_gain < MAX_NEUTRAL_GAIN:
            raise InputError(f"mass_loop_gain must be in (0, {MAX_NEUTRAL_GAIN}), got {mass_loop_gain!r}")
        sos, info = mass_path_compensator(d["sensor"], d["actuator"], fs, mass_loop_gain * p / (m_amd + dm),
                                          sensor_zeta=sensor_zeta, sensor_spread=mass_sensor_spread)
        entries["mass"] = dict(io, sos=sos, provenance={
            "design": "convex-optimal (mass_path_compensator): worst-case |K_m H_s exp(-s tau_a) - 1| over the band",
            "band_hz": list(MASS_BAND), "sensor_delay": d["sensor"], "sensor_zeta": sensor_zeta,
            "actuator_delay": d["actuator"], "loop_gain": mass_loop_gain, "sensor_spread": mass_sensor_spread,
            "worst_error": info["residuals"]["worst_error"], "noise_gain_db": info["hf_gain_db"]})
    if "mass" not in entries:
        raise InputError("Realization 2 needs a compensator for role 'mass' (the mass-correction path): give "
                         "--compensator mass=COMP.json, mass=auto or mass=lead")
    gain = hf_gain(entries["mass"]["sos"], fs, MASS_HF_START, sensor) * (m_amd + dm) / p
    if gain >= MAX_NEUTRAL_GAIN:
        raise InputError(f"compensator 'mass': high-frequency loop gain (m_AMD + dm)/p |K_m H_s| = {gain:.3g} must "
                         f"stay below {MAX_NEUTRAL_GAIN} (neutral loop: every delay destabilizes it otherwise)")
    numerical = _numerical_r2(building, split, fs, method, h_cmd, h_rec)
    alpha = float(drive.force_per_volt)
    w = 2 * math.pi * drift_hz
    kd = max(0.0, (2 * 0.7 * w * m_amd - float(drive.damping)) / alpha)
    cart_doc = {"force_per_volt": alpha, "damping": float(drive.damping), "coulomb": float(drive.coulomb),
                "v_smooth": 1e-3, "washout_hz": float(washout_hz), "cart_kp": m_amd * w * w / alpha,
                "cart_kd": kd, "drift": drift_filter(washout_hz, fs), "model": {"mass": float(drive.mass)},
                "velocity": cart_velocity}
    params = {"m2": float(m[1]), "m_amd": m_amd, "dm": dm, "p": p, "m1_reference": float(m[0]),
              "table_acc_ff": acc_ff}
    prov["neutral_gain"] = gain
    return test_bundle_document(fs, 2, CONFIG_OF[2], numerical=numerical, parameters=params, delays=d,
                                compensators=entries, cart=cart_doc, limits=limits, detector=detector,
                                channels={"measured": "floor1_acc", "command": "cart1"},
                                required_roles=["mass"], provenance=prov)


def trim_loop_delay(ground_acc, floor_acc, fs, building, floor=2, band=(0.8, 6.0), span=0.003, nperseg=8192,
                    reference=None, method="time", cutoff=20.0):
    """Residual loop delay of a Realization 1 trial run.

    The delays the bundle compensates are identified open loop (table and
    sensor separately); what is left over in the closed loop (a fraction of a
    sample of timing, the table's in-band dynamics) shows as a shift of the
    second mode and of its damping.  The loop model
    :func:`rths_design.stability.realization1` gives how a residual delay
    ``d`` (``d < 0``: over-compensation) changes the floor's response,
    ``M(d)``, and ``d`` is fitted so that the trial matches the target:

    * ``method="time"`` (default): the loop model's response ``M(d) a_g`` to
      the trial's own ground acceleration (a linear convolution) against the
      trial's measured floor acceleration, both low-passed at ``cutoff``:
      least squares in time, the NRMSE the test is judged by, so the modes'
      peaks weigh as much as they do in the response.  The ``d`` at which
      the model reproduces the trial is the residual the trial had.
    * ``method="frf"``: least squares on the log of the complex ratio of
      Welch FRFs, against ``M(0)`` or a measured FRF of the reference
      structure (``reference``).  Measured on the twin this is ill-conditioned:
      Welch segments (8 s) are wider than the modes' half-power bands
      (0.03 Hz), and the answer moves from -0.9 to +0.5 ms with the segment
      length and band while the earthquakes' NRMSE optimum stays at
      -0.4 ms; kept for comparison.

    Parameters
    ----------
    ground_acc, floor_acc : array_like
        Ground acceleration the numerical story was driven with and a floor's
        absolute acceleration (m/s^2), from a trial run (BLWN), as recorded:
        both lag the truth by the sensor delay.
    fs : float
        Hz.
    building : ShearBuilding
        The reference structure of the test (identified).
    floor : int
        Which floor's acceleration ``floor_acc`` is (1 or 2).
    band : (float, float)
        ``method="frf"``: frequencies used, Hz.
    span : float
        Residual delays searched in ``[-span, span]``, s.
    nperseg : int
        ``method="frf"``: Welch segment length.
    reference : (array_like, array_like), optional
        ``method="frf"``: ground and the same floor's acceleration of the
        reference structure's own test (m/s^2).
    method : {"time", "frf"}
        See above.
    cutoff : float
        ``method="time"``: low-pass of the comparison, Hz.

    Returns
    -------
    float
        The residual delay, s: add it to ``delays.sensor``.
    """
    from scipy import fft, optimize

    from rths_design.stability.loops import realization1

    if method not in ("time", "frf"):
        raise InputError(f"method must be 'time' or 'frf', got {method!r}")
    if reference is not None and method != "frf":
        raise InputError("trim_loop_delay: a measured reference is used by method='frf' only")
    loop = realization1(building)
    key = f"floor{floor}"
    if method == "time":
        ag = np.asarray(ground_acc, float)
        y = np.asarray(floor_acc, float)
        if ag.shape != y.shape or ag.ndim != 1 or ag.size < 16:
            raise InputError(f"ground_acc and floor_acc must be 1-D of equal length, got {ag.shape}, {y.shape}")
        n = ag.size
        # padding covers the lightly damped modes' decay (1/(zeta w) ~ 10 s): the products are linear convolutions
        length = fft.next_fast_len(4 * n)
        f = fft.rfftfreq(length, 1.0 / fs)
        keep = (f > 0) & (f <= cutoff)
        AG = fft.rfft(ag, length)[keep]
        spec = np.zeros(f.size, complex)

        def inverse(values):
            spec[keep] = values
            return fft.irfft(spec, length)[:n]

        y_lp = inverse(fft.rfft(y, length)[keep])

        def cost(d):
            return float(np.sum((y_lp - inverse(loop.frf(f[keep], tau=d)[key] * AG)) ** 2))
    else:
        f, H = _coherent_frf(ground_acc, floor_acc, fs, band, nperseg)
        base = loop.frf(f, tau=0.0)[key]
        if reference is not None:
            _, target = _coherent_frf(reference[0], reference[1], fs, band, nperseg, freqs=f)
        else:
            target = base

        def cost(d):
            change = loop.frf(f, tau=d)[key] / base
            return float(np.sum(np.abs(np.log(H / (target * change))) ** 2))

    res = optimize.minimize_scalar(cost, bounds=(-span, span), method="bounded", options={"xatol": 1e-6})
    return float(res.x)


def _coherent_frf(u, y, fs, band, nperseg, freqs=None):
    u = np.asarray(u, float)
    y = np.asarray(y, float)
    f, puy = signal.csd(u, y, fs=fs, nperseg=nperseg)
    _, puu = signal.welch(u, fs=fs, nperseg=nperseg)
    if freqs is not None:
        idx = np.searchsorted(f, freqs)
        return f[idx], puy[idx] / puu[idx]
    _, coh = signal.coherence(u, y, fs=fs, nperseg=nperseg)
    sel = (f >= band[0]) & (f <= band[1]) & (coh > 0.9)
    if sel.sum() < 5:
        raise InputError("trim_loop_delay: fewer than 5 coherent frequencies in the band; run a longer trial")
    return f[sel], puy[sel] / puu[sel]


def nrmse(signal_, reference, fs, cutoff=20.0):
    """Normalized RMS error ``rms(e) / rms(reference)`` after a zero-phase low-pass of both.

    Parameters
    ----------
    signal_, reference : array_like
        Same length, same sample rate (absolute accelerations, m/s^2).
    fs : float
        Hz.
    cutoff : float
        4th-order Butterworth low-pass applied forward-backward to both, Hz
        (20 Hz: twice the compensation band).

    Returns
    -------
    float
    """
    from rths_design.evaluation import response_errors

    return response_errors(signal_, reference, fs, lowpass_hz=cutoff)["nrmse"]


def frf_peaks(u, y, fs, bands, nperseg=16384):
    """Resonance peaks of the H1 FRF ``y/u``: frequency (Hz, parabolic interpolation of ln|H|) and level (dB).

    Parameters
    ----------
    u, y : array_like
        Input and output.
    fs : float
        Hz.
    bands : sequence of (float, float)
        One search band per mode, Hz.
    nperseg : int
        Welch segment length.

    Returns
    -------
    list of (float, float)
    """
    f, puy = signal.csd(u, y, fs=fs, nperseg=nperseg)
    _, puu = signal.welch(u, fs=fs, nperseg=nperseg)
    mag = np.abs(puy / puu)
    out = []
    for lo, hi in bands:
        sel = np.flatnonzero((f > lo) & (f < hi))
        if sel.size < 3:
            raise InputError(f"frf_peaks: band ({lo}, {hi}) Hz holds fewer than 3 frequencies")
        i = int(sel[np.argmax(mag[sel])])
        y0, y1, y2 = np.log(mag[i - 1:i + 2])
        shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
        peak = y1 - 0.25 * (y0 - y2) * shift
        out.append((float(f[i] + shift * (f[1] - f[0])), float(20 * np.log10(np.e) * peak)))
    return out
