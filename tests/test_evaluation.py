"""Evaluation criteria against analytic answers."""

import json

import numpy as np
import pytest
from scipy import signal
from hypothesis import given, settings
from hypothesis import strategies as st

from rths_design.cli import main
from rths_design.errors import InputError
from rths_design.evaluation import evaluate_records, nrmse, response_errors, tracking_delay, tracking_errors
from rths_design.io import Record, save_record

FS = 1000.0


def _fractional_delay(x, delay_samples):
    """Delay by a fraction of a sample exactly (band-limited, circular) via the FFT."""
    f = np.fft.rfftfreq(x.size)
    return np.fft.irfft(np.fft.rfft(x) * np.exp(-2j * np.pi * f * delay_samples), x.size)


def _band_noise(n, seed, hi=10.0):
    rng = np.random.default_rng(seed)
    spec = np.fft.rfft(rng.standard_normal(n))
    spec[np.fft.rfftfreq(n, 1 / FS) > hi] = 0
    return np.fft.irfft(spec, n)


def test_nrmse_of_a_scaled_copy_is_the_scale_error():
    x = np.sin(np.linspace(0, 20, 1000))
    assert nrmse(1.05 * x, x) == pytest.approx(0.05, rel=1e-12)


@settings(max_examples=25, deadline=None)
@given(st.floats(min_value=-12.0, max_value=12.0), st.integers(0, 10_000))
def test_tracking_delay_recovers_fractional_delays(delay_samples, seed):
    # a test starts and ends at rest: taper, and pad so the delay wraps nothing around
    c = np.zeros(10000)
    c[500:9500] = _band_noise(9000, seed) * signal.windows.tukey(9000, 0.2)
    m = _fractional_delay(c, delay_samples)
    assert tracking_delay(c, m, FS) == pytest.approx(delay_samples / FS, abs=0.05 / FS)


def test_tracking_errors_of_a_pure_delay_match_the_sinusoid_formula():
    # x(t - d) - x(t) for a sinusoid has amplitude 2 sin(w d / 2): NRMSE and peak error equal it
    t = np.arange(20000) / FS
    w, d = 2 * np.pi * 2.0, 0.004
    out = tracking_errors(np.sin(w * t), np.sin(w * (t - d)), FS)
    assert out["delay_s"] == pytest.approx(d, abs=2e-5)
    assert out["nrmse"] == pytest.approx(2 * np.sin(w * d / 2), rel=1e-3)
    assert out["peak_error"] == pytest.approx(2 * np.sin(w * d / 2), rel=1e-3)


def test_response_errors_ignore_noise_above_the_lowpass():
    t = np.arange(30000) / FS
    ref = np.sin(2 * np.pi * 1.3 * t)
    noisy = ref + 0.3 * np.sin(2 * np.pi * 120.0 * t)
    out = response_errors(noisy, ref, FS)
    # unfiltered the noise is a 30 % NRMSE; the 20 Hz zero-phase low-pass leaves
    # only the filter's edge transients (under 1 %)
    assert nrmse(noisy, ref) == pytest.approx(0.3, rel=1e-3)
    assert out["nrmse"] < 0.01 and out["lowpass_hz"] == 20.0
    assert response_errors(1.1 * ref, ref, FS)["peak_error"] == pytest.approx(0.1, rel=1e-3)


def _record(scale=1.0, delay=0.0, fs=FS):
    n = 20000
    cmd = _band_noise(n, 1, hi=5.0) * 0.01
    pos = _fractional_delay(cmd, delay * fs)
    return Record(fs, {"table_cmd": cmd, "table_pos": pos, "floor1_acc": scale * _band_noise(n, 2),
                       "floor2_acc": scale * _band_noise(n, 3)},
                  {"table_cmd": "m", "table_pos": "m", "floor1_acc": "m/s^2", "floor2_acc": "m/s^2"})


def test_evaluate_records_reports_tracking_and_floors():
    ev = evaluate_records(_record(1.02, delay=0.003), _record())
    assert ev.tracking["table_cmd->table_pos"]["delay_s"] == pytest.approx(0.003, abs=5e-5)
    for ch in ("floor1_acc", "floor2_acc"):
        assert ev.responses[ch]["nrmse"] == pytest.approx(0.02, rel=1e-6)


def test_evaluate_cli_json_and_bad_input(tmp_path, capsys):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    save_record(_record(1.05), a)
    save_record(_record(), b)
    assert main(["evaluate", str(a), "--reference", str(b), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["responses"]["floor2_acc"]["nrmse"] == pytest.approx(0.05, rel=1e-6)
    c = tmp_path / "c.npz"
    save_record(_record(fs=500.0), c)
    assert main(["evaluate", str(a), "--reference", str(c)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "different sample rates" in err[0]
    with pytest.raises(InputError, match="identically zero"):
        nrmse([1.0, 2.0], [0.0, 0.0])


# --- a hybrid test compared as a lab compares it ------------------------------------------------

def _hybrid_pair(delay, num_lag, sensor, gains, n=30000):
    """A full test and a Realization 1 record built from the same true motion, with known lags and sensitivities.

    The hybrid test runs ``delay`` s behind the reference; its ``num_*`` channels lag physical time by
    ``num_lag``; every accelerometer reads ``sensor`` s late and ``gains[ch]`` times too much.
    """
    t = np.arange(n) / FS
    window = signal.windows.tukey(n, 0.2)
    xg, x1 = 0.01 * _band_noise(n, 7, hi=4.0) * window, 0.004 * _band_noise(n, 8, hi=4.0) * window
    a1, a2 = _band_noise(n, 9, hi=5.0) * window, _band_noise(n, 10, hi=5.0) * window

    def at(x, lag):  # x(t - lag)
        return np.interp(t - lag, t, x)

    reference = Record(FS, {"table_pos": xg, "floor1_acc": gains["floor1_acc"] * at(a1, sensor),
                            "floor2_acc": gains["floor2_acc"] * at(a2, sensor)})
    test = Record(FS, {"table_pos": at(xg + x1, delay), "table_cmd": at(xg + x1, delay - 0.001),
                       "floor2_acc": gains["floor2_acc"] * at(a2, delay + sensor),
                       "num_a1": at(a1, delay + num_lag), "num_x1": at(x1, delay + num_lag)},
                  metadata={"test": {"realization": 1, "num_time_lag": num_lag, "delays": {"sensor": sensor}}})
    return reference, test


def test_lab_errors_undo_the_lags_and_the_sensitivities():
    from rths_design.evaluation import lab_errors

    gains = {"floor1_acc": 0.984, "floor2_acc": 1.02}
    reference, test = _hybrid_pair(delay=0.0123, num_lag=0.0046, sensor=0.0041, gains=gains)
    errors, lag = lab_errors(reference, test, gains=gains)
    assert lag == pytest.approx(0.0123, abs=2e-5)
    for ch in ("floor1_acc", "floor2_acc"):
        assert errors[ch]["nrmse"] < 2e-3, ch
    # nominal sensitivities: the numerical floor (true units) against floor 1's sensor reading 0.984 of it
    nominal, _ = lab_errors(reference, test)
    assert nominal["floor1_acc"]["nrmse"] == pytest.approx(abs(1 - gains["floor1_acc"]) / gains["floor1_acc"],
                                                           rel=0.05)
    assert nominal["floor2_acc"]["nrmse"] < 2e-3  # the same sensor in both tests: its gain cancels
    # not aligned: the 12.3 ms lag is an error of about w d on each floor
    raw, zero = lab_errors(reference, test, gains=gains, align=False)
    assert zero == 0.0 and min(r["nrmse"] for r in raw.values()) > 0.05


def test_evaluate_compares_a_hybrid_test_with_its_numerical_floor_and_gains(tmp_path, capsys):
    from rths_design.sysid.building import ShearBuilding
    from rths_design.sysid.delays import sensor_calibration
    from rths_runtime.jsonio import write_json

    gains = {"floor1_acc": 0.984, "floor2_acc": 1.02}
    reference, test = _hybrid_pair(delay=0.0123, num_lag=0.0046, sensor=0.0041, gains=gains)
    ref_path, test_path, model = tmp_path / "ref.npz", tmp_path / "r1.npz", tmp_path / "building.json"
    save_record(reference, ref_path)
    save_record(test, test_path)
    doc = ShearBuilding((3.15, 2.45), (462.0, 620.0), (1.47, 0.73)).to_dict()
    write_json(model, dict(doc, sensor_gains=sensor_calibration(gains)))
    assert main(["evaluate", str(test_path), "--reference", str(ref_path), "--gains", str(model), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["realization"] == 1 and out["alignment_s"] == pytest.approx(0.0123, abs=2e-5)
    assert out["gains"] == dict(gains, table_acc=1.0)
    assert max(r["nrmse"] for r in out["responses"].values()) < 2e-3
    assert main(["evaluate", str(test_path), "--reference", str(ref_path)]) == 0
    text = capsys.readouterr().out
    assert "nominal sensitivities" in text and "lag +12.30 ms" in text
    # a building without sensitivities is refused with one line naming the option
    write_json(model, doc)
    assert main(["evaluate", str(test_path), "--reference", str(ref_path), "--gains", str(model)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--gains" in err[0] and "sensor_gains" in err[0]
