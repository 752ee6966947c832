"""Realization 1's second-mode damping on the twin ``top`` against the loop model, and the quiet-table ring.

Two independent truths.  (1) On a twin whose table stage has no Coulomb
friction the loop is linear: the free decay of the hybrid test's second mode
must have the damping the Realization 1 loop model
(:func:`rths_design.stability.realization1`) predicts for the test's building,
which is the full structure's: the identified delays and the trim leave no
residual delay (a delay ``d`` lowers that damping by about 0.5 % per ms).
(2) With the twin's Coulomb friction (the Shake Table II stage under the
rig's PD) the table lags its reference by ``4 delta / (pi X)`` rad at an
amplitude ``X`` (``delta`` the Coulomb current over ``kp``), a delay that
grows as the motion shrinks: below the amplitude at which that delay cancels
the mode's damping the loop is negatively damped, so on a quiet table (zero
ground motion) the sensor noise grows into a limit cycle at that amplitude.
The describing-function prediction from the loop model and the Coulomb
current identified from an open-loop playback must match the twin's ring.
docs/rths-loops.md, "Realization 1".
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import optimize, signal

from rths_design.bundles import build_test_bundle
from rths_design.io import load_record
from rths_design.stability import realization1
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.delays import delays_from_record, trim_loop_delay
from rths_design.sysid.excitation import blwn
from rths_runtime import rig as R
from rths_runtime.bundle import loads_test_bundle
from rths_runtime.log import read_record
from rths_runtime.loops import run_playback, run_test
from rths_runtime.twin.card import TwinCard
from rths_runtime.twin.params import TwinParams

FS = 1000.0


def reference_building():
    """The twin's fully physical structure (its own ground truth), as a shear building."""
    p = TwinParams()
    m1, m2 = p.full_floor_masses()
    return ShearBuilding([m1, m2], [p.k1, p.k2], [p.c1, p.c2])


def rig(params, seed):
    return R.Rig(TwinCard(config="top", fs=FS, seed=seed, params=params), "top", fs=FS, settle=0.2)


@pytest.fixture(scope="module")
def design(tmp_path_factory):
    """Delays from a playback and a trimmed trial on the friction-free twin: the final bundle."""
    tmp = tmp_path_factory.mktemp("r1d")
    building = reference_building()
    smooth = TwinParams(table_coulomb=0.0)
    run_playback(rig(smooth, 5), list(blwn(20, fs=FS, seed=11, rms_acc=0.5)), recorder=tmp / "ident.rec")
    delays = delays_from_record(load_record(tmp / "ident.rec"))
    trial = loads_test_bundle(json.dumps(build_test_bundle(1, building, 1, FS, delays=dict(delays))))
    run_test(rig(smooth, 6), trial, blwn(30, fs=FS, seed=4, rms_acc=0.2), recorder=tmp / "trial.rec")
    rec = read_record(tmp / "trial.rec")
    residual = trim_loop_delay(np.asarray(rec.channels["num_ag"]), np.asarray(rec.channels["floor2_acc"]), FS,
                               realization1(building))
    final = dict(delays, sensor=delays["sensor"] + residual)
    bundle = loads_test_bundle(json.dumps(build_test_bundle(1, building, 1, FS, delays=final)))
    return {"bundle": bundle, "building": building, "tmp": tmp}


def band_envelope(y, f0):
    sos = signal.butter(2, [0.85 * f0, 1.15 * f0], "bandpass", fs=FS, output="sos")
    return np.abs(signal.hilbert(signal.sosfiltfilt(sos, np.asarray(y, float))))


def test_free_decay_of_the_second_mode_has_the_loop_models_damping(design):
    loop = realization1(design["building"])
    f2, zeta2 = loop.modes()[1]
    assert zeta2 == pytest.approx(TwinCard(config="full", fs=FS).true_modes().damping[1], abs=5e-4)
    t = np.arange(int(3 * FS)) / FS
    burst = 2e-3 * np.sin(2 * np.pi * f2 * t) * np.sin(np.pi * t / 3.0) ** 2
    xg = np.concatenate([burst, np.zeros(int(12 * FS))])
    path = design["tmp"] / "decay.rec"
    summary = run_test(rig(TwinParams(table_coulomb=0.0), 7), design["bundle"], xg, recorder=path)
    assert not summary["tripped"], summary["reason"]
    env = band_envelope(read_record(path).channels["floor2_acc"], f2)
    k = np.arange(int(4 * FS), int(10 * FS))  # the decay after the burst, well above the noise
    measured = -np.polyfit(k / FS, np.log(env[k]), 1)[0] / (2 * np.pi * f2)
    print(f"mode 2 ({f2:.3f} Hz): loop model {100 * zeta2:.3f} %, twin {100 * measured:.3f} %")
    assert measured == pytest.approx(zeta2, abs=1.5e-3)  # 0.15 points: a residual delay below 0.3 ms


def coulomb_current(record):
    """The table's Coulomb friction in commanded amperes: least squares of the rig's current on the motion.

    ``i = M'' x'' + m' a2 + c' x' + i_c sign(x') + b`` (the stage's and the top
    story's inertia, viscous friction, Coulomb friction, offset), all signals
    zero-phase low-passed at 30 Hz, the encoder differenced.
    """
    x = np.asarray(record["table_pos"], float)
    sos = signal.butter(4, 30.0, fs=FS, output="sos")
    lp = lambda y: signal.sosfiltfilt(sos, np.asarray(y, float))  # noqa: E731
    v = np.gradient(x) * FS
    a = np.gradient(v) * FS
    vf = lp(v)
    A = np.column_stack([lp(a), lp(record["floor2_acc"]), vf, lp(np.sign(vf)), np.ones_like(x)])[1000:-1000]
    coef = np.linalg.lstsq(A, lp(record["table_current"])[1000:-1000], rcond=None)[0]
    return float(coef[3])


def test_the_quiet_table_ring_is_the_table_friction_limit_cycle(design):
    params = TwinParams()
    path = design["tmp"] / "friction.rec"
    run_playback(rig(params, 8), list(blwn(20, fs=FS, seed=12, rms_acc=0.5)), recorder=path)
    i_c = coulomb_current(load_record(path))
    # the twin's own friction as the rig's commanded current (independent of the fit)
    true_i_c = params.table_coulomb / (R.TABLE_FORCE_PER_AMP * params.amp_gain / R.TABLE_AMP_GAIN)
    assert i_c == pytest.approx(true_i_c, rel=0.15)
    kp = rig(params, 0).gains.table_kp
    loop = realization1(design["building"])
    tau = optimize.brentq(lambda d: loop.modes(tau=d)[1][1], 1e-4, 0.02, xtol=1e-6)
    w = 2 * np.pi * loop.modes(tau=tau)[1][0]
    amplitude = 4 * i_c / kp / (np.pi * w * tau)  # table, m
    top = abs(np.ravel(loop.top_path(1j * w))[0])  # floor 2 per floor 1 at the mode
    predicted = top * w * w * amplitude / np.sqrt(2)  # floor 2 rms, m/s^2
    ring = {}
    for name, p in (("friction", params), ("smooth", TwinParams(table_coulomb=0.0))):
        quiet = design["tmp"] / f"quiet_{name}.rec"
        summary = run_test(rig(p, 9), design["bundle"], np.zeros(int(22 * FS)), recorder=quiet)
        assert not summary["tripped"], summary["reason"]
        y = np.asarray(read_record(quiet).channels["floor2_acc"], float)
        sos = signal.butter(2, [2.5, 5.0], "bandpass", fs=FS, output="sos")
        ring[name] = float(np.sqrt(np.mean(signal.sosfiltfilt(sos, y)[int(12 * FS):] ** 2)))
    print(f"Coulomb {i_c:.4f} A (twin {true_i_c:.4f}); zero damping at {1e3 * tau:.2f} ms; quiet-table ring "
          f"predicted {predicted:.4f}, twin {ring['friction']:.4f} m/s^2 rms (without friction {ring['smooth']:.4f})")
    assert ring["friction"] == pytest.approx(predicted, rel=0.3)
    assert ring["smooth"] < 0.2 * ring["friction"]  # the sensor noise alone through the linear loop
