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

from apogen.derive.ir import STATUS_CODES, Guard, Kernel, Let, Solve


class _Evaluator:
    def __init__(self, kernel: Kernel, dps: int):
        self.kernel, self.dps = kernel, dps
        self._fns: dict = {}

    def _fn(self, expr):
        key = id(expr)
        if key not in self._fns:
            syms = sorted(expr.free_symbols, key=lambda s: s.name)
            self._fns[key] = (syms, sp.lambdify(syms, expr, modules="mpmath"))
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
                x = mpmath.lu_solve(a, b)
                for k, s in enumerate(step.x):
                    env[s] = x[k // step.b.cols, k % step.b.cols] if step.b.cols > 1 else x[k]
        return 0, {name: [self.value(e, env) for e in m] for name, m in self.kernel.results.items()}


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
