"""The frequency response function (FRF) container, with error bounds.

:class:`FRF` is the one result type of the estimators in
:mod:`rths_design.sysid.frf_estimation` (Welch, periodic, local polynomial);
it selects outputs and bands, gives confidence bounds, converts to
python-control, reads and writes JSON (schema ``rths.frf/1``) and plots.

Conventions
-----------
* ``freq`` in Hz, excluding DC.  ``response[i]`` is the complex ratio
  output_i / input at ``freq`` (engineering convention ``e^{+j 2 pi f t}``, so a
  pure delay ``tau`` has phase ``-2 pi f tau``).
* ``variance[i]`` is the variance ``E|H_est - H|^2`` of the complex estimate.
  For Welch estimates it is ``|H|^2 (1 - g^2) / (g^2 n_eff)`` with ``g^2`` the
  coherence and ``n_eff`` the effective number of averages; then the
  normalized random errors of Bendat & Piersol follow:
  ``eps[|H|] = std[phase] (rad) = sqrt(variance / 2) / |H|
  = sqrt(1 - g^2) / (|g| sqrt(2 n_eff))``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from rths_design.errors import InputError
from rths_design.sysid._checks import check_band
from rths_design.sysid._document import JsonDocument

__all__ = ["FRF"]


@dataclass
class FRF(JsonDocument):
    """Frequency response from one input to one or more outputs.

    Attributes
    ----------
    freq : ndarray, shape (n_f,)
        Frequencies, Hz (no DC).
    response : ndarray of complex, shape (n_out, n_f)
        Output / input ratio per output (units of output per unit of input).
    coherence : ndarray, shape (n_out, n_f) or None
        Ordinary coherence in [0, 1] (for ``"lpm"``: fraction of the local
        output power explained by the input).
    variance : ndarray, shape (n_out, n_f) or None
        Variance of the complex estimate ``E|H_est - H|^2``; drives the error
        bounds and the inverse-variance weights of the fitter.
    input : str
        Input channel name.
    outputs : list of str
        Output channel names.
    estimator : str
        ``"H1"``, ``"H2"``, ``"Hv"`` (Welch, periodic) or ``"LPM"``.
    method : str
        ``"welch"``, ``"periodic"`` or ``"lpm"``.
    n_averages : float
        Effective number of independent averages behind each point.
    delay_removed : float
        Known bulk delay already compensated, s: ``response`` is the measured
        ratio times ``exp(+j 2 pi f delay_removed)``.
    fs : float
        Sample rate of the record, Hz.
    meta : dict
        Estimation settings (segment length, window, overlap, ...).
    """

    freq: np.ndarray
    response: np.ndarray
    coherence: np.ndarray | None = None
    variance: np.ndarray | None = None
    input: str = "u"
    outputs: list = field(default_factory=lambda: ["y0"])
    estimator: str = "H1"
    method: str = "welch"
    n_averages: float = 1.0
    delay_removed: float = 0.0
    fs: float = 0.0
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.freq = np.asarray(self.freq, dtype=float)
        self.response = np.atleast_2d(np.asarray(self.response, dtype=complex))
        if self.coherence is not None:
            self.coherence = np.atleast_2d(np.asarray(self.coherence, dtype=float))
        if self.variance is not None:
            self.variance = np.atleast_2d(np.asarray(self.variance, dtype=float))
        self.outputs = list(self.outputs)
        n_out, n_f = self.response.shape
        if self.freq.shape != (n_f,):
            raise InputError(f"FRF freq has shape {self.freq.shape}, response has {n_f} points")
        if len(self.outputs) != n_out:
            raise InputError(f"FRF has {n_out} responses but {len(self.outputs)} output names")
        for name in ("coherence", "variance"):
            arr = getattr(self, name)
            if arr is not None and arr.shape != self.response.shape:
                raise InputError(f"FRF {name} has shape {arr.shape}, expected {self.response.shape}")
        self._check_values()

    def _check_values(self):
        """Refuse grids and values no estimator produces: what a file or a caller must not slip in."""
        f = self.freq
        if f.size == 0:
            raise InputError("FRF freq: expected at least one frequency, found none")
        if not np.all(np.isfinite(f)) or f[0] <= 0 or np.any(np.diff(f) <= 0):
            bad = f[~np.isfinite(f)][:1] if not np.all(np.isfinite(f)) else (f[:1] if f[0] <= 0 else
                                                                               f[1:][np.diff(f) <= 0][:1])
            raise InputError(f"FRF freq: expected finite frequencies > 0 Hz, strictly increasing, "
                             f"found {bad[0]:g}")
        if not np.all(np.isfinite(self.response)):
            raise InputError(f"FRF response: expected finite values, found "
                             f"{int(np.sum(~np.isfinite(self.response)))} non-finite point(s)")
        if self.coherence is not None:
            c = self.coherence
            ok = np.isfinite(c) & (c >= -1e-9) & (c <= 1 + 1e-9)
            if not ok.all():
                raise InputError(f"FRF coherence: expected values in [0, 1], found {c[~ok][0]:g}")
        if self.variance is not None and np.any(np.isnan(self.variance) | (self.variance < 0)):
            bad = self.variance[np.isnan(self.variance) | (self.variance < 0)][0]
            raise InputError(f"FRF variance: expected values >= 0, found {bad:g}")
        for name, value in (("fs", self.fs), ("delay_removed", self.delay_removed)):
            if not np.isfinite(value) or (name == "fs" and value < 0):
                raise InputError(f"FRF {name}: expected a finite number{' >= 0' if name == 'fs' else ''}, "
                                 f"found {value:g}")
        if not (np.isfinite(self.n_averages) and self.n_averages > 0):
            raise InputError(f"FRF n_averages: expected a finite number > 0, found {self.n_averages:g}")
        if self.fs > 0 and f[-1] > self.fs / 2 * (1 + 1e-9):
            raise InputError(f"FRF freq: expected frequencies up to the Nyquist frequency {self.fs / 2:g} Hz, "
                             f"found {f[-1]:g}")

    # -- views ---------------------------------------------------------------
    @property
    def n_outputs(self):
        """Number of outputs."""
        return self.response.shape[0]

    @property
    def omega(self):
        """Angular frequencies, rad/s."""
        return 2.0 * np.pi * self.freq

    def output_index(self, output):
        """Index of an output; InputError if unknown.

        Parameters
        ----------
        output : str or int
            Output name or index.
        """
        if isinstance(output, (int, np.integer)):
            if not 0 <= output < self.n_outputs:
                raise InputError(f"output index {output} out of range 0..{self.n_outputs - 1}")
            return int(output)
        if output not in self.outputs:
            raise InputError(f"unknown output '{output}'; this FRF has {self.outputs}")
        return self.outputs.index(output)

    def select(self, outputs=None, band=None):
        """A new FRF restricted to some outputs and/or a band.

        Parameters
        ----------
        outputs : str, int or list, optional
            Outputs to keep (names or indices); default all.
        band : (float, float), optional
            Band to keep, Hz, inclusive.
        """
        idx = list(range(self.n_outputs)) if outputs is None else [
            self.output_index(o) for o in ([outputs] if isinstance(outputs, (str, int)) else outputs)]
        keep = np.ones(self.freq.size, bool)
        if band is not None:
            lo, hi = check_band(band, self.fs if self.fs > 0 else 2 * self.freq[-1])
            keep = (self.freq >= lo) & (self.freq <= hi)
            if not keep.any():
                raise InputError(f"band ({lo}, {hi}) Hz contains no FRF points")
        pick = lambda a: None if a is None else a[idx][:, keep]  # noqa: E731
        return FRF(self.freq[keep], self.response[idx][:, keep], pick(self.coherence), pick(self.variance),
                   self.input, [self.outputs[i] for i in idx], self.estimator, self.method,
                   self.n_averages, self.delay_removed, self.fs, dict(self.meta))

    def relative_error(self):
        """Normalized random error ``sqrt(variance / 2) / |H|`` (the std of the
        relative magnitude and of the phase in rad), or None without variance."""
        if self.variance is None:
            return None
        mag = np.abs(self.response)
        return np.sqrt(self.variance / 2.0) / np.where(mag > 0, mag, np.inf)

    def magnitude_bounds(self, level=0.95):
        """Two-sided confidence bounds on ``|H|`` at ``level``.

        Parameters
        ----------
        level : float
            Confidence level in (0, 1).

        Returns
        -------
        (lo, hi) : ndarrays, shape (n_out, n_f)
            ``|H| (1 -/+ z eps)`` with ``z`` the normal quantile and ``eps``
            from :meth:`relative_error`; ``lo`` is floored at 0.
        """
        eps = self._eps_or_raise()
        z = _z(level)
        mag = np.abs(self.response)
        return np.maximum(mag * (1 - z * eps), 0.0), mag * (1 + z * eps)

    def phase_bounds(self, level=0.95):
        """Two-sided confidence bounds on the phase (rad, not unwrapped).

        Parameters
        ----------
        level : float
            Confidence level in (0, 1).

        Returns
        -------
        (lo, hi) : ndarrays, shape (n_out, n_f)
            ``angle(H) -/+ z eps`` (eps capped at pi / z so the band never
            exceeds a full turn).
        """
        eps = np.minimum(self._eps_or_raise(), np.pi / _z(level))
        z = _z(level)
        ph = np.angle(self.response)
        return ph - z * eps, ph + z * eps

    def _eps_or_raise(self):
        eps = self.relative_error()
        if eps is None:
            raise InputError("this FRF carries no variance, so it has no error bounds")
        return eps

    # -- conversions ---------------------------------------------------------
    def to_frd(self, output=None):
        """As ``control.FrequencyResponseData`` (omega in rad/s).

        Parameters
        ----------
        output : str or int, optional
            One output (SISO FRD); default all outputs as an (n_out x 1) FRD.
        """
        import control

        if output is not None:
            resp = self.response[self.output_index(output)]
            return control.frd(resp, self.omega)
        return control.frd(self.response[:, None, :], self.omega)

    # -- JSON (schema rths.frf/1; to_dict, to_json, from_dict, from_json from JsonDocument) --
    SCHEMA = "rths.frf/1"
    KIND = "FRF"
    JSON_INDENT = None

    def _to_fields(self):
        # Complex arrays as separate real and imaginary parts.
        return {"input": self.input, "outputs": self.outputs, "estimator": self.estimator, "method": self.method,
                "fs": self.fs, "n_averages": self.n_averages, "delay_removed": self.delay_removed,
                "freq": self.freq, "response_real": self.response.real, "response_imag": self.response.imag,
                "coherence": self.coherence, "variance": self.variance, "meta": self.meta}

    @classmethod
    def _from_fields(cls, d):
        resp = np.asarray(d["response_real"], float) + 1j * np.asarray(d["response_imag"], float)
        opt = lambda k: None if d.get(k) is None else np.asarray(d[k], float)  # noqa: E731
        variance = opt("variance")
        if variance is not None:  # JSON has no inf: an unbounded error is written as null
            variance = np.where(np.isnan(variance), np.inf, variance)
        return cls(np.asarray(d["freq"], float), resp, opt("coherence"), variance,
                   d["input"], d["outputs"], d["estimator"], d.get("method", "welch"),
                   float(d["n_averages"]), float(d.get("delay_removed", 0.0)), float(d.get("fs", 0.0)),
                   dict(d.get("meta", {})))

    # -- plotting ------------------------------------------------------------
    def plot(self, path=None, *, level=0.95, fits=None, fig=None):
        """Bode figure: magnitude (dB) with error band, phase (deg), coherence.

        Parameters
        ----------
        path : str or Path, optional
            Save the figure there (format from the suffix).
        level : float, optional
            Confidence level of the shaded error band.
        fits : list of (label, complex ndarray (n_out, n_f)), optional
            Model responses to overlay at ``freq``.
        fig : matplotlib Figure, optional
            Figure to draw into (three axes are created).

        Returns
        -------
        matplotlib.figure.Figure
        """
        # A bare Figure (no pyplot) works headless and leaves the caller's
        # backend alone; notebooks display it with display(fig).
        from matplotlib.figure import Figure

        if fig is None:
            fig = Figure(figsize=(8, 8), layout="constrained")
        ax_m, ax_p, ax_c = fig.subplots(3, 1, sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]})
        for i, name in enumerate(self.outputs):
            h = self.response[i]
            line, = ax_m.semilogx(self.freq, 20 * np.log10(np.abs(h)), lw=0.8, label=f"{name}/{self.input}")
            color = line.get_color()
            ax_p.semilogx(self.freq, np.degrees(np.unwrap(np.angle(h))), lw=0.8, color=color)
            if self.variance is not None:
                lo, hi = self.magnitude_bounds(level)
                # A lower bound at or below 0 would be -inf dB: show it 40 dB down.
                ax_m.fill_between(self.freq, 20 * np.log10(np.maximum(lo[i], 1e-2 * np.abs(h))),
                                  20 * np.log10(hi[i]), color=color, alpha=0.25, lw=0)
                eps = np.degrees(_z(level) * np.minimum(self.relative_error()[i], np.pi / _z(level)))
                ph = np.degrees(np.unwrap(np.angle(h)))
                ax_p.fill_between(self.freq, ph - eps, ph + eps, color=color, alpha=0.25, lw=0)
            if self.coherence is not None:
                ax_c.semilogx(self.freq, self.coherence[i], lw=0.8, color=color)
        for label, resp in (fits or []):
            resp = np.atleast_2d(resp)
            for i in range(resp.shape[0]):
                ax_m.semilogx(self.freq, 20 * np.log10(np.abs(resp[i])), "k--", lw=1,
                              label=label if i == 0 else None)
                ax_p.semilogx(self.freq, np.degrees(np.unwrap(np.angle(resp[i]))), "k--", lw=1)
        ax_m.set_ylabel("magnitude (dB)")
        ax_p.set_ylabel("phase (deg)")
        ax_c.set_ylabel("coherence")
        ax_c.set_ylim(0, 1.05)
        ax_c.set_xlabel("frequency (Hz)")
        ax_m.set_title(f"{self.estimator} / {self.method}; shaded: {level * 100:g} % bounds")
        ax_m.legend(fontsize=8)
        from matplotlib.ticker import FormatStrFormatter

        for ax in (ax_m, ax_p, ax_c):
            ax.grid(True, which="both", alpha=0.3)
        ax_c.xaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax_c.xaxis.set_minor_formatter(FormatStrFormatter(""))
        if path is not None:
            fig.savefig(path, dpi=120)
        return fig



def _z(level):
    level = float(level)
    if not 0 < level < 1:
        raise InputError(f"level must be a probability in (0, 1), got {level}")
    return float(stats.norm.ppf(0.5 + level / 2.0))
