"""The optimal rendezvous problems of section 4.3 on the two-body model, by direct multiple shooting.

Every spacecraft (chaser, target and, in section 4.3.4, the obstacle) follows Keplerian motion
(equation (2-1) without disturbances; brahe's GM of the Earth); the chaser alone thrusts. The
Table 4-1 states are inertial (ECI; km and km/s in the text, m and m/s here). The state of every
transcription is x = [r_c v_c r_t v_t] (ECI, m and m/s; the obstacle problem appends [r_o v_o],
18 columns) and the control u the chaser's thrust acceleration in ECI, m/s^2, held constant on
each interval, so that another module can fly it in the plant unchanged.

The transcription (`_transcribe`, shared by every problem): N intervals (uniform unless a grid is
passed), the state at every node a decision variable, ``substeps`` classical RK4 steps per interval
(`common.rk4`) as the shooting map, IPOPT from CasADi's wheel. Running costs are integrated by
the same RK4 as an extra quadrature state, so the NLP's value is the cost of its own piecewise
constant control (to RK4 accuracy), not a node quadrature. `repropagate` flies the control
through DOP853 (rtol 1e-13) and reports the terminal miss, which measures what the RK4 shooting
costs. IPOPT runs with `common.IPOPT_OPTIONS` (tol 1e-9); its status is mostly
"Solved_To_Acceptable_Level": the node states are absolute ECI positions (about 7e6 m), whose
defects cannot go below double-precision roundoff (about 1e-9 m) against a 1e-9 tolerance; the
re-propagated misses (1e-8 m) show the solutions are converged.

Grids: uniform for minimum time and LQ; for the L1 problems graded towards both ends (`ends_grid`:
first and last intervals 0.5 s at 500 s, the obstacle problem's intervals capped at 1.5 T/N),
because the optimal burns last about 1.2 s at each end: a uniform grid smears them over a whole
interval and converges as O(1/N) from above (6.13 m/s at N = 25, 5.92 at N = 200).

Choices the dissertation leaves open, and how each is settled here:

- the thrust bound |f_i| <= f_max = 0.001 km/s^2 = 1 m/s^2 is on the inertial axes (reading
  "inertial", the quoted one: it is the reading the 49.86 s supports; neither reproduces 6.61 m/s
  on a resolved grid, see `problems`)
  or on the target's LVLH axes (reading "lvlh": the decision variable is the LVLH components of
  the thrust at the start of each interval, bounded, rotated to ECI with the target's LVLH frame
  at that node and held in ECI over the interval; the frame turns by n h, 0.5 % of a component at
  h = 5 s, between nodes). In the L1 problems the 1-norm is taken of the components on the same
  axes as the bound.
- the text's LVLH offset r(t0) = [500, -500, 500] m "with zero relative velocity" against the
  inertial states of Table 4-1: `lvlh_offset` computes what the table really places (the inertial
  velocities are equal, so the rotating-frame relative velocity is -omega x r, not zero). Every
  problem starts from the table's inertial states.
- the altitude path constraint 200 km <= ||r_c|| - R_E <= 1000 km (brahe's R_EARTH) is imposed
  at every node of every problem; its activity is reported in ``Solution.extra`` (``alt_min_km``,
  ``alt_max_km``, ``altitude_active``); it is never active (the chaser stays within about 1 km of
  the target's 600 km).
- LQ (section 4.3.3): the state is the inertial difference [r_c - r_t; v_c - v_t] (not the LVLH
  relative state), the weights act on it in the units named by ``units`` (see `lq`). With one
  consistent length unit (m or km) and seconds the optimum does not depend on the length unit
  (the cost only scales by L^2), and the weights give closed-loop time constants of 0.03 s to
  0.1 s: the bounded control saturates (1e-3 km/s^2) and the relative speed reaches 25 m/s. In
  canonical units (DU = R_E, TU = 806.8 s) the peak control is 2.8e-4 km/s^2 (bound inactive),
  the peak relative speed 4.6e-3 km/s and the final offset 0.4 m: the magnitudes of Figure 4-4
  (control axis +-2e-4 km/s^2, velocity axis +-5e-3 km/s, "virtually obtained" final state). The
  report quotes the canonical reading.
- the obstacle's 100 m keep-out is imposed at the nodes; `fly` re-propagates the control on a
  fine grid and ``extra["clearance_m"]`` is the minimum distance found there.
"""
from __future__ import annotations

import time

import numpy as np

from apogen.harness.ocp.common import IPOPT_OPTIONS, Problem, Refinement, Solution, rk4

#: Table 4-1: chaser and target in ECI [m, m/s]
CHASER0 = np.array([-1182.339411, 6816.939420, 904.891745, 0.175776, -0.963776, 7.494102]) * 1e3
TARGET0 = np.array([-1182.959348, 6817.396210, 904.495486, 0.175776, -0.963776, 7.494102]) * 1e3
#: section 4.3.4: the obstacle in ECI [m, m/s]
OBSTACLE0 = np.array([-1182.649497, 6817.167778, 904.693252, 0.175775, -0.963776, 7.494102]) * 1e3
#: the thrust bound per axis [m/s^2] (0.001 km/s^2)
F_MAX = 1.0
#: the altitude path constraint [m] (200 km to 1000 km above brahe's R_EARTH)
ALT_MIN, ALT_MAX = 200e3, 1000e3
#: section 4.3.4 keep-out radius [m]
R_KEEP = 100.0
#: section 4.3.3 weights, on x = [r (length), v (length/s)] and u (length/s^2) in the units of `lq`
LQ_Q = np.diag([1e4] * 3 + [1e2] * 3)
LQ_SF = LQ_Q.copy()
LQ_R = 0.1 * np.eye(3)
#: the stated LVLH offset of section 4.3 [m]
STATED_LVLH_R = np.array([500.0, -500.0, 500.0])

DISSERTATION = {"rendezvous_min_time": 49.86, "rendezvous_min_effort": 6.61, "rendezvous_lq": None,
         "rendezvous_obstacle": None}

_OK = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def gm_earth() -> float:
    import brahe

    return float(brahe.GM_EARTH)


def r_earth() -> float:
    import brahe

    return float(brahe.R_EARTH)


# ---------------------------------------------------------------------------------------------
# dynamics
# ---------------------------------------------------------------------------------------------

def _f(x, u, mu, ca):
    """Two-body motion of every body in x = [r_c v_c r_t v_t (r_o v_o)] (CasADi), the chaser
    thrusting u (ECI, m/s^2)."""
    out = []
    for i in range(x.shape[0] // 6):
        r, v = x[6 * i:6 * i + 3], x[6 * i + 3:6 * i + 6]
        a = -mu * r / ca.norm_2(r) ** 3
        out += [v, a + u if i == 0 else a]
    return ca.vertcat(*out)


def _two_body(y, mu, u=None):
    """d/dt of [r_c v_c r_t v_t (r_o v_o)] (NumPy), the chaser thrusting ``u`` (or coasting)."""
    out = np.empty_like(y)
    for i in range(0, y.size, 6):
        r = y[i:i + 3]
        out[i:i + 3] = y[i + 3:i + 6]
        out[i + 3:i + 6] = -mu * r / np.linalg.norm(r) ** 3
    if u is not None:
        out[3:6] += u
    return out


def _coast(x0, t, mu):
    from scipy.integrate import solve_ivp

    return solve_ivp(lambda _, x: _two_body(x, mu), (t[0], t[-1]), x0, t_eval=t, method="DOP853",
                     rtol=1e-12, atol=1e-6).y.T


def _lvlh_rows(rt, vt, ca):
    """The target's LVLH frame as rows (x radial, y along-track, z orbit normal), CasADi."""
    xh = rt / ca.norm_2(rt)
    h = ca.cross(rt, vt)
    zh = h / ca.norm_2(h)
    yh = ca.cross(zh, xh)
    return ca.horzcat(xh, yh, zh).T


# ---------------------------------------------------------------------------------------------
# the shared transcription
# ---------------------------------------------------------------------------------------------

class _NLP:
    """What `_transcribe` builds: the Opti, node states X (nx, N+1), the ECI control U (3, N)
    (an expression), the control on the bound's axes W (3, N), the split parts Wp, Wm (or None),
    the final time (a variable when free, else a float), the interval lengths h_k, the node
    times' fractions of T, and the integrated running cost per interval (or None)."""

    def __init__(self, **kw):
        self.__dict__.update(kw)


def _transcribe(N: int, x0, *, T: float | None = None, substeps: int = 2, f_max: float | None = F_MAX,
                reading: str = "inertial", split: bool = False, running=None, grid=None,
                altitude: bool = True) -> _NLP:
    """Two-body multiple shooting from x0 (12 or 18 entries, ECI m and m/s).

    T None: free final time (a variable, 1 s to 1e4 s). ``grid``: node fractions of T (N+1,
    from 0 to 1), uniform by default. ``reading`` "inertial" or "lvlh" (see the module
    docstring); f_max None: no thrust bound. ``split``: the L1 split W = Wp - Wm, 0 <= Wp, Wm
    (<= f_max). ``running(x, u) -> scalar``: a running cost integrated by the shooting RK4 (its
    per-interval values in ``nlp.L``). ``altitude``: the 200-1000 km node bounds on ||r_c||."""
    import casadi as ca

    mu = gm_earth()
    x0 = np.asarray(x0, float)
    nx = x0.size
    s = np.linspace(0.0, 1.0, N + 1) if grid is None else np.asarray(grid, float)
    assert s.shape == (N + 1,) and abs(s[0]) < 1e-15 and abs(s[-1] - 1.0) < 1e-15
    opti = ca.Opti()
    X = opti.variable(nx, N + 1)
    if T is None:
        Tv = opti.variable()
        opti.subject_to(opti.bounded(1.0, Tv, 1e4))
    else:
        Tv = float(T)
    if split:
        Wp, Wm = opti.variable(3, N), opti.variable(3, N)
        W = Wp - Wm
        opti.subject_to(ca.vec(Wp) >= 0)
        opti.subject_to(ca.vec(Wm) >= 0)
        if f_max is not None:
            opti.subject_to(ca.vec(Wp) <= f_max)
            opti.subject_to(ca.vec(Wm) <= f_max)
    else:
        Wp = Wm = None
        W = opti.variable(3, N)
    if f_max is not None:
        opti.subject_to(opti.bounded(-f_max, ca.vec(W), f_max))
    # the shooting map and the LVLH rotation as SX functions (called from the MX problem)
    xs, us, hs = ca.SX.sym("x", nx), ca.SX.sym("u", 3), ca.SX.sym("h")
    if running is None:
        zf = rk4(lambda x, u: _f(x, u, mu, ca), xs, us, hs / substeps, substeps)
    else:
        zf = rk4(lambda z, u: ca.vertcat(_f(z[:nx], u, mu, ca), running(z[:nx], u)), ca.vertcat(xs, 0), us,
                 hs / substeps, substeps)
    F = ca.Function("shoot", [xs, us, hs], [zf])
    if reading == "inertial":
        U = W
    elif reading == "lvlh":
        ws = ca.SX.sym("w", 3)
        rot = ca.Function("lvlh_to_eci", [xs[0:12], ws], [_lvlh_rows(xs[6:9], xs[9:12], ca).T @ ws])
        U = ca.horzcat(*[rot(X[0:12, k], W[:, k]) for k in range(N)])
    else:
        raise ValueError(reading)
    opti.subject_to(X[:, 0] == x0)
    h = [Tv * float(s[k + 1] - s[k]) for k in range(N)]
    L = []
    for k in range(N):
        z = F(X[:, k], U[:, k], h[k])
        opti.subject_to(X[:, k + 1] == z[:nx])
        if running is not None:
            L.append(z[nx])
    if altitude:
        re = r_earth()
        rc2 = ca.sum1(X[0:3, 1:] ** 2)  # node 0 is fixed
        opti.subject_to(opti.bounded((re + ALT_MIN) ** 2, ca.vec(rc2), (re + ALT_MAX) ** 2))
    return _NLP(opti=opti, X=X, U=U, W=W, Wp=Wp, Wm=Wm, T=Tv, h=h, s=s, L=L or None, N=N, nx=nx, mu=mu,
                x0=x0, reading=reading, f_max=f_max)


def _guess(nlp: _NLP, T_guess: float, rel=None, u=None):
    """Initial guess: every body coasting over T_guess; ``rel(t) -> (dr, dv)`` (arrays (n,3))
    replaces the chaser by target + rel; ``u`` (N, 3) the ECI control guess (split into parts)."""
    t = T_guess * nlp.s
    xg = _coast(nlp.x0, t, nlp.mu)
    if rel is not None:
        dr, dv = rel(t)
        xg[:, 0:3] = xg[:, 6:9] + dr
        xg[:, 3:6] = xg[:, 9:12] + dv
    nlp.opti.set_initial(nlp.X, xg.T)
    if not isinstance(nlp.T, float):
        nlp.opti.set_initial(nlp.T, T_guess)
    ug = np.zeros((nlp.N, 3)) if u is None else np.asarray(u, float)
    if nlp.reading == "lvlh":  # the guess on the bound's axes
        from apogen.harness.check.reference import lvlh

        ug = np.array([lvlh(xg[k, 6:9], xg[k, 9:12])[0] @ ug[k] for k in range(nlp.N)])
    if nlp.f_max is not None:
        ug = np.clip(ug, -nlp.f_max, nlp.f_max)
    if nlp.Wp is not None:
        nlp.opti.set_initial(nlp.Wp, np.maximum(ug, 0).T)
        nlp.opti.set_initial(nlp.Wm, np.maximum(-ug, 0).T)
    else:
        nlp.opti.set_initial(nlp.W, ug.T)


def _solve(nlp: _NLP, name: str, reading: str, cost_units: str, max_iter: int = 3000) -> Solution:
    """IPOPT on the built NLP (the cost already set); a failed solve returns its last iterate
    with IPOPT's status rather than raising."""
    opti = nlp.opti
    opts = dict(IPOPT_OPTIONS)
    opts["max_iter"] = max_iter
    opti.solver("ipopt", {"print_time": False}, opts)
    t0 = time.perf_counter()
    try:
        sol = opti.solve()
        val = sol.value
        status = str(sol.stats()["return_status"])
    except RuntimeError:
        val = opti.debug.value
        status = str(opti.stats()["return_status"])
    dt = time.perf_counter() - t0
    T = float(val(nlp.T)) if not isinstance(nlp.T, float) else nlp.T
    x = np.array(val(nlp.X)).T
    u = np.array(val(nlp.U)).reshape(3, nlp.N).T
    out = Solution(name, reading, T * nlp.s, x, u, float(val(opti.f)), cost_units, status, dt, nlp.N)
    re = r_earth()
    alt = np.linalg.norm(x[:, 0:3], axis=1) - re
    out.extra.update(alt_min_km=float(alt.min() / 1e3), alt_max_km=float(alt.max() / 1e3),
                     altitude_active=bool(alt.min() <= ALT_MIN + 1.0 or alt.max() >= ALT_MAX - 1.0),
                     iterations=int(opti.stats().get("iter_count", -1)))
    return out


def _rendezvous(nlp: _NLP):
    nlp.opti.subject_to(nlp.X[0:6, nlp.N] == nlp.X[6:12, nlp.N])  # zero relative position and velocity


def _l1(nlp: _NLP):
    import casadi as ca

    return sum(nlp.h[k] * ca.sum1(nlp.Wp[:, k] + nlp.Wm[:, k]) for k in range(nlp.N))


# ---------------------------------------------------------------------------------------------
# the problems
# ---------------------------------------------------------------------------------------------

def min_time(N: int = 40, substeps: int = 2, f_max: float = F_MAX, T_guess: float = 60.0,
             reading: str = "inertial") -> Solution:
    """Section 4.3.1: minimum time to zero relative position and velocity, |f_i| <= f_max
    (m/s^2) on the ``reading``'s axes, free final time (a decision variable, uniform grid),
    guess: both coasting over T_guess s, no thrust. Value: T in s. Only the axis that sets T is
    bang-bang (inertial: x, the largest offset); the other axes have slack and their controls are
    not unique."""
    nlp = _transcribe(N, np.concatenate([CHASER0, TARGET0]), substeps=substeps, f_max=f_max, reading=reading)
    _rendezvous(nlp)
    nlp.opti.minimize(nlp.T)
    _guess(nlp, T_guess)
    return _solve(nlp, "rendezvous_min_time", reading, "s")


def _straight(d0, T, dv0=None):
    """A straight-line relative path from d0 (m) to 0 over T (s): a relative-guess callable."""
    d0 = np.asarray(d0, float)

    def rel(t):
        s = (t / T)[:, None]
        return d0 * (1 - s), np.repeat(-d0[None, :] / T, t.size, axis=0)

    return rel


def min_effort(N: int = 100, T: float = 500.0, reading: str = "inertial", substeps: int = 2,
               f_max: float = F_MAX, grid="ends") -> Solution:
    """Section 4.3.2: fixed time T (s), minimum int ||u||_1 dt (m/s; the 1-norm of the
    components on the ``reading``'s axes), |f_i| <= f_max, zero final relative state. Split
    variables u = u+ - u-, 0 <= u+- <= f_max make it a smooth NLP. Guess: the straight line with
    short burns at both ends. ``grid``: node fractions of T, or "ends" (`ends_grid`, first and
    last intervals 0.5 s at T = 500 s; the uniform grid smears the 1.2 s burns over a whole
    interval and converges only as O(1/N)). ``extra["structure"]`` counts, per axis, the intervals at the bound,
    off (|u| < 1e-3 f_max) and in between."""
    if isinstance(grid, str):
        grid = ends_grid(N) if grid == "ends" else None
    nlp = _transcribe(N, np.concatenate([CHASER0, TARGET0]), T=T, substeps=substeps, f_max=f_max,
                      reading=reading, split=True, grid=grid)
    _rendezvous(nlp)
    nlp.opti.minimize(_l1(nlp))
    d0 = CHASER0[:3] - TARGET0[:3]
    ug = np.zeros((N, 3))
    ug[0] = -d0 / T / nlp.h[0]
    ug[-1] = d0 / T / nlp.h[-1]
    _guess(nlp, T, _straight(d0, T), ug)
    sol = _solve(nlp, "rendezvous_min_effort", reading, "m/s")
    sol.extra["structure"] = structure(sol, f_max, reading)
    return sol


def structure(sol: Solution, f_max: float = F_MAX, reading: str | None = None) -> dict:
    """Bang-off-bang check of an L1 solution: per axis of the bound, the intervals at the bound
    (within 1e-3 f_max), off (|u| < 1e-3 f_max) and in between, and the burn impulse (m/s) on
    the first and last intervals' contiguous burns."""
    w = _on_axes(sol, reading or sol.reading)
    tol = 1e-3 * f_max
    a = np.abs(w)
    at = a >= f_max - tol
    off = a <= tol
    return {"at_bound": at.sum(axis=0).tolist(), "off": off.sum(axis=0).tolist(),
            "between": (~at & ~off).sum(axis=0).tolist(), "N": sol.N,
            "fraction_bang_or_off": float((at | off).mean())}


def _on_axes(sol: Solution, reading: str) -> np.ndarray:
    """The control on the bound's axes (N, 3): ECI, or the target's LVLH at each node."""
    if reading != "lvlh":
        return sol.u
    from apogen.harness.check.reference import lvlh

    return np.array([lvlh(sol.x[k, 6:9], sol.x[k, 9:12])[0] @ sol.u[k] for k in range(sol.N)])


#: the unit systems of the LQ weights: (length m, time s) per unit
def lq_units(units: str) -> tuple[float, float]:
    """(L, tau): one length unit in m and one time unit in s. "km": km, km/s, km/s^2 and s (as
    the text's figures print them); "m": m and s (identical optimum: with consistent length units
    the cost only scales by L^2); "canonical": DU = R_E (brahe), TU = sqrt(DU^3/GM) = 806.8 s."""
    if units == "km":
        return 1e3, 1.0
    if units == "m":
        return 1.0, 1.0
    if units == "canonical":
        du = r_earth()
        return du, float(np.sqrt(du ** 3 / gm_earth()))
    raise ValueError(units)


def lq(N: int = 100, T: float = 500.0, bounded: bool = True, units: str = "canonical", substeps: int = 2,
       grid=None, f_max: float = F_MAX) -> Solution:
    """Section 4.3.3: J = 1/2 x(tf)' Sf x(tf) + 1/2 int (x'Qx + u'Ru) dt, tf = T (s), free
    final state, Sf = Q = diag(1e4 I, 1e2 I), R = 0.1 I.

    x is the inertial difference [r_c - r_t; v_c - v_t] (ECI; not the LVLH relative state) and
    u the chaser's ECI thrust acceleration, both in the ``units`` of `lq_units` (time too: the
    integral is over t / tau). ``bounded``: |f_i| <= f_max on the inertial axes, else no bound.
    ``grid``: node fractions of T, or "graded" (geometric, first interval 2e-6 T: the km and m
    readings have closed-loop time constants of 0.03 s to 0.1 s, which a uniform grid over 500 s
    cannot resolve). Value: J (dimensionless in those units)."""
    import casadi as ca

    Lu, tau = lq_units(units)
    Q = ca.DM(LQ_Q)
    Rm = ca.DM(LQ_R)
    Sq = np.diag([1 / Lu] * 3 + [tau / Lu] * 3)  # SI -> units
    S = ca.DM(Sq)
    ucon = tau ** 2 / Lu

    def running(x, u):
        e = S @ (x[0:6] - x[6:12])
        w = ucon * u
        return 0.5 * (e.T @ Q @ e + w.T @ Rm @ w) / tau  # d/dt in s of the integral over t/tau

    if isinstance(grid, str):
        grid = graded_grid(N) if grid == "graded" else None
    nlp = _transcribe(N, np.concatenate([CHASER0, TARGET0]), T=T, substeps=substeps,
                      f_max=f_max if bounded else None, running=running, grid=grid)
    ef = S @ (nlp.X[0:6, N] - nlp.X[6:12, N])
    nlp.opti.minimize(0.5 * ef.T @ ca.DM(LQ_SF) @ ef + sum(nlp.L))
    _guess(nlp, T)
    sol = _solve(nlp, "rendezvous_lq", f"{'bounded' if bounded else 'unbounded'} {units}", "- (" + units + " units)")
    sol.extra.update(units=units, bounded=bounded, u_peak_m_s2=float(np.abs(sol.u).max()),
                     dv_peak_m_s=float(np.abs(sol.x[:, 3:6] - sol.x[:, 9:12]).max()),
                     final_rel_m=float(np.linalg.norm(sol.x[-1, 0:3] - sol.x[-1, 6:9])))
    return sol


def graded_grid(N: int, first: float = 2e-6) -> np.ndarray:
    """Node fractions of T, geometric: the first interval ``first`` of T, each next one longer
    by the ratio that sums the N intervals to 1."""
    from scipy.optimize import brentq

    q = brentq(lambda q: first * (q ** N - 1) / (q - 1) - 1.0, 1.0 + 1e-9, 2.0)
    h = first * q ** np.arange(N)
    s = np.concatenate([[0.0], np.cumsum(h)])
    s[-1] = 1.0
    return s


def ends_grid(N: int, first: float = 1e-3, cap: float | None = None) -> np.ndarray:
    """Node fractions of T graded geometrically towards both ends (the first and last intervals
    ``first`` of T, mirrored; N even), every interval at most ``cap`` of T (None: no cap; the
    obstacle problem caps at 1.5/N to resolve its mid-course keep-out): where the L1 problems burn."""
    from scipy.optimize import brentq

    assert N % 2 == 0
    n = N // 2
    cap = np.inf if cap is None else float(cap)
    assert n * cap > 0.5

    def total(q):
        return np.minimum(first * q ** np.arange(n), cap).sum() - 0.5

    q = brentq(total, 1.0 + 1e-12, 10.0)
    hh = np.minimum(first * q ** np.arange(n), cap)
    hh *= 0.5 / hh.sum()
    half = np.concatenate([[0.0], np.cumsum(hh)])
    out = np.concatenate([half, 1.0 - half[-2::-1]])
    out[0], out[-1] = 0.0, 1.0
    return out


def obstacle_start(T: float = 500.0, kind: str = "straight", amp: float = 200.0, seed: int = 0):
    """One multistart guess of the obstacle problem: (relative path callable, ECI control (N,3)
    maker). ``kind``: "straight" (through the obstacle, perturbed by ``seed``), or a detour of
    ``amp`` m at mid-course along +e1, -e1, +e2, -e2 (e1 the target's orbit normal made
    perpendicular to the chaser-target line, e2 = line x e1), or "random" (a random direction
    perpendicular to the line, amplitude 100 to 300 m)."""
    d0 = CHASER0[:3] - TARGET0[:3]
    ln = d0 / np.linalg.norm(d0)
    hn = np.cross(TARGET0[:3], TARGET0[3:])
    e1 = hn - (hn @ ln) * ln
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(ln, e1)
    rng = np.random.default_rng(seed)
    dirs = {"+e1": e1, "-e1": -e1, "+e2": e2, "-e2": -e2}
    if kind == "straight":
        b = rng.normal(0.0, 5.0, 3)
    elif kind == "random":
        a = rng.uniform(0, 2 * np.pi)
        b = (np.cos(a) * e1 + np.sin(a) * e2) * rng.uniform(100.0, 300.0)
    else:
        b = dirs[kind] * amp

    def rel(t):
        s = (t / T)[:, None]
        bump = np.sin(np.pi * s) * b
        dbump = np.pi / T * np.cos(np.pi * s) * b
        return d0 * (1 - s) + bump, -d0[None, :] / T + dbump

    return rel


def obstacle(N: int = 100, T: float = 500.0, starts: int = 6, seed: int = 0, substeps: int = 2,
             f_max: float = F_MAX, keep: float = R_KEEP, reading: str = "inertial", fine_dt: float = 0.1,
             grid="ends", kinds=None, progress=None) -> Solution:
    """Section 4.3.4: the fixed-time (T s) minimum int ||u||_1 dt (m/s) of `min_effort` with
    ||r_c - r_o|| >= keep (m) at every node, the obstacle coasting from `OBSTACLE0` (it sits
    0.4 m from the chaser-target midpoint, so the straight line crosses it).

    Multistart: ``starts`` initial guesses, in order "straight" (perturbed by ``seed``), detours
    +e1, -e1, +e2, -e2 (see `obstacle_start`), then "random" ones (seeds seed+1, ...). Returns
    the best converged local minimum; ``extra["multistart"]`` gives every start's value and status,
    the converged count and min/median/max of the converged values, ``extra["clearance_m"]`` the
    minimum chaser-obstacle distance of the DOP853 re-propagation on a ``fine_dt`` (s) grid, and
    ``extra["node_clearance_m"]`` the minimum over the nodes."""
    import casadi as ca

    if kinds is None:
        kinds = ["straight", "+e1", "-e1", "+e2", "-e2"]
        kinds = (kinds + ["random"] * max(0, starts - len(kinds)))[:starts]
    if isinstance(grid, str):
        grid = ends_grid(N, cap=1.5 / N) if grid == "ends" else None
    runs, best = [], None
    for i, kind in enumerate(kinds):
        nlp = _transcribe(N, np.concatenate([CHASER0, TARGET0, OBSTACLE0]), T=T, substeps=substeps, f_max=f_max,
                          reading=reading, split=True, grid=grid)
        _rendezvous(nlp)
        d = nlp.X[0:3, 1:] - nlp.X[12:15, 1:]
        nlp.opti.subject_to(ca.vec(ca.sum1(d ** 2)) >= keep ** 2)
        nlp.opti.minimize(_l1(nlp))
        rel = obstacle_start(T, kind, seed=seed + i)
        t = T * nlp.s
        dr, _ = rel(t)
        acc = np.gradient(np.gradient(dr, t, axis=0), t, axis=0)
        _guess(nlp, T, rel, 0.5 * (acc[:-1] + acc[1:]))
        sol = _solve(nlp, "rendezvous_obstacle", reading, "m/s")
        nodes = float(np.linalg.norm(sol.x[:, 0:3] - sol.x[:, 12:15], axis=1).min())
        runs.append({"start": kind, "value": sol.value, "status": sol.status, "solve_s": sol.solve_s,
                     "node_clearance_m": nodes})
        if progress:
            progress(f"obstacle N={N} start {i + 1}/{len(kinds)} ({kind}): {sol.value:.4f} m/s {sol.status}")
        if sol.ok and (best is None or sol.value < best.value):
            best = sol
    conv = sorted(r["value"] for r in runs if r["status"] in _OK)
    if best is None:
        best = sol
    best.extra["multistart"] = {"starts": len(runs), "converged": len(conv), "runs": runs,
                                "min": conv[0] if conv else None, "median": float(np.median(conv)) if conv else None,
                                "max": conv[-1] if conv else None,
                                "distinct_minima": _distinct(conv)}
    best.extra["node_clearance_m"] = float(np.linalg.norm(best.x[:, 0:3] - best.x[:, 12:15], axis=1).min())
    best.extra["clearance_m"] = clearance(best, fine_dt)
    best.extra["structure"] = structure(best, f_max, reading)
    return best


def _distinct(vals, rtol=1e-4):
    out = []
    for v in vals:
        if not out or abs(v - out[-1]) > rtol * abs(v):
            out.append(v)
    return out


# ---------------------------------------------------------------------------------------------
# re-propagation
# ---------------------------------------------------------------------------------------------

def fly(sol: Solution, dt: float | None = None):
    """The solution's piecewise-constant ECI control flown through DOP853 (rtol 1e-13, atol 1e-8
    m) from its initial state, every body two-body. Returns (t, x): the nodes' times and states, or
    with ``dt`` (s) every interval sampled at least every dt (dense output)."""
    from scipy.integrate import solve_ivp

    mu = gm_earth()
    x = np.array(sol.x[0], float)
    ts, xs = [sol.t[:1]], [x[None, :]]
    for k in range(sol.N):
        a, b = sol.t[k], sol.t[k + 1]
        te = None if dt is None else np.linspace(a, b, max(2, int(np.ceil((b - a) / dt)) + 1))[1:]
        r = solve_ivp(lambda _, y, u=sol.u[k]: _two_body(y, mu, u), (a, b), x, method="DOP853",
                      rtol=1e-13, atol=1e-8, t_eval=te)
        x = r.y[:, -1]
        ts.append(r.t[-1:] if te is None else r.t)
        xs.append(r.y[:, -1:].T if te is None else r.y.T)
    return np.concatenate(ts), np.vstack(xs)


def repropagate(sol: Solution) -> dict:
    """The terminal miss of the control flown through DOP853: {"position_m": ||r_c - r_t||,
    "velocity_m_s": ||v_c - v_t||} at the final time (for LQ the final state is free: this is
    then the re-propagated final relative state, to be compared with the transcription's,
    ``extra``'s ``final_rel_m``; see `miss`)."""
    _, x = fly(sol)
    xf = x[-1]
    return {"position_m": float(np.linalg.norm(xf[0:3] - xf[6:9])),
            "velocity_m_s": float(np.linalg.norm(xf[3:6] - xf[9:12]))}


def miss(sol: Solution) -> dict:
    """The miss the report quotes: for the rendezvous problems `repropagate`'s terminal miss;
    for LQ (free final state) the distance between the re-propagated and the transcription's
    final relative state, {"position_m", "velocity_m_s"}."""
    if sol.name != "rendezvous_lq":
        return repropagate(sol)
    _, x = fly(sol)
    e = (x[-1, 0:6] - x[-1, 6:12]) - (sol.x[-1, 0:6] - sol.x[-1, 6:12])
    return {"position_m": float(np.linalg.norm(e[:3])), "velocity_m_s": float(np.linalg.norm(e[3:]))}


def clearance(sol: Solution, dt: float = 0.1) -> float:
    """Minimum chaser-obstacle distance (m) of the DOP853 flight sampled every ``dt`` s."""
    _, x = fly(sol, dt)
    return float(np.linalg.norm(x[:, 0:3] - x[:, 12:15], axis=1).min())


# ---------------------------------------------------------------------------------------------
# the LVLH offset of the text
# ---------------------------------------------------------------------------------------------

def lvlh_offset() -> dict:
    """What the Table 4-1 inertial states place in the target's LVLH frame (x radial, y
    along-track, z orbit normal; `harness.sim.relative.relative_lvlh`), against the text's
    r(t0) = [500, -500, 500] m "with zero relative velocity". The inertial velocities are equal,
    so the velocity seen in the rotating frame is -omega x r, about 0.8 m/s, not zero. Also the
    ECI state the text's statement would give (stated offset, zero rotating-frame velocity)."""
    from apogen.harness.sim.relative import lvlh_to_eci, relative_lvlh
    from apogen.harness.check.reference import lvlh

    r, v = relative_lvlh(TARGET0, CHASER0)
    _, w = lvlh(TARGET0[:3], TARGET0[3:])
    rc, vc = lvlh_to_eci(TARGET0, STATED_LVLH_R, np.zeros(3))
    alt = np.linalg.norm(TARGET0[:3]) - r_earth()
    vcirc = np.sqrt(gm_earth() / np.linalg.norm(TARGET0[:3]))
    return {"r_lvlh_m": r.tolist(), "v_lvlh_m_s": v.tolist(), "range_m": float(np.linalg.norm(r)),
            "stated_r_m": STATED_LVLH_R.tolist(), "stated_range_m": float(np.linalg.norm(STATED_LVLH_R)),
            "r_minus_stated_m": (r - STATED_LVLH_R).tolist(),
            "dr_eci_m": (CHASER0[:3] - TARGET0[:3]).tolist(), "dv_eci_m_s": (CHASER0[3:] - TARGET0[3:]).tolist(),
            "omega_rad_s": float(w[2]), "target_alt_km": float(alt / 1e3),
            "target_speed_minus_circular_m_s": float(np.linalg.norm(TARGET0[3:]) - vcirc),
            "stated_chaser_eci_m": rc.tolist(), "stated_chaser_eci_m_s": vc.tolist()}


# ---------------------------------------------------------------------------------------------
# refinement and the report's problems
# ---------------------------------------------------------------------------------------------

def refine(solve, grids, progress=None, label="") -> tuple[list, list]:
    """``solve(N) -> Solution`` on every N of ``grids``; returns ([Refinement], [Solution]). The
    Refinement's miss is the position miss of `miss` (m)."""
    rows, sols = [], []
    for N in grids:
        s = solve(N)
        m = miss(s)
        rows.append(Refinement(N, s.value, s.status, s.solve_s, m["position_m"]))
        sols.append(s)
        if progress:
            progress(f"{label} N={N}: {s.value:.6g} {s.units} {s.status} {s.solve_s:.2f} s, miss {m['position_m']:.2e} m")
    return rows, sols


def problems(quick: bool = False, progress=None) -> dict:
    """The four section 4.3 problems as `common.Problem`, keys rendezvous_min_time,
    rendezvous_min_effort, rendezvous_lq, rendezvous_obstacle. The quoted solution is the finest
    grid of the reading the dissertation supports (thrust bound on the inertial axes; LQ weights
    in canonical units, which Figure 4-4's magnitudes support); ``variants`` holds every reading
    on that grid. The obstacle's multistart runs on the middle grid (``extra["multistart"]``);
    the other grids start from its best guess. quick: coarse grids (seconds in all)."""
    say = progress or (lambda _: None)
    out = {}

    # minimum time
    g = [12] if quick else [25, 50, 100, 200]
    rows, sols = refine(lambda N: min_time(N=N), g, say, "min time inertial")
    q = sols[-1]
    lv = min_time(N=g[-1], reading="lvlh")
    say(f"min time lvlh N={g[-1]}: {lv.value:.4f} s {lv.status}")
    out["rendezvous_min_time"] = Problem(
        "rendezvous_min_time", q, DISSERTATION["rendezvous_min_time"],
        {"inertial": q.value, "lvlh": lv.value}, rows, repropagate(q),
        notes=("Thrust bound per inertial axis (quoted; 49.86 s supports it) vs per target-LVLH axis. Bang-bang on "
               "the inertial x axis (largest inertial offset, 619.9 m; the y, z controls are not unique). "
               "Altitude constraint (200-1000 km) imposed at the nodes, inactive."),
        extra={"lvlh_offset": lvlh_offset(), "altitude_km": [q.extra["alt_min_km"], q.extra["alt_max_km"]],
               "altitude_active": q.extra["altitude_active"],
               "lvlh_status": lv.status, "lvlh_solve_s": lv.solve_s})

    # minimum effort
    g = [20] if quick else [24, 50, 100, 200]
    rows, sols = refine(lambda N: min_effort(N=N), g, say, "min effort inertial")
    q = sols[-1]
    lv = min_effort(N=g[-1], reading="lvlh")
    say(f"min effort lvlh N={g[-1]}: {lv.value:.4f} m/s {lv.status}")
    coarse = min_effort(N=10, grid=None)
    say(f"min effort inertial uniform N=10: {coarse.value:.4f} m/s {coarse.status}")
    out["rendezvous_min_effort"] = Problem(
        "rendezvous_min_effort", q, DISSERTATION["rendezvous_min_effort"],
        {"inertial": q.value, "lvlh": lv.value, "inertial, uniform N=10 (under-resolved)": coarse.value},
        rows, repropagate(q),
        notes=("Fixed 500 s, min int ||u||_1 on the bound's axes; grid graded to 0.5 s at both ends; bang-off-bang "
               "per axis (1.2 s burns at both ends). Neither reading gives 6.61 m/s on a resolved grid."),
        extra={"structure": q.extra["structure"], "structure_lvlh": lv.extra["structure"],
               "altitude_km": [q.extra["alt_min_km"], q.extra["alt_max_km"]],
               "altitude_active": q.extra["altitude_active"], "lvlh_status": lv.status})

    # LQ
    g = [20] if quick else [50, 100, 200]
    rows, sols = refine(lambda N: lq(N=N, bounded=True, units="canonical"), g, say, "LQ bounded canonical")
    q = sols[-1]
    variants = {"bounded canonical": q.value}
    more = {"bounded canonical": {"u_peak_m_s2": q.extra["u_peak_m_s2"], "dv_peak_m_s": q.extra["dv_peak_m_s"],
                                  "status": q.status, "final_rel_m": q.extra["final_rel_m"]}}
    for key, kw in (("unbounded canonical", dict(bounded=False, units="canonical")),
                    ("bounded km", dict(bounded=True, units="km")),
                    ("unbounded km", dict(bounded=False, units="km", grid="graded"))):
        s = lq(N=g[-1], **kw)
        say(f"LQ {key} N={g[-1]}: {s.value:.6g} {s.status}")
        variants[key] = s.value
        more[key] = {"u_peak_m_s2": s.extra["u_peak_m_s2"], "dv_peak_m_s": s.extra["dv_peak_m_s"],
                     "status": s.status, "final_rel_m": s.extra["final_rel_m"], "value": s.value,
                     "miss": miss(s)}
    out["rendezvous_lq"] = Problem(
        "rendezvous_lq", q, None, variants, rows, miss(q),
        notes=("x = inertial difference [r_c - r_t; v_c - v_t]. Weights in canonical units (DU = R_E, TU = 806.8 s; "
               "quoted: Figure 4-4's peak control ~2e-4 km/s^2 and relative velocity ~5e-3 km/s match) or in km, km/s, "
               "km/s^2, s (the bound saturates, 25 m/s relative speed; unbounded: 0.03-0.1 s time constants). "
               "Miss: re-propagated vs transcribed final relative state."),
        extra={"lq_readings": more})

    # obstacle
    Nms, K = (20, 2) if quick else (100, 6)
    ms_sol = obstacle(N=Nms, starts=K, progress=say)
    best_kind = min((r for r in ms_sol.extra["multistart"]["runs"] if r["status"] in _OK),
                    key=lambda r: r["value"], default={"start": "straight"})["start"]
    g = [Nms] if quick else [50, 100, 200]
    rows, sols = [], []
    for N in g:
        s = ms_sol if N == Nms else obstacle(N=N, kinds=[best_kind])
        m = repropagate(s)
        rows.append(Refinement(N, s.value, s.status, s.solve_s, m["position_m"]))
        sols.append(s)
        say(f"obstacle N={N}: {s.value:.5f} m/s {s.status} clearance {s.extra['clearance_m']:.3f} m")
    q = sols[-1]
    out["rendezvous_obstacle"] = Problem(
        "rendezvous_obstacle", q, None, {"inertial (multistart best)": q.value}, rows, repropagate(q),
        notes=(f"Keep-out 100 m at the nodes; clearance_m from the DOP853 flight every 0.1 s. Multistart ({K} starts) "
               f"on N={Nms}; the other grids start from its best ({best_kind})."),
        extra={"clearance_m": q.extra["clearance_m"], "node_clearance_m": q.extra["node_clearance_m"],
               "multistart": dict(ms_sol.extra["multistart"], N=Nms), "structure": q.extra["structure"],
               "clearance_by_grid": {str(r.N): s.extra["clearance_m"] for r, s in zip(rows, sols)}})
    return out
