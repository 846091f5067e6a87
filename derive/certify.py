"""Certificates at generation: a guard that cannot fail over a kernel's envelope is removed.

The solves and the U-guards of the LQ kernels run on matrices that depend on bounded inputs
only (the time to go, the anomaly inside a fixed horizon, or t_f - t and t_f of the two-DOF
series). Their conditioning is evaluated here, from the kernel's own IR, on a grid of those
inputs: where a solve's smallest pivot ratio stays ``MARGIN`` times above its tolerance, or a
guard ``lhs > rhs`` keeps lhs / rhs >= ``MARGIN``, at every point, the check can neither fail nor
matter, and the kernel carries no failure branch (and no ERR_SINGULAR) for it. The margins and
the grid are recorded in the kernel's notes, so in the manifest.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import sympy as sp

from apogen.derive.ir import Guard, Kernel, Let, Solve

#: how far above its tolerance the pivot ratio must stay at every grid point
MARGIN = 10.0
#: a certified solve of at most this size, whose pivots in the natural order (no exchanges) keep
#: the same margin and whose multipliers stay at most GROWTH in magnitude over the grid, is
#: emitted as straight-line elimination (derive/linalg.py elimination_steps)
UNROLL_MAX = 4
GROWTH = 100.0


def pivot_ratio(a: np.ndarray) -> float:
    """Smallest over largest pivot of Gaussian elimination with partial pivoting (as the C does)."""
    a = np.array(a, dtype=float)
    n = a.shape[0]
    piv = []
    for k in range(n):
        p = k + int(np.argmax(np.abs(a[k:, k])))
        a[[k, p]] = a[[p, k]]
        piv.append(abs(a[k, k]))
        if a[k, k] == 0:
            return 0.0
        a[k + 1:] -= np.outer(a[k + 1:, k] / a[k, k], a[k])
    return min(piv) / max(piv)


def natural_order(a: np.ndarray) -> tuple[float, float]:
    """(smallest over largest pivot, largest |multiplier|) of Gaussian elimination without row
    exchanges; (0, inf) if a pivot is zero."""
    a = np.array(a, dtype=float)
    n = a.shape[0]
    piv, lmax = [], 0.0
    for k in range(n):
        piv.append(abs(a[k, k]))
        if a[k, k] == 0:
            return 0.0, np.inf
        lk = a[k + 1:, k] / a[k, k]
        lmax = max(lmax, float(np.max(np.abs(lk))) if lk.size else 0.0)
        a[k + 1:] -= np.outer(lk, a[k])
    return min(piv) / max(piv), lmax


def _ratios(kernel: Kernel, points: list[dict], natural: dict | None = None) -> dict[int, float]:
    """The worst pivot ratio of every Solve step (by index) over ``points`` (double arithmetic:
    the ratio is a conditioning estimate, far from the round-off); ``natural`` (if given) gets
    each Solve's worst (pivot ratio, largest multiplier) without row exchanges."""
    fns: dict[int, tuple] = {}

    def value(expr, env):
        expr = sp.sympify(expr)
        if expr.is_Number:
            return float(expr)
        if id(expr) not in fns:
            syms = sorted(expr.free_symbols, key=lambda s: s.name)
            fns[id(expr)] = (syms, sp.lambdify(syms, expr, modules="math"), expr)
        syms, f, _ = fns[id(expr)]
        return f(*[env[s] for s in syms])

    worst: dict[int, float] = {}
    for inputs in points:
        env = {}
        for a in kernel.inputs:
            vals = [inputs[a.name]] if not a.shape else list(inputs[a.name])
            env.update({s: float(v) for s, v in zip(a.symbols(), vals)})
        for i, step in enumerate(kernel.steps):
            if isinstance(step, Let):
                for s, e in zip(step.symbols, step.exprs):
                    env[s] = value(e, env)
            elif isinstance(step, Guard):
                if not bool(value(step.condition, env)):
                    raise ValueError(f"{kernel.name}: guard '{step.doc}' fails at {inputs}, inside the envelope")
                c = step.condition
                if step.status == "ERR_SINGULAR" and isinstance(c, (sp.StrictGreaterThan, sp.GreaterThan)):
                    rhs = value(c.rhs, env)
                    margin = value(c.lhs, env) / rhs if rhs > 0 else np.inf
                    worst[i] = min(worst.get(i, np.inf), margin)
            elif isinstance(step, Solve):
                A = np.array([[value(step.a[r, c], env) for c in range(step.a.cols)] for r in range(step.a.rows)])
                B = np.array([[value(step.b[r, c], env) for c in range(step.b.cols)] for r in range(step.b.rows)])
                worst[i] = min(worst.get(i, np.inf), pivot_ratio(A))
                if natural is not None:
                    r, lm = natural_order(A)
                    r0, lm0 = natural.get(i, (np.inf, 0.0))
                    natural[i] = (min(r0, r), max(lm0, lm))
                X = np.linalg.solve(A, B)
                for k, s in enumerate(step.x):
                    env[s] = float(X[k // step.b.cols, k % step.b.cols])
    return worst


def certify_solves(kernel: Kernel, points: list[dict], what: str) -> Kernel:
    """The kernel without the failure branches its envelope cannot reach.

    A Solve whose worst pivot ratio over ``points`` is at least MARGIN times its tolerance
    becomes unchecked; once every Solve is, the ERR_SINGULAR guards that protect them (a column
    scaling by 1/max|U_ij|: U is then nonsingular, so no column is zero) go too."""
    natural: dict[int, tuple[float, float]] = {}
    worst = _ratios(kernel, points, natural)

    def ok(i: int) -> bool:
        step = kernel.steps[i]
        return worst[i] >= (MARGIN * step.tol if isinstance(step, Solve) else MARGIN)

    certified = {i for i in worst if ok(i)}
    if not certified:
        return kernel
    solves = {i for i, st in enumerate(kernel.steps) if isinstance(st, Solve)}
    all_solves = bool(solves) and solves <= certified
    steps, notes = [], []
    for i, step in enumerate(kernel.steps):
        if i in certified and isinstance(step, Solve):
            r, lm = natural.get(i, (0.0, np.inf))
            if step.b.rows <= UNROLL_MAX and r >= MARGIN * step.tol and lm <= GROWTH:
                steps.append(dataclasses.replace(step, checked=False, unrolled=True))
                notes.append(f"'{step.doc}' is eliminated in the natural pivot order, unrolled: its pivot ratio "
                             f"is at least {r:.2e} and its multipliers at most {lm:.2g} in magnitude")
                continue
            steps.append(dataclasses.replace(step, checked=False))
            notes.append(f"the pivot ratio of '{step.doc}' is at least {worst[i]:.2e}")
        elif i in certified:
            notes.append(f"'{step.doc}' holds with a margin of at least {worst[i]:.2e}")
        elif all_solves and isinstance(step, Guard) and step.status == "ERR_SINGULAR" and i not in worst:
            continue  # the column scaling of a certified solve: U is nonsingular, no column is zero
        else:
            steps.append(step)
    note = (f"{'; '.join(notes)} over {what} ({len(points)} points, evaluated at generation; at least "
            f"{MARGIN:g} times the tolerance): no failure branch for {'them' if len(notes) > 1 else 'it'}")
    return dataclasses.replace(kernel, steps=steps, notes=tuple(kernel.notes) + (note,))
