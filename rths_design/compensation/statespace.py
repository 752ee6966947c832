"""Continuous state-space models sampled with the input held: exact discretization and prediction rows.

``x' = A x + B u`` with ``u`` held over each sample (zero-order hold) is
exactly ``x[k+1] = expm(A T) x[k] + int_0^T expm(A s) ds B u[k]``; both
matrices come from one ``expm`` of the augmented matrix ``[[A, B], [0, 0]]``.
The same integral over a horizon ``h`` (of either sign) gives the row that
predicts an output ``h`` seconds after the state's time with the last input
held.  The runtime's numerical substructures and the cart's drift filter are
built with these (:mod:`rths_design.bundles`,
:func:`rths_design.compensation.mass_path.drift_filter`).
"""

from __future__ import annotations

import numpy as np
from scipy import linalg, signal

from rths_design.errors import InputError

__all__ = ["discretize_model", "prediction_row"]


def discretize_model(A, B, fs, method="zoh"):
    """Discretize ``x' = A x + B u`` at ``fs``.

    Parameters
    ----------
    A, B : array_like
        Continuous matrices (n x n, n x m).
    fs : float
        Sample rate, Hz.
    method : {"zoh", "tustin"}
        ``"zoh"``: exact for inputs held over each sample (the default);
        ``"tustin"``: bilinear (trapezoidal) rule.

    Returns
    -------
    Ad, Bd : ndarray
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    if method == "zoh":
        Ad, Bd = _transition(A, B, 1.0 / fs)
        return Ad, Bd
    if method == "tustin":
        Ad, Bd, _, _, _ = signal.cont2discrete((A, B, np.eye(A.shape[0]), np.zeros_like(B)), 1.0 / fs,
                                               method="bilinear")
        return Ad, Bd
    raise InputError(f"discretization method must be 'zoh' or 'tustin', got {method!r}")


def _transition(A, B, h):
    """``expm(A h)`` and ``int_0^h expm(A s) ds B`` (any sign of ``h``) from one augmented ``expm``."""
    n, m = A.shape[0], B.shape[1]
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A
    aug[:n, n:] = B
    e = linalg.expm(aug * h)
    return e[:n, :n], e[:n, n:]


def prediction_row(A, B, C, D, horizon):
    """Row ``(C', D')`` that predicts ``C x + D u`` ``horizon`` s ahead with ``u`` held.

    Parameters
    ----------
    A, B : array_like
        Continuous model.
    C, D : array_like
        Output row (n,) and feed-through (m,).
    horizon : float
        s; may be negative (a look back).

    Returns
    -------
    C_pred, D_pred : ndarray
        ``C expm(A h)`` and ``C int_0^h expm(A s) ds B + D``.
    """
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    phi, gam = _transition(A, B, float(horizon))
    C = np.asarray(C, float).ravel()
    return C @ phi, C @ gam + np.asarray(D, float).ravel()
