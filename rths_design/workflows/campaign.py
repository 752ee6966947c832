"""The guided campaign: docs/workflow.md end to end, one ``rths`` command per step, with a state file.

:class:`Campaign` runs the steps of :func:`~rths_design.workflows.campaign_steps.campaign_steps` in order.  Each
step is the documented command itself (``rths excite``, ``run``, ``frf``,
``modal``, ``building``, ``fit``, ``compensate``, ``bundle``, ``motion``,
``cart``, ``run --bundle``, ``evaluate``), parsed by the ``rths`` parser and
run by the same handler the command line runs (:func:`run_command`), so its
outputs are the files the single command writes, under the same names.
What each step did goes into ``DIR/campaign.json`` (written atomically
after every step): its command, the SHA-256 digests of the files it read
and wrote, and the command's JSON summary.  Rerunning the campaign skips a
step whose command is unchanged and whose inputs and outputs still have
their recorded digests; a missing or changed file reruns its step, and the
steps that read it follow.

Where the lab must act the campaign pauses (state ``paused``, one plain
instruction): before a step that needs another configuration on the table
(``full``, ``top``, ``bottom``: mount it; ``bottom`` also unlocks cart 1) and
before a step that needs a weighed mass that was not given
(``--top-mass``, ``--floor-mass``, ``--cart-mass``).  Rerunning the same
command says the instruction was carried out.  On the twin every step opens
the configuration it needs (the same unit throughout: one ``variation`` and
one ``seed``) and the masses are the twin's weighing
(:func:`rths_design.workflows.matrix.weighed_masses`, labelled so in the
state file): it runs through without pauses.

A hybrid run the pre-run check refuses is a stopped step (state
``refused``) with the check's message and the largest scale that passes;
the steps that need its record are ``blocked`` and the others still run.  A
run an interlock stopped ends the campaign (state ``tripped``, exit 3).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from pathlib import Path

from rths_design.workflows.campaign_steps import (DEFAULTS, MOUNT, QUICK, SCHEMA, STATE_FILE, WEIGH,
                                                  Settings, Step, campaign_steps)

__all__ = ["SCHEMA", "STATE_FILE", "MOUNT", "WEIGH", "DEFAULTS", "QUICK", "Step", "Settings",
           "campaign_steps", "run_command", "digest", "Campaign"]

def run_command(argv):
    """Run one ``rths`` command in this process, as the command line does, and return its JSON summary.

    The arguments are parsed by :func:`rths_design.cli.build_parser` with
    ``--json`` appended, the files checked (:func:`rths_runtime.cli.check_files`)
    and the subcommand's handler called: the same code as ``rths ARGV``.

    Parameters
    ----------
    argv : list of str
        The command without ``rths``.

    Returns
    -------
    code : int
        The handler's exit code (0; 3 when an interlock tripped).
    summary : dict or None
        What ``--json`` printed.

    Raises
    ------
    Exception
        Whatever the handler raises (a user error is the command's one-line message).
    """
    from rths_design.cli import build_parser
    from rths_runtime.cli import check_files

    args = build_parser().parse_args([*argv, "--json"])
    check_files(args)
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        code = int(args.func(args) or 0)
    text = buffer.getvalue().strip()
    try:
        summary = json.loads(text) if text else None
    except ValueError:
        summary = {"output": text}
    return code, summary


def digest(path):
    """SHA-256 of the file at ``path`` (hex), None when it does not exist."""
    path = Path(path)
    if not path.is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _quote(argv):
    import shlex

    return "rths " + " ".join(shlex.quote(a) for a in argv)


def _user_error(message):
    from rths_design.errors import InputError

    return InputError(message)


def _check_rig(rig, variation):
    """``(rig, variation)`` from ``--rig`` (``twin``, ``twin:variation=V``, ``quanser[:ID]``); one-line errors."""
    kind, _, rest = str(rig).partition(":")
    if kind == "twin" and rest.startswith("variation="):
        from rths_runtime.loops.playback import _twin_variation

        given = _twin_variation(rig, rest)
        if variation is not None and variation != given:
            raise _user_error(f"--variation {variation:g} disagrees with --rig {rig}")
        return "twin", given
    if (kind == "twin" and not rest) or (kind == "quanser" and ":" not in rest):
        if kind == "quanser" and variation:
            raise _user_error("--variation: only the twin has unit variations (the rig is the unit it is)")
        return (f"quanser:{rest}" if rest else "quanser") if kind == "quanser" else "twin", variation
    raise _user_error(f"--rig {rig}: give twin (with --variation V for another unit) or quanser[:ID]; the campaign "
                      f"chooses each step's configuration itself")


class Campaign:
    """A campaign in a folder: its settings, its state file and its steps.

    Parameters
    ----------
    out : str or Path
        The campaign's folder (created); ``campaign.json`` and every step's files are in it.
    settings : Settings
        The campaign.
    state : dict
        The state file's contents (:meth:`open` reads or starts it).
    log : callable
        One-line progress messages.
    """

    def __init__(self, out, settings, state, log=print):
        self.out = Path(out)
        self.settings = settings
        self.state = state
        self.log = log
        self.steps = campaign_steps(settings)

    @classmethod
    def open(cls, out, rig, *, variation=None, seed=None, quick=None, motions=None, masses=None, log=print):
        """Start a campaign in ``out`` or resume the one there; options that conflict with it are refused.

        An option left None takes the recorded value (or the default for a new
        campaign); one that is given must equal the recorded value.

        Parameters
        ----------
        out : str or Path
            The campaign's folder.
        rig : str
            ``twin`` or ``quanser[:ID]`` (``twin:variation=V`` too).
        variation : float, optional
            The twin unit's variation (default 0).
        seed : int, optional
            Seed of the twin and the excitations (default 0).
        quick : bool, optional
            Quick settings (:data:`QUICK`).
        motions : list of str, optional
            Ground motions (default :data:`DEFAULTS` ``motions``).
        masses : dict, optional
            Weighed masses given, kg: ``top``, ``floor``, ``cart``.
        log : callable
            Progress messages.

        Returns
        -------
        Campaign
        """
        from rths_runtime.validate import positive

        out = Path(out)
        rig, variation = _check_rig(rig, variation)
        given = {"rig": rig, "variation": variation, "seed": seed, "quick": quick,
                 "motions": list(motions) if motions else None}
        masses = {k: positive(float(v), WEIGH[k][0], unit="kg") for k, v in (masses or {}).items() if v is not None}
        path = out / STATE_FILE
        if path.is_file():
            try:
                state = json.loads(path.read_text())
            except ValueError as exc:
                raise _user_error(f"{path}: not a campaign state file ({exc})") from None
            if not isinstance(state, dict) or state.get("schema") != SCHEMA:
                raise _user_error(f"{path}: not a campaign state file (schema {SCHEMA})")
            recorded = state["settings"]
            for key, value in given.items():
                if value is not None and value != recorded[key]:
                    option = "--quick" if key == "quick" else f"--{key}"
                    raise _user_error(f"{option} {value} conflicts with {recorded[key]} recorded in {path}: resume with "
                                      f"the campaign's options, or start another one with another -o DIR")
            for key, kg in masses.items():
                old = state["masses"].get(key)
                if old is not None and abs(old["kg"] - kg) > 1e-12 * kg:
                    raise _user_error(f"{WEIGH[key][0]} {kg:g} conflicts with the {old['kg']:g} kg recorded in "
                                      f"{path} ({old['source']}); start another campaign with another -o DIR")
            settings = Settings(**recorded)
        else:
            if out.exists() and not out.is_dir():
                raise _user_error(f"-o {out}: exists and is not a folder")
            lengths = QUICK if quick else DEFAULTS
            settings = Settings(rig=rig, variation=float(variation or 0.0), seed=int(seed or 0), quick=bool(quick),
                                motions=list(motions or lengths["motions"]))
            state = {"schema": SCHEMA, "settings": settings.as_dict(), "status": "new", "mounted": None,
                     "masses": {}, "steps": {}}
        for key, kg in masses.items():
            state["masses"].setdefault(key, {"kg": kg, "source": "weighed by the lab", "option": WEIGH[key][0]})
        settings.masses = {k: v["kg"] for k, v in state["masses"].items()}
        campaign = cls(out, settings, state, log)
        state["order"] = [s.key for s in campaign.steps]
        return campaign

    def path(self, name):
        """The path of the campaign's file ``name`` (as given to the commands)."""
        return str(self.out / name)

    def mass(self, key):
        """The weighed mass ``key`` (``top``, ``floor``, ``cart``), kg."""
        return self.state["masses"][key]["kg"]

    def save(self):
        """Write the state file atomically."""
        from rths_runtime.jsonio import write_json

        self.out.mkdir(parents=True, exist_ok=True)
        write_json(self.out / STATE_FILE, self.state, indent=1, nonfinite=None, default=str)

    def run(self, until=None):
        """Run the steps that are not current, up to a pause, a stop or the end.

        Parameters
        ----------
        until : str, optional
            Stop after this step (state ``stopped``).

        Returns
        -------
        dict
            The state (``status``: ``done``, ``paused``, ``stopped``,
            ``refused``, ``tripped``); a step that fails raises its command's
            one-line error (state ``failed``).
        """
        keys = [s.key for s in self.steps]
        if until is not None and until not in keys:
            raise _user_error(f"--until {until}: not a step of this campaign ({', '.join(keys)})")
        st = self.state
        pending = st.pop("pending", None)
        if pending and pending["action"] == "mount":
            st["mounted"] = pending["config"]
            self.log(f"resuming: {pending['instruction']} (done by the lab)")
        st["status"] = "running"
        self.save()
        refused = []
        # outputs of the runs refused in this pass: a file of that name left by an earlier run is not this
        # test's record, and nothing may be evaluated on it
        stale = set()
        for i, step in enumerate(self.steps):
            label = f"[{i + 1}/{len(self.steps)}] {step.key}"
            missing = [n for n in step.inputs if n in stale or not Path(self.path(n)).is_file()]
            if not missing and self._current(step):
                self.log(f"{label}: done, its files unchanged: skipped")
            elif missing:
                st["steps"][step.key] = {"status": "blocked", "missing": missing}
                self.log(f"{label}: blocked (no {', '.join(missing)}"
                         + (": its run was refused)" if stale.intersection(missing) else ")"))
            elif step.kind == "weigh":
                absent = self._weigh(step)
                if absent:
                    options = " ".join(f"{WEIGH[k][0]} KG" for k in absent)
                    return self._pause(step, "weigh", "; ".join(WEIGH[k][1] for k in absent)
                                       + f"; then rerun this command with {options}")
                self.log(f"{label}: " + ", ".join(f"{k} {self.mass(k):g} kg ({st['masses'][k]['source']})"
                                                  for k in step.weigh))
            elif step.config and not self.settings.twin and st.get("mounted") != step.config:
                return self._pause(step, "mount", MOUNT[step.config], config=step.config)
            else:
                status = self._execute(step, label)
                if status == "tripped":
                    st["status"] = "tripped"
                    self.save()
                    return st
                if status == "refused":
                    refused.append(step.key)
                    stale.update(step.outputs)
            if until == step.key:
                st["status"] = "stopped"
                self.save()
                return st
        st["status"] = "refused" if refused else "done"
        st["refused"] = refused
        st["results"] = self._results()
        self.save()
        return st

    def _current(self, step):
        rec = self.state["steps"].get(step.key)
        if not rec or rec.get("status") != "done":
            return False
        if step.kind == "weigh":
            return rec.get("masses") == {k: self.state["masses"].get(k) for k in step.weigh}
        files = dict(rec.get("inputs", {}), **rec.get("outputs", {}))
        return rec.get("argv") == step.argv(self) and all(digest(self.path(n)) == d for n, d in files.items())

    def _weigh(self, step):
        """Record the masses of ``step`` (given, or the twin's weighing); the keys still missing."""
        st = self.state
        if self.settings.twin:
            from rths_design.workflows.matrix import weighed_masses

            read = weighed_masses(self.settings.seed, self.settings.variation)
            for key in step.weigh:
                st["masses"].setdefault(key, {"kg": float(read["m2" if key == "top" else key]),
                                              "source": "the twin's weighing (rths_design.workflows.twin_truth.weigh)"})
        absent = [k for k in step.weigh if k not in st["masses"]]
        if not absent:
            st["steps"][step.key] = {"status": "done", "masses": {k: st["masses"][k] for k in step.weigh}}
            self.settings.masses = {k: v["kg"] for k, v in st["masses"].items()}
            self.save()
        return absent

    def _pause(self, step, action, instruction, config=None):
        st = self.state
        st["status"] = "paused"
        st["pending"] = {"step": step.key, "action": action, "config": config, "instruction": instruction}
        self.save()
        self.log(f"PAUSED before {step.key}: {instruction}.")
        self.log("Then rerun the same command: the campaign resumes here.")
        return st

    def _execute(self, step, label):
        from rths_design.errors import RthsError
        from rths_runtime.cli import user_errors
        from rths_runtime.errors import TestError

        st = self.state
        argv = step.argv(self)
        self.log(f"{label}: {_quote(argv)}")
        inputs = {n: digest(self.path(n)) for n in step.inputs}
        rec = st["steps"][step.key] = {"status": "running", "argv": argv, "command": _quote(argv), "inputs": inputs}
        if step.config:
            rec["configuration"] = step.config
            st["mounted"] = step.config
        self.save()
        try:
            code, summary = run_command(argv)
        except TestError as exc:
            if step.kind != "test":
                raise
            rec.update(status="refused", message=str(exc).splitlines()[0], max_scale=self._largest_scale(step))
            self.log(f"  refused by the pre-run check: {rec['message']}")
            self.save()
            return "refused"
        except (RthsError, *user_errors()) as exc:
            rec.update(status="failed", message=str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
            st["status"] = "failed"
            self.save()
            raise _user_error(f"step {step.key} ({rec['command']}): {rec['message']}") from exc
        except BaseException as exc:
            rec.update(status="failed", message=f"{type(exc).__name__}: {exc}")
            st["status"] = "failed"
            self.save()
            raise
        rec["summary"] = summary
        rec["outputs"] = {n: digest(self.path(n)) for n in step.outputs}
        if code == 3 or (summary or {}).get("tripped"):
            rec["status"] = "tripped"
            self.log(f"  an interlock tripped: {(summary or {}).get('reason')}; the record is kept. Check the rig, "
                     f"then rerun the same command: this step runs again.")
            return "tripped"
        rec["status"] = "done"
        self.log("  " + _brief(step, summary))
        self.save()
        return "done"

    def _largest_scale(self, step):
        """The largest scale the pre-run check accepts for a refused test step (None if it cannot say)."""
        try:
            from rths_design.io import load_record
            from rths_runtime.bundle import load_test_bundle
            from rths_runtime.loops.preflight import preflight

            bundle, motion = (self.path(n) for n in step.inputs)
            xg = [float(v) for v in load_record(motion).channel("table_cmd")]
            return float(preflight(load_test_bundle(bundle), xg).max_scale)
        except Exception:  # the refusal's own message already says it
            return None

    def _results(self):
        """The campaign's figures: the identified modes and each evaluation's NRMSE per floor."""
        out = {}
        steps = self.state["steps"]
        modal = (steps.get("modal_full") or {}).get("summary") or {}
        if modal.get("modes"):
            out["modes"] = [{"freq_hz": m["freq_hz"], "damping": m["damping"]} for m in modal["modes"]]
        for key, rec in steps.items():
            if key.startswith("evaluate_") and rec.get("status") == "done":
                out[key.removeprefix("evaluate_")] = {ch: r["nrmse"] for ch, r in rec["summary"]["responses"].items()}
            elif rec.get("status") == "refused":
                out[key.removeprefix("run_")] = {"refused": rec["message"], "max_scale": rec.get("max_scale")}
        return out


def _brief(step, summary):
    """One line of what a step did."""
    s = summary or {}
    if step.key.startswith("modal"):
        return "modes: " + ", ".join(f"{m['freq_hz']:.4f} Hz (zeta {m['damping']:.4f})" for m in s.get("modes", []))
    if step.key.startswith("evaluate"):
        return "NRMSE " + ", ".join(f"{ch} {100 * r['nrmse']:.2f} %" for ch, r in s.get("responses", {}).items())
    if step.key.startswith(("run", "reference")):
        peak = s.get("peaks", {}).get("table_pos")
        return (f"{s.get('samples')} samples" + (f", peak table position {1e3 * peak:.2f} mm" if peak else ""))
    return "wrote " + (", ".join(step.outputs) if step.outputs else "nothing (its result is in the state file)")
