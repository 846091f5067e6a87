"""Figures of the optimal solutions flown in the plant (``apogen.harness.ocp.tracking``), like the
dissertation's Figures 8-3 to 8-10 (one figure per flight: A range to the target and distance to
the optimal path, B attitude error to the target and to the optimal attitude, C LVLH relative
position against the optimal, D quaternion against the optimal, E force, F torque) and 8-13/8-14
(the constrained path tracked, beside the APF and AAPF obstacle runs: trajectories in LVLH with
the obstacle's path and its 100 m keep-out, range to the target and obstacle distance vs time).
Every panel of a flight spans the flight's time (a short flight shows the optimal plan over the
time flown). Each function returns a matplotlib ``Figure``; ``write`` saves them as PNG into an
``apogen.output.OwnedFolder``.
"""
from __future__ import annotations

import numpy as np

from apogen.harness.sim.figures import new_figure

KEEP_OUT_M = 100.0  # section 4.3.4's keep-out radius, m
DPI = 90
OBSTACLE = "ocp_flight_obstacle.png"
#: the names of the variant flights (``tracking.flights``' "variants"), whatever they are
VARIANT_PATTERN = "ocp_flight_variant_*.png"


def flight_name(kind: str, mode: str, dist: str) -> str:
    return f"ocp_flight_{kind}_{mode}_{dist}.png"


def names(quick: bool) -> list[str]:
    """The files ``write`` makes for ``tracking.flights(quick=quick)`` and, unless quick, the
    obstacle flight (the variants' names: ``VARIANT_PATTERN``)."""
    from apogen.harness.ocp.tracking import KINDS, MODES

    dists = ("undisturbed",) if quick else ("disturbed", "undisturbed")
    return [flight_name(k, m, d) for k in KINDS for m in MODES for d in dists] + ([] if quick else [OBSTACLE])


def _plan_over(t_plan, values, t_end):
    """The optimal plan at its nodes up to ``t_end`` (and at ``t_end``, interpolated): the part
    of it a flight that ends at ``t_end`` is compared with."""
    t_plan = np.asarray(t_plan, float)
    values = np.asarray(values, float)
    keep = t_plan < t_end
    t_end = min(t_end, float(t_plan[-1]))
    last = np.array([np.interp(t_end, t_plan, values[:, i]) for i in range(values.shape[1])])
    return np.append(t_plan[keep], t_end), np.vstack([values[keep], last])


def flight_figure(r):
    fig = new_figure((12, 11))
    ax = fig.subplots(3, 2)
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
    a.set(xlabel="t (s)", ylabel="distance (m)", title="A: relative position magnitude")
    a.legend()
    a.grid(True, which="both", alpha=0.3)
    a = ax[0, 1]
    a.plot(t, r.att_target_deg, label="chaser - target")
    a.plot(t, r.att_optimal_deg, label="chaser - optimal attitude")
    a.set(xlabel="t (s)", ylabel="eigenangle (deg)", title="B: attitude error")
    a.legend()
    a.grid(True, alpha=0.3)
    a = ax[1, 0]
    opt_t, opt_r = _plan_over(r.opt_t, r.opt_r_lvlh, float(t[-1]))
    for i, c in enumerate("xyz"):
        ln, = a.plot(t, r.r_lvlh[:, i], label=f"{c} (plant)")
        a.plot(opt_t, opt_r[:, i], "--", color=ln.get_color(), label=f"{c} (optimal)")
    a.set(xlabel="t (s)", ylabel="LVLH position (m)", title="C: relative position (x radial, y along-track, z normal)")
    a.legend(ncol=3, fontsize=7)
    a.grid(True, alpha=0.3)
    a = ax[1, 1]
    for i, c in enumerate(("eps1", "eps2", "eps3", "eta")):
        ln, = a.plot(t, r.q[:, i], label=f"{c} (plant)")
        a.plot(t, r.q_opt[:, i], "--", color=ln.get_color(), label=f"{c} (optimal)")
    a.set(xlabel="t (s)", ylabel="quaternion (-)", title="D: quaternion (ECI to body, scalar last)")
    a.legend(ncol=4, fontsize=7)
    a.grid(True, alpha=0.3)
    a = ax[2, 0]
    for i, c in enumerate("xyz"):
        ln, = a.step(t, r.force_cmd[:, i], where="post", label=f"{c} commanded")
        a.step(t, r.force_opt[:, i], "--", where="post", color=ln.get_color(), label=f"{c} optimal m u*")
    a.set(xlabel="t (s)", ylabel="force, ECI (N)", title="E: force")
    a.legend(ncol=3, fontsize=7)
    a.grid(True, alpha=0.3)
    a = ax[2, 1]
    for i in range(3):
        ln, = a.plot(t, r.torque_cmd[:, i], label=f"tau{i + 1} commanded")
        a.step(t, r.torque_opt[:, i], "--", where="post", color=ln.get_color(), label=f"tau{i + 1} optimal")
    a.set(xlabel="t (s)", ylabel="torque, body (N m)", title="F: torque")
    a.legend(ncol=3, fontsize=7)
    a.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def obstacle_figure(obstacle: dict):
    opt = obstacle["optimal"]
    runs = [("optimal path, trajectory tracking", opt.t, opt.r_lvlh, opt.obs_r, opt.range_m, opt.obs_dist)]
    for key, label in (("apf", "APF"), ("aapf", "AAPF")):
        s = obstacle.get(key)
        if s is not None:
            runs.append((label, s.t, s.r, s.obs_r, np.linalg.norm(s.r, axis=1), s.obs_dist))
    fig = new_figure((14, 10))
    ax = fig.subplots(2, 2)
    fig.suptitle("Section 8.2.7: constrained minimum-effort path tracked, APF and AAPF (cf. Figures 8-13, 8-14)")
    k_min = int(np.argmin(opt.obs_dist))
    for a, (i, j), lab in ((ax[0, 0], (1, 0), ("y along-track (m)", "x radial (m)")),
                           (ax[0, 1], (1, 2), ("y along-track (m)", "z normal (m)"))):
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
    a.set(xlabel="t (s)", ylabel="distance (m)", title="range to the target")
    a.legend(fontsize=8)
    a.grid(True, which="both", alpha=0.3)
    a = ax[1, 1]
    for name, t, _, _, _, d in runs:
        a.plot(t, d, label=name)
    a.axhline(KEEP_OUT_M, color="r", ls="--", label="keep-out 100 m")
    a.set(xlabel="t (s)", ylabel="chaser - obstacle (m)", title="obstacle distance")
    a.legend(fontsize=8)
    a.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def figures(flights, obstacle) -> dict:
    """The figures of ``tracking.flights(...)`` (one per flight, ocp_flight_KIND_MODE_(un)disturbed.png,
    and ocp_flight_variant_NAME.png) and of ``tracking.obstacle_flight(...)`` (ocp_flight_obstacle.png):
    file name -> ``Figure``."""
    from apogen.harness.ocp.tracking import KINDS

    out = {}
    flights = flights or {}
    for kind in KINDS:
        for mode, runs in flights.get(kind, {}).items():
            for dist, r in runs.items():
                out[flight_name(kind, mode, dist)] = flight_figure(r)
    for name, r in (flights.get("variants") or {}).items():
        out[f"ocp_flight_variant_{name}.png"] = flight_figure(r)
    if obstacle and obstacle.get("optimal") is not None:
        out[OBSTACLE] = obstacle_figure(obstacle)
    return out


def write(flights, obstacle, folder) -> list:
    """The flight PNGs into ``folder`` (an ``apogen.output.OwnedFolder``); their paths."""
    return [folder.savefig(fig, name, dpi=DPI) for name, fig in figures(flights, obstacle).items()]
