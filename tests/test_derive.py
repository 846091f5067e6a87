"""The derivations against independent statements of the same mathematics."""
import mpmath
import numpy as np
import pytest
import sympy as sp
from scipy.linalg import expm

from apogen.derive import cwh, elliptic, saa
from apogen.harness.check import reference as R


def test_cwh_stm_is_the_exponential_of_a6():
    n, t = 1.3e-3, 2345.0
    got = np.array(cwh.stm(sp.Float(n), sp.Float(t)).evalf(), float)
    assert np.abs(got - expm(R.cwh_matrix(n) * t)).max() < 1e-12 * np.abs(got).max()


def test_theta_domain_model_has_undivided_coriolis_terms():
    """SPEC section 1: the seed's A22 divides the +-2 by 1 + e cos(theta); (A-5) does not."""
    A, B = elliptic.theta_domain_model()
    th, e = elliptic.theta, elliptic.e
    rho = 1 + e * sp.cos(th)
    expected21 = sp.Matrix([[3 + e * sp.cos(th), -2 * e * sp.sin(th), 0],
                            [2 * e * sp.sin(th), e * sp.cos(th), 0], [0, 0, -1]]) / rho
    expected22 = sp.Matrix([[2 * e * sp.sin(th) / rho, 2, 0], [-2, 2 * e * sp.sin(th) / rho, 0],
                            [0, 0, 2 * e * sp.sin(th) / rho]])
    assert sp.simplify(A[3:, :3] - expected21) == sp.zeros(3)
    assert sp.simplify(A[3:, 3:] - expected22) == sp.zeros(3)
    seed22 = sp.Matrix([[2 * e * sp.sin(th), 2, 0], [-2, 2 * e * sp.sin(th), 0], [0, 0, 2 * e * sp.sin(th)]]) / rho
    assert sp.simplify(A[3:, 3:] - seed22) != sp.zeros(3)
    k = elliptic.k
    assert sp.simplify(B[3:, :] - sp.eye(3) / (k**4 * rho**4)) == sp.zeros(3)


def test_theta_domain_model_matches_time_domain_a5_numerically():
    A, _ = elliptic.theta_domain_model()
    f = sp.lambdify((elliptic.theta, elliptic.e), A)
    rng = np.random.default_rng(3)
    for _ in range(5):
        e, th = rng.uniform(0, 0.9), rng.uniform(-np.pi, np.pi)
        assert np.allclose(np.array(f(th, e), float), R.yath_theta_matrix(e)(th), rtol=1e-12, atol=1e-12)


def test_fundamental_matrix_solves_the_transformed_system():
    Psi, adj, det = elliptic.fundamental_matrix()
    K, G = elliptic.transformed_model()
    assert sp.simplify(det - (1 - elliptic.e**2)) == 0
    for col in range(6):
        r = Psi[:3, col]
        rp = Psi[3:, col]
        assert (r.applyfunc(elliptic._d) - rp).applyfunc(sp.simplify) == sp.zeros(3, 1)
        res = rp.applyfunc(elliptic._d) - K * r - G * rp
        for th, e, j in ((0.3, 0.2, 0.7), (2.5, 0.85, -3.0), (-1.0, 0.0, 5.0)):
            point = {elliptic.C: sp.cos(th), elliptic.S: sp.sin(th), elliptic.Jsym: j, elliptic.e: e}
            assert max(abs(float(v.subs(point))) for v in res) < 1e-12


@pytest.mark.parametrize("e,th0,th", [(0.0, 0.3, 2.0), (0.3, -2.0, 4.5), (0.9, 0.1, 0.11), (0.9, -3.0, 9.0),
                                      (0.6, 1.0, -5.5), (0.05, 3.1, 3.2)])
def test_elapsed_j_is_the_integral(e, th0, th):
    steps, jt, _ = elliptic.elapsed_j(sp.Float(e), sp.Float(th0), sp.Float(th))
    env = {}
    for st in steps:
        for s, x in zip(st.symbols, st.exprs):
            env[s] = sp.N(x.subs(env), 30)
    with mpmath.workdps(30):
        ref = mpmath.quad(lambda x: 1 / (1 + e * mpmath.cos(x)) ** 2, mpmath.linspace(th0, th, 9))
    assert abs(float(env[jt]) - float(ref)) < 1e-13 * max(1.0, abs(float(ref)))


def test_saa_linearisation_is_a12():
    J = ((300.0, 20.0, 10.0), (20.0, 100.0, 0.0), (10.0, 0.0, 200.0))
    w = (0.25, -0.25, 0.25)
    A, B, c = saa.system_matrices(J, w)
    Ar, Br, ur = R.saa_matrices(J, w)
    assert np.allclose(np.array(A, float), Ar, rtol=0, atol=1e-14)
    assert np.allclose(np.array(B, float), Br, rtol=0, atol=1e-16)
    assert np.allclose(np.array(c, float).ravel(), ur, rtol=0, atol=1e-12)
    # the steady torque that holds the tumble, SPEC section 4: about [-8.1, 5.0, 13.1] N m
    assert np.allclose(-np.array(c, float).ravel(), [-8.125, 5.0, 13.125])


def test_saa_repeated_eigenvalues_are_refused():
    with pytest.raises(saa.DerivationError, match="repeated eigenvalues"):
        saa.modes(((300.0, 0.0, 0.0), (0.0, 100.0, 0.0), (0.0, 0.0, 200.0)), (0.0, 0.0, 0.0))


def _calls_per_step(kernel, funcs):
    """Distinct applications of ``funcs`` per step, summed over the steps (the emitter's CSE works
    per step, so that is how many times the C evaluates them)."""
    from apogen.derive.ir import Let

    total = {}
    for st in kernel.steps:
        if isinstance(st, Let):
            atoms = set().union(*[sp.sympify(e).atoms(*funcs) for e in st.exprs]) if st.exprs else set()
            for a in atoms:
                total[a.func.__name__] = total.get(a.func.__name__, 0) + 1
    return total


@pytest.mark.slow  # about 8 s: the slower tier
def test_elliptic_stm_needs_two_sincos_and_one_atan2():
    """cos, sin of theta0/2 and of the half span, one atan2, one sqrt; no floor, no Piecewise."""
    import apogen
    from apogen.config import from_dict

    k = next(k for k in apogen.derive_kernels(from_dict({}), ["ell"]) if k.name == "ell_stm")
    calls = _calls_per_step(k, (sp.sin, sp.cos, sp.atan2, sp.floor, sp.exp, sp.Pow, sp.Piecewise))
    assert calls.get("sin") == 2 and calls.get("cos") == 2 and calls.get("atan2") == 1, calls
    assert "floor" not in calls and "Piecewise" not in calls and "exp" not in calls, calls
    args = {a.args[0] for st in k.steps if hasattr(st, "exprs") for e in st.exprs for a in sp.sympify(e).atoms(sp.sin, sp.cos)}
    assert len(args) == 2, args


@pytest.mark.parametrize("e,th0,th", [(0.8, 0.0, 1e-9), (0.8, 0.3, 0.3 + 2e-7), (0.5, -999.0, 998.0), (0.79, 3.0, 3.0 + 12 * np.pi),
                                      (0.0, 1.0, -700.0), (0.3, 500.0, 500.0 - 1e-5)])
def test_elapsed_j_keeps_its_relative_precision(e, th0, th):
    """Short spans near perigee and many revolutions: J in double, from the steps as the C evaluates
    them (float64 arithmetic), against the quadrature."""
    import math

    steps, jt, _ = elliptic.elapsed_j(sp.Float(e), sp.Float(th0), sp.Float(th))
    env = {}
    for st in steps:
        for s, x in zip(st.symbols, st.exprs):
            f = sp.lambdify(sorted(x.free_symbols, key=str), x, modules="math")
            env[s] = float(f(*[env[v] for v in sorted(x.free_symbols, key=str)]))
    with mpmath.workdps(40):
        # whole revolutions: 2 pi / (1 - e^2)^(3/2) each; the rest by quadrature
        span = mpmath.mpf(th) - mpmath.mpf(th0)
        revs = int(span / (2 * mpmath.pi))
        rest = span - 2 * mpmath.pi * revs
        ref = revs * 2 * mpmath.pi / (1 - mpmath.mpf(e) ** 2) ** 1.5 + mpmath.quad(
            lambda x: 1 / (1 + e * mpmath.cos(x)) ** 2, mpmath.linspace(th0, th0 + rest, 14))
    assert math.isclose(env[jt], float(ref), rel_tol=2e-14), (env[jt], float(ref))


def test_lq_gain_evaluates_each_exponential_once():
    """The Hamiltonian's stable and unstable modes share their exponentials: one exp per distinct
    exponent (4 for the rendezvous instance, 3 for the final approach), one cos/sin pair per
    oscillating mode."""
    import apogen
    from apogen.config import from_dict

    ks = {k.name: k for k in apogen.derive_kernels(from_dict({}), ["lq_cwh"])}
    r = _calls_per_step(ks["lq_rendezvous_gain"], (sp.exp, sp.sin, sp.cos))
    f = _calls_per_step(ks["lq_final_approach_gain"], (sp.exp, sp.sin, sp.cos))
    assert r == {"exp": 4, "sin": 2, "cos": 2}, r
    assert f == {"exp": 3, "sin": 3, "cos": 3}, f


def test_solve_blocks_splits_along_the_structural_blocks_and_solves_the_same_system():
    """A 4 x 4 system whose unknowns {0, 2} and {1, 3} are coupled only among themselves: two
    Solve steps of 2 x 2, and the same solution as one dense solve (numerically, by numpy)."""
    import numpy as np

    from apogen.derive.ir import Solve, solve_blocks

    p = sp.symbols("p0:8", real=True)
    a = sp.Matrix([[p[0], 0, p[1], 0], [0, p[2], 0, p[3]], [p[4], 0, 2, 0], [0, 1, 0, p[5]]])
    b = sp.Matrix([[p[6], 0], [0, 1], [1, 0], [0, p[7]]])
    steps, x = solve_blocks("z", a, b, 1e-12, "test")
    assert [(s.a.shape, s.b.shape) for s in steps] == [((2, 2), (2, 1)), ((2, 2), (2, 1))]
    vals = dict(zip(p, [3.0, 1.0, 2.0, -1.0, 0.5, 4.0, 2.0, -3.0]))
    env = dict(vals)
    for s in steps:
        assert isinstance(s, Solve)
        sol = np.linalg.solve(np.array(s.a.subs(vals), float), np.array(s.b.subs(vals), float))
        env.update(zip(s.x, sol.ravel()))
    got = np.array(x.subs(env), float)
    ref = np.linalg.solve(np.array(a.subs(vals), float), np.array(b.subs(vals), float))
    assert np.allclose(got, ref, rtol=1e-14, atol=1e-14)
    # one block: the plain solve
    steps, _ = solve_blocks("w", sp.Matrix([[p[0], p[1]], [p[2], p[3]]]), sp.eye(2), 1e-12, "dense")
    assert len(steps) == 1 and steps[0].a.shape == (2, 2)


def test_elimination_steps_solve_in_the_natural_order_into_the_solve_symbols():
    """The unrolled elimination of a certified solve, evaluated step by step, against numpy's
    solve of the same system (a 4 x 4 with a structural zero below a pivot, three columns)."""
    import numpy as np

    from apogen.derive.ir import Let, solve
    from apogen.derive.linalg import elimination_steps

    p = sp.symbols("q0:6", real=True)
    a = sp.Matrix([[4 + p[0], 1, 0, p[1]], [1, 3, p[2], 0], [0, p[3], 5, 1], [p[4], 0, 1, 6]])
    b = sp.Matrix([[1, p[5], 0], [0, 1, 2], [p[0], 0, 1], [1, 1, 1]])
    st, x = solve("e", a, b, 1e-12, "test")
    steps = elimination_steps(st)
    assert all(isinstance(s, Let) for s in steps)
    vals = dict(zip(p, [0.5, -1.0, 0.25, 2.0, -0.75, 3.0]))
    env = dict(vals)
    for s in steps:
        for sym, e in zip(s.symbols, s.exprs):
            env[sym] = float(e.subs(env))
    got = np.array([[env[x[i, j]] for j in range(3)] for i in range(4)])
    ref = np.linalg.solve(np.array(a.subs(vals), float), np.array(b.subs(vals), float))
    assert np.allclose(got, ref, rtol=1e-13, atol=1e-14)
    # one reciprocal per pivot, no other division
    divisions = sum(1 for s in steps for e in s.exprs for q in sp.preorder_traversal(e)
                    if q.is_Pow and q.exp.is_negative)
    assert divisions == 4
