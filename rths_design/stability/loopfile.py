"""Read a loop description (``LOOP.json``) into an RTHS loop model.

Schema ``"rths.loop/1"`` (all quantities SI; file paths relative to the
LOOP.json's folder)::

    {
      "schema": "rths.loop/1",
      "realization": 2,                      # 1, 2, or "open_loop"
      "structure": "building.json" | {"masses": [...], "stiffness": [...],
                                      "damping": [...]},   # identified; required
      "top": {...},                          # R2 only: numerical top stories
      "rig_floor_mass": 2.503,               # R2 (required): floor 1 on the rig incl. cart, kg, weighed
      "cart_mass": 0.65,                     # R2 (required): m_AMD, kg, weighed
      "mass_correction": "dm",               # R2: "dm", "paper", "none" or kg
      "cart_mode": "force",                  # R2: "force" (runtime) or "position"
      "actuator": PART, "sensor": PART, "compensator": PART,
      "mass_compensator": PART,              # R2: mass-path compensator (default compensator)
      "delays": {"sensor": 0.001, "actuator": 0.0, "computation": 0.001},
      "open_loop": {"num": [...], "den": [...]},   # realization "open_loop" only
      "uncertainty": {"ranges": {"k1": [420, 500], "sensor": [0, 0.002]},
                      "grid": 3, "samples": 200},
      "tau_max": 1.0
    }

``PART`` is a number, ``{"num": [...], "den": [...], "dt": 0.001}`` (``dt``
optional, discrete if given), ``{"fit": "fit.json", "output": "cart1_pos"}``
(a :mod:`rths_design.sysid` fit; its fitted delay is added to the named delay
of the part's role: ``actuator`` or ``sensor``), or ``{"bundle":
"bundle.json", "filter": "name"}`` (an exported discrete compensator).  The
actuator is the table in Realization 1 and the cart in Realization 2.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import control as ct
import numpy as np

from rths_design.errors import InputError
from rths_design.stability.loops import RTHSLoop, realization1, realization2
from rths_design.stability.parts import DELAY_NAMES
from rths_design.stability.structure import Stories
from rths_design.sysid._document import read_json

__all__ = ["LOOP_SCHEMA", "LoopSpec", "load_loop"]

LOOP_SCHEMA = "rths.loop/1"
_KEYS = {"schema", "realization", "structure", "top", "rig_floor_mass", "cart_mass",
         "mass_correction", "actuator", "sensor", "compensator", "mass_compensator",
         "cart_mode", "delays", "open_loop",
         "uncertainty", "tau_max", "name"}


@dataclass
class LoopSpec:
    """A loaded loop description.

    Attributes
    ----------
    loop : RTHSLoop or None
        The RTHS loop (None for a generic open loop).
    build : dict
        Keyword arguments the loop was built with (``structure`` included),
        for perturbation studies.
    open_loop : control.StateSpace
        Open loop broken at the delay.
    delays : dict
        Named delays present (s).
    uncertainty : dict
        The ``uncertainty`` section (possibly empty).
    tau_max : float or None
        End of the scanned delay axis (s).
    source : str
        The file.
    """

    loop: RTHSLoop | None
    open_loop: ct.StateSpace
    delays: dict
    uncertainty: dict = field(default_factory=dict)
    tau_max: float | None = None
    source: str = ""
    build: dict = field(default_factory=dict)


def _number(source, where, value, lo=None, lo_open=False):
    # JSON true is not a number (not a delay of 1 s); text is not either
    from rths_runtime.validate import ValidationError, finite

    try:
        return finite(value, where, lo=lo, lo_open=lo_open, source=source)
    except ValidationError as exc:
        raise InputError(str(exc)) from None


def _structure(source, base: Path, value, where):
    if value is None:
        return None
    if value == "twin":
        raise InputError(f"{source}: {where} 'twin' is not a design input (the twin is a rehearsal of the rig): "
                         "give the identified building file (rths building) or its masses, stiffness, damping")
    if isinstance(value, str):
        from rths_design.sysid.building import ShearBuilding
        b = ShearBuilding.from_json(base / value)
        return Stories(tuple(b.masses), tuple(b.stiffness), tuple(b.damping))
    if isinstance(value, dict):
        try:
            return Stories(tuple(value["masses"]), tuple(value["stiffness"]),
                           tuple(value["damping"]))
        except KeyError as exc:
            raise InputError(f"{source}: {where} needs masses, stiffness, damping "
                             f"(missing {exc})") from None
        except InputError as exc:
            raise InputError(f"{source}: {where}: {exc}") from None
    raise InputError(f"{source}: {where} must be a building file name or an object")


def _part(source, base: Path, value, where):
    """(LTI or number, extra delay in s) of one loop part."""
    if value is None:
        return None, 0.0
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return _number(source, where, value), 0.0
    if not isinstance(value, dict):
        raise InputError(f"{source}: {where} must be a number or an object")
    if "num" in value:
        if not isinstance(value["num"], list) or not isinstance(value.get("den", [1.0]), list) or not value["num"]:
            raise InputError(f"{source}: {where}.num/den: expected lists of numbers, found "
                             f"{type(value['num']).__name__}/{type(value.get('den', [])).__name__}")
        num = [_number(source, f"{where}.num", v) for v in value["num"]]
        den = [_number(source, f"{where}.den", v) for v in value.get("den", [1.0])]
        if not any(den):
            raise InputError(f"{source}: {where}.den is zero")
        if len(num) > len(den):
            raise InputError(f"{source}: {where} is improper (numerator degree > denominator)")
        dt = value.get("dt")
        return (ct.tf(num, den, _number(source, f"{where}.dt", dt, lo=0.0, lo_open=True)) if dt else
                ct.tf(num, den)), 0.0
    if "fit" in value:
        from rths_design.sysid.plant import DelayedPlant
        fit = DelayedPlant.load(base / value["fit"], value.get("output"))
        return fit.tf, float(fit.delay)
    if "bundle" in value:
        from rths_runtime.bundle import load_bundle
        bundle = load_bundle(base / value["bundle"])
        name = value.get("filter")
        if name is None:
            if len(bundle.filters) != 1:
                raise InputError(f"{source}: {where} needs 'filter' (the bundle holds "
                                 f"{', '.join(sorted(bundle.filters))})")
            name = next(iter(bundle.filters))
        if name not in bundle.filters:
            raise InputError(f"{source}: {where}: no filter {name!r} in {value['bundle']}")
        return _sos_to_tf(bundle.filters[name].sos, 1.0 / bundle.fs), 0.0
    raise InputError(f"{source}: {where} must have num/den, fit or bundle")


def _sos_to_tf(sos, dt):
    import scipy.signal as sig
    b, a = sig.sos2tf(np.asarray(sos, float))
    return ct.tf(b, a, dt)


def load_loop(path) -> LoopSpec:
    """Read a LOOP.json file.

    Parameters
    ----------
    path : str or Path
        The loop description.

    Returns
    -------
    LoopSpec

    Raises
    ------
    InputError
        Unreadable file, unknown keys, bad values; the message names the file
        and the key.
    """
    path = Path(path)
    source = str(path)
    doc, _ = read_json(path, "loop description")
    if not isinstance(doc, dict):
        raise InputError(f"{source}: a loop description must be a JSON object")
    if doc.get("schema", LOOP_SCHEMA) != LOOP_SCHEMA:
        raise InputError(f"{source}: unknown schema {doc.get('schema')!r} "
                         f"(expected {LOOP_SCHEMA!r})")
    unknown = set(doc) - _KEYS
    if unknown:
        raise InputError(f"{source}: unknown key(s) {', '.join(sorted(unknown))}")
    base = path.parent
    delays = {}
    for name, value in (doc.get("delays") or {}).items():
        if name not in DELAY_NAMES:
            raise InputError(f"{source}: unknown delay name {name!r} (known: "
                             f"{', '.join(DELAY_NAMES)})")
        delays[name] = _number(source, f"delays.{name}", value, lo=0.0)
    tau_max = doc.get("tau_max")
    tau_max = None if tau_max is None else _number(source, "tau_max", tau_max, lo=0.0, lo_open=True)
    unc = doc.get("uncertainty") or {}
    if not isinstance(unc, dict):
        raise InputError(f"{source}: uncertainty must be an object")
    realization = doc.get("realization", 2)
    if realization == "open_loop":
        if "open_loop" not in doc:
            raise InputError(f"{source}: realization 'open_loop' needs an 'open_loop' part")
        L, _ = _part(source, base, doc["open_loop"], "open_loop")
        if not isinstance(L, (ct.TransferFunction, ct.StateSpace)):
            L = ct.tf([L], [1.0])
        return LoopSpec(None, ct.ss(L), delays, unc, tau_max, source)
    if isinstance(realization, bool) or realization not in (1, 2):  # JSON true is not Realization 1
        raise InputError(f"{source}: realization must be 1, 2 or 'open_loop', got {realization!r}")
    structure = _structure(source, base, doc.get("structure"), "structure")
    act, act_delay = _part(source, base, doc.get("actuator"), "actuator")
    sen, sen_delay = _part(source, base, doc.get("sensor"), "sensor")
    comp, _ = _part(source, base, doc.get("compensator"), "compensator")
    if act_delay:
        delays["actuator"] = delays.get("actuator", 0.0) + act_delay
    if sen_delay:
        delays["sensor"] = delays.get("sensor", 0.0) + sen_delay
    try:
        if realization == 1:
            build = dict(table=act, sensor=sen, compensator=comp, delays=delays)
            loop = realization1(structure, **build)
        else:
            top = _structure(source, base, doc.get("top"), "top")
            build = {k: _number(source, k, doc[k], lo=0.0, lo_open=True) for k in ("rig_floor_mass", "cart_mass")
                     if doc.get(k) is not None}
            mcomp, _ = _part(source, base, doc.get("mass_compensator"), "mass_compensator")
            build.update(cart=act, sensor=sen, compensator=comp, mass_compensator=mcomp,
                         delays=delays, mass_correction=doc.get("mass_correction", "dm"),
                         cart_mode=doc.get("cart_mode", "force"), top=top)
            loop = realization2(structure, **build)
    except InputError as exc:
        raise InputError(f"{source}: {exc}") from None
    build["structure"] = structure
    return LoopSpec(loop, loop.open_loop(), delays, unc, tau_max, source, build)
