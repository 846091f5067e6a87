"""Figures of one closed-loop run in the plant (a ``SimResult``), as PNG: the relative range,
position, velocity and commanded control; the attitude error and wheel speeds; the relative
trajectory in LVLH; and with an obstacle, snapshots of the trajectories with its 100 m keep-out
sphere (Figures 8-15 / 8-17). ``figures`` returns them as matplotlib ``Figure`` objects, drawn on
the Agg canvas without pyplot (no global state; matplotlib is imported only when they are
drawn); ``SimResult.write`` saves them, ``DPI`` dots per inch.
"""
from __future__ import annotations

import numpy as np

#: the resolution of the PNG files
DPI = 110


def new_figure(figsize):
    """A matplotlib ``Figure`` on an Agg canvas (no pyplot: no global backend state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def figures(res) -> dict:
    """The figures of a run (a ``SimResult``): file name -> ``Figure``."""
    t, m = res.t, 100.0
    out = {}
    fig = new_figure((11, 7.5))
    ax = fig.subplots(2, 2)
    a = ax[0, 0]
    rng = np.linalg.norm(res.r, axis=1)
    a.semilogy(t, np.maximum(rng, 1e-6), label="|r_rel|")
    if res.obs_dist is not None:
        a.semilogy(t, res.obs_dist, label="chaser-obstacle")
    a.set_xlabel("t (s)"), a.set_ylabel("range (m)"), a.legend(), a.grid(True, which="both", alpha=0.3)
    a.set_title("A  relative range" + (" (drawn at 1e-6 m where below)" if rng.min() < 1e-6 else ""))
    a = ax[0, 1]
    for i, c in enumerate("xyz"):
        a.plot(t, res.r[:, i], label=f"r_{c}")
    a.set_xlabel("t (s)"), a.set_ylabel("position (m)"), a.legend(), a.grid(alpha=0.3)
    a.set_title("B  relative position (LVLH)")
    a = ax[1, 0]
    for i, c in enumerate("xyz"):
        a.plot(t, res.v[:, i], label=f"v_{c}")
    a.set_xlabel("t (s)"), a.set_ylabel("velocity (m/s)"), a.legend(), a.grid(alpha=0.3)
    a.set_title("C  relative velocity (LVLH)")
    a = ax[1, 1]
    for i, c in enumerate("xyz"):
        a.step(t, res.thrust_cmd[:, i] / m, where="post", label=f"f_{c}")
    a.set_xlabel("t (s)"), a.set_ylabel("force per unit mass (m/s^2)"), a.legend(), a.grid(alpha=0.3)
    a.set_title("D  commanded control (LVLH, per unit mass)")
    fig.suptitle(f"{res.name}: final range {res.final_range:.3g} m, effort {res.effort:.3g} m/s")
    fig.tight_layout()
    out[f"{res.name}_states.png"] = fig

    fig = new_figure((11, 4.4))
    ax = fig.subplots(1, 2)
    ax[0].semilogy(t, np.maximum(res.att_err, 1e-12))
    ax[0].set_xlabel("t (s)"), ax[0].set_ylabel("attitude error (deg)"), ax[0].grid(True, which="both", alpha=0.3)
    ax[0].set_title("A  attitude error (eigenangle from the hold attitude)"
                    + ("\ndrawn at 1e-12 deg where below" if res.att_err.min() < 1e-12 else ""), fontsize=10)
    for i in range(3):
        ax[1].plot(t, res.wheel[:, i], label=f"wheel {i + 1}")
    ax[1].set_xlabel("t (s)"), ax[1].set_ylabel("wheel speed (rad/s)"), ax[1].legend(), ax[1].grid(alpha=0.3)
    ax[1].set_title("B  wheel speeds", fontsize=10)
    fig.suptitle(f"{res.name}: attitude")
    fig.tight_layout()
    out[f"{res.name}_attitude.png"] = fig

    fig = new_figure((7, 6))
    a = fig.add_subplot(projection="3d")
    a.plot(res.r[:, 0], res.r[:, 1], res.r[:, 2], label="chaser")
    a.scatter([0], [0], [0], marker="*", s=80, c="k", label="target")
    if res.obs_r is not None:
        a.plot(res.obs_r[:, 0], res.obs_r[:, 1], res.obs_r[:, 2], "r--", label="obstacle")
        a.scatter(*res.obs_r[0], c="r", s=20)
    a.scatter(*res.r[0], c="C0", s=20)
    a.set_xlabel("r_x (m)"), a.set_ylabel("r_y (m)"), a.set_zlabel("r_z (m)")
    a.legend()
    a.set_title(f"{res.name}: relative trajectory (LVLH)")
    fig.tight_layout()
    out[f"{res.name}_trajectory.png"] = fig
    if res.obs_r is not None:
        out[f"{res.name}_snapshots.png"] = _snapshots(res)
    return out


def _snapshots(res):
    """Figures 8-15 / 8-17: the trajectories up to four instants, the obstacle's 100 m
    keep-out sphere at its position then."""
    t = res.t
    fig = new_figure((12, 10))
    u, w = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
    sphere = 100.0 * np.array([np.cos(u) * np.sin(w), np.sin(u) * np.sin(w), np.cos(w)])
    lo = np.minimum(res.r.min(axis=0), res.obs_r.min(axis=0)) - 100.0
    hi = np.maximum(res.r.max(axis=0), res.obs_r.max(axis=0)) + 100.0
    for j, frac in enumerate((0.25, 0.5, 0.75, 1.0)):
        k = int(round(frac * (len(t) - 1)))
        a = fig.add_subplot(2, 2, j + 1, projection="3d")
        a.plot(*res.r[:k + 1].T, label="chaser")
        a.plot(*res.obs_r[:k + 1].T, "r--", label="obstacle")
        a.plot_wireframe(*(sphere + res.obs_r[k][:, None, None]), color="r", alpha=0.15, linewidth=0.5)
        a.scatter([0], [0], [0], marker="*", s=80, c="k", label="target")
        a.scatter(*res.r[k], c="C0", s=20)
        a.set_xlim(lo[0], hi[0]), a.set_ylim(lo[1], hi[1]), a.set_zlim(lo[2], hi[2])
        a.set_xlabel("r_x (m)"), a.set_ylabel("r_y (m)"), a.set_zlabel("r_z (m)")
        a.set_title(f"{'ABCD'[j]}  t = {t[k]:g} s, distance to obstacle {res.obs_dist[k]:.0f} m")
        if j == 0:
            a.legend(fontsize=8)
    fig.suptitle(f"{res.name}: trajectories (LVLH) with the obstacle's 100 m keep-out sphere")
    fig.tight_layout()
    return fig

