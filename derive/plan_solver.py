"""The Plan step's algorithm in exact-rounding-free form: the generated C's interior-point
iterations, operation for operation, in any arithmetic (mpmath numbers for the golden vectors,
Python floats for quick checks).

The linear programme (all in the units of the largest bound times h, so that the bounds are
O(1)): minimise ``sum_j (p_j + q_j)`` subject to ``sum_j g_j (p_j - q_j) = d``,
``0 <= p_j <= P_j``, ``0 <= q_j <= Q_j``, where column ``j`` is input axis ``i`` of interval
``k`` counted back from arrival, ``g_j = S phi^k gamma e_i`` (S the row weights), and a half
``p_j`` or ``q_j`` whose bound is zero, or whose interval is beyond the active ones, is masked
(its column is zero and its bound a dummy 1; it stays at its own centre).

Mehrotra's predictor-corrector on the box-constrained form (slacks ``s = bound - x`` kept as
variables, duals ``z`` of ``x >= 0`` and ``w`` of ``s >= 0``); the normal equations are the
n x n system ``H dy = r``, ``H = sum_j g_j g_j' (D_p + D_q)``, ``D = 1 / (z/x + w/s)``, solved by
Cholesky factorisation of ``H`` with its diagonal raised by the relative ``regularization`` (a
degenerate programme, with fewer fractional inputs than rows, makes ``H`` tend to a singular matrix as
the iterates converge), then ``REFINEMENTS`` steps of iterative refinement against ``H`` itself, so
that the regularisation does not leave a floor on the terminal residual. The centring target is
``max(sigma mu, mu_floor mu_0)``,
``sigma = (mu_aff / mu)^3``; steps stop at 0.99 of the way to the boundary.

The certificate after the last iteration: the residual ``max|d - G u|`` against
``tol_residual max(1, max|d|)``, and the weak-duality bound for the final multipliers ``y``:
``D(y) = d'y - sum_j (P_j max(0, g_j'y - 1) + Q_j max(0, -g_j'y - 1))`` is at most the optimum
for any ``y``, so ``cost - D(y)`` bounds the plan's excess over the optimum; it must be at most
``max(tol_gap cost, gap_floor)``. It is summed as its non-negative terms, ``x (1 - c)`` or
``(P - x)(c - 1)`` per half (``c`` its signed ``g'y``), less ``r'y`` for the residual ``r``:
without the cancellation of two nearly equal sums.
"""
from __future__ import annotations

import math


#: iterative refinements of each normal-equations solve with the regularised factor
REFINEMENTS = 2


class Arith:
    """The operations the algorithm needs, in one arithmetic."""

    def __init__(self, sqrt=math.sqrt, num=float):
        self.sqrt, self.num = sqrt, num


def solve(phi, gamma, x0, xf, h, intervals, upper, lower, scale, *, nodes: int, iterations: int,
          tol_residual: float, tol_gap: float, gap_floor: float, mu_floor: float, gap_rounding: float = 0.0,
          regularization: float = 0.0, keepout: dict | None = None, ar: Arith = Arith()):
    """(ok, first input per axis, plan velocity change, certified gap, second input per axis), in
    the units of the arguments (``phi`` n x n and ``gamma`` n x m as nested lists).

    ``keepout`` (optional): the keep-out rows of the plan's first intervals (:func:`keepout_rows`),
    {"rel0": the state now relative to the obstacle (n), "normals": one unit normal (3) per window
    interval, "rhs": per window interval the least distance along its normal (radius plus the
    inter-node margin, m), "slack_bound": a bound on every row's slack (m), "weight": the rows'
    weight (1 / horizon), "on": 0 refuses the plan}."""
    num = ar.num
    n, m = len(x0), len(upper)
    zero, one = num(0), num(1)
    fail = (False, [zero] * m, zero, zero, [zero] * m)
    jact = int(intervals)
    big = max([upper[i] for i in range(m)] + [-lower[i] for i in range(m)])
    ref = h * big
    if not ref > zero or (keepout is not None and not keepout["on"] > zero):
        return fail
    window = len(keepout["normals"]) if keepout is not None else 0
    # columns phi^k gamma (k = 0: the interval that ends at arrival) and the free drift phi^jact x0;
    # the unscaled phi^k gamma of the window, for the keep-out rows
    cols, raw, g = [], [], [[gamma[r][i] for i in range(m)] for r in range(n)]
    drift = list(x0)
    for k in range(nodes):
        cols.append([[scale[r] * g[r][i] for r in range(n)] for i in range(m)])
        if k < window:
            raw.append([row[:] for row in g])
        g = [[sum(phi[r][c] * g[c][i] for c in range(n)) for i in range(m)] for r in range(n)]
        if k < jact:
            drift = [sum(phi[r][c] * drift[c] for c in range(n)) for r in range(n)]
    d = [scale[r] * (xf[r] - drift[r]) / ref for r in range(n)]
    # halves: (k, i, sign, bound, active, cost, column as {row: coefficient})
    halves = []
    for k in range(nodes):
        for i in range(m):
            for sign, b in ((1, upper[i] * h / ref), (-1, -lower[i] * h / ref)):
                act = k < jact and b > zero
                column = {r: sign * cols[k][i][r] for r in range(n)} if act else {}
                halves.append([k, i, sign, b if act else one, act, one, column])
    if keepout is not None:
        _keepout_rows(keepout, phi, raw, jact, h, ref, n, m, halves, d, num)
    rows = len(d)
    N = len(halves)
    x = [hv[3] / 2 for hv in halves]
    s = [hv[3] - xi for hv, xi in zip(halves, x)]
    z = [num(2)] * N
    w = [one] * N
    y = [zero] * rows

    def gdot(j, v):
        return sum(c * v[r] for r, c in halves[j][6].items()) if halves[j][6] else zero

    mu0 = sum(x[j] * z[j] + s[j] * w[j] for j in range(N)) / (2 * N)
    for _ in range(iterations):
        rp = list(d)
        for j in range(N):
            for r, c in halves[j][6].items():
                rp[r] -= c * x[j]
        ru = [halves[j][3] - x[j] - s[j] for j in range(N)]
        rd = [halves[j][5] - gdot(j, y) - z[j] + w[j] for j in range(N)]
        ix, is_, iz, iw = ([one / v for v in vec] for vec in (x, s, z, w))
        D = [one / (z[j] * ix[j] + w[j] * is_[j]) for j in range(N)]
        mu = sum(x[j] * z[j] + s[j] * w[j] for j in range(N)) / (2 * N)
        H = [[zero] * rows for _ in range(rows)]
        for j in range(N):
            col = halves[j][6]
            for a, ca in col.items():
                for b, cb in col.items():
                    if b <= a:
                        H[a][b] += D[j] * ca * cb
        H0 = [row[:] for row in H]
        for a in range(rows):
            H[a][a] = H[a][a] * num(1.0 + regularization)
        L = _cholesky(H, ar)
        if L is None:
            return fail

        def direction(rxz, rsw):
            t = [rxz[j] * ix[j] - (rsw[j] - w[j] * ru[j]) * is_[j] - rd[j] for j in range(N)]
            rhs = list(rp)
            for j in range(N):
                for r, c in halves[j][6].items():
                    rhs[r] -= c * D[j] * t[j]
            dy = _chol_solve(L, rhs)
            for _r in range(REFINEMENTS):  # the regularised factor's error, refined away
                e = [rhs[a] - sum(H0[max(a, b)][min(a, b)] * dy[b] for b in range(rows)) for a in range(rows)]
                ddy = _chol_solve(L, e)
                dy = [dy[a] + ddy[a] for a in range(rows)]
            dx = [D[j] * (gdot(j, dy) + t[j]) for j in range(N)]
            ds = [ru[j] - dx[j] for j in range(N)]
            dz = [(rxz[j] - z[j] * dx[j]) * ix[j] for j in range(N)]
            dw = [(rsw[j] - w[j] * ru[j] + w[j] * dx[j]) * is_[j] for j in range(N)]
            # the longest steps to the boundary, as 1 / max(1, -dv / v)
            api = max([one] + [-dx[j] * ix[j] for j in range(N)] + [-ds[j] * is_[j] for j in range(N)])
            adi = max([one] + [-dz[j] * iz[j] for j in range(N)] + [-dw[j] * iw[j] for j in range(N)])
            return dx, ds, dy, dz, dw, api, adi

        dx, ds, dy, dz, dw, api, adi = direction([-x[j] * z[j] for j in range(N)], [-s[j] * w[j] for j in range(N)])
        ap, ad = one / api, one / adi
        mua = sum((x[j] + ap * dx[j]) * (z[j] + ad * dz[j]) + (s[j] + ap * ds[j]) * (w[j] + ad * dw[j])
                  for j in range(N)) / (2 * N)
        ratio = mua / mu
        target = max(ratio * ratio * ratio * mu, mu_floor * mu0)
        dx, ds, dy, dz, dw, api, adi = direction([target - x[j] * z[j] - dx[j] * dz[j] for j in range(N)],
                                                 [target - s[j] * w[j] - ds[j] * dw[j] for j in range(N)])
        ap, ad = num(0.99) / api, num(0.99) / adi
        x = [x[j] + ap * dx[j] for j in range(N)]
        s = [s[j] + ap * ds[j] for j in range(N)]
        z = [z[j] + ad * dz[j] for j in range(N)]
        w = [w[j] + ad * dw[j] for j in range(N)]
        y = [y[r] + ad * dy[r] for r in range(rows)]
    # the certificate: the residual, and the gap as its non-negative terms less r'y
    res = list(d)
    cost, gap = zero, zero
    first, second = [zero] * m, [zero] * m
    for j in range(N):
        k, i, sign, b, act, cj, col = halves[j]
        if not act:
            continue
        for r, c in col.items():
            res[r] -= c * x[j]
        if k is not None:
            cost += x[j]
            if k == jact - 1:
                first[i] += sign * x[j]
            if k == jact - 2:
                second[i] += sign * x[j]
        c = gdot(j, y)
        gap += x[j] * (cj - c) if c <= cj else (b - x[j]) * (c - cj)
    gap -= sum(res[r] * y[r] for r in range(rows))
    gap += num(gap_rounding) * cost  # the rounding of the programme's data
    resid = max(abs(v) for v in res)
    # a gap below -tolerance would be no certificate (the multipliers are not to be trusted)
    ok = (resid <= tol_residual * max(one, max(abs(v) for v in d))
          and abs(gap) <= max(tol_gap * cost, num(gap_floor)))
    return (bool(ok), [f * ref / h for f in first], cost * ref, max(gap, zero) * ref,
            [f * ref / h for f in second])


def _keepout_rows(ko, phi, raw, jact, h, ref, n, m, halves, d, num):
    """Appends the keep-out rows to ``d`` and their coefficients to the halves' columns, and one
    slack half per row. Window interval f (forward from now, f < min(window, jact)) has two rows,
    its start node f and its end node f + 1, both on the safe side of its normal a_f:

        a_f . rho_e - h^2 / 8 out_f - slack = rhs_f,   slack >= 0,

    rho_e the planned position relative to the obstacle at node e (its free drift phi^e rel0
    plus the inputs of the intervals before e), out_f = sum_i (max(a_fi, 0) p_fi + max(-a_fi, 0)
    q_fi) the interval's thrust away from the obstacle (an upper bound on max(0, a_f . u_f): the
    acceleration that bends a_f . rho below its chord between the nodes; rhs_f carries the model's
    own acceleration). The
    rows are weighted by ``weight`` / ref like the position rows. A row beyond the active intervals
    keeps only its slack, fixed at the middle of its bound."""
    zero, one = num(0), num(1)
    pos = n // 2
    wgt = ko["weight"]
    bound = wgt * ko["slack_bound"] / ref
    window = len(ko["normals"])
    rel = list(ko["rel0"])
    drift = [rel]
    for _ in range(window):
        rel = [sum(phi[r][c] * rel[c] for c in range(n)) for r in range(n)]
        drift.append(rel)
    by_k = {}
    for hv in halves:
        by_k.setdefault((hv[0], hv[1], hv[2]), hv)
    for f in range(window):
        a = ko["normals"][f]
        for e in (f, f + 1):
            row = len(d)
            if f >= jact:
                d.append(-bound / 2)
            else:
                d.append(wgt * (ko["rhs"][f] - sum(a[q] * drift[e][q] for q in range(pos))) / ref)
                # the intervals before node e (forward from now) move it; interval f's own thrust
                # away from the obstacle bends the path between its two nodes
                for g in range(min(f + 1, jact)):
                    k = jact - 1 - g
                    for i in range(m):
                        resp = sum(a[q] * raw[e - 1 - g][q][i] for q in range(pos)) if g < e else zero
                        for sign in (1, -1):
                            hv = by_k[(k, i, sign)]
                            if not hv[4]:
                                continue
                            c = sign * resp
                            if g == f:  # the interval's own thrust away from the obstacle
                                c -= h / 8 * (max(a[i], zero) if sign > 0 else max(-a[i], zero))
                            hv[6][row] = wgt * c
            halves.append([None, None, None, bound, True, zero, {row: -one}])


def _cholesky(H, ar):
    n = len(H)
    L = [[ar.num(0)] * n for _ in range(n)]
    for a in range(n):
        for b in range(a + 1):
            v = H[a][b] - sum(L[a][k] * L[b][k] for k in range(b))
            if a == b and not v > 0:
                return None  # not positive definite: the inputs cannot steer every row
            L[a][b] = ar.sqrt(v) if a == b else v / L[b][b]
    return L


def _chol_solve(L, r):
    n = len(L)
    u = [ar for ar in r]
    for a in range(n):
        u[a] = (u[a] - sum(L[a][k] * u[k] for k in range(a))) / L[a][a]
    for a in reversed(range(n)):
        u[a] = (u[a] - sum(L[k][a] * u[k] for k in range(a + 1, n))) / L[a][a]
    return u
