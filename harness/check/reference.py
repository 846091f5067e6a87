"""Independent numerics for validating the generated C.

Nothing here uses the derivations: the models are written again from the dissertation's
scalar equations (A-5, A-6, A-12; docs/departures.md A1 for A-5) and solved numerically
(tight DOP853 integration, matrix exponentials, shooting, two-body orbits).
"""
from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp
from scipy.linalg import expm

MU_EARTH = 3.986004418e14  # m^3/s^2
RTOL = 1e-13


def skew(a) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


# -- models ---------------------------------------------------------------------------------
def cwh_matrix(n: float) -> np.ndarray:
    """A of (A-6) for [r; v]."""
    A = np.zeros((6, 6))
    A[:3, 3:] = np.eye(3)
    A[3, 0], A[5, 2] = 3 * n * n, -n * n
    A[3, 4], A[4, 3] = 2 * n, -2 * n
    return A


def saa_matrices(J, wt) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A, B and the coasting input u = -wt x J wt of (A-12)."""
    J, wt = np.asarray(J, float), np.asarray(wt, float)
    Ji = np.linalg.inv(J)
    A21 = Ji @ (np.outer(wt, wt) @ J - skew(wt) @ J @ skew(wt) - (wt @ J @ wt) * np.eye(3))
    A22 = Ji @ (skew(J @ wt) - skew(wt) @ J - J @ skew(wt))
    A = np.block([[np.zeros((3, 3)), np.eye(3)], [A21, A22]])
    B = np.vstack([np.zeros((3, 3)), Ji])
    return A, B, -skew(wt) @ J @ wt


def yath_time_rhs(theta: float, s: np.ndarray, e: float, k: float = 1.0) -> np.ndarray:
    """d/dtheta of the time-domain state [r; dr/dt] of (A-5), omega = k^2 (1 + e cos theta)^2."""
    rho = 1 + e * np.cos(theta)
    w = k * k * rho * rho
    wdot = w * (-2 * k * k * e * np.sin(theta) * rho)  # omega * d omega / d theta
    mu_r3 = k * w**1.5
    x, y, z, vx, vy, vz = s[:6]
    acc = np.array([
        2 * mu_r3 * x + w * w * x + wdot * y + 2 * w * vy,
        -mu_r3 * y + w * w * y - wdot * x - 2 * w * vx,
        -mu_r3 * z,
    ])
    return np.concatenate([s[3:6], acc]) / w


def yath_theta_matrix(e: float, k: float = 1.0):
    """A(theta) for [r; dr/dtheta], built numerically from the time-domain equations (A-5)."""

    def A(th: float) -> np.ndarray:
        rho = 1 + e * np.cos(th)
        w = k * k * rho * rho
        wp = -2 * k * k * e * np.sin(th) * rho  # d omega / d theta
        cols = []
        for x in np.eye(6):
            ds = yath_time_rhs(th, np.concatenate([x[:3], w * x[3:]]), e, k)
            cols.append(np.concatenate([ds[:3], (ds[3:] - wp * x[3:]) / w]))
        return np.array(cols).T

    return A


def two_dof_matrix(t: float) -> np.ndarray:
    """A(t) of the Table 7-1 LQ example."""
    return np.array([[0.0, 1.0], [np.sin(t), 0.0]])


# -- state transition matrices --------------------------------------------------------------
def _integrate_stm(rhs, t0: float, t1: float, n: int = 6) -> np.ndarray:
    if t1 == t0:
        return np.eye(n)

    def f(t, y):
        return np.concatenate([rhs(t, y[i * n:(i + 1) * n]) for i in range(n)])

    sol = solve_ivp(f, (t0, t1), np.eye(n).T.ravel(), method="DOP853", rtol=RTOL, atol=1e-14)
    return sol.y[:, -1].reshape(n, n).T


def cwh_stm(n: float, t: float, method: str = "integrate") -> np.ndarray:
    A = cwh_matrix(n)
    if method == "expm":
        return expm(A * t)
    return _integrate_stm(lambda _, x: A @ x, 0.0, t)


def saa_stm(J, wt, t: float, method: str = "integrate") -> np.ndarray:
    A, _, _ = saa_matrices(J, wt)
    if method == "expm":
        return expm(A * t)
    return _integrate_stm(lambda _, x: A @ x, 0.0, t)


def ell_stm(e: float, theta0: float, theta: float, k: float = 1.0) -> np.ndarray:
    """STM for [r; dr/dtheta]: the time-domain (A-5) STM integrated in theta, then rescaled."""
    phi_t = _integrate_stm(lambda th, s: yath_time_rhs(th, s, e, k), theta0, theta)

    def D(th):
        w = k * k * (1 + e * np.cos(th)) ** 2
        return np.diag([1, 1, 1, w, w, w])

    return np.linalg.inv(D(theta)) @ phi_t @ D(theta0)


# -- two-point boundary value problems by shooting ------------------------------------------
def shoot(propagate, r0, v0, rf) -> tuple[np.ndarray, np.ndarray]:
    """(dv_i, dv_f) by shooting: Newton on the initial rate until propagate([r0; v]) hits rf.

    The Jacobian is taken by finite differences of the propagated trajectories (the map is
    affine, so two Newton steps reach the integration accuracy); dv_f zeroes the final rate.
    """
    r0, v0, rf = (np.asarray(a, float) for a in (r0, v0, rf))

    def miss(v):
        return propagate(np.concatenate([r0, v]))[:3] - rf

    v = v0.copy()
    h = 1e-3 * max(np.abs(rf - r0).max(), 1.0)
    for _ in range(2):
        m = miss(v)
        Jm = np.column_stack([(miss(v + h * ei) - m) / h for ei in np.eye(3)])
        v = v - np.linalg.solve(Jm, m)
    xf = propagate(np.concatenate([r0, v]))
    return v - v0, -xf[3:]


def linear_propagator(A: np.ndarray, T: float, forcing=None):
    def prop(x0):
        f = (lambda t, x: A @ x) if forcing is None else (lambda t, x: A @ x + forcing)
        return solve_ivp(f, (0.0, T), x0, method="DOP853", rtol=RTOL, atol=1e-14).y[:, -1]

    return prop


def ell_propagator(e: float, theta0: float, thetaf: float, k: float = 1.0):
    def prop(x0):
        w0 = k * k * (1 + e * np.cos(theta0)) ** 2
        wf = k * k * (1 + e * np.cos(thetaf)) ** 2
        s0 = np.concatenate([x0[:3], w0 * x0[3:]])
        s = solve_ivp(lambda th, y: yath_time_rhs(th, y, e, k), (theta0, thetaf), s0, method="DOP853",
                      rtol=RTOL, atol=1e-14).y[:, -1]
        return np.concatenate([s[:3], s[3:] / wf])

    return prop


# -- nonlinear two-body relative motion ----------------------------------------------------
def kepler_state(a: float, e: float, theta: float, mu: float = MU_EARTH) -> tuple[np.ndarray, np.ndarray]:
    """Inertial position and velocity in the perifocal frame (orbit in the x-y plane)."""
    p = a * (1 - e * e)
    r = p / (1 + e * np.cos(theta))
    pos = r * np.array([np.cos(theta), np.sin(theta), 0.0])
    vel = np.sqrt(mu / p) * np.array([-np.sin(theta), e + np.cos(theta), 0.0])
    return pos, vel


def lvlh(pos, vel) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (rows x radial, y along-track, z normal) and the frame's angular velocity."""
    xh = pos / np.linalg.norm(pos)
    h = np.cross(pos, vel)
    zh = h / np.linalg.norm(h)
    yh = np.cross(zh, xh)
    C = np.vstack([xh, yh, zh])
    w = np.linalg.norm(h) / (pos @ pos)
    return C, np.array([0.0, 0.0, w])


def time_of_flight(a, e, theta0, theta1, mu=MU_EARTH) -> float:
    def M(th):
        E = 2 * np.arctan(np.sqrt((1 - e) / (1 + e)) * np.tan(th / 2))
        return E - e * np.sin(E)

    n = np.sqrt(mu / a**3)
    # unwrap through the anomaly difference
    revs = np.floor((theta1 + np.pi) / (2 * np.pi)) - np.floor((theta0 + np.pi) / (2 * np.pi))
    return (M(np.remainder(theta1 + np.pi, 2 * np.pi) - np.pi) - M(np.remainder(theta0 + np.pi, 2 * np.pi) - np.pi)
            + 2 * np.pi * revs) / n


def nonlinear_relative(a: float, e: float, theta0: float, theta1: float, x0) -> np.ndarray:
    """Relative state [r; dr/dtheta] at theta1 from two-body motion of target and chaser."""
    x0 = np.asarray(x0, float)
    rt, vt = kepler_state(a, e, theta0)
    C, w = lvlh(rt, vt)
    r_rel, v_rel = x0[:3], x0[3:] * w[2]  # dr/dt = omega dr/dtheta
    rc = rt + C.T @ r_rel
    vc = vt + C.T @ (v_rel + np.cross(w, r_rel))
    T = time_of_flight(a, e, theta0, theta1)

    def f(t, y):
        out = np.empty(12)
        for i in (0, 6):
            p = y[i:i + 3]
            out[i:i + 3] = y[i + 3:i + 6]
            out[i + 3:i + 6] = -MU_EARTH * p / np.linalg.norm(p) ** 3
        return out

    y = solve_ivp(f, (0.0, T), np.concatenate([rt, vt, rc, vc]), method="DOP853", rtol=1e-13,
                  atol=1e-9).y[:, -1]
    rt1, vt1, rc1, vc1 = y[:3], y[3:6], y[6:9], y[9:12]
    C1, w1 = lvlh(rt1, vt1)
    r1 = C1 @ (rc1 - rt1)
    v1 = C1 @ (vc1 - vt1) - np.cross(w1, r1)
    return np.concatenate([r1, v1 / w1[2]])


def rel_err(got, ref) -> float:
    """Normwise relative error max|got - ref| / max|ref|."""
    got, ref = np.asarray(got, float), np.asarray(ref, float)
    return float(np.abs(got - ref).max() / max(np.abs(ref).max(), 1e-300))
