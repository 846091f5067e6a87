"""Environment and rigid-body dynamics of the high-fidelity plant (dissertation chapters 2 and 3).

Pure functions of time and state: no integrator loop, no actuators, no guidance. One spacecraft
is a rigid cube; ``rigid_body_rhs`` gives the derivative of its 13-element state

    y = [r_eci (3, m), v_eci (3, m/s), q (4, scalar last), w_body (3, rad/s)]

Frames and conventions
----------------------
* ECI is brahe's GCRF. The zonal model and the co-rotating atmosphere take the ECI z axis as
  Earth's rotation pole, i.e. precession, nutation and polar motion are neglected (the pole of
  2011 is about 0.06 deg from the GCRF z axis). Zonal gravity is invariant under rotation about
  the pole, so no ECI->ECEF rotation (and no Earth-orientation data) is needed.
* Quaternion as the dissertation's (2-6): ``q = [eps1, eps2, eps3, eta]``, vector part first, scalar
  last. ``q`` relates ECI (frame A) to the body frame B: ``C_BI(q) = Xi(q)^T Psi(q) =
  (eta^2 - eps.eps) I + 2 eps eps^T - 2 eta [eps x]`` maps ECI components into body components
  (``quat_to_dcm``). Kinematics (2-7): ``q_dot = 1/2 Xi(q) w = 1/2 Omega(w) q`` with ``w`` the
  inertial angular velocity in body components; this gives ``C_dot = -[w x] C``.
  ``q = [0, 0, 0, 1]`` is body = ECI.
* Faces: outward body-frame normals in the order n1..n6 = +x, -x, +y, -y, +z, -z
  (``FACE_NORMALS``); each face has area ``side^2``.
* Time ``t`` is seconds after ``PlantConfig.epoch_utc`` (brahe ``Epoch + t``).

Where each model comes from
---------------------------
From brahe 1.8 (offline, no data files):
  * two-body + zonal J2..J6 gravity: ``brahe.accel_earth_zonal_gravity`` (EGM2008 zonal
    coefficients J_n = -sqrt(2n+1) C_n0, GM = 3.986004415e14 m^3/s^2, R = 6378136.3 m);
  * Sun and Moon positions: ``brahe.sun_position``, ``brahe.moon_position`` (low-precision
    analytic series, Montenbruck & Gill; the dissertation cites Vallado's equivalent);
  * third-body accelerations in the difference form of dissertation section 2.1.4,
    ``mu_b ((R_b - r)/|R_b - r|^3 - R_b/|R_b|^3)``: ``brahe.accel_point_mass_gravity``;
  * the shadow: ``brahe.eclipse_cylindrical`` (default) or ``brahe.eclipse_conical``;
  * geodetic altitude for the atmosphere: ``brahe.position_ecef_to_geodetic`` (WGS84).
Hand-written (the dissertation defines them, no library has them in this form):
  * faceted drag and solar pressure forces and their torques (``facet_force_torque``);
  * the exponential atmosphere lookup (Vallado's table, typed below as data);
  * gravity-gradient torque, Euler's equation, quaternion kinematics;
  * ``zonal_accel`` (Legendre recursion) - used only if the configured mu, R_E or J_n differ
    from brahe's constants, since brahe's function has its constants built in. Both are tested
    against a SymPy gradient of the zonal potential.

Choices the dissertation leaves open (all in ``PlantConfig``)
------------------------------------------------------
epoch 2011-01-01 12:00:00 UTC (the dissertation's year; MJD 55562.5); C_D = 2.2 and C_R = 1.3 on
every face; centres of pressure at the face centres and the centre of mass at the geometric
centre (both offsets zero, configurable); Vallado's exponential atmosphere on geodetic altitude;
cylindrical shadow (which is what the dissertation's eclipse condition describes, once its Sun vector is
read as satellite-to-Sun); solar pressure the dissertation's constant 4.57e-6 N/m^2 (optionally scaled by
(1 AU / distance)^2); Earth rotation rate 7.292115146706979e-5 rad/s (brahe OMEGA_EARTH).

Corrections to the dissertation (docs/departures.md A8 to A10)
---------------------------------------------------------------
* 2.1.3 calls r_sun "the unit vector pointing from the Sun to the satellite". With that reading
  (2-3) pushes the satellite toward the Sun and counts the unlit faces, and the eclipse test
  ``asin(R/|r|) >= acos(r_hat . r_sun)`` fires on the day side. All three are right with r_sun
  the unit vector from the satellite to the Sun, which is what is used here; the eclipse test
  then reads ``asin(R/|r|) >= acos(-r_hat . s_hat)``, the cylindrical shadow.
* The torques of 2.2.2 and 2.2.3 are divided by m, carry the face cosine squared and have the
  cross product in the order that gives -(r_cp x F). Here each face's force is that of (2-2) and
  (2-3) times m, F_i = -k A_i C_i (n_i . u) u for faces with n_i . u > 0 (u = v_rel/|v_rel| and
  k = rho |v_rel|^2 / 2 for drag; u = satellite-to-Sun unit vector and k = SP for solar
  pressure), and the torque is sum_i r_cp,i x F_i with r_cp,i = l_i n_i + d_i - r_cm
  (l_i = side/2, d_i the configured centre-of-pressure offset, r_cm the centre-of-mass offset).
  For a centred cube this torque vanishes for every attitude.

Cost
----
Measured here (Python 3.11, brahe 1.8, this container; ``python3 -m apogen.harness.sim.environment``), every
model on: one ``rigid_body_rhs`` call takes 12-14 us, of which the eight brahe calls (epoch, Sun,
Moon, zonal gravity, two third-body terms, shadow, geodetic altitude) are about 3.3 us and the
rest is Python float arithmetic; with ``PlantConfig.undisturbed()`` about 4.5 us. Vector
arithmetic is done on Python floats (cheaper than small numpy arrays); the only allocations
are brahe's results and the returned array (pass ``out=`` to reuse one).

Modules
-------
``env_config`` (constants, ``PlantConfig``, ``Body``), ``attitude`` (quaternion kinematics),
``gravity`` (zonal gravity, Sun, Moon, gravity gradient), ``surface_forces`` (atmosphere, shadow,
faceted drag and solar pressure); this module assembles them into the derivative and re-exports
their public names.
"""
from __future__ import annotations

import bisect
import math

import brahe as bh
import numpy as np

from apogen.harness.sim.attitude import (_dcm, _qdot, _unit_q, quat_derivative, quat_from_axis_angle,
                                         quat_to_dcm)
from apogen.harness.sim.env_config import (AU, C_D_DEFAULT, C_R_DEFAULT, EPOCH_DEFAULT, FACE_NORMALS, J_ZONAL,
                                           MU_EARTH, MU_MOON, MU_SUN, OMEGA_EARTH, P_SOLAR, R_EARTH,
                                           VALLADO_EXP_ATMOSPHERE, Body, PlantConfig, _epoch0)
from apogen.harness.sim.gravity import (gravity_accel, gravity_gradient_torque, moon_position, sun_position,
                                        third_body_accel, zonal_accel)
from apogen.harness.sim.surface_forces import (_facets, altitude, density, drag_force_torque, facet_force_torque,
                                               illumination, srp_force_torque)

__all__ = [
    "AU", "C_D_DEFAULT", "C_R_DEFAULT", "EPOCH_DEFAULT", "FACE_NORMALS", "J_ZONAL", "MU_EARTH", "MU_MOON", "MU_SUN",
    "OMEGA_EARTH", "P_SOLAR", "R_EARTH", "VALLADO_EXP_ATMOSPHERE", "Body", "PlantConfig",
    "quat_derivative", "quat_from_axis_angle", "quat_to_dcm",
    "gravity_accel", "gravity_gradient_torque", "moon_position", "sun_position", "third_body_accel", "zonal_accel",
    "altitude", "density", "drag_force_torque", "facet_force_torque", "illumination", "srp_force_torque",
    "environment", "initial_state", "rigid_body_rhs",
]


# -- the derivative -------------------------------------------------------------------------------
_PART_KEYS = ("a_gravity", "a_sun", "a_moon", "a_drag", "a_srp", "tau_gg", "tau_aero", "tau_srp")


def _core(t, y, cfg, body, parts):
    """Accelerations (ECI, m/s^2) and torques (body, N m) of the environment at (t, y)."""
    d = cfg._d
    bd = body._d
    yl = y.tolist() if isinstance(y, np.ndarray) else [float(v) for v in y]
    rx, ry, rz, vx, vy, vz = yl[0:6]
    e1, e2, e3, et = _unit_q(yl[6:10])
    C = _dcm(e1, e2, e3, et)
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = C
    if isinstance(y, np.ndarray) and y.dtype == np.float64 and y.flags.c_contiguous:
        r = y[0:3]
    else:
        r = np.array(yl[0:3])
    m = body.mass

    # gravity
    if d["brahe_zonal"]:
        ax, ay, az = bh.accel_earth_zonal_gravity(r, int(cfg.zonal_degree)).tolist()
    else:
        ax, ay, az = zonal_accel(yl[0:3], cfg.mu, cfg.r_earth, d["j"], cfg.zonal_degree).tolist()
    if parts is not None:
        parts["a_gravity"] = np.array([ax, ay, az])

    need_sun = cfg.sun or cfg.srp
    if need_sun or cfg.moon:
        epc = _epoch0(cfg.epoch_utc) + float(t)
    if need_sun:
        r_sun = bh.sun_position(epc)
    if cfg.sun:
        sx, sy, sz = bh.accel_point_mass_gravity(r, r_sun, cfg.mu_sun).tolist()
        ax += sx
        ay += sy
        az += sz
        if parts is not None:
            parts["a_sun"] = np.array([sx, sy, sz])
    if cfg.moon:
        mx, my, mz = bh.accel_point_mass_gravity(r, bh.moon_position(epc), cfg.mu_moon).tolist()
        ax += mx
        ay += my
        az += mz
        if parts is not None:
            parts["a_moon"] = np.array([mx, my, mz])

    fbx = fby = fbz = 0.0  # body-frame surface force, N
    tx = ty = tz = 0.0  # body torque, N m
    half = 0.5 * body.side
    area = bd["area"]

    if cfg.drag:
        we = cfg.omega_earth
        wx_, wy_, wz_ = vx + we * ry, vy - we * rx, vz  # v - w_E x r
        vb = (c00 * wx_ + c01 * wy_ + c02 * wz_, c10 * wx_ + c11 * wy_ + c12 * wz_,
              c20 * wx_ + c21 * wy_ + c22 * wz_)
        vn = math.sqrt(vb[0] * vb[0] + vb[1] * vb[1] + vb[2] * vb[2])
        if cfg.altitude_model == "geodetic":
            h = bh.position_ecef_to_geodetic(r, bh.AngleFormat.RADIANS)[2]
        else:
            h = math.sqrt(rx * rx + ry * ry + rz * rz) - cfg.r_earth
        h0 = d["h0"]
        i = max(bisect.bisect_right(h0, h) - 1, 0)
        rho = d["rho0"][i] * math.exp(-(h - h0[i]) / d["H"][i])
        if vn > 0.0:
            inv = 1.0 / vn
            F, tau = _facets((vb[0] * inv, vb[1] * inv, vb[2] * inv), 0.5 * rho * vn * vn,
                             d["cd"], area, half, d["rel"], cfg.aero_torque)
        else:
            F, tau = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        fbx += F[0]
        fby += F[1]
        fbz += F[2]
        tx += tau[0]
        ty += tau[1]
        tz += tau[2]
        if parts is not None:
            parts["rho"] = rho
            parts["altitude"] = float(h)
            parts["a_drag"] = np.array(F) @ np.array(C) / m
            parts["tau_aero"] = np.array(tau)

    if cfg.srp:
        if cfg.shadow == "cylindrical":
            nu = bh.eclipse_cylindrical(r, r_sun)
        else:
            nu = bh.eclipse_conical(r, r_sun)
        F, tau = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        if nu > 0.0:
            dx, dy, dz = (r_sun - r).tolist()
            dn = math.sqrt(dx * dx + dy * dy + dz * dz)
            p = cfg.p_srp * nu
            if cfg.srp_inverse_square:
                p *= (AU / dn) ** 2
            dx, dy, dz = dx / dn, dy / dn, dz / dn
            sb = (c00 * dx + c01 * dy + c02 * dz, c10 * dx + c11 * dy + c12 * dz,
                  c20 * dx + c21 * dy + c22 * dz)
            F, tau = _facets(sb, p, d["cr"], area, half, d["rel"], cfg.solar_torque)
        fbx += F[0]
        fby += F[1]
        fbz += F[2]
        tx += tau[0]
        ty += tau[1]
        tz += tau[2]
        if parts is not None:
            parts["illumination"] = float(nu)
            parts["a_srp"] = np.array(F) @ np.array(C) / m
            parts["tau_srp"] = np.array(tau)

    if cfg.gravity_gradient:
        rbx = c00 * rx + c01 * ry + c02 * rz
        rby = c10 * rx + c11 * ry + c12 * rz
        rbz = c20 * rx + c21 * ry + c22 * rz
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = bd["J"]
        jx = j00 * rbx + j01 * rby + j02 * rbz
        jy = j10 * rbx + j11 * rby + j12 * rbz
        jz = j20 * rbx + j21 * rby + j22 * rbz
        r2 = rbx * rbx + rby * rby + rbz * rbz
        g = 3.0 * cfg.mu / (r2 * r2 * math.sqrt(r2))
        gx, gy, gz = g * (rby * jz - rbz * jy), g * (rbz * jx - rbx * jz), g * (rbx * jy - rby * jx)
        tx += gx
        ty += gy
        tz += gz
        if parts is not None:
            parts["tau_gg"] = np.array([gx, gy, gz])

    return yl, C, (ax, ay, az), (fbx, fby, fbz), (tx, ty, tz)


def environment(t, y, cfg: PlantConfig, body: Body) -> dict:
    """The separate environment terms at (t, y): accelerations in ECI (m/s^2) a_gravity (two-body
    + zonal), a_sun, a_moon, a_drag, a_srp; torques in body axes (N m) tau_gg, tau_aero, tau_srp;
    and rho (kg/m^3), altitude (m), illumination. Terms switched off are zero."""
    parts = {k: np.zeros(3) for k in _PART_KEYS}
    parts.update(rho=0.0, altitude=float("nan"), illumination=float("nan"))
    _core(t, np.asarray(y, dtype=float), cfg, body, parts)
    return parts


def rigid_body_rhs(t, y, cfg: PlantConfig, body: Body, f_ctrl_body=None, tau_ctrl=None,
                   f_ctrl_eci=None, out=None) -> np.ndarray:
    """dy/dt for y = [r_eci, v_eci, q (scalar last), w_body] (13).

    r_dot = v; v_dot = gravity (two-body + zonal) + Sun + Moon + (F_drag + F_srp + F_ctrl)/m;
    q_dot = 1/2 Xi(q) w (2-7); J w_dot = tau - w x J w (2-4) with tau = gravity gradient +
    aerodynamic + solar + tau_ctrl. Control inputs (zero by default): f_ctrl_body (N, body
    axes; thrusters), f_ctrl_eci (N, ECI), tau_ctrl (N m, body axes; wheels). ``out`` (13,
    float) is filled and returned if given."""
    yl, C, (ax, ay, az), (fbx, fby, fbz), (tx, ty, tz) = _core(t, y, cfg, body, None)
    if f_ctrl_body is not None:
        fx, fy, fz = (float(v) for v in f_ctrl_body)
        fbx += fx
        fby += fy
        fbz += fz
    if tau_ctrl is not None:
        ux, uy, uz = (float(v) for v in tau_ctrl)
        tx += ux
        ty += uy
        tz += uz
    (c00, c01, c02), (c10, c11, c12), (c20, c21, c22) = C
    im = 1.0 / body.mass
    # body -> ECI is C^T
    ax += im * (c00 * fbx + c10 * fby + c20 * fbz)
    ay += im * (c01 * fbx + c11 * fby + c21 * fbz)
    az += im * (c02 * fbx + c12 * fby + c22 * fbz)
    if f_ctrl_eci is not None:
        fx, fy, fz = (float(v) for v in f_ctrl_eci)
        ax += im * fx
        ay += im * fy
        az += im * fz
    wx, wy, wz = yl[10:13]
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = body._d["J"]
    hx = j00 * wx + j01 * wy + j02 * wz
    hy = j10 * wx + j11 * wy + j12 * wz
    hz = j20 * wx + j21 * wy + j22 * wz
    bx = tx - (wy * hz - wz * hy)
    by = ty - (wz * hx - wx * hz)
    bz = tz - (wx * hy - wy * hx)
    (i00, i01, i02), (i10, i11, i12), (i20, i21, i22) = body._d["Ji"]
    qd = _qdot(yl[6], yl[7], yl[8], yl[9], wx, wy, wz)
    vals = (yl[3], yl[4], yl[5], ax, ay, az, qd[0], qd[1], qd[2], qd[3],
            i00 * bx + i01 * by + i02 * bz, i10 * bx + i11 * by + i12 * bz,
            i20 * bx + i21 * by + i22 * bz)
    if out is None:
        return np.array(vals)
    out[:] = vals
    return out


def initial_state(r, v, q=(0.0, 0.0, 0.0, 1.0), w=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Stack r (m), v (m/s), q (scalar last) and w (rad/s, body) into the 13-state."""
    return np.concatenate([np.asarray(r, float), np.asarray(v, float), np.asarray(q, float),
                           np.asarray(w, float)])


def _bench(n: int = 20000) -> dict:
    """Microseconds per rigid_body_rhs call: full environment and undisturbed."""
    import timeit

    body = Body()
    y = initial_state([-1182.959348e3, 6817.396210e3, 904.495486e3],
                      [175.776, -963.776, 7494.102], quat_from_axis_angle([1, 2, 3], 0.7),
                      [0.01, -0.02, 0.03])
    out = {}
    for name, cfg in (("full", PlantConfig()), ("undisturbed", PlantConfig.undisturbed())):
        rigid_body_rhs(0.0, y, cfg, body)
        out[name] = min(timeit.repeat(lambda: rigid_body_rhs(12.5, y, cfg, body),
                                      number=n, repeat=3)) / n * 1e6
    return out


if __name__ == "__main__":  # pragma: no cover
    print({k: f"{v:.1f} us" for k, v in _bench().items()})
