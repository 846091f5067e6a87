"""What every chapter 4 problem returns, and the record the report writes for it.

``Solution`` is one solved transcription: node times, the states at the nodes, the control on
each interval (piecewise constant, the transcription's own), the cost in its units, IPOPT's
status and wall time. ``Problem`` gathers one problem's solutions: the solution the report
quotes (its converged grid, the reading the dissertation's number supports), the other readings
(``variants``: reading -> value), the grid-refinement rows and the re-propagated terminal miss.
``Problem.record`` is the JSON member ``problems.NAME`` of ``apogen report ocp --json``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Solution:
    """One solved transcription. ``t`` (N+1,) s; ``x`` (N+1, nx) the states at the nodes;
    ``u`` (N, nu) the control on each interval, held constant over it; ``value`` the cost in
    ``units``; ``status`` IPOPT's return status; ``solve_s`` IPOPT's wall time, s."""

    name: str
    reading: str
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    value: float
    units: str
    status: str
    solve_s: float
    N: int
    extra: dict = field(default_factory=dict)

    @property
    def T(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def ok(self) -> bool:
        return self.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass
class Refinement:
    """One grid of a refinement study: the problem solved on N intervals."""

    N: int
    value: float
    status: str
    solve_s: float
    miss: float | None  # re-propagated terminal miss (units of the problem's miss), None if not flown


@dataclass
class Problem:
    """One chapter 4 problem as the report gives it."""

    name: str
    solution: Solution  # the quoted one (converged grid, supported reading)
    dissertation: float | None  # the value the dissertation gives, or None
    variants: dict  # reading -> value (the quoted reading included)
    refinement: list  # [Refinement], coarse to fine
    miss: dict  # re-propagated terminal miss of the quoted solution, e.g. {"position_m": .., "velocity_m_s": ..}
    notes: str = ""
    extra: dict = field(default_factory=dict)  # e.g. {"clearance_m": ..., "multistart": {...}}

    def record(self) -> dict:
        s = self.solution
        out = {"value": _num(s.value), "units": s.units, "dissertation": _num(self.dissertation),
               "reading": s.reading, "variants": {k: _num(v) for k, v in self.variants.items()},
               "N": int(s.N), "solver_status": s.status, "solve_s": _num(s.solve_s),
               "miss": {k: _num(v) for k, v in self.miss.items()},
               "refinement": [{"N": r.N, "value": _num(r.value), "status": r.status, "solve_s": _num(r.solve_s),
                               "miss": _num(r.miss)} for r in self.refinement],
               "notes": self.notes}
        out.update(self.extra)
        return out


def _num(v):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def rk4(f, x, u, h, steps: int):
    """``steps`` classical RK4 steps of length h with the control held: the shooting map of
    every transcription here (CasADi expressions or NumPy arrays alike)."""
    for _ in range(steps):
        k1 = f(x, u)
        k2 = f(x + h / 2 * k1, u)
        k3 = f(x + h / 2 * k2, u)
        k4 = f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


IPOPT_OPTIONS = {"print_level": 0, "sb": "yes", "max_iter": 3000, "tol": 1e-9}
