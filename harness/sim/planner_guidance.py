"""The re-planner in the closed loop: ``apo_cwh_plan`` (docs/planner.md) every control period.

From the navigated relative state the planner makes a bounded-thrust minimum-fuel plan to the goal
at rest at the scenario's fixed arrival time (a shrinking horizon; after arrival it keeps holding
the goal with its shortest horizon) and the first interval's thrust is flown over the period.
With a thrust margin the plan is made with derated bounds, so that the jets keep spare thrust for
what the plan did not foresee; when no plan is certified with them, the planner is called again
with the full bounds (a second call: the step's worst cost is two plans). ``APO_NO_PLAN`` with the
full bounds as well flies the last certified plan's second interval when that plan was made one
period ago (the step one interval before arrival, where a state off the plan cannot be steered),
else the documented safe hold: coast, and plan again at the next period.

The thrust bounds are per LVLH axis. The chaser's attitude is held inertially (the eigenaxis hold
of its initial attitude), so its jets' box turns about the orbit normal relative to LVLH by
``n t``; the box of half-width ``f_jet / sqrt(2)`` in the orbit plane and ``f_jet`` along the
normal fits inside it at every angle.
"""
from __future__ import annotations

import math

import numpy as np

OK, NO_PLAN = 0, 7


def planner_generation(precision: str = "double", table: dict | None = None, progress=None):
    """The folder of the planners generated with ``[planner] enabled = true`` and ``table`` (None:
    the defaults, the generation ``apogen simulate planner`` flies) in ``precision``, in the
    user's cache, made once."""
    import apogen
    from apogen import config

    return apogen.cached_generation(
        config.from_dict({"precision": precision, "planner": {**(table or {}), "enabled": True}}), ["plan_cwh"],
        progress=progress)


def planner_bounds(f_jet: float) -> tuple[np.ndarray, np.ndarray]:
    """(f_max, f_min) per LVLH axis, m/s^2, inside the jets' box (``f_jet`` per body axis) at every
    rotation about the orbit normal."""
    b = np.array([f_jet / math.sqrt(2.0), f_jet / math.sqrt(2.0), f_jet])
    return b, -b


class PlannerLaw:
    """One planner flight: ``command(tk, dt, r, v)`` -> (thrust acceleration, LVLH m/s^2; status).

    ``keepout_radius`` (m): ``plan_fn`` is ``apo_cwh_plan_keepout`` and ``command`` is given the
    obstacle's relative state ``x_obs`` (LVLH [r; v], m, m/s) every period; every plan then keeps
    out of that radius about it along its first intervals."""

    def __init__(self, plan_fn, n: float, arrival_s: float, goal, f_max, f_min, margin: float = 1.0,
                 keepout_radius: float | None = None):
        self.fn, self.n, self.arrival = plan_fn, float(n), float(arrival_s)
        self.keepout = None if keepout_radius is None else float(keepout_radius)
        self.goal = np.asarray(goal, float)
        self.full = (np.asarray(f_max, float), np.asarray(f_min, float))
        self.derated = (float(margin) * self.full[0], float(margin) * self.full[1])
        #: the planned velocity change and its certified gap at the last certified call, m/s
        self.dv = (math.nan, math.nan)
        #: periods planned with the full bounds after the derated ones gave no plan, and periods coasted
        self.full_bound = 0
        self.no_plan = 0
        #: (time, thrust): the last certified plan's second interval and when it starts
        self.next = None

    def command(self, tk: float, dt: float, r, v, x_obs=None) -> tuple[np.ndarray, int]:
        t_go = max(self.arrival - float(tk), 0.0)
        x = np.concatenate([np.asarray(r, float), np.asarray(v, float)])
        if (self.keepout is None) != (x_obs is None):
            raise ValueError("the keep-out planner needs the obstacle's state every period, the plain one none")
        extra = () if self.keepout is None else (np.asarray(x_obs, float), self.keepout)
        status, f, dv, f_next = self.fn(self.n, x, self.goal, t_go, float(dt), *self.derated, *extra)
        if status == NO_PLAN and np.any(self.derated[0] != self.full[0]):
            status, f, dv, f_next = self.fn(self.n, x, self.goal, t_go, float(dt), *self.full, *extra)
            self.full_bound += status == OK
        if status == OK:
            self.dv = (float(dv[0]), float(dv[1]))
            self.next = (float(tk) + float(dt), np.asarray(f_next, float))
            return np.asarray(f, float), status
        if status == NO_PLAN:
            self.no_plan += 1
            # the last certified plan's second interval, if it was planned for now (a plan with one
            # interval left cannot steer a state off the plan); else coast
            nxt, self.next = self.next, None
            if nxt is not None and abs(nxt[0] - float(tk)) <= 1e-9 * max(1.0, abs(float(tk))):
                return nxt[1], status
            return np.zeros(3), status
        raise RuntimeError(f"apo_cwh_plan returned status {status} at t = {tk:g} s")
