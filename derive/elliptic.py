"""Relative motion about an elliptic target orbit in true anomaly ("YATH"; docs/derivations.md section 2).

Everything is derived here from the time-domain linearised equations (A-5):

1. the theta-domain model for x = [r; dr/dtheta] by the chain rule (this is where the dissertation's
   matrix form after (A-10) is wrong: the Coriolis terms are +-2, not +-2/(1 + e cos theta));
2. the change of variables r~ = (1 + e cos theta) r, which turns the model into
   r~'' = K r~ + G r~' with constant G and K depending on theta only through rho = 1 + e cos(theta);
3. a fundamental solution of that system by undetermined coefficients over trigonometric
   polynomials, their quotients by rho, and the same times J(theta) = int_theta0^theta rho^-2
   (the only non-elementary function of the solution; J = k^2 (t - t0));
4. Phi(theta, theta0) = T(theta)^-1 Psi(theta) Psi(theta0)^-1 T(theta0), the inverse by the
   adjugate with a determinant that depends on e only (Abel: the transformed system is traceless).

The result is valid for 0 <= e < 1, e = 0 included (no division by e survives).
"""
from __future__ import annotations

import functools
import itertools

import sympy as sp
from sympy.polys.matrices import DomainMatrix

theta, e, k = sp.symbols("theta e k", real=True)
_rho = sp.Symbol("rho", positive=True)  # 1 + e cos(theta) > 0 for 0 <= e < 1
_kp = sp.Symbol("k", positive=True)
C, S, Jsym = sp.symbols("C S J", real=True)  # cos(theta), sin(theta), J(theta)
C0, S0 = sp.symbols("C0 S0", real=True)  # cos(theta0), sin(theta0)


def rho_of(theta_: sp.Expr) -> sp.Expr:
    return 1 + e * sp.cos(theta_)


@functools.lru_cache(maxsize=None)
def theta_domain_model() -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]:
    """(A(theta), B(theta)) of x' = A x + B f for x = [r; r'], derived from (A-5).

    With omega = k^2 rho^2 (A-9): d/dt = omega d/dtheta, d^2/dt^2 = omega omega' d/dtheta +
    omega^2 d^2/dtheta^2 and k omega^(3/2) = mu / r_t^3.
    """
    r = sp.symbols("x y z", real=True)
    rp = sp.symbols("xp yp zp", real=True)
    rpp = sp.symbols("xpp ypp zpp", real=True)
    f = sp.symbols("fx fy fz", real=True)
    rho_p = -e * sp.sin(theta)  # d rho / d theta
    w = _kp**2 * _rho**2
    wp = 2 * _kp**2 * _rho * rho_p
    wdot = w * wp  # d omega / dt
    vel = [w * q for q in rp]  # time derivatives
    acc = [w * wp * q1 + w**2 * q2 for q1, q2 in zip(rp, rpp)]
    mu_r3 = _kp * w ** sp.Rational(3, 2)
    eqs = [
        acc[0] - 2 * mu_r3 * r[0] - w**2 * r[0] - wdot * r[1] - 2 * w * vel[1] - f[0],
        acc[1] + mu_r3 * r[1] - w**2 * r[1] + wdot * r[0] + 2 * w * vel[0] - f[1],
        acc[2] + mu_r3 * r[2] - f[2],
    ]
    sol = sp.solve(eqs, rpp, dict=True)[0]
    state = sp.Matrix(list(r) + list(rp))
    rhs = sp.Matrix(list(rp) + [sp.simplify(sol[q]) for q in rpp])
    sub = {_rho: rho_of(theta), _kp: k}
    A = rhs.jacobian(state).applyfunc(lambda v: sp.simplify(v.subs(sub)))
    B = rhs.jacobian(sp.Matrix(f)).applyfunc(lambda v: sp.simplify(v.subs(sub)))
    return sp.ImmutableMatrix(A), sp.ImmutableMatrix(B)


@functools.lru_cache(maxsize=None)
def transformed_model() -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix]:
    """(K, G) with r~'' = K r~ + G r~' for r~ = rho r, in terms of C = cos(theta), S = sin(theta)."""
    A, _ = theta_domain_model()
    A21, A22 = A[3:, :3], A[3:, 3:]
    rho = rho_of(theta)
    rt = sp.Matrix(sp.symbols("xt yt zt", real=True))
    rtp = sp.Matrix(sp.symbols("xtp ytp ztp", real=True))
    rho_p, rho_pp = sp.diff(rho, theta), sp.diff(rho, theta, 2)
    r = rt / rho
    rp = (rtp - rho_p * r) / rho
    rpp = A21 * r + A22 * rp
    rtpp = rho * rpp + 2 * rho_p * rp + rho_pp * r
    K = rtpp.jacobian(rt).applyfunc(sp.simplify)
    G = rtpp.jacobian(rtp).applyfunc(sp.simplify)
    to_cs = {sp.cos(theta): C, sp.sin(theta): S}
    K = K.applyfunc(lambda v: sp.simplify(v.subs(to_cs)))
    G = G.applyfunc(lambda v: sp.simplify(v.subs(to_cs)))
    if G.free_symbols or any(v.has(theta) for v in K):
        raise AssertionError("transformed elliptic model is not of the expected form")
    return sp.ImmutableMatrix(K), sp.ImmutableMatrix(G)


def _d(expr: sp.Expr) -> sp.Expr:
    """d/dtheta of an expression in C, S and J (J' = 1/rho^2)."""
    rho = 1 + e * C
    return sp.diff(expr, C) * (-S) + sp.diff(expr, S) * C + sp.diff(expr, Jsym) / rho**2


def _ansatz() -> list[sp.Expr]:
    rho = 1 + e * C
    mons = []
    for deg in range(4):
        for j in (0, 1):
            if j <= deg:
                mons.append(C ** (deg - j) * S**j)
    return mons + [m * Jsym for m in mons] + [1 / rho, C / rho, S / rho]


def _blocks(K: sp.Matrix, G: sp.Matrix) -> list[list[int]]:
    """Groups of components coupled through K or G (connected components)."""
    n = K.rows
    groups = [{i} for i in range(n)]
    for i, j in itertools.product(range(n), repeat=2):
        if i != j and (K[i, j] != 0 or G[i, j] != 0):
            gi = next(g for g in groups if i in g)
            gj = next(g for g in groups if j in g)
            if gi is not gj:
                gi |= gj
                groups.remove(gj)
    return [sorted(g) for g in groups]


def _reduce_cs(poly_expr: sp.Expr) -> sp.Expr:
    """Reduce a polynomial in C, S modulo S^2 + C^2 - 1 (degree in S at most 1)."""
    p = sp.Poly(sp.expand(poly_expr), S)
    return sp.expand(p.rem(sp.Poly(S**2 + C**2 - 1, S)).as_expr())


def _block_solutions(K: sp.Matrix, G: sp.Matrix, idx: list[int]) -> list[list[sp.Expr]]:
    """A fundamental set (2 len(idx) solutions) of the sub-system on components ``idx``."""
    mons = _ansatz()
    m = len(idx)
    coeffs = [sp.symbols(f"c{i}_0:{len(mons)}") for i in range(m)]
    X = [sum(c * b for c, b in zip(cs, mons)) for cs in coeffs]
    rho = 1 + e * C
    eqs = []
    for a, i in enumerate(idx):
        res = _d(_d(X[a])) - sum(K[i, j] * X[b] + G[i, j] * _d(X[b]) for b, j in enumerate(idx))
        num = sp.numer(sp.together(res * rho**4))
        num = _reduce_cs(num)
        eqs.extend(sp.Poly(num, C, S, Jsym).coeffs())
    unknowns = [c for cs in coeffs for c in cs]
    M, _ = sp.linear_eq_to_matrix(eqs, unknowns)
    dM = DomainMatrix.from_Matrix(M).to_field()
    null = dM.nullspace().to_Matrix()
    candidates = []
    for r in range(null.rows):
        v = null.row(r)
        den = sp.lcm([sp.fraction(sp.together(x))[1] for x in v])
        v = [sp.cancel(x * den) for x in v]
        content = sp.gcd_list([x for x in v if x != 0])
        v = [sp.factor(sp.cancel(x / content)) for x in v]
        sols = [sp.expand(sum(v[a * len(mons) + q] * mons[q] for q in range(len(mons)))) for a in range(m)]
        if any(s != 0 for s in sols):
            candidates.append(sols)
    # keep a maximal independent set: the state [X; X'] at one generic point, J = 0
    point = {e: sp.Rational(1, 3), C: sp.Rational(3, 5), S: sp.Rational(4, 5), Jsym: 0}
    chosen, rows = [], sp.zeros(0, 2 * m)
    for sols in sorted(candidates, key=lambda s: (sp.count_ops(s), str(s))):
        vec = sp.Matrix([[sp.simplify(s.subs(point)) for s in sols] + [sp.simplify(_d(s).subs(point)) for s in sols]])
        trial = rows.col_join(vec)
        if trial.rank() > rows.rows:
            rows, chosen = trial, chosen + [sols]
        if len(chosen) == 2 * m:
            break
    if len(chosen) != 2 * m:
        raise AssertionError(f"elliptic model: found {len(chosen)} of {2 * m} solutions for block {idx}")
    return chosen


@functools.lru_cache(maxsize=None)
def fundamental_matrix() -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix, sp.Expr]:
    """(Psi, adj(Psi0), det(Psi0)) for the transformed state [r~; r~'].

    Psi is in C, S, J; Psi0 = Psi at theta0 (C0, S0, J = 0); Psi0^-1 = adj / det with det a
    function of e only.
    """
    K, G = transformed_model()
    n = K.rows
    Psi = sp.zeros(2 * n, 2 * n)
    col = 0
    for idx in _blocks(sp.Matrix(K), sp.Matrix(G)):
        for sols in _block_solutions(sp.Matrix(K), sp.Matrix(G), idx):
            for a, i in enumerate(idx):
                Psi[i, col] = sols[a]
                Psi[n + i, col] = sp.expand(_d(sols[a]))
            col += 1
    Psi0 = Psi.subs({C: C0, S: S0, Jsym: 0})
    Psi0 = Psi0.applyfunc(lambda v: sp.cancel(v))
    det = sp.factor(_reduce_cs(sp.cancel(Psi0.det(method="berkowitz")).subs({C0: C, S0: S})))
    if det.free_symbols - {e}:
        raise AssertionError(f"det Psi0 should depend on e only, got {det}")
    if det.subs(e, 0) == 0:
        raise AssertionError("fundamental matrix degenerates at e = 0")
    adj = Psi0.adjugate().applyfunc(lambda v: sp.factor(sp.cancel(v)))
    return sp.ImmutableMatrix(Psi), sp.ImmutableMatrix(adj), det


def elapsed_j(e_: sp.Expr, theta0_: sp.Expr, theta_: sp.Expr, tag: str = "") -> tuple[list, sp.Expr, dict]:
    """Steps for J = int_theta0^theta dtheta / (1 + e cos theta)^2 = (M - M0) / (1 - e^2)^(3/2),
    and for the trigonometric values the STM needs, from two sincos and one atan2.

    J is k^2 (t - t0), Kepler's equation in true anomaly. Everything comes from the half angle
    of the start, theta0 / 2, and the half span, d / 2 with d = theta - theta0 (whole revolutions
    included): cos and sin of theta0 by the double angle, cos(d), sin(d) and the increments
    cos(theta) - cos(theta0), sin(theta) - sin(theta0) by the addition theorems with 1 - cos(d) =
    2 sin^2(d/2), so that they keep their relative precision for short spans.

    Eccentric anomaly: tan(E/2) = kappa tan(theta/2), kappa = sqrt((1 - e)/(1 + e)), so the
    angle of cos(E/2) + i sin(E/2) is that of cos(theta/2) + i kappa sin(theta/2); rotated by
    -theta/2 and divided by (1 + kappa)/2, that is 1 + g e^{-i theta}, g = (1 - kappa)/(1 + kappa) =
    e / (1 + sqrt(1 - e^2)) < 1. Its angle, (E - theta)/2, is in (-pi/2, pi/2) (a positive real
    part), so the increment over the span is the angle of
    (1 + g e^{-i theta})(1 + g e^{i theta0}) = [1 + g (cos theta + cos theta0) + g^2 cos d]
    - i g [(sin theta - sin theta0) + g sin d], in (-pi, pi), which atan2 gives exactly: no
    revolution count and no rounding function, and dE = d + 2 atan2(...) holds over any number
    of revolutions. The imaginary part is built from the increments, so dE keeps its relative
    precision for short spans too.

    Mean anomaly: M = E - e sin E with sin E = sqrt(1 - e^2) sin(theta) / rho, rho = 1 + e cos theta:
    dM = dE - e sqrt(1 - e^2) (sin theta rho0 - sin theta0 rho) / (rho rho0), and
    sin theta rho0 - sin theta0 rho = (sin theta - sin theta0) + e sin d. The subtraction costs at
    most a factor rho / (1 - e^2) <= 1 / (1 - e) of relative precision (near perigee).
    rho = (1 - e) + 2 e cos^2(theta/2) (no cancellation near apogee).

    Returns (steps, J, symbols) with the symbols of cos, sin of theta0 and theta, their increments,
    rho, 1/rho at both ends and 1/rho - 1/rho0 (keys c0, s0, c, s, dc, ds, rho0, rho, q0, q, dq).
    """
    from apogen.derive.ir import let

    n = {x: sp.Symbol(f"{x}{tag}", real=True) for x in (
        "jspan", "jch0", "jsh0", "jchd", "jshd", "jbeta", "c0", "s0", "sind", "vd", "dc", "ds", "c", "s",
        "jch1", "rho0", "rho", "q0", "q", "dq", "jgam", "jde", "jdm", "jt")}
    d = n["jspan"]
    g = n["jgam"]
    steps = [
        let([(d, theta_ - theta0_)], "the span theta - theta0 (any number of revolutions)"),
        let([(n["jch0"], sp.cos(theta0_ / 2)), (n["jsh0"], sp.sin(theta0_ / 2)),
             (n["jchd"], sp.cos(d / 2)), (n["jshd"], sp.sin(d / 2)),
             (n["jbeta"], sp.sqrt((1 - e_) * (1 + e_)))],
            "half angles of theta0 and of the span; sqrt(1 - e^2)"),
        let([
            (n["c0"], (n["jch0"] - n["jsh0"]) * (n["jch0"] + n["jsh0"])), (n["s0"], 2 * n["jsh0"] * n["jch0"]),
            (n["sind"], 2 * n["jshd"] * n["jchd"]), (n["vd"], 2 * n["jshd"] ** 2),  # sin(d), 1 - cos(d)
            (n["dc"], -(n["c0"] * n["vd"] + n["s0"] * n["sind"])),  # cos(theta) - cos(theta0)
            (n["ds"], n["c0"] * n["sind"] - n["s0"] * n["vd"]),  # sin(theta) - sin(theta0)
            (n["c"], n["c0"] + n["dc"]), (n["s"], n["s0"] + n["ds"]),
            (n["jch1"], n["jch0"] * n["jchd"] - n["jsh0"] * n["jshd"]),  # cos(theta/2)
            (n["rho0"], (1 - e_) + 2 * e_ * n["jch0"] ** 2), (n["rho"], (1 - e_) + 2 * e_ * n["jch1"] ** 2),
            (n["q0"], 1 / n["rho0"]), (n["q"], 1 / n["rho"]),
            (n["dq"], -e_ * n["dc"] * n["q"] * n["q0"]),  # 1/rho - 1/rho0
            (g, e_ / (1 + n["jbeta"])),
        ], "cos, sin of theta0 and theta and their increments over the span; rho, 1/rho"),
        let([(n["jde"], d + 2 * sp.atan2(-g * (n["ds"] + g * n["sind"]),
                                         1 + g * (n["c"] + n["c0"]) + g**2 * (1 - n["vd"])))],
            "eccentric anomaly increment dE = d + 2 [(E - theta)/2 - (E0 - theta0)/2]"),
        let([(n["jdm"], n["jde"] - e_ * n["jbeta"] * (n["ds"] + e_ * n["sind"]) * n["q"] * n["q0"])],
            "mean anomaly increment dM = dE - e (sin E - sin E0)"),
        let([(n["jt"], n["jdm"] / ((1 - e_) * (1 + e_) * n["jbeta"]))], "J = dM / (1 - e^2)^(3/2)"),
    ]
    return steps, n["jt"], n


def transform(e_: sp.Expr, c: sp.Expr, s: sp.Expr, rho: sp.Expr | None = None) -> tuple[sp.Matrix, sp.Matrix]:
    """T and T^-1 with [r~; r~'] = T [r; r'], at the anomaly whose cos, sin are c, s.

    ``rho`` may be given as a symbol holding 1 + e c computed more accurately.
    """
    rho = 1 + e_ * c if rho is None else rho
    rho_p = -e_ * s
    I3, Z3 = sp.eye(3), sp.zeros(3)
    T = sp.Matrix(sp.BlockMatrix([[rho * I3, Z3], [rho_p * I3, rho * I3]]))
    Tinv = sp.Matrix(sp.BlockMatrix([[I3 / rho, Z3], [-rho_p / rho**2 * I3, I3 / rho]]))
    return T, Tinv


_dC, _dS, _q, _q0, _dq = sp.symbols("dC dS q q0 dq", real=True)


@functools.lru_cache(maxsize=None)
def fundamental_increment() -> sp.ImmutableMatrix:
    """Psi(theta) - Psi(theta0) as a polynomial with no constant term in the increments.

    With q = 1/rho, every entry of Psi is a polynomial f(C, S, J, q); the increment
    f(C0 + dC, S0 + dS, J, q0 + dq) - f(C0, S0, 0, q0) is expanded exactly, so that every term
    carries a factor dC, dS, J or dq. Evaluated with accurately computed increments this keeps
    Phi = I + (Psi - Psi0) Psi0^-1 accurate for short spans, in single precision too.
    """
    Psi, _, _ = fundamental_matrix()
    Psi = Psi.applyfunc(lambda v: sp.expand(v.subs(1 + e * C, 1 / _q).subs(e * C + 1, 1 / _q)))
    if any(x.has(1 + e * C) for x in Psi):
        raise AssertionError("Psi is not polynomial in C, S, J, 1/rho")
    new = {C: C0 + _dC, S: S0 + _dS, _q: _q0 + _dq}
    old = {C: C0, S: S0, Jsym: 0, _q: _q0}
    return sp.ImmutableMatrix(Psi.applyfunc(lambda v: sp.expand(v.subs(new) - v.subs(old))))


def stm_steps(e_: sp.Expr, theta0_: sp.Expr, theta_: sp.Expr, tag: str = "") -> tuple[list, sp.Matrix]:
    """Steps defining Phi(theta, theta0) for [r; dr/dtheta], and Phi in terms of their symbols.

    Phi = T(theta)^-1 [I + (Psi(theta) - Psi(theta0)) Psi(theta0)^-1] T(theta0), with the
    increments of cos, sin and 1/rho and J from :func:`elapsed_j` (two sincos, one atan2 and a
    square root; no cancellation for short spans).
    """
    from apogen.derive.ir import let_matrix

    _, adj, det = fundamental_matrix()
    dPsi = fundamental_increment()
    steps, jt, n = elapsed_j(e_, theta0_, theta_, tag)
    sub = {C0: n["c0"], S0: n["s0"], _dC: n["dc"], _dS: n["ds"], _q0: n["q0"], _dq: n["dq"], Jsym: jt, e: e_}
    dpsi_step, dpsi = let_matrix(f"dpsi{tag}", dPsi.subs(sub), "Psi(theta) - Psi(theta0)")
    inv_step, psi0inv = let_matrix(f"psi0inv{tag}", (adj / det).subs(sub),
                                   "Psi(theta0)^-1 = adj / det, det = 1 - e^2")
    _, Tinv = transform(e_, n["c"], n["s"], n["rho"])
    T0, _ = transform(e_, n["c0"], n["s0"], n["rho0"])
    phi = Tinv * (sp.eye(6) + dpsi * psi0inv) * T0
    return [*steps, dpsi_step, inv_step], phi
