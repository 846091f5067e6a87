"""The keep-out re-planner (apo_cwh_plan_keepout): its algorithm (derive/plan_solver.py with the
keep-out rows) and its generated C against HiGHS on the same programme (planner_ref's
``keepout_reference``, its rows and normals written there independently), and the path it plans
against DOP853 integration (``keepout_clearance``)."""
from __future__ import annotations

import numpy as np
import pytest

from apogen.config import ConfigError, from_dict
from apogen.derive import plan_solver, planner
from apogen.harness.check import planner_ref as pr
from apogen.harness.sim.planner_guidance import planner_generation

# the problem of the reference's tests: n (rad/s), the radius (m), the bound (m/s^2), the chaser 866 m out at
# rest and the obstacle at the midpoint of the line of sight; one BLAS thread for the tiny matrices
from test_planner_keepout_ref import F07, N, OBS_LINE, R, X_LINE, _one_blas_thread  # noqa: F401


def _solve(x, x_obs, t_go, dt, f, nodes, window):
    """The algorithm in floats, given the reference's normals and margin (what the kernel's
    expressions compute in the C)."""
    rows = pr.keepout_rows(N, x, np.zeros(3), t_go, dt, f, -f, x_obs, R, nodes=nodes, hold_intervals=2,
                           keepout_intervals=window)
    J, h = pr.grid(t_go, dt, nodes, 2)
    phi, gam = pr.interval_matrices(N, h)
    normals = rows["normals"].tolist() + [[1.0, 0.0, 0.0]] * (window - rows["W"])
    ko = {"rel0": list(x - x_obs), "normals": normals, "rhs": [R + rows["delta"]] * window,
          "slack_bound": 2 * rows["rho_max"] + R, "weight": 1 / (J * h), "on": 1.0}
    tol = dict(planner.TOLERANCES["double"], mu_floor=planner.KEEPOUT_MU_FLOOR["double"])
    return plan_solver.solve(phi.tolist(), (gam / h).tolist(), list(x), [0.0] * 6, h, J, list(f), list(-f),
                             [1 / (J * h)] * 3 + [1.0] * 3, nodes=nodes, iterations=20,
                             regularization=planner.REGULARIZATION["double"], **tol,
                             gap_floor=8 * 1.5 * tol["mu_floor"] * 6 * nodes, keepout=ko)


@pytest.mark.parametrize("t_go, window", [(60.0, 8), (60.0, 12)])
def test_algorithm_reaches_the_keepout_optimum(t_go, window):
    """12 intervals of 5 s from 866 m, the obstacle half-way: the keep-out rows bind (the plain
    optimum is cheaper), and the algorithm's plan costs the HiGHS optimum within its certified gap."""
    ref = pr.keepout_reference(N, X_LINE, np.zeros(3), t_go, 5.0, F07 * 30, -F07 * 30, OBS_LINE, R, nodes=12,
                               hold_intervals=2, keepout_intervals=window)
    plain = pr.reference(N, X_LINE, np.zeros(3), t_go, 5.0, F07 * 30, -F07 * 30, nodes=12, hold_intervals=2)
    assert ref["feasible"] and ref["dv"] > plain["dv"] * 1.01
    ok, first, dv, gap, _ = _solve(X_LINE, OBS_LINE, t_go, 5.0, F07 * 30, 12, window)
    assert ok
    assert -1e-7 * ref["dv"] <= dv - ref["dv"] <= gap + 1e-9
    assert gap <= 1e-6 * ref["dv"] + 1e-6


def test_algorithm_refuses_a_start_inside_the_keepout():
    """From 60 m of the obstacle no plan keeps 100 m: never certified."""
    x = OBS_LINE + np.array([-35.0, -35.0, -35.0, 0.0, 0.0, 0.0])
    ref = pr.keepout_reference(N, x, np.zeros(3), 60.0, 5.0, F07 * 30, -F07 * 30, OBS_LINE, R, nodes=12,
                               hold_intervals=2, keepout_intervals=8)
    assert not ref["feasible"]
    ok, *_ = _solve(x, OBS_LINE, 60.0, 5.0, F07 * 30, 12, 8)
    assert not ok


@pytest.mark.parametrize("body, message", [
    ({"enabled": True, "keepout_intervals": 40}, "planner.keepout_intervals: must be an integer in [0, 32]"),
    ({"enabled": True, "nodes": 12, "keepout_intervals": 20},
     "planner.keepout_intervals: must be at most planner.nodes (12)"),
])
def test_keepout_setting_is_checked(body, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]").replace("(", r"\(")
                       .replace(")", r"\)")):
        from_dict({"planner": body})


def test_keepout_setting_acts(monkeypatch):
    """keepout_intervals 0: the plain planner only; else both, the keep-out one over that window
    (the derivation stubbed: the registry's wiring is what is checked)."""
    from apogen.derive import registry

    made = []
    monkeypatch.setattr(planner, "plan_kernel", lambda cfg, precision, keepout=False: made.append(
        (keepout, cfg.keepout_intervals)) or ("keepout" if keepout else "plain"))
    build = registry._BUILDERS["plan_cwh"]
    assert build(from_dict({"planner": {"enabled": True, "keepout_intervals": 0}})) == ["plain"]
    both = build(from_dict({"planner": {"enabled": True, "keepout_intervals": 5}}))
    assert both == ["plain", "keepout"] and made[-1] == (True, 5)
    assert build(from_dict({"planner": {"enabled": False}})) == []


@pytest.mark.slow
def test_keepout_kernel_window_and_inputs():
    """The kernel's Plan step has the configured window; its inputs add the obstacle and the radius."""
    from apogen.derive.ir import Plan

    k = planner.plan_kernel(from_dict({"planner": {"enabled": True, "nodes": 12, "keepout_intervals": 3}}).planner,
                            "double", keepout=True)
    step = [s for s in k.steps if isinstance(s, Plan)][0]
    assert step.keepout_intervals == 3 and step.ko_normals.shape == (3, 3)
    assert [a.name for a in k.inputs][-2:] == ["x_obs", "radius"] and k.name == "cwh_plan_keepout"


def _cases(rng, count):
    """Random keep-out problems: the obstacle near the line of sight, within reach of the window."""
    for _ in range(count):
        rc = rng.uniform(200.0, 900.0) * _unit(rng.normal(size=3))
        frac = rng.uniform(0.2, 0.8)
        ro = frac * rc + rng.normal(scale=40.0, size=3)
        x = np.concatenate([rc, rng.normal(scale=0.3, size=3)])
        xo = np.concatenate([ro, rng.normal(scale=0.05, size=3)])
        t_go = float(rng.choice([rng.uniform(40.0, 64.0), rng.uniform(64.0, 300.0), rng.uniform(300.0, 900.0)]))
        f = np.full(3, rng.uniform(0.3, 1.0))
        yield x, xo, t_go, f


def _unit(v):
    return v / np.linalg.norm(v)


@pytest.mark.slow
@pytest.mark.timeout(1200)  # the planner's generation (its golden vectors in mpmath) when the run's cache lacks it
@pytest.mark.parametrize("precision", ["double", "float"])
def test_generated_keepout_planner_against_highs(precision):
    """The generated C on 150 random keep-out problems: never certified where HiGHS finds the
    programme infeasible, certified on nearly all feasible ones, its velocity change within the
    certificate's tolerance of the optimum (float: 2 %), and the first interval it returns keeps
    out of the sphere at every instant (DOP853)."""
    from apogen.harness.build.laws import library

    fn = library(str(planner_generation(precision))).functions["cwh_plan_keepout"]
    rng = np.random.default_rng(19)
    feasible = certified = binding = 0
    for i, (x, xo, t_go, f) in enumerate(_cases(rng, 150)):
        ref = pr.keepout_reference(N, x, np.zeros(3), t_go, 1.0, f, -f, xo, R)
        st, u, dv, _ = fn(N, x, np.zeros(3), t_go, 1.0, f, -f, xo, R)
        assert st in (0, 7) and (st != 0 or ref["feasible"]), (i, st, ref["status"])
        feasible += ref["feasible"]
        if st != 0:
            assert list(u) == [0.0, 0.0, 0.0] and list(dv) == [0.0, 0.0]
            continue
        certified += 1
        if precision == "double":
            assert -1e-7 * ref["dv"] - 1e-9 <= dv[0] - ref["dv"] <= dv[1] + 1e-6 * ref["dv"] + 1e-9, (i, dv, ref["dv"])
        else:
            assert abs(dv[0] - ref["dv"]) <= 2e-2 * ref["dv"] + 1e-6, (i, dv, ref["dv"])
        assert all(-fi * (1 + 1e-6) <= v <= fi * (1 + 1e-6) for v, fi in zip(u, f))
        J, h = pr.grid(t_go, 1.0)
        d, _ = pr.keepout_clearance(N, x, xo, np.array([u], float), h, t_end=h)
        assert d >= R - 1e-6, (i, d)
        binding += ref["dv"] > pr.reference(N, x, np.zeros(3), t_go, 1.0, f, -f)["dv"] * (1 + 1e-6)
    assert feasible >= 40 and certified >= 0.95 * feasible and binding >= 10, (feasible, certified, binding)


@pytest.mark.slow
@pytest.mark.timeout(1200)
@pytest.mark.parametrize("precision", ["double", "float"])
@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_planner_generation_self_test_passes(precision, cc, tmp_path):
    """The planner generation's self-test (both planners' golden vectors), built with the strict
    flags by gcc and by clang: 0 failed checks."""
    import shutil
    import subprocess

    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed")
    from test_selftest import MAIN, STRICT

    gen = planner_generation(precision)
    (tmp_path / "main.c").write_text(MAIN)
    srcs = [*sorted(str(p) for p in gen.glob("apo_*.c")), str(tmp_path / "main.c")]
    res = subprocess.run([cc, *STRICT, f"-I{gen}", *srcs, "-o", str(tmp_path / "st"), "-lm"], capture_output=True,
                         text=True)
    assert res.returncode == 0 and not res.stderr.strip(), res.stderr
    assert "cwh_plan_keepout" in (gen / "apo_selftest.c").read_text()
    assert subprocess.run([str(tmp_path / "st")], timeout=300).returncode == 0


def test_obstacle_scenarios_need_the_keepout_planner():
    """A configuration without the keep-out planner cannot fly the planner's obstacle scenarios: one line."""
    from apogen.harness.sim.scenarios import SCENARIOS, Configured, with_project

    cfg = from_dict({"planner": {"keepout_intervals": 0}})
    for name in ("planner_obstacle", "planner_obstacle_on_path"):
        with pytest.raises(ConfigError, match="planner.keepout_intervals: .* needs at least 1 interval"):
            with_project(SCENARIOS[name], Configured(cfg))
    assert with_project(SCENARIOS["planner"], Configured(cfg)).kind == "planner"


@pytest.mark.slow
@pytest.mark.parametrize("x, x_obs", [
    (X_LINE, OBS_LINE),                                              # turns in the plane of r0 and e
    (np.array([0.0, 500.0, 0.0, 0.0, 0.0, 0.0]), np.array([0.0, 250.0, 0.0, 0.0, 0.0, 0.0])),  # collinear: fallback
])
def test_keepout_geometry_is_the_references(x, x_obs):
    """The kernel's expressions for the normals and the margin (derive/planner.py) against the
    reference's numpy (planner_ref.keepout_rows), the collinear fallback included."""
    import sympy as sp

    n = sp.Symbol("n")
    X, XO = sp.Matrix(sp.symbols("x0:6")), sp.Matrix(sp.symbols("o0:6"))
    fa, fb = sp.Matrix(sp.symbols("fa0:3")), sp.Matrix(sp.symbols("fb0:3"))
    J, T, h = sp.symbols("J T h")
    geo = planner.keepout_geometry(n, X, sp.zeros(3, 1), XO, R, fa, fb, J, T, h, 8)
    rows = pr.keepout_rows(N, x, np.zeros(3), 200.0, 1.0, F07, -F07, x_obs, R)
    Jv, hv = pr.grid(200.0, 1.0)
    syms = [n, J, T, h, *X, *XO, *fa, *fb]
    vals = [N, Jv, Jv * hv, hv, *x, *x_obs, *F07, *(-F07)]
    sel = [s for s, _ in geo["selectors"]]
    picks = sp.lambdify(syms, [e for _, e in geo["selectors"]])(*vals)
    normals = np.array(sp.lambdify(syms + sel, [list(a) for a in geo["normals"]])(*vals, *picks), float)
    assert np.abs(normals - rows["normals"]).max() <= 1e-12
    assert float(sp.lambdify(syms, geo["delta"])(*vals)) == pytest.approx(rows["delta"], rel=1e-12)
