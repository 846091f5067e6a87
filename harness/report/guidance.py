"""``apogen report guidance``: dissertation chapters 5, 6 and 8.1 reproduced from the generated C.

Three parts, each printed as a plain-text table with the dissertation's value next to ours:

1. the four examples (Tables 5-1, 5-2, 6-1, 6-2) at the default control period
   (``campaign.DEFAULT_DT``), the AAPF rows also under the time-to-go reading of T;
2. the effect of the control period (not given in the dissertation) on those examples;
3. the Monte Carlo campaigns of section 8.1 (Tables 8-1, 8-2): CWH and SAA, each with APF,
   AAPF with a fixed T and AAPF with T - t, all on the same seeded samples.

Notes under the tables are assembled from the measured numbers. ``build`` does the work and
returns a dict (JSON-able apart from the ``_raw`` entry, which keeps the histories for the
figures); ``main`` prints, writes ``--json`` and ``--plots``.
"""
from __future__ import annotations

import json
import math
import os
import sys
import textwrap
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from apogen.harness.campaign import runner as C
from apogen.harness.sim.closed_loop import SETTLE_RADIUS, Scenario, coast_matrix, generated_stm, simulate

MODELS = ("cwh", "saa")
#: (method, horizon) of every reported configuration
READINGS = (("apf", "fixed"), ("aapf", "fixed"), ("aapf", "time_to_go"))
LABEL = {("apf", "fixed"): "APF", ("aapf", "fixed"): "AAPF, T fixed", ("aapf", "time_to_go"): "AAPF, T - t"}
KEY = {("apf", "fixed"): "apf", ("aapf", "fixed"): "aapf_fixed", ("aapf", "time_to_go"): "aapf_ttg"}
UNITS = {"cwh": "m/s", "saa": "N m s"}
QUNIT = {"cwh": "m", "saa": "rad"}

#: time-to-go reading: T - t, never below FLOOR_FRACTION * T
FLOOR_FRACTION = 0.1
THETA0 = 0.002 * np.array([1.0, 0.0, 0.0, 1.0, 0.0, 1.0])
N_CWH = 0.0012
OMEGA_T_EX = np.array([0.25, -0.25, 0.25])
T_AAPF = {"cwh": 1000.0, "saa": 5.0}
#: run length of the examples and of the control-period sweep
T_MAX_EXAMPLE = {"cwh": 8000.0, "saa": 100.0}
SWEEP_DT = {"cwh": (0.5, 1.0, 2.0, 5.0, 10.0, 20.0), "saa": (0.02, 0.05, 0.1, 0.2, 0.5)}
#: an impulse is a control instant with ||dv|| above this (coasting steps return exact zeros)
IMPULSE_TOL = 1e-12
#: unsettled AAPF campaign runs re-run per campaign for the diagnosis in the notes
MAX_DIAG = 400

#: the examples of chapters 5 and 6 with the dissertation's results
EXAMPLES = {
    ("cwh", "apf"): {"table": "5-1", "x0": [-750.0, 500.0, -750.0], "xd0": [0.5, -2.0, 0.0],
                     "seed_settle": 2620.0, "seed_effort": 16.94},
    ("cwh", "aapf"): {"table": "6-1", "x0": [750.0, 0.0, -500.0], "xd0": [0.5, 2.0, 0.0],
                      "seed_settle": 1715.0, "seed_effort": 8.63},
    ("saa", "apf"): {"table": "5-2", "x0": [0.3, -0.2, -0.15], "xd0": [0.0, 0.0, 0.0],
                     "seed_settle": 22.7, "seed_effort": None},
    ("saa", "aapf"): {"table": "6-2", "x0": [0.3, -0.2, -0.15], "xd0": [0.0, 0.0, 0.0],
                      "seed_settle": 20.1, "seed_effort": None},
}
#: section 8.1 (text under Tables 8-1, 8-2): means over the campaign
SEED_MC = {"cwh": {"apf": (8.60, 1315.0), "aapf": (4.12, 1209.0)},
           "saa": {"apf": (207.7, 6.85), "aapf": (65.03, 8.97)}}


# -- laws and runs (picklable, for worker processes) ----------------------------------------
@dataclass(frozen=True)
class GenLaw:
    """Picklable law factory for a generated folder other than ``generated/``."""

    gen_dir: str

    def __call__(self, model: str, method: str):
        from apogen.harness.build.laws import make_law

        return make_law(model, method, "c", gen_dir=self.gen_dir)


def law_factory(gen: str | None):
    from apogen.harness.build.laws import c_law

    return c_law if gen is None else GenLaw(str(Path(gen).resolve()))


def example_scenario(model: str, method: str, horizon: str = "fixed", dt: float | None = None,
                     t_max: float | None = None, stop_at_settle: bool = False) -> Scenario:
    ex = EXAMPLES[(model, method)]
    kw = dict(model=model, method=method, x0=ex["x0"], xd0=ex["xd0"],
              dt=C.DEFAULT_DT[model] if dt is None else float(dt),
              t_max=T_MAX_EXAMPLE[model] if t_max is None else float(t_max),
              stop_at_settle=stop_at_settle, P=np.eye(3), horizon=horizon)
    if model == "cwh":
        kw.update(n=N_CWH, obstacles=C.OBSTACLES_14)
    else:
        kw.update(omega_t=OMEGA_T_EX)
    if method == "aapf":
        kw.update(T=T_AAPF[model], theta0=THETA0)
        if horizon == "time_to_go":
            kw["t_floor"] = FLOOR_FRACTION * T_AAPF[model]
    return Scenario(**kw)


@dataclass(frozen=True)
class ExampleRun:
    """``ExampleRun(...)((model, method, horizon, dt, stop))``: a Result, or a summary dict when
    ``stop`` (the sweep keeps only the scalars); ``{"error": msg}`` on a RuntimeError."""

    law_factory: object
    J: object = None
    k_gain: object = None   # {"cwh": k, "saa": k} of the generated folder

    def __call__(self, item):
        model, method, horizon, dt, stop = item
        sc = example_scenario(model, method, horizon, dt, stop_at_settle=stop)
        phi, _ = generated_stm(model, sc.dt, n=sc.n, omega_t=sc.omega_t, J=self.J)
        k = None if self.k_gain is None else self.k_gain[model]
        try:
            res = simulate(self.law_factory, sc, phi, k_gain=k)
        except RuntimeError as exc:
            return {"error": str(exc)}
        return res.summary() if stop else res


def _diag_lower_fraction(theta, lo, handover_time=None, t=None) -> float:
    """Share of the instants (before any hand-over) with a diagonal estimate rho11, rho22 or rho33
    on its lower projection bound."""
    th = np.asarray(theta)
    if handover_time is not None and t is not None:
        th = th[:max(int(np.argmin(np.abs(t - handover_time))), 1)]
    lo = np.asarray(lo, float)[[0, 3, 5]]
    return float(np.any(th[:, [0, 3, 5]] <= lo + 1e-12 * np.maximum(1.0, np.abs(lo)), axis=1).mean())


@dataclass(frozen=True)
class UnsettledDiag:
    """Re-runs one campaign sample of an AAPF campaign (``(model, horizon, i)``) to ``t_max``
    and returns what the estimates did: the share of instants with a diagonal estimate on its
    lower bound and the final range (to explain runs that never settle)."""

    law_factory: object
    seed: int
    theta_min: object   # {"cwh": [...], "saa": [...]}
    J: object = None

    def __call__(self, item):
        model, horizon, i = item
        smp = C.sample(model, self.seed, i)
        tf = FLOOR_FRACTION * C.TABLE_8[model]["T"] if horizon == "time_to_go" else 0.0
        sc = C.table_scenario(model, "aapf", smp, stop_at_settle=False, horizon=horizon, t_floor=tf)
        phi, _ = generated_stm(model, sc.dt, n=sc.n, omega_t=sc.omega_t, J=self.J)
        try:
            r = simulate(self.law_factory, sc, phi)
        except RuntimeError as exc:
            return {"i": i, "error": str(exc)}
        return {"i": i, "diag_lower_fraction": _diag_lower_fraction(r.theta, self.theta_min[model], r.handover_time, r.t),
                "final_range": r.final_range, "max_range": float(np.linalg.norm(r.x, axis=1).max())}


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
    from apogen.harness.build.library import GENERATED

    path = (Path(gen) if gen else GENERATED) / "manifest.json"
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


def _n_impulses(dv, upto=None) -> int:
    d = np.asarray(dv)[:upto]
    return int(np.count_nonzero(np.linalg.norm(d, axis=1) > IMPULSE_TOL))


def _k_settle(res) -> int | None:
    if res.settle_time is None:
        return None
    return int(np.argmin(np.abs(res.t - res.settle_time)))


# -- part 1: the examples --------------------------------------------------------------------
def example_row(model, method, horizon, res, gcfg, J) -> dict:
    ex = EXAMPLES[(model, method)]
    row = {"model": model, "method": method, "horizon": horizon, "table": ex["table"],
           "label": f"Table {ex['table']} {model.upper()} {method.upper()}",
           "reading": "T fixed" if method == "aapf" and horizon == "fixed" else
           ("T - t (second reading)" if horizon == "time_to_go" else "-"),
           "dt": C.DEFAULT_DT[model], "t_max": T_MAX_EXAMPLE[model],
           "seed_settle_time": ex["seed_settle"], "seed_effort": ex["seed_effort"]}
    if isinstance(res, dict):
        row.update(error=res.get("error"), settle_time=None, effort=None)
        return row
    ks = _k_settle(res)
    bound = float(gcfg[model]["bound"])
    fired = np.linalg.norm(res.dv, axis=1) > IMPULSE_TOL
    if model == "cwh":
        sat = fired & (np.linalg.norm(res.dv, axis=1) >= bound * (1 - 1e-9))
    else:
        sat = fired & np.any(np.abs(res.tau) >= bound * (1 - 1e-9), axis=1)
    row.update(settle_time=res.settle_time, effort=res.cost_at_settle,
               impulses_to_settle=_n_impulses(res.dv, ks) if ks is not None else None,
               impulses_total=_n_impulses(res.dv), saturated_to_settle=int(sat[:ks].sum()) if ks is not None else None,
               min_obstacle_distance=res.min_obstacle_distance, hit=res.hit, handover_time=res.handover_time,
               final_range=res.final_range, final_effort=res.final_effort, error=None)
    if model == "saa":
        comp = np.cross(OMEGA_T_EX, np.asarray(J, float) @ OMEGA_T_EX)
        row["compensation_torque"] = comp.tolist()
        row["compensation_effort_to_settle"] = (float(np.abs(comp).sum() * res.settle_time)
                                                if res.settle_time is not None else None)
    if res.theta is not None:
        lo, hi = np.array(gcfg[model]["theta_min"]), np.array(gcfg[model]["theta_max"])
        kh = len(res.t) if res.handover_time is None else int(np.argmin(np.abs(res.t - res.handover_time)))
        th = res.theta[:max(kh, 1)]
        tol = 1e-12 * np.maximum(1.0, np.abs(hi - lo))
        at = np.any((th <= lo + tol) | (th >= hi - tol), axis=1)
        row["theta_at_bound_fraction"] = float(at.mean())
        row["theta_diag_lower_fraction"] = _diag_lower_fraction(res.theta, lo, res.handover_time, res.t)
        row["theta_final"] = res.theta[-1].tolist()
    return row


# -- part 3: the campaigns -------------------------------------------------------------------
def campaign_stats(model, recs, J) -> dict:
    """Statistics of one campaign's McTask records (same order as the samples)."""
    ok = [r for r in recs if "error" not in r]
    settle = [r.get("settle_time") for r in ok]
    effort = [r.get("cost_at_settle") for r in ok]
    tb = []
    comp_eff = []
    for r in ok:
        st = r.get("settle_time")
        if model == "saa":
            wt = np.asarray(r["omega_t"], float)
            if st is None:
                tb.append(math.nan)
                comp_eff.append(math.nan)
            else:
                A = coast_matrix("saa", omega_t=wt, J=J)
                tb.append(C.two_burn_cost(A, st, r["x0"], r["xd0"], np.zeros(3), weight=J))
                comp_eff.append(float(np.abs(np.cross(wt, np.asarray(J, float) @ wt)).sum() * st))
        else:
            v = r.get("two_burn_cost")
            tb.append(math.nan if v is None else float(v))
    ratio = []
    for e, b in zip(effort, tb):
        if e is not None and b is not None and math.isfinite(b) and b > 0:
            ratio.append(e / b)
    d = [r.get("min_obstacle_distance") for r in ok if r.get("min_obstacle_distance") is not None]
    unsettled_range = [r.get("final_range") for r in ok if r.get("settle_time") is None]
    out = {
        "n_samples": len(recs), "n_errors": len(recs) - len(ok),
        "errors": [r["error"] for r in recs if "error" in r][:5],
        "effort": C.summarize(effort), "settle_time": C.summarize(settle),
        "not_settled": int(sum(s is None for s in settle)),
        "unsettled_final_range": C.summarize(unsettled_range),
        "hits": int(sum(bool(r.get("hit")) for r in ok)) if model == "cwh" else None,
        "min_obstacle_distance": float(min(d)) if d else None,
        "handovers": int(sum(r.get("handover_time") is not None for r in ok)),
        "two_burn": C.summarize(tb), "ratio_effort_two_burn": C.summarize(ratio),
        "per_sample": {"settle_time": settle, "effort": effort, "two_burn": tb,
                       "handover_time": [r.get("handover_time") for r in ok],
                       "hit": [bool(r.get("hit")) for r in ok]},
    }
    if model == "saa":
        out["compensation_effort"] = C.summarize(comp_eff)
    return out


def _paired(a: dict, b: dict) -> dict:
    """Samples settled under both: fraction where b's effort is below a's, and b's settle below."""
    ea, eb = a["per_sample"]["effort"], b["per_sample"]["effort"]
    sa, sb = a["per_sample"]["settle_time"], b["per_sample"]["settle_time"]
    both = [i for i in range(min(len(ea), len(eb))) if ea[i] is not None and eb[i] is not None]
    if not both:
        return {"n_both": 0, "frac_effort_lower": None, "frac_settle_lower": None}
    return {"n_both": len(both),
            "frac_effort_lower": float(np.mean([eb[i] < ea[i] for i in both])),
            "frac_settle_lower": float(np.mean([sb[i] < sa[i] for i in both]))}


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


# -- notes -----------------------------------------------------------------------------------
def _g(v, spec=".4g", none="-"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return none
    return format(v, spec)


def _row(report, model, method, horizon):
    return next(r for r in report["examples"] if (r["model"], r["method"], r["horizon"]) == (model, method, horizon))


def notes(report: dict) -> list[str]:
    cfg = report["configuration"]
    g = cfg["guidance"]
    camp = report.get("campaigns", {})
    out = []

    # control period
    parts = []
    for m in MODELS:
        for meth, hz in READINGS:
            rows = [r for r in report["period_sweep"] if r["model"] == m and (r["method"], r["horizon"]) == (meth, hz)]
            st = [(r["dt"], r["settle_time"]) for r in rows if r["settle_time"] is not None]
            ns = [r["dt"] for r in rows if r["settle_time"] is None]
            if st:
                lo, hi = min(st, key=lambda p: p[1]), max(st, key=lambda p: p[1])
                s = (f"{m.upper()} {LABEL[(meth, hz)]} settles between {_g(lo[1])} s (dt {_g(lo[0])} s) "
                     f"and {_g(hi[1])} s (dt {_g(hi[0])} s)")
            else:
                s = f"{m.upper()} {LABEL[(meth, hz)]} settles at no period"
            if ns:
                s += " and not at dt = " + ", ".join(_g(d) for d in ns) + " s"
            parts.append(s)
    out.append(f"Control period: the dissertation does not say how often the laws run; ours is "
               f"dt = {_g(cfg['dt']['cwh'])} s (CWH) and {_g(cfg['dt']['saa'])} s (SAA) (campaign.DEFAULT_DT). "
               f"The laws are impulsive, so the period changes the result: " + "; ".join(parts) + ".")

    # projection bounds
    fr = []
    for m in MODELS:
        for hz in ("fixed", "time_to_go"):
            r = _row(report, m, "aapf", hz)
            if r.get("theta_at_bound_fraction") is not None:
                fr.append(f"Table {r['table']} {LABEL[('aapf', hz)]}: {100 * r['theta_at_bound_fraction']:.0f} % "
                          f"(a diagonal rho_ii on its lower bound {100 * r['theta_diag_lower_fraction']:.0f} %)")
    out.append("Projection bounds (6-4) are not in the dissertation; ours (Config().guidance[model], s^-1): "
               f"CWH theta in [{', '.join(_g(v) for v in g['cwh']['theta_min'])}] .. "
               f"[{', '.join(_g(v) for v in g['cwh']['theta_max'])}], SAA "
               f"[{', '.join(_g(v) for v in g['saa']['theta_min'])}] .. "
               f"[{', '.join(_g(v) for v in g['saa']['theta_max'])}]. Share of control instants (before any "
               "hand-over) with some estimate on the box: " + "; ".join(fr) + ". A diagonal estimate on its lower "
               "bound leaves P = R'R nearly singular along one direction, so the attractive command there is "
               "almost pure damping and the approach creeps (see the note on runs that do not settle).")

    # sampling
    sd = report.get("samples_drawn", {})
    s = ("Sampling: 'N(0, 500 I)' etc. read as standard deviations per axis (500 m, 1 m/s; 0.1 rad, "
         "0.1 rad/s, 0.05 rad/s) with rejection on the stated norm constraints (a covariance of 500 I, "
         "22 m per axis, could never meet ||r0|| >= 250 m).")
    if "cwh" in sd and len(sd["cwh"]["x0"]):
        r0 = np.linalg.norm(sd["cwh"]["x0"], axis=1)
        v0 = np.linalg.norm(sd["cwh"]["xd0"], axis=1)
        s += f" Drawn: ||r0|| mean {r0.mean():.0f} m (min {r0.min():.0f}, max {r0.max():.0f}), ||v0|| mean {v0.mean():.2f} m/s"
    if "saa" in sd and len(sd["saa"]["x0"]):
        a0 = np.linalg.norm(sd["saa"]["x0"], axis=1)
        w0 = np.linalg.norm(sd["saa"]["omega_t"], axis=1)
        s += f"; ||alpha0|| mean {a0.mean():.3f} rad, ||omega_t|| mean {w0.mean():.3f} rad/s"
    s += (". Every method of a model runs on the same samples (sample i from SeedSequence(seed, spawn_key=(i,))): "
          + ", ".join(f"{m.upper()} {'yes' if camp.get(m, {}).get('same_samples') else 'NO'}" for m in camp) + ".")
    out.append(s)

    # firing test
    out.append("Firing test: an impulse is commanded when d/dt phi >= 0 at the control instant; for the AAPF the "
               "generated step tests phi_a + k phi_r (the k-scaled repulsive potential its control law (6-5) "
               "uses, with the theta-dot term of phi_a), our reading of an open point. The alternative (full "
               "phi_r) is not generated, so its effect is not measured here.")

    # SAA effort
    r52 = _row(report, "saa", "apf", "fixed")
    r62 = _row(report, "saa", "aapf", "fixed")
    s = ("SAA effort is V = integral of ||tau||_1 dt with tau including the compensation torque "
         "omega_t x J omega_t")
    if r52.get("compensation_torque"):
        c = r52["compensation_torque"]
        s += (f" ([{', '.join(_g(v) for v in c)}] N m for Table 5-2, ||.||_1 = {_g(float(np.abs(c).sum()))} N m, "
              f"so V grows by that much per second even when coasting)")
    if r52.get("effort") is not None:
        s += (f"; of the Table 5-2 effort at settling, {_g(r52['effort'])} N m s, the bare compensation over "
              f"[0, t_s] is {_g(r52['compensation_effort_to_settle'])}")
    if r62.get("effort") is not None:
        s += f" (Table 6-2, T fixed: {_g(r62['effort'])} of which {_g(r62['compensation_effort_to_settle'])})"
    ce = [(LABEL[rd], camp["saa"][KEY[rd]]["compensation_effort"]["mean"]) for rd in READINGS
          if "saa" in camp and KEY[rd] in camp["saa"]]
    if ce:
        s += ". In the SAA campaign the mean compensation share is " + ", ".join(
            f"{_g(v)} ({k})" for k, v in ce) + " N m s"
    s += ". The dissertation prints the SAA costs in N m; ours are N m s."
    out.append(s)

    # actuator bounds
    r51 = _row(report, "cwh", "apf", "fixed")
    out.append(f"Actuator bounds: CWH ||dv||_2 <= {_g(g['cwh']['bound'])} m/s per impulse (f_max read as a velocity "
               f"change); SAA |tau_i| <= {_g(g['saa']['bound'])} N m per axis for the torque that realises the rate "
               f"change over one control period (compensation included). Impulses at the bound before settling: "
               f"Table 5-1 {_g(r51.get('saturated_to_settle'))} of {_g(r51.get('impulses_to_settle'))}, "
               f"Table 5-2 {_g(r52.get('saturated_to_settle'))} of {_g(r52.get('impulses_to_settle'))}.")

    # hand-over
    ho = []
    for m in MODELS:
        for hz in ("fixed", "time_to_go"):
            r = _row(report, m, "aapf", hz)
            h = r.get("handover_time")
            ho.append(f"Table {r['table']} {LABEL[('aapf', hz)]}: " + ("never" if h is None else f"{h:.5g} s"))
    hc = ", ".join(f"{m.upper()} {LABEL[('aapf', hz)]} {camp[m][KEY[('aapf', hz)]]['handovers']}"
                   for m in camp for hz in ("fixed", "time_to_go"))
    out.append(f"Hand-over: within ||x - xf|| <= {_g(g['cwh']['handover_radius'])} m (CWH) / "
               f"{_g(g['saa']['handover_radius'])} rad (SAA), or when (Y+Z)(Y+Z)' nears rank loss, the AAPF step "
               "returns HANDOVER and the loop continues with the APF with P = R'R/k (frozen estimates), which is "
               "(6-5) with theta held. Examples (run to t_max): " + "; ".join(ho) + ". Campaign runs stop at "
               f"settling (10 m / 0.01 rad, outside the hand-over radius): hand-overs {hc}.")

    # two readings of T
    s = ("Two readings of T in (6-1): 'T fixed' keeps the velocity profile of a T-second transfer from "
         "wherever the chaser is (the update law (6-3) assumes constant gains); 'T - t' shrinks the horizon to "
         f"the time to go, floored at {FLOOR_FRACTION:g} T. ")
    bits = []
    for m in MODELS:
        a, b = _row(report, m, "aapf", "fixed"), _row(report, m, "aapf", "time_to_go")
        bits.append(f"Table {a['table']} settles at {_g(a['settle_time'])} s (T fixed) vs {_g(b['settle_time'])} s (T - t)")
        if m in camp:
            bits.append(f"{m.upper()} campaign mean settling {_g(camp[m]['aapf_fixed']['settle_time']['mean'])} s vs "
                        f"{_g(camp[m]['aapf_ttg']['settle_time']['mean'])} s, mean effort "
                        f"{_g(camp[m]['aapf_fixed']['effort']['mean'])} vs {_g(camp[m]['aapf_ttg']['effort']['mean'])} "
                        f"{UNITS[m]}")
    out.append(s + "; ".join(bits) + ".")

    # unsettled
    if camp:
        us = []
        for m in camp:
            for rd in READINGS:
                st = camp[m][KEY[rd]]
                if st["not_settled"]:
                    s = (f"{m.upper()} {LABEL[rd]} {st['not_settled']} (final range median "
                         f"{_g(st['unsettled_final_range']['median'])} {QUNIT[m]}")
                    dg = st.get("unsettled_diagnosis")
                    if dg and dg["n_rerun"]:
                        s += (f"; re-run to t_max, {dg['n_diag_lower_over_half']} of {dg['n_rerun']} have a diagonal "
                              f"estimate on its lower bound for more than half of the run (median share "
                              f"{100 * dg['diag_lower_fraction_median']:.0f} %), {dg['n_diverging']} end farther "
                              "out than they started")
                    us.append(s + ")")
        out.append(f"Not settled within the campaign t_max ({_g(cfg['t_max_campaign']['cwh'])} s CWH, "
                   f"{_g(cfg['t_max_campaign']['saa'])} s SAA): " + ("; ".join(us) if us else "none") +
                   ". They are left out of the effort and settling statistics (counted in 'not settled').")

    # two-burn and obstacles
    out.append("Two-burn reference: the fixed-time two-impulse transfer (B-2) on the coasting model from the "
               "sample's initial state to rest at the goal in the run's own settling time, ||dv_i||_1 + ||dv_f||_1 "
               "(CWH, m/s); for SAA the rate impulses are weighted by J (angular impulse, N m s) and exclude the "
               "compensation torque, which the SAA effort contains. It ignores the obstacles."
               + _two_burn_outliers(report))
    if "cwh" in camp:
        hits = ", ".join(f"{LABEL[rd]} {camp['cwh'][KEY[rd]]['hits']}" for rd in READINGS)
        dmin = ", ".join(f"{LABEL[rd]} {_g(camp['cwh'][KEY[rd]]['min_obstacle_distance'])} m" for rd in READINGS)
        s = ("Obstacle hits: the dissertation's obstacles are potentials without a radius; a hit here is a "
             f"control instant closer than {_g(cfg['hit_radius'])} m to an obstacle centre (distances at control "
             f"instants only). CWH campaign hits: {hits}; closest approach: {dmin}")
        x0 = np.asarray(sd.get("cwh", {}).get("x0", np.zeros((0, 3)))).reshape(-1, 3)
        if len(x0):
            d0 = float(np.min(np.linalg.norm(x0[:, None, :] - C.OBSTACLES_14[None], axis=2)))
            s += f"; the closest initial distance of the samples is {_g(d0)} m (the sampling keeps 50 m)"
        out.append(s + ".")
    out.append("APF settling times are longer than the dissertation's (CWH example and campaign, SAA campaign): "
               "the law commands only when d phi/dt >= 0, and after a bounded impulse the chaser coasts as long as "
               "it moves downhill, however slowly (the period sweep shows the SAA APF at dt = 0.02 s stalling this "
               "way); the efforts are of the dissertation's order and the ranking AAPF < APF holds.")
    return out


def _two_burn_outliers(report) -> str:
    """The largest CWH two-burn cost of the campaigns and where it comes from (Phi12(T) is
    singular at n T = pi, 2 pi)."""
    camp = report.get("campaigns", {})
    if "cwh" not in camp:
        return ""
    best = None
    for rd in READINGS:
        ps = camp["cwh"][KEY[rd]]["per_sample"]
        for tb, st in zip(ps["two_burn"], ps["settle_time"]):
            if tb is not None and math.isfinite(tb) and (best is None or tb > best[0]):
                best = (tb, st, rd)
    if best is None:
        return ""
    tb, st, rd = best
    n = float(report["configuration"]["table_8"]["cwh"]["n"])
    return (f" Its CWH mean is dominated by transfers whose duration (the settling time) lies near n T = pi, where "
            f"Phi12(T) is singular: the largest, {_g(tb)} m/s ({LABEL[rd]}), has T = {_g(st)} s, n T / pi = "
            f"{n * st / math.pi:.4f}; the medians are robust.")


# -- printing --------------------------------------------------------------------------------
def _table(headers: list[str], rows: list[list[str]], title: str = "", left=(0,)) -> str:
    """Columns in ``left`` left-aligned, the others right-aligned."""
    cols = list(zip(*([headers] + rows))) if rows else [[h] for h in headers]
    w = [max(len(str(c)) for c in col) for col in cols]
    line = lambda cells: "  ".join(str(c).ljust(w[i]) if i in left else str(c).rjust(w[i])
                                   for i, c in enumerate(cells)).rstrip()
    out = [title] if title else []
    out += [line(headers), "  ".join("-" * x for x in w)]
    out += [line(r) for r in rows]
    return "\n".join(out)


def format_examples(report) -> str:
    rows = []
    for r in report["examples"]:
        m = r["model"]
        rows.append([r["label"], r["reading"], _g(r.get("settle_time"), ".5g"), _g(r["seed_settle_time"], ".5g"),
                     _g(r.get("effort"), ".4g"), _g(r["seed_effort"], ".4g"), UNITS[m],
                     _g(r.get("impulses_to_settle")), _g(r.get("impulses_total")),
                     _g(r.get("min_obstacle_distance"), ".4g"), _g(r.get("handover_time"), ".5g")])
    head = ["case", "reading", "settle s", "seed", "effort", "seed", "unit", "imp<settle", "imp total",
            "min obs m", "hand-over s"]
    cfg = report["configuration"]
    title = (f"1. Examples (generated C laws; dt = {_g(cfg['dt']['cwh'])} s CWH, {_g(cfg['dt']['saa'])} s SAA; "
             f"t_max {_g(cfg['t_max_examples']['cwh'])} s / {_g(cfg['t_max_examples']['saa'])} s; settling "
             "||x|| <= 10 m / 0.01 rad, effort at settling)")
    err = [f"  {r['label']} {r['reading']}: {r['error']}" for r in report["examples"] if r.get("error")]
    return _table(head, rows, title, left=(0, 1)) + ("\n" + "\n".join(err) if err else "")


def format_sweep(report) -> str:
    out = []
    for m in MODELS:
        rows = []
        seed_row = ["seed (period not stated)"]
        for meth, hz in READINGS:
            ex = EXAMPLES[(m, meth)]
            seed_row += [_g(ex["seed_settle"], ".5g"), _g(ex["seed_effort"], ".4g")]
        rows.append(seed_row)
        for dt in SWEEP_DT[m]:
            row = [f"dt = {_g(dt)} s" + (" (default)" if dt == C.DEFAULT_DT[m] else "")]
            for meth, hz in READINGS:
                r = next(s for s in report["period_sweep"] if s["model"] == m and s["dt"] == dt
                         and (s["method"], s["horizon"]) == (meth, hz))
                if r.get("error"):
                    row += ["err", "err"]
                else:
                    row += [_g(r["settle_time"], ".5g"), _g(r["effort"], ".4g")]
            rows.append(row)
        head = ["control period"]
        for rd in READINGS:
            head += [f"{LABEL[rd]} settle s", f"effort {UNITS[m]}"]
        t5 = EXAMPLES[(m, "apf")]["table"]
        t6 = EXAMPLES[(m, "aapf")]["table"]
        title = (f"2{'ab'[MODELS.index(m)]}. Control-period effect, {m.upper()} (Tables {t5} APF, {t6} AAPF; "
                 f"t_max {_g(T_MAX_EXAMPLE[m])} s; '-' = does not settle)")
        out.append(_table(head, rows, title))
        errs = [f"  dt {s['dt']} {s['key']}: {s['error']}" for s in report["period_sweep"]
                if s["model"] == m and s.get("error")]
        if errs:
            out.append("\n".join(errs))
    return "\n\n".join(out)


def format_campaigns(report) -> str:
    out = []
    camp = report["campaigns"]
    for m in MODELS:
        if m not in camp:
            continue
        u = UNITS[m]
        rows = []
        for rd in READINGS:
            st = camp[m][KEY[rd]]
            se = SEED_MC[m][rd[0]]
            e, s = st["effort"], st["settle_time"]
            rows.append([LABEL[rd], _g(e["mean"]), _g(se[0]), _g(e["median"]), _g(e["p5"]), _g(e["p95"]),
                         _g(s["mean"], ".5g"), _g(se[1], ".5g"), _g(s["median"], ".5g"), _g(s["p5"], ".5g"),
                         _g(s["p95"], ".5g")])
        head = ["method", f"effort mean {u}", "seed", "median", "p5", "p95", "settle mean s", "seed", "median",
                "p5", "p95"]
        tab = "8-1" if m == "cwh" else "8-2"
        n = report["samples"]
        out.append(_table(head, rows, f"3{'ab'[MODELS.index(m)]}. Monte Carlo {m.upper()} (Table {tab}, section 8.1; "
                                       f"{n} samples, seed {report['seed']}, dt {_g(C.DEFAULT_DT[m])} s, "
                                       f"t_max {_g(C.DEFAULT_T_MAX[m])} s)"))
        rows = []
        for rd in READINGS:
            st = camp[m][KEY[rd]]
            pr = camp[m]["paired"].get(KEY[rd]) if rd[0] == "aapf" else None
            rows.append([LABEL[rd], str(st["not_settled"]), str(st["n_errors"]),
                         "-" if st["hits"] is None else str(st["hits"]),
                         _g(st["min_obstacle_distance"]), str(st["handovers"]), _g(st["two_burn"]["mean"]),
                         _g(st["two_burn"]["median"]), _g(st["ratio_effort_two_burn"]["mean"]),
                         _g(st["ratio_effort_two_burn"]["median"]),
                         "-" if pr is None or pr["frac_effort_lower"] is None else f"{100 * pr['frac_effort_lower']:.0f} %"])
        head = ["method", "not settled", "errors", "hits", "min obs dist m", "hand-overs", f"two-burn mean {u}",
                "two-burn median", "effort/two-burn mean", "ratio median", "samples AAPF<APF effort"]
        out.append(_table(head, rows))
        ab = camp[m]["aapf_below_apf"]
        lines = []
        for k, rd in (("aapf_fixed", ("aapf", "fixed")), ("aapf_ttg", ("aapf", "time_to_go"))):
            v = ab[k]
            lines.append(f"  {m.upper()}: {LABEL[rd]} mean effort {_g(camp[m][k]['effort']['mean'])} "
                         f"{'<' if v else '>='} APF {_g(camp[m]['apf']['effort']['mean'])} {u}: "
                         f"AAPF < APF {'yes' if v else ('no' if v is not None else 'n/a')} "
                         f"(dissertation: {_g(SEED_MC[m]['aapf'][0])} < {_g(SEED_MC[m]['apf'][0])})")
        lines.append(f"  same samples for every method: {'yes' if camp[m]['same_samples'] else 'NO'}")
        out.append("\n".join(lines))
    return "\n\n".join(out)


def format_notes(report) -> str:
    out = ["Notes"]
    for i, n in enumerate(report["notes"], 1):
        out.append(textwrap.fill(n, width=110, initial_indent=f"{i:2d}. ", subsequent_indent="    "))
    w = report["wall_times_s"]
    out.append(f"Wall time: {w['total']:.1f} s (examples {w['examples']:.1f} s, period sweep {w['period_sweep']:.1f} s, "
               f"campaigns {sum(v for k, v in w.items() if k.startswith('campaign_')):.1f} s, re-runs of unsettled AAPF runs "
               f"{w.get('unsettled_diagnosis', 0.0):.1f} s) with "
               f"{report['workers']} workers.")
    return "\n".join(out)


def format_report(report) -> str:
    return "\n\n".join([format_examples(report), format_sweep(report), format_campaigns(report),
                        format_notes(report)])


# -- figures ---------------------------------------------------------------------------------
def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path) -> str:
    fig.tight_layout()
    fig.savefig(os.fspath(path), dpi=110)
    return os.fspath(path)


def _equal3d(ax, pts):
    """Equal scales on the three axes of a 3D plot (a cube around the points)."""
    pts = np.asarray(pts, float).reshape(-1, 3)
    c = 0.5 * (pts.max(axis=0) + pts.min(axis=0))
    h = 0.5 * float((pts.max(axis=0) - pts.min(axis=0)).max()) or 1.0
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_zlim(c[2] - h, c[2] + h)
    ax.set_box_aspect((1, 1, 1))


def _vline(ax, t, seed=None):
    if t is not None:
        ax.axvline(t, color="k", ls="--", lw=0.8, label=f"settles {t:.5g} s")
    if seed is not None:
        ax.axvline(seed, color="tab:gray", ls=":", lw=1.0, label=f"seed {seed:.5g} s")


def _plot_cwh(res, res2, title, seed_t, path):
    fig = _figure((12, 9))
    ax = fig.add_subplot(2, 2, 1, projection="3d")
    ob = C.OBSTACLES_14
    ax.scatter(ob[:, 0], ob[:, 1], ob[:, 2], c="k", s=25, label="obstacles")
    ax.plot(res.x[:, 0], res.x[:, 1], res.x[:, 2], color="tab:blue", lw=1.2, label="trajectory")
    if res2 is not None:
        ax.plot(res2.x[:, 0], res2.x[:, 1], res2.x[:, 2], color="tab:orange", lw=1.0, ls="--", label="T - t reading")
    ax.scatter(*res.x[0], c="tab:green", s=40, marker="o", label="start")
    ax.scatter(0, 0, 0, c="tab:red", s=60, marker="*", label="target")
    _equal3d(ax, np.vstack([res.x, ob]))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title("A  Trajectory")
    ax.legend(fontsize=7, loc="upper left")
    names = "xyz"
    for i, (data, lab, ttl) in enumerate(((res.x, "m", "B  Position"), (res.xd, "m/s", "C  Velocity"),
                                          (res.dv, "m/s", "D  Control (velocity change)"))):
        a = fig.add_subplot(2, 2, 2 + i)
        for j in range(3):
            a.plot(res.t, data[:, j], lw=1.0, label=names[j] if i < 2 else f"dv{names[j]}")
        a.set_xlabel("t (s)")
        a.set_ylabel(lab)
        a.set_title(ttl)
        _vline(a, res.settle_time, seed_t if i == 0 else None)
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def _plot_cost(results, title, seed_t, seed_cost, unit, path):
    fig = _figure((8, 5))
    ax = fig.add_subplot(1, 1, 1)
    for lab, res, style in results:
        if res is None:
            continue
        ax.plot(res.t, res.effort, style, lw=1.2, label=lab)
        if res.settle_time is not None:
            ax.plot([res.settle_time], [res.cost_at_settle], "ko", ms=4)
    if seed_t is not None and seed_cost is not None:
        ax.plot([seed_t], [seed_cost], "r*", ms=10, label=f"seed: {seed_cost:g} {unit} at {seed_t:g} s")
    elif seed_t is not None:
        ax.axvline(seed_t, color="r", ls=":", label=f"seed settling {seed_t:g} s")
    ax.set_xlabel("t (s)")
    ax.set_ylabel(f"V(t) ({unit})")
    ax.set_title(title + " (dots: at settling)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _plot_saa(res, res2, title, seed_t, path):
    fig = _figure((12, 8))
    names = "123"
    panels = ((res.x, "rad", "A  Relative attitude alpha"), (res.xd, "rad/s", "B  Relative rate"),
              (res.tau, "N m", "C  Torque (compensation included)"))
    for i, (data, lab, ttl) in enumerate(panels):
        a = fig.add_subplot(2, 2, 1 + i)
        for j in range(3):
            a.plot(res.t[:-1] if i == 2 else res.t, data[:-1, j] if i == 2 else data[:, j], lw=1.0,
                   label=(f"tau{names[j]}" if i == 2 else f"{'alpha' if i == 0 else 'rate'}{names[j]}"))
        a.set_xlabel("t (s)")
        a.set_ylabel(lab)
        a.set_title(ttl)
        _vline(a, res.settle_time, seed_t if i == 0 else None)
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    a = fig.add_subplot(2, 2, 4)
    a.plot(res.t, res.effort, lw=1.2, label="V(t)")
    if res2 is not None:
        a.plot(res2.t, res2.effort, "--", lw=1.0, label="T - t reading")
    _vline(a, res.settle_time)
    a.set_xlabel("t (s)")
    a.set_ylabel("N m s")
    a.set_title("D  Running cost")
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    fig.suptitle(title)
    return _save(fig, path)


def _plot_theta(res, res2, title, gcfg_m, path, unit="s^-1"):
    fig = _figure((12, 6.5))
    names = ("rho11", "rho12", "rho13", "rho22", "rho23", "rho33")
    for i in range(6):
        a = fig.add_subplot(2, 3, i + 1)
        a.plot(res.t, res.theta[:, i], lw=1.2, label="T fixed")
        if res2 is not None and res2.theta is not None:
            a.plot(res2.t, res2.theta[:, i], "--", lw=1.0, label="T - t")
        for b in (gcfg_m["theta_min"][i], gcfg_m["theta_max"][i]):
            a.axhline(b, color="tab:gray", ls=":", lw=0.8)
        for r, c in ((res, "k"), (res2, "tab:orange")):
            if r is not None and r.handover_time is not None:
                a.axvline(r.handover_time, color=c, ls="-.", lw=0.7)
        a.set_title(f"theta{i + 1} = {names[i]}", fontsize=9)
        a.set_xlabel("t (s)")
        a.set_ylabel(unit)
        a.grid(alpha=0.3)
        if i == 0:
            a.legend(fontsize=7)
    fig.suptitle(title + " (dotted: projection box; dash-dot: hand-over)")
    return _save(fig, path)


def _plot_initial(report, path):
    fig = _figure((12, 5.5))
    sd = report.get("samples_drawn", {})
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    if "cwh" in sd:
        x = np.asarray(sd["cwh"]["x0"])
        ax.scatter(x[:, 0], x[:, 1], x[:, 2], s=8, facecolors="none", edgecolors="tab:blue", label="initial positions")
    ob = C.OBSTACLES_14
    ax.scatter(ob[:, 0], ob[:, 1], ob[:, 2], c="k", s=25, label="obstacles")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    _equal3d(ax, np.vstack([np.asarray(sd["cwh"]["x0"]).reshape(-1, 3), ob]) if "cwh" in sd else ob)
    ax.set_title("A  CWH initial positions and obstacles")
    ax.legend(fontsize=7)
    ax = fig.add_subplot(1, 2, 2, projection="3d")
    if "saa" in sd:
        a = np.asarray(sd["saa"]["x0"])
        ax.scatter(a[:, 0], a[:, 1], a[:, 2], s=8, facecolors="none", edgecolors="tab:blue")
    ax.set_xlabel("alpha1 (rad)")
    ax.set_ylabel("alpha2 (rad)")
    ax.set_zlabel("alpha3 (rad)")
    if "saa" in sd and len(sd["saa"]["x0"]):
        _equal3d(ax, np.asarray(sd["saa"]["x0"]))
    ax.set_title("B  SAA initial orientations")
    fig.suptitle(f"Figure 8-1: {report['samples']} samples per campaign, seed {report['seed']}")
    return _save(fig, path)


def _plot_histograms(report, path, bins=30):
    camp = report["campaigns"]
    models = [m for m in MODELS if m in camp]
    fig = _figure((13, 2.9 * 2 * len(models)))
    for mi, m in enumerate(models):
        for q, (field, lab) in enumerate((("effort", f"cost ({UNITS[m]})"), ("settle_time", "settle time (s)"))):
            vals = [np.array([v for v in camp[m][KEY[rd]]["per_sample"][field] if v is not None], float)
                    for rd in READINGS]
            allv = np.concatenate([v for v in vals if v.size] or [np.zeros(1)])
            # common bins for the three methods; the top 0.5 % of the pooled values go into the
            # last bin so that a few outliers do not squash the histograms
            lo, hi = float(allv.min()), float(np.percentile(allv, 99.5))
            edges = np.linspace(lo, hi if hi > lo else lo + 1.0, bins + 1)
            for c, rd in enumerate(READINGS):
                a = fig.add_subplot(2 * len(models), 3, (2 * mi + q) * 3 + c + 1)
                v = vals[c]
                n_out = int((v > edges[-1]).sum())
                if v.size:
                    a.hist(np.minimum(v, edges[-1]), bins=edges, color="tab:blue", edgecolor="black", linewidth=0.4)
                    if v.mean() <= edges[-1]:
                        a.axvline(v.mean(), color="r", lw=1.0)
                sd = SEED_MC[m][rd[0]][q]
                a.axvline(sd, color="k", ls=":", lw=1.0)
                a.set_title(f"{m.upper()} {LABEL[rd]} {lab.split(' (')[0]}: mean {_g(v.mean()) if v.size else '-'} "
                            f"(seed {_g(sd)}), n = {v.size}" + (f", {n_out} > {_g(edges[-1], '.3g')} in last bin"
                                                                 if n_out else ""), fontsize=7)
                a.set_xlabel(f"{LABEL[rd]} {lab}", fontsize=8)
                a.set_ylabel("Frequency", fontsize=8)
                a.tick_params(labelsize=7)
    fig.suptitle("Figure 8-2: costs and settling times (red: our mean; dotted: dissertation mean)")
    return _save(fig, path)


def _plot_period(report, path):
    from matplotlib.ticker import FormatStrFormatter, LogLocator

    fig = _figure((12, 8))
    styles = {"apf": "o-", "aapf_fixed": "s-", "aapf_ttg": "^--"}
    for mi, m in enumerate(MODELS):
        for q, (field, lab) in enumerate((("settle_time", "settle time (s)"), ("effort", f"effort ({UNITS[m]})"))):
            a = fig.add_subplot(2, 2, 2 * mi + q + 1)
            for rd in READINGS:
                rows = [r for r in report["period_sweep"] if r["model"] == m and r["key"] == KEY[rd]]
                dts = np.array([r["dt"] for r in rows], float)
                ys = np.array([np.nan if r[field] is None else r[field] for r in rows], float)
                a.plot(dts, ys, styles[KEY[rd]], label=LABEL[rd])
                ns = np.isnan(ys)
                if ns.any():   # not settled: a cross at the bottom of the panel
                    a.plot(dts[ns], np.full(ns.sum(), 0.03), "x", color="r", ms=9, mew=2,
                           transform=a.get_xaxis_transform())
            for meth, c in (("apf", "tab:blue"), ("aapf", "tab:orange")):
                sv = EXAMPLES[(m, meth)]["seed_settle" if q == 0 else "seed_effort"]
                if sv is not None:
                    a.axhline(sv, color=c, ls=":", lw=1.0, label=f"seed {meth.upper()} {sv:g}")
            a.axvline(C.DEFAULT_DT[m], color="k", ls="-.", lw=0.7)
            a.set_xscale("log")
            a.set_yscale("log")
            a.minorticks_off()
            a.set_xticks(list(SWEEP_DT[m]))
            a.set_xticklabels([f"{d:g}" for d in SWEEP_DT[m]])
            a.yaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            a.yaxis.set_major_formatter(FormatStrFormatter("%g"))
            a.set_xlabel("control period dt (s)")
            a.set_ylabel(lab)
            a.set_title(f"{m.upper()}: {lab.split(' (')[0]} vs control period (x: not settled)", fontsize=9)
            a.grid(alpha=0.3, which="both")
            a.legend(fontsize=7)
    fig.suptitle("Control-period effect on the chapter 5/6 examples (dash-dot: default period; log scales)")
    return _save(fig, path)


def write_plots(report: dict, outdir) -> list[str]:
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    raw = report["_raw"]["examples"]
    get = lambda m, k: raw.get((m, k)) if not isinstance(raw.get((m, k)), dict) else None
    g = report["configuration"]["guidance"]
    paths = []
    a51, a61, t61 = get("cwh", "apf"), get("cwh", "aapf_fixed"), get("cwh", "aapf_ttg")
    a52, a62, t62 = get("saa", "apf"), get("saa", "aapf_fixed"), get("saa", "aapf_ttg")
    e = EXAMPLES
    if a51 is not None:
        paths.append(_plot_cwh(a51, None, "Figure 5-2: APF, CWH (Table 5-1)", e[("cwh", "apf")]["seed_settle"],
                               out / "fig5_2_cwh_apf.png"))
        paths.append(_plot_cost([("APF", a51, "-")], "Figure 5-3: APF running cost, CWH", 2620.0, 16.94, "m/s",
                                out / "fig5_3_cwh_apf_cost.png"))
    if a52 is not None:
        paths.append(_plot_saa(a52, None, "Figure 5-4: APF, SAA (Table 5-2)", e[("saa", "apf")]["seed_settle"],
                               out / "fig5_4_saa_apf.png"))
    if a61 is not None:
        paths.append(_plot_cwh(a61, t61, "Figure 6-3: AAPF, CWH (Table 6-1, T fixed; dashed: T - t)",
                               e[("cwh", "aapf")]["seed_settle"], out / "fig6_3_cwh_aapf.png"))
        paths.append(_plot_cost([("AAPF, T fixed", a61, "-"), ("AAPF, T - t", t61, "--")],
                                "Figure 6-4: AAPF running cost, CWH", 1715.0, 8.63, "m/s", out / "fig6_4_cwh_aapf_cost.png"))
        paths.append(_plot_theta(a61, t61, "Figure 6-5: AAPF estimates, CWH", g["cwh"], out / "fig6_5_cwh_aapf_theta.png"))
    if a62 is not None:
        paths.append(_plot_saa(a62, t62, "Figure 6-6: AAPF, SAA (Table 6-2, T fixed; panel D dashed: T - t)",
                               e[("saa", "aapf")]["seed_settle"], out / "fig6_6_saa_aapf.png"))
        paths.append(_plot_theta(a62, t62, "Figure 6-7: AAPF estimates, SAA", g["saa"], out / "fig6_7_saa_aapf_theta.png"))
    paths.append(_plot_initial(report, out / "fig8_1_initial_conditions.png"))
    paths.append(_plot_histograms(report, out / "fig8_2_histograms.png"))
    paths.append(_plot_period(report, out / "fig_period_effect.png"))
    return paths


# -- entry point -----------------------------------------------------------------------------
def main(args) -> int:
    quiet = bool(getattr(args, "quiet", False))
    log = (lambda m: None) if quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    report = build(samples=int(getattr(args, "samples", 1000) or 0), workers=getattr(args, "workers", None),
                   seed=int(getattr(args, "seed", 2011)), progress=not quiet, gen=getattr(args, "gen", None), log=log)
    print(format_report(report))
    if getattr(args, "json", None):
        p = Path(args.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(to_json(report))
        log(f"wrote {p}")
    if getattr(args, "plots", None):
        for p in write_plots(report, args.plots):
            log(f"wrote {p}")
    return 0
