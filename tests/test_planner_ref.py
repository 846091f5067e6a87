"""The re-planner's reference (apogen.harness.check.planner_ref) and its linear closed loop
(apogen.harness.ocp.planner_loop), each against an independent computation: DOP853 integration
of the plans, closed forms of the double integrator's rest-to-rest minimum fuel (the CWH model as
n -> 0), and planners built to be wrong in one known way.

The slow tier validates a planner on 1000 sampled states and flies the 103 gap cases: the
generated ``apo_cwh_plan`` when the generation has it (skipped otherwise), and ``ipm_test_double``,
a NumPy interior-point solver of the same LP written here only as a test double of a planner
(it shows that the validation passes a correct iterative solver that reports non-zero gaps).
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from apogen.harness.check import planner_ref as pr
from apogen.harness.check.reference import cwh_matrix
from apogen.harness.ocp import planner_loop as pl

N_TINY = 1e-12   # rad/s: the CWH model is the double integrator to ~1e-9 m over these times


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    """Tiny matrices: more BLAS threads would only spin (expm is 50 times slower with them on a
    loaded machine)."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        yield


def _dop853_arrival(n, x, u, h):
    """The state [m, m/s] after the held accelerations u (J, 3) m/s^2, h s each, by DOP853."""
    A = cwh_matrix(n)
    x = np.asarray(x, float).copy()
    for uk in u:
        x = solve_ivp(lambda _, y: A @ y + np.concatenate([np.zeros(3), uk]), (0.0, h), x, method="DOP853",
                      rtol=1e-12, atol=1e-12).y[:, -1]
    return x


def _di_min_fuel(D, a, J, h):
    """Min sum h |u_k| of the double integrator from rest at D [m] to rest at 0 in J held
    intervals of h [s], |u_k| <= a [m/s^2]. Interval k moves the arrival position by
    u_k h^2 (J - k - 1/2), so a pair (k, J-1-k) of opposite thrusts w moves it by w h^2 (J-1-2k):
    the optimum fills the outermost pairs first (m full pairs, then a fraction theta of the next)."""
    L = D / (a * h * h)
    if L > (J // 2) * ((J + 1) // 2):
        return None
    m = 0
    while (m + 1) * (J - m - 1) <= L and m + 1 <= J // 2:
        m += 1
    theta = (L - m * (J - m)) / (J - 1 - 2 * m) if J - 1 - 2 * m > 0 else 0.0
    return 2 * a * h * (m + theta)


# -- the grid --------------------------------------------------------------------------------------
@pytest.mark.parametrize("t_go, dt, expect", [
    (4.0, 1.0, (4, 1.0)),             # the horizon shrinks to the arrival: 4 periods
    (1.0, 1.0, (1, 1.0)),             # the last period: one interval
    (0.4, 1.0, (10, 1.0)),            # arrived (below dt / 2): the hold, hold_intervals periods
    (-3.0, 1.0, (10, 1.0)),           # after the arrival: the same hold grid
    (64.0, 1.0, (64, 1.0)),           # exactly J dt
    (12.5, 1.0, (13, 12.5 / 13)),     # round half away from zero, as C's round
    (2000.0, 1.0, (64, 2000.0 / 64)),
    (30.0, 2.0, (15, 2.0)),
])
def test_grid(t_go, dt, expect):
    J, h = pr.grid(t_go, dt)
    assert J == expect[0] and h == pytest.approx(expect[1], rel=1e-15)


# -- the reference against independent computations ----------------------------------------------
@pytest.mark.parametrize("t_go, goal", [(150.0, (10.0, 20.0, -5.0)), (6.0, (0.0, 0.0, 0.0))])
def test_reference_plan_reaches_goal_dop853(t_go, goal):
    """The reference plan, flown by DOP853 on the CWH equations, arrives at the goal at rest at
    J h (150 s: 64 intervals of 2.34 s; 6 s: 6 intervals of 1 s), within its
    bounds, and its cost agrees with HiGHS's certified lower bound."""
    n = 0.0011
    # z has no negative thrust (a failed jet): it is moving towards the goal and only brakes
    x = np.array([300.0, -200.0, 100.0, 0.2, -0.1, -1.5]) if t_go > 100 else np.array([1.0, -0.5, 0, 0, 0.05, 0])
    f_max, f_min = np.array([0.3, 0.2, 0.25]), np.array([-0.3, -0.15, 0.0])
    ref = pr.reference(n, x, goal, t_go, 1.0, f_max, f_min)
    assert ref["feasible"]
    J, h = ref["J_act"], ref["h"]
    assert J * h == pytest.approx(t_go, rel=1e-14)
    xf = _dop853_arrival(n, x, ref["u"], h)
    scale = max(1.0, float(np.abs(x[:3]).max()))
    assert np.abs(xf[:3] - np.asarray(goal)).max() < 1e-8 * scale
    assert np.abs(xf[3:]).max() < 1e-9 * scale
    assert np.all(ref["u"] <= f_max + 1e-12) and np.all(ref["u"] >= f_min - 1e-12)
    assert ref["dv"] == pytest.approx(h * np.abs(ref["u"]).sum(), rel=1e-14)
    assert ref["dv_lower"] <= ref["dv"] + 1e-12 and ref["dv"] - ref["dv_lower"] < 1e-9 * ref["dv"]
    # the residual function is the arrival state's error
    assert np.abs(ref["residual"](ref["u"])).max() < 1e-8 * scale


@pytest.mark.parametrize("t_go, dt", [(60.0, 1.0), (100.0, 1.0), (90.0, 2.0)])
def test_reference_double_integrator_closed_form(t_go, dt):
    """n -> 0, rest to rest along x over D = 300 m, |u_i| <= 0.5 m/s^2: the optimum, the least
    bound scale (bang-bang over the whole time) and the unique first thrust (full, towards the
    goal) match the closed forms."""
    D, a = 300.0, 0.5
    x = np.array([D, 0, 0, 0, 0, 0.0])
    b = np.full(3, a)
    ref = pr.reference(N_TINY, x, np.zeros(3), t_go, dt, b, -b, bound_scale=True)
    J, h = ref["J_act"], ref["h"]
    assert ref["dv"] == pytest.approx(_di_min_fuel(D, a, J, h), rel=1e-9)
    a_star = D / (h * h * (J // 2) * ((J + 1) // 2))
    assert ref["bound_scale"] == pytest.approx(a_star / a, rel=1e-8)
    np.testing.assert_allclose(ref["u0"], [-a, 0, 0], atol=1e-9)
    rg = pr.u0_range(ref, ref["dv"] * (1 + 1e-12))
    np.testing.assert_allclose(rg[:, 0], [-a, 0, 0], atol=1e-6)
    np.testing.assert_allclose(rg[:, 1], [-a, 0, 0], atol=1e-6)


def test_reference_infeasible():
    """300 m in 20 s at 0.5 m/s^2 needs a = 4 D / T^2 = 3 m/s^2: infeasible, bound scale 6."""
    b = np.full(3, 0.5)
    ref = pr.reference(N_TINY, [300.0, 0, 0, 0, 0, 0], np.zeros(3), 20.0, 2.0, b, -b, bound_scale=True)
    assert not ref["feasible"] and ref["dv"] is None
    assert ref["bound_scale"] == pytest.approx(6.0, rel=1e-8)


def test_sample_states_cover_the_envelope():
    s = pr.sample_states(64, seed=5)
    again = pr.sample_states(64, seed=5)
    assert all(np.array_equal(a["x"], b["x"]) and a["t_go"] == b["t_go"] for a, b in zip(s, again))
    kinds = {x["kind"] for x in s}
    assert kinds == {"random", "timed", "short", "nodes", "goal", "failed_jet", "on_plan", "infeasible"}
    assert any(x["t_go"] < 10 * x["dt"] for x in s) and any(x["t_go"] == 64 * x["dt"] for x in s)
    assert any(np.any(x["goal"] != 0) for x in s)
    assert any(np.any(x["f_max"] == 0) or np.any(x["f_min"] == 0) for x in s)
    for x in s:
        assert np.all(x["f_min"] <= 0) and np.all(x["f_max"] >= 0)
        assert 0.0008 <= x["n"] <= 0.0015 and np.linalg.norm(x["x"][:3]) <= 2000.0


# -- validate catches planners that are wrong in one known way ----------------------------------------
@pytest.fixture(scope="module")
def exact():
    """Sampled states, an exact planner (the reference's first thrust, cost and a zero gap) and its
    validation on them, without and with the u_0 check (on the first 10)."""
    states = pr.sample_states(24, seed=11)
    table = {}
    for s in states:
        r = pr.reference(s["n"], s["x"], s["goal"], s["t_go"], s["dt"], s["f_max"], s["f_min"])
        table[(s["n"], s["t_go"])] = (0, r["u0"], r["dv"], 0.0) if r["feasible"] else (1, np.zeros(3), 0.0, 0.0)
    def plan(n, x, goal, t_go, dt, f_max, f_min):
        return table[(n, t_go)]

    return states, plan, {u0: pr.validate(plan, states=states[:10] if u0 else states, check_u0=u0)
                          for u0 in (False, True)}


def _mutant(plan, change):
    def fn(*a):
        st, f, dv, gap = plan(*a)
        return change(st, np.array(f, float), dv, gap, a)
    return fn


@pytest.mark.parametrize("name, change, reason", [
    ("hidden suboptimality", lambda st, f, dv, gap, a: (st, f, dv * 1.001, gap), "understates"),
    ("below the optimum", lambda st, f, dv, gap, a: (st, f, dv * 0.999, gap), "below the optimum"),
    ("thrust beyond the bound", lambda st, f, dv, gap, a: (st, f + (st == 0) * (a[5] - a[6]) * 1e-3, dv, gap),
     "outside"),
    ("claims infeasible plans", lambda st, f, dv, gap, a: (0, f, dv, gap), "infeasible problem"),
    ("refuses without coasting", lambda st, f, dv, gap, a: (st, f + (st != 0) * 0.1, dv, gap), "non-zero outputs"),
    ("first thrust off the optimal face", lambda st, f, dv, gap, a: (st, 0.5 * f, dv, gap), "u_0 range"),
])
def test_validate_catches(exact, name, change, reason):
    states, plan, honest = exact
    u0 = name.startswith("first")
    states = states[:10] if u0 else states    # the u_0 check costs 6 LPs a state
    honest = honest[u0]
    assert honest["ok"], honest["failures"][:2]
    assert honest["feasible"] >= (3 if u0 else 12) and honest["states"] - honest["feasible"] >= (1 if u0 else 3)
    bad = pr.validate(_mutant(plan, change), states=states, check_u0=u0)
    assert not bad["ok"], name
    assert any(reason in w for f in bad["failures"] for w in f["why"]), bad["failures"][:2]


# -- the closed loop ---------------------------------------------------------------------------------
def _dt_grid_mpc(n, x, goal, t_go, dt, f_max, f_min):
    """The exact shrinking-horizon MPC on the dt grid (HiGHS each period); at rest after arrival."""
    J = round(t_go / dt)
    if J < 1:
        return 0, np.zeros(3), 0.0, 0.0
    r = pr.reference(n, x, goal, J * dt, dt, f_max, f_min, nodes=J, hold_intervals=1)
    return (0, r["u0"], r["dv"], 0.0) if r["feasible"] else (1, np.zeros(3), 0.0, 0.0)


def test_loop_exact_mpc_flies_the_optimum():
    """The exact MPC on the dt grid flies exactly the optimum at rest (each re-plan's optimum is
    the previous plan's tail), so fly_cases must give ratio 1 and no miss; the arrival time is
    2.06 times the least number of periods, which for the double integrator (n -> 0, 300 m,
    1 m/s^2) is 35 (17 x 18 >= 300 > 17 x 17)."""
    assert pl.min_periods(N_TINY, np.array([300.0, 0, 0, 0, 0, 0]), 1.0, 1.0) == 35
    case = {"case": "c", "x0": np.array([120.0, -80.0, 40.0, 0.5, 0.3, -0.2]), "n": 0.0012}
    res = pl.fly_cases(_dt_grid_mpc, [case], hold_s=3.0)
    r = res["rows"][0]
    assert r["T_s"] == math.ceil(2.06 * r["T_min_s"] - 1e-9)
    assert r["ratio"] == pytest.approx(1.0, abs=1e-9)
    assert r["miss_position_m"] < 1e-6 and r["miss_speed_m_s"] < 1e-8
    assert r["settled"] and r["refused"] == 0
    assert res["summary"]["unsettled"] == [] and res["summary"]["max_ratio"] == pytest.approx(1.0, abs=1e-9)


def test_loop_propagation_and_coast():
    """A planner that always refuses coasts: the arrival state is free drift (expm of A T, an
    independent route), no effort, every call counted; a replayed optimal plan arrives at rest
    (its state checked with DOP853)."""
    n, x0, T = 0.0012, np.array([50.0, 30.0, -20.0, 0.1, -0.05, 0.02]), 30.0
    r = pl.fly(lambda *a: (2, np.zeros(3), 0.0, 0.0), x0, n, T, hold_s=2.0)
    drift = expm(cwh_matrix(n) * T) @ x0
    assert r["effort_m_s"] == 0.0 and r["refused"] == 32 and r["refused_before_arrival"] == 30
    assert r["miss_position_m"] == pytest.approx(np.linalg.norm(drift[:3]), rel=1e-12)
    assert not r["settled"]
    opt = pl.optimum(n, x0, T)
    u = opt["u"]

    def replay(n_, x, goal, t_go, *a):
        return 0, u[int(round(T - t_go))] if t_go > 0.5 else np.zeros(3), 0.0, 0.0

    r = pl.fly(replay, x0, n, T, hold_s=2.0)
    assert r["effort_m_s"] == pytest.approx(opt["dv"], rel=1e-12)
    assert np.abs(_dop853_arrival(n, x0, u, 1.0)).max() < 1e-8
    assert r["miss_position_m"] < 1e-8 and r["settled"] and r["settle_time_s"] <= T


# -- the slow tier: 1000 states and the 103 gap cases --------------------------------------------------
def ipm_test_double(n, x, goal, t_go, dt, f_max, f_min, nodes=64, hold_intervals=10, K=30, res_tol=1e-6,
                    gap_tol=1e-6):
    """TEST DOUBLE of a planner: the LP in u = p - q solved by Mehrotra's predictor-corrector
    interior-point method in K fixed iterations (normal equations in the 6 equality multipliers),
    the gap certified by the Lagrangian bound of the multipliers; status 3 and zero outputs
    unless the arrival residual (row-scaled) and the gap are within tolerance."""
    J, h = pr.grid(t_go, dt, nodes, hold_intervals)
    M = np.zeros((9, 9))
    M[:6, :6] = cwh_matrix(n) * h
    M[3:6, 6:] = np.eye(3) * h
    E = expm(M)
    Ph, Gh = E[:6, :6], E[:6, 6:]
    P, G = np.eye(6), np.zeros((6, 3 * J))
    for k in range(J - 1, -1, -1):
        G[:, 3 * k:3 * k + 3] = P @ Gh / h     # per unit dv = u h
        P = Ph @ P
    d = np.concatenate([goal, np.zeros(3)]) - P @ x
    sc = 1.0 / np.abs(G).max(axis=1)
    Gs, ds = G * sc[:, None], d * sc
    m = 3 * J
    ub = np.concatenate([np.tile(f_max, J) * h, np.tile(-np.asarray(f_min), J) * h])
    Af, c = np.hstack([Gs, -Gs]), np.ones(2 * m)
    on = ub > 0                              # a failed side (bound 0) is held at 0
    A, u_b = Af[:, on], ub[on]
    xx, s, zz, w, y = 0.5 * u_b, 0.5 * u_b, np.full(on.sum(), 2.0), np.ones(on.sum()), np.zeros(6)
    coast = (3, np.zeros(3), 0.0, 0.0)
    mu0 = (xx @ zz + s @ w) / (2 * len(u_b))

    def step(v, dv):
        neg = dv < 0
        return min(1.0, np.min(-v[neg] / dv[neg])) if np.any(neg) else 1.0

    for _ in range(K):
        rp, ru, rd = ds - A @ xx, u_b - xx - s, c[on] - A.T @ y - zz + w
        mu = (xx @ zz + s @ w) / (2 * len(u_b))
        D = 1.0 / (zz / xx + w / s)
        H0 = (A * D) @ A.T
        H = H0 + 1e-13 * np.abs(np.diag(H0)).max() * np.eye(6)
        try:
            Lc = np.linalg.cholesky(H)
        except np.linalg.LinAlgError:
            return coast

        def direction(rxz, rsw):
            rsw = rsw - w * ru
            t = rxz / xx - rsw / s - rd
            r = rp - A @ (D * t)
            dy = np.linalg.solve(Lc.T, np.linalg.solve(Lc, r))
            for _ in range(2):                # refinement against the unregularised matrix
                dy = dy + np.linalg.solve(Lc.T, np.linalg.solve(Lc, r - H0 @ dy))
            dx = D * (A.T @ dy + t)
            return dx, dy, (rxz - zz * dx) / xx, (rsw + w * dx) / s

        dx, dy, dz, dw = direction(-xx * zz, -s * w)
        ap, ad = min(step(xx, dx), step(s, ru - dx)), min(step(zz, dz), step(w, dw))
        mua = ((xx + ap * dx) @ (zz + ad * dz) + (s + ap * (ru - dx)) @ (w + ad * dw)) / (2 * len(u_b))
        tgt = max((mua / mu) ** 3 * mu, 1e-13 * mu0)
        dx, dy, dz, dw = direction(tgt - xx * zz - dx * dz, tgt - s * w - (ru - dx) * dw)
        ap, ad = 0.99 * min(step(xx, dx), step(s, ru - dx)), 0.99 * min(step(zz, dz), step(w, dw))
        xx, s, y, zz, w = xx + ap * dx, s + ap * (ru - dx), y + ad * dy, zz + ad * dz, w + ad * dw
    full = np.zeros(2 * m)
    full[on] = xx
    dvk = full[:m] - full[m:]
    cost = float(np.abs(dvk).sum())
    gap = max(cost - pr.lower_bound(c, Af, ds, ub, y), 0.0)
    if np.abs(Gs @ dvk - ds).max() > res_tol * max(1.0, np.abs(ds).max()) or gap > gap_tol * max(cost, 1e-3):
        return coast
    return 0, dvk[:3] / h, cost, gap


@pytest.mark.slow
def test_validate_ipm_test_double():
    """The validation passes a correct iterative planner on 1000 states (about 10 s)."""
    r = pr.validate(ipm_test_double, count=1000, seed=1)
    assert r["ok"], r["failures"][:3]
    assert r["feasible"] >= 600 and r["states"] - r["feasible"] >= 150
    assert r["status_ok_feasible"] >= 0.99 * r["feasible"]


def _planner_library(precision: str):
    import apogen
    from apogen.config import from_dict
    from apogen.harness.build.laws import library

    cfg = from_dict({"planner": {"enabled": True}}).with_precision(precision)
    return library(str(apogen.cached_generation(cfg, ["plan_cwh"])))


@pytest.fixture(scope="module")
def planner_c():
    """The generated apo_cwh_plan (double), generated once into the user's cache."""
    return _planner_library("double").functions["cwh_plan"]


@pytest.mark.slow
@pytest.mark.timeout(1200)  # the planner's generation when the run's cache lacks it
def test_generated_planner_validates(planner_c):
    r = pr.validate(planner_c, count=1000, seed=2)
    assert r["ok"], r["failures"][:3]
    assert r["status_ok_feasible"] >= 0.98 * r["feasible"]


@pytest.mark.slow
@pytest.mark.timeout(1200)  # the planner's generation when the run's cache lacks it
def test_generated_planner_closed_loop(planner_c):
    """On the 103 gap cases at 2.06 times the minimum time, flown as the plant's guidance flies it
    (0.9 thrust margin, the full bound and the previous plan's next interval as fallbacks): every
    case at rest on arrival, within 1.1 % of the optimum at rest with the full bound, never below it
    (a loop that arrives at rest cannot beat it)."""
    s = pl.fly_cases(pl.LawPlanFn(planner_c, 0.9))["summary"]
    assert s["unsettled"] == [] and s["max_ratio"] <= 1.011 and s["min_ratio"] >= 1.0 - 1e-6, s


@pytest.mark.slow
@pytest.mark.timeout(1200)  # the planner's generation when the run's cache lacks it
def test_generated_planner_validates_float():
    """The float build against the same double-precision optimum, at float's tolerances: the
    inputs round to float, the plan's gap is certified at 1e-2 and its terminal residual at 2e-3,
    which lets a plan that misses the arrival that much cost up to about 1.3 % less (seed 3: one
    failed-jet state of 1000): the velocity change is checked to 2e-2."""
    fn = _planner_library("float").functions["cwh_plan"]
    r = pr.validate(fn, count=1000, seed=3, rtol=2e-2, atol=5e-3, gap_rtol=1e-2, bound_tol=1e-6, boundary_tol=1e-2)
    assert r["ok"], r["failures"][:3]
    assert r["status_ok_feasible"] >= 0.95 * r["feasible"]
