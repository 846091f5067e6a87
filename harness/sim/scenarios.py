"""The chapter 8.2 scenarios flown in the plant: the ``Scenario`` record (orbits, attitudes, bodies,
control period, guidance parameters, tolerances, and what the dissertation says of the run),
the ``SCENARIOS`` of Tables 8-3 to 8-10, the impulse bound ``BOUND_82``, the variants at
another control period (``with_period``) or from an LVLH relative state
(``relative_scenario``), and ``guidance_dir``, the generated folder a scenario flies (a cached
generation of the CWH guidance family when its tables need other generation-time parameters).
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace

import numpy as np

from apogen.harness.sim.actuators import ThrusterConfig
from apogen.harness.sim.relative import lvlh_to_eci


KM = 1e3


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
