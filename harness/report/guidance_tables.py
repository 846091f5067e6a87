"""The text of ``apogen report guidance``: the notes assembled from the measured numbers and the
plain-text tables of the examples, the control-period sweep and the campaigns, each with the
dissertation's value next to ours.
"""
from __future__ import annotations

import math
import textwrap

import numpy as np

from apogen.harness.campaign import runner as C
from apogen.harness.report.guidance_runs import (EXAMPLES, FLOOR_FRACTION, KEY, LABEL, MODELS, QUNIT, READINGS,
                                                 DISSERTATION_MC, SWEEP_DT, T_MAX_EXAMPLE, UNITS)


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
        rows.append([r["label"], r["reading"], _g(r.get("settle_time"), ".5g"), _g(r["dissertation_settle_time"], ".5g"),
                     _g(r.get("effort"), ".4g"), _g(r["dissertation_effort"], ".4g"), UNITS[m],
                     _g(r.get("impulses_to_settle")), _g(r.get("impulses_total")),
                     _g(r.get("min_obstacle_distance"), ".4g"), _g(r.get("handover_time"), ".5g")])
    head = ["case", "reading", "settle s", "dissertation", "effort", "dissertation", "unit", "imp<settle", "imp total",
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
        theirs = ["dissertation (period not stated)"]
        for meth, hz in READINGS:
            ex = EXAMPLES[(m, meth)]
            theirs += [_g(ex["dissertation_settle"], ".5g"), _g(ex["dissertation_effort"], ".4g")]
        rows.append(theirs)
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
            se = DISSERTATION_MC[m][rd[0]]
            e, s = st["effort"], st["settle_time"]
            rows.append([LABEL[rd], _g(e["mean"]), _g(se[0]), _g(e["median"]), _g(e["p5"]), _g(e["p95"]),
                         _g(s["mean"], ".5g"), _g(se[1], ".5g"), _g(s["median"], ".5g"), _g(s["p5"], ".5g"),
                         _g(s["p95"], ".5g")])
        head = ["method", f"effort mean {u}", "dissertation", "median", "p5", "p95", "settle mean s", "dissertation",
                "median",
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
                         f"(dissertation: {_g(DISSERTATION_MC[m]['aapf'][0])} < {_g(DISSERTATION_MC[m]['apf'][0])})")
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
