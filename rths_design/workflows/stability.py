"""Stability of both realizations from the identified parts: margins, PSI, delay maps, earthquake feasibility.

Step 5 of the demo.  The loop models (:func:`rths_design.stability.realization1`
and :func:`~rths_design.stability.realization2`) are built from the
identified building and the fits and compensators of the compensation step
(:func:`stability_loops`), uncompensated and compensated; each is summarized
by its exact delay margin, the stable interval around the delay present,
PSI and its closed-loop modes (:func:`loop_summary`).  The largest feasible
scale of each earthquake combines the table's limits and Realization 2's
cart demand (:func:`feasibility_rows`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from rths_design.workflows.common import ACTUATOR_LATENCY, FS, PAPER, pyplot

__all__ = ["stability_loops", "loop_summary", "demo_motions", "feasibility_rows", "step_stability"]


def stability_loops(building, fits, compensators, masses=None):
    """Realization 1 and 2 loops, uncompensated and compensated, from the identified parts.

    Parameters
    ----------
    building : ShearBuilding
        The identified reference structure.
    fits : dict
        Channel -> fit ``G(s) e^{-s tau}`` (``table_pos``, ``floor2_acc``, ``floor1_acc``).
    compensators : dict
        Channel -> continuous compensator (``table_pos``, ``floor2_acc``, ``floor1_acc``).
    masses : dict, optional
        Realization 2's weighed masses, ``floor`` (floor 1 without the cart) and ``cart`` (kg), as
        :func:`rths_design.workflows.twin_truth.weigh` returns them; default the nominal twin's (the
        demo's rehearsal).

    Returns
    -------
    dict
        ``{"realization1": {"uncompensated": loop, "compensated": loop}, "realization2": {...}}``.
    """
    import control as ct

    from rths_design.stability import realization1, realization2
    from rths_design.workflows.twin_truth import weigh

    w = weigh() if masses is None else masses
    r2_masses = {"rig_floor_mass": w["floor"] + w["cart"], "cart_mass": w["cart"]}
    comps = compensators
    G_t, H_2, H_1 = fits["table_pos"], fits["floor2_acc"], fits["floor1_acc"]
    d1 = {"actuator": G_t.delay, "sensor": H_2.delay}
    # Realization 2 drives the cart by force feed-forward (the runtime's): commanded -> applied
    # force is the voltage amplifier (gain 1) with the card's latency as its delay
    d2 = {"actuator": ACTUATOR_LATENCY, "sensor": H_1.delay}
    return {
        "realization1": {
            "uncompensated": realization1(building, table=G_t.tf, sensor=H_2.tf, delays=d1),
            # compensated sensing: the floor-2 compensator filters the measured acceleration
            "compensated": realization1(building, table=G_t.tf, sensor=ct.series(H_2.tf, comps["floor2_acc"].tf),
                                        compensator=comps["table_pos"].tf, delays=d1),
        },
        "realization2": {
            "uncompensated": realization2(building, cart=1.0, sensor=H_1.tf, delays=d2, cart_mode="force",
                                          **r2_masses),
            "compensated": realization2(building, cart=1.0, sensor=H_1.tf, compensator=comps["floor1_acc"].tf,
                                        delays=d2, cart_mode="force", **r2_masses),
        },
    }


def loop_summary(loop):
    """Margin, the stable delay interval around the delay present, PSI and closed-loop modes.

    A compensated loop that predicts its delay can be unstable at zero delay
    (margin 0, PSI "unstable") and stable at the delay it was designed for:
    ``interval`` is the stable interval containing the delay present,
    ``headroom`` the delay that can still be added inside it (s, ``-inf``
    outside every interval) and ``slack`` the delay that can be removed.

    Parameters
    ----------
    loop : LoopModel
        A loop of :func:`stability_loops`.

    Returns
    -------
    dict
    """
    from rths_design.stability import psi_from_margin

    m = loop.margin()
    p = psi_from_margin(m)
    present = loop.tau
    inside = [(lo, hi) for lo, hi in m.stable_intervals if lo <= present < hi]
    modes = [[float(f), float(z)] for f, z in loop.modes(f_max=FS / 2)]
    interval = inside[0] if inside else None
    return {"margin": m.as_dict(), "delays": dict(loop.delays), "delay_present": present,
            "stable_at_present_delay": interval is not None,
            "interval": list(interval) if interval else None,
            "headroom": interval[1] - present if interval else -math.inf,
            "slack": present - interval[0] if interval else -math.inf,
            "psi": {"value": p.value, "sensitivity": p.sensitivity},
            # every root below Nyquist: an instability of the compensated loops can sit far above
            # the structural modes (where the fits extrapolate beyond the identified band)
            "modes_hz_zeta": modes, "unstable_modes": [[f, z] for f, z in modes if z <= 0]}


def _plot_maps(loops, summaries, path, quick):
    """R2 maps: (sensor, actuator) delay plane from the exact intervals, and the two-path map."""
    from rths_design.stability import plot_two_delay_map, two_delay_map

    plt = pyplot()
    comp = loops["realization2"]["compensated"]
    s = summaries["realization2"]
    fig, axes = plt.subplots(1, 2, figsize=(12, 5))
    span = 1.5e-3 * max(1.0, 1e3 * max(v["margin"]["tau"] for v in s.values()
                                         if not isinstance(v["margin"]["tau"], str)))
    ts = np.linspace(0.0, span, 121)
    S, A = np.meshgrid(ts, ts)
    ax = axes[0]
    for (label, summ), color in zip(s.items(), ("tab:orange", "tab:blue")):
        stable = np.zeros_like(S, bool)
        for lo, hi in summ["margin"]["stable_intervals"]:
            hi = math.inf if hi == "inf" else hi
            stable |= (S + A >= lo) & (S + A < hi)
        ax.contour(1e3 * S, 1e3 * A, stable.astype(float), levels=[0.5], colors=color)
        ax.contourf(1e3 * S, 1e3 * A, stable.astype(float), levels=[0.5, 1.5], colors=[color], alpha=0.15)
        ax.plot([], [], color=color, label=f"{label}: stable below")
    d = comp.delays
    ax.plot(1e3 * d["sensor"], 1e3 * d["actuator"], "k*", ms=12, label="identified delays")
    ax.set_xlabel("sensor delay (ms)")
    ax.set_ylabel("actuator delay (ms)")
    ax.set_title("Realization 2: (sensor, actuator) delays\n(in series: the boundary is their sum)")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    L1, L2 = comp.path_loops()
    tmax = max(3 * comp.tau, 0.01)
    # root counts by collocation cost ~0.5 s a grid point for this loop: a coarse grid (3 x 3 in
    # the quick run), the exact crossing curves carry the boundaries between the regions
    n, N = (3, 16) if quick else (7, 16)
    with np.errstate(over="ignore", invalid="ignore"):  # Newton steps far into the left half-plane
        dmap = two_delay_map(L1, L2, tau1_max=tmax, tau2_max=tmax, n1=n, n2=n, N=N)
    plot_two_delay_map(dmap, ax=axes[1])
    info = {"tau_max_s": tmax, "grid": n, "collocation_degree": N,
            "unstable_points": int(np.count_nonzero(dmap.unstable)),
            "stable_at_zero_delays": bool(dmap.unstable[0, 0] == 0),
            "curve_points": int(sum(len(c) for c in dmap.curves))}
    axes[1].plot(1e3 * comp.tau, 1e3 * comp.tau, "k*", ms=12, label="both paths at the delay present")
    axes[1].legend(fontsize=8, loc="upper right")
    axes[1].set_xlabel("numerical-shear path delay (ms)")
    axes[1].set_ylabel("mass-correction path delay (ms)")
    axes[1].set_title("Realization 2, compensated: delay of each path\n(dots: crossing curves; "
                      "colour: unstable roots)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return info


def demo_motions(motions_dir, used=None, quick=False):
    """The earthquakes whose feasibility is checked: every record in the folder, or the one played.

    Parameters
    ----------
    motions_dir : str or Path or None
        Folder of real ground-motion records (``.at2``, ``.dat``, ``.txt``).
    used : GroundMotion, optional
        The motion of the earthquake step: the only one without a folder or when ``quick``.
    quick : bool
        Check ``used`` only.

    Returns
    -------
    list of GroundMotion
    """
    from rths_design.io import load_ground_motion

    if quick or motions_dir is None:
        return [used] if used is not None else []
    out = []
    for p in sorted(Path(motions_dir).iterdir()):
        if p.suffix.lower() in (".at2", ".dat", ".txt") and p.is_file():
            out.append(load_ground_motion(p))
    return out


def feasibility_rows(motions, loop):
    """Largest scale of each earthquake: table limits and the Realization 2 cart demand.

    Parameters
    ----------
    motions : list of GroundMotion
        The earthquakes.
    loop : LoopModel
        A Realization 2 loop (its cart stroke and voltage demand).

    Returns
    -------
    list of dict
        Per motion: table and cart limits and the largest feasible scale.
    """
    from rths_design.io import feasibility, motion_to_table_command
    from rths_design.stability import cart_demand

    rows = []
    for motion in motions:
        cmd = motion_to_table_command(motion, fs=FS, scale=1.0, pad=3.0)
        table = feasibility(cmd)
        # the band-limited acceleration the table is asked for, decimated to 200 Hz (its content
        # ends at 20 Hz): 5x fewer FFT lines for the same linear response
        cart = cart_demand(loop, cmd.acceleration[::5], 5.0 / FS, scale=1.0)
        rows.append({"motion": motion.name, "pga_ms2": motion.pga, "table_max_scale": table.max_scale,
                     "table_binding": table.binding, "cart_max_scale": cart.max_scale,
                     "cart_stroke_at_1_m": cart.stroke, "cart_voltage_at_1_v": cart.voltage,
                     "max_scale": min(table.max_scale, cart.max_scale)})
    return rows


def _ms(x):
    """s -> ms, keeping the "inf" strings of :meth:`DelayMargin.as_dict`."""
    if isinstance(x, str):
        return x
    return 1e3 * x


def step_stability(ctx):
    """Step 5: margins, PSI, neutral status, R2 delay maps and earthquake feasibility.

    Parameters
    ----------
    ctx : DemoContext
        Output folder, options and the objects of earlier steps (``building``, ``fits``,
        ``compensators``, ``motion``).

    Returns
    -------
    section : dict
        Its summary section (see :mod:`rths_design.workflows.demo` for the keys the report reads).
    figures : dict
        Figure name -> file name under ``ctx.out``.
    """
    loops = stability_loops(ctx.results["building"], ctx.results["fits"], ctx.results["compensators"])
    summaries, rows = {}, []
    for real, pair in loops.items():
        summaries[real] = {}
        for label, loop in pair.items():
            s = loop_summary(loop)
            summaries[real][label] = s
            m = s["margin"]
            tau = m["tau"]
            iv = s["interval"]
            rows.append([real, label, 1e3 * s["delay_present"], _ms(tau),
                         f"[{_ms(iv[0]):.4g}, {_ms(iv[1]):.4g})" if iv else "none",
                         _ms(s["headroom"]), "yes" if s["stable_at_present_delay"] else "NO", m["neutral"],
                         m["gain_inf"], s["psi"]["value"], s["psi"]["sensitivity"],
                         ", ".join(f"{f:.3f} Hz / {100 * z:.2f} %" for f, z in s["modes_hz_zeta"][:2]) or "-",
                         ", ".join(f"{f:.1f} Hz / {100 * z:.2f} %" for f, z in s["unstable_modes"]) or "none"])
            where = (f"stable on [{_ms(iv[0]):.3g}, {_ms(iv[1]):.3g}) ms, headroom {_ms(s['headroom']):.3g} ms"
                     if iv else "UNSTABLE at the delay present")
            ctx.log(f"  {real} {label}: margin {tau if isinstance(tau, str) else f'{1e3 * tau:.3f} ms'}, "
                    f"delay present {1e3 * s['delay_present']:.3f} ms ({where}), PSI {s['psi']['value']:.2f}")
    maps = _plot_maps(loops, summaries, ctx.out / "stability_map_r2.png", ctx.quick)
    motions = demo_motions(ctx.motions_dir, ctx.results.get("motion"), ctx.quick)
    feas = feasibility_rows(motions, loops["realization2"]["compensated"])
    section = {"loops": summaries, "map": maps, "feasibility": feas,
               "assumptions": {
                   "structure": "identified shear building (building.json)",
                   "realization1": "table = table_pos fit, sensor = floor2_acc fit (compensated: times its "
                                   "compensator), compensator = table_pos compensator; delays = fitted delays",
                   "realization2": "cart_mode force, drive force = command (gain 1) after the card latency "
                                   f"{1e3 * ACTUATOR_LATENCY:.1f} ms; sensor = floor1_acc fit; compensator = "
                                   "floor1_acc compensator on both paths; mass correction dm"}}
    section["tables"] = [
        {"title": "Exact delay margins: margin = end of the first stable interval from zero delay; headroom = "
                  "delay that can be added inside the interval around the delay present; PSI = log10(margin / 1 ms)",
         "columns": ["loop", "", "delay present (ms)", "margin (ms)", "stable interval around it (ms)",
                     "headroom (ms)", "stable now",
                     "neutral", "|L(j inf)|", "PSI", "sensitivity", "structural modes at present delay",
                     "unstable roots (f / damping)"],
         "rows": rows},
        {"title": "Largest feasible scale of each earthquake (table limits; Realization 2 cart stroke "
                  "and voltage, compensated loop)",
         "columns": ["motion", "PGA (m/s^2)", "table max scale", "table binding", "cart max scale",
                     "largest scale"],
         "rows": [[r["motion"], r["pga_ms2"], r["table_max_scale"], r["table_binding"], r["cart_max_scale"],
                   r["max_scale"]] for r in feas]},
    ]
    r1 = summaries["realization1"]["compensated"]["modes_hz_zeta"]
    if len(r1) >= 2:
        section["paper"] = [{"key": "r1_second_mode_predicted_hz",
                             "quantity": "Realization 1 second mode, predicted by the loop model",
                             "paper": PAPER["r1_second_mode_hz"], "measured": r1[1][0],
                             "reference": PAPER["full_modes_hz"][1], "unit": "Hz",
                             "note": "prediction of the compensated loop model at the identified delays"
                                     + ("" if summaries["realization1"]["compensated"]["stable_at_present_delay"]
                                        else " (which the model finds unstable: see the margins)")
                                     + "; reference: the paper's full test"}]
    return section, {"stability_map_r2": "stability_map_r2.png"}
