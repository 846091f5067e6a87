"""The planner benchmark's MPC peers (``apogen bench --suite planner``): their programme against
HiGHS on the planner reference's own transcription, the missing-extra message, and (slow) the
generated solvers and the whole benchmark."""
from __future__ import annotations

import importlib.util
import json
import sys

import numpy as np
import pytest
from conftest import GENERATED
from scipy.optimize import linprog

from apogen.errors import UsageError
from apogen.harness.bench import planner as bp
from apogen.harness.ocp import planner_loop
from apogen.harness.ocp.gap import cases

HAVE_MPC = all(importlib.util.find_spec(m) is not None for m in bp.MPC_MODULES)
needs_mpc = pytest.mark.skipif(not HAVE_MPC, reason="the mpc extra is not installed (pip install 'apogen[mpc]')")


def _case(i):
    c = cases(100)[i]
    return float(c["n"]), np.asarray(c["x0"], float)


def _highs_on_osqp_form(n, x, steps):
    """The OSQP form (P = 0) solved as the LP it is, by HiGHS."""
    prob = bp.osqp_problem(n)
    lo, hi = bp.osqp_bounds(prob, n, x, steps, np.ones(3), -np.ones(3))
    A = prob["A"].tocsr()
    eq = lo == hi
    res = linprog(prob["q"], A_eq=A[eq], b_eq=lo[eq], A_ub=np.vstack([A[~eq].toarray(), -A[~eq].toarray()]),
                  b_ub=np.concatenate([hi[~eq], -lo[~eq]]), bounds=(None, None), method="highs")
    return res


@pytest.mark.parametrize("i, T", [(0, 100.0), (5, 57.0)])
def test_osqp_form_is_the_fixed_arrival_programme(i, T):
    """u = p - q with the elapsed intervals masked: the same optimum as the planner reference's LP
    on T / dt intervals (scipy expm, its own transcription), and a plan that arrives at rest."""
    n, x = _case(i)
    steps = bp.steps_of(T)
    assert steps == int(T)
    res = _highs_on_osqp_form(n, x, steps)
    ref = planner_loop.optimum(n, x, T)
    assert res.status == 0 and ref["feasible"]
    assert res.fun == pytest.approx(ref["dv"], rel=1e-9)
    z = res.x
    u = (z[6 * bp.N:9 * bp.N] - z[9 * bp.N:]).reshape(bp.N, 3)
    assert np.all(u[steps:] == 0.0) and np.all(np.abs(u) <= 1.0 + 1e-9)
    assert np.abs(ref["residual"](u[:steps])).max() < 1e-6  # the reference's own arrival check


def test_osqp_form_is_infeasible_when_the_arrival_is_too_close():
    n, x = _case(0)
    assert _highs_on_osqp_form(n, x, 12).status == 2
    assert not planner_loop.optimum(n, x, 12.0)["feasible"]


def test_the_horizon_shrinks_to_one_period_then_holds():
    assert [bp.steps_of(t) for t in (100.0, 57.0, 1.0, 0.4, 0.0)] == [100, 57, 1, 1, bp.MIN_STEPS]


def test_structure_is_checked():
    Phi, Gam = bp.model(1e-3)
    mp, mg = bp.patterns()
    assert np.all(Phi[~mp] == 0) and np.all(Phi[mp] != 0) and np.all(Gam[~mg] == 0) and np.all(Gam[mg] != 0)
    assert bp.model_values(1e-3).size == mp.sum() + mg.sum()


@needs_mpc
@pytest.mark.filterwarnings("ignore:Reading from a sparse CVXPY expression")  # CVXPY's own reads of Phi, Gam
def test_cvxpy_form_is_the_same_programme():
    """The CVXPY problem that CVXPYgen turns into QOCOGEN's solver, solved by QOCO, against HiGHS."""
    n, x = _case(5)
    prob, par, u = bp.cvxpy_problem()
    bp.set_cvxpy(par, n, x, 64, np.ones(3), -np.ones(3))
    prob.solve(solver="QOCO")
    assert prob.value == pytest.approx(planner_loop.optimum(n, x, 64.0)["dv"], rel=1e-6)
    assert np.abs(u.value[:, 64:]).max() < 1e-6


def test_bench_without_the_mpc_extra_is_one_line(monkeypatch, capsys):
    from apogen.cli import main

    monkeypatch.setitem(sys.modules, "osqp", None)  # an import of osqp fails
    assert main(["bench", "--suite", "planner", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["apogen: bench --suite planner needs the mpc extra: pip install 'apogen[mpc]' (missing module osqp)"]


def test_bench_refuses_a_generation_without_the_planner():
    with pytest.raises(UsageError, match=r"^--gen generated: the generation has no apo_cwh_plan \(generate it"):
        bp.planner_table(GENERATED, "--gen generated")


# -- slow: the generated solvers, at a small size ----------------------------------------------
# The tests never use the user's cache, so the solvers are generated afresh into the run's cache:
# for N = 20 intervals (about a minute, mostly compiling QOCOGEN's solver; the benchmark's N = 100
# takes QOCOGEN some 20 minutes) and two near states that can arrive at rest within 20 s.

SMALL_N = 20
NEAR = [np.array([30.0, -20.0, 10.0, 0.5, 0.2, -0.1]), np.array([-25.0, 15.0, -8.0, -0.3, 0.4, 0.2])]


@pytest.fixture
def small(monkeypatch):
    """The benchmark at N = 20 intervals (a 20 s fixed arrival) on the two NEAR cases."""
    near = [{"case": f"near_{i}", "x0": x, "n": bp.N_SETUP, "t_max": 100.0} for i, x in enumerate(NEAR)]
    monkeypatch.setattr(bp, "N", SMALL_N)
    monkeypatch.setattr(bp, "ARRIVAL_S", SMALL_N * bp.DT)
    monkeypatch.setattr(bp, "select_cases", lambda count: near[:count])
    bp._solver_key.cache_clear()
    yield
    bp._solver_key.cache_clear()


@pytest.mark.slow
@needs_mpc
@pytest.mark.timeout(1800)  # cold generations into the run's cache: 14 minutes on a loaded 2-core host
@pytest.mark.filterwarnings("ignore:Reading from a sparse CVXPY expression")
@pytest.mark.parametrize("name, rtol", [("osqp", 3e-3), ("qocogen", 1e-6)])
def test_generated_peer_against_highs(small, name, rtol):
    """The generated solver's plan from one state at three horizons: its velocity change against
    HiGHS's optimum (the planner reference's transcription), its first thrust within the bounds."""
    peer = bp.Peer(bp.sources(), name)
    n, x = bp.N_SETUP, NEAR[0]
    for T in (20.0, 15.0, 12.0):
        st, f, dv, _ = peer(n, x, np.zeros(3), T, 1.0, np.ones(3), -np.ones(3))
        assert st == 0
        assert dv == pytest.approx(planner_loop.optimum(n, x, T)["dv"], rel=rtol)
        assert np.all(np.abs(f) <= 1.0 + 1e-3)


@pytest.mark.slow
@needs_mpc
@pytest.mark.timeout(1800)  # cold generations into the run's cache: 14 minutes on a loaded 2-core host
@pytest.mark.filterwarnings("ignore:Reading from a sparse CVXPY expression")
def test_bench_suite_planner(small, tmp_path):
    """``apogen bench --suite planner`` end to end: every method flown and timed in one program,
    the interior-point MPC at the HiGHS optimum and at rest, apo_cwh_plan through the plant's law
    at rest and not below the optimum, the passes repeating the same computation."""
    from apogen.cli import main

    out = tmp_path / "planner.json"
    assert main(["bench", "--suite", "planner", "--samples", "2", "--quiet", "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert list(res["methods"]) == list(bp.METHODS)
    q = res["methods"]["qocogen"]["flight"]["summary"]
    assert q["unsettled"] == [] and abs(q["max_ratio"] - 1.0) < 1e-6 and abs(q["min_ratio"] - 1.0) < 1e-6
    for name in ("apo_cwh_plan_law", "apo_cwh_plan_float_law"):
        m = res["methods"][name]
        assert m["flight"]["summary"]["unsettled"] == [] and m["flight"]["summary"]["min_ratio"] >= 1.0 - 1e-6, name
        assert m["flight"]["law"]["margin"] == res["thrust_margin"] == 0.9
        assert set(m["time"]["plans_per_step"]) <= {"1", "2"}, name
    for name, m in res["methods"].items():
        assert m["time"]["median_ns"] > 0 and m["time"]["passes_not_repeating"] == 0, name
        assert m["size_bytes"]["text"] > 0, name
        assert m["time_over"]["apo_cwh_plan"]["median"] == pytest.approx(
            m["time"]["median_ns"] / res["methods"]["apo_cwh_plan"]["time"]["median_ns"])
    assert res["states_timed"] == 2 * SMALL_N
    assert res["methods"]["osqp_float"]["time"]["states"] == SMALL_N
