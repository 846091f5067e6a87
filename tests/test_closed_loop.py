"""The closed-loop runner (apogen.harness.sim.closed_loop) with small toy laws written here."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import expm

from apogen.harness.sim.closed_loop import (ERR_RESULT, HANDOVER, OK, Scenario, coast_matrix, coast_stm,
                                 scenario_stm, simulate)

N_CWH = 0.0012
OMEGA_T = np.array([0.25, -0.25, 0.25])


class ToyLaw:
    """A plain obstacle-free APF (5-3, cwh form: dv = D min(1, bound/||D||) when phidot >= 0).
    method "aapf": the same law with the constant P = R'R / k of theta0 (the command
    -R'R eps - (xd - xfd)), returning HANDOVER once ||eps|| <= handover_radius.
    ``never_fire``: always coast. ``fail``: (step index, status) to return once."""

    def __init__(self, model="cwh", method="apf", *, k=0.002, bound=1.0, handover_radius=None,
                 never_fire=False, fail=None, init_status=OK):
        self.model, self.method = model, method
        self.k, self.bound, self.hr = k, bound, handover_radius
        self.never_fire, self.fail, self.init_status = never_fire, fail, init_status
        self.calls = 0
        self.state = {"effort": 0.0}

    def init(self, *, n=None, omega_t=None, T=None, theta0=None):
        self.init_args = dict(n=n, omega_t=omega_t, T=T, theta0=theta0)
        if self.method == "aapf":
            th = np.asarray(theta0, float)
            self.state = {"effort": 0.0, "theta": th.copy()}
        else:
            self.state = {"effort": 0.0}
        return self.init_status

    def step(self, dt, x, xd, xf, xfd, obs=None, obs_v=None, P=None):
        idx = self.calls
        self.calls += 1
        z = np.zeros(3)
        tau = z.copy() if self.model == "saa" else None
        if self.fail is not None and idx == self.fail[0]:
            return self.fail[1], z, tau
        eps = x - xf
        if self.method == "aapf":
            if self.hr is not None and np.linalg.norm(eps) <= self.hr:
                return HANDOVER, z, tau
            r11, r12, r13, r22, r23, r33 = self.state["theta"]
            R = np.array([[r11, r12, r13], [0, r22, r23], [0, 0, r33]])
            Pk = R.T @ R / self.k
        else:
            Pk = 0.5 * (P + P.T)
        grad = Pk @ eps
        phidot = grad @ xd - (Pk @ eps) @ xfd
        if self.never_fire or phidot < 0:
            return OK, z, tau
        D = -self.k * grad - (xd - xfd)
        nD = np.linalg.norm(D)
        dv = D * min(1.0, self.bound / nD) if nD > 0 else z
        self.state = dict(self.state, effort=self.state["effort"] + float(np.abs(dv).sum()))
        return OK, dv, tau


def factory(**kw):
    made = []

    def f(model, method):
        law = ToyLaw(model, method, **kw)
        made.append(law)
        return law

    f.made = made
    return f


def table51(method="apf", **kw):
    base = dict(model="cwh", method=method, x0=[-750.0, 500.0, -750.0], xd0=[0.5, -2.0, 0.0], dt=1.0,
                t_max=4000.0, n=N_CWH, T=1000.0, theta0=0.002 * np.array([1, 0, 0, 1, 0, 1.0]))
    base.update(kw)
    return Scenario(**base)


@pytest.mark.parametrize("model", ["cwh", "saa"])
def test_coasting_is_exact(model):
    if model == "cwh":
        sc = table51(t_max=1500.0, dt=3.0)
    else:
        sc = Scenario("saa", "apf", [0.1, -0.05, 0.2], [0.01, 0.02, -0.03], dt=0.05, t_max=20.0,
                      omega_t=OMEGA_T)
    A = coast_matrix(model, n=sc.n, omega_t=sc.omega_t)
    res = simulate(factory(never_fire=True), sc, scenario_stm(sc))
    assert res.t[-1] == pytest.approx(sc.t_max)
    assert len(res.t) == int(round(sc.t_max / sc.dt)) + 1
    exact = expm(A * res.t[-1]) @ np.concatenate([sc.x0, sc.xd0])
    got = np.concatenate([res.x[-1], res.xd[-1]])
    assert np.max(np.abs(got - exact)) <= 1e-12 * max(1.0, np.max(np.abs(exact)))
    # every recorded instant, too
    for k in (1, len(res.t) // 2):
        ek = expm(A * res.t[k]) @ np.concatenate([sc.x0, sc.xd0])
        assert np.allclose(np.concatenate([res.x[k], res.xd[k]]), ek, rtol=0, atol=1e-12 * max(1, abs(ek).max()))
    assert res.n_impulses == 0 and res.final_effort == 0.0
    assert np.all(res.dv == 0)
    if model == "saa":
        assert res.tau.shape == (len(res.t), 3)


def test_settling_and_cost_bookkeeping():
    sc = table51(P=np.eye(3))
    res = simulate(factory(), sc, scenario_stm(sc))
    rng_ = np.linalg.norm(res.x - sc.xf, axis=1)
    inside = np.flatnonzero(rng_ <= sc.settle_radius)
    assert inside.size, "toy APF should settle within 4000 s"
    ks = inside[0]
    assert res.settle_time == pytest.approx(res.t[ks])
    # effort[k] is the effort before t_k: the commands of instants < k
    l1 = np.abs(res.dv).sum(axis=1)
    assert np.allclose(res.effort, np.concatenate([[0.0], np.cumsum(l1)[:-1]]), rtol=1e-13, atol=1e-13)
    assert res.cost_at_settle == pytest.approx(l1[:ks].sum(), rel=1e-13)
    assert res.final_effort == pytest.approx(l1.sum(), rel=1e-13)
    assert res.n_impulses == np.count_nonzero(l1)
    assert res.final_range == pytest.approx(rng_[-1])
    assert res.handover_time is None and res.theta is None and res.tau is None
    assert res.min_obstacle_distance is None and not res.hit
    # bounded impulses
    assert np.all(np.linalg.norm(res.dv, axis=1) <= 1.0 + 1e-12)
    # the propagation between impulses is phi applied to the post-impulse state
    phi = scenario_stm(sc)
    k = 10
    nxt = phi @ np.concatenate([res.x[k], res.xd[k] + res.dv[k]])
    assert np.allclose(nxt, np.concatenate([res.x[k + 1], res.xd[k + 1]]), rtol=0, atol=1e-12)

    # stop_at_settle: the same run cut at the settling instant, no command there
    res2 = simulate(factory(), table51(P=np.eye(3), stop_at_settle=True), phi)
    assert len(res2.t) == ks + 1
    assert res2.settle_time == res.settle_time and res2.cost_at_settle == res.cost_at_settle
    assert np.array_equal(res2.x, res.x[:ks + 1])
    assert np.all(res2.dv[-1] == 0)
    assert res2.final_effort == pytest.approx(res.cost_at_settle)


def test_never_settles_and_obstacles():
    obs = np.array([[-750.0, 500.0, -700.0], [1e6, 0, 0]])
    sc = table51(t_max=50.0, obstacles=obs, hit_radius=60.0)
    res = simulate(factory(never_fire=True), sc, scenario_stm(sc))
    assert res.settle_time is None and res.cost_at_settle is None
    d = np.linalg.norm(res.x[:, None, :] - obs[None], axis=2).min()
    assert res.min_obstacle_distance == pytest.approx(d) and d <= 50.0 + 1e-9
    assert res.hit
    res = simulate(factory(never_fire=True), table51(t_max=50.0, obstacles=obs, hit_radius=10.0), scenario_stm(sc))
    assert not res.hit


def test_obstacles_are_passed_static():
    seen = []

    class Spy(ToyLaw):
        def step(self, dt, x, xd, xf, xfd, obs=None, obs_v=None, P=None):
            seen.append((np.array(obs), np.array(obs_v), None if P is None else np.array(P)))
            return super().step(dt, x, xd, xf, xfd, obs, obs_v, P)

    obs = np.arange(12.0).reshape(4, 3) * 1e4
    sc = table51(t_max=3.0, obstacles=obs, P=2 * np.eye(3))
    simulate(lambda m, me: Spy(m, me), sc, scenario_stm(sc))
    assert len(seen) == 3
    for o, ov, P in seen:
        assert np.array_equal(o, obs) and np.all(ov == 0) and np.array_equal(P, 2 * np.eye(3))


def test_handover_switches_to_frozen_apf():
    theta0 = np.array([0.05, 0.01, -0.005, 0.045, 0.004, 0.05])
    sc = table51("aapf", theta0=theta0, t_max=4000.0)
    phi = scenario_stm(sc)
    ref = simulate(factory(), sc, phi)                      # toy AAPF without hand-over
    f = factory(handover_radius=60.0)
    res = simulate(f, sc, phi)
    r = np.linalg.norm(res.x, axis=1)
    kh = np.flatnonzero(r <= 60.0)[0]
    assert res.handover_time == pytest.approx(res.t[kh])
    assert [(l.model, l.method) for l in f.made] == [("cwh", "aapf"), ("cwh", "apf")]
    assert f.made[1].init_args == dict(n=None, omega_t=None, T=None, theta0=None)  # cwh APF init takes nothing
    # the fallback APF with P = R'R / k is the same law: identical trajectory and total effort
    assert np.allclose(res.x, ref.x, rtol=0, atol=1e-9)
    assert np.allclose(res.dv, ref.dv, rtol=0, atol=1e-12)
    assert res.final_effort == pytest.approx(ref.final_effort, rel=1e-12)
    assert res.settle_time == ref.settle_time and res.cost_at_settle == pytest.approx(ref.cost_at_settle)
    assert np.all(res.theta == theta0)                      # frozen (and constant for the toy)
    assert f.made[1].calls == len(res.t) - 1 - kh           # the APF steps from the hand-over instant on
    # effort before the hand-over belongs to the AAPF, after to the APF; the sum is reported
    assert f.made[0].state["effort"] + f.made[1].state["effort"] == pytest.approx(res.final_effort)


def test_handover_saa_inits_apf_with_omega_t():
    sc = Scenario("saa", "aapf", [0.1, -0.05, 0.2], [0.0, 0.0, 0.0], dt=0.1, t_max=5.0, omega_t=OMEGA_T,
                  T=5.0, theta0=0.002 * np.array([1, 0, 0, 1, 0, 1.0]))
    f = factory(handover_radius=10.0)     # hands over at once
    res = simulate(f, sc, scenario_stm(sc))
    assert res.handover_time == 0.0
    assert np.array_equal(f.made[1].init_args["omega_t"], OMEGA_T)
    assert f.made[1].init_args["T"] is None and f.made[1].init_args["theta0"] is None
    assert f.made[0].init_args["T"] == 5.0


def test_error_status_raises():
    sc = table51(t_max=100.0, dt=2.0)
    with pytest.raises(RuntimeError, match=r"ERR_RESULT.*t = 10 s"):
        simulate(factory(fail=(5, ERR_RESULT)), sc, scenario_stm(sc))
    # HANDOVER from an APF law is an error too
    with pytest.raises(RuntimeError, match="HANDOVER"):
        simulate(factory(fail=(0, HANDOVER)), sc, scenario_stm(sc))
    with pytest.raises(RuntimeError, match="init returned ERR_DOMAIN"):
        simulate(factory(init_status=2), sc, scenario_stm(sc))
    with pytest.raises(ValueError):
        Scenario("xyz", "apf", [0, 0, 0], [0, 0, 0])


def test_numpy_reference_apf_table51_settles():
    from apogen.config import Config
    from apogen.harness.campaign.runner import OBSTACLES_14
    from apogen.harness.check.guidance_ref import NumpyLaw

    cfg = Config()
    sc = table51(obstacles=OBSTACLES_14, P=np.eye(3))
    phi = coast_stm(coast_matrix("cwh", n=N_CWH), sc.dt)
    res = simulate(lambda m, me: NumpyLaw(m, me, cfg.guidance[m]), sc, phi)
    assert res.settle_time is not None and res.settle_time <= 4000.0
    assert 0 < res.cost_at_settle < 100.0
    assert not res.hit and res.min_obstacle_distance > 10.0
