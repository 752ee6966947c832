# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 4. Running an RTHS test and judging it
#
# The point of a hybrid test is to reproduce the response of the *whole* structure while only part of it
# is built. So an RTHS test is judged against a **reference**: the fully physical test. On a real rig the
# reference is a test of the complete specimen, when one can be built (here it can: the two-story
# structure fits on the table); on the twin it is the `full` configuration under the same ground motion.
#
# This notebook runs **Realization 1** on the twin (the paper's experiment):
#
# * the **bottom story is numerical**: a discrete state-space model advanced every millisecond by the
#   runtime, driven by the ground motion and by the measured story shear $V_s = m_2\,a_2$ (eq. 6.1);
# * the **top story is physical**: twin configuration `top`, the top story alone on the table; the table
#   is sent the numerical floor's absolute position $x_1 + x_g$ (eq. 6.2).
#
# It then evaluates the test with `rths_design.evaluation` (the benchmark criteria of Silva et al. 2020)
# against the `full` test, and, to show what the hybrid loop buys, against a plain shake-table test of the
# top story alone under the same ground motion.

# %%
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from rths_design.bundles import build_test_bundle
from rths_design.evaluation import evaluate_records, response_errors
from rths_design.io import feasibility, kanai_tajimi, load_ground_motion, load_record, motion_to_table_command
from rths_design.lab import play
from rths_design.workflows.twin_truth import twin_structure
from rths_design.sysid.building import ShearBuilding
from rths_design.sysid.delays import delays_from_record
from rths_design.sysid.excitation import blwn
from rths_runtime.bundle import load_test_bundle, write_test_bundle
from rths_runtime.loops import check_test_feasible, open_test_rig, run_test

FS = 1000.0
SEED = 0
OUT = Path(tempfile.mkdtemp(prefix="rths_nb04_"))
# Real ground-motion records (PEER .AT2 files) come from the folder named by the environment variable
# RTHS_MOTIONS; without it a seeded Kanai-Tajimi motion stands in, so the notebook runs anywhere.
MOTIONS = Path(os.environ["RTHS_MOTIONS"]) if os.environ.get("RTHS_MOTIONS") else None
RECORD_NAME = "ImperialValley1940_ElCentro_NS_180_PEER_IELC180.AT2"   # El Centro 1940, 40 s

# %% [markdown]
# ## 1. The numerical substructure and the rig's delays
#
# The numerical bottom story comes from the identified building (notebook 1, or `rths building`). To keep
# this notebook short it takes the model the twin was built from (`twin_structure()`), which notebook 1
# recovers to about 0.1 %.
#
# The loop needs two delays, measured from a short BLWN run on `top` (`delays_from_record`):
#
# * **table**: from the command's sample index to the encoder position (servo lag plus the card's
#   one-sample latency), from the slope of the FRF phase;
# * **sensor**: the accelerometer behind the encoder's second difference (its 50 Hz filter is about
#   4.5 ms of lag in the band; notebook 2 shows the FRF).
#
# The runtime does not ignore them: it **predicts** the numerical model's output over the delay (state
# transition over the horizon with the last input held, rows computed at export time), so the table is sent
# where floor 1 *will be* when the command takes effect.

# %%
reference, _ = twin_structure()
building = ShearBuilding(np.array(reference.masses), np.array(reference.stiffness), np.array(reference.damping))
record_id, _ = play("twin:top", blwn(40.0, fs=FS, seed=20), FS, OUT / "delays_top.rec", seed=SEED)
delays = delays_from_record(record_id)
print({k: f"{1e3 * v:.3f} ms" for k, v in delays.items()})

# %% [markdown]
# ## 2. The test bundle
#
# Everything the runtime needs is exported into one sealed JSON **bundle**: the discretized numerical
# substructure (exact zero-order hold at 1 kHz), its prediction rows, the parameters $m_1, m_2$, the
# delays, the rig configuration it must run on, the detector of numerical instability. In the lab this file
# is what is copied to the lab PC; the runtime there imports only the standard library.

# %%
bundle_path = write_test_bundle(OUT / "r1_test.json", build_test_bundle(1, building, 1, FS, delays=delays))
bundle = load_test_bundle(bundle_path, fs=FS)
print(f"Realization {bundle.realization} on configuration {bundle.configuration!r}, fs {bundle.fs:g} Hz")
print("parameters:", {k: round(v, 4) for k, v in bundle.parameters.items()})
print("delays:", {k: f"{1e3 * v:.3f} ms" for k, v in bundle.delays.items()})

# %% [markdown]
# ## 3. The ground motion, scaled to fit
#
# A recorded earthquake is far larger than a desktop table can play. `motion_to_table_command` turns the
# accelerogram into a displacement command (band-pass, drift-free double integration, tapers), and every
# peak is proportional to the scale, so the largest feasible scale follows from one evaluation. In
# Realization 1 the table must play $x_g + x_1$, more than $x_g$ alone; `check_test_feasible` simulates
# the reference offline and reports the table's peak, so the scale is chosen against both, with 10 %
# margin.

# %%
if MOTIONS is not None and (MOTIONS / RECORD_NAME).is_file():
    motion = load_ground_motion(MOTIONS / RECORD_NAME)
    source = RECORD_NAME
else:
    motion = kanai_tajimi(duration=30.0, seed=SEED)
    source = "Kanai-Tajimi (seed 0): no El Centro record in RTHS_MOTIONS"
unit = motion_to_table_command(motion, fs=FS, scale=1.0, pad=3.0)
ground_scale = feasibility(unit).max_scale
trial = motion_to_table_command(motion, fs=FS, scale=0.25 * ground_scale, pad=3.0)
plan = check_test_feasible(bundle, trial.displacement.tolist())
table_cap = 0.0722 - 0.005   # the rig's stroke interlock, minus the 5 mm the check keeps in reserve, m
r1_scale = 0.25 * ground_scale * table_cap / plan["table_peak"]
scale = 0.9 * min(ground_scale, r1_scale)
cmd = motion_to_table_command(motion, fs=FS, scale=scale, pad=3.0)
xg = cmd.displacement
print(f"{source}: PGA {motion.pga:.2f} m/s^2, {xg.size / FS:.1f} s with padding")
print(f"largest scale for the ground alone {ground_scale:.3g}, for x_g + x_1 {r1_scale:.3g}; playing {scale:.3g}")
print("command peaks:", {k: round(float(v), 4) for k, v in cmd.peaks.items()})

# %% [markdown]
# ## 4. Three runs on the twin
#
# 1. **reference**: the whole structure (`full`) under $x_g$;
# 2. **Realization 1**: the numerical bottom story + the physical top story (`top`), closed loop;
# 3. **open loop on `top`**: the top story alone under $x_g$, what a conventional shake-table test of the
#    part would give.
#
# On the lab PC the second one is `rths run --rig quanser:top --bundle r1_test.json --excitation motion.npz`.

# %%
rec_ref, run_ref = play("twin:full", xg, FS, OUT / "reference_full.rec", seed=SEED)
rig = open_test_rig("twin:top", bundle, seed=SEED)
summary = run_test(rig, bundle, xg.tolist(), recorder=str(OUT / "r1.rec"))
rec_r1 = load_record(OUT / "r1.rec")
rec_top, _ = play("twin:top", xg, FS, OUT / "open_loop_top.rec", seed=SEED)
print(f"reference tripped: {run_ref['tripped']}; R1 tripped: {summary['tripped']} ({summary['reason']}), "
      f"{summary['samples']} samples")
print("R1 record: numerical channels", [n for n in rec_r1.channels if n.startswith("num_")])

# %% [markdown]
# ## 5. Evaluation
#
# `evaluate_records(test, reference)` computes, on the channels both records share:
#
# * **tracking** (command -> measurement, here `table_cmd -> table_pos`): the delay that maximizes their
#   cross-correlation, and the normalized RMS and peak tracking errors;
# * **response**: for each floor acceleration, the normalized RMS error
#   $\mathrm{NRMSE} = \mathrm{rms}(x - x_{ref}) / \mathrm{rms}(x_{ref})$ and the peak error, after a
#   zero-phase 20 Hz low-pass on both (sensor noise above the band is not error).
#
# In Realization 1 floor 2 is physical (`floor2_acc`), floor 1 is numerical (`num_a1`): the latter is
# compared with `response_errors` directly.

# %%
ev_r1 = evaluate_records(rec_r1, rec_ref)
ev_top = evaluate_records(rec_top, rec_ref)
floor1 = response_errors(rec_r1["num_a1"], rec_ref["floor1_acc"], FS)
track = ev_r1.tracking["table_cmd->table_pos"]
print(f"R1 table tracking: delay {1e3 * track['delay_s']:.3f} ms, NRMSE {track['nrmse']:.2%}, "
      f"peak error {track['peak_error']:.2%}")
print(f"{'':<28}{'NRMSE':>8}{'peak error':>12}{'peak':>9}{'ref peak':>10}   (m/s^2)")
for label, res in (("R1 floor 2 (physical)", ev_r1.responses["floor2_acc"]),
                   ("R1 floor 1 (numerical)", floor1),
                   ("open loop top, floor 2", ev_top.responses["floor2_acc"])):
    print(f"{label:<28}{res['nrmse']:>8.2%}{res['peak_error']:>12.2%}{res['peak']:>9.3f}{res['reference_peak']:>10.3f}")

# %% [markdown]
# ## 6. Time histories

# %%
t = np.arange(xg.size) / FS
fig, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
axes[0].plot(t, rec_ref["floor2_acc"], lw=0.8, color="k", label="reference (full)")
axes[0].plot(t, rec_r1["floor2_acc"], lw=0.8, ls="--", label="Realization 1 (physical top)")
axes[0].plot(t, rec_top["floor2_acc"], lw=0.6, alpha=0.7, label="open loop, top story alone")
axes[0].set_ylabel("floor 2 acc (m/s$^2$)")
axes[1].plot(t, rec_ref["floor1_acc"], lw=0.8, color="k", label="reference (full)")
axes[1].plot(t, rec_r1["num_a1"], lw=0.8, ls="--", label="Realization 1 (numerical bottom)")
axes[1].set_ylabel("floor 1 acc (m/s$^2$)")
axes[2].plot(t, 1e3 * xg, lw=1.0, color="k", label="ground x_g")
axes[2].plot(t, 1e3 * rec_r1["table_cmd"], lw=1.0, color="C0", label="R1 table command x_g + x_1")
axes[2].plot(t, 1e3 * rec_r1["table_pos"], lw=0.8, ls="--", color="C3", label="R1 table position")
axes[2].set(ylabel="table (mm)", xlabel="time (s)")
for ax in axes:
    ax.legend(fontsize=8, loc="upper right")
    ax.grid(alpha=0.3)
fig.suptitle(f"{source} at scale {scale:.3g}")
fig.tight_layout()

# %% [markdown]
# ## What the numbers mean
#
# * The open-loop test of the top story alone is far from the reference: without the bottom story the
#   specimen sees the wrong input. The hybrid loop restores it; its remaining error is the accuracy of the
#   test (a few percent NRMSE is good for RTHS; the paper's Realization 1 shifted the second mode from
#   3.58 Hz to 3.74 Hz).
# * If the error were large, the first suspects are the delays (re-measure them, or compensate the paths
#   as in notebook 2) and the numerical model (notebook 1). The stability margin (notebook 3) says how much
#   unmodelled delay the test can take before it goes unstable; the runtime's instability detector stops
#   a test whose numerical energy grows against the input.
# * From the command line: `rths evaluate r1.rec --reference reference_full.rec` prints the same criteria
#   (`--json` for a machine-readable summary).
