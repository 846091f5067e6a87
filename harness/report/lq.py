"""``apogen report lq``: chapter 7 reproduced from the generated C, next to the dissertation.

S* comes from a tight backward integration of the differential Riccati equation (scipy), the
approximations S^(k) from the generated kernels through cffi, and the costs J^(k) from
simulating the closed loop u = -K^(k)(t) x with the generated gains.
"""
from __future__ import annotations

import contextlib
import json
import sys
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

from apogen.harness.build.library import Library, generated_dir
from apogen.harness.check.reference import two_dof_matrix, yath_theta_matrix

TF = 20.0
X0 = np.array([2.0, 1.0])
GRID = np.linspace(0.0, TF, 2001)

#: the dissertation's values (Tables 7-2 to 7-6): max |S^(k)_ij - S*_ij| for ij = 11, 12, 21, 22
DISSERTATION_DIFF = {
    "pi": [[2.28, 2.29, 2.29, 1.35], [46.04, 44.36, 45.66, 43.82], [2.21, 2.10, 2.05, 1.19],
           [22.99, 14.88, 20.52, 13.07], [2.11, 1.84, 1.89, 1.03], [6.35e3, 4.44e3, 6.09e3, 4.26e3],
           [2.12, 1.80, 1.73, 1.04], [90.45, 68.80, 80.38, 61.00]],
    "hc1": [[2.28, 2.29, 2.29, 1.35], [1.97, 1.67, 2.29, 1.35], [1.68, 2.50, 2.28, 1.34],
            [1.92, 3.39, 2.26, 1.33], [2.99, 4.09, 2.24, 1.32], [4.08, 4.68, 2.22, 1.36], [5.16, 5.21, 2.22, 1.51]],
    "hc2": [[2.28, 2.29, 2.29, 1.35], [12.92, 12.17, 12.54, 11.67], [2.13, 1.88, 1.84, 0.98],
            [1.03, 0.99, 0.99, 0.48], [1.55, 1.16, 1.13, 0.39], [1.12, 1.00, 0.92, 0.46], [1.05, 0.84, 0.72, 0.26]],
    "hc3": [[2.28, 2.29, 2.29, 1.35], [1.53, 1.54, 1.54, 1.01], [1.34, 1.16, 1.14, 0.63],
            [1.44, 1.18, 1.16, 0.55], [1.44, 1.19, 1.16, 0.56], [1.41, 1.17, 1.14, 0.56]],
}
#: Table 7-3: J* and J^(k)
DISSERTATION_COST = {
    "pi": [223.18, 92.34, 91.35, 29.78, 59.12, 1.25e32, 43.76, 57.43],
    "hc1": [223.18, 229.20, 240.02, 243.15, 250.03, 282.32, 369.90],
    "hc2": [223.18, 31.93, 41.18, 8.80, 11.73, 9.36, 8.90],
    "hc3": [223.18, 15.67, 11.13, 11.70, 11.73, 11.41],
}
DISSERTATION_JSTAR = 8.44
TABLES = {"pi": "7-2", "hc1": "7-4", "hc2": "7-5", "hc3": "7-6"}
WHY = {
    "hc1": "Appendix C implemented as derived; the dissertation's Table 7-4 is not reproducible (it is not even "
           "symmetric in S12, S21, which S^(k) of case 1 is by construction; docs/departures.md A3).",
    "pi": "order 5: U is nearly singular on part of the horizon, so its cost depends on the last digits of "
          "the arithmetic (the dissertation's 1.25e32 in Table 7-3 and ours both mean 'unusable').",
    "jstar": "J* from a tight backward DRE integration is 8.43 (Table 7-3 prints 8.44; docs/departures.md A4).",
}


B = np.array([[0.0], [1.0]])


def riccati_star(grid=GRID) -> np.ndarray:
    """S*(t) on the grid, by backward integration of the DRE (4-15) from S(t_f) = I."""

    def rhs(t, s):
        S = s.reshape(2, 2)
        A = two_dof_matrix(t)
        return -(np.eye(2) - S @ B @ B.T @ S + A.T @ S + S @ A).ravel()

    sol = solve_ivp(rhs, (TF, 0.0), np.eye(2).ravel(), t_eval=grid[::-1], method="DOP853", rtol=1e-12, atol=1e-12)
    return sol.y.T[::-1].reshape(-1, 2, 2)


def closed_loop_cost(gain) -> tuple[float, np.ndarray, np.ndarray]:
    """J = 1/2 x(t_f)'x(t_f) + 1/2 int (x'x + u^2) dt for u = -gain(t) x, x(0) = [2, 1]; and x, u on GRID.

    When the integration stops early (a gain too large for the solver's step), J is the cost up to
    where it got, with that state in the terminal term, and x, u are NaN beyond that time (the dense
    output would extrapolate there).
    """

    def rhs(t, y):
        x = y[:2]
        u = -float((gain(t) @ x).item())
        dx = two_dof_matrix(t) @ x + B[:, 0] * u
        return np.concatenate([dx, [0.5 * (x @ x + u * u)]])

    sol = solve_ivp(rhs, (0.0, TF), np.concatenate([X0, [0.0]]), method="DOP853", rtol=1e-10, atol=1e-12,
                    dense_output=True)
    xf = sol.y[:2, -1]
    ts = GRID
    xs = sol.sol(ts)[:2]
    if sol.status != 0:
        xs[:, ts > sol.t[-1]] = np.nan
    us = np.array([-float((gain(t) @ xs[:, i]).item()) for i, t in enumerate(ts)])
    return float(sol.y[2, -1] + 0.5 * xf @ xf), xs, us


@dataclass
class Case:
    method: str
    order: int
    max_diff: list[float]
    cost: float
    bad_status: int  # grid points where the kernel reported a failure
    dissertation_diff: list[float] | None = None
    dissertation_cost: float | None = None
    series: dict = field(default_factory=dict, repr=False)


def run(lib: Library, log=None) -> dict:
    Sstar = riccati_star()
    jstar = 0.5 * X0 @ Sstar[0] @ X0
    cases: list[Case] = []
    for method in ("pi", "hc1", "hc2", "hc3"):
        k = 0
        while f"lq_two_dof_{method}_k{k}" in lib.functions:
            fn = lib.functions[f"lq_two_dof_{method}_k{k}"]
            if log:
                log(f"lq: {method} order {k}")
            S = np.empty((len(GRID), 2, 2))
            bad = 0
            for i, t in enumerate(GRID):
                st, Si, _ = fn(t, TF)
                bad += st != 0
                S[i] = Si
            diff = np.abs(S - Sstar).reshape(len(GRID), 4).max(axis=0)

            def gain(t, fn=fn):
                return fn(t, TF)[2].reshape(1, 2)

            cost, xs, us = closed_loop_cost(gain)
            sd = DISSERTATION_DIFF[method][k] if k < len(DISSERTATION_DIFF[method]) else None
            sc = DISSERTATION_COST[method][k] if k < len(DISSERTATION_COST[method]) else None
            cases.append(Case(method, k, diff.tolist(), cost, int(bad), sd, sc,
                              {"S": S, "x": xs, "u": us}))
            k += 1
    _, xs_star, us_star = closed_loop_cost(lambda t: (B.T @ _interp(Sstar, t)).reshape(1, 2))
    return {"jstar": float(jstar), "dissertation_jstar": DISSERTATION_JSTAR, "cases": cases, "Sstar": Sstar,
            "xstar": xs_star, "ustar": us_star}


#: Table 7-8: J* and J^(k) of the elliptic final approach
DISSERTATION_ELL = {"jstar": 6.74e3, "costs": [1.78e5, 7.72e4, 7.41e4, 7.13e4, 7.08e4]}
WHY["ell"] = ("J* is reproduced (a correct model with these weights gives 6.72e3; docs/departures.md A5). The series "
              "costs decrease with order as in Table 7-8 but are 3 to 170 times the dissertation's (ratio falling "
              "with order): S^(0) = S_f,theta, and with the time-domain "
              "terminal weight the velocity block is omega_f^2 S_f,22 (about 4e-10 per (m/rad)^2), which "
              "leaves the chaser uncontrolled at order 0 (J^(0) is the drift cost); the dissertation's J^(0) = 1.78e5 "
              "needs another terminal weighting, which the text does not give.")


def elliptic_table(lib: Library, cfg=None) -> dict:
    """Table 7-8: J* by the backward DRE, J^(k) by the closed loop with the generated gains."""
    from apogen.config import Config

    c = (cfg or Config()).lq_elliptic
    A = yath_theta_matrix(c.e, c.k)
    th0, thf = np.deg2rad(c.theta0_deg), np.deg2rad(c.thetaf_deg)
    w = lambda th: c.k**2 * (1 + c.e * np.cos(th)) ** 2  # noqa: E731
    Qd, Rd = np.array(c.q), np.array(c.r)
    Sf = np.diag(list(c.sf[:3]) + [v * w(thf) ** 2 for v in c.sf[3:]])

    def Bth(th):
        return np.vstack([np.zeros((3, 3)), np.eye(3) / w(th) ** 2])

    def dre(th, s_):
        S = s_.reshape(6, 6)
        a = A(th)
        Q = np.diag(np.concatenate([Qd[:3] / w(th), Qd[3:] * w(th)]))
        Mm = Bth(th) @ np.diag(w(th) / Rd) @ Bth(th).T
        return -(Q - S @ Mm @ S + a.T @ S + S @ a).ravel()

    sol = solve_ivp(dre, (thf, th0), Sf.ravel(), method="Radau", rtol=1e-11, atol=1e-14, dense_output=True)
    x0 = np.array([10.0, -10.0, 10.0, 0.0, 0.0, 0.0])
    jstar = 0.5 * x0 @ sol.sol(th0).reshape(6, 6) @ x0

    def cost(gain):
        def f(th, y):
            x = y[:6]
            u = -gain(th) @ x  # m/s^2
            xt = np.concatenate([x[:3], w(th) * x[3:]])
            L = (xt @ (Qd * xt) + u @ (Rd * u)) / w(th)
            return np.concatenate([A(th) @ x + Bth(th) @ u, [0.5 * L]])

        so = solve_ivp(f, (th0, thf), np.concatenate([x0, [0.0]]), method="LSODA", rtol=1e-9, atol=1e-12,
                       dense_output=True)
        x = so.y[:6, -1]
        ths = np.linspace(th0, thf, 400)
        hist = so.sol(ths)[:6]
        cost.history.append({"theta": ths, "r": hist[:3], "u": np.array([-gain(t) @ hist[:, i] for i, t in enumerate(ths)]).T})
        return float(so.y[6, -1] + 0.5 * x @ Sf @ x), x

    cost.history = []
    cost(lambda th: np.hstack([np.zeros((3, 3)), np.diag(w(th) / Rd) / w(th) ** 2]) @ sol.sol(th).reshape(6, 6))
    optimal = cost.history.pop()

    rows = []
    k = 0
    while f"lq_ell_final_hc2_k{k}" in lib.functions:
        fn = lib.functions[f"lq_ell_final_hc2_k{k}"]
        J, xf = cost(lambda th, fn=fn: fn(min(max(th, th0), thf))[2])
        rows.append({"order": k, "cost": J, "final_range_m": float(np.linalg.norm(xf[:3])),
                     "dissertation_cost": DISSERTATION_ELL["costs"][k] if k < len(DISSERTATION_ELL["costs"]) else None})
        k += 1
    return {"jstar": float(jstar), "dissertation_jstar": DISSERTATION_ELL["jstar"], "rows": rows,
            "weights": {"q": list(c.q), "r": list(c.r)}, "histories": cost.history, "optimal": optimal,
            "horizon_s": float(np.trapezoid(1 / w(np.linspace(th0, thf, 2001)), np.linspace(th0, thf, 2001)))}


def format_elliptic(t: dict) -> str:
    out = ["Table 7-8: elliptic final approach, HC case 2 (h = -1/10), costs; ours | dissertation",
           f"{'J*':>6} {t['jstar']:>10.4g} | {t['dissertation_jstar']:.3g}   (10 deg of true anomaly = {t['horizon_s']:.0f} s)"]
    for r in t["rows"]:
        theirs = f"{r['dissertation_cost']:.3g}" if r["dissertation_cost"] is not None else "-.-"
        out.append(f"{'J(' + str(r['order']) + ')':>6} {r['cost']:>10.4g} | {theirs}   (final range {r['final_range_m']:.3g} m)")
    out.append("  note: " + WHY["ell"])
    return "\n".join(out)


def _interp(S, t):
    i = np.clip(np.searchsorted(GRID, t), 1, len(GRID) - 1)
    w = (t - GRID[i - 1]) / (GRID[i] - GRID[i - 1])
    return (1 - w) * S[i - 1] + w * S[i]


def _fmt(v: float) -> str:
    if v is None:
        return "-.-"
    return f"{v:.3g}" if abs(v) >= 1e3 or (v and abs(v) < 1e-2) else f"{v:.2f}"


def format_report(res: dict) -> str:
    out = []
    for method, table in TABLES.items():
        out.append(f"Table {table}: max |S^(k) - S*| over t in [0, 20] ({method}); ours | dissertation")
        out.append(f"{'k':>3}  {'dS11':>9} {'dS12':>9} {'dS21':>9} {'dS22':>9}   |  {'dissertation':>36}")
        for c in (c for c in res["cases"] if c.method == method):
            theirs = " ".join(f"{_fmt(v):>8}" for v in c.dissertation_diff) if c.dissertation_diff else "-"
            flag = f"  ({c.bad_status} grid points with a failure status)" if c.bad_status else ""
            out.append(f"{c.order:>3}  " + " ".join(f"{_fmt(v):>9}" for v in c.max_diff) + f"   |  {theirs}{flag}")
        if method in WHY:
            out.append("  note: " + WHY[method])
        out.append("")
    out.append("Table 7-3: closed-loop costs J^(k) (generated gains); ours | dissertation")
    out.append(f"{'':>6}" + "".join(f"{m:>22}" for m in TABLES))
    out.append(f"{'J*':>6}" + "".join(f"{_fmt(res['jstar']):>11} | {_fmt(res['dissertation_jstar']):>8}" for _ in TABLES))
    kmax = max(c.order for c in res["cases"])
    for k in range(kmax + 1):
        row = f"{'J(' + str(k) + ')':>6}"
        for m in TABLES:
            c = next((c for c in res["cases"] if c.method == m and c.order == k), None)
            theirs = _fmt(c.dissertation_cost) if c and c.dissertation_cost is not None else "-.-"
            row += f"{_fmt(c.cost) if c else '-.-':>11} | {theirs:>8}"
        out.append(row)
    out.append("  note: " + WHY["jstar"])
    return "\n".join(out)


def to_json(res: dict) -> dict:
    return {
        "two_dof": {
            "jstar": res["jstar"], "dissertation_jstar": res["dissertation_jstar"],
            "cases": [{"method": c.method, "order": c.order, "table": TABLES[c.method],
                       "max_diff": dict(zip(("S11", "S12", "S21", "S22"), c.max_diff)), "cost": c.cost,
                       "dissertation_max_diff": c.dissertation_diff, "dissertation_cost": c.dissertation_cost,
                       "failed_points": c.bad_status}
                      for c in res["cases"]],
        },
        "notes": WHY,
    }


#: a panel of Figures 7-1 to 7-4 gets a symmetric log scale when a curve on it goes beyond this many
#: times the largest |value| of the reference curve (S*, x* or u*)
SYMLOG_RATIO = 10.0


def _linthresh(v: float) -> float:
    """The smallest of 1, 2 and 5 times a power of ten that is not below ``v`` (> 0)."""
    e = 10.0 ** np.floor(np.log10(v))
    return next(m * e for m in (1.0, 2.0, 5.0, 10.0) if m * e >= v * (1 - 1e-12))


def _scale(ax, curves, ref) -> str:
    """A linear y axis when every curve stays within SYMLOG_RATIO times max |ref|, else a symmetric
    log one, linear within +-L (L: max |ref| rounded up by :func:`_linthresh`, given two decades of
    height on either side of 0) with ticks at 0, +-L and the powers of ten from 3 L on; the note for
    the panel's title."""
    from matplotlib.ticker import FixedLocator, FormatStrFormatter, NullLocator

    finite = [v for v in (np.asarray(c)[np.isfinite(c)] for c in list(curves) + [ref]) if v.size]
    r = np.asarray(ref)[np.isfinite(ref)]
    big = max(float(np.abs(v).max()) for v in finite)
    lim = (float(np.abs(r).max()) if r.size else 0.0) or 1.0
    if big <= SYMLOG_RATIO * lim:
        return ""
    L = _linthresh(lim)
    lo, hi = min(float(v.min()) for v in finite), max(float(v.max()) for v in finite)
    ax.set_yscale("symlog", linthresh=L, linscale=2.0)
    first = int(np.ceil(np.log10(3 * L)))  # decades clear of +-L, so that the labels do not overlap
    up = [10.0 ** e for e in range(first, int(np.ceil(np.log10(max(hi, L)))) + 1)]
    down = [10.0 ** e for e in range(first, int(np.ceil(np.log10(max(-lo, L)))) + 1)]
    ticks = sorted({0.0, L, *up} | ({-L, *(-d for d in down)} if lo < 0 else set()))
    ax.yaxis.set_major_locator(FixedLocator(ticks))
    ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    ax.yaxis.set_minor_locator(NullLocator())
    return f" (symlog beyond +-{L:g})"


#: the figures of ``--plots``: Figures 7-1 to 7-4 (one per method) and 7-5
FIGURES = {"pi": ("7-1", "Picard iteration"), "hc1": ("7-2", "HC case 1"), "hc2": ("7-3", "HC case 2"),
           "hc3": ("7-4", "HC case 3")}
FIGURE_NAMES = [f"figure_{no.replace('-', '_')}_{m}.png" for m, (no, _) in FIGURES.items()] + \
    ["figure_7_5_elliptic_hc2.png"]
DPI = 90


def figures(res: dict) -> dict:
    """Figures 7-1 to 7-4: file name -> ``Figure``."""
    return {name: figure(res, method) for method, name in zip(FIGURES, FIGURE_NAMES)}


def figure(res: dict, method: str):
    """The figure of one method (7-1 to 7-4): S^(k)(t) against S*, and the closed loop x1(t),
    u(t) with the generated gains against the optimal one. Nothing is clipped: panels whose curves
    leave the reference's range by far are drawn on a symmetric log scale, and a closed loop whose
    integration stopped early ends where it stopped (marked x, with the time in the legend)."""
    from apogen.harness.sim.figures import new_figure

    fig_no, title = FIGURES[method]
    cases = [c for c in res["cases"] if c.method == method]
    fig = new_figure((11, 11))
    axes = fig.subplots(3, 2)
    for ax, (i, j) in zip(axes.flat[:4], ((0, 0), (0, 1), (1, 0), (1, 1))):
        for c in cases:
            ax.plot(GRID, c.series["S"][:, i, j], lw=0.9, label=f"k={c.order}")
        ax.plot(GRID, res["Sstar"][:, i, j], "k", lw=2, label="S*")
        note = _scale(ax, [c.series["S"][:, i, j] for c in cases], res["Sstar"][:, i, j])
        ax.set_title(f"S{i + 1}{j + 1}" + note, fontsize=10)
        ax.set(xlabel="t (s)", ylabel=f"S{i + 1}{j + 1} (dimensionless)")
    for c in cases:
        x1, u = c.series["x"][0], c.series["u"]
        ok = np.flatnonzero(np.isfinite(x1))
        stopped = len(ok) < len(GRID)
        label = f"k={c.order}" + (f": integration fails after t = {GRID[ok[-1]]:.3g} s" if stopped else "")
        line, = axes[2, 0].plot(GRID, x1, lw=0.9, label=label)
        axes[2, 1].plot(GRID, u, lw=0.9, color=line.get_color(), label=label)
        if stopped:
            axes[2, 0].plot(GRID[ok[-1]], x1[ok[-1]], "x", color=line.get_color(), ms=8, mew=2)
            axes[2, 1].plot(GRID[ok[-1]], u[ok[-1]], "x", color=line.get_color(), ms=8, mew=2)
    axes[2, 0].plot(GRID, res["xstar"][0], "k", lw=2, label="x*")
    axes[2, 1].plot(GRID, res["ustar"], "k", lw=2, label="u*")
    note_x = _scale(axes[2, 0], [c.series["x"][0] for c in cases], res["xstar"][0])
    note_u = _scale(axes[2, 1], [c.series["u"] for c in cases], res["ustar"])
    axes[2, 0].set_title("closed loop: state x1" + note_x, fontsize=10)
    axes[2, 1].set_title("closed loop: control u" + note_u, fontsize=10)
    axes[2, 0].set(xlabel="t (s)", ylabel="x1 (dimensionless)")
    axes[2, 1].set(xlabel="t (s)", ylabel="u (dimensionless)")
    axes[0, 0].legend(fontsize=7, ncol=2)
    axes[2, 0].legend(fontsize=7, ncol=2)
    fig.suptitle(f"Figure {fig_no}: {title} (generated C), 2-DOF example of Table 7-1 "
                 "(t in s; S, x and u dimensionless)")
    fig.tight_layout()
    return fig


def elliptic_figure(t: dict):
    """Figure 7-5: range and control magnitude of the closed loops with the generated gains and
    the optimal one; the control on a log scale, where zero values cannot be drawn (named in the
    panel's title). Table 7-7's weights make the optimum nearly an impulse at theta_0, so the
    control spans many decades: the note under the panels gives the peaks and why."""
    from apogen.harness.sim.figures import new_figure

    fig = new_figure((11, 5.2))
    axes = fig.subplots(1, 2)
    zeros = []
    runs = [(f"k={k}", h, {"lw": 1}) for k, h in enumerate(t["histories"])]
    runs.append(("optimal", t["optimal"], {"color": "k", "lw": 2}))
    peaks = {}
    for label, h, style in runs:
        th = np.rad2deg(h["theta"])
        f = np.linalg.norm(h["u"], axis=0)
        peaks[label] = float(f.max())
        axes[0].plot(th, np.linalg.norm(h["r"], axis=0), label=label, **style)
        axes[1].plot(th, np.where(f > 0, f, np.nan), label=label, **style)
        if (f <= 0).any():
            zeros.append(f"{label} at {int((f <= 0).sum())} of {f.size} points")
    axes[0].set(xlabel="true anomaly (deg)", ylabel="|r| (m)", title="relative position")
    axes[1].set(xlabel="true anomaly (deg)", ylabel="|f| (m/s^2)", yscale="log",
                title="control (log scale" + (f";\n|f| = 0 not drawn: {', '.join(zeros)})" if zeros else ")"))
    axes[1].title.set_fontsize(10)
    axes[0].legend(fontsize=8)
    opt = t["optimal"]
    f_opt = np.linalg.norm(opt["u"], axis=0)
    below = np.flatnonzero(f_opt < 1.0)
    after = f", below 1 m/s^2 from {np.rad2deg(opt['theta'][below[0]] - opt['theta'][0]):.2g} deg on" if below.size else ""
    worst = max((k for k in peaks if k != "optimal"), key=peaks.get, default=None)
    w = t.get("weights") or {}
    weights = f" (Q = {w['q'][0]:g} on position, R = {w['r'][0]:g})" if w else ""
    fig.text(0.5, 0.01,
             f"Table 7-7's weights{weights} make the optimum nearly an impulse at theta_0:\n"
             f"|f*| = {peaks['optimal']:.2g} m/s^2 there{after}"
             + (f"; the largest series peak is {peaks[worst]:.2g} m/s^2 ({worst})" if worst else "")
             + ".\nNo thrust bound is applied: these are the unconstrained laws whose costs Table 7-8 gives, "
             "not commands a thruster could fly.", ha="center", va="bottom", fontsize=9)
    fig.suptitle("Figure 7-5: elliptic final approach, HC case 2 (h = -1/10), generated gains")
    fig.tight_layout(rect=(0, 0.11, 1, 1))
    return fig


def main(args) -> int:
    from apogen.harness.report import generated
    from apogen.output import OwnedFolder, check_file_target, write_file

    quiet = bool(getattr(args, "quiet", False))
    log = (lambda m: None) if quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    json_path = check_file_target(args.json, "--json") if args.json else None
    plots = OwnedFolder(args.plots, what="report lq") if args.plots else contextlib.nullcontext()
    with plots as folder:
        if folder is not None:
            folder.claim(FIGURE_NAMES)
        lib = Library(generated_dir(generated(args)))
        res = run(lib, log=log)
        ell = elliptic_table(lib)
        print(format_report(res))
        print()
        print(format_elliptic(ell))
        if json_path is not None:
            doc = to_json(res)
            doc["elliptic_final_approach"] = {k: v for k, v in ell.items() if k not in ("histories", "optimal")}
            write_file(json_path, json.dumps(doc, indent=2) + "\n")
        if folder is not None:
            figs = {**figures(res), FIGURE_NAMES[-1]: elliptic_figure(ell)}
            for name, fig in figs.items():
                log(f"wrote {folder.savefig(fig, name, dpi=DPI)}")
    return 0
