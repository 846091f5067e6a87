"""Small fixed-size linear algebra as expressions: guarded inverses, norms."""
from __future__ import annotations

from typing import Callable

import sympy as sp

from apogen.derive.ir import Guard, Let, Solve, components, let, let_matrix


def guarded_inverse(name: str, m: sp.Matrix, tol: float, what: str) -> tuple[list, sp.Matrix]:
    """Steps computing ``m^-1`` by the adjugate, with a guard on its conditioning.

    The guard fails (status ERR_SINGULAR) when ``|det m| <= tol * (||m||_F / sqrt(n))^n``: for a
    well-scaled matrix that is when the condition number is about 1/tol or worse. For a 3x3
    with singular values s1 >= s2 >= s3 the ratio is about 1.8 s3/s1 when s2 ~ s1 but about
    5.2 (s3/s1)^2 when s2 ~ s3, so one tol does not fix the condition number it accepts;
    ``conditioned_inverse`` tests the condition number itself.
    """
    k = m.rows
    fro2 = sum(v**2 for v in m)
    d = sp.simplify(m.det(method="berkowitz"))
    if d.is_number and all(sp.sympify(v).is_number for v in m):
        # a constant matrix (e.g. U = I at order 0): the guard is decided here, not in the C
        if not abs(d) > tol * (fro2 / k) ** sp.Rational(k, 2):
            raise ValueError(f"{name}: the constant {what} is singular")
        step, inv = let_matrix(name, m.inv(), f"{what}^-1 (constant)")
        return [step], inv
    det = sp.Symbol(f"{name}_det", real=True)
    scale = sp.Symbol(f"{name}_scale", real=True)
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


def conditioned_inverse(name: str, m: sp.Matrix, tol: float, what: str) -> tuple[list, sp.Matrix]:
    """Steps computing ``m^-1`` by the adjugate, behind a true condition-number guard.

    With the Frobenius condition number ``kappa_F = ||m||_F ||adj m||_F / |det m|``
    (``= ||m||_F ||m^-1||_F``, and ``kappa_2 <= kappa_F <= n kappa_2``), the guard fails
    (status ERR_SINGULAR) unless ``kappa_F < 1/tol``, tested without a square root as

        det(m)^2 > tol^2 ||m||_F^2 ||adj m||_F^2

    The determinant is the Berkowitz one and the inverse the adjugate times ``1/det``, the same
    expressions as in ``guarded_inverse`` (its own step, so that the norms do not change how
    they are evaluated: a case both guards pass gets the same bits); ``1/det`` is only formed
    after the guard passed. Unlike ``guarded_inverse``, which
    compares ``|det m|`` with ``(||m||_F / sqrt n)^n``, this accepts the same condition numbers
    whether one singular value is small (CWH Phi12 near n T = pi: only the out-of-plane block
    sin(nT)/n vanishes) or two (near n T = 2 pi k). No square root or other libm call is needed.

    Both sides are of degree 2n in the entries of m (6 for 3x3). In float the right-hand side
    overflows for entries beyond a few 1e6 (1e7 with tol = 1e-2), and the guard then fails
    (ERR_SINGULAR); an overflowing det^2 alone cannot accept an ill-conditioned m, whose
    right-hand side is larger still. Tiny entries underflow both sides; no kernel here has a
    small ill-conditioned m (a short horizon gives Phi12 ~ T I).
    """
    adj = m.adjugate()
    det = sp.Symbol(f"{name}_det", real=True)
    fro2 = sp.Symbol(f"{name}_fro2", real=True)
    adj2 = sp.Symbol(f"{name}_adjfro2", real=True)
    steps: list = [
        let([(det, m.det(method="berkowitz"))], f"det({what})"),
        let([(fro2, sum(v**2 for v in m)), (adj2, sum(v**2 for v in adj))],
            f"||{what}||_F^2 and ||adj({what})||_F^2"),
        Guard(det * det > sp.Float(repr(tol), 30) ** 2 * fro2 * adj2, "ERR_SINGULAR",
              f"{what} singular or ill-conditioned: kappa_F >= {1 / tol:.6g}"),
    ]
    inv_det = sp.Symbol(f"{name}_invdet", real=True)
    steps.append(let([(inv_det, 1 / det)]))
    step, inv = let_matrix(name, adj * inv_det, f"{what}^-1 by the adjugate")
    steps.append(step)
    return steps, inv


def norm1(v: sp.Matrix) -> sp.Expr:
    return sum(sp.Abs(x) for x in v)


def _diagonal_blocks(m: sp.Matrix) -> list[list[int]]:
    """Index groups of the diagonal blocks of ``m`` (connected through non-zero entries)."""
    return components(m.rows, lambda i, j: m[i, j] != 0 or m[j, i] != 0)


def conditioned_solver(name: str, m: sp.Matrix, tol: float, what: str,
                       factor: sp.Expr = sp.Integer(1)) -> tuple[list, Callable[[sp.Matrix, str], tuple[Let, sp.Matrix]]]:
    """Steps for ``factor m^-1 b`` under the guard of :func:`conditioned_inverse`, and the map
    (b, name) -> (a step naming the numerators, the expressions of ``factor m^-1 b``).

    The guard is the same, ``kappa_F = ||m||_F ||adj m||_F / |det m| < 1/tol`` tested as
    ``det(m)^2 > tol^2 ||m||_F^2 ||adj m||_F^2`` (ERR_SINGULAR otherwise), and so is the
    inverse, the adjugate over the determinant, but both are evaluated per diagonal block of
    ``m`` (zero pattern known at generation; CWH Phi12 has an in-plane 2x2 and an out-of-plane
    1x1 block). With blocks m_b of determinants d_b:

        det m = prod_b d_b,  ||m||_F^2 = sum_b ||m_b||_F^2,
        ||adj m||_F^2 = sum_b ||adj m_b||_F^2 prod_(o != b) d_o^2,  m^-1 = diag(adj m_b / d_b)

    (adj m = diag(adj m_b prod_(o != b) d_o)). The adjugate of a block larger than 2x2 is named
    first, so that its minors are computed once: its determinant is the cofactor expansion along
    its row with the fewest non-zero entries, ``d_b = sum_j m_b[i, j] adj[j, i]``. One division,
    ``1/det``, after the guard passed, and one multiplication by it per entry of the result:
    ``factor m^-1 b = (1/det) [factor prod_(o != b) d_o adj(m_b) b_b]`` by blocks.
    """
    blocks = _diagonal_blocks(m)
    steps: list = []
    dets, adjs, pre = [], [], []
    for k, idx in enumerate(blocks):
        mb = m.extract(idx, idx)
        tag = f"{name}_b{k}" if len(blocks) > 1 else name
        if mb.rows == 1:
            adjs.append(sp.Matrix([[1]]))
            dets.append(mb[0, 0])
            continue
        if mb.rows == 2:
            adj = mb.adjugate()
        else:
            st_adj, adj = let_matrix(f"{tag}_adj", mb.adjugate(), f"adj({what})" + (f", block {idx}" if len(blocks) > 1 else ""))
            steps.append(st_adj)
        row = min(range(mb.rows), key=lambda i: sum(1 for v in mb.row(i) if v != 0))
        d = sp.Symbol(f"{tag}_det", real=True)
        pre.append((d, sum(mb[row, j] * adj[j, row] for j in range(mb.cols))))
        adjs.append(adj)
        dets.append(d)
    det = sp.Symbol(f"{name}_det", real=True)
    fro2 = sp.Symbol(f"{name}_fro2", real=True)
    adj2 = sp.Symbol(f"{name}_adjfro2", real=True)
    inv_det = sp.Symbol(f"{name}_invdet", real=True)

    def others(k: int) -> sp.Expr:
        return sp.Mul(*[d for o, d in enumerate(dets) if o != k])

    adjnorm = sum(others(k) ** 2 * sum(v**2 for v in adjs[k]) for k in range(len(blocks)))
    if len(blocks) == 1 and m.rows > 1:
        det_expr = pre.pop()[1]
    else:
        det_expr = sp.Mul(*dets)
    steps += [
        let(pre + [(det, det_expr), (fro2, sum(v**2 for v in m)), (adj2, adjnorm)],
            f"det({what}), ||{what}||_F^2 and ||adj({what})||_F^2" + (" by diagonal blocks" if len(blocks) > 1 else "")),
        Guard(det * det > sp.Float(repr(tol), 30) ** 2 * fro2 * adj2, "ERR_SINGULAR",
              f"{what} singular or ill-conditioned: kappa_F >= {1 / tol:.6g}"),
        let([(inv_det, 1 / det)]),
    ]
    def apply(b: sp.Matrix, out: str) -> tuple[Let, sp.Matrix]:
        """``factor m^-1 b`` as ``invdet * num``, ``num`` named (step ``out``_num): the scale
        factor prod_(o != b) d_o goes into the numerators, which do not wait for the division,
        so that one multiplication follows it."""
        num = sp.zeros(m.rows, b.cols)
        for k, idx in enumerate(blocks):
            part = (adjs[k] * b.extract(idx, list(range(b.cols)))) * (factor * others(k))
            for r, i in enumerate(idx):
                num[i, :] = part[r, :]
        st, num = let_matrix(f"{out}_num", num, f"adj({what}) b, by blocks, times ({factor}) prod_(o != b) det_o")
        return st, num * inv_det

    return steps, apply


def elimination_steps(step: Solve) -> list[Let]:
    """The Solve ``x = a^-1 b`` as straight-line Let steps: Gaussian elimination in the natural
    pivot order (no row exchanges), structural zeros skipped, one reciprocal per pivot, then back
    substitution into the Solve's own result symbols. Only for a solve whose pivots without
    exchanges are certified far from zero over the envelope (derive/certify.py)."""
    n, m = step.b.rows, step.b.cols
    tag = step.x[0].name.rsplit("_", 2)[0]
    st_a, A = let_matrix(f"{tag}_u0", step.a, f"{step.doc}: the matrix")
    st_b, B = let_matrix(f"{tag}_c0", step.b, "the right-hand side")
    steps = [st_a, st_b]
    recip = []
    for k in range(n):
        r = sp.Symbol(f"{tag}_r{k}", real=True)
        steps.append(let([(r, 1 / A[k, k])], f"pivot {k}: its reciprocal"))
        recip.append(r)
        rows = [i for i in range(k + 1, n) if A[i, k] != 0]
        if not rows:
            continue
        new_a, new_b = A.copy(), B.copy()
        for i in rows:
            f = A[i, k] * r
            for j in range(k + 1, n):
                new_a[i, j] = A[i, j] - f * A[k, j]
            for j in range(m):
                new_b[i, j] = B[i, j] - f * B[k, j]
        pairs = []
        for i in rows:
            for j in range(k + 1, n):
                if new_a[i, j] != 0 and not new_a[i, j].is_Atom:
                    sym = sp.Symbol(f"{tag}_u{k + 1}_{i}_{j}", real=True)
                    pairs.append((sym, new_a[i, j]))
                    new_a[i, j] = sym
            for j in range(m):
                if new_b[i, j] != 0 and not new_b[i, j].is_Atom:
                    sym = sp.Symbol(f"{tag}_c{k + 1}_{i}_{j}", real=True)
                    pairs.append((sym, new_b[i, j]))
                    new_b[i, j] = sym
        A, B = new_a, new_b
        if pairs:
            steps.append(let(pairs, f"eliminate column {k} below the pivot"))
    X = sp.zeros(n, m)
    for i in reversed(range(n)):
        pairs = []
        for j in range(m):
            acc = B[i, j] - sum((A[i, p] * X[p, j] for p in range(i + 1, n)), sp.Integer(0))
            pairs.append((step.x[i * m + j], acc * recip[i]))
            X[i, j] = step.x[i * m + j]
        steps.append(let(pairs, f"back substitution, row {i}"))
    return steps
