"""The twin's own truth, for rehearsals and comparisons only: never an input to a design for a rig.

The design modules (``rths_design`` outside ``workflows/``, ``lab.py`` and
``compensation/twin_check.py``) take every physical number explicitly,
identified from a record or given by the user (tests/test_layers.py checks that
none of them imports :mod:`rths_runtime.twin`).  What the demo, the notebooks
and the tests need of the twin lives here, labelled as the twin's:

* :func:`weigh`: what a lab's scale reads on a twin unit (the masses a lab
  weighs and gives to ``rths bundle --floor-mass --cart-mass``), rounded to
  the scale's resolution;
* :func:`twin_structure`: the unit's reference building and floor-1 mass
  budget, the truth an identified building is compared with;
* :func:`twin_cart_plant`: the unit's floor 1 and cart drive as
  :class:`~rths_design.stability.CartPlant`, the truth an identified drive
  loop model is compared with;
* :func:`twin_realization2_headroom`: the nominal twin's Realization 2
  headroom objective of the uncertainty study (its benchmark).
"""

from __future__ import annotations

import functools

__all__ = ["SCALE_RESOLUTION", "weigh", "twin_structure", "twin_cart_plant", "twin_realization2_headroom"]

#: Resolution of the lab scale :func:`weigh` imitates (kg): a kitchen scale reads grams.
SCALE_RESOLUTION = 1e-3


def _params(params):
    from rths_runtime.twin.params import TwinParams

    return TwinParams() if params is None else params


def weigh(params=None, resolution=SCALE_RESOLUTION):
    """The masses a lab weighs on a twin unit, as its scale reads them (kg).

    Parameters
    ----------
    params : rths_runtime.twin.params.TwinParams, optional
        The unit (a varied unit's ``TwinCard(...).params``); default the
        nominal twin.
    resolution : float
        Scale resolution (kg); readings are rounded to it.

    Returns
    -------
    dict
        ``floor``: floor 1 of the ``bottom`` configuration without the cart
        (plate and any added mass; ``rths bundle --floor-mass``), ``cart``:
        the AMD-2 cart with its weights (``--cart-mass``, ``rths cart
        --mass``), ``base``: the upper unit's base plate.
    """
    p = _params(params)

    def read(kg):
        return round(round(float(kg) / resolution) * resolution, 9)

    return {"floor": read(p.plate_mass + p.added_mass), "cart": read(p.cart_mass), "base": read(p.base_mass)}


@functools.lru_cache(maxsize=1)
def _nominal_structure():
    return _structure(_params(None))


def _structure(p):
    from rths_design.stability import Stories

    m1 = p.plate_mass + p.cart_mass + p.base_mass
    m2 = p.plate_mass + p.cart_mass
    return Stories((m1, m2), (p.k1, p.k2), (p.c1, p.c2)), {"plate": p.plate_mass, "cart": p.cart_mass,
                                                           "base": p.base_mass}


def twin_structure(params=None):
    """The twin's two-story reference structure and its floor-1 mass budget (the twin's truth).

    Parameters
    ----------
    params : rths_runtime.twin.params.TwinParams, optional
        The unit; default the nominal twin (cached: do not mutate the budget).

    Returns
    -------
    stories : Stories
        The ``full`` configuration (``m1 = plate + cart + base``, ``m2 =
        plate + cart``, the twin's story stiffness and dashpots).
    masses : dict
        ``plate`` floor plate, ``cart`` AMD-2 cart (``m_AMD``), ``base``
        upper unit's base plate (the ``dm`` missing in Realization 2), kg.
    """
    return _nominal_structure() if params is None else _structure(params)


def twin_cart_plant(params=None):
    """The twin ``bottom`` configuration's floor 1 and cart drive (the twin's truth).

    Parameters
    ----------
    params : rths_runtime.twin.params.TwinParams, optional
        The unit; default the nominal twin.

    Returns
    -------
    CartPlant
    """
    from rths_design.stability import CartPlant
    from rths_runtime import rig

    p = _params(params)
    return CartPlant(p.plate_mass + p.added_mass, p.cart_mass, p.k1, p.c1, p.cart_force_per_volt,
                     p.cart_viscous + p.cart_force_per_volt * p.cart_emf_per_speed,
                     p.accel_bandwidth[1], p.accel_zeta[1], rig.VELOCITY_FILTER_HZ,
                     cart_sensor_hz=p.cart_accel_bandwidth[0], cart_sensor_zeta=p.cart_accel_zeta[0],
                     sensor_gain=p.accel_gain[1])


def twin_realization2_headroom():
    """The nominal twin's Realization 2 headroom objective (ideal cart and sensor, no delay).

    Returns
    -------
    Realization2Headroom
        Picklable; :func:`rths_design.stability.worst_case` evaluates it.
    """
    from rths_design.stability import Realization2Headroom

    stories, budget = twin_structure()
    return Realization2Headroom(stories, rig_floor_mass=budget["plate"] + budget["cart"], cart_mass=budget["cart"])
