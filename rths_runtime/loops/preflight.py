"""Before a run: the ground motion in the loops' time frames, the reference response, the feasibility checks.

Everything here runs offline, once, on whole sequences (plain lists of
floats): the ground acceleration and displacement shifted to the times the
loops need them (:func:`ground_from_displacement`), the playback command with
the table's lag previewed (:func:`playback_command`), the reference
structure's response to the ground motion (:func:`simulate_reference`: the
instability detector's yardstick and the cart stroke a Realization 2 test
will need) and the checks that refuse a motion before anything moves
(:func:`check_feasible`, :func:`check_test_feasible`).
"""

from __future__ import annotations

import math

from rths_runtime import rig as _rig
from rths_runtime.dsp.statespace import DiscreteModel, row_value
from rths_runtime.errors import TestError

__all__ = ["ground_from_displacement", "playback_command", "check_feasible", "simulate_reference",
           "check_test_feasible"]


def ground_from_displacement(xg, fs, lag=0.0, lead=0.0):
    """Ground acceleration and displacement lists shifted in time (offline, before the loop).

    Parameters
    ----------
    xg : sequence of float
        Ground (table) displacement command, m, at ``fs``; it starts at rest.
    fs : float
        Sample rate, Hz.
    lag : float
        The acceleration is returned at ``t_k - lag``, s (>= 0).
    lead : float
        The displacement is returned at ``t_k + lead``, s (>= 0).

    Returns
    -------
    ag, xg_ahead : list of float
        ``xg''`` by the central second difference (m/s^2), linearly
        interpolated at ``k - lag fs``; ``x_g`` interpolated at ``k + lead fs``
        (held at the ends).
    """
    x = [float(v) for v in xg]
    n = len(x)
    acc = [0.0] * n
    fs2 = fs * fs
    for k in range(1, n - 1):
        acc[k] = (x[k + 1] - 2.0 * x[k] + x[k - 1]) * fs2
    return _shift(acc, -lag * fs), _shift(x, lead * fs)


def playback_command(xg, fs, lead=0.0, acc_ff=0.0):
    """Table command that makes the table follow ``xg``: preview by the table's lag, acceleration feed-forward.

    Parameters
    ----------
    xg : sequence of float
        Wanted table displacement, m.
    fs : float
        Hz.
    lead : float
        Table lag to preview, s (``delays.actuator`` of a Realization 1 bundle).
    acc_ff : float
        Overshoot coefficient ``g`` (s^2) of ``|G| = 1 + g w^2``.

    Returns
    -------
    list of float
        ``x_g(t + lead) - g x_g''(t + lead)``, m: the same correction the
        Realization 1 loop applies to its ground part, so a fully physical
        reference test can be run "under the same table motion".
    """
    acc, ahead = ground_from_displacement(xg, fs, lag=-lead, lead=lead)
    return [x - acc_ff * a for x, a in zip(ahead, acc)]


def _shift(seq, d):
    """``seq`` evaluated at ``k + d`` by linear interpolation, held at the ends."""
    n = len(seq)
    out = [0.0] * n
    last = n - 1
    for k in range(n):
        pos = k + d
        if pos <= 0.0:
            out[k] = seq[0]
        elif pos >= last:
            out[k] = seq[last]
        else:
            i = int(pos)
            f = pos - i
            out[k] = seq[i] + f * (seq[i + 1] - seq[i])
    return out


def check_feasible(xg, fs, limits=None, stroke_margin=0.005):
    """Pre-run check that a table displacement command fits the table.

    Parameters
    ----------
    xg : sequence of float
        Table displacement command, m.
    fs : float
        Sample rate, Hz.
    limits : rths_runtime.rig.TripLimits, optional
        The rig's interlock limits (default :class:`~rths_runtime.rig.TripLimits`).
    stroke_margin : float
        m kept free inside the stroke for the numerical part's own motion.

    Returns
    -------
    dict
        Peaks ``stroke`` (m), ``velocity`` (m/s), ``acceleration`` (m/s^2).

    Raises
    ------
    TestError
        When a peak exceeds its limit; the message gives the largest scale that fits.
    """
    lim = limits or _rig.TripLimits()
    x = [float(v) for v in xg]
    if not x:
        raise TestError("motion: the table command is empty")
    for k, v in enumerate(x):
        if not math.isfinite(v):
            raise TestError(f"motion: sample {k} is not finite ({v!r})")
    peak_x = max(abs(v) for v in x)
    peak_v = max((abs(x[k] - x[k - 1]) * fs for k in range(1, len(x))), default=0.0)
    peak_a = max((abs(x[k + 1] - 2 * x[k] + x[k - 1]) * fs * fs for k in range(1, len(x) - 1)), default=0.0)
    peaks = {"stroke": peak_x, "velocity": peak_v, "acceleration": peak_a}
    caps = {"stroke": lim.table_stroke - stroke_margin, "velocity": lim.table_ref_vel,
            "acceleration": lim.table_ref_acc}
    ratios = {k: peaks[k] / caps[k] for k in peaks}
    worst = max(ratios, key=ratios.get)
    if ratios[worst] > 1.0:
        raise TestError(f"motion: table {worst} peak {peaks[worst]:.4g} exceeds the limit {caps[worst]:.4g} (SI); "
                        f"the scale must be at most {1.0 / ratios[worst]:.3g} times this one")
    return peaks


def simulate_reference(bundle, ag):
    """The reference structure's response to the ground motion (offline, before the loop).

    Parameters
    ----------
    bundle : TestBundle
        Realization 1 or 2.
    ag : sequence of float
        Ground acceleration, m/s^2, one per sample.

    Returns
    -------
    dict of list of float
        Realization 1: ``x``, ``v`` (floor ``split`` relative to the ground,
        m, m/s), ``energy`` of the numerical story (J).  Realization 2: ``u``,
        ``w`` (top story drift and its rate), ``a1`` (m/s^2), ``Vs`` (N),
        ``energy`` of the numerical top story (J) and ``cart`` (the cart's
        relative position the test will command, m, with the bundle's washout).
    """
    ref = bundle.document["numerical"]["reference"]
    model = DiscreteModel(ref)
    names = ("x", "v") if bundle.realization == 1 else ("u", "w", "a1", "Vs")
    rows = [model.row(n) for n in names]
    out = {n: [0.0] * len(ag) for n in names}
    cols = [out[n] for n in names]
    u = model.u
    for k, a in enumerate(ag):
        u[0] = a
        model.advance()
        z = model.z
        for (c, d), col in zip(rows, cols):
            col[k] = row_value(c, z, d, u)
    st = bundle.document["numerical"]["stories"]
    if bundle.realization == 1:
        m, kk = st["masses"][0], st["stiffness"][0]
        out["energy"] = [0.5 * (m * v * v + kk * x * x) for x, v in zip(out["x"], out["v"])]
        return out
    m, kk = st["masses"][1], st["stiffness"][1]
    out["energy"] = [0.5 * (kk * x * x + m * v * v) for x, v in zip(out["u"], out["w"])]
    p = bundle.parameters
    drift = DiscreteModel(bundle.cart["drift"])
    cx, dx = drift.row("x")
    cart = [0.0] * len(ag)
    du = drift.u
    for k, (vs, a1) in enumerate(zip(out["Vs"], out["a1"])):
        du[0] = (vs + p["dm"] * a1) / p["m_amd"]
        drift.advance()
        cart[k] = row_value(cx, drift.z, dx, du)
    out["cart"] = cart
    return out


def check_test_feasible(bundle, xg, limits=None):
    """Pre-run check of a whole test: the table command and what the numerical part will add.

    Parameters
    ----------
    bundle : TestBundle
        The test.
    xg : sequence of float
        Ground displacement command, m.
    limits : rths_runtime.rig.TripLimits, optional
        Rig limits.

    Returns
    -------
    dict
        ``peaks`` of the table command (:func:`check_feasible`), the
        ``reference`` simulation (:func:`simulate_reference`, None for
        playback) and the predicted ``table_peak`` (R1, m) or ``cart_peak``
        (R2, m).

    Raises
    ------
    TestError
        When the ground command, the table's total motion (R1: ``x_g + x1``)
        or the cart's stroke (R2) would exceed a limit; the message gives the
        largest scale that fits.
    """
    lim = limits or _rig.TripLimits()
    peaks = check_feasible(xg, bundle.fs, lim)
    out = {"peaks": peaks, "reference": None}
    if bundle.realization == 0:
        return out
    ag = ground_from_displacement(xg, bundle.fs)[0]
    ref = simulate_reference(bundle, ag)
    out["reference"] = ref
    margin = 0.005
    if bundle.realization == 1:
        peak = max(abs(a + b) for a, b in zip(xg, ref["x"]))
        cap = float(bundle.limits.get("table_stroke", lim.table_stroke)) - margin
        out["table_peak"] = peak
        if peak > cap:
            raise TestError(f"motion: the table would move x_g + x1 up to {1e3 * peak:.1f} mm, beyond the "
                            f"{1e3 * cap:.1f} mm it may use; the scale must be at most {cap / peak:.3g} times this one")
    else:
        peak = max(abs(v) for v in ref["cart"])
        cap = float(bundle.limits.get("cart_stroke", lim.cart_stroke)) - margin
        out["cart_peak"] = peak
        if peak > cap:
            raise TestError(f"motion: the cart would need {1e3 * peak:.1f} mm of stroke, beyond the "
                            f"{1e3 * cap:.1f} mm it may use; the scale must be at most {cap / peak:.3g} times this one")
    return out
