"""Figures of ``apogen report ocp --plots DIR`` for chapter 4: the optimal rendezvous (like Figures
4-2 to 4-6: the relative trajectory in the target's LVLH frame, the relative position, velocity
and control histories, the obstacle problem at four instants) and the optimal slews (like 4-7 to
4-9: quaternion, angular velocity and torque histories). Every axis is labelled with its unit.
The rendezvous states are inertial (the transcription's); the relative position and velocity
drawn are the LVLH ones of the plant (``apogen.harness.sim.relative.relative_lvlh``), m and m/s,
where the dissertation draws km and km/s. The controls are the transcription's, held over each
interval (drawn as steps). Each function returns a matplotlib ``Figure``; ``write`` saves them
into an ``apogen.output.OwnedFolder``.
"""
from __future__ import annotations

import numpy as np

from apogen.harness.sim.figures import new_figure
from apogen.harness.sim.relative import relative_lvlh

#: the figure each problem is drawn like, and its title
FIGURES = {
    "rendezvous_min_time": ("4-2", "Minimum-time rendezvous"),
    "rendezvous_min_effort": ("4-3", "Fixed-time minimum-effort rendezvous"),
    "rendezvous_lq": ("4-4", "Finite-horizon quadratic-cost rendezvous"),
    "rendezvous_obstacle": ("4-6", "Constrained fixed-time minimum-effort rendezvous"),
    "slew_min_time": ("4-7", "Minimum-time slew"),
    "slew_min_effort": ("4-8", "Fixed-time minimum-effort slew"),
    "slew_lq": ("4-9", "Finite-horizon quadratic-cost slew"),
}
AXES = "xyz"
SNAPSHOTS = "fig4_5_rendezvous_obstacle_snapshots.png"
REFINEMENT = "ocp_grid_refinement.png"
DPI = 110


def figure_name(problem: str) -> str:
    return f"fig{FIGURES[problem][0].replace('-', '_')}_{problem}.png"


def names(refinement: bool = True) -> list[str]:
    """The files ``write`` makes (``refinement``: problems solved on more than one grid)."""
    return [figure_name(p) for p in FIGURES] + [SNAPSHOTS] + ([REFINEMENT] if refinement else [])


def relative_states(sol, body: int = 0):
    """(r, v) (N+1, 3) of a rendezvous solution's chaser (body 0) or obstacle (body 2) relative to
    the target, LVLH, m and m/s."""
    x = np.asarray(sol.x)
    col = {0: 0, 2: 12}[body]
    rv = [relative_lvlh(row[6:12], row[col:col + 6]) for row in x]
    return np.array([a for a, _ in rv]), np.array([b for _, b in rv])


def _steps(ax, t, u, **kw):
    """A piecewise-constant control on the intervals of t."""
    ax.step(t, np.append(u, u[-1]), where="post", **kw)


def rendezvous_figure(name, sol):
    fig_no, title = FIGURES[name]
    r, v = relative_states(sol)
    t = np.asarray(sol.t)
    fig = new_figure((13, 8))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    ax.plot(r[:, 0], r[:, 1], r[:, 2], ".-", ms=3)
    ax.plot([0], [0], [0], "k*", ms=10, label="target")
    if np.asarray(sol.x).shape[1] >= 18:
        ro, _ = relative_states(sol, body=2)
        ax.plot(ro[:, 0], ro[:, 1], ro[:, 2], "r-", label="obstacle")
    ax.set_xlabel("x, radial (m)")
    ax.set_ylabel("y, along-track (m)")
    ax.set_zlabel("z, normal (m)")
    ax.set_title(f"A  relative trajectory (LVLH), N = {sol.N}")
    ax.legend(fontsize=8)
    for i, (data, unit, lab) in enumerate(((r, "m", "B  relative position"), (v, "m/s", "C  relative velocity"))):
        a = fig.add_subplot(2, 2, 2 + i)
        for k in range(3):
            a.plot(t, data[:, k], label=f"{AXES[k]}")
        a.set_xlabel("t (s)")
        a.set_ylabel(f"{lab.split()[-1]} ({unit})")
        a.set_title(f"{lab} (LVLH)")
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    a = fig.add_subplot(2, 2, 4)
    for k in range(3):
        _steps(a, t, np.asarray(sol.u)[:, k], label=f"f_{AXES[k]} (ECI)")
    a.set_xlabel("t (s)")
    a.set_ylabel("thrust acceleration (m/s²)")
    a.set_title("D  optimal control (inertial axes)")
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    fig.suptitle(f"{title} (like Figure {fig_no}): {sol.value:.4g} {sol.units}, reading {sol.reading}")
    fig.tight_layout()
    return fig


def obstacle_snapshots(sol, times=(130.0, 250.0, 380.0, 500.0), keep_out=100.0):
    """Like Figure 4-5: chaser and obstacle relative to the target at four instants, in 3-D (the
    keep-out is a sphere: a plane projection would seem to cross it), the paths so far and the
    keep-out sphere around the obstacle at that instant."""
    r, _ = relative_states(sol)
    ro, _ = relative_states(sol, body=2)
    t = np.asarray(sol.t)
    fig = new_figure((4.6 * len(times), 5.2))
    u, w = np.meshgrid(np.linspace(0, 2 * np.pi, 25), np.linspace(0, np.pi, 13))
    pts = np.vstack([r, ro])
    lo, hi = pts.min(axis=0) - keep_out, pts.max(axis=0) + keep_out
    for i, tk in enumerate(times):
        ax = fig.add_subplot(1, len(times), i + 1, projection="3d")
        k = int(np.searchsorted(t, min(tk, t[-1]) - 1e-9))
        d = float(np.linalg.norm(r[k] - ro[k]))
        ax.plot(r[:k + 1, 0], r[:k + 1, 1], r[:k + 1, 2], "b-", label="chaser")
        ax.plot(ro[:k + 1, 0], ro[:k + 1, 1], ro[:k + 1, 2], "r--", label="obstacle")
        ax.plot_wireframe(ro[k, 0] + keep_out * np.cos(u) * np.sin(w), ro[k, 1] + keep_out * np.sin(u) * np.sin(w),
                          ro[k, 2] + keep_out * np.cos(w), color="r", lw=0.3, alpha=0.5)
        ax.plot([0], [0], [0], "k*", ms=9, label="target")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_title(f"t = {t[k]:.0f} s, distance {d:.0f} m")
        ax.set_xlabel("x, radial (m)")
        ax.set_ylabel("y, along-track (m)")
        ax.set_zlabel("z, normal (m)")
        if i == 0:
            ax.legend(fontsize=7)
    fig.suptitle(f"Constrained minimum-effort rendezvous at four instants (like Figure 4-5), LVLH; "
                 f"sphere: the {keep_out:g} m keep-out")
    # the 3-D panels' titles and z labels are not in tight_layout's reckoning: room is left for them
    fig.tight_layout(rect=(0, 0, 0.98, 0.9))
    return fig


def slew_figure(name, sol):
    fig_no, title = FIGURES[name]
    t = np.asarray(sol.t)
    x = np.asarray(sol.x)
    fig = new_figure((15, 4.2))
    axs = fig.subplots(1, 3)
    for k, lab in enumerate(("ε₁", "ε₂", "ε₃", "η")):
        axs[0].plot(t, x[:, k], label=lab)
    axs[0].set_ylabel("quaternion (-)")
    axs[0].set_title("A  quaternion (ECI → body)")
    for k in range(3):
        axs[1].plot(t, x[:, 4 + k], label=f"ω{k + 1}")
    axs[1].set_ylabel("angular velocity (rad/s)")
    axs[1].set_title("B  angular velocity (body)")
    for k in range(3):
        _steps(axs[2], t, np.asarray(sol.u)[:, k], label=f"τ{k + 1}")
    axs[2].set_ylabel("torque (N m)")
    axs[2].set_title("C  optimal control (body)")
    for a in axs:
        a.set_xlabel("t (s)")
        a.legend(fontsize=8)
        a.grid(alpha=0.3)
    fig.suptitle(f"{title} (like Figure {fig_no}): {sol.value:.4g} {sol.units}, N = {sol.N}")
    fig.tight_layout()
    return fig


def _refined(records: dict) -> dict:
    """problem -> its refinement rows with a value, for the problems solved on two grids or more."""
    rows = {name: [r for r in rec.get("refinement", []) if r.get("value") is not None]
            for name, rec in records.items()}
    return {name: r for name, r in rows.items() if len(r) >= 2}


def refinement_figure(records: dict):
    """The value of every problem against the grid, relative to its finest grid; None when no
    problem was solved on two grids (``--quick``)."""
    refined = _refined(records)
    if not refined:
        return None
    fig = new_figure((7.5, 4.8))
    ax = fig.add_subplot()
    for name, rows in refined.items():
        ref = rows[-1]["value"]
        Ns = [r["N"] for r in rows[:-1]]
        err = [max(abs(r["value"] - ref) / max(abs(ref), 1e-300), 1e-16) for r in rows[:-1]]
        ax.loglog(Ns, err, "o-", label=name)
    ax.set_xlabel("intervals N")
    ax.set_ylabel("|J(N) - J(N_finest)| / |J(N_finest)| (-)")
    ax.set_title("Grid refinement of the chapter 4 problems")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def figures(problems: dict, records: dict) -> dict:
    """The chapter 4 figures of ``problems`` (name -> ``Problem``): file name -> ``Figure``."""
    out = {}
    for name, p in problems.items():
        if name.startswith("rendezvous"):
            out[figure_name(name)] = rendezvous_figure(name, p.solution)
            if name == "rendezvous_obstacle":
                out[SNAPSHOTS] = obstacle_snapshots(p.solution)
        else:
            out[figure_name(name)] = slew_figure(name, p.solution)
    ref = refinement_figure(records)
    if ref is not None:
        out[REFINEMENT] = ref
    return out


def write(problems: dict, records: dict, folder) -> list:
    """The chapter 4 PNGs into ``folder`` (an ``apogen.output.OwnedFolder``); their paths."""
    return [folder.savefig(fig, name, dpi=DPI) for name, fig in figures(problems, records).items()]
