"""The NumPy guidance truth model (harness/guidance_ref.py) against independent facts.

Nothing here compares the reference with numbers it produced itself: the checks are the
properties the equations are built to have (the linear parameterisation of dP/dt eps, e' = -e,
the two-point boundary value meaning of Kd, Kf, the section 6.2 Lyapunov decrease, the impulse
geometry) evaluated with separate numerics (finite and complex-step derivatives, DOP853 STMs,
the test's own P(theta), gradient and Kd, Kf).

Parameters: Tables 5-1 / 6-1 (cwh: n = 0.0012, T = 1000, theta0 = 0.002 [1 0 0 1 0 1], the 14
obstacles of section 5.2.1) and 5-2 / 6-2 (saa: omega_t = [0.25 -0.25 0.25], T = 5).
"""
import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from apogen.config import Config
from apogen.harness.check import reference as ref
from apogen.harness.check.guidance_ref import STATUS, NumpyLaw, W_of, theta_ode_solve_ivp

CFG = Config()
J = np.array(CFG.saa.inertia, float)
N_CWH = 0.0012
T_CWH = 1000.0
WT = np.array([0.25, -0.25, 0.25])
T_SAA = 5.0
THETA0 = 0.002 * np.array([1.0, 0, 0, 1, 0, 1])
OBS_514 = np.array([[500, 0, 0], [-500, 0, 0], [0, 500, 0], [0, -500, 0], [0, 0, 500], [0, 0, -500],
                    [250, 250, 250], [250, -250, 250], [250, 250, -250], [250, -250, -250],
                    [-250, 250, 250], [-250, -250, 250], [-250, 250, -250], [-250, -250, -250]], float)
AAPF_INIT = {"cwh": dict(n=N_CWH, T=T_CWH), "saa": dict(omega_t=WT, T=T_SAA)}
# close-range scales: position-like q and rate
SCALE = {"cwh": (300.0, 0.3), "saa": (0.3, 0.1)}
DT = {"cwh": 1.0, "saa": 0.1}


# -- the test's own numerics -------------------------------------------------------------
def P_test(th):
    """R'R written out from theta = [r11 r12 r13 r22 r23 r33], R upper triangular."""
    R = np.zeros((3, 3), dtype=np.result_type(th, float))
    R[0, 0], R[0, 1], R[0, 2], R[1, 1], R[1, 2], R[2, 2] = th
    return R.T @ R


def coast_matrix(model):
    return ref.cwh_matrix(N_CWH) if model == "cwh" else ref.saa_matrices(J, WT)[0]


def gains_test(model, T):
    """Kd, Kf from an STM integrated by DOP853 (apogen.harness.check.reference), not from expm."""
    A = coast_matrix(model)
    Phi = ref._integrate_stm(lambda t, x: A @ x, 0.0, T)
    return -np.linalg.solve(Phi[:3, 3:], Phi[:3, :3]), np.linalg.inv(Phi[:3, 3:])


def phi_test(x, xf, obs, P, law, theta=None):
    """phi = 1/2 eps' P eps + c sum psi exp(-d' N d / sigma); complex-safe (no conjugation).
    AAPF (theta given): P = R'R and the repulsive part is scaled by k."""
    eps = x - xf
    Pm = P_test(theta) if theta is not None else P
    out = 0.5 * eps @ Pm @ eps
    c = law.k if theta is not None else 1.0
    for o in obs:
        d = x - o
        out = out + c * law.psi * np.exp(-(d @ law.Ns @ d) / law.sigma)
    return out


H_CS = 1e-30


def grad_cs(f, x):
    """Gradient by complex step (exact to rounding for an analytic f)."""
    return np.array([f(x + 1j * H_CS * e).imag / H_CS for e in np.eye(3)])


def phidot_cs(law, x, xd, xf, xfd, obs, od, P=None, theta=None, theta_dot=None):
    """d/dt phi along x + xd t, xf + xfd t, obstacles o + od t (and theta + theta_dot t)."""
    t = 1j * H_CS
    th = None if theta is None else theta + theta_dot * t
    return phi_test(x + xd * t, xf + xfd * t, obs + od * t, P, law, th).imag / H_CS


def random_spd(rng, lo=0.5, hi=2.0):
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q @ np.diag(rng.uniform(lo, hi, 3)) @ Q.T


def random_theta_in_box(rng, g, margin=0.1):
    lo, hi = np.array(g.theta_min), np.array(g.theta_max)
    w = hi - lo
    th = rng.uniform(lo + margin * w, hi - margin * w)
    th[[0, 3, 5]] = rng.uniform(lo[[0, 3, 5]] + 0.02 * w[[0, 3, 5]], lo[[0, 3, 5]] + 0.5 * w[[0, 3, 5]])
    return th


def profile_theta(Kd, rng, spread=0.2):
    """theta near the Cholesky factor of -sym(Kd): Pa eps nearly cancels Kd x, so e is small and
    theta moves little over a control period (keeps the projection box inactive)."""
    R = np.linalg.cholesky(-(Kd + Kd.T) / 2).T
    return np.array([R[0, 0], R[0, 1], R[0, 2], R[1, 1], R[1, 2], R[2, 2]]) * (1 + spread * rng.normal(size=6))


def obstacles_far(law):
    return (np.full((law.N, 3), 1e5), np.zeros((law.N, 3))) if law.N else (None, None)


def random_states(rng, model, goal_frac=0.05):
    q, v = SCALE[model]
    return (rng.normal(size=3) * q, rng.normal(size=3) * v, rng.normal(size=3) * q * goal_frac,
            rng.normal(size=3) * v * 0.01)


def aapf_law(model, theta0=THETA0, gcfg=None):
    law = NumpyLaw(model, "aapf", gcfg or CFG.guidance[model], inertia=J)
    assert law.init(theta0=theta0, **AAPF_INIT[model]) == STATUS["OK"]
    return law


def snapshot(state):
    return {k: np.array(v, copy=True) for k, v in state.items()}


def same_state(a, b):
    return a.keys() == b.keys() and all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)


# -- 1. linear parameterisation and the update law ---------------------------------------
@pytest.mark.parametrize("model", ["cwh", "saa"])
def test_W_theta_dot_is_d_dt_of_RtR_eps(model, rng):
    law = aapf_law(model)
    Kd, Kf = gains_test(model, AAPF_INIT[model]["T"])
    q, _ = SCALE[model]
    for _ in range(20):
        th = random_theta_in_box(rng, law.g)
        x, xd, xf, xfd = random_states(rng, model)
        eps = x - xf
        # along a random direction: central difference (exact for the quadratic P(theta) up to rounding)
        d = rng.normal(size=6)
        h = 1e-3 * np.abs(th).max()
        fd = (P_test(th + h * d) - P_test(th - h * d)) @ eps / (2 * h)
        assert np.abs(W_of(th, eps) @ d - fd).max() <= 1e-10 * np.abs(fd).max()
        # along theta_dot of (6-3): d/dt(R'R) eps must be -rhs, with rhs built from the test's Kd, Kf
        td = law.theta_dot(th, x, xd, xf, xfd)
        h = 1e-3 * np.abs(th).max() / np.abs(td).max()
        fd = (P_test(th + h * td) - P_test(th - h * td)) @ eps / (2 * h)
        e = Kd @ x + Kf @ xf + P_test(th) @ eps
        rhs = Kd @ xd + Kf @ xfd + P_test(th) @ (xd - xfd) + e
        assert np.abs(fd + rhs).max() <= 1e-9 * np.abs(rhs).max()
        # minimum-norm solution: theta_dot lies in the row space of W
        W = W_of(th, eps)
        coef, *_ = np.linalg.lstsq(W.T, td, rcond=None)
        assert np.abs(W.T @ coef - td).max() <= 1e-10 * np.abs(td).max()


@pytest.mark.parametrize("model,theta_kind", [("cwh", "table"), ("cwh", "profile"), ("saa", "table"),
                                              ("saa", "profile")])
def test_error_decays_at_unit_rate(model, theta_kind, rng):
    """e(t) = Kd x + Kf xf(t) + Pa(theta(t)) (x - xf(t)) along the unconstrained continuous system
    (coasting + (6-3), goal moving) equals e(0) exp(-t). Measured: ~1e-10 relative over 3 s.

    Without the projection theta can run into a singular R (a diagonal -> 0) and eps can pass
    through 0 (W loses rank): a terminal event stops the integration before either; cases are
    drawn until three have run the full 3 s."""
    law = aapf_law(model)
    Kd, Kf = gains_test(model, AAPF_INIT[model]["T"])
    A = coast_matrix(model)
    worst, full = 0.0, 0
    for _ in range(30):
        x, xd, xf, xfd = random_states(rng, model)
        th = THETA0 if theta_kind == "table" else profile_theta(Kd, rng)
        e0n = np.linalg.norm(x - xf)

        def f(t, z):
            return np.concatenate([A @ z[:6], law.theta_dot(z[6:], z[:3], z[3:6], xf + xfd * t, xfd)])

        def regular(t, z):
            return min(np.abs(z[[6, 9, 11]]).min() / 1e-4, np.linalg.norm(z[:3] - xf - xfd * t) / (0.1 * e0n)) - 1

        regular.terminal = True
        sol = solve_ivp(f, (0.0, 3.0), np.concatenate([x, xd, th]), method="DOP853", rtol=1e-12, atol=1e-14,
                        dense_output=True, events=regular)
        assert sol.status in (0, 1)
        ts = np.linspace(0.0, sol.t[-1], 13)
        e = np.array([Kd @ z[:3] + Kf @ (xf + xfd * t) + P_test(z[6:]) @ (z[:3] - xf - xfd * t)
                      for t, z in zip(ts, sol.sol(ts).T)])
        exact = np.exp(-ts)[:, None] * e[0]
        rel = np.linalg.norm(e - exact, axis=1) / np.linalg.norm(exact, axis=1)
        worst = max(worst, rel.max())
        full += sol.status == 0
        if full == 3:
            break
    assert full == 3
    assert worst <= 1e-8


# -- 2. the velocity profile is the two-point boundary value solution -----------------------
@pytest.mark.parametrize("model", ["cwh", "saa"])
def test_profile_velocity_reaches_the_goal_at_T(model, rng):
    law = aapf_law(model)
    T = AAPF_INIT[model]["T"]
    A = coast_matrix(model)
    Phi = expm(A * T)
    if model == "saa":  # the chaser applies comp = wt x J wt: the coasting input -wt x J wt cancels
        _, B, u = ref.saa_matrices(J, WT)
        forcing = B @ (u + np.cross(WT, J @ WT))
        assert np.abs(forcing).max() <= 1e-15
    prop = ref.linear_propagator(A, T)
    Kd, Kf = law.state["Kd"], law.state["Kf"]
    for _ in range(5):
        x, _, xf, _ = random_states(rng, model, goal_frac=0.3)
        v0 = Kd @ x + Kf @ xf
        for end in (Phi @ np.concatenate([x, v0]), prop(np.concatenate([x, v0]))):
            assert np.abs(end[:3] - xf).max() <= 1e-9 * max(np.abs(x).max(), np.abs(xf).max())
    # the contract's alternative form Kd = Phi22(-T) Phi12(-T)^-1
    Pm = expm(-A * T)
    alt = Pm[3:, 3:] @ np.linalg.inv(Pm[:3, 3:])
    assert np.abs(Kd - alt).max() <= 1e-9 * np.abs(Kd).max()


@pytest.mark.parametrize("model", ["cwh", "saa"])
def test_coasting_blocks_are_the_models(model):
    law = aapf_law(model)
    A21, A22 = law.coast_blocks()
    A = coast_matrix(model)
    assert np.array_equal(A21, A[3:, :3]) and np.array_equal(A22, A[3:, 3:])


# -- 3. RK4 with the configured substeps against DOP853 ---------------------------------------
@pytest.mark.parametrize("model", ["cwh", "saa"])
def test_rk4_theta_matches_solve_ivp(model, rng):
    """One step, substeps = 4 (h = 0.25 s cwh, 0.025 s saa), projection inactive, W W' well
    conditioned (cond < 100) along the step.

    Measured over 400 such states (theta near the profile Cholesky factor, max|dtheta| per step
    4e-3..0.17): max|theta_rk4 - theta_dop853| cwh 4.9e-5 (median 6e-7), saa 3.2e-5 (median
    2e-9); relative to max|dtheta| of the step at most 2.2e-3 (cwh) and 3.6e-4 (saa). Tolerance:
    5e-3 max|dtheta| and 1e-4 absolute. Justification: err(4 substeps) / err(8 substeps) is ~16,
    i.e. the difference is RK4's own h^4 truncation error (the error grows with the stiffness of
    (6-3) near a rank loss of W: saa cases with cond(W W') ~ 500 reach 1e-2, hence the filter).
    """
    law = aapf_law(model)
    g = law.g
    law8 = aapf_law(model, gcfg=dataclasses.replace(g, substeps=8))
    lo, hi = np.array(g.theta_min), np.array(g.theta_max)
    dt = DT[model]
    obs, od = obstacles_far(law)
    Kd = law.state["Kd"]
    used, ratios = 0, []
    for _ in range(40):
        th = np.clip(profile_theta(Kd, rng), lo * 1.5, hi * 0.5)
        x, xd, xf, xfd = random_states(rng, model)
        for lw in (law, law8):
            lw.state["theta"] = th.copy()
        st, dv, _ = law.step(dt, x, xd, xf, xfd, obs, od)
        st8, dv8, _ = law8.step(dt, x, xd, xf, xfd, obs, od)
        assert st == st8 == STATUS["OK"] and np.array_equal(dv, dv8)
        sol = theta_ode_solve_ivp(law, dt, x, xd + dv, xf, xfd, th, full=True)
        ts = np.linspace(0.0, dt, 51)
        Z = sol.sol(ts)
        if not (np.all(Z[6:].T > lo) and np.all(Z[6:].T < hi)):
            continue  # the box would be hit: not this test
        Ws = [W_of(z[6:], z[:3] - xf - xfd * t) for t, z in zip(ts, Z.T)]
        if max(np.linalg.cond(W @ W.T) for W in Ws) >= 100:
            continue
        used += 1
        exact = sol.y[6:, -1]
        e4 = np.abs(law.state["theta"] - exact).max()
        e8 = np.abs(law8.state["theta"] - exact).max()
        assert e4 <= min(5e-3 * np.abs(exact - th).max(), 1e-4)
        if e8 > 1e-11:
            ratios.append(e4 / e8)
    assert used >= 30
    # RK4's h^4: err(4) / err(8) near 16; a state near a rank loss of W can still be short of the
    # asymptotic range (saa: one of 37 states, cond(W W') = 52, ratio 44, as between 8 and 16 steps)
    assert 12 <= min(ratios) and 14 <= np.median(ratios) <= 19, ratios
    assert np.mean([r <= 22 for r in ratios]) >= 0.9, ratios


# -- 4. APF impulse geometry ------------------------------------------------------------
def test_apf_cwh_impulse(rng):
    g = CFG.guidance["cwh"]
    law = NumpyLaw("cwh", "apf", g)
    assert law.init() == STATUS["OK"]
    k, bound = g.k, g.bound
    effort, counts = 0.0, {"coast": 0, "free": 0, "clipped": 0}
    for _ in range(300):
        x = rng.uniform(-700, 700, 3)
        xd, xf, xfd = rng.normal(size=3) * 0.5, rng.normal(size=3) * 20, rng.normal(size=3) * 0.05
        obs = OBS_514 + rng.normal(size=(14, 3)) * 5
        od = rng.normal(size=(14, 3)) * 0.05
        S = rng.normal(size=(3, 3))
        P = random_spd(rng) + (S - S.T)  # a skew part must not matter
        P = P * rng.choice([1e-3, 1e-2, 1.0])
        grad = grad_cs(lambda y: phi_test(y, xf, obs, P, law), x)
        pdot = phidot_cs(law, x, xd, xf, xfd, obs, od, P=P)
        st, dv, tau = law.step(None, x, xd, xf, xfd, obs, od, P)
        assert st == STATUS["OK"] and tau is None
        assert np.linalg.norm(dv) <= bound * (1 + 1e-15)
        scale = max(abs(grad @ xd), 1e-300)
        if abs(pdot) <= 1e-9 * scale:
            continue
        if pdot < 0:
            assert np.array_equal(dv, np.zeros(3))
            counts["coast"] += 1
        else:
            D = -k * grad - (xd - xfd)
            if np.linalg.norm(D) < bound * (1 - 1e-9):
                # the velocity relative to the goal becomes -k grad phi: parallel to -grad
                new = xd + dv - xfd
                assert np.abs(new + k * grad).max() <= 1e-9 * np.abs(k * grad).max()
                counts["free"] += 1
            else:
                assert abs(np.linalg.norm(dv) - bound) <= 1e-12 * bound
                assert np.linalg.norm(np.cross(dv, D)) <= 1e-9 * np.linalg.norm(dv) * np.linalg.norm(D)
                assert dv @ D > 0
                counts["clipped"] += 1
        effort += np.abs(dv).sum()
        assert law.state["effort"] == pytest.approx(effort, rel=1e-13)
    assert min(counts.values()) >= 20, counts


def test_apf_saa_torque(rng):
    g = CFG.guidance["saa"]
    assert g.n_obstacles == 0
    law = NumpyLaw("saa", "apf", g, inertia=J)
    assert law.init(omega_t=WT) == STATUS["OK"]
    comp = np.cross(WT, J @ WT)
    assert np.allclose(comp, [-7.5, 5.0, 12.5], atol=1e-12)  # the Table 5-2 spacecraft, I_yy = 110 (departures A12)
    k, bound, dt = g.k, g.bound, 0.1
    effort, counts = 0.0, {"coast": 0, "free": 0, "saturated": 0}
    empty = np.zeros((0, 3))
    for _ in range(300):
        q = rng.choice([0.3, 1e-3, 2e-4])  # small states: the torque J D / dt stays inside the bound
        x, xd, xf, xfd = rng.normal(size=3) * q, rng.normal(size=3) * q / 3, rng.normal(size=3) * q / 15, \
            rng.normal(size=3) * q / 150
        P = random_spd(rng) * rng.choice([0.1, 1.0])
        grad = grad_cs(lambda y: phi_test(y, xf, empty, P, law), x)
        pdot = phidot_cs(law, x, xd, xf, xfd, empty, empty, P=P)
        st, dw, tau = law.step(dt, x, xd, xf, xfd, P=P)
        assert st == STATUS["OK"]
        assert np.all(np.abs(tau) <= bound)
        if abs(pdot) <= 1e-12:
            continue
        if pdot < 0:
            assert np.array_equal(dw, np.zeros(3)) and np.array_equal(tau, comp)
            counts["coast"] += 1
        else:
            assert np.abs(J @ dw - (tau - comp) * dt).max() <= 1e-13 * max(np.abs(tau).max(), 1.0) * dt
            D = -k * grad - (xd - xfd)
            want = comp + J @ D / dt
            if np.all(np.abs(want) < bound * (1 - 1e-9)):
                assert np.abs(xd + dw - xfd + k * grad).max() <= 1e-9 * np.abs(k * grad).max()
                counts["free"] += 1
            else:
                assert np.abs(tau - np.clip(want, -bound, bound)).max() <= 1e-11 * bound
                counts["saturated"] += 1
        effort += np.abs(tau).sum() * dt
        assert law.state["effort"] == pytest.approx(effort, rel=1e-13)
    assert min(counts.values()) >= 20, counts


def test_aapf_firing_rate_is_the_time_derivative_of_phi(rng):
    """phidot of step 3 (with theta moving at theta_dot) against a complex-step d/dt phi."""
    law = aapf_law("cwh")
    for _ in range(30):
        th = random_theta_in_box(rng, law.g)
        x = rng.uniform(-700, 700, 3)
        xd, xf, xfd = rng.normal(size=3) * 0.5, rng.normal(size=3) * 20, rng.normal(size=3) * 0.05
        obs, od = OBS_514 + rng.normal(size=(14, 3)) * 5, rng.normal(size=(14, 3)) * 0.05
        td = law.theta_dot(th, x, xd, xf, xfd)
        want = phidot_cs(law, x, xd, xf, xfd, obs, od, theta=th, theta_dot=td)
        got = law.aapf_phi_dot(th, x, xd, xf, xfd, obs, od)
        assert abs(got - want) <= 1e-10 * max(abs(want), 1e-12)


# -- 5. Lyapunov decrease (section 6.2) -------------------------------------------------
@pytest.mark.parametrize("model,method", [("cwh", "apf"), ("cwh", "aapf"), ("saa", "apf"), ("saa", "aapf")])
def test_lyapunov_decrease_after_every_fired_impulse(model, method, rng):
    """Obstacles 1e5 away; V = 1/2 eps'eps, V_dot = eps'(xd + dv - xfd) = -k eps'P eps or -eps'Pa eps < 0
    whenever the actuator is not saturated (a clipped impulse keeps D's direction, not -grad's)."""
    g = CFG.guidance[model]
    law = NumpyLaw(model, method, g, inertia=J)
    obs, od = obstacles_far(law)
    dt = DT[model]
    if method == "apf":
        assert law.init(**({} if model == "cwh" else {"omega_t": WT})) == STATUS["OK"]
    else:
        assert law.init(theta0=THETA0, **AAPF_INIT[model]) == STATUS["OK"]
    fired = tries = 0
    while fired < 200:
        tries += 1
        assert tries < 1000
        # smaller states (100 m, 1e-3 rad) so that most impulses are inside the actuator bound;
        # the rate is turned away from the goal (eps' xd > 0) so that most steps fire
        x, xd, xf, xfd = (a / (3.0 if model == "cwh" else 300.0) for a in random_states(rng, model))
        xd = xd * np.sign(xd @ (x - xf)) * (3.0 if model == "saa" else 1.0)
        P = None
        if method == "apf":
            P = random_spd(rng)
        else:
            th = random_theta_in_box(rng, g)
            if model == "saa":  # Pa of order 1 or less: with a large Pa phi_a decreases and few steps fire
                th = np.clip(0.3 * th, g.theta_min, g.theta_max)
            law.state["theta"] = th
        Pm = P if method == "apf" else P_test(law.state["theta"])
        st, dv, tau = law.step(dt, x, xd, xf, xfd, obs, od, P)
        if st == STATUS["HANDOVER"]:
            continue
        assert st == STATUS["OK"]
        if not np.any(dv):
            continue
        if (model == "cwh" and np.linalg.norm(dv) >= g.bound * (1 - 1e-12)) or \
                (model == "saa" and np.abs(tau).max() >= g.bound):
            continue  # saturated
        fired += 1
        eps = x - xf
        vdot = eps @ (xd + dv - xfd)
        expect = -(g.k if method == "apf" else 1.0) * eps @ Pm @ eps
        assert vdot < 0
        assert abs(vdot - expect) <= 1e-9 * abs(expect)


# -- 6. status codes ----------------------------------------------------------------------
def _call(law, model, method, **over):
    x, xd, xf, xfd = (np.array([120.0, -80.0, 40.0]), np.array([0.1, 0.2, -0.05]), np.zeros(3), np.zeros(3)) \
        if model == "cwh" else (np.array([0.3, -0.2, -0.15]), np.zeros(3), np.zeros(3), np.zeros(3))
    args = dict(dt=DT[model], x=x, xd=xd, xf=xf, xfd=xfd)
    if law.N:
        args.update(obs=OBS_514.copy(), obs_v=np.zeros((law.N, 3)))
    if method == "apf":
        args["P"] = np.eye(3)
    args.update(over)
    return law.step(**args)


def _fresh(model, method):
    law = NumpyLaw(model, method, CFG.guidance[model], inertia=J)
    if method == "apf":
        assert law.init(**({} if model == "cwh" else {"omega_t": WT})) == STATUS["OK"]
    else:
        assert law.init(theta0=THETA0, **AAPF_INIT[model]) == STATUS["OK"]
    # one successful step so that the state is not the initial one
    assert _call(law, model, method)[0] == STATUS["OK"]
    return law


def _expect_failure(law, status, **over):
    before = snapshot(law.state)
    st, dv, tau = _call(law, law.model, law.method, **over)
    assert st == STATUS[status]
    assert np.array_equal(dv, np.zeros(3)) and (tau is None if law.model == "cwh" else np.array_equal(tau, np.zeros(3)))
    assert same_state(before, law.state)


LAWS = [("cwh", "apf"), ("saa", "apf"), ("cwh", "aapf"), ("saa", "aapf")]


@pytest.mark.parametrize("model,method", LAWS)
def test_nonfinite_inputs(model, method):
    law = _fresh(model, method)
    for name in ("x", "xd", "xf", "xfd"):
        for bad in (np.nan, np.inf, -np.inf):
            v = np.zeros(3)
            v[1] = bad
            _expect_failure(law, "ERR_NONFINITE", **{name: v})
    if method == "apf":
        P = np.eye(3)
        P[2, 0] = np.nan
        _expect_failure(law, "ERR_NONFINITE", P=P)
    if law.N:
        o = OBS_514.copy()
        o[3, 2] = np.inf
        _expect_failure(law, "ERR_NONFINITE", obs=o)
        _expect_failure(law, "ERR_NONFINITE", obs_v=np.full((law.N, 3), np.nan))
    if (model, method) != ("cwh", "apf"):
        _expect_failure(law, "ERR_NONFINITE", dt=np.nan)   # before the period check
        _expect_failure(law, "ERR_NONFINITE", dt=0.0, x=np.full(3, np.nan))


@pytest.mark.parametrize("model,method", LAWS[1:])
def test_period(model, method):
    law = _fresh(model, method)
    for dt in (0.0, -0.0, -1.0):
        _expect_failure(law, "ERR_PERIOD", dt=dt)
    if method == "apf":
        _expect_failure(law, "ERR_PERIOD", dt=0.0, P=-np.eye(3))  # period before domain


def test_cwh_apf_ignores_dt():
    law = _fresh("cwh", "apf")
    ref_out = _call(law, "cwh", "apf", dt=1.0)
    for dt in (0.0, -5.0, None):
        law2 = _fresh("cwh", "apf")
        out = _call(law2, "cwh", "apf", dt=dt)
        assert out[0] == STATUS["OK"] and np.array_equal(out[1], ref_out[1])


@pytest.mark.parametrize("model", ["cwh", "saa"])
def test_apf_P_domain(model):
    law = _fresh(model, "apf")
    for P in (np.diag([1.0, -1.0, 1.0]), np.zeros((3, 3)), np.array([[1.0, 3, 0], [3, 1, 0], [0, 0, 1]]),
              np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, -1e-12]])):
        _expect_failure(law, "ERR_DOMAIN", P=P)
    # only the symmetric part counts: a large skew part leaves Ps = I positive definite
    assert _call(law, model, "apf", P=np.array([[1.0, 5, 0], [-5, 1, 0], [0, 0, 1]]))[0] == STATUS["OK"]


def test_apf_overflow_is_err_result():
    law = _fresh("cwh", "apf")
    # grad = [inf, 0, 0], phidot = inf - (-inf) (fired), ||D|| = inf, D * bound/||D|| = NaN
    _expect_failure(law, "ERR_RESULT", P=1e300 * np.eye(3), x=np.array([1e10, 0, 0]), xd=np.array([1.0, 0, 0]),
                    xfd=np.array([-1.0, 0, 0]))


@pytest.mark.parametrize("model", ["cwh", "saa"])
def test_aapf_init_domain(model):
    law = _fresh(model, "aapf")
    g = law.g
    base = dict(theta0=THETA0, **AAPF_INIT[model])
    bad = [dict(base, T=0.0), dict(base, T=-5.0)]
    if model == "cwh":
        bad += [dict(base, n=0.0), dict(base, n=-0.0012)]
    for i, delta in ((0, -2 * g.theta_max[0]), (1, 1.5 * g.theta_max[1]), (5, g.theta_max[5]),
                     (4, -1.5 * g.theta_max[4])):
        th = THETA0.copy()
        th[i] = THETA0[i] + delta
        bad.append(dict(base, theta0=th))
    th = THETA0.copy()
    th[3] = 0.0  # a zero diagonal is outside the box (theta_min > 0)
    bad.append(dict(base, theta0=th))
    for kw in bad:
        before = snapshot(law.state)
        assert law.init(**kw) == STATUS["ERR_DOMAIN"], kw
        assert same_state(before, law.state)
    for key in ("T", "theta0") + (("n",) if model == "cwh" else ("omega_t",)):
        kw = dict(base)
        kw[key] = np.nan if key in ("T", "n") else np.full(np.shape(base[key]), np.nan)
        before = snapshot(law.state)
        assert law.init(**kw) == STATUS["ERR_NONFINITE"]
        assert same_state(before, law.state)


@pytest.mark.parametrize("turns", [0.5, 1.0, 2.0])
def test_cwh_aapf_singular_horizon(turns):
    law = _fresh("cwh", "aapf")
    before = snapshot(law.state)
    assert law.init(n=N_CWH, T=turns * 2 * np.pi / N_CWH, theta0=THETA0) == STATUS["ERR_SINGULAR"]
    assert same_state(before, law.state)
    # well away from the singular horizons it is fine
    assert law.init(n=N_CWH, T=(turns + 0.25) * 2 * np.pi / N_CWH, theta0=THETA0) == STATUS["OK"]


@pytest.mark.parametrize("model", ["cwh", "saa"])
def test_aapf_handover(model):
    law = _fresh(model, "aapf")
    r = law.g.handover_radius
    xf = np.array([0.1, -0.2, 0.3]) * SCALE[model][0]
    d = np.array([1.0, 2.0, -2.0]) / 3.0
    for frac in (0.0, 0.5, 1 - 1e-9):
        _expect_failure(law, "HANDOVER", x=xf + frac * r * d, xf=xf)
    assert _call(law, model, "aapf", x=xf + 1.01 * r * d, xf=xf)[0] == STATUS["OK"]
    # the rank test: with rank_tol near 1 (det <= rank_tol (trace/3)^3 unless W W' is nearly
    # a multiple of I, by AM-GM) an ordinary state hands over; with the default it does not
    strict = NumpyLaw(model, "aapf", dataclasses.replace(law.g, rank_tol=0.999999), inertia=J)
    assert strict.init(theta0=THETA0, **AAPF_INIT[model]) == STATUS["OK"]
    x = np.array([120.0, -80.0, 40.0]) if model == "cwh" else np.array([0.3, -0.2, -0.15])
    W = W_of(THETA0, x)
    WW = W @ W.T
    assert np.linalg.det(WW) < 0.999999 * (np.trace(WW) / 3) ** 3
    _expect_failure(strict, "HANDOVER")


def test_state_keys_and_effort_start():
    law = aapf_law("cwh")
    assert {"theta", "Kd", "Kf", "n", "effort"} <= set(law.state) and law.state["effort"] == 0.0
    law = aapf_law("saa")
    assert {"theta", "Kd", "Kf", "omega_t", "effort"} <= set(law.state)
    law = NumpyLaw("saa", "apf", CFG.guidance["saa"])
    assert law.init(omega_t=WT) == STATUS["OK"] and set(law.state) == {"omega_t", "effort"}
