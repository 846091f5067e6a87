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
}


def init_text() -> str:
    """A commented ``apogen.toml`` holding every default (loading it gives the defaults)."""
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
        "# chaser inertia about its centre of mass, body frame, kg m^2 (Table 5-2; symmetric positive definite)",
        f"inertia = {_toml(d.saa.inertia)}",
        "# target's constant inertial angular velocity in its body frame, rad/s (Table 5-2)",
        f"omega_t = {_toml(d.saa.omega_t)}",
        "",
        "[tpbvp]",
        "# Phi12 is reported singular when its condition number ||Phi12||_F ||Phi12^-1||_F is",
        "# 1/singular_tol or more (default 1e-6 for double, 1e-2 for float)",
        "# singular_tol = 1e-6",
        "",
        "# finite-horizon LQ gains of the CWH model, one table per instance: apo_lq_NAME_gain(tau, S, K)",
        "# n: mean motion, rad/s; q, r, sf: diagonals of Q (6), R (3), S_f (6); tf: horizon, s",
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
            L += [f"# {_GUIDANCE_DOC[f.name]}", f"{f.name} = {_toml(getattr(g, f.name))}"]
        L.append("")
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
