"""Artificial potential function guidance (chapters 5 and 6; docs/derivations.md section 7): the mathematics.

Pure derivations, no kernels yet: the potential (5-1, 5-2) with N Gaussian obstacles, its
gradient and rate (by differentiation, not typed in), the APF impulse (5-3), and the adaptive
APF pieces: R(theta) upper triangular, the linear parameterisation d/dt(R'R) eps = (Y + Z) theta_dot
(Y + Z obtained as a Jacobian), the error e (6-2), the update law (6-3) and the control (6-5).
"""
from __future__ import annotations

from dataclasses import dataclass

import sympy as sp


def vec(name: str, n: int = 3) -> sp.Matrix:
    return sp.Matrix(sp.symbols(f"{name}_0:{n}", real=True))


@dataclass
class ApfSymbols:
    x: sp.Matrix  # position (or attitude) [3]
    xd: sp.Matrix  # its rate [3]
    xf: sp.Matrix  # goal [3]
    xfd: sp.Matrix  # goal rate [3]
    obs: list[sp.Matrix]  # obstacle positions
    obsd: list[sp.Matrix]  # obstacle rates
    P: sp.Matrix  # attractive weight (3x3 symmetric)
    Ns: list[sp.Matrix]  # obstacle shape matrices (3x3 symmetric)
    psi: list[sp.Symbol]  # heights
    sigma: list[sp.Symbol]  # widths
    k: sp.Symbol  # gain


def sym_matrix(name: str) -> sp.Matrix:
    s = sp.symbols(f"{name}_0:6", real=True)
    return sp.Matrix([[s[0], s[1], s[2]], [s[1], s[3], s[4]], [s[2], s[4], s[5]]])


def apf_symbols(n_obs: int) -> ApfSymbols:
    return ApfSymbols(
        x=vec("x"), xd=vec("xd"), xf=vec("xf"), xfd=vec("xfd"),
        obs=[vec(f"o{i}") for i in range(n_obs)], obsd=[vec(f"od{i}") for i in range(n_obs)],
        P=sym_matrix("P"), Ns=[sym_matrix(f"N{i}") for i in range(n_obs)],
        psi=list(sp.symbols(f"psi_0:{n_obs}", positive=True)), sigma=list(sp.symbols(f"sigma_0:{n_obs}", positive=True)),
        k=sp.Symbol("k", positive=True),
    )


def repulsive(s: ApfSymbols) -> sp.Expr:
    """phi_r = sum_i psi_i exp(-(x - x_i)' N_i (x - x_i) / sigma_i)."""
    out = sp.Integer(0)
    for o, N, psi, sig in zip(s.obs, s.Ns, s.psi, s.sigma):
        d = s.x - o
        out += psi * sp.exp(-(d.T * N * d)[0] / sig)
    return out


def potential(s: ApfSymbols, P: sp.Matrix | None = None) -> sp.Expr:
    """phi = 1/2 (x - x_f)' P (x - x_f) + phi_r   (5-1, 5-2)."""
    eps = s.x - s.xf
    P = s.P if P is None else P
    return sp.Rational(1, 2) * (eps.T * P * eps)[0] + repulsive(s)


def gradient(phi: sp.Expr, x: sp.Matrix) -> sp.Matrix:
    return sp.Matrix([sp.diff(phi, xi) for xi in x])


def rate(phi: sp.Expr, s: ApfSymbols, extra: sp.Expr = 0) -> sp.Expr:
    """phi_dot = dphi/dx x' + dphi/dx_f x_f' + sum_i dphi/dx_i x_i' (+ the explicit time term)."""
    out = (gradient(phi, s.x).T * s.xd)[0] + (gradient(phi, s.xf).T * s.xfd)[0]
    for o, od in zip(s.obs, s.obsd):
        out += (gradient(phi, o).T * od)[0]
    return out + extra


def apf_impulse(s: ApfSymbols) -> sp.Matrix:
    """(5-3): the velocity change -k grad phi - (x' - x_f'), applied when phi_dot >= 0."""
    return -s.k * gradient(potential(s), s.x) - (s.xd - s.xfd)


# -- adaptive APF ---------------------------------------------------------------------------
def cholesky_factor(theta: sp.Matrix) -> sp.Matrix:
    """R(theta), theta = [rho11 rho12 rho13 rho22 rho23 rho33]."""
    t = theta
    return sp.Matrix([[t[0], t[1], t[2]], [0, t[3], t[4]], [0, 0, t[5]]])


def linear_parameterisation(theta: sp.Matrix, thetad: sp.Matrix, eps: sp.Matrix) -> sp.Matrix:
    """Y + Z with d/dt(R'R) eps = (R_dot' R + R' R_dot) eps = (Y + Z) theta_dot, as a Jacobian."""
    R = cholesky_factor(theta)
    Rd = cholesky_factor(thetad)
    lhs = (Rd.T * R + R.T * Rd) * eps
    return lhs.jacobian(thetad)


def adaptive_error(qd: sp.Matrix, theta: sp.Matrix, eps: sp.Matrix) -> sp.Matrix:
    """(6-2): e = q_d(x) - (-grad phi_a) = q_d(x) + R'R (x - x_f)."""
    R = cholesky_factor(theta)
    return qd + R.T * R * eps


def update_law(W: sp.Matrix, Kd: sp.Matrix, Kf: sp.Matrix, theta: sp.Matrix, eps: sp.Matrix,
               xd: sp.Matrix, xfd: sp.Matrix, e: sp.Matrix) -> sp.Matrix:
    """(6-3): theta_dot = -(Y+Z)^# [Kd x' + Kf x_f' + R'R (x' - x_f') + e], (Y+Z)^# = W'(W W')^-1.

    Kd = Phi22(-T) Phi12^-1(-T) and Kf = Phi12^-1(T) come from the STM; it gives e_dot = -e.
    """
    R = cholesky_factor(theta)
    rhs = Kd * xd + Kf * xfd + R.T * R * (xd - xfd) + e
    WWt = W * W.T
    return -W.T * (WWt.adjugate() / WWt.det()) * rhs


def aapf_impulse(s: ApfSymbols, theta: sp.Matrix) -> sp.Matrix:
    """(6-5): -R'R (x - x_f) - k grad phi_r - (x' - x_f'), applied when phi_dot >= 0."""
    R = cholesky_factor(theta)
    return -R.T * R * (s.x - s.xf) - s.k * gradient(repulsive(s), s.x) - (s.xd - s.xfd)
