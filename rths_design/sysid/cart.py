"""AMD-2 cart drive identification for force feed-forward.

Model (cart of mass ``m`` on its floor, voltage amplifier of gain 1)::

    m (x'' + a_floor) = a V - (b_emf + c) x' - F_c sign(x') + F_0

* ``a`` force per volt, N/V (ideal ``Kt Kg / (Rm r)``);
* ``b_emf`` back-EMF damping, N s/m (ideal ``Kt Km Kg^2 / (Rm r^2)``);
* ``c`` viscous friction, N s/m; ``F_c`` Coulomb friction, N; ``F_0`` a bias
  (cable drag, an accelerometer or DAC offset), N.

A test with voltage and position alone determines ``a``, the total damping
``b = b_emf + c``, ``F_c`` and ``F_0`` (given ``m``).  Back-EMF and viscous
friction both scale with velocity; they are told apart through the motor's
own relation ``Kt = Km`` (SI), which gives ``b_emf = a^2 Rm`` from the fitted
``a`` and the armature resistance (datasheet 2.6 ohm); ``c = b - b_emf``.

Dedicated test: the cart, on a locked (or rigid) floor, follows a position
command rich in velocity of both signs (:func:`cart_drive_test_signal`)
under its position loop; the recorded motor voltage and encoder position are
the data.  Position and voltage pass through the same zero-phase low-pass
(Butterworth, forward-backward), so both sides of the regression see the same
filter (it commutes with the derivatives); velocity and acceleration are then
central differences.  Samples slower than
``v_min`` are excluded (stiction and sign ambiguity).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
from scipy import signal

from rths_runtime import rig
from rths_runtime.rig.drive import V_SMOOTH, drive_force, drive_voltage

from rths_design.errors import InputError
from rths_design.limits import CART_LIMITS
from rths_design.sysid._checks import as_signal, check_fs
from rths_design.sysid._document import JsonDocument
from rths_design.sysid.multisine import multisine

__all__ = ["CartDriveModel", "CartDriveFit", "cart_drive_test_signal", "identify_drive", "cart_accelerometer_fit",
           "FLOOR_ACCEL_DELAY"]

#: Floor accelerometer delay assumed when none is identified: a 50 Hz, zeta 0.7 low-pass, ``2 zeta / w_n`` (s).
FLOOR_ACCEL_DELAY = 2 * 0.7 / (2 * math.pi * 50.0)


@dataclass
class CartDriveModel(JsonDocument):
    """Identified (or nominal) cart drive, SI units.

    Attributes
    ----------
    mass : float
        Moving mass, kg.
    force_per_volt : float
        ``a``, N/V.
    back_emf : float
        ``b_emf``, N s/m.
    viscous : float
        ``c``, N s/m.
    coulomb : float
        ``F_c``, N.
    bias : float
        ``F_0``, N.
    """

    mass: float
    force_per_volt: float
    back_emf: float
    viscous: float
    coulomb: float
    bias: float = 0.0

    @classmethod
    def nominal(cls, n_weights=0):
        """Datasheet values (:mod:`rths_runtime.rig`).

        Parameters
        ----------
        n_weights : int
            Added 0.13 kg weights on the cart.
        """
        kgr = rig.CART_MOTOR_KT * rig.CART_GEARBOX / rig.CART_PINION_RADIUS
        return cls(rig.CART_MASS + n_weights * rig.CART_WEIGHT_MASS,
                   rig.CART_AMP_GAIN * kgr / rig.CART_MOTOR_RM, kgr * kgr / rig.CART_MOTOR_RM,
                   rig.CART_VISCOUS, 0.0, 0.0)

    @property
    def damping(self):
        """Total velocity damping ``b_emf + c``, N s/m."""
        return self.back_emf + self.viscous

    def force(self, volts, velocity):
        """Net drive force ``a V - b v - F_c sign(v) + F_0``, N (:func:`rths_runtime.rig.drive.drive_force`).

        Parameters
        ----------
        volts : array_like
            Motor voltage, V.
        velocity : array_like
            Cart velocity relative to its floor, m/s.
        """
        return drive_force(np.asarray(volts, float), np.asarray(velocity, float), self.force_per_volt, self.damping,
                           self.coulomb, bias=self.bias)

    def feedforward(self, acceleration, velocity, v_smooth=V_SMOOTH):
        """Voltage that produces ``acceleration`` at ``velocity`` (:func:`rths_runtime.rig.drive.drive_voltage`).

        Parameters
        ----------
        acceleration : array_like
            Wanted cart acceleration relative to its floor, m/s^2.
        velocity : array_like
            Cart velocity, m/s (measured or planned).
        v_smooth : float
            Velocity scale of ``tanh`` smoothing of the Coulomb sign, m/s,
            so the feed-forward does not chatter at reversals.

        Returns
        -------
        ndarray
            Volts (not limited: the caller checks the amplifier range).
        """
        return drive_voltage(self.mass * np.asarray(acceleration, float), np.asarray(velocity, float),
                             self.force_per_volt, self.damping, self.coulomb, v_smooth, self.bias)

    # -- JSON (schema rths.cart_drive/1; to_dict, to_json, from_dict, from_json from JsonDocument) --
    SCHEMA = "rths.cart_drive/1"
    KIND = "cart drive model"

    @classmethod
    def _from_fields(cls, d):
        from rths_runtime.cli import check_cart_drive  # the runtime's reader of the same file: one check
        from rths_runtime.loops.command import CommandError

        try:
            model = cls(**check_cart_drive({k: v for k, v in d.items()
                                            if k not in ("schema", "uncertainty", "accelerometers")}))
        except CommandError as exc:  # from_dict names the file
            raise InputError(str(exc).removeprefix("cart drive model has ")) from None
        if isinstance(d.get("uncertainty"), dict):  # the fit's reported spreads (sysid.spread.drive_spread)
            model.uncertainty = d["uncertainty"]
        if "accelerometers" in d:  # rths cart's cart_accelerometer_fit; rths bundle checks it when it uses it
            model.accelerometers = d["accelerometers"]
        return model

    def _to_fields(self):
        fields = {f: getattr(self, f) for f in self.__dataclass_fields__}
        for extra in ("uncertainty", "accelerometers"):
            if getattr(self, extra, None):
                fields[extra] = getattr(self, extra)
        return fields


def cart_drive_test_signal(*, fs=1000.0, duration=60.0, band=(0.5, 8.0), rms_acc=0.5, seed=0):
    """Position command for the cart drive test (a multisine within the cart's limits).

    Parameters
    ----------
    fs : float
        Sample rate, Hz.
    duration : float
        Total length, s (split into 6 periods).
    band : (float, float)
        Excited band, Hz: low enough for large velocities, high enough for
        inertia to show.
    rms_acc : float
        RMS cart acceleration, m/s^2.
    seed : int
        Phase seed.

    Returns
    -------
    rths_design.sysid.multisine.Excitation
        ``displacement`` is the cart position command, m.
    """
    return multisine(fs=fs, period=duration / 6.0, n_periods=6, band=band, rms_acc=rms_acc, seed=seed,
                     fade=0.0, limits=CART_LIMITS)


@dataclass(kw_only=True, eq=False)
class CartDriveFit:
    """Least-squares identification of :class:`CartDriveModel`.

    Parameters
    ----------
    mass : float, optional
        Moving mass, kg (default the bare cart, 0.39 kg).
    rm : float
        Armature resistance, ohm, for the back-EMF split (default 2.6).
    cutoff : float
        Corner of the zero-phase low-pass applied to position and voltage, Hz
        (default 25; above the test band, below encoder-quantization noise).
    v_min : float
        Samples with ``|v|`` below this are excluded, m/s (default 0.01).
    trim : float
        Seconds dropped at both ends (filter edge effects), default 0.5.
    latency : float
        Delay from the recorded voltage to the force, s: the card latches a
        written output one sample later and holds it (zero-order hold), so
        ``1.5 / fs`` on the Q8-USB loop and the twin; default 0.
    floor_acc_delay : float
        Delay of the floor accelerometer (its filter's group delay, from the
        sensor fit), s; default 0.

    Attributes
    ----------
    model_ : CartDriveModel
    report_ : dict
        ``r2`` (force regression), ``rms_residual_n``, ``std_errors``
        (a, b, F_c, F_0; from the residual variance, optimistic because the
        smoothing correlates neighbouring residuals), ``n_samples`` used.
    """

    mass: float = rig.CART_MASS
    rm: float = rig.CART_MOTOR_RM
    cutoff: float = 25.0
    v_min: float = 0.01
    trim: float = 0.5
    latency: float = 0.0
    floor_acc_delay: float = 0.0

    def fit(self, volts, position, fs, floor_acc=None):
        """Identify from motor voltage (V) and cart position (m) at ``fs`` (Hz).

        Parameters
        ----------
        volts : array_like
            Motor (amplifier output) voltage, V.
        position : array_like
            Cart position relative to its floor, m.
        fs : float
            Sample rate, Hz.
        floor_acc : array_like, optional
            Absolute acceleration of the cart's floor, m/s^2, when the floor
            moves (the twin's ``bottom`` configuration): the cart's inertia
            force is then ``m (x'' + floor_acc)``.  Omit for a locked floor.

        Returns
        -------
        self
        """
        fs = check_fs(fs)
        u = as_signal(volts, "volts")
        x = as_signal(position, "position")
        if u.size != x.size:
            raise InputError(f"volts has {u.size} samples but position has {x.size}")
        mass = float(self.mass)
        if not mass > 0:
            raise InputError(f"mass must be positive, got {self.mass}")
        cutoff = float(self.cutoff)
        if not 0 < cutoff < fs / 2:
            raise InputError(f"cutoff must be in (0, {fs / 2}) Hz, got {self.cutoff}")
        n_trim = int(round(self.trim * fs))
        if x.size < 2 * n_trim + 100:
            raise InputError(f"record of {x.size} samples is too short for the cart drive fit")
        for name, delay in (("latency", self.latency), ("floor_acc_delay", self.floor_acc_delay)):
            # a shift beyond the trimmed ends would hold the record's first or last sample into the fit
            if not (np.isfinite(delay) and 0 <= delay <= self.trim):
                raise InputError(f"{name}: expected a delay of 0 to {self.trim:g} s (the ends trimmed from the "
                                 f"{x.size / fs:g} s record), found {delay!r}")
        dt = 1.0 / fs
        sos = signal.butter(4, cutoff, fs=fs, output="sos")
        xs = signal.sosfiltfilt(sos, x)
        us = signal.sosfiltfilt(sos, _delayed(u, float(self.latency) * fs))
        if floor_acc is not None:
            af = as_signal(floor_acc, "floor_acc")
            if af.size != x.size:
                raise InputError(f"floor_acc has {af.size} samples but position has {x.size}")
            af = signal.sosfiltfilt(sos, _delayed(af, -float(self.floor_acc_delay) * fs))
        else:
            af = np.zeros_like(x)
        v = np.gradient(xs, dt)
        acc = np.gradient(v, dt)
        sl = slice(n_trim, x.size - n_trim)
        v, acc, us, af = v[sl], acc[sl], us[sl], af[sl]
        keep = np.abs(v) > self.v_min
        if keep.sum() < 50:
            raise InputError(f"fewer than 50 samples faster than v_min={self.v_min} m/s: the test does "
                             "not move the cart enough")
        if np.ptp(us[keep]) == 0:
            raise InputError("volts is constant over the moving samples: no excitation")
        reg = np.column_stack([us, -v, -np.sign(v), np.ones_like(v)])[keep]
        target = mass * (acc + af)[keep]
        theta, *_ = np.linalg.lstsq(reg, target, rcond=None)
        a, b, fc, f0 = (float(t) for t in theta)
        if not a > 0:
            raise InputError(f"identified force per volt {a:.3g} N/V is not positive: check the voltage "
                             "sign and the channel pairing")
        resid = target - reg @ theta
        dof = max(1, target.size - 4)
        s2 = float(resid @ resid) / dof
        cov = s2 * np.linalg.inv(reg.T @ reg)
        b_emf = a * a * float(self.rm)
        self.model_ = CartDriveModel(mass, a, b_emf, b - b_emf, fc, f0)
        self.report_ = {
            "r2": float(1.0 - (resid @ resid) / np.sum((target - target.mean()) ** 2)),
            "rms_residual_n": float(np.sqrt(np.mean(resid ** 2))),
            "std_errors": dict(zip(("force_per_volt", "damping", "coulomb", "bias"),
                                   np.sqrt(np.diag(cov)).tolist())),
            "n_samples": int(keep.sum()), "cutoff_hz": cutoff,
            "total_damping": b, "back_emf_from_rm": b_emf,
        }
        return self


def _delayed(x, d):
    """``x`` delayed by ``d`` samples (fractional, linear interpolation; ends held)."""
    if d == 0:
        return x
    n = np.arange(x.size, dtype=float)
    return np.interp(n - d, n, x)


def identify_drive(volts, position, fs, floor_acc=None, *, mass, latency=None,
                   sensor_delay=FLOOR_ACCEL_DELAY):
    """Fit a cart drive from a playback under the rig's position loop, with the rig's conventions.

    Parameters
    ----------
    volts, position : array_like
        Written motor voltage (V) and the cart's encoder position relative to its floor (m).
    fs : float
        Sample rate, Hz.
    floor_acc : array_like, optional
        The floor accelerometer (m/s^2), when the floor moves.
    mass : float
        Moving mass, kg: the cart with its weights, weighed (required).
    latency : float, optional
        Written voltage to force, s (default 1.5 samples: the card's latch and hold).
    sensor_delay : float
        Delay of the floor accelerometer, s.

    Returns
    -------
    model : CartDriveModel
        With ``model.uncertainty``: the fit's relative spreads
        (:func:`rths_design.sysid.spread.drive_spread`), written to CART.json.
    report : dict
        The model's fields with ``damping``, the fit's ``r2``, ``n_samples``,
        the ``floor_acc_delay_ms`` used and the spreads (``uncertainty``).
    """
    latency = 1.5 / fs if latency is None else latency
    fit = CartDriveFit(mass=mass, latency=latency, floor_acc_delay=sensor_delay).fit(volts, position, fs,
                                                                                    floor_acc=floor_acc)
    m = fit.model_
    from rths_design.sysid.spread import drive_spread

    # the fit's own error, reported with the model (CART.json's ``uncertainty``; rths bundle carries it)
    m.uncertainty = drive_spread(volts, position, fs, floor_acc, mass=mass, latency=latency, sensor_delay=sensor_delay)
    return m, dict(asdict(m), damping=m.damping, r2=fit.report_["r2"], n_samples=fit.report_["n_samples"],
                   floor_acc_delay_ms=1e3 * sensor_delay,
                   uncertainty={k: m.uncertainty[k] for k in ("drive_alpha", "drive_beta", "drive_coulomb")})


def cart_accelerometer_fit(cart_acc, cart_pos, floor_acc, fs, *, floor_gain=1.0, band=(0.5, 10.0), zeta=0.7,
                           trim=1.0):
    """The cart accelerometer's sensitivity and delay, and the floor accelerometer's delay, from one record.

    The cart's accelerometer reads its absolute acceleration, the encoder's
    second difference (the cart relative to its floor, no sensor dynamics)
    plus the floor's; the floor accelerometer reads the floor's.  With both
    accelerometers the project's second-order model ``g S(s; tau)``
    (:func:`~rths_design.compensation.mass_path.sensor_model`, damping
    ``zeta``, group delay ``tau``) the record obeys, per frequency,

        C = g_c S(tau_c) (E + F / (g_f S(tau_f)))

    (``C``, ``E``, ``F`` the spectra of the cart accelerometer, the encoder's
    second difference and the floor accelerometer; ``g_f`` the floor's
    sensitivity, identified by the building fit).  ``g_c``, ``tau_c`` and
    ``tau_f`` are fitted by least squares over ``band`` on a cart-drive
    record (``rths excite cart-drive``, the cart free on ``bottom``): the
    floor's own resonance makes ``F / E`` vary over the band, which separates
    the two delays.  The force loop tracks ``m_AMD`` times the cart
    accelerometer's reading, so its sensitivity is the force's scale and its
    delay the force's lag; the floor accelerometer's delay is Realization
    2's loop sensor delay (it differs from the table accelerometer's by up to
    10 % on another unit).

    Parameters
    ----------
    cart_acc, cart_pos, floor_acc : array_like
        The record's ``cartN_acc`` (m/s^2, nominal sensitivity), ``cartN_pos``
        (m, relative to the floor) and ``floorN_acc`` (m/s^2, nominal sensitivity).
    fs : float
        Sample rate, Hz.
    floor_gain : float
        The floor accelerometer's sensitivity relative to its nominal (identified).
    band : (float, float)
        Fit band, Hz.
    zeta : float
        Damping of the accelerometer model.
    trim : float
        Seconds dropped at both ends, s.

    Returns
    -------
    dict
        ``gain`` (the cart accelerometer's sensitivity relative to nominal),
        ``delay`` (s), ``floor_delay`` (s), ``rms_residual`` (relative to the
        cart accelerometer's in-band rms) and ``band_hz``.
    """
    from scipy.optimize import least_squares

    fs = check_fs(fs)
    c = as_signal(cart_acc, "cart_acc")
    x = as_signal(cart_pos, "cart_pos")
    f_acc = as_signal(floor_acc, "floor_acc")
    if not (c.size == x.size == f_acc.size):
        raise InputError(f"cart_acc, cart_pos and floor_acc must have the same length, got {c.size}, {x.size}, "
                         f"{f_acc.size}")
    if not (np.isfinite(floor_gain) and 0.5 < floor_gain < 2.0):
        raise InputError(f"floor_gain: expected a sensitivity in (0.5, 2), found {floor_gain!r}")
    e = np.zeros_like(x)
    e[1:-1] = (x[2:] - 2 * x[1:-1] + x[:-2]) * fs * fs
    n0 = int(round(trim * fs))
    sl = slice(n0, x.size - n0)
    if sl.stop - sl.start < int(10 * fs):
        raise InputError(f"record of {x.size / fs:g} s is too short for the cart accelerometer fit (>= 10 s "
                         f"after trimming {trim:g} s at both ends)")
    win = np.hanning(sl.stop - sl.start)
    C, E, F = (np.fft.rfft((s[sl] - s[sl].mean()) * win) for s in (c, e, f_acc))
    f = np.fft.rfftfreq(sl.stop - sl.start, 1.0 / fs)
    keep = (f >= band[0]) & (f <= band[1])
    if keep.sum() < 10:
        raise InputError(f"band {band} Hz holds fewer than 10 frequencies")
    s = 2j * np.pi * f[keep]
    C, E, F = C[keep], E[keep], F[keep]

    def sensor(tau):
        w = 2 * zeta / tau
        return w * w / (s * s + 2 * zeta * w * s + w * w)

    def residual(theta):
        g, tc, tf = theta
        r = C - g * sensor(tc) * (E + F / (floor_gain * sensor(tf)))
        return np.concatenate([r.real, r.imag])

    tau0 = FLOOR_ACCEL_DELAY
    sol = least_squares(residual, [1.0, tau0, tau0], bounds=([0.5, 1e-4, 1e-4], [2.0, 0.05, 0.05]),
                        x_scale=[0.01, 1e-4, 1e-4])
    g, tc, tf = (float(v) for v in sol.x)
    rel = float(np.sqrt(np.sum(sol.fun ** 2) / np.sum(np.abs(C) ** 2)))
    return {"gain": g, "delay": tc, "floor_delay": tf, "rms_residual": rel, "band_hz": [float(b) for b in band]}
