"""The Realization 2 rows of the preflight: the cart's stroke and voltage at any scale of the motion.

The cart's measured position is the loop's own reference ``x_ref`` (the
washed-out double integral of the relative acceleration the measured floor
asks for) plus the position loop's tracking error.  Each part is predicted
from the identified models on the reference response, at scale 1, once:

* the trajectory ``x(t)``: the Realization 2 step run offline on the
  reference's floor-1 acceleration (:func:`r2_loop`), linear in the motion;
  a gain ``G = (1 + response)(1 + sensor_gain)`` covers the hybrid test's
  response and the accelerometer calibration (both scale the loop's input);
* the drive's parameter errors: an error ``eps_a`` of the force per volt and
  ``eps_b`` of the damping leave a force ``eps_a alpha V + eps_b beta v`` that
  the position loop turns into the tracking errors ``eps_a e_a(t)`` and
  ``eps_b beta e_b(t)`` (linear in the motion);
* the Coulomb-friction mismatch ``eps_c F_c tanh(v / v_s)``, through the same
  loop: ``eps_c e_c(t; s)``, *not* linear in the motion (it saturates once the
  cart moves), so it is simulated again at every scale tried;
* the accelerometer's wander (its noise through the loop and the bias left
  after the settle): a stationary Gaussian process around the trajectory,
  taken as the level crossed with the probability of ``CONFIDENCE`` standard
  deviations (:mod:`~rths_runtime.loops.exceedance`).

The parameter errors are constants of the unit and of its identification, so
one run meets one sign of each, for the whole run: the stroke is the worst of
the corner runs ``G s (x + sa eps_a e_a + sb eps_b beta e_b) + sc eps_c e_c``
(signs ``sa, sb, sc``, each spread at its bound; and the centre, the reference
``x_ref`` alone, which the interlock watches too), each with the wander
crossing around it.  The peak of a path linear in the errors is convex in
them, so its largest value over the box of errors is at a corner.  The
former bound took the drive's peak error and the friction's peak at *every*
sample (``(1 + r)|x(t)| + drive``, ``+ friction``): the same at the motion's
peak, and larger than any run can be everywhere else, where the wander's
crossings are counted too.

Each row's largest passing scale is a bisection of its verdict
(:func:`scaled_row`); the secant method on the binding run's count finds it
first, so the bisection's steps are decided by two runs either side of it
and the rest is not run again.  Standard library only.
"""

from __future__ import annotations

import itertools
import math

from .exceedance import expected_crossings, level_with_probability, run_peak_factor
from .realization2 import Realization2Step

__all__ = ["CartCheck", "r2_loop", "second_order", "scaled_row", "TRAJECTORY_RATE", "SCALE_RTOL"]

#: Relative tolerance of the largest passing scale: ``max_scale`` passes, ``(1 + SCALE_RTOL) max_scale`` does not.
SCALE_RTOL = 1e-3
#: Hz: the cart's paths are taken at this rate (the largest value of each stretch: their content is below 10 Hz).
TRAJECTORY_RATE = 100.0


def second_order(m, c, k, force, fs):
    """Response ``e`` and ``e'`` of ``m e'' + c e' + k e = force`` (one force per sample, held over it).

    Semi-implicit Euler on four sub-steps a sample (the cart loop's poles are a few Hz at most, far below
    the 4 kHz sub-step rate), composed into one affine map per sample.

    Parameters
    ----------
    m, c, k : float
        Mass (kg), damping (N s/m) and stiffness (N/m) of the loop.
    force : sequence of float
        N, one per sample, from rest.
    fs : float
        Hz.

    Returns
    -------
    e, e_dot : list of float
        m and m/s after each sample.
    """
    sub = 4
    h = 1.0 / (fs * sub)
    # one sub-step: v' = (1 - h c/m) v - (h k/m) e + (h/m) f, e' = e + h v'
    one = ((1.0 - h * h * k / m, h * (1.0 - h * c / m), h * h / m), (-h * k / m, 1.0 - h * c / m, h / m))
    ee, ev, ef = 1.0, 0.0, 0.0  # the composed map: e' = ee e + ev v + ef f, v' = ve e + vv v + vf f
    ve, vv, vf = 0.0, 1.0, 0.0
    for _ in range(sub):
        (a, b, g), (p, q, r) = one
        ee, ev, ef, ve, vv, vf = (a * ee + b * ve, a * ev + b * vv, a * ef + b * vf + g,
                                  p * ee + q * ve, p * ev + q * vv, p * ef + q * vf + r)
    e = v = 0.0
    out_e, out_v = [0.0] * len(force), [0.0] * len(force)
    for i, f in enumerate(force):
        e, v = ee * e + ev * v + ef * f, ve * e + vv * v + vf * f
        out_e[i] = e
        out_v[i] = v
    return out_e, out_v


def r2_loop(bundle, a1):
    """The Realization 2 step run offline on a floor-1 acceleration: cart reference, velocity, force, volts.

    The cart is taken to follow its reference and to apply the force the step expects (the force loop's
    correction then stays at zero): what is left of a real cart is the drive's error, predicted apart.
    Linear in ``a1`` but for the volts (their friction compensation).

    Parameters
    ----------
    bundle : TestBundle
        Realization 2.
    a1 : sequence of float
        Floor-1 absolute acceleration, m/s^2, one per sample, from rest.

    Returns
    -------
    x, v, force, volts : list of float
        The cart's reference ``x_ref`` (m) and velocity ``v_rel`` (m/s), the force (N) and the feed-forward
        voltage (V) after each sample.
    """
    step = Realization2Step(bundle)
    n = len(a1)
    x, v, force, volts = [0.0] * n, [0.0] * n, [0.0] * n, [0.0] * n
    m = float(bundle.parameters["m_amd"])
    x_prev = v_prev = a_prev = 0.0
    run = step.step
    for k, a in enumerate(a1):
        run(a, v_prev, x_prev, a_prev)
        x[k] = x_prev = step.x_ref
        v[k] = v_prev = step.v_rel
        a_prev = step.f_expected / m
        force[k], volts[k] = step.force, step.volts
    return x, v, force, volts


def _peak(seq):
    return max(map(abs, seq), default=0.0)


def _stretches(seq, stride):
    """The largest-magnitude value of each ``stride`` samples (signed)."""
    return [max(seq[i:i + stride], key=abs) for i in range(0, len(seq), stride)]


def _running_sum(seq):
    """``seq[0] + ... + seq[k]`` for each ``k``: a linear loop's step response from its impulse response."""
    out = list(seq)
    acc = 0.0
    for k, v in enumerate(out):
        acc += v
        out[k] = acc
    return out


#: Relative tolerance of the stroke level (:func:`~rths_runtime.loops.exceedance.level_with_probability`).
_LEVEL_TOL = 1e-4


class CartCheck:
    """The cart rows of a Realization 2 preflight, at any scale of the motion it was built for.

    Parameters
    ----------
    bundle : TestBundle
        Realization 2.
    a1 : sequence of float
        The reference's floor-1 acceleration at scale 1, m/s^2.
    unc : dict
        The spreads (:func:`rths_runtime.loops.preflight.preflight`'s ``uncertainty``).
    stroke, voltage : float
        The cart's stroke (m) and voltage (V) limits.
    settle : float
        s of bias averaging before the run.
    confidence : float
        Standard deviations of the per-sample statement (the wander's crossing probability).

    Notes
    -----
    The corner runs are linear in the scale but for the friction's part: the
    largest value of each stretch of ``G (x + sa eps_a e_a + sb eps_b beta
    e_b)`` is found once, and at scale ``s`` it is ``s`` times it (the same
    sample has the largest magnitude); with a friction mismatch the runs are
    taken sample by sample at each scale.  Without one the runs of either
    friction sign are the same and are counted once.
    """

    def __init__(self, bundle, a1, unc, stroke, voltage, settle, confidence):
        fs = self.fs = bundle.fs
        cart = bundle.cart
        self.m = float(bundle.parameters["m_amd"])
        self.alpha, self.beta = float(cart["force_per_volt"]), float(cart["damping"])
        self.coulomb = float(cart["coulomb"])
        self.kp, self.kd = float(cart["cart_kp"]), float(cart["cart_kd"])
        self.v_smooth = float(cart.get("v_smooth") or 1e-3)
        self.unc, self.stroke, self.voltage = unc, stroke, voltage
        self.gain = (1.0 + unc["response"]) * (1.0 + unc["sensor_gain"])
        self.loop = (self.m, self.beta + self.alpha * self.kd, self.alpha * self.kp)
        x, v, _, volts = r2_loop(bundle, a1)
        self.x, self.v = x, v
        # the feed-forward's linear part (the friction compensation is the friction row's)
        lin = [u - self.coulomb * math.tanh(w / self.v_smooth) / self.alpha for u, w in zip(volts, v)]
        self.lin_peak = _peak(lin)
        e_a, ev_a = second_order(*self.loop, [self.alpha * u for u in lin], fs)
        e_b, ev_b = second_order(*self.loop, v, fs)
        ua, ub = unc["drive_alpha"], unc["drive_beta"] * self.beta
        # the drive's error in volts through the rig's PD (bounded at every sample: the voltage row)
        self.drive_v = self.kp * (ua * _peak(e_a) + ub * _peak(e_b)) + self.kd * (ua * _peak(ev_a) + ub * _peak(ev_b))
        stride = self.stride = max(1, int(fs / TRAJECTORY_RATE))
        self.dt = stride / fs
        # the corner paths at scale 1 without friction: G (x + sa ua e_a + sb ub e_b)
        self.paths = {}
        for sa, sb in itertools.product((-1, 1), repeat=2):
            self.paths[(sa, sb)] = [self.gain * (p + sa * ua * a + sb * ub * b) for p, a, b in zip(x, e_a, e_b)]
        self.centre = [self.gain * p for p in x]
        # the friction mismatch (compensation of F_c off by drive_coulomb, and by drive_alpha as a force)
        self.fric_force = (unc["drive_coulomb"] + unc["drive_alpha"]) * self.coulomb
        # the runs, in the order they are named: (label, path at scale 1, friction sign, its stretches)
        self.runs = [("centre (the reference x_ref)", self.centre, 0, _stretches(self.centre, stride))]
        for (sa, sb), path in self.paths.items():
            base = _stretches(path, stride)
            for sc in (-1, 1):
                self.runs.append((f"drive_alpha {sa:+d}, drive_beta {sb:+d}, drive_coulomb {sc:+d}", path, sc, base))
        # without friction a run of either sign is the same path: only the first is counted
        self.distinct = [i for i, run in enumerate(self.runs) if self.fric_force != 0.0 or run[2] <= 0]
        self.path_peaks = {key: _peak(path) for key, path in self.paths.items()}
        self.binding = max(self.distinct, key=lambda i: _peak(self.runs[i][3]))
        # the wander: the run's noise through the loop (impulse response xi) and the bias left after the settle
        n = len(x)
        sigma_n = unc["accel_noise"]
        sigma_b = sigma_n / math.sqrt(max(1.0, settle * fs))
        xi, vi, fi, _ = r2_loop(bundle, [1.0] + [0.0] * (n - 1))
        # the loop is linear in its input: its response to a constant 1 (the bias) is the impulse response's sum
        xb, vb, fb = _running_sum(xi), _running_sum(vi), _running_sum(fi)
        s0 = sum(h * h for h in xi)
        s1 = sum((xi[k] - xi[k - 1]) ** 2 for k in range(1, n)) * fs * fs
        self.sigma = math.hypot(sigma_b * _peak(xb), sigma_n * math.sqrt(s0))
        self.sigma_dot = self.sigma * math.sqrt(s1 / s0) if s0 > 0 else 0.0
        self.probability = math.erfc(confidence / math.sqrt(2.0))
        vb_lin = [(f + self.beta * w) / self.alpha for f, w in zip(fb, vb)]
        vi_lin = [(f + self.beta * w) / self.alpha for f, w in zip(fi, vi)]
        k_v = run_peak_factor(vi_lin, fs, n / fs, confidence)
        self.bias_v = k_v * math.hypot(sigma_b * _peak(vb_lin), sigma_n * math.sqrt(sum(h * h for h in vi_lin)))
        self.peak_x = _peak(x)
        self._friction_cache = {}
        self._peaks_cache = {}

    def _friction(self, s):
        """``e_c`` of the friction mismatch at scale ``s`` (m); its peaks and those of ``e_c'`` are kept."""
        if s not in self._friction_cache:
            if self.fric_force == 0.0:  # no mismatch: the loop's response to a zero force
                e_c, peaks = [0.0] * len(self.v), (0.0, 0.0)
            else:
                vs = self.v_smooth
                e_c, ev_c = second_order(*self.loop, [self.fric_force * math.tanh(s * w / vs) for w in self.v],
                                         self.fs)
                peaks = (_peak(e_c), _peak(ev_c))
            if len(self._friction_cache) >= 3:  # the last few scales: the searches come back to them
                del self._friction_cache[next(iter(self._friction_cache))]
            self._friction_cache[s] = e_c
            self._peaks_cache[s] = peaks
        return self._friction_cache[s]

    def _friction_peaks(self, s):
        """The peaks of ``e_c`` and ``e_c'`` at scale ``s`` (m, m/s)."""
        if self.fric_force == 0.0:
            return 0.0, 0.0
        if s not in self._peaks_cache:
            self._friction(s)
        return self._peaks_cache[s]

    def _run(self, i, s):
        """Run ``i`` of :attr:`runs` at scale ``s``, in stretches of ``dt``."""
        _, path, sc, base = self.runs[i]
        if sc == 0 or self.fric_force == 0.0:
            return [s * p for p in base]
        e_c = self._friction(s)
        return _stretches([s * p + sc * c for p, c in zip(path, e_c)], self.stride)

    def _crossings(self, i, s, allowed, stop=math.inf):
        """Expected crossings of ``allowed`` by run ``i`` at scale ``s`` with the wander around it."""
        return expected_crossings(self._run(i, s), self.dt, allowed, self.sigma, self.sigma_dot, stop)

    def stroke_passes(self, s, allowed):
        """Whether every corner run at scale ``s`` crosses ``allowed`` with at most the stated probability.

        Parameters
        ----------
        s : float
            Scale of the motion.
        allowed : float
            The allowed stroke, m.

        Returns
        -------
        bool
            The run that crosses (the last one found) is the one :meth:`stroke_distance` follows.
        """
        order = [self.binding] + [i for i in self.distinct if i != self.binding]
        for i in order:
            if self._crossings(i, s, allowed, self.probability) > self.probability:
                self.binding = i
                return False
        return True

    def stroke_distance(self, s, allowed):
        """How far the binding run at scale ``s`` is from the stated probability: ``log(E[N] / p)``.

        Positive proves that the stroke fails at ``s`` (:meth:`stroke_passes` is then False); the binding run
        is the one the last failing :meth:`stroke_passes` found (the largest one at first).

        Parameters
        ----------
        s : float
            Scale of the motion.
        allowed : float
            The allowed stroke, m.

        Returns
        -------
        float
            ``inf`` where the run itself reaches ``allowed``, ``-inf`` where the wander cannot.
        """
        count = self._crossings(self.binding, s, allowed)
        if count <= 0.0:
            return -math.inf
        return math.log(count / self.probability)

    def stroke_estimate(self, allowed):
        """A first guess of the largest passing scale: the worst corner's peak plus the still wander's level.

        Parameters
        ----------
        allowed : float
            The allowed stroke, m.

        Returns
        -------
        float
            The scale, 0 when nothing is left for the motion.
        """
        still = level_with_probability([0.0] * len(self.centre[::self.stride]), self.dt, self.sigma,
                                       self.sigma_dot, self.probability)
        peak = max(self.path_peaks.values())
        room = allowed - still - self._friction_peaks(1.0)[0]
        return room / peak if peak > 0 and room > 0 else 0.0

    def stroke_row(self, s):
        """The cart stroke at scale ``s``: the worst corner's level, as the preflight's row fields.

        Parameters
        ----------
        s : float
            Scale of the motion.

        Returns
        -------
        dict
            ``nominal``, ``spread``, ``fixed``, ``predicted`` (m), ``wander_rms`` (m) and ``corner`` (the
            worst run's name; the first of equal ones).
        """
        runs = {i: self._run(i, s) for i in self.distinct}
        worst, best = -1.0, None
        for i in sorted(runs, key=lambda j: _peak(runs[j]), reverse=True):
            if best is not None:
                # a run whose count at a level just below the worst one's is within the probability has a level
                # below it (the bisection brackets each level to _LEVEL_TOL): it cannot be the worst
                below = worst * (1.0 - _LEVEL_TOL)
                if expected_crossings(runs[i], self.dt, below, self.sigma, self.sigma_dot,
                                      self.probability) <= self.probability:
                    continue
            level = level_with_probability(runs[i], self.dt, self.sigma, self.sigma_dot, self.probability,
                                           _LEVEL_TOL)
            if level > worst or (level == worst and i < best):
                worst, best = level, i
        self.binding = best
        nominal = s * self.peak_x
        spread = self.gain - 1.0
        return {"nominal": nominal, "spread": spread, "fixed": worst - (1.0 + spread) * nominal,
                "predicted": worst, "wander_rms": self.sigma, "corner": self.runs[best][0]}

    def voltage_row(self, s):
        """The cart voltage at scale ``s``: the feed-forward with its spreads, the PD's share of the errors.

        Parameters
        ----------
        s : float
            Scale of the motion.

        Returns
        -------
        dict
            ``nominal``, ``spread``, ``fixed`` and ``predicted`` (V).
        """
        peak_c, peak_vc = self._friction_peaks(s)
        pv, pd = s * self.lin_peak, s * self.drive_v
        spread = self.gain - 1.0
        fixed = self.coulomb / self.alpha + self.bias_v + self.kp * peak_c + self.kd * peak_vc
        nominal = pv + pd
        share = spread * pv / nominal if nominal > 0 else spread
        return {"nominal": nominal, "spread": share, "fixed": fixed, "predicted": (1.0 + share) * nominal + fixed}

    def voltage_distance(self, s, allowed):
        """``predicted - allowed`` of :meth:`voltage_row` at scale ``s`` (V): positive where it fails.

        Parameters
        ----------
        s : float
            Scale of the motion.
        allowed : float
            The allowed voltage, V.

        Returns
        -------
        float
        """
        return self.voltage_row(s)["predicted"] - allowed


class _Monotone:
    """A row's verdict ``test(s)`` at scale ``s``, known without a run where another scale decides it.

    The prediction grows with the scale (:func:`scaled_row`), so a scale at or below one that passed passes
    and one at or above one that failed fails; any other is run (``exact``) and remembered.
    """

    def __init__(self, test):
        self.test = test
        self.passed = -math.inf  # the largest scale that passed
        self.failed = math.inf  # the smallest scale that failed
        self.run = set()  # the scales that passed when run

    def __call__(self, s):
        if s <= self.passed:
            return True
        if s >= self.failed:
            return False
        return self.exact(s)

    def exact(self, s):
        """The verdict at ``s`` from the row itself."""
        ok = self.test(s)
        self.record(s, ok)
        if ok:
            self.run.add(s)
        return ok

    def record(self, s, ok):
        """Remember verdict ``ok`` at ``s``."""
        if ok:
            self.passed = max(self.passed, s)
        else:
            self.failed = min(self.failed, s)


def _prime(known, distance, guess, tries=3, evaluations=14, tol=1e-6):
    """Run ``known`` on a pass and a fail within ``tol`` of each other near the row's largest passing scale.

    ``distance(s)`` is positive where the row fails at ``s`` (a failure is remembered) and about linear in
    ``log s`` near the root (a count's logarithm, or the prediction less the allowed value): the secant
    method on it, kept inside the bracket found (bisection where a value is not finite), finds the root in a
    few evaluations; the scale below it is then run as the row itself (a distance that follows one corner run
    can pass where another fails: it then follows that one, from there).  Only a head start for the search
    of :func:`scaled_row`, which makes the same decisions with or without it.
    """
    start = guess
    for _ in range(tries):
        lo = hi = None  # (log scale, scale): the largest with distance <= 0, the smallest that failed
        points = []
        s = start
        u = math.log(s)
        step = 0.01
        for _ in range(evaluations):
            d = distance(s)
            if d > 0.0:
                known.record(s, False)
                if hi is None or u < hi[0]:
                    hi = (u, s)
            elif d == d and (lo is None or u > lo[0]):
                lo = (u, s)
            points.append((u, d))
            if lo is not None and hi is not None and hi[0] - lo[0] <= tol:
                break
            nxt = None
            if len(points) > 1:
                (u0, d0), (u1, d1) = points[-2:]
                if math.isfinite(d0) and math.isfinite(d1) and d0 != d1:
                    nxt = u1 - d1 * (u1 - u0) / (d1 - d0)
            if lo is not None and hi is not None:
                a, b = lo[0], hi[0]
                if nxt is None or not a < nxt < b:
                    nxt = 0.5 * (a + b)
                # the secant nears the root from one side: a point a little past it closes the bracket
                if nxt - a < 0.25 * tol:
                    nxt = min(a + 0.5 * tol, 0.5 * (a + b))
                elif b - nxt < 0.25 * tol:
                    nxt = max(b - 0.5 * tol, 0.5 * (a + b))
            else:
                side = 1.0 if hi is None else -1.0
                if nxt is None or (nxt - u) * side <= 0.0:
                    nxt = u + side * step
                    step *= 2.0
                nxt = u + side * min(max(abs(nxt - u), 0.5 * tol), 1.0)  # at most a factor e a step
            u = nxt
            s = math.exp(u)
        if lo is None or hi is None:
            return
        if lo[1] <= known.passed or known.exact(lo[1]):
            return
        start = lo[1] * (1.0 - 2.0 * tol)  # another run binds there: follow it from there


def _search(ok, ok1, guess):
    """The bracket and the bisection of :func:`scaled_row`: the largest scale with ``ok``, 0 or inf."""
    lo, hi = (1.0, None) if ok1 else (None, 1.0)
    factor = 1.0 + 4.0 * SCALE_RTOL
    while lo is None or hi is None:
        if ok(guess):
            lo = guess
        else:
            hi = guess
        if lo is None:
            if hi < 1e-9:  # the part that does not scale fills the limit alone
                return 0.0
            guess = hi / factor
        elif hi is None:
            if lo > 1e9:
                return math.inf
            guess = lo * factor
        factor *= factor
    while hi > lo * (1.0 + SCALE_RTOL):
        mid = math.sqrt(lo * hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo


def scaled_row(name, unit, at, limit, margin, passes=None, estimate=None, distance=None):
    """A preflight row not linear in the motion, with its largest passing scale (bisection to :data:`SCALE_RTOL`).

    The prediction is taken to grow with the scale (its linear part does; the friction's saturates).  The
    bracket starts from ``estimate(allowed)``, or the scale that holds the non-scaling part at its value at
    scale 1; a ``distance`` lets :func:`_prime` run the verdict first where it decides the bisection's steps
    (:class:`_Monotone`), so most steps need no run of their own.  The scale returned is then run unless it
    was, and the plain bisection decides if it does not pass.

    Parameters
    ----------
    name, unit : str
        The row's name and unit.
    at : callable
        ``at(s)``: the row's fields at scale ``s`` (``nominal``, ``spread``, ``fixed``, ``predicted``...).
    limit : float
        The limit, in ``unit``.
    margin : float
        Fraction of it kept free.
    passes : callable, optional
        ``passes(s, allowed)``: the row's verdict at ``s`` (default ``at(s)["predicted"] <= allowed``).
    estimate : callable, optional
        ``estimate(allowed)``: the scale the search starts from.
    distance : callable, optional
        ``distance(s, allowed)``: positive where the row fails at ``s``, about linear in ``log s`` near the
        largest passing scale.

    Returns
    -------
    dict
        The fields at scale 1 with ``name``, ``unit``, ``limit``, ``allowed``, ``passes`` and ``max_scale``.
    """
    allowed = (1.0 - margin) * limit
    row = dict(at(1.0), name=name, unit=unit, limit=limit, allowed=allowed)

    def test(s):
        return passes(s, allowed) if passes is not None else at(s)["predicted"] <= allowed

    known = _Monotone(test)
    row["passes"] = ok1 = known.exact(1.0)
    scaled = (1.0 + row["spread"]) * row["nominal"]
    if scaled <= 0.0:
        row["max_scale"] = math.inf if ok1 else 0.0
        return row
    guess = estimate(allowed) if estimate is not None else (allowed - row["fixed"]) / scaled
    if not ((1.0 if ok1 else 0.0) < guess < (math.inf if ok1 else 1.0)):
        guess = 2.0 if ok1 else 0.5
    if distance is not None:
        _prime(known, lambda s: distance(s, allowed), guess)
    lo = _search(known, ok1, guess)
    if 0.0 < lo < math.inf and lo not in known.run and not known.exact(lo):  # the scale returned passes, run
        lo = _search(test, ok1, guess)
    row["max_scale"] = lo
    return row
