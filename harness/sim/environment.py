"""Environment and rigid-body dynamics of the high-fidelity plant (seed chapters 2 and 3).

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
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import brahe as bh
import numpy as np

# -- constants ------------------------------------------------------------------------------------
MU_EARTH = bh.GM_EARTH  # m^3/s^2, EGM2008 (brahe)
R_EARTH = bh.R_EARTH  # m, EGM2008/GGM05 reference radius (brahe)
J_ZONAL = (bh.J2_EARTH, bh.J3_EARTH, bh.J4_EARTH, bh.J5_EARTH, bh.J6_EARTH)  # EGM2008 (brahe)
OMEGA_EARTH = bh.OMEGA_EARTH  # rad/s, IERS mean rotation rate (brahe)
MU_SUN = bh.GM_SUN  # m^3/s^2 (brahe)
MU_MOON = bh.GM_MOON  # m^3/s^2 (brahe)
AU = bh.AU  # m
P_SOLAR = 4.57e-6  # N/m^2, mean solar pressure of dissertation section 2.1.3 (brahe's P_SUN is 4.56e-6)
C_D_DEFAULT = 2.2  # usual flat-plate free-molecular value (Vallado 8.6.2); not in the dissertation
C_R_DEFAULT = 1.3  # between absorbing (1) and fully reflecting (2); not in the dissertation
EPOCH_DEFAULT = "2011-01-01T12:00:00Z"  # MJD 55562.5 UTC; not in the dissertation

#: Outward unit normals n1..n6 of the cube faces, body frame: +x, -x, +y, -y, +z, -z.
FACE_NORMALS = np.array(
    [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float
)
FACE_NORMALS.setflags(write=False)

#: Exponential atmosphere, Vallado, *Fundamentals of Astrodynamics and Applications*, 4th ed.
#: (2013), Table 8-4 (3rd ed. p. 564): base altitude h0 [km], nominal density rho0 [kg/m^3],
#: scale height H [km]; rho(h) = rho0 exp(-(h - h0)/H) for h0 <= h < next h0 (last row above
#: 1000 km, first row below 0). Consecutive rows meet within 1.4e-3 at 25 km and within 1e-4
#: everywhere else (the table's four significant figures).
VALLADO_EXP_ATMOSPHERE = (
    (0.0, 1.225, 7.249),
    (25.0, 3.899e-2, 6.349),
    (30.0, 1.774e-2, 6.682),
    (40.0, 3.972e-3, 7.554),
    (50.0, 1.057e-3, 8.382),
    (60.0, 3.206e-4, 7.714),
    (70.0, 8.770e-5, 6.549),
    (80.0, 1.905e-5, 5.799),
    (90.0, 3.396e-6, 5.382),
    (100.0, 5.297e-7, 5.877),
    (110.0, 9.661e-8, 7.263),
    (120.0, 2.438e-8, 9.473),
    (130.0, 8.484e-9, 12.636),
    (140.0, 3.845e-9, 16.149),
    (150.0, 2.070e-9, 22.523),
    (180.0, 5.464e-10, 29.740),
    (200.0, 2.789e-10, 37.105),
    (250.0, 7.248e-11, 45.546),
    (300.0, 2.418e-11, 53.628),
    (350.0, 9.518e-12, 53.298),
    (400.0, 3.725e-12, 58.515),
    (450.0, 1.585e-12, 60.828),
    (500.0, 6.967e-13, 63.822),
    (600.0, 1.454e-13, 71.835),
    (700.0, 3.614e-14, 88.667),
    (800.0, 1.170e-14, 124.64),
    (900.0, 5.245e-15, 181.05),
    (1000.0, 3.019e-15, 268.00),
)

_ZERO6x3 = ((0.0, 0.0, 0.0),) * 6


def _six(value, name):
    if np.ndim(value) == 0:
        out = (float(value),) * 6
    else:
        out = tuple(float(v) for v in value)
    if len(out) != 6 or not all(math.isfinite(v) and v >= 0.0 for v in out):
        raise ValueError(f"{name}: need one non-negative number or six, got {value!r}")
    return out


@lru_cache(maxsize=32)
def _epoch0(epoch_utc: str):
    return bh.Epoch(epoch_utc)


# -- configuration --------------------------------------------------------------------------------
@dataclass(frozen=True)
class PlantConfig:
    """Environment models and the parameters the dissertation leaves open (see the module docstring).

    The switches turn single models off, e.g. for validation against the linear STMs;
    ``PlantConfig.undisturbed()`` leaves two-body gravity alone. ``zonal_degree`` 0 or 1 is
    two-body gravity, 2..6 adds J2..J_degree.
    """

    epoch_utc: str = EPOCH_DEFAULT  # t = 0; ISO string parsed by brahe.Epoch
    mu: float = MU_EARTH
    r_earth: float = R_EARTH
    j_zonal: tuple = J_ZONAL  # J2..J6
    zonal_degree: int = 6
    omega_earth: float = OMEGA_EARTH  # co-rotating atmosphere, about ECI z
    mu_sun: float = MU_SUN
    mu_moon: float = MU_MOON
    c_d: float | tuple = C_D_DEFAULT  # one value or six (per face n1..n6)
    c_r: float | tuple = C_R_DEFAULT  # one value or six
    p_srp: float = P_SOLAR
    srp_inverse_square: bool = False  # scale p_srp by (AU/|r_sun - r|)^2
    cm_offset: tuple = (0.0, 0.0, 0.0)  # r_cm: centre of mass from geometric centre, body, m
    cp_offsets: tuple = _ZERO6x3  # d_i: centre of pressure of face i from the face centre, m
    atmosphere: tuple = VALLADO_EXP_ATMOSPHERE
    altitude_model: str = "geodetic"  # "geodetic" (WGS84, brahe) or "spherical" (|r| - R_E)
    shadow: str = "cylindrical"  # "cylindrical" or "conical" (brahe; conical has penumbra)
    drag: bool = True
    srp: bool = True
    sun: bool = True  # third-body Sun
    moon: bool = True  # third-body Moon
    gravity_gradient: bool = True
    aero_torque: bool = True
    solar_torque: bool = True
    _d: dict = field(default=None, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self):
        j = tuple(float(v) for v in self.j_zonal)
        if len(j) != 5:
            raise ValueError("j_zonal: need J2..J6 (five numbers)")
        if not 0 <= int(self.zonal_degree) <= 6:
            raise ValueError("zonal_degree: 0..6")
        if self.altitude_model not in ("geodetic", "spherical"):
            raise ValueError("altitude_model: 'geodetic' or 'spherical'")
        if self.shadow not in ("cylindrical", "conical"):
            raise ValueError("shadow: 'cylindrical' or 'conical'")
        cp = np.asarray(self.cp_offsets, dtype=float)
        cm = np.asarray(self.cm_offset, dtype=float)
        if cp.shape != (6, 3) or cm.shape != (3,):
            raise ValueError("cp_offsets must be 6x3 and cm_offset a 3-vector")
        tab = np.asarray(self.atmosphere, dtype=float)
        if tab.ndim != 2 or tab.shape[1] != 3 or np.any(np.diff(tab[:, 0]) <= 0):
            raise ValueError("atmosphere: rows (h0 km, rho0 kg/m^3, H km), h0 increasing")
        _epoch0(self.epoch_utc)  # parse now so a bad string fails here
        brahe_zonal = (
            self.mu == bh.GM_EARTH and self.r_earth == bh.R_EARTH and j == J_ZONAL
        )
        d = dict(
            cd=_six(self.c_d, "c_d"),
            cr=_six(self.c_r, "c_r"),
            rel=tuple(tuple(float(x) for x in row) for row in (cp - cm)),  # d_i - r_cm
            h0=[float(h) * 1e3 for h in tab[:, 0]],
            rho0=[float(v) for v in tab[:, 1]],
            H=[float(v) * 1e3 for v in tab[:, 2]],
            brahe_zonal=brahe_zonal,
            j=j,
        )
        object.__setattr__(self, "_d", d)

    @classmethod
    def undisturbed(cls, **kw) -> "PlantConfig":
        """Two-body gravity only, no disturbance force or torque."""
        off = dict(zonal_degree=0, drag=False, srp=False, sun=False, moon=False,
                   gravity_gradient=False, aero_torque=False, solar_torque=False)
        off.update(kw)
        return cls(**off)

    def with_(self, **kw) -> "PlantConfig":
        return replace(self, **kw)

    def epoch_at(self, t: float):
        """brahe Epoch at t seconds after epoch_utc."""
        return _epoch0(self.epoch_utc) + float(t)


@dataclass(frozen=True)
class Body:
    """One spacecraft: a rigid cube (Tables 8-3, 8-4, 8-7: m = 100 kg, l = 3 m, J as below).

    Chapter 3 of the dissertation says the cube side is 1 m; the chapter-8 tables the scenarios use say
    3 m, which is the default here. Each face has area side^2.
    """

    mass: float = 100.0  # kg
    side: float = 3.0  # m
    inertia: tuple = ((300.0, 20.0, 10.0), (20.0, 100.0, 0.0), (10.0, 0.0, 200.0))  # kg m^2
    _d: dict = field(default=None, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self):
        J = np.asarray(self.inertia, dtype=float)
        if J.shape != (3, 3) or not np.allclose(J, J.T) or np.linalg.eigvalsh(J).min() <= 0:
            raise ValueError("inertia: need a symmetric positive definite 3x3")
        if not (self.mass > 0 and self.side > 0):
            raise ValueError("mass and side must be positive")
        Ji = np.linalg.inv(J)
        object.__setattr__(self, "_d", dict(
            J=tuple(tuple(float(x) for x in row) for row in J),
            Ji=tuple(tuple(float(x) for x in row) for row in Ji),
            area=float(self.side) ** 2,
        ))

    @property
    def J(self) -> np.ndarray:
        return np.array(self._d["J"])

    @property
    def area(self) -> float:
        return self._d["area"]


# -- attitude -------------------------------------------------------------------------------------
def quat_to_dcm(q) -> np.ndarray:
    """C_BI(q) = Xi^T Psi of dissertation section 2.3.3 (q scalar last, normalised here): ECI -> body."""
    return np.array(_dcm(*_unit_q(q)))


def _unit_q(q):
    e1, e2, e3, et = (float(v) for v in q)
    s = 1.0 / math.sqrt(e1 * e1 + e2 * e2 + e3 * e3 + et * et)
    return e1 * s, e2 * s, e3 * s, et * s


def _dcm(e1, e2, e3, et):
    d = et * et - e1 * e1 - e2 * e2 - e3 * e3
    return (
        (d + 2 * e1 * e1, 2 * (e1 * e2 + et * e3), 2 * (e1 * e3 - et * e2)),
        (2 * (e2 * e1 - et * e3), d + 2 * e2 * e2, 2 * (e2 * e3 + et * e1)),
        (2 * (e3 * e1 + et * e2), 2 * (e3 * e2 - et * e1), d + 2 * e3 * e3),
    )


def quat_from_axis_angle(axis, angle: float) -> np.ndarray:
    """q = [sin(theta/2) e, cos(theta/2)] (seed 2.3.3): C_BI(q) = C(e, theta)."""
    e = np.asarray(axis, dtype=float)
    e = e / np.linalg.norm(e)
    return np.concatenate([math.sin(angle / 2) * e, [math.cos(angle / 2)]])


def quat_derivative(q, w) -> np.ndarray:
    """(2-7): q_dot = 1/2 Xi(q) w, i.e. eps_dot = (eta w + eps x w)/2, eta_dot = -eps.w/2."""
    return np.array(_qdot(*(float(v) for v in q), *(float(v) for v in w)))


def _qdot(e1, e2, e3, et, wx, wy, wz):
    return (
        0.5 * (et * wx + e2 * wz - e3 * wy),
        0.5 * (et * wy + e3 * wx - e1 * wz),
        0.5 * (et * wz + e1 * wy - e2 * wx),
        -0.5 * (e1 * wx + e2 * wy + e3 * wz),
    )


# -- environment ----------------------------------------------------------------------------------
def density(h: float, cfg: PlantConfig | None = None) -> float:
    """Exponential atmosphere (Vallado Table 8-4 unless cfg.atmosphere says otherwise), h in m."""
    d = (cfg or _DEFAULT_CFG)._d
    h0 = d["h0"]
    i = max(bisect.bisect_right(h0, h) - 1, 0)
    return d["rho0"][i] * math.exp(-(h - h0[i]) / d["H"][i])


def altitude(r, cfg: PlantConfig | None = None) -> float:
    """Altitude in m for the atmosphere: geodetic (WGS84, brahe) or |r| - R_E."""
    cfg = cfg or _DEFAULT_CFG
    r = np.asarray(r, dtype=float)
    if cfg.altitude_model == "geodetic":
        return float(bh.position_ecef_to_geodetic(r, bh.AngleFormat.RADIANS)[2])
    return math.sqrt(float(r @ r)) - cfg.r_earth


def zonal_accel(r, mu=MU_EARTH, r_earth=R_EARTH, j=J_ZONAL, degree=6) -> np.ndarray:
    """Hand-written two-body + zonal J2..J_degree acceleration (pole = z), from V = mu/r [1 -
    sum J_n (R/r)^n P_n(z/r)]: a = grad V = sum_n mu J_n (R/r)^n / r^2 [((n+1) P_n + u P_n') r_hat
    - P_n' z_hat] - mu r / r^3, with u = z/r and the Legendre recursions for P_n and P_n'."""
    x, y, z = (float(v) for v in r)
    r2 = x * x + y * y + z * z
    rn = math.sqrt(r2)
    u = z / rn
    a_r = -mu / r2  # radial component (along r_hat)
    a_z = 0.0
    p_prev, p = 1.0, u  # P0, P1
    dp_prev, dp = 0.0, 1.0  # P0', P1'
    rr = r_earth / rn
    fac = mu / r2 * rr
    for n in range(2, degree + 1):
        p_prev, p = p, ((2 * n - 1) * u * p - (n - 1) * p_prev) / n
        dp_prev, dp = dp, dp_prev + (2 * n - 1) * p_prev
        fac *= rr
        jn = j[n - 2] * fac
        a_r += jn * ((n + 1) * p + u * dp)
        a_z -= jn * dp
    return np.array([a_r * x / rn, a_r * y / rn, a_r * z / rn + a_z])


def gravity_accel(r, cfg: PlantConfig | None = None) -> np.ndarray:
    """Two-body + zonal acceleration in ECI (brahe if cfg's constants are brahe's)."""
    cfg = cfg or _DEFAULT_CFG
    r = np.ascontiguousarray(r, dtype=float)
    if cfg._d["brahe_zonal"]:
        return bh.accel_earth_zonal_gravity(r, int(cfg.zonal_degree))
    return zonal_accel(r, cfg.mu, cfg.r_earth, cfg._d["j"], int(cfg.zonal_degree))


def sun_position(cfg: PlantConfig, t: float) -> np.ndarray:
    """Sun position in ECI (GCRF), m, brahe's analytic model."""
    return bh.sun_position(cfg.epoch_at(t))


def moon_position(cfg: PlantConfig, t: float) -> np.ndarray:
    """Moon position in ECI (GCRF), m, brahe's analytic model."""
    return bh.moon_position(cfg.epoch_at(t))


def third_body_accel(r, r_body, mu_body) -> np.ndarray:
    """mu_b ((R_b - r)/|R_b - r|^3 - R_b/|R_b|^3) (seed 2.1.4), via brahe."""
    return bh.accel_point_mass_gravity(
        np.ascontiguousarray(r, dtype=float), np.ascontiguousarray(r_body, dtype=float),
        float(mu_body))


def illumination(r, r_sun, cfg: PlantConfig | None = None) -> float:
    """Fraction of the Sun seen: 0 in umbra, 1 in sunlight (brahe cylindrical or conical)."""
    cfg = cfg or _DEFAULT_CFG
    r = np.ascontiguousarray(r, dtype=float)
    r_sun = np.ascontiguousarray(r_sun, dtype=float)
    if cfg.shadow == "cylindrical":
        return float(bh.eclipse_cylindrical(r, r_sun))
    return float(bh.eclipse_conical(r, r_sun))


def _facets(u, k, coef, area, half, rel, want_torque):
    """Sum over the cube's faces of F_i = -k A C_i (n_i.u) u for n_i.u > 0, and of r_cp,i x F_i.

    u: body-frame unit vector (3 floats), k: pressure (N/m^2), coef: six C_i, rel: six d_i - r_cm.
    Returns (F (3 floats), tau (3 floats))."""
    w_sum = 0.0
    mx = my = mz = 0.0  # sum w_i r_cp,i
    for axis in range(3):
        c = u[axis]
        if c == 0.0:
            continue
        i = 2 * axis if c > 0.0 else 2 * axis + 1
        w = area * coef[i] * abs(c)
        w_sum += w
        if want_torque:
            ox, oy, oz = rel[i]
            sgn = half if c > 0.0 else -half
            if axis == 0:
                ox += sgn
            elif axis == 1:
                oy += sgn
            else:
                oz += sgn
            mx += w * ox
            my += w * oy
            mz += w * oz
    s = -k * w_sum
    fx, fy, fz = s * u[0], s * u[1], s * u[2]
    if not want_torque:
        return (fx, fy, fz), (0.0, 0.0, 0.0)
    # tau = sum w_i r_cp,i x (-k u) = m x (-k u)
    kx, ky, kz = -k * u[0], -k * u[1], -k * u[2]
    return (fx, fy, fz), (my * kz - mz * ky, mz * kx - mx * kz, mx * ky - my * kx)


def facet_force_torque(u_body, k, coef, area, side, rel=_ZERO6x3):
    """Public form of the faceted force/torque: returns (F_body, tau_body) as arrays.

    F = -k sum_i gamma_i A C_i (n_i . u) u, gamma_i = [n_i . u > 0]; tau = sum_i r_cp,i x F_i,
    r_cp,i = (side/2) n_i + rel_i. Drag: u = v_rel/|v_rel|, k = rho |v_rel|^2/2, C = C_D.
    Solar pressure: u = unit vector satellite->Sun, k = SP (times illumination), C = C_R."""
    u = tuple(float(v) for v in u_body)
    rel = tuple(tuple(float(x) for x in row) for row in rel)
    F, tau = _facets(u, float(k), _six(coef, "coef"), float(area), 0.5 * side, rel, True)
    return np.array(F), np.array(tau)


def drag_force_torque(v_rel_body, rho, cfg: PlantConfig, body: Body):
    """Drag (2-2) times m and its torque, body frame, for v_rel in body components."""
    v = np.asarray(v_rel_body, dtype=float)
    vn = float(np.linalg.norm(v))
    if vn == 0.0:
        return np.zeros(3), np.zeros(3)
    F, tau = _facets(tuple(v / vn), 0.5 * rho * vn * vn, cfg._d["cd"], body.area,
                     0.5 * body.side, cfg._d["rel"], True)
    return np.array(F), np.array(tau)


def srp_force_torque(s_hat_body, nu, cfg: PlantConfig, body: Body, p=None):
    """Solar pressure (2-3) times m and its torque, body frame; s_hat: satellite->Sun unit."""
    s = np.asarray(s_hat_body, dtype=float)
    s = s / np.linalg.norm(s)
    F, tau = _facets(tuple(s), (cfg.p_srp if p is None else p) * nu, cfg._d["cr"], body.area,
                     0.5 * body.side, cfg._d["rel"], True)
    return np.array(F), np.array(tau)


def gravity_gradient_torque(r_body, mu, J) -> np.ndarray:
    """tau_gg = 3 mu / |r|^5 r_b x (J r_b) (seed 2.2.1 with c = -r_b/|r_b|), body frame."""
    r = np.asarray(r_body, dtype=float)
    J = np.asarray(J, dtype=float)
    rn = float(np.linalg.norm(r))
    return 3.0 * mu / rn**5 * np.cross(r, J @ r)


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


_DEFAULT_CFG = PlantConfig()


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
