"""The Phi12 guard of the TPBVP and velocity-profile kernels: status 0 means "within target".

The guard (``derive/linalg.py::conditioned_inverse``, docs/derivations.md section 4) rejects
Phi12 when its Frobenius condition number ``kappa_F = ||Phi12||_F ||adj Phi12||_F / |det|`` is
``1/singular_tol`` or more. Here the C of a generation made into a temporary folder is compared
with an independent reference, the same boundary-value problem solved in mpmath at 50 digits:

* CWH and SAA: ``Phi = expm(A T)`` of the model matrix written again from (A-6) and (A-12) (as
  in ``harness/check/reference.py``); the SAA coasting input is a seventh state, so the same
  exponential gives the forcing response ``q_t, v_t``;
* elliptic: a Taylor-series integration (order 60, steps well inside the radius of convergence)
  of the Tschauner-Hempel form of (A-5), ``r~ = (1 + e cos theta) r``:
  ``x~'' = 3 x~ / rho + 2 y~'``, ``y~'' = -2 x~'``, ``z~'' = -z~``, converted back to [r; dr/dtheta].

Probed: the issue's example, transfer times 3e-9 and more (relative) from n T = pi, 3 pi, 5 pi,
the in-plane roots (tan(nT/2) = 3 nT/8) and 2 pi k, the singular horizons of ell and saa, and
random interior cases. Every status-0 case must be within the target (1e-9 double, 1e-5 float,
normwise relative over dv_i and dv_f, and over q_d for the velocity profile), and the guard must
accept every case ``apogen validate`` draws (cond_2(Phi12) <= 1e4 double, <= 30 float).

Measured with the defaults (1e-6 double, 1e-2 float), largest status-0 error / target:
CWH 0.028 (double) and 0.24 (float); SAA 0.027 and 0.41; the elliptic model 0.04 (double,
e <= 0.8) and 0.5 (float, e <= 0.5), anomalies |theta0| <= pi, spans up to 2 pi. The elliptic
model is held to these eccentricities only: above them dv_f loses accuracy to cancellation in
Phi21 q0 + Phi22 (q0' + dv_i), which grows as ||Phi11|| ||Phi22||, not with the conditioning of
Phi12 (double, e = 0.9, spans near 2 pi: 1.1e-9 at kappa_F = 1.6e5; float, e = 0.7: 4e-5 at
kappa_F = 49); see docs/derivations.md section 4.
"""
import mpmath as mp
import numpy as np
import pytest
from scipy.linalg import expm
from scipy.optimize import brentq

from apogen.config import Config
from apogen.harness.check import reference as R

TARGET = {"double": 1e-9, "float": 1e-5}
MAX_COND = {"double": 1e4, "float": 30.0}  # the TPBVP cases `apogen validate` draws
DPS = 50
SINGULAR = 3
DOMAIN = 2

#: the issue's example: 1.16e-8 from the old guard with status 0
EXAMPLE = (0.0011, 2855.9933052790902, [-311.75288248776, 351.6717870599547, -93.26621683621529],
           [-0.17770590343991546, -0.13341560119590715, 1.0473266051966845],
           [-11.835182883333939, -4.3135324947987606, 5.9861966383768825])


# -- generations ------------------------------------------------------------------------------
_LIBS: dict = {}


def _library(tmp_path_factory, precision: str, only: tuple[str, ...]):
    key = (precision, only)
    if key not in _LIBS:
        import apogen
        from apogen.harness.build.library import Library

        out = tmp_path_factory.mktemp(f"gen-{precision}-{'-'.join(only)}")
        apogen.generate(Config(precision=precision), out, only=list(only))
        _LIBS[key] = Library(out)
    return _LIBS[key]


@pytest.fixture(scope="module", params=["double", "float"])
def cwh(request, tmp_path_factory):
    return _library(tmp_path_factory, request.param, ("cwh",))


@pytest.fixture(scope="module", params=["double", "float"])
def lib3(request, tmp_path_factory):
    return _library(tmp_path_factory, request.param, ("cwh", "ell", "saa"))


# -- the 50-digit reference -------------------------------------------------------------------
def _mpf(x):
    return mp.mpf(float(x))


def _mpvec(x):
    return mp.matrix([_mpf(v) for v in np.ravel(x)])


def _cwh_A(n):
    n = _mpf(n)
    A = mp.zeros(6, 6)
    for i in range(3):
        A[i, i + 3] = 1
    A[3, 0], A[5, 2] = 3 * n * n, -n * n
    A[3, 4], A[4, 3] = 2 * n, -2 * n
    return A


def _skew(a):
    return mp.matrix([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _saa_A(J, wt):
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


def _ell_phi(e, th0, thf, order=60):
    """STM of [r; dr/dtheta] by Taylor steps of the Tschauner-Hempel equations."""
    e, th0, thf = _mpf(e), _mpf(th0), _mpf(thf)

    def T(th):  # [r; r'] -> [r~; r~']
        rho, rhop = 1 + e * mp.cos(th), -e * mp.sin(th)
        m = mp.zeros(6, 6)
        for i in range(3):
            m[i, i], m[i + 3, i], m[i + 3, i + 3] = rho, rhop, rho
        return m

    # 1/rho has its nearest complex poles acosh(1/e) off the real axis
    radius = mp.acosh(1 / e) if e > 0 else mp.mpf(10)
    steps = max(1, int(mp.ceil(abs(thf - th0) / min(mp.mpf("0.5"), radius * mp.mpf("0.3")))))
    h = (thf - th0) / steps
    fact = [mp.factorial(j) for j in range(order + 1)]
    Y, th = T(th0), th0
    for _ in range(steps):
        c, s = mp.cos(th), mp.sin(th)
        rho = [1 + e * c] + [e * (c * (-1) ** (j // 2) if j % 2 == 0 else -s * (-1) ** ((j - 1) // 2)) / fact[j]
                             for j in range(1, order + 1)]
        g = [1 / rho[0]]
        for j in range(1, order + 1):
            g.append(-mp.fsum(rho[i] * g[j - i] for i in range(1, j + 1)) / rho[0])
        Yn = mp.zeros(6, 6)
        for col in range(6):
            a, b, z = ([Y[k, col], Y[k + 3, col]] + [0] * (order - 1) for k in range(3))
            for j in range(order - 1):
                d = (j + 2) * (j + 1)
                a[j + 2] = (3 * mp.fsum(g[i] * a[j - i] for i in range(j + 1)) + 2 * (j + 1) * b[j + 1]) / d
                b[j + 2] = -2 * (j + 1) * a[j + 1] / d
                z[j + 2] = -z[j] / d
            for k, q in enumerate((a, b, z)):
                Yn[k, col] = mp.polyval(q[::-1], h)
                Yn[k + 3, col] = mp.polyval([j * q[j] for j in range(order, 0, -1)], h)
        Y, th = Yn, th + h
    return T(thf) ** -1 * Y


def _solve(phi, r0, v0, rf, qt=None, vt=None):
    """(dv_i, dv_f) of (B-2) with the reference Phi, and Phi12 (numpy)."""
    P11, P12, P21, P22 = phi[0:3, 0:3], phi[0:3, 3:6], phi[3:6, 0:3], phi[3:6, 3:6]
    r0, v0, rf = _mpvec(r0), _mpvec(v0), _mpvec(rf)
    qt = mp.zeros(3, 1) if qt is None else qt
    vt = mp.zeros(3, 1) if vt is None else vt
    dvi = mp.lu_solve(P12, rf - qt - P11 * r0) - v0
    vT = P21 * r0 + P22 * (v0 + dvi) + vt
    out = np.array([float(x) for x in list(dvi) + list(-vT)])
    return out, np.array(P12.tolist(), dtype=float)


def reference(fam, args, saa_params=None):
    with mp.workdps(DPS):
        if fam == "cwh":
            n, T, r0, v0, rf = args
            return _solve(mp.expm(_cwh_A(n) * _mpf(T)), r0, v0, rf)
        if fam == "saa":
            T, a0, w0, af = args
            E = mp.expm(_saa_A(*saa_params) * _mpf(T))
            return _solve(E[0:6, 0:6], a0, w0, af, E[0:3, 6], E[3:6, 6])
        e, th0, thf, r0, v0, rf = args
        return _solve(_ell_phi(e, th0, thf), r0, v0, rf)


def _err(got, ref):
    return float(np.max(np.abs(np.asarray(got, float) - ref)) / np.max(np.abs(ref)))


def kappa_F(P):
    return float(np.linalg.norm(P) * np.linalg.norm(np.linalg.inv(P)))


def _saa_params(lib):
    gp = lib.functions["saa_stm"].entry["generation_parameters"]
    return gp["inertia"], gp["omega_t"]


# -- one case ---------------------------------------------------------------------------------
def check(lib, fam, args):
    """Run tpbvp, twoburn_cost and vprofile; return (status, kappa_F, error) against the reference.

    The three share the guard and must agree on the status; the error is the larger of the
    TPBVP's (over dv_i, dv_f) and the velocity profile's (over q_d = v0 + dv_i)."""
    ref, P12 = reference(fam, args, _saa_params(lib) if fam == "saa" else None)
    st, dvi, dvf = getattr(lib, f"{fam}_tpbvp")(*args)
    st_c, _ = getattr(lib, f"{fam}_twoburn_cost")(*args)
    *head, q0, v0, qf = args
    st_v, qd = getattr(lib, f"{fam}_vprofile")(*head, q0, qf)
    assert st == st_c == st_v, (fam, args, st, st_c, st_v)
    err = None
    if st == 0:
        err = max(_err(np.concatenate([dvi, dvf]), ref), _err(qd, ref[:3] + np.asarray(v0, float)))
    return int(st), kappa_F(P12), err


def _outside_envelope(lib, fam, args) -> bool:
    """Whether an input lies outside the manifest's ranges, or (CWH) n T beyond three orbits."""
    f = lib.functions[f"{fam}_tpbvp"].entry
    names = [a["name"] for a in f["arguments"] if a["direction"] == "in"]
    for name, v in zip(names, args):
        b = f["envelope"]["inputs"][name]
        if b is not None and not np.all((np.asarray(v) >= b[0]) & (np.asarray(v) <= b[1])):
            return True
    return fam == "cwh" and float(np.float32(args[0]) * np.float32(args[1]) if lib.precision == "float"
                                  else args[0] * args[1]) > 6 * np.pi


def assert_guard(lib, fam, cases, label):
    """Every status-0 case within target; only ERR_SINGULAR otherwise; a condition-number test:
    kappa_F below 1/(2 tol) always passes, above 2/tol never. Returns (the largest status-0
    error, the number of status-0 cases)."""
    p = lib.precision
    tol = Config(precision=p).singular_tol
    worst, bad, accepted = 0.0, [], 0
    for args in cases:
        st, kF, err = check(lib, fam, args)
        if st == DOMAIN and _outside_envelope(lib, fam, args):
            continue  # beyond the certified envelope (e.g. n T > three orbits)
        assert st in (0, SINGULAR), (label, args, st)
        if st == 0:
            accepted += 1
            worst = max(worst, err)
            if err > TARGET[p]:
                bad.append((err, kF, args))
        assert not (kF < 0.5 / tol and st != 0), (label, "well-conditioned case rejected", kF, args)
        assert not (kF > 2.0 / tol and st == 0), (label, "ill-conditioned case accepted", kF, args)
    assert not bad, (label, p, sorted(bad, key=lambda b: -b[0])[:3])
    return worst, accepted


def _r(x, precision):
    """Inputs as the kernel's type sees them (the reference uses the rounded values)."""
    return np.asarray(x, dtype=np.float32 if precision == "float" else np.float64).astype(np.float64)


def _states(rng, p, fam):
    if fam == "saa":
        return (_r(rng.uniform(-0.3, 0.3, 3), p), _r(rng.uniform(-0.05, 0.05, 3), p),
                _r(rng.uniform(-0.05, 0.05, 3), p))
    v = 1.0 if fam == "cwh" else 500.0  # m/s, m/rad
    return _r(rng.uniform(-1000, 1000, 3), p), _r(rng.uniform(-v, v, 3), p), _r(rng.uniform(-50, 50, 3), p)


def _offsets(p, k):
    """Relative offsets from a singular horizon: from the issue's 3e-9 to where the guard passes."""
    return np.geomspace(3e-9, 1e-2 if p == "double" else 0.3, k)


def cwh_roots():
    """n T of the CWH singular horizons: k pi (out of plane), the roots of 8 (1 - cos x) = 3 x sin x
    other than 2 pi k (in plane, tan(x/2) = 3x/8), and 2 pi k (both)."""
    with mp.workdps(30):
        inplane = [float(2 * mp.findroot(lambda y: mp.sin(y) - 3 * y / 4 * mp.cos(y),
                                          (k * mp.pi + 0.01, k * mp.pi + mp.pi / 2 - 0.01), solver="anderson"))
                   for k in (1, 2, 3)]
    return [k * np.pi for k in (1, 3, 5)], inplane, [2 * np.pi * k for k in (1, 2, 3)]


def cwh_cases(p, rng, offsets, interior):
    odd, inplane, even = cwh_roots()
    cases = {"a": [(float(_r(EXAMPLE[0], p)), float(_r(EXAMPLE[1], p)), *(_r(x, p) for x in EXAMPLE[2:]))]}
    for name, roots in (("b: k pi", odd), ("c: in-plane roots", inplane), ("c: 2 pi k", even)):
        cases[name] = []
        for x in roots:
            for d in offsets:
                for sgn in (-1, 1):
                    n = float(_r(10 ** rng.uniform(-4, -2), p))
                    cases[name].append((n, float(_r(x / n * (1 + sgn * d), p)), *_states(rng, p, "cwh")))
    cases["d: interior"] = []
    for i in range(interior):
        n = float(_r(10 ** rng.uniform(-4, -2), p))
        cases["d: interior"].append((n, float(_r(rng.uniform(0.05, 6.0 if i % 2 else 16.0) / n, p)),
                                     *_states(rng, p, "cwh")))
    return cases


# -- fast tier --------------------------------------------------------------------------------
def test_issue_example_is_reported_singular(cwh):
    """kappa_F(Phi12) = 6.2e8 at n T / pi - 1 = -5.7e-9: the old guard passed it with 1.16e-8 error."""
    args = (EXAMPLE[0], EXAMPLE[1], *(_r(x, cwh.precision) for x in EXAMPLE[2:]))
    st, kF, _ = check(cwh, "cwh", args)
    assert st == SINGULAR and 6e8 < kF < 6.4e8
    st, dvi, dvf = cwh.cwh_tpbvp(*args)
    assert not dvi.any() and not dvf.any()


def test_cwh_status_zero_is_within_target(cwh):
    p = cwh.precision
    rng = np.random.default_rng(2024)
    cases = cwh_cases(p, rng, _offsets(p, 6), interior=12)
    accepted = {label: assert_guard(cwh, "cwh", cs, label)[1] for label, cs in cases.items()}
    # not vacuous: near every kind of singular horizon some cases pass, and the example does not
    assert accepted["a"] == 0 and accepted["d: interior"] >= 10
    assert all(accepted[k] > 0 for k in ("b: k pi", "c: in-plane roots", "c: 2 pi k")), accepted


def test_guard_accepts_the_cases_validate_draws(cwh):
    """validate's CWH draws (n in [1e-4, 1e-2], n T in [0.05, 6]) with cond_2 <= MAX_COND all pass
    (kappa_F <= sqrt(2) cond_2 + O(1/cond_2) for 3x3, far below 1/tol)."""
    p, rng = cwh.precision, np.random.default_rng(5)
    kept = 0
    while kept < 1500:
        n = float(_r(10 ** rng.uniform(-4, -2), p))
        T = float(_r(rng.uniform(0.05, 6.0) / n, p))
        if np.linalg.cond(R.cwh_stm(n, T, "expm")[:3, 3:]) > MAX_COND[p]:
            continue
        kept += 1
        r0, v0, rf = _states(rng, p, "cwh")
        assert cwh.cwh_tpbvp(n, T, r0, v0, rf)[0] == 0, (n, T)
        assert cwh.cwh_vprofile(n, T, r0, rf)[0] == 0, (n, T)


# -- slow tier: the other models, larger sweeps, the guidance init ------------------------------
@pytest.mark.slow
def test_cwh_sweep(cwh):
    p = cwh.precision
    cases = cwh_cases(p, np.random.default_rng(77), _offsets(p, 24), interior=150)
    for label, cs in cases.items():
        assert_guard(cwh, "cwh", cs, label)


def _saa_roots(J, wt, hi=60.0):
    A = R.saa_matrices(J, wt)[0]
    def det(T):
        return np.linalg.det(expm(A * T)[:3, 3:])

    grid = np.linspace(0.5, hi, 1200)
    vals = [det(g) for g in grid]
    return [brentq(det, a, b, xtol=1e-14) for a, b, fa, fb in zip(grid, grid[1:], vals, vals[1:])
            if np.sign(fa) != np.sign(fb)]


@pytest.mark.slow
def test_saa_status_zero_is_within_target(lib3):
    p, rng = lib3.precision, np.random.default_rng(9)
    roots = _saa_roots(*_saa_params(lib3))
    assert len(roots) >= 4
    near = [(float(_r(T * (1 + s * d), p)), *_states(rng, p, "saa"))
            for T in roots[:4] for d in _offsets(p, 8) for s in (-1, 1)]
    interior = [(float(_r(rng.uniform(1, 40), p)), *_states(rng, p, "saa")) for _ in range(40)]
    assert assert_guard(lib3, "saa", near, "saa near det Phi12 = 0")[1] > 0
    assert_guard(lib3, "saa", interior, "saa interior")


#: eccentricities over which the elliptic TPBVP is held to the target (see the module docstring)
ELL_E = {"double": (0.0, 0.3, 0.6, 0.8), "float": (0.0, 0.25, 0.5)}


@pytest.mark.slow
def test_ell_status_zero_is_within_target(lib3, tmp_path_factory):
    p, rng = lib3.precision, np.random.default_rng(13)
    dlib = _library(tmp_path_factory, "double", ("cwh", "ell", "saa"))  # locates the roots
    cases = []
    for e in ELL_E[p]:
        e = float(_r(e, p))
        th0 = float(_r(rng.uniform(-np.pi, np.pi), p))

        def blocks(thf, e=e, th0=th0):
            P = dlib.ell_stm(e, th0, thf)[1][:3, 3:]
            return P[0, 0] * P[1, 1] - P[0, 1] * P[1, 0], P[2, 2]

        grid = th0 + np.linspace(0.05, 2 * np.pi + 0.3, 160)
        for blk in (0, 1):  # in-plane block, out-of-plane entry
            vals = [blocks(g)[blk] for g in grid]
            for a, b, fa, fb in zip(grid, grid[1:], vals, vals[1:]):
                if np.sign(fa) != np.sign(fb):
                    root = brentq(lambda g, k=blk: blocks(g)[k], a, b, xtol=1e-15)
                    for d in _offsets(p, 4):
                        for s in (-1, 1):
                            cases.append((e, th0, float(_r(root + s * d * (root - th0), p)), *_states(rng, p, "ell")))
    assert len(cases) >= 8 * len(ELL_E[p])
    assert_guard(lib3, "ell", cases, "ell near singular spans")
    interior = []
    for _ in range(12):
        e, th0 = float(_r(rng.uniform(0, max(ELL_E[p])), p)), float(_r(rng.uniform(-np.pi, np.pi), p))
        interior.append((e, th0, float(_r(th0 + rng.uniform(0.2, 3.0), p)), *_states(rng, p, "ell")))
    assert_guard(lib3, "ell", interior, "ell interior")


@pytest.mark.slow
def test_guard_accepts_validate_cases_of_all_models(lib3, tmp_path_factory):
    """validate's draws of the three models with cond_2(Phi12) <= MAX_COND: none rejected."""
    p, rng = lib3.precision, np.random.default_rng(17)
    dlib = _library(tmp_path_factory, "double", ("cwh", "ell", "saa"))
    J, wt = _saa_params(lib3)
    A = R.saa_matrices(J, wt)[0]
    env = lib3.functions["ell_stm"].entry["generation_parameters"].get("envelope", {"e": [0.0, 0.9]})
    for fam in ("cwh", "ell", "saa"):
        kept = 0
        while kept < 2000:
            if fam == "cwh":
                n = float(_r(10 ** rng.uniform(-4, -2), p))
                T = float(_r(rng.uniform(0.05, 6.0) / n, p))
                P, head = R.cwh_stm(n, T, "expm")[:3, 3:], (n, T)
            elif fam == "ell":
                e = float(_r(rng.uniform(0, env["e"][1]), p))
                th0 = float(_r(rng.uniform(-np.pi, np.pi), p))
                thf = float(_r(th0 + rng.uniform(0.2, 3.0), p))
                P, head = dlib.ell_stm(e, th0, thf)[1][:3, 3:], (e, th0, thf)
            else:  # up to the envelope's transfer bound (sigma T <= 5, float 2)
                thi = lib3.functions["saa_tpbvp"].entry["envelope"]["inputs"]["T"][1]
                T = float(_r(rng.uniform(1, min(40.0, thi)), p))
                P, head = expm(A * T)[:3, 3:], (T,)
            if np.linalg.cond(P) > MAX_COND[p]:
                continue
            kept += 1
            q0, v0, qf = _states(rng, p, fam)
            assert getattr(lib3, f"{fam}_tpbvp")(*head, q0, v0, qf)[0] == 0, (fam, head)
            assert getattr(lib3, f"{fam}_vprofile")(*head, q0, qf)[0] == 0, (fam, head)


@pytest.mark.slow
def test_aapf_init_uses_the_same_guard(tmp_path_factory):
    """The AAPF init inverts the same Phi12(T) behind the same test: near n T = pi its status
    follows the TPBVP's, and the NumPy truth model (harness/check/guidance_ref.py) agrees
    except within rounding of the threshold."""
    from apogen.harness.build.laws import CLaw
    from apogen.harness.check.guidance_ref import STATUS, NumpyLaw

    lib = _library(tmp_path_factory, "double", ("cwh", "guid_cwh"))
    th0 = 0.002 * np.array([1, 0, 0, 1, 0, 1.0])
    claw = CLaw("cwh", "aapf", lib)
    ref = NumpyLaw("cwh", "aapf", Config().guidance["cwh"])
    n = 0.0011
    seen = set()
    for d in np.geomspace(3e-9, 1e-2, 40):
        for s in (-1, 1):
            T = np.pi / n * (1 + s * d)
            st = claw.init(n=n, T=T, theta0=th0)
            assert st == cwh_status(lib, n, T), (T, st)
            kF = kappa_F(R.cwh_stm(n, T, "expm")[:3, 3:])
            if abs(np.log(kF * Config().singular_tol)) > 0.01:  # not within 1 % of the threshold
                want = STATUS["OK"] if kF * Config().singular_tol < 1 else STATUS["ERR_SINGULAR"]
                assert ref.init(n=n, T=T, theta0=th0) == st == want, (T, kF, st)
            seen.add(st)
    assert seen == {STATUS["OK"], STATUS["ERR_SINGULAR"]}


def cwh_status(lib, n, T):
    return lib.cwh_tpbvp(n, T, [100.0, 0, 0], [0, 0, 0], [0, 0, 0])[0]
