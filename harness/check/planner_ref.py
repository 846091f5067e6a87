"""Independent reference for the fixed-arrival bounded-thrust re-planner on the CWH model.

The planning problem, written again from the kernel's contract (nothing of the derivation or of
the generated C is used): from x = [r; v] (LVLH, m, m/s) at mean motion n (rad/s), reach
[goal; 0] (m, m/s) with thrust acceleration held constant on each interval of an equal grid,
``f_min_i <= u_{k,i} <= f_max_i`` (m/s^2, per LVLH axis), at least ``sum_k h sum_i |u_{k,i}|`` (m/s).

Grid (``grid``): for a control period dt (s) and a time to go t_go (s),
``J_act = min(J, round(t_go / dt))`` (``round`` half away from zero, as C's ``round``) and
``h = t_go / J_act`` while ``t_go >= dt / 2``, else (arrived) ``hold_intervals`` intervals of
``dt``; interval k = 0 .. J_act - 1 spans [k h, (k + 1) h] from now, the arrival is at J_act h. Zero-order hold:
``sum_k Phi((J_act - 1 - k) h) Gamma(h) u_k = [goal; 0] - Phi(J_act h) x`` with
``Gamma(h) = int_0^h Phi(s) B ds``, ``B = [0; I]``, every matrix from scipy's ``expm`` of the
augmented ``[[A, B], [0, 0]] s``.

The LP is solved with HiGHS (``scipy.optimize.linprog``) in the split ``u = p - q``,
``0 <= p <= f_max``, ``0 <= q <= -f_min``, rows scaled to comparable magnitudes. The equality
multipliers HiGHS returns give a certified lower bound on the optimum (the Lagrangian of the box:
``y'd + sum_j min(0, c_j - (A'y)_j) ub_j`` for any y), so the reference states its own accuracy
(``dv_lower``). ``bound_scale`` is the least factor s for which the box ``s [f_min, f_max]`` admits
a plan (one more LP): the problem is feasible when s <= 1, and the distance of s from 1 says how
near the feasibility boundary a state lies.

The keep-out variant (``keepout_rows``, ``keepout_reference``) adds to the LP the rows that keep the
chaser outside a sphere about a freely drifting obstacle over the plan's first intervals: half-spaces
whose normals turn from the obstacle-to-chaser direction towards the obstacle-to-goal direction at
arrival, with a margin for the motion between the nodes. ``keepout_clearance`` measures a plan's
least distance from the obstacle by integration, independently of the rows.

``validate`` checks a candidate ``plan_fn(n, x, goal, t_go, dt, f_max, f_min) -> (status, f, dv,
gap)`` (dv, gap scalars or 1-element arrays; or ``(status, f, [dv, gap])``) on sampled states
(``sample_states``).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm
from scipy.optimize import linprog

from apogen.harness.check.reference import cwh_matrix

NODES = 64
HOLD_INTERVALS = 10
#: HiGHS tolerances (on the row-scaled problem)
_HIGHS = {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10}
#: the default envelope of ``sample_states``
ENVELOPE = {"r_max_m": 2000.0, "v_max_m_s": 2.0, "t_go_max_s": 2000.0, "n_rad_s": (0.0008, 0.0015),
            "bound_m_s2": (0.05, 1.0), "dt_s": (0.5, 1.0, 2.0), "goal_max_m": 200.0}


# -- the transcription ---------------------------------------------------------------------------
def _round_half_away(v: float) -> int:
    return int(math.copysign(math.floor(abs(v) + 0.5), v))


def grid(t_go: float, dt: float, nodes: int = NODES, hold_intervals: int = HOLD_INTERVALS) -> tuple[int, float]:
    """(J_act, h [s]) of the kernel's grid for t_go [s] and the control period dt [s]: the remaining
    time on min(nodes, round(t_go / dt)) intervals while t_go >= dt / 2, else (arrived) the hold's
    hold_intervals periods."""
    if t_go < 0.5 * dt:
        return int(hold_intervals), float(dt)
    j = min(int(nodes), _round_half_away(t_go / dt))
    return j, float(t_go) / j


def interval_matrices(n: float, s: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi(s), Gamma(s)) of the CWH model: expm of [[A, B], [0, 0]] s."""
    M = np.zeros((9, 9))
    M[:6, :6] = cwh_matrix(n)
    M[:6, 6:] = np.vstack([np.zeros((3, 3)), np.eye(3)])
    E = expm(M * s)
    return E[:6, :6], E[:6, 6:]


def transcription(n, x, goal, t_go, dt, nodes=NODES, hold_intervals=HOLD_INTERVALS) -> dict:
    """The equality ``G u = d`` of the plan: G (6, 3 J_act) maps the held accelerations
    u = [u_0; ...; u_{J-1}] (m/s^2) to the state at arrival, d = [goal; 0] - Phi(J h) x."""
    J, h = grid(t_go, dt, nodes, hold_intervals)
    Phi, Gam = interval_matrices(n, h)
    G = np.zeros((6, 3 * J))
    col = Gam
    for k in range(J - 1, -1, -1):      # Phi((J - 1 - k) h) Gamma(h) = Phi(h)^(J - 1 - k) Gamma(h)
        G[:, 3 * k:3 * k + 3] = col
        col = Phi @ col
    target = np.concatenate([np.asarray(goal, float), np.zeros(3)])
    free = interval_matrices(n, J * h)[0] @ np.asarray(x, float)
    return {"G": G, "d": target - free, "J": J, "h": h, "target": target, "free": free}


def _row_scale(G, d):
    """Per-row factors that bring G's rows to unit max norm (the equality unchanged)."""
    s = 1.0 / np.maximum(np.abs(G).max(axis=1), 1e-300)
    return G * s[:, None], d * s


def _split(G, f_max, f_min, J):
    """The LP in u = p - q: equality matrix [G, -G] and upper bounds of [p; q] (lower bounds 0)."""
    ub = np.concatenate([np.tile(np.asarray(f_max, float), J), np.tile(-np.asarray(f_min, float), J)])
    return np.hstack([G, -G]), ub


def lower_bound(c, A, d, ub, y) -> float:
    """A certified lower bound on min c'z, A z = d, 0 <= z <= ub, from any multiplier y."""
    red = c - A.T @ y
    return float(y @ d + np.minimum(red, 0.0) @ ub)


def reference(n, x, goal, t_go, dt, f_max, f_min, nodes=NODES, hold_intervals=HOLD_INTERVALS,
              bound_scale: bool = False) -> dict:
    """The LP optimum of the kernel's planning problem.

    Returns a dict: ``feasible`` (bool), ``status`` ("optimal", "infeasible" or HiGHS's message),
    ``dv`` (m/s, the optimum; None when infeasible), ``dv_lower`` (m/s, certified lower bound from
    HiGHS's multipliers), ``u`` ((J_act, 3) m/s^2, one optimal plan), ``u0`` (its first interval;
    the optimum need not be unique, see ``u0_range``), ``h`` (s), ``J_act``, ``arrival_s``
    (J_act h), ``bound_scale`` (with ``bound_scale=True``: the least factor of the bounds that
    admits a plan, :func:`least_bound_scale`; one more LP, else None), ``residual`` (a function of
    a plan u (J_act, 3) m/s^2 giving its state at arrival minus [goal; 0], (6,) m, m/s) and
    ``problem`` (the transcription and bounds)."""
    tr = transcription(n, x, goal, t_go, dt, nodes, hold_intervals)
    G, d, J, h = tr["G"], tr["d"], tr["J"], tr["h"]
    f_max, f_min = np.asarray(f_max, float), np.asarray(f_min, float)
    Gs, ds = _row_scale(G, d)
    A, ub = _split(Gs, f_max, f_min, J)
    c = np.full(A.shape[1], h)
    res = linprog(c, A_eq=A, b_eq=ds, bounds=np.column_stack([np.zeros_like(ub), ub]), method="highs",
                  options=_HIGHS)

    def residual(u):
        return G @ np.asarray(u, float).reshape(-1) - d

    out = {"h": h, "J_act": J, "arrival_s": J * h, "residual": residual,
           "problem": dict(tr, f_max=f_max, f_min=f_min), "bound_scale": None}
    if res.status == 0:
        z = res.x
        u = (z[:3 * J] - z[3 * J:]).reshape(J, 3)
        out.update(feasible=True, status="optimal", dv=float(h * np.abs(u).sum()), u=u, u0=u[0].copy(),
                   dv_lower=lower_bound(c, A, ds, ub, np.asarray(res.eqlin.marginals, float)))
    else:
        out.update(feasible=False, status="infeasible" if res.status == 2 else str(res.message), dv=None, u=None,
                   u0=None, dv_lower=None)
    if bound_scale:
        out["bound_scale"] = least_bound_scale(G, d, f_max, f_min)
    return out


def least_bound_scale(G, d, f_max, f_min) -> float:
    """min s such that G u = d has a solution with s f_min <= u <= s f_max (inf if none)."""
    J = G.shape[1] // 3
    Gs, ds = _row_scale(G, d)
    A, ub = _split(Gs, f_max, f_min, J)
    m = A.shape[1]
    # z = [p; q; s]: A [p; q] = d, p - s f_max <= 0, q + s f_min <= 0
    A_eq = np.hstack([A, np.zeros((6, 1))])
    A_ub = np.hstack([np.eye(m), -ub[:, None]])
    c = np.zeros(m + 1)
    c[-1] = 1.0
    bounds = [(0, None)] * m + [(0, None)]
    res = linprog(c, A_ub=A_ub, b_ub=np.zeros(m), A_eq=A_eq, b_eq=ds, bounds=bounds, method="highs",
                  options=_HIGHS)
    return float(res.x[-1]) if res.status == 0 else math.inf


def u0_range(ref: dict, dv_max: float, slack: float = 0.0) -> np.ndarray:
    """(3, 2) [min, max] (m/s^2) of each component of u_0 over the plans of ``ref``'s problem that
    cost at most ``dv_max`` (m/s) and whose arrival state is within ``slack`` (m, m/s, per row) of
    [goal; 0]: any plan of cost dv_max starts with a u_0 inside this box. Six LPs."""
    p = ref["problem"]
    G, d, J, h = p["G"], p["d"], p["J"], p["h"]
    s = 1.0 / np.maximum(np.abs(G).max(axis=1), 1e-300)
    A, ub = _split(G * s[:, None], p["f_max"], p["f_min"], J)
    m = A.shape[1]
    ds, tol = d * s, slack * s
    A_ub = np.vstack([np.full((1, m), h), A, -A])
    b_ub = np.concatenate([[dv_max], ds + tol, -(ds - tol)])
    bounds = np.column_stack([np.zeros_like(ub), ub])
    out = np.zeros((3, 2))
    for i in range(3):
        c = np.zeros(m)
        c[i], c[3 * J + i] = 1.0, -1.0     # u_0,i = p_0,i - q_0,i
        for j, sign in enumerate((1.0, -1.0)):
            r = linprog(sign * c, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs", options=_HIGHS)
            out[i, j] = sign * r.fun if r.status == 0 else math.nan
    return out


# -- sampled planning problems ---------------------------------------------------------------------
def _di_time(p, v, a):
    """Minimum time [s] of the double integrator from (p, v) to rest at 0 with |u| <= a."""
    s = p + v * abs(v) / (2 * a)
    w = math.sqrt(abs(s) * a + v * v / 2)
    return (math.copysign(1.0, s) * v + 2 * w) / a if s != 0 else abs(v) / a


def sample_states(count: int, seed: int = 0, envelope: dict | None = None, nodes: int = NODES,
                  hold_intervals: int = HOLD_INTERVALS) -> list[dict]:
    """``count`` random planning problems over ``envelope`` (``ENVELOPE`` by default: |r| up to
    r_max_m, |v| up to v_max_m_s, n in n_rad_s, per-axis bounds in bound_m_s2, dt from dt_s, goal
    within goal_max_m), each a dict {"kind", "n", "x", "goal", "t_go", "dt", "f_max", "f_min"}.

    Kinds, in turn: ``random`` (t_go uniform from hold_intervals dt to t_go_max_s), ``timed`` (t_go 1.1 to 4
    times the slowest axis's double-integrator minimum time at the bound: mostly feasible),
    ``short`` (t_go below hold_intervals dt, near the goal), ``nodes`` (t_go exactly J dt), ``goal`` (goal
    away from the origin), ``failed_jet`` (one side of one axis at 0), ``on_plan`` (a ``nodes``
    problem advanced a random number of intervals along its reference plan: the states a closed
    loop meets), ``infeasible`` (0.2 to 0.7 times that minimum time: too little thrust for the
    time). Whether a problem is feasible is the
    reference's answer, not the kind's."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # tiny matrices: more BLAS threads only spin
        return _sample_states(count, seed, dict(ENVELOPE, **(envelope or {})), nodes, hold_intervals)


def _sample_states(count, seed, env, nodes, hold_intervals):
    rng = np.random.default_rng(seed)
    kinds = ("random", "timed", "short", "nodes", "goal", "failed_jet", "on_plan", "infeasible")
    out = []
    for i in range(count):
        kind = kinds[i % len(kinds)]
        n = float(rng.uniform(*env["n_rad_s"]))
        dt = float(rng.choice(env["dt_s"]))
        lo, hi = env["bound_m_s2"]
        f_max = rng.uniform(lo, hi, 3)
        f_min = -rng.uniform(lo, hi, 3)
        rdir = rng.normal(size=3)
        r = rdir / np.linalg.norm(rdir) * env["r_max_m"] * rng.uniform(0.0, 1.0) ** (1 / 3)
        vdir = rng.normal(size=3)
        v = vdir / np.linalg.norm(vdir) * env["v_max_m_s"] * rng.uniform(0.0, 1.0)
        goal = np.zeros(3)
        if kind in ("goal", "random") and rng.uniform() < (1.0 if kind == "goal" else 0.3):
            goal = rng.uniform(-1.0, 1.0, 3) * env["goal_max_m"]
        if kind == "failed_jet":
            ax, side = int(rng.integers(3)), int(rng.integers(2))
            (f_max if side == 0 else f_min)[ax] = 0.0
        if kind == "short":
            r *= 0.002
            v *= 0.05
        elif kind in ("nodes", "on_plan"):
            r *= 0.05
            v *= 0.3
        e = r - goal
        t_di = max(_di_time(e[j], v[j], min(f_max[j], -f_min[j]) or max(f_max[j], -f_min[j])) for j in range(3))
        tmin = hold_intervals * dt
        if kind == "random":
            t_go = rng.uniform(tmin, env["t_go_max_s"])
        elif kind in ("timed", "goal"):
            t_go = min(max(rng.uniform(1.1, 4.0) * t_di, tmin), env["t_go_max_s"])
        elif kind == "failed_jet":     # a one-sided axis needs the orbit's coupling: longer times
            t_go = rng.uniform(min(max(2.0 * t_di, tmin), env["t_go_max_s"]), env["t_go_max_s"])
        elif kind == "short":
            t_go = rng.uniform(0.0, tmin)
        elif kind in ("nodes", "on_plan"):
            t_go = nodes * dt
        else:
            t_go = max(rng.uniform(0.2, 0.7) * t_di, tmin)
        x = np.concatenate([r, v])
        if kind == "on_plan":
            x, t_go = _along_plan(n, x, goal, t_go, dt, f_max, f_min, int(rng.integers(1, nodes)), nodes,
                                  hold_intervals)
        out.append({"kind": kind, "n": n, "x": x, "goal": goal, "t_go": float(t_go), "dt": dt, "f_max": f_max,
                    "f_min": f_min})
    return out


def _along_plan(n, x, goal, t_go, dt, f_max, f_min, k, nodes, hold_intervals):
    """The state and time to go after k intervals of the reference plan (unchanged when there
    is none): what a closed loop that flies the optimum meets, often in a coast of the plan,
    where the optimum is degenerate."""
    ref = reference(n, x, goal, t_go, dt, f_max, f_min, nodes, hold_intervals)
    if not ref["feasible"]:
        return x, t_go
    k = min(k, ref["J_act"] - 1)
    Phi, Gam = interval_matrices(n, ref["h"])
    for u in ref["u"][:k]:
        x = Phi @ x + Gam @ u
    return x, t_go - k * ref["h"]


# -- validation of a planner -----------------------------------------------------------------------
def call(plan_fn, n, x, goal, t_go, dt, f_max, f_min) -> tuple[int, np.ndarray, float, float]:
    """One planner call as (status, f (3,) m/s^2, dv m/s, gap m/s). ``plan_fn`` returns
    (status, f, dv, gap) with dv and gap scalars or 1-element arrays, or (status, f, [dv, gap], ...)
    as the generated function of ``apogen.harness.build.library`` does (its f_next follows)."""
    out = plan_fn(float(n), np.asarray(x, float), np.asarray(goal, float), float(t_go), float(dt),
                  np.asarray(f_max, float), np.asarray(f_min, float))
    st, f, *rest = out
    if np.size(rest[0]) == 2:
        dv, gap = np.asarray(rest[0], float)
    else:
        dv, gap = (np.asarray(v, float).reshape(-1)[0] for v in rest[:2])
    return int(st), np.asarray(f, float).reshape(3), float(dv), float(gap)


def validate(plan_fn, count: int = 1000, seed: int = 1, *, states=None, nodes: int = NODES,
             hold_intervals: int = HOLD_INTERVALS, rtol: float = 1e-6, atol: float = 1e-9, gap_rtol: float = 1e-9,
             bound_tol: float = 1e-12, boundary_tol: float = 1e-6, check_u0: bool = False,
             max_failures: int = 20) -> dict:
    """Checks ``plan_fn(n, x, goal, t_go, dt, f_max, f_min) -> (status, f, dv, gap)`` against
    :func:`reference` on ``count`` states of :func:`sample_states` (or ``states``).

    Per state, with opt the reference optimum and tol = rtol opt + atol (m/s):
    * reference feasible, status 0: ``opt - tol <= dv <= opt + gap + tol``; the reported gap is
      honest, ``dv - opt <= gap + gap_rtol max(opt, 1 m/s)``; gap >= 0; f within
      [f_min, f_max] (+- bound_tol m/s^2 relative to the bound's size); with ``check_u0``, f inside
      the range of u_0 over the plans that cost at most dv + tol (:func:`u0_range`, 6 LPs).
    * reference infeasible: status non-zero, unless the state lies within ``boundary_tol`` of the
      feasibility boundary (``bound_scale <= 1 + boundary_tol``: counted in ``status_ok_boundary``).
    * status non-zero: f zero (coast), dv and gap zero.
    A feasible state the planner refuses is counted (``refused_feasible``, with its
    ``bound_scale``), not a failure.

    Returns counts (``states``, ``feasible``, ``status_ok``, ``status_ok_feasible``,
    ``refused_feasible``, ``refused_infeasible``, ``status_ok_boundary``, and per kind of state
    ``by_kind``), ``max_rel_cost_error`` ((dv - opt) / opt over
    the status-0 feasible states), ``max_rel_gap`` (gap / opt), ``max_abs_gap_m_s``,
    ``max_bound_violation_m_s2``, ``min_bound_scale_refused`` (the refused feasible state nearest
    the interior), ``n_failures``, ``failures`` (the first ``max_failures``, each with its inputs
    and reasons) and ``ok`` (no failure)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # tiny matrices: more BLAS threads only spin
        return _validate(plan_fn, count, seed, states, nodes, hold_intervals, rtol, atol, gap_rtol, bound_tol,
                         boundary_tol, check_u0, max_failures)


def _validate(plan_fn, count, seed, states, nodes, hold_intervals, rtol, atol, gap_rtol, bound_tol, boundary_tol,
              check_u0, max_failures):
    states = sample_states(count, seed, nodes=nodes, hold_intervals=hold_intervals) if states is None else states
    c = {"states": len(states), "feasible": 0, "status_ok": 0, "status_ok_feasible": 0, "refused_feasible": 0,
         "refused_infeasible": 0, "status_ok_boundary": 0}
    max_err, max_rgap, max_gap, max_bv = 0.0, 0.0, 0.0, 0.0
    min_scale_refused = math.inf
    fails = []
    n_fail = 0
    by_kind: dict[str, dict] = {}
    for s in states:
        args = (s["n"], np.asarray(s["x"], float), np.asarray(s["goal"], float), s["t_go"], s["dt"],
                np.asarray(s["f_max"], float), np.asarray(s["f_min"], float))
        st, f, dv, gap = call(plan_fn, *args)
        ref = reference(*args, nodes=nodes, hold_intervals=hold_intervals)
        if (st == 0) != ref["feasible"]:    # how far inside or outside the feasibility boundary
            p = ref["problem"]
            ref["bound_scale"] = least_bound_scale(p["G"], p["d"], p["f_max"], p["f_min"])
        k = by_kind.setdefault(s.get("kind", "given"), {"states": 0, "feasible": 0, "status_ok": 0,
                                                        "refused_feasible": 0})
        k["states"] += 1
        k["feasible"] += ref["feasible"]
        k["status_ok"] += st == 0
        k["refused_feasible"] += st != 0 and ref["feasible"]
        why = []
        if st == 0:
            c["status_ok"] += 1
            if not ref["feasible"]:
                if ref["bound_scale"] <= 1.0 + boundary_tol:
                    c["status_ok_boundary"] += 1
                else:
                    why.append(f"status 0 on an infeasible problem (bound scale {ref['bound_scale']:.6g})")
        else:
            if np.any(f != 0.0) or dv != 0.0 or gap != 0.0:
                why.append(f"status {st} with non-zero outputs f={f.tolist()} dv={dv!r} gap={gap!r}")
            c["refused_feasible" if ref["feasible"] else "refused_infeasible"] += 1
            if ref["feasible"]:
                min_scale_refused = min(min_scale_refused, ref["bound_scale"])
        if ref["feasible"]:
            c["feasible"] += 1
        if st == 0 and ref["feasible"]:
            c["status_ok_feasible"] += 1
            opt = ref["dv"]
            tol = rtol * opt + atol
            if not (np.isfinite(dv) and np.isfinite(gap)):
                why.append(f"non-finite dv={dv!r} gap={gap!r}")
            else:
                if dv < opt - tol:
                    why.append(f"dv {dv!r} below the optimum {opt!r} by more than {tol:.3g}")
                if dv > opt + gap + tol:
                    why.append(f"dv {dv!r} above optimum + gap {opt + gap!r}")
                if dv - opt > gap + gap_rtol * max(opt, 1.0):
                    why.append(f"gap {gap!r} understates dv - opt = {dv - opt!r}")
                if gap < 0:
                    why.append(f"negative gap {gap!r}")
                if opt > 0:
                    max_err = max(max_err, abs(dv - opt) / opt)
                    max_rgap = max(max_rgap, gap / opt)
                max_gap = max(max_gap, gap)
            fmx, fmn = args[5], args[6]
            bv = float(np.max(np.maximum(f - fmx, fmn - f)))
            max_bv = max(max_bv, bv)
            if not np.all(np.isfinite(f)) or bv > bound_tol * max(1.0, float(np.max(fmx - fmn))):
                why.append(f"f {f.tolist()} outside [{fmn.tolist()}, {fmx.tolist()}]")
            if check_u0 and not why:
                rg = u0_range(ref, dv + tol)
                m = 1e-7 * max(1.0, float(np.max(fmx - fmn)))
                if np.any(f < rg[:, 0] - m) or np.any(f > rg[:, 1] + m):
                    why.append(f"f {f.tolist()} outside the u_0 range {rg.tolist()} of plans costing <= dv")
        if why:
            n_fail += 1
            if len(fails) < max_failures:
                fails.append({"inputs": {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in s.items()},
                              "status": st, "f": f.tolist(), "dv": dv, "gap": gap, "optimum": ref["dv"],
                              "bound_scale": ref["bound_scale"], "why": why})
    return dict(c, max_rel_cost_error=max_err, max_rel_gap=max_rgap, max_abs_gap_m_s=max_gap,
                max_bound_violation_m_s2=max_bv,
                min_bound_scale_refused=None if math.isinf(min_scale_refused) else min_scale_refused,
                by_kind=by_kind, n_failures=n_fail, failures=fails, ok=n_fail == 0)


# -- the keep-out variant --------------------------------------------------------------------------
KEEPOUT_INTERVALS = 8
#: the least D = 1 - 2 n t_w - 3 n^2 t_w^2 of a window t_w [s] whose motion bounds are used
_D_MIN = 0.25


def _unit(v) -> np.ndarray:
    """v / |v|, or zeros for the zero vector."""
    nv = float(np.linalg.norm(v))
    return np.asarray(v, float) / nv if nv > 0 else np.zeros(len(v))


def keepout_normals(n, x, goal, J, h, x_obs, W) -> dict:
    """The W normals of the keep-out half-spaces (unit, (W, 3)): from r0 = unit(x[:3] - x_obs[:3]) towards
    e = unit(goal - r_obs(J h)) (r_obs the obstacle drifting freely on CWH), turning by lam theta about the
    plane of r0 and u_perp, lam = (f + 1/2) / J at interval f. Returns the normals, r0, e, u_perp and
    theta (rad)."""
    r0 = _unit(np.asarray(x, float)[:3] - np.asarray(x_obs, float)[:3])
    r_obs = (interval_matrices(n, J * h)[0] @ np.asarray(x_obs, float))[:3]
    e = _unit(np.asarray(goal, float) - r_obs)
    c = float(r0 @ e)
    perp = e - c * r0
    theta = math.atan2(float(np.linalg.norm(perp)), c)
    if np.linalg.norm(perp) <= 1e-6:       # e (anti)parallel to r0: turn through the axis most normal to r0
        w = np.eye(3)[int(np.argmin(np.abs(r0)))]
        perp = w - (w @ r0) * r0
    u_perp = _unit(perp)
    lam = (np.arange(W) + 0.5) / J
    normals = np.cos(lam * theta)[:, None] * r0 + np.sin(lam * theta)[:, None] * u_perp
    return {"normals": normals, "r0": r0, "e": e, "u_perp": u_perp, "theta": theta}


def keepout_rows(n, x, goal, t_go, dt, f_max, f_min, x_obs, radius, nodes=NODES, hold_intervals=HOLD_INTERVALS,
                 keepout_intervals=KEEPOUT_INTERVALS, margin: bool = True) -> dict:
    """The keep-out rows of the plan's first W = min(keepout_intervals, J_act) intervals: the chaser stays
    outside the sphere of ``radius`` R (m) about the obstacle x_obs = [r; v] (m, m/s, drifting freely on
    CWH) over [0, W h].

    With rho_f the obstacle-relative position at node f (e0 = x - x_obs moved by the plan's held inputs,
    the same CWH motion) and a_f the normals of :func:`keepout_normals`, every interval f < W gives two rows
    ``a_f . rho_f - h^2/8 out_f >= R + delta`` and ``a_f . rho_{f+1} - h^2/8 out_f >= R + delta``:
    * ``out_f = sum_i max(a_fi, 0) p_fi + max(-a_fi, 0) q_fi`` (m/s^2, u = p - q, p, q >= 0) bounds the
      outward thrust max(0, a_f . u_f) from above. Outward thrust is what bends a_f . rho(t) convex, so
      that it can dip between two ends that are outside; inward thrust bends it concave, above its chord.
      With d^2/dt^2 (a_f . rho) <= out_f + 3 n^2 rho_max + 2 n v_max on the interval (the thrust and the
      CWH terms), a_f . rho(t) there is at least the lesser of its ends less h^2/8 of that bound;
    * ``delta = h^2/8 (3 n^2 rho_max + 2 n v_max)`` (m), from the sup bounds over the window
      t_w = W h of the speed, ``v_max = (|e0_v| + t_w F + 3 n^2 t_w |e0_r|) / D``, and of the distance,
      ``rho_max = |e0_r| + t_w v_max``, with F the norm of the largest thrust per axis and
      ``D = 1 - 2 n t_w - 3 n^2 t_w^2``. The window is refused (``refused``, no rows) when D < 1/4.
    Both ends of every interval in the half-space a_f . rho >= R + margin so put the whole interval
    outside the sphere. ``margin=False`` gives the rows at the nodes only (no out_f, delta = 0), which
    bound nothing between the nodes.

    Returns a dict: ``A_ub`` (2 W, 6 J_act), ``b_ub`` (2 W,) m: the rows as ``A_ub [p; q] <= b_ub`` on the
    split inputs of :func:`reference` (p = [p_0; ...; p_{J-1}], then q), interval f's rows at 2 f and
    2 f + 1 (None when refused); ``normals`` (W, 3), ``delta`` (m), ``v_max`` (m/s), ``rho_max`` (m),
    ``D``, ``W``, ``J_act``, ``h`` (s), ``refused``, and r0, e, u_perp, theta of the normals."""
    J, h = grid(t_go, dt, nodes, hold_intervals)
    W = min(int(keepout_intervals), J)
    geo = keepout_normals(n, x, goal, J, h, x_obs, W)
    e0 = np.asarray(x, float) - np.asarray(x_obs, float)
    f_max, f_min = np.asarray(f_max, float), np.asarray(f_min, float)
    t_w = W * h
    D = 1.0 - 2.0 * n * t_w - 3.0 * n * n * t_w * t_w
    out = dict(geo, W=W, J_act=J, h=h, D=D, refused=D < _D_MIN, A_ub=None, b_ub=None, delta=None, v_max=None,
               rho_max=None)
    if out["refused"]:
        return out
    F = float(np.linalg.norm(np.maximum(f_max, -f_min)))
    r_n, v_n = float(np.linalg.norm(e0[:3])), float(np.linalg.norm(e0[3:]))
    v_max = (v_n + t_w * F + 3.0 * n * n * t_w * r_n) / D
    rho_max = r_n + t_w * v_max
    delta = h * h / 8.0 * (3.0 * n * n * rho_max + 2.0 * n * v_max) if margin else 0.0
    Phi, Gam = interval_matrices(n, h)
    free, Hu = [e0[:3]], [np.zeros((3, 3 * J))]     # rho_f = free_f + Hu_f u, f = 0 .. W
    s, H = e0.copy(), np.zeros((6, 3 * J))
    for f in range(W):
        s, H = Phi @ s, Phi @ H
        H[:, 3 * f:3 * f + 3] += Gam
        free.append(s[:3])
        Hu.append(H[:3].copy())
    A_ub = np.zeros((2 * W, 6 * J))
    b_ub = np.zeros(2 * W)
    for f, a in enumerate(geo["normals"]):
        for row, node in ((2 * f, f), (2 * f + 1, f + 1)):
            g = a @ Hu[node]            # -(a . rho) + h^2/8 out_f <= a . free - R - delta
            A_ub[row, :3 * J], A_ub[row, 3 * J:] = -g, g
            if margin:
                A_ub[row, 3 * f:3 * f + 3] += h * h / 8.0 * np.maximum(a, 0.0)
                A_ub[row, 3 * J + 3 * f:3 * J + 3 * f + 3] += h * h / 8.0 * np.maximum(-a, 0.0)
            b_ub[row] = float(a @ free[node]) - radius - delta
    return dict(out, A_ub=A_ub, b_ub=b_ub, delta=delta, v_max=v_max, rho_max=rho_max)


def keepout_reference(n, x, goal, t_go, dt, f_max, f_min, x_obs, radius, nodes=NODES, hold_intervals=HOLD_INTERVALS,
                      keepout_intervals=KEEPOUT_INTERVALS, margin: bool = True) -> dict:
    """The LP optimum of the planning problem of :func:`reference` with the keep-out rows of
    :func:`keepout_rows` (HiGHS, the rows scaled to unit max norm). Returns what :func:`reference`
    returns (``dv_lower`` from the equality and row multipliers; no ``bound_scale``), with ``normals``,
    ``delta`` (m), ``W`` and ``rows`` (the :func:`keepout_rows` dict); status "window too long" (not
    feasible) when the rows are refused."""
    tr = transcription(n, x, goal, t_go, dt, nodes, hold_intervals)
    G, d, J, h = tr["G"], tr["d"], tr["J"], tr["h"]
    f_max, f_min = np.asarray(f_max, float), np.asarray(f_min, float)
    rows = keepout_rows(n, x, goal, t_go, dt, f_max, f_min, x_obs, radius, nodes, hold_intervals, keepout_intervals,
                        margin)

    def residual(u):
        return G @ np.asarray(u, float).reshape(-1) - d

    out = {"h": h, "J_act": J, "arrival_s": J * h, "residual": residual, "bound_scale": None,
           "problem": dict(tr, f_max=f_max, f_min=f_min), "normals": rows["normals"], "delta": rows["delta"],
           "W": rows["W"], "rows": rows, "feasible": False, "dv": None, "u": None, "u0": None, "dv_lower": None}
    if rows["refused"]:
        return dict(out, status="window too long")
    Gs, ds = _row_scale(G, d)
    A, ub = _split(Gs, f_max, f_min, J)
    nrm = np.abs(rows["A_ub"]).max(axis=1)
    s = np.where(nrm > 0, 1.0 / np.where(nrm > 0, nrm, 1.0), 1.0)     # a row of no input (margin=False, node 0)
    A_ub, b_ub = rows["A_ub"] * s[:, None], rows["b_ub"] * s
    c = np.full(A.shape[1], h)
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A, b_eq=ds, bounds=np.column_stack([np.zeros_like(ub), ub]),
                  method="highs", options=_HIGHS)
    if res.status != 0:
        return dict(out, status="infeasible" if res.status == 2 else str(res.message))
    z = res.x
    u = (z[:3 * J] - z[3 * J:]).reshape(J, 3)
    y = np.concatenate([res.eqlin.marginals, np.minimum(res.ineqlin.marginals, 0.0)])
    return dict(out, feasible=True, status="optimal", dv=float(h * np.abs(u).sum()), u=u, u0=u[0].copy(),
                dv_lower=lower_bound(c, np.vstack([A, A_ub]), np.concatenate([ds, b_ub]), ub, y))


def keepout_clearance(n, x, x_obs, u, h, t_end=None, samples: int = 200) -> tuple[float, float]:
    """(least |rho| m, its time s) over [0, t_end] (s; default the whole plan, len(u) h) of the
    obstacle-relative position rho of the plan u ((J, 3) m/s^2, each held h s) from e0 = x - x_obs, the
    CWH motion integrated interval by interval by DOP853 (rtol 1e-10), |rho| sampled ``samples`` times an
    interval on the dense output, then minimised (bounded) about the least samples."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import minimize_scalar

    A = cwh_matrix(n)
    u = np.asarray(u, float).reshape(-1, 3)
    t_end = len(u) * h if t_end is None else float(t_end)
    s = np.asarray(x, float) - np.asarray(x_obs, float)
    atol = 1e-12 * max(1.0, float(np.abs(s).max()))
    best = (math.inf, 0.0)
    for k, uk in enumerate(u):
        t0 = k * h
        if t0 >= t_end:
            break
        t1 = min(t0 + h, t_end)
        b = np.concatenate([np.zeros(3), uk])
        sol = solve_ivp(lambda _, y, b=b: A @ y + b, (t0, t0 + h), s, method="DOP853", rtol=1e-10, atol=atol,
                        dense_output=True)
        ts = np.linspace(t0, t1, samples + 1)
        dist = np.linalg.norm(sol.sol(ts)[:3], axis=0)
        for i in np.argsort(dist)[:3]:      # refine about the least samples
            lo, hi = ts[max(i - 1, 0)], ts[min(i + 1, samples)]
            m = minimize_scalar(lambda t, sol=sol: float(np.linalg.norm(sol.sol(t)[:3])), bounds=(lo, hi),
                                method="bounded", options={"xatol": 1e-9 * max(h, 1.0)})
            for d_, t_ in ((float(m.fun), float(m.x)), (float(dist[i]), float(ts[i]))):
                if d_ < best[0]:
                    best = (d_, t_)
        s = sol.y[:, -1]
    return best
