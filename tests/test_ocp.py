"""The section 4.3 optimal rendezvous problems (apogen.harness.ocp.rendezvous) against independent facts.

Minimum time, the thrust bounded per inertial axis: over 50 s the differential gravity between the
two spacecraft is about n^2 |dr| ~ 1e-3 m/s^2, a thousandth of the bound, so each axis is nearly a
rest-to-rest double integrator, whose minimum time is 2 sqrt(d / f_max); the axis with the largest
inertial offset sets T. The control must be bang-bang on the transcription, and the control flown
through DOP853 must meet the target.

Minimum effort over 500 s: n T = 0.54 rad, so differential gravity is not negligible a priori.
The lower bound is therefore the impulsive minimum of the linearised two-body relative motion
(inertial axes, state transition matrix by solve_ivp), certified through LP duality: any lambda
with max_t |Phi_v(T, t)' lambda|_inf <= 1 gives J >= lambda' b, and a bounded thrust is one of the
impulsive plans' limits. Its value (5.89189 m/s) is within 0.001 % of the double-integrator
2 sum |d_i| / T (5.89194 m/s): the gravity-gradient terms nearly cancel over this transfer.

LQ (canonical units, unbounded): the NLP's cost equals 1/2 x0' P(0) x0 of the backward Riccati
equation of the linearised relative motion (solve_ivp), up to the piecewise-constant control.

Obstacle: the keep-out is imposed at the nodes; between nodes the relative motion near the
encounter is a coast at nearly constant velocity, so a node-to-node chord dips inside the 100 m
sphere by at most the sagitta (v h)^2 / (8 R): the tolerance of the fine-grid clearance check.
"""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from apogen.harness.ocp import rendezvous as R


def _ok(sol):
    return sol.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@pytest.fixture(scope="module")
def min_time():
    return R.min_time(N=24)


@pytest.fixture(scope="module")
def min_effort():
    return R.min_effort(N=50)  # ends grid: first and last intervals 0.5 s


def test_min_time_is_the_double_integrator_time_of_the_largest_inertial_offset(min_time):
    d = np.abs(R.CHASER0[:3] - R.TARGET0[:3])
    bound = 2 * np.sqrt(d.max() / R.F_MAX)  # 49.80 s for the 619.9 m x offset
    assert _ok(min_time)
    assert abs(min_time.T - bound) <= 5e-3 * bound, (min_time.T, bound)
    assert min_time.x.shape == (25, 12) and min_time.u.shape == (24, 3) and min_time.value == min_time.T


def test_min_time_control_is_bang_bang(min_time):
    # bang-bang on the axis that sets T (the largest inertial offset), one switch interval at most;
    # the other two axes have slack and their controls are not unique (not tested)
    i = int(np.argmax(np.abs(R.CHASER0[:3] - R.TARGET0[:3])))
    ui = min_time.u[:, i]
    at_bound = np.abs(np.abs(ui) - R.F_MAX) <= 1e-3 * R.F_MAX
    assert (~at_bound).sum() <= 1, ui
    assert np.count_nonzero(np.diff(np.sign(ui))) == 1  # one switch: accelerate, then brake
    assert np.all(np.abs(min_time.u) <= R.F_MAX * (1 + 1e-6))


def test_min_time_control_flown_by_dop853_meets_the_target(min_time):
    miss = R.repropagate(min_time)
    assert miss["position_m"] <= 1e-3 and miss["velocity_m_s"] <= 1e-5, miss


def _stm_grid(T, n):
    """Phi(t, 0) of the linearised two-body relative motion (ECI) about the target's coast."""
    mu = R.gm_earth()

    def f(t, y):
        r, v = y[:3], y[3:6]
        rn = np.linalg.norm(r)
        G = mu / rn ** 3 * (3 * np.outer(r, r) / rn ** 2 - np.eye(3))
        A = np.block([[np.zeros((3, 3)), np.eye(3)], [G, np.zeros((3, 3))]])
        P = y[6:].reshape(6, 6)
        return np.concatenate([v, -mu * r / rn ** 3, (A @ P).ravel()])

    t = np.linspace(0.0, T, n)
    y = solve_ivp(f, (0, T), np.concatenate([R.TARGET0, np.eye(6).ravel()]), t_eval=t, method="DOP853",
                  rtol=1e-12, atol=1e-12).y.T
    return t, y[:, 6:].reshape(-1, 6, 6)


def _impulsive_lower_bound(T=500.0):
    """LP dual of min sum |dv_k| s.t. sum Phi_v(T, t_k) dv_k = b, certified on a 10x finer grid."""
    from scipy.optimize import linprog

    t, P = _stm_grid(T, 2001)
    PT = P[-1]
    Pv = np.array([PT @ np.linalg.inv(Pk) for Pk in P])[:, :, 3:]  # (n, 6, 3): impulse at t_k -> x(T)
    dx0 = np.concatenate([R.CHASER0 - R.TARGET0])
    b = -PT @ dx0
    coarse = Pv[::10]
    A = np.concatenate([np.transpose(coarse, (0, 2, 1)).reshape(-1, 6), -np.transpose(coarse, (0, 2, 1)).reshape(-1, 6)])
    lp = linprog(-b, A_ub=A, b_ub=np.ones(A.shape[0]), bounds=[(None, None)] * 6, method="highs")
    lam = lp.x
    scale = np.abs(np.einsum("kij,i->kj", Pv, lam)).max()  # the dual constraint on the fine grid
    return float(lam @ b / scale)


def test_min_effort_is_above_the_impulsive_lower_bound(min_effort):
    assert _ok(min_effort)
    lb = _impulsive_lower_bound()
    d = np.abs(R.CHASER0[:3] - R.TARGET0[:3])
    assert abs(lb - 2 * d.sum() / 500.0) < 2e-3, lb  # differential gravity nearly cancels (checked, not assumed)
    assert min_effort.value >= lb - 1e-4, (min_effort.value, lb)
    # bounded thrust costs little over the impulses (1.2 s burns): the solver found the optimum
    assert min_effort.value <= lb * 1.005, (min_effort.value, lb)


def test_min_effort_control_is_bang_off_bang(min_effort):
    u, t = min_effort.u, min_effort.t
    a = np.abs(u)
    at, off = a >= R.F_MAX * (1 - 1e-3), a <= 1e-3 * R.F_MAX
    assert (at | off).mean() >= 0.95
    assert np.all(a <= R.F_MAX * (1 + 1e-6))
    burning = ~off.all(axis=1)
    assert np.all((t[:-1][burning] < 5.0) | (t[1:][burning] > 495.0)), t[:-1][burning]  # burns only at the ends
    d0 = R.CHASER0[:3] - R.TARGET0[:3]
    assert np.all(at[0]) and np.array_equal(np.sign(u[0]), -np.sign(d0))  # first burn towards the target
    assert np.all(at[-1]) and np.array_equal(np.sign(u[-1]), np.sign(d0))  # last burn stops it


def test_min_effort_control_flown_by_dop853_meets_the_target(min_effort):
    miss = R.repropagate(min_effort)
    assert miss["position_m"] <= 1e-3 and miss["velocity_m_s"] <= 1e-5, miss


def test_lvlh_offset_matches_an_independent_frame():
    off = R.lvlh_offset()
    rt, vt = R.TARGET0[:3], R.TARGET0[3:]
    h = np.cross(rt, vt)
    ex = rt / np.linalg.norm(rt)
    ez = h / np.linalg.norm(h)
    ey = np.cross(ez, ex)
    w = np.array([0.0, 0.0, np.linalg.norm(h) / (rt @ rt)])
    dr = R.CHASER0[:3] - rt
    r = np.array([ex @ dr, ey @ dr, ez @ dr])
    v = np.array([ex, ey, ez]) @ (R.CHASER0[3:] - vt) - np.cross(w, r)
    np.testing.assert_allclose(off["r_lvlh_m"], r, atol=1e-6)
    np.testing.assert_allclose(off["v_lvlh_m_s"], v, atol=1e-9)
    assert abs(off["range_m"] - np.linalg.norm([500.0, -500.0, 500.0])) < 1e-3  # the stated range ...
    assert np.linalg.norm(np.array(off["r_lvlh_m"]) - [500.0, -500.0, 500.0]) > 100.0  # ... not the stated vector
    assert np.linalg.norm(v) > 0.5  # equal inertial velocities: not at rest in the rotating frame


def test_lq_unbounded_equals_the_riccati_cost():
    sol = R.lq(N=50, bounded=False, units="canonical")  # h = 10 s: the ZOH excess is O(h^2), 0.24 %
    assert _ok(sol)
    DU, TU = R.lq_units("canonical")
    S = np.diag([1 / DU] * 3 + [TU / DU] * 3)
    Q = S @ R.LQ_Q @ S / TU
    Sf = S @ R.LQ_SF @ S
    Rinv = np.linalg.inv((TU ** 2 / DU) ** 2 * R.LQ_R / TU)
    mu = R.gm_earth()
    tgt = solve_ivp(lambda _, y: np.concatenate([y[3:], -mu * y[:3] / np.linalg.norm(y[:3]) ** 3]), (0, 500.0),
                    R.TARGET0, method="DOP853", rtol=1e-12, atol=1e-6, dense_output=True).sol
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])

    def ric(t, p):
        r = tgt(t)[:3]
        rn = np.linalg.norm(r)
        G = mu / rn ** 3 * (3 * np.outer(r, r) / rn ** 2 - np.eye(3))
        A = np.block([[np.zeros((3, 3)), np.eye(3)], [G, np.zeros((3, 3))]])
        P = p.reshape(6, 6)
        return -(A.T @ P + P @ A - P @ B @ Rinv @ B.T @ P + Q).ravel()

    P0 = solve_ivp(ric, (500.0, 0.0), Sf.ravel(), method="DOP853", rtol=1e-11, atol=1e-16).y[:, -1].reshape(6, 6)
    x0 = R.CHASER0 - R.TARGET0
    J = 0.5 * x0 @ P0 @ x0
    assert J <= sol.value * (1 + 1e-6)  # piecewise-constant control: never below the continuous optimum
    assert abs(sol.value - J) <= 5e-3 * J, (sol.value, J)


@pytest.fixture(scope="module")
def obstacle_quick():
    return R.obstacle(N=30, starts=1)


@pytest.mark.slow
def test_obstacle_keeps_out_between_the_nodes(obstacle_quick):
    s = obstacle_quick
    assert _ok(s)
    dist = np.linalg.norm(s.x[:, 0:3] - s.x[:, 12:15], axis=1)
    assert dist.min() >= R.R_KEEP - 1e-6
    vrel = np.linalg.norm(s.x[:, 3:6] - s.x[:, 15:18], axis=1).max()
    sag = (vrel * np.diff(s.t).max()) ** 2 / (8 * R.R_KEEP)
    assert s.extra["clearance_m"] >= R.R_KEEP - sag - 0.05, (s.extra["clearance_m"], sag)
    miss = R.repropagate(s)
    assert miss["position_m"] <= 1e-3 and miss["velocity_m_s"] <= 1e-5, miss
    # the detour costs effort over the unconstrained optimum
    assert s.value > 5.9045


@pytest.mark.slow
def test_obstacle_multistart_keeps_100_m_on_a_fine_grid():
    s = R.obstacle(N=100, starts=3)
    assert s.extra["multistart"]["converged"] >= 1
    assert s.extra["clearance_m"] >= R.R_KEEP - 1.0, s.extra["clearance_m"]
    miss = R.repropagate(s)
    assert miss["position_m"] <= 1e-3 and miss["velocity_m_s"] <= 1e-5, miss


@pytest.mark.slow
def test_lq_bounded_km_saturates_and_meets_its_transcription():
    s = R.lq(N=50, bounded=True, units="km")
    assert _ok(s)
    assert np.abs(s.u).max() >= R.F_MAX * (1 - 1e-6)  # the km weights saturate the jets
    m = R.miss(s)
    assert m["position_m"] <= 1e-3 and m["velocity_m_s"] <= 1e-5, m


@pytest.mark.slow
def test_problems_quick_records():
    out = R.problems(quick=True)
    assert set(out) == {"rendezvous_min_time", "rendezvous_min_effort", "rendezvous_lq", "rendezvous_obstacle"}
    for p in out.values():
        rec = p.record()
        assert rec["value"] is not None and rec["miss"]["position_m"] <= 1e-2, (p.name, rec["miss"])
    assert "clearance_m" in out["rendezvous_obstacle"].record()
    assert "lvlh_offset" in out["rendezvous_min_time"].record()
