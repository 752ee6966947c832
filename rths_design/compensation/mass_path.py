"""Realization 2's mass path and the cart's drift filter: designs, sensor model and the loop-gain check.

The mass path feeds the measured floor-1 acceleration back as the cart's
inertial force ``(m_AMD + dm) K_m a1`` (docs/rths-loops.md).  With the
floor accelerometer ``H_s`` (:func:`sensor_model`) in the path, the loop is
neutral: its high-frequency loop gain ``(m_AMD + dm) / p |K_m H_s|``
(:func:`path_hf_gain` times the mass ratio) must stay below
:data:`MAX_NEUTRAL_GAIN`, or every delay destabilizes it.  ``K_m`` is either
the first-order lead :func:`mass_path_lead` or the convex-optimal design
:func:`mass_path_compensator`.  The cart's drift filter
(:func:`drift_filter`) turns the relative acceleration into the position,
velocity and acceleration the cart follows, with the drift washed out.

Units: SI (s, Hz, kg); filters in ``scipy.signal.sosfilt`` second-order
sections.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from scipy import signal

from rths_design.compensation.statespace import discretize_model, prediction_row
from rths_design.errors import InputError

__all__ = [
    "DEFAULT_WASHOUT_HZ",
    "DEFAULT_DRIFT_HZ",
    "MAX_NEUTRAL_GAIN",
    "MASS_LOOP_GAIN",
    "MASS_BAND",
    "MASS_NOISE_GAIN_DB",
    "MASS_POLES",
    "MASS_HF_START",
    "MASS_SENSOR_SPREAD",
    "mass_path_lead",
    "sensor_model",
    "mass_path_compensator",
    "drift_filter",
    "drift_polynomials",
    "DRIFT_ORDER",
    "DRIFT_ZEROS",
    "path_hf_gain",
]

#: Hz; corner ``w / 2 pi`` of the cart's drift filter (:func:`drift_filter`).  With the seventh-order,
#: three-zero form the in-band error at 1.32 Hz is 0.15 % and the accelerometer's white noise makes 7.7 mm
#: rms of cart wander per 0.1 m/s^2 rms per sample of relative acceleration, against 15.3 mm for the former
#: fourth-order form at 0.1 Hz, and a bias no lasting offset; see docs/rths-loops.md.
DEFAULT_WASHOUT_HZ = 0.2
#: Poles of the drift filter (all at ``-w``): 7 (6 gives half the in-band accuracy's worth: Kobe on the twin
#: 11.0 / 9.5 % NRMSE against 5.1 / 3.2 %, docs/rths-loops.md).
DRIFT_ORDER = 7
#: Zeros of the drift filter at ``s = 0``: 3, so a constant bias leaves no cart offset.
DRIFT_ZEROS = 3
#: Hz; natural frequency of the weak cart position loop that removes drift.
DEFAULT_DRIFT_HZ = 0.3
#: Largest accepted high-frequency loop gain of the Realization 2 mass path.
MAX_NEUTRAL_GAIN = 0.95
#: High-frequency loop gain ``(m_AMD + dm) / p |K_m H_s|`` the automatic mass-path compensator is designed to.
MASS_LOOP_GAIN = 0.93
#: Band (Hz) over which the automatic mass-path compensator is optimal: it holds both modes (1.32, 3.58 Hz).
MASS_BAND = (0.1, 5.0)
#: Bound on the automatic mass-path compensator's own gain (dB): the accelerometer noise it passes to the cart.
#: 26 dB with :data:`MASS_POLES` 5: the path's phase lag at the second mode is what limits Realization 2 once
#: the noise is down (a lag ``phi`` is a damper ``(m_AMD + dm) omega phi`` on floor 1): on unit 2 of the test
#: matrix -31.7 mrad at 3.65 Hz with 3 poles and 20 dB, +21 % on the hybrid's second-mode damping and a 6.8 %
#: floor-1 error without noise; -14.0 mrad with 5 poles and 26 dB, 4.6 %.  With the noise the floors' error above
#: 4.5 Hz did not change; 6 poles, or 5 with 32 dB, cannot meet the loop-gain bound.
MASS_NOISE_GAIN_DB = 26.0
#: Fixed poles of the automatic mass-path compensator (its numerator has two more taps).
MASS_POLES = 5
#: Above this frequency (Hz) the mass path counts as high frequency (twice :data:`MASS_BAND`'s upper edge).
MASS_HF_START = 10.0
#: The automatic mass-path compensator's loop-gain bound also holds for an accelerometer this much faster.
MASS_SENSOR_SPREAD = 0.1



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
                          hf_start=MASS_HF_START, noise_gain_db=MASS_NOISE_GAIN_DB, pole_hz=100.0, n_poles=MASS_POLES,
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
    error at 3.58 Hz drops from 5.6 % / -1.6 deg to 1.3 % / -0.76 deg (4.46 ms
    sensor, the defaults; the lead's gain rises through the band), because the
    sensor's roll-off above 50 Hz leaves room for ``K_m`` to rise there
    instead.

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



def drift_polynomials(washout_hz, order=DRIFT_ORDER, zeros=DRIFT_ZEROS):
    """Continuous numerator and denominator of the cart's drift filter ``D(s)`` (descending powers of ``s``).

    ``D(s) = 1 - L(s) / (s + w)^N`` with ``w = 2 pi washout_hz``, ``N =
    order`` and ``L`` the ``zeros`` lowest-order terms of ``(s + w)^N``:
    the numerator is ``(s + w)^N`` without them, so ``D`` has ``zeros``
    zeros at ``s = 0`` and ``D - 1 ~ -C(N, k - 1) (w / s)^(N - k + 1)``
    inside the band (``k = zeros``).

    Parameters
    ----------
    washout_hz : float
        Corner ``w / 2 pi`` (the poles' frequency), Hz.
    order : int
        ``N``, the number of poles at ``-w``.
    zeros : int
        ``k`` (2 <= k < N): with 3 the position ``D / s^2`` has a zero at
        ``s = 0``, so a constant input leaves no offset.

    Returns
    -------
    num, den : list of float
    """
    if not (isinstance(order, int) and isinstance(zeros, int) and 2 <= zeros < order):
        raise InputError(f"drift filter: need integers 2 <= zeros < order, got {zeros!r}, {order!r}")
    w = 2 * math.pi * washout_hz
    den = [math.comb(order, j) * w ** j for j in range(order + 1)]  # s^order first
    num = den[:order + 1 - zeros] + [0.0] * zeros
    return [float(v) for v in num], [float(v) for v in den]


def _taylor_at(poly, x0):
    """Coefficients ``t_m`` (ascending ``m``) of ``poly(s) = sum t_m (s - x0)^m``, exact (:class:`fractions.Fraction`).

    ``poly`` is in descending powers of ``s`` (floats, taken exactly); repeated
    synthetic division by ``s - x0``.
    """
    c = [Fraction(v) for v in poly]
    x0 = Fraction(x0)
    out = []
    while c:
        q, r = [], Fraction(0)
        for v in c:
            r = r * x0 + v
            q.append(r)
        out.append(q.pop())
        c = q
    return out


def drift_filter(washout_hz, fs, order=DRIFT_ORDER, zeros=DRIFT_ZEROS):
    """The cart's drift filter as a discrete state-space block (relative acceleration in).

    ``D(s)`` of :func:`drift_polynomials`; the default (``N = 7``, ``k =
    3``): ``D - 1 = -(21 w^5 s^2 + 7 w^6 s + w^7) / (s + w)^7``, about ``21 j
    (w / omega)^5`` inside the band (0.15 % at 1.32 Hz with 0.2 Hz), and the
    position ``x = D / s^2 = s (s^4 + 7 w s^3 + 21 w^2 s^2 + 35 w^3 s + 35
    w^4) / (s + w)^7`` has a zero at ``s = 0``: a constant input (the
    accelerometer bias left after the settle) only gives a transient of at
    most ``5.5 / w^2`` times it, which decays, and the low-frequency noise is not integrated
    into a wander (docs/rths-loops.md measures the choice).
    Outputs: ``x = D / s^2`` (m per m/s^2), ``v = D / s``, ``a = D``;
    discretized exactly for a held input (zero-order hold), read at the
    held interval's middle.

    Parameters
    ----------
    washout_hz : float
        Corner ``w / 2 pi``, Hz.
    fs : float
        Loop rate, Hz.
    order, zeros : int
        See :func:`drift_polynomials`.

    Returns
    -------
    dict
        ``{"A", "B", "outputs": {"x", "v", "a"}, "num", "den"}`` for the
        bundle's ``cart.drift`` (``num``, ``den``: the continuous ``D(s)``;
        ``form`` and ``states`` describe them in words).

    Notes
    -----
    The states are a cascade of ``N`` equal discrete first-order lags of
    unit DC gain, ``z_1 <- p z_1 + c u``, ``z_i <- p z_i + c z_(i-1)`` (``p =
    exp(-w / fs)``, ``c = 1 - p``): ``A`` is bidiagonal, so a sample costs
    ``2 N`` products plus the output rows, and every state is of the
    input's size (the controllable canonical form used before had a dense
    ``A`` with coefficients from 1e-25 to 1 at 1 kHz).  Built from the continuous cascade ``x_i =
    (w / (s + w))^i u`` (output rows exact from :func:`_taylor_at`,
    discretized with the held input), then taken to the discrete cascade by
    the similarity that maps ``(A_d - p I)^j B_d`` to ``(c N)^j c e_1`` (both
    ``A`` minus ``p I`` are nilpotent).
    """
    if not 0 < washout_hz < fs / 2:
        raise InputError(f"washout_hz must be in (0, fs/2), got {washout_hz!r}")
    num, den = drift_polynomials(washout_hz, order, zeros)
    n = order
    w = 2 * math.pi * washout_hz
    # the continuous cascade x_1' = w (u - x_1), x_i' = w (x_(i-1) - x_i): x_i = g_i u, g_i = (w / (s + w))^i
    A = w * (np.eye(n, k=-1) - np.eye(n))
    B = np.zeros((n, 1))
    B[0, 0] = w
    Ad, Bd = discretize_model(A, B, fs, "zoh")
    # Krylov basis of the discretized cascade on its nilpotent part (exactly lower triangular)
    nil = np.tril(Ad, -1)
    krylov = np.empty((n, n))
    col = Bd[:, 0].copy()
    for j in range(n):
        krylov[:, j] = col
        col = nil @ col
    h = w / fs
    p, c = math.exp(-h), -math.expm1(-h)
    scale = c ** np.arange(1, n + 1)  # (c N)^j c e_1 = c^(j+1) e_(j+1)
    # strictly proper part P / (s + w)^N of each output, and its feed-through: x = num / s^2, v = num / s, a = D
    parts = {"x": (num[:-2], 0.0), "v": (num[:-1], 0.0), "a": ([n_ - d_ for n_, d_ in zip(num, den)], 1.0)}
    dt = 1.0 / fs
    out = {}
    for name, (poly, feed) in parts.items():
        # P = sum t_m (s + w)^m = sum_i t_(N-i) w^-i (s + w)^N g_i
        beta = np.zeros(n)
        for m, tm in enumerate(_taylor_at(poly, -Fraction(w))):
            if tm:
                beta[n - m - 1] = float(tm / Fraction(w) ** (n - m))
        cp, dp = prediction_row(A, B, beta, [feed], -0.5 * dt)  # held input: evaluate at the interval's middle
        out[name] = {"C": [float(v) for v in (cp @ krylov) / scale], "D": [float(v) for v in dp],
                     "horizon": -0.5 * dt}
    Ach = p * np.eye(n) + c * np.eye(n, k=-1)
    Bch = np.zeros((n, 1))
    Bch[0, 0] = c
    return {"A": Ach.tolist(), "B": Bch.tolist(), "outputs": out, "washout_hz": float(washout_hz),
            "num": num, "den": den, "form": f"1 - L(s) / (s + w)^{order}, {zeros} zeros at 0",
            "states": f"{order} equal first-order lags in cascade"}


def path_hf_gain(sos, fs, f_lo, sensor=None):
    """Largest gain of a discrete filter (times a sensor model) above a frequency: ``max |K H_s|``.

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

