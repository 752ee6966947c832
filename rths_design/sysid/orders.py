"""Order selection of rational fits: error against complexity, AIC and BIC.

:func:`scan_orders` fits several ``(n_zeros, n_poles)`` orders with
:class:`rths_design.sysid.fit.RationalFit` and marks the best by an
information criterion.
"""

from __future__ import annotations

import numpy as np

from rths_design.errors import InputError
from rths_design.sysid.fit import RationalFit

__all__ = ["scan_orders"]


def scan_orders(frf, orders, criterion="aic", **kwargs):
    """Fit several (n_zeros, n_poles) orders and tabulate error against complexity.

    Parameters
    ----------
    frf : FRF
        Measured response (one output, or common poles over all).
    orders : iterable of (int, int)
        ``(n_zeros, n_poles)`` pairs.
    criterion : {"aic", "bic"}
        Which information criterion marks ``best``.  With ``N`` real
        residuals (twice the complex points times the outputs), ``k``
        parameters and the weighted cost ``C``: AIC ``= 2 k + N ln(C / N)``,
        BIC (Schwarz) ``= k ln N + N ln(C / N)``.  AIC minimizes expected
        prediction error and tends to add orders that fit noise features of
        long, high-coherence FRFs (lightly damped pole-zero pairs); BIC is
        consistent (it finds the true order as ``N`` grows when that order
        is among the candidates) and is the one to use when the order is to
        be *identified*, e.g. to read a delay off the fit.
    **kwargs :
        Options of :class:`RationalFit` (``n_starts > 1`` is advisable: the
        criteria compare costs and need each order's best fit).

    Returns
    -------
    list of dict
        Sorted by parameter count: ``n_zeros``, ``n_poles``, ``n_params``,
        ``rms_db``, ``rms_deg``, ``max_db``, ``max_deg`` (worst output),
        ``cost`` (weighted squared error), ``aic``, ``bic`` (smaller is
        better), ``delay`` (s), ``minimum_phase``, ``fit`` (the
        :class:`~rths_design.sysid.plant.DelayedPlant` of the first output), and ``best`` marking the
        smallest value of ``criterion``.
    """
    if criterion not in ("aic", "bic"):
        raise InputError(f"criterion must be 'aic' or 'bic', got {criterion!r}")
    rows = []
    for m, n in orders:
        fitter = RationalFit(n_zeros=m, n_poles=n, **kwargs).fit(frf)
        reps = [r.report for r in fitter.results_]
        k = (m + 1) * len(reps) + n + (1 if kwargs.get("delay") == "auto" else 0)
        n_obs = 2 * reps[0]["n_points"] * len(reps)
        cost = reps[0]["cost"]
        rows.append({"n_zeros": m, "n_poles": n, "n_params": k,
                     "rms_db": max(r["rms_db"] for r in reps), "rms_deg": max(r["rms_deg"] for r in reps),
                     "max_db": max(r["max_db"] for r in reps), "max_deg": max(r["max_deg"] for r in reps),
                     "cost": cost, "aic": 2 * k + n_obs * np.log(max(cost, 1e-300) / n_obs),
                     "bic": k * np.log(n_obs) + n_obs * np.log(max(cost, 1e-300) / n_obs),
                     "delay": fitter.result_.delay, "fit": fitter.result_,
                     "minimum_phase": all(r["minimum_phase"] for r in reps)})
    rows.sort(key=lambda r: (r["n_params"], r["n_poles"]))
    best = min(range(len(rows)), key=lambda i: rows[i][criterion]) if rows else None
    for i, r in enumerate(rows):
        r["best"] = i == best
    return rows
