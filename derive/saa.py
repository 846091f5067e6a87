"""Small-angle relative attitude about a tumbling target (A-11 and A-12; docs/derivations.md section 3).

The linear model is derived here by linearising Euler's equation (A-11) about alpha = 0; the
STM of this LTI model, whose J and omega_t are fixed at generation, is its spectral
decomposition computed in 50-digit arithmetic: Phi(t) = sum over modes of real matrices times
exp(sigma t), exp(sigma t) cos(w t), exp(sigma t) sin(w t).
"""
from __future__ import annotations

import functools

import mpmath
import sympy as sp

DIGITS = 50


class DerivationError(ValueError):
    """The configuration admits no derivation of this kind (the message says why)."""


def skew(a: sp.Matrix) -> sp.Matrix:
    return sp.Matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _exact(values) -> sp.Matrix:
    return sp.Matrix(values).applyfunc(lambda v: sp.Rational(float(v)))


@functools.lru_cache(maxsize=None)
def system_matrices(inertia: tuple, omega_t: tuple) -> tuple[sp.ImmutableMatrix, sp.ImmutableMatrix, sp.ImmutableMatrix]:
    """(A, B, c): alpha_dd = A21 alpha + A22 alpha_d + J^-1 u with u = tau + c, c = -omega_t x J omega_t.

    Linearisation of (A-11), J (alpha_dd - alpha_d x w) + w_c x J w_c = tau,
    w_c = alpha_d + (I - alpha x) w, about alpha = alpha_d = 0 (gives A-12).
    """
    J = _exact(inertia)
    w = _exact(omega_t)
    A21, A22, B2 = linearised_blocks(J, w)
    c = -skew(w) * J * w
    A = sp.Matrix(sp.BlockMatrix([[sp.zeros(3), sp.eye(3)], [A21, A22]]))
    B = sp.zeros(3).col_join(B2)
    return sp.ImmutableMatrix(A), sp.ImmutableMatrix(B), sp.ImmutableMatrix(c)


def linearised_blocks(J: sp.Matrix, w: sp.Matrix) -> tuple[sp.Matrix, sp.Matrix, sp.Matrix]:
    """(A21, A22, B2) of alpha_dd = A21 alpha + A22 alpha_d + B2 u, for any J and omega_t
    (numbers or symbols): the Jacobians of (A-11) at alpha = alpha_d = 0."""
    al = sp.Matrix(sp.symbols("a1:4", real=True))
    ald = sp.Matrix(sp.symbols("ad1:4", real=True))
    tau = sp.Matrix(sp.symbols("tau1:4", real=True))
    wc = ald + (sp.eye(3) - skew(al)) * w
    add = J.inv() * (tau + J * skew(ald) * w - skew(wc) * J * wc)  # solved for alpha_dd
    zero = {s: 0 for s in list(al) + list(ald) + list(tau)}
    A21 = add.jacobian(al).subs(zero).applyfunc(sp.expand)
    A22 = add.jacobian(ald).subs(zero).applyfunc(sp.expand)
    B2 = add.jacobian(tau).subs(zero)
    return A21, A22, B2


@functools.lru_cache(maxsize=None)
def modes(inertia: tuple, omega_t: tuple) -> tuple:
    """Real modal terms (sigma, w, P, Q): Phi(t) = sum exp(sigma t) (cos(w t) P + sin(w t) Q)."""
    A, _, _ = system_matrices(inertia, omega_t)
    with mpmath.workdps(DIGITS):
        Am = mpmath.matrix([[mpmath.mpf(sp.Rational(v).p) / sp.Rational(v).q for v in A.row(i)] for i in range(6)])
        lam, V = mpmath.eig(Am)
        scale = max(abs(x) for x in lam) or mpmath.mpf(1)
        tiny = mpmath.mpf(10) ** (-(DIGITS - 15)) * max(scale, 1)
        for i in range(6):
            for j in range(i + 1, 6):
                if abs(lam[i] - lam[j]) < mpmath.mpf(10) ** -8 * max(scale, 1):
                    raise DerivationError(
                        "saa: the model has repeated eigenvalues for this inertia and omega_t "
                        f"({mpmath.nstr(lam[i], 8)}); the modal STM needs distinct eigenvalues "
                        "(e.g. omega_t not along a principal axis, omega_t != 0)")
        try:
            W = mpmath.inverse(V)
        except ZeroDivisionError:
            raise DerivationError("saa: the model is defective (no eigenvector basis)") from None
        cond = mpmath.mnorm(V, 1) * mpmath.mnorm(W, 1)
        if cond > 1e8:
            raise DerivationError(f"saa: eigenvectors too ill-conditioned (cond {mpmath.nstr(cond, 3)})")
        out = []
        for i in range(6):
            lr, li = mpmath.re(lam[i]), mpmath.im(lam[i])
            if li < -tiny:
                continue  # the conjugate carries this pair
            M = V[:, i] * W[i, :]
            mmax = max(abs(M[r, q]) for r in range(6) for q in range(6))
            M = mpmath.matrix([[0 if abs(M[r, q]) <= tiny * mmax else M[r, q] for q in range(6)] for r in range(6)])
            lr = mpmath.mpf(0) if abs(lr) <= tiny else lr
            if abs(li) <= tiny:
                sigma = lr
                P = [[mpmath.re(M[r, q]) for q in range(6)] for r in range(6)]
                Q = [[mpmath.mpf(0)] * 6 for _ in range(6)]
                out.append((sigma, mpmath.mpf(0), P, Q))
            else:
                P = [[2 * mpmath.re(M[r, q]) for q in range(6)] for r in range(6)]
                Q = [[-2 * mpmath.im(M[r, q]) for q in range(6)] for r in range(6)]
                out.append((lr, li, P, Q))
        out.sort(key=lambda m: (float(m[1]), float(m[0])))
        return tuple(out)


def _f(x) -> sp.Float:
    return sp.Float(mpmath.nstr(x, 30), 30)


def mode_symbols(tag: str = "") -> list[tuple[sp.Symbol, sp.Symbol]]:
    """Names of exp(sigma t) cos(w t), exp(sigma t) sin(w t) per mode, shared by the STM and the
    forcing response of one kernel (so that they are evaluated once)."""
    return [(sp.Symbol(f"mode{i}c{tag}", real=True), sp.Symbol(f"mode{i}s{tag}", real=True)) for i in range(6)]


def stm_steps(inertia: tuple, omega_t: tuple, t: sp.Expr, tag: str = "") -> tuple[list, sp.Matrix]:
    """Steps evaluating the mode functions at t, and Phi(t) in terms of them."""
    from apogen.derive.ir import let

    pairs, phi = [], sp.zeros(6, 6)
    for (sigma, w, P, Q), (mc, ms) in zip(modes(inertia, omega_t), mode_symbols(tag)):
        s, ww = _f(sigma), _f(w)
        if w == 0:
            fc, fs = (sp.exp(s * t) if sigma != 0 else sp.Integer(1)), sp.Integer(0)
        else:
            fc, fs = sp.exp(s * t) * sp.cos(ww * t), sp.exp(s * t) * sp.sin(ww * t)
        for sym, val in ((mc, fc), (ms, fs)):
            if not val.is_Number:
                pairs.append((sym, val))
        fc = mc if not fc.is_Number else fc
        fs = ms if not fs.is_Number else fs
        phi += sp.Matrix(6, 6, lambda r, q: _f(P[r][q]) * fc + _f(Q[r][q]) * fs)
    return [let(pairs, "modal functions exp(sigma t) cos(w t), exp(sigma t) sin(w t)")], phi


def forcing_response(inertia: tuple, omega_t: tuple, T: sp.Expr, tag: str = "") -> tuple[sp.Matrix, sp.Matrix]:
    """(q_t, v_t): response at T to the constant coasting input u = -omega_t x J omega_t.

    [q_t; v_t] = int_0^T Phi(T - s) B u ds = (int_0^T Phi) B u   (B-2); the mode integrals
    int_0^T exp(s u) (cos, sin)(w u) du are written with the mode functions of :func:`stm_steps`
    (same ``tag``), which the kernel must evaluate first.
    """
    _, B, c = system_matrices(inertia, omega_t)
    with mpmath.workdps(DIGITS):
        Bu = [sum(mpmath.mpf(sp.Rational(B[r, q]).p) / sp.Rational(B[r, q]).q * mpmath.mpf(sp.Rational(c[q]).p)
                  / sp.Rational(c[q]).q for q in range(3)) for r in range(6)]
        resp = sp.zeros(6, 1)
        for (sigma, w, P, Q), (mc, ms) in zip(modes(inertia, omega_t), mode_symbols(tag)):
            s, ww = _f(sigma), _f(w)
            if w == 0:
                fc, fs = (T if sigma == 0 else (mc - 1) / s), sp.Integer(0)
            else:
                den = s**2 + ww**2
                fc = (s * mc + ww * ms - s) / den
                fs = (s * ms - ww * mc + ww) / den
            pb = [sum(P[r][q] * Bu[q] for q in range(6)) for r in range(6)]
            qb = [sum(Q[r][q] * Bu[q] for q in range(6)) for r in range(6)]
            resp += sp.Matrix([_f(pb[r]) * fc + _f(qb[r]) * fs for r in range(6)])
    return resp[:3, :], resp[3:, :]
