"""The loops on the rig (standard library only): one runner, and the steps it drives.

:mod:`.runner` (:func:`run_loop`: read, interlocks, step, write, record,
status), :mod:`.playback` (open-loop playback, :func:`open_rig`,
:class:`CartFeedForward`), :mod:`.realization1` and :mod:`.realization2`
(the RTHS steps), :mod:`.preflight` (the ground motion in the loops' time
frames, the reference response, the feasibility checks) and :mod:`.testrun`
(a whole test from its bundle).  Everything public is re-exported here, so
``from rths_runtime.loops import run_test, run_playback`` works.
"""

from rths_runtime.errors import TestError

from .playback import CartFeedForward, PlaybackError, PlaybackStep, open_rig, run_playback
from .preflight import (check_feasible, check_test_feasible, ground_from_displacement, playback_command,
                        simulate_reference)
from .realization1 import Realization1Step
from .realization2 import Realization2Step
from .runner import STATUS_PERIOD, RealtimeSection, run_loop, status_line
from .testrun import R2_SETTLE, open_test_rig, run_test

__all__ = ["STATUS_PERIOD", "RealtimeSection", "status_line", "run_loop",
           "PlaybackError", "CartFeedForward", "PlaybackStep", "open_rig", "run_playback",
           "Realization1Step", "Realization2Step",
           "ground_from_displacement", "playback_command", "check_feasible", "simulate_reference",
           "check_test_feasible",
           "TestError", "R2_SETTLE", "open_test_rig", "run_test"]
