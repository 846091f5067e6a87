"""The closed-loop plant runner (apogen.harness.sim.plant): relative states, CWH validation of the
two-body plant, force tracking of one impulse, and a short APF run with the generated C."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from apogen.harness.sim import plant as ps
from apogen.harness.sim.environment import MU_EARTH, PlantConfig, quat_from_axis_angle, quat_to_dcm

R0 = 7.0e6
RT = np.array([R0, 0.0, 0.0])
VT = np.array([0.0, math.sqrt(MU_EARTH / R0), 0.0])
N0 = math.sqrt(MU_EARTH / R0**3)


def test_relative_lvlh_round_trip():
    rng = np.random.default_rng(5)
    sc = ps.SCENARIOS["apf"]
    yt = np.concatenate([np.array(sc.target_r) * 1e3, np.array(sc.target_v) * 1e3])
    for _ in range(5):
        r, v = rng.normal(0, 500, 3), rng.normal(0, 1, 3)
        rc, vc = ps.lvlh_to_eci(yt, r, v)
        r2, v2 = ps.relative_lvlh(yt, np.concatenate([rc, vc]))
        assert np.allclose(r2, r, atol=1e-8) and np.allclose(v2, v, atol=1e-11)
        dr, dv = ps.lvlh_to_eci_diff(yt, r, v)
        r3, v3 = ps.relative_lvlh_diff(yt, dr, dv)
        assert np.allclose(r3, r, atol=1e-9) and np.allclose(v3, v, atol=1e-12)
    # a chaser on the same circular orbit a little ahead sits on +y with zero LVLH rate
    th = 1e-4
    rc = R0 * np.array([math.cos(th), math.sin(th), 0.0])
    vc = VT[1] * np.array([-math.sin(th), math.cos(th), 0.0])
    r, v = ps.relative_lvlh(np.concatenate([RT, VT]), np.concatenate([rc, vc]))
    assert r[1] == pytest.approx(R0 * math.sin(th), rel=1e-12)
    assert r[0] == pytest.approx(R0 * (math.cos(th) - 1.0), rel=1e-6)  # the circle's sag
    assert np.abs(v).max() < 1e-9


def test_dcm_to_quat_inverts_quat_to_dcm():
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, 2 * math.pi))
        q2 = ps.dcm_to_quat(quat_to_dcm(q))
        assert np.allclose(q2, q if q[3] >= 0 else -q, atol=1e-12)


def test_two_body_relative_motion_matches_cwh_stm():
    """Undisturbed plant, no control, circular target: after 600 s the LVLH relative state
    matches phi_CWH(n, 600) x0 to the linearisation error, which is quadratic in separation."""
    from apogen.harness.build.laws import library

    st, phi = library().functions["cwh_stm"](N0, 600.0)
    assert st == 0
    d0 = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    u0 = np.array([0.2, 0.5, -0.4])
    errs = []
    for d in (10.0, 100.0, 1000.0):
        sc = ps.coast_scenario(RT, VT, d * d0, d * N0 * u0, 600.0, rtol=1e-12, atol_scale=1e-3)
        pl = ps.Plant(sc, ideal=True, cfg=PlantConfig.undisturbed())
        x0 = np.concatenate(pl.rel())
        pl.advance(600.0)
        x = np.concatenate(pl.rel())
        err = np.abs(x - phi @ x0)
        errs.append(err[:3].max())
        assert err[:3].max() < 5e-8 * d * d  # ~3.2e-8 d^2 m measured
        assert err[3:].max() < 2e-10 * d * d
    for a, b in zip(errs, errs[1:]):
        assert 80.0 < b / a < 120.0  # ~100 per decade of separation


def test_one_impulse_force_tracking_ideal():
    """Ideal thrusters: F = m dv/dt over one period changes the LVLH relative velocity by dv
    (to first order: the coast difference is O(n dv dt))."""
    sc = ps.coast_scenario(RT, VT, [100.0, -200.0, 50.0], [0.1, 0.0, -0.05], 10.0)
    cfg = PlantConfig.undisturbed()
    dv = np.array([0.2, -0.1, 0.05])
    dt = 1.0
    coast = ps.Plant(sc, ideal=True, cfg=cfg)
    fired = ps.Plant(sc, ideal=True, cfg=cfg)
    fired.command_force_lvlh(fired.m * dv / dt)
    coast.advance(dt)
    fired.advance(dt)
    fired.command_force_lvlh(np.zeros(3))
    got = fired.rel()[1] - coast.rel()[1]
    assert np.abs(got - dv).max() < 2e-3 * np.linalg.norm(dv)
    # the position moved by about dv dt / 2 (constant acceleration over the period)
    assert np.allclose(fired.rel()[0] - coast.rel()[0], dv * dt / 2, atol=2e-3)
    # the delivered delta-v is the 1-norm of the command in the thruster (body) axes
    from apogen.harness.check.reference import lvlh

    C_l, _ = lvlh(RT, VT)
    dv_body = quat_to_dcm(sc.q_chaser) @ (C_l.T @ dv)
    assert fired.y[fired.i_e] == pytest.approx(np.abs(dv_body).sum(), rel=1e-3)


@pytest.mark.slow  # the default tier's budget: a longer flight, report or build
def test_short_apf_run_with_generated_c():
    """The Table 8-5 run for 200 s with the committed generation (its bound: ||dv|| <= 1 m/s)."""
    from dataclasses import replace

    seen = []
    sc = replace(ps.SCENARIOS["apf"], guidance_params=None)
    res = ps.run(sc, progress=False, t_end=200.0, on_step=lambda k, t, pl, st: seen.append(st))
    assert seen and all(s == ps.OK for s in seen)
    assert res.statuses == {"0": 200}
    fmax = ps.ThrusterConfig(mass=100.0).f_max_newton
    # the lag output of a shaped command stays in [0, f_max] up to the integrator's atol (1e-7 N)
    assert res.thrust_jets.min() >= -1e-6 and res.thrust_jets.max() <= fmax + 1e-6
    assert np.all(np.linalg.norm(res.thrust_cmd, axis=1) <= 100.0 * 1.0 + 1e-9)  # ||dv|| <= 1 m/s
    r = np.linalg.norm(res.r, axis=1)
    assert r[0] == pytest.approx(np.linalg.norm([0.619937, -0.456790, 0.396259]) * 1e3, rel=2e-3)
    assert r[-1] < r[0]  # approaching
    assert res.effort > 0.0 and np.isfinite(res.effort)
    assert res.att_err.max() < 1e-2  # deg: the hold keeps the thrust directions
    assert res.min_obstacle_distance is None


def test_fast_attitude_and_wheel_paths_match_the_reference_forms():
    """Plant.attitude_torque (float quaternion product) equals the eigenaxis law on the DCM-based
    error; Plant._wheels equals ReactionWheels.derivative / body_torque with omega supplied."""
    rng = np.random.default_rng(3)
    for ideal in (False, True):
        pl = ps.Plant(ps.SCENARIOS["apf"], ideal=ideal)
        J = pl.body.J
        for _ in range(10):
            q = quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, 2 * math.pi))
            w = rng.normal(0, 0.05, 3)
            qe = ps.attitude_error(q, pl.C_ref)
            ref = -ps.K_EIG * J @ qe[:3] - ps.C_EIG * J @ w + np.cross(w, J @ w)
            assert np.allclose(pl.attitude_torque(q, w), ref, rtol=1e-12, atol=1e-12)
            Om, tau = rng.normal(0, 50, 3), rng.normal(0, 5, 3)
            dOm, tb = pl._wheels(Om, tau, w)
            assert np.allclose(dOm, pl.wheels.derivative(Om, tau, w), rtol=1e-12, atol=1e-12)
            assert np.allclose(tb, pl.wheels.body_torque(Om, tau, w), rtol=1e-12, atol=1e-12)


def test_simulate_command_writes_histories_and_figures(tmp_path):
    from conftest import run_cli

    import json

    js = tmp_path / "summary.json"
    res = run_cli("simulate", "final_approach", "--t-end", "3", "--dt", "0.2", "--quiet", "--ideal",
                  "--undisturbed", "--out", str(tmp_path), "--json", str(js))
    assert res.returncode == 0, res.stderr
    assert "final range" in res.stdout and "ideal actuators, two-body gravity only" in res.stdout
    (summary,) = json.loads(js.read_text())
    assert summary["name"] == "final_approach" and summary["ideal"] and not summary["disturbed"]
    data0 = np.load(tmp_path / "final_approach.npz")
    assert summary["final_range"] == pytest.approx(np.linalg.norm(data0["r"][-1]), rel=1e-12)
    data = np.load(tmp_path / "final_approach.npz")
    assert data["t"][-1] >= 3.0 - 1e-9 and np.allclose(np.diff(data["t"]), 0.2)
    pngs = list(tmp_path.glob("final_approach_*.png"))
    assert len(pngs) == 3 and all(p.stat().st_size > 10000 for p in pngs)


def test_two_body_relative_motion_matches_the_elliptic_stm():
    """Undisturbed plant, no control, target on an e = 0.1 orbit: over 1 rad of true anomaly the
    LVLH relative state, with rates per radian, matches the generated apo_ell_stm to the
    linearisation error, quadratic in the separation."""
    from apogen.harness.build.laws import library
    from apogen.harness.check.reference import kepler_state, time_of_flight

    a, e, th0, th1 = 7.0e6, 0.1, 0.3, 1.3
    rt, vt = kepler_state(a, e, th0, mu=MU_EARTH)
    st, phi = library().functions["ell_stm"](e, th0, th1)
    assert st == 0
    T = time_of_flight(a, e, th0, th1, mu=MU_EARTH)

    def theta_rate(r, v):
        return np.linalg.norm(np.cross(r, v)) / (r @ r)

    d0 = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    u0 = np.array([0.2, 0.5, -0.4])
    errs = []
    for d in (10.0, 100.0, 1000.0):
        w0 = theta_rate(rt, vt)
        sc = ps.coast_scenario(rt, vt, d * d0, d * w0 * u0, T, rtol=1e-12, atol_scale=1e-3)
        pl = ps.Plant(sc, ideal=True, cfg=PlantConfig.undisturbed())
        r0, v0 = pl.rel()
        pl.advance(T)
        r1, v1 = pl.rel()
        yt = pl.y[:6]
        x0 = np.concatenate([r0, v0 / w0])
        x1 = np.concatenate([r1, v1 / theta_rate(yt[:3], yt[3:6])])
        err = np.abs(x1 - phi @ x0)
        errs.append(err[:3].max())
    for a_, b_ in zip(errs, errs[1:]):
        assert 70.0 < b_ / a_ < 130.0, errs  # ~100 per decade of separation
    assert errs[0] < 1e-5  # 10 m apart: micrometres


def _cwh_matrix(n):
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    A[3, 0], A[5, 2] = 3 * n * n, -n * n
    A[3, 4], A[4, 3] = 2 * n, -2 * n
    return A


def test_obstacle_is_seen_by_the_generated_apf_and_avoided():
    """A chaser drifting along V-bar straight at an uncontrolled obstacle spacecraft: coasting
    (CWH, scipy expm) it would pass within a few metres; flown by the generated APF (committed
    generation: psi 1.5e5, sigma 1e4 m^2) with the obstacle's plant state in slot 0 it turns
    away at once and keeps clear. The obstacle's own relative motion is the CWH coast."""
    from scipy.linalg import expm

    x_c = (np.array([0.0, -160.0, 0.0]), np.array([0.0, 0.4, 0.0]))
    x_o = (np.array([8.0, -100.0, 0.0]), np.zeros(3))
    t_end = 150.0
    sc = ps.relative_scenario(RT, VT, *x_c, t_end, kind="apf", name="obstacle_test", obstacle=x_o)
    res = ps.run(sc, progress=False, cfg=PlantConfig.undisturbed())
    assert res.statuses == {"0": int(t_end)}
    # the reference: both coast
    ts = res.t
    phis = [expm(_cwh_matrix(N0) * t) for t in ts]
    ref_c = np.array([(P @ np.concatenate(x_c))[:3] for P in phis])
    ref_o = np.array([(P @ np.concatenate(x_o))[:3] for P in phis])
    assert np.linalg.norm(ref_c - ref_o, axis=1).min() < 5.0
    # the plant's obstacle coasts as CWH predicts (linearisation error at 100 m: < 1 mm)
    assert np.abs(res.obs_r - ref_o).max() < 1e-3
    assert np.allclose(res.obs_dist, np.linalg.norm(res.r - res.obs_r, axis=1))
    # the first command points away from the obstacle, and the chaser keeps clear
    away = (x_c[0] - x_o[0]) / np.linalg.norm(x_c[0] - x_o[0])
    assert res.thrust_cmd[0] @ away > 0.9 * np.linalg.norm(res.thrust_cmd[0])
    assert res.min_obstacle_distance > 40.0


def test_wheel_speed_limit_events_conserve_angular_momentum():
    """A chaser spun up to 1.5 rad/s about body x, the eigenaxis hold through the modelled wheels:
    each wheel runs into its 524 rad/s limit (a terminal event, restarted from the clipped
    state, on the limit) and stays there; the wheels never exceed the
    limit, and with no external torque the inertial angular momentum of body plus wheels is
    conserved through the events."""
    sc = ps.coast_scenario(RT, VT, [0.0, -50.0, 0.0], np.zeros(3), 20.0)
    pl = ps.Plant(sc, ideal=False, cfg=PlantConfig.undisturbed())
    ic = pl.i_c
    pl.y[ic + 10:ic + 13] = [1.5, 0.0, 0.0]
    Ifw, smax = pl.wheels.config.inertia, pl.wheels.config.speed_max

    def H(y):
        q, w, Om = y[ic + 6:ic + 10], y[ic + 10:ic + 13], y[pl.i_w:pl.i_w + 3]
        return quat_to_dcm(q).T @ (pl.J @ w + Ifw * Om)

    H0 = H(pl.y)
    peak = np.zeros(3)
    for t in np.arange(1.0, 20.5, 1.0):
        pl.advance(t)
        Om = pl.y[pl.i_w:pl.i_w + 3]
        peak = np.maximum(peak, np.abs(Om))
        assert np.abs(Om).max() <= smax * (1 + 1e-12)
        assert np.linalg.norm(H(pl.y) - H0) < 1e-6 * np.linalg.norm(H0)
    assert np.count_nonzero(peak >= smax * (1 - 1e-9)) == 3  # z at 7.0 s, x at 8.7 s, y at 11.0 s


@pytest.mark.slow  # a cold guid_cwh generation; tests/test_sim_surface.py flies the same one in the default tier
@pytest.mark.xdist_group("gen-apf-obstacle")
def test_scenario_guidance_is_generated_once_into_the_cache():
    """apf_obstacle's [guidance.cwh] values (Table 8-8 and the Table 8-4 bound) are generated,
    guid_cwh family only, into the user's cache on first use and reused after; the run flies
    that generation (its impulses respect its bound, not the committed 1 m/s). (The run's cache:
    tests/test_sim_surface.py flies the same generation.)"""
    import json
    from dataclasses import replace

    from apogen.paths import cache_dir

    sc = ps.SCENARIOS["apf_obstacle"]
    gd = Path(ps.guidance_dir(sc, quiet=True))
    assert gd.parent == cache_dir("gen")
    man = json.loads((gd / "manifest.json").read_text())
    assert {f["family"] for f in man["functions"]} == {"guid_cwh"}
    gp = next(f for f in man["functions"] if f["name"] == "apo_cwh_apf_step")["generation_parameters"]
    assert gp["k"] == 0.004 and gp["psi"] == 2.5e6 and gp["sigma"] == 2.5e3 and gp["bound"] == ps.BOUND_82
    stamp = (gd / "manifest.json").stat().st_mtime_ns
    assert ps.guidance_dir(sc, quiet=True) == str(gd)
    assert (gd / "manifest.json").stat().st_mtime_ns == stamp
    assert ps.guidance_dir(replace(sc, guidance_params={"k": 0.002}), quiet=True) is None  # the defaults
    res = ps.run(sc, progress=False, ideal=True, t_end=5.0, cfg=PlantConfig.undisturbed())
    dv = np.linalg.norm(res.thrust_cmd[:-1], axis=1) / 100.0
    assert dv[0] == pytest.approx(ps.BOUND_82, rel=1e-12)  # k |r0| = 3.46 m/s, clipped
    assert np.all(dv <= ps.BOUND_82 * (1 + 1e-12))


def test_with_period_moves_the_impulse_bound_with_the_period():
    sc = ps.with_period(ps.SCENARIOS["apf_obstacle"], 2.0)
    assert sc.dt == 2.0 and sc.guidance_params["bound"] == pytest.approx(2.0 * math.sqrt(3.0))
    assert sc.guidance_params["k"] == 0.004  # the rest of Table 8-8 kept
    assert ps.with_period(ps.SCENARIOS["final_approach"], 0.5).guidance_params is None
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            ps.with_period(ps.SCENARIOS["apf"], bad)
