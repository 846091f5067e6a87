"""Actuator models (apogen.harness.sim.actuators) against independent computations."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import nnls

from apogen.harness.sim.actuators import (
    L1,
    ReactionWheels,
    ThrusterBank,
    ThrusterConfig,
    WheelConfig,
    allocate,
    fixup,
    min_norm,
    shape,
)

RNG = np.random.default_rng(20110805)
L1_INDEP = np.array([[1, -1, 0, 0, 0, 0], [0, 0, 1, -1, 0, 0], [0, 0, 0, 0, 1, -1]], float)


# ------------------------------------------------------------------------------- thrusters


def _qp_min_norm_nonneg(F):
    """min ||f||^2 s.t. L1 f = F, f >= 0 as a tiny QP solved exactly by active-set enumeration:
    for every subset of jets allowed to fire, the min-norm solution on that subset (lstsq);
    the feasible one (f >= 0, L1 f = F) of least norm. Independent of the seed's fix-up."""
    best = None
    for mask in range(1, 64):
        free = [j for j in range(6) if mask >> j & 1]
        x = np.linalg.lstsq(L1_INDEP[:, free], F, rcond=None)[0]
        f = np.zeros(6)
        f[free] = x
        if f.min() < -1e-12 or np.abs(L1_INDEP @ f - F).max() > 1e-10:
            continue
        if best is None or f @ f < best @ best:
            best = f
    assert best is not None
    return best


def test_config_numbers():
    c = ThrusterConfig()
    assert c.f_max_newton == pytest.approx(math.sqrt(3) * 100) and c.f_db_newton == pytest.approx(1.0)
    n = ThrusterConfig(per_unit_mass=False)
    assert n.f_max_newton == pytest.approx(math.sqrt(3)) and n.f_db_newton == pytest.approx(0.01)
    w = WheelConfig()
    assert (w.inertia, w.coulomb, w.viscous, w.accel_max, w.speed_max) == (0.625, 7.06e-4, 1.16e-5, 100.0, 524.0)
    np.testing.assert_array_equal(L1, L1_INDEP)
    with pytest.raises(ValueError):
        ThrusterConfig(f_db=2.0, f_max=1.0)


def test_allocation_random():
    cfg = ThrusterConfig()
    scales = 10.0 ** RNG.uniform(-2, 1.5, 1000)
    Fs = RNG.uniform(-1, 1, (1000, 3)) * scales[:, None]
    for F in Fs:
        fm = min_norm(F)
        np.testing.assert_allclose(fm, np.linalg.lstsq(L1_INDEP, F, rcond=None)[0], atol=1e-12)
        f = allocate(F)
        assert np.all(f >= 0.0)
        assert np.max(np.abs(L1_INDEP @ f - F)) <= 1e-12
        q = _qp_min_norm_nonneg(F)
        np.testing.assert_allclose(f, q, rtol=0, atol=1e-12 * max(1.0, np.abs(F).max()))
        # and a non-negative solution exists at all (NNLS residual zero)
        assert nnls(L1_INDEP, F)[1] <= 1e-10 * max(1.0, np.abs(F).max())
        # no limit active (every non-zero jet inside [f_db, f_max]) -> shaping changes nothing
        nz = f[f > 0]
        if np.all((nz >= cfg.f_db_newton) & (nz <= cfg.f_max_newton)):
            assert np.max(np.abs(L1_INDEP @ shape(f, cfg) - F)) <= 1e-12


def test_fixup_as_stated():
    # literal piecewise rule of section 3.2.1 on hand-made pairs (not only min-norm input)
    f = np.array([2.0, -1.0, -3.0, 0.5, 0.0, 0.0])
    np.testing.assert_array_equal(fixup(f), [3.0, 0.0, 0.0, 3.5, 0.0, 0.0])
    np.testing.assert_array_equal(fixup([2.0, 1.0, -1.0, -2.0, 0.0, 4.0]), [0, 0, 0, 0, 0, 4.0])
    np.testing.assert_array_equal(allocate([3.0, -2.0, 0.0]), [3.0, 0, 0, 2.0, 0, 0])


def _switch(x, fmax, fdb):
    if x > fmax:
        return fmax
    if x < fdb:
        return 0.0
    return x


def test_saturation_and_deadband():
    for cfg in (ThrusterConfig(), ThrusterConfig(per_unit_mass=False)):
        fmax, fdb = cfg.f_max_newton, cfg.f_db_newton
        for F in RNG.normal(0, 3 * fmax, (300, 3)):
            f = shape(allocate(F), cfg)
            assert np.all(f <= fmax) and np.all(f >= 0)
            ref = [_switch(x, fmax, fdb) for x in allocate(F)]
            np.testing.assert_array_equal(f, ref)
        big = shape(allocate([10 * fmax, -10 * fmax, 0.5 * fmax]), cfg)
        np.testing.assert_allclose(big, [fmax, 0, 0, fmax, 0.5 * fmax, 0])
        small = shape(allocate([0.5 * fdb, -0.99 * fdb, 2 * fdb]), cfg)
        np.testing.assert_allclose(small, [0, 0, 0, 0, 2 * fdb, 0])


def _integrate(bank, t0, t1, y0, **kw):
    """Integrate the lag across the bank's switch times (events); returns dense pieces."""
    pieces, t, y = [], t0, np.asarray(y0, float)
    while t < t1:
        te = min(bank.next_switch_time(t), t1)
        sol = solve_ivp(bank.derivative, (t, te), y, dense_output=True, **kw)
        pieces.append((t, te, sol.sol))
        t, y = te, sol.y[:, -1]
    return pieces


def _eval(pieces, t):
    for a, b, s in pieces:
        if a <= t <= b:
            return s(t)
    raise ValueError(t)


def test_lag_step_closed_form():
    cfg = ThrusterConfig(per_unit_mass=False)
    bank = ThrusterBank(cfg)
    t0, t3, c, c2 = 0.2, 0.35, 1.5, 0.4
    y = bank.initial_state()
    p1 = _integrate(bank, 0.0, t0, y, rtol=1e-12, atol=1e-14)
    bank.command(t0, [c, 0.0, -c])
    p2 = _integrate(bank, t0, t3, _eval(p1, t0), rtol=1e-12, atol=1e-14)
    bank.command(t3, [c2, 0.0, -c2])
    p3 = _integrate(bank, t3, 0.6, _eval(p2, t3), rtol=1e-12, atol=1e-14)
    d = cfg.delay

    def ref(t):   # closed form of a delayed step up at t0 then down at t3
        up = 0.0 if t < t0 + d else c * (1 - math.exp(-100 * (t - t0 - d)))
        if t < t3 + d:
            return up
        a = c * (1 - math.exp(-100 * (t3 - t0)))
        return c2 + (a - c2) * math.exp(-100 * (t - t3 - d))

    for pieces, a, b in ((p1, 0.0, t0), (p2, t0, t3), (p3, t3, 0.6)):
        for t in np.linspace(a, b, 400):
            f = _eval(pieces, t)
            assert abs(f[0] - ref(t)) <= 1e-8 and abs(f[5] - ref(t)) <= 1e-8
            assert np.all(np.abs(f[[1, 2, 3, 4]]) <= 1e-14)
            np.testing.assert_allclose(bank.force(f), [f[0], 0, -f[5]])


def test_delay_switch_times():
    bank = ThrusterBank()
    t = 0.37
    assert bank.next_switch_time(0.0) == math.inf
    f = bank.command(t, [5.0, 0, 0])
    assert bank.next_switch_time(t) == t + 0.001
    assert bank.next_switch_time(t + 0.0005) == t + 0.001
    np.testing.assert_array_equal(bank.commanded(np.nextafter(t + 0.001, 0)), np.zeros(6))
    np.testing.assert_array_equal(bank.commanded(t + 0.001), f)
    assert bank.next_switch_time(t + 0.001) == math.inf
    # two commands inside one delay (control period 0.4 ms): both switches reported, in order
    bank.command(t + 0.0004, [0, 3.0, 0])
    bank.command(t + 0.0008, [0, 0, 2.0])
    times = []
    s = t
    while (s := bank.next_switch_time(s)) < math.inf:
        times.append(s)
    assert times == [t + 0.001, t + 0.0004 + 0.001, t + 0.0008 + 0.001]
    np.testing.assert_array_equal(bank.commanded(t + 0.0014)[2], 3.0)
    with pytest.raises(ValueError):
        bank.command(t, [0, 0, 0])


def test_thruster_ideal():
    bank = ThrusterBank(ideal=True)
    F = np.array([-0.123, 4.5, 1e-4])
    bank.command(1.0, F)
    np.testing.assert_array_equal(bank.force(np.zeros(6), t=1.0), F)
    np.testing.assert_array_equal(bank.force(np.zeros(6)), F)
    np.testing.assert_array_equal(bank.force(np.zeros(6), t=0.5), np.zeros(3))
    assert np.all(bank.derivative(1.0, np.ones(6)) == 0) and bank.next_switch_time(1.0) == math.inf


# ------------------------------------------------------------------------------- wheels


def _spin_down_closed_form(W0, t, I=0.625, cc=7.06e-4, cv=1.16e-5):
    """I dW/dt = -cv W - cc sign(W) until W = 0, then rest."""
    a = cc / cv
    ts = (I / cv) * math.log((abs(W0) + a) / a)
    if t >= ts:
        return 0.0, ts
    return math.copysign((abs(W0) + a) * math.exp(-cv * t / I) - a, W0), ts


@pytest.mark.slow  # about 8 s: the slower tier
def test_wheel_spin_down():
    rw = ReactionWheels()
    w = rw.config.friction_width
    W0 = np.array([100.0, -50.0, 5.0])
    tend = 6.0e4
    sol = solve_ivp(lambda t, y: rw.derivative(y, np.zeros(3)), (0, tend), W0,
                    rtol=1e-11, atol=1e-12, dense_output=True)
    for k in range(3):
        _, ts = _spin_down_closed_form(W0[k], 0.0)
        for t in np.linspace(0, ts, 300):
            ref, _ = _spin_down_closed_form(W0[k], t)
            if abs(ref) > 30 * w:      # tanh(30) = sign to 2e-26: only integration error here
                assert abs(sol.sol(t)[k] - ref) <= 1e-7 * abs(W0[k]) + 1e-9
        # near the stop the smooth sign decelerates less; it is below w a few 1/(cc/(I w)) later
        tau = rw.config.inertia * w / rw.config.coulomb
        assert abs(sol.sol(ts)[k]) <= 3 * w
        assert abs(sol.sol(min(ts + 10 * tau, tend))[k]) <= 1e-3 * w
    # body receives the friction torque (momentum conserved with no motor torque)
    Om = np.array([100.0, -50.0, 5.0])
    np.testing.assert_allclose(rw.body_torque(Om, np.zeros(3)),
                               7.06e-4 * np.sign(Om) + 1.16e-5 * Om, rtol=1e-12)


def test_wheel_limits_and_ideal():
    rw = ReactionWheels()
    Om = np.array([10.0, -20.0, 0.0])
    # a big command is clipped to 100 rad/s^2; the body gets -I * that
    tau = np.array([-100.0, 80.0, 1e-3])
    acc = rw.derivative(Om, tau)
    assert acc[0] == 100.0 and acc[1] == -100.0
    np.testing.assert_allclose(acc[2], (-1e-3 - 0.0) / 0.625, rtol=1e-12)
    np.testing.assert_allclose(rw.body_torque(Om, tau)[:2], [-62.5, 62.5])
    # small command: body torque = tau_c + friction
    tau = np.array([0.01, -0.02, 0.005])
    Om = np.array([200.0, -300.0, 400.0])
    fr = 7.06e-4 * np.sign(Om) + 1.16e-5 * Om
    np.testing.assert_allclose(rw.body_torque(Om, tau), tau + fr, rtol=1e-12)
    # speed saturates at 524 rad/s (event-based, then clamped), from 500 at 100 rad/s^2
    t, y, tau = 0.0, np.array([500.0, -500.0, 0.0]), np.array([-200.0, 200.0, 0.0])
    while t < 1.0:
        sol = solve_ivp(lambda s, x: rw.derivative(x, tau), (t, 1.0), y, rtol=1e-10, atol=1e-10,
                        events=rw.speed_events(0, y))
        t, y = sol.t[-1], rw.clip_speed(sol.y[:, -1])
        if sol.status == 1:
            assert abs(t - 0.24) <= 1e-8
    np.testing.assert_allclose(y[:2], [524.0, -524.0])
    # the event leaves a wheel within the root tolerance of the limit; the restart puts it on it
    np.testing.assert_array_equal(rw.clip_speed([524.0 * (1 - 1e-12), -524.0 * (1 - 1e-10), 600.0, 523.0]),
                                  [524.0, -524.0, 524.0, 523.0])
    np.testing.assert_array_equal(rw.derivative(y, tau)[:2], [0.0, 0.0])
    np.testing.assert_array_equal(rw.body_torque(y, tau)[:2], [0.0, 0.0])
    assert rw.derivative(y, -tau)[0] < 0    # the command reversed leaves the limit
    assert ReactionWheels(WheelConfig(speed_max=5000 * 2 * math.pi / 60)).config.speed_max < 524
    # ideal: exactly tau_c, wheels integrate the matching momentum
    ideal = ReactionWheels(ideal=True)
    tau = np.array([123.0, -1e-7, 0.3])
    omega = np.array([0.1, -0.2, 0.05])
    np.testing.assert_array_equal(ideal.body_torque(Om, tau, omega), tau)
    h = ideal.momentum(Om)
    np.testing.assert_allclose(ideal.derivative(Om, tau, omega), (-tau - np.cross(omega, h)) / 0.625)


def test_wheel_gyro_feedforward_and_momentum():
    rw = ReactionWheels()
    for _ in range(200):
        Om = RNG.uniform(-600, 600, 3)
        tau = RNG.normal(0, 30, 3)
        omega = RNG.normal(0, 0.2, 3)
        acc = rw.derivative(Om, tau, omega)
        h = 0.625 * Om
        # internal torque: body torque + dh/dt + omega x h = 0 whatever the limits
        np.testing.assert_allclose(rw.body_torque(Om, tau, omega) + 0.625 * acc + np.cross(omega, h),
                                   0.0, atol=1e-10)
        assert np.all(np.abs(acc) <= 100.0)
    # no limit active: body gets tau_c + friction, the gyroscopic term is compensated
    Om = np.array([50.0, -30.0, 10.0])
    omega = np.array([0.01, 0.02, -0.03])
    tau = np.array([0.1, 0.2, -0.1])
    fr = 7.06e-4 * np.sign(Om) + 1.16e-5 * Om
    np.testing.assert_allclose(rw.body_torque(Om, tau, omega), tau + fr, rtol=1e-12, atol=1e-15)
    comp = ReactionWheels(WheelConfig(friction_feedforward=True))
    np.testing.assert_allclose(comp.body_torque(Om, tau, omega), tau, rtol=1e-12, atol=1e-15)
