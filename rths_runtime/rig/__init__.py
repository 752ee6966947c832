"""The Shake Table II + AMD-2 rig above the card, in SI units.

Modules: :mod:`.constants` (the rig's nominal facts and the rig layer's
parameters), :mod:`.servo` (inner-loop gain design), :mod:`.interlocks` (trip
limits and the trip sequence), :mod:`.drive` (the cart drive-voltage law) and
:mod:`.rig` (:class:`Rig`, :class:`Sample`).  Everything public is re-exported
here, so ``from rths_runtime import rig; rig.TABLE_STROKE`` and ``rig.Rig`` work.
"""

from rths_runtime.errors import RigError

from . import constants
from .constants import *  # noqa: F401,F403  (the rig's facts, listed in constants.__all__)
from .drive import V_SMOOTH, drive_force, drive_voltage
from .interlocks import TripLimits
from .rig import Rig, Sample
from .servo import Gains, design_cart_gains, design_table_gains, second_order_from_overshoot

__all__ = constants.__all__ + [
    "RigError", "TripLimits", "Gains", "Sample", "Rig",
    "design_table_gains", "design_cart_gains", "second_order_from_overshoot",
    "drive_voltage", "drive_force", "V_SMOOTH",
]
