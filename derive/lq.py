"""Finite-horizon LQ by series (chapter 7, appendices C-E; docs/derivations.md section 6).

Hamiltonian H = [A, -B R^-1 B^T; -Q, -A^T]; X = [U; V] with X' = H X, X(s_f) = [I; S_f] and
S = V U^-1. Every series below is built term by term in the exponential-polynomial algebra of
:mod:`derive.series`, all integrals running from the horizon end s_f:

- Picard iteration (PI): P_0 = X_f, P_{i+1} = int H P_i, X^(k) = sum_{i<=k} P_i.
- HC case 1 (App. C, N = the DRE, L(S) = S'): S_0 = S_f, G_i the coefficient of p^i of
  N(sum p^j S_j); S_1 = h int G_0, S_{i+1} = S_i + h int G_i (i >= 1), S^(k) = sum S_i.
- HC case 2 (App. D, N(X) = X' - H X, L = d/dt): C_0 = X_f, C_1 = -h int H C_0,
  C_{i+1} = (1 + h) C_i - h int H C_i.
- HC case 3 (App. E, L(X) = X' - X): C_0 = X_f, C_1 = h int (I - H) C_0,
  C_{i+1} = (1 + h) C_i + h int (I - H) C_i; X_i = e^{t - t_f} C_i, a factor that cancels in V U^-1.
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

from apogen.derive import series as ser
from apogen.derive.series import EP, Mat, mat_add, mat_const, mat_map, mat_mul, mat_scale, mat_sub, mat_T


@dataclass
class LQProblem:
    """An LQ problem whose A(s) is a matrix of exponential polynomials; B, Q, R, S_f constant."""

    name: str
    A: Mat
    M: Mat  # B R^-1 B^T
    Q: Mat
    Sf: Mat
    numeric: bool = False  # float (complex) coefficients instead of exact ones

    @property
    def n(self) -> int:
        return len(self.A)

    def hamiltonian(self) -> Mat:
        n = self.n
        H = ser.mat_zero(2 * n, 2 * n)
        AT = mat_T(self.A)
        for i in range(n):
            for j in range(n):
                H[i][j] = self.A[i][j]
                H[i][n + j] = -self.M[i][j]
                H[n + i][j] = -self.Q[i][j]
                H[n + i][n + j] = -AT[i][j]
        return H

    def xf(self) -> Mat:
        n = self.n
        return ser.vstack(self.eye(n), self.Sf)

    def eye(self, n: int) -> Mat:
        return mat_const([[1 if i == j else 0 for j in range(n)] for i in range(n)], self.numeric)


def _integral(X: Mat) -> Mat:
    return mat_map(X, EP.integral)


def picard(p: LQProblem, order: int) -> list[Mat]:
    H = p.hamiltonian()
    terms = [p.xf()]
    for _ in range(order):
        terms.append(_integral(mat_mul(H, terms[-1])))
    return terms


def hc2(p: LQProblem, order: int, h: Fraction) -> list[Mat]:
    H = p.hamiltonian()
    terms = [p.xf()]
    if order >= 1:
        terms.append(mat_scale(_integral(mat_mul(H, terms[0])), -h))
    for _ in range(2, order + 1):
        c = terms[-1]
        terms.append(mat_sub(mat_scale(c, 1 + h), mat_scale(_integral(mat_mul(H, c)), h)))
    return terms


def hc3(p: LQProblem, order: int, h: Fraction) -> list[Mat]:
    H = p.hamiltonian()
    n2 = 2 * p.n
    IH = mat_sub(p.eye(n2), H)
    terms = [p.xf()]
    if order >= 1:
        terms.append(mat_scale(_integral(mat_mul(IH, terms[0])), h))
    for _ in range(2, order + 1):
        c = terms[-1]
        terms.append(mat_add(mat_scale(c, 1 + h), mat_scale(_integral(mat_mul(IH, c)), h)))
    return terms


def hc1(p: LQProblem, order: int, h: Fraction) -> list[Mat]:
    """S_i of Appendix C (2x2 blocks of the Riccati matrix, no U^-1)."""
    AT = mat_T(p.A)
    terms = [p.Sf]

    def G(i: int) -> Mat:
        g = mat_add(mat_map(terms[i], EP.derivative), mat_add(mat_mul(AT, terms[i]), mat_mul(terms[i], p.A)))
        for j in range(i + 1):
            g = mat_sub(g, mat_mul(mat_mul(terms[j], p.M), terms[i - j]))
        if i == 0:
            g = mat_add(g, p.Q)
        return g

    if order >= 1:
        terms.append(mat_scale(_integral(G(0)), h))
    for i in range(1, order):
        terms.append(mat_add(terms[i], mat_scale(_integral(G(i)), h)))
    return terms


def partial_sums(terms: list[Mat]) -> list[Mat]:
    out, acc = [], None
    for t in terms:
        acc = t if acc is None else mat_add(acc, t)
        out.append(acc)
    return out


def two_dof_example() -> LQProblem:
    """Table 7-1: A = [[0, 1], [sin t, 0]], B = [0; 1], Q = R = S_f = I (t = t_f + tau)."""
    half_i = ser.QI(0, Fraction(-1, 2))  # sin t = (w e^{i tau} - w^-1 e^{-i tau}) / (2i)
    sin_t = EP({(0, 1, 1): half_i, (0, -1, -1): -half_i})
    A = [[EP(), EP.const(ser.QI(1))], [sin_t, EP()]]
    M = mat_const([[0, 0], [0, 1]])
    eye = mat_const([[1, 0], [0, 1]])
    return LQProblem("two_dof", A, M, eye, eye)
