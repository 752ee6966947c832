"""Input checks shared by the sysid modules: signals, sample rate, band.

Each raises :class:`rths_design.errors.InputError` with a one-line message
naming the argument.
"""

from __future__ import annotations

import numpy as np

from rths_design.errors import InputError

__all__ = ["as_signal", "as_outputs", "check_fs", "check_band"]


def as_signal(x, name):
    """``x`` as a finite 1-D float array.

    Parameters
    ----------
    x : array_like
        Samples.
    name : str
        What ``x`` is, for the error message.

    Returns
    -------
    ndarray
    """
    a = np.asarray(x, dtype=float)
    if a.ndim != 1:
        raise InputError(f"{name} must be a 1-D array of samples, got shape {a.shape}")
    if a.size == 0:
        raise InputError(f"{name} is empty")
    if not np.all(np.isfinite(a)):
        bad = int(np.flatnonzero(~np.isfinite(a))[0])
        raise InputError(f"{name} contains NaN or inf (first at sample {bad})")
    return a


def as_outputs(y, output_names):
    """Outputs normalized to names and one 2-D array.

    Parameters
    ----------
    y : array_like (n,) or (n_out, n), or dict name -> (n,)
        Output samples.
    output_names : list of str or None
        Names of the rows of an array ``y`` (default ``y0``, ``y1``, ...).

    Returns
    -------
    names : list of str
    ys : ndarray, shape (n_out, n)
    """
    if isinstance(y, dict):
        names = list(y)
        arrays = [as_signal(y[n], f"output '{n}'") for n in names]
    else:
        a = np.asarray(y, dtype=float)
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2:
            raise InputError(f"outputs must be 1-D or 2-D (n_outputs, n_samples), got shape {a.shape}")
        names = list(output_names) if output_names is not None else [f"y{i}" for i in range(a.shape[0])]
        if len(names) != a.shape[0]:
            raise InputError(f"output_names has {len(names)} names for {a.shape[0]} outputs")
        arrays = [as_signal(a[i], f"output '{names[i]}'") for i in range(a.shape[0])]
    if not arrays:
        raise InputError("no outputs given")
    lengths = {a.size for a in arrays}
    if len(lengths) != 1:
        raise InputError(f"outputs have unequal lengths {sorted(lengths)}")
    return names, np.vstack(arrays)


def check_fs(fs):
    """``fs`` as a positive finite float.

    Parameters
    ----------
    fs : float
        Sample rate, Hz.

    Returns
    -------
    float
    """
    fs = float(fs)
    if not np.isfinite(fs) or fs <= 0:
        raise InputError(f"fs must be a positive sample rate in Hz, got {fs}")
    return fs


def check_band(band, fs=None, name="band", *, below_nyquist=False):
    """A frequency band ``(lo, hi)`` in Hz: finite, ``0 <= lo < hi``, within the Nyquist frequency of ``fs``.

    The one band check of the design side: an FRF's band (sysid) may reach
    the Nyquist frequency, a compensation band
    (:func:`rths_design.compensation.plant.check_band`) stays below it.

    Parameters
    ----------
    band : (float, float) or None
        Hz; None means the whole band ``(0, fs / 2)`` (with ``fs``, and not
        ``below_nyquist``).
    fs : float, optional
        Sample rate, Hz (> 0); without it the band is not checked against
        the Nyquist frequency ``fs / 2``.
    name : str
        What the band is, for the error message.
    below_nyquist : bool
        True: ``hi`` must be below ``fs / 2``; False: ``hi`` may equal it.

    Returns
    -------
    (float, float)
        ``(lo, hi)`` in Hz.

    Raises
    ------
    InputError
        When the band or ``fs`` breaks one of the conditions above.
    """
    if band is None and fs is not None and not below_nyquist:
        return 0.0, 0.5 * _rate(fs)
    try:
        lo, hi = (float(v) for v in band)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be two frequencies (lo, hi) in Hz, got {band!r}") from exc
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo < 0.0 or hi <= lo:
        raise InputError(f"{name} must satisfy 0 <= lo < hi (Hz), got {lo:g}-{hi:g} Hz")
    if fs is not None:
        fs = _rate(fs)
        nyq = 0.5 * fs
        if (hi >= nyq) if below_nyquist else (hi > nyq * (1 + 1e-12)):
            raise InputError(f"{name} {lo:g}-{hi:g} Hz reaches past the Nyquist frequency {nyq:g} Hz "
                             f"(fs = {fs:g} Hz)")
    return lo, hi


def _rate(fs):
    fs = float(fs)
    if not np.isfinite(fs) or fs <= 0.0:
        raise InputError(f"fs must be a sample rate > 0 Hz, got {fs!r}")
    return fs
