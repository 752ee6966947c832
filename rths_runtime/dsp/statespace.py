"""A discrete state-space model with named prediction rows, on plain floats (standard library only).

The numerical substructure of a test and the cart's drift filter are both
``z[k+1] = A z[k] + B u[k]`` with named output rows ``y = C z + D u``; the
bundle schema of those objects is in ``docs/rths-loops.md``.
"""

from __future__ import annotations

from rths_runtime.errors import TestError

__all__ = ["DiscreteModel", "row_value"]


def row_value(c, z, d, u):
    """``c . z + d . u`` for the small fixed-size rows of the steps (plain floats).

    Parameters
    ----------
    c, d : sequence of float
        Row coefficients on the state and on the input.
    z, u : sequence of float
        State and input.

    Returns
    -------
    float
    """
    acc = 0.0
    for cj, zj in zip(c, z):
        acc += cj * zj
    for dj, uj in zip(d, u):
        acc += dj * uj
    return acc


class DiscreteModel:
    """The system ``z[k+1] = A z[k] + B u[k]`` with prediction rows, on plain floats.

    Parameters
    ----------
    numerical : dict
        A bundle object with ``A`` (n x n), ``B`` (n x m) and ``outputs``
        ``{name: {"C": [n], "D": [m], "horizon": s}}``.

    Notes
    -----
    :meth:`advance` updates the state in place with the input held over the
    sample; :meth:`output` evaluates ``C z[k+1] + D u[k]`` of a named row on
    the *updated* state and the last input (a row's ``horizon`` says which
    time it predicts, see ``docs/rths-loops.md``).  :meth:`row` binds a row's
    coefficients once so a loop pays a few multiply-adds per sample
    (:func:`row_value`).
    """

    __slots__ = ("A", "B", "n", "m", "z", "u", "rows", "_zn", "_pairs", "_terms")

    def __init__(self, numerical):
        self.A = tuple(tuple(float(v) for v in row) for row in numerical["A"])
        self.B = tuple(tuple(float(v) for v in row) for row in numerical["B"])
        self.n = len(self.A)
        self.m = len(self.B[0])
        self.z = [0.0] * self.n
        self.u = [0.0] * self.m
        self.rows = {name: (tuple(float(v) for v in r["C"]), tuple(float(v) for v in r["D"]),
                            float(r.get("horizon", 0.0)))
                     for name, r in numerical["outputs"].items()}
        self._zn = [0.0] * self.n
        self._pairs = tuple(zip(self.A, self.B))
        # the products advance computes: the nonzero coefficients only (a cascade's A is mostly zeros)
        self._terms = tuple((tuple((j, a) for j, a in enumerate(a_row) if a != 0.0),
                             tuple((j, b) for j, b in enumerate(b_row) if b != 0.0)) for a_row, b_row in self._pairs)

    def reset(self):
        """Zero the state and the held input."""
        for i in range(self.n):
            self.z[i] = 0.0
        for j in range(self.m):
            self.u[j] = 0.0

    def advance(self, *u):
        """``z <- A z + B u``, the state list updated in place (the products with a zero coefficient skipped).

        Parameters
        ----------
        *u : float
            The ``m`` inputs held over this sample; none to use those already
            in :attr:`u` (set them first).
        """
        if u:
            self.u[:] = u
        z, zn, u = self.z, self._zn, self.u
        for i, (a_terms, b_terms) in enumerate(self._terms):
            acc = 0.0
            for j, a in a_terms:
                acc += a * z[j]
            for j, b in b_terms:
                acc += b * u[j]
            zn[i] = acc
        z[:] = zn

    def row(self, name):
        """Coefficients of one output row.

        Parameters
        ----------
        name : str
            Output name (a key of the bundle's ``outputs``).

        Returns
        -------
        tuple
            ``(C, D)`` tuples of floats; TestError if there is no such output.
        """
        try:
            c, d, _ = self.rows[name]
        except KeyError:
            raise TestError(f"numerical model has no output {name!r} (has: {', '.join(sorted(self.rows))})") from None
        return c, d

    def output(self, name):
        """Value of one output on the current state and held input.

        Parameters
        ----------
        name : str
            Output name.

        Returns
        -------
        float
        """
        c, d = self.row(name)
        return row_value(c, self.z, d, self.u)

    def unrolled_advance(self, inputs, prefix):
        """Python text of one :meth:`advance`, straight-line, the coefficients written as literals.

        The same arithmetic in the same order as :meth:`advance` (to the sign
        of a zero), for :func:`rths_runtime.dsp.unroll.unroll`.  The text reads
        the state once from the local ``<prefix>z`` (bound to :attr:`z`) into
        the locals ``<prefix>z0``... (one unpacking, cheaper than subscripts),
        and leaves the new state both in that list and in the locals
        ``<prefix>n0``..., and the inputs in ``<prefix>u0``... (also stored in
        :attr:`u`, through the local ``<prefix>ul``).

        Parameters
        ----------
        inputs : list of str
            Python expressions of the ``m`` inputs.
        prefix : str
            Prefix of the locals the text uses and introduces.

        Returns
        -------
        lines : list of str
            Statements, one per line, without indentation.
        z_names, u_names : list of str
            Locals holding the new state and the held inputs, for
            :meth:`unrolled_output`.
        """
        if len(inputs) != self.m:
            raise TestError(f"advance needs {self.m} inputs, got {len(inputs)}")
        u_names = [f"{prefix}u{j}" for j in range(self.m)]
        z_names = [f"{prefix}n{i}" for i in range(self.n)]
        old = [f"{prefix}z{j}" for j in range(self.n)]
        lines = [f"{name} = {expr}" for name, expr in zip(u_names, inputs)]
        lines.append(f"{', '.join(old)}, = {prefix}z")
        for i, (a_row, b_row) in enumerate(self._pairs):
            terms = [f"{a!r} * {old[j]}" for j, a in enumerate(a_row)]
            terms += [f"{b!r} * {u_names[j]}" for j, b in enumerate(b_row)]
            lines.append(f"{z_names[i]} = {' + '.join(terms)}")
        lines += [f"{prefix}z[{i}] = {name}" for i, name in enumerate(z_names)]
        lines += [f"{prefix}ul[{j}] = {name}" for j, name in enumerate(u_names)]
        return lines, z_names, u_names

    def unrolled_output(self, name, z_names, u_names):
        """Python expression of :meth:`output` of one row, the coefficients written as literals.

        Parameters
        ----------
        name : str
            Output name.
        z_names, u_names : list of str
            Python expressions of the state and input entries.

        Returns
        -------
        str
        """
        c, d = self.row(name)
        terms = [f"{cj!r} * {zj}" for cj, zj in zip(c, z_names)] + [f"{dj!r} * {uj}" for dj, uj in zip(d, u_names)]
        return f"({' + '.join(terms)})"
