"""The APF / AAPF derivations (SPEC section 4) against the text's printed forms and numerics."""
import numpy as np
import sympy as sp

from apogen.derive import apf


def test_gradient_and_rate_match_the_printed_forms():
    s = apf.apf_symbols(2)
    phi = apf.potential(s)
    grad = apf.gradient(phi, s.x)
    eps = s.x - s.xf
    printed = s.P * eps
    for o, N, psi, sig in zip(s.obs, s.Ns, s.psi, s.sigma):
        d = s.x - o
        printed -= 2 * psi / sig * sp.exp(-(d.T * N * d)[0] / sig) * N * d
    assert (grad - printed).applyfunc(sp.simplify) == sp.zeros(3, 1)
    # static obstacles and goal: phi_dot = grad phi . x'  (chapter 5)
    rate = apf.rate(phi, s).subs({v: 0 for v in list(s.xfd) + [c for od in s.obsd for c in od]})
    assert sp.simplify(rate - (printed.T * s.xd)[0]) == 0


def test_rate_is_the_time_derivative_along_a_trajectory():
    s = apf.apf_symbols(1)
    t = sp.Symbol("t", real=True)
    rng = np.random.default_rng(1)
    path = {}
    for v, vd in zip(list(s.x) + list(s.xf) + list(s.obs[0]), list(s.xd) + list(s.xfd) + list(s.obsd[0])):
        a, b, c = rng.normal(size=3)
        path[v] = a + b * t + c * t**2
        path[vd] = sp.diff(path[v], t)
    nums = {s.psi[0]: 2.0, s.sigma[0]: 3.0, s.k: 0.5}
    P = sp.Matrix([[2, 0.1, 0], [0.1, 1, 0.2], [0, 0.2, 1.5]])
    N = sp.Matrix([[1, 0, 0.1], [0, 2, 0], [0.1, 0, 1]])
    sub = {**{a: b for a, b in zip(s.P, P)}, **{a: b for a, b in zip(s.Ns[0], N)}, **nums}
    phi_t = apf.potential(s).subs(sub).subs(path)
    rate_t = apf.rate(apf.potential(s), s).subs(sub).subs(path)
    for tv in (0.0, 0.7, -1.3):
        assert abs(float(sp.diff(phi_t, t).subs(t, tv)) - float(rate_t.subs(t, tv))) < 1e-12


def test_linear_parameterisation_is_the_printed_y_plus_z():
    th = apf.vec("th", 6)
    thd = apf.vec("thd", 6)
    eps = apf.vec("eps")
    W = apf.linear_parameterisation(th, thd, eps)
    R = apf.cholesky_factor(th)
    xi = R * eps
    Y = sp.Matrix([[xi[0], 0, 0, 0, 0, 0], [0, xi[0], 0, xi[1], 0, 0], [0, 0, xi[0], 0, xi[1], xi[2]]])
    r11, r12, r13, r22, r23, r33 = th
    e1, e2, e3 = eps
    Z = sp.Matrix([[r11 * e1, r11 * e2, r11 * e3, 0, 0, 0],
                   [r12 * e1, r12 * e2, r12 * e3, r22 * e2, r22 * e3, 0],
                   [r13 * e1, r13 * e2, r13 * e3, r23 * e2, r23 * e3, r33 * e3]])
    assert (W - Y - Z).applyfunc(sp.expand) == sp.zeros(3, 6)


def test_update_law_gives_edot_equal_minus_e():
    """With theta_dot from (6-3), e_dot = Kd x' + Kf x_f' + d/dt(R'R) eps + R'R (x' - x_f') = -e."""
    rng = np.random.default_rng(4)
    th = sp.Matrix(rng.uniform(0.5, 2.0, 6))
    eps = sp.Matrix(rng.normal(size=3))
    xd, xfd, e = (sp.Matrix(rng.normal(size=3)) for _ in range(3))
    Kd, Kf = sp.Matrix(rng.normal(size=(3, 3))), sp.Matrix(rng.normal(size=(3, 3)))
    thd_sym = apf.vec("thd", 6)
    W = apf.linear_parameterisation(th, thd_sym, eps)
    thd = apf.update_law(W, Kd, Kf, th, eps, xd, xfd, e)
    R = apf.cholesky_factor(th)
    edot = Kd * xd + Kf * xfd + W * thd + R.T * R * (xd - xfd)
    assert np.allclose(np.array(edot + e, float), 0, atol=1e-12)
