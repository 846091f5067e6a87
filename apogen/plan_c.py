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


def op_counts(nodes: int, iterations: int, phi: sp.Matrix, gamma: sp.Matrix, keepout: int = 0) -> dict[str, int]:
    """The operations of one call of the solver, counted from its structure (the loops' trip
    counts times their bodies; the column products over their non-zeros; with ``keepout`` W the
    window halves' keep-out coefficients and the slacks)."""
    n, m = phi.rows, gamma.cols
    K = 2 * keepout
    R = n + K
    nz_phi = sum(map(sum, _pattern(phi)))
    nz_col = sum(map(sum, column_pattern(phi, gamma)))
    halves = 2 * nodes * m
    dot = nz_col / m  # the mean non-zeros of a column
    setup = nodes * (m * nz_phi + nz_phi + n * m) + 2 * halves + keepout * (nz_phi + m * K * 8)
    per_half = {"mul": 5 * dot + dot * (dot + 1) / 2 + 24, "add": 5 * dot + dot * (dot + 1) / 2 + 30,
                "div": 12, "other": 6}
    # the window's halves in the keep-out rows (H, rp, rhs twice, the products with y and dy) and the slacks
    window = {"mul": keepout * m * K * (n + K + 12), "add": keepout * m * K * (n + K / 2 + 8),
              "div": 12 * K, "other": 6 * K}
    chol = {"mul": R**3 / 3 + 2 * R * R, "add": R**3 / 3 + 2 * R * R, "div": 2 * R + R * R, "other": R}
    out = {}
    for kind in ("mul", "add", "div", "other"):
        out[kind] = int(iterations * (halves * per_half[kind] + chol[kind] + window[kind])
                        + (setup if kind in ("mul", "add") else 0))
    out["sqrt"] = iterations * R
    return out


def name(nodes: int, iterations: int, keepout: int = 0) -> str:
    return f"apo_plan_ipm_{nodes}_{iterations}" + (f"_ko{keepout}" if keepout else "")


def solver(phi: sp.Matrix, gamma: sp.Matrix, nodes: int, iterations: int, real: str, tol: dict,
           keepout: int = 0) -> str:
    """The static C function; returns 0 with out = {first input (m), velocity change, gap, second
    input (m)} or 1. ``keepout`` W > 0: the keep-out rows of the first W intervals (two per interval,
    derive/plan_solver.py ``_keepout_rows``), each with its slack variable."""
    n, m = phi.rows, gamma.cols
    W = keepout
    K = 2 * W  # the keep-out rows, after the n state rows
    R = n + K  # the rows of the normal equations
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

    def window(body, depth: int = 2) -> None:
        """``for gi`` over the window's intervals (forward from now) that are active, the input axes
        ``ii`` inside: j the half's array index, kc its keep-out coefficients (K per half)."""
        add(f"for (gi = 0; gi < {W}; ++gi) {{", depth)
        add("const int kk = jact - 1 - gi;", depth + 1)
        add("if (kk >= 0) {", depth + 1)
        add(f"for (ii = 0; ii < {m}; ++ii) {{", depth + 2)
        add(f"const int j = kk * {m} + ii;", depth + 3)
        add(f"const int o = (gi * {m} + ii) * {K};", depth + 3)
        body(depth + 3)
        add("}", depth + 2)
        add("}", depth + 1)
        add("}", depth)

    def kdot(vec: str, depth: int = 2) -> None:
        """kyp, kyq = the window halves' keep-out coefficients times vec's keep-out rows (0 elsewhere)."""
        add(f"for (r = 0; r < {nm}; ++r) {{", depth)
        add(f"kyp[r] = {lit(0.0)};", depth + 1)
        add(f"kyq[r] = {lit(0.0)};", depth + 1)
        add("}", depth)

        def body(dp):
            add(f"for (l = 0; l < {K}; ++l) {{", dp)
            add(f"kyp[j] += kcp[o + l] * {vec}[{n} + l];", dp + 1)
            add(f"kyq[j] += kcq[o + l] * {vec}[{n} + l];", dp + 1)
            add("}", dp)
        window(body, depth)

    def keepout_setup() -> None:
        add("/* keep-out rows (derive/plan_solver.py _keepout_rows): window interval f has rows 2 f (its start", 1)
        add(" * node) and 2 f + 1 (its end node e): a_f . rho_e - h^2/8 out_f - slack = rhs_f, weighted like the", 1)
        add(" * position rows; a row beyond the active intervals keeps only its slack, at its middle */", 1)
        add(f"for (r = 0; r < {n}; ++r) {{", 1)
        add("kdr[0][r] = ko_rel0[r];", 2)
        add("}", 1)
        add(f"for (l = 0; l < {W}; ++l) {{", 1)
        matvec("tmp", "kdr[l]", 1, 2)
        add(f"for (r = 0; r < {n}; ++r) {{", 2)
        add("kdr[l + 1][r] = tmp[r];", 3)
        add("}", 2)
        add("}", 1)
        add(f"for (r = 0; r < {W * m * K}; ++r) {{", 1)
        add(f"kcp[r] = {lit(0.0)};", 2)
        add(f"kcq[r] = {lit(0.0)};", 2)
        add("}", 1)
        add("{", 1)
        add(f"const {real} bo = ko_weight * ko_slack / ref;", 2)
        add(f"for (l = 0; l < {K}; ++l) {{", 2)
        add("const int f = l / 2;", 3)
        add("const int en = f + l % 2;", 3)
        add(f"y[{n} + l] = {lit(0.0)};", 3)
        add("bndo[l] = bo;", 3)
        add(f"xo[l] = {lit(0.5)} * bo;", 3)
        add("so[l] = bo - xo[l];", 3)
        add(f"zo[l] = {lit(2.0)};", 3)
        add(f"wo[l] = {lit(1.0)};", 3)
        add("mu0 += xo[l] * zo[l] + so[l] * wo[l];", 3)
        add("if (f < jact) {", 3)
        add(f"d[{n} + l] = ko_weight * (ko_rhs[f] - (ko_a[3 * f] * kdr[en][0] + ko_a[3 * f + 1] * kdr[en][1] "
            "+ ko_a[3 * f + 2] * kdr[en][2])) / ref;", 4)
        add(f"for (gi = 0; gi < {W}; ++gi) {{", 4)
        add("const int kk = jact - 1 - gi;", 5)
        add("if (gi <= f && kk >= 0) {", 5)
        add("const int qq = (gi < en) ? en - 1 - gi : 0;", 6)
        for i in range(m):
            add("{", 6)
            add(f"const int j = kk * {m} + {i};", 7)
            resp = " + ".join(f"ko_a[3 * f + {q}] * raw[qq][{q * m + i}]" for q in range(3))
            add(f"const {real} resp = (gi < en) ? {resp} : {lit(0.0)};", 7)
            add(f"const {real} own = (gi == f) ? h / {lit(8.0)} : {lit(0.0)};", 7)
            add(f"kcp[(gi * {m} + {i}) * {K} + l] = sgp[j] * ko_weight * (resp - own * {fmax}(ko_a[3 * f + {i}], "
                f"{lit(0.0)}));", 7)
            add(f"kcq[(gi * {m} + {i}) * {K} + l] = sgq[j] * ko_weight * (-resp - own * {fmax}(-ko_a[3 * f + {i}], "
                f"{lit(0.0)}));", 7)
            add("}", 6)
        add("}", 5)
        add("}", 4)
        add("} else {", 3)
        add(f"d[{n} + l] = {lit(-0.5)} * bo;", 4)
        add("}", 3)
        add("}", 2)
        add("}", 1)

    HALVES = (("p", "+"), ("q", "-"))
    arrays = ("bnd", "sg", "x", "s", "z", "w", "ix", "is", "iz", "iw", "dd", "ru", "rd", "t", "dx", "cxz", "csw")
    add(f"/* The minimum-fuel plan (docs/planner.md): Mehrotra's predictor-corrector interior-point method", 0)
    add(f" * on  min sum_j (p_j + q_j)  s.t.  sum_j g_j (p_j - q_j) = d,  0 <= p_j <= P_j,  0 <= q_j <= Q_j,", 0)
    add(f" * {iterations} iterations over {nodes} intervals x {m} axes, then the certificate (terminal residual,", 0)
    add(f" * weak-duality gap). Returns 0 with out = (first interval's input[{m}], velocity change, gap, the second", 0)
    add(f" * interval's input[{m}]), else 1.", 0)
    add(" * Array j = k m + i is input axis i of interval k counted back from arrival; p and q its halves. */", 0)
    add(f"static int {name(nodes, iterations, W)}(const {real} phi[{n * n}], const {real} gam[{n * m}], "
        f"const {real} x0[{n}], const {real} xf[{n}], {real} h, {real} jreal, const {real} up[{m}], "
        f"const {real} lo[{m}], const {real} sc[{n}], "
        + (f"const {real} ko_rel0[{n}], const {real} ko_a[{3 * W}], const {real} ko_rhs[{W}], {real} ko_slack, "
           f"{real} ko_weight, {real} ko_on, " if W else "")
        + f"{real} out[{2 * m + 2}])", 0)
    add("{", 0)
    add(f"{real} g[{nodes}][{n * m}];")
    for a in arrays:
        add(f"{real} {a}p[{nm}], {a}q[{nm}];")
    add(f"{real} cur[{n * m}], nxt[{n * m}], drift[{n}], tmp[{n}], d[{R}], y[{R}], rp[{R}], rhs[{R}], dy[{R}];")
    add(f"{real} hm[{R * R}], h0[{R * R}], e[{R}], ddy[{R}];")
    if W:
        add("/* keep-out: the window's unscaled columns, the relative drift to its nodes, each window half's")
        add(" * coefficients in the keep-out rows (kc, by forward interval), their products with y and dy, and")
        add(" * the rows' slack variables (cost 0, column -1, bound ko) */")
        add(f"{real} raw[{W}][{n * m}], kdr[{W + 1}][{n}], kcp[{W * m * K}], kcq[{W * m * K}];")
        add(f"{real} kyp[{nm}], kyq[{nm}];")
        for a in ("bnd", "x", "s", "z", "w", "ix", "is", "iz", "iw", "dd", "ru", "rd", "t", "dx", "cxz", "csw"):
            add(f"{real} {a}o[{K}];")
        add("int l, gi, ii;")
    add("const int jact = (int)jreal;")
    add(f"{real} big = {lit(0.0)}, mu0 = {lit(0.0)}, ap = {lit(1.0)}, ad = {lit(1.0)};")
    add("int k, it, r, c;")
    for i in range(m):
        add(f"big = {fmax}(big, {fmax}(up[{i}], -lo[{i}]));")
    add(f"const {real} ref = h * big;")
    add(f"if (!(ref > {lit(0.0)}){' || !(ko_on > ' + lit(0.0) + ')' if W else ''}) {{")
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
    if W:
        add(f"if (k < {W}) {{", 2)
        add(f"for (r = 0; r < {n * m}; ++r) {{", 3)
        add("raw[k][r] = cur[r];", 4)
        add("}", 3)
        add("}", 2)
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
    if W:
        keepout_setup()
    add(f"mu0 = mu0 / {lit(4 * nm + 2 * K)};")
    add(f"for (it = 0; it < {iterations}; ++it) {{")
    add(f"{real} mu = {lit(0.0)}, mua = {lit(0.0)}, api = {lit(1.0)}, adi = {lit(1.0)};", 2)
    add(f"for (r = 0; r < {R}; ++r) {{", 2)
    add("rp[r] = d[r];", 3)
    add("}", 2)
    add(f"for (r = 0; r < {R * R}; ++r) {{", 2)
    add(f"hm[r] = {lit(0.0)};", 3)
    add("}", 2)
    if W:
        kdot("y")
    add("/* residuals, the inverses, the scaling D = 1 / (z/x + w/s) and H = sum g g' (D_p + D_q) */", 2)

    def pass_a(i):
        add(f"const {real} gy = {dot(i, 'y')};", 4)
        for hv, sign in HALVES:
            add(f"ru{hv}[j] = bnd{hv}[j] - x{hv}[j] - s{hv}[j];", 4)
            ky = f" - ky{hv}[j]" if W else ""
            add(f"rd{hv}[j] = {lit(1.0)} {'-' if sign == '+' else '+'} sg{hv}[j] * gy{ky} - z{hv}[j] + w{hv}[j];", 4)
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
                    add(f"hm[{a * R + b}] += ds * g[k][{i * n + a}] * g[k][{i * n + b}];", 4)

    per_column(pass_a)
    if W:
        add("/* the keep-out rows: the window halves' coefficients in rp and H (their products with the state", 2)
        add(" * rows and among themselves), then the slacks (cost 0, column -1) */", 2)

        def rows_h(dp):
            add(f"for (l = 0; l < {K}; ++l) {{", dp)
            add(f"const {real} cl = ddp[j] * kcp[o + l] - ddq[j] * kcq[o + l];", dp + 1)
            add(f"rp[{n} + l] -= kcp[o + l] * xp[j] + kcq[o + l] * xq[j];", dp + 1)
            add(f"for (r = 0; r < {n}; ++r) {{", dp + 1)
            add(f"hm[({n} + l) * {R} + r] += cl * g[kk][ii * {n} + r];", dp + 2)
            add("}", dp + 1)
            add("for (c = 0; c <= l; ++c) {", dp + 1)
            add(f"hm[({n} + l) * {R} + {n} + c] += ddp[j] * kcp[o + l] * kcp[o + c] + ddq[j] * kcq[o + l] * kcq[o + c];",
                dp + 2)
            add("}", dp + 1)
            add("}", dp)
        window(rows_h)
        add(f"for (l = 0; l < {K}; ++l) {{", 2)
        add("ruo[l] = bndo[l] - xo[l] - so[l];", 3)
        add(f"rdo[l] = y[{n} + l] - zo[l] + wo[l];", 3)
        for v in ("x", "s", "z", "w"):
            add(f"i{v}o[l] = {lit(1.0)} / {v}o[l];", 3)
        add(f"ddo[l] = {lit(1.0)} / (zo[l] * ixo[l] + wo[l] * iso[l]);", 3)
        add("mu += xo[l] * zo[l] + so[l] * wo[l];", 3)
        add(f"rp[{n} + l] += xo[l];", 3)
        add(f"hm[({n} + l) * {R} + {n} + l] += ddo[l];", 3)
        add("}", 2)
    add(f"mu = mu / {lit(4 * nm + 2 * K)};", 2)
    add("/* Cholesky factor of H + delta diag(H) in place (lower triangle), each pivot tested: the relative", 2)
    add(" * regularisation keeps the factor defined where the programme is degenerate (fewer fractional", 2)
    add(" * inputs than rows: H tends to a singular matrix as the iterates converge) */", 2)
    add(f"for (r = 0; r < {R * R}; ++r) {{", 2)
    add("h0[r] = hm[r];", 3)
    add("}", 2)
    add(f"for (r = 0; r < {R}; ++r) {{", 2)
    add(f"hm[r * {R} + r] = hm[r * {R} + r] * {lit(1.0 + tol['regularization'])};", 3)
    add("}", 2)
    add(f"for (r = 0; r < {R}; ++r) {{", 2)
    add("for (c = 0; c <= r; ++c) {", 3)
    add(f"{real} v = hm[r * {R} + c];", 4)
    add("int p;", 4)
    add("for (p = 0; p < c; ++p) {", 4)
    add(f"v -= hm[r * {R} + p] * hm[c * {R} + p];", 5)
    add("}", 4)
    add("if (r == c) {", 4)
    add(f"if (!(v > {lit(0.0)})) {{", 5)
    add("return 1;", 6)
    add("}", 5)
    add(f"hm[r * {R} + r] = {sqrt}(v);", 5)
    add("} else {", 4)
    add(f"hm[r * {R} + c] = v / hm[c * {R} + c];", 5)
    add("}", 4)
    add("}", 3)
    add("}", 2)

    def rx(hv: str, predictor: bool, j: str = "j") -> tuple[str, str]:
        """the complementarity right-hand sides of variable ``hv`` (a half p or q, or the slacks o) at index j"""
        if predictor:
            return f"-x{hv}[{j}] * z{hv}[{j}]", f"-s{hv}[{j}] * w{hv}[{j}]"
        return (f"target - x{hv}[{j}] * z{hv}[{j}] - cxz{hv}[{j}]", f"target - s{hv}[{j}] * w{hv}[{j}] - csw{hv}[{j}]")

    def step_lengths(hv: str, j: str, dxh: str, predictor: bool, depth: int) -> None:
        """dx of variable ``hv`` at index j from ``dxh``, its slack's and duals' steps, the predictor's
        corrections, and the longest steps to the boundary"""
        a, b = rx(hv, predictor, j)
        add(f"const {real} dxh = {dxh};", depth)
        add(f"const {real} dsh = ru{hv}[{j}] - dxh;", depth)
        add(f"const {real} dzh = (({a}) - z{hv}[{j}] * dxh) * ix{hv}[{j}];", depth)
        add(f"const {real} dwh = (({b}) - w{hv}[{j}] * ru{hv}[{j}] + w{hv}[{j}] * dxh) * is{hv}[{j}];", depth)
        add(f"dx{hv}[{j}] = dxh;", depth)
        if predictor:
            add(f"cxz{hv}[{j}] = dxh * dzh;", depth)
            add(f"csw{hv}[{j}] = dsh * dwh;", depth)
        add(f"api = {fmax}(api, {fmax}(-dxh * ix{hv}[{j}], -dsh * is{hv}[{j}]));", depth)
        add(f"adi = {fmax}(adi, {fmax}(-dzh * iz{hv}[{j}], -dwh * iw{hv}[{j}]));", depth)

    def affine_complementarity(hv: str, j: str, depth: int) -> None:
        """mua += the complementarity of variable ``hv`` at index j after the predictor's steps"""
        add(f"const {real} dxh = dx{hv}[{j}];", depth)
        add(f"const {real} dzh = (-x{hv}[{j}] * z{hv}[{j}] - z{hv}[{j}] * dxh) * ix{hv}[{j}];", depth)
        add(f"const {real} dwh = (-s{hv}[{j}] * w{hv}[{j}] - w{hv}[{j}] * ru{hv}[{j}] + w{hv}[{j}] * dxh) * is{hv}[{j}];",
            depth)
        add(f"mua += (x{hv}[{j}] + ap * dxh) * (z{hv}[{j}] + ad * dzh) "
            f"+ (s{hv}[{j}] + ap * (ru{hv}[{j}] - dxh)) * (w{hv}[{j}] + ad * dwh);", depth)

    def update(hv: str, j: str, depth: int) -> None:
        """variable ``hv`` at index j, its slack and duals moved by the corrector's steps"""
        a, b = rx(hv, False, j)
        add(f"const {real} dxh = dx{hv}[{j}];", depth)
        add(f"const {real} dzh = (({a}) - z{hv}[{j}] * dxh) * ix{hv}[{j}];", depth)
        add(f"const {real} dwh = (({b}) - w{hv}[{j}] * ru{hv}[{j}] + w{hv}[{j}] * dxh) * is{hv}[{j}];", depth)
        add(f"x{hv}[{j}] = x{hv}[{j}] + ap * dxh;", depth)
        add(f"s{hv}[{j}] = s{hv}[{j}] + ap * (ru{hv}[{j}] - dxh);", depth)
        add(f"z{hv}[{j}] = z{hv}[{j}] + ad * dzh;", depth)
        add(f"w{hv}[{j}] = w{hv}[{j}] + ad * dwh;", depth)

    def chol_solve(dst: str, src: str) -> None:
        """dst = (L L')^-1 src with the factor in hm (forward, then back substitution); written out
        for the 6 state rows, as loops with the keep-out rows (R^2 terms would be the bulk of the code)"""
        if W:
            add(f"for (r = 0; r < {R}; ++r) {{", 2)
            add(f"{real} v = {src}[r];", 3)
            add("for (c = 0; c < r; ++c) {", 3)
            add(f"v -= hm[r * {R} + c] * {dst}[c];", 4)
            add("}", 3)
            add(f"{dst}[r] = v / hm[r * {R} + r];", 3)
            add("}", 2)
            add(f"for (r = {R - 1}; r >= 0; --r) {{", 2)
            add(f"{real} v = {dst}[r];", 3)
            add(f"for (c = r + 1; c < {R}; ++c) {{", 3)
            add(f"v -= hm[c * {R} + r] * {dst}[c];", 4)
            add("}", 3)
            add(f"{dst}[r] = v / hm[r * {R} + r];", 3)
            add("}", 2)
            return
        for a in range(R):
            terms = "".join(f" - hm[{a * R + b}] * {dst}[{b}]" for b in range(a))
            add(f"{dst}[{a}] = ({src}[{a}]{terms}) / hm[{a * R + a}];", 2)
        for a in reversed(range(R)):
            terms = "".join(f" - hm[{b * R + a}] * {dst}[{b}]" for b in range(a + 1, R))
            add(f"{dst}[{a}] = ({dst}[{a}]{terms}) / hm[{a * R + a}];", 2)

    def direction(predictor: bool) -> None:
        add(f"/* the {'predictor' if predictor else 'corrector'}: rhs, dy = H^-1 rhs, dx and the longest steps */", 2)
        add(f"for (r = 0; r < {R}; ++r) {{", 2)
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
        if W:
            def rows_b(dp):
                add(f"for (l = 0; l < {K}; ++l) {{", dp)
                add(f"rhs[{n} + l] -= kcp[o + l] * ddp[j] * tp[j] + kcq[o + l] * ddq[j] * tq[j];", dp + 1)
                add("}", dp)
            window(rows_b)
            a, b = rx("o", predictor, "l")
            add(f"for (l = 0; l < {K}; ++l) {{", 2)
            add(f"to[l] = ({a}) * ixo[l] - (({b}) - wo[l] * ruo[l]) * iso[l] - rdo[l];", 3)
            add(f"rhs[{n} + l] += ddo[l] * to[l];", 3)
            add("}", 2)
        chol_solve("dy", "rhs")
        add(f"/* {REFINEMENTS} steps of iterative refinement against H itself (h0) */", 2)
        for _ in range(REFINEMENTS):
            if W:
                add(f"for (r = 0; r < {R}; ++r) {{", 2)
                add(f"{real} v = rhs[r];", 3)
                add(f"for (c = 0; c < {R}; ++c) {{", 3)
                add(f"v -= h0[(r > c) ? r * {R} + c : c * {R} + r] * dy[c];", 4)
                add("}", 3)
                add("e[r] = v;", 3)
                add("}", 2)
            else:
                for a in range(R):
                    terms = "".join(f" - h0[{max(a, b) * R + min(a, b)}] * dy[{b}]" for b in range(R))
                    add(f"e[{a}] = rhs[{a}]{terms};", 2)
            chol_solve("ddy", "e")
            if W:
                add(f"for (r = 0; r < {R}; ++r) {{", 2)
                add("dy[r] += ddy[r];", 3)
                add("}", 2)
            else:
                for a in range(R):
                    add(f"dy[{a}] += ddy[{a}];", 2)
        add(f"api = {lit(1.0)};", 2)
        add(f"adi = {lit(1.0)};", 2)
        if W:
            kdot("dy")

        def pass_c(i):
            add(f"const {real} gd = {dot(i, 'dy')};", 4)
            for hv, sign in HALVES:
                add("{", 4)
                kd = f" + ky{hv}[j]" if W else ""
                step_lengths(hv, "j", f"dd{hv}[j] * ({'' if sign == '+' else '-'}sg{hv}[j] * gd{kd} + t{hv}[j])",
                             predictor, 5)
                add("}", 4)

        per_column(pass_c)
        if W:
            add(f"for (l = 0; l < {K}; ++l) {{", 2)
            step_lengths("o", "l", f"ddo[l] * (-dy[{n} + l] + to[l])", predictor, 3)
            add("}", 2)

    direction(True)
    add(f"ap = {lit(1.0)} / api;", 2)
    add(f"ad = {lit(1.0)} / adi;", 2)
    add("/* the centring target from the predictor's complementarity */", 2)

    def pass_d(i):
        for hv, _ in HALVES:
            add("{", 4)
            affine_complementarity(hv, "j", 5)
            add("}", 4)

    per_column(pass_d)
    if W:
        add(f"for (l = 0; l < {K}; ++l) {{", 2)
        affine_complementarity("o", "l", 3)
        add("}", 2)
    add(f"mua = mua / {lit(4 * nm + 2 * K)};", 2)
    add(f"const {real} ratio = mua / mu;", 2)
    add(f"const {real} target = {fmax}(ratio * ratio * ratio * mu, {lit(tol['mu_floor'])} * mu0);", 2)
    direction(False)
    add(f"ap = {lit(0.99)} / api;", 2)
    add(f"ad = {lit(0.99)} / adi;", 2)

    def pass_g(i):
        for hv, _ in HALVES:
            add("{", 4)
            update(hv, "j", 5)
            add("}", 4)

    per_column(pass_g)
    if W:
        add(f"for (l = 0; l < {K}; ++l) {{", 2)
        update("o", "l", 3)
        add("}", 2)
    add(f"for (r = 0; r < {R}; ++r) {{", 2)
    add("y[r] = y[r] + ad * dy[r];", 3)
    add("}", 2)
    add("}")
    add("/* the certificate: the terminal residual r = d - G u, and the weak-duality gap of the final")
    add(" * multipliers, cost - (d'y - sum P max(0, g'y - 1) - sum Q max(0, -g'y - 1)), summed as its")
    add(" * non-negative terms x (1 - c) or (P - x) (c - 1), c = +-g'y, less r'y: no cancellation */")
    add(f"{real} cost = {lit(0.0)}, gap = {lit(0.0)}, resid = {lit(0.0)}, dmax = {lit(1.0)};")
    for i in range(2 * m + 2):
        add(f"out[{i}] = {lit(0.0)};")
    add(f"for (r = 0; r < {R}; ++r) {{")
    add("rp[r] = d[r];", 2)
    add(f"dmax = {fmax}(dmax, {fabs}(d[r]));", 2)
    add("}")
    if W:
        kdot("y", 1)
    add(f"for (k = 0; k < {nodes}; ++k) {{")
    for i in range(m):
        add("{", 2)
        add(f"const int j = k * {m} + {i};", 3)
        add(f"const {real} gy = {dot(i, 'y')};", 3)
        add(f"const {real} un = sgp[j] * xp[j] - sgq[j] * xq[j];", 3)
        for r in rows[i]:
            add(f"rp[{r}] -= g[k][{i * n + r}] * un;", 3)
        add("cost += sgp[j] * xp[j] + sgq[j] * xq[j];", 3)
        for hv, c in ((("p", "gy + kyp[j]"), ("q", "-gy + kyq[j]")) if W else (("p", "gy"), ("q", "-gy"))):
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
    if W:
        add("/* the keep-out rows' residuals, and their slacks' gap terms (cost 0, c = -y) */")

        def rows_r(dp):
            add(f"for (l = 0; l < {K}; ++l) {{", dp)
            add(f"rp[{n} + l] -= kcp[o + l] * xp[j] + kcq[o + l] * xq[j];", dp + 1)
            add("}", dp)
        window(rows_r, 1)
        add(f"for (l = 0; l < {K}; ++l) {{")
        add(f"const {real} cs = -y[{n} + l];", 2)
        add(f"rp[{n} + l] += xo[l];", 2)
        add(f"gap += (cs <= {lit(0.0)}) ? xo[l] * (-cs) : (bndo[l] - xo[l]) * cs;", 2)
        add("}")
    add(f"for (r = 0; r < {R}; ++r) {{")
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
