"""``apogen report ocp`` end to end on its quick path: the JSON record has the members the
report promises, every problem solved, and the figures are written."""
import json

import pytest

from conftest import run_cli

PROBLEMS = ("rendezvous_min_time", "rendezvous_min_effort", "rendezvous_lq", "rendezvous_obstacle",
            "slew_min_time", "slew_min_effort", "slew_lq")
RECORD = ("value", "units", "seed", "variants", "N", "solver_status", "solve_s", "miss")
GAP_ROW = ("case", "method", "effort", "time", "optimal_effort", "optimal_time", "plan_cost_s")


@pytest.mark.slow
def test_report_ocp_quick_writes_the_record_and_the_figures(tmp_path):
    out, plots = tmp_path / "ocp.json", tmp_path / "plots"
    res = run_cli("report", "ocp", "--quick", "--json", str(out), "--plots", str(plots), "--quiet")
    assert res.returncode == 0, res.stderr[-3000:]
    doc = json.loads(out.read_text())
    for name in PROBLEMS:
        rec = doc["problems"][name]
        assert all(k in rec for k in RECORD), (name, sorted(rec))
        assert rec["solver_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level"), (name, rec["solver_status"])
        assert rec["value"] is not None and rec["value"] > 0, (name, rec["value"])
    assert doc["problems"]["rendezvous_obstacle"]["clearance_m"] is not None
    assert doc["problems"]["rendezvous_min_time"]["seed"] == 49.86
    assert doc["gap"] and all(all(k in row for k in GAP_ROW) for row in doc["gap"])
    assert {"optimal", "apf"} <= {row["method"] for row in doc["gap"]}
    pngs = sorted(p.name for p in plots.glob("*.png"))
    assert any(n.startswith("fig4_2") for n in pngs) and "ocp_gap_histogram.png" in pngs, pngs
    assert "dissertation" in res.stdout and "rendezvous_min_time" in res.stdout
