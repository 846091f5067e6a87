"""Every figure the project draws, rendered (Agg) on small synthetic inputs and checked by
``figure_audit`` (no empty panel, nothing clipped, no crowded titles, units as "(m)", integer
counts, reference lines named, one time range per figure); the elliptic control's caveat; and
the outputs of ``apogen report``: ``--plots`` written through the folder's record (a user's file
of the same name refused before any work and left as it was, modes from the umask), ``--json``
checked before any work. The slow tier checks the figures of real runs (``report lq``, ``report
ocp --quick`` in test_report_ocp.py, a simulated flight with an obstacle).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import stat
import time
import warnings
from pathlib import Path
from types import SimpleNamespace as NS

import numpy as np
import pytest

from apogen.errors import OutputError
from apogen.output import OwnedFolder
from conftest import GENERATED, run_cli
from figure_audit import Audit, audit

MU = 3.986004418e14


# -- synthetic inputs -----------------------------------------------------------------------------
def lq_result():
    """``lq.run``'s record: three orders per method, one far beyond S* (a symlog panel), one
    closed loop that stops early."""
    from apogen.harness.report import lq

    g = lq.GRID
    s_star = np.stack([np.array([[2 + np.cos(t / 5), 0.5], [0.5, 1 + 0.1 * t]]) for t in g])
    x_star = np.vstack([2 * np.exp(-g / 5), -0.4 * np.exp(-g / 5)])
    u_star = -0.5 * np.exp(-g / 5)
    cases = []
    for method in lq.FIGURES:
        for k in range(3):
            S = s_star * (1 + 0.05 * (k + 1)) + (1e4 * np.sin(g)[:, None, None] if (method, k) == ("pi", 2) else 0)
            x, u = x_star * (1 + 0.1 * k), u_star * (1 + 0.1 * k)
            if (method, k) == ("pi", 1):
                x[:, g > 12], u[g > 12] = np.nan, np.nan
            cases.append(lq.Case(method, k, [0.1] * 4, 10.0, 0, None, None, {"S": S, "x": x, "u": u}))
    return {"cases": cases, "Sstar": s_star, "xstar": x_star, "ustar": u_star, "jstar": 8.43,
            "dissertation_jstar": 8.44}


def lq_elliptic():
    """``lq.elliptic_table``'s histories: impulse-like controls at theta_0, as the generated gains
    give (up to 3.5e8 m/s^2), and a zero (not drawn on the log scale)."""
    th = np.linspace(0, np.deg2rad(10), 400)

    def run(peak):
        u = np.vstack([np.exp(-th * 30)] * 3) / np.sqrt(3)
        u[:, 0] = peak / np.sqrt(3)
        return {"theta": th, "r": np.vstack([10 * np.exp(-th * 30)] * 3), "u": u}

    h = [run(p) for p in (2e-5, 3.5e8, 3.6, 3.9e7, 13.6)]
    h[0]["u"][:, 0] = 0.0
    return {"jstar": 6.72e3, "dissertation_jstar": 6.74e3, "rows": [], "histories": h, "optimal": run(1.7e4),
            "horizon_s": 201.6}


def _orbit(t, r0=6.9e6, dr=(0.0, 0.0, 0.0)):
    """Circular-orbit states (N, 6), m and m/s, offset by dr decaying over the run."""
    n = np.sqrt(MU / r0 ** 3)
    a = n * t
    r = np.stack([r0 * np.cos(a), r0 * np.sin(a), 0 * a], axis=1) + np.outer(np.exp(-t / 200), dr)
    v = np.stack([-r0 * n * np.sin(a), r0 * n * np.cos(a), 0 * a], axis=1)
    return np.hstack([r, v])


def rendezvous_solution(name, obstacle=False, N=20, T=500.0):
    from apogen.harness.ocp.common import Solution

    t = np.linspace(0, T, N + 1)
    bodies = [_orbit(t, dr=(500, -500, 500)), _orbit(t)] + ([_orbit(t, dr=(-300, 400, 100))] if obstacle else [])
    u = 0.01 * np.outer(np.sin(np.linspace(0, 6, N)), np.ones(3))
    return Solution(name, "inertial", t, np.hstack(bodies), u, 6.6, "m/s", "Solve_Succeeded", 0.5, N)


def slew_solution(name, N=20, T=50.0):
    from apogen.harness.ocp.common import Solution

    t = np.linspace(0, T, N + 1)
    a = np.linspace(0, np.pi / 2, N + 1)
    x = np.column_stack([np.sin(a / 2), 0 * a, 0 * a, np.cos(a / 2), 0.01 + 0 * a, 0 * a, 0 * a])
    u = 0.1 * np.outer(np.sign(np.linspace(-1, 1, N)), np.ones(3))
    return Solution(name, "plant", t, x, u, 48.7, "s", "Solve_Succeeded", 0.5, N)


def ocp_problems(grids=(12,)):
    """(problems, records) as ``report ocp`` keeps them, each solved on ``grids`` (one grid: the
    --quick path)."""
    from apogen.harness.ocp.common import Problem, Refinement
    from apogen.harness.report.ocp import PROBLEMS

    problems, records = {}, {}
    for name in PROBLEMS:
        sol = (rendezvous_solution(name, obstacle=name == "rendezvous_obstacle") if name.startswith("rendezvous")
               else slew_solution(name))
        ref = [Refinement(N, sol.value * (1 + 1.0 / N), "Solve_Succeeded", 0.1, 1e-3) for N in grids]
        problems[name] = p = Problem(name, sol, 1.0, {"inertial": sol.value}, ref, {"position_m": 1e-3})
        records[name] = p.record()
    return problems, records


def track_result(kind="min_time", mode="trajectory", t_end=10.0, T=500.0, obstacle=False):
    """A ``tracking.TrackResult`` stand-in: a flight of t_end seconds along a plan of T seconds."""
    t, to = np.linspace(0, t_end, 101), np.linspace(0, T, 21)
    r = np.column_stack([500 - 5 * t, -500 + 5 * t, 500 - 5 * t])
    q = np.column_stack([0 * t, 0 * t, np.sin(t / 100), np.cos(t / 100)])
    ones = np.ones((t.size, 3))
    return NS(name=f"{kind}_{mode}", kind=kind, mode=mode, disturbed=False, ideal=True, dt=0.1, t=t,
              range_m=np.linalg.norm(r, axis=1), to_optimal_m=0.01 + 0 * t, att_target_deg=1 + 0 * t,
              att_optimal_deg=0.1 + 0 * t, r_lvlh=r, v_lvlh=0 * r, q=q, q_opt=q, force_cmd=ones, force_opt=ones,
              torque_cmd=0.01 * ones, torque_opt=0.01 * ones, wheel=0 * r, effort=0.01 * t,
              opt_t=to, opt_r_lvlh=np.column_stack([500 - to, -500 + to, 500 - to]), optimal_effort=6.6, wall=1.0,
              nfev=10, obs_r=(r + 150) if obstacle else None, obs_dist=(260 + 0 * t) if obstacle else None,
              opt_obs_lvlh=(np.column_stack([to, to, to]) + 150) if obstacle else None,
              text={"figure": "8-3"}, options={"knots": "nodes", "rate_error": False})


def flights(t_end=10.0):
    """``tracking.flights(quick=True)``: every kind and mode, undisturbed, 10 s of 500 s plans."""
    from apogen.harness.ocp.tracking import KINDS, MODES

    return {k: {m: {"undisturbed": track_result(k, m, t_end)} for m in MODES} for k in KINDS}


def obstacle_flight():
    opt = track_result("min_effort", "trajectory", t_end=500.0, obstacle=True)
    t = np.linspace(0, 600, 61)
    r = np.column_stack([500 - t, -500 + t, 500 - t])
    pf = NS(t=t, r=r, obs_r=r + 200, obs_dist=350 + 0 * t)
    return {"optimal": opt, "apf": pf, "aapf": pf}


def gap_result(n=3):
    """Gap rows of every method: few cases each (counts of 0 and 1), one unsettled run."""
    from apogen.harness.ocp.gap import METHODS

    rows = []
    for j, m in enumerate(METHODS):
        base = 1.0 if m == "optimal" else 1.2 + 0.4 * j
        rows += [{"method": m, "ratio": base * (1 + 0.1 * i), "settled": i < n - 1 or m != "apf"} for i in range(n)]
    return {"rows": rows}


def sim_result(name="apf", obstacle=False, K=400):
    """A ``SimResult`` stand-in whose attitude error reaches 0 (drawn at 1e-12 deg)."""
    t = np.linspace(0, 4000, K)
    r = np.outer(np.exp(-t / 800), [-750.0, 500.0, -750.0])
    att = np.abs(np.sin(t / 300)) * 1e-3
    att[-50:] = 0.0
    obs_r = np.column_stack([200 + 0 * t, 300 - 0.05 * t, 100 + 0 * t]) if obstacle else None
    return NS(name=name, t=t, r=r, v=np.gradient(r, t, axis=0), thrust_cmd=np.full((K, 3), 0.1), att_err=att,
              wheel=np.full((K, 3), 10.0), obs_r=obs_r, obs_dist=np.linalg.norm(r - obs_r, axis=1) if obstacle else None,
              final_range=float(np.linalg.norm(r[-1])), effort=12.3)


def campaign_histogram_data(n=50):
    rng = np.random.default_rng(1)
    one = {"apf_cost": rng.gamma(4, 2, n), "aapf_cost": rng.gamma(3, 1, n), "apf_settle": rng.normal(1300, 100, n),
           "aapf_settle": rng.normal(1200, 100, n)}
    return {"cwh": one, "saa": {k: v / 3 for k, v in one.items()}}


def plant_campaign_rows(n=12):
    """Rows of a plant campaign without an obstacle, a few samples (small counts)."""
    rng = np.random.default_rng(2)
    rows = {}
    for i in range(n):
        d = rng.normal(size=10)
        rows[i] = {"sample_id": i, "status": "ok", "success": True, "final_range_m": abs(1 + d[0]),
                   "effort_mps": 10 + d[1], "settle_time_s": 1000 + 50 * d[2], "closest_approach_m": abs(2 + d[3]),
                   "min_obstacle_distance_m": float("nan"), "mass": 100 + d[5], "jet_tilt_max": abs(d[6]) * 0.01,
                   "failed_jet": 0,
                   **{f"dr0_{a}": d[7] * (j + 1) for j, a in enumerate("xyz")},
                   **{f"dv0_{a}": d[8] * 0.01 for a in "xyz"},
                   **{f"nav_pos_bias_{a}": d[9] * 0.1 for a in "xyz"}}
    return rows


# -- the figures ----------------------------------------------------------------------------------
# one figure of every figure function (the files of one function differ in their data only)
def _clean(figs: dict):
    problems = {name: found for name, fig in figs.items() if (found := audit(fig))}
    assert not problems, "\n".join(f"{n}:\n  " + "\n  ".join(p) for n, p in problems.items())


def _tiny(*args, **kw):
    from apogen.harness.sim.figures import new_figure

    fig = new_figure((2, 2))
    fig.add_subplot().plot([0, 1])
    return fig


def test_lq_figures():
    from apogen.harness.report import lq

    _clean({lq.FIGURE_NAMES[0]: lq.figure(lq_result(), "pi"), lq.FIGURE_NAMES[-1]: lq.elliptic_figure(lq_elliptic())})


def test_the_elliptic_figure_says_why_its_control_reaches_1e8():
    """Figure 7-5's control spans 1e-24 to 1e8 m/s^2: the figure gives the peaks and the reason
    (the weights make the optimum nearly an impulse) and says no thrust bound applies."""
    from apogen.harness.report import lq

    t = lq_elliptic()
    t["weights"] = {"q": [1000.0] * 3 + [0.01] * 3, "r": [0.001] * 3}
    text = " ".join(x.get_text() for x in lq.elliptic_figure(t).texts)
    assert "3.5e+08 m/s^2 (k=1)" in text and "1.7e+04 m/s^2" in text, text
    assert "impulse" in text and "No thrust bound" in text and "R = 0.001" in text, text


def test_ocp_figures():
    """The chapter 4 figures; on one grid (--quick) there is no refinement to draw and no figure
    of it (it was an empty panel, with a matplotlib warning); on three grids it is drawn."""
    from apogen.harness.report import ocp_figures as F

    problems, records = ocp_problems()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert F.refinement_figure(records) is None
    _, refined = ocp_problems(grids=(10, 20, 40))
    fig = F.refinement_figure(refined)
    assert len(fig.axes[0].lines) == len(refined)
    _clean({F.REFINEMENT: fig,
            F.figure_name("rendezvous_min_time"): F.rendezvous_figure("rendezvous_min_time",
                                                                      problems["rendezvous_min_time"].solution),
            F.SNAPSHOTS: F.obstacle_snapshots(problems["rendezvous_obstacle"].solution),
            F.figure_name("slew_min_time"): F.slew_figure("slew_min_time", problems["slew_min_time"].solution)})


def test_ocp_figure_names_are_the_files_written(monkeypatch):
    """The names claimed before the work are those the figures get."""
    from apogen.harness.report import ocp_figures as F
    from apogen.harness.report import ocp_flight_figures as FF

    for mod, names in ((F, ("rendezvous_figure", "obstacle_snapshots", "slew_figure")),
                       (FF, ("flight_figure", "obstacle_figure"))):
        for n in names:
            monkeypatch.setattr(mod, n, _tiny)
    problems, records = ocp_problems()
    assert sorted(F.figures(problems, records)) == sorted(F.names(refinement=False))
    problems, records = ocp_problems(grids=(10, 20))
    monkeypatch.setattr(F, "refinement_figure", _tiny)
    assert sorted(F.figures(problems, records)) == sorted(F.names(refinement=True))
    assert sorted(FF.figures(flights(), None)) == sorted(FF.names(quick=True))


def test_ocp_flight_figures():
    """A 10 s flight of a 500 s plan: every panel spans the 10 s flown; and the obstacle flight."""
    from apogen.harness.report import ocp_flight_figures as F

    fig = F.flight_figure(track_result(t_end=10.0, T=500.0))
    assert fig.axes[2].get_xlim()[1] < 11.0
    _clean({F.flight_name("lq", "force", "undisturbed"): fig, F.OBSTACLE: F.obstacle_figure(obstacle_flight())})


def test_gap_histogram():
    from apogen.harness.ocp import gap

    _clean({"ocp_gap_histogram.png": gap.histogram(gap_result())})


def test_simulate_figures():
    from apogen.harness.sim import figures
    from apogen.harness.sim.result import output_names

    figs = figures.figures(sim_result("apf_obstacle", obstacle=True))
    assert list(figs) == [n for n in output_names("apf_obstacle", True) if n.endswith(".png")]
    _clean(figs)


def test_campaign_figures(tmp_path):
    """The section 8.1 histograms (without APF costs: a "no data" panel) and the plant
    campaign's figures, without an obstacle."""
    from apogen.harness.campaign import plant_campaign, runner

    data = campaign_histogram_data()["cwh"]
    del data["apf_cost"]
    with Audit() as a:
        runner.histograms(data, tmp_path / "fig8_2.png", title="campaign")
        with OwnedFolder(tmp_path / "campaign") as folder:
            plant_campaign.figures(plant_campaign_rows(), folder, "apf campaign", obstacle=False)
    assert sorted(a.names) == sorted(["fig8_2.png", *plant_campaign.FIGURES])
    assert not a.problems, a.report()


def test_reports_cite_the_dissertation_and_what_the_project_ships():
    """No text of the harness (reports, figures, notes) cites a specification or a "seed" the
    project does not ship: the dissertation, by section or table, and docs/departures.md."""
    import re

    from apogen.harness.report import lq

    pattern = re.compile(r"\bSPEC\b|\bseed's\b|\(seed \d|\bthe seed (?:prints|gives|value)")
    root = Path(lq.__file__).resolve().parents[1]
    found = [f"{p.relative_to(root)}:{i}: {line.strip()}" for p in sorted(root.rglob("*.py"))
             for i, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1) if pattern.search(line)]
    assert not found, "\n".join(found)
    text = lq.format_report(lq_result()) + lq.format_elliptic({**lq_elliptic(), "rows": []})
    assert "seed" not in text.lower() and "dissertation" in text and "docs/departures.md A4" in text


# -- the report commands' outputs -------------------------------------------------------------------
def _args(**kw):
    base = dict(gen=None, json=None, plots=None, samples=4, workers=1, seed=2011, quiet=True, quick=True,
                gap_samples=2)
    return argparse.Namespace(**{**base, **kw})


def _no_work(monkeypatch):
    """Make the reports' first piece of work fail the test."""
    from apogen.harness.report import guidance, lq, ocp

    def work(*a, **k):
        raise AssertionError("the work started")

    monkeypatch.setattr(lq, "Library", work)
    monkeypatch.setattr(guidance, "build", work)
    monkeypatch.setattr(ocp, "build", work)
    return {"lq": lq, "guidance": guidance, "ocp": ocp}


FIRST_FIGURE = {"lq": "figure_7_1_pi.png", "guidance": "fig5_2_cwh_apf.png", "ocp": "ocp_gap_histogram.png"}


@pytest.mark.parametrize("what", list(FIRST_FIGURE))
def test_a_users_figure_is_refused_before_any_work(what, tmp_path, monkeypatch):
    mods = _no_work(monkeypatch)
    plots = tmp_path / "plots"
    plots.mkdir()
    mine = plots / FIRST_FIGURE[what]
    mine.write_bytes(b"the user's own figure")
    with pytest.raises(OutputError, match=FIRST_FIGURE[what]):
        mods[what].main(_args(plots=str(plots)))
    assert mine.read_bytes() == b"the user's own figure"
    assert sorted(p.name for p in plots.iterdir()) == [FIRST_FIGURE[what]]


@pytest.mark.parametrize("what", list(FIRST_FIGURE))
def test_outputs_that_cannot_be_written_are_refused_before_any_work(what, tmp_path, monkeypatch):
    """--json naming a folder or a file in a missing folder, --plots inside a file: refused, and
    nothing is made."""
    mods = _no_work(monkeypatch)
    (tmp_path / "a_file").write_text("x")
    for kw in ({"json": str(tmp_path)}, {"json": str(tmp_path / "missing" / "r.json")},
               {"plots": str(tmp_path / "a_file" / "plots")}):
        with pytest.raises(OutputError):
            mods[what].main(_args(**kw))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]


@pytest.mark.parametrize("what", list(FIRST_FIGURE))
def test_a_plots_folder_that_cannot_be_written_is_refused_before_any_work(what, monkeypatch):
    """(/proc refuses a new folder whoever asks, root included.)"""
    mods = _no_work(monkeypatch)
    with pytest.raises(OutputError, match="not writable"):
        mods[what].main(_args(plots="/proc/apogen-plots"))


def test_report_lq_writes_its_figures_and_json_as_apogen_files(tmp_path, monkeypatch):
    """The figures go through the folder's record (SHA-256 of each), with the umask's modes;
    a second run replaces its own files; a figure the user changed since stops the next run
    before any work, naming it."""
    from apogen.harness.report import lq

    calls = []
    monkeypatch.setattr(lq, "Library", lambda path: calls.append(path))
    monkeypatch.setattr(lq, "figure", _tiny)
    monkeypatch.setattr(lq, "elliptic_figure", _tiny)
    monkeypatch.setattr(lq, "run", lambda lib, log=None: lq_result())
    monkeypatch.setattr(lq, "elliptic_table", lambda lib: {**lq_elliptic(), "rows": []})
    monkeypatch.setattr(lq, "format_report", lambda res: "")
    plots, js = tmp_path / "plots", tmp_path / "lq.json"
    monkeypatch.setattr(lq, "to_json", lambda res: {"two_dof": {}})
    old = os.umask(0o027)
    try:
        assert lq.main(_args(plots=str(plots), json=str(js), gen=str(GENERATED))) == 0
    finally:
        os.umask(old)
    record = json.loads((plots / ".apogen-record.json").read_text())["files"]
    assert sorted(record) == sorted(lq.FIGURE_NAMES)
    for name in lq.FIGURE_NAMES:
        p = plots / name
        assert record[name] == hashlib.sha256(p.read_bytes()).hexdigest()
        assert stat.S_IMODE(p.stat().st_mode) == 0o640, name
    assert stat.S_IMODE(js.stat().st_mode) == 0o640 and "elliptic_final_approach" in json.loads(js.read_text())
    first = (plots / lq.FIGURE_NAMES[0]).stat().st_mtime_ns
    time.sleep(0.01)
    assert lq.main(_args(plots=str(plots), gen=str(GENERATED))) == 0
    assert (plots / lq.FIGURE_NAMES[0]).stat().st_mtime_ns != first and len(calls) == 2
    (plots / lq.FIGURE_NAMES[2]).write_bytes(b"edited")
    with pytest.raises(OutputError, match=lq.FIGURE_NAMES[2]):
        lq.main(_args(plots=str(plots), gen=str(GENERATED)))
    assert len(calls) == 2 and (plots / lq.FIGURE_NAMES[2]).read_bytes() == b"edited"


@pytest.mark.parametrize("what", list(FIRST_FIGURE))
def test_the_command_line_refuses_a_users_figure_in_one_line(what, tmp_path):
    plots = tmp_path / "plots"
    plots.mkdir()
    (plots / FIRST_FIGURE[what]).write_bytes(b"mine")
    t0 = time.perf_counter()
    res = run_cli("report", what, "--plots", str(plots), "--quick" if what == "ocp" else "--quiet")
    assert res.returncode == 2 and res.stderr.count("\n") == 1, res.stderr
    assert res.stderr.startswith("apogen: ") and FIRST_FIGURE[what] in res.stderr, res.stderr
    assert time.perf_counter() - t0 < 30 and (plots / FIRST_FIGURE[what]).read_bytes() == b"mine"


# -- the figures of real runs (slow) --------------------------------------------------------------
@pytest.mark.slow
def test_report_lq_figures_of_the_generated_c(tmp_path, capsys):
    from apogen.cli import main
    from apogen.harness.report import lq

    with Audit() as a:
        assert main(["report", "lq", "--gen", str(GENERATED), "--plots", str(tmp_path / "plots")]) == 0
    assert sorted(a.names) == sorted(lq.FIGURE_NAMES)
    assert not a.problems, a.report()
    assert "Table 7-8" in capsys.readouterr().out


@pytest.mark.slow
def test_simulated_flight_figures(tmp_path):
    from apogen.cli import main

    with Audit() as a:
        assert main(["simulate", "apf_obstacle", "--t-end", "600", "--out", str(tmp_path / "sim")]) == 0
    assert len(a.names) == 4 and not a.problems, a.report()
