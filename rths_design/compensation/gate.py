"""A compensator that tells the truth: the tolerance gate and the automatic trade-off.

:func:`design_compensator` designs the filter that will be written (the *discrete* compensator) and
predicts its band error as ``D(e^{jwT}) P(jw)``, ``P`` the fitted plant: the largest gain error (dB) and
phase error (deg) over the band.  It compares them with a tolerance (:data:`DEFAULT_TOLERANCE`, 0.5 dB and
3 degrees) and returns a :class:`CompensatorDesign` that says whether the tolerance is met and, when it is
not, the best it reached and option sets that do reach it (each verified by designing it).

* **Automatic trade-off.**  Without a bound from the user the design walks the front between band error
  and high-frequency gain: bounds on ``|D|`` above ``hf_start`` from 0 dB to ``hf_ceiling_db`` (default
  :data:`DEFAULT_HF_CEILING_DB`, 20 dB: ten times the sensor noise above the band, the bound the project
  also puts on the Realization 2 mass path's own gain), refined by bisection, and picks the least bound
  that meets the tolerance.  The high-frequency gain is the noise the compensator adds and, for a
  compensator inside Realization 2's force loop, what pushes that loop toward its neutral limit
  (:data:`rths_design.compensation.mass_path.MAX_NEUTRAL_GAIN`; check with ``rths stability``): lower is
  better once the band is right.
* **Methods.**  ``"inverse"``: the analytic inverse (:func:`design_inverse`), discretized.
  ``"convex"``: :func:`design_convex_loop` on the discretized inverse at the same bound (the band's worst
  error minimised with the transition region and the loop's tracking error, for a family of low-pass
  commands, held no worse than the inverse's); when the solver finds nothing better, the inverse is used
  and the design says so.
* **Judged in the loop.**  Both are played through the fitted plant with the default command
  (:func:`rths_design.compensation.tracking.blwn_command`: band-limited white noise, 30 s) and their
  normalized RMS tracking errors are reported; ``"convex"`` keeps the inverse when it does not track better.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rths_design.compensation.convex_loop import COMMAND_CORNERS, design_convex_loop, loop_family
from rths_design.compensation.discretize import discretize
from rths_design.compensation.inverse import design_inverse
from rths_design.compensation.plant import as_plant, check_band
from rths_design.compensation.tracking import blwn_command, simulate_series, tracking_error
from rths_design.compensation.verify import band_grid, residuals
from rths_design.errors import InputError

__all__ = ["DEFAULT_TOLERANCE", "DEFAULT_HF_CEILING_DB", "DesignPoint", "CompensatorDesign", "design_compensator",
           "fit_band_error"]

#: Tolerance on the predicted band error: (gain, dB; phase, degrees).
DEFAULT_TOLERANCE = (0.5, 3.0)
#: Highest bound (dB) the automatic trade-off may choose; above it only an explicit ``--max-hf-gain``.
DEFAULT_HF_CEILING_DB = 20.0
#: Highest bound (dB) a suggestion may name.
SUGGEST_MAX_DB = 60.0
_STEP_DB = 2.0
_BISECT = 4


@dataclass
class DesignPoint:
    """One point of the trade-off front (a design at one bound).

    Attributes
    ----------
    bound_db : float
        Bound on the compensator's gain above ``hf_start``, dB.
    hf_gain_db : float
        Its actual largest gain there, dB (nan when no design meets the bound).
    gain_db, phase_deg, delay_ms : float
        Predicted band error (discrete compensator times the fit), dB, degrees, ms.
    meets : bool
        Whether both errors are within the tolerance.
    method : str
        The design written at this point (``"inverse"`` or ``"convex"``).
    """

    bound_db: float
    hf_gain_db: float
    gain_db: float
    phase_deg: float
    delay_ms: float
    meets: bool
    method: str

    def as_dict(self):
        """Plain dict (for JSON)."""
        return dict(self.__dict__)


@dataclass
class CompensatorDesign:
    """What :func:`design_compensator` designed, predicted and decided.

    Attributes
    ----------
    D : DiscreteCompensator or None
        The compensator to write (the chosen point, or the best reached when the tolerance is not met);
        None when no bound up to the ceiling can be met at all.
    method, used : str
        The method asked for, and the one whose filter ``D`` is (``"convex"`` may fall back to
        ``"inverse"``).
    band, fs, hf_start, target_delay : see :func:`design_compensator`
    tolerance : (float, float)
        Gain (dB) and phase (deg).
    predicted : Residuals or None
        Predicted band error of ``D``.
    met : bool
        Whether ``predicted`` is within ``tolerance``.
    bound_db : float or None
        The bound ``D`` was designed with.
    bound_source : str
        ``"user"`` (``max_hf_gain_db`` given) or ``"automatic"`` (the trade-off).
    front : list of DesignPoint
        Every design evaluated with the requested method and band, by bound (up to the ceiling, and
        beyond it when the suggestions searched a higher bound).
    loop : dict
        Normalized RMS tracking errors on the fitted plant, ``{"inverse": ..., "convex": ...,
        "command": ...}``.
    notes : list of str
        What happened (fall-backs, why convex does not beat the inverse, ...).
    suggestions : list of dict
        When the tolerance is not met: ``{"options": [...], "text": ..., "predicted": {...}}``, each an
        option set that reaches the tolerance (verified).
    accepted : bool
        Set by the caller when the user accepts an unmet tolerance.
    margin : (float, float)
        The model's own error (dB, deg) added to the prediction before it is compared with the tolerance.
    """

    D: object
    method: str
    used: str
    band: tuple
    fs: float
    hf_start: float
    target_delay: float
    tolerance: tuple
    predicted: object
    met: bool
    bound_db: object
    bound_source: str
    front: list = field(default_factory=list)
    loop: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)
    suggestions: list = field(default_factory=list)
    accepted: bool = False
    margin: tuple = (0.0, 0.0)

    def tolerance_record(self):
        """The facts the bundle records: tolerance, predicted errors, met or accepted."""
        p = self.predicted
        return {
            "gain_db": float(self.tolerance[0]), "phase_deg": float(self.tolerance[1]),
            "band_hz": [float(v) for v in self.band],
            "predicted": None if p is None else {"gain_db": p.gain_db, "phase_deg": p.phase_deg,
                                                 "delay_ms": p.delay_ms, "worst_error": p.worst_error},
            "on": "discrete compensator times the fitted plant",
            "model_margin": {"gain_db": float(self.margin[0]), "phase_deg": float(self.margin[1])},
            "met": bool(self.met), "accepted": bool(self.accepted and not self.met),
        }

    def as_dict(self):
        """Plain dict of the whole report (for JSON)."""
        return {
            "method": self.method, "used": self.used, "band_hz": list(self.band), "fs": self.fs,
            "hf_start_hz": self.hf_start, "target_delay_s": self.target_delay,
            "tolerance": self.tolerance_record(), "bound_db": self.bound_db, "bound_source": self.bound_source,
            "front": [q.as_dict() for q in self.front], "loop": dict(self.loop), "notes": list(self.notes),
            "suggestions": list(self.suggestions),
        }

    def failure(self):
        """``(line, detail_lines)`` describing an unmet tolerance (the command line's error)."""
        tg, tp = self.tolerance
        lo, hi = self.band
        if self.predicted is None:
            head = (f"no {self.method} compensator meets any gain bound up to {self.bound_db:g} dB above "
                    f"{self.hf_start:g} Hz")
        else:
            p = self.predicted
            where = ("with your bound" if self.bound_source == "user" else "up to the automatic ceiling")
            fit_part = (f" plus the fit's own {self.margin[0]:.2f} dB / {self.margin[1]:.2f} deg"
                        if any(self.margin) else "")
            head = (f"predicted band error {p.gain_db:.2f} dB / {p.phase_deg:.1f} deg over {lo:g}-{hi:g} Hz"
                    f"{fit_part} is outside the tolerance {tg:g} dB / {tp:g} deg (best {where}, "
                    f"{self.bound_db:.3g} dB above {self.hf_start:g} Hz)")
        if self.suggestions:
            head += "; would reach it: " + " or ".join(" ".join(s["options"]) for s in self.suggestions)
        else:
            head += "; no option set tried reaches it"
        head += " (or --accept-tolerance)" if self.D is not None else " (nothing to accept)"
        detail = [f"  {s['text']}" for s in self.suggestions]
        detail += [f"  note: {n}" for n in self.notes]
        detail.append("  nothing written")
        return head, detail


def fit_band_error(report, band):
    """The fit's own largest error (dB, deg) over ``band``: the margin a prediction on the fit carries.

    Parameters
    ----------
    report : dict
        A fit report (``rths fit``): its ``errors`` (``freq_hz``, ``gain_db``, ``phase_deg``, model over data
        at each fitted frequency) when it has them, else its ``max_db`` and ``max_deg`` over the fit's band.
    band : (float, float)
        The compensation band, Hz.

    Returns
    -------
    (float, float)
        The largest errors at the fitted frequencies inside ``band``; the fit's whole-band largest when it
        records no per-frequency errors or fewer than 2 fall inside ``band`` or ``band`` reaches beyond the
        fitted frequencies (an extrapolated fit).
    """
    whole = (max(0.0, float(report.get("max_db") or 0.0)), max(0.0, float(report.get("max_deg") or 0.0)))
    errors = report.get("errors")
    if not isinstance(errors, dict):
        return whole
    f = np.asarray(errors.get("freq_hz", []), float)
    inside = (f >= band[0]) & (f <= band[1])
    if inside.sum() < 2 or f.size == 0 or band[1] > f.max() * (1 + 1e-9):
        return whole
    return (float(np.max(np.abs(np.asarray(errors["gain_db"], float)[inside]))),
            float(np.max(np.abs(np.asarray(errors["phase_deg"], float)[inside]))))


def _meets(res, tol, margin=(0.0, 0.0)):
    return res.gain_db + margin[0] <= tol[0] and res.phase_deg + margin[1] <= tol[1]


def _score(res, tol):
    return max(res.gain_db / tol[0], res.phase_deg / tol[1])


class _Designer:
    """Designs at one bound, cached: the discrete filter, its prediction, the method actually used."""

    def __init__(self, plant, band, fs, method, hf_start, target_delay, rhp, discretization, allow_zoh, tol,
                 margin):
        self.plant, self.band, self.fs, self.method, self.margin = plant, band, fs, method, margin
        self.robust_loop = False
        self.hf_start, self.target_delay, self.tol = hf_start, target_delay, tol
        self.rhp, self.discretization, self.allow_zoh = rhp, discretization, allow_zoh
        self.f = band_grid(band, 200)
        self.P = plant.frequency_response(self.f)
        self.cache = {}

    def inverse(self, bound):
        C = design_inverse(self.plant.tf, self.plant.delay, self.band, fs=self.fs, max_hf_gain_db=bound,
                           hf_start=self.hf_start, rhp=self.rhp, target_delay=self.target_delay)
        return C, discretize(C, self.fs, self.band, method=self.discretization, allow_zoh=self.allow_zoh)

    def at(self, bound):
        """``(point, D, D_inv, note)``; D None when the bound cannot be met."""
        key = round(float(bound), 6)
        if key in self.cache:
            return self.cache[key]
        try:
            C, D_inv = self.inverse(bound)
        except InputError as exc:
            out = (DesignPoint(float(bound), math.nan, math.inf, math.inf, math.nan, False, self.method),
                   None, None, str(exc))
            self.cache[key] = out
            return out
        D, used, note = D_inv, "inverse", ""
        if self.method == "convex":
            D_c, note = design_convex_loop(self.plant, self.band, self.fs, D_inv, max_hf_gain_db=bound,
                                           hf_start=self.hf_start, target_delay=self.target_delay)
            if D_c is not None and self.robust_loop:
                D_c, note = self.robust(D_c, D_inv, note)
            if D_c is not None:
                D, used = D_c, "convex"
                D.info.update({k: v for k, v in D_inv.info.items() if k not in D.info})
                D.info["continuous_method"] = "convex over the discretized inverse"
                D.info["discretization"] = "direct (optimised in z)"
                D.info["reference_inverse"] = residuals(self.f, D_inv.frf(self.f) * self.P, self.band,
                                                        self.target_delay).as_dict()
        res = residuals(self.f, D.frf(self.f) * self.P, self.band, self.target_delay)
        g = float(D.info.get("hf_gain_db", math.nan))
        out = (DesignPoint(float(bound), g, res.gain_db, res.phase_deg, res.delay_ms,
                           _meets(res, self.tol, self.margin), used),
               D, D_inv, note)
        self.cache[key] = out
        return out

    def robust(self, D_c, D_inv, note):
        """Keep the convex design only if it beats the inverse in the loop by more than the fit's accuracy.

        With the true path ``P (1 + d)``, ``|d| <= eps`` (the fit's own error as a relative complex error),
        each loop error moves by at most ``eps R`` (``R`` the weighted RMS of ``D P``).  For every command
        of the family whose inverse error exceeds ``eps (R_c + R_i)`` (a ranking the fit can decide), the
        convex design must win by that much; below it both are within the fit's accuracy of each other.
        """
        eps = abs(10 ** (self.margin[0] / 20) * np.exp(1j * np.radians(self.margin[1])) - 1.0)
        if eps == 0.0:
            return D_c, note
        f_l, family = loop_family(self.band, self.fs)
        P = self.plant.frequency_response(f_l)
        t = np.exp(-2j * np.pi * f_l * self.target_delay)
        Hc, Hi = D_c.frf(f_l) * P, D_inv.frf(f_l) * P
        for c, w in zip(COMMAND_CORNERS, family):
            Lc, Li = (float(np.sqrt(np.sum(w * np.abs(H - t) ** 2))) for H in (Hc, Hi))
            Rc, Ri = (float(np.sqrt(np.sum(w * np.abs(H) ** 2))) for H in (Hc, Hi))
            slack = eps * (Rc + Ri)
            if Li > slack and Lc + slack > Li:
                return None, (f"in the loop it does not beat the inverse by more than the fit's accuracy "
                              f"(command band-limited to {c:g} x the band edge: {100 * Lc:.2f} % against "
                              f"{100 * Li:.2f} %, fit accuracy {100 * slack:.2f} %)")
        return D_c, note

    def least_meeting(self, lo_db, hi_db, step=_STEP_DB):
        """Least bound in ``[lo_db, hi_db]`` that meets the tolerance (grid, then bisection), or None."""
        grid = list(np.arange(lo_db, hi_db, step)) + [hi_db]
        prev = None
        for b in grid:
            if self.at(b)[0].meets:
                if prev is None:
                    return b
                a, c = prev, b
                for _ in range(_BISECT):
                    mid = 0.5 * (a + c)
                    if self.at(mid)[0].meets:
                        c = mid
                    else:
                        a = mid
                return c
            prev = b
        return None

    def best(self):
        pts = [(k, v) for k, v in self.cache.items() if v[1] is not None]
        if not pts:
            return None
        return min(pts, key=lambda kv: (max(kv[1][0].gain_db / self.tol[0], kv[1][0].phase_deg / self.tol[1]),
                                        kv[0]))[0]


def _ceil_to(x, q=0.5):
    return math.ceil(x / q - 1e-9) * q


def _suggest(designer, make, band, method, max_bound, user_bound, tol, hf_start_given):
    """Option sets that reach the tolerance, each verified by designing it as the command would."""
    out = []
    # 1. a higher bound, same method and band
    b = designer.least_meeting(max_bound + _STEP_DB, SUGGEST_MAX_DB, step=4.0)
    if b is not None:
        b = _ceil_to(b)
        pt = designer.at(b)[0]
        if pt.meets:
            out.append({"options": ["--max-hf-gain", f"{b:g}"], "predicted": pt.as_dict(),
                        "text": f"--max-hf-gain {b:g}: {pt.gain_db:.2f} dB / {pt.phase_deg:.2f} deg "
                                f"({pt.method}), {b:g} dB of noise gain above {designer.hf_start:g} Hz"})
    # 2. the convex design, within the same bounds or, failing that, with a higher one
    if method == "inverse":
        conv = make(band=band, method="convex")
        if user_bound is None:
            b = conv.least_meeting(0.0, max_bound)
        else:
            b = user_bound if conv.at(user_bound)[0].meets else None
        opts = ["--method", "convex"]
        if b is None:
            b = conv.least_meeting(max_bound + _STEP_DB, SUGGEST_MAX_DB, step=4.0)
            if b is not None:
                b = _ceil_to(b)
                opts += ["--max-hf-gain", f"{b:g}"]
        if b is not None and conv.at(b)[0].meets:
            pt = conv.at(b)[0]
            out.append({"options": opts, "predicted": pt.as_dict(),
                        "text": f"{' '.join(opts)}: {pt.gain_db:.2f} dB / {pt.phase_deg:.2f} deg at {b:.3g} dB"})
    # 3. a narrower band, same method and bounds
    lo, hi = band
    for frac in (0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2):
        edge = math.floor(hi * frac * 10) / 10
        if edge <= max(lo, 0.0) or edge <= 0:
            break
        narrow = make(band=(lo, edge), method=method)
        if not narrow.at(max_bound)[0].meets:
            continue
        b = user_bound if user_bound is not None else narrow.least_meeting(0.0, max_bound)
        pt = narrow.at(b)[0]
        if pt.meets:
            opts = ["--band", f"{lo:g}", f"{edge:g}"]
            out.append({"options": opts, "predicted": pt.as_dict(),
                        "text": f"--band {lo:g} {edge:g}: {pt.gain_db:.2f} dB / {pt.phase_deg:.2f} deg at "
                                f"{b:.3g} dB above {narrow.hf_start:g} Hz"
                                + ("" if hf_start_given else " (hf_start twice the new edge)")})
        break
    return out


def design_compensator(G, tau, band, fs, *, method="inverse", max_hf_gain_db=None, hf_start=None,
                       tolerance=DEFAULT_TOLERANCE, hf_ceiling_db=DEFAULT_HF_CEILING_DB, rhp="reflect",
                       target_delay=0.0, discretization="tustin", allow_zoh=False, suggest=True, command=None,
                       model_error=(0.0, 0.0), robust_loop=False):
    """Design, predict and gate a discrete compensator for ``G(s) exp(-s tau)`` (see the module notes).

    Parameters
    ----------
    G : control.TransferFunction
        Fitted rational part.
    tau : float
        Fitted delay, s.
    band : (float, float)
        Band, Hz.
    fs : float
        Loop sample rate, Hz.
    method : {"inverse", "convex"}
        Design method.
    max_hf_gain_db : float, optional
        The user's bound on the gain above ``hf_start``, dB; None runs the automatic trade-off.
    hf_start : float, optional
        Start of the bounded region, Hz (default twice the band's upper edge).
    tolerance : (float, float)
        Gain (dB) and phase (deg) tolerance on the predicted band error.
    hf_ceiling_db : float
        Highest bound the automatic trade-off may choose, dB.
    rhp : {"reflect", "zpetc"}
        Right-half-plane zeros (:func:`design_inverse`).
    target_delay : float
        Target delay, s.
    discretization : {"tustin", "matched", "foh", "zoh"}
        Discretization of the inverse (the convex design is optimised in z over its poles).
    allow_zoh : bool
        Allow the zero-order hold.
    suggest : bool
        Search option sets that reach the tolerance when it is not met.
    command : array_like, optional
        Command for the loop judgment (default :func:`blwn_command` over the band, 30 s, seed 0).
    model_error : (float, float)
        The fit's own largest error against its FRF over the band (dB, deg; :func:`fit_band_error`):
        the tolerance counts as met when the prediction plus this margin is within it.
    robust_loop : bool
        Keep the convex design only if it beats the inverse in the loop by more than ``model_error`` allows
        for the worst plant error (``_Designer.robust``).  Off by default: the fit report's largest error
        is taken against the noisy FRF and is far larger than the fit's error against the plant, so this
        rule rejects nearly every convex design (on the 20 actuators of the tests it kept 1 in 40).

    Returns
    -------
    CompensatorDesign

    Raises
    ------
    InputError
        Bad plant, band, tolerance or method; a user bound that no design meets (the message gives the
        lowest reached).
    """
    if method not in ("inverse", "convex"):
        raise InputError(f"method must be inverse or convex, got {method!r}")
    tol = tuple(float(v) for v in tolerance)
    if len(tol) != 2 or not all(math.isfinite(v) and v > 0 for v in tol):
        raise InputError(f"tolerance must be two positive numbers (dB, deg), got {tolerance!r}")
    plant = as_plant(G, tau)
    lo, hi = check_band(band, fs)
    margin = tuple(max(0.0, float(v)) for v in model_error)
    hf_start_given = hf_start is not None

    def make(band=(lo, hi), method=method):
        hs = float(hf_start) if hf_start_given else 2.0 * band[1]
        d = _Designer(plant, band, float(fs), method, hs, float(target_delay), rhp, discretization,
                      allow_zoh, tol, margin)
        d.robust_loop = bool(robust_loop)
        return d

    designer = make()
    notes = []
    if max_hf_gain_db is not None:
        pt, D, D_inv, note = designer.at(float(max_hf_gain_db))
        if D is None:
            raise InputError(note)
        bound, source, max_bound = float(max_hf_gain_db), "user", float(max_hf_gain_db)
    else:
        max_bound = float(hf_ceiling_db)
        bound = designer.least_meeting(0.0, max_bound)
        if bound is None:
            bound = designer.best()
        source = "automatic"
    report = CompensatorDesign(D=None, method=method, used=method, band=(lo, hi), fs=float(fs),
                               hf_start=designer.hf_start, target_delay=float(target_delay), tolerance=tol,
                               predicted=None, met=False, bound_db=max_bound if bound is None else bound,
                               bound_source=source, notes=notes, margin=margin)
    if bound is not None:
        pt, D, D_inv, note = designer.at(bound)
        report.D, report.used = D, pt.method
        report.predicted = residuals(designer.f, D.frf(designer.f) * designer.P, (lo, hi), target_delay)
        report.met = _meets(report.predicted, tol, margin)
        if method == "convex" and pt.method == "inverse":
            notes.append(f"convex falls back to the inverse: {note}")
        elif method == "convex":
            w_c, w_i = D.info.get("worst_error_vs_inverse", [0.0, 1.0])
            if w_c > 0.95 * w_i:
                notes.append(f"convex barely improves on the inverse at this bound (worst band error {w_c:.4f} "
                             f"against {w_i:.4f}): tracking no worse than the inverse in the loop, for commands "
                             "down to a 64th of the band, leaves little room")
        _judge_in_loop(report, plant, D, D_inv, command, notes)
        D = report.D
        D.info["tolerance"] = report.tolerance_record()
        D.info["tradeoff"] = {"bound_source": source, "bound_db": bound, "ceiling_db": max_bound,
                              "front": [q.as_dict() for q in sorted((v[0] for v in designer.cache.values()),
                                                                    key=lambda q: q.bound_db)]}
        D.info["loop"] = dict(report.loop)
    report.front = sorted((v[0] for v in designer.cache.values()), key=lambda q: q.bound_db)
    if not report.met and suggest:
        report.suggestions = _suggest(designer, make, (lo, hi), method, max_bound,
                                      None if source == "automatic" else max_bound, tol, hf_start_given)
        # the front as far as the suggestions walked it (beyond the ceiling: where a higher bound would go)
        report.front = sorted((v[0] for v in designer.cache.values()), key=lambda q: q.bound_db)
    return report


def _judge_in_loop(report, plant, D, D_inv, command, notes):
    """Tracking errors of the written filter and of the inverse on the fitted plant; convex kept only if better."""
    fs = report.fs
    r = blwn_command(fs, report.band) if command is None else np.asarray(command, float)
    e_inv = tracking_error(r, simulate_series(D_inv, plant.frequency_response, r, fs), fs, report.target_delay)
    report.loop = {"command": "band-limited white noise over the band, 30 s" if command is None else "given",
                   "inverse": e_inv, "on": "fitted plant"}
    if report.used == "convex":
        e_cvx = tracking_error(r, simulate_series(D, plant.frequency_response, r, fs), fs, report.target_delay)
        report.loop["convex"] = e_cvx
        if e_cvx > e_inv:
            notes.append(f"convex tracks worse in the loop than the inverse ({100 * e_cvx:.2f} % against "
                         f"{100 * e_inv:.2f} %) although its band error is smaller: the inverse is written")
            report.D, report.used = D_inv, "inverse"
            report.predicted = residuals(band_grid(report.band, 200),
                                         D_inv.frf(band_grid(report.band, 200))
                                         * plant.frequency_response(band_grid(report.band, 200)),
                                         report.band, report.target_delay)
            report.met = _meets(report.predicted, report.tolerance, report.margin)
