"""The re-planner: a bounded-thrust minimum-fuel plan to a fixed arrival time, made again every
control period (a shrinking horizon), at a fixed cost (docs/planner.md).

From the navigated state ``x`` and the time to go ``t_go`` the plan holds the thrust
acceleration constant on each of J equal intervals,

    J = min(nodes, round(t_go / dt)),   h = t_go / J        while t_go >= dt / 2,
    J = hold_intervals,                h = dt              after arrival,

so that far out the intervals are longer than the control period and in the last ``nodes``
periods they are the period itself, down to the last one (the arrival time stays fixed; one
interval cannot steer a state off the plan, and then the plan is refused); after arrival the
plan holds the goal over ``hold_intervals`` periods. The plan reaches the goal at rest,
``x(J h) = [goal; 0]``, with ``f_min_i <= u_i <= f_max_i`` per LVLH axis, at the least
``sum h |u_i|`` (the velocity change the jets deliver, a linear programme); the first interval's
thrust is flown over the next period. The held-input response of an interval comes from the
model's A and B: ``Phi(h) = exp(A h)`` and ``Gamma(h) = int_0^h exp(A s) B ds``, here as the
Taylor series of the exponential of ``[[A, B], [0, 0]] h``, truncated at the order whose
remainder is below the unit round-off at the envelope's largest ``|A| h`` (checked at generation
against mpmath's matrix exponential; the series has no cancellation as ``n h -> 0``, unlike the
closed form's ``1 - cos n h``). The arrival's free drift ``Phi(h)^J x`` and the columns
``Phi(h)^k Gamma(h)`` are formed by the solver's own recurrence.
"""
from __future__ import annotations

import math

import mpmath
import sympy as sp

from apogen.derive import cwh, envelope
from apogen.derive.ir import Arg, Kernel, Plan, let, let_matrix

#: the certificate's tolerances, per precision: the terminal residual relative to the largest
#: change the plan makes (scaled rows), the gap relative to the plan's velocity change and the
#: barrier parameter's floor relative to its start. The gap's absolute floor (units of h times the
#: largest bound) is what the barrier's floor leaves: 8 times its start (1.5) times the halves, each
#: held about mu / z off its bound
TOLERANCES = {"double": {"tol_residual": 1e-6, "tol_gap": 1e-7, "mu_floor": 1e-10},
              "float": {"tol_residual": 2e-3, "tol_gap": 1e-2, "mu_floor": 1e-6}}
#: the keep-out planner's barrier floor: its slacks (bounded by the window's reach) raise the barrier's
#: start, and with it the gap the floor leaves
KEEPOUT_MU_FLOOR = {"double": 1e-11, "float": 1e-6}
#: the normal equations' relative diagonal regularisation, per precision
REGULARIZATION = {"double": 1e-14, "float": 1e-5}
#: the largest thrust acceleration bound, m/s^2
THRUST_MAX = 1.0e3
#: the unit round-off of each precision
_UNIT_ROUNDOFF = {"double": 2.0**-53, "float": 2.0**-24}
#: the unit round-off the truncated series must reach at the envelope's corner, per precision
_SERIES_EPS = {"double": 2.0**-56, "float": 2.0**-28}


def _augmented(n: sp.Expr) -> tuple[sp.Matrix, int, int]:
    A, B = cwh.system_matrices(n)
    ns, ms = B.shape
    M = sp.zeros(ns + ms, ns + ms)
    M[:ns, :ns], M[:ns, ns:] = A, B
    return M, ns, ms


def series_order(precision: str, nh_max: float) -> int:
    """The smallest Taylor order whose truncation of exp([[A, B], [0, 0]] h) is within the unit
    round-off (of the largest entry) at n = MEAN_MOTION[1] and the longest interval, against
    mpmath's matrix exponential at 40 digits. The worst case is the corner: every term grows
    with n h."""
    n_max = envelope.MEAN_MOTION[1]
    h = nh_max / n_max
    M, ns, _ = _augmented(sp.Float(n_max, 40))
    Mh = mpmath.matrix([[mpmath.mpf(str(sp.Float(v * h, 40))) for v in M.row(i)] for i in range(M.rows)])
    with mpmath.workdps(40):
        exact = mpmath.expm(Mh)
        scale = max(abs(exact[i, j]) for i in range(ns) for j in range(M.cols))
        term = mpmath.eye(M.rows)
        acc = mpmath.eye(M.rows)
        for k in range(1, 60):
            term = term * Mh / k
            acc = acc + term
            err = max(abs(acc[i, j] - exact[i, j]) for i in range(ns) for j in range(M.cols))
            if err <= _SERIES_EPS[precision] * scale:
                return k
    raise ValueError("the series does not converge within 60 terms over the envelope")


def _scaled(n: sp.Expr) -> tuple[sp.Matrix, sp.Matrix]:
    """(C, T): with x = T x~ (T = diag(1, 1, 1, n, n, n)) and u = n^2 u~ the model is
    dx~/dt = n (C x~ + D u~), [C, D] constant: exp([[A, B], [0, 0]] h) is a series in n h alone."""
    A, B = cwh.system_matrices(n)
    ns, ms = B.shape
    T = sp.diag(*([1] * (ns // 2) + [n] * (ns // 2)))
    Ti = T.inv()
    C = sp.zeros(ns + ms, ns + ms)
    C[:ns, :ns] = (Ti * A * T / n).applyfunc(sp.simplify)
    C[:ns, ns:] = (n * Ti * B).applyfunc(sp.simplify)
    if C.free_symbols:
        raise ValueError("the model does not scale with n")
    return C, T


def interval_response(n: sp.Expr, h: sp.Expr, order: int) -> tuple[sp.Matrix, sp.Matrix]:
    """(Phi(h), Gamma(h) / h) from the truncated series in theta = n h (Horner form):
    Phi = T E11(theta) T^-1 and Gamma / h = T (E12(theta) / theta) / n, E = exp(theta C)."""
    th = sp.Symbol("theta", real=True)
    C, T = _scaled(n)
    ns = T.rows
    E = sp.eye(C.rows)
    term = sp.eye(C.rows)
    for k in range(1, order + 1):
        term = term * C * th / k
        E = E + term
    horner = lambda v: sp.horner(sp.expand(v), wrt=th) if v != 0 else sp.Integer(0)
    E11 = E[:ns, :ns].applyfunc(horner)
    E12 = (E[:ns, ns:] / th).applyfunc(lambda v: horner(sp.cancel(v)))
    phi = (T * E11 * T.inv()).subs(th, n * h)
    gam = (T * E12 / n).subs(th, n * h)
    return phi, gam


def _args(cfg) -> list[Arg]:
    lo_n, hi_n = envelope.MEAN_MOTION
    pos = envelope.POSITION_M
    return [
        Arg("n", (), "rad/s", f"mean motion of the target's circular orbit, {lo_n:g} to {hi_n:g}", "parameter",
            bound=(lo_n, hi_n)),
        Arg("x", (6,), "[m, m/s]", f"navigated relative state [r; v] in LVLH, |x_i| <= {pos:g}",
            "state", bound=envelope.symmetric(pos)),
        Arg("goal", (3,), "m", f"the goal position in LVLH (reached at rest), |.| <= {pos:g} per element", "target",
            bound=envelope.symmetric(pos)),
        Arg("t_go", (), "s", f"time to the arrival, 0 to {cfg.horizon_max:g} (below dt / 2: arrived, the plan holds "
            "the goal over hold_intervals periods)", "time", bound=(0.0, cfg.horizon_max)),
        Arg("dt", (), "s", f"control period, 1e-3 to {cfg.dt_max:g}", "time", bound=(1e-3, cfg.dt_max)),
        Arg("f_max", (3,), "m/s^2", f"upper thrust acceleration bound per LVLH axis, 0 to {THRUST_MAX:g}",
            "parameter", bound=(0.0, THRUST_MAX)),
        Arg("f_min", (3,), "m/s^2", f"lower thrust acceleration bound per LVLH axis, -{THRUST_MAX:g} to 0",
            "parameter", bound=(-THRUST_MAX, 0.0)),
    ]


#: the keep-out planner's inter-node margin needs (2 n + 3 n^2 t_w) t_w <= 3/4 over the window t_w
WINDOW_BOUND = sp.Rational(1, 4)
#: |perp| below this: the start and the arrival directions are collinear, the rotation's plane is chosen
COLLINEAR = 1e-6


def keepout_geometry(n, xs, goal, x_obs, radius, fmax, fmin, J, T, h, window: int) -> dict:
    """The keep-out rows' data as expressions (docs/planner.md, "Keep-out"): the rotating
    hyperplanes' unit normals ``a_f`` of the first ``window`` intervals, from the direction of the
    chaser seen from the obstacle now, r0, turned towards that of the goal seen from the obstacle at
    arrival, e, by the fraction (f + 1/2) / J of the angle between them (in the plane of r0 and e;
    when they are collinear, the plane of r0 and the LVLH axis least aligned with it); the
    inter-node margin delta = h^2 / 8 (3 n^2 rho_max + 2 n v_max) over sup bounds of the relative
    position and speed over the window, t_w = min(window, J) h:
    v_max = (|v0| + t_w F + 3 n^2 t_w |r0|) / D, rho_max = |r0| + t_w v_max,
    D = 1 - 2 n t_w - 3 n^2 t_w^2 (refused, ``on`` = 0, when D < 1/4), F the largest thrust
    acceleration's 2-norm."""
    rel = xs - x_obs
    pr, pv = rel[:3, 0], rel[3:, 0]
    rn, vn = sp.sqrt(pr.dot(pr)), sp.sqrt(pv.dot(pv))
    r0 = pr / rn
    r_obs = (cwh.stm(n, T) * x_obs)[:3, 0]
    eg = goal - r_obs
    e = eg / sp.sqrt(eg.dot(eg))
    c = r0.dot(e)
    perp = e - c * r0
    pn = sp.sqrt(perp.dot(perp))
    # the fallback plane: the axis with the least |r0_i| (the first on ties); the choices are 0/1
    # values of their own (``selectors``), so that no condition is shared between expressions
    ax = [sp.Abs(r0[i]) for i in range(3)]
    s0, s1, sc = sp.symbols("ko_pick_x ko_pick_y ko_apart", real=True)
    selectors = [(s0, sp.Piecewise((1, sp.And(ax[0] <= ax[1], ax[0] <= ax[2])), (0, True))),
                 (s1, sp.Piecewise((1, ax[1] <= ax[2]), (0, True))),
                 (sc, sp.Piecewise((1, pn > COLLINEAR), (0, True)))]
    w = sp.Matrix([s0, (1 - s0) * s1, (1 - s0) * (1 - s1)])
    alt = w - w.dot(r0) * r0
    alt_n = sp.sqrt(alt.dot(alt))  # at least sqrt(2/3): w is the axis least aligned with r0
    u_perp = sc * perp / sp.Max(pn, COLLINEAR) + (1 - sc) * alt / alt_n
    theta = sp.atan2(pn, c)
    normals = []
    for f in range(window):
        lam = (f + sp.Rational(1, 2)) / J
        normals.append(sp.cos(lam * theta) * r0 + sp.sin(lam * theta) * u_perp)
    t_w = sp.Min(window, J) * h
    F = sp.sqrt(sum(sp.Max(fmax[i], -fmin[i]) ** 2 for i in range(3)))
    D = 1 - 2 * n * t_w - 3 * n ** 2 * t_w ** 2
    v_max = (vn + t_w * F + 3 * n ** 2 * t_w * rn) / sp.Max(D, WINDOW_BOUND)
    rho_max = rn + t_w * v_max
    delta = h ** 2 / 8 * (3 * n ** 2 * rho_max + 2 * n * v_max)
    return {"rel0": rel, "normals": normals, "rhs": radius + delta, "slack": 2 * rho_max + radius,
            "on": sp.Piecewise((1, D >= WINDOW_BOUND), (0, True)), "delta": delta, "selectors": selectors}


def plan_kernel(cfg, precision: str, keepout: bool = False) -> Kernel:
    """``apo_cwh_plan``, or with ``keepout`` ``apo_cwh_plan_keepout`` (the same plan that also keeps out of
    an obstacle's sphere along its first ``cfg.keepout_intervals`` intervals)."""
    nodes, hold, iters = cfg.nodes, cfg.hold_intervals, cfg.iterations
    h_max = max(cfg.horizon_max / nodes, cfg.dt_max * 1.5)  # round(t_go/dt) >= 1: h <= 1.5 dt
    order = series_order(precision, envelope.MEAN_MOTION[1] * h_max)
    pos = envelope.POSITION_M
    args = _args(cfg)
    if keepout:
        args += [Arg("x_obs", (6,), "[m, m/s]", f"the obstacle's relative state [r; v] in LVLH (in free drift), "
                     f"|x_i| <= {pos:g}", "state", bound=envelope.symmetric(pos)),
                 Arg("radius", (), "m", f"the keep-out radius about the obstacle, 0 to {pos:g}", "parameter",
                     bound=(0.0, pos))]
    n = args[0].symbols()[0]
    xs = args[1].matrix()
    goal = args[2].matrix()
    t_go, dt = args[3].symbols()[0], args[4].symbols()[0]
    fmax, fmin = args[5].matrix(), args[6].matrix()
    J, T, h = sp.symbols("plan_J plan_T plan_h", real=True)
    arr = sp.Symbol("plan_arrived", real=True)
    grid = let([(arr, sp.Piecewise((1, t_go < sp.Rational(1, 2) * dt), (0, True))),
                (J, hold * arr + (1 - arr) * sp.Min(nodes, sp.floor(t_go / dt + sp.Rational(1, 2)))),
                (T, hold * dt * arr + (1 - arr) * t_go),
                (h, T / J)], "the grid: J intervals of h, arrival after J h (after arrival: the hold)")
    phi_e, gam_e = interval_response(n, h, order)
    phi_step, phi = let_matrix("plan_phi", phi_e, f"Phi(h) = exp(A h), Taylor series of order {order}")
    gam_step, gam = let_matrix("plan_gam", gam_e, f"Gamma(h) / h, Taylor series of order {order}")
    steps = [grid, phi_step, gam_step]
    ko = {}
    if keepout:
        W = cfg.keepout_intervals
        geo = keepout_geometry(n, xs, goal, args[7].matrix(), args[8].symbols()[0], fmax, fmin, J, T, h, W)
        nrm_step, nrm = let_matrix("ko_a", sp.Matrix([list(a) for a in geo["normals"]]),
                                   f"the rotating hyperplanes' unit normals of the first {W} intervals")
        misc = sp.symbols("ko_rhs ko_slack ko_on", real=True)
        steps += [let(geo["selectors"], "the plane the normals turn in: whether the start and arrival directions are "
                      "apart, else the LVLH axis least aligned with the start's"), nrm_step, let(list(zip(misc, (geo["rhs"], geo["slack"], geo["on"]))),
                                "the least distance along each normal (radius + inter-node margin), the slacks' bound, "
                                "and whether the window is short enough for the margin")]
        ko = dict(keepout_intervals=W, ko_rel0=geo["rel0"], ko_normals=nrm, ko_rhs=sp.Matrix([misc[0]] * W),
                  ko_slack=misc[1], ko_weight=1 / T, ko_on=misc[2])
    xf = sp.Matrix(list(goal) + [0, 0, 0])
    out = [sp.Symbol(f"plan_out_{i}", real=True) for i in range(8)]
    tol = dict(TOLERANCES[precision], **({"mu_floor": KEEPOUT_MU_FLOOR[precision]} if keepout else {}))
    tol["gap_floor"] = 8 * 1.5 * tol["mu_floor"] * 2 * 3 * nodes
    plan = Plan(phi=phi, gamma=gam, x0=xs, xf=xf, h=h, intervals=J, upper=fmax, lower=fmin,
                scale=sp.Matrix([1 / T] * 3 + [1] * 3), nodes=nodes, iterations=iters,
                tol_residual=tol["tol_residual"], tol_gap=tol["tol_gap"], gap_floor=tol["gap_floor"],
                mu_floor=tol["mu_floor"], gap_rounding=4 * nodes * _UNIT_ROUNDOFF[precision],
                regularization=REGULARIZATION[precision], x=tuple(out),
                doc=f"the minimum-fuel plan: {iters} interior-point iterations over {nodes} intervals"
                    + (f", out of the keep-out along the first {cfg.keepout_intervals}" if keepout else ""), **ko)
    outputs = [Arg("f", (3,), "m/s^2", "thrust acceleration of the first interval, LVLH: fly it over the next period",
                   "output"),
               Arg("dv", (2,), "m/s", "the plan's velocity change sum h |u_i| (what the jets deliver), then the "
                   "certified bound on how far it is above the optimum's", "output"),
               Arg("f_next", (3,), "m/s^2", "thrust acceleration of the plan's second interval, LVLH (zero with one "
                   "interval left): what to fly next period if the next plan is refused", "output")]
    witnesses = {"feasible": {"n": 0.0011, "x": [500.0, -300.0, 100.0, 0.5, -0.2, 0.1], "goal": [0.0, 0.0, 0.0],
                              "t_go": 300.0, "dt": 1.0, "f_max": [1.0, 1.0, 1.0], "f_min": [-1.0, -1.0, -1.0]},
                 "no_thrust": {"f_max": [0.0, 0.0, 0.0], "f_min": [0.0, 0.0, 0.0]}}
    if keepout:
        # an obstacle 130 m along the way in, its keep-out 100 m: the rows bind (a plan around it)
        witnesses["feasible"].update(x_obs=[390.0, -234.0, 78.0, 0.0, 0.0, 0.0], radius=100.0)
    name = "cwh_plan_keepout" if keepout else "cwh_plan"
    equations = ("A-6", "x(T) = Phi(h)^J x + sum_k Phi(h)^k Gamma(h) u_(J-1-k)", "min sum h |u_i| (docs/planner.md)")
    notes = (f"Fixed cost: {iters} iterations over {nodes} intervals whatever the inputs; the status says whether "
             "the plan is certified (terminal residual and duality gap within the tolerances).",
             "On APO_NO_PLAN the outputs are zero: the safe hold is to coast (free drift) and plan again "
             "next period.")
    if keepout:
        equations += ("a_f . rho(t) >= radius on the first intervals (rotating hyperplanes, docs/planner.md)",)
        notes += (f"Keep-out: along the plan's first {cfg.keepout_intervals} intervals the planned path stays outside "
                  "the radius about the obstacle (in free drift) at every instant, the rest of the plan is not "
                  "constrained; re-planned every period, the path flown is the first interval of each plan.",)
    return Kernel(
        name=name,
        family="plan_cwh",
        summary="Re-planner: bounded-thrust minimum-fuel plan to the goal at rest at a fixed arrival time"
                + (", out of an obstacle's keep-out sphere." if keepout else "."),
        inputs=args,
        outputs=outputs,
        steps=steps + [plan],
        results={"f": sp.Matrix(out[:3]), "dv": sp.Matrix(out[3:5]), "f_next": sp.Matrix(out[5:8])},
        equations=equations,
        generation_parameters={"nodes": nodes, "hold_intervals": hold, "iterations": iters,
                               "horizon_max_s": cfg.horizon_max, "dt_max_s": cfg.dt_max, "series_order": order,
                               "tolerances": dict(tol),
                               **({"keepout_intervals": cfg.keepout_intervals} if keepout else {})},
        notes=notes,
        result_check=True,
        # a feasible plan (the random draws over the envelope rarely are) and one without thrust
        witnesses=witnesses,
    )
