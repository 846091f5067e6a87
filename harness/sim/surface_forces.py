"""Surface forces of the plant: the exponential atmosphere and the altitude it is read at, the
Earth's shadow, and the faceted drag and solar-pressure forces on the cube with their torques
about the centre of mass (dissertation (2-2), (2-3) and 2.2.2, 2.2.3 as corrected in
``apogen.harness.sim.environment``). Forces and torques in body axes, N and N m.
"""
from __future__ import annotations

import bisect
import math

import brahe as bh
import numpy as np

from apogen.harness.sim.env_config import _DEFAULT_CFG, _ZERO6x3, Body, PlantConfig, _six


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
