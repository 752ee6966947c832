"""The tolerance gate, the automatic trade-off and convex-in-the-loop, on randomized delayed actuators.

Each actuator (second or third order, poles 5-60 Hz, 2-10 ms delay; ``_delayed_actuators``) is identified
through the public path: a simulated BLWN record through its exact sampled path, ``rths frf``, ``rths fit``,
then ``rths compensate``.  Judged against the truth (the exact sampled path, never the fit):

* no compensator outside tolerance is written silently: either the bundle's filter times the TRUE path
  meets 0.5 dB / 3 deg over the band, or the command exits 2 with the best reached, writes nothing, and
  every suggestion it names, applied, writes a compensator that meets the tolerance on the truth; with
  ``--accept-tolerance`` the bundle records the miss;
* at the same bound, the convex design never tracks worse in the loop (filter in series with the TRUE
  path, a band-limited white-noise command of another seed than the tool's, and El Centro's
  displacement) than the analytic inverse.

The default run takes 4 actuators; the full 20 are marked slow.
"""

import json
import math
import sys

import numpy as np
import pytest
from scipy import signal

from rths_design.cli import main
from rths_design.compensation import blwn_command, tracking_error
from rths_design.io import Record, save_record
from rths_runtime.bundle import load_bundle

from _delayed_actuators import blwn, hydraulic_actuator, random_actuators

FS = 1000.0
BAND = (0.0, 10.0)
TOL = (0.5, 3.0)
N_FULL = 20
N_QUICK = 4
ACTUATORS = random_actuators(N_FULL, FS, seed=13)
PARAMS = [pytest.param(i, id=f"act{i}", marks=() if i < N_QUICK else pytest.mark.long) for i in range(N_FULL)]


def _identify(act, wd, band_hi, n_poles, fs, fit_top=None):
    """BLWN record through the true path, then rths frf and rths fit (the public path); returns the fit file."""
    u = blwn(fs, 60.0, 2.5 * band_hi, seed=0)
    y = act.simulate(u) + 1e-7 * np.random.default_rng(1).standard_normal(u.size)
    save_record(Record(fs, {"table_cmd": u, "table_pos": y}, {"table_cmd": "m", "table_pos": "m"}), wd / "id.npz")
    top = f"{2.5 * band_hi:g}"
    assert main(["frf", str(wd / "id.npz"), "--input", "table_cmd", "--output", "table_pos",
                 "--band", "0.3", top, "-o", str(wd / "frf.json")]) == 0
    assert main(["fit", str(wd / "frf.json"), "--zeros", "0", "--poles", str(n_poles), "--delay", "auto",
                 "--band", "0.5", top if fit_top is None else f"{fit_top:g}", "-o", str(wd / "fit.json")]) == 0
    return wd / "fit.json"


def _compensate(capsys, fit, fs, band, out, *options):
    capsys.readouterr()
    code = main(["compensate", str(fit), "--fs", f"{fs:g}", "--band", f"{band[0]:g}", f"{band[1]:g}",
                 "-o", str(out), "--json", *options])
    captured = capsys.readouterr()
    summary = json.loads(captured.out) if captured.out.strip() else None
    return code, summary, captured.err


def _true_error(bundle, act, band):
    """Largest gain (dB) and phase (deg) error of the written filter times the TRUE sampled path."""
    sos = np.array(next(iter(load_bundle(bundle).filters.values())).sos)
    f = np.linspace(max(band[0], band[1] * 1e-3), band[1], 400)
    _, h = signal.sosfreqz(sos, worN=f, fs=act.fs)
    r = h * act.frf(f)
    return float(np.max(np.abs(20 * np.log10(np.abs(r))))), float(np.max(np.abs(np.angle(r, deg=True))))


def _loop(bundle, act, command):
    sos = np.array(next(iter(load_bundle(bundle).filters.values())).sos)
    return tracking_error(command, act.simulate(signal.sosfilt(sos, command)), act.fs)


def _gate_holds(capsys, tmp_path, fit, act, band, *options):
    """The gate's promise for one option set; returns ``(written, summary)``."""
    out = tmp_path / f"comp{abs(hash(options)) % 10**8}.json"
    code, summary, err = _compensate(capsys, fit, act.fs, band, out, *options)
    if code == 0:
        g, p = _true_error(out, act, band)
        assert g <= TOL[0] and p <= TOL[1], f"{act.label}: written with exit 0 but {g:.3f} dB / {p:.2f} deg on the truth"
        tol = load_bundle(out).filters["table_cmd"].provenance["design"]["tolerance"]
        assert tol["met"] is True and tol["accepted"] is False
        assert tol["predicted"]["gain_db"] <= TOL[0] and tol["predicted"]["phase_deg"] <= TOL[1]
        return True, summary
    assert code == 2, err
    assert not out.exists(), "a refused compensator must not be written"
    first = err.splitlines()[0]
    assert first.startswith("rths compensate: error: predicted band error") or "no " in first, first
    assert "outside the tolerance" in first or "meets any gain bound" in first
    design = summary["design"]
    assert design["tolerance"]["met"] is False
    for s in design["suggestions"]:
        assert " ".join(s["options"]) in first
        opts = list(options)
        # a suggested --band replaces the band; other suggested options replace or add to the user's
        new_band = band
        if s["options"][0] == "--band":
            new_band = (float(s["options"][1]), float(s["options"][2]))
        else:
            for k in range(0, len(s["options"])):
                if s["options"][k].startswith("--") and s["options"][k] in opts:
                    i = opts.index(s["options"][k])
                    del opts[i:i + 2]
            opts += s["options"]
        out2 = tmp_path / f"sugg{abs(hash(tuple(opts) + new_band)) % 10**8}.json"
        code2, _, err2 = _compensate(capsys, fit, act.fs, new_band, out2, *opts)
        assert code2 == 0, f"{act.label}: suggestion {s['options']} did not reach the tolerance: {err2}"
        g, p = _true_error(out2, act, new_band)
        assert g <= TOL[0] and p <= TOL[1], (f"{act.label}: suggestion {s['options']} gives {g:.3f} dB / "
                                             f"{p:.2f} deg on the truth")
    if not design["suggestions"]:
        # nothing reaches it: writing needs the explicit acceptance, which the bundle records
        code3, summary3, err3 = _compensate(capsys, fit, act.fs, band, out, *options, "--accept-tolerance")
        if design["tolerance"]["predicted"] is None:  # no bound up to the ceiling can be met: nothing to accept
            assert code3 == 2 and "nothing to accept" in err3 and not out.exists()
            return False, summary
        assert code3 == 0
        tol = load_bundle(out).filters["table_cmd"].provenance["design"]["tolerance"]
        assert tol["met"] is False and tol["accepted"] is True
    return False, summary


@pytest.fixture(scope="module")
def fits(tmp_path_factory):
    cache = {}

    def get(i):
        if i not in cache:
            wd = tmp_path_factory.mktemp(f"act{i}")
            cache[i] = _identify(ACTUATORS[i], wd, BAND[1], ACTUATORS[i].A.shape[0], FS)
        return cache[i]
    return get


@pytest.mark.parametrize("i", PARAMS)
def test_no_compensator_outside_tolerance_is_written_silently(i, fits, tmp_path, capsys):
    act, fit = ACTUATORS[i], fits(i)
    for method in ("inverse", "convex"):
        _gate_holds(capsys, tmp_path, fit, act, BAND, "--method", method)


@pytest.mark.parametrize("i", PARAMS)
@pytest.mark.parametrize("bound", [12.0, 20.0])
def test_convex_never_tracks_worse_than_the_inverse(i, bound, fits, tmp_path, capsys, el_centro):
    act, fit = ACTUATORS[i], fits(i)
    commands = [blwn_command(FS, BAND, 30.0, seed=99), el_centro]
    errors = {}
    for method in ("inverse", "convex"):
        out = tmp_path / f"{method}.json"
        code, summary, err = _compensate(capsys, fit, FS, BAND, out, "--method", method,
                                         "--max-hf-gain", f"{bound:g}", "--accept-tolerance")
        if code == 2 and "cannot be met" in err:
            pytest.skip(f"{act.label}: {bound:g} dB cannot be met by the inverse")
        assert code == 0, err
        errors[method] = [_loop(out, act, c) for c in commands]
        if method == "convex":
            notes = summary["design"]["notes"]
            assert summary["used"] == "convex" or any("inverse" in n for n in notes), "a fall-back must say why"
    for e_inv, e_cvx in zip(errors["inverse"], errors["convex"]):
        assert e_cvx <= e_inv * (1 + 1e-3) + 1e-5, f"{act.label}: convex {e_cvx:.5f} vs inverse {e_inv:.5f}"


@pytest.fixture(scope="module")
def el_centro(ground_motions_dir):
    """El Centro (../shared) integrated twice, high-passed at 0.1 Hz, tapered, band-limited to the band, unit RMS."""
    from rths_design.io import load_ground_motion

    fs = FS
    gm = load_ground_motion(ground_motions_dir / "ImperialValley1940_ElCentro_NS_180_PEER_IELC180.AT2")
    t = np.arange(0.0, gm.t[-1], 1.0 / fs)
    a = np.interp(t, gm.t, gm.acc)
    sos = signal.butter(2, 0.1, "highpass", fs=fs, output="sos")
    v = signal.sosfiltfilt(sos, np.cumsum(a) / fs)
    d = signal.sosfiltfilt(sos, np.cumsum(v) / fs)
    k = int(fs)  # the test starts and ends at rest: 1 s cosine tapers
    taper = np.ones(d.size)
    taper[:k] = 0.5 - 0.5 * np.cos(np.pi * np.arange(k) / k)
    taper[-k:] = taper[:k][::-1]
    d = signal.sosfiltfilt(signal.butter(8, BAND[1], fs=fs, output="sos"), d * taper)
    return d / np.sqrt(np.mean(d * d))


def test_convex_in_the_loop_beats_the_inverse_on_the_hydraulic_plant(tmp_path, capsys):
    """On the servo-hydraulic benchmark plant at 4096 Hz (0-20 Hz): defaults refuse with suggestions that work."""
    act = hydraulic_actuator()
    # the identification: 3 poles and a delay over 0.5-25 Hz (0.05 dB / 0.4 deg)
    fit = _identify(act, tmp_path, 20.0, 3, act.fs, fit_top=25.0)
    written, summary = _gate_holds(capsys, tmp_path, fit, act, (0.0, 20.0), "--method", "convex")
    assert not written and summary["design"]["suggestions"], "0.5 dB / 3 deg over 0-20 Hz needs more than 20 dB"
    cmd = blwn_command(act.fs, (0.0, 20.0), 30.0, seed=5)
    for extra in (["--hf-start", "80", "--max-hf-gain", "30"], ["--max-hf-gain", "42"]):
        loops, used = {}, None
        for m in ("inverse", "convex"):
            o = tmp_path / f"{m}.json"
            code, summary, err = _compensate(capsys, fit, act.fs, (0.0, 20.0), o, "--method", m, *extra,
                                             "--accept-tolerance")
            assert code == 0, err
            loops[m] = _loop(o, act, cmd)
            if m == "convex":
                used, notes = summary["used"], summary["design"]["notes"]
        if used == "convex":
            assert loops["convex"] < loops["inverse"], extra
        else:  # the fall-back is said
            assert any("inverse" in n for n in notes) and loops["convex"] == loops["inverse"]


def test_bundle_records_the_verdict_and_rths_run_prints_it(tmp_path, capsys):
    """A table-like servo: the automatic trade-off meets the tolerance; the bundle and rths run say so."""
    import control as ct

    w = 2 * math.pi * 32.0
    G, tau = ct.tf([0.0025 * w * w, w * w], [1.0, 2 * 0.78 * w, w * w]), 0.003
    fit = tmp_path / "fit.json"
    fit.write_text(json.dumps({"schema": "rths.fit/1", "num": [float(v) for v in G.num[0][0]],
                               "den": [float(v) for v in G.den[0][0]], "delay": tau, "band": [0.5, 25.0],
                               "input": "table_cmd", "output": "table_pos", "report": {}}))
    out = tmp_path / "comp.json"
    code, summary, err = _compensate(capsys, fit, 1000.0, BAND, out, "--method", "convex",
                                     "--plot", str(tmp_path / "c.png"))
    assert code == 0, err
    design = summary["design"]
    assert design["bound_source"] == "automatic" and design["tolerance"]["met"] is True
    # the least bound that meets it: the front's points below it miss the tolerance
    below = [p for p in design["front"] if p["bound_db"] < design["bound_db"]]
    assert below and not any(p["meets"] for p in below)
    assert (tmp_path / "c.png").stat().st_size > 1000
    # the prediction recorded is the stored filter times the fit, recomputed here
    spec = load_bundle(out).filters["table_cmd"]
    rec = spec.provenance["design"]["tolerance"]
    f = np.linspace(0.01, 10.0, 200)
    _, h = signal.sosfreqz(np.array(spec.sos), worN=f, fs=1000.0)
    r = h * ct.frequency_response(G, 2 * np.pi * f).complex * np.exp(-2j * np.pi * f * tau)
    assert rec["predicted"]["gain_db"] == pytest.approx(np.max(np.abs(20 * np.log10(np.abs(r)))), rel=1e-6)
    assert rec["predicted"]["phase_deg"] == pytest.approx(np.max(np.abs(np.angle(r, deg=True))), rel=1e-6)
    # rths run prints it when it loads the compensator
    t = np.arange(0, 2.0, 1e-3)
    u = 1e-3 * np.sin(2 * np.pi * 1.0 * t) * np.sin(np.pi * t / 2.0) ** 2  # smooth start and end
    save_record(Record(1000.0, {"table_cmd": u}, {"table_cmd": "m"}), tmp_path / "exc.npz")
    capsys.readouterr()
    assert main(["run", "--rig", "twin:table", "--excitation", str(tmp_path / "exc.npz"), "--compensator",
                 str(out), "-o", str(tmp_path / "x.rec")]) == 0
    line = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("compensator ")]
    assert line and f"predicted {rec['predicted']['gain_db']:.2f} dB" in line[0] and line[0].endswith("met")


def test_the_margin_is_the_fits_error_over_the_band(tmp_path, capsys):
    """A fit 3 dB off at 20 Hz, 0.01 dB / 0.05 deg off inside 0-10 Hz: the gate's margin is the band's."""
    import control as ct

    from rths_design.compensation.gate import fit_band_error

    w = 2 * math.pi * 32.0
    G, tau = ct.tf([0.0025 * w * w, w * w], [1.0, 2 * 0.78 * w, w * w]), 0.003
    f = np.linspace(0.5, 25.0, 50)
    db = np.where(f <= 10.0, 0.01 * np.sin(f), 3.0)
    deg = np.where(f <= 10.0, -0.05 * np.cos(f), 18.0)
    report = {"max_db": 3.0, "max_deg": 18.0,
              "errors": {"freq_hz": f.tolist(), "gain_db": db.tolist(), "phase_deg": deg.tolist()}}
    inside = f <= 10.0
    assert fit_band_error(report, BAND) == (float(np.abs(db[inside]).max()), float(np.abs(deg[inside]).max()))
    assert fit_band_error(report, (0.0, 30.0)) == (3.0, 18.0)  # beyond the fitted frequencies: the whole band's
    assert fit_band_error({"max_db": 3.0, "max_deg": 18.0}, BAND) == (3.0, 18.0)
    codes = {}
    for name, rep in (("with", report), ("without", {"max_db": 3.0, "max_deg": 18.0})):
        fit = tmp_path / f"fit_{name}.json"
        fit.write_text(json.dumps({"schema": "rths.fit/1", "num": [float(v) for v in G.num[0][0]],
                                   "den": [float(v) for v in G.den[0][0]], "delay": tau, "band": [0.5, 25.0],
                                   "input": "table_cmd", "output": "table_pos", "report": rep}))
        codes[name], summary, err = _compensate(capsys, fit, 1000.0, BAND, tmp_path / f"c_{name}.json",
                                                "--method", "convex")
        if name == "with":
            assert summary["design"]["tolerance"]["model_margin"]["gain_db"] == pytest.approx(np.abs(db[inside]).max())
    assert codes == {"with": 0, "without": 2}
