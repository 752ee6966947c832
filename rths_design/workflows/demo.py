"""The main workflow on the simulated twin, end to end, in one call: the driver of the workflows' steps.

:func:`run_demo` is what ``make demo`` and ``rths demo`` run.  It runs the
steps of :data:`STEPS` in order; each step is a function of a
:class:`DemoContext` (in its workflow module) that runs tests on the twin
exactly as a user would on the rig (BLWN, FRFs, fits, compensators, loop
models through their Python API) and returns ``(section, figures)``: a
plain-JSON summary section and a ``{name: file}`` dict of the figures it
wrote under ``out/``.  The computations themselves are the workflows'
functions, which return what they computed (``identify_twin``,
``compensate_twin``, ``stability_loops``, ``drive_loop``, ...).
Objects later steps need go in ``ctx.results``: ``campaign`` (its folder,
state and exit code), ``building`` (the identified ShearBuilding), ``fits`` and
``compensators`` (per channel: the fit ``G(s) e^{-s tau}`` and the exported
continuous compensator), ``cart_drive``, ``motion`` and ``reference`` (the
full-test record of the earthquake, its motion, scale and table command,
which :func:`~rths_design.workflows.earthquake.compare_to_reference`
compares a realization's record with).  Appending a step means appending a
:class:`Step` to the list; the report (:mod:`rths_design.report`) renders
any section.

Section conventions (all optional, read by the report):

* ``tables``: list of ``{"title", "columns", "rows"}`` (rows are lists of
  plain numbers or strings) shown as HTML tables;
* ``paper``: rows ``{"key", "quantity", "paper", "measured", "reference",
  "unit", "note"}`` of the comparison with the paper's own figures;
* ``runs``: ``{"name", "tripped", "overruns", "events"}`` of every run on the
  twin, for the run log (interlocks, overruns);
* ``figures``: the step's figure names, in display order.

Steps (the issue's numbering in brackets):

1. [5] The guided campaign on the twin, through the public command line as a
   user types it: ``rths campaign --rig twin`` into ``out/campaign/``, with
   the demo's seed, ``--quick`` and a ``--motion`` for each of the paper's
   earthquakes in ``motions_dir`` (:mod:`rths_design.workflows.demo_campaign`):
   modes, scales, each test's NRMSE per floor from ``rths evaluate``, every
   step's command and status.  Its bundles ``r1.json`` and ``r2.json`` are
   the ones steps 7 and 8 run; steps 2-6 and 9 still identify and design on
   their own (the paper's figures, compared with the twin's truth).
2. [1] BLWN on twin ``full``: H1/LPM FRFs from table acceleration to both
   floor accelerations, modes compared with the twin's eigen-analysis and the
   paper (1.32 Hz, 3.58 Hz), and the two-story shear-building model fitted
   with the top floor's mass known (paper Fig. 6.5), saved as
   ``building.json`` (:mod:`rths_design.workflows.identification`).
3. [1] BLWN on twin ``top``: the top story alone (paper: 2.47 Hz).
4. An earthquake on twin ``full``, scaled to fit the table: a real record
   when a folder of records is given, else a seeded Kanai-Tajimi motion
   (:mod:`rths_design.workflows.earthquake`).
5. [2] Identification and compensation of the table (command -> position),
   the floor accelerometers and cart 1 on the twin
   (:mod:`rths_design.workflows.compensation`): filter bundles under
   ``out/bundles/``, compensated against uncompensated FRFs.
6. [3] Stability of both realizations from the identified building and the
   step-5 fits and compensators: exact delay margins with and without
   compensation, PSI, neutral status, the Realization 2 delay maps and the
   largest feasible scale of each earthquake (:mod:`rths_design.workflows.stability`).
7. Realization 1 on twin ``top`` against the full test, with the campaign's ``r1.json``
   (:mod:`rths_design.workflows.realization1`).
8. [5] Realization 2 on twin ``bottom`` against the full test, with the
   campaign's ``r2.json`` (:mod:`rths_design.workflows.realization2`): the standard path
   (``mass=auto`` compensator, 0.2 Hz drift filter, 30 s start-up bias average, cart force loop),
   BLWN modes and peaks, the paper's earthquakes scaled by the pre-run
   check, the delay margin of that bundle's drive model (with the campaign's
   identified building and cart drive) checked on the twin at 0.9 and 1.1
   times it, and the instability detector stopping a diverging test.
9. A six-story numerical top in Realization 2 (:mod:`rths_design.workflows.highrise`).

Ground motions: the real records in ``motions_dir`` (never copied into the
project); without it the stochastic model of
:func:`rths_design.io.kanai_tajimi` (Kanai-Tajimi spectrum, Jennings
envelope, seeded) stands in.

``summary.json`` is strict JSON (:func:`summary_jsonable`): NaN becomes
``null`` and infinities the strings ``"inf"`` / ``"-inf"``, as
:meth:`~rths_design.stability.DelayMargin.as_dict` writes them.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from rths_design.workflows.common import FS, PAPER
from rths_design.workflows.compensation import step_compensation
from rths_design.workflows.demo_campaign import step_campaign
from rths_design.workflows.earthquake import step_earthquake
from rths_design.workflows.highrise import step_highrise
from rths_design.workflows.identification import step_blwn_full, step_blwn_top
from rths_design.workflows.realization1 import step_realization1
from rths_design.workflows.realization2 import step_realization2
from rths_design.workflows.stability import step_stability
from rths_runtime.jsonio import jsonable, write_json

__all__ = ["DemoContext", "Step", "STEPS", "run_demo", "summary_jsonable"]


@dataclass
class DemoContext:
    """What every step sees.

    Attributes
    ----------
    out : Path
        Output folder (figures, records, bundles, ``summary.json``).
    motions_dir : Path or None
        Folder of real ground-motion records.
    quick : bool
        Shorter records (tests); accuracy targets assume full length.
    seed : int
        Seed of the excitations and the twin.
    log : callable
        One-line progress messages.
    results : dict
        Objects handed from one step to the next (not written to JSON).
    """

    out: Path
    motions_dir: Path | None = None
    quick: bool = False
    seed: int = 0
    log: Callable = print
    results: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Step:
    """One demo step.

    Attributes
    ----------
    key : str
        Key of its section in ``summary["steps"]``.
    title : str
        Heading in the log and the report.
    run : callable
        ``run(ctx) -> (section dict, {figure name: file name})``.
    """

    key: str
    title: str
    run: Callable


#: The demo's steps, run in order.
STEPS = [
    Step("campaign", "The guided campaign on the twin (rths campaign --rig twin)", step_campaign),
    Step("blwn_full", "Identification of the full two-story structure", step_blwn_full),
    Step("blwn_top", "Identification of the top story alone", step_blwn_top),
    Step("earthquake_full", "Earthquake on the full structure, scaled to fit the table", step_earthquake),
    Step("compensation", "Identification and compensation of table, accelerometers and cart", step_compensation),
    Step("stability", "Stability of Realizations 1 and 2", step_stability),
    Step("realization1", "Realization 1 on twin top against the full test", step_realization1),
    Step("realization2", "Realization 2 on twin bottom against the full test", step_realization2),
    Step("highrise", "Beyond the paper: Realization 2 with a six-story numerical top", step_highrise),
]


def _nonfinite(x):
    return None if math.isnan(x) else ("inf" if x > 0 else "-inf")


def summary_jsonable(obj):
    """The summary's strict-JSON form: :func:`rths_runtime.jsonio.jsonable` with infinities as text.

    Parameters
    ----------
    obj : object
        Nested dicts, lists, tuples, numbers, strings, numpy values; any
        other object becomes its ``str``.

    Returns
    -------
    object
        Only dict, list, str, int, float, bool and None: NaN is None,
        ``inf`` and ``-inf`` the strings ``"inf"`` and ``"-inf"``.

    Examples
    --------
    >>> summary_jsonable({"tau": float("inf"), "rms": float("nan"), "shape": (1, 2)})
    {'tau': 'inf', 'rms': None, 'shape': [1, 2]}
    """
    return jsonable(obj, nonfinite=_nonfinite, default=str)


def run_demo(out="out", motions_dir=None, quick=False, seed=0, log=print, steps=None, report=True):
    """Run the workflow on the twin and write figures, ``summary.json`` and ``report.html``.

    Parameters
    ----------
    out : str or Path
        Output folder (created).
    motions_dir : str or Path, optional
        Folder of real ground-motion records (PEER AT2); without it a seeded
        Kanai-Tajimi motion stands in.
    quick : bool
        Shorter BLWN records (for tests); the accuracy targets assume the
        full-length runs.
    seed : int
        Seed of the excitations and the twin.
    log : callable
        Progress messages (one line each).
    steps : list of Step, optional
        Steps to run, in order (default :data:`STEPS`).
    report : bool
        Also write ``out/report.html`` (:func:`rths_design.report.write_report`).

    Returns
    -------
    dict
        The summary also written to ``out/summary.json`` (strict JSON:
        infinities as "inf").
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    lines = []

    def _log(line):
        lines.append(line)
        log(line)

    ctx = DemoContext(out=out, motions_dir=None if motions_dir is None else Path(motions_dir), quick=bool(quick),
                      seed=int(seed), log=_log)
    summary = {"schema": "rths.demo/1", "paper": PAPER, "fs_hz": FS, "quick": bool(quick), "steps": {},
               "figures": {}, "titles": {}, "log": lines}
    steps = STEPS if steps is None else steps
    for i, step in enumerate(steps):
        _log(f"{i + 1}/{len(steps)} {step.title.lower()}")
        t0 = time.perf_counter()
        section, figures = step.run(ctx)
        section["elapsed_s"] = time.perf_counter() - t0
        section["figures"] = list(figures)
        summary["steps"][step.key] = section
        summary["titles"][step.key] = step.title
        summary["figures"].update(figures)
        # written after every step: a failure later still leaves what was done
        _write_summary(summary, out, started)
    summary = _write_summary(summary, out, started)
    if report:
        from rths_design.report import write_report

        write_report(out, summary)
    return summary


def _write_summary(summary, out, started):
    summary["elapsed_s"] = time.perf_counter() - started
    doc = summary_jsonable(summary)
    write_json(out / "summary.json", doc, indent=2)
    return doc
