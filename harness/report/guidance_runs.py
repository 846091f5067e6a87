"""The simulations behind ``apogen report guidance``: the settings and the dissertation's values of
the chapter 5/6 examples and the section 8.1 campaigns, the picklable runs handed to worker
processes (an example, a re-run of an unsettled campaign sample), and the statistics of one
example row or one campaign.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from apogen.harness.campaign import runner as C
from apogen.harness.sim.closed_loop import Scenario, coast_matrix, generated_stm, simulate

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
                     "dissertation_settle": 2620.0, "dissertation_effort": 16.94},
    ("cwh", "aapf"): {"table": "6-1", "x0": [750.0, 0.0, -500.0], "xd0": [0.5, 2.0, 0.0],
                      "dissertation_settle": 1715.0, "dissertation_effort": 8.63},
    ("saa", "apf"): {"table": "5-2", "x0": [0.3, -0.2, -0.15], "xd0": [0.0, 0.0, 0.0],
                     "dissertation_settle": 22.7, "dissertation_effort": None},
    ("saa", "aapf"): {"table": "6-2", "x0": [0.3, -0.2, -0.15], "xd0": [0.0, 0.0, 0.0],
                      "dissertation_settle": 20.1, "dissertation_effort": None},
}
#: section 8.1 (text under Tables 8-1, 8-2): means over the campaign
DISSERTATION_MC = {"cwh": {"apf": (8.60, 1315.0), "aapf": (4.12, 1209.0)},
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
           "dissertation_settle_time": ex["dissertation_settle"], "dissertation_effort": ex["dissertation_effort"]}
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
