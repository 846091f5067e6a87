"""The optimal slews of section 4.4 (apogen.harness.ocp.slew) against independent facts.

- The sign of the cross term in (2-7): the plant's ``quat_derivative`` must be the derivative of
  ``quat_to_dcm``'s C_BI along C_dot = -[w x] C (w in body axes), checked by a central finite
  difference; the other reading is the same kinematics with w in the inertial frame,
  C_dot = -C [w x]. slew.rhs under the plant's reading must equal the plant's own right-hand side.
- Minimum time: bounded below by the angular-momentum argument (|dH/dt| = |tau| <= sqrt(3) tau_max,
  H = 0 at both ends, |w| <= |H| / lambda_min(J), and a rotation of pi needs int |w| dt >= pi, so
  T >= 2 sqrt(pi lambda_min / (sqrt(3) tau_max)) = 26.7 s), and above by a feasible manoeuvre: the
  rest-to-rest eigenaxis rotation about axis 1 (tau = J e1 a + w x J w, |tau_1| = 1 N m), flown
  through scipy with the plant's kinematics, meets the target in 2 sqrt(pi J11 / tau_max) = 61.4 s;
  the optimum must be strictly (here, by more than 10 %) below it. The transcription's control
  must be bang-bang.
- The q and -q endpoints: by time reversal (w -> -w, tau(t) -> tau(T - t)) and a change of the
  reference attitude, the slew to eta = -1 is the slew to eta = +1 flown backwards: the same time,
  the torques reversed in time.
- Minimum effort: at least 2 pi lambda_min / T (the same momentum argument with int |tau| dt >= 2
  max |H|), at most the effort of the feasible eigenaxis bang-off-bang rotation (flown through scipy);
  the split-variable NLP must be exact (tau+ tau- = 0) and the control bang-off-bang.
- The other reading is the plant's kinematics with the gyroscopic sign of (2-4) reversed, through
  the mirror P = diag(-1, 1, 1) (written out in the test).
- Quadratic cost: for a small initial error (0.01 rad, at rest) and no torque bound its value must
  equal the backward-Riccati cost 1/2 z0' P(0) z0 of the problem linearised about the target
  (solve_ivp) within 0.1 %; the large slew's cost must be below the cost of zero torque (101, by
  hand) and equal the cost re-evaluated along the DOP853 flight of its control.
- The re-propagated miss (DOP853, rtol = atol = 1e-12) of the minimum-time and minimum-effort
  controls on N = 20 is within 1e-2 deg in attitude and 1e-5 rad/s in rate (the RK4 shooting map's
  error at h ~ 1.1 s and 5 s; seen: ~2e-4 deg, ~1e-6 rad/s).

Slower tier: the grid refinement converges (minimum time to 1e-4 relative by N = 200, minimum
effort from above), the other reading reproduces the dissertation's 48.70 s within 0.3 % (0.2 %
with the chaser's inertia corrected, docs/departures.md A12; 0.004 % with the printed tensor, which
the dissertation solved) and the plant's reading does not (6.7 % less), and ``problems(quick=True)`` gives JSON-able records.
"""
import math

import numpy as np
import pytest

from apogen.harness.ocp import slew as S
from apogen.harness.sim.attitude import quat_derivative, quat_to_dcm

N = 20
LAMBDA_MIN = float(np.linalg.eigvalsh(S.J).min())  # 98.01 kg m^2


def _skew(w):
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@pytest.fixture(scope="module")
def t_min():
    return S.min_time(N=N)


@pytest.fixture(scope="module")
def effort():
    return S.min_effort(N=N)


def _arc_torque(torque, a, b):
    """The torque of one arc, evaluated strictly inside it (the profile jumps at the edges)."""
    lo, hi = a + 1e-9, b - 1e-9
    return lambda t: torque(min(max(t, lo), hi))


def _fly_arcs(torque, edges):
    from scipy.integrate import solve_ivp

    from apogen.harness.sim.environment import Body

    Jb = Body().J
    Ji = np.linalg.inv(Jb)
    y = S.X0.copy()
    for a, b in zip(edges[:-1], edges[1:]):
        if b - a <= 0:
            continue
        tq = _arc_torque(torque, a, b)

        def f(t, z, tq=tq):
            w = z[4:7]
            return np.concatenate([quat_derivative(z[0:4], w), Ji @ (tq(t) - np.cross(w, Jb @ w))])

        y = solve_ivp(f, (a, b), y, method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
    return y


# --- the sign of the cross term -------------------------------------------------------------

def test_plant_quaternion_kinematics_is_the_body_rate_dcm_kinematics():
    rng = np.random.default_rng(7)
    dt = 1e-6
    for _ in range(5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w = rng.normal(size=3) * 0.2
        C = quat_to_dcm(q)
        qd = quat_derivative(q, w)
        Cd = (quat_to_dcm(q + dt * qd) - quat_to_dcm(q - dt * qd)) / (2 * dt)
        assert np.allclose(Cd, -_skew(w) @ C, atol=1e-8), "plant: C_dot = -[w x] C (w in body axes)"
        # the other reading: the same w read in the inertial frame, C_dot = -C [w x]
        qo = S.rhs(np.concatenate([q, w]), np.zeros(3), "other")[0:4]
        Co = (quat_to_dcm(q + dt * qo) - quat_to_dcm(q - dt * qo)) / (2 * dt)
        assert np.allclose(Co, -C @ _skew(w), atol=1e-8)
        assert not np.allclose(Co, -_skew(w) @ C, atol=1e-3)


def test_slew_dynamics_equal_the_plant_under_the_plant_reading():
    from apogen.harness.sim.environment import Body, PlantConfig, initial_state, rigid_body_rhs

    body, cfg = Body(), PlantConfig.undisturbed()
    assert np.array_equal(body.J, S.J)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, tau = rng.normal(size=3) * 0.1, rng.uniform(-1, 1, 3)
        y = initial_state([7.0e6, 0.0, 0.0], [0.0, 7.5e3, 0.0], q, w)
        plant = rigid_body_rhs(0.0, y, cfg, body, tau_ctrl=tau)[6:13]
        x = np.concatenate([q, w])
        assert np.allclose(S.rhs(x, tau, "plant"), plant, rtol=1e-13, atol=1e-15)
        assert not np.allclose(S.rhs(x, tau, "other"), plant, atol=1e-6)


def test_other_reading_is_the_plant_kinematics_with_the_gyroscopic_sign_reversed():
    """The mirror P = diag(-1, 1, 1) maps the other reading with J onto the plant's kinematics with
    J' = P J P and J w_dot = +w x J w + tau (written out here, not taken from slew.py)."""
    P = np.diag([-1.0, 1.0, 1.0])
    Jp = P @ S.J @ P
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, tau = rng.normal(size=3) * 0.1, rng.uniform(-1, 1, 3)
        d = S.rhs(np.concatenate([q, w]), tau, "other")
        mapped = np.concatenate([P @ d[0:3], [d[3]], P @ d[4:7]])
        e, et, wp = P @ q[0:3], q[3], P @ w
        flipped = np.concatenate([0.5 * (et * wp + np.cross(e, wp)), [-0.5 * e @ wp],
                                  np.linalg.solve(Jp, P @ tau + np.cross(wp, Jp @ wp))])
        assert np.allclose(mapped, flipped, rtol=1e-12, atol=1e-14)


# --- minimum time -----------------------------------------------------------------------------

def test_min_time_is_bracketed_by_the_momentum_bound_and_a_flown_eigenaxis_slew(t_min):
    T_e, t1, torque, _ = S.eigenaxis()
    edges = [0.0, t1, T_e]
    grid = np.linspace(0.0, T_e, 2001)
    assert max(np.abs(torque(t)).max() for t in grid) <= S.TAU_MAX * (1 + 1e-12)
    y = _fly_arcs(torque, edges)
    assert S.attitude_error_deg(y[0:4]) <= 1e-5 and np.linalg.norm(y[4:7]) <= 1e-9, y  # feasible
    assert abs(T_e - 2 * math.sqrt(math.pi * S.J[0, 0] / S.TAU_MAX)) <= 1e-9
    lower = 2 * math.sqrt(math.pi * LAMBDA_MIN / (math.sqrt(3) * S.TAU_MAX))
    assert t_min.ok, t_min.status
    assert lower <= t_min.T < 0.9 * T_e, (lower, t_min.T, T_e)


def test_min_time_control_is_bang_bang(t_min):
    st = S.bang_off_bang(t_min.u)
    # seen at N = 20: 95 % of the intervals at the bound on axis 1, 90 % on axes 2 and 3 (the rest are
    # the switching intervals); one switch on axis 1 (the rest-to-rest rotation)
    assert st["axis1"]["bound"] >= 0.9 and st["axis1"]["arcs"] in ("-~+", "-+"), st
    assert all(st[a]["bound"] >= 0.8 for a in ("axis2", "axis3")), st
    assert np.all(np.abs(t_min.u) <= S.TAU_MAX * (1 + 1e-6))


def test_min_time_eta_minus_one_is_the_same_slew_flown_backwards(t_min):
    back = S.min_time(N=N, endpoint=-1.0)
    assert back.ok and abs(back.T - t_min.T) <= 1e-5 * t_min.T, (back.T, t_min.T)
    assert back.x[-1, 3] < 0 < t_min.x[-1, 3]
    # tau_back(t) = tau(T - t): on the grid, interval k against interval N - 1 - k; the switching
    # intervals may differ a little between the two transcriptions (RK4 is not time-symmetric)
    diff = np.abs(back.u - t_min.u[::-1])
    assert np.median(diff) <= 1e-3 and diff.max() <= 0.1, diff.max()


def test_min_time_and_effort_controls_flown_by_dop853_meet_the_target(t_min, effort):
    for sol in (t_min, effort):
        m = S.repropagate(sol)
        assert m["attitude_deg"] <= 1e-2 and m["rate_rad_s"] <= 1e-5, (sol.name, m)
        assert m["norm_error"] <= 1e-9


# --- minimum effort -------------------------------------------------------------------------

def test_min_effort_is_bracketed_by_the_momentum_bound_and_a_flown_eigenaxis_slew(effort):
    T = S.T_FIXED
    T_e, t1, torque, _ = S.eigenaxis(T)
    y = _fly_arcs(torque, [0.0, t1, T - t1, T])
    assert S.attitude_error_deg(y[0:4]) <= 1e-5 and np.linalg.norm(y[4:7]) <= 1e-9, y
    from scipy.integrate import quad

    upper = sum(quad(lambda t, a=a, b=b: float(np.abs(_arc_torque(torque, a, b)(t)).sum()), a, b,
                     epsabs=1e-12, epsrel=1e-12)[0] for a, b in ((0, t1), (t1, T - t1), (T - t1, T)))
    lower = 2 * math.pi * LAMBDA_MIN / T  # 6.16 N m s
    assert effort.ok, effort.status
    assert lower <= effort.value < upper, (lower, effort.value, upper)


def test_min_effort_split_is_exact_and_the_control_bang_off_bang(effort):
    h = S.T_FIXED / N
    tp, tm = effort.extra["tau_p"], effort.extra["tau_m"]
    assert np.minimum(tp, tm).max() <= 1e-6  # never both pushing: the L1 cost is exact
    assert abs(effort.value - h * np.abs(effort.u).sum()) <= 1e-5 * effort.value
    st = effort.extra["structure"]
    # axis 1: accelerate at the bound, coast with the torque off, brake at the bound
    assert st["axis1"]["arcs"].replace("~", "") in ("-0+",), st
    assert st["axis1"]["bound"] + st["axis1"]["off"] >= 0.85, st
    assert all(st[a]["off"] >= 0.8 for a in ("axis2", "axis3")), st


# --- quadratic cost -------------------------------------------------------------------------

def test_small_angle_unbounded_lq_equals_the_riccati_cost():
    from scipy.integrate import solve_ivp

    T, W = S.T_FIXED, S.LQ_WEIGHTS
    theta, axis = 0.01, np.array([1.0, 2.0, -2.0]) / 3.0
    x0 = np.concatenate([math.sin(theta / 2) * axis, [math.cos(theta / 2)], np.zeros(3)])
    sol = S.lq(N=50, tau_max=None, x0=x0)
    assert sol.ok, sol.status
    # linearised about the target: z = [eps, w], eps_dot = w / 2, w_dot = J^-1 tau;
    # (1 - eta)^2 is fourth order in eps and drops out
    A = np.zeros((6, 6))
    A[0:3, 3:6] = 0.5 * np.eye(3)
    B = np.vstack([np.zeros((3, 3)), np.linalg.inv(S.J)])
    Q = np.diag([W["Q1"]] * 3 + [W["Q2"]] * 3)
    Rinv = np.eye(3) / W["R"]
    Sf = np.diag([W["Sf1"]] * 3 + [W["Sf2"]] * 3)

    def ric(_, p):
        P = p.reshape(6, 6)
        return -(A.T @ P + P @ A - P @ B @ Rinv @ B.T @ P + Q).ravel()

    P0 = solve_ivp(ric, (T, 0.0), Sf.ravel(), method="DOP853", rtol=1e-11, atol=1e-13).y[:, -1].reshape(6, 6)
    z0 = np.concatenate([x0[0:3], x0[4:7]])
    riccati = 0.5 * z0 @ P0 @ z0
    # seen: +1.7e-4 relative on N = 50 (the piecewise-constant torque, O(h^2): +3e-6 on N = 100), and
    # -5e-5 left on fine grids (the nonlinear terms, O(theta))
    assert abs(sol.value - riccati) <= 1e-3 * riccati, (sol.value, riccati)


def test_lq_slew_beats_zero_torque_and_matches_its_flown_cost():
    sol = S.lq(N=N)
    assert sol.ok, sol.status
    # zero torque: the body stays at q = [1,0,0,0], the integrand is 1 + 1 for 100 s, the terminal 1 + 1
    zero = 0.5 * 2.0 + 0.5 * 2.0 * S.T_FIXED
    assert sol.value < 0.7 * zero, sol.value
    m = S.repropagate(sol)
    assert abs(m["value"] - sol.value) <= 1e-4 * sol.value, (m["value"], sol.value)
    assert np.all(np.abs(sol.u) <= S.TAU_MAX * (1 + 1e-6))


# --- the slower tier: refinement and the dissertation's values --------------------------------

@pytest.mark.slow
def test_min_time_converges_and_the_other_reading_gives_the_dissertations_time():
    rows = {}
    for rd in ("plant", "other"):
        best, _ = S.multistart("min_time", 25, rd, starts=4)
        r = S.refine("min_time", [50, 100, 200], reading=rd, start=best)
        rows[rd] = [x.value for x in r]
        d1, d2 = abs(rows[rd][1] - rows[rd][0]), abs(rows[rd][2] - rows[rd][1])
        assert d2 < d1 and d2 <= 1e-4 * rows[rd][2], rows[rd]
        assert all(x.miss <= 1e-4 for x in r)
    # the dissertation's 48.70 s (section 4.4.1)
    assert abs(rows["other"][-1] - S.DISSERTATION_MIN_TIME) <= 3e-3 * S.DISSERTATION_MIN_TIME, rows
    assert abs(rows["plant"][-1] - S.DISSERTATION_MIN_TIME) >= 0.05 * S.DISSERTATION_MIN_TIME, rows


@pytest.mark.slow
def test_min_effort_converges_from_above():
    r = S.refine("min_effort", [25, 50, 100, 200])
    v = [x.value for x in r]
    # halving the intervals keeps every coarser control representable: no worse, up to the RK4 error
    assert all(b <= a * (1 + 1e-5) for a, b in zip(v, v[1:])), v
    assert abs(v[-1] - v[-2]) <= 1e-3 * v[-1], v


@pytest.mark.slow
def test_problems_quick_records():
    import json

    P = S.problems(quick=True)
    assert set(P) == {"slew_min_time", "slew_min_effort", "slew_lq"}
    for name, p in P.items():
        rec = json.loads(json.dumps(p.record()))
        for k in ("value", "units", "dissertation", "variants", "N", "solver_status", "solve_s", "miss"):
            assert k in rec, (name, k)
        assert rec["solver_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        assert {"attitude_deg", "rate_rad_s"} <= set(rec["miss"])
    assert P["slew_min_time"].dissertation == 48.70 and P["slew_min_effort"].dissertation == 24.37 and P["slew_lq"].dissertation is None
