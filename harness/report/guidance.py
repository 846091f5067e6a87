"""``apogen report guidance``: dissertation chapters 5, 6 and 8.1 reproduced from the generated C.

Three parts, each printed as a plain-text table with the dissertation's value next to ours:

1. the four examples (Tables 5-1, 5-2, 6-1, 6-2) at the default control period
   (``campaign.DEFAULT_DT``), the AAPF rows also under the time-to-go reading of T;
2. the effect of the control period (not given in the dissertation) on those examples;
3. the Monte Carlo campaigns of section 8.1 (Tables 8-1, 8-2): CWH and SAA, each with APF,
   AAPF with a fixed T and AAPF with T - t, all on the same seeded samples.

Notes under the tables are assembled from the measured numbers. ``build`` does the work and
returns a dict (JSON-able apart from the ``_raw`` entry, which keeps the histories for the
figures); ``main`` prints, writes ``--json`` and ``--plots``. The runs and their statistics are in
``guidance_runs``, the notes and tables in ``guidance_tables``, the figures in ``guidance_figures``.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import time

import numpy as np

from apogen.harness.campaign import runner as C
from apogen.harness.report.guidance_figures import FIGURE_NAMES, write_plots
from apogen.harness.report.guidance_runs import (FLOOR_FRACTION, IMPULSE_TOL, KEY, LABEL, MAX_DIAG, MODELS, N_CWH,
                                                 OMEGA_T_EX, READINGS, SWEEP_DT, T_AAPF, T_MAX_EXAMPLE, THETA0,
                                                 ExampleRun, UnsettledDiag, _paired, campaign_stats, example_row,
                                                 law_factory)
from apogen.harness.report.guidance_tables import format_report, notes
from apogen.harness.sim.closed_loop import SETTLE_RADIUS


# -- helpers ---------------------------------------------------------------------------------
def _f(v) -> float | None:
    """float, or None for None / NaN / inf."""
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def jsonable(obj):
    """Plain JSON types: numpy to lists / floats, NaN and inf to None; keys starting "_" dropped."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return _f(obj)
    return obj


def to_json(report: dict) -> str:
    return json.dumps(jsonable(report), indent=1, allow_nan=False) + "\n"


def _generated_config(gen: str | None) -> dict:
    """The configuration the generated folder was made with (its manifest), else Config()."""
    from apogen.harness.build.library import generated_dir

    path = generated_dir(gen) / "manifest.json"
    try:
        cfg = json.loads(path.read_text())["configuration"]
        return {"source": str(path), "guidance": cfg["guidance"], "saa_inertia": cfg["saa"]["inertia"]}
    except (OSError, KeyError, ValueError):
        import dataclasses

        from apogen.config import Config

        c = Config()
        return {"source": "apogen.config.Config()",
                "guidance": {m: dataclasses.asdict(g) for m, g in c.guidance.items()},
                "saa_inertia": [list(r) for r in c.saa.inertia]}


# -- build -----------------------------------------------------------------------------------
def build(samples: int = 1000, workers: int | None = None, seed: int = 2011, progress: bool = True,
          *, gen: str | None = None, log=None) -> dict:
    """Run everything; return the report dict (``to_json`` drops the ``_raw`` histories)."""
    t_all = time.perf_counter()
    say = log or (lambda m: None)
    gc = _generated_config(gen)
    gcfg, J = gc["guidance"], np.asarray(gc["saa_inertia"], float)
    factory = law_factory(gen)
    runner = ExampleRun(factory, J=J, k_gain={m: float(gcfg[m]["k"]) for m in MODELS})
    walls: dict[str, float] = {}
    report: dict = {
        "seed": int(seed), "samples": int(samples), "workers": workers or os.cpu_count() or 1,
        "configuration": {
            "generated": gc["source"], "guidance": gcfg, "saa_inertia": J.tolist(),
            "dt": dict(C.DEFAULT_DT), "t_max_examples": T_MAX_EXAMPLE, "t_max_campaign": dict(C.DEFAULT_T_MAX),
            "sweep_dt": SWEEP_DT, "settle_radius": dict(SETTLE_RADIUS), "hit_radius": 10.0,
            "time_to_go_floor_fraction": FLOOR_FRACTION,
            "t_floor": {m: FLOOR_FRACTION * T_AAPF[m] for m in MODELS},
            "table_8": C.TABLE_8, "example_n": N_CWH, "example_omega_t": OMEGA_T_EX,
            "example_T": T_AAPF, "example_theta0": THETA0,
            "sampling": {"cwh_r_std": C.CWH_R_STD, "cwh_v_std": C.CWH_V_STD, "saa_alpha_std": C.SAA_ALPHA_STD,
                         "saa_rate_std": C.SAA_RATE_STD, "saa_omega_std": C.SAA_OMEGA_STD},
            "impulse_tol": IMPULSE_TOL,
        },
    }
    raw: dict = {"examples": {}}
    with C.local_executor(workers) as ex:
        # 1. examples (full run length: the figures show the whole run)
        t0 = time.perf_counter()
        say("examples ...")
        ex_items = [(m, meth, hz, C.DEFAULT_DT[m], False) for m in MODELS for meth, hz in READINGS]
        ex_res = C.run_campaign(runner, ex_items, ex, chunk_size=1, progress=progress, desc="examples")
        rows = []
        for (m, meth, hz, _, _), res in zip(ex_items, ex_res):
            rows.append(example_row(m, meth, hz, res, gcfg, J))
            raw["examples"][(m, KEY[(meth, hz)])] = res
        report["examples"] = rows
        walls["examples"] = time.perf_counter() - t0

        # 2. control-period sweep (runs stop at settling)
        t0 = time.perf_counter()
        sw_items = [(m, meth, hz, dt, True) for m in MODELS for dt in SWEEP_DT[m] for meth, hz in READINGS]
        sw_res = C.run_campaign(runner, sw_items, ex, chunk_size=1, progress=progress, desc="period sweep")
        sweep = []
        for (m, meth, hz, dt, _), r in zip(sw_items, sw_res):
            sweep.append({"model": m, "method": meth, "horizon": hz, "key": KEY[(meth, hz)], "dt": dt,
                          "settle_time": r.get("settle_time"), "effort": r.get("cost_at_settle"),
                          "handover_time": r.get("handover_time"), "hit": r.get("hit"),
                          "min_obstacle_distance": r.get("min_obstacle_distance"), "error": r.get("error")})
        report["period_sweep"] = sweep
        walls["period_sweep"] = time.perf_counter() - t0

        # 3. Monte Carlo
        camp: dict = {}
        report["samples_drawn"] = {}
        for m in MODELS:
            camp[m] = {}
            x0_ref = None
            same = True
            for meth, hz in READINGS:
                key = KEY[(meth, hz)]
                t0 = time.perf_counter()
                tf = FLOOR_FRACTION * C.TABLE_8[m]["T"] if hz == "time_to_go" else 0.0
                task = C.McTask(m, meth, factory, seed, horizon=hz, t_floor=tf, J=J)
                recs = C.run_campaign(task, range(samples), ex, progress=progress,
                                      desc=f"{m.upper()} {LABEL[(meth, hz)]}")
                st = campaign_stats(m, recs, J)
                st["wall_s"] = time.perf_counter() - t0
                x0 = np.array([r["x0"] for r in recs]).reshape(-1, 3)
                if x0_ref is None:
                    x0_ref = x0
                    drawn = {"x0": x0, "xd0": np.array([r["xd0"] for r in recs]).reshape(-1, 3)}
                    if m == "saa":
                        drawn["omega_t"] = np.array([r["omega_t"] for r in recs]).reshape(-1, 3)
                    report["samples_drawn"][m] = drawn
                else:
                    same = same and x0.shape == x0_ref.shape and bool(np.array_equal(x0, x0_ref))
                camp[m][key] = st
                walls[f"campaign_{m}_{key}"] = st["wall_s"]
                say(f"{m} {key}: {st['wall_s']:.1f} s")
            camp[m]["same_samples"] = same
            camp[m]["paired"] = {k: _paired(camp[m]["apf"], camp[m][k]) for k in ("aapf_fixed", "aapf_ttg")}
            camp[m]["aapf_below_apf"] = {
                k: (None if not (camp[m][k]["effort"]["n"] and camp[m]["apf"]["effort"]["n"]) else
                    bool(camp[m][k]["effort"]["mean"] < camp[m]["apf"]["effort"]["mean"]))
                for k in ("aapf_fixed", "aapf_ttg")}
        report["campaigns"] = camp

        # why AAPF runs do not settle: re-run (at most MAX_DIAG per campaign) to t_max
        t0 = time.perf_counter()
        items = []
        for m in MODELS:
            for hz, key in (("fixed", "aapf_fixed"), ("time_to_go", "aapf_ttg")):
                ps = camp[m][key]["per_sample"]["settle_time"]
                idx = [i for i, v in enumerate(ps) if v is None][:MAX_DIAG]
                items += [(m, hz, i) for i in idx]
        diag = UnsettledDiag(factory, seed, {m: gcfg[m]["theta_min"] for m in MODELS}, J=J)
        res = C.run_campaign(diag, items, ex, progress=progress and bool(items), desc="unsettled AAPF runs")
        for m in MODELS:
            for hz, key in (("fixed", "aapf_fixed"), ("time_to_go", "aapf_ttg")):
                rr = [r for (mm, h, _), r in zip(items, res) if mm == m and h == hz and "error" not in r]
                fr = np.array([r["diag_lower_fraction"] for r in rr])
                camp[m][key]["unsettled_diagnosis"] = {
                    "n_rerun": len(rr), "n_diag_lower_over_half": int((fr > 0.5).sum()),
                    "diag_lower_fraction_median": float(np.median(fr)) if fr.size else None,
                    "n_diverging": int(sum(r["final_range"] > np.linalg.norm(C.sample(m, seed, r["i"])["x0"])
                                           for r in rr))}
        walls["unsettled_diagnosis"] = time.perf_counter() - t0
    walls["total"] = time.perf_counter() - t_all
    report["wall_times_s"] = walls
    report["notes"] = notes(report)
    report["_raw"] = raw
    return report


# -- entry point -----------------------------------------------------------------------------
def main(args) -> int:
    from apogen.harness.report import generated
    from apogen.output import OwnedFolder, check_file_target, write_file

    quiet = bool(getattr(args, "quiet", False))
    log = (lambda m: None) if quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    json_path = check_file_target(args.json, "--json") if getattr(args, "json", None) else None
    plots = OwnedFolder(args.plots, what="report guidance") if getattr(args, "plots", None) else contextlib.nullcontext()
    with plots as folder:
        if folder is not None:
            folder.claim(FIGURE_NAMES)
        report = build(samples=int(getattr(args, "samples", 1000) or 0), workers=getattr(args, "workers", None),
                       seed=int(getattr(args, "seed", 2011)), progress=not quiet, gen=generated(args),
                       log=log)
        print(format_report(report))
        if json_path is not None:
            write_file(json_path, to_json(report))
            log(f"wrote {json_path}")
        if folder is not None:
            for p in write_plots(report, folder):
                log(f"wrote {p}")
    return 0
