"""Export discrete compensators into the runtime's filter bundle (``rths_runtime.bundle``).

A compensator becomes one entry of the bundle's ``filters`` table: its
sections (``scipy.signal.sosfilt`` convention), the input and output signal
names and SI units, and provenance (fit, source record, band, design facts,
predicted residuals, discretization deviation), made strict JSON by
:func:`rths_runtime.jsonio.jsonable` with non-finite numbers spelled ``"inf"``,
``"-inf"`` and ``"nan"`` (a biproper compensator's gain peak is at infinity).
The bundle's sample rate is the compensator's; the runtime refuses it in a
loop running at another rate.
"""

from __future__ import annotations

from rths_design.errors import InputError
from rths_runtime.bundle import filter_bundle, write_bundle
from rths_runtime.jsonio import jsonable

__all__ = ["UNITS", "filter_entry", "compensator_bundle", "write_compensator_bundle"]

#: SI units of the project's channel names (docs/architecture.md, "Channel names in records").
UNITS = {
    "table_cmd": "m", "table_pos": "m", "cart1_cmd": "m", "cart1_pos": "m", "cart2_cmd": "m", "cart2_pos": "m",
    "table_acc": "m/s^2", "floor1_acc": "m/s^2", "floor2_acc": "m/s^2",
    "act_cmd": "m", "act_pos": "m", "act_desired": "m", "act_error": "m", "act_force": "N",
}


def filter_entry(D, input_signal, output_signal=None, provenance=None):
    """One ``filters`` entry for the discrete compensator ``D``.

    Parameters
    ----------
    D : DiscreteCompensator
        Stable discrete compensator.
    input_signal : (str, str)
        ``(name, unit)`` of the signal the filter reads.
    output_signal : (str, str), optional
        ``(name, unit)`` of the signal it writes (default: same as the input).
    provenance : dict, optional
        Extra provenance (fit file, source record, ...); ``D.info`` is always included.

    Returns
    -------
    dict
    """
    if not D.is_stable():
        raise InputError("the compensator is unstable and cannot be exported")
    output_signal = output_signal or input_signal
    for what, sig in (("input", input_signal), ("output", output_signal)):
        if len(sig) != 2 or not all(isinstance(v, str) and v for v in sig):
            raise InputError(f"{what} signal must be (name, unit) strings, got {sig!r}")
    prov = {"design": jsonable(D.info, nonfinite=str)}
    prov.update(jsonable(provenance or {}, nonfinite=str))
    return {
        "sos": D.sos_list(),
        "input": {"name": input_signal[0], "unit": input_signal[1]},
        "output": {"name": output_signal[0], "unit": output_signal[1]},
        "provenance": prov,
    }


def compensator_bundle(filters, fs, provenance=None):
    """Sealed filter bundle document.

    Parameters
    ----------
    filters : dict of str to dict
        Name -> :func:`filter_entry` result.
    fs : float
        Sample rate, Hz.
    provenance : dict, optional
        Top-level provenance.

    Returns
    -------
    dict
        Sealed, validated document (see ``docs/bundle.md``).
    """
    if not filters:
        raise InputError("a bundle needs at least one filter")
    return filter_bundle(float(fs), filters, jsonable(provenance or {}, nonfinite=str))


def write_compensator_bundle(path, D, name, input_signal, output_signal=None, provenance=None):
    """Write a one-filter bundle for ``D`` to ``path``; return the path.

    Parameters
    ----------
    path : str or pathlib.Path
        Output file.
    D : DiscreteCompensator
        The compensator.
    name : str
        Filter name in the bundle.
    input_signal, output_signal : (str, str)
        See :func:`filter_entry`.
    provenance : dict, optional
        Per-filter provenance.
    """
    doc = compensator_bundle({name: filter_entry(D, input_signal, output_signal, provenance)}, D.fs,
                             {"tool": "rths compensate"})
    return write_bundle(path, doc)
