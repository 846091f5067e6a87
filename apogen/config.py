"""Generation configuration: TOML in, validated dataclasses out.

Every error names the offending key in one line (``ConfigError``), so that a bad file never
reaches the derivations and never touches ``generated/``.
"""
from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from apogen.derive import envelope
from apogen.errors import ConfigError  # noqa: F401 (re-exported: apogen.config.ConfigError)

#: the principal moments of inertia a configuration may give, kg m^2 (a 1 g cubesat part to far
#: beyond the ISS's 1e8)
INERTIA_RANGE = (1e-6, 1e10)


def inertia_problem(J) -> str | None:
    """Why no rigid body has the inertia tensor ``J`` (3 x 3), or None if one has it.

    A rigid body's tensor is symmetric and positive definite, and each principal moment is at
    most the sum of the other two (J = tr(M) I - M for the body's second moment of mass M, which is
    positive semidefinite; equality is a flat body). The sum is allowed a relative rounding of
    1e-12."""
    J = np.asarray(J, dtype=float)
    if J.shape != (3, 3) or not np.all(np.isfinite(J)):
        return "must be a 3x3 matrix of finite numbers"
    if not np.allclose(J, J.T, rtol=0.0, atol=1e-12 * max(np.abs(J).max(), 1e-300)):
        return "must be symmetric"
    m = np.linalg.eigvalsh(0.5 * (J + J.T))
    moments = ", ".join(f"{x:.6g}" for x in m)
    if m[0] <= 0.0:
        return f"must be positive definite (principal moments {moments} kg m^2)"
    if m[2] > (m[0] + m[1]) * (1.0 + 1e-12):
        return (f"no rigid body has principal moments {moments} kg m^2: the largest exceeds the sum of the "
                f"other two (each must be at most the sum of the other two)")
    return None


@dataclass(frozen=True)
class SaaConfig:
    #: chaser inertia about its centre of mass, body frame, kg m^2: Table 5-2 (= Table 8-3) with
    #: I_yy = 110 instead of the printed 100, which no rigid body has (docs/departures.md)
    inertia: tuple[tuple[float, float, float], ...] = ((300.0, 20.0, 10.0), (20.0, 110.0, 0.0), (10.0, 0.0, 200.0))
    #: target's constant inertial angular velocity in its body frame, rad/s (Table 5-2)
    omega_t: tuple[float, float, float] = (0.25, -0.25, 0.25)


@dataclass(frozen=True)
class TpbvpConfig:
    #: Phi12 is reported singular (APO_ERR_SINGULAR) when its Frobenius condition number
    #: kappa_F = ||Phi12||_F ||adj Phi12||_F / |det Phi12| is 1/tol or more, tested as
    #: det^2 <= tol^2 ||Phi12||_F^2 ||adj Phi12||_F^2. None: 1e-6 (double), 1e-2 (float), chosen by
    #: measurement so that status 0 keeps the TPBVP within 1e-9 (double) and 1e-5 (float)
    #: normwise (tests/test_tpbvp_guard.py).
    singular_tol: float | None = None


@dataclass(frozen=True)
class LtiLQConfig:
    """A finite-horizon LQ gain of the CWH model from the STM of its Hamiltonian (7-3)."""

    name: str
    #: mean motion of the target orbit, rad/s
    n: float
    #: diagonals of Q (6), R (3), S_f (6): cost 1/2 x_f' S_f x_f + 1/2 int (x'Qx + u'Ru) dt
    q: tuple[float, ...]
    r: tuple[float, ...]
    sf: tuple[float, ...]
    #: the horizon, s: the certified upper end of the time to go tau the gain takes (a tau above it
    #: returns APO_ERR_DOMAIN)
    tf: float
    doc: str = ""


#: chapter 4.3.3 (Table 4-1 target: 600 km circular) and Table 8-10 (target state's mean motion).
#: ``rendezvous`` holds the section 4.3.3 weights Q = S_f = diag(1e4 I, 1e2 I), R = 0.1 I read in
#: canonical units (DU = R_E = 6378136.3 m, TU = sqrt(DU^3/GM) = 806.811 s; the reading Figure 4-4's
#: magnitudes support), converted to SI (state m, m/s; control m/s^2; time s) and scaled so that R = I
#: (apogen.harness.ocp.gap.canonical_weights computes them): closed-loop time constants of 27 to 76 s,
#: a law that flies at a 1 s period. ``rendezvous_si`` holds the same numbers read in SI: time
#: constants of 0.03 to 0.1 s, unstable when sampled at 1 s (docs/ocp.md).
DEFAULT_LTI_LQ = (
    LtiLQConfig("rendezvous", 0.0010830778, (2.360004199863794e-07,) * 3 + (0.0015362305165123472,) * 3, (1.0,) * 3,
                (0.00019040773279801597,) * 3 + (1.2394476659029807,) * 3, 500.0,
                "section 4.3.3 weights in canonical units, converted to SI"),
    LtiLQConfig("rendezvous_si", 0.0010830778, (1e4,) * 3 + (1e2,) * 3, (0.1,) * 3, (1e4,) * 3 + (1e2,) * 3, 500.0,
                "section 4.3.3 weights read in SI"),
    LtiLQConfig("final_approach", 0.0010842623, (0.1,) * 6, (100.0,) * 3, (0.1,) * 6, 50.0,
                "final approach weights of Table 8-10"),
)


@dataclass(frozen=True)
class SeriesConfig:
    """Orders and auxiliary parameters of the LTV series for the 2-DOF example (Table 7-1)."""

    pi_order: int = 7
    hc1_order: int = 6
    hc1_h: float = -1 / 20
    hc2_order: int = 6
    hc2_h: float = -1 / 2
    hc3_order: int = 5
    hc3_h: float = -1 / 2


@dataclass(frozen=True)
class EllipticLQConfig:
    """The elliptic final approach of section 7.5 (Table 7-7), HC case 2."""

    e: float = 0.15
    k: float = 0.0256  # sqrt(rad/s): omega = k^2 (1 + e cos theta)^2
    theta0_deg: float = 0.0
    thetaf_deg: float = 10.0
    q: tuple = (1e3,) * 3 + (1e-2,) * 3
    r: tuple = (1e-3,) * 3
    sf: tuple = (1e3,) * 3 + (1e-3,) * 3
    h: float = -0.1
    order: int = 4
    cheb_degree: int = 9


@dataclass(frozen=True)
class GuidanceConfig:
    """Generation-time parameters of the APF / AAPF guidance of one model (Tables 5-1, 5-2, 6-1,
    6-2, 8-1, 8-2). Runtime: states, goal, obstacle positions and rates, the control period, P
    (APF), n or omega_t, T and theta0 (AAPF init). Units: q is the position-like coordinate
    (m for cwh, rad for saa), s the time."""

    #: number of obstacles (Gaussian repulsive potentials), fixed at generation
    n_obstacles: int
    #: gain k of (5-3) and (6-5), s^-1 as a velocity per unit gradient
    k: float
    #: obstacle height psi_i (potential units) and width sigma_i (q^2), the same for every obstacle
    psi: float
    sigma: float
    #: obstacle shape matrix N_i (symmetric positive definite, 1/q^2 scaled by sigma)
    shape: tuple[tuple[float, float, float], ...]
    #: actuator bound: cwh ||dv||_2 <= bound (m/s); saa |tau_i| <= bound (N m)
    bound: float
    #: projection (6-4) box of theta = [rho11 rho12 rho13 rho22 rho23 rho33], s^-1 (diagonal > 0)
    theta_min: tuple[float, ...]
    theta_max: tuple[float, ...]
    #: RK4 steps per control period for theta (with the coasting state predicted alongside)
    substeps: int
    #: AAPF hand-over: ||x - x_f|| at or below this (q), or (Y+Z)(Y+Z)' with
    #: det <= rank_tol (trace/3)^3, returns APO_HANDOVER
    handover_radius: float
    rank_tol: float
    #: the firing margin of the variant steps (apo_MODEL_apf_margin_step, apo_MODEL_aapf_margin_step),
    #: dimensionless in [0, 1]: they fire when phi_dot >= fire_margin min(phi_dot*, 0), phi_dot* the
    #: rate the commanded velocity would give (0: the dissertation's phi_dot >= 0). None: no variants
    #: (a key the table does not accept)
    fire_margin: float | None = None


#: the closed range of each [guidance.MODEL] number, (low, high, unit): wide around the values of
#: chapters 5, 6 and 8, within the envelope's sizes (positions 1e7 m, angles pi rad) and far from
#: where the derivation's constants or the generated arithmetic would overflow or underflow.
#: theta_min, theta_max: every element within "theta"; shape: its eigenvalues within "shape";
#: rank_tol: in (0, 1), open.
_COUNTS = {"n_obstacles": (0, 64, ""), "substeps": (1, 64, "")}
GUIDANCE_RANGES = {
    "cwh": {**_COUNTS, "k": (1e-6, 1e3, "1/s"), "psi": (0.0, 1e10, ""), "sigma": (1e-6, envelope.POSITION_M**2, "m^2"),
            "bound": (1e-9, 1e3, "m/s"), "handover_radius": (1e-9, envelope.POSITION_M, "m"),
            "theta": (-1e3, 1e3, "1/s"), "shape": (1e-6, 1e6, ""), "fire_margin": (0.0, 1.0, "")},
    "saa": {**_COUNTS, "k": (1e-6, 1e3, "1/s"), "psi": (0.0, 1e10, ""), "sigma": (1e-8, 10.0, "rad^2"),
            "bound": (1e-9, 1e4, "N m"), "handover_radius": (1e-9, envelope.ANGLE_RAD, "rad"),
            "theta": (-1e3, 1e3, "1/s"), "shape": (1e-6, 1e6, "")},
}

DEFAULT_GUIDANCE = {
    # Tables 5-1, 6-1, 8-1; the projection box and the hand-over radius are our choices
    "cwh": GuidanceConfig(14, 0.002, 1.5e5, 1.0e4, ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), 1.0,
                          (1e-4, -0.05, -0.05, 1e-4, -0.05, 1e-4), (0.1, 0.05, 0.05, 0.1, 0.05, 0.1), 4, 1.0, 1e-12,
                          0.5),
    # Tables 5-2, 6-2, 8-2 (no obstacles); box and hand-over radius are our choices
    "saa": GuidanceConfig(0, 2.0, 1.0, 1.0, ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)), 20.0,
                          (1e-3, -2.0, -2.0, 1e-3, -2.0, 1e-3), (2.0, 2.0, 2.0, 2.0, 2.0, 2.0), 4, 1e-4, 1e-12),
}


@dataclass(frozen=True)
class PlannerConfig:
    """``[planner]``: the generated re-planner's fixed cost and envelope (apo_cwh_plan). It is
    generated when the table sets ``enabled = true``."""

    enabled: bool = False
    #: the most intervals a plan has (the fixed size of every loop and array)
    nodes: int = 64
    #: the horizon after arrival, in control periods: the plan holds the goal over it
    hold_intervals: int = 10
    #: the interior-point iterations every call makes (no test of convergence between them)
    iterations: int = 20
    #: the longest time to go a plan accepts, s
    horizon_max: float = 6000.0
    #: the longest control period, s
    dt_max: float = 60.0
    #: the keep-out planner (apo_cwh_plan_keepout): the plan's first intervals along which it keeps
    #: out of the obstacle's sphere, continuously; 0: no keep-out planner
    keepout_intervals: int = 8


PLANNER_RANGES = {"enabled": None, "nodes": (12, 256), "hold_intervals": (2, 64), "iterations": (5, 60),
                  "horizon_max": (10.0, 1.0e5), "dt_max": (1.0e-3, 600.0), "keepout_intervals": (0, 32)}


@dataclass(frozen=True)
class Config:
    precision: str = "double"
    saa: SaaConfig = field(default_factory=SaaConfig)
    tpbvp: TpbvpConfig = field(default_factory=TpbvpConfig)
    lq: tuple[LtiLQConfig, ...] = DEFAULT_LTI_LQ
    series: SeriesConfig = field(default_factory=SeriesConfig)
    lq_elliptic: EllipticLQConfig = field(default_factory=EllipticLQConfig)
    guidance: dict = field(default_factory=lambda: dict(DEFAULT_GUIDANCE))
    planner: PlannerConfig = field(default_factory=PlannerConfig)

    @property
    def singular_tol(self) -> float:
        if self.tpbvp.singular_tol is not None:
            return self.tpbvp.singular_tol
        return 1e-6 if self.precision == "double" else 1e-2

    def with_precision(self, precision: str | None) -> "Config":
        if precision is None:
            return self
        _check_precision("--precision", precision)
        return dataclasses.replace(self, precision=precision)


def _check_precision(key: str, value: object) -> str:
    if value not in ("double", "float"):
        raise ConfigError(f"{key}: must be \"double\" or \"float\", got {value!r}")
    return str(value)


def _number(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{key}: must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(f"{key}: must be finite, got {value!r}")
    return v


def _in_range(key: str, value: object, lo: float, hi: float, unit: str = "") -> float:
    """A number within [lo, hi]; outside it a ConfigError stating the range."""
    v = _number(key, value)
    if not lo <= v <= hi:
        u = f" {unit}" if unit else ""
        raise ConfigError(f"{key}: must be in [{lo:g}, {hi:g}]{u}, got {value!r}")
    return v


def _vector(key: str, value: object, n: int) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise ConfigError(f"{key}: must be a list of {n} numbers, got {value!r}")
    return tuple(_number(f"{key}[{i}]", v) for i, v in enumerate(value))


def _table(key: str, value: object, allowed: set[str]) -> dict:
    if not isinstance(value, dict):
        raise ConfigError(f"{key}: must be a table")
    for k in value:
        if k not in allowed:
            raise ConfigError(f"{key}.{k}: unknown key (allowed: {', '.join(sorted(allowed))})")
    return value


def from_dict(data: dict) -> Config:
    """Validate a parsed TOML document."""
    top = _table("config", data, {"precision", "saa", "tpbvp", "lq", "lq_series", "lq_elliptic",
                                        "guidance", "campaign", "planner"})
    campaigns_from_dict(top)  # [campaign.NAME]: validated here, read with `campaign_config`
    precision = _check_precision("precision", top.get("precision", "double"))
    saa_t = _table("saa", top.get("saa", {}), {"inertia", "omega_t"})
    saa = SaaConfig()
    if "inertia" in saa_t:
        rows = saa_t["inertia"]
        if not isinstance(rows, list) or len(rows) != 3:
            raise ConfigError(f"saa.inertia: must be a 3x3 list of lists, got {rows!r}")
        inertia = tuple(_vector(f"saa.inertia[{i}]", r, 3) for i, r in enumerate(rows))
        why = inertia_problem(inertia)
        if why:
            raise ConfigError(f"saa.inertia: {why}")
        m = np.linalg.eigvalsh(np.array(inertia))
        lo, hi = INERTIA_RANGE
        if not (lo <= m[0] and m[2] <= hi):
            raise ConfigError(f"saa.inertia: the principal moments must be in [{lo:g}, {hi:g}] kg m^2, got "
                              f"{', '.join(f'{x:.6g}' for x in m)}")
        saa = SaaConfig(inertia=inertia, omega_t=saa.omega_t)
    if "omega_t" in saa_t:
        w = _vector("saa.omega_t", saa_t["omega_t"], 3)
        for i, x in enumerate(w):
            _in_range(f"saa.omega_t[{i}]", x, -envelope.ANGULAR_RATE, envelope.ANGULAR_RATE, "rad/s")
        saa = SaaConfig(inertia=saa.inertia, omega_t=w)
    tp_t = _table("tpbvp", top.get("tpbvp", {}), {"singular_tol"})
    tol = None
    if "singular_tol" in tp_t:
        tol = _number("tpbvp.singular_tol", tp_t["singular_tol"])
        if not 0.0 < tol < 1.0:
            raise ConfigError(f"tpbvp.singular_tol: must be in (0, 1), got {tol!r}")
    lq = DEFAULT_LTI_LQ
    if "lq" in top:
        lq_t = _table("lq", top["lq"], set(top["lq"]) if isinstance(top["lq"], dict) else set())
        lq = tuple(_lti_lq(name, body) for name, body in lq_t.items())
    series = SeriesConfig()
    if "lq_series" in top:
        st = _table("lq_series", top["lq_series"], {f.name for f in dataclasses.fields(SeriesConfig)})
        vals = {}
        for k, v in st.items():
            if k.endswith("_order"):
                if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 8:
                    raise ConfigError(f"lq_series.{k}: must be an integer in [0, 8], got {v!r}")
                vals[k] = v
            else:
                h = _number(f"lq_series.{k}", v)
                if not -1.0 <= h < 0.0:
                    raise ConfigError(f"lq_series.{k}: the auxiliary parameter must be in [-1, 0), got {v!r}")
                vals[k] = h
        series = dataclasses.replace(series, **vals)
    ell = EllipticLQConfig()
    if "lq_elliptic" in top:
        et = _table("lq_elliptic", top["lq_elliptic"], {f.name for f in dataclasses.fields(EllipticLQConfig)})
        vals: dict = {}
        for k, v in et.items():
            key = f"lq_elliptic.{k}"
            if k in ("q", "sf", "r"):
                vals[k] = _vector(key, v, 3 if k == "r" else 6)
                if min(vals[k]) < 0 or (k != "sf" and min(vals[k]) <= 0):
                    raise ConfigError(f"{key}: weights must be positive")
            elif k in ("order", "cheb_degree"):
                if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 16:
                    raise ConfigError(f"{key}: must be an integer in [0, 16], got {v!r}")
                vals[k] = v
            else:
                vals[k] = _number(key, v)
        ell = dataclasses.replace(ell, **vals)
        if not 0.0 <= ell.e < 1.0:
            raise ConfigError(f"lq_elliptic.e: must be in [0, 1), got {ell.e!r}")
        if not ell.thetaf_deg > ell.theta0_deg:
            raise ConfigError("lq_elliptic.thetaf_deg: must be greater than theta0_deg")
    guidance = dict(DEFAULT_GUIDANCE)
    if "guidance" in top:
        gt = _table("guidance", top["guidance"], set(DEFAULT_GUIDANCE))
        for model, body in gt.items():
            guidance[model] = _guidance(model, body, DEFAULT_GUIDANCE[model])
    planner = _planner(top.get("planner", {}))
    return Config(precision=precision, saa=saa, tpbvp=TpbvpConfig(singular_tol=tol), lq=lq, series=series,
                  lq_elliptic=ell, guidance=guidance, planner=planner)


def _planner(body: object) -> PlannerConfig:
    t = _table("planner", body, set(PLANNER_RANGES))
    vals: dict = {}
    for k, v in t.items():
        if k == "enabled":
            if not isinstance(v, bool):
                raise ConfigError(f"planner.enabled: must be true or false, got {v!r}")
            vals[k] = v
            continue
        lo, hi = PLANNER_RANGES[k]
        if isinstance(lo, int):
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ConfigError(f"planner.{k}: must be an integer in [{lo}, {hi}], got {v!r}")
            vals[k] = v
        else:
            vals[k] = _in_range(f"planner.{k}", v, lo, hi, "s")
    pc = dataclasses.replace(PlannerConfig(), **vals)
    for k in ("hold_intervals", "keepout_intervals"):
        if getattr(pc, k) > pc.nodes:
            raise ConfigError(f"planner.{k}: must be at most planner.nodes ({pc.nodes}), got {getattr(pc, k)}")
    return pc


def guidance_keys(model: str) -> set[str]:
    """The keys a [guidance.MODEL] table accepts: every field, ``fire_margin`` only for a model
    whose laws have the margin variants (its default is not None)."""
    keys = {f.name for f in dataclasses.fields(GuidanceConfig)}
    return keys if DEFAULT_GUIDANCE[model].fire_margin is not None else keys - {"fire_margin"}


def _guidance(model: str, body: object, base: GuidanceConfig) -> GuidanceConfig:
    key = f"guidance.{model}"
    t = _table(key, body, guidance_keys(model))
    ranges = GUIDANCE_RANGES[model]
    vals: dict = {}
    for k, v in t.items():
        kk = f"{key}.{k}"
        if k in _COUNTS:
            lo, hi, _ = ranges[k]
            if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                raise ConfigError(f"{kk}: must be an integer in [{lo}, {hi}], got {v!r}")
            vals[k] = v
        elif k == "shape":
            if not isinstance(v, list) or len(v) != 3:
                raise ConfigError(f"{kk}: must be a 3x3 list of lists, got {v!r}")
            vals[k] = tuple(_vector(f"{kk}[{i}]", r, 3) for i, r in enumerate(v))
            N = np.array(vals[k])
            lo, hi, _ = ranges["shape"]
            ev = np.linalg.eigvalsh(0.5 * (N + N.T))
            if not np.allclose(N, N.T, rtol=0.0, atol=1e-12 * max(np.abs(N).max(), 1e-300)) or \
                    not lo <= ev[0] <= ev[-1] <= hi:
                raise ConfigError(f"{kk}: must be symmetric positive definite with eigenvalues in [{lo:g}, {hi:g}]")
        elif k in ("theta_min", "theta_max"):
            lo, hi, unit = ranges["theta"]
            vals[k] = tuple(_in_range(f"{kk}[{i}]", x, lo, hi, unit) for i, x in enumerate(_vector(kk, v, 6)))
        elif k == "rank_tol":
            vals[k] = _number(kk, v)
            if not 0.0 < vals[k] < 1.0:
                raise ConfigError(f"{kk}: must be in (0, 1), got {v!r}")
        else:
            lo, hi, unit = ranges[k]
            vals[k] = _in_range(kk, v, lo, hi, unit)
    g = dataclasses.replace(base, **vals)
    for i in range(6):
        if not g.theta_min[i] < g.theta_max[i]:
            raise ConfigError(f"{key}.theta_min[{i}]: must be below theta_max[{i}]")
    for i in (0, 3, 5):
        if not g.theta_min[i] > 0:
            raise ConfigError(f"{key}.theta_min[{i}]: a diagonal of R must stay > 0 (P = R'R positive definite)")
    return g


def _lti_lq(name: str, body: object) -> LtiLQConfig:
    key = f"lq.{name}"
    if not name.isidentifier() or not name.islower():
        raise ConfigError(f"{key}: the instance name must be a lower-case identifier")
    t = _table(key, body, {"n", "q", "r", "sf", "tf", "doc"})
    for k in ("n", "q", "r", "sf", "tf"):
        if k not in t:
            raise ConfigError(f"{key}.{k}: missing")
    n = _in_range(f"{key}.n", t["n"], *envelope.MEAN_MOTION, "rad/s")
    q, r, sf = (_vector(f"{key}.{k}", t[k], m) for k, m in (("q", 6), ("r", 3), ("sf", 6)))
    if min(q) <= 0 or min(r) <= 0 or min(sf) < 0:
        raise ConfigError(f"{key}: q and r must be positive, sf non-negative")
    # the horizon: the gain is certified (and takes tau) on [0, tf]
    tf = _in_range(f"{key}.tf", t["tf"], envelope.HORIZON_MIN_S, envelope.LQ_TAU_MAX_S, "s (the horizon)")
    return LtiLQConfig(name, n, q, r, sf, tf, str(t.get("doc", "")))


# -- [campaign.NAME]: dispersed campaigns in the plant -------------------------------------------
@dataclass(frozen=True)
class CampaignConfig:
    """One ``[campaign.NAME]`` table: the dispersions and errors of a plant campaign
    (``apogen campaign``; drawn by ``apogen.harness.campaign.dispersions``). Every spread is a
    standard deviation (section 8.1's ``N(0, s I)`` read with s a per-axis standard deviation);
    0 leaves the quantity at the scenario's nominal value.

    initial: "nominal" (the scenario's LVLH relative state plus N(0, diag(r0_std^2)) and
    N(0, diag(v0_std^2))) or "section_8_1" (r0 ~ N(0, 500^2 I) m redrawn until 250 <= |r0| <= 1000 m
    and 50 m clear of the 14 obstacles, v0 ~ N(0, I) m/s: the section 8.1 CWH draw of the same
    sample); mass_std kg, at most SPREAD_MAX of the nominal mass; inertia_std relative, at most
    SPREAD_MAX (the body stretched by sqrt(1 + e) along each body axis, e ~ N(0, s^2): its second
    moments of mass scale by 1 + e); thruster_misalignment_std rad (each jet's direction tilted by a
    small rotation with per-axis N(0, s^2) angles); thruster_scale_std relative, at most SPREAD_MAX
    (jet force x (1 + N(0, s^2))); failed_jet: 0 none, 1..6 that jet failed off, "random" one
    drawn per sample; failed_jet_known: the guidance is told which jet failed (the fault
    detection's report) and answers it (``apogen.harness.sim.fault``); wheel_friction_std
    relative, at most SPREAD_MAX (Coulomb and viscous coefficients x max(0, 1 + N(0, s^2)), one
    factor per wheel);
    nav_*_noise_std white per control step, nav_*_bias_std drawn once per sample (m, m/s, rad per
    axis), seen by the guidance while the plant flies the truth; dt the control period (s, None:
    the scenario's); t_end (s, None: the scenario's); wall_budget s per sample; success_radius m
    (None: the scenario's settling radius); min_clearance m (obstacle runs); obstacle_keepout m
    (None: 100 m, section 8.2.7's path constraint, in a scenario with an obstacle; 0: none) and
    target_keepout m (0: none), the keep-out spheres whose least distance the campaign measures
    along the whole flight."""

    initial: str = "nominal"
    r0_std: tuple = (0.0, 0.0, 0.0)
    v0_std: tuple = (0.0, 0.0, 0.0)
    mass_std: float = 0.0
    inertia_std: float = 0.0
    thruster_misalignment_std: float = 0.0
    thruster_scale_std: float = 0.0
    failed_jet: int | str = 0
    failed_jet_known: bool = False
    wheel_friction_std: float = 0.0
    nav_pos_noise_std: tuple = (0.0, 0.0, 0.0)
    nav_pos_bias_std: tuple = (0.0, 0.0, 0.0)
    nav_vel_noise_std: tuple = (0.0, 0.0, 0.0)
    nav_vel_bias_std: tuple = (0.0, 0.0, 0.0)
    nav_att_noise_std: tuple = (0.0, 0.0, 0.0)
    nav_att_bias_std: tuple = (0.0, 0.0, 0.0)
    dt: float | None = None
    t_end: float | None = None
    ideal: bool = False
    undisturbed: bool = False
    wall_budget: float = 600.0
    success_radius: float | None = None
    min_clearance: float = 0.0
    obstacle_keepout: float | None = None
    target_keepout: float = 0.0

    @property
    def dispersed(self) -> bool:
        """Whether the samples differ: a spread above zero, a failed jet, a navigation error or the
        section 8.1 initial draw (False: every sample flies the nominal scenario)."""
        spreads = [self.mass_std, self.inertia_std, self.thruster_misalignment_std, self.thruster_scale_std,
                   self.wheel_friction_std, *self.r0_std, *self.v0_std, *self.nav_pos_noise_std,
                   *self.nav_pos_bias_std, *self.nav_vel_noise_std, *self.nav_vel_bias_std,
                   *self.nav_att_noise_std, *self.nav_att_bias_std]
        return self.initial != "nominal" or self.failed_jet != 0 or any(x > 0 for x in spreads)


#: the largest relative spread (inertia_std, thruster_scale_std, wheel_friction_std) and the largest
#: mass_std as a fraction of the nominal mass: their floors (a factor of 0, e = -0.9, a tenth of the
#: nominal mass) then lie 4.5 to 5 standard deviations away
SPREAD_MAX = 0.2
_RELATIVE_SPREADS = {"inertia_std", "thruster_scale_std", "wheel_friction_std"}
_CAMPAIGN_VECTORS = {"r0_std", "v0_std", "nav_pos_noise_std", "nav_pos_bias_std", "nav_vel_noise_std",
                     "nav_vel_bias_std", "nav_att_noise_std", "nav_att_bias_std"}
_CAMPAIGN_KEYS = {f.name for f in dataclasses.fields(CampaignConfig)}


def _campaign(name: str, body: object) -> CampaignConfig:
    key = f"campaign.{name}"
    t = _table(key, body, _CAMPAIGN_KEYS)
    kw: dict = {}
    for k, v in t.items():
        kk = f"{key}.{k}"
        if k == "initial":
            if v not in ("nominal", "section_8_1"):
                raise ConfigError(f"{kk}: must be \"nominal\" or \"section_8_1\", got {v!r}")
            kw[k] = v
        elif k == "failed_jet":
            if v != "random" and (isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= 6):
                raise ConfigError(f"{kk}: must be 0 (none), a jet 1..6 or \"random\", got {v!r}")
            kw[k] = v
        elif k in ("ideal", "undisturbed", "failed_jet_known"):
            if not isinstance(v, bool):
                raise ConfigError(f"{kk}: must be true or false, got {v!r}")
            kw[k] = v
        elif k in _CAMPAIGN_VECTORS:
            vec = (_number(kk, v),) * 3 if not isinstance(v, list) else _vector(kk, v, 3)
            if min(vec) < 0:
                raise ConfigError(f"{kk}: standard deviations must be >= 0, got {v!r}")
            kw[k] = vec
        else:
            x = _number(kk, v)
            if k in ("dt", "t_end", "wall_budget", "success_radius") and not x > 0:
                raise ConfigError(f"{kk}: must be > 0, got {v!r}")
            if x < 0:
                raise ConfigError(f"{kk}: must be >= 0, got {v!r}")
            if k in _RELATIVE_SPREADS and x > SPREAD_MAX:
                raise ConfigError(f"{kk}: must be in [0, {SPREAD_MAX:g}] (a relative spread; wider ones make the "
                                  f"quantity non-physical with useful probability), got {v!r}")
            kw[k] = x
    if kw.get("failed_jet_known") and not kw.get("failed_jet"):
        raise ConfigError(f"{key}.failed_jet_known: no jet fails (failed_jet is 0); set failed_jet = 1..6 or "
                          "\"random\"")
    return CampaignConfig(**kw)


def campaigns_from_dict(data: dict) -> dict[str, CampaignConfig]:
    """Every ``[campaign.NAME]`` table of a parsed TOML document, validated (unknown keys and bad
    values are a ConfigError naming the key)."""
    body = data.get("campaign", {})
    if not isinstance(body, dict):
        raise ConfigError("campaign: must be a table of [campaign.NAME] tables")
    return {name: _campaign(name, t) for name, t in body.items()}


def campaign_config(path: str | Path | None, name: str) -> CampaignConfig:
    """The ``[campaign.NAME]`` table of a configuration file (None or no such table: the defaults,
    no dispersion)."""
    if path is None:
        return CampaignConfig()
    tables = campaigns_from_dict(read_toml(path))
    return tables.get(name, CampaignConfig())


def read_toml(path: str | Path) -> dict:
    """The parsed TOML document of a configuration file; unreadable or invalid is a ConfigError."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read configuration ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a TOML text file (byte {exc.start} is not UTF-8)") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
