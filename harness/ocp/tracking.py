"""The chapter 4 optimal solutions flown in the high-fidelity plant (dissertation sections 8.2.1 to
8.2.4 and 8.2.7): "trajectory tracking" and "force tracking", with and without disturbances.

What is flown
-------------
A rendezvous solution (``t`` (N+1,) s; ``x`` (N+1, 12) = [r_c v_c r_t v_t] ECI, m and m/s, 18
columns with the obstacle's [r_o v_o]; ``u`` (N, 3) the chaser's thrust acceleration, ECI, m/s^2,
constant on each interval) and a slew solution (``x`` (M+1, 7) = [eps1 eps2 eps3 eta w1 w2 w3],
q ECI -> body scalar last, w body rad/s; ``u`` (M, 3) body torque, N m), in the ``Plant`` of
``apogen.harness.sim.plant_model``: Table 8-3 target (uncontrolled, q_t = [0 0 0 1]), Table 8-4
chaser (thrusters and wheels, modelled or ideal), started from the solution's own initial
states (they equal Tables 8-3/8-4 to the printed digits; the slew starts at q_c(t0) = [1 0 0 0]),
``PlantConfig()`` (every disturbance) or ``PlantConfig.undisturbed()`` (two-body gravity only,
the model the solutions were planned on). Navigation is truth. The run lasts the rendezvous'
duration (T* ~ 50 s for minimum time, 500 s for the fixed-time problems). Commands are issued
every ``dt`` = 1 s (as the other chapter 8.2 runs; the PID's discrete loop is stable at 1 s, see
below), thrust held in body axes over the period.

Trajectory tracking (``mode="trajectory"``)
-------------------------------------------
* Position reference: ``scipy.interpolate.CubicSpline`` through the node positions of the chaser
  (ECI), clamped at both ends with the solution's own node velocities (so the reference starts
  with the chaser's velocity; the dissertation does not say which end conditions it used). The
  reference is the *inertial* two-body path: the disturbances that move the target off its
  two-body orbit are not in it, which is what the dissertation's "secular disturbing effects"
  are (about 1 km over 500 s from J2 alone).
* The PID of section 8.2, ``f = kp e_d + ki int e_d dt + kd de_d/dt`` with ``e_d = r* - r_c``,
  kp = 0.6, ki = 0.06, kd = 1.5, read **per unit mass** (f is an acceleration in m/s^2 and the
  thrusters are commanded ``m f`` in N): this is what makes the text's "tracked within 5 m"
  possible. Computed: with that reading the error loop ``s^3 + kd s^2 + kp s + ki`` has poles
  -0.917, -0.431, -0.152 1/s and a 1 m/s^2 step of the reference acceleration (a bang-bang
  switch is 2 m/s^2) peaks at 1.36 m of error per axis; read as forces on the 100 kg chaser the
  gains give accelerations 0.006, 0.0006, 0.015, whose loop is unstable (kp kd < ki: poles
  +0.025 +- 0.093j) and would lag by kilometres. The derivative term uses the exact relative rate
  ``v_c - dr*/dt`` (navigation = truth, the spline's derivative); the integral is the rectangle
  sum of e at the command instants (``I_k = I_(k-1) + e_k dt``, used at once). Discrete loop at
  dt = 1 s: spectral radius 0.874 (stable; continuous equivalent exp(-0.152) = 0.859); no
  feed-forward of u* (the text's law has none). Its worst-case (L1) gain from the reference's
  acceleration to the error is 2.7 m per m/s^2 per axis (sampled at 1 s and continuous alike),
  so a bang-bang reference at 1 m/s^2 per axis is tracked within sqrt(3) x 2.7 = 4.7 m; the
  distance to the optimal path between nodes also holds the cubic spline's own interpolation
  error of the nodes (a few tenths of a metre at h = 2.5 s around a bang-bang switch).
* Attitude: the eigenaxis law of section 8.2 continuously inside the derivative (as the plant's
  fixed-reference hold) with a moving reference ``q*(t)``: a ``CubicSpline`` of the node
  quaternions (signs made continuous first), renormalised; after the slew's end the final node
  attitude is held. The law is the text's literally, ``tau = -k J eps_e - c J w + w x J w`` with
  k = 9.54, c = 5.5, the damping on the *absolute* rate (so a moving reference is followed with
  a lag: about c/(k/2) = 1.15 s times the reference rate, 5 deg at the minimum-time slew's peak
  rate, cf. the text's "within 10 deg"). eps_e is the vector part of the error of the body from
  the reference, C_e = C(q) C(q*)^T, i.e. ``q (x) q*^-1`` in the product of (2-8) whose matrix is
  C(q1 (x) q2) = C(q1) C(q2): the order printed in section 8.2, ``q* (x) q^-1``, is its inverse,
  whose eps_e has the other sign and would make -k J eps_e push away from the reference (the
  plant's hold uses the same order as here). ``rate_error=True`` flies the variant
  ``-c J (w - C_e w*)`` with w* the spline of the node rates.

Force tracking (``mode="force"``)
---------------------------------
The optimal force ``m u*`` (ECI) and the optimal torque ``tau*`` (body) fed forward, no feedback.
The interpolant is ``scipy.interpolate.PchipInterpolator``. Knots (``knots``): ``"ends"``
(default) puts a knot at both ends of every interval (each interior node as two knots
``t_k -+ delta``, delta = 1e-9 T), carrying the interval's value: PCHIP is then the
transcription's own piecewise-constant control, each switch a monotone ramp of width 2 delta
(shape preserving: it never leaves the bound). ``"mid"`` puts the knots at the interval
midpoints (plus both ends of the horizon), the closest analogue of the dissertation's PCHIP
through collocation-point values: every switch is smeared over one interval, a point-symmetric
S that keeps the impulse and first moment of the interval pair but moves the path in between
by up to ~0.1 Delta_u h^2 (the "interpolation" inaccuracy of section 8.2.4). The command of a
period is the **mean** of the interpolant over the period (its exact antiderivative), so each
period delivers the planned impulse; sampling at the command instant would add a dt/2 lag.
The ECI force is rotated into body axes with the true attitude at the command and then held in
body axes (``ff_frame="command"``): while the body slews at w the delivered force turns by
w dt/2 on average, which on the minimum-time plan (|w| up to 0.16 rad/s, thrust at the bound)
alone puts the undisturbed flight 26 m off the target;
``ff_frame="mid"`` rotates with the attitude predicted at mid-period, exp(-[w x] dt/2) C(q),
instead (our remedy, not the dissertation's: 1.1 m). The jets' deadband (0.01 m/s^2 per jet)
drops the small tail of a plan: 64 % of the LQ plan's interval controls lie below it, which puts
its force tracking about 315 m off (16 m with ideal actuators). The torque
command is the period mean of the torque interpolant too, held on the wheels (a zero-order hold
at the control rate, like the jets). After the slew's end the final attitude is held by the
eigenaxis law (``force_hold=True``, the default, in both modes): the fixed-time LQ slew has a
free final state and ends still turning (|w| = 0.047 rad/s at 100 s), so pure feed-forward
(``force_hold=False``, zero wheel torque after the slew, no feedback at all) tumbles the chaser
to 180 deg from the plan by 500 s; the rest-to-rest slews drift by a few degrees without it.

Cost: the plant runs 4 to 40 simulated s per wall s here (the attitude law and thrust switches
of trajectory tracking are the slow part); the twelve flights of ``flights`` took 252 s and the
obstacle trio 125 s on a loaded 2-core machine.

Results: ``TrackResult`` (histories at the command instants and the run's end; final and worst
errors), ``flights`` the matrix of sections 8.2.1 to 8.2.4 beside the text's numbers (``TEXT``),
``obstacle_flight`` the constrained path of 8.2.7 beside the APF and AAPF obstacle runs.
"""
from __future__ import annotations

import bisect
import math
import time
from dataclasses import dataclass, field

import numpy as np

#: the PID gains of section 8.2, per unit mass (1/s^2, 1/s^3, 1/s)
KP, KI, KD = 0.6, 0.06, 1.5
#: the chapter 8.2 control period, s
DT = 1.0

#: What the dissertation says of each flight (sections 8.2.1 to 8.2.4). Distances in m, angles in
#: deg; "~" the text's "approximately", "<" its "within"/"under".
TEXT = {
    ("min_time", "trajectory", True): {
        "figure": "8-3", "to_optimal_max_m": "< 5", "to_optimal_final_m": "~0.5", "to_target_final_m": "~10",
        "attitude_to_optimal_max_deg": "< 10", "attitude_final_deg": "~1 (to the target and to the optimum)"},
    ("min_time", "force", True): {
        "figure": "8-4", "to_optimal_final_m": "~10", "to_target_final_m": "~3",
        "attitude_final_deg": "~5 (to the target and to the optimum)"},
    ("min_effort", "trajectory", True): {
        "figure": "8-5", "to_optimal_max_m": "< 1", "to_target_final_m": "~1000",
        "attitude_to_optimal_max_deg": "< 1", "attitude_final_deg": "< 0.1 (to the optimum)"},
    ("min_effort", "force", True): {
        "figure": "8-6", "to_target_final_m": "~300",
        "attitude_final_deg": "~10 (to the target and to the optimum)"},
    ("lq", "trajectory", True): {
        "figure": "8-7", "to_optimal_max_m": "< 0.01", "to_target_final_m": "~1000",
        "attitude_to_optimal_max_deg": "< 1", "attitude_final_deg": "< 0.1 (to the optimum)"},
    ("lq", "force", True): {
        "figure": "8-8", "to_target_final_m": "~300",
        "attitude_final_deg": "~10 (to the target and to the optimum)"},
    ("min_effort", "trajectory", False): {
        "figure": "8-9", "to_optimal_max_m": "< 0.1", "to_optimal_final_m": "~0.3", "to_target_final_m": "~0.3",
        "attitude": "as with disturbances (Figure 8-5B)"},
    ("lq", "force", False): {
        "figure": "8-10", "to_target_final_m": "terminal conditions not obtained (no number)",
        "attitude_final_deg": "similar to Figure 8-8 (~10)"},
}
#: section 8.2.7, Figures 8-13/8-14 (and the APF/AAPF obstacle runs of Figures 8-15 to 8-18)
TEXT_OBSTACLE = {
    "optimal": {"figure": "8-13, 8-14", "tracking": "the trajectory can be tracked accurately",
                "to_target": "drifts from the plan (no number)", "collision": "none"},
    "apf": {"figure": "8-15, 8-16", "final_range": "within 8 m after 1000 s"},
    "aapf": {"figure": "8-17, 8-18", "final_range": "approaches faster than the APF"},
}
KINDS = ("min_time", "min_effort", "lq")
MODES = ("trajectory", "force")


# -- small helpers ---------------------------------------------------------------------------
def _arrays(sol):
    """(t, x, u) of a solution: ``common.Solution`` or the older min-time dataclass alike."""
    return np.asarray(sol.t, float), np.asarray(sol.x, float), np.asarray(sol.u, float)


class _Poly:
    """Fast scalar evaluation of a scipy piecewise polynomial (CubicSpline, PCHIP) with vector
    values, constant beyond its ends (holds the end value)."""

    def __init__(self, pp, hold_outside=True):
        self.x = [float(v) for v in pp.x]
        self.c = np.asarray(pp.c, float)  # (k, n, d)
        self.pp = pp
        self.lo, self.hi = self.x[0], self.x[-1]
        self.v_lo, self.v_hi = np.asarray(pp(self.lo), float), np.asarray(pp(self.hi), float)
        self.hold = hold_outside

    def __call__(self, t):
        t = float(t)
        if self.hold and t <= self.lo:
            return self.v_lo
        if self.hold and t >= self.hi:
            return self.v_hi
        i = min(max(bisect.bisect_right(self.x, t) - 1, 0), len(self.x) - 2)
        s = t - self.x[i]
        c = self.c[:, i]
        out = c[0]
        for k in range(1, c.shape[0]):
            out = out * s + c[k]
        return out


def _pchip_knots(t, u, knots: str):
    """Knots and values of the PCHIP of a piecewise-constant control (see the module docstring)."""
    from scipy.interpolate import PchipInterpolator

    t, u = np.asarray(t, float), np.asarray(u, float)
    N = len(u)
    if knots == "ends":
        d = 1e-9 * (t[-1] - t[0])
        tk = [t[0]]
        vk = [u[0]]
        for k in range(1, N):
            tk += [t[k] - d, t[k] + d]
            vk += [u[k - 1], u[k]]
        tk.append(t[-1])
        vk.append(u[-1])
    elif knots == "mid":
        tm = 0.5 * (t[:-1] + t[1:])
        tk = [t[0], *tm, t[-1]]
        vk = [u[0], *u, u[-1]]
    else:
        raise ValueError(f"knots must be 'ends' or 'mid', got {knots!r}")
    return PchipInterpolator(np.array(tk), np.array(vk), axis=0, extrapolate=False)


def _rotate_half_period(v, w, h):
    """exp(-[w x] h) v: a body-frame vector carried to where the body will be after h at rate w
    (C(t + h) = exp(-[w x] h) C(t) for a constant body rate; Rodrigues)."""
    w = np.asarray(w, float)
    th = float(np.linalg.norm(w)) * h
    if th == 0.0:
        return np.asarray(v, float)
    k = w / np.linalg.norm(w)
    return v * math.cos(th) - math.sin(th) * np.cross(k, v) + (1 - math.cos(th)) * (k @ v) * k


def _angle_deg(q1, q2) -> float:
    """Eigenangle between two attitudes (unit quaternions), deg: 2 acos |q1 . q2|."""
    d = abs(float(np.dot(q1, q2)) / (np.linalg.norm(q1) * np.linalg.norm(q2)))
    return 2.0 * math.degrees(math.acos(min(1.0, d)))


class Reference:
    """The optimal solution as functions of time: chaser position/velocity (CubicSpline, ECI),
    attitude and rate (spline of the node quaternions, renormalised; the final attitude held
    after the slew's end), and the PCHIPs of the thrust acceleration (ECI, m/s^2) and of the
    torque (body, N m) with their period means."""

    def __init__(self, rendezvous_sol, slew_sol=None, knots: str = "ends"):
        from scipy.interpolate import CubicSpline

        t, x, u = _arrays(rendezvous_sol)
        self.t, self.x, self.u = t, x, u
        self.T = float(t[-1] - t[0])
        self.r_sp = CubicSpline(t, x[:, 0:3], axis=0, bc_type=((1, x[0, 3:6]), (1, x[-1, 3:6])))
        self.v_sp = self.r_sp.derivative()
        self._r, self._v = _Poly(self.r_sp, hold_outside=False), _Poly(self.v_sp, hold_outside=False)
        self.rt_sp = CubicSpline(t, x[:, 6:9], axis=0, bc_type=((1, x[0, 9:12]), (1, x[-1, 9:12])))
        self.has_obs = x.shape[1] >= 18
        self.f_pp = _pchip_knots(t, u, knots)
        self.f_int = self.f_pp.antiderivative()
        self.knots = knots
        self.slew = slew_sol is not None
        if self.slew:
            ts, xs, us = _arrays(slew_sol)
            q = xs[:, 0:4].copy()
            for k in range(1, len(q)):
                if q[k] @ q[k - 1] < 0.0:
                    q[k] = -q[k]
            self.ts, self.qs, self.ws, self.us = ts, q, xs[:, 4:7], us
            self.t_slew = float(ts[-1])
            self.q_sp = CubicSpline(ts, q, axis=0)
            self.w_sp = CubicSpline(ts, xs[:, 4:7], axis=0)
            self._q, self._w = _Poly(self.q_sp), _Poly(self.w_sp)
            self.q_end = tuple(float(v) for v in q[-1] / np.linalg.norm(q[-1]))
            self.tau_pp = _pchip_knots(ts, us, knots)
            self.tau_int = self.tau_pp.antiderivative()
        else:
            self.t_slew = 0.0

    def r(self, t):
        return self._r(t)

    def v(self, t):
        return self._v(t)

    def q(self, t):
        """q*(t), unit, scalar last (the final node attitude after the slew)."""
        if t >= self.t_slew:
            return self.q_end
        qv = self._q(t)
        n = math.sqrt(float(qv @ qv))
        return tuple(float(v) / n for v in qv)

    def w(self, t):
        return np.zeros(3) if t >= self.t_slew else self._w(t)

    @staticmethod
    def _mean(F, pp, a, b, lo, hi, clip):
        """The interpolant's impulse over [a, b] (zero outside [lo, hi]) divided by the length of
        [a, b] (``clip`` False: spread over the whole period) or of its part inside [lo, hi]
        (``clip`` True: for a command that stops at hi)."""
        a2, b2 = max(a, lo), min(b, hi)
        if b2 <= a2:
            return np.zeros(np.asarray(pp.c).shape[-1])
        return (F(b2) - F(a2)) / ((b2 - a2) if clip else (b - a))

    def force_mean(self, a, b):
        """Mean thrust acceleration of the PCHIP over [a, b] (ECI, m/s^2; zero beyond the plan)."""
        return self._mean(self.f_int, self.f_pp, a, b, self.t[0], self.t[-1], False)

    def torque_mean(self, a, b, clip: bool = False):
        """Mean torque of the PCHIP over [a, b] (body, N m; zero beyond the slew; ``clip``: the
        mean over the part of [a, b] before the slew's end)."""
        return self._mean(self.tau_int, self.tau_pp, a, b, self.ts[0], self.ts[-1], clip)

    def lvlh_nodes(self):
        """The optimal chaser (and obstacle) relative to the optimal target at the nodes, LVLH, m."""
        from apogen.harness.sim.relative import relative_lvlh

        x = self.x
        rc = np.array([relative_lvlh(x[k, 6:12], x[k, 0:6])[0] for k in range(len(x))])
        ro = (np.array([relative_lvlh(x[k, 6:12], x[k, 12:18])[0] for k in range(len(x))])
              if self.has_obs else None)
        return rc, ro


# -- the result ------------------------------------------------------------------------------
@dataclass
class TrackResult:
    """One flight. Histories at the command instants and the run's end (K samples):
    ``t`` (K,) s; ``range_m`` |r_c - r_t| (K,) m; ``to_optimal_m`` |r_c - r*(t)| (K,) m;
    ``att_target_deg``, ``att_optimal_deg`` (K,) eigenangles of the chaser from the target's
    attitude and from q*(t), deg; ``r_lvlh``, ``v_lvlh`` (K, 3) chaser relative to the target,
    LVLH, m and m/s (rotating frame); ``q`` (K, 4); ``q_opt`` (K, 4) q*(t); ``force_cmd`` (K, 3)
    commanded force, ECI, N (held over the period); ``force_opt`` (K, 3) m u* at t (ECI, N);
    ``torque_cmd`` (K, 3) commanded body torque at t, N m; ``torque_opt`` (K, 3) tau*(t), N m;
    ``wheel`` (K, 3) rad/s; ``effort`` (K,) delivered delta-v, m/s; obstacle runs add ``obs_r``
    (K, 3) LVLH m and ``obs_dist`` (K,) m. ``opt_t``, ``opt_r_lvlh`` (and ``opt_obs_lvlh``): the
    optimal relative path at the solution's nodes, LVLH, m."""

    name: str
    kind: str
    mode: str
    disturbed: bool
    ideal: bool
    dt: float
    t: np.ndarray
    range_m: np.ndarray
    to_optimal_m: np.ndarray
    att_target_deg: np.ndarray
    att_optimal_deg: np.ndarray
    r_lvlh: np.ndarray
    v_lvlh: np.ndarray
    q: np.ndarray
    q_opt: np.ndarray
    force_cmd: np.ndarray
    force_opt: np.ndarray
    torque_cmd: np.ndarray
    torque_opt: np.ndarray
    wheel: np.ndarray
    effort: np.ndarray
    opt_t: np.ndarray
    opt_r_lvlh: np.ndarray
    optimal_effort: float  # m/s, int ||u*||_1 dt of the plan
    wall: float  # s
    nfev: int
    obs_r: np.ndarray | None = None
    obs_dist: np.ndarray | None = None
    opt_obs_lvlh: np.ndarray | None = None
    text: dict = field(default_factory=dict)
    notes: str = ""
    options: dict = field(default_factory=dict)

    def final(self) -> dict:
        out = {"to_target_final_m": float(self.range_m[-1]), "to_optimal_final_m": float(self.to_optimal_m[-1]),
               "to_optimal_max_m": float(self.to_optimal_m.max()),
               "attitude_to_target_final_deg": float(self.att_target_deg[-1]),
               "attitude_to_optimal_final_deg": float(self.att_optimal_deg[-1]),
               "attitude_to_optimal_max_deg": float(self.att_optimal_deg.max()),
               "relative_speed_final_m_s": float(np.linalg.norm(self.v_lvlh[-1])),
               "effort_m_s": float(self.effort[-1]), "optimal_effort_m_s": float(self.optimal_effort)}
        if self.obs_dist is not None:
            out["min_obstacle_distance_m"] = float(self.obs_dist.min())
        return out

    def summary(self) -> dict:
        return {"name": self.name, "kind": self.kind, "mode": self.mode, "disturbed": self.disturbed,
                "ideal": self.ideal, "dt_s": self.dt, "t_end_s": float(self.t[-1]), **self.final(),
                "wall_s": self.wall, "sim_per_wall": float(self.t[-1] / self.wall) if self.wall > 0 else None,
                "nfev": self.nfev, "dissertation": dict(self.text), "options": dict(self.options),
                "notes": self.notes}


# -- flying ----------------------------------------------------------------------------------
def _scenario(ref: Reference, q0, name: str, t_end: float):
    """The plant scenario: the solution's own initial states (ECI, km and km/s as the tables)."""
    from apogen.harness.sim.scenarios import KM, Scenario

    x0 = ref.x[0]
    kw = {}
    if ref.has_obs:
        kw = dict(obstacle_r=tuple(x0[12:15] / KM), obstacle_v=tuple(x0[15:18] / KM))
    return Scenario(name=name, kind="coast", target_r=tuple(x0[6:9] / KM), target_v=tuple(x0[9:12] / KM),
                    chaser_r=tuple(x0[0:3] / KM), chaser_v=tuple(x0[3:6] / KM),
                    q_chaser=tuple(float(v) for v in q0), t_end=t_end, **kw)


def fly(rendezvous_sol, slew_sol, mode: str, disturbed: bool = True, ideal: bool = False, dt: float = DT,
        t_end: float | None = None, progress: bool = False, *, knots: str = "ends", rate_error: bool = False,
        force_hold: bool = True, ff_frame: str = "command", gains=(KP, KI, KD), kind: str = "",
        name: str | None = None, on_step=None) -> TrackResult:
    """Fly one solution pair in the plant (see the module docstring). ``slew_sol`` None holds
    q_c(t0) = [1 0 0 0] with the plant's eigenaxis hold. ``dt`` control period, s; ``t_end`` s
    (default the rendezvous' duration). ``gains`` (kp, ki, kd) per unit mass. ``on_step(k, t,
    plant)`` after every command (tests). Force tracking: ``knots`` "ends" or "mid";
    ``force_hold`` the eigenaxis hold of the final attitude after the slew's end (True) or zero
    wheel torque (False, pure feed-forward); ``ff_frame`` "command" rotates the ECI force into
    body axes with the attitude at the command (the jets then hold it in body axes while the body
    turns), "mid" with the attitude predicted at mid-period from the current rate,
    exp(-[w x] dt/2) C(q)."""
    if ff_frame not in ("command", "mid"):
        raise ValueError(f"ff_frame must be 'command' or 'mid', got {ff_frame!r}")
    from apogen.harness.sim.environment import PlantConfig
    from apogen.harness.sim.plant_model import C_EIG, Plant
    from apogen.harness.sim.attitude import quat_to_dcm

    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    ref = Reference(rendezvous_sol, slew_sol, knots=knots)
    t0 = float(ref.t[0])
    t_end = float(ref.t[-1] if t_end is None else t_end)
    dt = float(dt)
    q0 = ref.qs[0] / np.linalg.norm(ref.qs[0]) if ref.slew else np.array([1.0, 0.0, 0.0, 0.0])
    name = name or f"{kind or 'ocp'}_{mode}_{'disturbed' if disturbed else 'undisturbed'}"
    sc = _scenario(ref, q0, name, t_end)
    cfg = PlantConfig() if disturbed else PlantConfig.undisturbed()
    plant = Plant(sc, ideal=ideal, cfg=cfg)
    m = plant.m
    J = np.asarray(plant.J, float)
    kp, ki, kd = (float(g) for g in gains)

    # attitude: the law inside the derivative
    held = {"tau": np.zeros(3)}
    if ref.slew and mode == "trajectory":
        def law(t, q, w):
            qr = ref.q(t)
            tau = plant.attitude_torque(q, w, qr)
            if rate_error and t < ref.t_slew:
                Ce = quat_to_dcm(q) @ quat_to_dcm(qr).T
                tau = tau + C_EIG * (J @ (Ce @ ref.w(t)))
            return tau
        plant.attitude_law = law
    elif ref.slew and mode == "force":
        def law(t, q, w):
            if t >= ref.t_slew - 1e-12 and force_hold:
                return plant.attitude_torque(q, w, ref.q_end)
            return held["tau"]
        plant.attitude_law = law

    T = list(np.arange(t0, t_end - 1e-9, dt)) + [t_end]
    K = len(T)
    H = {k: np.zeros((K, d)) for k, d in (("r", 3), ("v", 3), ("q", 4), ("qo", 4), ("fc", 3), ("fo", 3),
                                           ("tc", 3), ("to", 3), ("w", 3), ("obs", 3))}
    rng, dopt, at, ao, eff, od = (np.zeros(K) for _ in range(6))
    I = np.zeros(3)
    t_wall = time.perf_counter()
    bar_cm = None
    if progress:
        from apogen.progress import Progress
        bar_cm = Progress().task(f"{name} (simulated s)", total=int(math.ceil(t_end - t0)))
        bar = bar_cm.__enter__()
        shown = 0
    try:
        for k, tk in enumerate(T):
            if k:
                plant.advance(tk)
            y = plant.y
            ic = plant.i_c
            rc = y[0:3] + y[ic:ic + 3]
            vc = y[3:6] + y[ic + 3:ic + 6]
            qc = y[ic + 6:ic + 10]
            wc = y[ic + 10:ic + 13]
            rs = ref.r(tk)
            rng[k] = float(np.linalg.norm(y[ic:ic + 3]))
            dopt[k] = float(np.linalg.norm(rc - rs))
            qo = np.array(ref.q(tk)) if ref.slew else q0
            H["q"][k], H["qo"][k] = qc, qo
            at[k] = _angle_deg(qc, y[6:10])
            ao[k] = _angle_deg(qc, qo)
            H["r"][k], H["v"][k] = plant.rel()
            H["w"][k] = y[plant.i_w:plant.i_w + 3]
            eff[k] = y[plant.i_e]
            if plant.has_obs:
                ro, _ = plant.obstacle_rel()
                H["obs"][k] = ro
                od[k] = float(np.linalg.norm(H["r"][k] - ro))
            if ref.t[0] <= tk < ref.t[-1]:
                H["fo"][k] = m * ref.f_pp(tk)
            if ref.slew and ref.ts[0] <= tk < ref.ts[-1]:
                H["to"][k] = ref.tau_pp(tk)
            if k == K - 1:
                H["tc"][k] = plant.attitude_law(tk, qc, wc) if plant.attitude_law else plant.attitude_torque(qc, wc)
                break
            t1 = T[k + 1]
            if mode == "trajectory":
                e = rc - rs
                ed = vc - ref.v(tk)
                I = I + e * dt
                F = -m * (kp * e + ki * I + kd * ed)
            else:
                F = m * ref.force_mean(tk, t1)
                if ref.slew:
                    # with the hold, the command stops at the slew's end (the law switches there)
                    held["tau"] = ref.torque_mean(tk, t1, clip=force_hold) if tk < ref.t_slew else np.zeros(3)
            if mode == "force" and ff_frame == "mid":
                plant.bank.command(plant.t, _rotate_half_period(quat_to_dcm(qc) @ F, wc, 0.5 * (t1 - tk)))
            else:
                plant.command_force_eci(F)
            H["fc"][k] = F
            H["tc"][k] = plant.attitude_law(tk, qc, wc) if plant.attitude_law else plant.attitude_torque(qc, wc)
            if on_step is not None:
                on_step(k, tk, plant)
            if progress:
                adv = int(t1 - t0) - shown
                if adv > 0:
                    bar.advance(n=adv)
                    shown += adv
    finally:
        if bar_cm is not None:
            bar_cm.__exit__(None, None, None)
    wall = time.perf_counter() - t_wall
    opt_rc, opt_ro = ref.lvlh_nodes()
    h = np.diff(ref.t)
    text = dict(TEXT.get((kind, mode, bool(disturbed)), {}))
    return TrackResult(
        name=name, kind=kind, mode=mode, disturbed=bool(disturbed), ideal=bool(ideal), dt=dt, t=np.array(T),
        range_m=rng, to_optimal_m=dopt, att_target_deg=at, att_optimal_deg=ao, r_lvlh=H["r"], v_lvlh=H["v"],
        q=H["q"], q_opt=H["qo"], force_cmd=H["fc"], force_opt=H["fo"], torque_cmd=H["tc"], torque_opt=H["to"],
        wheel=H["w"], effort=eff, opt_t=ref.t.copy(), opt_r_lvlh=opt_rc,
        optimal_effort=float(np.sum(np.abs(ref.u).sum(axis=1) * h)), wall=wall, nfev=plant.nfev,
        obs_r=H["obs"] if plant.has_obs else None, obs_dist=od if plant.has_obs else None,
        opt_obs_lvlh=opt_ro, text=text,
        options={"knots": knots, "rate_error": bool(rate_error), "force_hold": bool(force_hold), "ff_frame": ff_frame,
                 "gains_per_unit_mass": [kp, ki, kd], "slew": bool(ref.slew)},
        notes=("ideal actuators" if ideal else "modelled thrusters and wheels") + "; "
              + ("every disturbance on (PlantConfig())" if disturbed else "two-body gravity only (undisturbed)"))


# -- the matrix of sections 8.2.1 to 8.2.4 ---------------------------------------------------------
def flights(solutions: dict, quick: bool = False, progress=None, *, ideal_undisturbed: bool = False,
            variants: bool = True) -> dict:
    """Every kind (min_time, min_effort, lq: ``solutions["rendezvous_KIND"]`` with
    ``solutions["slew_KIND"]``) flown both ways, with disturbances (8.2.1 to 8.2.3, Figures 8-3
    to 8-8) and without (8.2.4; the text shows two of these six, Figure 8-9 = min_effort
    trajectory tracking and Figure 8-10 = lq force tracking). Returns
    ``{kind: {mode: {"disturbed": TrackResult, "undisturbed": TrackResult}}}``; ``"_text"`` the
    dissertation's values. ``quick``: ideal actuators, undisturbed only, the first 10 s of each
    (tests). ``progress`` a callable(str) or None. ``ideal_undisturbed``: ideal actuators for the
    undisturbed runs (default: modelled actuators everywhere). ``variants`` (full path only) adds
    ``"variants"``: {name: TrackResult}: the rate-error attitude law on the minimum-time slew
    (disturbed); the midpoint-knot PCHIP on the undisturbed LQ force tracking; force tracking with
    no attitude hold after the slew (each kind, disturbed); force tracking with the force rotated
    into body axes at the mid-period attitude (LQ disturbed, minimum time undisturbed); the
    undisturbed LQ force tracking with ideal actuators (no deadband)."""
    log = progress or (lambda _m: None)
    out: dict = {}
    for kind in KINDS:
        rs = solutions.get(f"rendezvous_{kind}")
        if rs is None:
            continue
        ss = solutions.get(f"slew_{kind}")
        out[kind] = {}
        for mode in MODES:
            out[kind][mode] = {}
            for disturbed in ((False,) if quick else (True, False)):
                ideal = quick or (ideal_undisturbed and not disturbed)
                t_end = min(10.0, float(np.asarray(rs.t)[-1])) if quick else None
                label = f"{kind} {mode} {'disturbed' if disturbed else 'undisturbed'}"
                r = fly(rs, ss, mode, disturbed=disturbed, ideal=ideal, t_end=t_end, kind=kind)
                if ss is None:
                    r.notes += "; no slew solution: attitude held at q_c(t0)"
                out[kind][mode]["disturbed" if disturbed else "undisturbed"] = r
                f = r.final()
                log(f"{label}: to target {f['to_target_final_m']:.3g} m, to optimal {f['to_optimal_final_m']:.3g} m "
                    f"(max {f['to_optimal_max_m']:.3g}), attitude {f['attitude_to_optimal_final_deg']:.3g} deg "
                    f"(max {f['attitude_to_optimal_max_deg']:.3g}), wall {r.wall:.1f} s")
    if variants and not quick:
        # the rate-error attitude law (w - C_e w*) on the minimum-time slew; the PCHIP through the
        # interval midpoints (the dissertation's interpolation) on the undisturbed LQ force tracking;
        # no attitude hold after the slew; the force rotated with the mid-period attitude (what the
        # body's turn within a period costs); ideal actuators (what the jets' deadband costs)
        var = {}
        for key, kind, mode, disturbed, kw in (
                ("min_time_trajectory_disturbed_rate_error", "min_time", "trajectory", True, {"rate_error": True}),
                ("lq_force_undisturbed_mid_knots", "lq", "force", False, {"knots": "mid"}),
                ("min_time_force_disturbed_no_hold", "min_time", "force", True, {"force_hold": False}),
                ("min_effort_force_disturbed_no_hold", "min_effort", "force", True, {"force_hold": False}),
                ("lq_force_disturbed_no_hold", "lq", "force", True, {"force_hold": False}),
                ("lq_force_disturbed_mid_frame", "lq", "force", True, {"ff_frame": "mid"}),
                ("min_time_force_undisturbed_mid_frame", "min_time", "force", False, {"ff_frame": "mid"}),
                ("lq_force_undisturbed_ideal", "lq", "force", False, {"ideal": True})):
            rs, ss = solutions.get(f"rendezvous_{kind}"), solutions.get(f"slew_{kind}")
            if rs is None:
                continue
            kw = dict(kw)
            ideal = kw.pop("ideal", ideal_undisturbed and not disturbed)
            r = fly(rs, ss, mode, disturbed=disturbed, ideal=ideal, kind=kind, name=key, **kw)
            var[key] = r
            f = r.final()
            log(f"variant {key}: to target {f['to_target_final_m']:.3g} m, to optimal {f['to_optimal_final_m']:.3g} m "
                f"(max {f['to_optimal_max_m']:.3g}), attitude {f['attitude_to_optimal_final_deg']:.3g} deg "
                f"(max {f['attitude_to_optimal_max_deg']:.3g}), wall {r.wall:.1f} s")
        out["variants"] = var
    out["_text"] = {f"{k}/{m}/{'disturbed' if d else 'undisturbed'}": v for (k, m, d), v in TEXT.items()}
    return out


# -- section 8.2.7 ---------------------------------------------------------------------------
def obstacle_flight(obstacle_sol, progress=None, *, with_fields: bool = True) -> dict:
    """The constrained minimum-effort path (section 4.3.4) flown with trajectory tracking in the
    disturbed plant with the Table 8-7 obstacle spacecraft (uncontrolled; the solution's own
    initial states, which equal Tables 8-3, 8-4 and 8-7), attitude held at q_c(t0), modelled
    actuators; beside it the existing APF and AAPF obstacle runs (``runner.run("apf_obstacle")``,
    ``run("aapf_obstacle")``, 1000 s each; ``with_fields=False`` skips them). Returns
    ``{"optimal": TrackResult, "apf": SimResult, "aapf": SimResult, "comparison": {...}}``
    with the range to the target, the least obstacle distance and the effort of each (also at
    the plan's end time for the 1000 s runs)."""
    log = progress or (lambda _m: None)
    out: dict = {}
    r = fly(obstacle_sol, None, "trajectory", disturbed=True, ideal=False, kind="obstacle", name="obstacle_trajectory")
    r.text = dict(TEXT_OBSTACLE["optimal"])
    out["optimal"] = r
    log(f"obstacle, optimal path tracked: final range {r.range_m[-1]:.3g} m, least obstacle distance "
        f"{r.obs_dist.min():.3g} m, effort {r.effort[-1]:.3g} m/s, wall {r.wall:.1f} s")
    T = float(r.t[-1])
    cmp = {"optimal": {"t_end_s": T, "final_range_m": float(r.range_m[-1]),
                       "min_obstacle_distance_m": float(r.obs_dist.min()), "effort_m_s": float(r.effort[-1]),
                       "to_optimal_max_m": float(r.to_optimal_m.max()), "optimal_effort_m_s": r.optimal_effort,
                       "wall_s": r.wall}}
    if with_fields:
        from apogen.harness.sim.runner import run

        for key in ("apf", "aapf"):
            res = run(f"{key}_obstacle", progress=False)
            res.dissertation = dict(res.dissertation, **TEXT_OBSTACLE[key])
            out[key] = res
            k = int(np.searchsorted(res.t, T - 1e-9))
            cmp[key] = {"t_end_s": float(res.t[-1]), "final_range_m": res.final_range,
                        "min_obstacle_distance_m": res.min_obstacle_distance, "effort_m_s": res.effort,
                        f"range_at_{T:g}_s_m": float(np.linalg.norm(res.r[k])),
                        f"effort_at_{T:g}_s_m_s": float(res.effort_hist[k]), "wall_s": res.wall}
            log(f"obstacle, {key}: final range {res.final_range:.3g} m at {res.t[-1]:g} s, least obstacle distance "
                f"{res.min_obstacle_distance:.3g} m, effort {res.effort:.3g} m/s, wall {res.wall:.1f} s")
    out["comparison"] = cmp
    return out
