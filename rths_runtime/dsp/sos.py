"""Second-order sections, one sample at a time (standard library only).

A :class:`SosFilter` is built once (coefficients checked and precomputed in
the constructor) and then advanced one sample at a time with ``step``, which
takes and returns plain floats and allocates no containers.  ``run`` is a
convenience for offline use (tests, replay) and returns a new list.

Convention: second-order sections follow ``scipy.signal.sosfilt`` exactly:
each section is ``[b0, b1, b2, a0, a1, a2]`` with ``a0 == 1``, transfer
function ``(b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)``, sections in
cascade from the first row to the last, each realised in direct form II
transposed with two states per section (the same state layout as scipy's
``zi`` of shape ``(n_sections, 2)``).
"""

from __future__ import annotations

import math

from rths_runtime.errors import RuntimeFault

__all__ = ["FilterError", "SosFilter"]


class FilterError(RuntimeFault, ValueError):
    """Filter coefficients or parameters are malformed (wrong shape, non-finite, a0 != 1)."""


def _finite(value, what):
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise FilterError(f"{what} must be a number, got {value!r}") from exc
    if not math.isfinite(x):
        raise FilterError(f"{what} must be finite, got {x!r}")
    return x


def _matrix(rows, n_rows, n_cols, what):
    """Return ``rows`` as a list of lists of floats, checking its shape (n_rows x n_cols)."""
    if len(rows) != n_rows:
        raise FilterError(f"{what} must have {n_rows} rows, got {len(rows)}")
    out = []
    for i, row in enumerate(rows):
        if len(row) != n_cols:
            raise FilterError(f"{what} row {i} must have {n_cols} entries, got {len(row)}")
        out.append([_finite(v, f"{what}[{i}][{j}]") for j, v in enumerate(row)])
    return out


class SosFilter:
    """Cascade of second-order sections, sample by sample, in scipy.signal.sosfilt convention.

    Parameters
    ----------
    sos : sequence of sequence of float
        Sections ``[b0, b1, b2, a0, a1, a2]`` (one row each, ``a0 == 1``).
        An empty sequence is refused; a pure gain is one section
        ``[g, 0, 0, 1, 0, 0]``.

    Notes
    -----
    Direct form II transposed per section (the realisation scipy uses)::

        y  = b0 x + z0
        z0 = b1 x - a1 y + z1
        z1 = b2 x - a2 y

    so ``step`` reproduces ``scipy.signal.sosfilt`` to rounding.  Stability is
    not checked here (a filter may legitimately be marginal, e.g. an
    integrator); :mod:`rths_runtime.bundle` refuses unstable sections on load.

    Examples
    --------
    >>> f = SosFilter([[0.5, 0.5, 0.0, 1.0, 0.0, 0.0]])
    >>> [f.step(x) for x in (1.0, 0.0, 0.0)]
    [0.5, 0.5, 0.0]
    """

    __slots__ = ("_coef", "_state", "n_sections")

    def __init__(self, sos):
        rows = list(sos)
        if not rows:
            raise FilterError("sos must have at least one section")
        coef = []
        for i, row in enumerate(rows):
            if len(row) != 6:
                raise FilterError(f"sos section {i} must have 6 coefficients, got {len(row)}")
            b0, b1, b2, a0, a1, a2 = (_finite(v, f"sos[{i}][{j}]") for j, v in enumerate(row))
            if a0 != 1.0:
                raise FilterError(f"sos section {i} must have a0 == 1 (sosfilt convention), got {a0!r}")
            coef.append((b0, b1, b2, a1, a2))
        self._coef = tuple(coef)
        self.n_sections = len(coef)
        # Flat state [z0_0, z1_0, z0_1, z1_1, ...] updated in place.
        self._state = [0.0] * (2 * self.n_sections)

    @property
    def coefficients(self):
        """Sections as a tuple of ``(b0, b1, b2, a1, a2)`` tuples (``a0 = 1``), read-only.

        For outer loops that unroll the filter into their own step.
        """
        return self._coef

    def reset(self, zi=None):
        """Set the states to zero, or to ``zi`` (``n_sections`` rows of 2 floats, scipy's layout).

        Parameters
        ----------
        zi : sequence of sequence of float, optional
            Section states ``[[z0, z1], ...]``, one finite row per section, in
            the layout of ``scipy.signal.sosfilt``'s ``zi`` (shape
            ``(n_sections, 2)``) and of :attr:`state`, in the signal's unit;
            None (default) zeros them.

        Raises
        ------
        FilterError
            When ``zi`` has the wrong shape or a non-finite value.
        """
        if zi is None:
            for i in range(len(self._state)):
                self._state[i] = 0.0
            return
        rows = _matrix(zi, self.n_sections, 2, "zi")
        for i, (z0, z1) in enumerate(rows):
            self._state[2 * i] = z0
            self._state[2 * i + 1] = z1

    @property
    def state(self):
        """Copy of the states as ``n_sections`` rows ``[z0, z1]`` (scipy's ``zf`` layout)."""
        s = self._state
        return [[s[2 * i], s[2 * i + 1]] for i in range(self.n_sections)]

    def step(self, x):
        """Filter one sample ``x`` (float) and return the output (float).

        Parameters
        ----------
        x : float
            Input sample, in the unit of the filter's input signal (not
            checked for finiteness: this is the per-sample hot path).

        Returns
        -------
        float
            Output sample, after all sections in cascade.
        """
        s = self._state
        i = 0
        for b0, b1, b2, a1, a2 in self._coef:
            y = b0 * x + s[i]
            s[i] = b1 * x - a1 * y + s[i + 1]
            s[i + 1] = b2 * x - a2 * y
            x = y
            i += 2
        return x

    def unrolled_step(self, x, y, state, prefix):
        """Python text of one :meth:`step`, straight-line, the coefficients written as literals.

        The same arithmetic in the same order as :meth:`step` (so the same
        result to the last bit), for :func:`rths_runtime.dsp.unroll.unroll`;
        the states are read once into locals (one unpacking, cheaper than subscripts).

        Parameters
        ----------
        x : str
            Name of the local variable holding the input sample.
        y : str
            Name of the local variable the output is assigned to.
        state : str
            Name of the local variable bound to this filter's state list
            (:attr:`state_list`).
        prefix : str
            Prefix of the temporaries the text introduces.

        Returns
        -------
        list of str
            Statements, one per line, without indentation.
        """
        old = [f"{prefix}s{i}" for i in range(2 * self.n_sections)]
        new = [f"{prefix}n{i}" for i in range(2 * self.n_sections)]
        lines = [f"{', '.join(old)}, = {state}"]
        i = 0
        for b0, b1, b2, a1, a2 in self._coef:
            out = f"{prefix}y{i // 2}"
            lines += [f"{out} = {b0!r} * {x} + {old[i]}",
                      f"{new[i]} = {b1!r} * {x} - {a1!r} * {out} + {old[i + 1]}",
                      f"{new[i + 1]} = {b2!r} * {x} - {a2!r} * {out}"]
            x = out
            i += 2
        lines += [f"{state}[{i}] = {name}" for i, name in enumerate(new)]
        lines.append(f"{y} = {x}")
        return lines

    @property
    def state_list(self):
        """The live flat state list ``[z0_0, z1_0, z0_1, z1_1, ...]`` (updated in place by :meth:`step`)."""
        return self._state

    def run(self, xs):
        """Filter a sequence, continuing from the current state; return a list of outputs.

        Parameters
        ----------
        xs : iterable of float
            Input samples in time order; the state after the last one is kept.

        Returns
        -------
        list of float
            One output per input, as repeated :meth:`step` calls give.
        """
        step = self.step
        return [step(x) for x in xs]

    def dc_gain(self):
        """Gain at z = 1 (a float; ``inf`` when a section has a pole at z = 1)."""
        g = 1.0
        for b0, b1, b2, a1, a2 in self._coef:
            den = 1.0 + a1 + a2
            if den == 0.0:
                return math.inf
            g *= (b0 + b1 + b2) / den
        return g
