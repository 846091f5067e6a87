"""Constants and configuration of the plant's environment: brahe's Earth, Sun and Moon constants,
the cube's face normals, Vallado's exponential atmosphere table, ``PlantConfig`` (which models are
on and the parameters the dissertation leaves open; the choices are listed in
``apogen.harness.sim.environment``) and ``Body`` (one spacecraft as a rigid cube), with the
derived values the force models read from them (``_d``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import lru_cache

import brahe as bh
import numpy as np

from apogen.config import inertia_problem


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
    """Environment models and the parameters the dissertation leaves open (see
    ``apogen.harness.sim.environment``).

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
    3 m, which is the default here. Each face has area side^2. The inertia is Table 8-3's with
    I_yy = 110 kg m^2 for the printed 100, which no rigid body has (docs/departures.md); an inertia
    that is not a rigid body's (not symmetric positive definite, or a principal moment above the
    sum of the other two) is refused.
    """

    mass: float = 100.0  # kg
    side: float = 3.0  # m
    inertia: tuple = ((300.0, 20.0, 10.0), (20.0, 110.0, 0.0), (10.0, 0.0, 200.0))  # kg m^2
    _d: dict = field(default=None, init=False, repr=False, compare=False, hash=False)

    def __post_init__(self):
        why = inertia_problem(self.inertia)
        if why:
            raise ValueError(f"inertia: {why}")
        J = np.asarray(self.inertia, dtype=float)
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


_DEFAULT_CFG = PlantConfig()
