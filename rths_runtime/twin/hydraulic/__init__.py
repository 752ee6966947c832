"""A servo-hydraulic actuator with a stiff specimen, behind the :class:`~rths_runtime.card.Card` calls.

The second actuator class of the project: the control plant of the RTHS
benchmark problem of Silva, Gomez, Maghareh, Dyke and Spencer, "Benchmark
control problem for real-time hybrid simulation", Mechanical Systems and
Signal Processing 134 (2020) (below: *the paper*).  Its physics differ from
the Shake Table II twin (:class:`~rths_runtime.twin.card.TwinCard`): a
servo-valve, an actuator whose natural velocity feedback couples it to the
specimen (control-structure interaction), a real pole near 6 Hz, a lightly
damped pair near 60 Hz, about 25 ms of low-frequency lag.

Plant (paper Section 3, Eqs. 21-22, Table 2)
--------------------------------------------
Blocks: servo-valve ``a1b0 / (s^2 + b1 s + b2)``, actuator ``1 / (s + a3)``,
specimen ``1 / (me s^2 + ce s + ke)``, natural-velocity feedback ``a2 s``
subtracted at the actuator's input, and a unity inner displacement loop::

    q'' + b1 q' + b2 q = a1b0 (r - x)        servo-valve, driven by the inner-loop error
    f' + a3 f = q - a2 x'                    actuator force, with the natural velocity feedback
    me x'' + ce x' + ke x = f                specimen (mass, damping, stiffness)

``r`` is the desired (commanded) displacement, ``x`` the actuator's, ``f``
the force the actuator applies to the specimen (what a load cell between them
reads: ``me x'' + ce x' + ke x``).  The command-to-displacement plant is
``GP(s) = B0 / (A5 s^5 + ... + A0)`` (:func:`coefficients`), its DC gain
``a1b0 / (ke a3 b2 + a1b0)`` (0.982 with the nominal parameters).

:class:`HydraulicParams` holds the paper's nominal values.  The benchmark's
public MATLAB package multiplies ``GP`` by 1.0261 (not in the paper):
``gain=PACKAGE_GAIN`` reproduces it (it scales the command at the plant's
input, so displacement and force scale together); the default is the
paper's plant, ``gain=1``.  :meth:`HydraulicParams.perturbed` draws the
paper's perturbed plants (``a3``, ``b1``, ``b2``, ``ke`` normal around the
nominal with the std. devs. of Table 2, :data:`STD_DEV`).

The simulated card
------------------
:class:`HydraulicCard` follows the conventions of the table twin's card:

* Channels: AO0 is the displacement command, AI0 the displacement
  transducer, AI1 the load cell; other AI channels read 0 V, encoders 0
  counts and digital inputs 0 (nothing is wired to them).  Digital outputs are
  accepted and only kept (the card has no amplifier-enable line).
* Converters (paper Section 3.4): 18-bit D/A and A/D over +/- 3.8 V
  (:data:`RANGE_V`).  A write outside the range is a :class:`CardError` (the
  card contract); a reading saturates at the rails.
* **Command convention**: the AO0 voltage is the desired displacement
  through the displacement sensor's gain, ``r = DISPLACEMENT_M_PER_V * V``
  (7.89 mm/V), so a volt commanded and a volt measured on AI0 mean the same
  displacement.  AI0 reads ``x / DISPLACEMENT_M_PER_V``, AI1
  ``f / FORCE_N_PER_V`` (1096 N/V), each plus white noise of ``noise_v`` V RMS
  (0.002 V by default, seeded), then quantized.  The force channel saturates
  at 3.8 V x 1096 N/V = 4165 N, below the actuator's 8900 N capacity.
* Timing: twin time starts at 0 and advances by ``T = 1/fs`` in each
  :meth:`HydraulicCard.read_sample` (4096 Hz by default, the benchmark's rate);
  the plant is advanced by its exact zero-order-hold discretization over the
  period (:func:`discretize`).  With ``latency=1`` (the default, as the table
  twin) the AO value written after the read of sample ``k`` is latched at tick
  ``k + 1`` and acts over ``[t_{k+1}, t_{k+2})``.  With ``latency=0`` it acts at
  once, over ``[t_k, t_{k+1})``: a controller that takes no time, the timing
  of the benchmark's published simulation.
* Watchdog: as the table twin (twin time from the last start/reload, writes
  refused with ``WATCHDOG_EXPIRED_CODE`` once expired, until
  ``watchdog_clear``), at sample resolution: the expiration outputs act from
  the first tick at or after the deadline.

The channel map, the converters' range and the actuator's limits (paper
Section 3.4: force :data:`FORCE_LIMIT`, stroke :data:`STROKE`, velocity
:data:`VELOCITY_LIMIT`) are the rig layer's facts
(:mod:`rths_runtime.rig.hydraulic`, re-exported here); the rig enforces the
limits, the card does not.  Unlike the rest of
:mod:`rths_runtime`, this package uses numpy and scipy.
"""

from . import plant as _plant
from .card import HydraulicCard
from .plant import *  # noqa: F401,F403 - the plant's public names, listed once in plant.__all__

__all__ = ["HydraulicCard", *_plant.__all__]
