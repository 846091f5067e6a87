"""The elliptic kernels' certified envelope: inside it, status 0 and the normwise error within half
the target, at the edges too; just outside it, APO_ERR_DOMAIN.

The error is the round-off of the generated C against the same formula evaluated in 40-digit
arithmetic (apogen.derive.evaluate); the formula itself is checked against independent
integration (test_kernels, apogen validate, and at the envelope's eccentricity below).
"""
import numpy as np
import pytest

from conftest import GENERATED

TARGET = {"double": 1e-10, "float": 1e-5}


@pytest.fixture(scope="module")
def ell_formula():
    import apogen
    from apogen.config import Config
    from apogen.derive.evaluate import evaluator

    return {p: evaluator(next(k for k in apogen.derive_kernels(Config(precision=p), ["ell"])
                              if k.name == "ell_stm"), 40) for p in ("double", "float")}


def _envelope(manifest_fn):
    env = manifest_fn.entry["generation_parameters"]["envelope"]
    return env["e"][1], env["theta"][1]


def _cases(rng, e_max, th_max, dtype, n=24):
    """Corners and edges of the envelope, and random interior points (spans up to 2 pi)."""
    out = []
    for i in range(n):
        e = e_max if i % 3 == 0 else rng.uniform(0.9, 1.0) * e_max
        if i % 4 == 0:
            th0 = rng.choice([-1.0, 1.0]) * th_max
            th = th0 - np.sign(th0) * rng.uniform(0.0, 2 * np.pi)
        else:
            th0 = rng.uniform(-th_max, th_max)
            th = float(np.clip(th0 + rng.uniform(-2 * np.pi, 2 * np.pi), -th_max, th_max))
        out.append(tuple(float(dtype(x)) for x in (e, th0, th)))
    return out


@pytest.mark.parametrize("precision", ["double", pytest.param("float", marks=pytest.mark.slow)])
def test_status_0_is_within_target_up_to_the_envelope_edges(precision, ell_formula, request, rng):
    from apogen.harness.build.library import Library

    lib = Library(GENERATED if precision == "double" else request.getfixturevalue("float_dir"))
    e_max, th_max = _envelope(lib.functions["ell_stm"])
    dtype = np.float64 if precision == "double" else np.float32
    worst = 0.0
    for e, th0, th in _cases(rng, e_max, th_max, dtype):
        st, phi = lib.ell_stm(e, th0, th)
        assert st == 0, (e, th0, th)
        _, out = ell_formula[precision]({"e": e, "theta0": th0, "theta": th})
        ref = np.array([float(x) for x in out["phi"]])
        worst = max(worst, np.abs(phi.ravel() - ref).max() / np.abs(ref).max())
    assert worst <= TARGET[precision] / 2, worst


@pytest.mark.parametrize("precision", ["double", "float"])
def test_just_outside_the_envelope_is_a_domain_error(precision, lib, flib):
    L = lib if precision == "double" else flib
    e_max, th_max = _envelope(L.functions["ell_stm"])
    dt = np.float64 if precision == "double" else np.float32
    up = lambda x: float(np.nextafter(dt(x), dt(np.inf)))  # noqa: E731
    DOMAIN = L.status["APO_ERR_DOMAIN"]
    assert L.ell_stm(e_max, 0.1, 0.2)[0] == 0 and L.ell_stm(0.5, th_max, -th_max)[0] == 0
    for args in [(up(e_max), 0.1, 0.2), (0.5, up(th_max), 0.2), (0.5, 0.2, -up(th_max)), (-0.0 - 1e-30, 0.1, 0.2)]:
        st, phi = L.ell_stm(*args)
        assert st == DOMAIN and not phi.any(), args
    r0, v0, rf = np.array([100.0, -50.0, 10.0]), np.array([0.1, 0.0, -0.1]), np.zeros(3)
    assert L.ell_tpbvp(up(e_max), 0.0, 1.0, r0, v0, rf)[0] == DOMAIN
    assert L.ell_tpbvp(0.5, 0.0, up(th_max), r0, v0, rf)[0] == DOMAIN
    assert L.ell_vprofile(0.5, -up(th_max), 0.0, r0, rf)[0] == DOMAIN


def test_the_formula_holds_at_the_envelope_eccentricity(lib):
    """At e = e_max the C agrees with DOP853 integration of the model (written again from the
    text), so the envelope is set by round-off, not by the derivation."""
    from apogen.harness.check import reference as R

    e_max, _ = _envelope(lib.functions["ell_stm"])
    for th0, th in [(0.3, 2.3), (-1.0, 4.0), (2.0, -3.5)]:
        ref = R.ell_stm(e_max, th0, th)
        st, phi = lib.ell_stm(e_max, th0, th)
        assert st == 0 and np.abs(phi - ref).max() <= 1e-11 * np.abs(ref).max()
