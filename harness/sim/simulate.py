"""``apogen simulate``: flies the chosen scenarios (or all) in the plant with the project's
configuration (``apogen.toml`` in the working folder, or ``--config``; ``scenarios.with_project``),
writes each run's histories and figures into ``--out`` (an ``apogen.output.OwnedFolder``: only
files apogen wrote there are replaced), prints a table of its figures of merit next to what the
dissertation says with the configuration it flew, and optionally writes the JSON summaries.
Every setting and output path is checked before anything is generated or flown.
"""
from __future__ import annotations

import sys

from apogen.errors import UsageError
from apogen.harness.sim.environment import PlantConfig
from apogen.harness.sim.result import SimResult, maneuvers, output_names
from apogen.harness.sim.runner import run
from apogen.harness.sim.scenarios import (SCENARIOS, check_span, configured, describe, precision_note, with_period,
                                          with_project)


def _fmt(x, unit="", spec=".3g"):
    if x is None:
        return "-"
    return f"{x:{spec}}{unit}"


def table(res: SimResult) -> str:
    d = res.dissertation
    rows = [
        ("final range", _fmt(res.final_range, " m"), d.get("final_range", "-")),
        ("min obstacle distance", _fmt(res.min_obstacle_distance, " m"), d.get("min_obstacle_distance", "-")),
        ("effort (delta-v, 1-norm)", _fmt(res.effort, " m/s"), d.get("effort", "- (not given)")),
        (f"settling time (|r| <= {res.settle_radius:g} m)", _fmt(res.settle_time, " s", "g"),
         d.get("settle_time", "- (not given)")),
    ]
    if res.kind in ("apf", "aapf"):
        m = maneuvers(res)
        shown = ", ".join(f"{x:g}" for x in m[:8]) + (", ..." if len(m) > 8 else "")
        rows.append(("maneuvers start (s)", f"{len(m)}: {shown}", d.get("impulses", "-")))
    if "other" in d:
        rows.append(("other", "", d["other"]))
    w0 = max(len(r[0]) for r in rows)
    w1 = max(max(len(r[1]) for r in rows), len("this plant"))
    head = (f"{res.name} ({'ideal' if res.ideal else 'modelled'} actuators, "
            f"{'all disturbances' if res.disturbed else 'two-body gravity only'}, {res.plant} plant, t_end {res.t[-1]:g} s, "
            f"wall {res.wall:.1f} s, guidance statuses {res.statuses}"
            + (f", hand-over at {res.handover_time:g} s" if res.handover_time is not None else "") + ")")
    lines = [head, f"  {'quantity':<{w0}}  {'this plant':<{w1}}  dissertation (section 8.2 text)"]
    lines += [f"  {a:<{w0}}  {b:<{w1}}  {c}" for a, b, c in rows]
    return "\n".join(lines)


def main(args) -> int:
    """``apogen simulate``: args.scenario (a SCENARIOS key or "all"), args.out, args.quiet,
    args.ideal, args.undisturbed, args.t_end and args.dt (None: the scenario's), args.plant ("fast",
    the default, or "reference"), args.json (a file for the summaries), args.config (None:
    apogen.toml in the working folder, else the built-in defaults)."""
    import json

    from apogen import project
    from apogen.output import OwnedFolder, check_file_target, write_file
    from apogen.progress import Progress

    name = getattr(args, "scenario", "all")
    names = list(SCENARIOS) if name == "all" else [name]
    for nm in names:
        if nm not in SCENARIOS:
            raise UsageError(f"unknown scenario {nm!r}; one of {', '.join(SCENARIOS)} or all")
    pc = configured(project.load(getattr(args, "config", None)))
    dt, t_end = getattr(args, "dt", None), getattr(args, "t_end", None)
    scenarios = []
    for nm in names:
        sc = with_project(SCENARIOS[nm] if dt is None else with_period(SCENARIOS[nm], dt), pc)
        check_span(sc, dt, t_end, ("--dt", "--t-end"))
        scenarios.append(sc)
    js = check_file_target(args.json, "--json") if getattr(args, "json", None) else None
    quiet = getattr(args, "quiet", False)
    cfg = PlantConfig.undisturbed() if getattr(args, "undisturbed", False) else None
    progress = Progress(quiet=quiet)
    if precision_note(pc):
        progress.log(precision_note(pc))
    summaries = []
    with OwnedFolder(getattr(args, "out", None) or "sim_out", what="simulate") as folder, progress:
        folder.claim([n for sc in scenarios for n in output_names(sc.name, sc.obstacle_r is not None)])
        for sc in scenarios:
            res = run(sc, progress=progress, ideal=bool(getattr(args, "ideal", False)), t_end=t_end, cfg=cfg,
                      plant=getattr(args, "plant", "fast"))
            files = res.write(folder)
            print(table(res))
            print(f"  {describe(res.configuration)}")
            print(f"  wrote {', '.join(str(f) for f in files)}")
            sys.stdout.flush()
            summaries.append(res.summary())
    if js is not None:
        write_file(js, json.dumps(summaries, indent=1) + "\n")
    return 0
