"""System identification: excitation, FRF estimation with error bounds,
rational fits with delay and their order selection, modal and shear-building
models, cart drive.

Modules: ``frf`` (the FRF container), ``frf_estimation`` (its estimators),
``fit`` (rational fits with delay), ``plant`` (the delayed rational plant a
fit produces), ``orders`` (order selection), ``modal``,
``building``, ``cart``, ``multisine``, ``excitation`` (BLWN).  See
docs/sysid.md.  Names are imported lazily (PEP 562) so
``import rths_design.sysid.excitation`` does not pull in the fitters.
"""

import importlib

_WHERE = {
    "FRF": "frf", "FRFEstimator": "frf_estimation", "estimate_frf": "frf_estimation",
    "frf_from_record": "frf_estimation", "effective_averages": "frf_estimation",
    "default_nperseg": "frf_estimation", "ESTIMATORS": "frf_estimation", "METHODS": "frf_estimation",
    "DelayedPlant": "plant", "write_fits": "plant",
    "RationalFit": "fit", "fit_frf": "fit", "scan_orders": "orders",
    "Mode": "modal", "ModalFit": "modal", "identify_modes": "modal", "peak_picking": "modal",
    "merge_frfs": "modal",
    "ShearBuilding": "building", "ShearBuildingFit": "building", "story_matrix": "building",
    "CartDriveFit": "cart", "CartDriveModel": "cart", "cart_drive_test_signal": "cart", "identify_drive": "cart",
    "FLOOR_ACCEL_DELAY": "cart",
    "Excitation": "multisine", "multisine": "multisine", "swept_sine": "multisine", "check_limits": "multisine",
}

__all__ = list(_WHERE)


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
