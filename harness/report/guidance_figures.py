"""The figures of ``apogen report guidance``: the chapter 5/6 examples (trajectories, states,
controls, running costs, estimates), the section 8.1 samples and histograms, and the control-period
sweep. Each ``_plot_*`` returns a matplotlib ``Figure``; ``write_plots`` saves them as PNG into an
``apogen.output.OwnedFolder``.
"""
from __future__ import annotations

import numpy as np

from apogen.harness.campaign import runner as C
from apogen.harness.report.guidance_runs import (DISSERTATION_MC, EXAMPLES, KEY, LABEL, MODELS, READINGS, SWEEP_DT,
                                                 UNITS)
from apogen.harness.report.guidance_tables import _g
from apogen.harness.sim.figures import new_figure as _figure

#: the files of ``--plots``
FIGURE_NAMES = ["fig5_2_cwh_apf.png", "fig5_3_cwh_apf_cost.png", "fig5_4_saa_apf.png", "fig6_3_cwh_aapf.png",
                "fig6_4_cwh_aapf_cost.png", "fig6_5_cwh_aapf_theta.png", "fig6_6_saa_aapf.png",
                "fig6_7_saa_aapf_theta.png", "fig8_1_initial_conditions.png", "fig8_2_histograms.png",
                "fig_period_effect.png"]
DPI = 110


# -- figures ---------------------------------------------------------------------------------
def _tight(fig):
    fig.tight_layout()
    return fig


def _legend(ax, among=(), **kw):
    """A legend on ``ax`` with one entry per label of ``ax`` and of the panels ``among`` (a label
    drawn twice, or in other panels only, is listed once)."""
    unique = {}
    for a in (ax, *among):
        for h, lab in zip(*a.get_legend_handles_labels()):
            unique.setdefault(lab, h)
    ax.legend(list(unique.values()), list(unique), **kw)


def _equal3d(ax, pts):
    """Equal scales on the three axes of a 3D plot (a cube around the points)."""
    pts = np.asarray(pts, float).reshape(-1, 3)
    c = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
    h = 0.5 * float((pts.max(axis=0) - pts.min(axis=0)).max()) or 1.0
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(c[2] - h, c[2] + h)
    ax.set_box_aspect((1, 1, 1))


def _vline(ax, t, theirs=None):
    """The settling time, and the dissertation's."""
    if t is not None:
        ax.axvline(t, color="k", ls="--", lw=0.8, label=f"settles {t:.5g} s")
    if theirs is not None:
        ax.axvline(theirs, color="tab:gray", ls=":", lw=1.0, label=f"dissertation {theirs:.5g} s")


def _plot_cwh(res, res2, title, t_diss):
    fig = _figure((12, 9))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    ob = C.OBSTACLES_14
    ax.scatter(ob[:, 0], ob[:, 1], ob[:, 2], c="k", s=25, label="obstacles")
    ax.plot(res.x[:, 0], res.x[:, 1], res.x[:, 2], color="tab:blue", lw=1.2, label="trajectory")
    if res2 is not None:
        ax.plot(res2.x[:, 0], res2.x[:, 1], res2.x[:, 2], color="tab:orange", lw=1.0, ls="--", label="T - t reading")
    ax.scatter(*res.x[0], c="tab:green", s=40, marker="o", label="start")
    ax.scatter(0, 0, 0, c="tab:red", s=60, marker="*", label="target")
    _equal3d(ax, np.vstack([res.x, ob]))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title("A  Trajectory")
    ax.legend(fontsize=7, loc="upper left")
    names = "xyz"
    for i, (data, lab, ttl) in enumerate(((res.x, "position (m)", "B  Position"),
                                          (res.xd, "velocity (m/s)", "C  Velocity"),
                                          (res.dv, "velocity change dv (m/s)", "D  Control (velocity change)"))):
        a = fig.add_subplot(2, 2, 2 + i)
        for j in range(3):
            a.plot(res.t, data[:, j], lw=1.0, label=names[j] if i < 2 else f"dv{names[j]}")
        a.set_xlabel("t (s)")
        a.set_ylabel(lab)
        a.set_title(ttl)
        _vline(a, res.settle_time, t_diss if i == 0 else None)
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(title)
    return _tight(fig)


def _plot_cost(results, title, t_diss, cost_diss, unit):
    fig = _figure((8, 5))
    ax = fig.add_subplot(1, 1, 1)
    for lab, res, style in results:
        if res is None:
            continue
        ax.plot(res.t, res.effort, style, lw=1.2, label=lab)
        if res.settle_time is not None:
            ax.plot([res.settle_time], [res.cost_at_settle], "ko", ms=4)
    if t_diss is not None and cost_diss is not None:
        ax.plot([t_diss], [cost_diss], "r*", ms=10, label=f"dissertation: {cost_diss:g} {unit} at {t_diss:g} s")
    elif t_diss is not None:
        ax.axvline(t_diss, color="r", ls=":", label=f"dissertation: settles {t_diss:g} s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"V(t) ({unit})")
    ax.set_title(title + " (dots: at settling)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _tight(fig)


def _plot_saa(res, res2, title, t_diss):
    fig = _figure((12, 8))
    names = "123"
    panels = ((res.x, "relative attitude alpha (rad)", "A  Relative attitude alpha"),
              (res.xd, "relative rate (rad/s)", "B  Relative rate"),
              (res.tau, "torque tau (N m)", "C  Torque (compensation included)"))
    for i, (data, lab, ttl) in enumerate(panels):
        a = fig.add_subplot(2, 2, 1 + i)
        for j in range(3):
            a.plot(res.t[:-1] if i == 2 else res.t, data[:-1, j] if i == 2 else data[:, j], lw=1.0,
                   label=(f"tau{names[j]}" if i == 2 else f"{'alpha' if i == 0 else 'rate'}{names[j]}"))
        a.set_xlabel("t (s)")
        a.set_ylabel(lab)
        a.set_title(ttl)
        _vline(a, res.settle_time, t_diss if i == 0 else None)
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    a = fig.add_subplot(2, 2, 4)
    a.plot(res.t, res.effort, lw=1.2, label="V(t)")
    if res2 is not None:
        a.plot(res2.t, res2.effort, "--", lw=1.0, label="T - t reading")
    _vline(a, res.settle_time)
    a.set_xlabel("t (s)")
    a.set_ylabel("running cost V (N m s)")
    a.set_title("D  Running cost")
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    fig.suptitle(title)
    return _tight(fig)


def _plot_theta(res, res2, title, gcfg_m, unit="s^-1"):
    fig = _figure((12, 6.5))
    names = ("rho11", "rho12", "rho13", "rho22", "rho23", "rho33")
    for i in range(6):
        a = fig.add_subplot(2, 3, i + 1)
        a.plot(res.t, res.theta[:, i], lw=1.2, label="T fixed")
        if res2 is not None and res2.theta is not None:
            a.plot(res2.t, res2.theta[:, i], "--", lw=1.0, label="T - t")
        for b in (gcfg_m["theta_min"][i], gcfg_m["theta_max"][i]):
            a.axhline(b, color="tab:gray", ls=":", lw=0.8, label="projection box")
        for r, c, lab in ((res, "k", "T fixed"), (res2, "tab:orange", "T - t")):
            if r is not None and r.handover_time is not None:
                a.axvline(r.handover_time, color=c, ls="-.", lw=0.7, label=f"hand-over ({lab})")
        a.set_title(f"theta{i + 1} = {names[i]}", fontsize=9)
        a.set_xlabel("t (s)")
        a.set_ylabel(f"{names[i]} ({unit})")
        a.grid(alpha=0.3)
        if i == 0:
            _legend(a, fontsize=7)
    fig.suptitle(title)
    return _tight(fig)


def _plot_initial(report):
    fig = _figure((12, 5.5))
    sd = report.get("samples_drawn", {})
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    if "cwh" in sd:
        x = np.asarray(sd["cwh"]["x0"])
        ax.scatter(x[:, 0], x[:, 1], x[:, 2], s=8, facecolors="none", edgecolors="tab:blue", label="initial positions")
    ob = C.OBSTACLES_14
    ax.scatter(ob[:, 0], ob[:, 1], ob[:, 2], c="k", s=25, label="obstacles")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    _equal3d(ax, np.vstack([np.asarray(sd["cwh"]["x0"]).reshape(-1, 3), ob]) if "cwh" in sd else ob)
    ax.set_title("A  CWH initial positions and obstacles")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 2, 2, projection="3d")
    if "saa" in sd:
        a = np.asarray(sd["saa"]["x0"])
        ax.scatter(a[:, 0], a[:, 1], a[:, 2], s=8, facecolors="none", edgecolors="tab:blue")
    ax.set_xlabel("alpha1 (rad)")
    ax.set_ylabel("alpha2 (rad)")
    ax.set_zlabel("alpha3 (rad)")
    if "saa" in sd and len(sd["saa"]["x0"]):
        _equal3d(ax, np.asarray(sd["saa"]["x0"]))
    ax.set_title("B  SAA initial orientations")
    fig.suptitle(f"Figure 8-1: {report['samples']} samples per campaign, seed {report['seed']}")
    return _tight(fig)


def _plot_histograms(report, bins=30):
    from matplotlib.ticker import MaxNLocator

    camp = report["campaigns"]
    models = [m for m in MODELS if m in camp]
    fig = _figure((13, 3.1 * 2 * len(models)))
    for mi, m in enumerate(models):
        for q, (field, lab) in enumerate((("effort", f"cost ({UNITS[m]})"), ("settle_time", "settle time (s)"))):
            vals = [np.array([v for v in camp[m][KEY[rd]]["per_sample"][field] if v is not None], float)
                    for rd in READINGS]
            allv = np.concatenate([v for v in vals if v.size] or [np.zeros(1)])
            # common bins for the three methods; the top 0.5 % of the pooled values go into the
            # last bin so that a few outliers do not squash the histograms
            lo, hi = float(allv.min()), float(np.percentile(allv, 99.5))
            edges = np.linspace(lo, hi if hi > lo else lo + 1.0, bins + 1)
            for c, rd in enumerate(READINGS):
                a = fig.add_subplot(2 * len(models), 3, (2 * mi + q) * 3 + c + 1)
                v = vals[c]
                n_out = int((v > edges[-1]).sum())
                if v.size:
                    a.hist(np.minimum(v, edges[-1]), bins=edges, color="tab:blue", edgecolor="black", linewidth=0.4)
                    if v.mean() <= edges[-1]:
                        a.axvline(v.mean(), color="r", lw=1.0, label="our mean")
                sd = DISSERTATION_MC[m][rd[0]][q]
                a.axvline(sd, color="k", ls=":", lw=1.0, label="dissertation mean")
                a.set_title(f"{m.upper()} {LABEL[rd]} {lab.split(' (')[0]}: mean {_g(v.mean()) if v.size else '-'} "
                            f"(dissertation {_g(sd)})\nn = {v.size}"
                            + (f", {n_out} > {_g(edges[-1], '.3g')} in the last bin" if n_out else ""), fontsize=7)
                a.set_xlabel(f"{LABEL[rd]} {lab}", fontsize=8)
                a.set_ylabel("samples (count)", fontsize=8)
                a.yaxis.set_major_locator(MaxNLocator(integer=True))
                a.tick_params(labelsize=7)
    _legend(fig.axes[0], fig.axes[1:], fontsize=6)
    fig.suptitle("Figure 8-2: costs and settling times, ours and the dissertation's means")
    return _tight(fig)


def _plot_period(report):
    from matplotlib.ticker import FormatStrFormatter, LogLocator

    fig = _figure((12, 8))
    styles = {"apf": "o-", "aapf_fixed": "s-", "aapf_ttg": "^--"}
    for mi, m in enumerate(MODELS):
        for q, (field, lab) in enumerate((("settle_time", "settle time (s)"), ("effort", f"effort ({UNITS[m]})"))):
            a = fig.add_subplot(2, 2, 2 * mi + q + 1)
            for rd in READINGS:
                rows = [r for r in report["period_sweep"] if r["model"] == m and r["key"] == KEY[rd]]
                dts = np.array([r["dt"] for r in rows], float)
                ys = np.array([np.nan if r[field] is None else r[field] for r in rows], float)
                a.plot(dts, ys, styles[KEY[rd]], label=LABEL[rd])
                ns = np.isnan(ys)
                if ns.any():   # not settled: a cross at the bottom of the panel
                    a.plot(dts[ns], np.full(ns.sum(), 0.03), "x", color="r", ms=9, mew=2,
                           transform=a.get_xaxis_transform())
            for meth, c in (("apf", "tab:blue"), ("aapf", "tab:orange")):
                sv = EXAMPLES[(m, meth)]["dissertation_settle" if q == 0 else "dissertation_effort"]
                if sv is not None:
                    a.axhline(sv, color=c, ls=":", lw=1.0, label=f"dissertation {meth.upper()} {sv:g}")
            a.axvline(C.DEFAULT_DT[m], color="k", ls="-.", lw=0.7, label="default period")
            a.set_xscale("log")
            a.set_yscale("log")
            a.minorticks_off()
            a.set_xticks(list(SWEEP_DT[m]))
            a.set_xticklabels([f"{d:g}" for d in SWEEP_DT[m]])
            a.yaxis.set_major_locator(LogLocator(subs=(1.0, 1.5, 2.0, 3.0, 5.0, 7.0)))
            a.yaxis.set_major_formatter(FormatStrFormatter("%g"))
            a.set_xlabel("control period dt (s)")
            a.set_ylabel(lab)
            a.set_title(f"{m.upper()}: {lab.split(' (')[0]} vs control period (x: not settled)", fontsize=9)
            a.grid(alpha=0.3, which="both")
            a.legend(fontsize=7)
    fig.suptitle("Control-period effect on the chapter 5/6 examples (log scales)")
    return _tight(fig)


def figures(report: dict) -> dict:
    """The figures of the report: file name -> ``Figure`` (the examples' when they ran)."""
    raw = report["_raw"]["examples"]
    get = lambda m, k: raw.get((m, k)) if not isinstance(raw.get((m, k)), dict) else None
    g = report["configuration"]["guidance"]
    out = {}
    a51, a61, t61 = get("cwh", "apf"), get("cwh", "aapf_fixed"), get("cwh", "aapf_ttg")
    a52, a62, t62 = get("saa", "apf"), get("saa", "aapf_fixed"), get("saa", "aapf_ttg")
    e = EXAMPLES
    if a51 is not None:
        out["fig5_2_cwh_apf.png"] = _plot_cwh(a51, None, "Figure 5-2: APF, CWH (Table 5-1)",
                                              e[("cwh", "apf")]["dissertation_settle"])
        out["fig5_3_cwh_apf_cost.png"] = _plot_cost([("APF", a51, "-")], "Figure 5-3: APF running cost, CWH",
                                                    2620.0, 16.94, "m/s")
    if a52 is not None:
        out["fig5_4_saa_apf.png"] = _plot_saa(a52, None, "Figure 5-4: APF, SAA (Table 5-2)",
                                              e[("saa", "apf")]["dissertation_settle"])
    if a61 is not None:
        out["fig6_3_cwh_aapf.png"] = _plot_cwh(a61, t61, "Figure 6-3: AAPF, CWH (Table 6-1, T fixed; dashed: T - t)",
                                               e[("cwh", "aapf")]["dissertation_settle"])
        out["fig6_4_cwh_aapf_cost.png"] = _plot_cost([("AAPF, T fixed", a61, "-"), ("AAPF, T - t", t61, "--")],
                                                     "Figure 6-4: AAPF running cost, CWH", 1715.0, 8.63, "m/s")
        out["fig6_5_cwh_aapf_theta.png"] = _plot_theta(a61, t61, "Figure 6-5: AAPF estimates, CWH", g["cwh"])
    if a62 is not None:
        out["fig6_6_saa_aapf.png"] = _plot_saa(a62, t62, "Figure 6-6: AAPF, SAA (Table 6-2, T fixed; panel D dashed: "
                                               "T - t)", e[("saa", "aapf")]["dissertation_settle"])
        out["fig6_7_saa_aapf_theta.png"] = _plot_theta(a62, t62, "Figure 6-7: AAPF estimates, SAA", g["saa"])
    out["fig8_1_initial_conditions.png"] = _plot_initial(report)
    out["fig8_2_histograms.png"] = _plot_histograms(report)
    out["fig_period_effect.png"] = _plot_period(report)
    return out


def write_plots(report: dict, folder) -> list[str]:
    """The figures into ``folder`` (an ``apogen.output.OwnedFolder``, which has claimed
    ``FIGURE_NAMES``); their paths."""
    return [str(folder.savefig(fig, name, dpi=DPI)) for name, fig in figures(report).items()]
