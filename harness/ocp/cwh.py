"""Optimal control of the Clohessy-Wiltshire-Hill model: minimum time, minimum effort and LQ.

The CWH model (A-6 of the dissertation; x radial, y along-track, z orbit normal) is linear,
``d/dt [r; v] = A(n) [r; v] + B u`` with ``B = [0; I]``, so the transcription here is exact: the
control is held constant on each of N intervals (zero-order hold) and the state at the next node
is ``Phi(h) x_k + Gamma(h) u_k``, ``Phi`` the state transition matrix and ``Gamma`` the held-input
matrix over the interval ``h``, both from scipy's ``expm`` of ``[[A, B], [0, 0]] h`` (an interval of
free length, minimum time, uses the closed form of the same two matrices, written so that
``1 - cos`` and ``x - sin x`` keep their digits as ``n h -> 0``; the two agree to 1e-13). The
states at the nodes are decision variables (multiple shooting; with exact steps it is the same
problem as single shooting, only sparser). The only approximation is the control class: a
piecewise-constant control on the grid, so every optimum here is an upper bound on the
continuous-time optimum and converges to it as the grid is refined.

Units: metres, m/s, m/s^2 (thrust acceleration), seconds, rad/s. The thrust bound is per LVLH
axis, ``|f_i| <= f_max`` (the dissertation's ``|f_i| <= 0.001 km/s^2`` = 1 m/s^2 in section 4.3).
The target is the origin at rest unless ``xf`` is given.

* ``min_effort``: minimise ``int ||u||_1 dt`` (m/s) with the split ``u = u+ - u-``,
  ``0 <= u+-  <= f_max``: with linear dynamics and a linear cost this is a linear programme in
  disguise (solved by IPOPT as an NLP, as the issue asks; its optimum is a vertex or a face of
  the LP, so the interior-point answer is that face's centre when the optimum is not unique).
* ``min_time``: minimise T with T free (interval length T/N), the same bounds and end state.
* ``lq``: the finite-horizon LQ cost of the dissertation (4-10) with the 1/2 on both terms,
  ``J = 1/2 x_N' Sf x_N + 1/2 int (x'Qx + u'Ru) dt``, the integral over each held interval
  evaluated exactly (Van Loan's matrix exponential of ``[[-F', Qz], [0, F]] h``,
  ``F = [[A, B], [0, 0]]``, ``Qz = diag(Q, R)``), so the NLP is the exact LQ problem restricted to
  piecewise-constant control. ``bounded`` adds ``|u_i| <= f_max``. Cost units: the weights act on
  the state in m, m/s and the control in m/s^2 (the convention of the generated
  ``lq_rendezvous_gain``); with the section 4.3.3 weights the same gains result in km units
  (state and control scale alike) and the cost is 1e-6 times ours.

Every function returns a :class:`apogen.harness.ocp.common.Solution` whose ``solve_s`` is the
wall time of the IPOPT call alone (building the problem excluded) and whose ``extra`` holds the
terminal miss of the control re-propagated with DOP853 (``miss_position_m``, ``miss_velocity_m_s``).
"""
from __future__ import annotations

import math
import time
from functools import lru_cache

import numpy as np

from apogen.harness.ocp.common import IPOPT_OPTIONS, Solution

#: the thrust bound of section 4.3 [m/s^2] (0.001 km/s^2)
F_MAX = 1.0
#: weights of section 4.3.3 (state [r; v] in m, m/s; control m/s^2) and its horizon [s]
Q_433 = np.diag([1e4] * 3 + [1e2] * 3)
SF_433 = Q_433.copy()
R_433 = 0.1 * np.eye(3)
TF_433 = 500.0
#: IPOPT settings for these convex problems (common.IPOPT_OPTIONS with a smaller iteration cap)
OPTIONS = dict(IPOPT_OPTIONS, max_iter=1000)


# -- the model ---------------------------------------------------------------------------------
def cwh_A(n: float) -> np.ndarray:
    """A of (A-6) for [r; v] (x radial, y along-track, z normal), n in rad/s: the independent
    references' matrix (``apogen.harness.check.reference.cwh_matrix``)."""
    from apogen.harness.check.reference import cwh_matrix

    return cwh_matrix(n)


B = np.vstack([np.zeros((3, 3)), np.eye(3)])


@lru_cache(maxsize=4096)
def _zoh_cached(n: float, h: float):
    from scipy.linalg import expm

    M = np.zeros((9, 9))
    M[:6, :6] = cwh_A(n)
    M[:6, 6:] = B
    E = expm(M * h)
    return E[:6, :6].copy(), E[:6, 6:].copy()


def zoh(n: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """(Phi, Gamma) over an interval h [s] with the control held: scipy expm of [[A, B], [0, 0]] h.
    Cached per (n, h) (the gap table reuses them)."""
    Phi, Gam = _zoh_cached(float(n), float(h))
    return Phi.copy(), Gam.copy()


def _omc(th, ca):
    """1 - cos(th) = 2 sin^2(th / 2), without the cancellation."""
    return 2 * ca.sin(th / 2) ** 2


def _tms(th, ca):
    """th - sin(th); its series below |th| = 1e-2 (the direct form loses digits there)."""
    ser = th ** 3 / 6 - th ** 5 / 120 + th ** 7 / 5040
    return ca.if_else(ca.fabs(th) < 1e-2, ser, th - ca.sin(th))


def zoh_closed_form(n: float, h):
    """(Phi, Gamma) of the CWH model over h in closed form, as CasADi expressions when ``h`` is
    symbolic (the minimum-time transcription), NumPy otherwise. Same matrices as :func:`zoh`."""
    import casadi as ca

    numeric = isinstance(h, (int, float, np.floating))
    if numeric:
        h = ca.DM(float(h))
    th = n * h
    s, c = ca.sin(th), ca.cos(th)
    omc, tms = _omc(th, ca), _tms(th, ca)
    z = 0 * th
    Phi = [[4 - 3 * c, z, z, s / n, 2 * omc / n, z],
           [-6 * tms, 1 + z, z, -2 * omc / n, (s - 3 * tms) / n, z],   # 6 (sin th - th), (4 sin th - 3 th) / n
           [z, z, c, z, z, s / n],
           [3 * n * s, z, z, c, 2 * s, z],
           [-6 * n * omc, z, z, -2 * s, 4 * c - 3, z],
           [z, z, -n * s, z, z, c]]
    # Gamma = int_0^h Phi(t) dt [0; I]
    Gam = [[omc / n ** 2, 2 * tms / n ** 2, z],
           [-2 * tms / n ** 2, 4 * omc / n ** 2 - 1.5 * h ** 2, z],
           [z, z, omc / n ** 2],
           [s / n, 2 * omc / n, z],
           [-2 * omc / n, (s - 3 * tms) / n, z],
           [z, z, s / n]]
    Phi, Gam = ca.blockcat(Phi), ca.blockcat(Gam)
    if numeric:
        return np.array(ca.DM(Phi)), np.array(ca.DM(Gam))
    return Phi, Gam


def _van_loan(n: float, h: float, Q, R):
    """Qd (9x9) with int_0^h [x; u]' diag(Q, R) [x; u] dt = z' Qd z, z = [x_k; u_k] (u held)."""
    from scipy.linalg import expm

    F = np.zeros((9, 9))
    F[:6, :6] = cwh_A(n)
    F[:6, 6:] = B
    Qz = np.zeros((9, 9))
    Qz[:6, :6] = Q
    Qz[6:, 6:] = R
    M = np.zeros((18, 18))
    M[:9, :9] = -F.T
    M[:9, 9:] = Qz
    M[9:, 9:] = F
    E = expm(M * h)
    Qd = E[9:, 9:].T @ E[:9, 9:]
    return 0.5 * (Qd + Qd.T)


# -- checks ------------------------------------------------------------------------------------
def repropagate(sol: Solution, n: float, x0) -> np.ndarray:
    """The final state [m, m/s] of ``sol.u`` (held on ``sol.t``) flown through DOP853 on the CWH
    equations (rtol 1e-12): the transcription's terminal state, to compare with its end condition."""
    from scipy.integrate import solve_ivp

    A = cwh_A(n)
    x = np.asarray(x0, float).copy()
    for k in range(sol.N):
        u = sol.u[k]
        x = solve_ivp(lambda _, y: A @ y + B @ u, (sol.t[k], sol.t[k + 1]), x, method="DOP853",
                      rtol=1e-12, atol=1e-10).y[:, -1]
    return x


def _miss(sol: Solution, n: float, x0, xf) -> dict:
    xe = repropagate(sol, n, x0) - np.asarray(xf, float)
    return {"miss_position_m": float(np.linalg.norm(xe[:3])), "miss_velocity_m_s": float(np.linalg.norm(xe[3:]))}


def di_min_time(p: float, v: float, f: float) -> float:
    """Minimum time [s] of the double integrator from (p, v) to rest at 0, |u| <= f."""
    sig = p + v * abs(v) / (2 * f)
    if sig > 0:
        return (v + 2 * math.sqrt(f * p + v * v / 2)) / f
    if sig < 0:
        return (-v + 2 * math.sqrt(-f * p + v * v / 2)) / f
    return abs(v) / f


def di_time_bound(x0, f_max: float) -> float:
    """max over the axes of :func:`di_min_time`: the CWH minimum time as n -> 0 [s]."""
    x0 = np.asarray(x0, float)
    return max(di_min_time(x0[i], x0[3 + i], f_max) for i in range(3))


# -- minimum effort ------------------------------------------------------------------------------
class MinEffort:
    """The fixed-time minimum ``int ||u||_1`` problem on N equal intervals as a reusable IPOPT
    function: parameters (Phi, Gamma, h, x0, xf), so one build serves every horizon and case.
    ``keep_out``: optional (centres (M, 3) m, radius m): ``||r_k - c_i|| >= radius`` at every node
    (non-convex; IPOPT then finds a local optimum from the start it is given)."""

    def __init__(self, N: int, keep_out=None, options=None):
        import casadi as ca

        self.N = N
        opti = ca.Opti()
        X = opti.variable(6, N + 1)
        Up = opti.variable(3, N)
        Um = opti.variable(3, N)
        Phi = opti.parameter(6, 6)
        Gam = opti.parameter(6, 3)
        h = opti.parameter()
        fmax = opti.parameter()
        x0 = opti.parameter(6)
        xf = opti.parameter(6)
        opti.subject_to(X[:, 0] == x0)
        opti.subject_to(X[:, 1:] == ca.mtimes(Phi, X[:, :-1]) + ca.mtimes(Gam, Up - Um))
        opti.subject_to(X[:, N] == xf)
        opti.subject_to(opti.bounded(0, ca.vec(Up), fmax))
        opti.subject_to(opti.bounded(0, ca.vec(Um), fmax))
        if keep_out is not None:
            centres, radius = np.asarray(keep_out[0], float).reshape(-1, 3), float(keep_out[1])
            for c in centres:
                d = X[0:3, 1:N] - c.reshape(3, 1)
                opti.subject_to(ca.sum1(d * d) >= radius ** 2)
        opti.minimize(h * (ca.sum1(ca.sum2(Up)) + ca.sum1(ca.sum2(Um))))
        opti.solver("ipopt", {"print_time": False, "error_on_fail": False}, dict(OPTIONS, **(options or {})))
        self.opti, self.X, self.Up, self.Um = opti, X, Up, Um
        self.p = (Phi, Gam, h, fmax, x0, xf)

    def solve(self, x0, n, T, f_max=F_MAX, xf=None, warm=None, name="cwh_min_effort") -> Solution:
        N = self.N
        h = float(T) / N
        Phi, Gam = zoh(n, h)
        xf = np.zeros(6) if xf is None else np.asarray(xf, float)
        x0 = np.asarray(x0, float)
        opti = self.opti
        for par, val in zip(self.p, (Phi, Gam, h, f_max, x0, xf)):
            opti.set_value(par, val)
        if warm is not None:
            opti.set_initial(self.X, np.asarray(warm.x).T)
            u = np.asarray(warm.u).T
            opti.set_initial(self.Up, np.maximum(u, 0))
            opti.set_initial(self.Um, np.maximum(-u, 0))
        else:
            t = np.linspace(0, 1, N + 1)
            opti.set_initial(self.X, np.outer(x0, 1 - t) + np.outer(xf, t))
            opti.set_initial(self.Up, 0.0)
            opti.set_initial(self.Um, 0.0)
        t0 = time.perf_counter()
        sol = opti.solve()
        dt = time.perf_counter() - t0
        st = str(opti.stats()["return_status"])
        u = np.array(sol.value(self.Up - self.Um)).reshape(3, N).T
        X = np.array(sol.value(self.X)).reshape(6, N + 1).T
        val = float(h * np.abs(u).sum())
        return Solution(name, "LVLH-axis bound, zero-order hold", np.linspace(0, float(T), N + 1), X, u, val, "m/s",
                        st, dt, N, {"f_max": float(f_max), "n": float(n),
                                    "iterations": int(opti.stats().get("iter_count", -1))})


@lru_cache(maxsize=16)
def _min_effort_problem(N: int) -> MinEffort:
    return MinEffort(N)


def min_effort(x0, n: float, T: float, f_max: float = F_MAX, N: int = 200, *, xf=None, warm=None,
               keep_out=None, check: bool = True) -> Solution:
    """Fixed-time minimum ``int ||u||_1 dt`` [m/s] from x0 = [r; v] (m, m/s) to ``xf`` (default the
    origin at rest) in T [s], ``|u_i| <= f_max`` [m/s^2] per LVLH axis, N equal held intervals.
    ``check``: re-propagate with DOP853 and put the terminal miss in ``extra``."""
    prob = _min_effort_problem(int(N)) if keep_out is None else MinEffort(int(N), keep_out)
    sol = prob.solve(x0, n, T, f_max, xf, warm)
    if check:
        sol.extra.update(_miss(sol, n, x0, np.zeros(6) if xf is None else xf))
    return sol


# -- minimum time --------------------------------------------------------------------------------
def min_time(x0, n: float, f_max: float = F_MAX, N: int = 100, *, xf=None, T_guess: float | None = None,
             check: bool = True) -> Solution:
    """Minimum time [s] from x0 = [r; v] (m, m/s) to ``xf`` (default the origin at rest),
    ``|u_i| <= f_max`` [m/s^2] per LVLH axis, N equal held intervals of free length T/N (the
    closed-form Phi, Gamma of :func:`zoh_closed_form`). The start: the minimum-effort solution
    at ``T_guess`` (default 1.3 times the double-integrator bound of the slowest axis, enlarged
    until that problem is feasible). ``extra["effort_m_s"]``: ``int ||u||_1`` of the solution."""
    import casadi as ca

    x0 = np.asarray(x0, float)
    xf = np.zeros(6) if xf is None else np.asarray(xf, float)
    Tg = 1.3 * di_time_bound(x0 - xf, f_max) + 1.0 if T_guess is None else float(T_guess)
    start = None
    for _ in range(6):
        start = min_effort(x0, n, Tg, f_max, N, xf=xf, check=False)
        if start.ok:
            break
        Tg *= 1.5
    opti = ca.Opti()
    X = opti.variable(6, N + 1)
    U = opti.variable(3, N)
    T = opti.variable()
    Phi, Gam = zoh_closed_form(float(n), T / N)
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(X[:, 1:] == ca.mtimes(Phi, X[:, :-1]) + ca.mtimes(Gam, U))
    opti.subject_to(X[:, N] == xf)
    opti.subject_to(opti.bounded(-f_max, ca.vec(U), f_max))
    opti.subject_to(opti.bounded(1e-3, T, 10 * Tg))
    opti.minimize(T)
    opti.set_initial(T, Tg)
    opti.set_initial(X, start.x.T)
    opti.set_initial(U, start.u.T)
    opti.solver("ipopt", {"print_time": False, "error_on_fail": False}, OPTIONS)
    t0 = time.perf_counter()
    sol = opti.solve()
    dt = time.perf_counter() - t0
    Tv = float(sol.value(T))
    u = np.array(sol.value(U)).reshape(3, N).T
    out = Solution("cwh_min_time", "LVLH-axis bound, zero-order hold", np.linspace(0, Tv, N + 1),
                   np.array(sol.value(X)).reshape(6, N + 1).T, u, Tv, "s", str(opti.stats()["return_status"]),
                   dt, N, {"f_max": float(f_max), "n": float(n), "effort_m_s": float(Tv / N * np.abs(u).sum()),
                           "start_solve_s": start.solve_s, "T_start": Tg})
    if check:
        out.extra.update(_miss(out, n, x0, xf))
    return out


# -- LQ ------------------------------------------------------------------------------------------
def lq(x0, n: float, T: float, Q, R, Sf, bounded: bool = False, f_max: float = F_MAX, N: int = 200, *,
       t_grid=None, check: bool = True) -> Solution:
    """The finite-horizon LQ problem (4-10) on CWH, ``J = 1/2 x(T)' Sf x(T) + 1/2 int (x'Qx + u'Ru)``,
    free final state, the control held on each interval and the running cost integrated exactly
    (Van Loan). ``t_grid``: node times from 0 to T (a graded grid resolves a fast closed loop
    near t = 0); default N equal intervals. ``bounded``: ``|u_i| <= f_max`` [m/s^2]. The value is J
    in the weights' units (state m, m/s; control m/s^2)."""
    import casadi as ca

    tg = np.linspace(0.0, float(T), int(N) + 1) if t_grid is None else np.asarray(t_grid, float)
    N = len(tg) - 1
    Q, R, Sf = (np.asarray(M, float) for M in (Q, R, Sf))
    x0 = np.asarray(x0, float)
    opti = ca.Opti()
    X = opti.variable(6, N + 1)
    U = opti.variable(3, N)
    opti.subject_to(X[:, 0] == x0)
    J = 0.5 * ca.bilin(ca.DM(Sf), X[:, N], X[:, N])
    hs = np.diff(tg)
    cache = {}
    for k in range(N):
        hk = round(float(hs[k]), 12)
        if hk not in cache:
            Phi, Gam = zoh(n, hk)
            cache[hk] = (ca.DM(Phi), ca.DM(Gam), ca.DM(_van_loan(n, hk, Q, R)))
        Phi, Gam, Qd = cache[hk]
        opti.subject_to(X[:, k + 1] == ca.mtimes(Phi, X[:, k]) + ca.mtimes(Gam, U[:, k]))
        z = ca.vertcat(X[:, k], U[:, k])
        J = J + 0.5 * ca.bilin(Qd, z, z)
    if bounded:
        opti.subject_to(opti.bounded(-f_max, ca.vec(U), f_max))
    opti.minimize(J)
    opti.set_initial(X, np.tile(x0.reshape(6, 1), (1, N + 1)))
    opti.solver("ipopt", {"print_time": False, "error_on_fail": False}, OPTIONS)
    t0 = time.perf_counter()
    sol = opti.solve()
    dt = time.perf_counter() - t0
    u = np.array(sol.value(U)).reshape(3, N).T
    out = Solution("cwh_lq", "bounded per LVLH axis" if bounded else "unbounded", tg,
                   np.array(sol.value(X)).reshape(6, N + 1).T, u, float(sol.value(J)),
                   "cost (state m, m/s; control m/s^2)", str(opti.stats()["return_status"]), dt, N,
                   {"f_max": float(f_max) if bounded else None, "n": float(n),
                    "effort_m_s": float(np.sum(np.abs(u).sum(axis=1) * hs))})
    if check:
        xe = repropagate(out, n, x0)
        out.extra.update({"final_position_m": float(np.linalg.norm(xe[:3])),
                          "final_velocity_m_s": float(np.linalg.norm(xe[3:])),
                          "node_vs_dop853_m": float(np.linalg.norm(xe[:3] - out.x[-1, :3]))})
    return out


def riccati_cost(x0, n: float, T: float, Q, R, Sf) -> float:
    """1/2 x0' S(0) x0, S from solve_ivp (DOP853, rtol 1e-12) of the differential Riccati equation
    (4-15) integrated backward from S(T) = Sf: the continuous-time LQ optimum (unbounded)."""
    from scipy.integrate import solve_ivp

    A = cwh_A(n)
    Q, R, Sf = (np.asarray(M, float) for M in (Q, R, Sf))
    M = B @ np.linalg.solve(R, B.T)

    def rhs(_, s):
        S = s.reshape(6, 6)
        return -(Q - S @ M @ S + A.T @ S + S @ A).reshape(-1)

    S0 = solve_ivp(rhs, (T, 0.0), Sf.reshape(-1), method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1].reshape(6, 6)
    x0 = np.asarray(x0, float)
    return float(0.5 * x0 @ S0 @ x0)


# -- the Table 4-1 rendezvous on CWH -------------------------------------------------------------
def table_4_1_state() -> tuple[np.ndarray, float]:
    """The Table 4-1 chaser relative to the target in the target's LVLH frame, [r; v] (m, m/s),
    and n [rad/s] of the target's osculating orbit (brahe's GM of the Earth)."""
    from apogen.harness.ocp.rendezvous import CHASER0, TARGET0, gm_earth
    from apogen.harness.sim.relative import relative_lvlh
    from apogen.harness.sim.runner import mean_motion

    r, v = relative_lvlh(TARGET0, CHASER0)
    return np.concatenate([r, v]), float(mean_motion(TARGET0[:3], TARGET0[3:], gm_earth()))


def table_4_1_cwh(quick: bool = False) -> dict:
    """Minimum time, minimum effort over 500 s and LQ over 500 s (section 4.3.3 weights) of the
    Table 4-1 rendezvous on CWH, |f_i| <= 1 m/s^2 per LVLH axis. Each entry: value, units, N,
    IPOPT status and wall time, the DOP853 terminal miss, and a grid-refinement list."""
    x0, n = table_4_1_state()
    grids_t = (25, 50) if quick else (50, 100, 200, 400)
    grids_e = (50, 100) if quick else (100, 250, 500, 1000)
    out = {"x0_lvlh": x0.tolist(), "n_rad_s": n, "f_max_m_s2": F_MAX}

    def pack(sols, key=lambda s: s.value):
        s = sols[-1]
        return {"value": key(s), "units": s.units, "N": s.N, "solver_status": s.status, "solve_s": s.solve_s,
                "miss": {k: v for k, v in s.extra.items() if k.startswith("miss") or k.startswith("final")},
                "refinement": [{"N": q.N, "value": key(q), "status": q.status, "solve_s": q.solve_s} for q in sols]}

    mt = [min_time(x0, n, F_MAX, N) for N in grids_t]
    out["min_time"] = pack(mt)
    out["min_time"]["effort_m_s"] = mt[-1].extra["effort_m_s"]
    me = [min_effort(x0, n, 500.0, F_MAX, N) for N in grids_e]
    out["min_effort_500s"] = pack(me)
    # LQ: the 4.3.3 closed loop is fast (about 18 rad/s), so a graded grid: fine steps over the
    # first 100 s (where the control saturates and the state reaches the origin), then coarse ones
    # (measured: 0.2 s / 5 s, 0.1 s / 2 s and 0.05 s / 1 s agree to 3e-6, at 12, 73 and 135 s of
    # IPOPT, so the full study stops at 0.2 s / 5 s)
    grids_l = ((1.0, 10.0),) if quick else ((1.0, 10.0), (0.5, 5.0), (0.2, 5.0))
    lqs = []
    for fine, coarse in grids_l:
        tg = np.unique(np.concatenate([np.arange(0.0, 100.0, fine), np.arange(100.0, TF_433 + 1e-9, coarse)]))
        lqs.append(lq(x0, n, TF_433, Q_433, R_433, SF_433, bounded=True, t_grid=tg))
    out["lq_500s_bounded"] = pack(lqs)
    out["lq_500s_bounded"]["units_note"] = (
        "J = 1/2 x(T)'Sf x(T) + 1/2 int (x'Qx + u'Ru) dt with the state in m, m/s and the control in m/s^2; "
        "in km, km/s, km/s^2 the same weights give 1e-6 times this value and the same control")
    out["lq_500s_bounded"]["value_km_units"] = out["lq_500s_bounded"]["value"] * 1e-6
    out["lq_500s_bounded"]["effort_m_s"] = lqs[-1].extra["effort_m_s"]
    # the unbounded LQ of the same weights: its Riccati value (no transcription) for comparison
    out["lq_500s_unbounded_riccati"] = riccati_cost(x0, n, TF_433, Q_433, R_433, SF_433)
    # the text's reading of the same start: r = [500, -500, 500] m and zero relative velocity in
    # LVLH (the inertial states give a different offset and, the ECI velocities being equal, a
    # rotating-frame velocity -w x r); solved on the finest grid only
    xt = np.array([500.0, -500.0, 500.0, 0.0, 0.0, 0.0])
    mt_t = min_time(xt, n, F_MAX, grids_t[-1])
    me_t = min_effort(xt, n, 500.0, F_MAX, grids_e[-1])
    out["text_state_variant"] = {"x0_lvlh": xt.tolist(), "min_time_s": mt_t.value, "min_time_status": mt_t.status,
                                 "min_effort_500s_m_s": me_t.value, "min_effort_status": me_t.status}
    out["two_body_min_time_s"] = 49.79
    out["dissertation"] = {"min_time_s": 49.86, "min_effort_m_s": 6.61}
    return out
