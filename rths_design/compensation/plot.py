"""Figures of compensated FRFs: gain (dB) and phase (degrees) against frequency (Hz)."""

from __future__ import annotations

import numpy as np

__all__ = ["plot_compensated", "plot_front"]


def plot_compensated(f_hz, curves, band, *, title=None, target_delay=0.0, fig=None, tolerance=(0.5, 3.0)):
    """Gain and phase of several compensated responses in one figure.

    Parameters
    ----------
    f_hz : array_like
        Frequencies, Hz.
    curves : dict of str to array_like
        Label -> complex response at ``f_hz`` (e.g. "uncompensated",
        "inverse", "convex", "measured").
    band : (float, float)
        Band, Hz (shaded), with the tolerance lines.
    title : str, optional
        Figure title.
    target_delay : float
        Target delay, s; phases are shown relative to it.
    fig : matplotlib.figure.Figure, optional
        Figure to draw into (a new one by default).
    tolerance : (float, float)
        Gain (dB) and phase (deg) tolerance, drawn as +/- lines.

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    f = np.asarray(f_hz, float)
    if fig is None:
        fig = plt.figure(figsize=(7.5, 5.5))
    ax_g, ax_p = fig.subplots(2, 1, sharex=True)
    for label, H in curves.items():
        r = np.asarray(H, complex) * np.exp(2j * np.pi * f * target_delay)
        ax_g.plot(f, 20 * np.log10(np.abs(r)), label=label)
        ax_p.plot(f, np.degrees(np.angle(r)), label=label)
    for ax, tol in ((ax_g, tolerance[0]), (ax_p, tolerance[1])):
        ax.axvspan(band[0], band[1], color="0.92", zorder=0)
        ax.axhline(tol, color="0.5", lw=0.8, ls="--")
        ax.axhline(-tol, color="0.5", lw=0.8, ls="--")
        ax.grid(True, alpha=0.3)
    ax_g.set_ylabel("gain (dB)")
    ax_p.set_ylabel("phase (deg)")
    ax_p.set_xlabel("frequency (Hz)")
    ax_g.legend(loc="best", fontsize=8)
    if title:
        ax_g.set_title(title)
    if hasattr(fig, "tight_layout"):
        fig.tight_layout()
    return fig


def plot_front(design, *, fig=None):
    """The trade-off front of a :class:`~rths_design.compensation.gate.CompensatorDesign` and its choice.

    Predicted band gain error (dB) and phase error (deg) against the bound on the gain above
    ``hf_start`` (dB), the tolerance as dashed lines, the written design marked.

    Parameters
    ----------
    design : CompensatorDesign
        The report of :func:`~rths_design.compensation.gate.design_compensator`.
    fig : matplotlib.figure.Figure or SubFigure, optional
        Where to draw (a new figure by default).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    if fig is None:
        fig = plt.figure(figsize=(5.5, 5.5))
    ax_g, ax_p = fig.subplots(2, 1, sharex=True)
    pts = [q for q in design.front if np.isfinite(q.gain_db)]
    b = np.array([q.bound_db for q in pts])
    for ax, values, tol, unit in ((ax_g, [q.gain_db for q in pts], design.tolerance[0], "dB"),
                                  (ax_p, [q.phase_deg for q in pts], design.tolerance[1], "deg")):
        ax.semilogy(b, values, "o-", ms=3, label="front")
        ax.axhline(tol, color="0.5", lw=0.8, ls="--", label=f"tolerance {tol:g} {unit}")
        limit = design.bound_db if design.bound_source == "user" else None
        if design.bound_source == "automatic" and design.D is not None:
            limit = design.D.info.get("tradeoff", {}).get("ceiling_db")
        if limit is not None:
            ax.axvline(limit, color="0.7", lw=0.8, ls=":",
                       label="your bound" if design.bound_source == "user" else "automatic ceiling")
        if design.predicted is not None:
            chosen = design.predicted.gain_db if ax is ax_g else design.predicted.phase_deg
            ax.plot([design.bound_db], [chosen], "r*", ms=12,
                    label=f"written ({design.used}, {'met' if design.met else 'not met'})")
        ax.grid(True, alpha=0.3, which="both")
    ax_g.set_ylabel("band gain error (dB)")
    ax_p.set_ylabel("band phase error (deg)")
    ax_p.set_xlabel(f"bound on the gain above {design.hf_start:g} Hz (dB)")
    ax_g.set_title(f"trade-off, {design.method} ({design.bound_source} bound)")
    ax_g.legend(loc="best", fontsize=8)
    return fig
