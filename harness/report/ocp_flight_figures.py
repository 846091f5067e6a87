"""Figures of the optimal solutions flown in the plant (``apogen.harness.ocp.tracking``), like the
dissertation's Figures 8-3 to 8-10 (one figure per flight: A range to the target and distance to
the optimal path, B attitude error to the target and to the optimal attitude, C LVLH relative
position against the optimal, D quaternion against the optimal, E force, F torque) and 8-13/8-14
(the constrained path tracked, beside the APF and AAPF obstacle runs: trajectories in LVLH with
the obstacle's path and its 100 m keep-out, range to the target and obstacle distance vs time).
matplotlib, Agg backend, PNG.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

KEEP_OUT_M = 100.0  # section 4.3.4's keep-out radius, m


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _flight_figure(r, path: Path) -> str:
    plt = _plt()
    fig, ax = plt.subplots(3, 2, figsize=(12, 11))
    fig_no = r.text.get("figure") if r.text else None
    title = (f"{r.kind} {r.mode} tracking, {'with' if r.disturbed else 'without'} disturbances, "
             f"{'ideal' if r.ideal else 'modelled'} actuators")
    o = r.options or {}
    extra = ", ".join(x for x in ("rate-error attitude law" if o.get("rate_error") else "",
                                  "PCHIP knots at the interval midpoints" if o.get("knots") == "mid" else "") if x)
    fig.suptitle(title + (f", {extra}" if extra else "") + (f" (cf. dissertation Figure {fig_no})" if fig_no else ""))
    t = r.t
    a = ax[0, 0]
    a.semilogy(t, np.maximum(r.range_m, 1e-6), label="chaser - target")
    a.semilogy(t, np.maximum(r.to_optimal_m, 1e-6), label="chaser - optimal path")
    a.set(xlabel="t [s]", ylabel="distance [m]", title="A: relative position magnitude")
    a.legend()
    a.grid(True, which="both", alpha=0.3)
    a = ax[0, 1]
    a.plot(t, r.att_target_deg, label="chaser - target")
    a.plot(t, r.att_optimal_deg, label="chaser - optimal attitude")
    a.set(xlabel="t [s]", ylabel="eigenangle [deg]", title="B: attitude error")
    a.legend()
    a.grid(True, alpha=0.3)
    a = ax[1, 0]
    for i, c in enumerate("xyz"):
        ln, = a.plot(t, r.r_lvlh[:, i], label=f"{c} (plant)")
        a.plot(r.opt_t, r.opt_r_lvlh[:, i], "--", color=ln.get_color(), label=f"{c} (optimal)")
    a.set(xlabel="t [s]", ylabel="LVLH position [m]", title="C: relative position (x radial, y along-track, z normal)")
    a.legend(ncol=3, fontsize=7)
    a.grid(True, alpha=0.3)
    a = ax[1, 1]
    for i, c in enumerate(("eps1", "eps2", "eps3", "eta")):
        ln, = a.plot(t, r.q[:, i], label=f"{c} (plant)")
        a.plot(t, r.q_opt[:, i], "--", color=ln.get_color(), label=f"{c} (optimal)")
    a.set(xlabel="t [s]", ylabel="quaternion [-]", title="D: quaternion (ECI to body, scalar last)")
    a.legend(ncol=4, fontsize=7)
    a.grid(True, alpha=0.3)
    a = ax[2, 0]
    for i, c in enumerate("xyz"):
        ln, = a.step(t, r.force_cmd[:, i], where="post", label=f"{c} commanded")
        a.step(t, r.force_opt[:, i], "--", where="post", color=ln.get_color(), label=f"{c} optimal m u*")
    a.set(xlabel="t [s]", ylabel="force, ECI [N]", title="E: force")
    a.legend(ncol=3, fontsize=7)
    a.grid(True, alpha=0.3)
    a = ax[2, 1]
    for i in range(3):
        ln, = a.plot(t, r.torque_cmd[:, i], label=f"tau{i + 1} commanded")
        a.step(t, r.torque_opt[:, i], "--", where="post", color=ln.get_color(), label=f"tau{i + 1} optimal")
    a.set(xlabel="t [s]", ylabel="torque, body [N m]", title="F: torque")
    a.legend(ncol=3, fontsize=7)
    a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


def _obstacle_figure(obstacle: dict, path: Path) -> str:
    plt = _plt()
    opt = obstacle["optimal"]
    runs = [("optimal path, trajectory tracking", opt.t, opt.r_lvlh, opt.obs_r, opt.range_m, opt.obs_dist)]
    for key, label in (("apf", "APF"), ("aapf", "AAPF")):
        s = obstacle.get(key)
        if s is not None:
            runs.append((label, s.t, s.r, s.obs_r, np.linalg.norm(s.r, axis=1), s.obs_dist))
    fig, ax = plt.subplots(2, 2, figsize=(14, 10))
    fig.suptitle("Section 8.2.7: constrained minimum-effort path tracked, APF and AAPF (cf. Figures 8-13, 8-14)")
    k_min = int(np.argmin(opt.obs_dist))
    for a, (i, j), lab in ((ax[0, 0], (1, 0), ("y along-track [m]", "x radial [m]")),
                           (ax[0, 1], (1, 2), ("y along-track [m]", "z normal [m]"))):
        for name, t, r, o, _, _ in runs:
            a.plot(r[:, i], r[:, j], label=name)
        a.plot(opt.opt_r_lvlh[:, i], opt.opt_r_lvlh[:, j], "k:", label="optimal plan (nodes)")
        if opt.opt_obs_lvlh is not None:
            a.plot(opt.opt_obs_lvlh[:, i], opt.opt_obs_lvlh[:, j], "m:", label="obstacle (plan, two-body)")
        a.plot(opt.obs_r[:, i], opt.obs_r[:, j], "r-", lw=2, label="obstacle (plant)")
        c = opt.obs_r[k_min]
        th = np.linspace(0, 2 * np.pi, 200)
        a.plot(c[i] + KEEP_OUT_M * np.cos(th), c[j] + KEEP_OUT_M * np.sin(th), "r--",
               label=f"{KEEP_OUT_M:g} m keep-out at t = {opt.t[k_min]:g} s")
        a.plot([0], [0], "k*", ms=12, label="target")
        a.set(xlabel=lab[0], ylabel=lab[1], title="LVLH trajectory (chaser relative to the target)")
        a.set_aspect("equal", adjustable="datalim")
        a.grid(True, alpha=0.3)
    ax[0, 1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    a = ax[1, 0]
    for name, t, _, _, rng, _ in runs:
        a.semilogy(t, np.maximum(rng, 1e-3), label=name)
    a.semilogy(opt.t, np.maximum(opt.to_optimal_m, 1e-6), ":", label="tracked - optimal path")
    a.set(xlabel="t [s]", ylabel="distance [m]", title="range to the target")
    a.legend(fontsize=8)
    a.grid(True, which="both", alpha=0.3)
    a = ax[1, 1]
    for name, t, _, _, _, d in runs:
        a.plot(t, d, label=name)
    a.axhline(KEEP_OUT_M, color="r", ls="--", label="keep-out 100 m")
    a.set(xlabel="t [s]", ylabel="chaser - obstacle [m]", title="obstacle distance")
    a.legend(fontsize=8)
    a.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return str(path)


def write(flights, obstacle, out_dir) -> list[str]:
    """PNG figures of ``tracking.flights(...)`` (one per flight, ocp_flight_KIND_MODE_(un)disturbed.png,
    and ocp_flight_variant_NAME.png)
    and of ``tracking.obstacle_flight(...)`` (ocp_flight_obstacle.png), into out_dir."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    files = []
    flights = flights or {}
    for kind in ("min_time", "min_effort", "lq"):
        for mode, runs in flights.get(kind, {}).items():
            for dist, r in runs.items():
                files.append(_flight_figure(r, out / f"ocp_flight_{kind}_{mode}_{dist}.png"))
    for name, r in (flights.get("variants") or {}).items():
        files.append(_flight_figure(r, out / f"ocp_flight_variant_{name}.png"))
    if obstacle and obstacle.get("optimal") is not None:
        files.append(_obstacle_figure(obstacle, out / "ocp_flight_obstacle.png"))
    return files
