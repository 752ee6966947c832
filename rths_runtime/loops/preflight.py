"""Before a run: the ground motion in the loops' time frames, the reference response, the feasibility checks.

Everything here runs offline, once, on whole sequences (plain lists of
floats): the ground acceleration and displacement shifted to the times the
loops need them (:func:`ground_from_displacement`), the playback command with
the table's lag previewed (:func:`playback_command`), the reference
structure's response to the ground motion (:func:`simulate_reference`: the
instability detector's yardstick and the cart stroke a Realization 2 test
will need) and the checks that refuse a motion before anything moves
(:func:`check_feasible` for a table command, :func:`preflight` and
:func:`check_test_feasible` for a whole test).

The whole-test preflight is never optimistic by construction: every limited
quantity (table stroke, velocity and acceleration of the table command, the
measured table and floor accelerations, and in Realization 2 the cart's
stroke and voltage) is predicted from the loop's own computation on the
identified reference response (the runtime's step run offline), with the
relative spreads the identification reports (sensor gain, drive parameters,
the response itself) and the parts that do not scale with the motion: the
accelerometer's noise and the bias left after the settle (``CONFIDENCE``
standard deviations), and the Coulomb-friction mismatch.  A motion is
accepted when each prediction stays below ``1 - PREFLIGHT_MARGIN`` of its
limit.  The table and floor rows are ``(1 + r) P + B``, linear in the
motion, so their largest passing scale is closed-form; the cart's rows
(:mod:`~rths_runtime.loops.cartcheck`: the worst of the corner runs of the
drive's and the friction's errors, each with the wander's crossings around
it) are not, because friction saturates once the cart moves, and are solved
for their largest passing scale by bisection to :data:`SCALE_RTOL`.
:attr:`Preflight.max_scale` is the largest scale of the motion that passes:
the preflight of ``max_scale`` times the motion accepts, and of ``(1 +
SCALE_RTOL) max_scale`` times it refuses.  The numbers the identification
reports are the bundle's ``uncertainty`` object (``docs/rths-loops.md``);
what it lacks takes the stated defaults of :data:`UNCERTAINTY_DEFAULTS`, and
the printed table says which.
"""

from __future__ import annotations

import math
import types

from rths_runtime import rig as _rig
from rths_runtime.dsp.statespace import DiscreteModel
from rths_runtime.dsp.unroll import UnrollError, unroll
from rths_runtime.errors import TestError

from .cartcheck import SCALE_RTOL, CartCheck, scaled_row
from .exceedance import run_peak_factor

__all__ = ["ground_from_displacement", "playback_command", "check_feasible", "simulate_reference",
           "check_test_feasible", "preflight", "Preflight", "run_peak_factor", "PREFLIGHT_MARGIN", "CONFIDENCE",
           "UNCERTAINTY_DEFAULTS", "R2_SETTLE", "TABLE_ACC_SPREAD", "SCALE_RTOL"]

#: Every predicted peak must stay below ``1 - PREFLIGHT_MARGIN`` of its limit.
PREFLIGHT_MARGIN = 0.1
#: Standard deviations of the bias left after the settle that the preflight covers (99.7 % for a Gaussian
#: average).
CONFIDENCE = 3.0
#: s of accelerometer-bias averaging at start for Realization 2 (``open_test_rig``'s default).  The default
#: drift filter (three zeros at 0) turns a bias ``b`` of the floor-1 accelerometer into a cart transient of at
#: most ``5.5 b (m2 + dm) / (m_AMD w^2)``, about 17 m per m/s^2 at 0.2 Hz, and no lasting offset: the twin's
#: 0.02 m/s^2 noise averaged for 30 s leaves 0.11 mm/s^2 rms, 2.0 mm of cart at one standard deviation (the
#: former fourth-order filter at 0.1 Hz: 8.6 mm, permanent).
R2_SETTLE = 30.0
#: Relative spread of the measured table acceleration over the command's: the table servo's response to the
#: payload's reaction is not modelled (the twin measured up to 1.6 times the command's peak in Realization 2).
TABLE_ACC_SPREAD = 1.0
#: What the preflight assumes when a bundle's ``uncertainty`` does not say (relative spreads are
#: fractions; ``accel_noise`` is the measured accelerometer's noise, m/s^2 rms per sample, 1.5 times the
#: twin's).  ``response``: how far the hybrid test's peaks may depart from the identified reference's
#: (Realization 2's accuracy target, 10 %), ``sensor_gain``: the accelerometer calibration, ``drive_alpha``,
#: ``drive_beta``, ``drive_coulomb``: the identified cart drive's force per volt, damping and friction.
UNCERTAINTY_DEFAULTS = {"accel_noise": 0.03, "response": 0.10, "sensor_gain": 0.03, "drive_alpha": 0.05,
                        "drive_beta": 0.05, "drive_coulomb": 0.2}


def _motion(xg):
    """The table command as floats, refused when empty or not finite (``TestError``, one line)."""
    x = [float(v) for v in xg]
    if not x:
        raise TestError("motion: the table command is empty")
    for k, v in enumerate(x):
        if not math.isfinite(v):
            raise TestError(f"motion: sample {k} is not finite ({v!r})")
    return x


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
    x = _motion(xg)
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


class _ReferenceStep:
    """One sample of the reference structure and, in Realization 2, of the cart's drift filter.

    Written once, for a reader, with the blocks' methods; what runs is the straight-line form
    :func:`rths_runtime.dsp.unroll.unroll` generates from it (the same arithmetic, a fraction of the cost).
    """

    def __init__(self, bundle):
        self.model = DiscreteModel(bundle.document["numerical"]["reference"])
        blocks, constants = {"model": self.model}, {}
        for name in (("x", "v") if bundle.realization == 1 else ("u", "w", "a1", "Vs")):
            self.model.row(name)  # a missing row is refused here, before the run
        if bundle.realization == 2:
            self.drift = DiscreteModel(bundle.cart["drift"])
            self.drift.row("x")
            blocks["drift"] = self.drift
            constants = {"dm": float(bundle.parameters["dm"]), "m_amd": float(bundle.parameters["m_amd"])}
        method = _ReferenceStep.step1 if bundle.realization == 1 else _ReferenceStep.step2
        for name, value in constants.items():
            setattr(self, name, value)
        self.step = types.MethodType(method, self)
        if self.model.m == 1:
            try:
                self.step = types.MethodType(unroll(method, blocks, constants)[0], self)
            except (OSError, UnrollError):  # no source to read: the readable step, the same results
                pass

    def step1(self, a):
        """Realization 1: ``x``, ``v`` after a sample of ground acceleration ``a`` (m/s^2)."""
        self.model.advance(a)
        return self.model.output("x"), self.model.output("v")

    def step2(self, a):
        """Realization 2: ``u``, ``w``, ``a1``, ``Vs`` and the cart's ``x`` after a sample ``a`` (m/s^2)."""
        self.model.advance(a)
        a1 = self.model.output("a1")
        vs = self.model.output("Vs")
        u = self.model.output("u")
        w = self.model.output("w")
        self.drift.advance((vs + self.dm * a1) / self.m_amd)
        return u, w, a1, vs, self.drift.output("x")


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
    names = ("x", "v") if bundle.realization == 1 else ("u", "w", "a1", "Vs", "cart")
    step = _ReferenceStep(bundle).step
    cols = list(zip(*(step(a) for a in ag))) if len(ag) else [()] * len(names)
    out = {n: list(c) for n, c in zip(names, cols)}
    st = bundle.document["numerical"]["stories"]
    if bundle.realization == 1:
        m, kk = st["masses"][0], st["stiffness"][0]
        out["energy"] = [0.5 * (m * v * v + kk * x * x) for x, v in zip(out["x"], out["v"])]
        return out
    m, kk = st["masses"][1], st["stiffness"][1]
    out["energy"] = [0.5 * (kk * x * x + m * v * v) for x, v in zip(out["u"], out["w"])]
    out["cart"] = out.pop("cart")  # the keys in the order they always had
    return out


class Preflight:
    """The whole-test preflight's verdict: predicted peaks against the limits, the largest scale that passes.

    Attributes
    ----------
    rows : list of dict
        One per limited quantity: ``name``, ``unit``, ``nominal`` (peak of
        the loop's computation on the reference response), ``spread``
        (relative, ``r``), ``fixed`` (the part that does not scale, ``B``),
        ``predicted`` (``(1 + r) nominal + fixed``), ``limit``, ``allowed``
        (``(1 - margin) limit``), ``passes`` (the row's verdict on this
        motion) and ``max_scale`` (the largest factor on this motion at
        which the row passes, to :data:`SCALE_RTOL`); the cart stroke adds
        ``wander_rms`` (m) and ``corner`` (the worst corner run).
    max_scale : float
        The smallest ``max_scale`` of the rows (inf when nothing moves): the
        largest scale of this motion that the preflight accepts.
    binding : str
        The row that sets it.
    accepted : bool
        Every row passes (then ``max_scale >= 1``).
    margin, confidence : float
        :data:`PREFLIGHT_MARGIN` and :data:`CONFIDENCE` used.
    uncertainty : dict
        The spreads used, and ``assumed`` (the names taken from
        :data:`UNCERTAINTY_DEFAULTS`).
    reference : dict or None
        :func:`simulate_reference` (None for playback).
    settle : float
        s of bias averaging the bias term assumed.
    """

    def __init__(self, rows, margin, confidence, uncertainty, reference, settle):
        self.rows = rows
        self.margin = margin
        self.confidence = confidence
        self.uncertainty = uncertainty
        self.reference = reference
        self.settle = settle
        worst = min(rows, key=lambda r: r["max_scale"])
        self.max_scale = worst["max_scale"]
        self.binding = worst["name"]
        self.accepted = all(r["passes"] for r in rows)

    def row(self, name):
        """The row of quantity ``name`` (KeyError when absent)."""
        for r in self.rows:
            if r["name"] == name:
                return r
        raise KeyError(name)

    def as_dict(self):
        """Plain-JSON form (no reference simulation)."""
        return {"accepted": self.accepted, "max_scale": self.max_scale, "binding": self.binding,
                "margin": self.margin, "confidence": self.confidence, "settle": self.settle,
                "uncertainty": dict(self.uncertainty), "rows": [dict(r) for r in self.rows]}

    def text(self):
        """The table ``rths run`` prints: each predicted peak against its limit, and the verdict."""
        lines = [f"preflight: predicted peaks with the identification's uncertainty ({self.confidence:g} sigma "
                 f"of the bias left after {self.settle:g} s of settle) against the limits less "
                 f"{100 * self.margin:g} %"]
        for r in self.rows:
            k = 1e3 if r["unit"] == "m" else 1.0
            unit = "mm" if r["unit"] == "m" else r["unit"]
            lines.append(f"  {r['name']:<18} {k * r['predicted']:9.4g} {unit:<6} (nominal {k * r['nominal']:.4g}, "
                         f"+{100 * r['spread']:.0f} %, +{k * r['fixed']:.3g})  allowed {k * r['allowed']:.4g} of "
                         f"{k * r['limit']:.4g}  largest scale x{r['max_scale']:.3g}")
        assumed = self.uncertainty.get("assumed") or []
        if assumed:
            lines.append(f"  stated, not identified: {', '.join(assumed)} (rths_runtime.loops.preflight."
                         f"UNCERTAINTY_DEFAULTS)")
        verdict = "accepted" if self.accepted else "REFUSED"
        lines.append(f"  {verdict}: the largest scale that passes is {self.max_scale:.4g} times this motion "
                     f"(binding: {self.binding}; to {100 * SCALE_RTOL:g} %)")
        return "\n".join(lines)

    def message(self):
        """One line for a refusal: the binding prediction against its limit and the largest passing scale."""
        r = self.row(self.binding)
        k, unit = (1e3, "mm") if r["unit"] == "m" else (1.0, r["unit"])
        return (f"motion: the {r['name'].replace('_', ' ')} would reach {k * r['predicted']:.4g} {unit} (predicted "
                f"with the identification's uncertainty) against the {k * r['allowed']:.4g} {unit} allowed "
                f"({100 * (1 - self.margin):g} % of its {k * r['limit']:.4g} {unit} limit); the largest scale "
                f"that passes is {self.max_scale:.3g} times this one")


def _uncertainty(bundle):
    """The spreads the preflight uses: the bundle's ``uncertainty`` over :data:`UNCERTAINTY_DEFAULTS`."""
    given = bundle.document.get("uncertainty") or {}
    out = {}
    assumed = []
    for key, default in UNCERTAINTY_DEFAULTS.items():
        value = given.get(key)
        if isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value >= 0:
            out[key] = float(value)
        else:
            out[key] = default
            assumed.append(key)
    out["assumed"] = assumed
    return out


def _peak(seq):
    return max(map(abs, seq), default=0.0)


def _row(name, unit, nominal, spread, fixed, limit, margin):
    """A row linear in the motion, ``(1 + spread) s nominal + fixed``: its largest scale in closed form."""
    allowed = (1.0 - margin) * limit
    scaled = (1.0 + spread) * nominal
    if allowed <= fixed:
        max_scale = 0.0
    elif scaled <= 0.0:
        max_scale = math.inf
    else:  # a hair below the exact root: the same motion scaled by it is computed with other roundings
        max_scale = (allowed - fixed) / scaled * (1.0 - 1e-9)
    return {"name": name, "unit": unit, "nominal": nominal, "spread": spread, "fixed": fixed,
            "predicted": scaled + fixed, "limit": limit, "allowed": allowed, "passes": scaled + fixed <= allowed,
            "max_scale": max_scale}


def preflight(bundle, xg, limits=None, settle=None, margin=PREFLIGHT_MARGIN, confidence=CONFIDENCE):
    """Predict a whole test's peaks with the identification's uncertainty, against every limit it can trip.

    Parameters
    ----------
    bundle : TestBundle
        The test (Realization 0, 1 or 2).
    xg : sequence of float
        Ground (table) displacement command, m, at ``bundle.fs``.
    limits : rths_runtime.rig.TripLimits, optional
        The rig's interlock limits (default :class:`~rths_runtime.rig.TripLimits`
        with the bundle's ``limits.cart_stroke``).
    settle : float, optional
        s of accelerometer-bias averaging the run will use (default
        :data:`R2_SETTLE` for Realization 2, the rig's ``SETTLE_TIME``
        otherwise).
    margin : float
        Fraction of each limit kept free (:data:`PREFLIGHT_MARGIN`).
    confidence : float
        Standard deviations of the residual bias covered (:data:`CONFIDENCE`).

    Returns
    -------
    Preflight
        Rows ``table_stroke``, ``table_velocity``, ``table_acceleration``,
        ``table_acc`` (measured), the measured floor's ``floorN_acc`` and,
        in Realization 2, ``cart_stroke`` and ``cart_voltage``.

    Raises
    ------
    TestError
        An empty or non-finite command.
    """
    lim = limits or _rig.TripLimits()
    fs = bundle.fs
    x = _motion(xg)
    r = bundle.realization
    if settle is None:
        settle = R2_SETTLE if r == 2 else _rig.SETTLE_TIME
    unc = _uncertainty(bundle)
    resp = unc["response"] + unc["sensor_gain"]
    stroke = min(float(bundle.limits.get("table_stroke", lim.table_stroke)), lim.table_stroke)
    ag = ground_from_displacement(x, fs)[0]
    ref = simulate_reference(bundle, ag) if r else None
    # a measured acceleration carries its white noise: its largest sample over the run (Gaussian extreme)
    noise_peak = unc["accel_noise"] * math.sqrt(2.0 * math.log(max(2.0, len(x) / math.erfc(confidence / math.sqrt(2.0)))))
    table = bundle.make_filter("table")
    if r == 1:
        cmd = [a + b for a, b in zip(x, ref["x"])]
        table_spread = resp
    else:
        cmd = table.run(x) if table is not None else x
        table_spread = 0.0
    vel = [(cmd[k] - cmd[k - 1]) * fs for k in range(1, len(cmd))]
    acc = [(vel[k] - vel[k - 1]) * fs for k in range(1, len(vel))]
    # the stroke interlock watches the measured position too: the servo overshoots its reference by its spec
    rows = [_row("table_stroke", "m", _peak(cmd), table_spread + _rig.TABLE_OVERSHOOT, 0.0, stroke, margin),
            _row("table_velocity", "m/s", _peak(vel), table_spread, 0.0, lim.table_ref_vel, margin),
            _row("table_acceleration", "m/s^2", _peak(acc), table_spread, 0.0, lim.table_ref_acc, margin),
            _row("table_acc", "m/s^2", _peak(ag), TABLE_ACC_SPREAD, noise_peak, lim.table_acc, margin)]
    # Realization 1: floor 2 is measured, floor 1 numerical: the reference's top-floor acceleration is not a row
    if r == 2:
        rows.append(_row("floor1_acc", "m/s^2", _peak(ref["a1"]), resp, noise_peak, lim.floor_acc, margin))
        cart_stroke = min(float(bundle.limits.get("cart_stroke", lim.cart_stroke)), lim.cart_stroke)
        cart = CartCheck(bundle, ref["a1"], unc, cart_stroke, lim.cart_voltage, settle, confidence)
        rows.append(scaled_row("cart_stroke", "m", cart.stroke_row, cart_stroke, margin, cart.stroke_passes,
                               cart.stroke_estimate, cart.stroke_distance))
        rows.append(scaled_row("cart_voltage", "V", cart.voltage_row, lim.cart_voltage, margin,
                               distance=cart.voltage_distance))
    return Preflight(rows, margin, confidence, unc, ref, float(settle))


def check_test_feasible(bundle, xg, limits=None, settle=None):
    """Pre-run check of a whole test (:func:`preflight`): refuse a motion whose predicted peaks leave a limit.

    Parameters
    ----------
    bundle : TestBundle
        The test.
    xg : sequence of float
        Ground displacement command, m.
    limits : rths_runtime.rig.TripLimits, optional
        Rig limits.
    settle : float, optional
        s of bias averaging the run uses (see :func:`preflight`).

    Returns
    -------
    dict
        ``peaks`` of the table command (stroke, velocity, acceleration),
        the ``reference`` simulation (:func:`simulate_reference`, None for
        playback), the predicted ``table_peak`` (R1, m) or ``cart_peak``
        (R2, m) and the ``preflight`` (:class:`Preflight`).

    Raises
    ------
    TestError
        When a predicted peak exceeds its allowed value; the message names
        it against its limit and gives the largest scale that passes.
    """
    if bundle.realization == 0:
        peaks = check_feasible(xg, bundle.fs, limits or _rig.TripLimits())
        return {"peaks": peaks, "reference": None, "preflight": None}
    plan = preflight(bundle, xg, limits, settle)
    if not plan.accepted:
        raise TestError(plan.message())
    out = {"peaks": {"stroke": plan.row("table_stroke")["nominal"], "velocity": plan.row("table_velocity")["nominal"],
                     "acceleration": plan.row("table_acceleration")["nominal"]},
           "reference": plan.reference, "preflight": plan}
    if bundle.realization == 1:
        out["table_peak"] = plan.row("table_stroke")["predicted"]
    else:
        out["cart_peak"] = plan.row("cart_stroke")["predicted"]
    return out
