"""The elliptic final approach of section 7.5 by HC case 2 (Table 7-7), in true anomaly.

Weights are the time-domain ones of Table 7-7 on x_t = [r; v] per unit time (docs/departures.md B13):
with x = [r; r'] and v = omega r', omega = k^2 rho^2, dt = dtheta / omega,

    Q_theta = T' Q T / omega = diag(Q_11 / omega, omega Q_22),  R_theta = R / omega,
    B_theta = [0; I / omega^2]   so   M_theta = B R_theta^-1 B' = diag(0, R^-1 / omega^3),
    S_f,theta = T_f' S_f T_f = diag(S_f,11, omega_f^2 S_f,22).

A(theta) is the derived model of :mod:`derive.elliptic`. Its coefficient functions are not
integrable in closed form, so every entry of H(theta) is replaced by its Chebyshev interpolant on
the horizon, written as a polynomial in tau = theta - theta_f; the series terms are then exact
polynomials in tau. The horizon [theta_0, theta_f] is fixed at generation (a Fourier route that
keeps theta_f runtime was measured at 27,000 terms for order 4: too large to emit), the current
anomaly theta is the runtime argument. The parameters ``c`` are an
``apogen.config.EllipticLQConfig`` (any object with its fields).
"""
from __future__ import annotations

import functools
import numpy as np
import sympy as sp

from apogen.derive import elliptic, lq, series as ser


def _omega(c, th):
    return c.k**2 * (1 + c.e * np.cos(th)) ** 2


@functools.lru_cache(maxsize=None)
def _A_numeric(e: float):
    A, _ = elliptic.theta_domain_model()
    return sp.lambdify(elliptic.theta, A.subs(elliptic.e, sp.Float(e, 30)), "numpy")


def coefficient_functions(c):
    """A(theta), M(theta), Q(theta) as callables on arrays of theta, and S_f."""
    Af = _A_numeric(c.e)
    Q11, Q22 = np.diag(c.q)[:3, :3], np.diag(c.q)[3:, 3:]
    Rinv = np.diag(1 / np.array(c.r))
    Z = np.zeros((3, 3))

    def A(th):
        return np.array(Af(th), dtype=float)

    def M(th):
        return np.block([[Z, Z], [Z, Rinv / _omega(c, th) ** 3]])

    def Q(th):
        w = _omega(c, th)
        return np.block([[Q11 / w, Z], [Z, w * Q22]])

    thf = np.deg2rad(c.thetaf_deg)
    wf = _omega(c, thf)
    Sf = np.diag(list(c.sf[:3]) + [v * wf**2 for v in c.sf[3:]])
    return A, M, Q, Sf


def _poly_ep(f, c) -> tuple[ser.EP, float]:
    """Chebyshev interpolant of the scalar f(theta) on the horizon, as an EP in tau; its error."""
    th0, thf = np.deg2rad(c.theta0_deg), np.deg2rad(c.thetaf_deg)
    tau0 = th0 - thf
    fit = np.polynomial.Chebyshev.interpolate(lambda tau: f(thf + tau), c.cheb_degree, domain=[tau0, 0.0])
    coef = fit.convert(kind=np.polynomial.Polynomial, domain=[-1, 1], window=[-1, 1]).coef
    taus = np.linspace(tau0, 0.0, 401)
    ref = f(thf + taus)
    err = float(np.abs(fit(taus) - ref).max() / max(np.abs(ref).max(), 1e-300))
    return ser.EP({(a, 0, 0): complex(v) for a, v in enumerate(coef) if v != 0.0}), err


@functools.lru_cache(maxsize=None)
def problem(c) -> tuple[lq.LQProblem, float]:
    """The LQ problem with polynomial-in-tau coefficients, and the worst interpolation error."""
    A, M, Q, Sf = coefficient_functions(c)
    worst = 0.0

    def mat(F, n):
        nonlocal worst
        out = ser.mat_zero(n, n)
        probe = F(np.deg2rad(c.thetaf_deg))
        for i in range(n):
            for j in range(n):
                fij = (lambda th, i=i, j=j: np.array([F(t)[i, j] for t in np.atleast_1d(th)]))
                vals = fij(np.linspace(np.deg2rad(c.theta0_deg), np.deg2rad(c.thetaf_deg), 7))
                if not np.any(vals):
                    continue
                if np.ptp(vals) == 0.0 and probe[i, j] == vals[0]:
                    out[i][j] = ser.EP.const(complex(vals[0]))
                    continue
                ep, err = _poly_ep(fij, c)
                worst = max(worst, err)
                out[i][j] = ep
        return out

    p = lq.LQProblem("ell_final", mat(A, 6), mat(M, 6), mat(Q, 6), ser.mat_const(Sf.tolist(), True), numeric=True)
    return p, worst
