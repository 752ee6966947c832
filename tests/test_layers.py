"""The import rule of docs/architecture.md, checked on the source: every ``import`` of every module (ast).

* ``rths_runtime`` never imports ``rths_design``;
* ``rths_runtime`` outside ``twin/`` imports only the standard library and ``rths_runtime`` (the card's lazy
  import of Quanser's SDK and the numpy it needs is the one exception);
* ``rths_design`` imports ``rths_runtime.twin`` only from ``workflows/``, ``lab.py`` and
  ``compensation/twin_check.py``;
* inside ``rths_design`` imports point down the layers: cli, workflows, lab -> bundles, evaluation,
  report -> stability, compensation -> sysid -> io -> errors, limits -> rths_runtime.

Imports inside functions count (they are where the design side keeps its heavy ones).  Every exception that
exists today is listed once, in :data:`EXCEPTIONS`; an exception that no longer occurs fails too, so the list
only shrinks (it is empty: no design module outside the twin's users reads the twin).  The twin rule is also
checked at run time: every other design module, imported in a fresh interpreter, leaves ``rths_runtime.twin``
unloaded.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: Design layers, lowest first: a module may import its own layer and the layers below (``rths_runtime``
#: is below them all).  Keys are the first name under ``rths_design``.
DESIGN_LAYERS = (
    ("errors", "limits"),
    ("io",),
    ("sysid",),
    ("stability", "compensation"),
    ("bundles", "evaluation", "report"),
    ("workflows", "lab", "cli"),
)
#: Where the design side may use the simulated twin (``rths_runtime.twin``).
TWIN_USERS = ("rths_design.workflows", "rths_design.lab", "rths_design.compensation.twin_check")
#: Third-party packages the runtime outside twin/ may import: Quanser's SDK and its numpy, in the card only.
SDK = {"rths_runtime.card": {"quanser", "numpy"}}

#: The exceptions that exist today: (importing module, imported module) -> why.  None: a design for a rig
#: takes every physical number identified or given (the twin's truth is in rths_design.workflows.twin_truth).
EXCEPTIONS = {}


def _module_name(path):
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path):
    """``(imported module, line)`` of every import in ``path``, relative ones resolved."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            if node.module is None:  # from . import x: x is a module of the package
                for alias in node.names:
                    yield f"{module}.{alias.name}", node.lineno
            else:
                yield module, node.lineno


def _all_imports(package):
    return [(_module_name(path), imported, f"{path.relative_to(REPO)}:{line}")
            for path in sorted((REPO / package).rglob("*.py")) if "__pycache__" not in path.parts
            for imported, line in _imports(path)]


def _within(name, prefix):
    return name == prefix or name.startswith(prefix + ".")


def _violations():
    """Every (importer, imported) -> (where, rule) that breaks the rule, exceptions included."""
    found = {}
    for module, imported, where in _all_imports("rths_runtime"):
        top = imported.split(".")[0]
        if top == "rths_design":
            found[module, imported] = (where, "the runtime imports the design side")
        elif (not _within(module, "rths_runtime.twin") and top not in sys.stdlib_module_names
              and top != "rths_runtime" and top not in SDK.get(module, ())):
            found[module, imported] = (where, "the runtime's control path imports a third-party package")
    layer = {name: k for k, names in enumerate(DESIGN_LAYERS) for name in names}
    for module, imported, where in _all_imports("rths_design"):
        if _within(imported, "rths_runtime.twin") and not any(_within(module, p) for p in TWIN_USERS):
            found[module, imported] = (where, "the design side uses the twin outside workflows/lab/twin_check")
        if not _within(imported, "rths_design") or imported == "rths_design":
            continue
        mine, theirs = module.split(".")[1:2], imported.split(".")[1]
        if mine and layer[mine[0]] < layer[theirs]:
            found[module, imported] = (where, f"imports up the layers ({mine[0]} -> {theirs})")
    return found


def test_every_design_module_has_a_layer():
    top = REPO / "rths_design"
    names = {p.stem for p in top.glob("*.py")} | {p.name for p in top.iterdir() if p.is_dir() and any(p.glob("*.py"))}
    names.discard("__init__")
    known = {name for names_ in DESIGN_LAYERS for name in names_}
    assert names <= known, f"put these in DESIGN_LAYERS (and docs/architecture.md): {sorted(names - known)}"


def test_imports_follow_the_layers():
    found = _violations()
    new = {key: value for key, value in found.items() if key not in EXCEPTIONS}
    assert not new, "\n".join(f"{where}: {a} imports {b}: {rule}" for (a, b), (where, rule) in sorted(new.items()))


def test_every_listed_exception_still_exists():
    gone = sorted(set(EXCEPTIONS) - set(_violations()))
    assert not gone, f"no longer needed, remove from EXCEPTIONS: {gone}"


@pytest.mark.parametrize("where, source, line, rule", [
    ("rths_runtime/loops", "import rths_design.io\n", 1, "the runtime imports the design side"),
    ("rths_runtime/loops", "def f():\n    import numpy\n", 2, "third-party"),
    ("rths_runtime/loops", "from ..twin import card\n", None, None),
    ("rths_design/io", "from rths_runtime.twin.card import TwinCard\n", 1, "uses the twin"),
    ("rths_design/sysid", "from ..compensation import inverse\n", 1, "up the layers (sysid -> compensation)"),
    ("rths_design/cli", "from rths_design.sysid import fit\n", None, None),
])
def test_the_checker_sees_a_bad_import(tmp_path, monkeypatch, where, source, line, rule):
    """A probe module in an empty copy of the layout is flagged (or, for an allowed import, not)."""
    for package in ("rths_runtime", "rths_design"):
        (tmp_path / package).mkdir()
    (tmp_path / where).mkdir()
    (tmp_path / where / "probe.py").write_text(source)
    monkeypatch.setattr(sys.modules[__name__], "REPO", tmp_path)
    found = _violations()
    if rule is None:
        assert found == {}
    else:
        ((place, message),) = found.values()
        assert place == f"{where}/probe.py:{line}" and rule in message


def _design_modules():
    """Every ``rths_design`` module that is not a twin user (:data:`TWIN_USERS`)."""
    names = [_module_name(path) for path in sorted((REPO / "rths_design").rglob("*.py"))
             if "__pycache__" not in path.parts]
    return [n for n in names if not any(_within(n, p) for p in TWIN_USERS)]


_PROBE = """
import importlib, sys
loaded = {}
for name in sys.argv[1:]:
    importlib.import_module(name)
    twin = sorted(m for m in sys.modules if m == "rths_runtime.twin" or m.startswith("rths_runtime.twin."))
    if twin:
        print(name + ": " + ", ".join(twin))
        break
"""


def test_no_design_module_loads_the_twin():
    """Imported in a fresh interpreter, no design module outside the twin's users loads ``rths_runtime.twin``.

    All of them are imported in one process (an import only adds modules), stopping at the first that
    loaded the twin, and named.  This is the import graph at run time; imports inside functions are the
    source check's (:func:`test_imports_follow_the_layers`).
    """
    modules = _design_modules()
    assert len(modules) > 50 and "rths_design.bundles" in modules and "rths_design.stability.driveloop" in modules
    done = subprocess.run([sys.executable, "-c", _PROBE, *modules], capture_output=True, text=True, timeout=300,
                          cwd=REPO)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout == "", f"loads the twin: {done.stdout.strip()}"


def test_the_probe_sees_a_module_that_loads_the_twin():
    """The same probe reports the first module after which the twin is loaded (the check can fail)."""
    done = subprocess.run([sys.executable, "-c", _PROBE, "rths_design.bundles", "rths_runtime.twin.params"],
                          capture_output=True, text=True, timeout=300, cwd=REPO)
    assert done.stdout.startswith("rths_runtime.twin.params: rths_runtime.twin")
