"""The Phi12 guard of the TPBVP and velocity-profile kernels: status 0 means "within target".

The guard (``derive/linalg.py::conditioned_inverse``, docs/derivations.md section 4) rejects
Phi12 when its Frobenius condition number ``kappa_F = ||Phi12||_F ||adj Phi12||_F / |det|`` is
``1/singular_tol`` or more. Here the C of a generation made into a temporary folder is compared
with an independent reference, the same boundary-value problem solved in mpmath at 50 digits
(``harness/check/singular.py``, which ``apogen validate`` also uses for its "sing." rows):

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

Outside the envelope (``test_ell_span_past_one_revolution``): at e = 0.8 the in-plane block of
Phi12 has a singular span just past 2 pi when theta0 is near 3 rad (2.078 pi to 2.095 pi for
theta0 in about [2.9, 3.1]); there the error is kappa_F times the STM's own error (2.5e-15 in
Phi11 and Phi12): 2.6e-9 at kappa_F = 8.8e5. The elliptic transfers are certified over spans
0 < theta_f - theta0 <= 2 pi (derive/envelope.py), and return APO_ERR_DOMAIN past it.
"""
import numpy as np
import pytest
from scipy.linalg import expm

from apogen.config import Config
from apogen.harness.check import reference as R
from apogen.harness.check import singular as S

TARGET = {"double": 1e-9, "float": 1e-5}
MAX_COND = {"double": 1e4, "float": 30.0}  # the TPBVP cases `apogen validate` draws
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


# -- the 50-digit reference (harness/check/singular.py) ----------------------------------------
reference, kappa_F, _err, _outside_envelope = S.reference, S.kappa_F, R.rel_err, S.outside_envelope


def _saa_params(lib):
    gp = lib.functions["saa_stm"].entry["generation_parameters"]
    return gp["inertia"], gp["omega_t"]


# -- one case ---------------------------------------------------------------------------------
def check(lib, fam, args):
    """Run tpbvp, twoburn_cost and vprofile; return (status, kappa_F, error) against the reference.

    The three share the guard and must agree on the status; the error is the larger of the
    TPBVP's (over dv_i, dv_f) and the velocity profile's (over q_d = v0 + dv_i)."""
    ref, qd_ref, P12 = reference(fam, args, _saa_params(lib) if fam == "saa" else None)
    st, dvi, dvf = getattr(lib, f"{fam}_tpbvp")(*args)
    st_c, _ = getattr(lib, f"{fam}_twoburn_cost")(*args)
    *head, q0, v0, qf = args
    st_v, qd = getattr(lib, f"{fam}_vprofile")(*head, q0, qf)
    assert st == st_c == st_v, (fam, args, st, st_c, st_v)
    err = None
    if st == 0:
        err = max(_err(np.concatenate([dvi, dvf]), ref), _err(qd, qd_ref))
    return int(st), kappa_F(P12), err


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


cwh_roots = S.cwh_roots  # n T: k pi (odd k), the in-plane roots of tan(x/2) = 3x/8, 2 pi k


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


def _assert_singular_rows(lib, cases, seed=2011):
    """``singular.rows`` (validate's "sing." rows): every transfer kernel probed, within
    validate's target, and near enough to the singular sets that some calls were rejected
    (APO_ERR_SINGULAR) and some accepted."""
    stats = S.probe(lib, np.random.default_rng(seed), cases)
    assert set(stats) == {f for fns in S.FAMILIES.values() for f in fns}
    rows = S.to_rows(lib, stats)
    assert [r.function for r in rows] == list(stats)
    bad = [(r.function, r.max_error, r.target) for r in rows if not r.ok]
    assert not bad, bad
    for f, (calls, worst, rejected) in stats.items():
        assert calls == cases and 0 < rejected < 1, (f, calls, rejected)
        assert np.isfinite(worst), f
    for r in rows:
        assert r.config == S.label(stats[r.function][2]) and r.config.startswith("sing. ")


def test_singular_rows_on_the_committed_tree(lib):
    _assert_singular_rows(lib, 24)


@pytest.mark.slow
def test_singular_rows_float(tmp_path_factory):  # the three models' float generation (as lib3)
    _assert_singular_rows(_library(tmp_path_factory, "float", ("cwh", "ell", "saa")), 40)


def test_ell_span_past_one_revolution(lib):
    """Span 2.0793 pi from theta0 = 3, 1e-7 relative from the in-plane singular span: 2.6e-9 at
    kappa_F = 8.8e5 with status 0 before the span was bounded; now outside the envelope. Just
    inside it, near the out-of-plane singular span 2 pi, status 0 is within validate's target."""
    args = (0.8, 3.0, 9.532188119982571, [-607.406, 992.282, -513.569], [-243.133, -426.81, -242.197],
            [26.313, 19.789, -37.133])
    st, kF, err = check(lib, "ell", args)
    assert st == DOMAIN, (st, kF, err)
    for rel in (1e-3, 1e-5):
        inside = (0.8, 3.0, 3.0 + 2 * np.pi * (1 - rel), *args[3:])
        st, kF, err = check(lib, "ell", inside)
        assert st == SINGULAR or (st == 0 and err <= 1e-10), (rel, st, kF, err)


# -- slow tier: the other models, larger sweeps, the guidance init ------------------------------
@pytest.mark.slow
def test_cwh_sweep(cwh):
    p = cwh.precision
    cases = cwh_cases(p, np.random.default_rng(77), _offsets(p, 24), interior=150)
    for label, cs in cases.items():
        assert_guard(cwh, "cwh", cs, label)


_saa_roots = S.saa_roots  # det Phi12 of scipy's expm of, by brentq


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
def test_ell_status_zero_is_within_target(lib3):
    p, rng = lib3.precision, np.random.default_rng(13)
    cases = []
    for e in ELL_E[p]:
        e = float(_r(e, p))
        th0 = float(_r(rng.uniform(-np.pi, np.pi), p))
        # sign changes of the in-plane block and the out-of-plane entry of Phi12 over spans up
        # to 2 pi + 0.3, by brentq on the Taylor reference; the cases inside the envelope's one
        # revolution (the others are APO_ERR_DOMAIN: test_ell_span_past_one_revolution)
        for root, _ in S.ell_roots(e, th0, span=2 * np.pi + 0.3):
            for d in _offsets(p, 4):
                for s in (-1, 1):
                    thf = float(_r(root + s * d * (root - th0), p))
                    if not S.outside_envelope(lib3, "ell", (e, th0, thf)):
                        cases.append((e, th0, thf, *_states(rng, p, "ell")))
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
