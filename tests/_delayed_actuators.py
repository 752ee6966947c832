"""Randomized delayed actuators and their exact sampled path, for the compensation gate tests.

The truth of an actuator ``G(s) exp(-s tau)`` driven through a zero-order hold at ``fs`` and sampled at
``fs`` is its exact discrete equivalent (a fractional delay split over two input taps):
``x[k+1] = Phi x[k] + Ga u[k-d-1] + Gb u[k-d]``, ``y[k] = C x[k]``, with ``tau = d T + theta``,
``Gb = int_0^{T-theta} e^{A s} ds B`` and ``Ga = e^{A (T-theta)} int_0^theta e^{A s} ds B``.  Its
frequency response (what every sampled record of the loop sees) is evaluated exactly, and it is simulated
with ``scipy.signal.lfilter`` on the same transfer function.
"""

import math

import numpy as np
import scipy.linalg
from scipy import signal

__all__ = ["SampledActuator", "random_actuators", "blwn", "hydraulic_actuator"]


def _integrals(A, B, t):
    """``(e^{A t}, int_0^t e^{A s} ds B)``."""
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n], aug[:n, n:] = A, B
    e = scipy.linalg.expm(aug * t)
    return e[:n, :n], e[:n, n:]


class SampledActuator:
    """Exact sampled path of ``C (sI - A)^-1 B exp(-s tau)`` behind a zero-order hold at ``fs`` (SI units)."""

    def __init__(self, A, B, C, tau, fs, label=""):
        self.A, self.B, self.C = (np.atleast_2d(np.asarray(v, float)) for v in (A, B, C))
        self.tau, self.fs, self.label = float(tau), float(fs), label
        T = 1.0 / fs
        d = int(math.floor(self.tau / T + 1e-12))
        theta = self.tau - d * T
        self.Phi, _ = _integrals(self.A, self.B, T)
        e_rest, Gb = _integrals(self.A, self.B, T - theta)
        _, g_theta = _integrals(self.A, self.B, theta)
        Ga = e_rest @ g_theta
        self.d = d
        # transfer function in z^-1: C adj(zI - Phi) (Ga z^-1 + Gb) z^-d / det(zI - Phi)
        num_a, den = signal.ss2tf(self.Phi, Ga, self.C, np.zeros((1, 1)))
        num_b, _ = signal.ss2tf(self.Phi, Gb, self.C, np.zeros((1, 1)))
        # z-polynomials of degree n read as ascending powers of z^-1: num_a z^-1 / den + num_b / den, times z^-d
        num = np.r_[0.0, num_a[0]] + np.r_[num_b[0], 0.0]
        self.b = np.r_[np.zeros(d), num]
        self.a = np.r_[np.asarray(den, float), 0.0]

    def frf(self, f_hz):
        """The sampled path's exact response at ``f_hz`` (Hz)."""
        _, h = signal.freqz(self.b, self.a, worN=np.asarray(f_hz, float), fs=self.fs)
        return h

    def simulate(self, u):
        """Response to the held command ``u`` (one value per sample), from rest."""
        return signal.lfilter(self.b, self.a, np.asarray(u, float))


def _poly_plant(rng):
    """Second or third order, poles 5-60 Hz, unit DC; returns (A, B, C, description)."""
    order = int(rng.choice([2, 3]))
    fn = rng.uniform(5.0, 60.0)
    zeta = rng.uniform(0.3, 0.9)
    w = 2 * math.pi * fn
    den = [1.0, 2 * zeta * w, w * w]
    text = f"{fn:.1f} Hz zeta {zeta:.2f}"
    if order == 3:
        fr = rng.uniform(5.0, 60.0)
        den = np.polymul(den, [1.0, 2 * math.pi * fr])
        text += f" + real {fr:.1f} Hz"
    den = np.asarray(den, float)
    A, B, C, _ = signal.tf2ss([den[-1]], den)
    return A, B, C, text


def random_actuators(n, fs, seed=13):
    """``n`` delayed actuators (2nd/3rd order, poles 5-60 Hz, delay 2-10 ms), reproducible by ``seed``."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        A, B, C, text = _poly_plant(rng)
        tau = rng.uniform(2e-3, 10e-3)
        out.append(SampledActuator(A, B, C, tau, fs, label=f"#{i}: {text}, {tau * 1e3:.1f} ms"))
    return out


def hydraulic_actuator(fs=4096.0, params=None):
    """The benchmark's servo-hydraulic plant (command to displacement) as a sampled path at ``fs``."""
    from rths_runtime.twin.hydraulic import state_space

    A, B, C, _ = state_space(params)
    return SampledActuator(A, B, C[:1], 0.0, fs, label="servo-hydraulic benchmark plant")


def blwn(fs, duration, cutoff, seed=0, rms=1e-3):
    """Band-limited white noise (4th-order Butterworth at ``cutoff`` Hz), scaled to ``rms``."""
    rng = np.random.default_rng(seed)
    sos = signal.butter(4, cutoff, fs=fs, output="sos")
    x = signal.sosfilt(sos, rng.standard_normal(int(duration * fs)))
    return x * (rms / np.std(x))
