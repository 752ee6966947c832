"""The delayed rational plant ``G(s) exp(-s tau)``: what a fit produces and designs, loops and plots use.

One container, :class:`DelayedPlant`, holds the rational part ``G`` (a
python-control ``TransferFunction``, ``s`` in rad/s), the delay ``tau`` (s)
and, for a fitted model, the band and the fit's report; it is the one reader
and writer of the fit files (schema ``"rths.fit/1"``).  It lives with the
identification because the fitter (:class:`~rths_design.sysid.fit.RationalFit`)
makes it; compensation (:func:`rths_design.compensation.as_plant` checks it
for a design), stability loops and the command line read it.

Conventions: zeros and poles in rad/s; ``k`` is the ratio of the leading
coefficients, ``G(s) = k prod(s - z) / prod(s - p)``; frequencies in Hz.
Responses are evaluated in factored form, which keeps high-order products
well conditioned (no polynomial expansion).

File format ``rths.fit/1``: ``num`` and ``den`` (coefficients, highest power
first, ``s`` in rad/s), ``delay`` (s, 0 when absent), ``band`` ([lo, hi] Hz),
``input`` and ``output`` (channel names) and ``report``; a multi-output file
holds ``{"fits": [...]}`` (:func:`write_fits`).

>>> import control as ct
>>> P = DelayedPlant(ct.tf([1.0], [0.01, 1.0]), 0.002)
>>> round(abs(P.frequency_response(0.0)), 12)
1.0
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from rths_runtime.jsonio import dumps, write_json

from rths_design.errors import InputError
from rths_design.sysid._document import JsonDocument, read_json

__all__ = ["DelayedPlant", "write_fits", "zpk_eval", "zpk_of_tf", "real_poly_roots"]

# Zeros farther than this multiple of the band edge are treated as at infinity.
_FAR_ZERO = 1e6


def zpk_eval(z, p, k, s):
    """Evaluate ``k prod(s - z) / prod(s - p)`` at the complex points ``s`` (array).

    Parameters
    ----------
    z, p : array_like of complex
        Zeros and poles, in the units of ``s`` (rad/s in the s-plane; plain
        numbers in the z-plane).
    k : float or complex
        Leading-coefficient gain.
    s : complex or array_like of complex
        Evaluation points (``2j pi f`` for a continuous frequency response
        at ``f`` Hz).

    Returns
    -------
    numpy.ndarray of complex
        The values, shape of ``s``; ``inf``/``nan`` where ``s`` hits a pole.
    """
    s = np.asarray(s, dtype=complex)
    h = np.full(s.shape, complex(k))
    for zi in np.atleast_1d(z):
        h = h * (s - zi)
    for pi in np.atleast_1d(p):
        h = h / (s - pi)
    return h


def zpk_of_tf(G, name="G"):
    """Zeros, poles (rad/s) and leading-coefficient gain of a SISO continuous transfer function.

    Parameters
    ----------
    G : control.TransferFunction
        SISO, continuous (``dt = 0``; ``None`` for a static gain), not identically zero, finite
        coefficients; anything ``control.tf`` converts (e.g. a StateSpace)
        is accepted too.
    name : str
        Name used in error messages.

    Returns
    -------
    z, p : numpy.ndarray of complex
        Zeros and poles, rad/s (roots of the numerator and denominator).
    k : float
        Ratio of the leading coefficients, ``G(s) = k prod(s - z) / prod(s - p)``.

    Raises
    ------
    InputError
        When ``G`` cannot be converted or breaks one of the conditions above.
    """
    import control as ct

    if not isinstance(G, ct.TransferFunction):
        try:
            G = ct.tf(G)
        except Exception as exc:  # control raises many types for unconvertible input
            raise InputError(f"{name} must be a control.TransferFunction, got {type(G).__name__}") from exc
    if G.ninputs != 1 or G.noutputs != 1:
        raise InputError(f"{name} must be SISO, got {G.noutputs} outputs x {G.ninputs} inputs")
    if not G.isctime():  # dt = 0, or None for a static gain
        raise InputError(f"{name} must be a continuous-time transfer function (dt = 0), got dt = {G.dt}")
    num_list, den_list = ct.tfdata(G)
    num = np.trim_zeros(np.atleast_1d(np.asarray(num_list[0][0], float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den_list[0][0], float)), "f")
    if num.size == 0 or not np.any(num):
        raise InputError(f"{name} is identically zero")
    if not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
        raise InputError(f"{name} has non-finite coefficients")
    return np.roots(num), np.roots(den), float(num[0] / den[0])


def real_poly_roots(roots):
    """Return ``roots`` with conjugate pairs made exact (so polynomials and sections are real).

    Parameters
    ----------
    roots : array_like of complex
        Roots of a real polynomial, any unit (rad/s or z-plane), with
        rounding errors.  A root with ``|Im r| <= 1e-12 max(1, |r|)`` is
        made real; every other root must have a conjugate partner within
        ``1e-6 max(1, |r|)``.

    Returns
    -------
    numpy.ndarray of complex
        The same number of roots, in order of first appearance: real roots
        with zero imaginary part, each pair as ``c, conj(c)`` with
        ``Im c > 0`` and ``c`` the mean of the two partners.

    Raises
    ------
    InputError
        When a complex root has no conjugate partner.
    """
    roots = np.asarray(roots, dtype=complex)
    out = []
    used = np.zeros(roots.size, bool)
    for i, r in enumerate(roots):
        if used[i]:
            continue
        used[i] = True
        if abs(r.imag) <= 1e-12 * max(1.0, abs(r)):
            out.append(complex(r.real, 0.0))
            continue
        j = min((j for j in range(roots.size) if not used[j]),
                key=lambda j: abs(roots[j] - np.conj(r)), default=None)
        if j is None or abs(roots[j] - np.conj(r)) > 1e-6 * max(1.0, abs(r)):
            raise InputError(f"root {r:.6g} has no complex-conjugate partner: the system is not real")
        used[j] = True
        c = complex(0.5 * (r.real + roots[j].real), 0.5 * (abs(r.imag) + abs(roots[j].imag)))
        out.extend([c, c.conjugate()])
    return np.array(out, dtype=complex)


@dataclass(frozen=True)
class DelayedPlant(JsonDocument):
    """A plant ``tf(s) exp(-s delay)``: a fitted model or one given analytically.

    Attributes
    ----------
    tf : control.TransferFunction
        Rational part ``G``, continuous time, SISO, ``s`` in rad/s.
    delay : float
        Pure delay ``tau``, s (0 when fitted without delay).
    band : (float, float)
        Band of the fit, Hz (``(0, 0)`` when not fitted).
    report : dict
        The fit's report (see :meth:`rths_design.sysid.fit.RationalFit.fit`):
        ``rms_db``, ``max_db``, ``rms_deg``, ``max_deg`` (model /
        measurement over the band), ``poles``, ``zeros`` (rad/s, as
        [re, im] pairs in a file), ``dc_gain``, ``delay``, ``minimum_phase``,
        ``rhp_zeros``, ``implied_delay`` (the delay the RHP zeros stand
        for, s), ``hint``, ``n_points``, ``n_zeros``, ``n_poles``,
        ``weighting``, ``cost``, ``time_s``; a file may add ``source``
        (the record it was identified from).
    input, output : str
        Channel names.
    """

    tf: object
    delay: float = 0.0
    band: tuple = (0.0, 0.0)
    report: dict = field(default_factory=dict)
    input: str = "u"
    output: str = "y0"

    @cached_property
    def zpk(self):
        """``(z, p, k)`` of ``tf``: every root of the numerator and denominator (rad/s, conjugate
        pairs exact) and the ratio of the leading coefficients."""
        z, p, k = zpk_of_tf(self.tf)
        return real_poly_roots(z), real_poly_roots(p), k

    @property
    def poles(self):
        """Poles, rad/s."""
        return self.zpk[1]

    @property
    def zeros(self):
        """Finite zeros, rad/s.

        Roots beyond ``1e6`` times the band edge come from numerator
        coefficients at round-off level (zeros at infinity) and are left out
        (all are kept when the band is unknown); :attr:`zpk` keeps them.
        """
        z = self.zpk[0]
        edge = 2 * np.pi * float(self.band[1])
        return z[np.abs(z) < _FAR_ZERO * edge] if edge > 0 else z

    @property
    def is_minimum_phase(self):
        """True when every zero is in the open left half-plane (the delay
        aside: the rational part then has a stable inverse)."""
        z = self.zeros
        return bool(np.all(z.real < 0)) if z.size else True

    @property
    def dc_gain(self):
        """``G(0)`` (the delay has unit DC gain)."""
        return float(zpk_eval(*self.zpk, 0.0).real)

    def frequency_response(self, f_hz):
        """``G(j 2 pi f) exp(-j 2 pi f tau)``, delay included, one complex value per frequency of ``f_hz`` (Hz)."""
        s = 2j * np.pi * np.asarray(f_hz, float)
        return zpk_eval(*self.zpk, s) * np.exp(-s * self.delay)

    # -- JSON (schema rths.fit/1; to_dict, to_json, from_dict from JsonDocument) --
    SCHEMA = "rths.fit/1"
    KIND = "fit"

    def _to_fields(self):
        # Coefficients highest power first, s in rad/s; complex report values as [re, im].
        num, den = (np.asarray(c[0][0], float) for c in (self.tf.num, self.tf.den))
        return {"num": num, "den": den, "delay": self.delay, "band": list(self.band), "input": self.input,
                "output": self.output, "report": self.report}

    @classmethod
    def _from_fields(cls, d):
        import control

        num, den = np.asarray(d["num"], float), np.asarray(d["den"], float)
        if num.ndim != 1 or den.ndim != 1 or not (np.all(np.isfinite(num)) and np.all(np.isfinite(den))):
            raise ValueError("num and den must be finite 1-D lists")
        if not np.any(num) or den.size == 0 or den[0] == 0 or num.size > den.size:
            raise InputError(f"num, den: expected a proper transfer function (num not all zero, deg num <= deg "
                             f"den, den[0] != 0), found num {num.tolist()}, den {den.tolist()}")
        delay = d.get("delay", 0.0)
        if isinstance(delay, bool) or not isinstance(delay, (int, float)) or not (math.isfinite(delay) and delay >= 0):
            raise InputError(f"delay: expected a finite number >= 0 s, found {delay!r}")
        band = d.get("band", (0.0, 0.0))
        if (not isinstance(band, (list, tuple)) or len(band) != 2 or
                any(isinstance(b, bool) or not isinstance(b, (int, float)) or not math.isfinite(b) or b < 0
                    for b in band) or band[0] > band[1]):
            raise InputError(f"band: expected [LO, HI] Hz with 0 <= LO <= HI, found {band!r}")
        band = tuple(float(b) for b in band)
        return cls(control.tf(num, den), float(delay), band, dict(d.get("report") or {}),
                   str(d.get("input", "u")), str(d.get("output", "y0")))

    @classmethod
    def from_json(cls, text_or_path):
        """One fit, or a list for a multi-output file, from ``text_or_path`` (JSON text or a file path)."""
        d, source = read_json(text_or_path, cls.KIND)
        if isinstance(d, dict) and "fits" in d:
            if not isinstance(d["fits"], list) or not d["fits"]:
                raise InputError(f"{source}: 'fits' must be a non-empty list")
            return [cls.from_dict(item, source) for item in d["fits"]]
        return cls.from_dict(d, source)

    @classmethod
    def load(cls, path, output=None):
        """Read a fit file; pick ``output`` (a channel name) from a multi-output file.

        Parameters
        ----------
        path : str or pathlib.Path
            Fit JSON (one fit, or ``{"fits": [...]}``).
        output : str, optional
            Output channel to pick; needed when the file holds several fits.

        Returns
        -------
        DelayedPlant

        Raises
        ------
        InputError
            Unreadable or malformed file, no fit for ``output``, or several
            fits and no ``output``.
        """
        fits = cls.from_json(Path(path))
        fits = fits if isinstance(fits, list) else [fits]
        if output is not None:
            chosen = [f for f in fits if f.output == output]
            if not chosen:
                raise InputError(f"{path}: no fit for output {output!r} (has: {', '.join(f.output for f in fits)})")
            return chosen[0]
        if len(fits) > 1:
            raise InputError(f"{path}: holds {len(fits)} fits ({', '.join(f.output for f in fits)}); "
                             "choose one by its output channel")
        return fits[0]


def write_fits(path, plants):
    """Write fits to one file: one plant as its document, several as ``{"fits": [...]}``.

    Parameters
    ----------
    path : str or pathlib.Path, optional
        File to write (atomically); None only returns the text.
    plants : DelayedPlant or list of DelayedPlant
        The fits (e.g. ``RationalFit(...).fit(frf).results_``).

    Returns
    -------
    str
        The JSON text, the form :meth:`DelayedPlant.from_json` reads.
    """
    plants = list(plants) if isinstance(plants, (list, tuple)) else [plants]
    if len(plants) == 1:
        return plants[0].to_json(path)
    doc = {"fits": [p.to_dict() for p in plants]}
    if path is None:
        return dumps(doc, indent=DelayedPlant.JSON_INDENT)
    return write_json(path, doc, indent=DelayedPlant.JSON_INDENT).rstrip("\n")
