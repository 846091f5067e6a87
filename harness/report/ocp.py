"""``apogen report ocp``: the chapter 4 optimal-control baselines, their chapter 8 flights in the
high-fidelity plant, and the optimality gap of every fast method.

Four parts, each printed next to the dissertation's values:

1. the seven problems of sections 4.3 and 4.4 (``apogen.harness.ocp.rendezvous``,
   ``apogen.harness.ocp.slew``): value, the reading it uses and the other readings, the grid it
   converged on, IPOPT's status and time, and the terminal miss of the control re-propagated with
   DOP853; the grid-refinement rows of each; the Table 4-1 rendezvous on the CWH model beside the
   two-body one (``apogen.harness.ocp.cwh``);
2. the solutions flown in the plant (``apogen.harness.ocp.tracking``): trajectory tracking and force
   tracking, with and without disturbances (sections 8.2.1 to 8.2.4), and the constrained path of
   8.2.7 beside the APF and AAPF obstacle runs;
3. the optimality-gap table (``apogen.harness.ocp.gap``): effort and time of the two-burn TPBVP,
   APF, AAPF (both readings of T) and LQ law against the optimum over the same time, and each
   method's cost to plan;
4. notes.

``--quick`` solves on coarse grids, flies short runs with ideal actuators and takes a handful of
gap cases (for tests: seconds, not minutes). ``--json FILE`` writes the record (``problems.NAME``,
``gap`` rows, ...), ``--plots DIR`` the figures.
"""
from __future__ import annotations

import contextlib
import json
import os
import sys
import time

from apogen.harness.report.guidance import jsonable
from apogen.harness.report.guidance_tables import _g, _table

PROBLEMS = ("rendezvous_min_time", "rendezvous_min_effort", "rendezvous_lq", "rendezvous_obstacle",
            "slew_min_time", "slew_min_effort", "slew_lq")


def build(quick: bool = False, progress: bool = True, samples: int = 100, flights: bool = True,
          gen: str | None = None) -> dict:
    """Solve, fly and compare; returns the report (JSON-able but for the "_" members, which keep
    the solutions and histories for the figures). ``gen``: the generated folder whose C the gap
    table flies (None: the default generation)."""
    from apogen.progress import Progress
    from apogen.harness.ocp import cwh, gap, rendezvous, slew, tracking

    pr = Progress(quiet=not progress)
    t0 = time.perf_counter()
    report: dict = {"quick": bool(quick)}
    problems: dict = {}
    with pr:
        for label, mod in (("rendezvous (section 4.3)", rendezvous), ("slews (section 4.4)", slew)):
            with pr.task(label):
                problems.update(mod.problems(quick=quick, progress=pr.log))
        with pr.task("Table 4-1 rendezvous on the CWH model"):
            report["cwh_comparison"] = cwh.table_4_1_cwh(quick=quick)
        report["problems"] = {name: problems[name].record() for name in PROBLEMS}
        report["_problems"] = problems
        if flights:
            sols = {name: p.solution for name, p in problems.items()}
            with pr.task("flights in the plant (sections 8.2.1 to 8.2.4)"):
                report["_flights"] = tracking.flights(sols, quick=quick, progress=pr.log)
            report["tracking"] = _summaries(report["_flights"])
            if not quick:
                with pr.task("obstacle flights (section 8.2.7)"):
                    report["_obstacle_flight"] = tracking.obstacle_flight(problems["rendezvous_obstacle"].solution,
                                                                          progress=pr.log)
                report["obstacle_flight"] = _summaries(report["_obstacle_flight"])
        with pr.task("optimality gap"):
            g = gap.gap(quick=quick, n_samples=samples, progress=pr.log, gen=gen)
        report["gap"] = g["rows"]
        report["gap_summary"] = g["summary"]
        report["gap_notes"] = g.get("notes", [])
        report["_gap"] = g
    report["wall_s"] = time.perf_counter() - t0
    return report


def _summaries(runs):
    """The JSON-able part of flight results (``.summary()`` where there is one)."""
    if isinstance(runs, dict):
        return {str(k): _summaries(v) for k, v in runs.items() if not str(k).startswith("_")}
    if hasattr(runs, "summary"):
        return runs.summary()
    return runs


# -- printing --------------------------------------------------------------------------------
def format_problems(report) -> str:
    rows = []
    for name in PROBLEMS:
        p = report["problems"][name]
        miss = ", ".join(f"{k} {_g(v, '.2g')}" for k, v in list(p["miss"].items())[:2])
        rows.append([name, _g(p["value"], ".5g"), p["units"], _g(p["dissertation"]), p["reading"], str(p["N"]),
                     _g(p["solve_s"], ".3g"), p["solver_status"], miss])
    out = [_table(["problem", "ours", "units", "dissertation", "reading", "N", "IPOPT s", "status",
                   "re-propagated miss"], rows, "Chapter 4: optimal-control baselines (CasADi Opti + IPOPT)",
                  left=(0, 2, 4, 7, 8))]
    rows = []
    for name in PROBLEMS:
        p = report["problems"][name]
        for reading, v in p["variants"].items():
            rows.append([name, reading, _g(v, ".5g"), p["units"], _g(p["dissertation"])])
    out.append(_table(["problem", "reading", "value", "units", "dissertation"], rows,
                      "Readings the text leaves open (each solved)", left=(0, 1, 3)))
    rows = []
    for name in PROBLEMS:
        for r in report["problems"][name]["refinement"]:
            rows.append([name, str(r["N"]), _g(r["value"], ".7g"), r["status"], _g(r["solve_s"], ".3g"),
                         _g(r["miss"], ".2g")])
    out.append(_table(["problem", "N", "value", "status", "IPOPT s", "miss"], rows, "Grid refinement",
                      left=(0, 3)))
    if report.get("cwh_comparison"):
        out.append(format_cwh(report))
    ob = report["problems"]["rendezvous_obstacle"]
    ms = ob.get("multistart") or {}
    out.append(f"Obstacle problem: clearance {_g(ob.get('clearance_m'), '.5g')} m on the DOP853 flight of the control "
               f"(every 0.1 s); multistart on N = {ms.get('N', '-')}: {ms.get('converged', '-')} of "
               f"{ms.get('starts', '-')} starts converged, best {_g(ms.get('min'), '.6g')}, median "
               f"{_g(ms.get('median'), '.6g')}, worst {_g(ms.get('max'), '.6g')} m/s.")
    notes = [f"{name}: {report['problems'][name]['notes']}" for name in PROBLEMS if report["problems"][name]["notes"]]
    if notes:
        out.append("\n".join(["Notes on the problems:"] + [f"  {n}" for n in notes]))
    return "\n\n".join(out)


def format_cwh(report) -> str:
    """The Table 4-1 rendezvous on the CWH model (its LVLH state computed from the table, and the
    text's stated one) beside the two-body values."""
    c, pr = report["cwh_comparison"], report["problems"]
    tv = c.get("text_state_variant", {})
    x0 = ", ".join(f"{v:.4g}" for v in c["x0_lvlh"])
    rows = [["minimum time (s)", _g(pr["rendezvous_min_time"]["variants"].get("inertial"), ".5g"),
             _g(pr["rendezvous_min_time"]["variants"].get("lvlh"), ".5g"), _g(c["min_time"]["value"], ".5g"),
             _g(tv.get("min_time_s"), ".5g"), _g(pr["rendezvous_min_time"]["dissertation"])],
            ["minimum effort, 500 s (m/s)", _g(pr["rendezvous_min_effort"]["variants"].get("inertial"), ".5g"),
             _g(pr["rendezvous_min_effort"]["variants"].get("lvlh"), ".5g"), _g(c["min_effort_500s"]["value"], ".5g"),
             _g(tv.get("min_effort_500s_m_s"), ".5g"), _g(pr["rendezvous_min_effort"]["dissertation"])]]
    return _table(["Table 4-1 rendezvous", "two-body, inertial bound", "two-body, LVLH bound", "CWH (LVLH bound)",
                   "CWH from the text's [500 -500 500] m", "dissertation"], rows,
                  f"The Table 4-1 rendezvous on the CWH model (x0 in LVLH from the table: [{x0}] m, m/s; "
                  f"n = {c['n_rad_s']:.6g} rad/s)")


def _text(d, *keys):
    v = [str(d[k]) for k in keys if k in d]
    return "; ".join(v) if v else "-"


def format_tracking(report) -> str:
    """One row per flight: ours beside the text's (``tracking.TEXT``)."""
    tr = report.get("tracking")
    if not tr:
        return ""
    rows = []
    runs = [(f"{kind} {mode} {dist}", r) for kind in ("min_time", "min_effort", "lq") if kind in tr
            for mode in ("trajectory", "force") for dist in ("disturbed", "undisturbed")
            if dist in tr[kind].get(mode, {}) for r in [tr[kind][mode][dist]]]
    runs += [(f"variant {k}", r) for k, r in tr.get("variants", {}).items()]
    for label, r in runs:
        d = r.get("dissertation") or {}
        rows.append([label, d.get("figure", "-"), _g(r["to_target_final_m"], ".3g"), _text(d, "to_target_final_m"),
                     f"{_g(r['to_optimal_final_m'], '.3g')} / {_g(r['to_optimal_max_m'], '.3g')}",
                     _text(d, "to_optimal_final_m", "to_optimal_max_m"),
                     f"{_g(r['attitude_to_optimal_final_deg'], '.2g')} / {_g(r['attitude_to_optimal_max_deg'], '.3g')}",
                     _text(d, "attitude_final_deg", "attitude_to_optimal_max_deg", "attitude"),
                     f"{_g(r['effort_m_s'], '.4g')} ({_g(r['optimal_effort_m_s'], '.4g')})", _g(r["wall_s"], ".3g")])
    out = [_table(["flight", "fig.", "to target (m)", "text", "to optimal final / max (m)", "text",
                   "attitude to optimal final / max (deg)", "text", "effort (plan) m/s", "wall s"], rows,
                  "The optimal plans flown in the plant (sections 8.2.1 to 8.2.4; mode: trajectory = PID + eigenaxis "
                  "tracking, force = PCHIP feed-forward)", left=(0, 1, 3, 5, 7))]
    ob = report.get("obstacle_flight", {}).get("comparison")
    if ob:
        rows = [[k, _g(v.get("t_end_s"), ".4g"), _g(v.get("final_range_m"), ".4g"),
                 _g(v.get("range_at_500_s_m", v.get("final_range_m") if v.get("t_end_s") == 500 else None), ".4g"),
                 _g(v.get("min_obstacle_distance_m"), ".4g"), _g(v.get("effort_m_s"), ".4g"), _g(v.get("wall_s"), ".3g")]
                for k, v in ob.items()]
        out.append(_table(["run", "duration s", "final range m", "range at 500 s m", "least obstacle distance m",
                           "effort m/s", "wall s"], rows,
                          "Section 8.2.7 in the plant: the constrained minimum-effort path (trajectory tracking) beside "
                          "the APF and AAPF obstacle runs (text: no collision; path constraint 100 m)"))
    return "\n\n".join(out)


GAP_COLUMNS = (("n", "cases", "d"), ("median_effort_ratio", "median effort/opt", ".3g"),
               ("worst_effort_ratio", "worst", ".3g"), ("median_effort_ratio_richardson", "median (N->inf)", ".3g"),
               ("median_time_ratio", "median time/T*", ".3g"), ("worst_time_ratio", "worst", ".3g"),
               ("n_beats_optimum", "beats opt.", "d"), ("n_beats_optimum_richardson", "(N->inf)", "d"),
               ("unsettled", "unsettled", "d"), ("n_at_rest", "at rest", "d"),
               ("median_effort_ratio_at_rest", "at rest: median effort/opt", ".3g"),
               ("worst_effort_ratio_at_rest", "worst", ".3g"), ("median_time_ratio_at_rest", "time/T*", ".3g"),
               ("n_beats_optimum_at_rest", "beats opt.", "d"), ("median_plan_cost_s", "plan s", ".3g"),
               ("median_optimal_solve_s", "IPOPT s", ".3g"))


def format_gap(report) -> str:
    rows = [[method] + [_g(s.get(k), spec) for k, _, spec in GAP_COLUMNS]
            for method, s in report["gap_summary"].items() if isinstance(s, dict)]
    out = [_table(["method"] + [h for _, h, _ in GAP_COLUMNS], rows,
                  "Optimality gap: each method's effort over the bounded optimum's over the same time "
                  "(the dissertation gives none)")]
    if report.get("gap_notes"):
        out.append("\n".join(["Notes on the gap:"] + [f"  {n}" for n in report["gap_notes"]]))
    return "\n\n".join(out)


def format_report(report) -> str:
    parts = [format_problems(report), format_tracking(report), format_gap(report)]
    return "\n\n".join(p for p in parts if p) + "\n"


# -- entry point -----------------------------------------------------------------------------
GAP_HISTOGRAM = "ocp_gap_histogram.png"


def figure_names(quick: bool, folder=None) -> list[str]:
    """The files ``write_plots`` makes, known before the work; with ``folder``, also the variant
    flights' figures already in it (whose names the flights decide)."""
    from apogen.harness.report import ocp_figures, ocp_flight_figures

    names = ocp_figures.names(refinement=not quick) + ocp_flight_figures.names(quick) + [GAP_HISTOGRAM]
    if folder is not None and not quick:
        names += sorted(p.name for p in folder.root.glob(ocp_flight_figures.VARIANT_PATTERN))
    return names


def write_plots(report, folder) -> list[str]:
    """The figures into ``folder`` (an ``apogen.output.OwnedFolder``); their paths."""
    from apogen.harness.report import ocp_figures, ocp_flight_figures
    from apogen.harness.ocp import gap

    files = ocp_figures.write(report["_problems"], report["problems"], folder)
    if report.get("_flights"):
        files += ocp_flight_figures.write(report["_flights"], report.get("_obstacle_flight"), folder)
    files.append(folder.savefig(gap.histogram(report["_gap"]), GAP_HISTOGRAM, dpi=110))
    return [str(f) for f in files]


def main(args) -> int:
    from apogen.harness.report import generated, ocp_figures
    from apogen.output import OwnedFolder, check_file_target, write_file

    quiet = bool(getattr(args, "quiet", False))
    quick = bool(getattr(args, "quick", False))
    json_path = check_file_target(args.json, "--json") if getattr(args, "json", None) else None
    plots = OwnedFolder(args.plots, what="report ocp") if getattr(args, "plots", None) else contextlib.nullcontext()
    with plots as folder:
        if folder is not None:
            folder.claim(figure_names(quick, folder))
        report = build(quick=quick, progress=not quiet, samples=int(getattr(args, "gap_samples", 100) or 100),
                       gen=generated(args))
        print(format_report(report), end="")
        if json_path is not None:
            write_file(json_path, json.dumps(jsonable(report), indent=2) + "\n")
            if not quiet:
                print(f"wrote {json_path}", file=sys.stderr)
        if folder is not None:
            files = write_plots(report, folder)
            for f in files if not quiet else ():
                print(f"wrote {f}", file=sys.stderr)
            if not quiet and ocp_figures.REFINEMENT not in {os.path.basename(f) for f in files}:
                print("no grid-refinement figure: every problem was solved on one grid"
                      + (" (--quick)" if quick else ""), file=sys.stderr)
    return 0
