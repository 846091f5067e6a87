"""A failed jet the guidance knows (``failed_jet_known``): the predicted demand against scipy's
integration, the dead jet's direction against a brute-force search and the minimum-norm point of
the demand's hull, the commanded attitude, the planner's bounds, the setting's validation, and
that the setting changes the flight; slow: a few dispersed samples with each jet known failed."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from apogen.config import CampaignConfig, ConfigError, campaigns_from_dict
from apogen.harness.campaign import dispersions as D
from apogen.harness.campaign import plant_campaign as PC
from apogen.harness.check.reference import cwh_matrix
from apogen.harness.sim import fault
from apogen.harness.sim.actuators import L1
from apogen.harness.sim.attitude import quat_from_axis_angle, quat_to_dcm
from apogen.harness.sim.scenarios import SCENARIOS

N_ORBIT = 1.0842623e-3  # rad/s
K_TEST = np.hstack([0.03 * np.eye(3), 0.25 * np.eye(3)])  # a damped loop, 1/s^2 and 1/s


def test_predicted_demand_against_scipy_integration():
    """The zero-order-hold loop u_k = -K x_k on the CWH model, integrated by solve_ivp period by
    period; the demand rotated into the frozen LVLH axes of t0 (the frame turns at n about z)."""
    x0 = np.array([20.0, -25.0, 0.4, -0.6, -0.5, -0.02])
    dt, T = 0.5, 20.0
    t, F = fault.predicted_demand(K_TEST, N_ORBIT, x0, dt, T)
    assert np.max(np.abs(F - fault.predicted_demand(lambda t: K_TEST, N_ORBIT, x0, dt, T)[1])) < 1e-12
    A = cwh_matrix(N_ORBIT)
    x, ref = x0.copy(), []
    for k in range(int(T / dt)):
        u = -K_TEST @ x
        th = N_ORBIT * k * dt
        ref.append([math.cos(th) * u[0] - math.sin(th) * u[1], math.sin(th) * u[0] + math.cos(th) * u[1], u[2]])
        x = solve_ivp(lambda _, y: A @ y + np.r_[0, 0, 0, u], (0, dt), x, rtol=1e-12, atol=1e-14).y[:, -1]
    assert np.allclose(t, np.arange(40) * dt)
    assert np.max(np.abs(F - np.array(ref))) < 1e-9


def _min_norm_hull_point(F):
    """The least-norm point of the convex hull of the rows of F (a QP over the simplex)."""
    m = len(F)
    res = minimize(lambda w: 0.5 * np.sum((w @ F) ** 2), np.full(m, 1.0 / m), jac=lambda w: F @ (w @ F),
                   bounds=[(0, 1)] * m, constraints=[{"type": "eq", "fun": lambda w: w.sum() - 1.0}],
                   method="SLSQP", options={"ftol": 1e-16, "maxiter": 500})
    return res.x @ F


def test_dead_jet_direction_against_independent_checks():
    rng = np.random.default_rng(4)
    # a demand inside an open half-space: the optimum is -p/|p| with worst -|p|, p the least-norm
    # point of the demand's convex hull (the minimax dual of the problem)
    a = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    F = rng.normal(size=(30, 3))
    F = F - np.outer(F @ a - (-0.2 - rng.random(30)), a)  # every row has F . a in (-1.2, -0.2)
    d, worst = fault.dead_jet_direction(F)
    p = _min_norm_hull_point(F)
    assert abs(worst + np.linalg.norm(p)) < 1e-6
    assert np.degrees(math.acos(min(1.0, d @ (-p / np.linalg.norm(p))))) < 0.05
    # a demand turning by more than half a turn in a plane, with a small out-of-plane part of both
    # signs (the final approach's kind): no half-space holds it; brute force over 60,000 directions
    s = np.linspace(0.0, 4.0, 300)
    F = np.column_stack([np.cos(2 * s) * np.exp(-s), np.sin(2 * s) * np.exp(-s), 0.02 * np.sin(5 * s) * np.exp(-s)])
    d, worst = fault.dead_jet_direction(F)
    U = rng.normal(size=(60_000, 3))
    U /= np.linalg.norm(U, axis=1)[:, None]
    brute = (U @ F.T).max(axis=1).min()
    assert abs(np.linalg.norm(d) - 1.0) < 1e-12 and worst == pytest.approx(float((F @ d).max()))
    assert worst <= brute + 1e-12 and worst > brute - 5e-3  # the random set is at most ~0.6 deg coarse


def test_the_nearer_side_of_a_planar_demand_is_chosen():
    s = np.linspace(0.0, 2 * math.pi, 200)
    F = np.column_stack([np.cos(s), np.sin(s), np.zeros_like(s)])  # every in-plane direction
    for toward in ((0.2, 0.1, -1.0), (0.3, -0.2, 1.0)):
        u = np.asarray(toward) / np.linalg.norm(toward)
        d, worst = fault.dead_jet_direction(F, toward=u, tol=1e-6)
        assert abs(worst) < 1e-6 and abs(abs(d[2]) - 1.0) < 1e-6 and np.sign(d[2]) == np.sign(u[2])


def test_commanded_attitude_points_the_dead_jet_by_the_shortest_rotation():
    rng = np.random.default_rng(9)
    q0 = quat_from_axis_angle(rng.normal(size=3), 2.1)
    C_l = quat_to_dcm(quat_from_axis_angle(rng.normal(size=3), 0.7))  # some ECI -> LVLH rotation
    for jet in range(1, 7):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        q = fault.commanded_attitude(q0, C_l, jet, d)
        C = quat_to_dcm(q)
        assert np.allclose(C_l @ C.T @ L1[:, jet - 1], d, atol=1e-12)
        u = C_l @ quat_to_dcm(q0).T @ L1[:, jet - 1]
        slew = math.acos(min(1.0, (np.trace(C @ quat_to_dcm(q0).T) - 1.0) / 2.0))
        assert slew == pytest.approx(math.acos(u @ d), abs=1e-9)  # no longer than the angle it must turn


def test_failed_jet_known_validation():
    assert CampaignConfig().failed_jet_known is False
    t = campaigns_from_dict({"campaign": {"fa": {"failed_jet": 3, "failed_jet_known": True}}})
    assert t["fa"].failed_jet_known is True
    for bad, what in (({"failed_jet": 3, "failed_jet_known": 1}, "true or false"),
                      ({"failed_jet_known": True}, "no jet fails")):
        with pytest.raises(ConfigError, match=r"campaign\.fa\.failed_jet_known: .*" + what) as e:
            campaigns_from_dict({"campaign": {"fa": bad}})
        assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match=r"campaign\.apf\.failed_jet_known: the guidance of apf"):
        PC.campaign("apf", 1, "unused", cc=CampaignConfig(failed_jet=1, failed_jet_known=True), progress=False)


def test_failed_jet_known_changes_the_flight(lib):
    """Jet 3 (+y body) is known failed. At t0 the guidance commands the attitude that points the
    dead jet out of the approach's plane (its predicted demand along it at most the tolerance,
    checked here on the demand's own closed loop, scipy-integrated), and it does not thrust until
    the slew is over: in the first second it spends less than the guidance told nothing, which thrusts
    from t0 at the attitude of t0."""
    from apogen.harness.check.reference import lvlh
    from apogen.harness.sim.fast_plant import FastPlant
    from apogen.harness.sim.runner import Guidance

    sc = SCENARIOS["final_approach"]
    p = FastPlant(sc, ideal=True)
    g = Guidance(sc, p)
    r, v = p.rel()
    q0 = p._q_ref
    assert PC.hold_fault_attitude(p, g, 3, 0.0, r, v, 0.1, 100.0)
    C_l, _ = lvlh(p.y[0:3], p.y[3:6])
    u = C_l @ quat_to_dcm(p._q_ref).T @ L1[:, 2]  # the dead jet's push direction, LVLH
    K = g.gain(sc.tf)[2]
    A = cwh_matrix(float(g.gain.entry["generation_parameters"]["n"]))
    sol = solve_ivp(lambda _, y: (A - np.vstack([np.zeros((3, 6)), K])) @ y, (0, 100), np.r_[r, v], rtol=1e-10,
                    atol=1e-12, dense_output=True)  # the loop's demand, continuous (the period is 0.1 s)
    t = np.linspace(0, 100, 2001)
    th = float(A[3, 4]) / 2 * t  # n t: the demand in the LVLH axes of t0
    Fl = -(K @ sol.sol(t))
    Ff = np.vstack([np.cos(th) * Fl[0] - np.sin(th) * Fl[1], np.sin(th) * Fl[0] + np.cos(th) * Fl[1], Fl[2]])
    assert float((u @ Ff).max()) <= fault.TOLERANCE
    assert float((C_l @ quat_to_dcm(q0).T @ L1[:, 2] @ Ff).max()) > 0.3  # the attitude of t0 needs it
    cc = CampaignConfig(failed_jet=3, t_end=1.0, ideal=True, undisturbed=True)
    d = D.draw(cc, 1, 0)
    known = PC.fly(sc, replace(cc, failed_jet_known=True), d, D.streams(1, 0)[1], plant="fast")
    blind = PC.fly(sc, cc, d, D.streams(1, 0)[1], plant="fast")
    assert known["status"] == blind["status"] == "ok"
    assert known["effort_mps"] < 0.9 * blind["effort_mps"]


@pytest.mark.slow
def test_each_known_failed_jet_arrives(lib):
    """Two samples of the documented dispersion set per jet, modelled actuators, every disturbance:
    every one ends within the 1 m success radius."""
    from apogen.project import CAMPAIGN_DISPERSIONS

    base = campaigns_from_dict({"campaign": {"fa": {k: v for k, v, _ in CAMPAIGN_DISPERSIONS}}})["fa"]
    for jet in range(1, 7):
        cc = replace(base, failed_jet=jet, failed_jet_known=True)
        for i in range(2):
            out = PC.fly(SCENARIOS["final_approach"], cc, D.draw(cc, 2011, i), D.streams(2011, i)[1], plant="fast")
            assert out["status"] == "ok" and out["final_range_m"] <= 1.0, (jet, i, out)
