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
# # 3. Stability of Realization 2: force feedback through an inertial shaker
#
# In **Realization 2** the bottom story is the physical specimen on the table and the top story is
# numerical. The numerical top story is shaken by the *measured* floor-1 acceleration $a_1$; its base
# shear $V_s$ must then act on the physical floor. No actuator can push on a floor that moves with the
# table from outside it, so the force comes from an **inertial shaker**: the AMD-2 cart riding on floor 1.
# Accelerating the cart (mass $m_{AMD}$) relative to the floor pushes the floor back with
# $-m_{AMD}\,a_{cart}$. The cart's commanded relative acceleration (paper eq. 6.3, with the mass
# bookkeeping of `docs/architecture.md`) is
#
# $$a_{rel} = \frac{V_s + \beta\,a_1}{m_{AMD}},\qquad \beta = dm = m_1 - M_r ,$$
#
# where $m_1$ is floor 1's mass in the reference building and $M_r$ the floor's mass on the rig (plate and
# moving cart). This is **force feedback through a moving reference**: $a_1$ is measured, goes through the
# model and the cart, and comes back as a force on the very floor whose acceleration was measured, a few
# milliseconds later. The characteristic equation has the form
#
# $$\Delta(s) = P(s) + s^2 Q(s)\,e^{-s\tau} = 0,\qquad P = M_r s^2 + c_1 s + k_1,\qquad
#   Q = (S(s) + \beta)\,G(s)\,K(s)\,H(s),$$
#
# with $S$ the numerical top's shear per unit base acceleration, $G$ the cart's tracking, $K$ a compensator,
# $H$ the sensor, and $\tau$ the total loop delay. Broken at the delay, the open loop is $L = s^2 Q / P$
# with negative feedback: $1 + L(s)e^{-s\tau} = 0$, the convention of
# `rths_design.stability.delay_margin`.
#
# This notebook computes, with `rths_design.stability`:
#
# 1. the **exact delay margin** (no Pade approximation, no grid) of the ideal loop and with the mass
#    correction variants;
# 2. the **neutral-type check**: $L$ is biproper, and if $|L(j\infty)| \ge 1$ *every* positive delay is
#    unstable;
# 3. the margin with the runtime's real **cart servo**, without and with **compensation**, and the
#    trade-off between compensation and margin;
# 4. the **PSI** (performance-sensitivity index) of each case, a **stability map** over the mass
#    correction and the delay, and the closed-loop modes the test would show.

# %%
import matplotlib.pyplot as plt
import numpy as np
import control as ct
from scipy import signal
from scipy.optimize import brentq

from rths_design.compensation import design_inverse, discretize
from rths_design.sysid.building import ShearBuilding
from rths_design.stability import (cart_servo_tracking, discrete_delay_margin, psi_from_margin, realization2,
                                   rightmost_roots, sample_loop)
from rths_design.workflows.twin_truth import twin_structure

FS = 1000.0
RIG_DELAYS = {"actuator": 1.5 / FS, "sensor": 0.0}   # one sample of card latency + half a sample of hold, s
# this notebook studies the nominal twin: its structure and floor-1 mass budget (on a rig: the identified
# building and the weighed floor plate and cart, which the loop models take explicitly)
reference, masses = twin_structure()
RIG = {"rig_floor_mass": masses["plate"] + masses["cart"], "cart_mass": masses["cart"]}  # floor 1 with the cart; cart


def loop_r2(**kwargs):
    """Realization 2 of the reference with the rig's floor-1 masses."""
    return realization2(reference, **RIG, **kwargs)

print("reference building: m =", np.round(reference.masses, 3), "kg, k =", np.round(reference.stiffness, 1),
      "N/m, c =", np.round(reference.damping, 3), "N s/m")
print("rig floor-1 budget:", {k: round(v, 3) for k, v in masses.items()}, "kg")


def describe(name, m):
    """One line per margin: the numbers a test engineer looks at."""
    intervals = ", ".join(f"[{1e3 * lo:.2f}, {1e3 * hi:.2f}]" for lo, hi in m.stable_intervals[:3])
    print(f"{name:<34} margin {1e3 * m.tau:7.3f} ms at {m.omega / (2 * np.pi):6.2f} Hz | |L(j inf)| "
          f"{m.gain_inf:.3f} neutral {str(m.neutral):<5} | unstable roots at zero delay {m.rhp_at_zero} | "
          f"stable for delays (ms) {intervals or '-'}")


# %% [markdown]
# ## 1. The ideal loop: perfect cart and sensor, only a delay
#
# With $G = H = K = 1$, the loop's only imperfection is the delay. Three choices of the mass-correction
# term $\beta$:
#
# * `"dm"`: $\beta = m_1 - M_r$, the correction derived from floor 1's equation of motion (reproduces the
#   reference exactly at zero delay);
# * `"paper"`: $\beta = -m_{AMD}$, eq. 6.3 as printed (right only for a reference whose floor mass excludes
#   the cart);
# * `"none"`: $\beta = 0$.
#
# How the margin is computed: the crossing frequencies are the positive roots of
# $|D(j\omega)|^2 - |N(j\omega)|^2$ (a polynomial, so none is missed), the delays at which each is
# crossed follow from the phase, and the direction of each crossing from the slope of $|L|$; walking the
# crossings gives every interval of stability.

# %%
for mc in ("dm", "paper", "none"):
    describe(f"ideal, mass correction {mc!r}", loop_r2(mass_correction=mc).margin())

# %% [markdown]
# The high-frequency gain $|L(j\infty)|$ of the `"dm"` loop is about 0.72: the measured $a_1$ is fed back
# through the mass correction with no dynamics in between. It is close to 1, the neutral limit, which is
# the next section.
#
# ## 2. The neutral-type check
#
# Because $L$ is biproper, $\Delta(s)$ is a *neutral* quasi-polynomial: for large $|s|$ it behaves like
# $1 + L(j\infty)\,e^{-s\tau}$, whose roots are $s = (\ln|L(j\infty)| + j\,(\pi + 2\pi n))/\tau$. With
# $|L(j\infty)| > 1$ they all have positive real part, for **every** $\tau > 0$, however small: no
# compensator can save the test, only a lower high-frequency gain can. Put a compensator with a flat gain
# $K$ in the loop:

# %%
for K in (1.0, 1.3, 1.5, 2.0):
    describe(f"ideal, flat compensator gain {K}", loop_r2(compensator=K).margin())

# %% [markdown]
# Independent check, with the spectral method (Chebyshev collocation of the delay system plus Newton on the
# characteristic equation, `rightmost_roots`): at $K = 2$ and $\tau = 1$ ms the rightmost roots must lie at
# $\mathrm{Re}\,s = \ln|L(j\infty)|/\tau$.

# %%
loop_k2 = loop_r2(compensator=2.0)
gain_inf = loop_k2.margin().gain_inf
roots = rightmost_roots(loop_k2.open_loop(), 1e-3, count=4)
print(f"predicted Re s = ln({gain_inf:.3f}) / 1 ms = {np.log(gain_inf) / 1e-3:.2f} 1/s")
print("rightmost roots (1/s):", np.round(roots, 2))

# %% [markdown]
# This is why every compensator in this project has a **bound on its gain above the band**
# (`max_hf_gain_db`, notebook 2), and why the runtime's mass-path compensator (`mass=auto`) is designed so
# that $(m_{AMD} + dm)/p\,|K_m H_s| \le 0.93$ above 10 Hz, $H_s$ the accelerometer's 50 Hz low-pass: below
# the 0.95 the bundle builder accepts. Bounding the path rather than $K_m$ alone lets $K_m$ rise where the
# sensor rolls off, which buys a flat in-band gain (docs/rths-loops.md, "Neutral loop").
#
# ## 3. The cart as a position servo
#
# So far the cart was a perfect force generator, which is how the runtime drives it in Realization 2
# (`cart_mode="force"`: the force is fed forward as a voltage, with back-EMF and friction compensated).
# The obvious alternative is to integrate the commanded acceleration twice and let the rig's 6 Hz PD
# position loop follow it (`cart_mode="position"`, tracking transfer `cart_servo_tracking()`). Inside a
# 0-10 Hz band a 6 Hz servo lags badly, and the loop is **unstable even without delay**:

# %%
G = cart_servo_tracking()
print("cart tracking G(s) =", G)
uncompensated = loop_r2(cart=G, cart_mode="position", delays=RIG_DELAYS).margin()
describe("cart servo, no compensator", uncompensated)

# %% [markdown]
# **With compensation.** The analytic inverse of the servo (notebook 2's `design_inverse`, here on the
# servo model with the card's 1.5 ms latency as the delay to predict), for three bounds on the
# compensator's gain above 20 Hz. Undoing a 6 Hz servo up to 10 Hz takes gain above the band, and gain
# above the band is exactly what the delay margin pays for. An independent brute-force margin (a dense
# frequency grid for $|L(j\omega)| = 1$, refined by `brentq`, then the phase condition) is printed
# beside the exact one.

# %%
def brute_force_margin(L, w_lo=0.1, w_hi=1e4, n=20_001):
    """Smallest crossing delay (s) from a dense grid of |L(jw)| = 1 (an independent check)."""
    w = np.logspace(np.log10(w_lo), np.log10(w_hi), n)
    excess = np.abs(L(1j * w)) - 1.0
    taus = []
    for i in np.flatnonzero(np.diff(np.sign(excess))):
        wc = brentq(lambda x: abs(L(1j * x)) - 1.0, w[i], w[i + 1], xtol=1e-13)
        taus.append(((np.angle(L(1j * wc)) + np.pi) % (2 * np.pi)) / wc)
    return min(taus) if taus else np.inf


designs = {}
for bound in (20.0, 30.0, 40.0):
    C = design_inverse(G, RIG_DELAYS["actuator"], (0.0, 10.0), fs=FS, max_hf_gain_db=bound)
    loop = loop_r2(cart=G, compensator=C.tf, cart_mode="position", delays=RIG_DELAYS)
    m = loop.margin()
    designs[bound] = (C, loop, m)
    describe(f"servo + inverse, bound {bound:.0f} dB", m)
    print(f"{'':<34} headroom (margin - delay present) {1e3 * loop.headroom():+.3f} ms, "
          f"PSI {psi_from_margin(m).value:.2f} ({psi_from_margin(m).sensitivity}); "
          f"brute-force margin {1e3 * brute_force_margin(loop.open_loop()):.3f} ms")

# %% [markdown]
# Read it as a trade-off: the 20 dB design leaves tracking error in the band (stable but less accurate),
# the 40 dB design tracks best but leaves the least margin. Choose with the margin in view
# (`loop.headroom()`), not only the tracking error.
#
# **PSI** (Maghareh, Dyke et al. 2014) is $\log_{10}(\tau_{cr} / 1\,\mathrm{ms})$: $\ge 2$ low
# sensitivity to delay, 1-2 moderate, 0-1 high, $< 0$ very high. Realization 2 is a high-sensitivity test
# whatever the compensator: its margin is a few milliseconds.
#
# **The exported filter gives the same answer.** The runtime runs a discrete compensator (Tustin, second-order
# sections); the stability package maps it back by the inverse Tustin transform.

# %%
C30, loop30, m30 = designs[30.0]
D30 = discretize(C30, FS, (0.0, 10.0))
b, a = signal.sos2tf(np.asarray(D30.sos))
loop_discrete = loop_r2(cart=G, compensator=ct.tf(b, a, 1.0 / FS), cart_mode="position", delays=RIG_DELAYS)
describe("servo + exported discrete filter", loop_discrete.margin())

# %% [markdown]
# **Check by the spectrum.** Just below the margin the rightmost root must be in the left half-plane, just
# above it in the right half-plane (`rightmost_roots`: Chebyshev collocation of the delay system, then
# Newton on the characteristic equation). And in discrete time, with the loop sampled at 1 kHz through a
# zero-order hold and one sample of computation delay (`sample_loop`; together the rig's 1.5 ms), the
# number of whole samples of *extra* delay it tolerates.

# %%
for factor in (0.95, 1.05):
    r = rightmost_roots(loop30.open_loop(), factor * m30.tau, count=1, N=30)[0]
    print(f"delay {factor:.2f} x margin: rightmost root {r.real:+.4f} {r.imag:+.2f}j 1/s")
dmargin = discrete_delay_margin(sample_loop(loop30.open_loop(), 1.0 / FS))
print(f"discrete: stable for up to {dmargin.max_samples} whole samples of extra delay "
      f"(crossing at {dmargin.samples:.2f} samples)")

# %% [markdown]
# ## 4. A stability map: mass correction against delay
#
# For each value of $\beta$ the exact analysis gives the delay margin, the boundary of the stable region.
# Two loops: the ideal force-driven cart and the position servo with the 30 dB compensator; the circles
# are the brute-force check of the compensated loop. The grey line is the delay already present on the rig
# (1.5 ms); a design point must sit well below the curve.

# %%
betas = np.linspace(-masses["cart"], 1.5 * (reference.masses[0] - (masses["plate"] + masses["cart"])), 25)
loops_by_label = {"ideal force-driven cart": {},
                  "position servo + 30 dB inverse": {"cart": G, "compensator": C30.tf, "cart_mode": "position"}}
curves, checks = {}, {}
for label, kwargs in loops_by_label.items():
    loops = [loop_r2(mass_correction=float(bv), **kwargs) for bv in betas]
    curves[label] = np.array([lp.margin(tau_max=0.05).tau for lp in loops])
    if kwargs:  # the compensated loop is the demanding one; the ideal loop was checked above
        checks[label] = np.array([brute_force_margin(lp.open_loop(), n=5001) for lp in loops])
fig, ax = plt.subplots(figsize=(7.5, 4))
for label, taus in curves.items():
    line, = ax.plot(betas, 1e3 * taus, label=f"delay margin, {label}")
    ax.fill_between(betas, 0, 1e3 * taus, color=line.get_color(), alpha=0.12)
    if label in checks:
        ax.plot(betas, 1e3 * checks[label], "o", ms=3, mfc="none", color=line.get_color(),
                label=f"brute-force check, {label}")
dm_value = reference.masses[0] - (masses["plate"] + masses["cart"])
for x, text in ((dm_value, "dm"), (-masses["cart"], "paper eq. 6.3")):
    ax.axvline(x, color="0.4", ls=":")
    ax.text(x, 0.3, f" {text}", fontsize=8)
ax.axhline(1e3 * sum(RIG_DELAYS.values()), color="0.5", lw=1)
ax.set(xlabel="mass correction beta (kg)", ylabel="total loop delay (ms)", ylim=(0, 15),
       title="Realization 2: stable below the curves")
ax.legend(fontsize=7, loc="upper left")
ax.grid(alpha=0.3)
worst = {label: float(np.max(np.abs(curves[label] - checks[label]))) for label in checks}
print("largest difference exact vs brute force (ms):", {k: round(1e3 * v, 3) for k, v in worst.items()})

# %% [markdown]
# The circles are computed independently of `delay_margin` and should lie on its curve. Where they do
# not, trust the circles: at the time of writing `delay_margin` takes its crossing frequencies from a
# zero-pole-gain form of the open loop, whose zeros are inaccurate for this non-minimal 13-state
# realization (the compensator cancels the servo's poles), so its margin of the compensated loop can be
# off by milliseconds either way. The printed largest difference says whether that is still the case.

# %% [markdown]
# ## 5. What the test would show
#
# The closed-loop modes of the compensated loop at the rig's delay (exact roots of $\Delta(s)$), against
# the reference building's modes. The compensator was designed to predict the rig's 1.5 ms, so at exactly
# that delay the loop reproduces the reference; any mismatch between the delay compensated and the delay
# present leaves the frequencies almost unchanged but moves the damping (here by about 0.3-0.5 % of
# critical per 1.5 ms, in opposite directions for the two modes): the accuracy side of the same coin.

# %%
ref = ShearBuilding(np.array(reference.masses), np.array(reference.stiffness), np.array(reference.damping)).modes()
for tau_ms in (0.0, 1e3 * sum(RIG_DELAYS.values()), 3.0):
    modes = loop30.modes(tau=tau_ms * 1e-3)
    text = ", ".join(f"{f:.3f} Hz / {100 * z:.2f} %" for f, z in modes[:2])
    print(f"delay {tau_ms:4.1f} ms: {text}")
print("reference:        " + ", ".join(f"{f:.3f} Hz / {100 * z:.2f} %" for f, z in zip(ref["freq_hz"], ref["damping"])))

# %% [markdown]
# ## Summary
#
# * Realization 2 is a biproper force-feedback loop: check $|L(j\infty)| < 1$ first (`neutral`); above it
#   no delay is safe.
# * Its delay margin is a few milliseconds; driven as a position servo the cart makes it unstable without
#   compensation, and too much compensation gain above the band eats the margin again. Choose the compensator with the
#   margin in view (`loop.headroom()`), not only its tracking error.
# * The mass correction $\beta = dm$ is what makes the test reproduce the reference; it also widens the
#   margin compared with the paper's eq. 6.3.
#
# Command-line equivalent: describe the loop in a `rths.loop/1` file (see `docs/stability.md`) and run
# `rths stability LOOP.json --plot map.png`.
