"""Kernels evaluating the LQ series S^(k)(t) and their gains, from :mod:`derive.lq` terms."""
from __future__ import annotations

import dataclasses
from fractions import Fraction

import numpy as np
import sympy as sp

from apogen.derive import envelope, lq, series as ser
from apogen.derive.ir import Arg, Guard, Kernel, let, let_matrix, solve
from apogen.derive.certify import certify_solves
from apogen.derive.linalg import guarded_inverse

#: grid points of the generation-time certificates of the solves (derive/certify.py)
TAU_GRID = 60
THETA_GRID = 101
SPAN_GRID = 51
TF_GRID = 8


def _power_steps(needed: set[tuple[int, int]], tau: sp.Expr, sf: sp.Expr) -> tuple[list, dict]:
    """Re, Im of e^{i(m tau + p s_f)} for the needed (m, p), by recurrence from cos, sin."""
    ct, st, cw, sw = (sp.Symbol(n, real=True) for n in ("ctau", "stau", "csf", "ssf"))
    steps = [let([(ct, sp.cos(tau)), (st, sp.sin(tau)), (cw, sp.cos(sf)), (sw, sp.sin(sf))],
                 "cos, sin of the time to go tau = t - t_f and of t_f")]
    mmax = max((abs(m) for m, _ in needed), default=0)
    pmax = max((abs(p) for _, p in needed), default=0)
    e = {0: (sp.Integer(1), sp.Integer(0)), 1: (ct, st)}
    w = {0: (sp.Integer(1), sp.Integer(0)), 1: (cw, sw)}
    pairs = []
    for name, table, top, base in (("etau", e, mmax, (ct, st)), ("wsf", w, pmax, (cw, sw))):
        for k in range(2, top + 1):
            r, i = sp.Symbol(f"{name}{k}r", real=True), sp.Symbol(f"{name}{k}i", real=True)
            pr, pi = table[k - 1]
            pairs.append((r, pr * base[0] - pi * base[1]))
            pairs.append((i, pr * base[1] + pi * base[0]))
            table[k] = (r, i)
    steps.append(let(pairs, "e^{i k tau}, e^{i k t_f} by complex multiplication"))
    out, prod = {}, []
    for m, p in sorted(needed):
        er, ei = e[abs(m)][0], e[abs(m)][1] * (1 if m >= 0 else -1)
        wr, wi = w[abs(p)][0], w[abs(p)][1] * (1 if p >= 0 else -1)
        if m == 0:
            out[(m, p)] = (wr, wi)
        elif p == 0:
            out[(m, p)] = (er, ei)
        else:
            r, i = sp.Symbol(f"ew_{m}_{p}r".replace("-", "m"), real=True), sp.Symbol(f"ew_{m}_{p}i".replace("-", "m"), real=True)
            prod += [(r, er * wr - ei * wi), (i, er * wi + ei * wr)]
            out[(m, p)] = (r, i)
    steps.append(let(prod, "e^{i (m tau + p t_f)}"))
    return steps, out


def series_kernel(problem: lq.LQProblem, method: str, order: int, X: ser.Mat, tol: float, gain,
                  equations, doc: str, gen_params: dict, fixed_end: tuple[float, float] | None = None,
                  names: tuple[str, str] = ("t", "tf"), units: str = "s",
                  gain_doc: tuple[str, str] = ("input / state", "gain R^-1 B^T S"), notes: tuple = (),
                  time_bound: float | None = None, span: float | None = None) -> Kernel:
    """S^(k) = V U^-1 from the series partial sum X (or S directly for HC case 1).

    ``gain(tau)`` gives the matrix G with K = G S (R^-1 B^T, possibly depending on tau). With
    ``fixed_end = (start, end)`` the horizon is fixed at generation and the kernel takes only the
    current value of the independent variable, which must lie in [start, end].
    """
    n = problem.n
    b = None if time_bound is None else (-float(time_bound), float(time_bound))
    within = "" if b is None else f", |.| <= {time_bound:g}"
    t = Arg(names[0], (), units, f"current value of the independent variable (the series is exact at the end){within}",
            "time", bound=b)
    ts = t.symbols()[0]
    tau_s = sp.Symbol("tau", real=True)
    if fixed_end is None:
        tf = Arg(names[1], (), units, f"end of the horizon{within}", "time", bound=b)
        inputs, tfs, guards = [t, tf], tf.symbols()[0], []
        if span is not None:
            guards = [Guard(sp.And(tfs - ts >= 0, tfs - ts <= sp.Float(span)), "ERR_DOMAIN",
                            f"0 <= {names[1]} - {names[0]} <= {span:g} {units} (the horizon of the series)")]
    else:
        # the horizon is the envelope of t: the series is certified (and bounded) there only
        t = dataclasses.replace(t, doc=f"{t.doc}; within the horizon [{fixed_end[0]:.10g}, {fixed_end[1]:.10g}]",
                                bound=(float(fixed_end[0]), float(fixed_end[1])))
        inputs, tfs, guards = [t], sp.Float(fixed_end[1], 17), []
    tau = ts - tfs
    entries = [x for r in X for x in r]
    steps, powers = _power_steps(ser.needed_powers(entries), tau, tfs)
    steps = guards + [let([(tau_s, tau)], "tau = t - t_f (negative before the end)")] + steps
    step, Xs = let_matrix("x", sp.Matrix(len(X), len(X[0]), [ser.to_sympy(x, tau_s, powers) for x in entries]),
                          f"the series partial sum of order {order}")
    steps.append(step)
    if method == "hc1":
        S = Xs
    elif n <= 3:
        inv_steps, Uinv = guarded_inverse("uinv", Xs[:n, :], tol, "U")
        steps += inv_steps
        S = Xs[n:, :] * Uinv
    else:  # S U = V  <=>  (U D)^T S^T = (V D)^T for any diagonal D
        # Each row of S is its own right-hand side. D scales every column of U to a largest
        # entry of 1, so that the partial pivoting of the elimination chooses pivots by their size
        # relative to their column. Without it, a U whose columns differ by orders of magnitude
        # (the elliptic final approach: 1 against 1e11) gets pivots in the wrong order, and the
        # back substitution forms the small rows of S (the gain's rows) as differences of large
        # numbers: S stays normwise accurate, but K = R^-1 B^T S does not (docs/derivations.md 6.3).
        U, V = Xs[:n, :], Xs[n:, :]
        cmax = [sp.Max(*[sp.Abs(U[i, j]) for i in range(n) if U[i, j] != 0] or [sp.Integer(0)]) for j in range(n)]
        if any(m == 0 for m in cmax):
            raise ValueError(f"{problem.name}: U has a zero column, S = V U^-1 does not exist")
        live = [j for j in range(n) if not cmax[j].is_number]  # a constant column keeps its scale
        colmax = {j: sp.Symbol(f"ucolmax{j}", real=True) for j in live}
        if live:
            steps.append(let([(colmax[j], cmax[j]) for j in live], "largest magnitude in each column of U"))
            steps.append(Guard(sp.And(*[colmax[j] > 0 for j in live]), "ERR_SINGULAR", "no column of U is zero"))
        D = sp.diag(*[1 / colmax[j] if j in colmax else 1 / cmax[j] for j in range(n)])
        sv, St = solve("sol", (U * D).T, (V * D).T, tol,
                       "S^T = (U D)^-T (V D)^T by elimination (fixed cost), D equilibrating U's columns")
        steps.append(sv)
        S = St.T
    st, S = let_matrix("s", S, "S^(k) = V U^-1")
    steps.append(st)
    K = sp.Matrix(gain(tau_s)) * S
    out_s = Arg("S", (n, n), "cost / state^2", f"Riccati matrix approximation S^({order})(t)", "output")
    out_k = Arg("K", (K.rows, n), gain_doc[0], gain_doc[1], "output")
    return Kernel(
        name=f"lq_{problem.name}_{method}_k{order}", family=f"lq_{problem.name}",
        summary=f"{doc}, order {order}.", inputs=inputs, outputs=[out_s, out_k], steps=steps,
        results={"S": sp.Matrix(list(S)), "K": sp.Matrix(list(K))}, equations=equations,
        generation_parameters=dict(gen_params, method=method, order=order), notes=tuple(notes),
    )


def lti_gain_kernel(inst, tol: float) -> Kernel:
    """S(tau) and K = R^-1 B^T S of one configured CWH LQ instance (eq. 7-3), tau = t_f - t."""
    from apogen.derive import cwh
    from apogen.derive.lq_lti import riccati_steps

    n = sp.Rational(inst.n)
    A, B = cwh.system_matrices(n)
    Q = sp.diag(*[sp.Rational(v) for v in inst.q])
    R = sp.diag(*[sp.Rational(v) for v in inst.r])
    Sf = sp.diag(*[sp.Rational(v) for v in inst.sf])
    # every exponential of the modal form decays with tau: S(tau) is bounded for any tau >= 0; the
    # configured horizon tf is the certified upper end of the time to go
    tf = float(inst.tf)
    if not envelope.HORIZON_MIN_S <= tf <= envelope.LQ_TAU_MAX_S:
        raise ValueError(f"lq.{inst.name}.tf: must be in [{envelope.HORIZON_MIN_S:g}, {envelope.LQ_TAU_MAX_S:g}] s")
    tau = Arg("tau", (), "s", f"time to go t_f - t, 0 to the horizon t_f = {tf:.10g} s", "time", bound=(0.0, tf))
    ts = tau.symbols()[0]
    steps, S, K = riccati_steps(A, B, Q, R, Sf, ts, tol)
    k = Kernel(
        name=f"lq_{inst.name}_gain", family="lq_cwh",
        summary=f"Finite-horizon LQ Riccati matrix and gain, CWH, {inst.doc or inst.name}.",
        inputs=[tau],
        outputs=[Arg("S", (6, 6), "cost / state^2", "Riccati matrix S(t_f - tau), symmetric", "output"),
                 Arg("K", (3, 6), "(m/s^2) / state", "gain K = R^-1 B^T S; u = -K x, x = [r; v]", "output")],
        steps=steps,
        results={"S": sp.Matrix(list(S)), "K": sp.Matrix(list(K))},
        equations=("4-15", "7-1", "7-2", "7-3 (modal form of the Hamiltonian STM, decaying exponentials only)"),
        generation_parameters={"n": inst.n, "q_diag": list(inst.q), "r_diag": list(inst.r), "sf_diag": list(inst.sf),
                               "tf": inst.tf, "units": {"n": "rad/s", "tf": "s"}, "solve_tol": tol},
    )
    grid = [0.0] + [float(x) for x in np.geomspace(envelope.HORIZON_MIN_S, tf, TAU_GRID)]
    return certify_solves(k, [{"tau": x} for x in grid],
                          f"tau in [0, {tf:.10g}] s (0 and a geometric grid from {envelope.HORIZON_MIN_S:g} s)")


def two_dof_kernels(series_cfg, tol: float, time_bound: float, span: float) -> list[Kernel]:
    """PI and HC cases 1-3 of the Table 7-1 example, one kernel per method and order; t and t_f
    within +-time_bound, 0 <= t_f - t <= span. The system's only time dependence is sin t, so the
    partial sums are polynomials in t - t_f times e^{i p t_f}: the singularity guard of U is
    certified on a grid of t_f - t over the span and of t_f over one period 2 pi."""
    p = lq.two_dof_example()
    frac = lambda h: Fraction(h).limit_denominator(1000)  # noqa: E731
    c = series_cfg
    methods = [
        ("pi", lq.picard(p, c.pi_order), None, ("7-1", "7-2", "7-4 to 7-6 (Picard iteration)"), "Picard iteration"),
        ("hc1", lq.hc1(p, c.hc1_order, frac(c.hc1_h)), c.hc1_h, ("7-8", "7-9", "Appendix C"), "HC case 1"),
        ("hc2", lq.hc2(p, c.hc2_order, frac(c.hc2_h)), c.hc2_h, ("7-10", "7-11", "Appendix D"), "HC case 2"),
        ("hc3", lq.hc3(p, c.hc3_order, frac(c.hc3_h)), c.hc3_h, ("7-10", "7-12", "Appendix E"), "HC case 3"),
    ]
    out = []
    grid = [{"t": tf - d, "tf": tf} for d in np.linspace(0.0, span, SPAN_GRID)
            for tf in np.linspace(0.0, 2 * np.pi, TF_GRID, endpoint=False)]
    for method, terms, h, eqs, doc in methods:
        gp = {"system": "Table 7-1: A = [[0, 1], [sin t, 0]], B = [0; 1], Q = R = S_f = I"}
        if h is not None:
            gp["h"] = str(frac(h))
        for k, X in enumerate(lq.partial_sums(terms)):
            kern = series_kernel(p, method, k, X, tol, lambda tau: [[0, 1]], eqs,
                                 f"2-DOF LTV example, {doc}", gp, time_bound=time_bound, span=span)
            out.append(certify_solves(kern, grid, f"t_f - t in [0, {span:g}] s and t_f over one period"))
    return out


def elliptic_final_approach_kernels(c, tol: float) -> list[Kernel]:
    """HC case 2 of the section 7.5 final approach (Table 7-7), orders 0..c.order."""
    import numpy as np

    from apogen.derive import lq_elliptic

    p, fit_err = lq_elliptic.problem(c)
    th0, thf = float(np.deg2rad(c.theta0_deg)), float(np.deg2rad(c.thetaf_deg))
    kk, e = sp.Float(c.k, 17), sp.Float(c.e, 17)
    Rinv = sp.diag(*[1 / sp.Float(v, 17) for v in c.r])

    def gain(tau):  # K = R_theta^-1 B_theta^T S = R^-1 S[3:, :] / omega, omega = k^2 rho^2
        omega = kk**2 * (1 + e * sp.cos(thf + tau)) ** 2
        return sp.zeros(3, 3).row_join(Rinv / omega)

    gp = {"e": c.e, "k": c.k, "theta0_deg": c.theta0_deg, "thetaf_deg": c.thetaf_deg, "q_diag": list(c.q),
          "r_diag": list(c.r), "sf_diag": list(c.sf), "h": c.h, "chebyshev_degree": c.cheb_degree,
          "chebyshev_max_rel_error": fit_err,
          "weights": "time-domain on [r; v]: Q_theta = T'QT/omega, R_theta = R/omega (docs/departures.md B13)"}
    notes = (("the columns of U are equilibrated before the elimination, so that the rows of S that make K "
              "(about 1e-10 of max|S|) keep their relative precision: with the default [lq_elliptic] "
              "parameters in double, K is within 5e-14 of max|K| over the whole horizon (4e-12 per entry "
              "above the round-off of max|K|), against the series in 50 digits (docs/derivations.md 6.3)"),)
    out = []
    grid = [{"theta": float(x)} for x in np.linspace(th0, thf, THETA_GRID)]
    for k, X in enumerate(lq.partial_sums(lq.hc2(p, c.order, c.h))):
        out.append(lambda k=k, X=X: series_kernel(p, "hc2", k, X, tol, gain, ("7-10", "7-11", "Appendix D", "Table 7-7"),
                                 "Elliptic final approach (section 7.5), HC case 2", gp, fixed_end=(th0, thf),
                                 names=("theta", "thetaf"), units="rad",
                                 gain_doc=("(m/s^2) / state", "gain: f = -K [r; dr/dtheta], f in m/s^2"),
                                 notes=notes))
    return [certify_solves(make(), grid, f"the horizon [{th0:.10g}, {thf:.10g}] rad (uniform grid)") for make in out]
