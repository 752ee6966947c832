"""The runtime installs and runs alone: the lab PC's install, rehearsed in a fresh virtual environment.

The wheel is built from (a copy of) the checkout with the project's venv (offline: ``--no-build-isolation``),
installed with ``--no-index --no-deps`` into a new venv that has nothing else, and
``python -m rths_runtime run`` runs a test bundle and a compensated playback there against the Quanser
double (``tests/quanser_double.py``, made importable as ``quanser.hardware``; it imports numpy as Quanser's
SDK does, so that process also sees the project's numpy, and nothing else, through ``PYTHONPATH``).  The
records are read back with the project's venv and checked; the run process must have imported nothing
third-party but ``quanser`` and ``numpy``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rths_design.io import Record, load_record, save_record
from rths_runtime import bundle as B
from rths_runtime.bundle import filter_bundle, load_bundle, load_test_bundle, write_bundle, write_test_bundle

REPO = Path(__file__).resolve().parents[1]
FS = 1000.0
#: What a fresh venv holds besides the project (the installer's own tools).
INSTALLER = {"pip", "setuptools", "wheel"}
#: Third-party modules the run may import: the Quanser SDK (the double) and the numpy it uses.
ALLOWED = {"quanser", "numpy"}

# Runs ``python -m rths_runtime ARGS`` and writes the modules it imported (and where rths_runtime came from).
_WRAPPER = r"""
import json, runpy, sys
dump = sys.argv.pop(1)
before = set(sys.modules)
code = 0
try:
    sys.argv[0] = "rths_runtime"
    runpy.run_module("rths_runtime", run_name="__main__", alter_sys=True)
except SystemExit as exc:
    code = exc.code
finally:
    with open(dump, "w") as f:
        json.dump({"modules": sorted(set(sys.modules) - before),
                   "runtime": sys.modules["rths_runtime"].__file__ if "rths_runtime" in sys.modules else None}, f)
sys.exit(code)
"""


def _run(argv, **kwargs):
    out = subprocess.run(argv, capture_output=True, text=True, timeout=240, **kwargs)
    assert out.returncode == 0, f"{argv}\n{out.stdout}\n{out.stderr}"
    return out


def _copy_source(dest):
    """The files the wheel is built from, without caches or earlier build output."""
    dest.mkdir()
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in ("rths_design", "rths_runtime"):
        shutil.copytree(REPO / name, dest / name, ignore=ignore)
    for path in [REPO / "pyproject.toml", REPO / "README.md", *REPO.glob("LICENSE*")]:
        shutil.copy2(path, dest / path.name)


@pytest.fixture(scope="module")
def lab_pc(tmp_path_factory):
    """A fresh venv with only the rths wheel, and the environment that shows it the Quanser double."""
    root = tmp_path_factory.mktemp("lab_pc")
    _copy_source(root / "src")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--disable-pip-version-check",
          "-q", str(root / "src"), "-w", str(root / "dist")], cwd=root)
    (wheel,) = (root / "dist").glob("rths-*.whl")
    _run([sys.executable, "-m", "venv", str(root / "venv")], cwd=root)
    python = root / "venv" / "bin" / "python"
    _run([str(python), "-m", "pip", "install", "--no-index", "--no-deps", "--disable-pip-version-check", "-q",
          str(wheel)], cwd=root)
    sdk = root / "sdk"
    (sdk / "quanser").mkdir(parents=True)
    (sdk / "quanser" / "__init__.py").write_text('"""Stand-in for Quanser\'s SDK: the test double."""\n')
    shutil.copy2(REPO / "tests" / "quanser_double.py", sdk / "quanser" / "hardware.py")
    site = Path(np.__file__).resolve().parents[1]
    for name in ("numpy", "numpy.libs"):  # the double's numpy (and its bundled libraries), nothing else
        if (site / name).exists():
            (sdk / name).symlink_to(site / name, target_is_directory=True)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    env.update(PYTHONPATH=str(sdk), PYTHONNOUSERSITE="1")
    work = root / "work"
    work.mkdir()
    return {"root": root, "python": python, "env": env, "work": work, "wheel": wheel}


def _runtime(lab_pc, *args):
    """``python -m rths_runtime ARGS`` on the lab PC: (process, imported modules, where the runtime came from)."""
    dump = lab_pc["work"] / "modules.json"
    out = subprocess.run([str(lab_pc["python"]), "-c", _WRAPPER, str(dump), *map(str, args)], cwd=lab_pc["work"],
                         env=lab_pc["env"], capture_output=True, text=True, timeout=240)
    info = json.loads(dump.read_text())
    return out, info["modules"], info["runtime"]


def _third_party(modules):
    return sorted({m.split(".")[0] for m in modules} - set(sys.stdlib_module_names) - {"rths_runtime"})


def _command(path, seconds=3.0):
    """A smooth table command (m) that starts and ends at rest, as ``rths excite`` writes it (.npz)."""
    t = np.arange(int(seconds * FS)) / FS
    d = 0.004 * np.sin(np.pi * t / seconds) ** 2 * np.sin(2 * np.pi * 2.0 * t)
    return save_record(Record(FS, {"table_cmd": d}, {"table_cmd": "m"}, {"excitation": {"kind": "test"}}), path)


def _lead(fz=20.0, fp=40.0):
    """A unit-DC-gain phase lead (1 + s/wz) / (1 + s/wp), bilinear at FS, as one section."""
    k = 2 * FS
    wz, wp = 2 * math.pi * fz, 2 * math.pi * fp
    b0, b1 = 1 + k / wz, 1 - k / wz
    a0, a1 = 1 + k / wp, 1 - k / wp
    return {"sos": [[b0 / a0, b1 / a0, 0.0, 1.0, a1 / a0, 0.0]], "input": {"name": "table_cmd", "unit": "m"},
            "output": {"name": "table_cmd", "unit": "m"}, "provenance": {"kind": "test lead"}}


def test_the_wheel_needs_nothing_third_party(lab_pc):
    out = _run([str(lab_pc["python"]), "-m", "pip", "list", "--format=json", "--disable-pip-version-check"],
               env=lab_pc["env"])
    installed = {p["name"].lower() for p in json.loads(out.stdout)}
    assert installed - INSTALLER == {"rths"}, installed
    # and the design stack is an extra, not a requirement
    metadata = subprocess.run([str(lab_pc["python"]), "-c", "import importlib.metadata as m; "
                               "print('\\n'.join(m.requires('rths') or []))"], capture_output=True, text=True,
                              env=lab_pc["env"], cwd=lab_pc["work"], check=True).stdout.splitlines()
    assert metadata and all("extra ==" in req for req in metadata), metadata
    assert any(req.startswith("numpy") and 'extra == "design"' in req for req in metadata)


def _realization1_bundle(path):
    """Realization 1 of the twin's two-story structure (bottom story numerical), as ``rths bundle`` builds it.

    No delay compensation: the double's floors are rigid with its table and its sensors have no lag.
    """
    from rths_design.bundles import build_test_bundle
    from rths_design.sysid.building import ShearBuilding
    from rths_runtime.twin.params import TwinParams

    p = TwinParams()
    building = ShearBuilding(list(p.full_floor_masses()), [p.k1, p.k2], [p.c1, p.c2])
    return write_test_bundle(path, build_test_bundle(1, building, 1, FS))


def test_a_test_bundle_runs_on_the_quanser_double(lab_pc, tmp_path):
    cmd = _command(tmp_path / "ground.npz")
    bundle = _realization1_bundle(tmp_path / "r1.json")
    rec = tmp_path / "r1.rec"
    out, modules, where = _runtime(lab_pc, "run", "--bundle", bundle, "--command", cmd, "--rig", "quanser:top",
                                   "-o", rec, "--json")
    assert out.returncode == 0, out.stderr
    assert _third_party(modules) == sorted(ALLOWED), modules
    assert Path(where).is_relative_to(lab_pc["root"] / "venv"), where  # the installed runtime, not the checkout
    summary = json.loads(out.stdout)
    assert summary["samples"] == 3000 and not summary["tripped"] and summary["realization"] == 1
    record = load_record(rec)
    assert record.metadata["closed"] and not record.metadata["truncated"] and record.n == 3000
    assert record.metadata["test"]["realization"] == 1 and record.metadata["command"]["path"] == str(cmd)
    assert record.metadata["configuration"] == "top" and record.metadata["card"] == "quanser:q8_usb:0"
    # the loop closed through the double: V_s = m2 a2 from the measured top floor, the table sent x1 + xg
    m2 = load_test_bundle(bundle).parameters["m2"]
    np.testing.assert_allclose(record["num_Vs"], m2 * record["floor2_acc"], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(record["num_xg"], load_record(cmd)["table_cmd"], rtol=0, atol=1e-15)
    assert 1e-3 < np.max(np.abs(record["num_x1"])) < 0.05
    # the servo follows the command it is sent
    assert np.max(np.abs(record["table_pos"] - record["table_cmd"])) < 1e-3
    assert np.max(np.abs(record["table_pos"])) > 2e-3


def test_a_compensated_playback_runs_on_the_quanser_double(lab_pc, tmp_path):
    cmd = _command(tmp_path / "cmd.npz")
    comp = write_bundle(tmp_path / "comp.json", filter_bundle(FS, {"table": _lead()}))
    rec = tmp_path / "play.rec"
    out, modules, _ = _runtime(lab_pc, "run", "--command", cmd, "--compensator", comp, "--rig", "quanser:table",
                               "-o", rec)
    assert out.returncode == 0, out.stderr
    assert _third_party(modules) == sorted(ALLOWED), modules
    assert "3000 samples" in out.stdout and str(rec) in out.stdout
    record = load_record(rec)
    assert record.metadata["closed"] and record.n == 3000
    assert record.metadata["compensator"] == {"path": str(comp), "filter": "table", "command": "table",
                                              "tolerance": None}  # a bundle from before the tolerance gate
    filtered = load_bundle(comp, fs=FS).make_filter("table").run(load_record(cmd)["table_cmd"].tolist())
    np.testing.assert_allclose(record["table_cmd"], filtered, rtol=0, atol=1e-12)
    assert np.max(np.abs(record["table_pos"] - record["table_cmd"])) < 1e-3


def test_bad_input_on_the_lab_pc_is_one_line(lab_pc, tmp_path):
    cmd = save_record(Record(500.0, {"table_cmd": np.zeros(100)}, {"table_cmd": "m"}), tmp_path / "slow.npz")
    bundle = write_test_bundle(tmp_path / "test.json", B.test_bundle_document(FS, 0, "table"))
    out, _, _ = _runtime(lab_pc, "run", "--bundle", bundle, "--command", cmd, "--rig", "quanser:table",
                         "-o", tmp_path / "r.rec")
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [f"rths_runtime run: error: {cmd}: the command is at 500 Hz, the "
                                               f"bundle runs at 1000 Hz"]
    assert not (tmp_path / "r.rec").exists()


def test_the_design_command_says_how_to_install_the_design_stack(lab_pc):
    out = subprocess.run([str(lab_pc["root"] / "venv" / "bin" / "rths"), "--help"], capture_output=True, text=True,
                         env=lab_pc["env"], cwd=lab_pc["work"], timeout=60)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "pip install 'rths[design]'" in lines[0] and "Traceback" not in out.stderr
