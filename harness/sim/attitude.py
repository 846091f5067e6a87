"""Attitude kinematics of the plant: the quaternion ``q = [eps1, eps2, eps3, eta]`` (scalar last,
dissertation (2-6)) and its direction cosine matrix ``C_BI(q)`` (ECI -> body), the kinematics
``q_dot = 1/2 Xi(q) w`` (2-7), the inverse ``dcm_to_quat`` and the attitude error of a body
from a reference attitude. The underscored float-tuple forms are what the derivative in
``apogen.harness.sim.environment`` calls (cheaper than small numpy arrays).
"""
from __future__ import annotations

import math

import numpy as np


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
    """q = [sin(theta/2) e, cos(theta/2)] (dissertation section 2.3.3): C_BI(q) = C(e, theta)."""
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


def dcm_to_quat(C) -> np.ndarray:
    """Inverse of quat_to_dcm (C = (eta^2 - eps.eps) I + 2 eps eps' - 2 eta [eps x]),
    Shepperd's method; returns eta >= 0."""
    C = np.asarray(C, float)
    tr = C[0, 0] + C[1, 1] + C[2, 2]
    cand = (tr, C[0, 0], C[1, 1], C[2, 2])
    i = int(np.argmax(cand))
    if i == 0:
        et = 0.5 * math.sqrt(1.0 + tr)
        f = 0.25 / et
        e = np.array([(C[1, 2] - C[2, 1]) * f, (C[2, 0] - C[0, 2]) * f, (C[0, 1] - C[1, 0]) * f])
    else:
        k = i - 1
        a, b = (k + 1) % 3, (k + 2) % 3
        ek = 0.5 * math.sqrt(max(1.0 + 2.0 * C[k, k] - tr, 0.0))
        f = 0.25 / ek
        e = np.zeros(3)
        e[k] = ek
        e[a] = (C[k, a] + C[a, k]) * f
        e[b] = (C[k, b] + C[b, k]) * f
        et = (C[a, b] - C[b, a]) * f
    q = np.array([e[0], e[1], e[2], et])
    return -q if et < 0 else q


def attitude_error(q, C_ref) -> np.ndarray:
    """q_e (scalar last, eta >= 0) of C_e = C(q) C_ref^T, the rotation from reference to body."""
    return dcm_to_quat(quat_to_dcm(q) @ C_ref.T)
