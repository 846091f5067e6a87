"""A user's project: ``apogen.toml`` in the working folder, and the output folder beside it.

``apogen init`` writes the file with every default spelled out and commented; ``apogen
generate`` reads ``apogen.toml`` from the working folder (or ``--config FILE``) and writes into
``generated/`` beside the file (or the folder named by its top-level ``out`` key, relative to
the file, or ``--out``). Without a file, the defaults apply and the output is ``./generated``.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from apogen import config as C
from apogen.errors import ConfigError, UsageError

FILENAME = "apogen.toml"
DEFAULT_OUT = "generated"


@dataclass(frozen=True)
class Project:
    config: C.Config
    #: the configuration file, or None (built-in defaults)
    path: Path | None
    #: where `apogen generate` writes by default
    out: Path


def find(config: str | Path | None = None, cwd: Path | None = None) -> Path | None:
    """The configuration file: ``config`` if given (it must exist), else ``apogen.toml`` in the
    working folder if present, else None."""
    if config is not None:
        p = Path(config)
        if not p.is_file():
            raise UsageError(f"--config {config}: no such file")
        return p
    p = (cwd or Path.cwd()) / FILENAME
    return p if p.is_file() else None


def load(config: str | Path | None = None, cwd: Path | None = None) -> Project:
    """The project of ``config`` (a path) or of the working folder."""
    cwd = cwd or Path.cwd()
    path = find(config, cwd)
    if path is None:
        return Project(C.Config(), None, (cwd / DEFAULT_OUT).absolute())
    data = C.read_toml(path)
    out = data.pop("out", DEFAULT_OUT)
    if not isinstance(out, str) or not out:
        raise ConfigError(f"out: must be a folder name, got {out!r}")
    return Project(C.from_dict(data), path.absolute(), (path.absolute().parent / out))


# -- apogen init --------------------------------------------------------------------------------

def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (tuple, list)):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    raise TypeError(v)


_GUIDANCE_DOC = {
    "n_obstacles": "number of obstacles (Gaussian repulsive potentials), fixed at generation",
    "k": "gain k of (5-3) and (6-5), 1/s",
    "psi": "obstacle height psi_i (potential units), the same for every obstacle",
    "sigma": "obstacle width sigma_i (q^2: m^2 for cwh, rad^2 for saa)",
    "shape": "obstacle shape matrix N_i (symmetric positive definite)",
    "bound": "actuator bound: cwh ||dv||_2 <= bound (m/s); saa |tau_i| <= bound (N m)",
    "theta_min": "projection (6-4) box of theta = [rho11 rho12 rho13 rho22 rho23 rho33], 1/s (diagonal > 0)",
    "theta_max": "upper corner of the projection box, 1/s",
    "substeps": "RK4 steps per control period for the estimates",
    "handover_radius": "AAPF hand-over when ||q - q_f|| <= this (m for cwh, rad for saa)",
    "rank_tol": "AAPF hand-over when det((Y+Z)(Y+Z)') <= rank_tol (trace/3)^3",
    "fire_margin": "apo_cwh_{apf,aapf}_margin_step fire when phi_dot >= fire_margin min(phi_dot*, 0), "
                   "phi_dot* the rate at the commanded velocity",
}


#: the chapter 8.2 scenarios `apogen campaign` flies, one commented [campaign.NAME] table each
CAMPAIGN_SCENARIOS = ("apf", "aapf", "apf_obstacle", "aapf_obstacle", "apf_margin", "aapf_margin", "apf_obstacle_margin",
                      "aapf_obstacle_margin", "planner", "planner_obstacle", "planner_obstacle_on_path",
                      "final_approach")
#: the dispersion set of docs/campaigns.md (key, value, what)
CAMPAIGN_DISPERSIONS = (
    ("r0_std", 1.0, "m per LVLH axis, around the scenario's initial relative position"),
    ("v0_std", 0.01, "m/s per LVLH axis, around its initial relative velocity"),
    ("mass_std", 5.0, "kg"),
    ("inertia_std", 0.05, "relative, per body axis"),
    ("thruster_misalignment_std", 0.01, "rad, the tilt of each jet"),
    ("thruster_scale_std", 0.03, "relative, per jet"),
    ("wheel_friction_std", 0.2, "relative, per wheel"),
    ("nav_pos_noise_std", 0.02, "m, seen by the guidance only, drawn every control period"),
    ("nav_pos_bias_std", 0.05, "m, drawn once per sample"),
    ("nav_vel_noise_std", 0.001, "m/s"),
    ("nav_att_bias_std", 0.005, "rad"),
)


def _campaign_tables() -> list[str]:
    w = max(len(f"{k} = {_toml(v)}") for k, v, _ in CAMPAIGN_DISPERSIONS)
    L = ["# dispersed Monte Carlo campaigns in the plant (`apogen campaign SCENARIO`, docs/campaigns.md) read",
         "# the scenario's table (or that of --name NAME). Without one a campaign has no dispersion and every",
         "# sample flies the nominal scenario. The tables below hold the dispersion set of docs/campaigns.md;",
         "# remove the leading \"# \" of a table's lines to fly it. Each value is a standard deviation (one number:",
         "# every axis); the campaigns with one jet failed add failed_jet = 1..6 or \"random\" (and failed_jet_known",
         "# = true: the guidance is told which). Other keys: initial,",
         "# nav_vel_bias_std, nav_att_noise_std, dt, t_end, ideal, undisturbed, wall_budget, success_radius,",
         "# min_clearance, obstacle_keepout, target_keepout (docs/campaigns.md)."]
    for name in CAMPAIGN_SCENARIOS:
        L += [f"# [campaign.{name}]"]
        L += [f"# {f'{k} = {_toml(v)}':<{w}}  # {what}" for k, v, what in CAMPAIGN_DISPERSIONS]
        L.append("")
    return L


def _range_note(model: str, key: str) -> str:
    """The allowed range of a [guidance.MODEL] key, as the configuration checks it."""
    r = C.GUIDANCE_RANGES[model]
    if key == "rank_tol":
        return "; in (0, 1)"
    if key in ("theta_min", "theta_max"):
        return f"; each in [{r['theta'][0]:g}, {r['theta'][1]:g}]"
    if key == "shape":
        return f"; eigenvalues in [{r['shape'][0]:g}, {r['shape'][1]:g}]"
    lo, hi, _ = r[key]
    return f"; in [{lo:g}, {hi:g}]"


def init_text() -> str:
    """A commented ``apogen.toml`` holding every default (loading it gives the defaults), and a
    commented-out ``[campaign.NAME]`` table with the documented dispersion set for every scenario."""
    d = C.Config()
    L = [
        "# apogen configuration: every key below is the built-in default; change what your spacecraft needs.",
        "# `apogen generate` reads this file from the working folder and writes the C into `out`.",
        "",
        "# output folder, relative to this file (apogen only ever touches the files it wrote there)",
        f"out = {_toml(DEFAULT_OUT)}",
        "",
        "# \"double\" or \"float\" (float: float literals and the f functions of libm)",
        f"precision = {_toml(d.precision)}",
        "",
        "# small-angle relative attitude (SAA) model, fixed at generation",
        "[saa]",
        "# chaser inertia about its centre of mass, body frame, kg m^2: a rigid body's (symmetric positive definite,",
        "# each principal moment at most the sum of the other two). Table 5-2 with I_yy = 110 for the printed 100,",
        "# which no rigid body has (docs/departures.md)",
        f"inertia = {_toml(d.saa.inertia)}",
        "# target's constant inertial angular velocity in its body frame, rad/s, each in [-10, 10] (Table 5-2)",
        f"omega_t = {_toml(d.saa.omega_t)}",
        "",
        "[tpbvp]",
        "# Phi12 is reported singular when its condition number ||Phi12||_F ||Phi12^-1||_F is",
        "# 1/singular_tol or more (default 1e-6 for double, 1e-2 for float)",
        "# singular_tol = 1e-6",
        "",
        "# finite-horizon LQ gains of the CWH model, one table per instance: apo_lq_NAME_gain(tau, S, K)",
        "# n: mean motion, rad/s, in [1e-6, 1e-2]; q, r, sf: diagonals of Q (6), R (3), S_f (6); tf: the horizon, s,",
        "# in [1e-3, 1e30]: the gain takes the time to go tau in [0, tf] (certified there; above: APO_ERR_DOMAIN)",
    ]
    for inst in d.lq:
        L += [f"[lq.{inst.name}]", f"n = {_toml(inst.n)}", f"q = {_toml(inst.q)}", f"r = {_toml(inst.r)}",
              f"sf = {_toml(inst.sf)}", f"tf = {_toml(inst.tf)}", f"doc = {_toml(inst.doc)}", ""]
    L += ["# orders and auxiliary parameters h of the LTV series of the 2-DOF example (Table 7-1)",
          "# orders: integers in [0, 8]; h in [-1, 0)", "[lq_series]"]
    L += [f"{f.name} = {_toml(getattr(d.series, f.name))}" for f in dataclasses.fields(d.series)]
    L += ["", "# elliptic final approach of section 7.5 (Table 7-7), homotopy case 2",
          "# e: eccentricity; k: sqrt(rad/s), omega = k^2 (1 + e cos theta)^2; horizon theta0_deg..thetaf_deg;",
          "# q (6), r (3), sf (6): weight diagonals; h: auxiliary parameter; order; cheb_degree: Chebyshev degree",
          "[lq_elliptic]"]
    L += [f"{f.name} = {_toml(getattr(d.lq_elliptic, f.name))}" for f in dataclasses.fields(d.lq_elliptic)]
    L.append("")
    for model, g in d.guidance.items():
        L += [f"# APF / AAPF guidance, {'CWH translation (m, m/s)' if model == 'cwh' else 'SAA attitude (rad, rad/s)'}",
              f"[guidance.{model}]"]
        for f in dataclasses.fields(g):
            if f.name in C.guidance_keys(model):
                L += [f"# {_GUIDANCE_DOC[f.name]}{_range_note(model, f.name)}", f"{f.name} = {_toml(getattr(g, f.name))}"]
        L.append("")
    L += _campaign_tables()
    return "\n".join(L).rstrip() + "\n"


def init(folder: Path) -> Path:
    """Write ``apogen.toml`` into ``folder``; an existing file is never overwritten."""
    path = Path(folder) / FILENAME
    if path.exists():
        raise UsageError(f"{path} exists; it was left as it is")
    if not Path(folder).is_dir():
        raise UsageError(f"{folder}: no such folder")
    path.write_text(init_text(), encoding="utf-8")
    return path
