"""RTHS loop models, exact delay margins, spectra, robustness and certificates.

Every function uses the characteristic equation ``det(I + L(s) e^{-s tau}) = 0``
for an open loop ``L`` under negative unity feedback through a delay ``tau``
(discrete time: ``det(I + L(z) z^-d) = 0``, ``d`` in samples).
"""

from rths_design.stability.crossings import crossing_frequencies
from rths_design.stability.margin import (CROSSING_DTYPE, Crossing, DelayMargin, delay_margin,
                                          delay_margin_tf, stability_intervals)
from rths_design.stability.discrete import (DiscreteDelayMargin, discrete_delay_margin,
                                            sample_loop)
from rths_design.stability.psi import PSI_CLASSES, PsiResult, psi, psi_from_margin
from rths_design.stability.spectrum import (DelaySystem, rightmost_roots,
                                            spectral_abscissa)
from rths_design.stability.twodelay import (TwoDelayMap, crossing_curves,
                                            plot_two_delay_map, two_delay_map)
from rths_design.stability.structure import Stories, reference_frf
from rths_design.stability.parts import DELAY_NAMES, cart_servo_tracking, continuous_equivalent
from rths_design.stability.loops import RTHSLoop, realization1, realization2
from rths_design.stability.driveloop import CartPlant, DriveLoop
from rths_design.stability.feasibility import CartDemand, cart_demand
from rths_design.stability.uncertainty import (R2_PARAMETERS, Realization2Headroom,
                                               WorstCase, worst_case)
from rths_design.stability.lmi import Certificate, certified_delay, lmi_feasible
from rths_design.stability.loopfile import LOOP_SCHEMA, LoopSpec, load_loop

__all__ = ["CROSSING_DTYPE", "Crossing", "DelayMargin", "crossing_frequencies",
           "delay_margin", "delay_margin_tf", "stability_intervals", "DiscreteDelayMargin",
           "discrete_delay_margin", "sample_loop", "PSI_CLASSES", "PsiResult", "psi",
           "psi_from_margin", "DelaySystem", "rightmost_roots", "spectral_abscissa",
           "TwoDelayMap", "crossing_curves", "plot_two_delay_map", "two_delay_map",
           "DELAY_NAMES", "RTHSLoop", "Stories", "cart_servo_tracking",
           "continuous_equivalent", "realization1", "realization2", "reference_frf",
           "CartPlant", "DriveLoop", "CartDemand", "cart_demand",
           "R2_PARAMETERS", "Realization2Headroom", "WorstCase", "worst_case", "Certificate",
           "certified_delay", "lmi_feasible", "LOOP_SCHEMA", "LoopSpec", "load_loop"]
