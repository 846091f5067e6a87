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


def elliptic_errors(lib, c, points: int = 4001, stride: int = 400) -> list[float]:
    """Per order: the generated elliptic HC2 S^(k) against the recurrence integrated on a grid
    with the exact coefficient functions (A(theta) rebuilt from A-5), normwise relative."""
    th0, thf = np.deg2rad(c.theta0_deg), np.deg2rad(c.thetaf_deg)
    grid = np.linspace(th0, thf, points)
    A = yath_theta_matrix(c.e, c.k)
    w = lambda th: c.k**2 * (1 + c.e * np.cos(th)) ** 2  # noqa: E731
    Rinv = np.diag(1 / np.array(c.r))
    Z = np.zeros((3, 3))
    Sf = np.diag(list(c.sf[:3]) + [v * w(thf) ** 2 for v in c.sf[3:]])
    H = []
    for t in grid:
        M = np.block([[Z, Z], [Z, Rinv / w(t) ** 3]])
        Q = np.diag(np.concatenate([np.array(c.q[:3]) / w(t), np.array(c.q[3:]) * w(t)]))
        H.append(np.block([[A(t), -M], [-Q, -A(t).T]]))
    H = np.array(H)
    terms = [np.broadcast_to(np.vstack([np.eye(6), Sf]), (len(grid), 12, 6)).copy()]
    for i in range(c.order):
        integ = _cumint(H @ terms[-1], grid)
        terms.append(-c.h * integ if i == 0 else (1 + c.h) * terms[-1] - c.h * integ)
    sums = np.cumsum(np.array(terms), axis=0)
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
