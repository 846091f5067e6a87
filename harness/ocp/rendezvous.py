"""Minimum-time rendezvous on the two-body model (section 4.3.1), by direct multiple shooting.

Both spacecraft follow Keplerian motion (brahe's GM of the Earth); the chaser's thrust
acceleration is bounded per inertial axis, |f_i| <= F_MAX, and the final relative position and
velocity are zero. The Table 4-1 states are inertial (ECI, km and km/s in the text). The
transcription: N intervals of length T/N, the control constant on each, the state at each node
a decision variable, one RK4 step of ``substeps`` per interval as the shooting map (the
re-propagation with DOP853 measures what that costs at the end), IPOPT from CasADi's wheel.
The text's altitude constraint (200 to 1000 km) is not imposed: over the 50 s of this problem the
chaser stays within a kilometre of the target's 600 km.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

#: Table 4-1: chaser and target in ECI [m, m/s]
CHASER0 = np.array([-1182.339411, 6816.939420, 904.891745, 0.175776, -0.963776, 7.494102]) * 1e3
TARGET0 = np.array([-1182.959348, 6817.396210, 904.495486, 0.175776, -0.963776, 7.494102]) * 1e3
#: the thrust bound per axis [m/s^2] (0.001 km/s^2)
F_MAX = 1.0


def gm_earth() -> float:
    import brahe

    return float(brahe.GM_EARTH)


@dataclass
class Solution:
    T: float  # s
    t: np.ndarray  # node times, N + 1
    x: np.ndarray  # chaser and target states at the nodes, (N + 1, 12)
    u: np.ndarray  # control per interval, (N, 3) [m/s^2]
    status: str
    solve_s: float
    N: int


def _f(x, u, mu, ca):
    """Two-body motion of both (chaser thrusting): x = [r_c v_c r_t v_t]."""
    rc, vc, rt, vt = x[0:3], x[3:6], x[6:9], x[9:12]
    ac = -mu * rc / ca.norm_2(rc) ** 3 + u
    at = -mu * rt / ca.norm_2(rt) ** 3
    return ca.vertcat(vc, ac, vt, at)


def min_time(N: int = 40, substeps: int = 2, f_max: float = F_MAX, T_guess: float = 60.0) -> Solution:
    """The minimum-time rendezvous with the thrust bounded on the inertial axes."""
    import casadi as ca

    mu = gm_earth()
    opti = ca.Opti()
    X = opti.variable(12, N + 1)
    U = opti.variable(3, N)
    T = opti.variable()
    h = T / (N * substeps)
    x0 = np.concatenate([CHASER0, TARGET0])
    opti.subject_to(X[:, 0] == x0)
    for k in range(N):
        xk = X[:, k]
        for _ in range(substeps):
            k1 = _f(xk, U[:, k], mu, ca)
            k2 = _f(xk + h / 2 * k1, U[:, k], mu, ca)
            k3 = _f(xk + h / 2 * k2, U[:, k], mu, ca)
            k4 = _f(xk + h * k3, U[:, k], mu, ca)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        opti.subject_to(X[:, k + 1] == xk)
    opti.subject_to(X[0:6, N] == X[6:12, N])  # rendezvous: zero relative position and velocity
    opti.subject_to(opti.bounded(-f_max, ca.vec(U), f_max))
    opti.subject_to(opti.bounded(1.0, T, 1e4))
    opti.minimize(T)
    # initial guess: the coasting motion over T_guess, no thrust
    opti.set_initial(T, T_guess)
    guess = _coast(x0, np.linspace(0.0, T_guess, N + 1), mu)
    opti.set_initial(X, guess.T)
    opti.set_initial(U, 0.0)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "max_iter": 500, "tol": 1e-9})
    t0 = time.perf_counter()
    sol = opti.solve()
    dt = time.perf_counter() - t0
    Tv = float(sol.value(T))
    return Solution(Tv, np.linspace(0.0, Tv, N + 1), np.array(sol.value(X)).T, np.array(sol.value(U)).T.reshape(N, 3),
                    str(sol.stats()["return_status"]), dt, N)


def _two_body(y, mu, u=None):
    """d/dt [r_c v_c r_t v_t] (NumPy), the chaser thrusting ``u`` (or coasting)."""
    out = np.empty(12)
    for i, a in ((0, u), (6, None)):
        r = y[i:i + 3]
        out[i:i + 3] = y[i + 3:i + 6]
        out[i + 3:i + 6] = -mu * r / np.linalg.norm(r) ** 3 + (0.0 if a is None else a)
    return out


def _coast(x0, t, mu):
    from scipy.integrate import solve_ivp

    return solve_ivp(lambda _, x: _two_body(x, mu), (t[0], t[-1]), x0, t_eval=t, method="DOP853",
                     rtol=1e-12, atol=1e-6).y.T


def repropagate(sol: Solution) -> np.ndarray:
    """The final relative state [m, m/s] with the solution's control flown through DOP853
    (tight tolerances, piecewise constant on the intervals): the transcription's miss."""
    from scipy.integrate import solve_ivp

    mu = gm_earth()
    x = np.concatenate([CHASER0, TARGET0])
    for k in range(sol.N):
        x = solve_ivp(lambda _, y, u=sol.u[k]: _two_body(y, mu, u), (sol.t[k], sol.t[k + 1]), x, method="DOP853",
                      rtol=1e-13, atol=1e-8).y[:, -1]
    return x[0:6] - x[6:12]
