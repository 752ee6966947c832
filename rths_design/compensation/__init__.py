"""Compensation: inverse feedforward compensators, convex optimal design, discretization,
verification and export to the runtime's filter bundle.

Start from a fitted plant ``G(s) exp(-s tau)`` (a control.TransferFunction and
a delay in s, e.g. the ``tf`` and ``delay`` of a fit file read by
:meth:`rths_design.sysid.plant.DelayedPlant.load`):

>>> import control as ct
>>> from rths_design.compensation import design_inverse, discretize
>>> G = ct.tf([(2 * 3.14159 * 30) ** 2], [1, 2 * 0.7 * 2 * 3.14159 * 30, (2 * 3.14159 * 30) ** 2])
>>> C = design_inverse(G, 0.003, (0.0, 10.0), fs=1000.0, max_hf_gain_db=20.0)
>>> D = discretize(C, 1000.0, (0.0, 10.0))
>>> D.info["deviation"]["gain_db"] < 0.01
True

See ``docs/compensation.md``.
"""

from rths_design.compensation.convex import design_convex, design_convex_discrete, kautz_poles, laguerre_poles
from rths_design.compensation.discretize import METHODS, DiscreteCompensator, deviation, discretize
from rths_design.compensation.export import UNITS, compensator_bundle, filter_entry, write_compensator_bundle
from rths_design.compensation.interactive import PoleZeroEditor, auto_place
from rths_design.compensation.inverse import (
    DEFAULT_MAX_HF_GAIN_DB, check_gain_bound, compensated_frf, delay_compensator, design_inverse, far_poles,
    minimum_phase_inverse,
)
from rths_design.compensation.plant import as_plant, check_band
from rths_design.compensation.convex_loop import design_convex_loop
from rths_design.compensation.gate import (
    DEFAULT_HF_CEILING_DB, DEFAULT_TOLERANCE, CompensatorDesign, DesignPoint, design_compensator,
)
from rths_design.compensation.plot import plot_compensated, plot_front
from rths_design.compensation.tracking import blwn_command, loop_error, simulate_series, tracking_error
from rths_design.compensation.verify import (
    Compensator, Residuals, band_grid, hf_gain, measured_compensated_frf, residuals,
)

__all__ = [
    "as_plant", "check_band",
    "design_inverse", "minimum_phase_inverse", "delay_compensator", "far_poles", "compensated_frf",
    "check_gain_bound", "DEFAULT_MAX_HF_GAIN_DB",
    "design_convex", "design_convex_discrete", "laguerre_poles", "kautz_poles",
    "discretize", "deviation", "DiscreteCompensator", "METHODS",
    "Compensator", "Residuals", "residuals", "band_grid", "hf_gain", "measured_compensated_frf",
    "PoleZeroEditor", "auto_place",
    "filter_entry", "compensator_bundle", "write_compensator_bundle", "UNITS",
    "plot_compensated", "plot_front",
    "design_compensator", "CompensatorDesign", "DesignPoint", "DEFAULT_TOLERANCE", "DEFAULT_HF_CEILING_DB",
    "design_convex_loop", "blwn_command", "simulate_series", "tracking_error", "loop_error",
]
