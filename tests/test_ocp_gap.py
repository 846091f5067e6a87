"""CWH optimal control (apogen.harness.ocp.cwh) and the optimality-gap table (apogen.harness.ocp.gap)
against independent facts: the backward Riccati integration, the two-burn transfer of the
campaign runner, a linear-programming solver, the double-integrator minimum time."""
import numpy as np
import pytest

from apogen.harness.ocp import cwh

N_MC = 0.0012
X0 = np.array([300.0, -200.0, 150.0, 0.3, -0.2, 0.1])  # m, m/s


def test_closed_form_zoh_matches_expm():
    """The min-time transcription's closed-form Phi, Gamma equal scipy expm of [[A, B], [0, 0]] h,
    also for n h -> 0 where 1 - cos and x - sin x would lose their digits."""
    for n, h in ((N_MC, 1.0), (N_MC, 40.0), (1e-7, 5.0), (0.00108, 0.05), (0.002, 900.0)):
        P, G = cwh.zoh(n, h)
        P2, G2 = cwh.zoh_closed_form(n, h)
        assert np.abs(P - P2).max() <= 1e-13 * np.abs(P).max()
        assert np.abs(G - G2).max() <= 1e-13 * np.abs(G).max()


def test_unbounded_lq_nlp_equals_the_backward_riccati_cost():
    """The NLP's dynamics and running cost are exact on each held interval (expm, Van Loan), so
    its only error is the piecewise-constant control: J_N - J* = C h^2 + O(h^3) >= 0. So the gap
    must be positive, quarter when N doubles, and the Richardson value (4 J_2N - J_N) / 3 must
    equal 1/2 x0' S(0) x0 (S by DOP853 on the DRE (4-15), rtol 1e-12) to the O(h^3) remainder,
    which is below 5e-4 relative here (h = 5 s against closed-loop time constants of ~10 s)."""
    Q = np.diag([1e-4] * 3 + [1e-2] * 3)
    R = np.eye(3)
    Sf = np.diag([1e-2] * 3 + [1.0] * 3)
    T = 200.0
    J_star = cwh.riccati_cost(X0, N_MC, T, Q, R, Sf)
    J20 = cwh.lq(X0, N_MC, T, Q, R, Sf, N=20, check=False)
    J40 = cwh.lq(X0, N_MC, T, Q, R, Sf, N=40, check=False)
    assert J20.ok and J40.ok
    g20, g40 = J20.value - J_star, J40.value - J_star
    assert g20 > 0 and g40 > 0, (J20.value, J40.value, J_star)
    assert 3.5 <= g20 / g40 <= 4.5, g20 / g40
    rich = (4 * J40.value - J20.value) / 3
    assert abs(rich - J_star) <= 5e-4 * J_star, (rich, J_star)


@pytest.fixture(scope="module")
def short_transfer():
    """min effort over T = 100 s (n T = 0.12: CWH close to the double integrator) at three bounds."""
    from apogen.harness.campaign.runner import two_burn_cost

    T = 100.0
    tb = two_burn_cost(cwh.cwh_A(N_MC), T, X0[:3], X0[3:], np.zeros(3))
    sols = {(f, N): cwh.min_effort(X0, N_MC, T, f, N, check=(f == 1.0))
            for f, N in ((1.0, 50), (3.0, 50), (100.0, 50), (100.0, 100))}
    return tb, sols


def test_two_burn_bounds_the_bounded_optimum_from_below_in_the_cwh_limit(short_transfer):
    """For the double integrator the L1-optimal impulsive transfer is the two-burn at t = 0 and T
    (the primer vector is linear in t); bounded thrust can only cost more. With n T = 0.12 the
    bounded optimum must be at or above the two-burn cost (the runner's expm TPBVP) and fall
    toward it as f_max grows. On the grid the limit is two burns each spread over one interval
    h = T/N: for the double integrator 2d/(T - h) against 2d/T, a relative excess 1/(N - 1);
    so at f_max = 100 m/s^2 the excess must be positive, below 1.5/N and halve when N doubles."""
    tb, s = short_transfer
    assert all(v.ok for v in s.values())
    e1, e3, e100, e100f = (s[k].value for k in ((1.0, 50), (3.0, 50), (100.0, 50), (100.0, 100)))
    assert e1 >= e3 >= e100 >= tb, (e1, e3, e100, tb)
    assert e1 > 1.01 * tb  # the 1 m/s^2 bound costs something over 100 s
    x50, x100 = e100 / tb - 1, e100f / tb - 1
    assert 0 < x50 <= 1.5 / 50 and 0 < x100 <= 1.5 / 100, (x50, x100)
    assert 1.6 <= x50 / x100 <= 2.4, x50 / x100


def test_min_effort_is_the_lp_of_its_transcription(short_transfer):
    """IPOPT's optimum equals scipy's HiGHS on the same linear programme (same Phi, Gamma from
    expm), and the control flown through DOP853 meets the target."""
    from scipy.optimize import linprog

    _, s = short_transfer
    sol = s[(1.0, 50)]
    N, T, f = 50, 100.0, 1.0
    h = T / N
    Phi, Gam = cwh.zoh(N_MC, h)
    # x_N = Phi^N x0 + sum_k Phi^(N-1-k) Gam u_k = 0 with u = up - um, 0 <= up, um <= f
    M = np.zeros((6, 3 * N))
    P = np.eye(6)
    for k in reversed(range(N)):
        M[:, 3 * k:3 * k + 3] = P @ Gam
        P = P @ Phi
    b = -np.linalg.matrix_power(Phi, N) @ X0
    res = linprog(np.full(6 * N, h), A_eq=np.hstack([M, -M]), b_eq=b, bounds=[(0, f)] * (6 * N), method="highs")
    assert res.status == 0
    assert abs(sol.value - res.fun) <= 1e-6 * res.fun, (sol.value, res.fun)
    assert sol.extra["miss_position_m"] <= 1e-6 and sol.extra["miss_velocity_m_s"] <= 1e-8, sol.extra


def test_min_time_with_tiny_n_is_the_double_integrator_time():
    """Rest to rest, n = 1e-7 rad/s: each axis is a double integrator, T* = 2 sqrt(d / f_max) of
    the largest offset (34.641 s for 300 m at 1 m/s^2); with N even the switch falls on a node,
    so the transcription is exact up to IPOPT's tolerance and the CWH terms (n^2 T^2 ~ 1e-11)."""
    x0 = np.array([300.0, -200.0, 100.0, 0.0, 0.0, 0.0])
    s = cwh.min_time(x0, 1e-7, 1.0, 40)
    T_di = 2 * np.sqrt(300.0 / 1.0)
    assert s.ok
    assert abs(s.T - T_di) <= 1e-5 * T_di, (s.T, T_di)
    assert s.extra["miss_position_m"] <= 1e-5


def test_min_time_control_is_bang_bang_on_the_transcription():
    """The Table 4-1 state on CWH: the time-critical axis (the one with the largest
    double-integrator time, here z) is at +-f_max on every interval but the one where it switches,
    with a single switch; every control is within the bound. (The other axes are not time-critical:
    their control is not unique and IPOPT returns an interior one.)"""
    x0, n = cwh.table_4_1_state()
    s = cwh.min_time(x0, n, cwh.F_MAX, 50, check=False)
    assert s.ok
    assert np.all(np.abs(s.u) <= cwh.F_MAX * (1 + 1e-7))
    times = [cwh.di_min_time(x0[i], x0[3 + i], cwh.F_MAX) for i in range(3)]
    ax = int(np.argmax(times))
    u = s.u[:, ax]
    at = np.abs(np.abs(u) - cwh.F_MAX) <= 1e-6
    assert (~at).sum() <= 1, u
    signs = np.sign(u[at])
    assert int(np.count_nonzero(np.diff(signs))) == 1, signs
    # the min time itself: the double-integrator time of that axis within the CWH effect (n T)^2
    assert abs(s.T - times[ax]) <= 0.01 * times[ax], (s.T, times[ax])


def test_lq_law_flight_is_the_sampled_closed_loop():
    """gap.fly_lq against a direct propagation of the same clipped law, and the settling rule."""
    from apogen.harness.ocp import gap

    K = np.zeros((3, 6))
    K[:, :3], K[:, 3:] = 1e-4 * np.eye(3), 2e-2 * np.eye(3)
    r = gap.fly_lq([X0], N_MC, 1.0, 3000.0, K)[0]
    Phi, Gam = cwh.zoh(N_MC, 1.0)
    x, eff = X0.copy(), 0.0
    for k in range(3001):
        if np.linalg.norm(x[:3]) <= 10.0:
            break
        u = np.clip(-K @ x, -1.0, 1.0)
        eff += np.abs(u).sum()
        x = Phi @ x + Gam @ u
    assert r["settled"] and r["time"] == float(k)
    assert abs(r["effort"] - eff) <= 1e-9 * eff
    # at rest (1 m, 1 cm/s) from the instant after the last one off rest, to the end of the run
    x, eff, last_off, eff_rest = X0.copy(), 0.0, -1, 0.0
    for k in range(3001):
        off = np.linalg.norm(x[:3]) > 1.0 or np.linalg.norm(x[3:]) > 0.01
        u = np.clip(-K @ x, -1.0, 1.0)
        if k < 3000:
            eff += np.abs(u).sum()
        if off:
            last_off, eff_rest = k, eff
        x = Phi @ x + Gam @ u
    assert 0 < last_off < 3000 and r["at_rest"] and r["time_at_rest"] == float(last_off + 1)
    assert abs(r["effort_at_rest"] - eff_rest) <= 1e-9 * eff_rest
    short = gap.fly_lq([X0], N_MC, 1.0, float(last_off), K)[0]  # ends off rest: never at rest for good
    assert short["settled"] and not short["at_rest"] and short["time_at_rest"] is None


def test_rest_index():
    from apogen.harness.ocp import gap

    x = np.array([[5.0, 0, 0], [0.5, 0, 0], [2.0, 0, 0], [0.1, 0, 0], [0.0, 0, 0]])
    v = np.zeros((5, 3))
    assert gap.rest_index(x, v) == 3
    v[4, 1] = 0.02
    assert gap.rest_index(x, v) is None
    v[4, 1] = 0.0
    after = v.copy()
    after[3, 2] = -0.011  # an impulse at instant 3 leaves it moving
    assert gap.rest_index(x, v, after) == 4


@pytest.mark.slow
@pytest.mark.timeout(600)  # the planner row's generation (its golden vectors in mpmath) when the run's cache lacks it
def test_gap_quick_table_and_histogram(tmp_path):
    from apogen.harness.ocp import gap

    g = gap.gap(quick=True)
    keys = {"case", "method", "effort", "time", "optimal_effort", "optimal_time", "plan_cost_s"}
    assert all(keys <= set(r) for r in g["rows"])
    assert {r["method"] for r in g["rows"]} == set(gap.METHODS)
    cases = {r["case"] for r in g["rows"]}
    assert {"table_4_1", "table_5_1", "table_6_1"} <= cases and len(cases) == 5
    for r in g["rows"]:
        if r["optimal_effort"] is not None and r["method"] not in gap.IMPULSIVE:
            # a bounded-thrust law cannot spend less than the bounded optimum over its own time
            # (the optimum must also stop, the law only enter the 10 m ball: allow that residual)
            assert r["effort"] >= r["optimal_effort"] - (r.get("residual_speed_m_s") or 0.0) * 3 - 1e-6, r
        if r["method"] == "two_burn":
            assert r["miss_position_m"] <= 1e-6, r
        if r["method"] == "planner":
            # the same control class as the 1 s grid's LP optimum at rest over its arrival time: never below it
            assert r["at_rest"] and r["optimal_effort_grid_1s"] - 1e-6 <= r["effort"] <= 1.05 * r["optimal_effort_grid_1s"]
        if r["at_rest"] and r["method"] in ("apf", "aapf_ttg", "lq"):
            assert r["time_at_rest"] >= r["time"] and r["effort_at_rest"] >= r["effort"] - 1e-12, r
    assert set(g["summary"]) == set(gap.METHODS)
    gap.histogram(g).savefig(tmp_path / "gap.png")
    assert (tmp_path / "gap.png").stat().st_size > 1000


@pytest.mark.slow
def test_table_4_1_cwh_quick():
    out = cwh.table_4_1_cwh(quick=True)
    assert out["min_time"]["solver_status"] == "Solve_Succeeded"
    # CWH with the LVLH-axis bound: the z offset (532 m) sets T = 2 sqrt(532 / 1) = 46.1 s
    assert abs(out["min_time"]["value"] - 2 * np.sqrt(out["x0_lvlh"][2])) <= 0.01 * out["min_time"]["value"]
    assert out["min_effort_500s"]["miss"]["miss_position_m"] <= 1e-5
    assert out["lq_500s_bounded"]["value"] >= out["lq_500s_unbounded_riccati"]


@pytest.mark.slow
def test_the_default_lq_gain_is_the_riccati_gain_of_the_canonical_problem(lib):
    """The 4.3.3 weights (the rendezvous_si instance's printed numbers) read in canonical units: the
    default generated apo_lq_rendezvous_gain, made with the converted SI weights, equals the gain of
    the problem posed in canonical units (state r/DU, v TU/DU, control u TU^2/DU, time t/TU), its
    Riccati equation integrated backward by DOP853 there, and mapped back to SI:
    K_SI = (DU/TU^2) K_can diag(I/DU, I TU/DU)."""
    from scipy.integrate import solve_ivp

    from apogen.config import DEFAULT_LTI_LQ
    from apogen.harness.check.reference import cwh_matrix
    from apogen.harness.ocp import gap
    from apogen.harness.ocp.rendezvous import lq_units

    base = next(x for x in DEFAULT_LTI_LQ if x.name == "rendezvous_si")
    L, tu = lq_units("canonical")
    A = cwh_matrix(base.n * tu)
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    Q, R, Sf = np.diag(base.q), np.diag(base.r), np.diag(base.sf)
    Ri = np.linalg.inv(R)

    def dre(_s, y):
        S = y.reshape(6, 6)
        return -(A.T @ S + S @ A - S @ B @ Ri @ B.T @ S + Q).ravel()

    S0 = solve_ivp(dre, (base.tf / tu, 0.0), Sf.ravel(), method="DOP853", rtol=1e-12, atol=1e-14).y[:, -1]
    K_can = Ri @ B.T @ S0.reshape(6, 6)
    K_ref = (L / tu ** 2) * K_can @ np.diag([1 / L] * 3 + [tu / L] * 3)
    K = gap.lq_gain(lib, base.tf)
    assert np.abs(K - K_ref).max() <= 1e-8 * np.abs(K_ref).max(), (K, K_ref)
