"""``rths evaluate``: tracking and response errors of a test against a reference test.

``rths evaluate RECORD --reference RECORD [--channels CH ...] [--lowpass HZ] [--modes N --input CH] [--json]``

Criteria of the RTHS benchmark (Silva et al. 2020): tracking delay by
cross-correlation, normalized RMS and peak tracking errors for every
command/measurement pair in RECORD, and normalized RMS and peak response errors
per floor against the reference, both low-passed at 20 Hz (zero phase) unless
told otherwise.  With ``--modes N --input CH`` the FRFs from CH to the response
channels of both records are compared too (modal frequencies, damping, peaks).
"""

from __future__ import annotations

from rths_design.cli import emit
from rths_design.cli._common import subcommand

__all__ = ["register"]


def _arguments(p):
    p.add_argument("record", metavar="RECORD", help="the test's record")
    p.add_argument("--reference", required=True, metavar="RECORD", help="the reference test's record")
    p.add_argument("--channels", nargs="+", metavar="CH", default=None,
                   help="response channels (default floor1_acc floor2_acc, those present)")
    p.add_argument("--lowpass", type=float, default=None, metavar="HZ",
                   help="zero-phase low-pass before comparing responses (default 20 Hz)")
    p.add_argument("--modes", type=int, default=None, metavar="N", help="also compare N modes of the FRFs")
    p.add_argument("--input", default=None, metavar="CH", help="FRF input channel for --modes")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")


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
    record = load_record(args.record)
    reference = load_record(args.reference)
    channels = args.channels or RESPONSE_CHANNELS
    result = evaluate_records(record, reference, channels, args.lowpass or LOWPASS_HZ)
    summary = result.to_dict()
    lines = [f"{result.samples} samples compared; responses low-passed at {result.lowpass_hz:g} Hz (zero phase)"]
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


register = subcommand("evaluate", __doc__, "tracking and response errors against a reference test", _arguments, _run)
