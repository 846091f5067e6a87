"""The fixed-arrival re-planner's closed loop on the linear CWH model, against the bounded optimum.

At every control instant t = k dt the planner is called with the navigated state (here the exact
state), the goal (the origin unless given), the time to go ``T - t`` (s) and per-axis bounds
``+-derate f_act`` (m/s^2); its first-interval thrust, clipped to the actuator's ``+-f_act``, is
held over dt (exact ZOH: ``x <- Phi(dt) x + Gamma(dt) u`` from scipy's ``expm``). A non-zero
status coasts that period. The loop goes on calling the planner for ``hold_s`` after the arrival
with the time to go at 0, where the planner holds the goal.

Effort until arrival ``sum_k dt ||u_k||_1`` (m/s) is compared with the bounded optimum at rest over
the same time on the same dt grid: the LP on T / dt intervals of dt with the actuator's bound
(``planner_ref.reference``, HiGHS), so a loop that flies the optimum scores 1 and none can score
less without missing the goal. ``ratio_plan_bound`` compares with the optimum at the planner's
(derated) bound instead. At rest: within ``SETTLE_POS_M`` of the goal and ``SETTLE_SPEED_M_S``,
at the arrival and at every instant of the hold.

Arrival time of a case: ``arrival_s`` fixed, or ``time_factor`` times its minimum time on the dt
grid (:func:`min_periods`, HiGHS feasibility in bisection), rounded up to a whole period. The
cases are those of the optimality-gap table (``apogen.harness.ocp.gap.cases``).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from apogen.harness.check import planner_ref
from apogen.harness.ocp.cwh import di_time_bound, zoh

DT = 1.0
#: the actuator's bound per LVLH axis [m/s^2] (the gap table's)
F_ACT = 1.0
#: the arrival time over the minimum time (the exact fixed-arrival MPC's on the gap cases)
TIME_FACTOR = 2.06
SETTLE_POS_M = 1.0
SETTLE_SPEED_M_S = 0.01
HOLD_S = 100.0


def optimum(n, x0, T, dt=DT, bound=F_ACT, goal=None) -> dict:
    """The LP optimum at rest at ``goal`` (default the origin) after T [s] = J dt, thrust held on
    each of the J periods, ``|u_i| <= bound`` [m/s^2]: ``planner_ref.reference`` on J intervals."""
    J = _periods(T, dt)
    b = np.full(3, float(bound))
    return planner_ref.reference(n, x0, np.zeros(3) if goal is None else goal, J * dt, dt, b, -b, nodes=J,
                                 hold_intervals=1)


def _periods(T, dt) -> int:
    J = round(T / dt)
    if J < 1 or abs(J * dt - T) > 1e-9 * max(T, 1.0):
        raise ValueError(f"arrival time {T!r} s is not a whole number of periods of {dt!r} s")
    return J


def min_periods(n, x0, dt=DT, bound=F_ACT) -> int:
    """The least number of periods J in which the origin can be reached at rest with
    ``|u_i| <= bound`` [m/s^2] held over each period (the origin is an equilibrium, so a plan in J
    periods is one in J + 1 and bisection applies)."""
    def ok(J):
        return optimum(n, x0, J * dt, dt, bound)["feasible"]

    hi = max(1, math.ceil(1.5 * di_time_bound(x0, bound) / dt))
    lo = 0
    while not ok(hi):
        lo, hi = hi, 2 * hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi


@lru_cache(maxsize=1024)
def _min_periods_cached(n, x0, dt, bound) -> int:
    return min_periods(n, np.array(x0), dt, bound)


def fly(plan_fn, x0, n, T, dt=DT, f_act=F_ACT, derate=1.0, goal=None, hold_s=HOLD_S) -> dict:
    """One closed loop from x0 = [r; v] (m, m/s) at mean motion n (rad/s), arrival at T (s, a whole
    number of periods dt), plan bounds ``+-derate f_act``, actuator bound ``f_act`` (m/s^2).
    Returns the effort to arrival and during the hold (m/s), the arrival miss (m, m/s), the largest
    deviation from the goal over the hold, the settling time at rest (s; None if never for good),
    the count of refused plans (non-zero status; before the arrival and in all), the first plan's
    dv (m/s) and the final state."""
    K = _periods(T, dt)
    H = int(round(hold_s / dt))
    Phi, Gam = zoh(n, dt)
    g = np.zeros(3) if goal is None else np.asarray(goal, float)
    b = np.full(3, derate * f_act)
    x = np.asarray(x0, float).copy()
    effort = hold_effort = 0.0
    refused, refused_before, first_dv, statuses = 0, 0, None, set()
    at_rest = []
    miss = None
    hold_pos = hold_speed = 0.0
    for k in range(K + H + 1):
        ep, ev = float(np.linalg.norm(x[:3] - g)), float(np.linalg.norm(x[3:]))
        at_rest.append(ep <= SETTLE_POS_M and ev <= SETTLE_SPEED_M_S)
        if k == K:
            miss = (ep, ev)
        if k >= K:
            hold_pos, hold_speed = max(hold_pos, ep), max(hold_speed, ev)
        if k == K + H:
            break
        st, f, dv, _ = planner_ref.call(plan_fn, n, x, g, max(T - k * dt, 0.0), dt, b, -b)
        if k == 0:
            first_dv = dv if st == 0 else None
        if st != 0:
            refused += 1
            refused_before += k < K
            statuses.add(st)
            f = np.zeros(3)
        u = np.clip(f, -f_act, f_act)
        if k < K:
            effort += dt * float(np.abs(u).sum())
        else:
            hold_effort += dt * float(np.abs(u).sum())
        x = Phi @ x + Gam @ u
    settle = None
    for k in range(len(at_rest) - 1, -1, -1):
        if not at_rest[k]:
            break
        settle = k * dt
    return {"effort_m_s": effort, "hold_effort_m_s": hold_effort, "miss_position_m": miss[0],
            "miss_speed_m_s": miss[1], "hold_max_position_m": hold_pos, "hold_max_speed_m_s": hold_speed,
            "settle_time_s": settle, "settled": all(at_rest[K:]), "refused": refused,
            "refused_before_arrival": refused_before,
            "refused_statuses": sorted(statuses), "first_plan_dv_m_s": first_dv, "final_state": x.tolist()}


def fly_cases(plan_fn, cases=None, *, arrival_s=None, time_factor=TIME_FACTOR, derate=1.0, dt=DT, f_act=F_ACT,
              hold_s=HOLD_S, progress=None) -> dict:
    """The closed loop on every case (default ``gap.cases(100)``, the 103 cases of the gap table):
    {"rows": one dict per case, "summary": :func:`summarize`}. Each row has the case, n, the
    arrival time T and the minimum time on the grid (s), the loop's figures (:func:`fly`), the
    optimum at rest over T at the actuator's bound and at the plan's bound (m/s) and the ratios."""
    from threadpoolctl import threadpool_limits

    if cases is None:
        from apogen.harness.ocp.gap import cases as gap_cases

        cases = gap_cases(100)
    say = progress or (lambda msg: None)
    rows = []
    with threadpool_limits(limits=1):  # tiny matrices: more BLAS threads only spin
        for i, c in enumerate(cases):
            rows.append(_fly_case(plan_fn, c, arrival_s, time_factor, derate, dt, f_act, hold_s))
            if (i + 1) % 10 == 0 or i + 1 == len(cases):
                say(f"planner loop: {i + 1}/{len(cases)} cases")
    return {"rows": rows, "summary": summarize(rows), "derate": derate, "dt_s": dt, "f_act_m_s2": f_act,
            "arrival_s": arrival_s, "time_factor": None if arrival_s is not None else time_factor}


def _fly_case(plan_fn, c, arrival_s, time_factor, derate, dt, f_act, hold_s) -> dict:
    """One row of :func:`fly_cases`."""
    x0, n = np.asarray(c["x0"], float), float(c["n"])
    Jmin = _min_periods_cached(n, tuple(x0), dt, f_act)
    T = float(arrival_s) if arrival_s is not None else dt * math.ceil(time_factor * Jmin - 1e-9)
    opt = optimum(n, x0, T, dt, f_act)
    opt_plan = opt if derate == 1.0 else optimum(n, x0, T, dt, derate * f_act)
    r = fly(plan_fn, x0, n, T, dt, f_act, derate, hold_s=hold_s)
    o, op = opt["dv"], opt_plan["dv"]
    return {"case": c["case"], "n": n, "T_s": T, "T_min_s": Jmin * dt, "time_ratio": T / (Jmin * dt),
            "optimum_m_s": o, "optimum_plan_bound_m_s": op, "ratio": r["effort_m_s"] / o if o else None,
            "ratio_plan_bound": r["effort_m_s"] / op if op else None, **r}


def summarize(rows) -> dict:
    """Median / worst / best ratio to the optimum (actuator's and plan's bound), worst arrival miss
    (m, m/s), unsettled cases (not at rest at the arrival and through the hold), refused plans."""
    def stats(key):
        v = [r[key] for r in rows if r[key] is not None]
        return (float(np.median(v)), float(max(v)), float(min(v))) if v else (None, None, None)

    med, worst, best = stats("ratio")
    pmed, pworst, _ = stats("ratio_plan_bound")
    return {"n": len(rows), "median_ratio": med, "max_ratio": worst, "min_ratio": best,
            "median_ratio_plan_bound": pmed, "max_ratio_plan_bound": pworst,
            "median_time_ratio": stats("time_ratio")[0],
            "max_miss_position_m": max(r["miss_position_m"] for r in rows),
            "max_miss_speed_m_s": max(r["miss_speed_m_s"] for r in rows),
            "unsettled": [r["case"] for r in rows if not r["settled"]],
            "cases_with_refusals": [r["case"] for r in rows if r["refused"]],
            "refused_plans": int(sum(r["refused"] for r in rows))}


class LawPlanFn:
    """A ``plan_fn`` for :func:`fly` that flies the guidance as the plant does
    (``apogen.harness.sim.planner_guidance.PlannerLaw``): the plan made with ``margin`` times the
    bounds it is given, the full bounds when no plan is certified with them, the previous plan's
    second interval when neither is; one law per flight (a new flight starts when t_go grows).
    It always returns status 0: the law's counters (``law.full_bound``, ``law.no_plan``) say
    what happened."""

    def __init__(self, fn, margin: float):
        self.fn, self.margin = fn, float(margin)
        self.law, self.last, self.k = None, None, 0

    def __call__(self, n, x, goal, t_go, dt, f_max, f_min):
        from apogen.harness.sim.planner_guidance import PlannerLaw

        if self.last is None or (t_go > self.last + 1e-9 and t_go > 0.0):
            self.law, self.k = PlannerLaw(self.fn, n, t_go, goal, f_max, f_min, margin=self.margin), 0
        self.last = t_go
        f, _ = self.law.command(self.k * dt, dt, x[:3], x[3:])
        self.k += 1
        return 0, f, [0.0, 0.0]

