"""The guided campaign on the twin as the demo's first step, and what the later steps take from it.

Step 1 of the demo.  :func:`step_campaign` runs ``rths campaign --rig twin``
(:mod:`rths_design.workflows.campaign`, docs/workflow.md "The guided
campaign") through the public command line exactly as a user types it, into
``out/campaign/``: the seed of the demo, ``--quick`` with the demo's, and a
``--motion PATH`` for each of the paper's earthquakes found in the demo's
folder of records (:data:`~rths_design.workflows.common.PAPER_EARTHQUAKES`;
without one the campaign's own default, a seeded Kanai-Tajimi motion).  Its
section gives, from the state file ``out/campaign/campaign.json``: the
identified modes (Hz, damping ratio), each test's NRMSE per floor as
``rths evaluate`` measured it (accelerometers of both tests, zero-phase
20 Hz low-pass), the scale of each motion (what the pre-run check of its
bundle accepts), every step's command and status, and the command's exit
status.  A refused or tripped run is reported as such (exit 2 or 3); the
demo goes on.

The Realization 1 and Realization 2 steps then run the bundles the campaign
made (:func:`campaign_bundle`: ``r1.json``, ``r2.json``) instead of
building their own, and :func:`rths_design.workflows.realization2.drive_loop`
builds the stability tools' drive model of the Realization 2 loop
(``cart_mode="drive"``) from that bundle, the campaign's identified building
(``building.json``: bottom-story stiffness, N/m, and dashpot, N s/m) and its
identified cart drive (``cart.json``: force per volt, N/V, and velocity
damping, N s/m), for the predicted delay margin the onset check tests.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import sys
from pathlib import Path

from rths_design.workflows.common import FS, PAPER_EARTHQUAKES

__all__ = ["CAMPAIGN_DIR", "campaign_argv", "step_campaign", "campaign_missing", "campaign_bundle"]

#: The campaign's folder under the demo's output folder.
CAMPAIGN_DIR = "campaign"


def campaign_argv(ctx):
    """The ``rths campaign`` command the demo runs (without ``rths``).

    Parameters
    ----------
    ctx : DemoContext
        Output folder, seed, ``quick`` and the folder of records.

    Returns
    -------
    list of str
    """
    motions = [a for path in _motions(ctx) for a in ("--motion", path)]
    return ["campaign", "--rig", "twin", "--seed", str(ctx.seed), "-o", str(ctx.out / CAMPAIGN_DIR), *motions,
            *(["--quick"] if ctx.quick else [])]


def _motions(ctx):
    """The paper's earthquakes found in the demo's folder of records (none: the campaign's default motion)."""
    if ctx.motions_dir is None:
        return []
    paths = (Path(ctx.motions_dir) / name for _, name in PAPER_EARTHQUAKES)
    return [str(path) for path in paths if path.is_file()]


class _Lines(io.TextIOBase):
    """A text stream that hands each complete line to ``log`` (with the real streams restored meanwhile)."""

    def __init__(self, log, streams):
        self._log, self._streams, self._buffer = log, streams, ""

    def writable(self):
        return True

    def write(self, text):
        self._buffer += text
        while "\n" in self._buffer:
            line, self._buffer = self._buffer.split("\n", 1)
            self._emit(line)
        return len(text)

    def flush_rest(self):
        if self._buffer:
            self._emit(self._buffer)
            self._buffer = ""

    def _emit(self, line):
        # the demo's log prints to stdout or stderr itself: through the real streams, not back into this one
        with contextlib.redirect_stdout(self._streams[0]), contextlib.redirect_stderr(self._streams[1]):
            self._log("  | " + line)


def _fresh_folder(folder, ctx):
    """Remove a campaign of other settings left in the demo's own folder (a resume would refuse it).

    The campaign's own resume check (:meth:`~rths_design.workflows.campaign.Campaign.open`) judges it, with
    every setting the demo's command implies given explicitly.
    """
    from rths_design.errors import InputError
    from rths_design.workflows.campaign import DEFAULTS, QUICK, STATE_FILE, Campaign

    if not (folder / STATE_FILE).is_file():
        return
    try:
        Campaign.open(folder, "twin", variation=0.0, seed=ctx.seed, quick=bool(ctx.quick),
                      motions=_motions(ctx) or (QUICK if ctx.quick else DEFAULTS)["motions"], log=lambda s: None)
    except InputError as exc:
        ctx.log(f"  {folder}: {exc}; started afresh")
        shutil.rmtree(folder)


def _verdict(status):
    """A step's status as the report's tables show it: a stopped step in upper case (flagged by the report)."""
    word, sep, rest = str(status).partition(":")
    return status if word in ("done", "running", "not run") else word.upper() + sep + rest


def _quake_rows(state):
    """Per test: realization, motion, scale, NRMSE per floor (%), status of its run."""
    steps, results = state.get("steps", {}), state.get("results", {})
    motions = state.get("settings", {}).get("motions", [])
    rows = []
    for k, motion in enumerate(motions):
        q = f"quake{k}"
        for r, motion_step in (("r1", f"motion_{q}"), ("r2", f"motion_r2_{q}")):
            run = steps.get(f"run_{r}_{q}", {})
            scale = ((steps.get(motion_step) or {}).get("summary") or {}).get("scale")
            nrmse = results.get(f"{r}_{q}", {})
            status = run.get("status", "not run")
            if status == "refused":
                status = f"refused: {run.get('message')} (largest scale {run.get('max_scale')})"
            rows.append({"test": f"{r}_{q}", "realization": int(r[1]), "motion": Path(motion).name, "scale": scale,
                         "floor1_nrmse": nrmse.get("floor1_acc"), "floor2_nrmse": nrmse.get("floor2_acc"),
                         "status": status})
    return rows


def step_campaign(ctx):
    """Step 1: ``rths campaign --rig twin`` as a user types it; its modes, scales, NRMSE and steps.

    Parameters
    ----------
    ctx : DemoContext
        Output folder, seed, ``quick``, the folder of records; ``ctx.results["campaign"]`` is set to the
        campaign's folder, state and exit code for the later steps.

    Returns
    -------
    section : dict
        Its summary section: the command, its exit code and final state, the identified modes, per test
        (realization and motion) the scale and the NRMSE per floor, every step's command and status.
    figures : dict
        Figure name -> file name under ``ctx.out`` (the campaign's FRF and fit plots).
    """
    from rths_design.cli import main

    argv = campaign_argv(ctx)
    folder = ctx.out / CAMPAIGN_DIR
    _fresh_folder(folder, ctx)
    command = "rths " + " ".join(argv)
    ctx.log(f"  {command}")
    # the campaign prints its progress and one-line errors: into the demo's log (stdout stays the demo's own, so
    # `rths demo --json` still prints only its JSON there)
    lines = _Lines(ctx.log, (sys.stdout, sys.stderr))
    with contextlib.redirect_stdout(lines), contextlib.redirect_stderr(lines):
        code = main(argv)
    lines.flush_rest()
    state_path = folder / "campaign.json"
    state = json.loads(state_path.read_text()) if state_path.is_file() else {"status": "failed", "steps": {}}
    ctx.results["campaign"] = {"dir": folder, "state": state, "code": code}
    steps = state.get("steps", {})
    modes = state.get("results", {}).get("modes", [])
    quakes = _quake_rows(state)
    order = state.get("order", list(steps))
    step_rows = [[key, _verdict((steps.get(key) or {}).get("status", "not run")),
                  (steps.get(key) or {}).get("command") or ("weighing" if key.startswith("weigh") else "-")]
                 for key in order]
    runs = []
    for key in order:
        rec = steps.get(key) or {}
        if key.startswith(("run_", "reference_")) and rec.get("status") in ("done", "tripped", "refused"):
            s = rec.get("summary") or {}
            runs.append({"name": f"campaign {key}", "tripped": rec["status"] == "tripped" or bool(s.get("tripped")),
                         "overruns": s.get("overruns"), "events": list(s.get("events", []) or []),
                         "reason": s.get("reason") or (rec.get("message") if rec["status"] == "refused" else None)})
    section = {
        "command": command, "exit_code": int(code), "status": state.get("status"),
        "state_file": str(state_path), "settings": state.get("settings", {}),
        "masses_kg": {k: v.get("kg") for k, v in state.get("masses", {}).items()},
        "modes": modes, "tests": quakes, "refused": state.get("refused", []),
        "steps_done": sum(1 for k in order if (steps.get(k) or {}).get("status") == "done"),
        "steps_total": len(order),
        "nrmse_definition": "rths evaluate: rms(x - ref) / rms(ref) of the accelerometers of the hybrid test and of "
                            "the full test playing the same table command, both zero-phase low-passed at 20 Hz; "
                            "target 10 %",
        "runs": runs,
    }
    ctx.log(f"  campaign {state.get('status')} (exit {code}); state in {state_path}")
    for q in quakes:
        if q["floor1_nrmse"] is not None:
            ctx.log(f"  {q['test']} ({q['motion']}, scale {q['scale']:.3g}): NRMSE floor 1 "
                    f"{100 * q['floor1_nrmse']:.2f} %, floor 2 {100 * q['floor2_nrmse']:.2f} %")
        else:
            ctx.log(f"  {q['test']} ({q['motion']}): {q['status']}")
    pct = (lambda v: None if v is None else 100 * v)

    section["tables"] = [
        {"title": f"The campaign's tests against the full test (rths evaluate, NRMSE per floor; target 10 %). "
                  f"Exit status {code}, state {state.get('status')}",
         "columns": ["test", "motion", "scale", "floor 1 NRMSE (%)", "floor 2 NRMSE (%)", "status"],
         "rows": [[q["test"], q["motion"], q["scale"], pct(q["floor1_nrmse"]), pct(q["floor2_nrmse"]), _verdict(q["status"])]
                  for q in quakes]},
        {"title": "Modes identified by the campaign (rths modal on the full structure's FRFs)",
         "columns": ["mode", "frequency (Hz)", "damping ratio"],
         "rows": [[i + 1, m["freq_hz"], m["damping"]] for i, m in enumerate(modes)]},
        {"title": f"The campaign's steps as run (state file {state_path})",
         "columns": ["step", "status", "command"], "rows": step_rows},
    ]
    figures = {}
    for name in ("frf_full", "fit_table"):
        if (folder / f"{name}.png").is_file():
            figures[f"campaign_{name}"] = f"{CAMPAIGN_DIR}/{name}.png"
    return section, figures


def campaign_missing(ctx, *names):
    """Why a step cannot run the campaign's files ``names``: a one-line reason, or None when all are there.

    A campaign a pre-run check refused, an interlock stopped or an error ended
    leaves the files of the steps before it; a later demo step that needs one
    it never wrote is skipped with this reason (its section says so) instead
    of ending the demo.

    Parameters
    ----------
    ctx : DemoContext
        With ``ctx.out`` and ``ctx.results["campaign"]``.
    *names : str
        File names in the campaign's folder.

    Returns
    -------
    str or None
    """
    folder = ctx.out / CAMPAIGN_DIR
    absent = [n for n in names if not (folder / n).is_file()]
    if not absent:
        return None
    camp = ctx.results.get("campaign", {})
    status = camp.get("state", {}).get("status", "not run")
    return (f"skipped: the campaign made no {', '.join(absent)} (campaign {status}, exit {camp.get('code')}; see "
            f"{folder / 'campaign.json'})")


def campaign_bundle(ctx, name):
    """The campaign's test bundle ``name`` (``r1.json``, ``r2.json``), loaded at the loop rate.

    Parameters
    ----------
    ctx : DemoContext
        With ``ctx.out`` (the campaign's folder under it).
    name : str
        File name in the campaign's folder.

    Returns
    -------
    bundle : TestBundle
    path : Path

    Raises
    ------
    RthsError
        The campaign made no such bundle (its state and exit status say why).
    """
    from rths_design.errors import RthsError
    from rths_runtime.bundle import load_test_bundle

    path = ctx.out / CAMPAIGN_DIR / name
    if not path.is_file():
        status = ctx.results.get("campaign", {}).get("state", {}).get("status", "not run")
        raise RthsError(f"{path}: the campaign made no {name} (campaign {status}; see its campaign.json)")
    return load_test_bundle(path, fs=FS), path
