"""The guidance's answer to a failed jet it knows of: a commanded attitude that points the dead jet
where the plan needs no thrust.

Each of the six jets is the only one that pushes along its body direction (``actuators.L1``), so no
allocation replaces a failed one: every demand with a component along the dead jet's direction
loses that component. The guidance predicts its own demand and turns the chaser so that the dead
jet points where the demand has (almost) no component:

1. ``predicted_demand``: the guidance's closed loop on its own linear model, from the navigated
   state. For the final approach that is u = -K x on the CWH model (the mean motion the gain was
   generated for), the command held over each control period (the exact zero-order-hold
   discretisation, scipy ``expm``). The demand is returned in the axes of the LVLH frame at the
   start of the prediction, frozen: the attitude is held inertially, and the LVLH frame turns at
   n about its z axis (the orbit normal), so a demand F_L(t) in LVLH(t) is ``Rz(n t) F_L(t)`` in
   those axes.
2. ``dead_jet_direction``: the unit direction d minimising ``max_k d . F_k`` over the predicted
   demand (m/s^2). A value at or below the jets' deadband (0.01 m/s^2, Table 8-4) means the dead jet
   is never needed. The problem is not convex (the demand of an approach with an overshoot turns by
   more than half a turn in its plane, so no half-space holds it all; what is left out of the plane
   is small, of both signs, and tends to zero with the state), so it is solved globally: a
   Fibonacci grid of ``GRID`` directions, then a local refinement (SLSQP on the epigraph) from the
   best ``REFINE`` of them and from the opposite of each result. The optimum lies close to the
   normal of the demand's plane, on either side; of the sides within ``TOLERANCE`` the one nearer
   the dead jet's present direction is taken (the shorter slew).
3. ``commanded_attitude``: the attitude that turns the dead jet's push direction onto d by the
   shortest rotation from the attitude held now (the rotation about d is free: the other five jets
   are unchanged by it). The plant's eigenaxis law flies it with the wheels (a slew, then the hold).
4. ``slewed``: the guidance does not thrust until the slew is over (a demand flown while the dead
   jet still points elsewhere loses a component that the dead jet would later be needed to make
   up). ``fault_attitude`` is called again every ``RECHECK_S`` from the navigated state of then,
   and keeps the attitude held while its prediction needs at most ``TOLERANCE`` of the dead jet.

Quaternions are scalar last and give C_BI (ECI -> body), as ``apogen.harness.sim.attitude``.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from apogen.harness.sim.actuators import L1
from apogen.harness.sim.attitude import dcm_to_quat, quat_to_dcm

#: the powers of the closed-loop transition matrix formed at once by ``predicted_demand``
BLOCK = 32
#: directions of the global grid and grid candidates refined locally
GRID = 2000
REFINE = 6
#: the worst predicted component along the dead jet that needs no new attitude, m/s^2 (half the
#: jets' deadband, Table 8-4)
TOLERANCE = 0.005
#: how often the guidance checks its prediction against the attitude held, s
RECHECK_S = 1.0
#: the slew is over when the attitude is within this angle of the commanded one (rad; a demand of
#: 1 m/s^2 then has 0.0044 m/s^2 along a dead jet 0.25 deg off, below the jets' 0.01 m/s^2
#: deadband) and turns slower than SLEW_DONE_RATE (rad/s)
SLEW_DONE_ANGLE = math.radians(0.25)
SLEW_DONE_RATE = 1e-3


@functools.lru_cache(maxsize=8)
def _zoh(n: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d): the CWH model over one period with the acceleration held (scipy expm)."""
    from scipy.linalg import expm

    from apogen.harness.check.reference import cwh_matrix

    M = np.zeros((9, 9))
    M[:6, :6] = cwh_matrix(n)
    M[3:6, 6:9] = np.eye(3)
    E = expm(M * dt)
    return E[:6, :6], E[:6, 6:]


def predicted_demand(gain, n: float, x0, dt: float, t_end: float) -> tuple[np.ndarray, np.ndarray]:
    """(t (s), demand (m/s^2) in the frozen LVLH axes of t0, one row per control period) of the
    closed loop u_k = -K_k x_k on the CWH model of mean motion ``n`` (rad/s), u_k held over
    [t_k, t_k + dt), from x0 = [r (m); v (m/s)] (LVLH) over [0, t_end). ``gain``: the 3 x 6 gain K
    (one for every period), or a callable t -> K."""
    Ad, Bd = _zoh(float(n), float(dt))
    steps = int(math.floor(float(t_end) / float(dt) + 1e-9))
    t = np.arange(steps) * float(dt)
    x = np.asarray(x0, float).reshape(6)
    if callable(gain):
        U = np.empty((steps, 3))
        for k in range(steps):
            U[k] = -np.asarray(gain(t[k]), float) @ x
            x = Ad @ x + Bd @ U[k]
    else:  # x_k = Phi^k x0, a block of BLOCK powers at a time
        K = np.asarray(gain, float).reshape(3, 6)
        Phi = Ad - Bd @ K
        P = [np.eye(6)]
        for _ in range(BLOCK - 1):
            P.append(Phi @ P[-1])
        P, Pm = np.array(P), Phi @ P[-1]
        X = np.empty((steps, 6))
        for j in range(0, steps, BLOCK):
            m = min(BLOCK, steps - j)
            X[j:j + m] = P[:m] @ x
            x = Pm @ x
        U = -X @ K.T
    c, s = np.cos(float(n) * t), np.sin(float(n) * t)
    frozen = np.column_stack([c * U[:, 0] - s * U[:, 1], s * U[:, 0] + c * U[:, 1], U[:, 2]])
    return t, frozen


def _fibonacci(m: int) -> np.ndarray:
    k = np.arange(m) + 0.5
    z = 1.0 - 2.0 * k / m
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    rho = np.sqrt(1.0 - z * z)
    return np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])


def _refine(F, d0, active: int = 40, rounds: int = 12):
    """A local minimum of max_k d . F_k on the unit sphere near d0: SLSQP on the epigraph
    (min s, F_k . d <= s, |d| = 1) from d0 over a set of rows (a cutting-plane loop, so that each
    solve stays small): the ``active`` rows largest at d0, then, each round, those largest at the
    last solution, until no other row exceeds the minimum. Returns the best direction seen."""
    from scipy.optimize import minimize

    d0 = np.asarray(d0, float)
    best, best_w = d0, float((F @ d0).max())
    rows = np.zeros(len(F), bool)
    d = d0
    for _ in range(rounds):
        rows[np.argsort(F @ d)[-active:]] = True
        A = F[rows]
        res = minimize(lambda z: z[3], np.append(d0, best_w), jac=lambda z: np.array([0.0, 0.0, 0.0, 1.0]),
                       method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda z: z[3] - A @ z[:3],
                                     "jac": lambda z: np.column_stack([-A, np.ones(len(A))])},
                                    {"type": "eq", "fun": lambda z: z[:3] @ z[:3] - 1.0,
                                     "jac": lambda z: np.append(2.0 * z[:3], 0.0)}],
                       options={"maxiter": 200, "ftol": 1e-15})
        d = res.x[:3] / np.linalg.norm(res.x[:3])
        w = float((F @ d).max())
        if w < best_w:
            best, best_w = d, w
        if w <= float((A @ d).max()) + 1e-12:
            break
    return best


def dead_jet_direction(demand, toward=None, tol: float = 0.0) -> tuple[np.ndarray, float]:
    """(d, worst): the unit direction d minimising the worst component ``max_k d . F_k`` of the
    demand (rows F_k, any units), and that worst component (the same units). With ``toward`` (a
    unit vector): of the minima found whose worst is at most ``tol``, the one nearest ``toward``
    (a demand in one plane has two, either side of it; the nearer needs the shorter slew)."""
    F = np.asarray(demand, float).reshape(-1, 3)
    G = _fibonacci(GRID)
    worst = (G @ F.T).max(axis=1)
    found = []
    for i in np.argsort(worst)[:REFINE]:
        d = _refine(F, G[i])
        found += [G[i], d, _refine(F, -d)]  # the start, its refinement and the other side's
    found = [(float((F @ d).max()), d) for d in found]
    best = min(found, key=lambda c: c[0])
    if toward is not None:
        good = [c for c in found if c[0] <= tol]
        if good:
            best = max(good, key=lambda c: float(c[1] @ np.asarray(toward, float)))
    return best[1], best[0]


def _rotation(u, w) -> np.ndarray:
    """The shortest rotation taking the unit vector u onto the unit vector w (a matrix R, R u = w)."""
    u, w = np.asarray(u, float), np.asarray(w, float)
    axis = np.cross(u, w)
    s, c = float(np.linalg.norm(axis)), float(np.clip(u @ w, -1.0, 1.0))
    if s < 1e-12:
        if c > 0.0:
            return np.eye(3)
        p = np.eye(3)[int(np.argmin(np.abs(u)))]  # half a turn about any axis normal to u
        axis = np.cross(u, p) / np.linalg.norm(np.cross(u, p))
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    k = axis / s
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * K @ K


def commanded_attitude(q_held, C_lvlh, jet: int, d) -> np.ndarray:
    """The attitude (quaternion, C_BI) that points jet ``jet`` (1..6)'s push direction along ``d``
    (unit, LVLH axes of ``C_lvlh``: ECI -> LVLH), by the shortest rotation from ``q_held``."""
    C0 = quat_to_dcm(q_held)
    u = C0.T @ L1[:, int(jet) - 1]                      # the dead jet's push direction, ECI
    w = np.asarray(C_lvlh, float).T @ np.asarray(d, float)  # where it should point, ECI
    Rm = _rotation(u, w / np.linalg.norm(w))
    return dcm_to_quat(C0 @ Rm.T)


def fault_attitude(jet: int, q_held, C_lvlh, gain, n: float, x0, dt: float, t_end: float,
                   tol: float) -> tuple[np.ndarray, float]:
    """(attitude, worst): the attitude to hold with jet ``jet`` (1..6) failed and the worst
    predicted component of the demand along the dead jet there (m/s^2). The demand is
    ``predicted_demand`` from the navigated state x0 over [0, t_end) (``C_lvlh`` the LVLH frame now,
    ECI -> LVLH). If its worst component along the dead jet at ``q_held`` is at most ``tol``
    (m/s^2), q_held is kept; else the direction of ``dead_jet_direction`` nearest the dead jet's
    present one (within ``tol``, else the least worst) is commanded by ``commanded_attitude``."""
    _, F = predicted_demand(gain, n, x0, dt, t_end)
    u = np.asarray(C_lvlh, float) @ quat_to_dcm(q_held).T @ L1[:, int(jet) - 1]  # the dead jet now, LVLH
    worst = float((F @ u).max())
    if worst <= tol:
        return np.asarray(q_held, float), worst
    d, worst = dead_jet_direction(F, toward=u, tol=tol)
    return commanded_attitude(q_held, C_lvlh, jet, d), worst


def slewed(q, w, q_ref) -> bool:
    """Whether the slew to ``q_ref`` is over: attitude q within ``SLEW_DONE_ANGLE`` of it and body
    rate w (rad/s) below ``SLEW_DONE_RATE``. Until then the guidance does not thrust: a demand flown
    while the dead jet still points elsewhere loses a component that the dead jet would later be
    needed to make up."""
    from apogen.harness.sim.attitude import attitude_error

    eta = abs(float(attitude_error(q, quat_to_dcm(q_ref))[3]))
    return 2.0 * math.acos(min(1.0, eta)) <= SLEW_DONE_ANGLE and float(np.linalg.norm(w)) <= SLEW_DONE_RATE
