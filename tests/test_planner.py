"""The re-planner (derive/planner.py, the Plan step): its algorithm and its generated C against
scipy's HiGHS on the same zero-order-hold programme, built from scipy expm (nothing of the
derivation is shared with the reference)."""
from __future__ import annotations

import numpy as np
import pytest

from apogen.config import ConfigError, from_dict
from apogen.derive import plan_solver, planner
from apogen.harness.check import planner_ref as pr


def _reference(n, x, goal, t_go, dt, fmax, fmin, nodes, hold):
    """HiGHS on the programme (``planner_ref``: its matrices from scipy expm), with the interval's
    Phi(h) and Gamma(h) / h the algorithm is given."""
    ref = pr.reference(n, x, goal, t_go, dt, fmax, fmin, nodes=nodes, hold_intervals=hold)
    phi, gam = pr.interval_matrices(n, ref["h"])
    return ref, phi, gam / ref["h"], ref["h"], ref["J_act"]


def _case(rng, i):
    n = rng.uniform(8e-4, 1.5e-3)
    x = np.concatenate([rng.normal(0, 300, 3), rng.normal(0, 0.3, 3)])
    goal = rng.normal(0, 20, 3) if i % 2 else np.zeros(3)
    fmax, fmin = rng.uniform(0.2, 1.0, 3), -rng.uniform(0.2, 1.0, 3)
    if i % 3 == 0:
        fmin[i % 3] = 0.0  # one jet failed: that axis pushes one way only
    return n, x, goal, fmax, fmin


def test_algorithm_reaches_the_linear_programme_optimum():
    """The solver's iterations in floats (12 intervals, 20 iterations) against HiGHS: certified
    where the programme is feasible, refused where it is not, and its gap honest."""
    rng = np.random.default_rng(7)
    seen = {True: 0, False: 0}
    for i in range(12):
        n, x, goal, fmax, fmin = _case(rng, i)
        t_go = [60.0, 200.0, 5.0][i % 3]
        r, phi, gam, h, J = _reference(n, x, goal, t_go, 1.0, fmax, fmin, 12, 4)
        T = J * h
        ok, first, dv, gap, second = plan_solver.solve(
            phi.tolist(), gam.tolist(), list(x), list(goal) + [0.0] * 3, h, J, list(fmax), list(fmin),
            [1 / T] * 3 + [1.0] * 3, nodes=12, iterations=20, regularization=planner.REGULARIZATION["double"],
            **planner.TOLERANCES["double"], gap_floor=8 * 1.5e-10 * 2 * 3 * 12)
        seen[r["feasible"]] += 1
        if not r["feasible"]:
            assert not ok
            continue
        assert ok
        assert abs(dv - r["dv"]) <= 1e-7 * r["dv"] + 1e-9
        assert gap >= 0.0
        assert dv - r["dv"] <= gap + 1e-9
        assert all(lo - 1e-12 <= f <= hi + 1e-12 for f, lo, hi in zip(first, fmin, fmax))
    assert seen[True] >= 4 and seen[False] >= 1


@pytest.mark.parametrize("body, message", [
    ({"enabled": 1}, "planner.enabled: must be true or false"),
    ({"nodes": 8}, "planner.nodes: must be an integer in [12, 256]"),
    ({"nodes": 20, "hold_intervals": 30}, "planner.hold_intervals: must be at most planner.nodes (20)"),
    ({"dt_max": 0.0}, "planner.dt_max: must be in [0.001, 600] s"),
    ({"horizon": 10.0}, "planner.horizon: unknown key"),
])
def test_planner_table_is_checked(body, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        from_dict({"planner": body})


def test_planner_is_generated_only_when_enabled():
    from apogen.derive import registry

    assert registry.REGISTRY["plan_cwh"](from_dict({})) == []
    assert registry.REGISTRY["plan_cwh"](from_dict({"planner": {"enabled": False, "nodes": 32}})) == []


@pytest.mark.slow
def test_planner_table_acts():
    from apogen.derive import registry

    cfg = from_dict({"planner": {"enabled": True, "nodes": 32, "iterations": 24, "keepout_intervals": 6}})
    plain, keepout = registry.REGISTRY["plan_cwh"](cfg)
    for k in (plain, keepout):
        assert k.generation_parameters["nodes"] == 32 and k.generation_parameters["iterations"] == 24
        assert k.steps[-1].nodes == 32 and k.steps[-1].iterations == 24
    assert keepout.steps[-1].keepout_intervals == 6 and plain.steps[-1].keepout_intervals == 0


@pytest.mark.slow
@pytest.mark.timeout(1200)  # the planner's generation (its golden vectors in mpmath) when the run's cache lacks it
def test_generated_planner_against_highs():
    """The generated double C on 200 random planning problems: never certified where HiGHS finds the
    programme infeasible, certified on nearly all feasible ones, its velocity change within the
    certificate's tolerance of the optimum, its gap honest."""
    import apogen
    from apogen.harness.build.laws import library

    gen = apogen.cached_generation(from_dict({"planner": {"enabled": True}}), ["plan_cwh"])
    fn = library(str(gen)).functions["cwh_plan"]
    rng = np.random.default_rng(2026)
    feasible = certified = 0
    for i in range(200):
        n, x, goal, fmax, fmin = _case(rng, i)
        t_go = float(rng.choice([rng.uniform(0, 10), rng.uniform(10, 64), rng.uniform(64, 2000)]))
        r, *_ = _reference(n, x, goal, t_go, 1.0, fmax, fmin, 64, 10)
        st, f, dv, _ = fn(n, x, goal, t_go, 1.0, fmax, fmin)
        assert st in (0, 7) and (st != 0 or r["feasible"]), (i, st, r["status"])  # never certifies the infeasible
        feasible += r["feasible"]
        if st == 0:
            certified += 1
            assert abs(dv[0] - r["dv"]) <= 1e-7 * r["dv"] + 1e-6
            assert dv[0] - r["dv"] <= dv[1] + 1e-9
            assert all(lo - 1e-12 <= v <= hi + 1e-12 for v, lo, hi in zip(f, fmin, fmax))
        else:
            assert list(f) == [0.0, 0.0, 0.0] and list(dv) == [0.0, 0.0]
    assert feasible >= 40 and certified >= 0.97 * feasible
