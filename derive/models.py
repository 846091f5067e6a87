"""The relative-motion models of the registry, each as the pieces the kernels are built from.

A model knows its runtime parameters and their domain, how to express its STM between two
values of the independent variable (as kernel steps), and its constant forcing response.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import sympy as sp

import math

from apogen.derive import cwh, elliptic, saa
from apogen.derive import envelope as env
from apogen.derive.ir import Arg, Guard


@dataclass(frozen=True)
class LinearModel:
    family: str
    title: str
    params: tuple[Arg, ...]  # runtime model parameters
    domain: Callable[[dict], list[Guard]]  # guards on the parameters
    indep: str  # name of the independent variable ("t" or "theta")
    indep_units: str
    pos_units: str
    rate_units: str
    #: (params, start, end, tag) -> (steps, Phi(end, start))
    stm: Callable[[dict, sp.Expr, sp.Expr, str], tuple[list, sp.Matrix]]
    #: (params, start, end) -> (q_t, v_t) or None for no constant forcing; may use the
    #: symbols that ``stm`` (tag "") defines, which the kernels evaluate first
    forcing: Callable[[dict, sp.Expr, sp.Expr], tuple[sp.Matrix, sp.Matrix]] | None
    lti: bool
    equations: tuple[str, ...]
    generation_parameters: dict
    state_names: tuple[str, str] = ("r", "v")
    #: the envelope: |q| and |rate| per element, the span of an STM (|t| or |theta|) and the
    #: horizon of a transfer (lo, hi); see derive/envelope.py
    pos_bound: float = env.POSITION_M
    rate_bound: float = env.RATE_M_S
    span_bound: float = math.inf
    horizon_bound: tuple[float, float] = (env.HORIZON_MIN_S, math.inf)
    #: further guards of the envelope on (params, span symbol) and (params, horizon symbols: T,
    #: or theta0 and theta_f): e.g. |n t| bounded
    span_guards: Callable[[dict, sp.Expr], list[Guard]] = lambda p, t: []
    horizon_guards: Callable[..., list[Guard]] = lambda p, *h: []


def cwh_model(precision: str = "double") -> LinearModel:
    lo, hi = env.MEAN_MOTION
    angle_min = env.CWH_TRANSFER_ANGLE_MIN[precision]
    n = Arg("n", (), "rad/s", f"mean motion of the target's circular orbit, {lo:g} to {hi:g}", "parameter",
            bound=(lo, hi))
    stm_angle, transfer = env.CWH_STM_ANGLE, env.CWH_TRANSFER_ANGLE
    return LinearModel(
        family="cwh",
        title="Clohessy-Wiltshire-Hill",
        params=(n,),
        domain=lambda p: [],
        indep="t",
        indep_units="s",
        pos_units="m",
        rate_units="m/s",
        stm=lambda p, t0, t1, tag: ([], cwh.stm(p["n"], t1 - t0)),
        forcing=None,
        lti=True,
        equations=("A-6", "Phi(t) = expm(A t)"),
        generation_parameters={},
        span_bound=stm_angle / lo,
        horizon_bound=(env.HORIZON_MIN_S, transfer / lo),
        span_guards=lambda p, t: [Guard(sp.Abs(p["n"] * t) <= stm_angle, "ERR_DOMAIN", f"|n t| <= {stm_angle:g} rad")],
        horizon_guards=lambda p, T: [Guard(sp.And(p["n"] * T >= angle_min, p["n"] * T <= transfer), "ERR_DOMAIN",
                                           f"{angle_min:g} <= n T <= {transfer:.10g} rad (up to three orbits)")],
    )


def _ell_stm(p, t0, t1, tag):
    return elliptic.stm_steps(p["e"], t0, t1, tag)


def ell_model(e_max: float, theta_max: float) -> LinearModel:
    """The YATH model with the envelope its accuracy is certified over: 0 <= e <= e_max and
    anomalies |theta| <= theta_max rad. Beyond them the round-off of the closed form grows (as
    1/(1 - e)^2 and as |theta| times the unit round-off) past the target; see docs/derivations.md."""
    e = Arg("e", (), "1", f"eccentricity of the target's orbit, 0 <= e <= {e_max:g}", "parameter",
            bound=(0.0, e_max))
    return LinearModel(
        family="ell",
        title="elliptic target orbit in true anomaly (YATH)",
        params=(e,),
        domain=lambda p: [],
        indep="theta",
        indep_units="rad",
        pos_units="m",
        rate_units="m/rad",
        stm=_ell_stm,
        forcing=None,
        lti=False,
        equations=("A-5 changed to true anomaly (A-7 to A-10; docs/departures.md A1: Coriolis terms +-2)",
                   "r~ = (1 + e cos theta) r", "Phi = T^-1(theta) Psi(theta) Psi(theta0)^-1 T(theta0)"),
        generation_parameters={"envelope": {"e": [0.0, e_max], "theta": [-theta_max, theta_max]}},
        rate_bound=env.RATE_M_RAD,
        span_bound=theta_max,
        horizon_bound=(-theta_max, theta_max),
        horizon_guards=lambda p, th0, thf: [Guard(sp.And(thf - th0 > 0, thf - th0 <= env.ELL_TRANSFER_SPAN),
                                                  "ERR_DOMAIN", "0 < theta_f - theta0 <= 2 pi rad (one revolution)")],
    )


def saa_model(inertia: tuple, omega_t: tuple, precision: str = "double") -> LinearModel:
    gp = {"inertia": [list(r) for r in inertia], "omega_t": list(omega_t),
          "inertia_units": "kg m^2", "omega_t_units": "rad/s"}
    growth = max(abs(float(m[0])) for m in saa.modes(inertia, omega_t))
    span = min(env.SAA_SPAN_MAX_S, env.SAA_GROWTH / growth) if growth > 0 else env.SAA_SPAN_MAX_S
    transfer = (min(env.SAA_SPAN_MAX_S, env.SAA_TRANSFER_GROWTH[precision] / growth) if growth > 0
                else env.SAA_SPAN_MAX_S)
    return LinearModel(
        family="saa",
        title="small-angle relative attitude, tumbling target",
        params=(),
        domain=lambda p: [],
        indep="t",
        indep_units="s",
        pos_units="rad",
        rate_units="rad/s",
        stm=lambda p, t0, t1, tag: saa.stm_steps(inertia, omega_t, t1 - t0, tag),
        forcing=lambda p, t0, t1: saa.forcing_response(inertia, omega_t, t1 - t0),
        lti=True,
        equations=("A-11 linearised (A-12)", "Phi(t) = expm(A t) by spectral decomposition"),
        generation_parameters=gp,
        state_names=("alpha", "rate"),
        pos_bound=env.ANGLE_RAD,
        rate_bound=env.ANGULAR_RATE,
        span_bound=span,
        horizon_bound=(env.SAA_HORIZON_MIN_S[precision], transfer),
    )
