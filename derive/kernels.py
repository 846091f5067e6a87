"""Kernel builders: STM and two-point boundary value kernels for any model of the registry."""
from __future__ import annotations

import sympy as sp

from apogen.derive import envelope
from apogen.derive.ir import Arg, Guard, Kernel, let_matrix
from apogen.derive.linalg import conditioned_solver, norm1
from apogen.derive.models import LinearModel


def _params(model: LinearModel) -> dict:
    return {a.name: a.symbols()[0] for a in model.params}


def _horizon(model: LinearModel, current: bool) -> list[Arg]:
    """Arguments that fix the interval: time-to-go T (LTI) or start and final anomaly (LTV)."""
    lo, hi = model.horizon_bound
    if model.lti:
        what = "time to go to the final position" if current else "transfer time"
        return [Arg("T", (), model.indep_units, f"{what}, {lo:g} to {hi:.6g}", "time", bound=(lo, hi))]
    start = "current true anomaly" if current else "true anomaly at the start of the transfer"
    return [Arg("theta0" if not current else "theta", (), "rad", f"{start}, |.| <= {hi:g}", "time", bound=(lo, hi)),
            Arg("thetaf", (), "rad", f"true anomaly at arrival, |.| <= {hi:g}", "time", bound=(lo, hi))]


def _transfer_guards(model: LinearModel, p: dict, horizon: list[Arg]) -> list[Guard]:
    """The model's parameter domain and the envelope's guards on the horizon."""
    return model.domain(p) + model.horizon_guards(p, *(a.symbols()[0] for a in horizon))


def _pos(model: LinearModel, name: str, doc: str, role: str) -> Arg:
    return Arg(name, (3,), model.pos_units, f"{doc}, |.| <= {model.pos_bound:g} per element", role,
               bound=envelope.symmetric(model.pos_bound))


def _rate(model: LinearModel, name: str, doc: str, role: str) -> Arg:
    return Arg(name, (3,), model.rate_units, f"{doc}, |.| <= {model.rate_bound:g} per element", role,
               bound=envelope.symmetric(model.rate_bound))


def _interval(model: LinearModel, horizon: list[Arg]) -> tuple[sp.Expr, sp.Expr]:
    syms = [a.symbols()[0] for a in horizon]
    return (sp.Integer(0), syms[0]) if model.lti else (syms[0], syms[1])


def stm_kernel(model: LinearModel) -> Kernel:
    p = _params(model)
    b = envelope.symmetric(model.span_bound)
    if model.lti:
        span = [Arg("t", (), model.indep_units, f"propagation time (any sign), |t| <= {b[1]:.6g}", "time", bound=b)]
        t0, t1 = sp.Integer(0), span[0].symbols()[0]
        guards = model.span_guards(p, t1)
    else:
        span = [Arg("theta0", (), "rad", f"initial true anomaly, |.| <= {b[1]:g}", "time", bound=b),
                Arg("theta", (), "rad", f"final true anomaly (any sign), |.| <= {b[1]:g}", "time", bound=b)]
        t0, t1 = span[0].symbols()[0], span[1].symbols()[0]
        guards = []
    steps, phi = model.stm(p, t0, t1, "")
    rate = "d/dtheta" if not model.lti else "d/dt"
    out = Arg("phi", (6, 6), f"[{model.pos_units}, {model.rate_units}] blocks",
              f"state transition matrix, state [q; {rate} q], row-major", "output")
    return Kernel(
        name=f"{model.family}_stm",
        family=model.family,
        summary=f"State transition matrix of the {model.title} model.",
        inputs=list(model.params) + span,
        outputs=[out],
        steps=model.domain(p) + guards + steps,
        results={"phi": sp.Matrix(list(phi))},
        equations=model.equations,
        generation_parameters=model.generation_parameters,
    )


def _common_denominator(m: sp.Matrix) -> tuple[sp.Expr, sp.Matrix]:
    """(d, M) with m = M / d, d the symbolic denominator all non-zero entries share (CWH: Phi12 =
    M(n T) / n), else (1, m). The conditioning of M is that of m; m^-1 = d M^-1 costs no division
    by d and no entry of m."""
    fracs = [sp.fraction(sp.together(v)) if v != 0 else (sp.Integer(0), None) for v in m]
    dens = {d for _, d in fracs if d is not None}
    if len(dens) != 1:
        return sp.Integer(1), m
    d = dens.pop()
    if d.is_number:
        return sp.Integer(1), m
    return d, sp.Matrix(m.rows, m.cols, [num for num, _ in fracs])


def _transfer(model: LinearModel, p: dict, start: sp.Expr, end: sp.Expr, tol: float):
    """Steps for the Phi blocks, the forcing response over [start, end] and the guarded solve
    with Phi12: returns (steps, phi, solve, qt, vt), ``solve(b, name)`` = (a step, Phi12^-1 b = d M^-1 b) with
    Phi12 = M / d (see :func:`_common_denominator` and ``linalg.conditioned_solver``)."""
    steps, phi = model.stm(p, start, end, "")
    d, m12 = _common_denominator(phi[:3, 3:])
    st, phi = let_matrix("phi", phi, "Phi over the transfer")
    steps = steps + [st]
    if d == 1:
        m12 = phi[:3, 3:]
    else:
        st_m, m12 = let_matrix("p12m", m12, f"M = ({d}) Phi12 (the same condition number), Phi12^-1 = ({d}) M^-1")
        steps.append(st_m)
    # the guard's text names Phi12: M has its condition number
    inv_steps, solve = conditioned_solver("p12inv", m12, tol, "Phi12", factor=d)
    if model.forcing is not None:
        qt, vt = model.forcing(p, start, end)
        sq, qt = let_matrix("qt", qt, "position response to the constant forcing (B-2)")
        sv, vt = let_matrix("vt", vt, "rate response to the constant forcing")
        steps += [sq, sv]
    else:
        qt = vt = sp.zeros(3, 1)
    return steps + inv_steps, phi, solve, qt, vt


def tpbvp_kernels(model: LinearModel, tol: float) -> list[Kernel]:
    p = _params(model)
    q, v = model.state_names
    horizon = _horizon(model, current=False)
    start, end = _interval(model, horizon)
    r0 = _pos(model, f"{q}0", "initial position", "state")
    v0 = _rate(model, f"{v}0", "initial rate", "state")
    rf = _pos(model, f"{q}f", "final position", "target")
    guards = _transfer_guards(model, p, horizon)
    steps, phi, solve, qt, vt = _transfer(model, p, start, end, tol)
    R0, V0, RF = r0.matrix(), v0.matrix(), rf.matrix()
    # the rate just after the first burn, Phi12^-1 (q_f - q_t - Phi11 q_0) (B-2): dv_i = w - v_0, and
    # the arrival rate Phi21 q_0 + Phi22 w + v_t (second row of B-1) reads w itself
    st_num, w = solve(RF - qt - phi[:3, :3] * R0, "w")
    st, w = let_matrix("w", w, "rate after the first burn (B-2)")
    steps = steps + [st_num]
    dvi = w - V0
    vT = phi[3:, :3] * R0 + phi[3:, 3:] * w + vt  # second row of (B-1)
    dvf = -vT  # = -q_d(T) of (B-6)
    eqs = ("B-1", "B-2", "B-6 at t = T (dv_f = -q_d(T))")
    units = model.rate_units
    dv_i = Arg("dv_i", (3,), units, "velocity change at the start", "output")
    dv_f = Arg("dv_f", (3,), units, "velocity change on arrival that zeroes the rate", "output")
    cost = Arg("cost", (1,), units, "two-burn cost ||dv_i||_1 + ||dv_f||_1", "output")
    common = dict(family=model.family, inputs=list(model.params) + horizon + [r0, v0, rf],
                  equations=eqs, generation_parameters=dict(model.generation_parameters, singular_tol=tol))
    k1 = Kernel(name=f"{model.family}_tpbvp", outputs=[dv_i, dv_f], steps=guards + steps + [st],
                results={"dv_i": sp.Matrix(dvi), "dv_f": dvf},
                summary=f"Two-point boundary value solution (rendezvous) of the {model.title} model.",
                **common)
    st2, dvf_s = let_matrix("dvf", dvf, "final velocity change")
    k2 = Kernel(name=f"{model.family}_twoburn_cost", outputs=[cost], steps=guards + steps + [st, st2],
                results={"cost": sp.Matrix([norm1(dvi) + norm1(dvf_s)])},
                summary=f"Two-burn cost of the {model.title} boundary value solution.",
                **common)
    return [k1, k2]


def vprofile_kernel(model: LinearModel, tol: float) -> Kernel:
    """Feedback velocity profile q_d(q) of (6-1): the rate that reaches q_f at the horizon."""
    p = _params(model)
    q, v = model.state_names
    horizon = _horizon(model, current=True)
    start, end = _interval(model, horizon)
    r = _pos(model, q, "current position", "state")
    rf = _pos(model, f"{q}f", "final position", "target")
    guards = _transfer_guards(model, p, horizon)
    steps, phi, solve, qt, _ = _transfer(model, p, start, end, tol)
    st_num, qd = solve(rf.matrix() - qt - phi[:3, :3] * r.matrix(), "qd")
    steps = steps + [st_num]
    out = Arg(f"{v}_d", (3,), model.rate_units, "desired rate", "output")
    return Kernel(
        name=f"{model.family}_vprofile",
        family=model.family,
        summary=f"Feedback velocity profile of the {model.title} model.",
        inputs=list(model.params) + horizon + [r, rf],
        outputs=[out],
        steps=guards + steps,
        results={out.name: qd},
        equations=("6-1", "B-6", "Phi12^-1(T)[q_f - q_t - Phi11(T) q] = Phi22(-T) Phi12^-1(-T) q + Phi12^-1(T)(q_f - q_t) (B-4)"),
        generation_parameters=dict(model.generation_parameters, singular_tol=tol),
    )
