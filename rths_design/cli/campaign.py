"""``rths campaign``: the lab workflow (docs/workflow.md) end to end, pausing where the lab must act.

``rths campaign --rig twin|quanser[:ID] -o DIR [--variation V] [--seed N] [--quick] [--motion PATH ...]
[--top-mass KG] [--floor-mass KG] [--cart-mass KG] [--until STEP] [--json]``
runs the documented commands one after the other (:mod:`rths_design.workflows.campaign`),
each writing the files the single command writes into DIR, and records
every step in ``DIR/campaign.json``.  Before a step that needs the lab (another
configuration on the table, a cart to unlock, a mass to weigh) it prints one
instruction and exits 0 with the state ``paused``; rerunning the same command
resumes there and skips the steps whose files are unchanged.  On the twin
(``--rig twin``, one unit: ``--variation`` and ``--seed``) it runs through.

Exit codes: 0 done, paused or stopped (``--until``); 2 bad input, a step's
error, or a hybrid run refused by its pre-run check (the others still run);
3 an interlock tripped (the record kept; rerun to repeat the step).
"""

from __future__ import annotations

import sys

from rths_design.cli import emit
from rths_design.cli._common import POSITIVE, subcommand
from rths_runtime.validate import nonnegative, option

__all__ = ["register"]


def _arguments(p):
    p.add_argument("--rig", required=True, metavar="SPEC",
                   help="twin (the simulated rig; --variation for another unit) or quanser[:ID] (the lab's rig)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="the campaign's folder (state file and records)")
    p.add_argument("--variation", type=option(nonnegative), default=None, metavar="V",
                   help="twin: unit-to-unit variation, the same unit in every configuration (default 0)")
    p.add_argument("--seed", type=int, default=None, metavar="N", help="seed of the twin and the excitations (default 0)")
    p.add_argument("--quick", action="store_const", const=True, default=None,
                   help="shorter records and one short motion (a rehearsal; the figures assume full length)")
    p.add_argument("--motion", action="append", default=None, metavar="PATH",
                   help="ground motion: AT2 or two-column file, or kanai-tajimi[:SEED] (repeatable; default "
                        "kanai-tajimi:0)")
    p.add_argument("--top-mass", type=POSITIVE, default=None, metavar="KG",
                   help="the top floor with its locked cart, weighed (rths building --known-mass 2), kg")
    p.add_argument("--floor-mass", type=POSITIVE, default=None, metavar="KG",
                   help="floor 1 of the bottom story without its cart, weighed (rths bundle --floor-mass), kg")
    p.add_argument("--cart-mass", type=POSITIVE, default=None, metavar="KG",
                   help="the bottom story's cart with its weights, weighed (rths cart --mass, rths bundle "
                        "--cart-mass), kg")
    p.add_argument("--until", default=None, metavar="STEP", help="stop after this step (state stopped)")
    p.add_argument("--json", action="store_true", help="print the state file on stdout (progress on stderr)")


def _run(args):
    from rths_design.errors import InputError
    from rths_design.workflows.campaign import Campaign

    log = (lambda line: print(line, file=sys.stderr)) if args.json else (lambda line: print(line, flush=True))
    campaign = Campaign.open(args.output, args.rig, variation=args.variation, seed=args.seed, quick=args.quick,
                             motions=args.motion, masses={"top": args.top_mass, "floor": args.floor_mass,
                                                          "cart": args.cart_mass}, log=log)
    state = campaign.run(until=args.until)
    status = state["status"]
    text = f"campaign {status}: state in {campaign.out / 'campaign.json'}"
    if status == "done":
        text += "".join(f"\n  {key}: " + ", ".join(f"{ch} {100 * v:.2f} %" for ch, v in r.items())
                        for key, r in state.get("results", {}).items() if key.startswith(("r1_", "r2_")))
    emit(args, state, text)
    if status == "refused":
        step = state["steps"][state["refused"][0]]
        raise InputError(f"{state['refused'][0]} refused by the pre-run check: {step['message']} (campaign state "
                         f"refused; the other steps ran)")
    return 3 if status == "tripped" else 0


register = subcommand("campaign", __doc__, "run the lab workflow end to end with a state file, pausing for the lab",
                      _arguments, _run)
