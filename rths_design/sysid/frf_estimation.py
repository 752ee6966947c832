"""Frequency response function (FRF) estimation from records, with error bounds.

Three estimation methods share one result type, :class:`~rths_design.sysid.frf.FRF`:

* ``"welch"``: averaged auto- and cross-spectra over overlapping windowed
  segments (scipy.signal window, constant detrend per segment), giving the
  H1, H2 or Hv estimator together with the ordinary coherence.
* ``"periodic"``: for periodic excitations (multisines), per-period DFTs with a
  rectangular window (leakage-free once transients have decayed) averaged
  over periods; the spread between periods gives the noise estimate.
* ``"lpm"``: the local polynomial method (Pintelon & Schoukens) on the DFT of
  the whole record.  It keeps the full record resolution ``fs/N`` and removes
  the leakage (transient) term, so lightly damped modes are not broadened:
  the estimator to use for modal damping from random (BLWN) excitation.

Conventions (of the FRF itself: :mod:`rths_design.sysid.frf`)
-------------------------------------------------------------
* Spectra follow scipy.signal.csd: ``Gxy = E[conj(X) Y]``, so
  ``H1 = Gxy / Gxx``, ``H2 = Gyy / Gyx``, and Hv is the total-least-squares
  estimate (the eigenvector of the 2x2 spectral matrix).
* ``n_eff`` corrects the segment count for overlap with Welch's formula
  ``n_eff = K / (1 + 2 sum_j (1 - j/K) rho_j)``, ``rho_j`` the squared
  normalized overlap correlation of the window at lag ``j`` segment steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from rths_design.errors import InputError
from rths_design.sysid._checks import as_outputs, as_signal, check_band, check_fs
from rths_design.sysid.frf import FRF

__all__ = [
    "FRFEstimator",
    "estimate_frf",
    "frf_from_record",
    "effective_averages",
    "default_nperseg",
    "ESTIMATORS",
    "METHODS",
]

ESTIMATORS = ("H1", "H2", "Hv")
METHODS = ("welch", "periodic", "lpm")

# Input bins with less power than this fraction of the band's peak input
# power are treated as unexcited (their ratio would be noise / noise).
_NO_POWER_REL = 1e-12
# A band whose peak input power is this far (100 dB) below the peak of the
# whole spectrum has no power in it: what is there is leakage or rounding.
_NO_BAND_POWER_REL = 1e-10


def default_nperseg(n_samples, fs, *, min_averages=8, max_seconds=None):
    """Segment length for Welch averaging: a power of two.

    The longest power of two giving at least ``min_averages`` non-overlapping
    segments, capped at ``max_seconds`` (if given).  Longer segments mean finer
    resolution (less leakage bias on resonances) but fewer averages (more
    random error); the bounds in :class:`FRF` quantify the latter only.

    Parameters
    ----------
    n_samples : int
        Record length in samples.
    fs : float
        Sample rate, Hz.
    min_averages : int, optional
        Minimum number of non-overlapping segments.
    max_seconds : float, optional
        Upper limit on the segment duration, s.

    Returns
    -------
    int
        Segment length in samples (at least 16).
    """
    n = max(16, 2 ** int(np.floor(np.log2(max(n_samples // max(min_averages, 1), 16)))))
    if max_seconds is not None:
        n = min(n, max(16, 2 ** int(np.floor(np.log2(max_seconds * fs)))))
    return int(n)


def effective_averages(window, nperseg, step, n_segments):
    """Effective number of independent averages of overlapped Welch segments.

    Parameters
    ----------
    window : array_like
        Window samples (length ``nperseg``).
    nperseg : int
        Segment length, samples.
    step : int
        Hop between segment starts, samples (``nperseg - noverlap``).
    n_segments : int
        Number of segments averaged, ``K``.

    Returns
    -------
    float
        ``K / (1 + 2 sum_{j>=1} (1 - j/K) rho_j)`` with
        ``rho_j = (sum w[n] w[n + j step])^2 / (sum w^2)^2`` (Welch 1967);
        equals ``K`` without overlap.
    """
    w = np.asarray(window, dtype=float)
    k = int(n_segments)
    energy = float(np.sum(w * w))
    total = 0.0
    j = 1
    while j < k and j * step < nperseg:
        lag = j * step
        rho = (float(np.sum(w[:-lag] * w[lag:])) / energy) ** 2
        total += (1.0 - j / k) * rho
        j += 1
    return k / (1.0 + 2.0 * total)


# --------------------------------------------------------------------------
# estimators
# --------------------------------------------------------------------------
def _spectral_ratio(gxx, gyy, gxy, estimator):
    """H from averaged spectra (arrays broadcast over outputs)."""
    if estimator == "H1":
        return gxy / gxx
    if estimator == "H2":
        return gyy / np.conj(gxy)
    # Hv: the total-least-squares ratio, largest-eigenvector of [[Gxx, Gxy], [Gyx, Gyy]].
    root = np.sqrt((gxx - gyy) ** 2 + 4.0 * np.abs(gxy) ** 2)
    return (gyy - gxx + root) / (2.0 * np.conj(gxy))


def _finish(freq, h, coh, n_eff, keep, names, input_name, estimator, method, fs, delay, meta, variance=None):
    freq = freq[keep]
    h = h[:, keep]
    coh = None if coh is None else np.clip(coh[:, keep], 0.0, 1.0)
    if variance is None:
        c = np.clip(coh, 1e-300, 1.0)
        variance = np.abs(h) ** 2 * (1.0 - c) / (c * n_eff)
    else:
        variance = variance[:, keep]
    if delay:
        h = h * np.exp(2j * np.pi * freq * delay)
    return FRF(freq, h, coh, variance, input_name, names, estimator, method, float(n_eff), float(delay),
               fs, meta)


def _band_mask(freq, band, gxx, input_name):
    lo, hi = band
    keep = (freq >= lo) & (freq <= hi) & (freq > 0)
    if not keep.any():
        raise InputError(f"band ({lo}, {hi}) Hz contains no frequency line of this estimate")
    peak = float(np.max(gxx[keep]))
    if not peak > _NO_BAND_POWER_REL * float(np.max(gxx)):
        raise InputError(f"input '{input_name}' has no power in the band ({lo}, {hi}) Hz")
    keep &= gxx > _NO_POWER_REL * peak
    return keep


def _welch(x, ys, fs, estimator, nperseg, overlap, window, band, input_name, names, delay):
    n = x.size
    if nperseg is None:
        nperseg = default_nperseg(n, fs)
    nperseg = int(nperseg)
    if nperseg < 8:
        raise InputError(f"nperseg must be at least 8 samples, got {nperseg}")
    if n < nperseg:
        raise InputError(f"record of {n} samples is shorter than one segment ({nperseg} samples)")
    if not 0 <= overlap < 1:
        raise InputError(f"overlap must be a fraction in [0, 1), got {overlap}")
    step = max(1, int(round(nperseg * (1.0 - overlap))))
    win = signal.get_window(window, nperseg)
    segs = np.lib.stride_tricks.sliding_window_view(x, nperseg)[::step]
    k = segs.shape[0]

    def spectra(sig):
        s = np.lib.stride_tricks.sliding_window_view(sig, nperseg)[::step]
        return np.fft.rfft((s - s.mean(axis=1, keepdims=True)) * win, axis=1)

    xf = spectra(x)
    gxx = np.mean(np.abs(xf) ** 2, axis=0)
    gyy = np.empty((ys.shape[0], gxx.size))
    gxy = np.empty((ys.shape[0], gxx.size), complex)
    for i in range(ys.shape[0]):  # one output at a time keeps memory at one segment stack
        yf = spectra(ys[i])
        gyy[i] = np.mean(np.abs(yf) ** 2, axis=0)
        gxy[i] = np.mean(np.conj(xf) * yf, axis=0)
    freq = np.fft.rfftfreq(nperseg, 1.0 / fs)
    keep = _band_mask(freq, band, gxx, input_name)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = _spectral_ratio(gxx, gyy, gxy, estimator)
        coh = np.abs(gxy) ** 2 / (gxx * gyy)
    coh = np.where(np.isfinite(coh), coh, 0.0)
    n_eff = effective_averages(win, nperseg, step, k)
    meta = {"nperseg": nperseg, "overlap": overlap, "step": step, "window": str(window),
            "n_segments": int(k), "resolution_hz": fs / nperseg, "detrend": "constant"}
    return _finish(freq, h, coh, n_eff, keep, names, input_name, estimator, "welch", fs, delay, meta)


def _periodic(x, ys, fs, estimator, period, n_transient, band, input_name, names, delay):
    period = int(period)
    if period < 8:
        raise InputError(f"period must be at least 8 samples, got {period}")
    n_periods = x.size // period - int(n_transient)
    if n_periods < 2:
        raise InputError(f"record of {x.size} samples holds fewer than 2 periods of {period} samples "
                         f"after discarding {n_transient} transient period(s)")
    start = int(n_transient) * period
    seg = lambda s: np.fft.rfft(s[start:start + n_periods * period].reshape(n_periods, period), axis=1)  # noqa: E731
    xf = seg(x)
    gxx = np.mean(np.abs(xf) ** 2, axis=0)
    freq = np.fft.rfftfreq(period, 1.0 / fs)
    keep = _band_mask(freq, band, gxx, input_name)
    h = np.empty((ys.shape[0], freq.size), complex)
    coh = np.empty((ys.shape[0], freq.size))
    var = np.empty((ys.shape[0], freq.size))
    xm = xf.mean(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        for i in range(ys.shape[0]):
            yf = seg(ys[i])
            gyy = np.mean(np.abs(yf) ** 2, axis=0)
            gxy = np.mean(np.conj(xf) * yf, axis=0)
            coh[i] = np.abs(gxy) ** 2 / (gxx * gyy)
            h[i] = _spectral_ratio(gxx, gyy, gxy, estimator)
            # Noise from the spread between periods: residual of each period's
            # output against the averaged model, over the averaged input power.
            resid = yf - h[i] * xf
            s2 = np.sum(np.abs(resid) ** 2, axis=0) / (n_periods - 1)
            var[i] = s2 / (n_periods * np.abs(xm) ** 2)
    coh = np.where(np.isfinite(coh), coh, 0.0)
    meta = {"period": period, "n_periods": int(n_periods), "n_transient": int(n_transient),
            "window": "boxcar", "resolution_hz": fs / period}
    return _finish(freq, h, coh, float(n_periods), keep, names, input_name, estimator, "periodic", fs,
                   delay, meta, variance=np.where(np.isfinite(var), var, np.inf))


def _lpm(x, ys, fs, order, half_width, band, input_name, names, delay):
    """Local polynomial method on the full-record DFT.

    Around each line k, for r = -n..n:
    ``Y(k+r) = (H + sum_s h_s r^s) X(k+r) + T + sum_s t_s r^s + V(k+r)``;
    the least-squares residual gives the noise variance with
    ``q = 2n + 1 - 2(R + 1)`` degrees of freedom.
    """
    order, n_hw = int(order), int(half_width)
    n_par = 2 * (order + 1)
    q = 2 * n_hw + 1 - n_par
    if order < 0 or q < 1:
        raise InputError(f"lpm needs 2*half_width + 1 > 2*(order + 1) + 0; got order={order}, "
                         f"half_width={n_hw}")
    n = x.size
    if n < 4 * (2 * n_hw + 1):
        raise InputError(f"record of {n} samples is too short for the local polynomial method")
    xf = np.fft.rfft(x - x.mean()) / np.sqrt(n)
    freq = np.fft.rfftfreq(n, 1.0 / fs)
    gxx = np.abs(xf) ** 2
    idx = np.arange(n_hw + 1, freq.size - n_hw)
    lo, hi = band
    idx = idx[(freq[idx] >= lo) & (freq[idx] <= hi)]
    if idx.size == 0:
        raise InputError(f"band ({lo}, {hi}) Hz contains no frequency line of this estimate")
    if not float(np.max(gxx[idx])) > _NO_BAND_POWER_REL * float(np.max(gxx)):
        raise InputError(f"input '{input_name}' has no power in the band ({lo}, {hi}) Hz")
    r = np.arange(-n_hw, n_hw + 1)
    rs = (r / n_hw)[:, None] ** np.arange(order + 1)[None, :]  # (2n+1, R+1), scaled for conditioning
    win = idx[:, None] + r[None, :]  # (nk, 2n+1)
    xw = xf[win]
    design = np.concatenate([xw[:, :, None] * rs[None], np.broadcast_to(rs, xw.shape + (order + 1,))], axis=2)
    # Pseudo-inverse through the normal equations (small, well-scaled blocks:
    # columns are X r^s and r^s with |r/n| <= 1), several times cheaper than
    # a batched SVD.  The input is normalized so the two column groups match.
    xscale = np.sqrt(np.mean(np.abs(xw) ** 2, axis=1))[:, None, None]
    xscale = np.where(xscale > 0, xscale, 1.0)
    design[:, :, : order + 1] /= xscale
    dh = np.conj(np.swapaxes(design, 1, 2))
    pinv = np.linalg.solve(dh @ design, dh)  # (nk, n_par, 2n+1)
    pinv[:, : order + 1, :] /= xscale
    design[:, :, : order + 1] *= xscale
    # Var(H) = sigma^2 [(K^H K)^-1]_00 = sigma^2 * sum_r |pinv[0, r]|^2.
    gain00 = np.sum(np.abs(pinv[:, 0, :]) ** 2, axis=1)
    resid_op = np.eye(2 * n_hw + 1)[None] - design @ pinv
    h = np.empty((ys.shape[0], idx.size), complex)
    var = np.empty_like(h, dtype=float)
    coh = np.empty_like(var)
    for i in range(ys.shape[0]):
        yw = (np.fft.rfft(ys[i] - ys[i].mean()) / np.sqrt(n))[win]
        theta = np.einsum("kpr,kr->kp", pinv, yw)
        h[i] = theta[:, 0]
        resid = np.einsum("krs,ks->kr", resid_op, yw)
        s2 = np.sum(np.abs(resid) ** 2, axis=1) / q
        var[i] = s2 * gain00
        power = np.mean(np.abs(yw) ** 2, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            coh[i] = np.where(power > 0, 1.0 - s2 / power, 0.0)
    keep = np.ones(idx.size, bool)
    meta = {"order": order, "half_width": n_hw, "dof": q, "resolution_hz": fs / n}
    return _finish(freq[idx], h, coh, float(q), keep, names, input_name, "LPM", "lpm", fs, delay, meta,
                   variance=var)


@dataclass(kw_only=True, eq=False)
class FRFEstimator:
    """Configure an FRF estimate once, apply it to records (scikit-learn style).

    Parameters
    ----------
    method : {"welch", "periodic", "lpm"}
        Averaging scheme (see module docstring).
    estimator : {"H1", "H2", "Hv"}
        Spectral ratio for ``welch`` and ``periodic``: H1 is unbiased by output
        noise, H2 by input noise, Hv (total least squares) balances both.
        Ignored by ``lpm`` (which is an H1-type least-squares estimate).
    nperseg : int, optional
        Welch segment length in samples; default :func:`default_nperseg`.
        Resolution is ``fs / nperseg``.
    overlap : float
        Welch segment overlap fraction, default 0.5 (hann: ``n_eff = 0.95 K``
        relative to ``K`` overlapped segments).
    window : str or tuple
        Any scipy.signal.get_window spec, default ``"hann"``.
    period : int, optional
        Period in samples, required for ``periodic``.
    n_transient : int
        Periods discarded at the start for ``periodic`` (default 1).
    lpm_order, lpm_half_width : int
        Polynomial order R and half window n (lines) of the local polynomial
        method; defaults 2 and 6 (13 lines, 7 noise degrees of freedom).
    band : (float, float), optional
        Frequency band kept, Hz; default (0, Nyquist].
    delay : float
        Known bulk delay to remove, s (``H * exp(+j 2 pi f delay)``).

    Attributes
    ----------
    frf_ : FRF
        The estimate, after :meth:`fit`.
    """

    method: str = "welch"
    estimator: str = "H1"
    nperseg: int | None = None
    overlap: float = 0.5
    window: str | tuple = "hann"
    period: int | None = None
    n_transient: int = 1
    lpm_order: int = 2
    lpm_half_width: int = 6
    band: tuple | None = None
    delay: float = 0.0

    def fit(self, x, y, fs, *, input_name="u", output_names=None):
        """Estimate the FRF from input ``x`` to outputs ``y``.

        Parameters
        ----------
        x : array_like, shape (n,)
            Input samples.
        y : array_like (n,) or (n_out, n), or dict name -> (n,)
            Output samples (one pass over the input serves all outputs).
        fs : float
            Sample rate, Hz.
        input_name : str
            Name of the input channel.
        output_names : list of str, optional
            Names of the outputs when ``y`` is an array.

        Returns
        -------
        self
        """
        if self.method not in METHODS:
            raise InputError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.estimator not in ESTIMATORS:
            raise InputError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        fs = check_fs(fs)
        x = as_signal(x, f"input '{input_name}'")
        names, ys = as_outputs(y, output_names)
        if ys.shape[1] != x.size:
            raise InputError(f"input '{input_name}' has {x.size} samples but outputs have {ys.shape[1]}")
        band = check_band(self.band, fs)
        delay = float(self.delay or 0.0)
        if self.method == "welch":
            self.frf_ = _welch(x, ys, fs, self.estimator, self.nperseg, float(self.overlap), self.window,
                               band, input_name, names, delay)
        elif self.method == "periodic":
            if self.period is None:
                raise InputError("method 'periodic' needs period (samples per period)")
            self.frf_ = _periodic(x, ys, fs, self.estimator, self.period, self.n_transient, band,
                                  input_name, names, delay)
        else:
            self.frf_ = _lpm(x, ys, fs, self.lpm_order, self.lpm_half_width, band, input_name, names, delay)
        return self


def estimate_frf(x, y, fs, **kwargs):
    """Functional shortcut: ``FRFEstimator(**options).fit(x, y, fs, names).frf_``.

    Parameters
    ----------
    x, y, fs :
        As in :meth:`FRFEstimator.fit`.
    **kwargs :
        ``input_name`` and ``output_names`` go to ``fit``; the rest configure
        :class:`FRFEstimator`.

    Returns
    -------
    FRF
    """
    fit_kw = {k: kwargs.pop(k) for k in ("input_name", "output_names") if k in kwargs}
    return FRFEstimator(**kwargs).fit(x, y, fs, **fit_kw).frf_


def frf_from_record(record, input, outputs, **kwargs):
    """FRF between channels of a record from :func:`rths_design.io.load_record`.

    Parameters
    ----------
    record : object with ``fs`` and ``channels``
        The record.
    input : str
        Input channel name.
    outputs : list of str
        Output channel names.
    **kwargs :
        Options of :class:`FRFEstimator`.

    Returns
    -------
    FRF
    """
    channels = record.channels
    for name in [input, *outputs]:
        if name not in channels:
            raise InputError(f"record has no channel '{name}'; it has {sorted(channels)}")
    return estimate_frf(channels[input], {o: channels[o] for o in outputs}, record.fs,
                        input_name=input, **kwargs)
