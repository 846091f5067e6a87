"""The tracking laws of dissertation section 8.2 (apogen.harness.ocp.tracking) against independent facts.

* Trajectory tracking of the minimum-time rendezvous (N = 20) in the undisturbed plant with ideal
  actuators: the chaser obeys e'' = f_k - d(t) (+ the gravity gradient, ~1e-6 e) with d = the
  reference's acceleration minus gravity and f_k the sampled PID, so the distance to the optimal
  path is bounded by the worst-case (L1) gain of that sampled-data loop times max |d| per axis.
  The gain is computed here from the loop alone (the PID gains read per unit mass, dt = 1 s),
  and a scipy integration of the same linear loop driven by the actual d(t) must reproduce the
  plant's error history.
* The eigenaxis law with a moving reference (an eigenaxis slew about body axis 1, built here):
  with ideal wheels and no disturbance torque the law makes w' = -k eps_e - c w exactly, so the
  eigenangle from the reference obeys theta'' = -k sin(theta_e / 2) - c theta' about that
  axis (scipy integration); its impulse response (s + c)/(s^2 + c s + k/2) is positive, so the
  error never exceeds (2 c / k) max |w*| (the lag of the absolute-rate damping).
* Force tracking of the same solution (undisturbed, ideal, no slew) against a DOP853
  re-propagation of its piecewise-constant control on the two-body model: they differ only by
  the period-mean zero-order hold, at most sum_k dt^2/4 |u_k - u_(k-1)| per axis.
* The plant's new hooks change nothing when unused: the default run equals the run with the
  hook set to the default law bit for bit, and an ECI command equals the same LVLH command.
"""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from apogen.harness.ocp import rendezvous as R
from apogen.harness.ocp import tracking as T
from apogen.harness.ocp.common import Solution
from apogen.harness.sim.plant_model import C_EIG, K_EIG

MU = R.gm_earth()


@pytest.fixture(scope="module")
def min_time():
    return R.min_time(N=20)


def _slew_standin(T_s=40.0, M=40):
    """A rest-to-rest eigenaxis slew of 180 deg about body axis 1, from q = [1 0 0 0] to
    [0 0 0 1]: theta(t) = pi (1 - (3 s^2 - 2 s^3)), s = t / T_s, q = [sin(theta/2), 0, 0,
    cos(theta/2)], w = [theta', 0, 0]; torque the interval means of J w' + w x J w."""
    J = np.array([[300.0, 20.0, 10.0], [20.0, 110.0, 0.0], [10.0, 0.0, 200.0]])  # the plant's body
    t = np.linspace(0.0, T_s, M + 1)

    def th(tt):
        s = tt / T_s
        return math.pi * (1 - (3 * s * s - 2 * s ** 3)), -math.pi * (6 * s - 6 * s * s) / T_s, \
            -math.pi * (6 - 12 * s) / T_s ** 2

    x = np.zeros((M + 1, 7))
    for k, tk in enumerate(t):
        a, w, _ = th(tk)
        x[k] = [math.sin(a / 2), 0, 0, math.cos(a / 2), w, 0, 0]
    u = np.zeros((M, 3))
    for k in range(M):
        ss = np.linspace(t[k], t[k + 1], 21)
        tau = [J @ np.array([th(s)[2], 0, 0]) + np.cross([th(s)[1], 0, 0], J @ np.array([th(s)[1], 0, 0])) for s in ss]
        u[k] = np.mean(tau, axis=0)
    return Solution("slew_standin", "test", t, x, u, 0.0, "N m s", "n/a", 0.0, M), th


def _sampled_pid_gain(kp, ki, kd, dt, M=100, horizon=100.0):
    """sup_t int |h(t, tau)| dtau of e'' = f_k - d, f_k = -(kp e_k + ki I_k + kd e'_k),
    I_k = I_(k-1) + e_k dt at t_k = k dt (exact steps of length dt/M, impulses of d at every
    phase of a period; the loop is dt-periodic, so those phases give every tau)."""
    de = dt / M
    n = int(round(horizon / de))
    e, v, I, f = (np.zeros(M) for _ in range(4))
    resp = np.zeros((M, n))
    for j in range(n):
        if j % M == 0:
            I = I + e * dt
            f = -(kp * e + ki * I + kd * v)
        if j < M:
            v[j] -= 1.0
        resp[:, j] = e
        e, v = e + v * de + 0.5 * f * de * de, v + f * de
    worst = 0.0
    for ph in range(M):
        Nn = n - 2 * M + ph
        idx = Nn - np.arange(0, Nn // M + 1) * M
        worst = max(worst, np.abs(resp[:, idx]).sum() * de)
    return worst


def _d_of_t(ref, ts):
    """Reference acceleration minus two-body gravity at the reference, ECI, m/s^2."""
    a = ref.r_sp(ts, 2)
    r = ref.r_sp(ts)
    return a + MU * r / np.linalg.norm(r, axis=1)[:, None] ** 3


@pytest.fixture(scope="module")
def traj_flight(min_time):
    steps = []
    res = T.fly(min_time, None, "trajectory", disturbed=False, ideal=True,
                on_step=lambda k, t, p: steps.append(p.y[0:3] + p.y[p.i_c:p.i_c + 3]))
    return res


def test_pid_keeps_the_chaser_within_the_sampled_loop_bound(min_time, traj_flight):
    ref = T.Reference(min_time)
    ts = np.linspace(0.0, ref.T, 20001)
    D = np.abs(_d_of_t(ref, ts)).max(axis=0)  # per axis, ~1 m/s^2 (bang-bang) + the spline's overshoot
    gam = _sampled_pid_gain(T.KP, T.KI, T.KD, T.DT)  # m per (m/s^2); 2.7 at dt = 1 s
    assert 2.5 < gam < 3.0, gam
    bound = float(np.linalg.norm(gam * D)) * 1.01  # + the gravity gradient over |e| < 5 m: < 1e-5 relative
    worst = traj_flight.to_optimal_m.max()
    assert worst <= bound, (worst, bound)
    assert worst >= 0.3 * bound  # the bound is of the right size (not vacuous): 3.8 m against 4.8 m


def test_pid_error_equals_the_linear_sampled_loop_driven_by_the_reference(min_time, traj_flight):
    """Integrate e'' = f_k - d(t) per axis with scipy (f_k the sampled PID of e and e' at t_k)."""
    ref = T.Reference(min_time)
    tk = traj_flight.t
    z = np.zeros(6)  # e, e' (ECI)
    I = np.zeros(3)
    err = [0.0]
    for k in range(len(tk) - 1):
        I = I + z[0:3] * T.DT
        f = -(T.KP * z[0:3] + T.KI * I + T.KD * z[3:6])
        sol = solve_ivp(lambda t, y: np.concatenate([y[3:6], f - _d_of_t(ref, np.array([t]))[0]]),
                        (tk[k], tk[k + 1]), z, method="DOP853", rtol=1e-10, atol=1e-10)
        z = sol.y[:, -1]
        err.append(float(np.linalg.norm(z[0:3])))
    err = np.array(err)
    assert np.abs(err - traj_flight.to_optimal_m).max() <= 1e-3 * err.max(), np.abs(err - traj_flight.to_optimal_m).max()


def test_eigenaxis_law_tracks_a_moving_slew_reference_within_its_lag_bound(min_time):
    slew, th = _slew_standin()
    res = T.fly(min_time, slew, "trajectory", disturbed=False, ideal=True)
    # the scalar eigenangle dynamics about body axis 1
    sol = solve_ivp(lambda t, y: [y[1], -K_EIG * math.sin((y[0] - (th(t)[0] if t < 40.0 else 0.0)) / 2) - C_EIG * y[1]],
                    (0.0, res.t[-1]), [math.pi, 0.0], t_eval=res.t, method="DOP853", rtol=1e-11, atol=1e-12)
    ref_angle = np.array([th(t)[0] if t < 40.0 else 0.0 for t in res.t])
    expect = np.degrees(np.abs(sol.y[0] - ref_angle))
    assert np.abs(res.att_optimal_deg - expect).max() <= 1e-3, np.abs(res.att_optimal_deg - expect).max()
    w_max = 1.5 * math.pi / 40.0  # peak rate of the cubic profile
    bound = math.degrees(2 * C_EIG / K_EIG * w_max) * 1.01  # 7.8 deg; 1 %: sin(x/2) < x/2 below 10 deg
    assert res.att_optimal_deg.max() <= bound, (res.att_optimal_deg.max(), bound)
    assert res.att_optimal_deg.max() >= 0.5 * bound
    assert res.att_optimal_deg[-1] <= 0.05  # the final attitude held after the slew's end (40 s)
    assert res.to_optimal_m.max() <= 5.0  # the thrust turning with the body within a period: still tracked


def test_force_tracking_reproduces_the_two_body_repropagation(min_time):
    dt = 0.1
    t, x, u = T._arrays(min_time)
    pts = []
    res = T.fly(min_time, None, "force", disturbed=False, ideal=True, dt=dt,
                on_step=lambda k, tt, p: pts.append((tt, p.y[0:6] + p.y[p.i_c:p.i_c + 6])))
    # independent: DOP853 of the piecewise-constant control on the two-body model (chaser only)
    def f(_, y, a):
        return np.concatenate([y[3:6], -MU * y[0:3] / np.linalg.norm(y[0:3]) ** 3 + a])
    segs = []
    y = x[0, 0:6].copy()
    for k in range(len(u)):
        s = solve_ivp(f, (t[k], t[k + 1]), y, args=(u[k],), method="DOP853", rtol=1e-12, atol=1e-9, dense_output=True)
        segs.append(s.sol)
        y = s.y[:, -1]
    node_err = max(np.linalg.norm(segs[k](t[k + 1])[0:3] - x[k + 1, 0:3]) for k in range(len(u)))  # transcription
    zoh = np.linalg.norm(np.abs(np.diff(u, axis=0)).sum(axis=0)) * dt ** 2 / 4 * 1.5
    diff = 0.0
    for tt, yc in pts[1:]:
        k = min(int(np.searchsorted(t, tt, side="right") - 1), len(u) - 1)
        diff = max(diff, np.linalg.norm(yc[0:3] - segs[k](tt)[0:3]))
    assert diff <= zoh + 1e-4, (diff, zoh)
    # hence the plant ends on the plan's final node to the transcription's own error (+ the hold)
    # (between nodes to_optimal_m also holds the cubic spline's interpolation error of the nodes)
    assert res.t[-1] == t[-1]
    assert res.to_optimal_m[-1] <= node_err + zoh + 1e-4, (res.to_optimal_m[-1], node_err, zoh)
    rp = R.repropagate(min_time)  # the re-propagated miss of the target, m
    miss = rp["position_m"] if isinstance(rp, dict) else float(np.linalg.norm(rp[0:3]))
    assert res.range_m[-1] <= miss + zoh + 1e-4, (res.range_m[-1], miss, zoh)


def test_plant_hooks_leave_the_default_run_unchanged():
    from apogen.harness.check.reference import lvlh
    from apogen.harness.sim.environment import PlantConfig
    from apogen.harness.sim.plant_model import Plant
    from apogen.harness.sim.scenarios import SCENARIOS

    sc = SCENARIOS["apf"]
    ys = []
    for hook in (False, True):
        p = Plant(sc, ideal=False, cfg=PlantConfig.undisturbed())
        if hook:
            p.attitude_law = lambda t, q, w, p=p: p.attitude_torque(q, w)
        p.y[p.i_c + 10:p.i_c + 13] = [0.01, -0.02, 0.005]  # a rate to damp, so the law acts
        p.command_force_lvlh([3.0, -2.0, 1.0])
        p.advance(1.0)
        p.command_force_lvlh([0.0, 0.0, 0.0])
        p.advance(1.5)
        ys.append(p.y.copy())
    assert np.array_equal(ys[0], ys[1])
    p = Plant(sc, ideal=True, cfg=PlantConfig.undisturbed())
    C, _ = lvlh(p.y[0:3], p.y[3:6])
    Fl = np.array([3.0, -2.0, 1.0])
    assert np.allclose(p.command_force_eci(C.T @ Fl), p.command_force_lvlh(Fl), rtol=0, atol=1e-12)


def test_mid_period_force_frame_is_the_body_rotation_over_half_a_period():
    """exp(-[w x] h) v (Rodrigues) against scipy's expm and against the plant's own kinematics:
    C(q(t + h)) C(q(t))^T for q integrated at a constant body rate."""
    from scipy.linalg import expm

    from apogen.harness.sim.attitude import quat_derivative, quat_to_dcm

    w, v, h = np.array([0.03, -0.05, 0.02]), np.array([100.0, -40.0, 25.0]), 0.5
    W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    got = T._rotate_half_period(v, w, h)
    assert np.allclose(got, expm(-W * h) @ v, rtol=0, atol=1e-10)
    q0 = np.array([0.3, -0.2, 0.5, 0.78])
    q0 /= np.linalg.norm(q0)
    q1 = solve_ivp(lambda _, q: quat_derivative(q, w), (0, h), q0, rtol=1e-12, atol=1e-13).y[:, -1]
    assert np.allclose(got, quat_to_dcm(q1) @ quat_to_dcm(q0).T @ v, rtol=0, atol=1e-7)


@pytest.mark.slow
def test_quick_flight_matrix_and_its_figures(min_time, tmp_path):
    """flights(quick=True) on stand-ins for every kind, the JSON summaries and the PNGs."""
    import json

    from apogen.harness.report import ocp_flight_figures

    slew, _ = _slew_standin()
    sols = {f"{p}_{k}": (min_time if p == "rendezvous" else slew) for k in T.KINDS for p in ("rendezvous", "slew")}
    fl = T.flights(sols, quick=True)
    assert set(fl) >= set(T.KINDS)
    for k in T.KINDS:
        for m in T.MODES:
            r = fl[k][m]["undisturbed"]
            assert r.t[-1] == 10.0 and r.ideal and not r.disturbed
            json.dumps(r.summary())
    assert fl["min_time"]["force"]["undisturbed"].to_optimal_m.max() < fl["min_time"]["trajectory"]["undisturbed"].to_optimal_m.max()
    from apogen.output import OwnedFolder

    with OwnedFolder(tmp_path) as folder:
        files = ocp_flight_figures.write(fl, None, folder)
    assert len(files) == 6 and all((tmp_path / f).stat().st_size > 10000 for f in files)
