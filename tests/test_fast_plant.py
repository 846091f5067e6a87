"""The fast plant (apogen.harness.sim.fast_plant) against the reference plant, brahe and scipy:
each environment term, the full derivative, the analytic thruster lag and effort, the wheels'
speed limit without events, the budget, and closed-loop agreement of the chapter 8.2 runs."""
from __future__ import annotations

import math
import time

import brahe as bh
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from apogen.errors import ApogenError
from apogen.harness.sim import plant as ps
from apogen.harness.sim import runner
from apogen.harness.sim.environment import MU_EARTH, PlantConfig, environment, quat_from_axis_angle, quat_to_dcm
from apogen.harness.sim.env_config import _epoch0
from apogen.harness.sim.fast_plant import (EPHEMERIS_CHUNK_S, FastPlant, FastPlantUnsupported, PlantOverBudget,
                                           _effort_integral)
from apogen.harness.sim.plant_model import Plant

R0 = 7.0e6
RT = np.array([R0, 0.0, 0.0])
VT = np.array([0.0, math.sqrt(MU_EARTH / R0), 0.0])


def _random_states(rng, n):
    out = []
    for _ in range(n):
        r = rng.normal(size=3)
        r *= rng.uniform(6.6e6, 7.4e6) / np.linalg.norm(r)
        v = np.cross(rng.normal(size=3), r)
        v *= 7.5e3 / np.linalg.norm(v)
        q = quat_from_axis_angle(rng.normal(size=3), rng.uniform(0, 2 * math.pi))
        out.append(np.concatenate([r, v, q, rng.normal(0, 0.05, 3)]))
    return out


@pytest.fixture(scope="module")
def fast_apf():
    return FastPlant(ps.SCENARIOS["apf"])


def test_each_environment_term_equals_the_reference(fast_apf):
    """Zonal gravity, Sun, Moon, drag, solar pressure and the three torques of the C derivative
    against apogen.harness.sim.environment.environment (brahe inside) at random states and times:
    relative 1e-12 of each term. The third-body terms are differences of two accelerations
    mu_b/|R_b|^2 (6e-3 m/s^2 for the Sun) that nearly cancel (to 3e-7 m/s^2), so their round-off
    is relative to mu_b/|R_b|^2, the scale used for them here (the fast plant's Sun and Moon
    positions are also interpolated, within the bound of the next test)."""
    fp = fast_apf
    rng = np.random.default_rng(7)
    lit = dark = 0
    for y in _random_states(rng, 40):
        t = float(rng.uniform(0.0, 5000.0))
        ref = environment(t, y, fp.cfg, fp.body)
        got = fp.environment(t, y)
        for key in ("a_gravity", "a_sun", "a_moon", "a_drag", "a_srp", "tau_gg", "tau_aero", "tau_srp"):
            scale = np.linalg.norm(ref[key])
            if key in ("a_sun", "a_moon"):
                epc = _epoch0(fp.cfg.epoch_utc) + t
                rb = bh.sun_position(epc) if key == "a_sun" else bh.moon_position(epc)
                scale = (fp.cfg.mu_sun if key == "a_sun" else fp.cfg.mu_moon) / (rb @ rb)
            if key in ("tau_aero", "tau_srp"):  # zero for the centred cube: force x lever arm
                force = ref["a_drag" if key == "tau_aero" else "a_srp"] * fp.body.mass
                scale = max(scale, np.linalg.norm(force) * fp.body.side)
            assert np.linalg.norm(got[key] - ref[key]) <= 1e-12 * scale + 1e-300, key
        assert got["rho"] == pytest.approx(ref["rho"], rel=1e-12)
        assert got["altitude"] == pytest.approx(ref["altitude"], rel=1e-12, abs=1e-6)
        assert got["illumination"] == ref["illumination"]
        lit += ref["illumination"] == 1.0
        dark += ref["illumination"] == 0.0
    assert lit and dark  # both sides of the shadow were tried


def test_zonal_gravity_and_altitude_equal_brahe(fast_apf):
    """The SymPy-derived J2..J6 gravity equals brahe.accel_earth_zonal_gravity for every degree,
    relative 1e-13 of the total and 1e-9 of the zonal part alone; the geodetic altitude equals
    brahe's WGS84 conversion within 1 um; the shadow equals brahe.eclipse_cylindrical next to the
    shadow's edge."""
    fp = fast_apf
    lib, ffi = fp._lib, fp._ffi
    rng = np.random.default_rng(11)
    a = ffi.new("double[3]")
    for y in _random_states(rng, 30):
        r = y[:3]
        rb = ffi.new("double[3]", r.tolist())
        for deg in range(2, 7):
            j = [fp.cfg._d["j"][k] if k + 2 <= deg else 0.0 for k in range(5)]
            lib.fp_zonal(rb, fp.cfg.mu, fp.cfg.r_earth, ffi.new("double[5]", j), a)
            got = np.array(list(a))
            ref = bh.accel_earth_zonal_gravity(r, deg)
            kep = -MU_EARTH * r / np.linalg.norm(r) ** 3
            assert np.linalg.norm(got - ref) <= 1e-13 * np.linalg.norm(ref)
            assert np.linalg.norm(got - ref) <= 1e-9 * np.linalg.norm(ref - kep)
        h = lib.fp_altitude(fp._p, rb)
        assert h == pytest.approx(bh.position_ecef_to_geodetic(r, bh.AngleFormat.RADIANS)[2], abs=1e-6)
    # shadow edge: points 1 m inside and outside the cylinder, behind the Earth
    rs = bh.sun_position(_epoch0(fp.cfg.epoch_utc))
    e = rs / np.linalg.norm(rs)
    perp = np.cross(e, [0.0, 0.0, 1.0])
    perp /= np.linalg.norm(perp)
    for off in (-1.0, 1.0):
        r = -7.0e6 * e + (bh.R_EARTH + off) * perp
        got = lib.fp_shadow(ffi.new("double[3]", r.tolist()), ffi.new("double[3]", rs.tolist()), bh.R_EARTH)
        assert got == bh.eclipse_cylindrical(r, rs) == (1.0 if off > 0 else 0.0)


def test_interpolated_ephemerides_within_the_stated_bound(fast_apf):
    """The quadratic through brahe's Sun and Moon at the ends and middle of a 20 s chunk is within
    5e-12 of their distance from brahe's own positions inside the chunk. The interpolation error
    proper is below 1e-14 (4e-6 m of 3.8e8 m for the Moon); what is measured (1.6e-12, 0.2 m of
    the Sun's 1.5e11 m) is brahe's own jitter from one evaluation to the next, which the
    quadratic smooths over."""
    fp = fast_apf
    ffi, lib = fp._ffi, fp._lib
    rs, rm = ffi.new("double[3]"), ffi.new("double[3]")
    worst = 0.0
    for ta in (0.0, 3170.0, 86400.0 * 3):
        fp._set_ephemeris(ta, ta + EPHEMERIS_CHUNK_S)
        for s in np.linspace(0.0, 1.0, 23):
            t = ta + s * EPHEMERIS_CHUNK_S
            lib.fp_ephem(fp._p, t, rs, rm)
            epc = _epoch0(fp.cfg.epoch_utc) + t
            for got, ref in ((rs, bh.sun_position(epc)), (rm, bh.moon_position(epc))):
                worst = max(worst, np.linalg.norm(np.array(list(got)) - ref) / np.linalg.norm(ref))
    assert worst < 5e-12


def test_full_derivative_equals_the_reference_rhs():
    """FastPlant.rhs (the C derivative) against Plant.rhs on the same full state vector, with an
    obstacle, jets on and spinning wheels, modelled and ideal: 1e-12 relative to each entry's
    scale."""
    rng = np.random.default_rng(3)
    for ideal in (False, True):
        sc = ps.SCENARIOS["apf_obstacle"]
        ref, fp = Plant(sc, ideal=ideal), FastPlant(sc, ideal=ideal)
        for t in (0.0, 41.7):
            y = ref.y.copy()
            y[ref.i_c + 10:ref.i_c + 13] = rng.normal(0, 0.03, 3)
            y[ref.i_f:ref.i_f + 6] = rng.uniform(0, 150, 6)
            y[ref.i_w:ref.i_w + 3] = rng.normal(0, 200, 3)
            if ideal:
                for pl in (ref, fp):
                    pl.bank.command(t, [3.0, -2.0, 1.0])
            a, b = ref.rhs(t, y), fp.rhs(t, y)
            scale = np.maximum(np.abs(a), 1e-6)
            for i in (ref.i_c, ref.i_o):  # ECI differences: round-off of the absolute terms
                scale[i:i + 6] = np.maximum(scale[i:i + 6], np.abs(a[0:6]))
            assert np.all(np.abs(a - b) <= 1e-12 * scale), np.abs(a - b).max()


def test_analytic_lag_and_effort_equal_the_reference_integrated_lag():
    """Commands that switch jets on, saturate one, fall below the deadband and reverse a jet pair:
    the lag states and the delivered delta-v of the fast plant (closed form) against the
    reference's integrated lag states, and the effort integral against scipy's quad."""
    sc = ps.coast_scenario(RT, VT, [0.0, -50.0, 0.0], np.zeros(3), 5.0)
    cfg = PlantConfig.undisturbed()
    ref, fp = Plant(sc, cfg=cfg), FastPlant(sc, cfg=cfg)
    cmds = [[30.0, -5.0, 0.5], [400.0, 20.0, -60.0], [-80.0, -20.0, 0.2], [0.0, 0.0, 0.0]]
    t = 0.0
    for F in cmds:
        for pl in (ref, fp):
            pl.bank.command(t, F)
        for dt in (0.0005, 0.0012, 0.03, 0.3):
            for pl in (ref, fp):
                pl.advance(t + dt)
            fj_r, fj_f = ref.y[ref.i_f:ref.i_f + 6], fp.y[fp.i_f:fp.i_f + 6]
            assert np.abs(fj_f - fj_r).max() < 2e-6, (t + dt, fj_f - fj_r)  # N; the reference's atol 1e-7
            assert fp.y[fp.i_e] == pytest.approx(ref.y[ref.i_e], rel=1e-6, abs=1e-9)
        t += 0.4
        for pl in (ref, fp):
            pl.advance(t)
    assert ref.y[ref.i_e] > 1.0  # the run did deliver thrust
    # the closed-form effort with a sign change inside the interval
    c, d, lam, T = [2.0, -1.0, 0.0], [-5.0, 0.5, 3.0], 100.0, 0.07
    num = quad(lambda s: sum(abs(ci + di * math.exp(-lam * s)) for ci, di in zip(c, d)), 0.0, T,
               points=[math.log(2.5) / lam], limit=200, epsabs=1e-14)[0]
    assert _effort_integral(c, d, lam, T) == pytest.approx(num, rel=1e-10)


def test_wheel_spin_up_completes_within_budget_and_conserves_momentum():
    """The 1.5 rad/s spin-up of test_plant_sim (which crawls in the reference): on the fast plant
    the three wheels reach their 524 rad/s limit (z near 7.0 s, x 8.7 s, y 11.0 s), never exceed
    it, body + wheel angular momentum is conserved, and the 20 s take far less than a 20 s budget."""
    sc = ps.coast_scenario(RT, VT, [0.0, -50.0, 0.0], np.zeros(3), 20.0)
    pl = FastPlant(sc, ideal=False, cfg=PlantConfig.undisturbed(), budget_s=20.0)
    ic = pl.i_c
    pl.y[ic + 10:ic + 13] = [1.5, 0.0, 0.0]
    Ifw, smax = pl.wheels.config.inertia, pl.wheels.config.speed_max

    def H(y):
        q, w, Om = y[ic + 6:ic + 10], y[ic + 10:ic + 13], y[pl.i_w:pl.i_w + 3]
        return quat_to_dcm(q).T @ (pl.J @ w + Ifw * Om)

    H0 = H(pl.y)
    first = {}
    w0 = time.perf_counter()
    for t in np.arange(0.1, 20.05, 0.1):
        pl.advance(t)
        Om = pl.y[pl.i_w:pl.i_w + 3]
        assert np.abs(Om).max() <= smax * (1 + 1e-12)
        assert np.linalg.norm(H(pl.y) - H0) < 1e-9 * np.linalg.norm(H0)
        for k in range(3):
            if abs(Om[k]) >= smax * (1 - 1e-9):
                first.setdefault(k, t)
    assert time.perf_counter() - w0 < 5.0
    assert sorted(first) == [0, 1, 2]
    assert first[0] == pytest.approx(8.7, abs=0.25)
    assert first[1] == pytest.approx(11.0, abs=0.25)
    assert first[2] == pytest.approx(7.0, abs=0.25)


def test_budget_stops_the_run_and_unsupported_options_are_named():
    sc = ps.coast_scenario(RT, VT, [0.0, -50.0, 0.0], np.zeros(3), 1e5)
    pl = FastPlant(sc, budget_s=0.05)
    with pytest.raises(PlantOverBudget, match="budget") as ei:
        pl.advance(1e5)
    assert isinstance(ei.value, ApogenError)
    assert 0.0 < pl.t < 1e5 and pl.wall_used < 1.0
    with pytest.raises(FastPlantUnsupported):
        FastPlant(sc, cfg=PlantConfig(shadow="conical"))
    with pytest.raises(ValueError):
        runner.run("apf", progress=False, t_end=1.0, plant="nonsense")


def _agree(name, t_end, tol_m):
    rr = runner.run(name, progress=False, t_end=t_end)
    rf = runner.run(name, progress=False, t_end=t_end, plant="fast")
    dr = np.abs(rf.r - rr.r).max()
    assert dr < tol_m, (name, dr)
    assert rf.statuses == rr.statuses
    assert rf.effort == pytest.approx(rr.effort, rel=1e-6)
    assert np.abs(rf.wheel - rr.wheel).max() < 1e-5
    assert np.abs(rf.thrust_jets - rr.thrust_jets).max() < 2e-6
    return dr


@pytest.mark.slow
def test_apf_flown_by_both_plants_agrees_over_10_s():
    assert _agree("apf", 10.0, 1e-6) >= 0.0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["apf", "final_approach", "apf_obstacle"])
def test_both_plants_agree_within_1_cm_after_100_s(name):
    """The issue's acceptance test: the same scenario flown by both plants, 100 s."""
    _agree(name, 100.0, 0.01)


@pytest.mark.slow
def test_bench_plant_suite_measures_both_plants_and_the_campaign_rates():
    """``apogen bench --suite plant`` on a short batch: both plants timed per actuator model, and
    campaign rates with 1 and 2 workers with their projections (the speed itself is the
    benchmark's to report, not a test's to assert)."""
    from apogen.harness.bench import plant as B

    sp = B.plant_speed(["apf"], t_ref=1.0, t_fast=5.0, rounds=1, log=lambda *_: None)
    assert set(sp) == {"apf/modelled", "apf/ideal"}
    assert all(r["reference"] > 0 and r["fast"] > 0 and r["ratio"] > 0 for r in sp.values())
    cs = B.campaign_speed(samples=2, rounds=1, log=lambda *_: None)
    assert cs["samples_per_s"]["1"] > 0 and cs["samples_per_s"]["2"] > 0
    assert cs["final_approach_1000_on_64_cores_s"] > 0
