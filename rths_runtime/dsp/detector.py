"""The instability detector of the RTHS loops (standard library only).

A test past its delay margin shows as the numerical substructure's energy
growing exponentially against the energy the same substructure has in the
reference structure under the same ground motion (simulated before the run);
``docs/rths-loops.md`` derives the test and its defaults.
"""

from __future__ import annotations

import math

__all__ = ["DETECTOR_DEFAULTS", "InstabilityDetector"]

#: Detector defaults: window s, windows, 1/s, J, -.
DETECTOR_DEFAULTS = {"window": 0.25, "windows": 8, "growth_rate": 1.0, "energy_floor": 2e-4, "ratio": 3.0}


class InstabilityDetector:
    """Stops a diverging test: the substructure's energy grows exponentially against the reference's.

    Parameters
    ----------
    fs : float
        Loop rate, Hz.
    window : float
        Window length, s; each window keeps the peak energy of the test's
        numerical substructure and of the same substructure in the reference
        structure simulated before the run under the same ground motion (J).
    windows : int
        Windows in the growth fit (at least 4).
    growth_rate : float
        Trip when the least-squares slope of ``ln(E / (E_ref + floor))`` over
        the last ``windows`` windows exceeds this (1/s), the growth is not
        slowing down (second half's slope at least 70 % of the first half's),
        and the ratio itself exceeds ``ratio``.
    energy_floor : float
        J added to the reference energy so that quiet parts of a record
        (and noise) do not make the ratio meaningless.
    ratio : float
        Smallest ``E / (E_ref + floor)`` that can trip (-).

    Attributes
    ----------
    rate : float
        Last fitted growth rate, 1/s (nan until enough windows).
    last_ratio : float
        Energy ratio of the last closed window (-).

    Notes
    -----
    A stable, accurate test keeps the ratio near 1 whatever the input does
    (the reference has the same build-up and decay); a loop past its delay
    margin makes it grow like ``exp(2 sigma t)``.  Bounded friction limit
    cycles keep a bounded ratio and never trip.
    """

    __slots__ = ("n_win", "windows", "growth_rate", "energy_floor", "ratio", "window", "_k", "_peak",
                 "_peak_ref", "_hist", "rate", "last_ratio")

    def __init__(self, fs, window=0.25, windows=8, growth_rate=1.0, energy_floor=2e-4, ratio=3.0):
        self.window = float(window)
        self.n_win = max(1, int(round(window * fs)))
        self.windows = max(4, int(windows))
        self.growth_rate = float(growth_rate)
        self.energy_floor = float(energy_floor)
        self.ratio = float(ratio)
        self._k = 0
        self._peak = 0.0
        self._peak_ref = 0.0
        self._hist = []
        self.rate = math.nan
        self.last_ratio = math.nan

    def update(self, energy, reference):
        """Feed one sample; return True when the test must stop.

        Parameters
        ----------
        energy : float
            Energy of the test's numerical substructure, J.
        reference : float
            Energy of the same part of the reference structure at this sample, J.
        """
        if energy > self._peak:
            self._peak = energy
        if reference > self._peak_ref:
            self._peak_ref = reference
        self._k += 1
        if self._k < self.n_win:
            return False
        return self._close_window()

    def _close_window(self):
        ratio = self._peak / (self._peak_ref + self.energy_floor)
        self._k = 0
        self._peak = 0.0
        self._peak_ref = 0.0
        self.last_ratio = ratio
        hist = self._hist
        hist.append(math.log(max(ratio, 1e-300)))
        if len(hist) > self.windows:
            del hist[0]
        if len(hist) < self.windows:
            return False
        self.rate = _slope(hist) / self.window
        half = len(hist) // 2
        first, second = _slope(hist[:half + 1]), _slope(hist[half:])
        return self.rate > self.growth_rate and first > 0.0 and second >= 0.7 * first and ratio > self.ratio


def _slope(ys):
    n = len(ys)
    xm = (n - 1) / 2.0
    ym = sum(ys) / n
    num = sum((i - xm) * (y - ym) for i, y in enumerate(ys))
    den = sum((i - xm) ** 2 for i in range(n))
    return num / den
