"""Playback on a servo-hydraulic actuator, with a feed-forward and feedback compensator run per sample.

:class:`ActuatorStep` is a loop step of the one runner
(:func:`rths_runtime.loops.runner.run_loop`) on a
:class:`~rths_runtime.rig.hydraulic.HydraulicRig`: sample ``k`` writes the
command

    u_k = F(r)_k + K(r - y)_k

with ``r`` the desired displacement (the command file's ``act_cmd``), ``y``
the measured ``act_pos`` of the same sample, ``F`` the feed-forward filter and
``K`` the feedback filter of a compensator bundle (either may be absent: no
``F`` is ``F = 1``, no ``K`` is open loop).  Both are second-order sections
run one sample at a time (:class:`rths_runtime.dsp.SosFilter`).

A compensator bundle (``rths compensate``) names its filters' signals: a
filter whose input is ``act_cmd`` is the feed-forward, one whose input is
``act_error`` (the tracking error ``r - y``, m) the feedback; both write
``act_cmd`` (m).  With a compensator the record gets the step's channel
``act_desired`` (m, ``r``), so the measured compensated path is
``act_desired -> act_pos`` in one record (``rths frf RECORD --input
act_desired --output act_pos``).
"""

from __future__ import annotations

import sys

from rths_runtime.bundle import load_bundle
from rths_runtime.errors import RigError
from rths_runtime.loops.command import CommandError
from rths_runtime.loops.playback import _TrackingError
from rths_runtime.loops.playcheck import check_loop_rate
from rths_runtime.loops.runner import run_loop

__all__ = ["FEEDBACK_INPUT", "ActuatorStep", "is_actuator_spec", "load_actuator_compensator", "execute_actuator"]

#: The input signal of a feedback filter: desired minus measured actuator displacement, m.
FEEDBACK_INPUT = "act_error"


def is_actuator_spec(spec):
    """Whether a rig spec names a servo-hydraulic actuator.

    Parameters
    ----------
    spec : str
        A rig spec (``twin:hydraulic``, ``quanser:hydraulic[:ID]``, ``twin:top``...).

    Returns
    -------
    bool
    """
    return isinstance(spec, str) and spec.split(":")[1:2] == ["hydraulic"]


class ActuatorStep(_TrackingError):
    """Desired displacement through the feed-forward, plus the feedback on the tracking error (per sample).

    Parameters
    ----------
    act_cmd : list of float
        Desired displacement, m, one value per sample.
    feedforward : SosFilter, optional
        ``F`` on the desired displacement (None: 1).
    feedback : SosFilter, optional
        ``K`` on ``desired - measured`` (None: open loop).

    Notes
    -----
    Records ``act_desired`` (m) when it has a filter; reports
    ``max_tracking_error`` (m), the largest ``|desired - act_pos|`` of the
    samples written.
    """

    peaks = ()

    def __init__(self, act_cmd, feedforward=None, feedback=None):
        self.cmd = act_cmd
        self.desired = 0.0
        self.channels = (("act_desired", "desired", "m"),) if feedforward or feedback else ()
        self._ff = feedforward.step if feedforward is not None else None
        self._fb = feedback.step if feedback is not None else None
        super().__init__()

    def sample(self, k, s):
        """The command of sample ``k`` (a one-tuple: the rig's ``write`` argument).

        Parameters
        ----------
        k : int
            Sample index.
        s : HydraulicSample
            The rig's reading of this sample.

        Returns
        -------
        tuple of float
        """
        r = self.cmd[k]
        self.desired = r
        e = r - s.act_pos
        self._track(k, abs(e))
        u = r if self._ff is None else self._ff(r)
        if self._fb is not None:
            u += self._fb(e)
        return (u,)


def load_actuator_compensator(path, fs):
    """The feed-forward and feedback filters of a compensator bundle for the actuator.

    Parameters
    ----------
    path : str
        Filter bundle at ``fs``.
    fs : float
        Loop rate, Hz.

    Returns
    -------
    feedforward, feedback : FilterSpec or None
        The filter reading ``act_cmd`` and the one reading ``act_error``.

    Raises
    ------
    CommandError
        A filter of another signal or unit, two of one role, or none.
    """
    comp = load_bundle(path, fs=fs)
    roles = {}
    for name, spec in comp.filters.items():
        src, out = spec.input, spec.output
        role = {"act_cmd": "feedforward", FEEDBACK_INPUT: "feedback"}.get(src.get("name"))
        if role is None or out.get("name") != "act_cmd":
            raise CommandError(f"{path}: filter {name!r} maps {src.get('name')} to {out.get('name')}; the actuator "
                               f"takes act_cmd -> act_cmd (feed-forward) or {FEEDBACK_INPUT} -> act_cmd (feedback)")
        if src.get("unit") != "m" or out.get("unit") != "m":
            raise CommandError(f"{path}: filter {name!r} is in {src.get('unit')} -> {out.get('unit')}, expected m -> m")
        if role in roles:
            raise CommandError(f"{path}: two {role} filters ({roles[role].name!r}, {name!r})")
        roles[role] = spec
    if not roles:
        raise CommandError(f"{path}: no filter")
    return roles.get("feedforward"), roles.get("feedback")


def execute_actuator(command, args):
    """Play ``command.act_cmd`` on the actuator ``args.rig`` names, through its compensator if given.

    Parameters
    ----------
    command : rths_runtime.loops.command.Command
        With ``act_cmd``.
    args : argparse.Namespace
        ``rig``, ``output``, ``seed``, ``paced``, ``status``, ``compensator``
        (at most one), ``cart`` (must be absent), ``realtime``.

    Returns
    -------
    dict
        The runner's summary with ``max_tracking_error`` (m).
    """
    from rths_runtime.rig.hydraulic import check_command, open_hydraulic_rig

    source = command.source
    if command.act_cmd is None:
        raise CommandError(f"{source}: rig {args.rig} plays an act_cmd channel (m), the file has none "
                           f"(rths excite ... --channel act_cmd)")
    if getattr(args, "cart", None):
        raise CommandError(f"--cart {args.cart}: rig {args.rig} has no cart")
    check_loop_rate(command.fs, source)
    try:
        check_command(command.act_cmd, command.fs)
    except RigError as exc:
        raise CommandError(f"{source}: {exc}") from None
    paths = getattr(args, "compensator", None) or []
    if len(paths) > 1:
        raise CommandError(f"--compensator: the actuator takes one compensator bundle, got {len(paths)}")
    ff = fb = None
    metadata = dict(command.metadata, command_line={"rig": args.rig, "seed": args.seed, "paced": args.paced})
    if paths:
        ff, fb = load_actuator_compensator(paths[0], command.fs)
        metadata["compensator"] = {"path": str(paths[0]), "feedforward": ff.name if ff else None,
                                   "feedback": fb.name if fb else None}
        if fb is None:  # without feedback the command is known offline: check it before anything moves
            try:
                check_command(ff.make().run(command.act_cmd), command.fs)
            except RigError as exc:
                raise CommandError(f"{paths[0]}: the compensated command: {exc}") from None
    rig = open_hydraulic_rig(args.rig, fs=command.fs, seed=args.seed, paced=args.paced, metadata=metadata)
    step = ActuatorStep(command.act_cmd, ff.make() if ff else None, fb.make() if fb else None)
    status = (lambda line: print(line, file=sys.stderr)) if getattr(args, "status", False) else None
    try:
        return run_loop(rig, step, len(command.act_cmd), section="playback", recorder=args.output,
                        status=status, realtime=getattr(args, "realtime", False))
    finally:
        rig.card.close()
