# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 2. Compensation: making the table do what the numerical model asks
#
# In an RTHS test the numerical substructure computes, every millisecond, where the table must be; the
# measured response goes straight back into the model. Whatever the table and the sensors add on the
# way, a **lag** (servo dynamics, the one-sample input/output latency of the card, the accelerometer's
# filter), a **gain error**, enters the coupled loop. A lag in a feedback loop acts like negative damping:
# a few milliseconds shift the test's modes, and more make it unstable (notebook 3 computes exactly how
# many). So before a test one identifies these transfer paths and puts a **compensator** $C$ in series,
# so that $C\,P \approx 1$ (unit gain, zero phase) over the band that matters, here 0-10 Hz.
#
# This notebook, on the twin in configuration `top` (the top story alone on the table, the specimen of
# Realization 1):
#
# 1. identifies the path **table command -> table position** (encoder) and the **table accelerometer**;
# 2. fits each with a rational model and a pure delay, $P(s) = G(s)\,e^{-s\tau}$;
# 3. designs the **analytic inverse** (pole-zero placement) and the **convex optimal** compensator, with
#    a bound on the compensator's gain above the band; places poles and zeros by hand with
#    `PoleZeroEditor` (interactive when ipywidgets is installed) and automatically with `auto_place`;
# 4. discretizes it (Tustin) into second-order sections and exports a sealed **filter bundle**, the file
#    the runtime loads in the lab;
# 5. runs a *new* excitation through the runtime's own filter on the twin and **measures** the
#    compensated FRF.

# %%
import json
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from rths_design.compensation import (PoleZeroEditor, auto_place, design_convex, design_inverse,
                                      discretize, measured_compensated_frf, plot_compensated, residuals,
                                      write_compensator_bundle)
from rths_design.lab import play
from rths_design.sysid.excitation import blwn
from rths_design.sysid.fit import fit_frf
from rths_design.sysid.frf_estimation import estimate_frf
from rths_runtime.bundle import load_bundle

FS = 1000.0              # Hz
BAND = (0.0, 10.0)       # compensation band, Hz (the paper's)
CHECK_BAND = (0.5, 10.0) # where the measured residuals are judged: the BLWN has little power below 0.5 Hz
FIT_BAND = (0.5, 10.0)   # FRFs are estimated and fitted only where the BLWN has power
MAX_HF_GAIN_DB = 12.0    # bound on |C| above twice the band edge, dB
OUT = Path(tempfile.mkdtemp(prefix="rths_nb02_"))


def second_difference(x, fs):
    """Acceleration (m/s^2) from a position record (m): the centred 3-point second difference.

    Zero phase, gain error (2 pi f / fs)^2 / 12 (3e-4 at 10 Hz): the encoder becomes a reference
    accelerometer without dynamics of its own.
    """
    a = np.zeros_like(x)
    a[1:-1] = (x[2:] - 2 * x[1:-1] + x[:-2]) * fs ** 2
    return a


# %% [markdown]
# ## 1. Identification run
#
# One minute of BLWN on `twin:top` (on the rig: `rths excite blwn` and `rths run --rig quanser:top`).
# Two paths are estimated with Welch H1 (8 s segments):
#
# * **actuator**: the command the runtime writes (`table_cmd`, m) to the encoder's position
#   (`table_pos`, m). This includes the position servo, the amplifier and the card's latency.
# * **sensor**: the true table acceleration to the accelerometer's reading (`table_acc`). There is no
#   "true acceleration" channel on a rig, but there is an encoder: 1.55 um per count, no dynamics.
#   Its second difference is a reference acceleration, and the ratio is the accelerometer's own
#   transfer function (its filter and delay). The twin knows the truth (a 50 Hz second-order sensor);
#   the lab uses exactly this trick.

# %%
cmd_id = blwn(60.0, fs=FS, seed=10)
rec_id, run_id = play("twin:top", cmd_id, FS, OUT / "id_top.rec", seed=0)
a_enc = second_difference(rec_id["table_pos"], FS)
frf_act = estimate_frf(rec_id["table_cmd"], {"table_pos": rec_id["table_pos"]}, FS, input_name="table_cmd",
                       nperseg=8000, band=FIT_BAND)
frf_sen = estimate_frf(a_enc, {"table_acc": rec_id["table_acc"]}, FS, input_name="table_acc (encoder)",
                       nperseg=8000, band=FIT_BAND)
print("tripped:", run_id["tripped"])

# %% [markdown]
# ## 2. Fits with a delay
#
# $G(s)$ with 1 zero and 2 poles for the servo (a second-order position loop with velocity feed-forward),
# 0 zeros and 2 poles for the accelerometer, and a pure delay estimated by the fit (`delay="auto"`). The
# delay matters: fitted without it, a delay shows up as right-half-plane zeros and the inverse of the
# fit is unstable (the fit report then says so and proposes `delay="auto"`). Fit only where the
# excitation has power (here 0.5-10 Hz): outside it the FRF is noise, and a fit that tries to follow it
# spends its poles there.

# %%
fit_act = fit_frf(frf_act, 1, 2, delay="auto", band=FIT_BAND)
fit_sen = fit_frf(frf_sen, 0, 2, delay="auto", band=FIT_BAND)
for name, fit in (("actuator table_cmd -> table_pos", fit_act), ("sensor table_acc", fit_sen)):
    r = fit.report
    poles_hz = np.abs(fit.poles) / (2 * np.pi)
    print(f"{name}: delay {1e3 * fit.delay:.2f} ms, poles at {np.round(poles_hz, 1)} Hz, "
          f"fit error rms {r['rms_db']:.3f} dB / {r['rms_deg']:.2f} deg, minimum phase: {r['minimum_phase']}")

# %%
fig = plt.figure(figsize=(9, 6), layout="constrained")
frf_act.plot(fig=fig, fits=[("fit", fit_act.frequency_response(frf_act.freq))])
fig.axes[0].set_title("table command -> table position: measured (95 % bounds) and fit with delay");

# %% [markdown]
# The sensor fit against the twin's truth (the accelerometer model in `docs/twin.md`: second order,
# 50 Hz, damping 0.7): a check a real rig cannot offer.

# %%
wn = 2 * np.pi * 50.0
f_chk = np.array([1.0, 5.0, 10.0, 20.0])
s = 2j * np.pi * f_chk
true_sensor = wn ** 2 / (s ** 2 + 1.4 * wn * s + wn ** 2)
fitted = fit_sen.frequency_response(f_chk)
for f, ht, hf in zip(f_chk, true_sensor, fitted):
    print(f"{f:5.1f} Hz: fit {20 * np.log10(abs(hf)):+.3f} dB {np.degrees(np.angle(hf)):+7.2f} deg | "
          f"truth {20 * np.log10(abs(ht)):+.3f} dB {np.degrees(np.angle(ht)):+7.2f} deg")

# %% [markdown]
# ## 3. Compensators for the table position
#
# **Analytic inverse** (`design_inverse`): $C = G_{mp}^{-1}\,R\,Q$, the exact inverse of the
# minimum-phase part, poles placed above the band to make it proper, and a polynomial **prediction** of
# the delay, $N(s)/D(s) \approx e^{s\tau}$ within the band. The price of prediction is gain above the
# band, which amplifies noise and, in Realization 2's force loop, can make the loop unstable for *every*
# delay (notebook 3). Hence the design input `max_hf_gain_db`: $|C| \le 12$ dB above 20 Hz.
#
# **Convex optimum** (`design_convex`): with the inverse's poles fixed, $C$ is linear in its numerator, so
# "minimise the worst $|C P - 1|$ over the band subject to the same gain bound" is a second-order cone
# program (cvxpy). The inverse is a feasible point of that problem, so the optimum can only be better.

# %%
C_inv = design_inverse(fit_act.tf, fit_act.delay, BAND, fs=FS, max_hf_gain_db=MAX_HF_GAIN_DB)
C_cvx = design_convex(fit_act.tf, fit_act.delay, BAND, fs=FS, max_hf_gain_db=MAX_HF_GAIN_DB)
f = np.linspace(0.05, 40.0, 800)
P = fit_act.frequency_response(f)
for label, C in (("uncompensated", None), ("analytic inverse", C_inv), ("convex optimum", C_cvx)):
    H = P if C is None else C.frf(f) * P
    hf = "" if C is None else f", gain above 20 Hz {C.info['hf_gain_db']:.2f} dB"
    print(f"{label:>17}: {residuals(f, H, BAND)}{hf}")
fig = plot_compensated(f, {"uncompensated": P, "inverse": C_inv.frf(f) * P, "convex": C_cvx.frf(f) * P}, BAND,
                       title="predicted on the fit: C P (tolerance lines 0.5 dB, 3 deg)")

# %% [markdown]
# ## 4. Placing poles and zeros by hand, and automatically
#
# `PoleZeroEditor` starts from the analytic inverse and exposes its *placed* roots (the poles above the
# band and the prediction zeros) as frequencies in Hz and damping ratios, the way one reads them off a
# Bode plot; the exact-inverse core stays fixed and the gain always keeps $C(0)G(0) = 1$. With ipywidgets
# installed (`pip install 'rths[notebooks]'`) the cell below shows sliders and a live figure; without it,
# the static figure. The measured FRF (dots) shows how the design does on data rather than on the fit.

# %%
editor = PoleZeroEditor(fit_act.tf, fit_act.delay, BAND, max_hf_gain_db=MAX_HF_GAIN_DB,
                        frf=(frf_act.freq, frf_act.response[0]))
print("placed poles:", editor.poles)
print("placed zeros:", editor.zeros)
try:
    import ipywidgets  # noqa: F401 - only probing whether the interactive editor can be shown
    from IPython.display import display

    display(editor.widget())
except ImportError:
    editor.plot()

# %% [markdown]
# A hand edit, as one would do with a slider: push the placed poles 30 % higher. Band error and
# high-frequency gain trade against each other; `report()` says both.

# %%
before = editor.report()
for pole in editor.poles:
    pole["f"] *= 1.3
after = editor.report()
for label, rep in (("as designed", before), ("poles x1.3", after)):
    print(f"{label:>11}: worst band error {rep['model']['worst_error']:.4f}, HF gain {rep['hf_gain_db']:.2f} dB, "
          f"bound met: {rep['bound_met']}")

# %% [markdown]
# `auto_place` moves the same placements by nonlinear least squares on the band error, with the gain bound
# as a penalty that is tightened until the result meets it.

# %%
C_auto = auto_place(fit_act.tf, fit_act.delay, BAND, max_hf_gain_db=MAX_HF_GAIN_DB)
print(f"auto_place: worst band error {C_auto.info['start_residuals']['worst_error']:.4f} (start) -> "
      f"{C_auto.info['residuals']['worst_error']:.4f}, HF gain {C_auto.info['hf_gain_db']:.2f} dB")
print(f"convex optimum for comparison: {C_cvx.info['residuals']['worst_error']:.4f}")

# %% [markdown]
# ## 5. Discretization and export
#
# The runtime filters one sample at a time, so the continuous design becomes a discrete one: Tustin
# (bilinear) pre-warped at the band edge, factored into second-order sections in the
# `scipy.signal.sosfilt` convention. (A zero-order hold is refused by default: it adds half a sample of
# lag, exactly what the compensator is there to remove.) The deviation of discrete from continuous over
# the band is reported. The bundle is plain JSON with a schema version, the sample rate, the sections and
# a SHA-256 seal; any edit after export is refused by the loader (`docs/bundle.md`).
#
# On the command line this is `rths compensate FIT.json --fs 1000 --band 0 10 --method convex -o table_comp.json`.

# %%
D = discretize(C_cvx, FS, BAND)
print("discretization deviation over the band:", {k: round(v, 5) for k, v in D.info["deviation"].items()})
bundle_path = write_compensator_bundle(OUT / "table_comp.json", D, "table_cmd", ("table_cmd", "m"),
                                       provenance={"source_record": "id_top.rec"})
doc = json.loads(Path(bundle_path).read_text())
print({k: doc[k] for k in ("schema", "kind", "fs")}, "sections:", len(doc["filters"]["table_cmd"]["sos"]),
      "seal:", doc["sha256"][:16], "...")
table_filter = load_bundle(bundle_path, fs=FS, kind="filter").make_filter("table_cmd")

# %% [markdown]
# The same for the accelerometer (a *sensor* compensator filters the measurement instead of the command).

# %%
C_sen = design_convex(fit_sen.tf, fit_sen.delay, BAND, fs=FS, max_hf_gain_db=MAX_HF_GAIN_DB)
D_sen = discretize(C_sen, FS, BAND)
sensor_path = write_compensator_bundle(OUT / "table_acc_comp.json", D_sen, "table_acc", ("table_acc", "m/s^2"))
sensor_filter = load_bundle(sensor_path, fs=FS, kind="filter").make_filter("table_acc")
print("sensor compensator, predicted on the fit:", residuals(f, C_sen.frf(f) * fit_sen.frequency_response(f), BAND))

# %% [markdown]
# ## 6. Measured on the twin
#
# A *new* BLWN (another seed), played twice: as is, and through the runtime's `SosFilter` loaded from the
# bundle (the command compensator does not depend on measurements, so filtering the whole command before
# the run is the same as filtering it sample by sample in the loop). The compensated FRF is measured from
# the **desired** command to the table position; the sensor compensator filters the recorded
# accelerometer stream, judged against the encoder's acceleration.

# %%
cmd_v = blwn(60.0, fs=FS, seed=11)
cmd_comp = np.array(table_filter.run(cmd_v.tolist()))
rec_un, _ = play("twin:top", cmd_v, FS, OUT / "verify_uncomp.rec", seed=1)
rec_co, run_co = play("twin:top", cmd_comp, FS, OUT / "verify_comp.rec", seed=1)
print("compensated run tripped:", run_co["tripped"])
f_un, H_un, res_un = measured_compensated_frf(cmd_v, rec_un["table_pos"], FS, CHECK_BAND, nperseg=8000)
f_co, H_co, res_co = measured_compensated_frf(cmd_v, rec_co["table_pos"], FS, CHECK_BAND, nperseg=8000)
print(f"table position, uncompensated: {res_un}")
print(f"table position, compensated:   {res_co}")

acc_comp = np.array(sensor_filter.run(rec_un["table_acc"].tolist()))
a_ref = second_difference(rec_un["table_pos"], FS)
_, H_sun, res_sun = measured_compensated_frf(a_ref, rec_un["table_acc"], FS, CHECK_BAND, nperseg=8000)
_, H_sco, res_sco = measured_compensated_frf(a_ref, acc_comp, FS, CHECK_BAND, nperseg=8000)
print(f"table accelerometer, uncompensated: {res_sun}")
print(f"table accelerometer, compensated:   {res_sco}")

# %%
keep = (f_un >= CHECK_BAND[0]) & (f_un <= CHECK_BAND[1])   # the BLWN has no power above 10 Hz
fig, axes = plt.subplots(2, 2, figsize=(11, 5.5), sharex=True)
for col, (title, pairs) in enumerate((("table_cmd -> table_pos", (H_un, H_co)),
                                      ("table accelerometer", (H_sun, H_sco)))):
    for H, label in zip(pairs, ("uncompensated", "compensated (measured)")):
        axes[0, col].plot(f_un[keep], 20 * np.log10(np.abs(H[keep])), label=label)
        axes[1, col].plot(f_un[keep], np.degrees(np.angle(H[keep])), label=label)
    axes[0, col].set_title(title)
    for ax, tol in ((axes[0, col], 0.5), (axes[1, col], 3.0)):
        ax.axhline(tol, ls="--", c="0.5", lw=0.8)
        ax.axhline(-tol, ls="--", c="0.5", lw=0.8)
        ax.grid(alpha=0.3)
    axes[1, col].set_xlabel("frequency (Hz)")
axes[0, 0].set_ylabel("gain (dB)")
axes[1, 0].set_ylabel("phase (deg)")
axes[0, 0].legend(fontsize=8)
fig.tight_layout()

# %% [markdown]
# ## What the numbers mean
#
# * **gain (dB)** and **phase (deg)**: the largest deviation of the compensated path from unity over
#   0.5-10 Hz; the dashed lines are the project's tolerance (0.5 dB, 3 degrees).
# * **delay (ms)**: the equivalent delay, the least-squares slope of the phase; it is the number that
#   enters the stability analysis (notebook 3). Uncompensated, the table position lags by about half a
#   millisecond and the accelerometer by about 4.5 ms (its 50 Hz filter): at 10 Hz every millisecond is
#   3.6 degrees. Compensated, both are within a few hundredths of a millisecond.
# * the small dip near 2.5 Hz in the table's tracking is the specimen's own resonance (the top story
#   alone, 2.47 Hz) pushing back on the stage: the two-pole fit does not model it, so no compensator
#   designed from that fit removes it. It is the largest remaining error here, about a degree.
# * a compensator is designed from a fit and judged on a measurement that was not used to design it. On
#   the rig, repeat the verification run before every campaign: servo gains, payload and temperature all
#   move these paths.
