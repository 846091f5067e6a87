"""Environment and rigid-body dynamics of the plant (apogen.harness.sim.environment).

Every check is against an independent evaluation: a SymPy gradient of the zonal potential,
mpmath point-mass differences, conservation laws under a tight DOP853 integration, the secular
J2 node rate, or a closed form in a limiting case (face-on plate, 45 deg cube, principal axes).
"""
import math

import brahe as bh
import mpmath
import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from apogen.harness.sim import environment as pe

MU, RE = bh.GM_EARTH, bh.R_EARTH


def _skew(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _random_points(rng, n):
    pts = []
    for _ in range(n):
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        pts.append(d * rng.uniform(RE + 200e3, 7 * RE))
    pts.append(np.array([0.0, 0.0, RE + 500e3]))  # pole
    pts.append(np.array([1e3, -2e3, -(RE + 700e3)]))  # near the south pole
    pts.append(np.array([RE + 400e3, 0.0, 0.0]))  # equator
    return pts


@pytest.fixture(scope="module")
def sympy_zonal():
    """a = grad V, V = mu/r [1 - sum_{n=2}^{6} J_n (R/r)^n P_n(z/r)], evaluated in mpmath."""
    x, y, z, mu, R = sp.symbols("x y z mu R", real=True)
    J = sp.symbols("J2:7", real=True)
    r = sp.sqrt(x**2 + y**2 + z**2)
    terms = [mu / r] + [-mu / r * J[n - 2] * (R / r) ** n * sp.legendre(n, z / r)
                        for n in range(2, 7)]
    grads = [[sp.diff(V, s) for s in (x, y, z)] for V in terms]
    fns = [sp.lambdify((x, y, z, mu, R, *J), g, modules="mpmath") for g in grads]

    def evaluate(p, mu_=MU, R_=RE, J_=pe.J_ZONAL, degree=6):
        with mpmath.workdps(40):
            args = [mpmath.mpf(float(v)) for v in (*p, mu_, R_, *J_)]
            acc = [mpmath.mpf(0)] * 3
            per = []
            for f in fns[:degree]:
                g = f(*args)
                per.append(np.array([float(c) for c in g]))
                acc = [a + c for a, c in zip(acc, g)]
            return np.array([float(a) for a in acc]), per

    return evaluate


# -- gravity --------------------------------------------------------------------------------------
def test_zonal_gravity_matches_sympy_gradient(sympy_zonal):
    rng = np.random.default_rng(5)
    cfg = pe.PlantConfig()
    assert cfg._d["brahe_zonal"]  # default constants are brahe's: brahe evaluates
    for p in _random_points(rng, 25):
        ref, per = sympy_zonal(p)
        for got in (pe.gravity_accel(p, cfg), pe.zonal_accel(p)):
            assert np.linalg.norm(got - ref) <= 1e-13 * np.linalg.norm(ref)
        # each zonal degree alone (brahe degree n minus degree n-1), against its own term
        for n in range(2, 7):
            inc = pe.gravity_accel(p, cfg.with_(zonal_degree=n)) - pe.gravity_accel(
                p, cfg.with_(zonal_degree=n - 1))
            ref_n = per[n - 1]
            tol = 1e-8 * np.linalg.norm(ref_n) + 4e-16 * np.linalg.norm(ref)
            assert np.linalg.norm(inc - ref_n) <= tol, n
            hand = pe.zonal_accel(p, degree=n) - pe.zonal_accel(p, degree=n - 1)
            assert np.linalg.norm(hand - ref_n) <= tol, n


def test_non_brahe_constants_use_the_hand_written_zonal(sympy_zonal):
    J = (1.1e-3, -2e-6, -1.5e-6, -3e-7, 6e-7)
    cfg = pe.PlantConfig(mu=3.986e14, r_earth=6378e3, j_zonal=J)
    assert not cfg._d["brahe_zonal"]
    for p in _random_points(np.random.default_rng(1), 5):
        ref, _ = sympy_zonal(p, 3.986e14, 6378e3, J)
        assert np.linalg.norm(pe.gravity_accel(p, cfg) - ref) <= 1e-13 * np.linalg.norm(ref)


def _orbit_state(a, e, i, raan=0.3, argp=0.5, nu=0.2):
    p = a * (1 - e * e)
    rp = p / (1 + e * math.cos(nu))
    r_pf = np.array([rp * math.cos(nu), rp * math.sin(nu), 0.0])
    v_pf = math.sqrt(MU / p) * np.array([-math.sin(nu), e + math.cos(nu), 0.0])

    def rz(t):
        return np.array([[math.cos(t), -math.sin(t), 0], [math.sin(t), math.cos(t), 0], [0, 0, 1]])

    def rx(t):
        return np.array([[1, 0, 0], [0, math.cos(t), -math.sin(t)], [0, math.sin(t), math.cos(t)]])

    Q = rz(raan) @ rx(i) @ rz(argp)
    return Q @ r_pf, Q @ v_pf


def _integrate(cfg, body, y0, T, n_eval=400, rtol=1e-12, atol=1e-9):
    sol = solve_ivp(lambda t, y: pe.rigid_body_rhs(t, y, cfg, body), (0.0, T), y0,
                    method="DOP853", rtol=rtol, atol=atol, t_eval=np.linspace(0, T, n_eval))
    assert sol.success
    return sol


def test_two_body_conserves_energy_and_angular_momentum():
    cfg, body = pe.PlantConfig.undisturbed(), pe.Body()
    a, e = 7200e3, 0.05
    r0, v0 = _orbit_state(a, e, math.radians(51.6))
    y0 = pe.initial_state(r0, v0)
    T = 3 * 2 * math.pi * math.sqrt(a**3 / MU)
    sol = _integrate(cfg, body, y0, T)
    r, v = sol.y[:3], sol.y[3:6]
    E = 0.5 * np.sum(v * v, axis=0) - MU / np.linalg.norm(r, axis=0)
    h = np.cross(r.T, v.T)
    assert np.max(np.abs(E / E[0] - 1)) < 1e-10
    assert np.max(np.linalg.norm(h - h[0], axis=1)) < 1e-10 * np.linalg.norm(h[0])
    # and the orbit closes on itself after three periods (Kepler)
    assert np.linalg.norm(r[:, -1] - r0) < 1e-6 * a


def test_j2_nodal_regression_rate():
    cfg = pe.PlantConfig.undisturbed(zonal_degree=2)
    a, e, inc = 6978e3, 0.001, math.radians(51.6)
    r0, v0 = _orbit_state(a, e, inc)
    n = math.sqrt(MU / a**3)
    T = 10 * 2 * math.pi / n
    sol = _integrate(cfg, pe.Body(), pe.initial_state(r0, v0), T, n_eval=2001, rtol=1e-10)
    h = np.cross(sol.y[:3].T, sol.y[3:6].T)
    raan = np.unwrap(np.arctan2(h[:, 0], -h[:, 1]))
    rate = np.polyfit(sol.t, raan, 1)[0]
    p = a * (1 - e * e)
    expected = -1.5 * n * bh.J2_EARTH * (RE / p) ** 2 * math.cos(inc)
    assert abs(rate / expected - 1) < 0.01


# -- drag -----------------------------------------------------------------------------------------
def test_drag_face_on_plate():
    cfg, body = pe.PlantConfig(), pe.Body()
    rho, v = 3e-12, np.array([7600.0, 0.0, 0.0])
    F, tau = pe.drag_force_torque(v, rho, cfg, body)
    expected = -0.5 * rho * 7600.0**2 * 2.2 * body.side**2 * np.array([1.0, 0.0, 0.0])
    assert np.allclose(F, expected, rtol=1e-15, atol=0)
    assert np.all(tau == 0)


def test_drag_in_the_plant_uses_the_co_rotating_atmosphere():
    # equator, geodetic altitude exactly 400 km (a table base altitude), flow along +y
    cfg, body = pe.PlantConfig(srp=False, sun=False, moon=False), pe.Body()
    rx = bh.WGS84_A + 400e3
    vy = 7670.0
    y = pe.initial_state([rx, 0.0, 0.0], [0.0, vy, 0.0])
    env = pe.environment(0.0, y, cfg, body)
    v_rel = vy - bh.OMEGA_EARTH * rx
    expected = -0.5 * 3.725e-12 * v_rel**2 * 2.2 * body.side**2 / body.mass
    assert env["a_drag"] == pytest.approx([0.0, expected, 0.0], rel=1e-5, abs=1e-30)
    # an atmosphere moving with the satellite exerts nothing
    y_still = pe.initial_state([rx, 0.0, 0.0], [0.0, bh.OMEGA_EARTH * rx, 0.0])
    assert np.all(pe.environment(0.0, y_still, cfg, body)["a_drag"] == 0)
    # the ECI force is the body force rotated back: turn the cube, same face-on force from -x...
    q = pe.quat_from_axis_angle([0, 0, 1], math.pi / 2)  # body x = ECI y
    env_q = pe.environment(0.0, pe.initial_state([rx, 0, 0], [0, vy, 0], q), cfg, body)
    assert env_q["a_drag"] == pytest.approx(env["a_drag"], rel=1e-12, abs=1e-25)


def test_drag_cube_at_45_degrees_is_the_two_face_sum():
    cfg, body = pe.PlantConfig(), pe.Body()
    q = pe.quat_from_axis_angle([0, 0, 1], math.pi / 4)
    C = pe.quat_to_dcm(q)
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    assert np.allclose(C, [[c, s, 0], [-s, c, 0], [0, 0, 1]], atol=1e-15)  # C(3, 45 deg)
    rho, vmag = 2e-12, 7500.0
    v_b = C @ np.array([vmag, 0, 0])
    u = v_b / vmag
    F, tau = pe.drag_force_torque(v_b, rho, cfg, body)
    A, k = body.side**2, 0.5 * rho * vmag**2
    # faces +x and -y see the flow, each at 45 deg: two plates of A cos 45
    two = sum(-k * 2.2 * A * float(n @ u) * u for n in (np.array([1, 0, 0]), np.array([0, -1, 0])))
    assert np.allclose(F, two, rtol=1e-14, atol=0)
    assert np.linalg.norm(F) == pytest.approx(math.sqrt(2) * k * 2.2 * A, rel=1e-14)
    assert np.linalg.norm(tau) < 1e-14 * np.linalg.norm(F) * body.side


def test_drag_faces_facing_away_contribute_nothing():
    body = pe.Body()
    rng = np.random.default_rng(7)
    for _ in range(20):
        v = rng.normal(size=3) * 7000
        u = v / np.linalg.norm(v)
        cd = np.where(pe.FACE_NORMALS @ u > 0, 2.2, 0.0)
        cd_away = np.where(pe.FACE_NORMALS @ u > 0, 2.2, 1e6)
        off = rng.normal(size=(6, 3)) * 0.2
        off_away = np.where((pe.FACE_NORMALS @ u > 0)[:, None], off, 50.0)
        a = pe.drag_force_torque(v, 1e-12, pe.PlantConfig(c_d=tuple(cd), cp_offsets=off), body)
        b = pe.drag_force_torque(
            v, 1e-12, pe.PlantConfig(c_d=tuple(cd_away), cp_offsets=off_away), body)
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    # edge-on faces (n . v = 0) are not counted either
    F, _ = pe.drag_force_torque([7000.0, 0, 0], 1e-12, pe.PlantConfig(c_d=(2.2, 9, 9, 9, 9, 9)),
                                body)
    assert F[0] == pytest.approx(-0.5e-12 * 7000.0**2 * 2.2 * body.side**2, rel=1e-15)


def test_drag_torque_closed_forms():
    body = pe.Body()
    # centred cube: the resultant passes through the centre at every attitude
    rng = np.random.default_rng(3)
    for _ in range(20):
        v = rng.normal(size=3) * 7000
        F, tau = pe.drag_force_torque(v, 1e-12, pe.PlantConfig(), body)
        assert np.linalg.norm(tau) <= 1e-14 * np.linalg.norm(F) * body.side
    # one face, centre of pressure moved by d and centre of mass by r_cm: tau = r_cp x F
    d, rcm = np.array([0.0, 0.1, 0.2]), np.array([0.05, -0.02, 0.0])
    off = np.zeros((6, 3))
    off[0] = d
    cfg = pe.PlantConfig(cp_offsets=off, cm_offset=tuple(rcm))
    F, tau = pe.drag_force_torque([7000.0, 0, 0], 1e-12, cfg, body)
    r_cp = np.array([body.side / 2, 0, 0]) + d - rcm
    assert np.allclose(tau, np.cross(r_cp, F), rtol=1e-14, atol=0)
    # oblique flow, offsets and coefficients on every face: the face-by-face sum of r_cp x F
    for _ in range(20):
        v = rng.normal(size=3) * 7000
        u = v / np.linalg.norm(v)
        off, rcm = rng.normal(size=(6, 3)) * 0.3, rng.normal(size=3) * 0.1
        cd = rng.uniform(1.5, 3.0, size=6)
        cfg = pe.PlantConfig(c_d=tuple(cd), cp_offsets=off, cm_offset=tuple(rcm))
        F, tau = pe.drag_force_torque(v, 1e-12, cfg, body)
        k, A = 0.5e-12 * (v @ v), body.side**2
        F_ref, tau_ref = np.zeros(3), np.zeros(3)
        for i, n in enumerate(pe.FACE_NORMALS):
            if n @ u > 0:
                Fi = -k * A * cd[i] * (n @ u) * u
                F_ref += Fi
                tau_ref += np.cross(body.side / 2 * n + off[i] - rcm, Fi)
        assert np.allclose(F, F_ref, rtol=1e-13, atol=0)
        assert np.allclose(tau, tau_ref, rtol=1e-12, atol=1e-14 * np.linalg.norm(F))


def test_atmosphere_table_values_and_continuity():
    tab = pe.VALLADO_EXP_ATMOSPHERE
    assert len(tab) == 28 and tab[0] == (0.0, 1.225, 7.249) and tab[-1] == (1000.0, 3.019e-15,
                                                                            268.0)
    for h0, rho0, H in tab:
        assert pe.density(h0 * 1e3) == pytest.approx(rho0, rel=1e-15)
        # one scale height above the base: e-fold (inside the band, or the last row)
        if h0 + H < 1000 and all(not (h0 < b < h0 + H) for b, _, _ in tab):
            assert pe.density((h0 + H) * 1e3) == pytest.approx(rho0 / math.e, rel=1e-12)
    for (h0, rho0, H), (h1, rho1, _) in zip(tab, tab[1:]):
        below = rho0 * math.exp(-(h1 - h0) / H)  # the lower row carried up to the next base
        assert pe.density(h1 * 1e3 - 1e-3) == pytest.approx(below, rel=1e-6)
        jump = abs(below / rho1 - 1)
        # four significant figures: 1.4e-3 at 25 km (1.225 kg/m^3 and 7.249 km), else < 1e-4
        assert jump < (2e-3 if h1 == 25 else 1e-4), h1
    # density falls monotonically over the table
    h = np.linspace(0, 1100e3, 5001)
    rho = np.array([pe.density(x) for x in h])
    assert np.all(np.diff(rho) < 0)


# -- solar pressure -------------------------------------------------------------------------------
def _quat_body_x_to(s_eci):
    """Attitude whose body x axis points along s_eci (unit)."""
    x = np.array([1.0, 0, 0])
    axis = np.cross(s_eci, x)
    ang = math.acos(float(np.clip(s_eci @ x, -1, 1)))
    q = pe.quat_from_axis_angle(axis, -ang)
    assert np.allclose(pe.quat_to_dcm(q) @ s_eci, x, atol=1e-14)
    return q


def test_srp_face_on_in_sunlight_and_zero_in_eclipse():
    cfg = pe.PlantConfig(drag=False, sun=False, moon=False, gravity_gradient=False)
    body = pe.Body()
    t = 3600.0
    r_sun = bh.sun_position(cfg.epoch_at(t))
    s = r_sun / np.linalg.norm(r_sun)
    # day side, sub-solar: +x face to the Sun
    r = s * 7000e3
    s_sat = (r_sun - r) / np.linalg.norm(r_sun - r)
    env = pe.environment(t, pe.initial_state(r, [0, 7.5e3, 0], _quat_body_x_to(s_sat)), cfg, body)
    expected = -4.57e-6 * body.side**2 * 1.3 / body.mass * s_sat  # P A C_R away from the Sun
    assert env["illumination"] == 1.0
    assert np.allclose(env["a_srp"], expected, rtol=1e-12, atol=0)
    assert np.linalg.norm(env["tau_srp"]) < 1e-25
    # inverse-square option: scaled by (AU/d)^2
    env2 = pe.environment(t, pe.initial_state(r, [0, 7.5e3, 0], _quat_body_x_to(s_sat)),
                          cfg.with_(srp_inverse_square=True), body)
    scale = (bh.AU / np.linalg.norm(r_sun - r)) ** 2
    assert np.allclose(env2["a_srp"], expected * scale, rtol=1e-12, atol=0)
    # night side, behind the Earth
    env = pe.environment(t, pe.initial_state(-s * 7000e3, [0, 7.5e3, 0]), cfg, body)
    assert env["illumination"] == 0.0 and np.all(env["a_srp"] == 0) and np.all(env["tau_srp"] == 0)


def test_shadow_is_the_seeds_eclipse_condition():
    """Seed 2.1.3, with s the satellite-to-Sun direction: eclipse iff
    asin(R/|r|) >= acos(-r_hat . s) (the cylindrical shadow for a distant Sun)."""
    cfg = pe.PlantConfig()
    r_sun = bh.sun_position(cfg.epoch_at(0.0))
    rng = np.random.default_rng(11)
    seen = set()
    for _ in range(400):
        d = rng.normal(size=3)
        r = d / np.linalg.norm(d) * rng.uniform(RE + 200e3, 3 * RE)
        s = (r_sun - r) / np.linalg.norm(r_sun - r)
        rn = np.linalg.norm(r)
        margin = math.asin(RE / rn) - math.acos(float(np.clip(-r @ s / rn, -1, 1)))
        if abs(margin) < 1e-3:
            continue
        nu = pe.illumination(r, r_sun, cfg)
        assert nu == (0.0 if margin > 0 else 1.0)
        seen.add(nu)
    assert seen == {0.0, 1.0}


# -- third bodies ---------------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["sun", "moon"])
def test_third_body_against_mpmath_difference(which):
    cfg = pe.PlantConfig(drag=False, srp=False)
    body = pe.Body()
    rng = np.random.default_rng(2)
    for t in (0.0, 5e3, 86400.0 * 17.3):
        epc = cfg.epoch_at(t)
        R = bh.sun_position(epc) if which == "sun" else bh.moon_position(epc)
        gm = bh.GM_SUN if which == "sun" else bh.GM_MOON
        d = rng.normal(size=3)
        r = d / np.linalg.norm(d) * (RE + 500e3)
        with mpmath.workdps(50):
            Rm = [mpmath.mpf(float(c)) for c in R]
            rm = [mpmath.mpf(float(c)) for c in r]
            dv = [a - b for a, b in zip(Rm, rm)]
            nd = mpmath.sqrt(sum(c * c for c in dv))
            nR = mpmath.sqrt(sum(c * c for c in Rm))
            ref = np.array([float(gm * (dc / nd**3 - Rc / nR**3)) for dc, Rc in zip(dv, Rm)])
        got = pe.environment(t, pe.initial_state(r, [0, 7.6e3, 0]), cfg, body)["a_" + which]
        assert np.linalg.norm(got - ref) <= 1e-9 * np.linalg.norm(ref)
        # tidal size: ~ 2 mu |r| / |R|^3
        assert 0.5 < np.linalg.norm(ref) / (gm * np.linalg.norm(r) / np.linalg.norm(R) ** 3) < 2.5


# -- torques --------------------------------------------------------------------------------------
def test_gravity_gradient_principal_axes_and_45_degrees():
    J = pe.Body().J
    _, vecs = np.linalg.eigh(J)
    for k in range(3):
        r_b = vecs[:, k] * 7000e3
        tau = pe.gravity_gradient_torque(r_b, MU, J)
        assert np.linalg.norm(tau) < 1e-12 * 3 * MU / 7000e3**3 * 300
    # diagonal J, r at 45 deg in the body x-y plane: tau_z = 3 mu (J_yy - J_xx) / (2 r^3)
    Jd = np.diag([300.0, 100.0, 200.0])
    body = pe.Body(inertia=Jd)
    cfg = pe.PlantConfig.undisturbed(gravity_gradient=True)
    rn = 6978e3
    r = rn * np.array([1, 1, 0]) / math.sqrt(2)
    env = pe.environment(0.0, pe.initial_state(r, [0, 0, 7.5e3]), cfg, body)
    assert np.allclose(env["tau_gg"], [0, 0, 3 * MU * (100 - 300) / (2 * rn**3)], rtol=1e-13,
                       atol=1e-22)
    # same in a rotated attitude: express r so that r_body is again at 45 deg
    q = pe.quat_from_axis_angle([1, -2, 0.5], 1.1)
    r_eci = pe.quat_to_dcm(q).T @ r
    env = pe.environment(0.0, pe.initial_state(r_eci, [0, 0, 7.5e3], q), cfg, body)
    assert np.allclose(env["tau_gg"], [0, 0, 3 * MU * (100 - 300) / (2 * rn**3)], rtol=1e-12,
                       atol=1e-18)


def test_quaternion_kinematics_is_the_dcm_rate():
    """C_dot = -[w x] C for C = C_BI(q) and q_dot of (2-7) (central difference)."""
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w = rng.normal(size=3) * 0.3
        qd = pe.quat_derivative(q, w)
        h = 1e-6
        Cd = (pe.quat_to_dcm(q + h * qd) - pe.quat_to_dcm(q - h * qd)) / (2 * h)
        assert np.allclose(Cd, -_skew(w) @ pe.quat_to_dcm(q), atol=1e-9)
    # axis-angle: C(e, theta) = cos I + (1 - cos) e e^T - sin [e x]
    e, th = np.array([1.0, 2, -2]) / 3, 0.8
    Ce = math.cos(th) * np.eye(3) + (1 - math.cos(th)) * np.outer(e, e) - math.sin(th) * _skew(e)
    assert np.allclose(pe.quat_to_dcm(pe.quat_from_axis_angle(e, th)), Ce, atol=1e-15)


def test_torque_free_rotation_conserves_norm_energy_and_momentum():
    cfg, body = pe.PlantConfig.undisturbed(), pe.Body()
    J = body.J
    r0, v0 = _orbit_state(6978e3, 0.001, 0.9)
    w0 = np.array([0.3, -0.2, 0.25])
    y0 = pe.initial_state(r0, v0, pe.quat_from_axis_angle([0.3, 1, -0.4], 0.5), w0)
    sol = _integrate(cfg, body, y0, 300.0, n_eval=301, atol=1e-12)
    q, w = sol.y[6:10].T, sol.y[10:13].T
    assert np.max(np.abs(np.linalg.norm(q, axis=1) - 1)) < 1e-10
    T = 0.5 * np.einsum("ni,ij,nj->n", w, J, w)
    H = w @ J  # J symmetric
    assert np.max(np.abs(T / T[0] - 1)) < 1e-10
    assert np.max(np.abs(np.linalg.norm(H, axis=1) / np.linalg.norm(H[0]) - 1)) < 1e-10
    # the inertial angular momentum C^T J w is fixed (kinematics and Euler agree in convention)
    H_i = np.array([pe.quat_to_dcm(qk).T @ hk for qk, hk in zip(q, H)])
    assert np.max(np.linalg.norm(H_i - H_i[0], axis=1)) < 1e-9 * np.linalg.norm(H[0])
    assert np.max(np.abs(w - w0)) > 0.05  # it did tumble


def test_control_inputs_and_totals():
    cfg, body = pe.PlantConfig(), pe.Body()
    q = pe.quat_from_axis_angle([0.2, 0.5, 1.0], 0.9)
    y = pe.initial_state([-1182.959348e3, 6817.396210e3, 904.495486e3],
                         [175.776, -963.776, 7494.102], q, [0.01, -0.02, 0.005])
    f_b, tau_c, f_i = np.array([3.0, -1.0, 2.0]), np.array([0.1, 0.2, -0.3]), np.array([1, 2, 3.])
    base = pe.rigid_body_rhs(10.0, y, cfg, body)
    ctl = pe.rigid_body_rhs(10.0, y, cfg, body, f_ctrl_body=f_b, tau_ctrl=tau_c, f_ctrl_eci=f_i)
    C = pe.quat_to_dcm(q)
    assert np.allclose(ctl[3:6] - base[3:6], (C.T @ f_b + f_i) / body.mass, rtol=1e-9, atol=1e-15)
    assert np.allclose(ctl[10:] - base[10:], np.linalg.solve(body.J, tau_c), rtol=1e-9,
                       atol=1e-15)
    # totals are the sum of the separate terms plus Euler's gyroscopic term
    env = pe.environment(10.0, y, cfg, body)
    a = env["a_gravity"] + env["a_sun"] + env["a_moon"] + env["a_drag"] + env["a_srp"]
    assert np.allclose(base[3:6], a, rtol=1e-14, atol=1e-20)
    w = y[10:]
    tau = env["tau_gg"] + env["tau_aero"] + env["tau_srp"]
    assert np.allclose(base[10:], np.linalg.solve(body.J, tau - np.cross(w, body.J @ w)),
                       rtol=1e-12, atol=1e-20)
    assert np.array_equal(base[:3], y[3:6])
    out = np.empty(13)
    assert pe.rigid_body_rhs(10.0, y, cfg, body, out=out) is out and np.array_equal(out, base)


def test_config_validation_and_pickling():
    import pickle

    cfg = pe.PlantConfig(c_d=(2.0, 2.1, 2.2, 2.3, 2.4, 2.5))
    assert pickle.loads(pickle.dumps(cfg)) == cfg
    with pytest.raises(ValueError):
        pe.PlantConfig(c_d=(1.0, 2.0))
    with pytest.raises(ValueError):
        pe.PlantConfig(shadow="none")
    with pytest.raises(ValueError):
        pe.Body(inertia=((1, 2, 0), (0, 1, 0), (0, 0, 1)))
    assert cfg.epoch_at(0.0).mjd() == 55562.5
