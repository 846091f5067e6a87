"""Clohessy-Wiltshire-Hill relative motion (dissertation A-6; docs/derivations.md section 1)."""
from __future__ import annotations

import functools

import sympy as sp

_n, _t = sp.symbols("n t", positive=True)


def system_matrices(n: sp.Expr) -> tuple[sp.Matrix, sp.Matrix]:
    """A and B of x' = A x + B u for x = [r; v], from the scalar equations (A-6)."""
    x, y, z, vx, vy, vz, fx, fy, fz = sp.symbols("x y z vx vy vz fx fy fz", real=True)
    acc = sp.Matrix([3 * n**2 * x + 2 * n * vy + fx, -2 * n * vx + fy, -n**2 * z + fz])
    f = sp.Matrix([vx, vy, vz]).col_join(acc)
    state, control = sp.Matrix([x, y, z, vx, vy, vz]), sp.Matrix([fx, fy, fz])
    return f.jacobian(state), f.jacobian(control)


@functools.lru_cache(maxsize=None)
def _stm_generic() -> sp.ImmutableMatrix:
    A, _ = system_matrices(_n)
    phi = (A * _t).exp()  # LTI: Phi(t) = exp(A t)
    return sp.ImmutableMatrix(phi.applyfunc(lambda v: sp.simplify(sp.expand_complex(v).rewrite(sp.cos))))


def stm(n: sp.Expr, t: sp.Expr) -> sp.Matrix:
    """Closed-form Phi(n, t) = exp(A t), derived by SymPy's matrix exponential."""
    return sp.Matrix(_stm_generic().subs({_n: n, _t: t}))
