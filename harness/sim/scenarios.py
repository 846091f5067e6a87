"""The chapter 8.2 scenarios flown in the plant: the ``Scenario`` record (orbits, attitudes, bodies,
control period, guidance parameters, tolerances, and what the dissertation says of the run),
the ``SCENARIOS`` of Tables 8-3 to 8-10 and the firing-margin variants of the APF/AAPF runs
(``*_margin``, docs/departures.md B4a), the impulse bound ``BOUND_82``, the variants at
another control period (``with_period``) or from an LVLH relative state
(``relative_scenario``), and what a scenario's generated code is made from:

* ``with_project``: the scenario flying a project's configuration (``apogen.toml``). The APF/AAPF
  runs fly the CWH guidance of its ``[guidance.cwh]`` table (and ``[tpbvp] singular_tol``, which
  the AAPF reads), with the scenario's own chapter 8.2 generation-time values
  (``guidance_params``: the impulse bound f_max dt, the obstacle potential and k of Tables
  8-8/8-9) in every key the file does not set; a key the file sets wins. The final approach flies
  the gain of ``[lq.final_approach]``, its time to go held at that table's ``tf``;
* ``flown``: those effective values, where each came from, and the configuration file (path
  and SHA-256) they were read from, for the outputs;
* ``guidance_dir``: the generated folder a scenario flies: the committed default generation when
  the effective values are its own, else a generation of them in the user's cache
  (``apogen.cached_generation``), made on first use with progress on stderr.

The plant drives the double-precision C, whatever the configuration's ``precision``.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from apogen.config import DEFAULT_GUIDANCE, Config
from apogen.errors import ConfigError, UsageError
from apogen.harness.sim.actuators import ThrusterConfig
from apogen.harness.sim.relative import lvlh_to_eci


KM = 1e3
#: the [lq.NAME] instance the final approach flies
LQ_INSTANCE = "final_approach"
#: the most control periods one run flies (t_end / dt): the histories take about 220 bytes a
#: period, and the fast plant flies about 2000 simulated seconds a second
MAX_PERIODS = 1_000_000


@dataclass(frozen=True)
class Configured:
    """The configuration a scenario's generated code is made from."""

    config: Config
    #: the configuration file (absolute) and the SHA-256 of its bytes; None: the built-in defaults
    path: str | None = None
    sha256: str | None = None
    #: the dotted keys the file sets in the tables the scenario's code reads ("guidance.cwh.k", ...)
    keys: tuple = ()


@dataclass(frozen=True)
class Scenario:
    """One chapter 8.2 run. Orbits in ECI, km and km/s as the tables print them.

    kind: "apf", "aapf" (generated CWH laws, force tracking), "lq" (final approach with the
    generated LTI LQ gain) or "coast" (no guidance; validation). ``margin``: an APF/AAPF run flies
    the law's firing-margin variant (``apo_cwh_apf_margin_step``, ``apo_cwh_aapf_margin_step``;
    the AAPF hands over to the APF's), with the generation's ``fire_margin``."""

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
    inertia: tuple = ((300.0, 20.0, 10.0), (20.0, 110.0, 0.0), (10.0, 0.0, 200.0))  # Table 8-3, I_yy 110 (docs/departures.md)
    dt: float = 1.0  # control period, s
    t_end: float = 1000.0  # s
    rf: tuple = (0.0, 0.0, 0.0)
    P: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))  # APF, s^-2
    T: float = 200.0  # AAPF transfer time, s
    theta0: tuple = (0.002, 0.0, 0.0, 0.002, 0.0, 0.002)  # AAPF, Table 8-6
    margin: bool = False  # the firing-margin variant of the APF/AAPF law
    #: planner: the fixed arrival time (s) and the plan's thrust bound as a fraction of the jets'
    arrival: float = 900.0
    thrust_margin: float = 0.9
    #: planner with an obstacle: the radius its plans keep out of (m; the 100 m keep-out and a margin
    #: for the navigation errors and what the plan does not model); None: the plain planner
    plan_keepout: float | None = 120.0
    tf: float = 50.0  # LQ horizon, s
    #: "receding": K(tf) every period (time to go held at tf); "shrinking": K(max(tf - t, 0))
    lq_horizon: str = "receding"
    settle_radius: float = 10.0  # m
    gen_dir: str | None = None  # generated C folder (None: generated/, or a cached generation)
    #: [guidance.cwh] values (k, psi, sigma, bound) the scenario's tables need, in every key the
    #: configuration's file does not set; `guidance_dir` generates them once into a cache folder
    guidance_params: dict | None = None
    #: the project configuration flown (``with_project``); None: the built-in defaults
    project: Configured | None = None
    rtol: float = 1e-10
    atol_scale: float = 1.0  # multiplies every atol
    notes: str = ""
    #: what the dissertation's text says (printed next to our numbers)
    dissertation: dict = field(default_factory=dict)


_T83 = dict(target_r=(-1182.959348, 6817.396210, 904.495486), target_v=(0.175776, -0.963776, 7.494102))
_T84 = dict(chaser_r=(-1182.339411, 6816.939420, 904.891745), chaser_v=(0.175776, -0.963776, 7.494102))
_T87 = dict(obstacle_r=(-1182.649497, 6817.167778, 904.693252), obstacle_v=(0.175775, -0.963776, 7.494102))
#: an obstacle on the path the planner flies without a keep-out: at t = 450 s it is (to the CWH model's
#: accuracy, at rest relative to the target) where the planner scenario's chaser is then, LVLH
#: (-94.7, 402.9, 326.0) m; its LVLH state at t0, (-127.8, 392.1, 288.0) m and (0.144, 0.072, 0.165) m/s,
#: is that state moved back 450 s by the CWH transition matrix (n of the target's orbit)
_ON_PATH = dict(obstacle_r=(-1182.644792822, 6817.270617954, 904.867374795),
                obstacle_v=(0.175984902, -0.964013243, 7.493999262))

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
_MARGIN_NOTES = (
    "Firing-margin variant of the law (docs/departures.md B4a): it fires when phi_dot >= fire_margin "
    "min(phi_dot*, 0), phi_dot* the rate the commanded velocity would give (the generation's fire_margin, 0.5 by "
    "default). "
)
#: the APF margin variant's attractive weight, s^-2 (with k = 0.002: a 200 s time constant)
_P_MARGIN = ((2.5, 0.0, 0.0), (0.0, 2.5, 0.0), (0.0, 0.0, 2.5))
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
    "apf_margin": Scenario(
        name="apf_margin", kind="apf", margin=True, **_T83, **_T84, P=_P_MARGIN, guidance_params={"bound": BOUND_82},
        notes=_COMMON_NOTES + _BOUND_NOTES + _MARGIN_NOTES + "Table 8-5's start and k = 0.002 with P = 2.5 I: the "
              "commanded velocity -k P eps decays with a 200 s time constant, so 866 m comes within 10 m in "
              "892 s; with P = I (500 s) even firing every period leaves 117 m at 1000 s.",
        dissertation={"final_range": "not in the dissertation (a variant of the Table 8-5 run)"}),
    "aapf_margin": Scenario(
        name="aapf_margin", kind="aapf", margin=True, **_T83, **_T84, guidance_params={"bound": BOUND_82},
        notes=_COMMON_NOTES + _BOUND_NOTES + _MARGIN_NOTES + "Table 8-6 otherwise: rf = 0, theta0 = 0.002 "
              "[1 0 0 1 0 1], T = 200 s, n from the target's osculating orbit; hand-over to the APF margin "
              "step with P = R'R/k.",
        dissertation={"final_range": "not in the dissertation (a variant of the Table 8-6 run)"}),
    "apf_obstacle_margin": Scenario(
        name="apf_obstacle_margin", kind="apf", margin=True, **_T83, **_T84, **_T87,
        guidance_params={"k": 0.004, "psi": 2.5e6, "sigma": 2.5e3, "bound": BOUND_82},
        notes=_COMMON_NOTES + _BOUND_NOTES + _OBS_NOTES + _MARGIN_NOTES + "Table 8-8 otherwise: rf = 0, P = I, "
              "k = 0.004.",
        dissertation={"final_range": "not in the dissertation (a variant of the Table 8-8 run)",
                      "min_obstacle_distance": "100 m is 8.2.7's path constraint"}),
    "aapf_obstacle_margin": Scenario(
        name="aapf_obstacle_margin", kind="aapf", margin=True, **_T83, **_T84, **_T87,
        guidance_params={"k": 0.001, "psi": 2.5e6, "sigma": 2.5e3, "bound": BOUND_82},
        notes=_COMMON_NOTES + _BOUND_NOTES + _OBS_NOTES + _MARGIN_NOTES + "Table 8-9 otherwise: rf = 0, theta0 = "
              "0.002 [1 0 0 1 0 1], T = 200 s, k = 0.001 (on the repulsive gradient only).",
        dissertation={"final_range": "not in the dissertation (a variant of the Table 8-9 run)",
                      "min_obstacle_distance": "100 m is 8.2.7's path constraint"}),
    "planner": Scenario(
        name="planner", kind="planner", **_T83, **_T84,
        notes=_COMMON_NOTES + "The generated re-planner apo_cwh_plan (docs/planner.md) every period: a bounded-thrust "
              "minimum-fuel plan to the target at rest at t = 900 s (a shrinking horizon), then the hold; n from the "
              "target's osculating orbit; the plan's bounds 0.9 of the jets' box inside every rotation about the "
              "orbit normal (the attitude is held inertially), the full box when no plan is certified with them; "
              "APO_NO_PLAN: coast. Made with [planner] enabled = true, into a cache folder.",
        dissertation={"final_range": "not in the dissertation (the 866 m rendezvous of Table 8-5, re-planned)"}),
    "planner_obstacle": Scenario(
        name="planner_obstacle", kind="planner", **_T83, **_T84, **_T87,
        notes=_COMMON_NOTES + "The generated keep-out re-planner apo_cwh_plan_keepout (docs/planner.md) every period, "
              "as the planner scenario, given the obstacle's true relative state (the chaser's own is navigated): every "
              "plan keeps 120 m from it (the 100 m keep-out of section 8.2.7 and a margin) along its first intervals, "
              "continuously. The "
              "Table 8-7 obstacle sits half-way along the line of sight. Made with [planner] enabled = true, into a "
              "cache folder.",
        dissertation={"min_obstacle_distance": "100 m is 8.2.7's path constraint"}),
    "planner_obstacle_on_path": Scenario(
        name="planner_obstacle_on_path", kind="planner", **_T83, **_T84, **_ON_PATH,
        notes=_COMMON_NOTES + "As planner_obstacle, with an obstacle placed on the path the planner scenario flies "
              "(there at t = 450 s): the keep-out re-planner must go around it.",
        dissertation={"min_obstacle_distance": "not in the dissertation (100 m as 8.2.7's path constraint)"}),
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


def periods(dt: float, t_end: float) -> int:
    """The control periods a run of ``t_end`` s at period ``dt`` s flies; ValueError (the allowed
    range stated) when it flies none, or more than ``MAX_PERIODS``."""
    dt, t_end = float(dt), float(t_end)
    if not (dt > 0.0 and math.isfinite(dt)) or not (t_end > 0.0 and math.isfinite(t_end)):
        raise ValueError(f"the control period and the end time must be finite and > 0 s, got {dt:g} s and {t_end:g} s")
    if dt > t_end * (1.0 + 1e-9):
        raise ValueError(f"the control period {dt:g} s exceeds the end time {t_end:g} s: at least one period is "
                         f"flown, so the period must be at most {t_end:g} s")
    n = t_end / dt
    if n > MAX_PERIODS:
        raise ValueError(f"{t_end:g} s at a {dt:g} s period is {n:.3g} control periods; at most {MAX_PERIODS:,} "
                         f"(the end time at most {MAX_PERIODS * dt:g} s at this period)")
    return int(math.floor(n + 1e-9))


def _file_keys(data: dict) -> tuple:
    """The dotted keys a parsed configuration sets in the tables the scenarios' code reads."""
    keys = []
    for table in (("guidance", "cwh"), ("lq", LQ_INSTANCE), ("tpbvp",)):
        t = data
        for part in table:
            t = t.get(part, {}) if isinstance(t, dict) else {}
        keys += [".".join((*table, k)) for k in (t if isinstance(t, dict) else {})]
    return tuple(sorted(keys))


def configured(project) -> Configured:
    """The ``Configured`` of a project (``apogen.project.Project``: its validated configuration and
    its file, if any)."""
    if project.path is None:
        return Configured(project.config)
    raw = Path(project.path).read_bytes()
    return Configured(project.config, str(Path(project.path).absolute()), hashlib.sha256(raw).hexdigest(),
                      _file_keys(tomllib.loads(raw.decode("utf-8"))))


def precision_note(project) -> str | None:
    """What a run says of a float configuration (a ``Configured``): the plant flies its
    double-precision C."""
    p = project.config.precision
    return None if p == "double" else (f"the plant flies the double-precision C of the configuration (its "
                                       f"precision {p!r} is that of the generated tree)")


def with_project(sc: Scenario, project=None) -> Scenario:
    """The scenario flying a project's configuration (an ``apogen.project.Project``, a
    ``Configured``, or None: the built-in defaults). A configuration the scenario cannot fly is a
    ConfigError naming the key."""
    if project is None:
        project = Configured(Config())
    pc = project if isinstance(project, Configured) else configured(project)
    where = pc.path or "the built-in defaults"
    if sc.kind in ("apf", "aapf") and sc.obstacle_r is not None and pc.config.guidance["cwh"].n_obstacles < 1:
        raise ConfigError(f"guidance.cwh.n_obstacles: {sc.name} passes its obstacle to the guidance, which needs "
                          f"at least 1 obstacle slot ({where} sets 0)")
    if (sc.kind == "planner" and sc.obstacle_r is not None and sc.plan_keepout is not None
            and pc.config.planner.keepout_intervals < 1):
        raise ConfigError(f"planner.keepout_intervals: {sc.name} flies the keep-out planner, which needs at least 1 "
                          f"interval ({where} sets 0)")
    sc = replace(sc, project=pc)
    if sc.kind == "lq":
        sc = replace(sc, tf=_lq_instance(sc).tf)
    return sc


def _lq_instance(sc: Scenario):
    cfg = sc.project.config if sc.project else Config()
    inst = next((i for i in cfg.lq if i.name == LQ_INSTANCE), None)
    if inst is None:
        where = sc.project.path if sc.project and sc.project.path else "the configuration"
        raise ConfigError(f"lq.{LQ_INSTANCE}: missing; {sc.name} flies the gain apo_lq_{LQ_INSTANCE}_gain, and "
                          f"{where} defines only " + ", ".join(f"[lq.{i.name}]" for i in cfg.lq))
    return inst


def _cwh(sc: Scenario):
    """The effective [guidance.cwh] of an APF/AAPF scenario, the keys its file set and the
    scenario's values those keys replaced."""
    cfg = sc.project.config if sc.project else Config()
    fixed = {k.rsplit(".", 1)[1] for k in (sc.project.keys if sc.project else ()) if k.startswith("guidance.cwh.")}
    own = dict(sc.guidance_params or {})
    g = replace(cfg.guidance["cwh"], **{k: v for k, v in own.items() if k not in fixed})
    return g, fixed, {k: v for k, v in own.items() if k in fixed}


def _generation(sc: Scenario) -> tuple[Config, str] | None:
    """(configuration, registry entry) of the scenario's generated code, or None when the committed
    default generation has it. Only the tables the entry reads are taken from the project, so that
    an edit elsewhere in the file reuses the cached generation."""
    cfg = sc.project.config if sc.project else Config()
    if sc.kind in ("apf", "aapf"):
        gen, entry = Config(tpbvp=cfg.tpbvp, guidance=dict(DEFAULT_GUIDANCE, cwh=_cwh(sc)[0])), "guid_cwh"
    elif sc.kind == "lq":
        _lq_instance(sc)
        gen, entry = Config(lq=cfg.lq), "lq_cwh"
    elif sc.kind == "planner":
        # the default tree does not contain the planner: always a cached generation
        return Config(planner=replace(cfg.planner, enabled=True)), "plan_cwh"
    else:
        return None
    return None if gen == Config() else (gen, entry)


def _plain(v):
    """Tuples as lists (JSON's reading), in dicts too."""
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    return [_plain(x) for x in v] if isinstance(v, (tuple, list)) else v


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def flown(sc: Scenario) -> dict:
    """What a scenario flies, for its outputs: the configuration file (``path``, ``sha256``; None:
    the built-in defaults) and the effective generation-time values of its guidance (``table``,
    ``parameters``), with the keys the file set (``from_configuration``), the keys the scenario's
    own tables set (``from_scenario``) and the scenario's values the file's keys replaced
    (``overridden``), and for the APF/AAPF the ``singular_tol`` the AAPF reads; ``generation``:
    the generated folder (None: the committed default one)."""
    pc = sc.project or Configured(Config())
    out = {"path": pc.path, "sha256": pc.sha256, "source": pc.path or "built-in defaults",
           "generation": sc.gen_dir}
    if sc.kind in ("apf", "aapf"):
        g, fixed, replaced = _cwh(sc)
        out["guidance"] = {"table": "guidance.cwh", "parameters": _plain(dataclasses.asdict(g)),
                           "from_configuration": sorted(fixed),
                           "from_scenario": sorted(k for k in (sc.guidance_params or {}) if k not in fixed),
                           "overridden": {k: _plain(v) for k, v in sorted(replaced.items())},
                           "singular_tol": Config(tpbvp=pc.config.tpbvp).singular_tol}  # of the double C
    elif sc.kind == "planner":
        keys = sorted(k.rsplit(".", 1)[1] for k in pc.keys if k.startswith("planner."))
        out["guidance"] = {"table": "planner", "parameters": _plain(dataclasses.asdict(pc.config.planner)),
                           "from_configuration": keys, "from_scenario": [], "overridden": {}}
    elif sc.kind == "lq":
        keys = sorted(k.rsplit(".", 1)[1] for k in pc.keys if k.startswith(f"lq.{LQ_INSTANCE}."))
        out["guidance"] = {"table": f"lq.{LQ_INSTANCE}", "parameters": _plain(dataclasses.asdict(_lq_instance(sc))),
                           "from_configuration": keys, "from_scenario": [], "overridden": {}}
    return out


def _values(info: dict) -> str:
    """The guidance values of ``flown`` that are not the defaults, each with where it came from."""
    g = info["guidance"]
    if g["table"] == "guidance.cwh":
        default = dataclasses.asdict(DEFAULT_GUIDANCE["cwh"])
    elif g["table"] == "planner":
        default = dataclasses.asdict(Config().planner)
    else:
        default = next(dataclasses.asdict(i) for i in Config().lq if i.name == LQ_INSTANCE)
    parts = []
    for k, v in g["parameters"].items():
        if k in g["overridden"]:
            parts.append(f"{k} = {_fmt(v)} (configuration, over the scenario's {_fmt(g['overridden'][k])})")
        elif k in g["from_scenario"]:
            parts.append(f"{k} = {_fmt(v)} (scenario)")
        elif k != "doc" and _plain(default[k]) != v:
            parts.append(f"{k} = {_fmt(v)} (configuration)")
    if g.get("singular_tol", Config().singular_tol) != Config().singular_tol:
        parts.append(f"[tpbvp] singular_tol = {_fmt(g['singular_tol'])} (configuration)")
    return f"[{g['table']}] " + (", ".join(parts) if parts else "at the defaults")


def describe(info: dict) -> str:
    """One line for people (``info``: ``flown``): the configuration flown and its guidance values
    that are not the defaults, each with where it came from."""
    src = info["source"] if info["path"] is None else f"{info['path']} (sha256 {info['sha256'][:16]}...)"
    return f"configuration: {src}" + (f"; {_values(info)}" if info.get("guidance") else "")


def guidance_dir(sc: Scenario, quiet: bool = False, progress=None) -> str | None:
    """The generated folder a scenario flies: ``sc.gen_dir``; else, when its effective guidance
    values (``flown``) are not the committed generation's, the registry entry it flies (guid_cwh
    or lq_cwh) generated with them in the user's cache (``apogen.cached_generation``), made on
    first use, with a line on stderr saying so and the ``progress`` (an
    ``apogen.progress.Progress``; default: one of its own unless ``quiet``) of the generation;
    else None (the default generation)."""
    if sc.gen_dir:
        return sc.gen_dir
    gen = _generation(sc)
    if gen is None:
        return None
    import apogen
    from apogen.progress import Progress

    cfg, entry = gen
    progress = progress or Progress(quiet=quiet)
    with progress:
        progress.log(f"{sc.name}: flies {entry} generated with {_values(flown(sc))}, not the committed "
                     "generation's values: a generation in the user's cache, made on first use")
        return str(apogen.cached_generation(cfg, [entry], progress=progress))


def check_span(sc: Scenario, dt: float | None, t_end: float | None, names: tuple[str, str],
               error=UsageError) -> None:
    """Refuse, before any work, a control period or end time the scenario cannot fly (``periods``):
    ``dt``, ``t_end`` as given (None: the scenario's); ``names``: what the message calls the two
    settings (e.g. ("--dt", "--t-end")); raises ``error`` (one line)."""
    dt_, te = float(sc.dt if dt is None else dt), float(sc.t_end if t_end is None else t_end)
    try:
        periods(dt_, te)
    except ValueError as exc:
        name = names[0] if dt is not None and (dt_ > te or t_end is None) else names[1]
        raise error(f"{name}: {exc} ({sc.name})") from None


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
