"""The HTML report: self-contained, generic over sections, every figure embedded byte for byte."""

import base64
import json
import math
import re
from html.parser import HTMLParser

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from rths_design.errors import InputError
from rths_design.report import PAPER_ROWS, format_value, render_report, write_report
from rths_design.workflows.demo import summary_jsonable as plain


def _png(path, seed=0):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(2, 1.5))
    ax.plot(np.random.default_rng(seed).normal(size=20))
    fig.savefig(path, dpi=50)
    plt.close(fig)
    return path.read_bytes()


class _Collect(HTMLParser):
    """Tables as lists of rows of cell text, and the img sources."""

    def __init__(self):
        super().__init__()
        self.tables, self.imgs, self._cell = [], [], None

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = ""
        elif tag == "img":
            self.imgs.append(dict(attrs)["src"])

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.tables[-1][-1].append(self._cell)
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell += data


def _summary():
    return {
        "schema": "rths.demo/1", "elapsed_s": 1.5, "titles": {"a": "Step A <first>", "b": "Step B"},
        "figures": {"fa": "fa.png", "fb": "fb.png"},
        "log": ["1/2 step a", "2/2 step b"],
        "steps": {
            "a": {"figures": ["fa"], "value": 0.123456789, "nested": {"margin": "inf"},
                  "tables": [{"title": "T1", "columns": ["x", "y"], "rows": [["r & 1", 2.0], ["r2", "NO"]]}],
                  "paper": [{"key": "top_mode_hz", "quantity": "top story alone", "paper": 2.47,
                             "measured": 2.5, "reference": 2.46, "unit": "Hz"}],
                  "runs": [{"name": "BLWN", "tripped": False, "overruns": 3, "events": []}]},
            "c": {"runs": [{"name": "rig", "tripped": False, "overruns": 0,
                            "events": [{"t": 0.5, "kind": "limit", "message": "DI1 " + "x" * 200}]}]},
            "b": {"figures": ["fb"],
                  "runs": [{"name": "quake", "tripped": True, "overruns": 0, "events": ["limit DI1"],
                            "reason": "limit switch"}]},
        },
    }


@pytest.fixture
def run_dir(tmp_path):
    blobs = {name: _png(tmp_path / name, seed=i) for i, name in enumerate(("fa.png", "fb.png"))}
    return tmp_path, blobs


def test_figures_are_embedded_byte_for_byte_and_nothing_is_external(run_dir):
    out, blobs = run_dir
    page = render_report(_summary(), out)
    p = _Collect()
    p.feed(page)
    assert len(p.imgs) == 2
    decoded = [base64.b64decode(src.split(",", 1)[1]) for src in p.imgs]
    assert decoded == [blobs["fa.png"], blobs["fb.png"]]  # in step order
    assert all(src.startswith("data:image/png;base64,") for src in p.imgs)
    assert not re.search(r"""(?:src|href)=["'](?!data:)""", page)
    assert "<script" not in page


def test_section_tables_paper_rows_and_run_log(run_dir):
    out, _ = run_dir
    p = _Collect()
    p.feed(render_report(_summary(), out))
    by_header = {tuple(t[0]): t[1:] for t in p.tables if t}
    assert by_header[("x", "y")] == [["r & 1", "2"], ["r2", "NO"]]  # escaped on the way in, text on the way out
    paper = by_header[("quantity", "paper", "measured", "reference", "measured vs paper (%)", "unit", "note")]
    supplied = paper[0]
    assert supplied[:4] == ["top story alone", "2.47", "2.5", "2.46"]
    assert float(supplied[4]) == pytest.approx(100 * (2.5 - 2.47) / 2.47, rel=1e-3)
    pending = {r[0]: r for r in paper[1:]}
    # every paper figure not measured by a step is listed as pending, the supplied one is not
    assert set(pending) == {q for k, (q, *_) in PAPER_ROWS.items() if k != "top_mode_hz"}
    assert all(r[2] == "pending" for r in pending.values())
    log = by_header[("step", "run", "status", "overruns", "events", "events (first 5)", "reason")]
    long_event = ("0.500 s limit: DI1 " + "x" * 200)[:87] + "..."  # rig event dicts: one line of 90
    assert log == [["a", "BLWN", "completed", "3", "0", "-", "-"],
                   ["c", "rig", "completed", "0", "1", long_event, "-"],
                   ["b", "quake", "NO", "0", "1", "limit DI1", "limit switch"]]


def test_titles_are_escaped(run_dir):
    out, _ = run_dir
    page = render_report(_summary(), out)
    assert "Step A &lt;first&gt;" in page and "<first>" not in page


def test_write_report_reads_summary_json(run_dir):
    out, blobs = run_dir
    (out / "summary.json").write_text(json.dumps(_summary()))
    path = write_report(out)
    assert path == out / "report.html"
    assert base64.b64encode(blobs["fb.png"]).decode() in path.read_text()


def test_bad_inputs_name_the_problem(run_dir, tmp_path):
    out, _ = run_dir
    s = _summary()
    s["figures"]["fa"] = "missing.png"
    with pytest.raises(InputError, match=r"missing\.png: figure file missing"):
        render_report(s, out)
    s = _summary()
    s["steps"]["a"]["figures"] = ["nope"]
    with pytest.raises(InputError, match="figure 'nope'"):
        render_report(s, out)
    with pytest.raises(InputError, match="'steps'"):
        render_report({"figures": {}}, out)
    with pytest.raises(InputError, match="summary.json: cannot read"):
        write_report(tmp_path / "empty")
    (tmp_path / "summary.json").write_text("{broken")
    with pytest.raises(InputError, match="summary.json: not valid JSON"):
        write_report(tmp_path)


def test_format_value_conventions():
    assert format_value(None) == "-"
    assert format_value(float("nan")) == "-"
    assert format_value(math.inf) == "inf" and format_value(-math.inf) == "-inf"
    assert format_value(True) == "yes" and format_value(3) == "3"
    assert format_value(3.14159265) == "3.142"


@given(st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
                    lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=4), kids, max_size=4),
                    max_leaves=20))
def test_plain_gives_strict_json_that_keeps_finite_numbers(obj):
    doc = plain(obj)
    text = json.dumps(doc, allow_nan=False)  # raises on nan/inf left behind

    def same(a, b):
        if isinstance(a, float) and math.isnan(a):
            return b is None
        if isinstance(a, float) and math.isinf(a):
            return b == ("inf" if a > 0 else "-inf")
        if isinstance(a, dict):
            return list(map(str, a)) == list(b) and all(same(v, b[str(k)]) for k, v in a.items())
        if isinstance(a, (list, tuple)):
            return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
        return a == b and type(a) is type(b)

    assert same(obj, json.loads(text))


def test_plain_converts_numpy():
    doc = plain({"a": np.float64(2.5), "b": np.arange(3), "c": np.bool_(True), "d": np.array([np.inf])})
    assert doc == {"a": 2.5, "b": [0, 1, 2], "c": True, "d": ["inf"]}
    assert type(doc["b"][0]) is int


def test_only_the_explicit_verdict_no_is_flagged(run_dir):
    out, _ = run_dir
    s = _summary()
    s["steps"]["a"]["tables"] = [{"title": "v", "columns": ["a", "b", "c", "d"], "rows": [[0, False, "NO", 0.0]]}]
    page = render_report(s, out)
    row = re.search(r"<th>a</th><th>b</th><th>c</th><th>d</th></tr><tr>(.*?)</tr>", page).group(1)
    assert row == '<td>0</td><td>no</td><td class="bad">NO</td><td>0</td>'
