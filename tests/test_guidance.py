"""The generated APF / AAPF steps (apo_guid_cwh, apo_guid_saa) against the NumPy truth model,
the Lyapunov property of section 6.2, the status codes, and the closed loop."""
import numpy as np
import pytest

from apogen.config import Config
from apogen.harness.check import guidance as G
from apogen.harness.campaign.runner import OBSTACLES_14
from apogen.harness.build.laws import CLaw

CFG = Config()
OK, NONFINITE, DOMAIN, SINGULAR, RESULT, PERIOD, HANDOVER = range(7)
LAWS = G.LAWS


def _step(law, c):
    return G.step(law, c)


def _case(model, method, rng, obstacles_near=True):
    return G.random_case(model, method, rng, obstacles_near)


@pytest.mark.parametrize("model,method", LAWS)
def test_steps_match_the_numpy_truth_model(lib, model, method, rng):
    """Outputs and the new state within 1e-12 of the NumPy truth model over random states,
    obstacles and estimates, each step from the same estimates (1e-9 for the estimates of a
    step that reaches the projection box, where the clip amplifies rounding differences)."""
    r = G.compare(lib, model, method, rng, cases=40)
    assert r["status_mismatch"] == 0
    assert r["outputs"] <= G.TARGET and r["state"] <= G.TARGET, r
    assert r["state_on_box"] <= G.TARGET_ON_BOX, r
    assert r["fired"] >= 10 and r["steps"] >= 150, "the cases must exercise the impulses"


@pytest.mark.parametrize("model,method", LAWS)
def test_lyapunov_rate_is_negative_after_every_impulse(lib, model, method, rng):
    """Section 6.2, unconstrained (obstacles far away): after an impulse V_dot = eps'(x_d + dv -
    x_f_d) < 0 when the actuator bound is not active (a bounded impulse leaves part of the old
    velocity, which the proof does not cover): saturated cases are skipped and counted."""
    n_imp = 0
    for _ in range(500):
        init, c = _case(model, method, rng, obstacles_near=False)
        if model == "cwh":
            c["x"] *= 0.3
            c["xd"] *= 0.3
        if model == "saa":
            c["dt"] = 50.0  # a long period: the torque that realises the change stays small
            c["x"] *= 0.1
            c["xd"] *= 0.1
            if method == "aapf":
                init["T"] = 3.0
        law = CLaw(model, method, lib)
        if law.init(**init) != OK:
            continue
        st, dv, tau = _step(law, c)
        if st != OK or not np.any(dv != 0):
            continue
        bound = CFG.guidance[model].bound
        if (np.any(np.abs(tau) >= bound) if model == "saa" else np.linalg.norm(dv) >= bound * (1 - 1e-12)):
            continue
        n_imp += 1
        eps = c["x"] - c["xf"]
        assert eps @ (c["xd"] + dv - c["xfd"]) < 0
    assert n_imp >= 40


def test_status_codes_and_state_unchanged_on_failure(lib):
    law = CLaw("cwh", "aapf", lib)
    th0 = 0.002 * np.array([1, 0, 0, 1, 0, 1.0])
    assert law.init(n=0.0012, T=2 * np.pi / 0.0012, theta0=th0) == SINGULAR  # Phi12(2 pi / n) singular
    assert law.init(n=-1.0, T=1000.0, theta0=th0) == DOMAIN
    assert law.init(n=0.0012, T=1000.0, theta0=np.full(6, 1.0)) == DOMAIN  # outside the projection box
    assert law.init(n=0.0012, T=1000.0, theta0=th0) == OK
    before = dict(law.state)
    z, obs = np.zeros(3), OBSTACLES_14
    r, v = np.array([700.0, 10.0, -300.0]), np.array([0.1, 0.2, 0.0])
    for dt in (0.0, -1.0):
        assert law.step(dt, r, v, z, z, obs)[0] == PERIOD
    st, dv, _ = law.step(1.0, np.array([np.nan, 0, 0]), v, z, z, obs)
    assert st == NONFINITE and np.all(dv == 0)
    radius = CFG.guidance["cwh"].handover_radius
    st, dv, _ = law.step(1.0, np.array([0.5 * radius, 0, 0]), v, z, z, obs)
    assert st == HANDOVER and np.all(dv == 0)
    for k, val in law.state.items():
        assert np.array_equal(val, before[k])
    assert law.step(1.0, r, v, z, z, obs)[0] == OK
    apf = CLaw("saa", "apf", lib)
    assert apf.init(omega_t=np.array([0.25, -0.25, 0.25])) == OK
    assert apf.step(0.1, z + 0.1, z, z, z, P=-np.eye(3))[0] == DOMAIN  # P not positive definite
    assert apf.step(0.0, z + 0.1, z, z, z, P=np.eye(3))[0] == PERIOD


def test_horizon_resets_the_profile_and_keeps_the_estimates(lib):
    for model, init in (("cwh", {"n": 0.0011}), ("saa", {"omega_t": np.array([0.1, -0.2, 0.05])})):
        a, b = CLaw(model, "aapf", lib), CLaw(model, "aapf", lib)
        th0 = 0.002 * np.array([1, 0, 0, 1, 0, 1.0])
        T1, T2 = (1000.0, 400.0) if model == "cwh" else (5.0, 2.0)
        assert a.init(**init, T=T1, theta0=th0) == OK and b.init(**init, T=T2, theta0=th0) == OK
        x = np.array([300.0, -100.0, 50.0]) if model == "cwh" else np.array([0.1, 0.05, -0.02])
        z = np.zeros(3)
        args = (1.0 if model == "cwh" else 0.1, x, z, z, z) + ((OBSTACLES_14,) if model == "cwh" else ())
        assert a.step(*args)[0] == OK
        theta = a.state["theta"]
        assert a.horizon(T2) == OK
        assert np.array_equal(a.state["theta"], theta)
        for k in ("Kd", "Kf"):
            assert np.allclose(a.state[k], b.state[k], rtol=1e-13, atol=0)
        assert a.horizon(0.0) == DOMAIN


def test_saa_profile_gains_reach_the_goal(lib, rng):
    """Kd x + Kf x_f is the rate that reaches x_f at T on the compensated coast (expm by scipy)."""
    from scipy.linalg import expm

    from apogen.harness.check.reference import saa_matrices

    for _ in range(10):
        w = G._unit(rng) * rng.uniform(0.02, 0.25)
        T = rng.uniform(2.0, 10.0)
        law = CLaw("saa", "aapf", lib)
        assert law.init(omega_t=w, T=T, theta0=0.002 * np.array([1, 0, 0, 1, 0, 1.0])) == OK
        x, xf = rng.normal(scale=0.1, size=3), rng.normal(scale=0.01, size=3)
        v = law.state["Kd"] @ x + law.state["Kf"] @ xf
        A = saa_matrices(np.array(CFG.saa.inertia), w)[0]
        end = expm(A * T) @ np.concatenate([x, v])
        assert np.abs(end[:3] - xf).max() <= 1e-11 * np.abs(x).max()


def test_closed_loop_coasts_with_the_generated_stms(lib):
    """The campaigns and examples propagate with apo_cwh_stm / apo_saa_stm (expm only for an SAA
    omega_t the library was not generated for); both equal scipy's expm of the model."""
    from apogen.harness.sim.closed_loop import coast_matrix, coast_stm, generated_stm

    phi, src = generated_stm("cwh", 1.0, n=0.0012, lib=lib)
    assert src == "apo_cwh_stm"
    assert np.allclose(phi, coast_stm(coast_matrix("cwh", n=0.0012), 1.0), rtol=0, atol=1e-13)
    w = np.array(CFG.saa.omega_t)
    phi, src = generated_stm("saa", 0.1, omega_t=w, lib=lib)
    assert src == "apo_saa_stm"
    assert np.allclose(phi, coast_stm(coast_matrix("saa", omega_t=w), 0.1), rtol=0, atol=1e-13)
    assert generated_stm("saa", 0.1, omega_t=w * 0.5, lib=lib)[1] == "scipy expm"
