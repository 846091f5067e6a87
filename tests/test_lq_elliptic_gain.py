"""The elliptic final approach gains K^(k) = R^-1 B^T S^(k) (docs/derivations.md 6.3), k = 0..4,
from a generation made here, against references that form S = V U^-1 and K in 50 digits:

- "series": the HC2 series of the generator's problem (the same Chebyshev coefficients) with
  every coefficient recomputed in 50 digits;
- "recurrence": the recurrence integrated (adaptively, in doubles) with the exact coefficient
  functions (A-5), independent of the series algebra.

K's rows are the velocity rows of S, as small as 1e-10 of max|S| (order 2), so a normwise
accurate S is not enough. The target is 1e-8 of max|K| for each output block at every theta of
the horizon, with status 0 there, and 1e-8 per entry for the entries above the unit round-off
times max|K| (``lq_reference.gain_error``).
"""
import numpy as np
import pytest

from apogen.config import Config
from apogen.harness.check import lq_reference as LR

TARGET = 1e-8
C = Config().lq_elliptic
TH0, THF = float(np.deg2rad(C.theta0_deg)), float(np.deg2rad(C.thetaf_deg))
#: the horizon's ends, points next to them, and where order 2 was off before the columns of U were
#: equilibrated: 2.3e-7 of max|K| at 0.00829 rad, 3.9e-7 at 0.0082903 and 5.3e-7 at 0.0081158
#: (points of 401- and 2001-point grids)
THETAS = np.unique(np.concatenate([np.linspace(TH0, THF, 15),
                                   [TH0 + 1e-9, 0.00829, TH0 + 19 * (THF - TH0) / 400, TH0 + 93 * (THF - TH0) / 2000,
                                    THF - 1e-6, THF - 1e-12]]))


@pytest.fixture(scope="module")
def ell_lib(tmp_path_factory):
    import apogen
    from apogen.harness.build.library import Library

    out = tmp_path_factory.mktemp("gen-lq-ell")
    apogen.generate(Config(), out, only=["lq_ell_final"])
    return Library(out)


@pytest.mark.parametrize("reference", ["series", "recurrence"])
def test_gain_within_target_over_the_horizon(ell_lib, reference):
    errs = LR.elliptic_gain_errors(ell_lib, C, THETAS, reference)
    assert len(errs) == C.order + 1
    for k, e in enumerate(errs):
        assert e["failures"] == 0, (k, e)
        assert e["K_r"] <= TARGET and e["K_v"] <= TARGET, (k, e)
        assert e["entry_resolved"] <= TARGET, (k, e)


def _omega(th):
    return C.k**2 * (1 + C.e * np.cos(th)) ** 2


def test_gain_is_r_inverse_b_transpose_s_and_the_domain_is_the_horizon(ell_lib):
    sf = np.diag(list(C.sf[:3]) + [v * _omega(THF) ** 2 for v in C.sf[3:]])
    for k in range(C.order + 1):
        fn = ell_lib.functions[f"lq_ell_final_hc2_k{k}"]
        for th in (TH0, 0.00829, THF):
            st, S, K = fn(th)
            assert st == 0, (k, th)
            assert np.allclose(K, S[3:] / (np.array(C.r)[:, None] * _omega(th)), rtol=1e-14, atol=0), (k, th)
        st, S, K = fn(THF)
        assert np.allclose(S, sf, rtol=1e-15, atol=0), k
        for th in (np.nextafter(TH0, -1.0), np.nextafter(THF, 1.0)):
            assert fn(th)[0] == ell_lib.status["APO_ERR_DOMAIN"], (k, th)
