"""``apogen report ocp`` end to end on its quick path: the JSON record has the members the
report promises, every problem solved, and the figures are written, each passing the checks of
figure_audit (no empty panel, nothing clipped, ...)."""
import json

import pytest

from figure_audit import Audit

PROBLEMS = ("rendezvous_min_time", "rendezvous_min_effort", "rendezvous_lq", "rendezvous_obstacle",
            "slew_min_time", "slew_min_effort", "slew_lq")
RECORD = ("value", "units", "dissertation", "variants", "N", "solver_status", "solve_s", "miss")
GAP_ROW = ("case", "method", "effort", "time", "optimal_effort", "optimal_time", "plan_cost_s")


@pytest.mark.slow
def test_report_ocp_quick_writes_the_record_and_the_figures(tmp_path, capsys):
    from apogen.cli import main
    from apogen.harness.report.ocp import figure_names

    out, plots = tmp_path / "ocp.json", tmp_path / "plots"
    with Audit() as audit:
        assert main(["report", "ocp", "--quick", "--json", str(out), "--plots", str(plots), "--quiet"]) == 0
    stdout = capsys.readouterr().out
    assert not audit.problems, audit.report()
    assert sorted(audit.names) == sorted(figure_names(quick=True))
    doc = json.loads(out.read_text())
    for name in PROBLEMS:
        rec = doc["problems"][name]
        assert all(k in rec for k in RECORD), (name, sorted(rec))
        assert rec["solver_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level"), (name, rec["solver_status"])
        assert rec["value"] is not None and rec["value"] > 0, (name, rec["value"])
    assert doc["problems"]["rendezvous_obstacle"]["clearance_m"] is not None
    assert doc["problems"]["rendezvous_min_time"]["dissertation"] == 49.86
    assert doc["gap"] and all(all(k in row for k in GAP_ROW) for row in doc["gap"])
    assert {"optimal", "apf"} <= {row["method"] for row in doc["gap"]}
    pngs = sorted(p.name for p in plots.glob("*.png"))
    assert pngs == sorted(audit.names) and "ocp_grid_refinement.png" not in pngs, pngs
    assert "dissertation" in stdout and "rendezvous_min_time" in stdout
