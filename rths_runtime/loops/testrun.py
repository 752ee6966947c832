"""A whole test from its bundle: the rig it needs, the pre-run checks, the loop step of its realization.

:func:`run_test` checks the rig against the bundle, refuses a motion that
would not fit (:func:`~rths_runtime.loops.preflight.check_test_feasible`),
prepares the ground motion in the loop's time frames and runs the
realization's loop step through the one runner
(:func:`~rths_runtime.loops.runner.run_loop`) with the instability detector
of the bundle.  Every safety limit is the rig's interlock; the bundle's own
``limits.cart_stroke`` becomes the rig's (:func:`open_test_rig`).
"""

from __future__ import annotations

from dataclasses import asdict, is_dataclass

from rths_runtime.bundle.seal import FS_RTOL
from rths_runtime.bundle.testbundle import TestBundle
from rths_runtime.dsp.detector import InstabilityDetector
from rths_runtime.errors import TestError

from .playback import PlaybackStep, open_rig
from .preflight import R2_SETTLE, check_test_feasible, ground_from_displacement
from .realization1 import Realization1Step
from .realization2 import Realization2Step
from .runner import run_loop

__all__ = ["R2_SETTLE", "open_test_rig", "run_test"]


def open_test_rig(spec, bundle, seed=0, paced=False, **rig_kwargs):
    """Open the rig a test bundle needs (configuration checked, servo gains and limits from the bundle).

    Parameters
    ----------
    spec : str
        ``"twin[:CONFIG]"`` or ``"quanser[:CONFIG[:ID]]"``; CONFIG must be the
        bundle's configuration (default: the bundle's).
    bundle : TestBundle
        The test.
    seed : int
        Twin seed.
    paced : bool
        Twin: pace to the wall clock.
    **rig_kwargs
        Passed to :func:`rths_runtime.loops.playback.open_rig`; ``gains`` and
        ``limits`` (dicts) override the bundle's.  Without ``settle``,
        Realization 2 averages the accelerometer biases for
        :data:`R2_SETTLE` s (its drift filter needs the bias removed well);
        the other realizations keep the rig's default.

    Returns
    -------
    Rig
    """
    parts = spec.split(":") if isinstance(spec, str) else []
    if not parts or parts[0] not in ("twin", "quanser"):
        raise TestError(f"rig spec must be 'twin[:CONFIG]' or 'quanser[:CONFIG[:ID]]', got {spec!r}")
    config = parts[1] if len(parts) > 1 and parts[1] else bundle.configuration
    if config != bundle.configuration:
        raise TestError(f"rig configuration {config!r} does not match the bundle's Realization "
                        f"{bundle.realization}, which runs on {bundle.configuration!r}")
    spec = ":".join([parts[0], config] + parts[2:])
    gains = dict(bundle.rig_gains(), **(rig_kwargs.pop("gains", None) or {}))
    limits = rig_kwargs.pop("limits", None) or {}
    limits = dict(bundle.rig_limits(), **(asdict(limits) if is_dataclass(limits) else limits))
    if bundle.realization == 2:
        rig_kwargs.setdefault("settle", R2_SETTLE)
    return open_rig(spec, fs=bundle.fs, seed=seed, paced=paced, gains=gains or None, limits=limits or None,
                    **rig_kwargs)


def _num_time_lag(bundle):
    """s by which the recorded ``num_*`` signals lag the physical ones (0 when a compensator removed it)."""
    role = {1: "floor2_acc", 2: "floor1_acc"}.get(bundle.realization)
    if role is None or role in bundle.compensators:
        return 0.0
    return float(bundle.delays.get("sensor", 0.0))


def _check_rig(rig, bundle):
    if rig.config != bundle.configuration:
        raise TestError(f"rig configuration {rig.config!r} does not match the bundle's Realization "
                        f"{bundle.realization}, which runs on {bundle.configuration!r}")
    if abs(rig.fs - bundle.fs) > FS_RTOL * bundle.fs:
        raise TestError(f"{bundle.source}: made for {bundle.fs:g} Hz, the rig runs at {rig.fs:g} Hz")
    for key, value in bundle.rig_gains().items():
        if abs(getattr(rig.gains, key) - value) > 1e-12 * max(1.0, abs(value)):
            raise TestError(f"rig gain {key} = {getattr(rig.gains, key):.6g} differs from the bundle's {value:.6g}; "
                            f"open the rig with open_test_rig")
    for key, value in bundle.rig_limits().items():
        if getattr(rig.limits, key) > value:
            raise TestError(f"rig limit {key} = {getattr(rig.limits, key):.6g} is above the bundle's {value:.6g}; "
                            f"open the rig with open_test_rig")


class _Realization1Loop:
    """Realization 1 as a loop step: floor-2 acceleration in, table reference out."""

    channels = (("num_x1", "step.x1", "m"), ("num_v1", "step.v1", "m/s"), ("num_a1", "step.a1", "m/s^2"),
                ("num_Vs", "step.Vs", "N"), ("num_a2", "step.a2c", "m/s^2"), ("num_xg", "xg", "m"),
                ("num_ag", "ag", "m/s^2"), ("num_energy", "step.energy", "J"))
    #: the numerical floor 1's absolute acceleration is reported as the floor's peak
    peaks = (("floor1_acc", "step.a1"),)

    def __init__(self, bundle, x):
        fs = bundle.fs
        self.step = Realization1Step(bundle)
        self.x = x
        self.ag_lagged, self.xg_ahead = ground_from_displacement(x, fs, lag=bundle.delays["sensor"],
                                                                 lead=bundle.delays["actuator"])
        self.ag_ahead = ground_from_displacement(x, fs, lag=-bundle.delays["actuator"])[0]
        self.xg = self.ag = 0.0

    @property
    def energy(self):
        """J, of the numerical story after the last sample."""
        return self.step.energy

    def sample(self, k, s):
        """Table reference of sample ``k`` from the rig's reading ``s`` (the runner's protocol)."""
        self.xg = self.x[k]
        self.ag = self.ag_lagged[k]
        return (self.step.step(s.floor2_acc, self.ag, self.xg_ahead[k], self.ag_ahead[k]),)

    def summary(self, samples):
        """Nothing to add for ``samples`` samples."""
        return {}


class _Realization2Loop:
    """Realization 2 as a loop step: floor-1 acceleration and cart velocity in; table, cart and volts out."""

    channels = (("num_a1", "step.a1n", "m/s^2"), ("num_a1_mass", "step.a1m", "m/s^2"),
                ("num_a2", "step.a2", "m/s^2"), ("num_Vs", "step.Vs", "N"), ("num_force", "step.force", "N"),
                ("num_arel", "step.a_rel", "m/s^2"), ("num_vrel", "step.v_rel", "m/s"),
                ("num_xref", "step.x_ref", "m"), ("num_volts", "step.volts", "V"),
                ("num_energy", "step.energy", "J"), ("num_fcmd", "step.f_cmd", "N"),
                ("num_fcorr", "step.f_corr", "N"), ("num_fmeas", "step.f_meas", "N"))
    #: the numerical floor 2's absolute acceleration is reported as the floor's peak
    peaks = (("floor2_acc", "step.a2"),)

    def __init__(self, bundle, x):
        self.step = Realization2Step(bundle)
        self.x = x
        self.table = bundle.make_filter("table")

    @property
    def energy(self):
        """J, of the numerical story after the last sample."""
        return self.step.energy

    def sample(self, k, s):
        """Table, cart-1 reference and feed-forward of sample ``k`` from the rig's reading ``s``."""
        x_ref, volts = self.step.step(s.floor1_acc, s.cart1_vel, s.cart1_pos, s.cart1_acc)
        ref = self.x[k] if self.table is None else self.table.step(self.x[k])
        return ref, x_ref, 0.0, volts

    def summary(self, samples):
        """Nothing to add for ``samples`` samples."""
        return {}


def run_test(rig, bundle, xg, recorder=None, status=None, raise_on_trip=False, realtime=False, metadata=None):
    """Run a whole test (Realization 1, 2 or playback) on a rig and record everything.

    Parameters
    ----------
    rig : Rig
        Not started, in the bundle's configuration and rate (see
        :func:`open_test_rig`); always shut down before returning.
    bundle : TestBundle
        The test.
    xg : sequence of float
        Ground (table) displacement command, m, at ``bundle.fs``, starting at rest.
    recorder : str or os.PathLike, optional
        Record file: every rig channel plus the numerical signals (``num_*``).
    status : callable, optional
        Called with a one-line status every
        :data:`~rths_runtime.loops.runner.STATUS_PERIOD` s and at the end.
    raise_on_trip : bool
        Re-raise the :class:`~rths_runtime.errors.InterlockTrip` after recording.
    realtime : bool
        Ask for real-time scheduling (where the OS allows) during the loop.
    metadata : dict, optional
        Extra record-header metadata.

    Returns
    -------
    dict
        ``samples``, ``duration`` (s), ``realization``, ``peaks`` (absolute,
        SI), ``overruns``, ``max_compute`` (s), ``tripped``, ``reason``,
        ``detector_rate`` (1/s), ``events``, ``record``, ``realtime``
        (and ``max_tracking_error``, m, for playback).
    """
    if not isinstance(bundle, TestBundle):
        raise TestError(f"bundle must be a TestBundle (load_test_bundle), got {type(bundle).__name__}")
    _check_rig(rig, bundle)
    if rig.started:
        raise TestError("run_test: the rig is already started; give a fresh rig")
    try:
        x = [float(v) for v in xg]
    except (TypeError, ValueError) as exc:
        raise TestError(f"motion: the table command must be numbers (m): {exc}") from exc
    plan = check_test_feasible(bundle, x, rig.limits, settle=rig.settle)
    if abs(x[0]) > 1e-5:
        raise TestError(f"motion: the table command starts at {1e3 * x[0]:.3g} mm; it must start at rest at 0")
    r = bundle.realization
    detector = None
    if r == 0:
        step = PlaybackStep(x, table_filter=bundle.make_filter("table"))
    else:
        step = _Realization1Loop(bundle, x) if r == 1 else _Realization2Loop(bundle, x)
        detector = InstabilityDetector(bundle.fs, **bundle.detector)
    meta = {"test": {"bundle": bundle.source, "realization": r, "bundle_sha256": bundle.document["sha256"],
                     "delays": bundle.delays, "parameters": bundle.parameters, "num_time_lag": _num_time_lag(bundle),
                     "provenance": bundle.provenance}}
    if plan.get("preflight") is not None:
        meta["preflight"] = plan["preflight"].as_dict()
    meta.update(metadata or {})
    return run_loop(rig, step, len(x), section="test", recorder=recorder, metadata=meta, status=status,
                    raise_on_trip=raise_on_trip, realtime=realtime, detector=detector,
                    reference_energy=plan["reference"]["energy"] if r else None,
                    summary={"realization": r, "detector_rate": None,
                             "preflight": plan["preflight"].as_dict() if plan.get("preflight") else None})
