"""The generated C (through cffi) against independent numerics, and its failure behaviour."""
import re

import numpy as np
import pytest

from apogen.harness.check import reference as R
from apogen.harness.check import validate as V

NAN, INF = float("nan"), float("inf")


def _rows_ok(lib, cases, runner):
    sw = V.Sweep(lib, np.random.default_rng(7), cases)
    runner(sw)
    bad = {k: max(v) for k, v in sw.errors.items() if max(v) > V.TARGET[lib.precision]}
    assert sw.errors and not bad, bad


@pytest.mark.parametrize("family", ["cwh", "ell", "saa"])
def test_double_variant_within_1e10_of_independent_numerics(lib, family):
    _rows_ok(lib, 12, lambda sw: getattr(sw, family)())


@pytest.mark.parametrize("family", ["cwh", "ell", "saa"])
def test_float_variant_within_1e5(flib, family):
    _rows_ok(flib, 12, lambda sw: getattr(sw, family)())


def test_float_variant_uses_float_and_f_functions(float_dir):
    src = re.sub(r"/\*.*?\*/", "", (float_dir / "apo_ell.c").read_text(), flags=re.S)
    assert "double" not in src
    assert "sinf(" in src and "atan2f(" in src
    assert not re.search(r"\b(sin|cos|sqrt|atan2|floor|fabs|pow)\(", src)
    assert "int apo_ell_stm(float e, float theta0, float theta, float phi[36])" in src


def test_elliptic_stm_at_zero_eccentricity_is_cwh(lib, rng):
    for _ in range(10):
        n = 10 ** rng.uniform(-4, -2)
        th0, th = rng.uniform(-np.pi, np.pi), rng.uniform(-7, 7)
        st, pe = lib.ell_stm(0.0, th0, th)
        st2, pc = lib.cwh_stm(n, (th - th0) / n)
        D = np.diag([1, 1, 1, n, n, n])  # d/dt = n d/dtheta
        assert st == st2 == 0
        assert R.rel_err(pe, np.linalg.inv(D) @ pc @ D) < 1e-13


def test_elliptic_stm_error_against_two_body_shrinks_quadratically(lib):
    a, e, th0, th1 = 7.2e6, 0.2, 0.4, 2.9
    direction = np.array([1.0, -0.5, 0.7, 0.001, -0.002, 0.0005])
    errs = []
    for sep in (10.0, 100.0, 1000.0):
        x0 = direction * sep
        st, phi = lib.ell_stm(e, th0, th1)
        assert st == 0
        errs.append(np.abs(R.nonlinear_relative(a, e, th0, th1, x0) - phi @ x0).max())
    ratios = [errs[1] / errs[0], errs[2] / errs[1]]
    assert all(80 < r < 120 for r in ratios), (errs, ratios)  # x10 separation -> x100 error
    assert errs[0] / 10.0 < 1e-3  # and the linear model is right to first order


def test_singular_transfer_time_is_reported_not_inf(lib):
    n = 1e-3
    # out-of-plane Phi12 = sin(nT)/n vanishes at nT = pi, the in-plane block at nT = 2 pi
    for T in (np.pi / n, 2 * np.pi / n):
        st, dvi, dvf = lib.cwh_tpbvp(n, T, [500, 500, 500], [0, 0, 0], [0, 0, 0])
        assert st == lib.status["APO_ERR_SINGULAR"]
        assert not dvi.any() and not dvf.any()
        st, qd = lib.cwh_vprofile(n, T, [500, 500, 500], [0, 0, 0])
        assert st == lib.status["APO_ERR_SINGULAR"] and not qd.any()
    # elliptic: the out-of-plane entry vanishes at a span of pi; a zero span is outside the
    # envelope (0 < theta_f - theta0 <= 2 pi)
    st, dvi, dvf = lib.ell_tpbvp(0.3, 1.0, 1.0 + np.pi, [1, 2, 3], [0, 0, 0], [0, 0, 0])
    assert st == lib.status["APO_ERR_SINGULAR"] and not dvi.any()
    st, dvi, dvf = lib.ell_tpbvp(0.3, 1.0, 1.0, [1, 2, 3], [0, 0, 0], [0, 0, 0])
    assert st == lib.status["APO_ERR_DOMAIN"] and not dvi.any()
    # close to, but not at, a singularity: finite answers
    st, dvi, dvf = lib.cwh_tpbvp(n, 0.999 * np.pi / n, [500, 500, 500], [0, 0, 0], [0, 0, 0])
    assert st == 0 and np.all(np.isfinite(dvi))


@pytest.mark.parametrize("call", [
    ("cwh_stm", (NAN, 1.0)), ("cwh_stm", (1e-3, INF)), ("ell_stm", (0.1, NAN, 1.0)),
    ("saa_stm", (NAN,)), ("cwh_tpbvp", (1e-3, 100.0, [1, NAN, 0], [0, 0, 0], [0, 0, 0])),
    ("saa_vprofile", (10.0, [0, 0, 0], [0, INF, 0])),
])
def test_nonfinite_input(lib, call):
    name, args = call
    st, *outs = getattr(lib, name)(*args)
    assert st == lib.status["APO_ERR_NONFINITE"]
    assert all(not o.any() for o in outs)


@pytest.mark.parametrize("call", [
    ("cwh_stm", (0.0, 1.0)), ("cwh_stm", (-1e-3, 1.0)), ("ell_stm", (1.0, 0.0, 1.0)),
    ("ell_stm", (-0.1, 0.0, 1.0)), ("ell_tpbvp", (1.5, 0.0, 1.0, [1, 1, 1], [0, 0, 0], [0, 0, 0])),
    ("cwh_tpbvp", (1e-3, 0.0, [1, 1, 1], [0, 0, 0], [0, 0, 0])),
    ("saa_tpbvp", (-2.0, [0.1, 0, 0], [0, 0, 0], [0, 0, 0])),
])
def test_domain_errors(lib, call):
    name, args = call
    st, *outs = getattr(lib, name)(*args)
    assert st == lib.status["APO_ERR_DOMAIN"]
    assert all(not o.any() for o in outs)


def test_a_span_that_would_overflow_is_outside_the_envelope(lib):
    st, phi = lib.saa_stm(1e5)  # exp(0.063 t) overflows double; the envelope stops at e^20 growth
    assert st == lib.status["APO_ERR_DOMAIN"] and not phi.any()
    lo, hi = lib.functions["saa_stm"].entry["envelope"]["inputs"]["t"]
    assert -lo == hi < 1e5 and lib.saa_stm(hi)[0] == 0 and lib.saa_stm(np.nextafter(hi, 2 * hi))[0] == st


def test_float_variant_statuses(flib):
    assert flib.cwh_stm(float("nan"), 1.0)[0] == flib.status["APO_ERR_NONFINITE"]
    assert flib.ell_stm(1.0, 0.0, 1.0)[0] == flib.status["APO_ERR_DOMAIN"]
    st, dvi, _ = flib.cwh_tpbvp(1e-3, np.pi / 1e-3, [500, 500, 500], [0, 0, 0], [0, 0, 0])
    assert st == flib.status["APO_ERR_SINGULAR"] and not dvi.any()
