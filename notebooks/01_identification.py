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
# # 1. Identification: from a white-noise test to substructure models
#
# **Real-time hybrid substructuring (RTHS)** tests a structure partly as a physical specimen on a shake
# table and partly as a numerical model, the two coupled in real time through actuators and sensors.
# Both halves must be right: the numerical part has to be a faithful model of the structure it replaces,
# and the physical part has to be known well enough to design the coupling. So every RTHS campaign starts
# with **system identification**.
#
# This notebook does what one does on the first day at the rig, here on the simulated **twin** of the
# Quanser Shake Table II with the two-story structure on it (configuration `full`, both stories, carts
# locked):
#
# 1. play **band-limited white noise (BLWN)** on the table: a random table acceleration that is flat
#    from about 1 Hz to 10 Hz (the paper's compensation band);
# 2. estimate **frequency response functions (FRFs)** from the measured table acceleration to both floor
#    accelerations, with two estimators (Welch H1 and the local polynomial method, LPM), with coherence
#    and error bounds;
# 3. extract the **modes** (natural frequencies, damping ratios, mode shapes) and check them against the
#    twin's own eigen-analysis, which is the ground truth a real rig never gives you;
# 4. fit a **two-story shear-building model** (the paper's eqs. 6.4-6.6) and split it into the
#    **substructure models** that Realization 1 and Realization 2 run as their numerical part.
#
# Everything is in SI units (m, s, kg, N; accelerations in m/s$^2$; frequencies in Hz). Nothing is
# written into the repository: records go to a temporary folder.

# %%
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from rths_design.lab import play
from rths_design.sysid.building import ShearBuildingFit
from rths_design.sysid.excitation import blwn
from rths_design.sysid.frf_estimation import estimate_frf
from rths_design.sysid.modal import ModalFit
from rths_runtime.twin.card import TwinCard

FS = 1000.0          # loop rate, Hz (the rig runs at 1 kHz)
SEED = 0             # one seed for the excitation and the twin: the notebook is reproducible
OUT = Path(tempfile.mkdtemp(prefix="rths_nb01_"))
print("records go to", OUT)

# %% [markdown]
# ## 1. The excitation: band-limited white noise
#
# A shake table is driven by a **position** command (the table's own servo loop makes it follow), but
# what excites the structure is the table's **acceleration**. `blwn` therefore synthesizes white noise
# in acceleration, band-limited to 10 Hz, and integrates it twice to the displacement command. Below
# about 1 Hz the acceleration is rolled off (a 0.5 Hz high-pass): a flat acceleration down to 0 Hz
# would need an unbounded stroke. The command is checked against the table's stroke, velocity and
# acceleration limits before anything moves (never silently clipped).
#
# On the rig this is `rths excite blwn --duration 120 -o blwn.npz`. Two minutes is short for
# identification (ten minutes is the lab default) but enough here to keep the notebook fast.

# %%
DURATION = 120.0     # s
cmd = blwn(DURATION, fs=FS, cutoff=10.0, rms_acc=0.5, seed=SEED)
t = np.arange(cmd.size) / FS
acc = np.gradient(np.gradient(cmd, 1 / FS), 1 / FS)
print(f"peak stroke {1e3 * np.abs(cmd).max():.1f} mm (table: +/-76.2 mm), "
      f"acceleration RMS {acc[1000:-1000].std():.2f} m/s^2")

fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 3.2))
ax1.plot(t, 1e3 * cmd, lw=0.6)
ax1.set(xlabel="time (s)", ylabel="table command (mm)", title="BLWN displacement command")
spec = np.abs(np.fft.rfft(acc)) ** 2
f_spec = np.fft.rfftfreq(acc.size, 1 / FS)
ax2.semilogy(f_spec, spec / spec[(f_spec > 2) & (f_spec < 8)].mean(), lw=0.3)
ax2.set(xlim=(0, 20), ylim=(1e-4, 10), xlabel="frequency (Hz)", ylabel="relative power",
        title="spectrum of its acceleration")
fig.tight_layout()

# %% [markdown]
# ## 2. The test on the twin
#
# `play` runs the command open loop through exactly the runtime code that runs in the lab (calibration,
# the table's position servo, interlocks, crash-safe recording); only the DAQ card differs: here it is the
# twin's `TwinCard`, a physics simulation answering the Quanser card's calls. On the rig:
# `rths run --rig quanser:full --excitation blwn.npz -o blwn_full.rec`.

# %%
record, run = play("twin:full", cmd, FS, OUT / "blwn_full.rec", seed=SEED)
print(f"{run['samples']} samples, tripped: {run['tripped']}, "
      f"largest tracking error {1e3 * run['max_tracking_error']:.2f} mm")
raw = ("ai", "ao", "di", "do", "enc")    # raw card channels, kept beside the calibrated ones
print("calibrated channels:", ", ".join(n for n in record.channels if not n.startswith(raw)))

# %% [markdown]
# ## 3. Frequency response functions
#
# An FRF $H(f)$ is the complex ratio output/input at each frequency; here input = measured table
# acceleration, outputs = the two floors' absolute accelerations. Using the *measured* table
# acceleration (not the command) as input removes the table's own dynamics from the structure's FRF.
#
# * **Welch H1** averages cross- and auto-spectra over overlapping windowed segments,
#   $H_1 = G_{xy}/G_{xx}$; it is unbiased by output noise. Its resolution is $f_s/N_{seg}$ (here
#   16 s segments, 0.06 Hz): with 1-2 % damping the half-power bandwidth of the 1.32 Hz mode is only
#   about 0.04 Hz, so the window smears the peak and **overestimates damping**.
# * **LPM** (local polynomial method) works on the DFT of the whole record: around every frequency line
#   it fits a low-order polynomial for the FRF and one for the leakage (transient) term. Full-record
#   resolution (here 0.008 Hz), no leakage: the estimator for lightly damped modes.
#
# The **coherence** $\gamma^2$ (between 0 and 1) says which fraction of the output power is linearly
# explained by the input: near 1 in the excited band, it drops where there is little excitation (above
# 10 Hz) or at anti-resonances. From it come the **error bounds**: the normalized random error
# $\varepsilon = \sqrt{1-\gamma^2}/(|\gamma|\sqrt{2 n_{eff}})$ (Bendat & Piersol) is the relative standard
# deviation of $|H|$ and the standard deviation of its phase in radians. The shaded bands are the 95 %
# bounds.

# %%
outputs = ["floor1_acc", "floor2_acc"]
ys = {name: record[name] for name in outputs}
frf_lpm = estimate_frf(record["table_acc"], ys, record.fs, input_name="table_acc", method="lpm",
                       band=(0.3, 20.0))
frf_welch = estimate_frf(record["table_acc"], ys, record.fs, input_name="table_acc", method="welch",
                         estimator="H1", nperseg=2 ** 14, band=(0.3, 20.0))
print(f"LPM: {frf_lpm.freq.size} lines, resolution {np.diff(frf_lpm.freq).min():.4f} Hz")
print(f"Welch H1: {frf_welch.freq.size} lines, {frf_welch.n_averages:.1f} effective averages")

# %%
fig = plt.figure(figsize=(9, 7), layout="constrained")
frf_lpm.plot(fig=fig)
axes = fig.axes
for name_i, h in enumerate(frf_welch.response):
    axes[0].semilogx(frf_welch.freq, 20 * np.log10(np.abs(h)), ":", color="k", lw=1,
                     label="Welch H1" if name_i == 0 else None)
axes[0].legend(fontsize=8)
axes[0].set_title("Twin full: LPM FRFs with 95 % bounds (solid), Welch H1 (dotted)")
axes[0].set_xlim(0.3, 20);

# %% [markdown]
# Zoomed on the first mode the difference between the estimators shows: the Welch peak is lower and
# wider (leakage), the LPM peak is sharp. The dotted vertical lines are the twin's true natural
# frequencies.

# %%
truth = TwinCard(config="full", fs=FS, seed=SEED).true_modes()
fig, ax = plt.subplots(figsize=(7, 3.2))
for frf, style, label in ((frf_lpm, "-", "LPM"), (frf_welch, "--", "Welch H1")):
    keep = (frf.freq > 1.0) & (frf.freq < 1.7)
    ax.plot(frf.freq[keep], 20 * np.log10(np.abs(frf.response[1, keep])), style, label=f"floor2_acc, {label}")
for f in truth.frequencies:
    ax.axvline(f, color="0.5", ls=":")
ax.set(xlim=(1.0, 1.7), xlabel="frequency (Hz)", ylabel="|H| (dB)", title="first mode, zoomed")
ax.legend(fontsize=8)
ax.grid(alpha=0.3)

# %% [markdown]
# ## 4. Modes, against the twin's own eigen-analysis
#
# A rational function $N_i(s)/D(s)$ with one common denominator for both outputs is fitted to the LPM
# FRF over 0.5-6 Hz (`ModalFit`, weighted by the inverse variance from the error bounds). Each complex pole
# pair $p$ of $D$ is a mode: natural frequency $|p|/2\pi$ and damping ratio $-\mathrm{Re}\,p/|p|$; the
# residues across the outputs give the mode shape. Peak picking with the half-power bandwidth runs beside
# it as a cross-check (and shows the damping bias of a peak-based method).
#
# The twin knows its own truth: `TwinCard(...).true_modes()` is the complex eigen-analysis of the
# structure it simulates. On a real rig that column does not exist; the fit is all you have, which is why
# it is rehearsed here.

# %%
modal = ModalFit(n_modes=2, band=(0.5, 6.0)).fit(frf_lpm)
modal_welch = ModalFit(n_modes=2, band=(0.5, 6.0)).fit(frf_welch)
print(f"{'mode':>4} {'f LPM fit':>10} {'f true':>8} {'err':>8}   {'zeta LPM':>8} {'zeta Welch':>10} "
      f"{'zeta true':>9} {'err LPM':>8}   shape (floor1, floor2)")
for j, (md, mw) in enumerate(zip(modal.modes_, modal_welch.modes_)):
    f_true, z_true = truth.frequencies[j], truth.damping[j]
    print(f"{j + 1:>4} {md.freq_hz:>8.4f} Hz {f_true:>6.4f} {(md.freq_hz - f_true) / f_true:>+8.1e}   "
          f"{md.damping:>8.4f} {mw.damping:>10.4f} {z_true:>9.4f} {(md.damping - z_true) / z_true:>+8.1%}"
          f"   {np.round(md.shape, 3)} (true {np.round(truth.shapes[:, j], 3)})")

# %% [markdown]
# The frequencies agree with the truth to a few parts in $10^4$ or better and the damping to within a
# few percent from a two-minute record, while the Welch-based fit overestimates the first mode's damping:
# damping is always the hardest quantity, and a longer record (ten minutes is the lab default) tightens
# it further. The paper measured 1.32 Hz and 3.58 Hz on the real
# structure; the twin was built to match those.

# %% [markdown]
# ## 5. A two-story shear-building model (paper eqs. 6.4-6.6)
#
# The numerical substructure of an RTHS test is a model with physical parameters: floor masses $m_i$,
# story stiffnesses $k_i$, story dashpots $c_i$ (story 1 at the bottom):
#
# $$M\ddot x + C\dot x + Kx = -M\mathbf 1\,\ddot x_g,\qquad
#   M = \begin{bmatrix} m_1 & 0\\ 0 & m_2\end{bmatrix},\;
#   K = \begin{bmatrix} k_1 + k_2 & -k_2\\ -k_2 & k_2\end{bmatrix},\;
#   C = \begin{bmatrix} c_1 + c_2 & -c_2\\ -c_2 & c_2\end{bmatrix}$$
#
# with $x$ relative to the table and $\ddot x_g$ the table (ground) acceleration; in state space
# (eqs. 6.5-6.6) the outputs are the absolute floor accelerations the accelerometers measure.
#
# Acceleration ratios fix only $k/m$, not the mass scale, so one mass must be known: here the top floor
# is "weighed" (on the twin: its true plate plus locked cart, 2.50 kg); the bottom floor's mass is
# identified from the mode shapes. The damping is given as story dashpots, because they survive the
# split into substructures (a Rayleigh damping matrix would couple floor 2 to the base and break it).

# %%
params = TwinCard(config="full", fs=FS, seed=SEED).params
m2_weighed = params.plate_mass + params.cart_mass
fit = ShearBuildingFit(n_stories=2, known_mass=(2, m2_weighed), band=(0.5, 6.0)).fit(frf_lpm)
building = fit.model_
true = {"m1": params.plate_mass + params.cart_mass + params.base_mass, "m2": m2_weighed,
        "k1": params.k1, "k2": params.k2, "c1": params.c1, "c2": params.c2}
ident = {"m1": building.masses[0], "m2": building.masses[1], "k1": building.stiffness[0],
         "k2": building.stiffness[1], "c1": building.damping[0], "c2": building.damping[1]}
units = {"m": "kg", "k": "N/m", "c": "N s/m"}
for key in true:
    print(f"{key}: identified {ident[key]:9.4f} {units[key[0]]:<6} twin {true[key]:9.4f}  "
          f"error {(ident[key] - true[key]) / true[key]:+.2%}")

# %% [markdown]
# The model's FRF against the measured one (both floors): this is the figure to look at before trusting a
# model for a test.

# %%
f_model = frf_lpm.freq
H_model = building.frequency_response(f_model)
fig, ax = plt.subplots(figsize=(8, 3.5))
for i, name in enumerate(outputs):
    ax.semilogx(f_model, 20 * np.log10(np.abs(frf_lpm.response[i])), lw=0.6, label=f"{name}, LPM")
    ax.semilogx(f_model, 20 * np.log10(np.abs(H_model[i])), "k--", lw=1, label="shear building" if i else None)
ax.set(xlim=(0.3, 20), ylim=(-40, 40), xlabel="frequency (Hz)", ylabel="|a_floor / a_table| (dB)",
       title="identified two-story model against the measurement")
ax.legend(fontsize=8)
ax.grid(True, which="both", alpha=0.3)

# %% [markdown]
# ## 6. Substructure models for Realization 1 and Realization 2
#
# The reference test is the whole building on the table. RTHS splits it at floor 1:
#
# * **Realization 1**: the *bottom* story is numerical, the *top* story physical (twin `top`). The
#   numerical bottom story is driven by the ground acceleration and by the **story shear**
#   $V_s = m_2\,\ddot x_2^a$ (eq. 6.1) measured on the physical top story; it returns floor 1's motion
#   $x_1$, and the table is sent $x_1 + x_g$ (eq. 6.2). Inputs $[\ddot x_g, V_s]$, outputs
#   $[x_1, \ddot x_1^a]$ (sect. 6.3.4). Sign: the shear of the part above pulls floor 1 back, so it
#   enters with $-1/m_1$.
# * **Realization 2**: the *bottom* story is physical (twin `bottom`), the *top* story numerical. The
#   numerical top is driven by the measured floor-1 acceleration and returns its base shear $V_s$, which
#   the AMD-2 cart on floor 1 applies as an inertial force (sect. 6.3.5). Input $\ddot x_1^a$, outputs
#   $[\ddot x_2^a, V_s]$.
#
# `ShearBuilding.substructure(1)` returns both as python-control state-space models.

# %%
bottom, top = building.substructure(1)
print("Realization 1, numerical bottom story:", bottom.ninputs, "inputs", bottom.input_labels,
      "->", bottom.output_labels)
print(bottom)
print("Realization 2, numerical top story:", top.input_labels, "->", top.output_labels)
print(top)

# %% [markdown]
# **Check**: closed through the interface, the two substructures must give back the whole building.
# At each frequency, the bottom part gives $\ddot x_1^a = G_{b,a_g}\,\ddot x_g + G_{b,V}\,V_s$ and the
# top part $V_s = G_{t,V}\,\ddot x_1^a$, so
# $\ddot x_1^a/\ddot x_g = G_{b,a_g} / (1 - G_{b,V}\,G_{t,V})$. This is what an ideal RTHS test (no
# delay, perfect actuators and sensors) would measure; the real loops add delay and actuator dynamics,
# and notebooks 2 and 3 deal with them.

# %%
w = 2 * np.pi * f_model
Gb = bottom.frequency_response(w).frdata     # (outputs, inputs, freq)
Gt = top.frequency_response(w).frdata
a1_coupled = Gb[1, 0] / (1 - Gb[1, 1] * Gt[1, 0])
a2_coupled = Gt[0, 0] * a1_coupled
err = max(np.max(np.abs(a1_coupled - H_model[0]) / np.abs(H_model[0])),
          np.max(np.abs(a2_coupled - H_model[1]) / np.abs(H_model[1])))
print(f"coupled substructures vs whole model: largest relative difference {err:.1e}")
assert err < 1e-8

# %% [markdown]
# **A second, independent check: the top story alone.** In Realization 1 the physical specimen is the top
# story by itself on the table (twin configuration `top`). The model's top story (its $m_2, k_2, c_2$, the
# Realization 2 substructure above) predicts that specimen's mode; a one-minute BLWN on `top` measures
# it. The paper measured 2.47 Hz.

# %%
cmd_top = blwn(60.0, fs=FS, cutoff=10.0, rms_acc=0.5, seed=SEED + 1)
record_top, run_top = play("twin:top", cmd_top, FS, OUT / "blwn_top.rec", seed=SEED)
frf_top = estimate_frf(record_top["table_acc"], {"floor2_acc": record_top["floor2_acc"]}, FS,
                       input_name="table_acc", method="lpm", band=(0.3, 20.0))
mode_top = ModalFit(n_modes=1, band=(0.5, 6.0)).fit(frf_top).modes_[0]
poles = np.linalg.eigvals(top.A)
p = poles[poles.imag > 0][0]
print(f"top story alone: measured {mode_top.freq_hz:.4f} Hz, zeta {mode_top.damping:.4f}; "
      f"predicted by the model {abs(p) / (2 * np.pi):.4f} Hz, zeta {-p.real / abs(p):.4f}; "
      f"twin truth {TwinCard(config='top', fs=FS).true_modes().frequencies[0]:.4f} Hz")

# %% [markdown]
# ## What to take to the next step
#
# * the identified building (`building`, or `rths building ... -o building.json` from the command line)
#   is the numerical substructure of both realizations;
# * its modes are the targets an RTHS test must reproduce (notebook 4 checks them);
# * the same FRF machinery, applied from the table *command* to the table's measured position and to the
#   accelerometers, identifies the actuator and sensor dynamics that the compensators of notebook 2 cancel.
#
# Command-line equivalent of this notebook:
#
# ```
# rths excite blwn --duration 600 -o blwn.npz
# rths run --rig twin:full --excitation blwn.npz -o blwn_full.rec
# rths frf blwn_full.rec --input table_acc --output floor1_acc floor2_acc --method lpm -o frf_full.json --plot frf_full.png
# rths modal frf_full.json --modes 2 --band 0.5 6
# rths building frf_full.json --stories 2 --known-mass 2 2.503 --band 0.5 6 -o building.json
# ```
