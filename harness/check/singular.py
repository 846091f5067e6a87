"""Probes of the transfer kernels near their singular horizons, against a 50-digit reference.

``Phi12(T)`` of the CWH, elliptic and SAA models is singular on a discrete set of horizons; the
TPBVP, two-burn cost and velocity-profile kernels reject ``Phi12`` with ``APO_ERR_SINGULAR`` when
its Frobenius condition number is ``1/singular_tol`` or more (docs/derivations.md section 4).
Near those horizons every method loses accuracy with the conditioning, so the reference is the
same boundary-value problem solved in mpmath at 50 digits, independently of the derivations:

* CWH and SAA: ``Phi = expm(A T)`` of the model matrix written again from (A-6) and (A-12) (as
  in ``reference.py``); the SAA coasting input is a seventh state, so the same exponential gives
  the forcing response ``q_t, v_t``;
* elliptic: a Taylor-series integration (order 60, steps well inside the radius of convergence)
  of the Tschauner-Hempel form of (A-5), ``r~ = (1 + e cos theta) r``:
  ``x~'' = 3 x~ / rho + 2 y~'``, ``y~'' = -2 x~'``, ``z~'' = -z~``, converted back to [r; dr/dtheta].

The singular horizons: CWH ``n T = k pi`` (out of plane), the roots of ``tan(nT/2) = 3 nT/8`` and
``2 pi k`` (in plane); SAA and elliptic by brentq on det Phi12 of an independent reference (scipy
expm of ``reference.saa_matrices``; the Taylor integration above). ``rows`` draws horizons at
relative distances log-uniform in ``DISTANCE[precision]`` on both sides of them, over the
manifest's envelope, and compares every status-0 call with the reference (tests/test_tpbvp_guard.py
holds the guard itself: the condition-number test, the issue's example, larger sweeps).
"""
from __future__ import annotations

from functools import lru_cache

import mpmath as mp
import numpy as np
from scipy.linalg import expm
from scipy.optimize import brentq

from apogen.derive import envelope
from apogen.harness.check import reference as R

DPS = 50
#: Taylor order of the elliptic reference; steps are 0.3 of the radius of convergence (at most
#: 0.5 rad), so a step's truncation is below 0.3**60 = 4e-32 relative
ORDER = 60
#: relative distance to a singular horizon, log-uniform in this range (both sides). The float
#: guard (singular_tol 1e-2) rejects up to about 1e-2 relative, so the float range goes further out
#: and starts where a float horizon is still distinct from the singular one.
DISTANCE = {"double": (1e-9, 1e-3), "float": (1e-5, 0.3)}
#: the transfer kernels of each model (all three share the Phi12 guard)
FAMILIES = {
    "cwh": ("cwh_tpbvp", "cwh_twoburn_cost", "cwh_vprofile"),
    "ell": ("ell_tpbvp", "ell_twoburn_cost", "ell_vprofile"),
    "saa": ("saa_tpbvp", "saa_twoburn_cost", "saa_vprofile"),
}
#: elliptic spans probed: a little past the envelope's one revolution (the roots past it are
#: probed from inside only)
ELL_SPAN = envelope.ELL_TRANSFER_SPAN + 0.3
#: typical sizes of (q0, v0, qf): m, m/s (m/rad for the elliptic model), rad, rad/s
STATES = {"cwh": (1000.0, 1.0, 50.0), "ell": (1000.0, 500.0, 50.0), "saa": (0.3, 0.05, 0.05)}


# -- the 50-digit reference -------------------------------------------------------------------
def _mpf(x):
    return mp.mpf(float(x))


def _mpvec(x):
    return mp.matrix([_mpf(v) for v in np.ravel(x)])


def cwh_A(n):
    n = _mpf(n)
    A = mp.zeros(6, 6)
    for i in range(3):
        A[i, i + 3] = 1
    A[3, 0], A[5, 2] = 3 * n * n, -n * n
    A[3, 4], A[4, 3] = 2 * n, -2 * n
    return A


def _skew(a):
    return mp.matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def saa_A(J, wt):
    """A of (A-12) with the coasting input B u = J^-1 (-wt x J wt) as a seventh (constant) state."""
    J = mp.matrix([[_mpf(v) for v in row] for row in J])
    wt = _mpvec(wt)
    Ji, S = J**-1, _skew(wt)
    A21 = Ji * (wt * wt.T * J - S * J * S - (wt.T * J * wt)[0] * mp.eye(3))
    A22 = Ji * (_skew(J * wt) - S * J - J * S)
    Bu = Ji * (-S * J * wt)
    A = mp.zeros(7, 7)
    for i in range(3):
        A[i, i + 3] = 1
        A[3 + i, 6] = Bu[i]
        for j in range(3):
            A[3 + i, j], A[3 + i, 3 + j] = A21[i, j], A22[i, j]
    return A


class EllTaylor:
    """The elliptic STM of [r; dr/dtheta] from theta0 onwards, by Taylor steps of the
    Tschauner-Hempel equations on a fixed grid theta0 + k h; ``phi(thf)`` evaluates the Taylor
    polynomials of the step holding thf (the steps are kept, so many spans from one theta0
    cost one integration). Call inside ``mp.workdps(DPS)``."""

    def __init__(self, e, th0, order: int = ORDER):
        self.e, self.th0, self.order = _mpf(e), _mpf(th0), order
        # 1/rho has its nearest complex poles acosh(1/e) off the real axis
        radius = mp.acosh(1 / self.e) if self.e > 0 else mp.mpf(10)
        self.h = min(mp.mpf("0.5"), radius * mp.mpf("0.3"))
        self.fact = [mp.factorial(j) for j in range(order + 1)]
        self.steps: list = []  # per step: per column, the coefficient lists (x~, y~, z~)
        self.Y = self._T(self.th0)  # [r~; r~'] at the start of the next step

    def _T(self, th):  # [r; r'] -> [r~; r~']
        rho, rhop = 1 + self.e * mp.cos(th), -self.e * mp.sin(th)
        m = mp.zeros(6, 6)
        for i in range(3):
            m[i, i], m[i + 3, i], m[i + 3, i + 3] = rho, rhop, rho
        return m

    def _step(self):
        e, order, fact = self.e, self.order, self.fact
        th = self.th0 + len(self.steps) * self.h
        c, s = mp.cos(th), mp.sin(th)
        rho = [1 + e * c] + [e * (c * (-1) ** (j // 2) if j % 2 == 0 else -s * (-1) ** ((j - 1) // 2)) / fact[j]
                             for j in range(1, order + 1)]
        g = [1 / rho[0]]  # the Taylor coefficients of 1 / rho
        for j in range(1, order + 1):
            g.append(-mp.fdot(rho[1:j + 1], g[j - 1::-1]) / rho[0])
        cols = []
        for col in range(6):
            a, b, z = ([self.Y[k, col], self.Y[k + 3, col]] + [mp.mpf(0)] * (order - 1) for k in range(3))
            inplane = any(self.Y[k, col] != 0 for k in (0, 1, 3, 4))  # the planes are uncoupled:
            for j in range(order - 1):                                 # zero stays zero
                d = (j + 2) * (j + 1)
                if inplane:
                    a[j + 2] = (3 * mp.fdot(g[:j + 1], a[j::-1]) + 2 * (j + 1) * b[j + 1]) / d
                    b[j + 2] = -2 * (j + 1) * a[j + 1] / d
                z[j + 2] = -z[j] / d
            cols.append((a, b, z))
        self.steps.append(cols)
        self.Y = self._eval(cols, self.h)

    @staticmethod
    def _eval(cols, s):
        Y = mp.zeros(6, 6)
        for col, qs in enumerate(cols):
            for k, q in enumerate(qs):
                Y[k, col] = mp.polyval(q[::-1], s)
                Y[k + 3, col] = mp.polyval([j * q[j] for j in range(len(q) - 1, 0, -1)], s)
        return Y

    def _locate(self, thf):
        u = _mpf(thf) - self.th0
        if u < 0:
            raise ValueError("EllTaylor integrates forwards only (thetaf >= theta0)")
        k = int(mp.floor(u / self.h))
        while len(self.steps) <= k:
            self._step()
        return self.steps[k], u - k * self.h

    def phi(self, thf):
        cols, s = self._locate(thf)
        return self._T(_mpf(thf)) ** -1 * self._eval(cols, s)

    def phi12(self, thf):
        """Phi12 alone (the r~ rows of the velocity columns over rho(thf))."""
        cols, s = self._locate(thf)
        rho = 1 + self.e * mp.cos(_mpf(thf))
        return mp.matrix([[mp.polyval(cols[3 + c][k][::-1], s) / rho for c in range(3)] for k in range(3)])


@lru_cache(maxsize=8)  # a few MB each
def _ell_integrator(e: float, th0: float) -> EllTaylor:
    with mp.workdps(DPS):
        return EllTaylor(e, th0)


def ell_phi(e, th0, thf):
    """The elliptic STM (mpmath 6x6) over [th0, thf], thf >= th0; integrations are reused
    for the same (e, th0). Call inside ``mp.workdps(DPS)``."""
    return _ell_integrator(float(e), float(th0)).phi(thf)


def solve(phi, r0, v0, rf, qt=None, vt=None):
    """(dv_i, dv_f), q_d = v0 + dv_i (numpy) of (B-2) with the reference Phi, and Phi12 (numpy)."""
    P11, P12, P21, P22 = phi[0:3, 0:3], phi[0:3, 3:6], phi[3:6, 0:3], phi[3:6, 3:6]
    r0, v0, rf = _mpvec(r0), _mpvec(v0), _mpvec(rf)
    qt = mp.zeros(3, 1) if qt is None else qt
    vt = mp.zeros(3, 1) if vt is None else vt
    qd = mp.lu_solve(P12, rf - qt - P11 * r0)
    dvi = qd - v0
    vT = P21 * r0 + P22 * qd + vt
    dv = np.array([float(x) for x in list(dvi) + list(-vT)])
    return dv, np.array([float(x) for x in qd]), np.array(P12.tolist(), dtype=float)


def reference(fam, args, saa_params=None):
    """The 50-digit solution of a transfer: (dv = [dv_i; dv_f], q_d, Phi12), numpy.

    ``args`` are the TPBVP's inputs: cwh (n, T, r0, v0, rf), ell (e, theta0, thetaf, r0, v0, rf),
    saa (T, alpha0, rate0, alphaf) with ``saa_params`` = (inertia, omega_t)."""
    with mp.workdps(DPS):
        if fam == "cwh":
            n, T, r0, v0, rf = args
            return solve(mp.expm(cwh_A(n) * _mpf(T)), r0, v0, rf)
        if fam == "saa":
            T, a0, w0, af = args
            E = mp.expm(_saa_A_cached(saa_params) * _mpf(T))
            return solve(E[0:6, 0:6], a0, w0, af, E[0:3, 6], E[3:6, 6])
        e, th0, thf, r0, v0, rf = args
        return solve(ell_phi(e, th0, thf), r0, v0, rf)


_SAA_A: dict = {}


def _saa_A_cached(params):
    key = repr(params)
    if key not in _SAA_A:
        _SAA_A[key] = saa_A(*params)
    return _SAA_A[key]


def kappa_F(P):
    """Frobenius condition number of a (numpy) matrix."""
    return float(np.linalg.norm(P) * np.linalg.norm(np.linalg.inv(P)))


# -- the singular horizons --------------------------------------------------------------------
def cwh_roots(k_max: int = 3):
    """n T of the CWH singular horizons: k pi for odd k < 2 k_max (out of plane), the first
    k_max roots of 8 (1 - cos x) = 3 x sin x other than 2 pi k (in plane, tan(x/2) = 3x/8), and
    2 pi k, k <= k_max (both)."""
    with mp.workdps(30):
        inplane = [float(2 * mp.findroot(lambda y: mp.sin(y) - 3 * y / 4 * mp.cos(y),
                                          (k * mp.pi + 0.01, k * mp.pi + mp.pi / 2 - 0.01), solver="anderson"))
                   for k in range(1, k_max + 1)]
    return [k * np.pi for k in range(1, 2 * k_max, 2)], inplane, [2 * np.pi * k for k in range(1, k_max + 1)]


def saa_roots(J, wt, lo: float = 0.5, hi: float = 60.0, points: int = 1200):
    """Horizons T in (lo, hi) where det Phi12 of scipy's expm of (A-12) changes sign (on a grid
    of ``points``, stepped by one exponential; brentq on expm in each bracket)."""
    A = R.saa_matrices(J, wt)[0]

    def det(T):
        return np.linalg.det(expm(A * T)[:3, 3:])

    grid = np.linspace(lo, hi, points)
    E, P = expm(A * (grid[1] - grid[0])), expm(A * grid[0])
    vals = []
    for _ in grid:
        vals.append(np.linalg.det(P[:3, 3:]))
        P = E @ P
    return [brentq(det, a, b, xtol=1e-14) for a, b, fa, fb in zip(grid, grid[1:], vals, vals[1:])
            if np.sign(fa) != np.sign(fb)]


def ell_roots(e: float, th0: float, span: float = ELL_SPAN, points: int = 160):
    """Anomalies thf in (th0 + 0.05, th0 + span) where the in-plane block or the out-of-plane
    entry of Phi12 of the Taylor reference changes sign: [(thf, "in-plane" | "out-of-plane")]."""
    with mp.workdps(DPS):
        integ = _ell_integrator(float(e), float(th0))

        def blocks(thf):
            P = integ.phi12(thf)
            return float(P[0, 0] * P[1, 1] - P[0, 1] * P[1, 0]), float(P[2, 2])

        grid = th0 + np.linspace(0.05, span, points)
        vals = [blocks(g) for g in grid]
        out = []
        for blk, kind in ((0, "in-plane"), (1, "out-of-plane")):
            for a, b, fa, fb in zip(grid, grid[1:], vals, vals[1:]):
                if np.sign(fa[blk]) != np.sign(fb[blk]):
                    out.append((brentq(lambda g, k=blk: blocks(g)[k], a, b, xtol=1e-15), kind))
    return sorted(out)


def distinct(roots, rtol=1e-9):
    """Sorted roots, those within rtol (relative) of the previous one dropped."""
    out = []
    for x in sorted(roots):
        if not out or abs(x - out[-1]) > rtol * abs(x):
            out.append(x)
    return out


def outside_envelope(lib, fam, args) -> bool:
    """Whether an input lies outside the manifest's ranges (as the kernel's type rounds them),
    or (CWH) n T beyond three orbits, or (elliptic) a span outside (0, 2 pi]."""
    f = lib.functions[f"{fam}_tpbvp"].entry
    names = [a["name"] for a in f["arguments"] if a["direction"] == "in"]
    for name, v in zip(names, args):
        b = f["envelope"]["inputs"][name]
        if b is None:
            continue
        b = _round(b, lib.precision)
        if not np.all((np.asarray(v) >= b[0]) & (np.asarray(v) <= b[1])):
            return True
    if fam == "ell":
        span = float(np.float32(args[2]) - np.float32(args[1]) if lib.precision == "float" else args[2] - args[1])
        return not 0.0 < span <= envelope.ELL_TRANSFER_SPAN
    return fam == "cwh" and float(np.float32(args[0]) * np.float32(args[1]) if lib.precision == "float"
                                  else args[0] * args[1]) > envelope.CWH_TRANSFER_ANGLE


# -- the probe ----------------------------------------------------------------------------------
def _round(x, precision):
    return np.asarray(x, dtype=np.float32 if precision == "float" else np.float64).astype(np.float64)


def _saa_params(lib):
    gp = lib.functions["saa_stm"].entry["generation_parameters"]
    return gp["inertia"], gp["omega_t"]


class _Probe:
    def __init__(self, lib, rng, cases):
        self.lib, self.rng, self.cases, self.p = lib, rng, cases, lib.precision
        self.lo, self.hi = np.log10(DISTANCE[self.p][0]), np.log10(DISTANCE[self.p][1])

    def env(self, fn):
        return self.lib.functions[fn].entry["envelope"]["inputs"]

    def r(self, x):
        return _round(x, self.p)

    def offset(self, i):
        """A signed relative distance: both sides alternately, log-uniform in DISTANCE."""
        return (1 if i % 2 else -1) * 10 ** self.rng.uniform(self.lo, self.hi)

    def states(self, i, fam):
        """States of typical size; every seventh case at the envelope's bounds."""
        env, names = self.env(f"{fam}_tpbvp"), [a["name"] for a in self.lib.functions[f"{fam}_tpbvp"].entry["arguments"]
                                                 if a["direction"] == "in"][-3:]
        return [self.r(self.rng.uniform(-b, b, 3)) for b in
                (env[nm][1] if i % 7 == 3 else s for nm, s in zip(names, STATES[fam]))]

    def near(self, i, root, start=0.0):
        """A horizon near ``root`` (relative to the span from ``start``), on the envelope's side."""
        d = self.offset(i)
        return [float(self.r(start + (root - start) * (1 + s * d))) for s in (1, -1)]

    # -- cases per model: lists of TPBVP inputs --
    def cwh(self):
        nlo, nhi = self.env("cwh_tpbvp")["n"]
        odd, inplane, even = cwh_roots()
        xmax = envelope.CWH_TRANSFER_ANGLE * (1 + 1e-12)
        roots = distinct(x for x in odd + inplane + even if x <= xmax)
        out = []
        for i in range(self.cases):
            x = roots[i % len(roots)]
            n = float(self.r(nlo if i % 10 == 0 else nhi if i % 10 == 5  # the ends of n's range
                             else 10 ** self.rng.uniform(np.log10(nlo), np.log10(nhi))))
            states = self.states(i, "cwh")
            out.append(self._inside("cwh", [(n, T, *states) for T in self.near(i, x / n)]))
        return out

    def saa(self):
        Tlo, Thi = self.env("saa_tpbvp")["T"]
        J, wt = _saa_params(self.lib)
        roots = [T for T in _saa_roots_cached(tuple(map(tuple, J)), tuple(wt)) if Tlo < T < Thi]
        if not roots:
            return []
        return [self._inside("saa", [(T, *self.states(i, "saa")) for T in self.near(i, roots[i % len(roots)])])
                for i in range(self.cases)]

    def ell(self):
        e_max = self.env("ell_tpbvp")["e"][1]
        n_cfg = max(1, min(3, self.cases // 8))
        cfgs = []
        for k in range(n_cfg):
            e = 0.0 if k == 0 else e_max if k == 1 else self.rng.uniform(0, e_max)
            e, th0 = float(self.r(e)), float(self.r(self.rng.uniform(-np.pi, np.pi)))
            # pi and 2 pi in both planes; those past one revolution are outside the envelope
            spans = [s for s in distinct(r - th0 for r, _ in ell_roots(e, th0))
                     if s <= envelope.ELL_TRANSFER_SPAN * (1 + 1e-9)]
            cfgs += [(e, th0, th0 + s) for s in spans]
        out = []
        for i in range(self.cases):  # round the (e, theta0, singular span) configurations
            e, th0, root = cfgs[i % len(cfgs)]
            states = self.states(i, "ell")
            out.append(self._inside("ell", [(e, th0, thf, *states) for thf in self.near(i, root, th0)]))
        return out

    def _inside(self, fam, candidates):
        """The first candidate inside the envelope (the other side of an edge root)."""
        for args in candidates:
            if not outside_envelope(self.lib, fam, args):
                return args
        raise AssertionError(f"{fam}: no case inside the envelope near {candidates[0][:3]}")


@lru_cache(maxsize=8)
def _saa_roots_cached(J: tuple, wt: tuple):
    return tuple(saa_roots(J, wt, lo=1e-3, hi=60.0))


def status_codes(lib) -> tuple[int, int]:
    st = lib.manifest["statuses"]
    return st["APO_OK"]["value"], st["APO_ERR_SINGULAR"]["value"]


def probe(lib, rng, cases):
    """Run the probe; per function: (calls, largest status-0 error (inf: a status other than 0
    or SINGULAR), rejected fraction)."""
    OK, SINGULAR = status_codes(lib)
    pr = _Probe(lib, rng, cases)
    out = {}
    for fam, fns in FAMILIES.items():
        fns = [f for f in fns if f in lib.functions]
        if not fns:
            continue
        saa = _saa_params(lib) if fam == "saa" else None
        stats = {f: [0, 0.0, 0] for f in fns}  # calls, worst, rejected
        for args in getattr(pr, fam)():
            dv, qd, _ = reference(fam, args, saa)
            *head, q0, v0, qf = args
            for f in fns:
                kind = f.split("_", 1)[1]
                if kind == "tpbvp":
                    st, dvi, dvf = getattr(lib, f)(*args)
                    got, ref = np.concatenate([dvi, dvf]), dv
                elif kind == "twoburn_cost":
                    st, got = getattr(lib, f)(*args)
                    ref = [np.abs(dv).sum()]
                else:
                    st, got = getattr(lib, f)(*head, q0, qf)
                    ref = qd
                s = stats[f]
                s[0] += 1
                if st == OK:
                    s[1] = max(s[1], R.rel_err(got, ref))
                elif st == SINGULAR:
                    s[2] += 1
                else:
                    s[1] = np.inf
        out.update({f: (c, w, rej / c if c else 0.0) for f, (c, w, rej) in stats.items()})
    return out


def label(rejected: float) -> str:
    """The row's `against` column: the share of the calls rejected as singular."""
    return f"sing. {100 * rejected:.0f}%"


def to_rows(lib, stats):
    """validate Rows of ``probe``'s result."""
    from apogen.harness.check.validate import TARGET, Row

    ref = (f"the boundary-value problem solved in {DPS}-digit mpmath, at horizons near the singular ones "
           "(those rejected as APO_ERR_SINGULAR are not compared)")
    return [Row(f, lib.precision, label(rej), c, w, TARGET[lib.precision], ref) for f, (c, w, rej) in stats.items()]


def rows(lib, rng, cases):
    """One validate Row per transfer kernel of ``lib`` near its singular horizons (config
    ``sing. NN%``: NN % of the calls returned APO_ERR_SINGULAR); max_error is the largest
    normwise relative error of the status-0 calls against the 50-digit reference (0 if none),
    inf if a call returned another status."""
    return to_rows(lib, probe(lib, rng, cases))
