"""Hand placement of poles and zeros with a live compensated FRF, and automatic placement.

A root (pole or zero) is described by a *placement* in Hz, the way one thinks
about it on a Bode plot:

* real: ``{"f": f}`` is the root ``s = -2 pi f`` (``f > 0`` for a stable
  pole; a zero may have ``f < 0``, a right-half-plane zero);
* pair: ``{"f": f, "zeta": zeta}`` is ``s = 2 pi f (-zeta +/- j sqrt(1 - zeta^2))``
  (``0 < zeta < 1`` for poles, ``-1 < zeta < 1`` for zeros).

:class:`PoleZeroEditor` keeps the exact-inverse core of a compensator fixed
and lets the user move the *placed* part (the poles above the band and the
lead/prediction zeros), with the gain always set so that ``C(0) G(0) = 1``.
In a notebook, :meth:`PoleZeroEditor.widget` gives sliders and a live
gain/phase figure (needs ipywidgets).  :func:`auto_place` moves the same
placements by ``scipy.optimize.least_squares`` to minimise the weighted band
error, with the high-frequency gain bound as a penalty, checked on the result.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from rths_design.compensation.plant import as_plant, check_band
from rths_design.compensation.inverse import DEFAULT_MAX_HF_GAIN_DB, check_gain_bound, design_inverse
from rths_design.compensation.verify import Compensator, band_grid, hf_grid, residuals
from rths_design.errors import InputError
from rths_design.sysid.plant import zpk_eval

__all__ = ["placement_of_root", "roots_of_placements", "PoleZeroEditor", "auto_place"]


def placement_of_root(r):
    """Placement (dict, Hz) of the root ``r`` (rad/s; for a pair pass the upper one).

    Parameters
    ----------
    r : complex
        A pole or zero in the s-plane, rad/s.  A real root gives a real
        placement; a complex one gives a pair placement (pass the member with
        ``Im r > 0``; its conjugate is implied).

    Returns
    -------
    dict
        ``{"f": -r / (2 pi)}`` (Hz) for a real root, so ``f < 0`` marks a
        right-half-plane root; ``{"f": |r| / (2 pi), "zeta": -Re r / |r|}``
        (Hz, dimensionless) for a pair, so ``zeta < 0`` marks a
        right-half-plane pair.  The inverse of :func:`roots_of_placements`.
    """
    r = complex(r)
    if r.imag == 0.0:
        return {"f": -r.real / (2 * np.pi)}
    wn = abs(r)
    return {"f": wn / (2 * np.pi), "zeta": -r.real / wn}


def roots_of_placements(placements, what="root"):
    """Roots (rad/s, conjugate pairs expanded) of a list of placements.

    Parameters
    ----------
    placements : iterable of dict
        Placements in the form of the module notes: ``{"f": f}`` (Hz) for the
        real root ``-2 pi f``, or ``{"f": f, "zeta": zeta}`` (Hz, with
        ``f > 0`` and ``-1 < zeta < 1``) for a conjugate pair; a ``"zeta"``
        of None counts as a real placement.
    what : str
        Word naming the roots in error messages (e.g. ``"pole"``, ``"zero"``).

    Returns
    -------
    numpy.ndarray of complex
        The roots, rad/s, in placement order, each pair as
        ``2 pi f (-zeta + j sqrt(1 - zeta^2))`` followed by its conjugate.

    Raises
    ------
    InputError
        When a pair has ``f <= 0`` or ``|zeta| >= 1``.
    """
    out = []
    for i, pl in enumerate(placements):
        f = float(pl["f"])
        if "zeta" in pl and pl["zeta"] is not None:
            zeta = float(pl["zeta"])
            if f <= 0 or not -1.0 < zeta < 1.0:
                raise InputError(f"{what} {i}: a pair needs f > 0 Hz and -1 < zeta < 1, got f={f:g}, zeta={zeta:g}")
            wn = 2 * np.pi * f
            r = wn * complex(-zeta, math.sqrt(1 - zeta * zeta))
            out += [r, r.conjugate()]
        else:
            out.append(complex(-2 * np.pi * f, 0.0))
    return np.array(out, dtype=complex)


def _placements(roots):
    return [placement_of_root(r) for r in roots if r.imag >= 0.0]


class PoleZeroEditor:
    """Move a compensator's placed poles and zeros by hand and see the compensated FRF.

    Parameters
    ----------
    G : control.TransferFunction
        Fitted rational part.
    tau : float
        Fitted delay, s.
    band : (float, float)
        Band, Hz.
    start : Compensator, optional
        A compensator from :func:`design_inverse` (default: one designed with
        ``max_hf_gain_db`` and ``hf_start``); its placed part is editable.
    max_hf_gain_db, hf_start : float, optional
        Bound shown and checked (dB), and where it starts (Hz).
    frf : (array_like, array_like), optional
        Measured plant FRF ``(f_hz, H)`` to show the prediction on.

    Attributes
    ----------
    poles, zeros : list of dict
        Editable placements (see the module notes).
    """

    def __init__(self, G, tau, band, start=None, *, max_hf_gain_db=DEFAULT_MAX_HF_GAIN_DB, hf_start=None, frf=None):
        self.plant = as_plant(G, tau)
        self.band = check_band(band)
        self.hf_start = 2.0 * self.band[1] if hf_start is None else float(hf_start)
        self.max_hf_gain_db = max_hf_gain_db
        if start is None:
            start = design_inverse(G, tau, band, max_hf_gain_db=max_hf_gain_db, hf_start=self.hf_start)
        try:
            qz = np.array([complex(*v) for v in start.info["placed_zeros_rad_s"]], dtype=complex)
            qp = np.array([complex(*v) for v in start.info["placed_poles_rad_s"]], dtype=complex)
        except KeyError as exc:
            raise InputError("start must come from design_inverse (it lists its placed zeros and poles)") from exc
        self._core_z = _remove(start.z, qz)
        self._core_p = _remove(start.p, qp)
        self.zeros = _placements(qz)
        self.poles = _placements(qp)
        self.frf_measured = None if frf is None else (np.asarray(frf[0], float), np.asarray(frf[1], complex))
        self.f = band_grid((0.0, 4.0 * self.band[1]), 400)

    def compensator(self):
        """The current :class:`Compensator` (gain set for ``C(0) G(0) = 1``)."""
        z = np.concatenate([self._core_z, roots_of_placements(self.zeros, "zero")])
        p = np.concatenate([self._core_p, roots_of_placements(self.poles, "pole")])
        if np.any(p.real >= 0):
            raise InputError("a pole was moved into the right half-plane: the compensator would be unstable")
        if len(z) > len(p):
            raise InputError(f"{len(z)} zeros > {len(p)} poles: the compensator must be proper (add a pole)")
        shape = zpk_eval(z, p, 1.0, 0.0).real
        return Compensator(z, p, float(1.0 / (shape * self.plant.dc_gain)), method="manual")

    def response(self, f_hz=None):
        """``(f, C P)`` on the model (Hz, complex).

        Parameters
        ----------
        f_hz : array_like of float, optional
            Frequencies, Hz (default: 400 points from near DC up to four times
            the band's upper edge).

        Returns
        -------
        f : numpy.ndarray
            The frequencies, Hz.
        H : numpy.ndarray of complex
            Compensated model response ``C(j 2 pi f) G(j 2 pi f) exp(-j 2 pi f tau)``
            of the current placements (dimensionless: 1 is perfect tracking).
        """
        f = self.f if f_hz is None else np.asarray(f_hz, float)
        return f, self.compensator().frf(f) * self.plant.frequency_response(f)

    def report(self):
        """Residuals over the band and the high-frequency gain (dict)."""
        C = self.compensator()
        f = band_grid(self.band, 200)
        out = {"model": residuals(f, C.frf(f) * self.plant.frequency_response(f), self.band).as_dict()}
        if self.frf_measured is not None:
            fm, Hm = self.frf_measured
            out["measured"] = residuals(fm, C.frf(fm) * Hm, self.band).as_dict()
        try:
            out["hf_gain_db"] = check_gain_bound(C, None, self.hf_start)[0]
        except InputError as exc:  # pragma: no cover - bound None never raises
            out["hf_gain_db"] = str(exc)
        out["bound_met"] = self.max_hf_gain_db is None or out["hf_gain_db"] <= self.max_hf_gain_db + 1e-9
        return out

    def plot(self, fig=None):
        """Draw the uncompensated and compensated FRFs (and the measured prediction); return the figure.

        Parameters
        ----------
        fig : matplotlib.figure.Figure, optional
            Empty figure to draw the gain (dB) and phase (degrees) axes into
            (a new one by default).

        Returns
        -------
        matplotlib.figure.Figure
            The figure, with the band shaded and, when a measured FRF was
            given, its compensated prediction as dots on the gain axis.
        """
        from rths_design.compensation.plot import plot_compensated

        f, H = self.response()
        curves = {"uncompensated": self.plant.frequency_response(f), "compensated (model)": H}
        if self.frf_measured is not None:
            fm, Hm = self.frf_measured
            keep = (fm > 0) & (fm <= f[-1])
            curves_m = self.compensator().frf(fm[keep]) * Hm[keep]
            fig = plot_compensated(f, curves, self.band, fig=fig)
            fig.axes[0].plot(fm[keep], 20 * np.log10(np.abs(curves_m)), ".", ms=2, label="compensated (measured)")
            fig.axes[0].legend(fontsize=8)
            return fig
        return plot_compensated(f, curves, self.band, fig=fig)

    def widget(self):
        """An ipywidgets box: one slider per placement (log frequency, damping) and a live figure."""
        try:
            import ipywidgets as w
        except ImportError as exc:  # pragma: no cover - optional dependency
            raise InputError("the interactive editor needs ipywidgets (pip install 'rths[notebooks]')") from exc
        import matplotlib.pyplot as plt
        from IPython.display import display

        out = w.Output()
        text = w.HTML()

        def redraw(*_):
            with out:
                out.clear_output(wait=True)
                try:
                    fig = self.plot()
                    display(fig)
                    plt.close(fig)
                    rep = self.report()["model"]
                    text.value = (f"band: {rep['gain_db']:.3f} dB, {rep['phase_deg']:.2f} deg, "
                                  f"{rep['delay_ms']:.3f} ms; HF gain {self.report()['hf_gain_db']:.2f} dB")
                except InputError as exc:
                    text.value = f"<b>{exc}</b>"

        rows = []
        for kind, items in (("pole", self.poles), ("zero", self.zeros)):
            for i, pl in enumerate(items):
                fs = w.FloatLogSlider(value=abs(pl["f"]) or 1.0, base=10, min=-1, max=3, step=0.01,
                                      description=f"{kind} {i} f (Hz)")
                sliders = [fs]
                if "zeta" in pl:
                    sliders.append(w.FloatSlider(value=pl["zeta"], min=-0.99 if kind == "zero" else 0.01,
                                                 max=0.99, step=0.01, description="zeta"))

                def on_change(change, pl=pl, fs=fs, sliders=sliders):
                    pl["f"] = math.copysign(fs.value, pl["f"] or 1.0)
                    if len(sliders) > 1:
                        pl["zeta"] = sliders[1].value
                    redraw()

                for s in sliders:
                    s.observe(on_change, names="value")
                rows.append(w.HBox(sliders))
        redraw()
        return w.VBox(rows + [text, out])


def _remove(roots, subset):
    """``roots`` without one occurrence of each element of ``subset`` (closest match)."""
    roots = list(np.asarray(roots, complex))
    for r in subset:
        j = int(np.argmin([abs(x - r) for x in roots]))
        roots.pop(j)
    return np.array(roots, dtype=complex)


def _pack(editor):
    x = []
    for pl in editor.poles:
        x.append(math.log(pl["f"]))
        if "zeta" in pl:
            x.append(math.log(pl["zeta"] / (1 - pl["zeta"])))
    for pl in editor.zeros:
        if "zeta" in pl:
            x += [math.log(pl["f"]), math.atanh(pl["zeta"])]
        else:
            x.append(pl["f"] / editor.band[1])
    return np.array(x)


def _unpack(editor, x):
    i = 0
    for pl in editor.poles:
        pl["f"] = math.exp(x[i])
        i += 1
        if "zeta" in pl:
            pl["zeta"] = 1.0 / (1.0 + math.exp(-x[i]))
            i += 1
    for pl in editor.zeros:
        if "zeta" in pl:
            pl["f"], pl["zeta"] = math.exp(x[i]), math.tanh(x[i + 1])
            i += 2
        else:
            pl["f"] = x[i] * editor.band[1]
            i += 1


def auto_place(G, tau, band, *, start=None, max_hf_gain_db=DEFAULT_MAX_HF_GAIN_DB, hf_start=None, weight=None,
               n_band=120, n_hf=120, penalty=100.0):
    """Automatic placement: least squares on the placed poles and zeros of an inverse compensator.

    Parameters
    ----------
    G, tau, band : see :func:`design_inverse`
    start : Compensator, optional
        Starting design (default: :func:`design_inverse` with the same bound).
    max_hf_gain_db : float or None
        Bound on ``|C|`` above ``hf_start`` (dB), a penalty during the search
        and checked on the result (InputError when missed).
    hf_start : float, optional
        Hz (default twice the band's upper edge).
    weight : callable, optional
        ``weight(f_hz) -> array`` of band weights (default 1).
    n_band, n_hf : int
        Grid sizes.
    penalty : float
        Weight of the relative excess over the bound in the residual vector.

    Returns
    -------
    Compensator
        ``method == "auto"``; ``info`` holds the residuals and those of the start.
    """
    lo, hi = check_band(band)
    hf_start = 2.0 * hi if hf_start is None else float(hf_start)
    editor = PoleZeroEditor(G, tau, band, start, max_hf_gain_db=max_hf_gain_db, hf_start=hf_start)
    C0 = editor.compensator()
    f = band_grid((lo, hi), n_band)
    P = editor.plant.frequency_response(f)
    wts = np.ones_like(f) if weight is None else np.asarray(weight(f), float)
    radii = np.abs(np.concatenate([C0.p, C0.z]))
    f_hf = hf_grid(hf_start, 100 * radii.max() / (2 * np.pi), n_hf)
    bound = None if max_hf_gain_db is None else 10 ** (max_hf_gain_db / 20)

    def resid(x, target_bound, weight_over):
        _unpack(editor, x)
        try:
            C = editor.compensator()
        except InputError:
            return np.full(2 * f.size + f_hf.size, 1e3)
        e = wts * (C.frf(f) * P - 1.0)
        over = (np.zeros(f_hf.size) if target_bound is None
                else np.maximum(np.abs(C.frf(f_hf)) / target_bound - 1.0, 0.0))
        return np.concatenate([e.real, e.imag, math.sqrt(weight_over) * over])

    x = _pack(editor)
    # The bound enters as a soft penalty: tighten its margin and weight until the dense check passes.
    for attempt in range(4):
        target_bound = None if bound is None else bound * (1.0 - 0.003 * (attempt + 1))
        sol = optimize.least_squares(resid, x, args=(target_bound, penalty * 10.0**attempt), method="trf",
                                     x_scale="jac", max_nfev=300)
        x = sol.x
        _unpack(editor, x)
        C = editor.compensator()
        g_db = check_gain_bound(C, None, hf_start)[0]
        if max_hf_gain_db is None or g_db <= max_hf_gain_db:
            break
    C.method = "auto"
    g_db, f_at = check_gain_bound(C, max_hf_gain_db, hf_start, what="automatic placement")
    res = residuals(f, C.frf(f) * P, (lo, hi))
    C.info = {
        "band_hz": [lo, hi], "hf_start_hz": hf_start, "max_hf_gain_db": max_hf_gain_db,
        "hf_gain_db": g_db, "hf_gain_at_hz": f_at, "equivalent_delay_ms": res.delay_ms,
        "residuals": res.as_dict(), "start_residuals": residuals(f, C0.frf(f) * P, (lo, hi)).as_dict(),
        "placed_poles": editor.poles, "placed_zeros": editor.zeros, "optimizer": sol.message,
    }
    return C
