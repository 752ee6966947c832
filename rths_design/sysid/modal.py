"""Modal parameters from FRFs: poles of a common-denominator rational fit,
cross-checked by peak picking with half-power bandwidth.

Why poles: with about 1 % damping at 1.3 Hz the half-power bandwidth is about
0.03 Hz, narrower than a Welch resolution with useful averaging, so window
leakage widens the peaks and inflates half-power damping.  The recommended
path is a leakage-free FRF (``FRFEstimator(method="lpm")`` on a long random
record, or ``method="periodic"`` for multisines) followed by a rational fit
on the complex FRF; the poles then give frequency and damping, the residues
the mode shapes.  Peak picking stays as an independent cross-check.

Conventions: ``freq_hz = |p| / 2 pi`` (undamped natural frequency),
``damping = -Re p / |p|``; mode shapes are the residue vectors across outputs
(all outputs share the input, so residues are proportional to the mode
shape), normalized to a largest component of +1, real parts returned.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from rths_design.errors import InputError
from rths_design.sysid.fit import RationalFit
from rths_design.sysid.frf import FRF

__all__ = ["Mode", "ModalFit", "identify_modes", "peak_picking", "merge_frfs"]

# Minimum relative distance between two picked peaks.
_PEAK_SEPARATION = 0.15


@dataclass
class Mode:
    """One identified mode.

    Attributes
    ----------
    freq_hz : float
        Undamped natural frequency from the pole, Hz.
    damping : float
        Damping ratio from the pole.
    shape : ndarray (n_out,)
        Real mode shape over the outputs (largest component +1).
    shape_complex : ndarray (n_out,)
        Normalized complex residues (their phase scatter shows non-proportional
        damping or noise).
    peak_freq_hz, peak_damping : float or None
        Peak-picking frequency and half-power damping of the same mode.
    """

    freq_hz: float
    damping: float
    shape: np.ndarray
    shape_complex: np.ndarray = field(default=None)
    peak_freq_hz: float | None = None
    peak_damping: float | None = None

    def to_dict(self):
        """Plain-JSON dictionary."""
        return {"freq_hz": self.freq_hz, "damping": self.damping, "shape": np.asarray(self.shape).tolist(),
                "peak_freq_hz": self.peak_freq_hz, "peak_damping": self.peak_damping}


def merge_frfs(frfs):
    """One FRF with the outputs of several FRFs on the same input and grid.

    Parameters
    ----------
    frfs : FRF or iterable of FRF

    Returns
    -------
    FRF
    """
    if isinstance(frfs, FRF):
        return frfs
    frfs = list(frfs)
    if not frfs:
        raise InputError("no FRF given")
    first = frfs[0]
    for other in frfs[1:]:
        if other.freq.shape != first.freq.shape or not np.allclose(other.freq, first.freq):
            raise InputError("FRFs to combine must share the same frequency grid")
        if other.input != first.input:
            raise InputError(f"FRFs to combine must share the input, got '{first.input}' and '{other.input}'")
    cat = lambda name: None if any(getattr(f, name) is None for f in frfs) else np.vstack(  # noqa: E731
        [getattr(f, name) for f in frfs])
    return FRF(first.freq, np.vstack([f.response for f in frfs]), cat("coherence"), cat("variance"),
               first.input, [o for f in frfs for o in f.outputs], first.estimator, first.method,
               min(f.n_averages for f in frfs), first.delay_removed, first.fs, dict(first.meta))


def peak_picking(frf, n_modes, band=None):
    """Peak frequencies and half-power damping ratios.

    Parameters
    ----------
    frf : FRF
        Response(s); the peaks of ``sum_i |H_i|^2`` are used, each measured on
        the output with the largest response at the peak.
    n_modes : int
        Number of peaks (most prominent, returned sorted by frequency).
    band : (float, float), optional
        Hz.

    Returns
    -------
    list of (float, float or None)
        ``(f_peak, zeta)`` with ``zeta = (f_hi - f_lo) / (2 f_peak)`` from the
        half-power points (linear interpolation); None where a half-power
        point lies outside the data.
    """
    sel = frf.select(band=band) if band is not None else frf
    power = np.sum(np.abs(sel.response) ** 2, axis=0)
    # Full-resolution (LPM) FRFs are noisy line to line: smooth over about
    # 0.3 % of each frequency before looking for peaks, and keep peaks at
    # least _PEAK_SEPARATION apart (relative) so noise on one resonance does
    # not count as a second mode.
    df = np.median(np.diff(sel.freq)) if sel.freq.size > 1 else 1.0
    width = max(1, int(round(0.003 * np.median(sel.freq) / df)))
    smooth = np.convolve(power, np.ones(width) / width, mode="same") if width > 1 else power
    peaks, props = signal.find_peaks(smooth, prominence=0)
    chosen = []
    for i in np.argsort(props["prominences"])[::-1]:
        fp = sel.freq[peaks[i]]
        if all(abs(fp - sel.freq[c]) > _PEAK_SEPARATION * sel.freq[c] for c in chosen):
            chosen.append(peaks[i])
        if len(chosen) == n_modes:
            break
    if len(chosen) < n_modes:
        raise InputError(f"found {len(chosen)} separate peaks, fewer than the {n_modes} modes asked for")
    top = np.sort(np.array(chosen))
    mag_all = np.abs(sel.response)
    if width > 1:
        mag_all = np.sqrt(np.array([np.convolve(m ** 2, np.ones(width) / width, mode="same") for m in mag_all]))
    out = []
    for p in top:
        mag = mag_all[np.argmax(mag_all[:, p])]
        half = mag[p] / np.sqrt(2.0)
        f = sel.freq
        lo = p
        while lo > 0 and mag[lo] > half:
            lo -= 1
        hi = p
        while hi < mag.size - 1 and mag[hi] > half:
            hi += 1
        if mag[lo] > half or mag[hi] > half:
            out.append((float(f[p]), None))
            continue
        f_lo = np.interp(half, [mag[lo], mag[lo + 1]], [f[lo], f[lo + 1]])
        f_hi = np.interp(half, [mag[hi], mag[hi - 1]], [f[hi], f[hi - 1]])
        out.append((float(f[p]), float((f_hi - f_lo) / (2.0 * f[p]))))
    return out


@dataclass(kw_only=True, eq=False)
class ModalFit:
    """Modes from the poles of a common-denominator rational fit.

    Parameters
    ----------
    n_modes : int
        Number of modes expected in the band.
    n_extra_poles : int
        Poles beyond ``2 n_modes`` (sensor or actuator dynamics), default 0.
    n_zeros : int, optional
        Numerator degree; default ``n_poles - 1`` (absolute acceleration over
        base acceleration of a shear building is strictly proper).
    band : (float, float), optional
        Band of the fit, Hz.
    delay : None, "auto" or float
        Delay term of the fit (a relative delay between input and output
        sensors), see :class:`RationalFit`.
    weighting : str
        See :class:`RationalFit`.

    Attributes
    ----------
    modes_ : list of Mode
        Sorted by frequency.
    fit_ : RationalFit
        The underlying fit.
    """

    n_modes: int
    n_extra_poles: int = 0
    n_zeros: int | None = None
    band: tuple | None = None
    delay: float | str | None = None
    weighting: str = "variance"

    def fit(self, frfs):
        """Identify the modes of one FRF (several outputs) or a list of FRFs.

        Parameters
        ----------
        frfs : FRF or list of FRF
            Responses on one input and one frequency grid.

        Returns
        -------
        self
        """
        if int(self.n_modes) != self.n_modes or self.n_modes < 1:
            raise InputError(f"n_modes must be a positive integer, got {self.n_modes}")
        frf = merge_frfs(frfs)
        n_poles = 2 * int(self.n_modes) + int(self.n_extra_poles)
        n_zeros = n_poles - 1 if self.n_zeros is None else int(self.n_zeros)
        self.fit_ = RationalFit(n_zeros=n_zeros, n_poles=n_poles, band=self.band, delay=self.delay,
                                weighting=self.weighting).fit(frf)
        poles = self.fit_.result_.poles
        lo, hi = self.fit_.result_.band
        osc = poles[poles.imag > 0]
        fn = np.abs(osc) / (2 * np.pi)
        inband = (fn >= lo) & (fn <= hi)
        cand = osc[inband] if inband.sum() >= self.n_modes else osc
        if cand.size < self.n_modes:
            raise InputError(f"the fit found {cand.size} oscillatory poles, fewer than the {self.n_modes} "
                             "modes asked for; raise n_extra_poles or check the band")
        # Lightest-damped candidates are the structural modes; extra poles model the rest.
        zeta = -cand.real / np.abs(cand)
        cand = cand[np.argsort(zeta)[: self.n_modes]]
        cand = cand[np.argsort(np.abs(cand))]
        try:
            peaks = peak_picking(frf, int(self.n_modes), band=(lo, hi))
        except InputError:
            peaks = [(None, None)] * int(self.n_modes)
        self.modes_ = []
        for j, p in enumerate(cand):
            res = np.array([_residue(r.tf, p, r.delay) for r in self.fit_.results_])
            ref = res[np.argmax(np.abs(res))]
            shape_c = res / ref
            self.modes_.append(Mode(float(abs(p) / (2 * np.pi)), float(-p.real / abs(p)), shape_c.real.copy(),
                                    shape_c, *peaks[j]))
        return self

    def report(self):
        """Table rows (dicts) comparing the pole estimates with peak picking."""
        rows = []
        for j, md in enumerate(self.modes_):
            row = md.to_dict()
            row["mode"] = j + 1
            if md.peak_freq_hz:
                row["freq_diff"] = (md.peak_freq_hz - md.freq_hz) / md.freq_hz
            if md.peak_damping:
                row["damping_diff"] = (md.peak_damping - md.damping) / md.damping
            rows.append(row)
        return rows


def _residue(tf, p, delay):
    """Residue of ``tf(s) exp(-s delay)`` at the simple pole ``p``."""
    num = np.asarray(tf.num[0][0], float)
    den = np.asarray(tf.den[0][0], float)
    return np.polyval(num, p) * np.exp(-p * delay) / np.polyval(np.polyder(den), p)


def identify_modes(frfs, n_modes, **kwargs):
    """Shortcut: ``ModalFit(n_modes=n_modes, **kwargs).fit(frfs).modes_``.

    Parameters
    ----------
    frfs : FRF or list of FRF
        Responses on one input and one frequency grid.
    n_modes : int
        Number of modes.
    **kwargs :
        Options of :class:`ModalFit`.

    Returns
    -------
    list of Mode
    """
    return ModalFit(n_modes=n_modes, **kwargs).fit(frfs).modes_
