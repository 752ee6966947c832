"""The design notebooks: each runs top to bottom on the twin, and each ``.ipynb`` matches its ``.py``.

The jupytext percent scripts ``notebooks/NN_name.py`` are the source; the paired ``.ipynb`` files are
kept with outputs stripped so diffs stay readable.  Each notebook is executed from its ``.py`` with
nbclient on the ``python3`` kernel of the interpreter running the tests (checked: the kernel reports
the same ``sys.prefix``), in a temporary working directory; any cell error fails the test, and so
does a notebook that writes into ``notebooks/``.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import pytest

jupytext = pytest.importorskip("jupytext")
nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
#: Real ground-motion records beside the checkout, when present: notebook 04 reads RTHS_MOTIONS.
SHARED_MOTIONS = NOTEBOOK_DIR.parents[1] / "shared" / "data" / "ground_motions"
SOURCES = sorted(NOTEBOOK_DIR.glob("[0-9][0-9]_*.py"))
#: s per notebook; the brief asks for < 60 s each on this machine, with room for a loaded CI runner.
CELL_TIMEOUT = 300
#: Appended to each executed notebook: proves which interpreter the kernel is.
PREFIX_PROBE = "import sys; print('KERNEL_PREFIX=' + sys.prefix)"


def _cells(nb):
    """(cell_type, source) pairs: what pairing must preserve."""
    return [(c.cell_type, c.source.strip()) for c in nb.cells]


def _snapshot(folder):
    return {p.name: p.stat().st_mtime_ns for p in folder.iterdir()}


def test_there_are_four_notebooks():
    names = [p.stem for p in SOURCES]
    assert names == ["01_identification", "02_compensation", "03_stability_realization2", "04_run_and_evaluate"]


@pytest.mark.parametrize("source", SOURCES, ids=lambda p: p.stem)
def test_ipynb_is_paired_and_in_sync(source):
    paired = source.with_suffix(".ipynb")
    assert paired.is_file(), f"{paired.name} missing: run `jupytext --sync {source.name}`"
    py_nb = jupytext.read(source)
    ipynb = jupytext.read(paired)
    assert _cells(py_nb) == _cells(ipynb), (
        f"{paired.name} is out of sync with {source.name}: run `jupytext --sync notebooks/{source.name}`")
    formats = ipynb.metadata.get("jupytext", {}).get("formats", "")
    assert "ipynb" in formats and "py:percent" in formats, f"{paired.name}: not paired with py:percent"
    raw = json.loads(paired.read_text())
    for cell in raw["cells"]:
        if cell["cell_type"] == "code":
            assert cell.get("outputs") == [] and cell.get("execution_count") is None, (
                f"{paired.name}: outputs must be stripped (cell starting {cell['source'][:1]!r})")


@pytest.mark.slow
@pytest.mark.parametrize("source", SOURCES, ids=lambda p: p.stem)
def test_notebook_runs_top_to_bottom(source, tmp_path, monkeypatch):
    # A forced non-interactive backend would keep the figures out of the notebook.
    monkeypatch.delenv("MPLBACKEND", raising=False)
    if SHARED_MOTIONS.is_dir():
        monkeypatch.setenv("RTHS_MOTIONS", str(SHARED_MOTIONS))
    nb = jupytext.read(source)
    nb.cells.append(nbformat.v4.new_code_cell(PREFIX_PROBE))
    before = _snapshot(NOTEBOOK_DIR)
    client = nbclient.NotebookClient(nb, timeout=CELL_TIMEOUT, kernel_name="python3",
                                     resources={"metadata": {"path": str(tmp_path)}})
    started = time.perf_counter()
    client.execute()  # raises CellExecutionError on the first failing cell
    elapsed = time.perf_counter() - started

    probe = "".join(o.get("text", "") for o in nb.cells[-1].outputs)
    assert f"KERNEL_PREFIX={sys.prefix}" in probe, f"the kernel is not this interpreter: {probe!r}"
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert images >= 1, f"{source.name}: no inline figure"
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.get("output_type") == "error"]
    assert not errors
    assert _snapshot(NOTEBOOK_DIR) == before, f"{source.name} wrote into notebooks/"
    print(f"{source.name}: {elapsed:.1f} s, {images} figures")
    if os.environ.get("RTHS_NOTEBOOK_TIMING"):
        assert elapsed < 60.0, f"{source.name} took {elapsed:.1f} s (target < 60 s)"
