"""The runtime's control path imports nothing outside the standard library.

Every ``rths_runtime`` module except the twin (which may use numpy) is
imported in a fresh interpreter; any module that shows up in ``sys.modules``
and is neither standard library nor ``rths_runtime`` itself fails the test.
Modules present before the import (site hooks of the virtual environment)
are the baseline and do not count.
"""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import rths_runtime

REPO = Path(__file__).resolve().parents[1]

_PROBE = """
import json, sys
before = set(sys.modules)
import importlib
for name in json.loads(sys.argv[1]):
    importlib.import_module(name)
new = sorted(set(sys.modules) - before)
foreign = [m for m in new
           if m.split(".")[0] not in sys.stdlib_module_names and m.split(".")[0] != "rths_runtime"]
print(json.dumps({"foreign": foreign, "imported": [m for m in new if m.startswith("rths_runtime")]}))
"""


def _runtime_modules():
    names = ["rths_runtime"]
    for info in pkgutil.walk_packages(rths_runtime.__path__, "rths_runtime."):
        if info.name.startswith("rths_runtime.twin"):
            continue
        names.append(info.name)
    return names


#: The runtime's layout (docs/architecture.md): every one must be found, and so imported by the probe below.
REQUIRED = (
    "rths_runtime.card", "rths_runtime.log", "rths_runtime.errors", "rths_runtime.jsonio",
    "rths_runtime.cli", "rths_runtime.__main__",
    "rths_runtime.rig", "rths_runtime.rig.constants", "rths_runtime.rig.servo", "rths_runtime.rig.interlocks",
    "rths_runtime.rig.drive", "rths_runtime.rig.rig",
    "rths_runtime.dsp", "rths_runtime.dsp.sos", "rths_runtime.dsp.statespace", "rths_runtime.dsp.detector",
    "rths_runtime.bundle", "rths_runtime.bundle.seal", "rths_runtime.bundle.filter_bundle",
    "rths_runtime.bundle.testbundle",
    "rths_runtime.loops", "rths_runtime.loops.runner", "rths_runtime.loops.playback",
    "rths_runtime.loops.realization1", "rths_runtime.loops.realization2", "rths_runtime.loops.preflight",
    "rths_runtime.loops.command",
)


def test_runtime_modules_are_found():
    names = _runtime_modules()
    missing = [name for name in REQUIRED if name not in names]
    assert not missing, missing


def test_runtime_imports_only_the_standard_library():
    names = _runtime_modules()
    out = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(names)], cwd=REPO,
                         capture_output=True, text=True, timeout=60, check=True)
    result = json.loads(out.stdout)
    assert result["foreign"] == [], f"non-stdlib modules imported: {result['foreign']}"
    assert set(names) <= set(result["imported"])
    assert not any(m.startswith("rths_runtime.twin.") for m in result["imported"])


def test_probe_detects_a_foreign_import():
    """The probe itself flags a third-party import (so a pass above means something)."""
    out = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(["rths_runtime.rig", "numpy"])], cwd=REPO,
                         capture_output=True, text=True, timeout=60, check=True)
    assert "numpy" in json.loads(out.stdout)["foreign"]
