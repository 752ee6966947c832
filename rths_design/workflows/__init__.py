"""The project's workflows on the twin or the rig: each step a function that returns what it computed.

Modules, in the order the demo runs them (:mod:`rths_design.workflows.demo`,
``rths demo``):

* :mod:`~rths_design.workflows.identification`: BLWN on ``full`` and ``top``,
  modes, the shear-building model;
* :mod:`~rths_design.workflows.earthquake`: an earthquake on the full
  structure, the reference of the realizations;
* :mod:`~rths_design.workflows.compensation`: table, accelerometers and cart
  identified and compensated, measured;
* :mod:`~rths_design.workflows.stability`: margins, PSI, delay maps and
  earthquake feasibility of both realizations;
* :mod:`~rths_design.workflows.realization1`,
  :mod:`~rths_design.workflows.realization2`: the hybrid tests against the
  full test;
* :mod:`~rths_design.workflows.highrise`: Realization 2 with a taller
  numerical top;
* :mod:`~rths_design.workflows.common`: what they share;
* :mod:`~rths_design.workflows.campaign` (steps in
  :mod:`~rths_design.workflows.campaign_steps`): ``rths campaign``, the documented
  commands end to end with a state file, pausing where the lab acts;
* :mod:`~rths_design.workflows.twin_truth`: the twin's own truth (its structure, cart plant and the
  masses a lab would weigh on it), for rehearsals and comparisons only.

Names are imported lazily (PEP 562), so importing one workflow does not load
the others.
"""

import importlib

_WHERE = {
    "run_demo": "demo", "STEPS": "demo", "Step": "demo", "DemoContext": "demo", "summary_jsonable": "demo",
    "identify_twin": "identification", "identify_modes": "identification", "fit_building": "identification",
    "pick_motion": "earthquake", "play_earthquake": "earthquake", "compare_to_reference": "earthquake",
    "compensate_twin": "compensation", "stability_loops": "stability", "loop_summary": "stability",
    "feasibility_rows": "stability", "realization1_bundle": "realization1", "realization2_design": "realization2",
    "onset_check": "realization2", "highrise_building": "highrise",
}

__all__ = list(_WHERE)


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
