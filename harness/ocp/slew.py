"""The optimal slews of section 4.4: minimum time, fixed-time minimum effort and the finite-horizon
quadratic cost, by direct multiple shooting (CasADi ``Opti``, IPOPT from the casadi wheel).

The model (section 4.4: the dissertation's (2-4) and (2-7), no disturbances). The state is
``x = [eps1, eps2, eps3, eta, w1, w2, w3]``: the quaternion scalar last (2-6), of the rotation
from the target (inertial) attitude to the body, and the body rate w (rad/s, body axes). The
control is the body torque tau (N m, body axes), ``|tau_i| <= TAU_MAX = 1 N m``. Euler's
equation (2-4) is ``J w_dot = -w x J w + tau`` with ``J = [[300,20,10],[20,110,0],[10,0,200]]``
kg m^2 (Table 4-2, the chaser of Table 8-4, with I_yy = 110 for the printed 100, which no rigid body
has: docs/departures.md). Table 4-2's initial state is ``q(t0) = [1,0,0,0]``
(a rotation of 180 deg about body axis 1 from the target attitude), ``w(t0) = 0``; the objective
is ``eps, w -> 0, eta -> 1``.

The sign of the cross term of (2-7). ``q_dot = 1/2 Xi(q) w`` with ``Xi = [eta I + [eps x]; -eps']``,
i.e. ``eps_dot = (eta w + eps x w)/2``, ``eta_dot = -eps.w/2`` (reading ``"plant"``: what the
plant integrates, ``apogen.harness.sim.attitude._qdot``, and what ``C_dot = -[w x] C`` of
``quat_to_dcm`` (the DCM from ECI to body) requires for w in body axes). The other reading,
``eps_dot = (eta w - eps x w)/2`` (``"other"``), is the same kinematics with w in the inertial
frame (``C_dot = -C [w x]``); paired with the body-frame Euler equation it is a different
(non-physical) system, solved here because a reader of (2-7) may take it. The two readings give
different optimal slews (the products of inertia couple the axes), and ``problems()`` reports both.
The other reading is exactly the plant's kinematics with the gyroscopic term of (2-4) reversed
(``J w_dot = +w x J w + tau``): the mirror map eps -> P eps, w -> P w, tau -> P tau with
P = diag(-1, 1, 1) carries one into the other with J -> P J P, and P J P = R J R (R = diag(1,-1,-1),
a half turn about axis 1) leaves this slew unchanged; so a value that supports the other reading
supports a reversed gyroscopic sign equally.

Symmetries used as checks: the slew to eta = -1 is the slew to eta = +1 flown backwards (time
reversal t -> T - t with w -> -w and tau(t) -> tau(T - t), then a change of the reference attitude):
the same minimum time and effort, the torques reversed in time. The problems are non-convex and have
local minima (at N = 25, from different starts: minimum time under the other reading 48.85 and
50.70 s, minimum effort under the plant's 24.33 and 25.94 N m s); ``multistart`` keeps the best of several initial guesses on the coarsest grid and the finer
grids are warm-started from it.

The transcription (choices the dissertation leaves open; it used GPOPS, a pseudospectral method):
N equal intervals, the torque constant on each, the node states decision variables, ``substeps``
classical RK4 steps per interval as the shooting map (``common.rk4``), the running cost integrated
as an extra state by the same RK4. The unit norm of q is kept only by the dynamics (the exact flow
preserves it; RK4 drifts by ~1e-7 on N = 20 and ~1e-11 on N = 200, ``extra["norm_drift"]``): the
terminal condition is ``eps(tf) = 0, w(tf) = 0`` and the inequality ``eta(tf) >= 1/2`` (or
``<= -1/2`` for the ``eta = -1`` endpoint), which selects the branch without over-determining the
terminal set (``eta = 1`` as a fourth equality would be nearly dependent on ``eps = 0`` through the
norm, which spoils IPOPT's constraint qualification). q and -q are the same attitude: the text asks
for ``eta -> 1``, the endpoint ``eta = -1`` is the same attitude reached by turning the other way
about axis 1, and is solved as a variant.

The default initial guess is the rest-to-rest eigenaxis manoeuvre about body axis 1 (``eigenaxis``):
``w = w1 e1``, ``tau = J e1 w1_dot + w x J w``, ``tau_1 = +-TAU_MAX`` bang-bang (minimum time) or
bang-off-bang (minimum effort); it is feasible (``|tau_2|, |tau_3| < 0.25 N m``) and is the upper
bound the optimum must beat.

Every value is in SI units: s, N m, N m s, rad/s, deg for attitude errors.
"""
from __future__ import annotations

import math
import time

import numpy as np

from apogen.harness.ocp.common import IPOPT_OPTIONS, Problem, Refinement, Solution, rk4

#: Table 4-2 / 8-4: the chaser's inertia [kg m^2], I_yy = 110 for the printed 100 (the plant's body)
J = np.array([[300.0, 20.0, 10.0], [20.0, 110.0, 0.0], [10.0, 0.0, 200.0]])
#: the torque bound per body axis [N m]
TAU_MAX = 1.0
#: Table 4-2: q(t0) (scalar last) and w(t0) [rad/s]
Q0 = np.array([1.0, 0.0, 0.0, 0.0])
W0 = np.zeros(3)
X0 = np.concatenate([Q0, W0])
#: the fixed final time of the minimum-effort and quadratic-cost slews [s]
T_FIXED = 100.0
#: the dissertation's values (section 4.4.1, 4.4.2)
DISSERTATION_MIN_TIME = 48.70  # s
DISSERTATION_MIN_EFFORT = 24.37  # N m s
#: the sign of eps x w in eps_dot = (eta w +- eps x w)/2 per reading
READINGS = {"plant": 1.0, "other": -1.0}
#: the quadratic-cost weights of section 4.4.3
LQ_WEIGHTS = dict(Sf1=1.0, Sf2=1.0, sf=1.0, Q1=1.0, Q2=1.0, q=1.0, R=10.0)

_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def _sign(reading: str) -> float:
    try:
        return READINGS[reading]
    except KeyError:
        raise ValueError(f"reading: one of {sorted(READINGS)}, not {reading!r}") from None


# ---------------------------------------------------------------------------------------------
# the model
# ---------------------------------------------------------------------------------------------

def rhs(x, tau, reading: str = "plant", Jm=J) -> np.ndarray:
    """dx/dt (NumPy) of x = [eps, eta, w] (7) under ``tau`` (N m): (2-7) with the reading's sign of
    the cross term, and (2-4) ``J w_dot = -w x J w + tau``."""
    return np.array(_rhs_floats(x, tau, _sign(reading), _jj(Jm)))


def _jj(Jm):
    Jm = np.asarray(Jm, float)
    return tuple(map(float, Jm.ravel())), tuple(map(float, np.linalg.inv(Jm).ravel()))


_JJ = _jj(J)


def _rhs_floats(x, tau, s, jj=_JJ):
    """``rhs`` on plain floats (the re-propagation calls it ~10^4 times)."""
    e1, e2, e3, et, w1, w2, w3 = (float(v) for v in x[:7])
    t1, t2, t3 = (float(v) for v in tau)
    (a00, a01, a02, a10, a11, a12, a20, a21, a22), (i00, i01, i02, i10, i11, i12, i20, i21, i22) = jj
    h1 = a00 * w1 + a01 * w2 + a02 * w3
    h2 = a10 * w1 + a11 * w2 + a12 * w3
    h3 = a20 * w1 + a21 * w2 + a22 * w3
    b1 = t1 - (w2 * h3 - w3 * h2)
    b2 = t2 - (w3 * h1 - w1 * h3)
    b3 = t3 - (w1 * h2 - w2 * h1)
    return (0.5 * (et * w1 + s * (e2 * w3 - e3 * w2)),
            0.5 * (et * w2 + s * (e3 * w1 - e1 * w3)),
            0.5 * (et * w3 + s * (e1 * w2 - e2 * w1)),
            -0.5 * (e1 * w1 + e2 * w2 + e3 * w3),
            i00 * b1 + i01 * b2 + i02 * b3, i10 * b1 + i11 * b2 + i12 * b3, i20 * b1 + i21 * b2 + i22 * b3)


def _rhs_ca(x, tau, s: float, Jm=J):
    """The same in CasADi (SX or MX)."""
    import casadi as ca

    e, et, w = x[0:3], x[3], x[4:7]
    Jc = ca.DM(np.asarray(Jm, float))
    Ji = ca.DM(np.linalg.inv(np.asarray(Jm, float)))
    ed = 0.5 * (et * w + s * ca.cross(e, w))
    etd = -0.5 * ca.dot(e, w)
    wd = ca.mtimes(Ji, tau - ca.cross(w, ca.mtimes(Jc, w)))
    return ca.vertcat(ed, etd, wd)


def _lq_running(x, tau, lib, W=None):
    """The integrand of section 4.4.3 without the 1/2: eps'Q1 eps + q (1-eta)^2 + w'Q2 w + tau'R tau
    (scalar weights times I)."""
    W = W or LQ_WEIGHTS
    e, et, w = x[0:3], x[3], x[4:7]
    dot = (lambda a, b: lib.dot(a, b))
    return W["Q1"] * dot(e, e) + W["q"] * (1 - et) ** 2 + W["Q2"] * dot(w, w) + W["R"] * dot(tau, tau)


def _lq_terminal(x, lib, W=None):
    """The terminal term of section 4.4.3 without the 1/2."""
    W = W or LQ_WEIGHTS
    e, et, w = x[0:3], x[3], x[4:7]
    return W["Sf1"] * lib.dot(e, e) + W["sf"] * (1 - et) ** 2 + W["Sf2"] * lib.dot(w, w)


def _step_function(s: float, substeps: int, running=None):
    """CasADi Function F(x, tau, h) -> x after ``substeps`` RK4 steps of h; with ``running`` the state
    is augmented with the integral of running(x, tau) (returned as a second output)."""
    import casadi as ca

    x = ca.SX.sym("x", 7)
    u = ca.SX.sym("u", 3)
    h = ca.SX.sym("h")
    if running is None:
        xe = rk4(lambda a, b: _rhs_ca(a, b, s), x, u, h, substeps)
        return ca.Function("F", [x, u, h], [xe, ca.SX(0)])
    xa = ca.vertcat(x, 0)
    xe = rk4(lambda a, b: ca.vertcat(_rhs_ca(a[0:7], b, s), running(a[0:7], b, ca)), xa, u, h, substeps)
    return ca.Function("F", [x, u, h], [xe[0:7], xe[7]])


# ---------------------------------------------------------------------------------------------
# the eigenaxis manoeuvre about body axis 1 (initial guess and upper bound)
# ---------------------------------------------------------------------------------------------

def eigenaxis(T: float | None = None, direction: float = -1.0, tau_max: float = TAU_MAX, Jm=J):
    """The rest-to-rest rotation of 180 deg about body axis 1 with ``|tau_1| = tau_max`` on the
    acceleration and deceleration arcs: ``w = w1 e1`` and ``tau = J e1 a + w x J w`` (a = w1_dot), so
    tau_2, tau_3 carry the products of inertia and the gyroscopic torque. ``T = None``: bang-bang, the
    shortest such manoeuvre, T = 2 sqrt(pi J11 / tau_max); T longer: bang-off-bang (coast between).
    ``direction`` -1 turns w1 < 0, which takes q = [1,0,0,0] to eta = +1 under either reading (the
    cross term vanishes on the axis); +1 goes to eta = -1.

    Returns (T, t1, torque(t), state(t)): t1 the end of the acceleration arc (s), torque(t) (N m)
    and state(t) (the exact eigenaxis state) callables of t in [0, T]."""
    J11 = float(Jm[0, 0])
    a = tau_max / J11  # rad/s^2
    if T is None:
        T = 2.0 * math.sqrt(math.pi / a)
        t1 = T / 2
    else:
        disc = T * T - 4 * math.pi / a
        if disc < 0:
            raise ValueError(f"T = {T} s is shorter than the bang-bang eigenaxis time")
        t1 = (T - math.sqrt(disc)) / 2
    d = float(direction)
    Jm = np.asarray(Jm, float)

    def rate(t):
        t = min(max(t, 0.0), T)
        if t <= t1:
            return a * t, a
        if t < T - t1:
            return a * t1, 0.0
        return a * (T - t), -a

    def angle(t):
        t = min(max(t, 0.0), T)
        if t <= t1:
            return 0.5 * a * t * t
        if t < T - t1:
            return 0.5 * a * t1 * t1 + a * t1 * (t - t1)
        return math.pi - 0.5 * a * (T - t) ** 2

    def torque(t):
        w1, acc = rate(t)
        w = np.array([d * w1, 0.0, 0.0])
        return Jm[:, 0] * d * acc + np.cross(w, Jm @ w)

    def state(t):
        # eps1 = sin(theta), eta = cos(theta), theta_dot = w1/2, theta(0) = pi/2
        th = math.pi / 2 + d * angle(t) / 2
        w1, _ = rate(t)
        return np.array([math.sin(th), 0.0, 0.0, math.cos(th), d * w1, 0.0, 0.0])

    return T, t1, torque, state


def _guess_from_eigenaxis(N, T, direction, tau_max=TAU_MAX):
    """Node states and interval torques of the eigenaxis manoeuvre over T (bang-bang if T is at or
    below its minimum, stretched to that minimum)."""
    Tb = 2.0 * math.sqrt(math.pi * J[0, 0] / tau_max)
    Te, _, torque, state = eigenaxis(None if T <= Tb else T, direction, tau_max)
    tn = np.linspace(0.0, Te, N + 1)
    X = np.array([state(t) for t in tn])
    U = np.array([torque(0.5 * (tn[k] + tn[k + 1])) for k in range(N)])
    return Te, X, np.clip(U, -tau_max, tau_max)


def _guess_from_solution(sol: Solution, N: int):
    """A coarser solution resampled on N intervals (states linearly, torques by the interval midpoints)."""
    tn = np.linspace(sol.t[0], sol.t[-1], N + 1)
    X = np.column_stack([np.interp(tn, sol.t, sol.x[:, i]) for i in range(sol.x.shape[1])])
    tm = 0.5 * (tn[:-1] + tn[1:])
    idx = np.clip(np.searchsorted(sol.t, tm) - 1, 0, sol.N - 1)
    return sol.T, X, sol.u[idx]


# ---------------------------------------------------------------------------------------------
# the three problems
# ---------------------------------------------------------------------------------------------

def _solve(opti):
    """IPOPT with ``common.IPOPT_OPTIONS``: (value accessor, return status, wall s); a failed solve
    keeps its last iterate and says so in the status."""
    opti.solver("ipopt", {"print_time": False}, dict(IPOPT_OPTIONS))
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        st = str(sol.stats()["return_status"])
        val = sol.value
    except RuntimeError:  # not converged: keep the last iterate, status says so
        st = str(opti.stats()["return_status"])
        val = opti.debug.value
    dt = time.perf_counter() - t0
    return val, st, dt


def _terminal(opti, xN, endpoint: float):
    opti.subject_to(xN[0:3] == 0)
    opti.subject_to(xN[4:7] == 0)
    if endpoint > 0:
        opti.subject_to(xN[3] >= 0.5)
    else:
        opti.subject_to(xN[3] <= -0.5)


def min_time(N: int = 50, reading: str = "plant", endpoint: float = 1.0, substeps: int = 2,
             tau_max: float = TAU_MAX, init: Solution | None = None) -> Solution:
    """Section 4.4.1: minimise tf (free) from q = [1,0,0,0], w = 0 to eps = 0, w = 0 and eta = endpoint
    (+1: the text's objective; -1: the same attitude the other way round), |tau_i| <= tau_max.
    Initial guess: the bang-bang eigenaxis manoeuvre about axis 1 turning towards the endpoint
    (T = 61.40 s), or ``init`` (a solution on another grid) resampled; the problem has local minima,
    see ``multistart``. Value in s."""
    import casadi as ca

    s = _sign(reading)
    F = _step_function(s, substeps)
    opti = ca.Opti()
    X = opti.variable(7, N + 1)
    U = opti.variable(3, N)
    T = opti.variable()
    h = T / N / substeps
    opti.subject_to(X[:, 0] == X0)
    for k in range(N):
        opti.subject_to(X[:, k + 1] == F(X[:, k], U[:, k], h)[0])
    _terminal(opti, X[:, N], endpoint)
    opti.subject_to(opti.bounded(-tau_max, ca.vec(U), tau_max))
    opti.subject_to(opti.bounded(5.0, T, 300.0))
    opti.minimize(T)
    Tg, Xg, Ug = (_guess_from_solution(init, N) if init is not None
                  else _guess_from_eigenaxis(N, 0.0, -1.0 if endpoint > 0 else 1.0, tau_max))
    opti.set_initial(T, Tg)
    opti.set_initial(X, Xg.T)
    opti.set_initial(U, Ug.T)
    val, st, dt = _solve(opti)
    Tv = float(val(T))
    x = np.array(val(X)).T.reshape(N + 1, 7)
    u = np.array(val(U)).T.reshape(N, 3)
    return Solution("slew_min_time", reading, np.linspace(0.0, Tv, N + 1), x, u, Tv, "s", st, dt, N,
                    extra=_extra(x, endpoint, substeps, tau_max))


def min_effort(N: int = 100, T: float = T_FIXED, reading: str = "plant", endpoint: float = 1.0,
               substeps: int = 1, tau_max: float = TAU_MAX, init: Solution | None = None) -> Solution:
    """Section 4.4.2: minimise the integral of ||tau||_1 over the fixed tf = T (s), the same boundary
    conditions as ``min_time``, as a smooth NLP: tau = tau_p - tau_m, 0 <= tau_p, tau_m <= tau_max,
    cost sum_k h (tau_p + tau_m) summed over the axes (exact for a piecewise-constant torque; at the
    optimum tau_p tau_m = 0 on each axis). Initial guess: the eigenaxis bang-off-bang manoeuvre about
    axis 1 over T, or ``init``. Value in N m s (the dissertation writes N m)."""
    import casadi as ca

    s = _sign(reading)
    F = _step_function(s, substeps)
    opti = ca.Opti()
    X = opti.variable(7, N + 1)
    Up = opti.variable(3, N)
    Um = opti.variable(3, N)
    h = T / N
    opti.subject_to(X[:, 0] == X0)
    for k in range(N):
        opti.subject_to(X[:, k + 1] == F(X[:, k], Up[:, k] - Um[:, k], h / substeps)[0])
    _terminal(opti, X[:, N], endpoint)
    opti.subject_to(opti.bounded(0.0, ca.vec(Up), tau_max))
    opti.subject_to(opti.bounded(0.0, ca.vec(Um), tau_max))
    opti.minimize(h * (ca.sum1(ca.vec(Up)) + ca.sum1(ca.vec(Um))))
    _, Xg, Ug = (_guess_from_solution(init, N) if init is not None
                 else _guess_from_eigenaxis(N, T, -1.0 if endpoint > 0 else 1.0, tau_max))
    opti.set_initial(X, Xg.T)
    opti.set_initial(Up, np.maximum(Ug, 0.0).T)
    opti.set_initial(Um, np.maximum(-Ug, 0.0).T)
    val, st, dt = _solve(opti)
    x = np.array(val(X)).T.reshape(N + 1, 7)
    up = np.array(val(Up)).T.reshape(N, 3)
    um = np.array(val(Um)).T.reshape(N, 3)
    u = up - um
    value = float(h * (up.sum() + um.sum()))
    ex = _extra(x, endpoint, substeps, tau_max)
    ex.update(tau_p=up, tau_m=um, structure=bang_off_bang(u, tau_max), l1_of_u=float(h * np.abs(u).sum()))
    return Solution("slew_min_effort", reading, np.linspace(0.0, T, N + 1), x, u, value, "N m s", st, dt, N,
                    extra=ex)


def lq(N: int = 100, T: float = T_FIXED, reading: str = "plant", substeps: int = 1,
       tau_max: float | None = TAU_MAX, R: float | None = None, x0=None, init: Solution | None = None) -> Solution:
    """Section 4.4.3: minimise
    1/2 [eps(tf)' Sf1 eps(tf) + sf (1 - eta(tf))^2 + w(tf)' Sf2 w(tf)]
    + 1/2 int_0^tf [eps' Q1 eps + q (1 - eta)^2 + w' Q2 w + tau' R tau] dt
    with Sf1 = Sf2 = Q1 = Q2 = I, R = 10 I (``R`` overrides the scalar), sf = q = 1, tf = T = 100 s,
    from ``x0`` (default Table 4-2's q = [1,0,0,0], w = 0), the final state free. Both 1/2 factors are
    kept as printed. The torque bound |tau_i| <= tau_max is imposed (the text: "the control is
    saturated for the initial onset of the maneuver"); ``tau_max=None`` drops it (a variant). The
    running cost is integrated by the same RK4 as the state. With the printed R = 10 I the bound is
    never reached (the largest |tau_i| is 0.39 N m) and the slew ends 14.7 deg short of the target,
    although the text says the torque saturates at the onset and the target is "virtually obtained";
    R = 0.1 I (``R=0.1``, as if 10 were R^-1) saturates all three axes at the onset and ends 1.3 deg
    from the target, which fits the text's description: a variant. Initial guess: the eigenaxis
    bang-off-bang manoeuvre over T (it ends at the target), zero for another ``x0``, or ``init``.
    Value dimensionless (the weights carry the units)."""
    import casadi as ca

    s = _sign(reading)
    W = dict(LQ_WEIGHTS)
    if R is not None:
        W["R"] = float(R)
    x0 = X0 if x0 is None else np.asarray(x0, float)
    F = _step_function(s, substeps, running=lambda x, u, lib: _lq_running(x, u, lib, W))
    opti = ca.Opti()
    X = opti.variable(7, N + 1)
    U = opti.variable(3, N)
    h = T / N
    opti.subject_to(X[:, 0] == x0)
    run = 0
    for k in range(N):
        xe, c = F(X[:, k], U[:, k], h / substeps)
        opti.subject_to(X[:, k + 1] == xe)
        run = run + c
    cost = 0.5 * _lq_terminal(X[:, N], ca, W) + 0.5 * run
    if tau_max is not None:
        opti.subject_to(opti.bounded(-tau_max, ca.vec(U), tau_max))
    opti.minimize(cost)
    if init is not None:
        _, Xg, Ug = _guess_from_solution(init, N)
    elif np.array_equal(x0, X0):
        _, Xg, Ug = _guess_from_eigenaxis(N, T, -1.0, TAU_MAX)
    else:
        Xg, Ug = np.tile(x0, (N + 1, 1)), np.zeros((N, 3))
    opti.set_initial(X, Xg.T)
    opti.set_initial(U, Ug.T)
    val, st, dt = _solve(opti)
    x = np.array(val(X)).T.reshape(N + 1, 7)
    u = np.array(val(U)).T.reshape(N, 3)
    ex = _extra(x, 1.0, substeps, tau_max)
    ex.update(weights=W, x0=x0, max_abs_tau=float(np.abs(u).max()),
              saturated_fraction=(float(np.mean(np.abs(u) >= tau_max * (1 - 1e-3))) if tau_max is not None else 0.0))
    return Solution("slew_lq", reading, np.linspace(0.0, T, N + 1), x, u, float(val(cost)), "-", st, dt, N,
                    extra=ex)


def _extra(x, endpoint, substeps, tau_max):
    nrm = np.linalg.norm(x[:, 0:4], axis=1)
    return {"endpoint": float(endpoint), "substeps": int(substeps), "tau_max": tau_max,
            "norm_drift": float(np.max(np.abs(nrm - 1.0)))}


# ---------------------------------------------------------------------------------------------
# structure, re-propagation, refinement
# ---------------------------------------------------------------------------------------------

def bang_off_bang(u, tau_max: float = TAU_MAX, tol: float = 1e-3) -> dict:
    """The structure of a torque history (N, 3): per axis the fraction of intervals at the bound
    (|tau| >= (1 - tol) tau_max), off (|tau| <= tol tau_max) and in between, and the number of
    switches between those three levels (-1, 0, +1)."""
    u = np.asarray(u, float)
    out = {}
    for i in range(u.shape[1]):
        a = u[:, i] / tau_max
        lev = np.where(a >= 1 - tol, 1, np.where(a <= -(1 - tol), -1, np.where(np.abs(a) <= tol, 0, 9)))
        arcs = [int(lev[0])]
        for v in lev[1:]:
            if v != arcs[-1]:
                arcs.append(int(v))
        out[f"axis{i + 1}"] = {"bound": float(np.mean(np.abs(lev) == 1)), "off": float(np.mean(lev == 0)),
                               "between": float(np.mean(lev == 9)),
                               "arcs": "".join({1: "+", -1: "-", 0: "0", 9: "~"}[v] for v in arcs)}
    return out


def attitude_error_deg(q) -> float:
    """The rotation angle (deg) of q from the identity, q and -q alike: 2 atan2(|eps|, |eta|)."""
    q = np.asarray(q, float)
    return math.degrees(2.0 * math.atan2(float(np.linalg.norm(q[0:3])), abs(float(q[3]))))


def repropagate(sol: Solution, rtol: float = 1e-12, atol: float = 1e-12) -> dict:
    """Fly the solution's piecewise-constant torque from X0 through scipy's DOP853 (rtol = atol = 1e-12)
    with the model of its reading. Returns the miss of the final state from the target eps = 0,
    w = 0: ``attitude_deg`` (rotation angle from the target, q and -q alike), ``rate_rad_s`` (||w||),
    ``eta`` (final scalar part), ``norm_error`` (|q'q - 1| at the end), and ``node_dev`` (the largest
    difference between the flown and the transcription's node states: what RK4 costs). For the
    quadratic-cost slew also ``value`` (the cost re-evaluated along the flown path)."""
    from scipy.integrate import solve_ivp

    lqp = sol.name == "slew_lq"
    W = sol.extra.get("weights")
    x0 = np.asarray(sol.extra.get("x0", X0), float)

    sg = _sign(sol.reading)

    def f(_, y, u):
        d = _rhs_floats(y, u, sg)
        if not lqp:
            return d
        return d + (_lq_running(y[0:7], u, np, W),)

    y = np.concatenate([x0, [0.0]]) if lqp else x0.copy()
    dev = 0.0
    for k in range(sol.N):
        y = solve_ivp(f, (sol.t[k], sol.t[k + 1]), y, method="DOP853", rtol=rtol, atol=atol,
                      args=(sol.u[k],)).y[:, -1]
        dev = max(dev, float(np.max(np.abs(y[0:7] - sol.x[k + 1]))))
    xf = y[0:7]
    out = {"attitude_deg": attitude_error_deg(xf[0:4]), "rate_rad_s": float(np.linalg.norm(xf[4:7])),
           "eta": float(xf[3]), "norm_error": abs(float(xf[0:4] @ xf[0:4]) - 1.0), "node_dev": dev}
    if lqp:
        out["value"] = float(0.5 * _lq_terminal(xf, np, W) + 0.5 * y[7])
    return out


def _guess_flown(N, T, u, reading, substeps=2):
    """A guess Solution: the torques ``u`` (N, 3) flown from X0 by RK4 over T (s)."""
    x = [X0]
    for k in range(N):
        x.append(rk4(lambda a, b: rhs(a, b, reading), x[-1], u[k], T / N / substeps, substeps))
    return Solution("guess", reading, np.linspace(0.0, T, N + 1), np.array(x), np.asarray(u, float), T, "s",
                    "guess", 0.0, N)


def multistart(problem: str, N: int, reading: str = "plant", endpoint: float = 1.0, starts: int = 6,
               seed: int = 0, progress=None, **kw):
    """The problem ("min_time" or "min_effort"; both have local minima, the slew is a non-convex
    problem) solved on N intervals from ``starts`` initial guesses, the best kept: the eigenaxis
    manoeuvre (the default guess), the straight line in q (zero torque, T = 50 s or the fixed T), and
    ``starts - 2`` eigenaxis torques perturbed by uniform noise of +-0.5 N m (NumPy generator
    ``seed``), clipped to the bound and flown by RK4 (minimum time: over T drawn in [45, 65] s).
    Returns (best Solution, [value of each converged start])."""
    fn = _SOLVERS[problem]
    rng = np.random.default_rng(seed)
    T_fixed = kw.get("T", T_FIXED)
    guesses = [None]
    Tl = 50.0 if problem == "min_time" else T_fixed
    tl = np.linspace(0.0, Tl, N + 1)
    xl = np.zeros((N + 1, 7))
    xl[:, 0], xl[:, 3] = 1 - tl / Tl, endpoint * tl / Tl
    xl[:, 0:4] /= np.linalg.norm(xl[:, 0:4], axis=1)[:, None]
    guesses.append(Solution("guess", reading, tl, xl, np.zeros((N, 3)), Tl, "s", "guess", 0.0, N))
    for _ in range(max(starts - 2, 0)):
        T = float(rng.uniform(45.0, 65.0)) if problem == "min_time" else T_fixed
        _, _, ug = _guess_from_eigenaxis(N, T if problem != "min_time" else 0.0, -1.0 if endpoint > 0 else 1.0)
        ug = np.clip(ug + rng.uniform(-0.5, 0.5, ug.shape), -TAU_MAX, TAU_MAX)
        guesses.append(_guess_flown(N, T, ug, reading))
    best, values = None, []
    for g in guesses:
        s = fn(N=N, reading=reading, endpoint=endpoint, init=g, **kw)
        if progress:
            progress(f"{s.name} [{reading}, eta -> {endpoint:+g}] N={N} start {len(values) + 1}: {s.value:.4f} "
                     f"{s.units} ({s.status}, {s.solve_s:.2f} s)")
        if s.ok:
            values.append(float(s.value))
            if best is None or s.value < best.value:
                best = s
    return (best if best is not None else s), values


_SOLVERS = {"min_time": min_time, "min_effort": min_effort, "lq": lq}


def refine(problem, Ns, progress=None, warm: bool = True, start: Solution | None = None, **kw) -> list:
    """Solve ``problem`` ("min_time", "min_effort", "lq" or a solver callable taking N and init) on
    each N of ``Ns`` (coarse to fine), each warm-started from the previous converged grid's solution
    when ``warm`` (the first from ``start``, e.g. the best of a ``multistart``, else the default
    guess); each row's miss is the re-propagated attitude error (deg). Returns [Refinement]."""
    return _refine(problem, Ns, progress, warm, start, **kw)[0]


def _refine(problem, Ns, progress=None, warm: bool = True, start=None, **kw):
    """``refine`` returning (rows, solutions)."""
    fn = _SOLVERS[problem] if isinstance(problem, str) else problem
    rows, sols = [], []
    prev = start
    for N in Ns:
        s = fn(N=N, init=prev if warm else None, **kw)
        miss = repropagate(s)["attitude_deg"]
        rows.append(Refinement(int(N), float(s.value), s.status, float(s.solve_s), float(miss)))
        sols.append(s)
        if progress:
            progress(f"{s.name} [{s.reading}] N={N}: {s.value:.4f} {s.units} ({s.status}, {s.solve_s:.2f} s, "
                     f"miss {miss:.2e} deg)")
        if s.ok:
            prev = s
    return rows, sols


def _finest_ok(sols):
    for s in reversed(sols):
        if s.ok:
            return s
    return sols[-1]


def _miss(sol) -> dict:
    m = repropagate(sol)
    return {k: m[k] for k in ("attitude_deg", "rate_rad_s", "norm_error", "node_dev")} | (
        {"value": m["value"]} if "value" in m else {})


def _rows(rows) -> list:
    return [{"N": r.N, "value": r.value, "status": r.status, "solve_s": r.solve_s, "miss": r.miss} for r in rows]


def flown_in_plant_model(sol: Solution) -> dict:
    """The solution's torque flown (DOP853) through the plant's reading of (2-7): for a solution of
    the other reading, how far the plant would end from the target (``repropagate``'s miss)."""
    from dataclasses import replace

    return repropagate(replace(sol, reading="plant"))


#: the grids of the refinement studies (intervals); the quoted solution is the finest converged one
GRIDS = {"min_time": [25, 50, 100, 200], "min_effort": [25, 50, 100, 200, 400], "lq": [25, 50, 100, 200]}
GRIDS_QUICK = {"min_time": [20], "min_effort": [20], "lq": [20]}


def problems(quick: bool = False, progress=None) -> dict:
    """The three slews of section 4.4 as ``common.Problem`` records: ``slew_min_time`` (the dissertation: 48.70 s),
    ``slew_min_effort`` (24.37 N m s), ``slew_lq`` (no value in the dissertation).

    Each is refined under both readings of (2-7) on ``GRIDS`` (``GRIDS_QUICK``, N = 20, with
    ``quick``: a few seconds in all) and quoted on its finest converged grid under the plant's
    reading, the one the plant integrates and the chapter 8 flights need (the other reading's
    optimal torque flown through the plant's model misses the target: ``extra["other_flown_in_plant"]``,
    178 deg for the minimum-time slew, 11 deg for the minimum-effort slew). Which reading
    the dissertation's number supports is ``extra["supported_reading"]`` (the nearer converged
    value). ``variants``: both readings, the eta = -1 endpoint of both (finest grid), the eigenaxis
    upper bound (minimum time), the unbounded torque and R = 0.1 I (quadratic cost).
    ``refinement`` holds the plant reading's rows, ``extra["refinement_other"]`` the other's.
    ``progress`` (callable(str)) is told of every solve."""
    log = progress or (lambda _m: None)
    grids = GRIDS_QUICK if quick else GRIDS
    out = {}

    starts = 1 if quick else 6

    def chain(key, reading, endpoint=1.0, Ns=None):
        Ns = grids[key] if Ns is None else Ns
        if key == "lq":  # convex near its optimum in practice; one start (the eigenaxis guess)
            return _refine(key, Ns, progress=log, reading=reading) + ([],)
        best, vals = multistart(key, Ns[0], reading, endpoint, starts, progress=log)
        miss = repropagate(best)["attitude_deg"]
        rows = [Refinement(int(best.N), float(best.value), best.status, float(best.solve_s), float(miss))]
        r2, s2 = _refine(key, Ns[1:], progress=log, start=best, reading=reading, endpoint=endpoint)
        return rows + r2, [best] + s2, vals

    def study(key, seed, variants_extra):
        rows, sols, ms = chain(key, "plant")
        rows_o, sols_o, ms_o = chain(key, "other")
        q, qo = _finest_ok(sols), _finest_ok(sols_o)
        var = {"plant": q.value, "other": qo.value}
        for label, kw in variants_extra:
            if "endpoint" in kw:  # multistart on the coarsest grid, then the finest
                _, vs, _ = chain(key, kw["reading"], kw["endpoint"], sorted({grids[key][0], q.N}))
                v = _finest_ok(vs)
            else:
                v = _SOLVERS[key](N=q.N, init=q, **kw)
                log(f"{q.name} variant {label}: {v.value:.5f} {v.units} ({v.status}, {v.solve_s:.2f} s)")
            var[label] = v.value if v.ok else float("nan")
        extra = {"refinement_other": _rows(rows_o), "norm_drift": q.extra["norm_drift"],
                 "structure": bang_off_bang(q.u, TAU_MAX), "structure_other": bang_off_bang(qo.u, TAU_MAX)}
        if ms:
            extra["multistart"] = {"N": grids[key][0], "plant": ms, "other": ms_o}
        if seed is not None:
            extra["supported_reading"] = min(("plant", "other"), key=lambda r: abs(var[r] - seed))
            extra["rel_diff_to_seed"] = {r: (var[r] - seed) / seed for r in ("plant", "other")}
            fl = flown_in_plant_model(qo)
            extra["other_flown_in_plant"] = {"attitude_deg": fl["attitude_deg"], "rate_rad_s": fl["rate_rad_s"]}
        return q, qo, rows, var, extra

    ends = (("plant, eta -> -1", dict(reading="plant", endpoint=-1.0)),
            ("other, eta -> -1", dict(reading="other", endpoint=-1.0)))
    q, qo, rows, var, extra = study("min_time", DISSERTATION_MIN_TIME, ends)
    Te = eigenaxis()[0]
    var["eigenaxis bang-bang about axis 1 (feasible: upper bound)"] = Te
    out["slew_min_time"] = Problem(
        "slew_min_time", q, DISSERTATION_MIN_TIME, var, rows, _miss(q),
        notes=(f"Free final time; multiple shooting, {q.extra['substeps']} RK4 steps per interval, torque constant "
               f"per interval, unit norm kept by the dynamics, terminal eps = 0, w = 0, eta >= 1/2. Plant reading "
               f"{q.value:.3f} s, other reading {qo.value:.3f} s; the dissertation's {DISSERTATION_MIN_TIME} s supports "
               f"the {extra['supported_reading']} reading. Torques: {_arcs(q)}. The eigenaxis rotation about "
               f"axis 1 takes {Te:.2f} s."),
        extra=extra)

    q, qo, rows, var, extra = study("min_effort", DISSERTATION_MIN_EFFORT, ends)
    ea = eigenaxis_effort()
    var["eigenaxis bang-off-bang about axis 1 (feasible: upper bound)"] = ea
    out["slew_min_effort"] = Problem(
        "slew_min_effort", q, DISSERTATION_MIN_EFFORT, var, rows, _miss(q),
        notes=(f"Fixed tf = {T_FIXED:g} s; L1 cost by split variables. Plant reading {q.value:.4f}, other "
               f"{qo.value:.4f} N m s against the dissertation's {DISSERTATION_MIN_EFFORT}. Torques: {_arcs(q)}."),
        extra=extra)

    q, qo, rows, var, extra = study("lq", None, (
        ("plant, torque unbounded", dict(tau_max=None)), ("plant, R = 0.1 I", dict(R=0.1)),
        ("other, R = 0.1 I", dict(R=0.1, reading="other"))))
    m = _miss(q)
    extra["max_abs_tau"] = q.extra["max_abs_tau"]
    extra["saturated_fraction"] = q.extra["saturated_fraction"]
    out["slew_lq"] = Problem(
        "slew_lq", q, None, var, rows, m,
        notes=(f"Both 1/2 factors as printed; |tau_i| <= 1 N m imposed; final state free (the miss is the final "
               f"state's distance from the target, not a defect). Max |tau_i| = {q.extra['max_abs_tau']:.3f} N m, "
               f"saturated on {100 * q.extra['saturated_fraction']:.0f}% of the interval torques; final attitude "
               f"{m['attitude_deg']:.2f} deg from the target."),
        extra=extra)
    return out


def eigenaxis_effort(T: float = T_FIXED, direction: float = -1.0) -> float:
    """The integral of ||tau||_1 (N m s) of the eigenaxis bang-off-bang manoeuvre about axis 1 over T
    (the torque of ``eigenaxis``, integrated arc by arc with scipy's quad)."""
    from scipy.integrate import quad

    T, t1, torque, _ = eigenaxis(T, direction)
    g = lambda t: float(np.abs(torque(t)).sum())  # noqa: E731
    return float(sum(quad(g, a, b, epsabs=1e-12, epsrel=1e-12)[0] for a, b in ((0, t1), (t1, T - t1), (T - t1, T))))


def _arcs(sol) -> str:
    st = bang_off_bang(sol.u, sol.extra.get("tau_max") or TAU_MAX)
    return ", ".join(f"{k} {v['arcs']} ({100 * v['bound']:.0f}% at the bound, {100 * v['off']:.0f}% off)"
                     for k, v in st.items())
