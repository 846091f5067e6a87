"""Closed-loop runs of the chapter 8.2 scenarios in the high-fidelity plant (issue 5, items 3, 4, 6).

Three rigid bodies (``apogen.harness.sim.environment``): target, chaser and optionally an obstacle
spacecraft, all under the configured environment (default: every model on). The chaser carries
the six thrusters and the three reaction wheels of ``apogen.harness.sim.actuators``; the guidance is the
generated C (``apogen.harness.build.laws``: APF, AAPF; ``lq_final_approach_gain`` for Table 8-10)
called through cffi at a fixed control period.

Choices (the dissertation leaves them open; each scenario repeats the relevant ones in ``notes``)
---------------------------------------------------------------------------------------------
* **Navigation = truth**: the guidance sees the exact relative state of the plant at each
  control instant (no sensor model, no filter).
* **Relative state**: chaser minus target in the target's LVLH frame (``apogen.harness.check.reference.lvlh``:
  x radial, y along-track, z orbit normal), velocity as seen in the rotating frame,
  ``v_rel = C (v_c - v_t) - w x r_rel`` with ``w = [0, 0, |h|/|r|^2]`` from the target's
  osculating state (the frame's small out-of-plane rotation under J2 etc. is neglected).
* **State layout**: the target's 13-state is absolute (ECI); the chaser's and the obstacle's
  translational states are carried as differences from the target in ECI (Encke-like), so
  the integrator's error control acts on the relative motion (m, not 7000 km). Attitude and
  rates are absolute. Then the thruster lag states f_act (6, N), the wheel speeds (3, rad/s)
  and the accumulated delta-v (1, m/s).
* **Force tracking of APF/AAPF impulses**: the commanded dv (LVLH) is realised over the next
  control period by the constant force ``F = m dv / dt``, rotated LVLH -> ECI -> chaser body
  at the control instant and sent through ``ThrusterBank.command`` (allocation, fix-up,
  saturation, deadband, 1 ms delay, lag 100/(s+100)).
* **LQ final approach**: ``F = -m K(tau) x`` every control period, x = [r; v] in LVLH, with the
  time to go held at tau = tf = 50 s (receding horizon, ``lq_horizon="receding"``, default).
  Figure 8-19 runs 100 s and stays within 0.2 m; the shrinking horizon tau = max(tf - t, 0)
  (``lq_horizon="shrinking"``) decays to K(0) = R^-1 [0 I] S_f, which acts on the velocity only,
  and the chaser drifts off (measured: 0.6 m at 20 s, 3.4 m at 100 s).
* **Attitude**: the chaser holds its initial attitude inertially fixed (q_ref = q_c(t0) of
  Table 8-4) with the eigenaxis law ``tau = -k J eps_e - c J w + w x J w`` (k = 9.54, c = 5.5,
  section 8.2), ``q_e`` the rotation from the reference to the body (C_e = C(q) C(q_ref)^T,
  sign chosen so eta_e >= 0). The law is evaluated continuously (inside the derivative), as an
  analog attitude loop: with k = 9.54 s^-2 a 1 s zero-order hold would be unstable. The torque
  goes through ``ReactionWheels`` (gyroscopic feed-forward, friction, limits). Target and
  obstacle are uncontrolled rigid bodies.
* **Obstacle**: the obstacle spacecraft's relative position and rate (LVLH) are passed in the
  first obstacle slot of the generated CWH laws at every step; the 13 unused slots sit at
  1e7 m with zero rate.
* **AAPF hand-over**: on ``APO_HANDOVER`` the run continues with the generated APF step and
  P = R'R / k (k of the generation), the AAPF law with frozen estimates (as apogen.harness.sim.closed_loop).
* **Effort**: the integral of ||F_body||_1 / m dt (m/s), i.e. the sum of the six jet forces
  (one-directional, so this is the 1-norm in the thruster axes); carried as an ODE state, so
  it is the delivered (lagged, saturated, dead-banded) thrust, not the command.
* **Integrator**: scipy ``solve_ivp`` DOP853, rtol = 1e-10 and per-component atol (relative
  position 1e-7 m, relative velocity 1e-10 m/s, target position 1e-4 m, target velocity
  1e-7 m/s, quaternions 1e-11, rates 1e-12 rad/s, lag states 1e-7 N, wheel speeds 1e-8 rad/s,
  delta-v 1e-10 m/s). Each control period is split at ``ThrusterBank.next_switch_time`` (the
  command + 1 ms), so no switch is inside a step; wheel speed limits are terminal events.
  The lag pole (100 s^-1) bounds DOP853's step to a few hundredths of a second; see
  ``_bench`` for the measured cost and the LSODA/Radau comparison.

The CWH laws' k, psi, sigma, N and impulse bound are generation-time parameters (the committed
generated/ has Tables 5-1/8-1's: k = 0.002, psi = 1.5e5, sigma = 1e4 m^2, ||dv|| <= 1 m/s). The
chapter 8.2 runs need the bound of the Table 8-4 thrusters over one period (``BOUND_82``) and the
obstacle runs Tables 8-8/8-9's potential (psi = 2.5e6, sigma = 2.5e3 m^2, k = 0.004 APF / 0.001
AAPF): ``guidance_dir`` generates the guid_cwh family with those values once into the user's
cache (``apogen.cached_generation``; a few seconds each, three in all) and the run loads it;
``Scenario.gen_dir`` points at an existing one instead.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from apogen.harness.sim.actuators import ReactionWheels, ThrusterBank, ThrusterConfig
from apogen.harness.sim.environment import Body, PlantConfig, initial_state, quat_to_dcm, rigid_body_rhs
from apogen.harness.check.reference import lvlh

OK, HANDOVER = 0, 6
FAR = 1.0e7  # m, where unused obstacle slots sit
K_EIG, C_EIG = 9.54, 5.5  # eigenaxis gains, section 8.2

KM = 1e3


# --------------------------------------------------------------------------------------------
# relative state
def relative_lvlh(yt, yc):
    """Chaser relative to target in the target's LVLH frame: (r_rel (m), v_rel (m/s) as seen in
    the rotating frame). yt, yc: states whose first six entries are r_eci, v_eci."""
    rt, vt = np.asarray(yt[0:3], float), np.asarray(yt[3:6], float)
    C, w = lvlh(rt, vt)
    r = C @ (np.asarray(yc[0:3], float) - rt)
    v = C @ (np.asarray(yc[3:6], float) - vt) - np.cross(w, r)
    return r, v


def relative_lvlh_diff(yt, dr_eci, dv_eci):
    """As `relative_lvlh` from the ECI differences (rc - rt, vc - vt) directly."""
    C, w = lvlh(np.asarray(yt[0:3], float), np.asarray(yt[3:6], float))
    r = C @ np.asarray(dr_eci, float)
    return r, C @ np.asarray(dv_eci, float) - np.cross(w, r)


def lvlh_to_eci(yt, r_rel, v_rel):
    """Inverse of `relative_lvlh`: the chaser's (r_eci, v_eci)."""
    rt, vt = np.asarray(yt[0:3], float), np.asarray(yt[3:6], float)
    dr, dv = lvlh_to_eci_diff(yt, r_rel, v_rel)
    return rt + dr, vt + dv


def lvlh_to_eci_diff(yt, r_rel, v_rel):
    """ECI differences (rc - rt, vc - vt) of an LVLH relative state."""
    C, w = lvlh(np.asarray(yt[0:3], float), np.asarray(yt[3:6], float))
    r_rel = np.asarray(r_rel, float)
    return C.T @ r_rel, C.T @ (np.asarray(v_rel, float) + np.cross(w, r_rel))


# --------------------------------------------------------------------------------------------
# attitude helpers
def dcm_to_quat(C) -> np.ndarray:
    """Inverse of plant_env.quat_to_dcm (C = (eta^2 - eps.eps) I + 2 eps eps' - 2 eta [eps x]),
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


# --------------------------------------------------------------------------------------------
# scenarios
@dataclass(frozen=True)
class Scenario:
    """One chapter 8.2 run. Orbits in ECI, km and km/s as the tables print them.

    kind: "apf", "aapf" (generated CWH laws, force tracking), "lq" (final approach with the
    generated LTI LQ gain) or "coast" (no guidance; validation)."""

    name: str
    kind: str
    target_r: tuple
    target_v: tuple
    chaser_r: tuple
    chaser_v: tuple
    obstacle_r: tuple | None = None
    obstacle_v: tuple | None = None
    q_target: tuple = (0.0, 0.0, 0.0, 1.0)
    q_chaser: tuple = (1.0, 0.0, 0.0, 0.0)  # Table 8-4 (a 180 deg turn about x)
    q_obstacle: tuple = (0.0, 0.0, 0.0, 1.0)
    mass: float = 100.0  # kg, all three spacecraft (Tables 8-3, 8-4, 8-7)
    side: float = 3.0  # m
    inertia: tuple = ((300.0, 20.0, 10.0), (20.0, 100.0, 0.0), (10.0, 0.0, 200.0))
    dt: float = 1.0  # control period, s
    t_end: float = 1000.0  # s
    rf: tuple = (0.0, 0.0, 0.0)
    P: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # APF, s^-2
    T: float = 200.0  # AAPF transfer time, s
    theta0: tuple = (0.002, 0.0, 0.0, 0.002, 0.0, 0.002)  # AAPF, Table 8-6
    tf: float = 50.0  # LQ horizon, s
    #: "receding": K(tf) every period (time to go held at tf); "shrinking": K(max(tf - t, 0))
    lq_horizon: str = "receding"
    settle_radius: float = 10.0  # m
    gen_dir: str | None = None  # generated C folder (None: generated/, or a cached generation)
    #: [guidance.cwh] overrides (k, psi, sigma, ...) the scenario's tables need; when set and
    #: gen_dir is None, `guidance_dir` generates them once into a cache folder
    guidance_params: dict | None = None
    rtol: float = 1e-10
    atol_scale: float = 1.0  # multiplies every atol
    notes: str = ""
    #: what the dissertation's text says (printed next to our numbers)
    dissertation: dict = field(default_factory=dict)


_T83 = dict(target_r=(-1182.959348, 6817.396210, 904.495486), target_v=(0.175776, -0.963776, 7.494102))
_T84 = dict(chaser_r=(-1182.339411, 6816.939420, 904.891745), chaser_v=(0.175776, -0.963776, 7.494102))
_T87 = dict(obstacle_r=(-1182.649497, 6817.167778, 904.693252), obstacle_v=(0.175775, -0.963776, 7.494102))

_COMMON_NOTES = (
    "Navigation = truth. Control period 1 s (not in the dissertation). Chaser attitude held inertially at "
    "q_c(t0) by the continuous eigenaxis law through the wheels. Environment: every plant_env model "
    "on (J2-J6, drag, SRP, Sun, Moon; epoch 2011-01-01 12:00 UTC, C_D 2.2, C_R 1.3). "
)
#: the impulse bound of the chapter 8.2 runs: what the thrusters of Table 8-4 deliver in one
#: control period, f_max dt = sqrt(3) m/s^2 x 1 s (a 2-norm bound of f_max keeps every body-axis
#: component within a jet's f_max). Chapter 5's 1 m/s (Table 5-1) caps the first impulse of
#: the 866 m scenarios at 58 % of k |r0| = 1.73 m/s and measurably slows them (apf: 294 m
#: instead of 159 m at 1000 s; apf_obstacle: 201 m instead of 26 m; ideal actuators).
BOUND_82 = ThrusterConfig().f_max * 1.0  # x the scenarios' 1 s control period
_BOUND_NOTES = ("Impulse bound ||dv|| <= f_max dt = sqrt(3) m/s (Table 8-4 thrusters over the 1 s period; "
                "a generation-time parameter, so the run uses a cached generation of the guid_cwh family). ")
_OBS_NOTES = (
    "Obstacle: the Table 8-7 spacecraft (uncontrolled), passed to the guidance in slot 0 every step. "
    "The obstacle potential (psi 2.5e6, sigma 2.5e3 m^2, N = I) and k are generation-time parameters "
    "of the CWH laws, so the run uses a generation with [guidance.cwh] of Table 8-8/8-9, made once "
    "into a cache folder (the guid_cwh family only, ~20 s, + build ~10 s). "
)
SCENARIOS = {
    "apf": Scenario(
        name="apf", kind="apf", **_T83, **_T84, guidance_params={"bound": BOUND_82},
        notes=_COMMON_NOTES + _BOUND_NOTES + "Table 8-5: rf = 0, P = I, k = 0.002 (the generation's k).",
        dissertation={"final_range": "decreasing with every maneuver (Fig. 8-11A, no number)"}),
    "aapf": Scenario(
        name="aapf", kind="aapf", **_T83, **_T84, guidance_params={"bound": BOUND_82},
        notes=_COMMON_NOTES + _BOUND_NOTES + "Table 8-6: rf = 0, theta0 = 0.002 [1 0 0 1 0 1], T = 200 s; n from the "
              "target's osculating semi-major axis at t0; hand-over to APF with P = R'R/k.",
        dissertation={"final_range": "decreasing (Fig. 8-12A)", "impulses": "about every 200 s (Fig. 8-12A)"}),
    "apf_obstacle": Scenario(
        name="apf_obstacle", kind="apf", **_T83, **_T84, **_T87,
        guidance_params={"k": 0.004, "psi": 2.5e6, "sigma": 2.5e3, "bound": BOUND_82},
        notes=_COMMON_NOTES + _BOUND_NOTES + _OBS_NOTES + "Table 8-8: rf = 0, P = I, k = 0.004.",
        dissertation={"final_range": "within 8 m after 1000 s (Fig. 8-16A)",
                      "min_obstacle_distance": "clear of the obstacle (Fig. 8-15; 100 m is 8.2.7's path constraint)",
                      "impulses": "obstacle met after ~250 s (Fig. 8-15A), avoidance at ~150 s (Fig. 8-16C)"}),
    "aapf_obstacle": Scenario(
        name="aapf_obstacle", kind="aapf", **_T83, **_T84, **_T87,
        guidance_params={"k": 0.001, "psi": 2.5e6, "sigma": 2.5e3, "bound": BOUND_82},
        notes=_COMMON_NOTES + _BOUND_NOTES + _OBS_NOTES + "Table 8-9: rf = 0, theta0 = 0.002 [1 0 0 1 0 1], T = 200 s, "
              "k = 0.001 (on the repulsive gradient only).",
        dissertation={"final_range": "approaches faster than the APF (Fig. 8-18A)",
                      "min_obstacle_distance": "clear of the obstacle (Fig. 8-17; 100 m is 8.2.7's path constraint)",
                      "impulses": "obstacle sensed sooner than with the APF (Fig. 8-17)"}),
    "final_approach": Scenario(
        name="final_approach", kind="lq",
        target_r=(-1005.448303, 5813.480084, 3725.077734), target_v=(0.697715, -3.976259, 6.387082),
        chaser_r=(-1005.453976, 5813.510411, 3725.067550), chaser_v=(0.697738, -3.976498, 6.386375),
        dt=0.1, t_end=100.0, tf=50.0, settle_radius=1.0,
        notes=("Table 8-10 orbits (its second 'r_t, v_t' rows read as the chaser's); generated "
               "lq_final_approach_gain (Q = S_f = 0.1 I, R = 100 I, tf = 50 s, n = 1.0842623e-3 rad/s "
               "fixed at generation); u = -K(tf) x every period (receding horizon, time to go held at tf; the shrinking horizon drifts to 3.4 m by 100 s), control period 0.1 s "
               "(not in the dissertation), t_end = 100 s as Fig. 8-19. Settling radius 1 m (our choice). "
               "Navigation = truth; chaser attitude held inertially at q_c(t0) = [1 0 0 0] (Table 8-10 "
               "gives no attitudes; Table 8-4's used). Environment: every plant_env model on."),
        dissertation={"final_range": "within 0.2 m (deadband-limited)"}),
}


def with_period(sc: Scenario, dt: float) -> Scenario:
    """The scenario at another control period. For the APF/AAPF runs the impulse bound follows
    (f_max dt, a new cached generation of the guidance); the LQ gain is period-free."""
    dt = float(dt)
    if not (dt > 0.0 and math.isfinite(dt)):
        raise ValueError(f"control period must be > 0 s, got {dt!r}")
    if sc.kind in ("apf", "aapf"):
        gp = dict(sc.guidance_params or {}, bound=ThrusterConfig().f_max * dt)
        return replace(sc, dt=dt, guidance_params=gp)
    return replace(sc, dt=dt)


def guidance_dir(sc: Scenario, quiet: bool = False) -> str | None:
    """The generated folder a scenario flies: ``sc.gen_dir``; else, with ``guidance_params``,
    the CWH guidance family (registry entry guid_cwh only) generated with those [guidance.cwh]
    values, in the user's cache (``apogen.cached_generation``), made on first use; else None
    (the default generation)."""
    if sc.gen_dir or not sc.guidance_params:
        return sc.gen_dir
    from apogen.config import DEFAULT_GUIDANCE

    params = dict(sorted(sc.guidance_params.items()))
    base = DEFAULT_GUIDANCE["cwh"]
    if all(getattr(base, k) == v for k, v in params.items()):
        return None
    import apogen
    from apogen.config import Config

    if not quiet:
        print(f"{sc.name}: the CWH guidance with {params} (generated once into the user's cache)",
              file=sys.stderr)
    cfg = Config(guidance=dict(Config().guidance, cwh=replace(base, **params)))
    out = apogen.cached_generation(cfg, ["guid_cwh"])
    return str(out)


def relative_scenario(target_r_m, target_v_ms, dr_lvlh, dv_lvlh, t_end, *, kind="coast", name=None,
                      obstacle=None, **kw) -> Scenario:
    """A scenario from an ECI target state (m, m/s), the chaser's LVLH relative state (m, m/s)
    and optionally the obstacle's, ``obstacle=(dr_lvlh, dv_lvlh)``. kind "coast": no guidance."""
    yt = np.concatenate([target_r_m, target_v_ms])
    rc, vc = lvlh_to_eci(yt, dr_lvlh, dv_lvlh)
    if obstacle is not None:
        ro, vo = lvlh_to_eci(yt, *obstacle)
        kw.update(obstacle_r=tuple(ro / KM), obstacle_v=tuple(vo / KM))
    return Scenario(name=name or kind, kind=kind, target_r=tuple(np.asarray(target_r_m) / KM),
                    target_v=tuple(np.asarray(target_v_ms) / KM), chaser_r=tuple(rc / KM),
                    chaser_v=tuple(vc / KM), t_end=t_end, **kw)


#: a guidance-free scenario (relative_scenario's default kind)
coast_scenario = relative_scenario


# --------------------------------------------------------------------------------------------
# the plant
class Plant:
    """Target, chaser (thrusters + wheels, eigenaxis hold) and optional obstacle, integrated by
    solve_ivp between commands. ``t``, ``y`` the current time and state."""

    def __init__(self, sc: Scenario, ideal: bool = False, cfg: PlantConfig | None = None):
        self.sc = sc
        self.cfg = cfg or PlantConfig()
        self.body = Body(mass=sc.mass, side=sc.side, inertia=sc.inertia)
        self.m = float(sc.mass)
        self.bank = ThrusterBank(ThrusterConfig(mass=sc.mass), ideal=ideal)
        self.wheels = ReactionWheels(ideal=ideal)
        # the same wheels without the built-in gyroscopic feed-forward (added in _wheels)
        self._wheels_ff = ReactionWheels(replace(self.wheels.config, gyro_feedforward=False), ideal=ideal)
        self._Ifw = float(self.wheels.config.inertia)
        self._J = tuple(tuple(float(x) for x in row) for row in self.body.J)
        self._q_ref = tuple(float(x) for x in np.asarray(sc.q_chaser, float) / np.linalg.norm(sc.q_chaser))
        self.ideal = ideal
        self.J = self.body.J
        self.C_ref = quat_to_dcm(sc.q_chaser)
        yt = initial_state(np.array(sc.target_r) * KM, np.array(sc.target_v) * KM, sc.q_target)
        parts = [yt]
        self.i_c = 13
        parts += [np.array(sc.chaser_r) * KM - yt[0:3], np.array(sc.chaser_v) * KM - yt[3:6],
                  np.asarray(sc.q_chaser, float), np.zeros(3)]
        self.has_obs = sc.obstacle_r is not None
        n = 26
        if self.has_obs:
            self.i_o = n
            parts += [np.array(sc.obstacle_r) * KM - yt[0:3], np.array(sc.obstacle_v) * KM - yt[3:6],
                      np.asarray(sc.q_obstacle, float), np.zeros(3)]
            n += 13
        self.i_f, self.i_w, self.i_e = n, n + 6, n + 9
        parts += [np.zeros(6), np.zeros(3), np.zeros(1)]
        self.y = np.concatenate(parts)
        self.t = 0.0
        self.nfev = 0
        self.atol = self._atol() * sc.atol_scale
        self._bodies = [(self.i_c, True)] + ([(self.i_o, False)] if self.has_obs else [])

    def _atol(self):
        a = [1e-4] * 3 + [1e-7] * 3 + [1e-11] * 4 + [1e-12] * 3
        rel = [1e-7] * 3 + [1e-10] * 3 + [1e-11] * 4 + [1e-12] * 3
        a += rel * (2 if self.has_obs else 1)
        a += [1e-7] * 6 + [1e-8] * 3 + [1e-10]
        return np.array(a)

    # -- state access ------------------------------------------------------------------------
    def abs_state(self, i, y=None):
        y = self.y if y is None else y
        out = y[i:i + 13].copy()
        out[0:6] += y[0:6]
        return out

    def rel(self, i=None, y=None):
        y = self.y if y is None else y
        i = self.i_c if i is None else i
        return relative_lvlh_diff(y[0:13], y[i:i + 3], y[i + 3:i + 6])

    def obstacle_rel(self, y=None):
        return self.rel(self.i_o, y) if self.has_obs else (None, None)

    # -- dynamics ----------------------------------------------------------------------------
    def attitude_torque(self, q, w):
        """Eigenaxis command -k J eps_e - c J w + w x J w (body, N m); floats, no numpy."""
        e1, e2, e3, et = (float(x) for x in q)
        r1, r2, r3, rt = self._q_ref
        # q_e = q (x) q_ref^-1 (C_e = C(q) C(q_ref)^T), eta_e >= 0
        a1 = rt * e1 - et * r1 + (e2 * r3 - e3 * r2)
        a2 = rt * e2 - et * r2 + (e3 * r1 - e1 * r3)
        a3 = rt * e3 - et * r3 + (e1 * r2 - e2 * r1)
        if et * rt + e1 * r1 + e2 * r2 + e3 * r3 < 0.0:
            a1, a2, a3 = -a1, -a2, -a3
        wx, wy, wz = (float(x) for x in w)
        (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = self._J
        hx, hy, hz = j00 * wx + j01 * wy + j02 * wz, j10 * wx + j11 * wy + j12 * wz, j20 * wx + j21 * wy + j22 * wz
        ux = -K_EIG * a1 - C_EIG * wx
        uy = -K_EIG * a2 - C_EIG * wy
        uz = -K_EIG * a3 - C_EIG * wz
        return np.array([j00 * ux + j01 * uy + j02 * uz + (wy * hz - wz * hy),
                         j10 * ux + j11 * uy + j12 * uz + (wz * hx - wx * hz),
                         j20 * ux + j21 * uy + j22 * uz + (wx * hy - wy * hx)])

    def _wheels(self, Om, tau_c, w):
        """(dOmega/dt, torque on the body). Modelled wheels: ReactionWheels.derivative with the
        gyroscopic feed-forward -w x h added to the command here (same motor torque as
        gyro_feedforward=True, one cross product in floats instead of numpy's), body torque
        -I dOmega/dt - w x h as ReactionWheels.body_torque. Ideal: exactly tau_c."""
        I = self._Ifw
        wx, wy, wz = (float(x) for x in w)
        hx, hy, hz = (I * float(x) for x in Om)
        g = np.array([wy * hz - wz * hy, wz * hx - wx * hz, wx * hy - wy * hx])  # w x h
        if self.ideal:
            return (-tau_c - g) / I, tau_c
        dOm = self._wheels_ff.derivative(Om, tau_c + g)
        return dOm, -I * dOm - g

    def rhs(self, t, y):
        self.nfev += 1
        cfg, body = self.cfg, self.body
        out = np.empty_like(y)
        yt = y[0:13]
        dt_ = rigid_body_rhs(t, yt, cfg, body)
        out[0:13] = dt_
        # chaser
        ic = self.i_c
        yc = y[ic:ic + 13].copy()
        yc[0:6] += yt[0:6]
        f_act = y[self.i_f:self.i_f + 6]
        Om = y[self.i_w:self.i_w + 3]
        wc = yc[10:13]
        F_body = self.bank.force(f_act, t)
        tau_c = self.attitude_torque(yc[6:10], wc)
        dOm, tau_b = self._wheels(Om, tau_c, wc)
        dc = rigid_body_rhs(t, yc, cfg, body, f_ctrl_body=F_body, tau_ctrl=tau_b)
        out[ic:ic + 6] = dc[0:6] - dt_[0:6]
        out[ic + 6:ic + 13] = dc[6:13]
        if self.has_obs:
            io = self.i_o
            yo = y[io:io + 13].copy()
            yo[0:6] += yt[0:6]
            do = rigid_body_rhs(t, yo, cfg, body)
            out[io:io + 6] = do[0:6] - dt_[0:6]
            out[io + 6:io + 13] = do[6:13]
        out[self.i_f:self.i_f + 6] = self.bank.derivative(t, f_act)
        out[self.i_w:self.i_w + 3] = dOm
        out[self.i_e] = float(np.abs(F_body).sum()) / self.m
        return out

    def command_force_lvlh(self, F_lvlh):
        """Issue a thrust command (N, LVLH) at the current time. Returns the body command."""
        C_l, _ = lvlh(self.y[0:3], self.y[3:6])
        qc = self.y[self.i_c + 6:self.i_c + 10]
        F_body = quat_to_dcm(qc) @ (C_l.T @ np.asarray(F_lvlh, float))
        self.bank.command(self.t, F_body)
        return F_body

    def advance(self, t1, method="DOP853"):
        """Integrate to t1, restarting at every thruster switch and wheel speed-limit event."""
        t1 = float(t1)
        while self.t < t1 - 1e-12:
            ts = min(self.bank.next_switch_time(self.t), t1)
            events = self.wheels.speed_events(self.i_w, self.y[self.i_w:self.i_w + 3]) if not self.ideal else None
            sol = solve_ivp(self.rhs, (self.t, ts), self.y, method=method, rtol=self.sc.rtol,
                            atol=self.atol, events=events or None)
            if sol.status < 0:
                raise RuntimeError(f"integration failed at t = {self.t:g} s: {sol.message}")
            self.y = sol.y[:, -1].copy()
            self.t = float(sol.t[-1])
            if sol.status == 1:  # a wheel reached its speed limit
                self.y[self.i_w:self.i_w + 3] = self.wheels.clip_speed(self.y[self.i_w:self.i_w + 3])
            else:
                self.t = ts
            q = self.y[self.i_c + 6:self.i_c + 10]
            self.y[self.i_c + 6:self.i_c + 10] = q / np.linalg.norm(q)


# --------------------------------------------------------------------------------------------
# results
@dataclass
class SimResult:
    name: str
    kind: str
    t: np.ndarray  # (K,) control instants, s
    r: np.ndarray  # (K, 3) relative position, LVLH, m
    v: np.ndarray  # (K, 3) relative velocity (rotating frame), m/s
    q: np.ndarray  # (K, 4) chaser attitude (ECI -> body, scalar last)
    att_err: np.ndarray  # (K,) eigenangle from the reference attitude, deg
    thrust_cmd: np.ndarray  # (K, 3) commanded force, LVLH, N (issued at t_k, held over the period)
    thrust_jets: np.ndarray  # (K, 6) delivered jet forces at t_k (lag states), N
    wheel: np.ndarray  # (K, 3) wheel speeds, rad/s
    obs_r: np.ndarray | None  # (K, 3) obstacle relative position, LVLH, m
    obs_dist: np.ndarray | None  # (K,) chaser-obstacle distance, m
    effort_hist: np.ndarray  # (K,) delivered delta-v so far, m/s
    final_range: float
    min_obstacle_distance: float | None
    effort: float  # m/s, integral of ||F_body||_1 / m
    settle_time: float | None
    settle_radius: float
    statuses: dict
    handover_time: float | None
    wall: float  # s
    nfev: int
    ideal: bool
    disturbed: bool = True  # False: PlantConfig.undisturbed() (two-body gravity only)
    notes: str = ""
    dissertation: dict = field(default_factory=dict)

    def summary(self) -> dict:
        return {"name": self.name, "ideal": self.ideal, "disturbed": self.disturbed, "t_end": float(self.t[-1]),
                "final_range": self.final_range, "min_obstacle_distance": self.min_obstacle_distance,
                "effort": self.effort, "settle_time": self.settle_time, "handover_time": self.handover_time,
                "statuses": self.statuses, "dissertation": self.dissertation, "wall": self.wall,
                "maneuvers": maneuvers(self) if self.kind in ("apf", "aapf") else None,
                "impulses": len(self.impulse_steps()),
                "sim_per_wall": (self.t[-1] / self.wall) if self.wall > 0 else float("nan")}

    def impulse_steps(self) -> np.ndarray:
        """Indices of the control instants at which a non-zero command was issued."""
        return np.flatnonzero(np.linalg.norm(self.thrust_cmd[:-1], axis=1) > 0.0)

    def write(self, out_dir) -> list[Path]:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        arrays = dict(t=self.t, r=self.r, v=self.v, q=self.q, att_err=self.att_err,
                      thrust_cmd=self.thrust_cmd, thrust_jets=self.thrust_jets, wheel=self.wheel,
                      effort=self.effort_hist)
        if self.obs_r is not None:
            arrays.update(obs_r=self.obs_r, obs_dist=self.obs_dist)
        files = [out / f"{self.name}.npz"]
        np.savez_compressed(files[0], **arrays)
        files += self._figures(out)
        return files

    def _figures(self, out: Path) -> list[Path]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        t, m = self.t, 100.0
        files = []
        fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
        a = ax[0, 0]
        a.semilogy(t, np.maximum(np.linalg.norm(self.r, axis=1), 1e-6), label="|r_rel|")
        if self.obs_dist is not None:
            a.semilogy(t, self.obs_dist, label="chaser-obstacle")
        a.set_xlabel("t (s)"), a.set_ylabel("m"), a.legend(), a.grid(True, which="both", alpha=0.3)
        a.set_title("A  relative range")
        a = ax[0, 1]
        for i, c in enumerate("xyz"):
            a.plot(t, self.r[:, i], label=f"r_{c}")
        a.set_xlabel("t (s)"), a.set_ylabel("m"), a.legend(), a.grid(alpha=0.3)
        a.set_title("B  relative position (LVLH)")
        a = ax[1, 0]
        for i, c in enumerate("xyz"):
            a.plot(t, self.v[:, i], label=f"v_{c}")
        a.set_xlabel("t (s)"), a.set_ylabel("m/s"), a.legend(), a.grid(alpha=0.3)
        a.set_title("C  relative velocity (LVLH)")
        a = ax[1, 1]
        for i, c in enumerate("xyz"):
            a.step(t, self.thrust_cmd[:, i] / m, where="post", label=f"f_{c}")
        a.set_xlabel("t (s)"), a.set_ylabel("m/s^2"), a.legend(), a.grid(alpha=0.3)
        a.set_title("D  commanded control (LVLH, per unit mass)")
        fig.suptitle(f"{self.name}: final range {self.final_range:.3g} m, effort {self.effort:.3g} m/s")
        fig.tight_layout()
        files.append(out / f"{self.name}_states.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)

        fig, ax = plt.subplots(1, 2, figsize=(11, 4))
        ax[0].semilogy(t, np.maximum(self.att_err, 1e-12))
        ax[0].set_xlabel("t (s)"), ax[0].set_ylabel("deg"), ax[0].grid(True, which="both", alpha=0.3)
        ax[0].set_title("attitude error (eigenangle from the hold attitude)")
        for i in range(3):
            ax[1].plot(t, self.wheel[:, i], label=f"wheel {i + 1}")
        ax[1].set_xlabel("t (s)"), ax[1].set_ylabel("rad/s"), ax[1].legend(), ax[1].grid(alpha=0.3)
        ax[1].set_title("wheel speeds")
        fig.tight_layout()
        files.append(out / f"{self.name}_attitude.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)

        fig = plt.figure(figsize=(7, 6))
        a = fig.add_subplot(projection="3d")
        a.plot(self.r[:, 0], self.r[:, 1], self.r[:, 2], label="chaser")
        a.scatter([0], [0], [0], marker="*", s=80, c="k", label="target")
        if self.obs_r is not None:
            a.plot(self.obs_r[:, 0], self.obs_r[:, 1], self.obs_r[:, 2], "r--", label="obstacle")
            a.scatter(*self.obs_r[0], c="r", s=20)
        a.scatter(*self.r[0], c="C0", s=20)
        a.set_xlabel("r_x (m)"), a.set_ylabel("r_y (m)"), a.set_zlabel("r_z (m)")
        a.legend()
        a.set_title(f"{self.name}: relative trajectory (LVLH)")
        files.append(out / f"{self.name}_trajectory.png")
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
        if self.obs_r is not None:
            files.append(self._snapshots(out, plt))
        return files

    def _snapshots(self, out: Path, plt) -> Path:
        """Figures 8-15 / 8-17: the trajectories up to four instants, the obstacle's 100 m
        keep-out sphere at its position then."""
        t = self.t
        fig = plt.figure(figsize=(12, 10))
        u, w = np.mgrid[0:2 * np.pi:24j, 0:np.pi:12j]
        sphere = 100.0 * np.array([np.cos(u) * np.sin(w), np.sin(u) * np.sin(w), np.cos(w)])
        lo = np.minimum(self.r.min(axis=0), self.obs_r.min(axis=0)) - 100.0
        hi = np.maximum(self.r.max(axis=0), self.obs_r.max(axis=0)) + 100.0
        for j, frac in enumerate((0.25, 0.5, 0.75, 1.0)):
            k = int(round(frac * (len(t) - 1)))
            a = fig.add_subplot(2, 2, j + 1, projection="3d")
            a.plot(*self.r[:k + 1].T, label="chaser")
            a.plot(*self.obs_r[:k + 1].T, "r--", label="obstacle")
            a.plot_wireframe(*(sphere + self.obs_r[k][:, None, None]), color="r", alpha=0.15, linewidth=0.5)
            a.scatter([0], [0], [0], marker="*", s=80, c="k", label="target")
            a.scatter(*self.r[k], c="C0", s=20)
            a.set_xlim(lo[0], hi[0]), a.set_ylim(lo[1], hi[1]), a.set_zlim(lo[2], hi[2])
            a.set_xlabel("r_x (m)"), a.set_ylabel("r_y (m)"), a.set_zlabel("r_z (m)")
            a.set_title(f"{'ABCD'[j]}  t = {t[k]:g} s, distance to obstacle {self.obs_dist[k]:.0f} m")
            if j == 0:
                a.legend(fontsize=8)
        fig.suptitle(f"{self.name}: trajectories (LVLH) with the obstacle's 100 m keep-out sphere")
        fig.tight_layout()
        path = out / f"{self.name}_snapshots.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        return path


# --------------------------------------------------------------------------------------------
# the runner
def mean_motion(r, v, mu) -> float:
    """sqrt(mu / a^3) of the osculating orbit (vis-viva)."""
    r, v = np.asarray(r, float), np.asarray(v, float)
    a = 1.0 / (2.0 / np.linalg.norm(r) - (v @ v) / mu)
    return math.sqrt(mu / a**3)


def run(scenario: Scenario | str, progress: bool = True, *, ideal: bool = False, t_end: float | None = None,
        cfg: PlantConfig | None = None, method: str = "DOP853", on_step=None) -> SimResult:
    """Fly one scenario. ``on_step(k, t, plant, status)`` is called after every guidance step
    (tests). Any guidance status other than OK (or HANDOVER for the AAPF) raises RuntimeError."""
    from apogen.progress import Progress
    from apogen.harness.sim.closed_loop import theta_to_R
    from apogen.harness.build.laws import library, make_law

    sc = SCENARIOS[scenario] if isinstance(scenario, str) else scenario
    gd = guidance_dir(sc, quiet=not progress)
    if gd != sc.gen_dir:
        sc = replace(sc, gen_dir=gd)
    t_end = float(sc.t_end if t_end is None else t_end)
    dt = float(sc.dt)
    plant = Plant(sc, ideal=ideal, cfg=cfg)
    m = plant.m
    Kn = int(math.floor(t_end / dt + 1e-9)) + 1
    lib = library(sc.gen_dir) if sc.gen_dir else library()

    law = None
    n_obs = 0
    if sc.kind in ("apf", "aapf"):
        law = make_law("cwh", sc.kind, gen_dir=sc.gen_dir)
        n_obs = law.n_obstacles
        if sc.kind == "aapf":
            n = mean_motion(plant.y[0:3], plant.y[3:6], plant.cfg.mu)
            st = law.init(n=n, T=sc.T, theta0=np.asarray(sc.theta0, float))
        else:
            st = law.init()
        if st != OK:
            raise RuntimeError(f"{sc.name}: guidance init returned {st}")
        k_gen = float(law._step.entry["generation_parameters"]["k"])
    elif sc.kind == "lq":
        gain = lib.functions["lq_final_approach_gain"]
    elif sc.kind != "coast":
        raise ValueError(f"unknown scenario kind {sc.kind!r}")

    obs = np.full((max(n_obs, 1), 3), FAR)
    obs_v = np.zeros_like(obs)
    P = np.asarray(sc.P, float)
    rf, vf = np.asarray(sc.rf, float), np.zeros(3)

    T = np.arange(Kn) * dt
    R_, V_, Q_, AE, FC, FJ, W_, EF = (np.zeros((Kn, d)) for d in (3, 3, 4, 1, 3, 6, 3, 1))
    OR = np.zeros((Kn, 3)) if plant.has_obs else None
    statuses: dict[int, int] = {}
    handover_time = None
    settle_time = None
    with Progress(quiet=not progress).task(f"{sc.name} (simulated s)", total=int(math.ceil(t_end))) as bar:
        shown = 0
        t0w = time.perf_counter()
        for k in range(Kn):
            tk = T[k]
            if k:
                plant.advance(tk, method=method)
            y = plant.y
            r, v = plant.rel()
            qc = y[plant.i_c + 6:plant.i_c + 10]
            R_[k], V_[k], Q_[k] = r, v, qc
            AE[k] = 2.0 * math.degrees(math.acos(min(1.0, abs(attitude_error(qc, plant.C_ref)[3]))))
            FJ[k] = y[plant.i_f:plant.i_f + 6]
            W_[k] = y[plant.i_w:plant.i_w + 3]
            EF[k] = y[plant.i_e]
            if plant.has_obs:
                ro, vo = plant.obstacle_rel()
                OR[k] = ro
                obs[0], obs_v[0] = ro, vo
            if settle_time is None and np.linalg.norm(r - rf) <= sc.settle_radius:
                settle_time = float(tk)
            if k == Kn - 1:
                break
            # guidance
            F = np.zeros(3)
            status = OK
            if law is not None:
                status, dv, _ = law.step(dt, r, v, rf, vf, obs, obs_v, P)
                if status == HANDOVER and sc.kind == "aapf" and handover_time is None:
                    statuses[status] = statuses.get(status, 0) + 1
                    th = law.state["theta"]
                    Rm = theta_to_R(th)
                    P = Rm.T @ Rm / k_gen
                    law = make_law("cwh", "apf", gen_dir=sc.gen_dir)
                    law.init()
                    handover_time = float(tk)
                    status, dv, _ = law.step(dt, r, v, rf, vf, obs, obs_v, P)
                statuses[status] = statuses.get(status, 0) + 1
                if status != OK:
                    raise RuntimeError(f"{sc.name}: guidance returned status {status} at t = {tk:g} s")
                F = m * dv / dt
            elif sc.kind == "lq":
                tau = sc.tf if sc.lq_horizon == "receding" else max(sc.tf - tk, 0.0)
                status, S, K = gain(tau)
                statuses[status] = statuses.get(status, 0) + 1
                if status != OK:
                    raise RuntimeError(f"{sc.name}: lq gain returned status {status} at t = {tk:g} s")
                F = -m * (K @ np.concatenate([r, v]))
            FC[k] = F
            if law is not None or sc.kind == "lq" or k == 0:
                plant.command_force_lvlh(F)
            if on_step is not None:
                on_step(k, tk, plant, status)
            adv = int(tk + dt) - shown
            if adv > 0:
                bar.advance(n=adv)
                shown += adv
    wall = time.perf_counter() - t0w
    dist = np.linalg.norm(R_ - OR, axis=1) if plant.has_obs else None
    return SimResult(
        name=sc.name, kind=sc.kind, t=T, r=R_, v=V_, q=Q_, att_err=AE[:, 0], thrust_cmd=FC,
        thrust_jets=FJ, wheel=W_, obs_r=OR, obs_dist=dist, effort_hist=EF[:, 0],
        final_range=float(np.linalg.norm(R_[-1] - rf)),
        min_obstacle_distance=None if dist is None else float(dist.min()),
        effort=float(EF[-1, 0]), settle_time=settle_time, settle_radius=sc.settle_radius,
        statuses={str(s): c for s, c in statuses.items()}, handover_time=handover_time, wall=wall,
        nfev=plant.nfev, ideal=ideal, disturbed=plant.cfg != PlantConfig.undisturbed(), notes=sc.notes,
        dissertation=dict(sc.dissertation))


# --------------------------------------------------------------------------------------------
# command line
def _fmt(x, unit="", spec=".3g"):
    if x is None:
        return "-"
    return f"{x:{spec}}{unit}"


def maneuvers(res: SimResult) -> list[float]:
    """Start times of the maneuvers: runs of impulses on consecutive control instants count
    as one (the AAPF fires a few periods in a row)."""
    fired = res.impulse_steps()
    return [float(res.t[k]) for i, k in enumerate(fired) if i == 0 or k - fired[i - 1] > 1]


def table(res: SimResult) -> str:
    d = res.dissertation
    rows = [
        ("final range", _fmt(res.final_range, " m"), d.get("final_range", "-")),
        ("min obstacle distance", _fmt(res.min_obstacle_distance, " m"), d.get("min_obstacle_distance", "-")),
        ("effort (delta-v, 1-norm)", _fmt(res.effort, " m/s"), d.get("effort", "- (not given)")),
        (f"settling time (|r| <= {res.settle_radius:g} m)", _fmt(res.settle_time, " s", "g"),
         d.get("settle_time", "- (not given)")),
    ]
    if res.kind in ("apf", "aapf"):
        m = maneuvers(res)
        shown = ", ".join(f"{x:g}" for x in m[:8]) + (", ..." if len(m) > 8 else "")
        rows.append(("maneuvers start (s)", f"{len(m)}: {shown}", d.get("impulses", "-")))
    if "other" in d:
        rows.append(("other", "", d["other"]))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(max(len(r[1]) for r in rows), len("this plant"))
    head = (f"{res.name} ({'ideal' if res.ideal else 'modelled'} actuators, "
            f"{'all disturbances' if res.disturbed else 'two-body gravity only'}, t_end {res.t[-1]:g} s, "
            f"wall {res.wall:.1f} s, guidance statuses {res.statuses}"
            + (f", hand-over at {res.handover_time:g} s" if res.handover_time is not None else "") + ")")
    lines = [head, f"  {'quantity':<{w0}}  {'this plant':<{w1}}  dissertation (section 8.2 text)"]
    lines += [f"  {a:<{w0}}  {b:<{w1}}  {c}" for a, b, c in rows]
    return "\n".join(lines)


def main(args) -> int:
    """``apogen simulate``: args.scenario (a SCENARIOS key or "all"), args.out, args.quiet,
    args.ideal, args.undisturbed, args.t_end and args.dt (None: the scenario's), args.json (a file
    for the summaries)."""
    import json

    name = getattr(args, "scenario", "all")
    names = list(SCENARIOS) if name == "all" else [name]
    for nm in names:
        if nm not in SCENARIOS:
            raise SystemExit(f"unknown scenario {nm!r}; one of {', '.join(SCENARIOS)} or all")
    out = Path(getattr(args, "out", None) or "sim_out")
    cfg = PlantConfig.undisturbed() if getattr(args, "undisturbed", False) else None
    dt = getattr(args, "dt", None)
    try:
        scenarios = [SCENARIOS[nm] if dt is None else with_period(SCENARIOS[nm], dt) for nm in names]
    except ValueError as exc:
        raise SystemExit(f"apogen simulate: --dt: {exc}") from None
    summaries = []
    for sc in scenarios:
        res = run(sc, progress=not getattr(args, "quiet", False), ideal=bool(getattr(args, "ideal", False)),
                  t_end=getattr(args, "t_end", None), cfg=cfg)
        files = res.write(out)
        print(table(res))
        print(f"  wrote {', '.join(str(f) for f in files)}")
        sys.stdout.flush()
        summaries.append(res.summary())
    if getattr(args, "json", None):
        Path(args.json).write_text(json.dumps(summaries, indent=1) + "\n")
    return 0


def _bench(t_end: float = 100.0, names=None, profile: str | None = "apf") -> dict:
    """Simulated seconds per wall-clock second per scenario (its first t_end s), with modelled
    and with ideal actuators side by side, the integrator comparison on the APF scenario, and a
    cProfile top-10 of one run. Scenario guidance generations are made (cached) before timing."""
    import cProfile
    import io
    import pstats

    names = list(names or SCENARIOS)
    for nm in names:
        guidance_dir(SCENARIOS[nm], quiet=True)
    out = {}
    print(f"{'scenario':16s} {'modelled':>10s} {'ideal':>10s}  sim s / wall s   (rhs calls modelled / ideal)")
    for nm in names:
        te = min(t_end, SCENARIOS[nm].t_end)
        res = run(nm, progress=False, t_end=te)
        res_i = run(nm, progress=False, t_end=te, ideal=True)
        out[nm] = {"sim_per_wall": te / res.wall, "sim_per_wall_ideal": te / res_i.wall, "wall": res.wall,
                   "nfev": res.nfev, "nfev_ideal": res_i.nfev, "t_end": te}
        print(f"{nm:16s} {te / res.wall:10.2f} {te / res_i.wall:10.2f}  over {te:g} s   ({res.nfev} / {res_i.nfev})")
    for meth in ("LSODA", "Radau"):
        te = 20.0
        res = run("apf", progress=False, t_end=te, method=meth)
        out[f"apf/{meth}"] = {"sim_per_wall": te / res.wall, "nfev": res.nfev, "t_end": te}
        print(f"apf with {meth:6s}  {te / res.wall:8.2f} sim s / wall s   ({res.nfev} rhs calls for {te:g} s)")
    if profile:
        pr = cProfile.Profile()
        pr.enable()
        run(profile, progress=False, t_end=min(t_end, 50.0))
        pr.disable()
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(10)
        txt = s.getvalue()
        print(txt)
        out["profile"] = txt
    return out


if __name__ == "__main__":  # pragma: no cover
    if len(sys.argv) > 1 and sys.argv[1] == "bench":
        _bench()
    else:
        ap = argparse.ArgumentParser()
        ap.add_argument("scenario", nargs="?", default="all")
        ap.add_argument("--out", default="sim_out")
        ap.add_argument("--quiet", action="store_true")
        ap.add_argument("--ideal", action="store_true")
        ap.add_argument("--undisturbed", action="store_true")
        ap.add_argument("--json", default=None)
        ap.add_argument("--dt", type=float, default=None)
        ap.add_argument("--t-end", dest="t_end", type=float, default=None)
        sys.exit(main(ap.parse_args()))
