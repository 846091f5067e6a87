"""Small fixed-size linear algebra as expressions: guarded inverses, norms."""
from __future__ import annotations

import sympy as sp

from apogen.derive.ir import Guard, let, let_matrix


def guarded_inverse(name: str, m: sp.Matrix, tol: float, what: str) -> tuple[list, sp.Matrix]:
    """Steps computing ``m^-1`` by the adjugate, with a guard on its conditioning.

    The guard fails (status ERR_SINGULAR) when ``|det m| <= tol * (||m||_F / sqrt(n))^n``: for a
    well-scaled matrix that is when the condition number is about 1/tol or worse.
    """
    k = m.rows
    det = sp.Symbol(f"{name}_det", real=True)
    scale = sp.Symbol(f"{name}_scale", real=True)
    fro2 = sum(v**2 for v in m)
    steps: list = [
        let([(det, m.det(method="berkowitz")), (scale, (fro2 / k) ** sp.Rational(k, 2))],
            f"det({what}) and its scale (||.||_F / sqrt({k}))^{k}"),
        Guard(sp.Abs(det) > sp.Float(tol) * scale, "ERR_SINGULAR", f"{what} singular or ill-conditioned"),
    ]
    inv_det = sp.Symbol(f"{name}_invdet", real=True)
    steps.append(let([(inv_det, 1 / det)]))
    step, inv = let_matrix(name, m.adjugate() * inv_det, f"{what}^-1 by the adjugate")
    steps.append(step)
    return steps, inv


def norm1(v: sp.Matrix) -> sp.Expr:
    return sum(sp.Abs(x) for x in v)
