"""``rths demo``: the main workflow on the simulated twin, with figures, summary.json and report.html."""

from __future__ import annotations

import sys

from rths_design.cli import emit

__all__ = ["register"]


def register(subparsers):
    """Add ``demo`` to the ``rths`` parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The ``rths`` parser's subcommand collection.
    """
    p = subparsers.add_parser("demo", help="run the main workflow on the twin (figures, summary.json, report.html)",
                              description=__doc__.splitlines()[0])
    p.add_argument("-o", "--output", default="out", metavar="DIR", help="output folder (default out)")
    p.add_argument("--motions", metavar="DIR",
                   help="folder of real ground-motion records (PEER AT2); without it a seeded Kanai-Tajimi "
                        "motion stands in")
    p.add_argument("--quick", action="store_true", help="shorter records (a smoke run; targets assume full length)")
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed of excitations and twin (default 0)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=_run)


def _ms(x):
    return x if isinstance(x, str) else f"{1e3 * x:.3f} ms"


def _run(args):
    from pathlib import Path

    from rths_design.workflows.demo import run_demo
    from rths_design.errors import InputError

    if args.motions is not None and not Path(args.motions).is_dir():
        raise InputError(f"--motions {args.motions}: no such folder")
    log = (lambda line: print(line, file=sys.stderr)) if args.json else print
    summary = run_demo(args.output, motions_dir=args.motions, quick=args.quick, seed=args.seed, log=log)
    camp = summary["steps"].get("campaign", {})
    full = summary["steps"]["blwn_full"]["modes"]
    top = summary["steps"]["blwn_top"]["modes"]
    eq = summary["steps"]["earthquake_full"]
    comp = summary["steps"].get("compensation", {}).get("channels", {})
    loops = summary["steps"].get("stability", {}).get("loops", {})
    pct = (lambda v: "-" if v is None else f"{100 * v:.2f} %")
    lines = ["", f"campaign {camp.get('status')} (exit {camp.get('exit_code')}): {camp.get('state_file')}",
             *(f"  {t['test']} {t['motion']}: scale {t['scale'] if t['scale'] is None else format(t['scale'], '.3g')}"
               f", NRMSE floor 1 {pct(t['floor1_nrmse'])}, floor 2 {pct(t['floor2_nrmse'])}"
               + ("" if t["status"] == "done" else f" ({t['status']})") for t in camp.get("tests", [])),
             "", "mode   identified   twin truth   error", *(
        f"full {m['mode']}  {m['freq_hz']:7.4f} Hz  {m['true_freq_hz']:7.4f} Hz  {100 * m['freq_error']:+.2f} %"
        for m in full),
        f"top 1   {top[0]['freq_hz']:7.4f} Hz  {top[0]['true_freq_hz']:7.4f} Hz  {100 * top[0]['freq_error']:+.2f} %",
        f"earthquake {eq['motion']} at scale {eq['scale']:.3g}: peak floor 2 {eq['peak_floor2_acc']:.2f} m/s^2, "
        f"tripped {eq['tripped']}",
        *(f"{ch:<11} compensated {c['compensated']['gain_db']:.2f} dB / {c['compensated']['phase_deg']:.2f} deg "
          f"({'meets' if c['meets_tolerance'] else 'misses'} +/-0.5 dB, +/-3 deg)" for ch, c in comp.items()),
        *(f"{real} {label}: margin {_ms(s['margin']['tau'])}, delay present {_ms(s['delay_present'])}, "
          f"{'stable' if s['stable_at_present_delay'] else 'UNSTABLE'} there" for real, pair in loops.items()
          for label, s in pair.items()),
        f"report.html, figures and summary.json in {args.output}/ ({summary['elapsed_s']:.0f} s)"]
    emit(args, summary, "\n".join(lines))
    return 0
