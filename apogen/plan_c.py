"""The C of the Plan step: a fixed-cost interior-point solver (derive/plan_solver.py is the same
algorithm, operation for operation, in any arithmetic).

Every loop runs ``nodes`` (intervals) or ``iterations`` times, whatever the inputs; the arrays
are locals of sizes fixed at generation. The products with the interval's transition matrix
and with the columns are written out over their structural non-zeros only (CWH: the in-plane
and out-of-plane blocks), which the step's matrices give as literal zeros.
"""
from __future__ import annotations

import sympy as sp

from apogen.derive.plan_solver import REFINEMENTS

N_STATE, N_INPUT = 6, 3


def _pattern(m: sp.Matrix) -> list[list[bool]]:
    return [[not (sp.sympify(m[i, j]).is_Number and m[i, j] == 0) for j in range(m.cols)] for i in range(m.rows)]


def column_pattern(phi: sp.Matrix, gamma: sp.Matrix) -> list[list[bool]]:
    """pattern[i][r]: whether row r of column phi^k gamma e_i can be non-zero for some k."""
    pp, cur = _pattern(phi), _pattern(gamma)
    acc = [row[:] for row in cur]
    for _ in range(phi.rows):
        cur = [[any(pp[r][c] and cur[c][i] for c in range(phi.rows)) for i in range(gamma.cols)]
               for r in range(phi.rows)]
        acc = [[acc[r][i] or cur[r][i] for i in range(gamma.cols)] for r in range(phi.rows)]
    return [[acc[r][i] for r in range(phi.rows)] for i in range(gamma.cols)]


def op_counts(nodes: int, iterations: int, phi: sp.Matrix, gamma: sp.Matrix) -> dict[str, int]:
    """The operations of one call of the solver, counted from its structure (the loops' trip
    counts times their bodies; the column products over their non-zeros)."""
    n, m = phi.rows, gamma.cols
    nz_phi = sum(map(sum, _pattern(phi)))
    nz_col = sum(map(sum, column_pattern(phi, gamma)))
    halves = 2 * nodes * m
    dot = nz_col / m  # the mean non-zeros of a column
    setup = nodes * (m * nz_phi + nz_phi + n * m) + 2 * halves
    per_half = {"mul": 5 * dot + dot * (dot + 1) / 2 + 24, "add": 5 * dot + dot * (dot + 1) / 2 + 30,
                "div": 12, "other": 6}
    chol = {"mul": n**3 / 3 + 2 * n * n, "add": n**3 / 3 + 2 * n * n, "div": 2 * n + n * n, "other": n}
    out = {}
    for kind in ("mul", "add", "div", "other"):
        out[kind] = int(iterations * (halves * per_half[kind] + chol[kind]) + (setup if kind in ("mul", "add") else 0))
    out["sqrt"] = iterations * n
    return out


def name(nodes: int, iterations: int) -> str:
    return f"apo_plan_ipm_{nodes}_{iterations}"


def solver(phi: sp.Matrix, gamma: sp.Matrix, nodes: int, iterations: int, real: str, tol: dict) -> str:
    """The static C function; returns 0 with out = {first input (m), velocity change, gap, second
    input (m)} or 1."""
    n, m = phi.rows, gamma.cols
    pp = _pattern(phi)
    cp = column_pattern(phi, gamma)
    f = "f" if real == "float" else ""
    fabs, fmax, sqrt = f"fabs{f}", f"fmax{f}", f"sqrt{f}"

    def lit(v: float) -> str:
        s = repr(float(v))
        if "e" not in s and "." not in s:
            s += ".0"
        return s + ("f" if real == "float" else "")

    nm = nodes * m
    L: list[str] = []

    def add(text: str, depth: int = 1) -> None:
        L.append("    " * depth + text)

    rows = [[r for r in range(n) if cp[i][r]] for i in range(m)]

    def dot(i: int, vec: str) -> str:
        terms = [f"g[k][{i * n + r}] * {vec}[{r}]" for r in rows[i]]
        return " + ".join(terms) if terms else lit(0.0)

    def matvec(dst: str, src: str, cols: int, depth: int) -> None:
        for r in range(n):
            for c in range(cols):
                terms = [f"phi[{r * n + q}] * {src}[{q * cols + c}]" for q in range(n) if pp[r][q]]
                add(f"{dst}[{r * cols + c}] = {' + '.join(terms) if terms else lit(0.0)};", depth)

    def per_column(body) -> None:
        """``for k`` over the intervals, the m input axes written out (each with its column's rows)."""
        add(f"for (k = 0; k < {nodes}; ++k) {{", 2)
        for i in range(m):
            add("{", 3)
            add(f"const int j = k * {m} + {i};", 4)
            body(i)
            add("}", 3)
        add("}", 2)

    HALVES = (("p", "+"), ("q", "-"))
    arrays = ("bnd", "sg", "x", "s", "z", "w", "ix", "is", "iz", "iw", "dd", "ru", "rd", "t", "dx", "cxz", "csw")
    add(f"/* The minimum-fuel plan (docs/planner.md): Mehrotra's predictor-corrector interior-point method", 0)
    add(f" * on  min sum_j (p_j + q_j)  s.t.  sum_j g_j (p_j - q_j) = d,  0 <= p_j <= P_j,  0 <= q_j <= Q_j,", 0)
    add(f" * {iterations} iterations over {nodes} intervals x {m} axes, then the certificate (terminal residual,", 0)
    add(f" * weak-duality gap). Returns 0 with out = (first interval's input[{m}], velocity change, gap, the second", 0)
    add(f" * interval's input[{m}]), else 1.", 0)
    add(" * Array j = k m + i is input axis i of interval k counted back from arrival; p and q its halves. */", 0)
    add(f"static int {name(nodes, iterations)}(const {real} phi[{n * n}], const {real} gam[{n * m}], "
        f"const {real} x0[{n}], const {real} xf[{n}], {real} h, {real} jreal, const {real} up[{m}], "
        f"const {real} lo[{m}], const {real} sc[{n}], {real} out[{2 * m + 2}])", 0)
    add("{", 0)
    add(f"{real} g[{nodes}][{n * m}];")
    for a in arrays:
        add(f"{real} {a}p[{nm}], {a}q[{nm}];")
    add(f"{real} cur[{n * m}], nxt[{n * m}], drift[{n}], tmp[{n}], d[{n}], y[{n}], rp[{n}], rhs[{n}], dy[{n}];")
    add(f"{real} hm[{n * n}], h0[{n * n}], e[{n}], ddy[{n}];")
    add("const int jact = (int)jreal;")
    add(f"{real} big = {lit(0.0)}, mu0 = {lit(0.0)}, ap = {lit(1.0)}, ad = {lit(1.0)};")
    add("int k, it, r, c;")
    for i in range(m):
        add(f"big = {fmax}(big, {fmax}(up[{i}], -lo[{i}]));")
    add(f"const {real} ref = h * big;")
    add(f"if (!(ref > {lit(0.0)})) {{")
    add("return 1;", 2)
    add("}")
    add(f"for (r = 0; r < {n * m}; ++r) {{")
    add("cur[r] = gam[r];", 2)
    add("}")
    add(f"for (r = 0; r < {n}; ++r) {{")
    add("drift[r] = x0[r];", 2)
    add("}")
    add("/* the columns phi^k gamma (k = 0: the interval that ends at arrival), the drift phi^J x0 */")
    add(f"for (k = 0; k < {nodes}; ++k) {{")
    for i in range(m):
        for r in range(n):
            add(f"g[k][{i * n + r}] = {f'sc[{r}] * cur[{r * m + i}]' if cp[i][r] else lit(0.0)};", 2)
    matvec("nxt", "cur", m, 2)
    add(f"for (r = 0; r < {n * m}; ++r) {{", 2)
    add("cur[r] = nxt[r];", 3)
    add("}", 2)
    add("if (k < jact) {", 2)
    matvec("tmp", "drift", 1, 3)
    add(f"for (r = 0; r < {n}; ++r) {{", 3)
    add("drift[r] = tmp[r];", 4)
    add("}", 3)
    add("}", 2)
    add("}")
    add(f"for (r = 0; r < {n}; ++r) {{")
    add("d[r] = sc[r] * (xf[r] - drift[r]) / ref;", 2)
    add(f"y[r] = {lit(0.0)};", 2)
    add("}")
    add("/* the halves, their bounds and masks (a masked half: sg 0, bound 1, decoupled at its centre) */")
    add(f"for (k = 0; k < {nodes}; ++k) {{")
    for i in range(m):
        j = f"k * {m} + {i}"
        for hv, bexpr in (("p", f"up[{i}] * h / ref"), ("q", f"-lo[{i}] * h / ref")):
            add(f"{{", 2)
            add(f"const {real} b = {bexpr};", 3)
            add(f"sg{hv}[{j}] = (k < jact && b > {lit(0.0)}) ? {lit(1.0)} : {lit(0.0)};", 3)
            add(f"bnd{hv}[{j}] = (sg{hv}[{j}] > {lit(0.0)}) ? b : {lit(1.0)};", 3)
            add(f"x{hv}[{j}] = {lit(0.5)} * bnd{hv}[{j}];", 3)
            add(f"s{hv}[{j}] = bnd{hv}[{j}] - x{hv}[{j}];", 3)
            add(f"z{hv}[{j}] = {lit(2.0)};", 3)
            add(f"w{hv}[{j}] = {lit(1.0)};", 3)
            add(f"mu0 += x{hv}[{j}] * z{hv}[{j}] + s{hv}[{j}] * w{hv}[{j}];", 3)
            add("}", 2)
    add("}")
    add(f"mu0 = mu0 / {lit(4 * nm)};")
    add(f"for (it = 0; it < {iterations}; ++it) {{")
    add(f"{real} mu = {lit(0.0)}, mua = {lit(0.0)}, api = {lit(1.0)}, adi = {lit(1.0)};", 2)
    add(f"for (r = 0; r < {n}; ++r) {{", 2)
    add("rp[r] = d[r];", 3)
    add("}", 2)
    add(f"for (r = 0; r < {n * n}; ++r) {{", 2)
    add(f"hm[r] = {lit(0.0)};", 3)
    add("}", 2)
    add("/* residuals, the inverses, the scaling D = 1 / (z/x + w/s) and H = sum g g' (D_p + D_q) */", 2)

    def pass_a(i):
        add(f"const {real} gy = {dot(i, 'y')};", 4)
        for hv, sign in HALVES:
            add(f"ru{hv}[j] = bnd{hv}[j] - x{hv}[j] - s{hv}[j];", 4)
            add(f"rd{hv}[j] = {lit(1.0)} {'-' if sign == '+' else '+'} sg{hv}[j] * gy - z{hv}[j] + w{hv}[j];", 4)
            for v in ("x", "s", "z", "w"):
                add(f"i{v}{hv}[j] = {lit(1.0)} / {v}{hv}[j];", 4)
            add(f"dd{hv}[j] = {lit(1.0)} / (z{hv}[j] * ix{hv}[j] + w{hv}[j] * is{hv}[j]);", 4)
            add(f"mu += x{hv}[j] * z{hv}[j] + s{hv}[j] * w{hv}[j];", 4)
        add(f"const {real} un = sgp[j] * xp[j] - sgq[j] * xq[j];", 4)
        add(f"const {real} ds = sgp[j] * ddp[j] + sgq[j] * ddq[j];", 4)
        for r in rows[i]:
            add(f"rp[{r}] -= g[k][{i * n + r}] * un;", 4)
        for a in rows[i]:
            for b in rows[i]:
                if b <= a:
                    add(f"hm[{a * n + b}] += ds * g[k][{i * n + a}] * g[k][{i * n + b}];", 4)

    per_column(pass_a)
    add(f"mu = mu / {lit(4 * nm)};", 2)
    add("/* Cholesky factor of H + delta diag(H) in place (lower triangle), each pivot tested: the relative", 2)
    add(" * regularisation keeps the factor defined where the programme is degenerate (fewer fractional", 2)
    add(" * inputs than rows: H tends to a singular matrix as the iterates converge) */", 2)
    add(f"for (r = 0; r < {n * n}; ++r) {{", 2)
    add("h0[r] = hm[r];", 3)
    add("}", 2)
    add(f"for (r = 0; r < {n}; ++r) {{", 2)
    add(f"hm[r * {n} + r] = hm[r * {n} + r] * {lit(1.0 + tol['regularization'])};", 3)
    add("}", 2)
    add(f"for (r = 0; r < {n}; ++r) {{", 2)
    add("for (c = 0; c <= r; ++c) {", 3)
    add(f"{real} v = hm[r * {n} + c];", 4)
    add("int p;", 4)
    add("for (p = 0; p < c; ++p) {", 4)
    add(f"v -= hm[r * {n} + p] * hm[c * {n} + p];", 5)
    add("}", 4)
    add("if (r == c) {", 4)
    add(f"if (!(v > {lit(0.0)})) {{", 5)
    add("return 1;", 6)
    add("}", 5)
    add(f"hm[r * {n} + r] = {sqrt}(v);", 5)
    add("} else {", 4)
    add(f"hm[r * {n} + c] = v / hm[c * {n} + c];", 5)
    add("}", 4)
    add("}", 3)
    add("}", 2)

    def rx(hv: str, predictor: bool) -> tuple[str, str]:
        if predictor:
            return f"-x{hv}[j] * z{hv}[j]", f"-s{hv}[j] * w{hv}[j]"
        return (f"target - x{hv}[j] * z{hv}[j] - cxz{hv}[j]", f"target - s{hv}[j] * w{hv}[j] - csw{hv}[j]")

    def chol_solve(dst: str, src: str) -> None:
        """dst = (L L')^-1 src with the factor in hm (forward, then back substitution)"""
        for a in range(n):
            terms = "".join(f" - hm[{a * n + b}] * {dst}[{b}]" for b in range(a))
            add(f"{dst}[{a}] = ({src}[{a}]{terms}) / hm[{a * n + a}];", 2)
        for a in reversed(range(n)):
            terms = "".join(f" - hm[{b * n + a}] * {dst}[{b}]" for b in range(a + 1, n))
            add(f"{dst}[{a}] = ({dst}[{a}]{terms}) / hm[{a * n + a}];", 2)

    def direction(predictor: bool) -> None:
        add(f"/* the {'predictor' if predictor else 'corrector'}: rhs, dy = H^-1 rhs, dx and the longest steps */", 2)
        add(f"for (r = 0; r < {n}; ++r) {{", 2)
        add("rhs[r] = rp[r];", 3)
        add("}", 2)

        def pass_b(i):
            for hv, _ in HALVES:
                a, b = rx(hv, predictor)
                add(f"t{hv}[j] = ({a}) * ix{hv}[j] - (({b}) - w{hv}[j] * ru{hv}[j]) * is{hv}[j] - rd{hv}[j];", 4)
            add(f"const {real} tn = sgp[j] * ddp[j] * tp[j] - sgq[j] * ddq[j] * tq[j];", 4)
            for r in rows[i]:
                add(f"rhs[{r}] -= g[k][{i * n + r}] * tn;", 4)

        per_column(pass_b)
        chol_solve("dy", "rhs")
        add(f"/* {REFINEMENTS} steps of iterative refinement against H itself (h0) */", 2)
        for _ in range(REFINEMENTS):
            for a in range(n):
                terms = "".join(f" - h0[{max(a, b) * n + min(a, b)}] * dy[{b}]" for b in range(n))
                add(f"e[{a}] = rhs[{a}]{terms};", 2)
            chol_solve("ddy", "e")
            for a in range(n):
                add(f"dy[{a}] += ddy[{a}];", 2)
        add(f"api = {lit(1.0)};", 2)
        add(f"adi = {lit(1.0)};", 2)

        def pass_c(i):
            add(f"const {real} gd = {dot(i, 'dy')};", 4)
            for hv, sign in HALVES:
                a, b = rx(hv, predictor)
                add("{", 4)
                add(f"const {real} dxh = dd{hv}[j] * ({'' if sign == '+' else '-'}sg{hv}[j] * gd + t{hv}[j]);", 5)
                add(f"const {real} dsh = ru{hv}[j] - dxh;", 5)
                add(f"const {real} dzh = (({a}) - z{hv}[j] * dxh) * ix{hv}[j];", 5)
                add(f"const {real} dwh = (({b}) - w{hv}[j] * ru{hv}[j] + w{hv}[j] * dxh) * is{hv}[j];", 5)
                add(f"dx{hv}[j] = dxh;", 5)
                if predictor:
                    add(f"cxz{hv}[j] = dxh * dzh;", 5)
                    add(f"csw{hv}[j] = dsh * dwh;", 5)
                add(f"api = {fmax}(api, {fmax}(-dxh * ix{hv}[j], -dsh * is{hv}[j]));", 5)
                add(f"adi = {fmax}(adi, {fmax}(-dzh * iz{hv}[j], -dwh * iw{hv}[j]));", 5)
                add("}", 4)

        per_column(pass_c)

    direction(True)
    add(f"ap = {lit(1.0)} / api;", 2)
    add(f"ad = {lit(1.0)} / adi;", 2)
    add("/* the centring target from the predictor's complementarity */", 2)

    def pass_d(i):
        for hv, _ in HALVES:
            add("{", 4)
            add(f"const {real} dxh = dx{hv}[j];", 5)
            add(f"const {real} dzh = (-x{hv}[j] * z{hv}[j] - z{hv}[j] * dxh) * ix{hv}[j];", 5)
            add(f"const {real} dwh = (-s{hv}[j] * w{hv}[j] - w{hv}[j] * ru{hv}[j] + w{hv}[j] * dxh) * is{hv}[j];", 5)
            add(f"mua += (x{hv}[j] + ap * dxh) * (z{hv}[j] + ad * dzh) "
                f"+ (s{hv}[j] + ap * (ru{hv}[j] - dxh)) * (w{hv}[j] + ad * dwh);", 5)
            add("}", 4)

    per_column(pass_d)
    add(f"mua = mua / {lit(4 * nm)};", 2)
    add(f"const {real} ratio = mua / mu;", 2)
    add(f"const {real} target = {fmax}(ratio * ratio * ratio * mu, {lit(tol['mu_floor'])} * mu0);", 2)
    direction(False)
    add(f"ap = {lit(0.99)} / api;", 2)
    add(f"ad = {lit(0.99)} / adi;", 2)

    def pass_g(i):
        for hv, _ in HALVES:
            a, b = rx(hv, False)
            add("{", 4)
            add(f"const {real} dxh = dx{hv}[j];", 5)
            add(f"const {real} dzh = (({a}) - z{hv}[j] * dxh) * ix{hv}[j];", 5)
            add(f"const {real} dwh = (({b}) - w{hv}[j] * ru{hv}[j] + w{hv}[j] * dxh) * is{hv}[j];", 5)
            add(f"x{hv}[j] = x{hv}[j] + ap * dxh;", 5)
            add(f"s{hv}[j] = s{hv}[j] + ap * (ru{hv}[j] - dxh);", 5)
            add(f"z{hv}[j] = z{hv}[j] + ad * dzh;", 5)
            add(f"w{hv}[j] = w{hv}[j] + ad * dwh;", 5)
            add("}", 4)

    per_column(pass_g)
    add(f"for (r = 0; r < {n}; ++r) {{", 2)
    add("y[r] = y[r] + ad * dy[r];", 3)
    add("}", 2)
    add("}")
    add("/* the certificate: the terminal residual r = d - G u, and the weak-duality gap of the final")
    add(" * multipliers, cost - (d'y - sum P max(0, g'y - 1) - sum Q max(0, -g'y - 1)), summed as its")
    add(" * non-negative terms x (1 - c) or (P - x) (c - 1), c = +-g'y, less r'y: no cancellation */")
    add(f"{real} cost = {lit(0.0)}, gap = {lit(0.0)}, resid = {lit(0.0)}, dmax = {lit(1.0)};")
    for i in range(2 * m + 2):
        add(f"out[{i}] = {lit(0.0)};")
    add(f"for (r = 0; r < {n}; ++r) {{")
    add("rp[r] = d[r];", 2)
    add(f"dmax = {fmax}(dmax, {fabs}(d[r]));", 2)
    add("}")
    add(f"for (k = 0; k < {nodes}; ++k) {{")
    for i in range(m):
        add("{", 2)
        add(f"const int j = k * {m} + {i};", 3)
        add(f"const {real} gy = {dot(i, 'y')};", 3)
        add(f"const {real} un = sgp[j] * xp[j] - sgq[j] * xq[j];", 3)
        for r in rows[i]:
            add(f"rp[{r}] -= g[k][{i * n + r}] * un;", 3)
        add("cost += sgp[j] * xp[j] + sgq[j] * xq[j];", 3)
        for hv, c in (("p", "gy"), ("q", "-gy")):
            add(f"gap += sg{hv}[j] * (({c} <= {lit(1.0)}) ? x{hv}[j] * ({lit(1.0)} - ({c})) "
                f": (bnd{hv}[j] - x{hv}[j]) * (({c}) - {lit(1.0)}));", 3)
        add("if (k == jact - 1) {", 3)
        add(f"out[{i}] = un * ref / h;", 4)
        add("}", 3)
        add("if (k == jact - 2) {", 3)
        add(f"out[{m + 2 + i}] = un * ref / h;", 4)
        add("}", 3)
        add("}", 2)
    add("}")
    add(f"for (r = 0; r < {n}; ++r) {{")
    add(f"resid = {fmax}(resid, {fabs}(rp[r]));", 2)
    add("gap -= rp[r] * y[r];", 2)
    add("}")
    add("/* the rounding of the programme's data (columns and drift: up to nodes products by phi) */")
    add(f"gap += {lit(tol['gap_rounding'])} * cost;")
    add(f"out[{m}] = cost * ref;")
    add(f"out[{m + 1}] = {fmax}(gap, {lit(0.0)}) * ref;")
    add("/* a gap below -tolerance would be no certificate (the multipliers are not to be trusted) */")
    add(f"const {real} gtol = {fmax}({lit(tol['tol_gap'])} * cost, {lit(tol['gap_floor'])});")
    add(f"if (!(resid <= {lit(tol['tol_residual'])} * dmax && {fabs}(gap) <= gtol)) {{")
    add("return 1;", 2)
    add("}")
    add("return 0;")
    add("}", 0)
    return "\n".join(L) + "\n"
