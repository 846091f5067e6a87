"""Finite-horizon LQ gain of an LTI model from the STM of its Hamiltonian (eq. 7-3).

X(t) = exp(H (t - t_f)) [I; S_f] and S = V U^-1. For a time to go tau = t_f - t the direct
product overflows long before the horizons of interest (the Hamiltonian has eigenvalues +-lambda
with |lambda| up to (q/r)^(1/4)). The STM is therefore used in its real modal form
H W = W Lambda, ordered stable modes first: with [c1; c2] = W^-1 [I; S_f] and G = c2 c1^-1,

    U' = W11 + W12 F(tau),  V' = W21 + W22 F(tau),  F(tau) = e^{-Lambda_u tau} G e^{Lambda_s tau},
    S(tau) = V' U'^-1,

the same S (both U and V were multiplied on the right by c1^-1 e^{Lambda_s tau}), with only
decaying exponentials. W, Lambda and G are computed once at generation in 50-digit arithmetic.
"""
from __future__ import annotations

import mpmath
import sympy as sp

from apogen.derive.saa import DerivationError

DIGITS = 50


def _mp(M: sp.Matrix) -> mpmath.matrix:
    return mpmath.matrix([[mpmath.mpf(sp.Rational(v).p) / sp.Rational(v).q for v in M.row(i)] for i in range(M.rows)])


def hamiltonian(A: sp.Matrix, B: sp.Matrix, Q: sp.Matrix, R: sp.Matrix) -> sp.Matrix:
    M = B * R.inv() * B.T
    return sp.Matrix(sp.BlockMatrix([[A, -M], [-Q, -A.T]]))


def modal_form(A, B, Q, R, Sf):
    """(W, blocks, G): real modal basis, per-block (sigma, omega, columns), G = c2 c1^-1."""
    n = A.rows
    H = hamiltonian(A, B, Q, R)
    with mpmath.workdps(DIGITS):
        lam, V = mpmath.eig(_mp(H))
        order = sorted(range(2 * n), key=lambda i: (mpmath.re(lam[i]) > 0, float(mpmath.im(lam[i])), float(mpmath.re(lam[i]))))
        tiny = mpmath.mpf(10) ** (-(DIGITS - 20)) * max(abs(x) for x in lam)
        cols, blocks, used = [], [], set()
        for i in order:
            if i in used:
                continue
            l = lam[i]
            if abs(mpmath.re(l)) <= tiny:
                raise DerivationError("lq: the Hamiltonian has eigenvalues on the imaginary axis "
                                      "(is (A, B) stabilisable and Q > 0?)")
            if abs(mpmath.im(l)) <= tiny:
                blocks.append((mpmath.re(l), mpmath.mpf(0), len(cols), 1))
                cols.append([mpmath.re(V[r, i]) for r in range(2 * n)])
                used.add(i)
            else:
                j = min((q for q in range(2 * n) if q not in used and q != i),
                        key=lambda q: abs(lam[q] - mpmath.conj(l)))
                if mpmath.im(l) < 0:
                    i, j, l = j, i, lam[j]
                blocks.append((mpmath.re(l), mpmath.im(l), len(cols), 2))
                cols.append([mpmath.re(V[r, i]) for r in range(2 * n)])
                cols.append([mpmath.im(V[r, i]) for r in range(2 * n)])
                used |= {i, j}
        W = mpmath.matrix(2 * n, 2 * n)
        for c, col in enumerate(cols):
            for r in range(2 * n):
                W[r, c] = col[r]
        stable = sum(b[3] for b in blocks if b[0] < 0)
        if stable != n:
            raise DerivationError(f"lq: {stable} stable modes for a state of size {n}")
        Xf = mpmath.matrix(2 * n, n)
        for i in range(n):
            Xf[i, i] = 1
        Sfm = _mp(Sf)
        for i in range(n):
            for j in range(n):
                Xf[n + i, j] = Sfm[i, j]
        c = mpmath.inverse(W) * Xf
        c1 = mpmath.matrix([[c[i, j] for j in range(n)] for i in range(n)])
        c2 = mpmath.matrix([[c[n + i, j] for j in range(n)] for i in range(n)])
        G = c2 * mpmath.inverse(c1)
    return W, blocks, G


def _f(x, scale=None) -> sp.Float:
    """A 30-digit literal; entries below 1e-30 of ``scale`` are the eigensolver's rounding: 0."""
    if scale is not None and abs(x) <= mpmath.mpf(10) ** -30 * scale:
        return sp.Integer(0)
    return sp.Float(mpmath.nstr(x, 30), 30)


def riccati_steps(A, B, Q, R, Sf, tau: sp.Symbol, tol: float):
    """Steps computing S(tau) and the gain K = R^-1 B^T S; returns (steps, S, K)."""
    from apogen.derive.ir import let, let_matrix, solve_blocks

    n = A.rows
    W, blocks, G = modal_form(A, B, Q, R, Sf)
    stable = [b for b in blocks if b[0] < 0]
    unstable = [b for b in blocks if b[0] > 0]

    # The Hamiltonian's spectrum is symmetric (lambda and -lambda), so e^{-Lambda_u tau} and
    # e^{Lambda_s tau} hold the same decaying functions: each unstable block is paired with the stable
    # block of the opposite exponent, and the exponentials, cosines and sines are computed once,
    # in one step (the emitter's CSE works per step: two steps would evaluate each twice).
    scale = max(abs(b[0]) + abs(b[1]) for b in blocks)
    close = mpmath.mpf(10) ** -30 * scale
    funcs, pairs = [], []  # funcs[i] = (sigma, omega, e^{sigma tau} [cos], e^{sigma tau} sin or None)

    def mode_functions(sigma, omega):
        """Symbols of e^{sigma tau} cos(omega tau), e^{sigma tau} sin(omega tau), sigma < 0."""
        for sg, om, fc, fs in funcs:
            if abs(sg - sigma) <= close and abs(om - omega) <= close:
                return fc, fs
        i = len(funcs)
        ex = sp.exp(_f(sigma) * tau)
        fc = sp.Symbol(f"mode{i}c", real=True)
        if omega == 0:
            fs = None
            pairs.append((fc, ex))
        else:
            fs = sp.Symbol(f"mode{i}s", real=True)
            pairs.extend([(fc, ex * sp.cos(_f(omega) * tau)), (fs, ex * sp.sin(_f(omega) * tau))])
        funcs.append((sigma, omega, fc, fs))
        return fc, fs

    def exp_block(bl, sign, offset):
        """e^{sign * Lambda * tau} restricted to the blocks, as an n x n matrix (local indices)."""
        E = sp.zeros(n, n)
        for sigma, omega, col, size in bl:
            k = col - offset
            fc, fs = mode_functions(sign * sigma, omega)
            if size == 1:
                E[k, k] = fc
            else:
                # exp(t [[s, w], [-w, s]]) = e^{s t} [[cos wt, sin wt], [-sin wt, cos wt]]; sign flips sin
                s = sign * fs
                E[k, k], E[k, k + 1], E[k + 1, k], E[k + 1, k + 1] = fc, s, -s, fc
        return E

    Es = exp_block(stable, 1, 0)  # e^{Lambda_s tau}, decaying
    Eu = exp_block(unstable, -1, n)  # e^{-Lambda_u tau}, decaying for tau > 0: the same functions
    st_e = let(pairs, "e^{sigma tau} cos(omega tau), e^{sigma tau} sin(omega tau) of the stable modes; "
                      "the unstable ones (-sigma) share them")
    gmax = max(abs(G[i, j]) for i in range(n) for j in range(n))
    wmax = max(abs(W[i, j]) for i in range(2 * n) for j in range(2 * n))
    Gs = sp.Matrix(n, n, lambda i, j: _f(G[i, j], gmax))
    st_f, F = let_matrix("fm", Eu * Gs * Es, "F(tau) = e^{-Lambda_u tau} G e^{Lambda_s tau}")
    Wm = sp.Matrix(2 * n, 2 * n, lambda i, j: _f(W[i, j], wmax))
    U = Wm[:n, :n] + Wm[:n, n:] * F
    V = Wm[n:, :n] + Wm[n:, n:] * F
    # S U = V  <=>  U^T S^T = V^T
    # one elimination per block of U' (CWH: the in-plane 4 x 4 and the out-of-plane 2 x 2)
    sv, St = solve_blocks("sol", U.T, V.T, tol, "S^T = U'^-T V'^T by elimination (fixed cost)")
    S = (St + St.T) / 2
    st_S, S = let_matrix("s", S, "S, symmetrised")
    K = R.inv() * B.T * S
    return [st_e, st_f, *sv, st_S], S, K
