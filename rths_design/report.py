"""One self-contained HTML report of a demo (or any run summary) with its figures embedded.

:func:`write_report` reads a summary (the dict
:func:`rths_design.workflows.demo.run_demo` returns, or ``out/summary.json``)
and writes ``out/report.html``: one file,
figures embedded as base64 PNG (``data:`` URIs), inline CSS, no scripts and no
external assets, so it can be mailed or archived on its own.

The report is generic over sections: for each entry of ``summary["steps"]``
(in order) it shows the title (``summary["titles"]``), the section's
``tables`` (``{"title", "columns", "rows"}``), its figures (names listed in
the section's ``figures``, files from ``summary["figures"]``) and the other
scalar numbers of the section as a key/value table.  Two tables are gathered
across sections:

* the comparison with the paper: every section's ``paper`` rows, plus a
  "pending" row for each figure of :data:`PAPER_ROWS` no section supplied
  (Realization 1's second mode until the Realization 1 step exists);
* the run log: every section's ``runs`` (trips, interlock events, overruns)
  and the progress lines ``summary["log"]``.

Numbers are shown with four significant digits; the full values are in
``summary.json``.
"""

from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path

from rths_design.errors import InputError

__all__ = ["PAPER_ROWS", "render_report", "write_report", "format_value", "main"]

#: Paper figures the comparison always lists: key -> (quantity, paper value, unit, reference note).
PAPER_ROWS = {
    "full_mode_1_hz": ("two-story structure, mode 1", 1.32, "Hz", ""),
    "full_mode_2_hz": ("two-story structure, mode 2", 3.58, "Hz", ""),
    "top_mode_hz": ("top story alone", 2.47, "Hz", ""),
    "r1_second_mode_hz": ("Realization 1 second mode (measured)", 3.74, "Hz",
                          "paper: 3.74 Hz against 3.58 Hz for the full structure"),
}

_CSS = """
body { font-family: sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.3em; border-bottom: 1px solid #ccc; margin-top: 2em; }
h3 { font-size: 1.05em; margin-bottom: 0.3em; }
table { border-collapse: collapse; margin: 0.5em 0 1em 0; font-size: 0.85em; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #f0f0f0; } td:first-child, th:first-child { text-align: left; }
td.text { text-align: left; } td.bad { color: #b00; font-weight: bold; } td.pending { color: #888; font-style: italic; }
figure { margin: 1em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
pre { background: #f7f7f7; padding: 0.6em; font-size: 0.8em; overflow-x: auto; }
"""

#: Section keys shown elsewhere (tables, figures) or too bulky for the key/value table.
_SKIP = {"tables", "paper", "runs", "figures", "log"}


def format_value(value):
    """Text of one table cell: 4 significant digits for floats, "inf", "-" for missing.

    Parameters
    ----------
    value : object
        Number, string, bool, None.

    Returns
    -------
    str
    """
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "-"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return f"{value:.4g}"
    return str(value)


#: Verdicts flagged like "NO": a campaign step that refused, tripped, failed or was blocked, as its section
#: writes them (upper case: the quantity names "tripped"... of the key/value tables are not verdicts).
_BAD_STATUS = ("REFUSED", "TRIPPED", "FAILED", "BLOCKED")


def _cell(value):
    text = html.escape(format_value(value))
    # only the explicit verdict "NO" and a stopped step are flagged: a 0 or a False setting is not a failure
    if isinstance(value, str) and (value == "NO" or value.startswith(_BAD_STATUS)):
        cls = ' class="bad"'
    elif isinstance(value, str) and value == "pending":
        cls = ' class="pending"'
    elif isinstance(value, str) and value not in ("inf", "-inf"):
        cls = ' class="text"'
    else:
        cls = ""
    return f"<td{cls}>{text}</td>"


def _table(title, columns, rows):
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in columns)
    body = "".join("<tr>" + "".join(_cell(v) for v in row) + "</tr>" for row in rows)
    caption = f"<h3>{html.escape(str(title))}</h3>" if title else ""
    return f"{caption}<table><tr>{head}</tr>{body}</table>"


def _figure(name, path):
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return (f'<figure><img alt="{html.escape(name)}" src="data:image/png;base64,{data}">'
            f"<figcaption>{html.escape(name)} ({html.escape(Path(path).name)})</figcaption></figure>")


def _flatten(obj, prefix=""):
    """Scalar leaves of nested dicts as (dotted key, value); lists of scalars joined."""
    out = []
    for k, v in obj.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.extend(_flatten(v, key + "."))
        elif isinstance(v, list):
            if v and all(not isinstance(x, (dict, list)) for x in v) and len(v) <= 8:
                out.append((key, ", ".join(format_value(x) for x in v)))
        else:
            out.append((key, v))
    return out


def _paper_rows(steps):
    rows, seen = [], set()
    for section in steps.values():
        for r in section.get("paper", []) or []:
            seen.add(r.get("key"))
            measured, paper = r.get("measured"), r.get("paper")
            diff = (100 * (measured - paper) / paper
                    if isinstance(measured, (int, float)) and isinstance(paper, (int, float)) and paper else None)
            rows.append([r.get("quantity", r.get("key")), paper, measured, r.get("reference"), diff,
                         r.get("unit", ""), r.get("note", "")])
    for key, (quantity, paper, unit, note) in PAPER_ROWS.items():
        if key not in seen:
            rows.append([quantity, paper, "pending", None, None, unit, note or "no step measured it yet"])
    return rows


def _event_text(event, width=90):
    """One line for a run event: the rig's ``{"t", "kind", "message"}`` dicts or any text."""
    if isinstance(event, dict):
        t = event.get("t")
        head = f"{t:.3f} s " if isinstance(t, (int, float)) else ""
        text = f"{head}{event.get('kind', 'event')}: {event.get('message', '')}"
    else:
        text = str(event)
    return text if len(text) <= width else text[: width - 3] + "..."


def _run_rows(steps):
    rows = []
    for key, section in steps.items():
        for r in section.get("runs", []) or []:
            events = r.get("events") or []
            rows.append([key, r.get("name"), "NO" if r.get("tripped") else "completed", r.get("overruns"),
                         len(events), "; ".join(_event_text(e) for e in events[:5]) or "-", r.get("reason") or "-"])
    return rows


def _load_summary(out):
    path = Path(out) / "summary.json"
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from exc
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from exc


def render_report(summary, figure_dir, title="rths demo on the simulated twin"):
    """The report as one HTML string.

    Parameters
    ----------
    summary : dict
        A run summary (see the module docstring); needs ``steps``.
    figure_dir : str or Path
        Folder the figure file names of ``summary["figures"]`` are relative to.
    title : str
        Page title.

    Returns
    -------
    str
        A complete HTML document with every figure embedded.

    Raises
    ------
    InputError
        No ``steps`` in the summary, or a listed figure file is missing.
    """
    if not isinstance(summary, dict) or not isinstance(summary.get("steps"), dict):
        raise InputError("summary: expected a dict with a 'steps' mapping (a run_demo summary)")
    figure_dir = Path(figure_dir)
    steps, figures, titles = summary["steps"], summary.get("figures", {}), summary.get("titles", {})
    parts = [f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>"]
    facts = [(k, summary.get(k)) for k in ("schema", "fs_hz", "quick", "elapsed_s") if k in summary]
    parts.append(_table("", ["run", "value"], facts))
    parts.append("<h2>Comparison with the paper</h2>")
    parts.append(_table("", ["quantity", "paper", "measured", "reference", "measured vs paper (%)", "unit", "note"],
                        _paper_rows(steps)))
    for i, (key, section) in enumerate(steps.items()):
        parts.append(f"<h2>{i + 1}. {html.escape(titles.get(key, key))}</h2>")
        for t in section.get("tables", []) or []:
            parts.append(_table(t.get("title", ""), t.get("columns", []), t.get("rows", [])))
        for name in section.get("figures", []) or []:
            if name not in figures:
                raise InputError(f"summary: step {key} lists figure {name!r} that summary['figures'] lacks")
            path = figure_dir / figures[name]
            if not path.is_file():
                raise InputError(f"{path}: figure file missing (step {key})")
            parts.append(_figure(name, path))
        rest = [(k, v) for k, v in _flatten({k: v for k, v in section.items() if k not in _SKIP})]
        if rest:
            parts.append("<details><summary>all numbers of this step</summary>"
                         + _table("", ["quantity", "value"], rest) + "</details>")
    parts.append("<h2>Run log</h2>")
    parts.append(_table("Runs on the twin: interlocks, trips and overruns (the compensation step's runs are "
                        "not logged by check_twin)",
                        ["step", "run", "status", "overruns", "events", "events (first 5)", "reason"],
                        _run_rows(steps)))
    log = summary.get("log") or []
    if log:
        parts.append("<h3>Progress</h3><pre>" + html.escape("\n".join(str(x) for x in log)) + "</pre>")
    parts.append("</body></html>\n")
    return "".join(parts)


def write_report(out, summary=None, path=None):
    """Write ``report.html`` for the run in ``out``.

    Parameters
    ----------
    out : str or Path
        Folder with the figures (and ``summary.json`` when ``summary`` is None).
    summary : dict, optional
        The run summary; default read from ``out/summary.json``.
    path : str or Path, optional
        Where to write; default ``out/report.html``.

    Returns
    -------
    Path
        The file written.
    """
    out = Path(out)
    summary = _load_summary(out) if summary is None else summary
    path = out / "report.html" if path is None else Path(path)
    path.write_text(render_report(summary, out), encoding="utf-8")
    return path


def main(argv=None):
    """``python -m rths_design.report OUT``: (re)write ``OUT/report.html`` from ``OUT/summary.json``.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit code, 0 on success.
    """
    import argparse

    p = argparse.ArgumentParser(prog="python -m rths_design.report",
                                description="(re)write OUT/report.html from OUT/summary.json")
    p.add_argument("out", help="folder with summary.json and the figures")
    args = p.parse_args(argv)
    print(write_report(args.out))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
