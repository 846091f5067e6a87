"""LQ kernels: series terms against quadrature of the recurrence, the LTI gain against expm and
backward DRE integration, and the chapter 7 tables from the generated C."""
import numpy as np
import pytest

from apogen.config import Config
from apogen.harness.check import lq_reference as LR

I2 = np.eye(2)
TF = 20.0


@pytest.fixture(scope="module")
def grid():
    return np.linspace(0.0, TF, 8001)


@pytest.mark.parametrize("method", ["pi", "hc1", "hc2", "hc3"])
def test_series_kernels_match_quadrature_of_the_recurrence(lib, grid, method):
    errs = LR.two_dof_errors(lib, method, grid)
    assert len(errs) >= 6 and max(errs) <= 1e-8, errs


def test_series_are_exact_at_the_horizon_end(lib):
    for name, fn in lib.functions.items():
        if name.startswith("lq_two_dof_"):
            st, S, _ = fn(TF, TF)
            assert st == 0 and np.allclose(S, I2, rtol=0, atol=1e-14), name


@pytest.mark.parametrize("inst", Config().lq, ids=lambda i: i.name)
def test_lti_gain_matches_expm_and_backward_dre(lib, inst):
    e_dre, e_expm = LR.lti_errors(lib, inst)
    assert e_dre <= 1e-9 and e_expm <= 1e-9, (e_dre, e_expm)
    st, S, K = lib.functions[f"lq_{inst.name}_gain"](inst.tf / 2)
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    assert np.allclose(K, np.linalg.solve(np.diag(inst.r), B.T @ S), rtol=1e-14, atol=0)
    assert np.allclose(S, S.T, rtol=0, atol=0)


def test_lti_gain_statuses(lib):
    fn = lib.functions["lq_rendezvous_gain"]
    assert fn(-1.0)[0] == lib.status["APO_ERR_DOMAIN"]
    st, S, K = fn(float("nan"))
    assert st == lib.status["APO_ERR_NONFINITE"] and not S.any() and not K.any()


@pytest.mark.slow  # the default tier's budget: a longer flight, report or build
def test_report_reproduces_tables_7_2_7_5_7_6(lib):
    from apogen.harness.report import lq as lq_report

    res = lq_report.run(lib)
    assert abs(res["jstar"] - 8.43) < 0.005
    for c in res["cases"]:
        if c.method in ("pi", "hc2", "hc3") and c.dissertation_diff is not None:
            # to the printed digits (0.01 on values near 1, 3 digits on the large ones)
            for ours, theirs in zip(c.max_diff, c.dissertation_diff):
                assert abs(ours - theirs) <= max(0.0101, 0.005 * theirs), (c.method, c.order, ours, theirs)
        if c.method in ("hc2", "hc3") and c.order >= 2:
            assert abs(c.cost - c.dissertation_cost) <= 0.02 * c.dissertation_cost, (c.method, c.order)


def test_elliptic_series_match_quadrature_with_the_true_coefficients(lib):
    """The generated HC2 terms (Chebyshev-interpolated H) against the recurrence integrated on a
    grid with the exact coefficient functions, built independently from (A-5)."""
    errs = LR.elliptic_errors(lib, Config().lq_elliptic)
    assert len(errs) == 5 and max(errs) <= 1e-8, errs
    c = Config().lq_elliptic
    fn = lib.functions["lq_ell_final_hc2_k4"]
    assert fn(np.deg2rad(c.thetaf_deg) + 0.01)[0] == lib.status["APO_ERR_DOMAIN"]
    st, S, K = fn(0.05)
    w = c.k**2 * (1 + c.e * np.cos(0.05)) ** 2
    assert np.allclose(K, np.hstack([np.zeros((3, 3)), np.diag(1 / np.array(c.r)) / w]) @ S, rtol=1e-12, atol=0)


def test_elliptic_final_approach_table_7_8(lib):
    from apogen.harness.report import lq as lq_report

    t = lq_report.elliptic_table(lib)
    assert abs(t["jstar"] - 6.74e3) <= 0.01 * 6.74e3
    costs = [r["cost"] for r in t["rows"]]
    assert all(b < a for a, b in zip(costs, costs[1:])), costs


def test_float_variant_of_the_lq_kernels(lib, flib):
    """Single precision against double for the LTI gains and the 2-DOF series (the elliptic
    series exceed the float range at orders 2 and 3 and report it by status)."""
    rng = np.random.default_rng(5)
    for name in lib.functions:
        if not name.startswith("lq_") or name.startswith("lq_ell_final"):
            continue
        for _ in range(10):
            if "two_dof" in name:
                args = (float(np.float32(rng.uniform(0, 20))), 20.0)
            else:
                args = (float(np.float32(rng.uniform(0, 500 if "rendezvous" in name else 50))),)
            sd, Sd, _ = lib.functions[name](*args)
            sf, Sf, _ = flib.functions[name](*args)
            assert sd == sf == 0, name
            target = flib.functions[name].entry["accuracy"]["target"]  # 1e-5; the 2-DOF series 3e-5
            assert np.abs(Sf - Sd).max() <= target * np.abs(Sd).max(), name
    for k in range(5):
        st, S, K = flib.functions[f"lq_ell_final_hc2_k{k}"](0.05)
        assert st in (0, flib.status["APO_ERR_SINGULAR"], flib.status["APO_ERR_RESULT"])
        assert np.all(np.isfinite(S)) and np.all(np.isfinite(K))


def test_order_0_series_kernels_list_no_status_they_cannot_return(lib):
    """At order 0 the series is U = I, V = S_f: the inverse is decided at generation, so the C has
    no singularity branch and lists none; S = S_f = I exactly, and only a non-finite input or one
    outside the envelope fails."""
    import json

    from conftest import GENERATED

    man = {f["name"]: f for f in json.loads((GENERATED / "manifest.json").read_text())["functions"]}
    for method in ("pi", "hc1", "hc2", "hc3"):
        name = f"lq_two_dof_{method}_k0"
        assert man[f"apo_{name}"]["returns"]["statuses"] == ["APO_OK", "APO_ERR_NONFINITE", "APO_ERR_DOMAIN"]
        for t in (0.0, 7.5, 20.0):
            st, S, K = getattr(lib, name)(t, 20.0)
            assert st == 0 and np.array_equal(S, np.eye(2))
        assert getattr(lib, name)(float("nan"), 20.0)[0] == lib.status["APO_ERR_NONFINITE"]
