"""Independent numerics for the LQ kernels: the series recurrences by quadrature on a grid,
the backward DRE, and the Hamiltonian's matrix exponential."""
from __future__ import annotations

import numpy as np
from scipy.integrate import cumulative_simpson, solve_ivp
from scipy.linalg import expm

from apogen.harness.check.reference import cwh_matrix, two_dof_matrix, yath_theta_matrix


def _cumint(F: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """int_{grid[-1]}^{t} F ds for every t of the grid (grid ends at t_f), Simpson's rule."""
    c = cumulative_simpson(F, x=grid, axis=0, initial=0.0)
    return c - c[-1]


def series_by_quadrature(method: str, order: int, h: float, grid: np.ndarray, A, M, Q, Sf):
    """Terms of PI / HC1 / HC2 / HC3 (docs/derivations.md section 6) on ``grid`` (ending at t_f)."""
    n = Sf.shape[0]
    As = np.array([A(t) for t in grid])
    H = np.array([np.block([[a, -M], [-Q, -a.T]]) for a in As])
    Xf = np.vstack([np.eye(n), Sf])
    if method == "hc1":
        S = [np.broadcast_to(Sf, (len(grid), n, n)).copy()]
        dS = [np.zeros_like(S[0])]

        def G(i):
            g = dS[i] + np.einsum("kji,kjl->kil", As, S[i]) + S[i] @ As
            for j in range(i + 1):
                g = g - S[j] @ M @ S[i - j]
            return g + (Q if i == 0 else 0)

        for i in range(order):
            gi = G(i)
            inc = h * _cumint(gi, grid)
            S.append(inc if i == 0 else S[i] + inc)
            dS.append(h * gi if i == 0 else dS[i] + h * gi)
        return S
    terms = [np.broadcast_to(Xf, (len(grid), 2 * n, n)).copy()]
    I2 = np.eye(2 * n)
    for i in range(order):
        c = terms[-1]
        if method == "pi":
            terms.append(_cumint(H @ c, grid))
        elif method == "hc2":
            terms.append(-h * _cumint(H @ c, grid) if i == 0 else (1 + h) * c - h * _cumint(H @ c, grid))
        elif method == "hc3":
            terms.append(h * _cumint((I2 - H) @ c, grid) if i == 0 else (1 + h) * c + h * _cumint((I2 - H) @ c, grid))
    return terms


def riccati_backward(A, B, Q, R, Sf, tf: float, t: float) -> np.ndarray:
    """S(t) by integrating the DRE (4-15) backwards from S(t_f) = S_f (Radau, tight)."""
    Ri = np.linalg.inv(R)

    def rhs(s_, x):
        S = x.reshape(Sf.shape)
        a = A(s_)
        return -(Q - S @ B @ Ri @ B.T @ S + a.T @ S + S @ a).ravel()

    if t == tf:
        return Sf.copy()
    sol = solve_ivp(rhs, (tf, t), Sf.ravel(), method="Radau", rtol=1e-12, atol=1e-12 * max(1.0, np.abs(Sf).max()))
    return sol.y[:, -1].reshape(Sf.shape)


def riccati_expm(A, B, Q, R, Sf, tau: float) -> np.ndarray:
    """S = V U^-1 with [U; V] = expm(-H tau) [I; S_f] (7-3), for moderate tau only."""
    n = A.shape[0]
    H = np.block([[A, -B @ np.linalg.solve(R, B.T)], [-Q, -A.T]])
    X = expm(-H * tau) @ np.vstack([np.eye(n), Sf])
    return np.linalg.solve(X[:n].T, X[n:].T).T


# -- validation sweeps (used by `apogen validate` and the tests) ----------------------------
def two_dof_errors(lib, method: str, grid: np.ndarray, stride: int = 80, tf: float = 20.0) -> list[float]:
    """Per order k: max |S_C - S_quad| / max(1, |S_quad|) over the grid (scaled by cond(U)/100
    where U is ill-conditioned; points with cond(U) > 1e6 are skipped)."""
    from apogen.config import Config

    c = Config().series
    order, h = {"pi": (c.pi_order, 0.0), "hc1": (c.hc1_order, c.hc1_h), "hc2": (c.hc2_order, c.hc2_h),
                "hc3": (c.hc3_order, c.hc3_h)}[method]
    terms = series_by_quadrature(method, order, h, grid, two_dof_matrix, np.diag([0.0, 1.0]), np.eye(2), np.eye(2))
    sums = np.cumsum(np.array(terms), axis=0)
    out = []
    for k in range(order + 1):
        fn = lib.functions[f"lq_two_dof_{method}_k{k}"]
        worst = 0.0
        for i in range(0, len(grid), stride):
            X = sums[k][i]
            cond = 1.0 if method == "hc1" else np.linalg.cond(X[:2])
            if cond > 1e6:
                continue
            ref = X if method == "hc1" else X[2:] @ np.linalg.inv(X[:2])
            st, S, _ = fn(grid[i], tf)
            if st != 0:
                return out + [np.inf]
            worst = max(worst, np.abs(S - ref).max() / max(1.0, np.abs(ref).max()) / max(1.0, cond / 1e2))
        out.append(worst)
    return out


def lti_errors(lib, inst, taus=None) -> tuple[float, float]:
    """(max error against the backward DRE, against expm for tau <= 0.3), normwise relative."""
    A = cwh_matrix(inst.n)
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    Q, R, Sf = np.diag(inst.q), np.diag(inst.r), np.diag(inst.sf)
    fn = lib.functions[f"lq_{inst.name}_gain"]
    e_dre = e_expm = 0.0
    for tau in taus if taus is not None else (0.0, 0.01, 0.3, 2.0, inst.tf / 3, inst.tf):
        st, S, _ = fn(tau)
        if st != 0:
            return np.inf, np.inf
        ref = riccati_backward(lambda t: A, B, Q, R, Sf, inst.tf, inst.tf - tau)
        e_dre = max(e_dre, np.abs(S - ref).max() / np.abs(ref).max())
        if tau <= 0.3:
            ref = riccati_expm(A, B, Q, R, Sf, tau)
            e_expm = max(e_expm, np.abs(S - ref).max() / np.abs(ref).max())
    return e_dre, e_expm


def _elliptic_hamiltonian(c):
    """H(theta) of the elliptic final approach from the exact coefficient functions (A-5), and
    X(theta_f) = [I; S_f,theta]."""
    thf = np.deg2rad(c.thetaf_deg)
    A = yath_theta_matrix(c.e, c.k)
    w = lambda th: c.k**2 * (1 + c.e * np.cos(th)) ** 2  # noqa: E731
    Rinv = np.diag(1 / np.array(c.r))
    Z = np.zeros((3, 3))
    Sf = np.diag(list(c.sf[:3]) + [v * w(thf) ** 2 for v in c.sf[3:]])

    def H(t):
        M = np.block([[Z, Z], [Z, Rinv / w(t) ** 3]])
        Q = np.diag(np.concatenate([np.array(c.q[:3]) / w(t), np.array(c.q[3:]) * w(t)]))
        a = A(t)
        return np.block([[a, -M], [-Q, -a.T]])

    return H, np.vstack([np.eye(6), Sf])


def elliptic_quadrature_sums(c, grid: np.ndarray) -> np.ndarray:
    """Partial sums X^(k) (k = 0..c.order) of the elliptic HC2 recurrence on ``grid`` (ending at
    theta_f), integrated by quadrature with the exact coefficient functions (A(theta) rebuilt
    from A-5, not the generator's Chebyshev interpolants); shape (order + 1, len(grid), 12, 6)."""
    Hf, Xf = _elliptic_hamiltonian(c)
    H = np.array([Hf(t) for t in grid])
    terms = [np.broadcast_to(Xf, (len(grid), 12, 6)).copy()]
    for i in range(c.order):
        integ = _cumint(H @ terms[-1], grid)
        terms.append(-c.h * integ if i == 0 else (1 + c.h) * terms[-1] - c.h * integ)
    return np.cumsum(np.array(terms), axis=0)


def elliptic_errors(lib, c, points: int = 4001, stride: int = 400) -> list[float]:
    """Per order: the generated elliptic HC2 S^(k) against the recurrence integrated on a grid
    with the exact coefficient functions (A(theta) rebuilt from A-5), normwise relative."""
    th0, thf = np.deg2rad(c.theta0_deg), np.deg2rad(c.thetaf_deg)
    grid = np.linspace(th0, thf, points)
    sums = elliptic_quadrature_sums(c, grid)
    out = []
    for k in range(c.order + 1):
        fn = lib.functions[f"lq_ell_final_hc2_k{k}"]
        worst = 0.0
        for i in range(0, len(grid), stride):
            st, S, _ = fn(grid[i])
            if st != 0:
                return out + [np.inf]
            X = sums[k][i]
            ref = np.linalg.solve(X[:6].T, X[6:].T).T
            worst = max(worst, np.abs(S - ref).max() / np.abs(ref).max())
        out.append(worst)
    return out


# -- the elliptic gain K = R^-1 B^T S, in 50 digits ------------------------------------------
# The gain's rows are the velocity rows of S, whose size relative to max|S| is as small as 1e-10
# (order 2). A double solve of S = V U^-1 in the reference would have the very round-off the
# kernels are checked for, so both references below form S and K in 50-digit arithmetic.
MP_DIGITS = 50


def elliptic_recurrence_ivp(c, thetas, rtol: float = 1e-13) -> np.ndarray:
    """Partial sums X^(k) (k = 0..c.order) of the elliptic HC2 recurrence at ``thetas``, with the
    exact coefficient functions (A-5), by adaptive integration backwards from theta_f: with
    Y_i = int_{theta_f} H C_i, the recurrence C_1 = -h Y_0, C_(i+1) = (1 + h) C_i - h Y_i is the
    linear ODE Y_i' = H C_i(Y_0..Y_(i-1)), Y(theta_f) = 0 (DOP853, error control relative to each
    component, so entries that are small near theta_f keep their relative precision, which a
    fixed-grid quadrature of the whole horizon does not give them). Shape
    (order + 1, len(thetas), 12, 6)."""
    thf = float(np.deg2rad(c.thetaf_deg))
    H, Xf = _elliptic_hamiltonian(c)
    n = c.order

    def terms_of(Y):
        C = [Xf]
        for i in range(n):
            C.append(-c.h * Y[0] if i == 0 else (1 + c.h) * C[-1] - c.h * Y[i])
        return C

    def rhs(t, y):
        Y = y.reshape(n, 12, 6)
        Ht = H(t)
        return np.array([Ht @ Ci for Ci in terms_of(Y)[:n]]).ravel()

    thetas = np.asarray(thetas, dtype=float)
    out = np.empty((n + 1, len(thetas), 12, 6))
    order = np.argsort(-thetas)  # solve_ivp wants t_eval in the direction of integration
    at_end = thetas[order] >= thf
    Ys = np.zeros((len(thetas), n, 12, 6))
    inner = thetas[order][~at_end]
    if len(inner):
        sol = solve_ivp(rhs, (thf, inner[-1]), np.zeros(n * 72), method="DOP853", t_eval=inner, rtol=rtol,
                        atol=1e-120)
        if not sol.success:
            raise RuntimeError(sol.message)
        Ys[~at_end] = sol.y.T.reshape(len(inner), n, 12, 6)
    for slot, i in enumerate(order):
        out[:, i] = np.cumsum(np.array(terms_of(Ys[slot])), axis=0)
    return out


def elliptic_series_mp(c, digits: int = MP_DIGITS) -> list:
    """The HC2 partial sums X^(k) of the generator's problem (the same Chebyshev coefficients
    of H(theta), the same h and S_f, as doubles) with every series coefficient recomputed in
    ``digits`` digits: per order a 12 x 6 nested list of polynomial coefficients in
    tau = theta - theta_f, constant term first (mpmath numbers)."""
    import mpmath as mp

    from apogen.derive import lq, lq_elliptic, series as ser

    p, _ = lq_elliptic.problem(c)
    with mp.workdps(digits):
        def conv(M):
            out = []
            for r in M:
                row = []
                for x in r:
                    if any(m or q or complex(v).imag for (_, m, q), v in x.terms.items()):
                        raise ValueError("the elliptic problem's coefficients are real polynomials in tau")
                    row.append(ser.EP({k: mp.mpf(complex(v).real) for k, v in x.terms.items()}))
                out.append(row)
            return out

        pm = lq.LQProblem(p.name, conv(p.A), conv(p.M), conv(p.Q), conv(p.Sf), numeric=True)
        pm.eye = lambda n: [[ser.EP.const(mp.mpf(int(i == j))) for j in range(n)] for i in range(n)]
        sums = []
        for X in lq.partial_sums(lq.hc2(pm, c.order, mp.mpf(c.h))):
            rows = []
            for r in X:
                row = []
                for x in r:
                    deg = max((a for a, _, _ in x.terms), default=-1)
                    co = [mp.mpf(0)] * (deg + 1)
                    for (a, _, _), v in x.terms.items():
                        co[a] = mp.mpf(v.real) if isinstance(v, mp.mpc) else mp.mpf(v)
                    row.append(co)
                rows.append(row)
            sums.append(rows)
    return sums


def elliptic_gain_mp(c, X, theta: float, digits: int = MP_DIGITS) -> tuple[np.ndarray, np.ndarray]:
    """(S, K) rounded to doubles, from X = [U; V] (12 x 6, doubles or mpmath numbers) at
    ``theta``, with S = V U^-1 and K = R^-1 S[3:, :] / omega formed in ``digits`` digits."""
    import mpmath as mp

    with mp.workdps(digits):
        Xm = mp.matrix([[mp.mpf(v) for v in row] for row in X])
        S = Xm[6:, :] * Xm[:6, :] ** -1
        w = mp.mpf(c.k) ** 2 * (1 + mp.mpf(c.e) * mp.cos(mp.mpf(theta))) ** 2
        K = [[S[3 + i, j] / (mp.mpf(c.r[i]) * w) for j in range(6)] for i in range(3)]
        return (np.array([[float(S[i, j]) for j in range(6)] for i in range(6)]),
                np.array([[float(v) for v in row] for row in K]))


def elliptic_series_gain_mp(c, sums, k: int, theta: float, digits: int = MP_DIGITS):
    """(S, K) of order k at ``theta`` from :func:`elliptic_series_mp`, all in ``digits`` digits."""
    import mpmath as mp

    with mp.workdps(digits):
        tau = mp.mpf(theta) - mp.mpf(float(np.deg2rad(c.thetaf_deg)))
        X = []
        for row in sums[k]:
            out = []
            for co in row:
                acc = mp.mpf(0)
                for a in reversed(co):
                    acc = acc * tau + a
                out.append(acc)
            X.append(out)
        return elliptic_gain_mp(c, X, theta, digits)


def gain_error(K: np.ndarray, ref: np.ndarray) -> dict[str, float]:
    """|K - ref| by output block (K_r = K[:, :3], K_v = K[:, 3:]) relative to max|ref| (the
    normwise measure), and entry by entry relative to |ref_ij|: "entry" over every nonzero entry,
    "entry_resolved" over the entries above the unit round-off times max|ref| (entries that are
    exactly zero in ref must be exactly zero in K, else both are inf). Below that size an entry's
    relative error is not kept by any arithmetic that forms K from O(max|K|) quantities in
    doubles (near theta_f the in-plane coupling entries of K_v fall to 1e-22 of max|K|)."""
    e = np.abs(K - ref)
    mx = np.abs(ref).max()
    nz = ref != 0
    big = np.abs(ref) > np.finfo(float).eps * mx
    rel = np.where(nz, e / np.where(nz, np.abs(ref), 1.0), 0.0)
    ent, res = float(rel.max()), float(rel[big].max()) if big.any() else 0.0
    if np.any(e[~nz] != 0):
        ent = res = np.inf
    return {"normwise": float(e.max() / mx), "K_r": float(e[:, :3].max() / mx), "K_v": float(e[:, 3:].max() / mx),
            "entry": ent, "entry_resolved": res}


def elliptic_gain_errors(lib, c, thetas, reference: str = "series") -> list[dict]:
    """Per order k: the worst :func:`gain_error` of the generated K^(k) over ``thetas``, and the
    number of points whose status is not 0 ("failures").

    ``reference``: "series", the HC2 series of the generator's problem in 50 digits
    (:func:`elliptic_series_mp`: the same Chebyshev coefficients, no double rounding anywhere);
    "recurrence", the recurrence integrated with the exact coefficient functions, independent of
    the series algebra (:func:`elliptic_recurrence_ivp`, in doubles), with S and K formed in 50
    digits from its X.
    """
    thetas = np.asarray(thetas, dtype=float)
    if reference == "series":
        sums = elliptic_series_mp(c)
        ref = lambda k, th, i: elliptic_series_gain_mp(c, sums, k, th)[1]  # noqa: E731
    elif reference == "recurrence":
        qs = elliptic_recurrence_ivp(c, thetas)
        ref = lambda k, th, i: elliptic_gain_mp(c, qs[k][i], th)[1]  # noqa: E731
    else:
        raise ValueError(reference)
    out = []
    for k in range(c.order + 1):
        fn = lib.functions[f"lq_ell_final_hc2_k{k}"]
        worst = {"normwise": 0.0, "K_r": 0.0, "K_v": 0.0, "entry": 0.0, "entry_resolved": 0.0, "failures": 0,
                 "theta_worst": None}
        for i, th in enumerate(thetas):
            st, _, K = fn(th)
            if st != 0:
                worst["failures"] += 1
                continue
            e = gain_error(K, ref(k, th, i))
            if e["normwise"] >= worst["normwise"]:
                worst["theta_worst"] = float(th)
            for key, v in e.items():
                worst[key] = max(worst[key], v)
        out.append(worst)
    return out
