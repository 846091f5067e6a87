"""A kernel's own formula evaluated in high precision (mpmath), step by step, from its IR.

The self-test's golden vectors and the tests use it.

This separates the two sources of error of a generated function: the formula (checked against
independent numerics elsewhere) and the double or float arithmetic that evaluates it. Where the
C misses its target although the formula is right, the difference between the C and this
evaluation is the round-off, and its growth (e.g. as e -> 1) marks the edge of the domain that
status 0 can certify.
"""
from __future__ import annotations

import mpmath
import sympy as sp

from apogen.derive import plan_solver
from apogen.derive.ir import STATUS_CODES, Guard, Kernel, Let, Plan, Solve


class _Evaluator:
    def __init__(self, kernel: Kernel, dps: int):
        self.kernel, self.dps = kernel, dps
        self._fns: dict = {}

    def _fn(self, expr):
        key = id(expr)
        if key not in self._fns:
            syms = sorted(expr.free_symbols, key=lambda s: s.name)
            self._fns[key] = (syms, sp.lambdify(syms, expr, modules="mpmath", docstring_limit=0))
        return self._fns[key]

    def value(self, expr, env):
        expr = sp.sympify(expr)
        if expr.is_Number:
            return mpmath.mpf(sp.Float(expr, self.dps + 5)) if expr.is_real else expr
        syms, f = self._fn(expr)
        return f(*[env[s] for s in syms])

    def run(self, inputs: dict) -> tuple[int, dict]:
        """(status, {output name: [values]}) for ``inputs`` {argument name: value or sequence}."""
        env = {}
        for a in self.kernel.inputs:
            vals = inputs[a.name]
            vals = [vals] if not a.shape else list(vals)
            for s, v in zip(a.symbols(), vals):
                env[s] = mpmath.mpf(v)
        for step in self.kernel.steps:
            if isinstance(step, Let):
                for s, e in zip(step.symbols, step.exprs):
                    env[s] = self.value(e, env)
            elif isinstance(step, Guard):
                if not bool(self.value(step.condition, env)):
                    return STATUS_CODES[step.status], {}
            elif isinstance(step, Solve):
                a = mpmath.matrix([[self.value(step.a[i, j], env) for j in range(step.a.cols)]
                                   for i in range(step.a.rows)])
                b = mpmath.matrix([[self.value(step.b[i, j], env) for j in range(step.b.cols)]
                                   for i in range(step.b.rows)])
                m = step.b.cols
                cols = [mpmath.lu_solve(a, b.column(j)) for j in range(m)]
                for k, s in enumerate(step.x):
                    env[s] = cols[k % m][k // m]
            elif isinstance(step, Plan):
                ok, vals = run_plan(self, step, env)
                if not ok:
                    return STATUS_CODES[step.status], {}
                env.update(zip(step.x, vals))
        return 0, {name: [self.value(e, env) for e in m] for name, m in self.kernel.results.items()}


def run_plan(ev, step: Plan, env) -> tuple[bool, list]:
    """The Plan step's solver in the current mpmath precision: (certified, results)."""
    vals = {name: [ev.value(e, env) for e in es] for name, es in step.operands()}
    nr, nc = step.gamma.shape
    phi = [vals["phi"][r * nr:(r + 1) * nr] for r in range(nr)]
    gam = [vals["gamma"][r * nc:(r + 1) * nc] for r in range(nr)]
    keepout = None
    if step.keepout_intervals:
        nv = vals["ko_normals"]
        keepout = {"rel0": vals["ko_rel0"], "normals": [nv[3 * f:3 * f + 3] for f in range(step.keepout_intervals)],
                   "rhs": vals["ko_rhs"], "slack_bound": vals["ko_slack"][0], "weight": vals["ko_weight"][0],
                   "on": vals["ko_on"][0]}
    ok, first, dv, gap, second = plan_solver.solve(
        phi, gam, vals["x0"], vals["xf"], vals["h"][0], vals["intervals"][0], vals["upper"], vals["lower"],
        vals["scale"], nodes=step.nodes, iterations=step.iterations, tol_residual=step.tol_residual,
        tol_gap=step.tol_gap, gap_floor=step.gap_floor, mu_floor=step.mu_floor, gap_rounding=step.gap_rounding,
        regularization=step.regularization, keepout=keepout,
        ar=plan_solver.Arith(sqrt=mpmath.sqrt, num=mpmath.mpf))
    return ok, list(first) + [dv, gap] + list(second)


def evaluate(kernel: Kernel, inputs: dict, dps: int = 50) -> tuple[int, dict]:
    """The kernel's status and outputs at ``inputs``, evaluated with ``dps`` significant digits."""
    with mpmath.workdps(dps):
        return _Evaluator(kernel, dps).run(inputs)


def evaluator(kernel: Kernel, dps: int = 50):
    """A reusable ``inputs -> (status, outputs)`` (lambdified once) at ``dps`` digits."""
    ev = _Evaluator(kernel, dps)

    def f(inputs: dict):
        with mpmath.workdps(dps):
            return ev.run(inputs)
    return f


class Result(tuple):
    """``(status, outputs, state)`` of :func:`program`: outputs {name: [values]} (zeros when the
    status is not 0, as the C leaves them) and the state after the call ({member: [values]}: the
    state given, updated by the kernel's state results on success; None for a kernel without a
    state called without one)."""

    __slots__ = ()

    def __new__(cls, status: int, outputs: dict, state: dict | None):
        return super().__new__(cls, (status, outputs, state))

    status = property(lambda self: self[0])
    outputs = property(lambda self: self[1])
    state = property(lambda self: self[2])


def _leading_guards(kernel: Kernel) -> list[Guard]:
    """The guards at the start of the steps that read only inputs: the C tests them together
    with the input ranges (apogen.emit.lower)."""
    syms: set = set()
    for a in kernel.inputs:
        syms |= set(a.symbols())
    lead = []
    for step in kernel.steps:
        if not (isinstance(step, Guard) and step.condition.free_symbols <= syms):
            break
        lead.append(step)
    return lead


def _eliminate(a: list, b: list, tol: float, checked: bool) -> list | None:
    """x = a^-1 b by Gaussian elimination with partial pivoting, as the generated C does it
    (the same pivot order and, when ``checked``, the same test: None when a pivot is zero or the
    smallest is not above ``tol`` times the largest). a: n x n, b: n x m, lists of rows."""
    n, m = len(a), len(b[0])
    a = [list(r) for r in a]
    b = [list(r) for r in b]
    pmin = pmax = mpmath.mpf(0)
    for k in range(n):
        p = k
        for i in range(k + 1, n):
            if abs(a[i][k]) > abs(a[p][k]):
                p = i
        a[k], a[p] = a[p], a[k]
        b[k], b[p] = b[p], b[k]
        piv = abs(a[k][k])
        pmin = piv if (k == 0 or piv < pmin) else pmin
        pmax = piv if piv > pmax else pmax
        if checked and not piv > 0:
            return None
        for i in range(k + 1, n):
            f = a[i][k] / a[k][k]
            for j in range(k, n):
                a[i][j] -= f * a[k][j]
            for j in range(m):
                b[i][j] -= f * b[k][j]
    if checked and not pmin > tol * pmax:
        return None
    for k in range(n - 1, -1, -1):
        for j in range(m):
            acc = b[k][j]
            for i in range(k + 1, n):
                acc -= a[k][i] * b[i][j]
            b[k][j] = acc / a[k][k]
    return b


def _run_program(ev: _Evaluator, inputs: dict, state: dict | None, max_finite: float | None,
                 envelope_only: bool = False) -> Result:
    k = ev.kernel
    env: dict = {}
    finite, inside = True, True
    read = list(k.state.members) if (k.state is not None and k.state_reads) else []
    for a, src in [(m, state) for m in read] + [(a, inputs) for a in k.inputs]:
        if src is None or a.name not in src:
            raise KeyError(f"{k.name}: no value for {'state member' if src is state else 'input'} {a.name}")
        v = src[a.name]
        vals = list(v) if isinstance(v, (list, tuple)) else [v]
        if len(vals) != a.size:
            raise ValueError(f"{k.name}: {a.name} needs {a.size} values")
        vals = [mpmath.mpf(v) for v in vals]
        env.update(zip(a.symbols(), vals))
        finite = finite and all(mpmath.isfinite(v) for v in vals)
        if a.bound is not None and finite:
            inside = inside and all(a.bound[0] <= v <= a.bound[1] for v in vals)

    def fail(status: str) -> Result:
        zeros = {o.name: [mpmath.mpf(0)] * o.size for o in k.outputs}
        return Result(STATUS_CODES[status], zeros, None if state is None else dict(state))

    if not finite:
        return fail("ERR_NONFINITE")
    lead = _leading_guards(k)
    for g in lead:
        if not bool(ev.value(g.condition, env)):
            return fail(g.status)
    if not inside:
        return fail("ERR_DOMAIN")
    if envelope_only:
        return Result(0, {}, None)
    for step in list(k.steps)[len(lead):]:
        if isinstance(step, Let):
            for s, e in zip(step.symbols, step.exprs):
                try:
                    env[s] = ev.value(e, env)
                except ZeroDivisionError:  # the C's x / 0 is an infinity or a NaN: a later guard fails
                    env[s] = mpmath.mpf("nan")
        elif isinstance(step, Guard):
            if not bool(ev.value(step.condition, env)):
                return fail(step.status)
        elif isinstance(step, Solve):
            a = [[ev.value(step.a[i, j], env) for j in range(step.a.cols)] for i in range(step.a.rows)]
            b = [[ev.value(step.b[i, j], env) for j in range(step.b.cols)] for i in range(step.b.rows)]
            x = _eliminate(a, b, step.tol, getattr(step, "checked", True))
            if x is None:
                return fail(step.status)
            m = step.b.cols
            for idx, s in enumerate(step.x):
                env[s] = x[idx // m][idx % m]
        elif isinstance(step, Plan):
            ok, vals = run_plan(ev, step, env)
            if not ok:
                return fail(step.status)
            env.update(zip(step.x, vals))
    outs = {name: [ev.value(e, env) for e in mat] for name, mat in k.results.items()}
    news = {name: [ev.value(e, env) for e in mat] for name, mat in k.state_results.items()}
    if k.checks_result:
        computed = [v for name, mat in list(k.results.items()) + list(k.state_results.items())
                    for e, v in zip(mat, (outs.get(name) if name in outs else news[name]))
                    if not sp.sympify(e).is_Number]
        if not all(mpmath.isfinite(v) and (max_finite is None or abs(v) <= max_finite) for v in computed):
            return fail("ERR_RESULT")
    new_state = None
    if k.state is not None:
        new_state = dict(state or {})
        new_state.update(news)
    return Result(0, {o.name: outs[o.name] for o in k.outputs}, new_state)


def program(kernel: Kernel, dps: int = 50, prec: int | None = None, max_finite: float | None = None):
    """``(inputs, state=None) -> Result(status, outputs, state)``: the kernel as the generated C
    runs it, in high precision (``dps`` digits) or, with ``prec``, in ``prec``-bit binary
    arithmetic (53: double, 24: float; every operation rounded, the exponent unbounded).

    Unlike :func:`evaluator` it follows the C's contract: non-finite inputs or state members
    read give ERR_NONFINITE, the leading guards on the inputs their status, a value outside an
    input's range ERR_DOMAIN (in that order); a Solve is the C's elimination with its pivot
    test; with ``max_finite``, an output or new state value above it in magnitude (where the C
    tests them) gives ERR_RESULT. On failure the outputs are zero and the state is unchanged.
    ``state`` {member: value or list} is needed by a kernel that reads it; the result's state
    is the state given, updated on success by what the kernel writes. ``prec`` and
    ``max_finite`` given to a call override the defaults (the lambdified expressions are shared
    by all precisions)."""
    ev = _Evaluator(kernel, max(dps, 20))
    default = (prec, max_finite)

    def f(inputs: dict, state: dict | None = None, *, prec: int | None = None,
          max_finite: float | None = None) -> Result:
        p = prec if prec is not None else default[0]
        with (mpmath.workprec(p) if p is not None else mpmath.workdps(dps)):
            return _run_program(ev, inputs, state, max_finite if max_finite is not None else default[1])

    def envelope(inputs: dict, state: dict | None = None) -> int:
        """The status of the C's first test alone (non-finite values, leading guards, ranges):
        0 when the inputs are inside the envelope; nothing else is evaluated."""
        with mpmath.workdps(dps):
            return _run_program(ev, inputs, state, None, envelope_only=True).status
    f.envelope = envelope
    f.kernel = kernel
    return f
