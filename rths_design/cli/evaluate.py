"""``rths evaluate``: tracking and response errors of a test against a reference test.

``rths evaluate RECORD --reference RECORD [--gains MODEL.json] [--no-align] [--channels CH ...] [--lowpass HZ]
[--modes N --input CH] [--json]``

Criteria of the RTHS benchmark (Silva et al. 2020): tracking delay by
cross-correlation, normalized RMS and peak tracking errors for every
command/measurement pair in RECORD, and normalized RMS and peak response errors
per floor against the reference, both low-passed at 20 Hz (zero phase) unless
told otherwise.  With ``--modes N --input CH`` the FRFs from CH to the response
channels of both records are compared too (modal frequencies, damping, peaks).

A hybrid test (``rths run --bundle``) is compared as a lab compares it, on
both floors: the physical floor's accelerometer and the numerical floor
(``num_a1``/``num_a2``, moved to the accelerometers' lag), the test aligned on
the reference by the measured table motion of both (Realization 1: table
position less the numerical ``x1``; ``--no-align`` compares sample by
sample).  ``--gains MODEL.json`` divides every accelerometer of both records
by its sensitivity as ``rths building --sensor-gains --calibrate-from RECORD``
identified it; without it the nominal sensitivities stand.
"""

from __future__ import annotations

from rths_design.cli import emit
from rths_design.cli._common import COUNT, POSITIVE, add_strict_option, subcommand

__all__ = ["register"]


def _arguments(p):
    p.add_argument("record", metavar="RECORD", help="the test's record")
    p.add_argument("--reference", required=True, metavar="RECORD", help="the reference test's record")
    p.add_argument("--gains", default=None, metavar="MODEL.json",
                   help="the accelerometers' sensitivities (rths building --sensor-gains): each measured "
                        "acceleration is divided by its own")
    p.add_argument("--no-align", action="store_true",
                   help="a hybrid test: compare sample by sample, not aligned on the measured table motion")
    p.add_argument("--channels", nargs="+", metavar="CH", default=None,
                   help="response channels (default floor1_acc floor2_acc, those present)")
    p.add_argument("--lowpass", type=POSITIVE, default=None, metavar="HZ",
                   help="zero-phase low-pass before comparing responses (default 20 Hz)")
    p.add_argument("--modes", type=COUNT, default=None, metavar="N", help="also compare N modes of the FRFs")
    p.add_argument("--input", default=None, metavar="CH", help="FRF input channel for --modes")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    add_strict_option(p)


def _gains(path):
    """Channel -> sensitivity from a building document's ``sensor_gains`` (one-line errors)."""
    from rths_design.errors import InputError
    from rths_design.sysid._document import read_json
    from rths_design.sysid.delays import read_sensor_gains

    found = read_sensor_gains(read_json(path, "shear building")[0], str(path))
    if found is None:
        raise InputError(f"--gains {path}: has no sensor_gains (write them with rths building --sensor-gains "
                         f"--calibrate-from RECORD -o MODEL.json)")
    return found[0]


def _modes(record, input_ch, outputs, n_modes):
    from rths_design.sysid.frf_estimation import frf_from_record
    from rths_design.sysid.modal import ModalFit

    frf = frf_from_record(record, input_ch, outputs, method="lpm", band=(0.2, 30.0))
    return ModalFit(n_modes=n_modes, band=(0.3, 10.0)).fit(frf).modes_


def _run(args):
    from rths_design.errors import InputError
    from rths_design.evaluation import LOWPASS_HZ, RESPONSE_CHANNELS, evaluate_records
    from rths_design.io import load_record

    if (args.modes is None) != (args.input is None):
        raise InputError("--modes and --input go together")
    record = load_record(args.record, strict=args.strict)
    reference = load_record(args.reference, strict=args.strict)
    for path, rec in ((args.record, record), (args.reference, reference)):
        kept = rec.metadata.get("damage", {}).get("kept", [0])
        if kept[0]:  # the comparison is sample by sample from the start of the run
            raise InputError(f"{path}: damaged record: its longest intact run starts at sample {kept[0]}, not "
                             f"at the start of the run; evaluate compares whole runs")
    channels = args.channels or RESPONSE_CHANNELS
    gains = _gains(args.gains) if args.gains else None
    result = evaluate_records(record, reference, channels, args.lowpass or LOWPASS_HZ, gains=gains,
                              align=not args.no_align)
    summary = result.to_dict()
    lines = [f"{result.samples} samples compared; responses low-passed at {result.lowpass_hz:g} Hz (zero phase)"]
    if result.realization:
        lines.append(f"Realization {result.realization} test: " + (
            f"aligned on the reference's measured table motion (lag {1e3 * result.alignment_s:+.2f} ms)"
            if result.alignment_s is not None and not args.no_align else "compared sample by sample (--no-align)"))
    lines.append("accelerometers divided by their sensitivities: " + ", ".join(
        f"{ch} {g:.4f}" for ch, g in result.gains.items()) if result.gains else
        "accelerometers at their nominal sensitivities (no --gains)")
    for pair, t in result.tracking.items():
        lines.append(f"tracking {pair}: delay {1e3 * t['delay_s']:.2f} ms, NRMSE {100 * t['nrmse']:.2f} %, "
                     f"peak error {100 * t['peak_error']:.2f} %")
    for ch, r in result.responses.items():
        lines.append(f"response {ch}: NRMSE {100 * r['nrmse']:.2f} %, peak {r['peak']:.3g} vs "
                     f"{r['reference_peak']:.3g} ({100 * r['peak_error']:.2f} %)")
    if args.modes:
        outputs = list(result.responses)
        test_modes = _modes(record, args.input, outputs, args.modes)
        ref_modes = _modes(reference, args.input, outputs, args.modes)
        rows = []
        for j, (a, b) in enumerate(zip(test_modes, ref_modes)):
            rows.append({"mode": j + 1, "freq_hz": a.freq_hz, "reference_freq_hz": b.freq_hz,
                         "freq_error": (a.freq_hz - b.freq_hz) / b.freq_hz, "damping": a.damping,
                         "reference_damping": b.damping})
            lines.append(f"mode {j + 1}: {a.freq_hz:.4f} Hz vs {b.freq_hz:.4f} Hz "
                         f"({100 * rows[-1]['freq_error']:+.2f} %), damping {100 * a.damping:.2f} % vs "
                         f"{100 * b.damping:.2f} %")
        summary["modes"] = rows
    emit(args, summary, "\n".join(lines))
    return 0


register = subcommand("evaluate", __doc__, "tracking and response errors against a reference test", _arguments, _run,
                      inputs=[("record", ""), ("reference", "--reference"), ("gains", "--gains")])
