"""Beyond the paper: Realization 2 with a numerical top of several stories (the high-rise extension).

Step 8 of the demo.  A :data:`HIGHRISE_STORIES`-story shear building whose
bottom story is the identified physical one and whose upper stories repeat
the identified story 2 (:func:`highrise_building`): its modes, the exact
delay margin of the Realization 2 loop with the identified floor-1 sensor,
and the cart stroke and voltage that decide the largest feasible scale of
each earthquake (the stroke check), beside the two-story building's.
"""

from __future__ import annotations

import numpy as np

from rths_design.workflows.common import ACTUATOR_LATENCY
from rths_design.workflows.stability import demo_motions, feasibility_rows

__all__ = ["HIGHRISE_STORIES", "highrise_building", "step_highrise"]

#: Stories of the beyond-the-paper building: the physical bottom story plus numerical copies of story 2.
HIGHRISE_STORIES = 6


def highrise_building(building, n=HIGHRISE_STORIES):
    """An ``n``-story shear building: ``building``'s story 1, then ``n - 1`` copies of its story 2.

    Parameters
    ----------
    building : ShearBuilding
        The identified two-story building.
    n : int
        Stories.

    Returns
    -------
    ShearBuilding
    """
    from rths_design.sysid.building import ShearBuilding

    m, k, c = (np.asarray(v, float) for v in (building.masses, building.stiffness, building.damping))
    return ShearBuilding(np.r_[m[0], np.full(n - 1, m[1])], np.r_[k[0], np.full(n - 1, k[1])],
                         np.r_[c[0], np.full(n - 1, c[1])])


def step_highrise(ctx):
    """Step 8: Realization 2 with a numerical top of several stories (the paper's high-rise extension).

    A ``HIGHRISE_STORIES``-story shear building whose bottom story is the
    identified physical one and whose upper stories repeat the identified
    story 2: its modes, the exact delay margin of the Realization 2 loop with
    the identified sensor, and the cart stroke and voltage that decide the
    largest feasible scale of each earthquake (the stroke check).

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps (building, fits).

    Returns
    -------
    section : dict
        Its summary section.
    figures : dict
        Figure name -> file name under ``ctx.out`` (none).
    """
    from rths_design.stability import psi, realization2
    from rths_design.workflows.twin_truth import weigh

    w = weigh()  # the demo's weighed floor plate and cart (the nominal twin's, as a scale reads them)
    b = ctx.results["building"]
    n = HIGHRISE_STORIES
    tall = highrise_building(b, n)
    H_1 = ctx.results["fits"]["floor1_acc"]
    loops = {}
    rows = []
    for label, structure in (("two-story (the paper)", b), (f"{n}-story", tall)):
        loop = realization2(structure, cart=1.0, sensor=H_1.tf, delays={"actuator": ACTUATOR_LATENCY,
                                                                        "sensor": H_1.delay}, cart_mode="force",
                            rig_floor_mass=w["floor"] + w["cart"], cart_mass=w["cart"])
        loops[label] = loop
        margin = loop.margin()
        feas = feasibility_rows(demo_motions(ctx.motions_dir, ctx.results.get("motion"), ctx.quick), loop)
        modes = structure.modes()
        rows.append({"building": label, "stories": len(structure.masses),
                     "modes_hz": [float(f) for f in modes["freq_hz"]][:4],
                     "margin_ms": 1e3 * margin.tau, "psi": psi(margin.tau) if margin.tau > 0 else None,
                     "neutral": bool(margin.neutral), "gain_inf": float(margin.gain_inf),
                     "feasibility": feas})
        freqs = ", ".join(f"{f:.2f}" for f in rows[-1]["modes_hz"])
        scales = ", ".join(f"{r['max_scale']:.3g}" for r in feas)
        ctx.log(f"  {label}: margin {1e3 * margin.tau:.2f} ms, first modes {freqs} Hz; largest scales {scales}")
    table_rows = []
    for r in rows:
        for f in r["feasibility"]:
            table_rows.append([r["building"], f["motion"], f["table_max_scale"], f["cart_max_scale"],
                               f["max_scale"], "cart" if f["cart_max_scale"] < f["table_max_scale"] else "table"])
    section = {
        "buildings": rows,
        "tables": [
            {"title": "Realization 2 with a numerical top: margins (identified floor-1 sensor, "
                      "uncompensated)",
             "columns": ["building", "stories", "first modes (Hz)", "delay margin (ms)", "|L(j inf)|"],
             "rows": [[r["building"], r["stories"], ", ".join(f"{f:.2f}" for f in r["modes_hz"]),
                       r["margin_ms"], r["gain_inf"]] for r in rows]},
            {"title": "The stroke check: largest feasible scale per earthquake",
             "columns": ["building", "motion", "table limit", "cart limit", "feasible scale", "binding"],
             "rows": table_rows},
        ],
    }
    return section, {}
