"""The record of one closed-loop run in the plant: ``SimResult`` with the histories at the control
instants (relative state, attitude and its error, commanded and delivered thrust, wheel speeds,
obstacle, delta-v), the figures of merit, the JSON summary, and ``write``, which saves the
histories as NPZ and the figures (``apogen.harness.sim.figures``) as PNG into an
``apogen.output.OwnedFolder`` (``output_names``: the files, known before the run); ``maneuvers``
groups the impulses into maneuvers.
"""
from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from apogen.harness.sim.figures import DPI, figures


def output_names(name: str, obstacle: bool) -> list[str]:
    """The files ``SimResult.write`` makes for a run of the scenario ``name`` (``obstacle``: it
    flies an obstacle), so that a command can claim them before it flies."""
    return ([f"{name}.npz"] + [f"{name}_{x}.png" for x in ("states", "attitude", "trajectory")]
            + ([f"{name}_snapshots.png"] if obstacle else []))


@dataclass
class SimResult:
    name: str
    kind: str
    t: np.ndarray  # (K,) control instants, s
    r: np.ndarray  # (K, 3) relative position, LVLH, m
    v: np.ndarray  # (K, 3) relative velocity (rotating frame), m/s
    q: np.ndarray  # (K, 4) chaser attitude (ECI -> body, scalar last)
    att_err: np.ndarray  # (K,) eigenangle from the reference attitude, deg
    thrust_cmd: np.ndarray  # (K, 3) commanded force, LVLH, N (issued at t_k, held over the period)
    thrust_jets: np.ndarray  # (K, 6) delivered jet forces at t_k (lag states), N
    wheel: np.ndarray  # (K, 3) wheel speeds, rad/s
    obs_r: np.ndarray | None  # (K, 3) obstacle relative position, LVLH, m
    obs_dist: np.ndarray | None  # (K,) chaser-obstacle distance, m
    effort_hist: np.ndarray  # (K,) delivered delta-v so far, m/s
    final_range: float
    min_obstacle_distance: float | None
    effort: float  # m/s, integral of ||F_body||_1 / m
    settle_time: float | None
    settle_radius: float
    statuses: dict
    handover_time: float | None
    wall: float  # s
    nfev: int
    ideal: bool
    disturbed: bool = True  # False: PlantConfig.undisturbed() (two-body gravity only)
    plant: str = "reference"  # which plant flew it: "reference" (Python) or "fast" (C)
    notes: str = ""
    dissertation: dict = field(default_factory=dict)
    #: what was flown (``apogen.harness.sim.scenarios.flown``): the configuration file and its
    #: digest, the effective guidance values and the generated folder
    configuration: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {"name": self.name, "ideal": self.ideal, "disturbed": self.disturbed, "t_end": float(self.t[-1]),
                "plant": self.plant, "final_range": self.final_range, "final_range_m": self.final_range,
                "min_obstacle_distance": self.min_obstacle_distance,
                "effort": self.effort, "settle_time": self.settle_time, "handover_time": self.handover_time,
                "statuses": self.statuses, "dissertation": self.dissertation, "wall": self.wall,
                "maneuvers": maneuvers(self) if self.kind in ("apf", "aapf") else None,
                "impulses": len(self.impulse_steps()),
                "sim_per_wall": (self.t[-1] / self.wall) if self.wall > 0 else float("nan"),
                "configuration": self.configuration}

    def impulse_steps(self) -> np.ndarray:
        """Indices of the control instants at which a non-zero command was issued."""
        return np.flatnonzero(np.linalg.norm(self.thrust_cmd[:-1], axis=1) > 0.0)

    def write(self, folder) -> list[Path]:
        """The histories (NPZ) and the figures into ``folder`` (an ``apogen.output.OwnedFolder``,
        which has claimed ``output_names``); returns the paths."""
        arrays = dict(t=self.t, r=self.r, v=self.v, q=self.q, att_err=self.att_err,
                      thrust_cmd=self.thrust_cmd, thrust_jets=self.thrust_jets, wheel=self.wheel,
                      effort=self.effort_hist)
        if self.obs_r is not None:
            arrays.update(obs_r=self.obs_r, obs_dist=self.obs_dist)
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        files = [folder.write_bytes(f"{self.name}.npz", buf.getvalue())]
        expected = set(output_names(self.name, self.obs_r is not None))
        for name, fig in figures(self).items():
            if name not in expected:
                raise RuntimeError(f"figure {name} is not in output_names({self.name!r})")
            files.append(folder.savefig(fig, name, dpi=DPI))
        return files


def maneuvers(res: SimResult) -> list[float]:
    """Start times of the maneuvers: runs of impulses on consecutive control instants count
    as one (the AAPF fires a few periods in a row)."""
    fired = res.impulse_steps()
    return [float(res.t[k]) for i, k in enumerate(fired) if i == 0 or k - fired[i - 1] > 1]
