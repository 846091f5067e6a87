"""Gravitational accelerations and torque of the plant: two-body + zonal J2..J6 gravity (brahe, or
the hand-written Legendre recursion when the configured constants differ from brahe's), the
Sun's and Moon's positions (brahe's analytic series) and their third-body accelerations in the
difference form, and the gravity-gradient torque. Inputs in ECI (m) unless named body.
"""
from __future__ import annotations

import math

import brahe as bh
import numpy as np

from apogen.harness.sim.env_config import _DEFAULT_CFG, J_ZONAL, MU_EARTH, R_EARTH, PlantConfig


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
    """mu_b ((R_b - r)/|R_b - r|^3 - R_b/|R_b|^3) (dissertation section 2.1.4), via brahe."""
    return bh.accel_point_mass_gravity(
        np.ascontiguousarray(r, dtype=float), np.ascontiguousarray(r_body, dtype=float),
        float(mu_body))


def gravity_gradient_torque(r_body, mu, J) -> np.ndarray:
    """tau_gg = 3 mu / |r|^5 r_b x (J r_b) (dissertation section 2.2.1 with c = -r_b/|r_b|), body frame."""
    r = np.asarray(r_body, dtype=float)
    J = np.asarray(J, dtype=float)
    rn = float(np.linalg.norm(r))
    return 3.0 * mu / rn**5 * np.cross(r, J @ r)
