"""Per-sample signal processing on plain floats (standard library only).

:mod:`.sos` (second-order sections, :class:`SosFilter`), :mod:`.statespace`
(:class:`DiscreteModel`, a discrete state-space model with named prediction
rows), :mod:`.detector` (:class:`InstabilityDetector`) and :mod:`.unroll`
(the straight-line form of a step written with these blocks).  Everything
public is re-exported here.
"""

from .detector import DETECTOR_DEFAULTS, InstabilityDetector
from .sos import FilterError, SosFilter
from .statespace import DiscreteModel, row_value
from .unroll import UnrollError, unroll

__all__ = ["FilterError", "SosFilter", "DiscreteModel", "row_value", "DETECTOR_DEFAULTS", "InstabilityDetector",
           "UnrollError", "unroll"]
