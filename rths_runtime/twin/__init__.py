"""The simulated twin of the Shake Table II + AMD-2 rig behind the card interface.

``TwinCard`` answers the :class:`rths_runtime.card.Card` calls from a physics
model (table stage, shear-building stories, AMD-2 carts, accelerometers, DAQ
conversions); ``TwinParams`` holds its physical parameters.  See
``docs/twin.md``.  Unlike the rest of :mod:`rths_runtime`, this package uses
numpy.
"""

from ..errors import TwinError
from .card import PathDelay, TwinCard
from .faults import KINDS as FAULT_KINDS
from .params import TwinParams
from .structure import Modes, Structure

__all__ = ["TwinCard", "PathDelay", "TwinParams", "TwinError", "Structure", "Modes", "FAULT_KINDS"]
