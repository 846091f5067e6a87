"""The keep-out variant of the re-planner's reference (apogen.harness.check.planner_ref): its rows
against the plans' motion integrated by DOP853 (``keepout_clearance``, itself against the closed form
of a straight coast), its optimum against the plain reference, and its normals against the geometry
computed here from expm.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm
from scipy.optimize import linprog

from apogen.harness.check import planner_ref as pr
from apogen.harness.check.reference import cwh_matrix

N = 1.1e-3          # rad/s
R = 100.0           # m
F07 = np.full(3, 0.7)   # m/s^2
#: the chaser 866 m out at rest, the obstacle at the midpoint (at rest, then drifting), the goal the origin
X_LINE = np.array([-500.0, -500.0, -500.0, 0.0, 0.0, 0.0])
OBS_LINE = np.array([-250.0, -250.0, -250.0, 0.0, 0.0, 0.0])


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        yield


def _angle(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.atan2(np.linalg.norm(np.cross(a, b)), a @ b)


def _relative_motion(n, e0, u, h, t_end, per_interval=50):
    """Sampled obstacle-relative states (6, m) over [0, t_end] of the held plan u, by DOP853."""
    A, s, out = cwh_matrix(n), np.asarray(e0, float), []
    for k, uk in enumerate(u):
        if k * h >= t_end:
            break
        b = np.concatenate([np.zeros(3), uk])
        sol = solve_ivp(lambda _, y: A @ y + b, (0.0, h), s, method="DOP853", rtol=1e-11, atol=1e-9,
                        dense_output=True)
        out.append(sol.sol(np.linspace(0.0, h, per_interval)))
        s = sol.y[:, -1]
    return np.hstack(out)


# -- the continuous clearance ----------------------------------------------------------------------
def test_clearance_of_a_straight_coast_is_the_closed_form():
    n = 1e-12   # rad/s: the CWH model is the double integrator to ~1e-9 m here
    e0 = np.array([-300.0, 40.0, 25.0, 2.0, 0.1, -0.2])
    x_obs = np.array([10.0, -5.0, 3.0, 0.0, 0.0, 0.0])
    r, v = e0[:3], e0[3:]
    t_star = -(r @ v) / (v @ v)
    d_star = np.linalg.norm(np.cross(r, v)) / np.linalg.norm(v)
    u = np.zeros((7, 3))
    d, t = pr.keepout_clearance(n, e0 + x_obs, x_obs, u, 30.0)
    assert d == pytest.approx(d_star, abs=1e-6) and t == pytest.approx(t_star, abs=1e-3)
    # before the closest approach the least distance is at t_end
    d, t = pr.keepout_clearance(n, e0 + x_obs, x_obs, u, 30.0, t_end=100.0)
    assert t == pytest.approx(100.0, abs=1e-9) and d == pytest.approx(np.linalg.norm(r + 100.0 * v), abs=1e-6)


# -- the obstacle on the line --------------------------------------------------------------------
def test_obstacle_on_the_line_is_kept_out_at_a_cost():
    """The plain optimum flies through the sphere; the keep-out plan over the whole plan (L >= J)
    stays outside it, between the nodes too, and costs more."""
    args = (N, X_LINE, np.zeros(3), 200.0, 1.0, F07, -F07)
    plain = pr.reference(*args)
    d_plain, _ = pr.keepout_clearance(N, X_LINE, OBS_LINE, plain["u"], plain["h"])
    assert d_plain < R
    ko = pr.keepout_reference(*args, OBS_LINE, R, keepout_intervals=64)
    assert ko["feasible"] and ko["W"] == ko["J_act"] == 64
    t_w = ko["W"] * ko["h"]
    d_ko, _ = pr.keepout_clearance(N, X_LINE, OBS_LINE, ko["u"], ko["h"], t_end=t_w)
    assert d_ko >= R
    assert ko["dv"] >= plain["dv"] * (1 + 1e-9)
    assert ko["dv_lower"] <= ko["dv"] and ko["dv"] - ko["dv_lower"] <= 1e-9 * ko["dv"]
    assert np.max(np.abs(ko["residual"](ko["u"]))) < 1e-6
    assert np.all(np.abs(ko["u"]) <= 0.7 * (1 + 1e-12))
    # the margin's motion bounds hold on the plan (DOP853)
    rows = ko["rows"]
    e = _relative_motion(N, X_LINE - OBS_LINE, ko["u"], ko["h"], t_w)
    assert np.max(np.linalg.norm(e[3:], axis=0)) <= rows["v_max"]
    assert np.max(np.linalg.norm(e[:3], axis=0)) <= rows["rho_max"]


def test_default_window_on_the_line():
    """The default window (8 intervals, 112.5 s of the 900 s plan) holds the plan outside the
    sphere over the window; the keep-out costs at least the plain optimum."""
    args = (N, X_LINE, np.zeros(3), 900.0, 1.0, F07, -F07)
    plain = pr.reference(*args)
    ko = pr.keepout_reference(*args, OBS_LINE, R)
    assert ko["feasible"] and ko["W"] == 8
    d_ko, _ = pr.keepout_clearance(N, X_LINE, OBS_LINE, ko["u"], ko["h"], t_end=ko["W"] * ko["h"])
    assert d_ko >= R
    assert ko["dv"] >= plain["dv"] * (1 - 1e-9)


def test_far_obstacle_changes_nothing():
    x_obs = np.array([0.0, 1e5, 0.0, 0.0, 0.0, 0.0])    # at rest on the V-bar: an equilibrium
    for t_go, L in ((200.0, 64), (900.0, 8)):
        args = (N, X_LINE, np.array([10.0, -20.0, 5.0]), t_go, 1.0, F07, -F07)
        plain = pr.reference(*args)
        ko = pr.keepout_reference(*args, x_obs, R, keepout_intervals=L)
        assert ko["feasible"] and not ko["rows"]["refused"]
        assert ko["dv"] == pytest.approx(plain["dv"], rel=1e-9)


def test_too_long_a_window_is_refused():
    t_go, L = 300.0, 64     # t_w = 300 s: D = 1 - 2 n t_w - 3 (n t_w)^2 = 0.0133 < 1/4
    ko = pr.keepout_reference(N, X_LINE, np.zeros(3), t_go, 1.0, F07, -F07, OBS_LINE, R, keepout_intervals=L)
    assert ko["rows"]["D"] == pytest.approx(1 - 2 * N * t_go - 3 * (N * t_go) ** 2, rel=1e-12)
    assert not ko["feasible"] and ko["status"] == "window too long" and ko["rows"]["A_ub"] is None
    ok = pr.keepout_reference(N, X_LINE, np.zeros(3), t_go, 1.0, F07, -F07, OBS_LINE, R, keepout_intervals=32)
    assert ok["rows"]["D"] >= 0.25 and ok["status"] == "optimal"


# -- the margin between the nodes -----------------------------------------------------------------
def _solve_with_rows(n, x, goal, t_go, f, A_ub, b_ub):
    """The plan (J, 3) m/s^2 of the LP of the reference with the rows A_ub [p; q] <= b_ub."""
    tr = pr.transcription(n, x, goal, t_go, 1.0)
    J, h = tr["J"], tr["h"]
    s = 1.0 / np.abs(tr["G"]).max(axis=1)
    ub = np.concatenate([np.tile(f, J), np.tile(f, J)])
    res = linprog(np.full(6 * J, h), A_ub=A_ub, b_ub=b_ub, A_eq=np.hstack([tr["G"], -tr["G"]]) * s[:, None],
                  b_eq=tr["d"] * s, bounds=np.column_stack([np.zeros(6 * J), ub]), method="highs")
    assert res.status == 0
    return (res.x[:3 * J] - res.x[3 * J:]).reshape(J, 3)


def test_margin_is_needed_between_the_nodes():
    """A chaser 145 m out closing at 3.5 m/s must turn back within one 46.9 s interval: held outward
    thrust bends its path convex. Rows at the nodes only (no margin) give a plan that dips inside
    the sphere between the nodes; with the thrust term bounding the inward (rather than the
    outward) thrust it dips too; the rows with the outward-thrust term and delta hold it outside."""
    n, L, t_go = 2e-4, 1, 3000.0
    x, goal, x_obs = np.array([0.0, 0.0, 145.0, 0.0, 0.0, -3.5]), np.array([0.0, 0.0, -400.0]), np.zeros(6)
    f = np.full(3, 0.175)
    args = (n, x, goal, t_go, 1.0, f, -f, x_obs, R)
    nodes_only = pr.keepout_reference(*args, keepout_intervals=L, margin=False)
    full = pr.keepout_reference(*args, keepout_intervals=L)
    h = full["h"]
    assert full["W"] == 1 and h == pytest.approx(3000.0 / 64)
    d, t = pr.keepout_clearance(n, x, x_obs, nodes_only["u"], h, t_end=h)
    assert d < R - 5.0 and 0.0 < t < h
    d, _ = pr.keepout_clearance(n, x, x_obs, full["u"], h, t_end=h)
    assert d >= R

    # the thrust term of the inward thrust (p and q swapped) in place of the outward one
    J = full["J_act"]
    term = full["rows"]["A_ub"] - pr.keepout_rows(*args, keepout_intervals=L, margin=False)["A_ub"]
    A_in = full["rows"]["A_ub"] - term + np.hstack([term[:, 3 * J:], term[:, :3 * J]])
    u_in = _solve_with_rows(n, x, goal, t_go, f, A_in, full["rows"]["b_ub"])
    d, t = pr.keepout_clearance(n, x, x_obs, u_in, h, t_end=h)
    assert d < R - 5.0 and 0.0 < t < h


# -- the normals ----------------------------------------------------------------------------------
def _arrival_direction(n, goal, x_obs, t):
    r_obs = (expm(cwh_matrix(n) * t) @ x_obs)[:3]
    return (goal - r_obs) / np.linalg.norm(goal - r_obs)


def test_normals_turn_from_the_chaser_to_the_goal():
    goal = np.zeros(3)
    rows = pr.keepout_rows(N, X_LINE, goal, 200.0, 1.0, F07, -F07, OBS_LINE, R, keepout_intervals=64)
    J, a = rows["J_act"], rows["normals"]
    r0 = (X_LINE - OBS_LINE)[:3] / np.linalg.norm((X_LINE - OBS_LINE)[:3])
    e = _arrival_direction(N, goal, OBS_LINE, 200.0)
    theta = _angle(r0, e)
    assert a.shape == (J, 3) and np.allclose(np.linalg.norm(a, axis=1), 1.0, atol=1e-14)
    assert _angle(a[0], r0) == pytest.approx(theta / (2 * J), abs=1e-12)
    assert _angle(a[-1], e) == pytest.approx(theta / (2 * J), abs=1e-12)
    assert np.allclose(a @ np.cross(r0, e), 0.0, atol=1e-12)     # in the plane of r0 and e
    short = pr.keepout_rows(N, X_LINE, goal, 200.0, 1.0, F07, -F07, OBS_LINE, R)
    assert short["W"] == 8 and np.allclose(short["normals"], a[:8], atol=1e-15)


def test_normals_turn_through_an_axis_when_the_goal_is_behind_the_obstacle():
    """On the V-bar (the obstacle at rest stays put) the goal lies straight behind the obstacle:
    the normals turn by pi through the LVLH axis most normal to r0 (x, the first of the tie)."""
    x, x_obs, goal = np.array([0.0, -866.0, 0, 0, 0, 0]), np.array([0.0, -433.0, 0, 0, 0, 0]), np.zeros(3)
    rows = pr.keepout_rows(N, x, goal, 200.0, 1.0, F07, -F07, x_obs, R, keepout_intervals=64)
    J, a = rows["J_act"], rows["normals"]
    assert rows["theta"] == pytest.approx(math.pi, abs=1e-12)
    assert _angle(a[0], [0, -1, 0]) == pytest.approx(math.pi / (2 * J), abs=1e-12)
    assert _angle(a[-1], [0, 1, 0]) == pytest.approx(math.pi / (2 * J), abs=1e-12)
    assert np.all(a[:, 0] > 0) and np.allclose(a[:, 2], 0.0, atol=1e-15)
    assert np.allclose(a[J // 2 - 1] + a[J // 2], [2 * math.cos(math.pi / (2 * J)), 0, 0], atol=1e-12)
