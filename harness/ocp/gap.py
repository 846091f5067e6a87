"""The optimality gap of the fast methods on the linear CWH model: how far the two-burn TPBVP, the
APF, the AAPF (both readings of its T), their firing-margin variants and the LQ law (both readings
of its weights) are from the bounded-thrust optimum, in effort and in time, and what each costs to
plan.

Cases: the Table 4-1 rendezvous (its LVLH state computed from the inertial states, n of the
target's osculating orbit), the Table 5-1 and Table 6-1 examples (n = 0.0012 rad/s), and
``n_samples`` initial conditions drawn exactly as the section 8.1 CWH campaign
(``cwh_sample(2011, i)``, n = 0.0012 rad/s). The 14 static obstacles of section 8.1 are present
for every case (the generated laws are built for them).

Methods, each flown on the linear CWH model with the exact STM over the control period (the
generated ``apo_cwh_stm`` for the coast; the laws are the generated C through cffi):

* ``two_burn``: the generated ``apo_cwh_tpbvp`` impulses at t = 0 and t = T_h, coasting between;
  the horizon T_h is the AAPF's T of the case (1000 s, Tables 8-1 / 6-1), the horizon its
  velocity profile is built on. Its impulses are not bounded (the TPBVP ignores the actuator);
  ``max_impulse_m_s`` says when one exceeds what the actuator gives in one period (1 m/s).
  ``effort_at_min_time``: its cost at the optimum's minimum time (cheap, one more call).
* ``apf``, ``aapf_fixed`` (T fixed), ``aapf_ttg`` (T - t, never below 0.1 T): the closed loops
  of section 8.1 (``apogen.harness.sim.closed_loop.simulate``): dt = 1 s, impulses bounded
  ``||dv||_2 <= 1 m/s``, gains of the generation, settling radius 10 m, t_max 6000 s (8000 s for
  the Table 5-1 / 6-1 examples, as ``apogen report guidance``).
* ``apf_margin``, ``aapf_margin_fixed``, ``aapf_margin_ttg``: the same loops with the laws'
  firing-margin variants (``apo_cwh_apf_margin_step``, ``apo_cwh_aapf_margin_step``, the
  generation's ``fire_margin``; the AAPF hands over to the APF margin step), P = I as the APF row.
* ``lq``: u = -K x with the generated ``apo_lq_rendezvous_gain``: the section 4.3.3 weights read
  in canonical units (DU = R_E, TU = sqrt(DU^3/GM), the reading the magnitudes of Figure 4-4
  support, ``apogen.harness.ocp.rendezvous.lq``) and converted to SI (``canonical_weights``),
  designed for n = 0.0010830778 rad/s and flown on the case's n; **receding horizon**: the time to
  go is held at t_f = 500 s, so K = K(500 s) is constant (it equals the infinite-horizon gain to
  many digits; a shrinking time to go would leave only the velocity gain once t > 500 s). The
  thrust is saturated **per axis** at 1 m/s^2 and held over the control period (zero-order hold,
  exact Gamma); effort ``sum ||u||_1 dt`` (m/s). Closed-loop time constants of 27 to 76 s
  (``lq_spectral_radius`` at dt = 1 s in the result).
* ``lq_si``: the same law with ``apo_lq_rendezvous_si_gain``, the weights read in SI (m, m/s):
  time constants of 0.03 to 0.1 s, so at the campaign's dt = 1 s the sampled loop is unstable
  (``lq_si_spectral_radius``); ``lq_si_fine`` flies it at dt = 0.02 s, where the unsaturated
  sampled loop is stable.

The optimum (``apogen.harness.ocp.cwh``, CasADi Opti + IPOPT, exact zero-order-hold transcription on
N equal intervals): for every method row, the minimum ``int ||u||_1 dt`` over the **same time** as
the method (its settling time; two-burn: its horizon), from the same state to the origin **at
rest** (a rendezvous, stricter than the methods' 10 m ball: ``residual_speed_m_s`` is the speed
each method still has on entering it), with ``|f_i| <= 1 m/s^2`` per LVLH axis. That bound is the
box that contains what the impulsive laws can do in one control period: ``||dv||_2 <= 1 m/s``
per 1 s implies ``|dv_i| <= 1 m/s``, which constant thrust of 1 m/s^2 per axis delivers over the
period. ``optimal_time`` is the minimum time with that bound. A method that settles sooner than
the optimum's minimum time (possible: it only enters the ball, and an impulse moves the position
a full period earlier than thrust does) is compared with the optimum over 1.001 times the minimum
time (``optimal_horizon_s`` gives the horizon used). Its error is the
control class (burns spread over whole intervals), first order in 1/N (about 1 to 2.5 % at
N = 100 for horizons of 3000 s, see ``refinement``), so each row also has the Richardson estimate
``2 E_N - E_N/2`` of the continuous-time optimum (``optimal_effort_richardson``,
``ratio_richardson``): ratios near 1 should be read against it. The row ``optimal`` is the optimum itself: its
minimum time, and its effort the minimum effort over 1.001 times that time (the fuel-optimal
among the near-time-optimal plans); ``effort_at_aapf_T`` there is the minimum effort over the
two-burn horizon.

Obstacles: the optimum is **not** constrained by them (it is then a lower bound on any
constrained optimum, so the ratios below are upper bounds on the gap to a constrained optimum).
For every optimal path the minimum distance to the 14 obstacles is evaluated at ten points per
interval (``optimal_min_obstacle_m``); the summary counts the paths that come within the hit
radius (10 m) and within the 50 m the campaign's sampling keeps the start away.

Plan cost (``plan_cost_s``): generated C time per call times the calls a plan makes (the step
functions once per control instant up to settling; the two-burn one TPBVP call; the receding LQ
one gain call). Per-call times: for the kernels the committed benchmark gives (docs/kernels.md,
gcc -O2 on this machine's 2 cores: cwh_tpbvp 27.6 ns, the LQ gains 135 ns) those figures;
for the guidance steps, not benchmarked, the cffi call is timed here (20000 calls) less the cffi
overhead, estimated as the timed cffi call of ``apo_cwh_stm`` less its benchmarked 21.3 ns
(``per_call_ns`` in the result, with its source). ``optimal_solve_s`` is IPOPT's wall time of the
row's optimal solve (the min-time solve for the row ``optimal``).
"""
from __future__ import annotations

import math
import time

import numpy as np

from apogen.harness.ocp import cwh
# at rest: within 1 m of the origin and 1 cm/s, and staying there to the end of the run
from apogen.harness.ocp.planner_loop import SETTLE_POS_M as REST_POS_M, SETTLE_SPEED_M_S as REST_SPEED_M_S

METHODS = ("two_burn", "apf", "apf_margin", "aapf_fixed", "aapf_ttg", "aapf_margin_fixed", "aapf_margin_ttg", "lq",
           "lq_si", "lq_si_fine", "planner", "optimal")
#: the impulsive plans (compared with the bounded-thrust optimum: impulses are less constrained)
IMPULSIVE = ("two_burn", "apf", "apf_margin", "aapf_fixed", "aapf_ttg", "aapf_margin_fixed", "aapf_margin_ttg")
#: the APF/AAPF rows: (law, horizon reading) of ``_fly_pf``
PF_ROWS = {"apf": ("apf", "fixed"), "apf_margin": ("apf_margin", "fixed"), "aapf_fixed": ("aapf", "fixed"),
           "aapf_ttg": ("aapf", "time_to_go"), "aapf_margin_fixed": ("aapf_margin", "fixed"),
           "aapf_margin_ttg": ("aapf_margin", "time_to_go")}
#: the LQ rows: (generated instance lq_NAME_gain, control period s)
LQ_ROWS = {"lq": ("rendezvous", 1.0), "lq_si": ("rendezvous_si", 1.0), "lq_si_fine": ("rendezvous_si", 0.02)}
N_CWH = 0.0012
T_AAPF = 1000.0
FLOOR_FRACTION = 0.1
DT = 1.0
DT_LQ_FINE = 0.02
F_MAX = 1.0          # m/s^2 per axis: the box containing ||dv||_2 <= 1 m/s per 1 s period
SETTLE = 10.0
HIT = 10.0
CLEAR = 50.0
T_MAX = 6000.0
T_MAX_EXAMPLE = 8000.0
#: committed benchmark figures (docs/kernels.md, gcc -O2, ns per call); the two LQ instances are the
#: same straight-line code with other constants
BENCH_NS = {"cwh_stm": 21.3, "cwh_tpbvp": 27.6, "cwh_twoburn_cost": 35.9, "lq_rendezvous_gain": 135.0,
            "lq_rendezvous_si_gain": 135.0}


# -- cases ---------------------------------------------------------------------------------------
def cases(n_samples: int = 100, seed: int = 2011) -> list[dict]:
    """The gap's cases: {"case", "x0" (6,) [m, m/s], "n" rad/s, "t_max" s}."""
    from apogen.harness.campaign.runner import cwh_sample
    from apogen.harness.report.guidance_runs import EXAMPLES

    x41, n41 = cwh.table_4_1_state()
    out = [{"case": "table_4_1", "x0": x41, "n": n41, "t_max": T_MAX}]
    for key, name in ((("cwh", "apf"), "table_5_1"), (("cwh", "aapf"), "table_6_1")):
        ex = EXAMPLES[key]
        out.append({"case": name, "x0": np.concatenate([ex["x0"], ex["xd0"]]).astype(float), "n": N_CWH,
                    "t_max": T_MAX_EXAMPLE})
    for i in range(n_samples):
        s = cwh_sample(seed, i)
        out.append({"case": f"mc_{i:03d}", "x0": np.concatenate([s["x0"], s["xd0"]]), "n": N_CWH, "t_max": T_MAX})
    return out


# -- flights -------------------------------------------------------------------------------------
def _fly_pf(case, law, horizon, lib):
    """One APF / AAPF closed loop (the generated C of ``lib``; ``law`` a method of
    ``apogen.harness.build.laws.METHODS``) to the case's t_max: its effort, time and obstacle
    distance to settling (10 m), and when it comes to rest for good."""
    from apogen.harness.build.laws import CLaw
    from apogen.harness.campaign.runner import OBSTACLES_14, TABLE_8
    from apogen.harness.sim.closed_loop import Scenario, generated_stm, simulate

    x0 = case["x0"]
    method = law.removesuffix("_margin")
    variant = law[len(method):]
    kw = dict(model="cwh", method=method, x0=x0[:3], xd0=x0[3:], dt=DT, t_max=case["t_max"], hit_radius=HIT, P=np.eye(3), horizon=horizon, n=case["n"], obstacles=OBSTACLES_14)
    if method == "aapf":
        kw.update(T=T_AAPF, theta0=TABLE_8["cwh"]["theta0"])
        if horizon == "time_to_go":
            kw["t_floor"] = FLOOR_FRACTION * T_AAPF
    sc = Scenario(**kw)
    phi, _ = generated_stm("cwh", DT, n=case["n"], lib=lib)
    try:
        r = simulate(lambda model, meth: CLaw(model, meth + variant, lib), sc, phi)
    except RuntimeError as exc:
        return {"error": str(exc)}
    settled = r.settle_time is not None
    k = int(round(r.settle_time / DT)) if settled else len(r.t) - 1
    dmin = float(np.sqrt(((r.x[:k + 1, None, :] - OBSTACLES_14[None]) ** 2).sum(axis=2)).min())
    kr = rest_index(r.x, r.xd, r.xd + r.dv)
    return {"effort": r.cost_at_settle if settled else r.final_effort,
            "time": r.settle_time, "settled": settled, "steps": k,
            "residual_speed_m_s": float(np.linalg.norm(r.xd[k])) if settled else None,
            "min_obstacle_m": dmin, "hit": dmin < HIT, "handover_time": r.handover_time,
            **_at_rest(None if kr is None else float(r.t[kr]), None if kr is None else float(r.effort[kr]))}


def rest_index(x, *speeds) -> int | None:
    """The first instant from which every later one of the run is at rest: ``x`` (K, 3) positions
    (m), ``speeds`` (K, 3) velocities (m/s) each of which must be within the bound (before and
    after an impulse); None when the last one is not at rest."""
    ok = np.linalg.norm(x, axis=1) <= REST_POS_M
    for v in speeds:
        ok &= np.linalg.norm(v, axis=1) <= REST_SPEED_M_S
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return 0 if bad.size == 0 else int(bad[-1]) + 1


def _at_rest(time_s, effort):
    """The at-rest figures of a flight: the time from which it stays at rest (s) and the effort
    spent before it (m/s); None for both when it never comes to rest."""
    return {"at_rest": time_s is not None, "time_at_rest": time_s, "effort_at_rest": effort}


def _fly_two_burn(case, lib, T_h):
    """The generated TPBVP's impulses at 0 and T_h, coasting with the generated STM in 1 s steps."""
    x0, n = case["x0"], case["n"]
    st, dvi, dvf = lib.functions["cwh_tpbvp"](n, T_h, x0[:3], x0[3:], np.zeros(3))
    if st != 0:
        return {"error": f"apo_cwh_tpbvp status {st}", "effort": None, "time": T_h, "settled": False}
    sp, phi = lib.functions["cwh_stm"](n, DT)
    s = x0.copy()
    s[3:] += dvi
    for _ in range(int(round(T_h / DT))):
        s = phi @ s
    s[3:] += dvf
    effort = float(np.abs(dvi).sum() + np.abs(dvf).sum())
    rest = _at_rest(float(T_h), effort) if rest_index(s[None, :3], s[None, 3:]) is not None else _at_rest(None, None)
    return {"effort": effort, "time": float(T_h), "settled": True, "steps": 1,
            "miss_position_m": float(np.linalg.norm(s[:3])), "miss_velocity_m_s": float(np.linalg.norm(s[3:])),
            "max_impulse_m_s": float(max(np.linalg.norm(dvi), np.linalg.norm(dvf))),
            "residual_speed_m_s": float(np.linalg.norm(s[3:])), **rest}


def lq_gain(lib, tau: float = cwh.TF_433, instance: str = "rendezvous") -> np.ndarray:
    """K(tau) of the generated ``apo_lq_INSTANCE_gain``."""
    st, S, K = lib.functions[f"lq_{instance}_gain"](float(tau))
    if st != 0:
        raise RuntimeError(f"apo_lq_{instance}_gain status {st}")
    return np.asarray(K, float).reshape(3, 6)


def canonical_weights(lq_config=None) -> tuple:
    """(q, r, sf) diagonals in SI (state m, m/s; control m/s^2; time s) of the 4.3.3 weights
    (``lq_config``, default the ``rendezvous_si`` instance, whose numbers are the printed ones) read
    in canonical units: with L = DU, tau = TU, the cost 1/2 e_f'Sf e_f + 1/2 int (e'Qe + w'Rw) dt/tau
    of e = [r/L; v tau/L], w = u tau^2/L. Scaled by a common factor so that R is 1: the gain
    K = R^-1 B'S does not change when Q, R and Sf are scaled together. The default ``rendezvous``
    instance holds these numbers."""
    from apogen.config import DEFAULT_LTI_LQ
    from apogen.harness.ocp.rendezvous import lq_units

    c = lq_config or next(x for x in DEFAULT_LTI_LQ if x.name == "rendezvous_si")
    L, tau = lq_units("canonical")
    sx = np.array([1 / L] * 3 + [tau / L] * 3) ** 2
    q = np.asarray(c.q) * sx / tau
    r = np.asarray(c.r) * (tau ** 2 / L) ** 2 / tau
    sf = np.asarray(c.sf) * sx
    k = 1.0 / float(r.max())
    return tuple(map(float, q * k)), tuple(map(float, r * k)), tuple(map(float, sf * k))


def fly_lq(x0s, n, dt: float, t_max, K, f_max: float = F_MAX) -> list[dict]:
    """u = clip(-K x, -f_max, f_max) per axis, held over dt (exact Phi, Gamma of each start's n),
    for many starts at once (rows of x0s; ``n`` and ``t_max`` scalars or one per start), each to
    its t_max. Settling is its first instant with ||r|| <= 10 m; effort to settling
    ``sum ||u||_1 dt`` [m/s] (the whole run's when it never settles); and the at-rest figures
    (``time_at_rest``, ``effort_at_rest``: from when it stays at rest to the end of its run)."""
    X0 = np.array(x0s, float).reshape(-1, 6)
    m = len(X0)
    t_max = np.broadcast_to(np.asarray(t_max, float), (m,))
    nn = np.broadcast_to(np.asarray(n, float), (m,))
    out = [None] * m
    for nv in np.unique(nn):
        idx = np.flatnonzero(nn == nv)
        for i, r in zip(idx, _fly_lq_one_n(X0[idx], float(nv), dt, t_max[idx], K, f_max)):
            out[i] = r
    return out


def _fly_lq_one_n(X, n, dt, t_max, K, f_max):
    m = len(X)
    Phi, Gam = cwh.zoh(n, dt)
    PhiT, GamT, KT = Phi.T.copy(), Gam.T.copy(), K.T.copy()
    eff = np.zeros(m)
    settle = np.full(m, np.nan)
    speed = np.full(m, np.nan)
    eff_settle = np.zeros(m)
    steps = np.zeros(m, int)
    # the instant from which each run stays at rest (the one after its last instant off rest)
    rest_k = np.zeros(m, int)
    eff_rest = np.zeros(m)
    active = np.arange(m)
    kmax = int(math.floor(t_max.max() / dt + 1e-9))
    r2 = SETTLE ** 2
    Xa = X.copy()
    for k in range(kmax + 1):
        p2 = (Xa[:, :3] ** 2).sum(axis=1)
        hit = (p2 <= r2) & np.isnan(settle[active])
        if hit.any():
            j = active[hit]
            settle[j] = k * dt
            speed[j] = np.linalg.norm(Xa[hit, 3:], axis=1)
            eff_settle[j] = eff[j]
            steps[j] = k
        over = k * dt >= t_max[active] - 1e-9
        U = np.clip(-(Xa @ KT), -f_max, f_max)
        moving = (p2 > REST_POS_M ** 2) | ((Xa[:, 3:] ** 2).sum(axis=1) > REST_SPEED_M_S ** 2)
        if over.any():
            j = active[over]
            steps[j[np.isnan(settle[j])]] = k
            rest_k[j[moving[over]]] = -1  # off rest at its last instant: never at rest for good
            keep = ~over
            active, Xa, U, moving = active[keep], Xa[keep], U[keep], moving[keep]
            if active.size == 0:
                break
        eff[active] += np.abs(U).sum(axis=1) * dt
        rest_k[active[moving]] = k + 1
        eff_rest[active[moving]] = eff[active[moving]]
        Xa = Xa @ PhiT + U @ GamT
    out = []
    for i in range(m):
        ok = bool(np.isfinite(settle[i]))
        rest = _at_rest(rest_k[i] * dt, float(eff_rest[i])) if rest_k[i] >= 0 else _at_rest(None, None)
        out.append({"effort": float(eff_settle[i] if ok else eff[i]), "time": float(settle[i]) if ok else None,
                    "settled": ok, "steps": int(steps[i]), "residual_speed_m_s": float(speed[i]) if ok else None,
                    **rest})
    return out


def planner_function(gen: str | None = None):
    """``apo_cwh_plan`` of the generated folder ``gen`` when it has it, else of the cached
    generation with ``[planner] enabled = true`` (the default tree does not contain it)."""
    from apogen.harness.build.laws import library
    from apogen.harness.sim.planner_guidance import planner_generation

    lib = library(gen)
    if "cwh_plan" not in lib.functions:
        lib = library(str(planner_generation()))
    return lib.functions["cwh_plan"]


def fly_planner(cs, gen: str | None, ns: dict) -> dict:
    """The planner row's flights, case name -> flight: ``apogen.harness.ocp.planner_loop`` with the
    guidance the plant flies (``LawPlanFn``: the planner scenario's thrust margin, then the full
    bound, then the previous plan's next interval), |f_i| <= 1 m/s^2 per axis, dt = 1 s, arrival at
    ``planner_loop.TIME_FACTOR`` times the case's minimum time on the 1 s grid, held 100 s after; settled = at
    rest at the arrival and through the hold. ``optimal_effort_grid_1s``: the LP optimum at rest on
    the 1 s grid over the same time. Adds the planner's ns per call to ``ns``."""
    from apogen.harness.ocp import planner_loop as pl
    from apogen.harness.sim.scenarios import SCENARIOS

    fn = planner_function(gen)
    count = [0]

    def counted(*args):
        count[0] += 1
        return fn(*args)

    x, g, b = np.array([400.0, -300.0, 200.0, 0.1, 0.2, -0.1]), np.zeros(3), np.full(3, F_MAX)
    ns["cwh_plan"] = _time_raw(fn, (N_CWH, x, g, 600.0, DT, b, -b), 50)
    ns["source"] += "; cwh_plan timed through its cffi wrapper (a 600 s plan), overhead included"
    out = {}
    for c in cs:
        count[0] = 0
        plan = pl.LawPlanFn(counted, SCENARIOS["planner"].thrust_margin)
        r = pl.fly_cases(plan, [c], dt=DT, f_act=F_MAX)["rows"][0]
        out[c["case"]] = {"effort": r["effort_m_s"], "time": r["T_s"], "settled": r["settled"],
                          "steps": int(round(r["T_s"] / DT)), "calls": count[0],
                          "residual_speed_m_s": r["miss_speed_m_s"], "miss_position_m": r["miss_position_m"],
                          "miss_velocity_m_s": r["miss_speed_m_s"], "optimal_effort_grid_1s": r["optimum_m_s"],
                          "full_bound_plans": plan.law.full_bound, "refused_plans": plan.law.no_plan,
                          **(_at_rest(r["T_s"], r["effort_m_s"]) if r["settled"] else _at_rest(None, None))}
    return out


# -- per-call timing -----------------------------------------------------------------------------
def _time_raw(fn, args, reps=20000) -> float:
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(reps):
            fn(*args)
        best = min(best, (time.perf_counter() - t0) / reps)
    return best * 1e9


def per_call_ns(lib, reps: int = 20000) -> dict:
    """ns per call of the generated functions a plan uses, with the source of each figure."""
    from apogen.harness.build.laws import CLaw
    from apogen.harness.campaign.runner import OBSTACLES_14

    ffi = lib.ffi
    phi = np.zeros(36)
    stm = lib.lib.apo_cwh_stm
    p = ffi.cast("double *", ffi.from_buffer(phi))
    t_stm = _time_raw(stm, (N_CWH, 1.0, p), reps)
    overhead = max(t_stm - BENCH_NS["cwh_stm"], 0.0)
    out = {"cffi_overhead_ns": overhead,
           "source": "benchmark figures of docs/kernels.md for cwh_tpbvp and the LQ gains; the guidance steps "
                     "timed through cffi here less the cffi overhead (timed apo_cwh_stm less its 21.3 ns)"}
    out["cwh_tpbvp"] = BENCH_NS["cwh_tpbvp"]
    for inst, _ in LQ_ROWS.values():
        out[f"lq_{inst}_gain"] = BENCH_NS[f"lq_{inst}_gain"]
    x, xd = np.array([400.0, -300.0, 200.0]), np.array([0.1, 0.2, -0.1])
    for method in dict.fromkeys(law for law, _ in PF_ROWS.values()):
        law = CLaw("cwh", method, lib)
        if law.base == "aapf":
            from apogen.harness.campaign.runner import TABLE_8

            law.init(n=N_CWH, T=T_AAPF, theta0=TABLE_8["cwh"]["theta0"])
        else:
            law.init()
        law.step(DT, x, xd, np.zeros(3), np.zeros(3), OBSTACLES_14, None, np.eye(3))  # builds the pointers
        args = (law._cstate, DT, *law._ptrs) if law._with_dt else (law._cstate, *law._ptrs)
        out[f"cwh_{method}_step"] = max(_time_raw(law._call, args, reps) - overhead, 0.0)
        if method == "aapf":
            hz = lib.lib.apo_cwh_aapf_horizon
            out["cwh_aapf_horizon"] = max(_time_raw(hz, (law._cstate, 500.0), reps) - overhead, 0.0)
    return out


# -- the optimum ---------------------------------------------------------------------------------
def _min_obstacle_distance(sol, n, obstacles, sub: int = 10) -> float:
    """Min distance [m] of the held-control path to the obstacles, ``sub`` points per interval."""
    h = sol.T / sol.N
    Ps, Gs = cwh.zoh(n, h / sub)
    X = sol.x[:-1].copy()
    d = np.inf
    for j in range(sub):
        d = min(d, float(np.sqrt(((X[:, None, :3] - obstacles[None]) ** 2).sum(axis=2)).min()))
        X = X @ Ps.T + sol.u @ Gs.T
    return min(d, float(np.linalg.norm(sol.x[-1, :3][None] - obstacles, axis=1).min()))


class _Optimum:
    """Min-time and min-effort solves of one case, reused across its rows."""

    def __init__(self, case, N, obstacles, richardson=True):
        self.case, self.N, self.obstacles, self.richardson = case, N, obstacles, richardson
        x0, n = case["x0"], case["n"]
        self.mt = cwh.min_time(x0, n, F_MAX, N, check=False)
        self.T_star = self.mt.T if self.mt.ok else None
        self._cache = {}

    def effort(self, T):
        """(effort m/s on N intervals, horizon used s, IPOPT s, status, min obstacle distance m,
        Richardson estimate 2 E_N - E_N/2 m/s) over T (or 1.001 T*)."""
        if T is None or self.T_star is None:
            return None
        Th = max(float(T), 1.001 * self.T_star)
        key = round(Th, 9)
        if key not in self._cache:
            x0, n = self.case["x0"], self.case["n"]
            s = cwh.min_effort(x0, n, Th, F_MAX, self.N, check=False)
            h = cwh.min_effort(x0, n, Th, F_MAX, self.N // 2, check=False) if self.richardson else None
            rich = 2 * s.value - h.value if (h is not None and s.ok and h.ok) else None
            self._cache[key] = (s.value if s.ok else None, Th, s.solve_s + (h.solve_s if h else 0.0), s.status,
                                _min_obstacle_distance(s, n, self.obstacles) if s.ok else None, rich)
        return self._cache[key]


# -- the table -----------------------------------------------------------------------------------
def _ratio(a, b):
    if a is None or b is None or not (b > 0) or not math.isfinite(a):
        return None
    return float(a / b)


def gap(quick: bool = False, n_samples: int = 100, progress=None, gen: str | None = None) -> dict:
    """The optimality-gap table. ``quick``: the Table 4-1 case, the two examples and 2 campaign
    samples on a coarse optimum grid (N = 40), no Richardson solves, the ``lq_si_fine`` runs cut at
    600 s; otherwise
    N = 100 and ``n_samples`` samples.
    ``progress``: a callable taking one message string (or None). ``gen``: the generated folder
    whose C is flown (None: the default generation)."""
    from apogen.harness.build.laws import library
    from apogen.harness.campaign.runner import OBSTACLES_14

    t_start = time.perf_counter()
    say = progress or (lambda msg: None)
    lib = library(gen)
    N = 40 if quick else 100
    cs = cases(2 if quick else n_samples)
    ns = per_call_ns(lib, 2000 if quick else 20000)
    gains = {inst: lq_gain(lib, instance=inst) for inst, _ in LQ_ROWS.values()}
    # the unsaturated sampled loops' spectral radii, per instance and control period
    rho = {}
    for inst, dt in LQ_ROWS.values():
        P, G = cwh.zoh(N_CWH, dt)
        rho.setdefault(inst, {})[f"dt={dt:g}s"] = float(np.abs(np.linalg.eigvals(P - G @ gains[inst])).max())
    say(f"gap: {len(cs)} cases, optimum on N = {N} intervals")

    # the LQ flights, vectorised over the cases (quick: the fine-period run stops at 600 s)
    lq_res = {}
    for name, (inst, dt) in LQ_ROWS.items():
        tm = [min(c["t_max"], 600.0) if (quick and dt < DT) else c["t_max"] for c in cs]
        res = fly_lq([c["x0"] for c in cs], [c["n"] for c in cs], dt, tm, gains[inst])
        for c, r in zip(cs, res):
            lq_res[(c["case"], name)] = r
    say(f"gap: LQ flights done ({time.perf_counter() - t_start:.1f} s)")
    planner_res = fly_planner(cs, gen, ns)
    say(f"gap: planner flights done ({time.perf_counter() - t_start:.1f} s)")

    rows = []
    ipopt_total = 0.0
    for ic, case in enumerate(cs):
        opt = _Optimum(case, N, OBSTACLES_14, richardson=not quick)
        ipopt_total += opt.mt.solve_s + opt.mt.extra.get("start_solve_s", 0.0)
        flights = {"two_burn": _fly_two_burn(case, lib, T_AAPF),
                   **{m: _fly_pf(case, law, horizon, lib) for m, (law, horizon) in PF_ROWS.items()},
                   **{m: lq_res[(case["case"], m)] for m in LQ_ROWS}, "planner": planner_res[case["case"]]}
        if opt.T_star is not None:
            flights["two_burn"]["effort_at_min_time"] = _two_burn_cost(lib, case, opt.T_star)
        for method, f in flights.items():
            o = opt.effort(f.get("time")) if f.get("settled") else None
            o_rest = opt.effort(f.get("time_at_rest")) if f.get("at_rest") else None
            calls = _calls(method, f)
            row = {"case": case["case"], "method": method, "effort": f.get("effort"), "time": f.get("time"),
                   "optimal_effort": o[0] if o else None, "optimal_time": opt.T_star,
                   "plan_cost_s": _plan_cost(method, f, ns), "optimal_solve_s": o[2] if o else None,
                   "optimal_horizon_s": o[1] if o else None, "optimal_status": o[3] if o else None,
                   "optimal_min_obstacle_m": o[4] if o else None, "settled": bool(f.get("settled")),
                   "optimal_effort_richardson": o[5] if o else None, "calls": calls}
            row.update({"at_rest": bool(f.get("at_rest")), "time_at_rest": f.get("time_at_rest"),
                        "effort_at_rest": f.get("effort_at_rest"),
                        "optimal_effort_at_rest": o_rest[0] if o_rest else None})
            row["ratio_at_rest"] = _ratio(row["effort_at_rest"], row["optimal_effort_at_rest"])
            row["time_ratio_at_rest"] = _ratio(row["time_at_rest"], row["optimal_time"])
            for k in ("residual_speed_m_s", "min_obstacle_m", "hit", "max_impulse_m_s", "effort_at_min_time",
                      "miss_position_m", "miss_velocity_m_s", "handover_time", "error", "optimal_effort_grid_1s",
                      "refused_plans", "full_bound_plans"):
                if k in f:
                    row[k] = f[k]
            row["ratio"] = _ratio(row["effort"], row["optimal_effort"])
            row["time_ratio"] = _ratio(row["time"], row["optimal_time"])
            row["ratio_richardson"] = _ratio(row["effort"], row["optimal_effort_richardson"])
            ipopt_total += (o[2] if o else 0.0) + (o_rest[2] if o_rest and o_rest is not o else 0.0)
            rows.append(row)
        # the optimum itself
        o = opt.effort(opt.T_star)
        oT = opt.effort(T_AAPF)
        rows.append({"case": case["case"], "method": "optimal", "effort": o[0] if o else None, "time": opt.T_star,
                     "optimal_effort": o[0] if o else None, "optimal_time": opt.T_star,
                     "plan_cost_s": opt.mt.solve_s, "optimal_solve_s": opt.mt.solve_s,
                     "optimal_horizon_s": o[1] if o else None, "optimal_status": opt.mt.status,
                     "optimal_min_obstacle_m": o[4] if o else None, "settled": opt.T_star is not None,
                     "effort_at_aapf_T": oT[0] if oT else None, "ratio": 1.0 if o else None,
                     "optimal_effort_richardson": o[5] if o else None, "ratio_richardson": None,
                     "time_ratio": 1.0 if o else None, "calls": None, "at_rest": o is not None,
                     "time_at_rest": opt.T_star, "effort_at_rest": o[0] if o else None,
                     "optimal_effort_at_rest": o[0] if o else None, "ratio_at_rest": 1.0 if o else None,
                     "time_ratio_at_rest": 1.0 if o else None,
                     "min_time_effort_m_s": opt.mt.extra.get("effort_m_s")})
        if o:
            ipopt_total += o[2] + (oT[2] if oT else 0.0)
        if (ic + 1) % 10 == 0 or ic + 1 == len(cs):
            say(f"gap: {ic + 1}/{len(cs)} cases ({time.perf_counter() - t_start:.1f} s)")

    summary = summarize(rows)
    out = {"rows": rows, "summary": summary, "per_call_ns": ns, "N": N, "f_max_m_s2": F_MAX,
           "lq_spectral_radius": rho["rendezvous"], "lq_si_spectral_radius": rho["rendezvous_si"],
           "n_cases": len(cs),
           "ipopt_total_s": ipopt_total, "wall_s": time.perf_counter() - t_start}
    if not quick:
        out["refinement"] = refinement(cs[:3], lib)
    out["notes"] = notes(out)
    out["wall_s"] = time.perf_counter() - t_start
    return out


def _two_burn_cost(lib, case, T):
    x0 = case["x0"]
    st, c = lib.functions["cwh_twoburn_cost"](case["n"], float(T), x0[:3], x0[3:], np.zeros(3))
    return float(c[0]) if st == 0 else None


def _calls(method, f):
    if method == "two_burn":
        return {"cwh_tpbvp": 1}
    if method in LQ_ROWS:
        return {f"lq_{LQ_ROWS[method][0]}_gain": 1}
    if method == "planner":
        return {"cwh_plan": int(f.get("calls") or 0)}
    k = int(f.get("steps") or 0)
    law, horizon = PF_ROWS[method]
    c = {f"cwh_{law}_step": k}
    if horizon == "time_to_go":
        c["cwh_aapf_horizon"] = k
    return c


def _plan_cost(method, f, ns):
    """Seconds of generated C for the plan (see the module docstring)."""
    if method == "optimal":
        return None
    c = _calls(method, f)
    return float(sum(ns[k] * v for k, v in c.items()) * 1e-9)


def refinement(cs, lib, grids=(50, 100, 200, 400)) -> list[dict]:
    """Min effort over the APF's settling time of the first cases on refined grids: the gap's N is
    converged when these agree."""
    out = []
    for case in cs:
        f = _fly_pf(case, "apf", "fixed", lib)
        if not f.get("settled"):
            continue
        vals = []
        for N in grids:
            s = cwh.min_effort(case["x0"], case["n"], f["time"], F_MAX, N, check=False)
            vals.append({"N": N, "value": s.value, "status": s.status, "solve_s": s.solve_s})
        out.append({"case": case["case"], "T_s": f["time"], "grids": vals})
    return out


def _stats(v):
    v = [x for x in v if x is not None and math.isfinite(x)]
    if not v:
        return None, None
    return float(np.median(v)), float(max(v))


def summarize(rows) -> dict:
    """Per method: median and worst ratio effort / optimal effort and time / optimal time, the
    count of rows where the method spends less than the bounded optimum (``n_beats_optimum``),
    unsettled runs, and the optimal paths within 10 m / 50 m of an obstacle."""
    out = {}
    for m in METHODS:
        r = [x for x in rows if x["method"] == m]
        if not r:
            continue
        med_e, worst_e = _stats([x["ratio"] for x in r])
        med_t, worst_t = _stats([x["time_ratio"] for x in r])
        med_r, worst_r = _stats([x.get("ratio_richardson") for x in r])
        obs = [x.get("optimal_min_obstacle_m") for x in r if x.get("optimal_min_obstacle_m") is not None]
        out[m] = {"n": len(r), "median_effort_ratio": med_e, "worst_effort_ratio": worst_e,
                  "median_time_ratio": med_t, "worst_time_ratio": worst_t,
                  "median_effort_ratio_richardson": med_r, "worst_effort_ratio_richardson": worst_r,
                  "n_beats_optimum": int(sum(1 for x in r if x["ratio"] is not None and x["ratio"] < 1.0 - 1e-9)),
                  "n_beats_optimum_richardson": int(sum(1 for x in r if x.get("ratio_richardson") is not None
                                                        and x["ratio_richardson"] < 1.0 - 1e-9)),
                  "unsettled": int(sum(1 for x in r if not x["settled"])),
                  **dict(zip(("median_effort_ratio_at_rest", "worst_effort_ratio_at_rest"),
                             _stats([x.get("ratio_at_rest") for x in r]))),
                  "median_time_ratio_at_rest": _stats([x.get("time_ratio_at_rest") for x in r])[0],
                  "n_at_rest": int(sum(1 for x in r if x.get("at_rest"))),
                  "n_beats_optimum_at_rest": int(sum(1 for x in r if x.get("ratio_at_rest") is not None
                                                     and x["ratio_at_rest"] < 1.0 - 1e-9)),
                  "hits": int(sum(1 for x in r if x.get("hit"))),
                  "optimal_within_10m": int(sum(1 for d in obs if d < HIT)),
                  "optimal_within_50m": int(sum(1 for d in obs if d < CLEAR)),
                  "median_plan_cost_s": _stats([x.get("plan_cost_s") for x in r])[0],
                  "median_optimal_solve_s": _stats([x.get("optimal_solve_s") for x in r])[0]}
    return out


def notes(res) -> list[str]:
    """Sentences computed from the numbers."""
    s = res["summary"]
    rows = res["rows"]
    out = []
    for m, v in s.items():
        if m == "optimal":
            continue
        if v["median_effort_ratio"] is not None and v["median_effort_ratio"] > 2:
            out.append(f"{m} is far from optimal: its effort is {v['median_effort_ratio']:.3g} times the bounded "
                       f"optimum's over the same time (median; worst {v['worst_effort_ratio']:.3g}).")
        elif v["median_effort_ratio"] is not None:
            out.append(f"{m}: effort {v['median_effort_ratio']:.3g} times the optimum's (median; worst "
                       f"{v['worst_effort_ratio']:.3g}), time {v['median_time_ratio']:.3g} times the minimum time.")
        if v["unsettled"]:
            out.append(f"{m}: {v['unsettled']} of {v['n']} runs never settled within 10 m (no ratio for them).")
        if m in IMPULSIVE and (v["n_beats_optimum"] or v["n_beats_optimum_richardson"]):
            out.append(f"{m}: in {v['n_beats_optimum']} of {v['n']} cases the impulsive plan spends less than the "
                       f"bounded-thrust optimum on the N = {res['N']} grid over the same time, in "
                       f"{v['n_beats_optimum_richardson']} less than its continuous-time (Richardson) estimate "
                       "(impulses are less constrained; the methods also stop at the 10 m ball, the optimum at rest "
                       "at the origin).")
    ref = [g for g in res.get("refinement", []) if len(g["grids"]) >= 2]
    if ref:
        d = [g["grids"][[x["N"] for x in g["grids"]].index(res["N"])]["value"] / g["grids"][-1]["value"] - 1
             for g in ref if res["N"] in [x["N"] for x in g["grids"]]]
        if d:
            out.append(f"grid: the N = {res['N']} optimum is {100 * min(d):.2g} to {100 * max(d):.2g} % above the "
                       f"N = {ref[0]['grids'][-1]['N']} one (first order in 1/N: the burns are spread over whole "
                       "intervals); the Richardson columns remove that to first order.")
    tb = [r for r in rows if r["method"] == "two_burn" and r.get("max_impulse_m_s") is not None]
    big = sum(1 for r in tb if r["max_impulse_m_s"] > 1.0)
    if tb:
        out.append(f"two_burn: {big} of {len(tb)} plans need an impulse above the 1 m/s the actuator gives in one "
                   "control period.")
    rl = res.get("lq_si_spectral_radius", {})
    if rl:
        out.append("lq_si: the 4.3.3 weights read in SI (state m, m/s), sampled at the campaign's 1 s, give spectral "
                   f"radius {rl.get('dt=1s', float('nan')):.3g} (unstable); at 0.02 s "
                   f"{rl.get('dt=0.02s', float('nan')):.3g}; saturated at 1 m/s^2 per axis its closed loop is a relay "
                   "that oscillates for many swings: a law no rendezvous would fly.")
    if "lq_spectral_radius" in res:
        out.append("lq: the same weights read in canonical units (the reading Figure 4-4 supports, the default "
                   "generated instance) give a law whose sampled loop at 1 s has spectral radius "
                   f"{res['lq_spectral_radius'].get('dt=1s', float('nan')):.4g}.")
    opt = s.get("optimal")
    if opt:
        n10 = sum(v["optimal_within_10m"] for k, v in s.items())
        out.append(f"the unconstrained optimal paths come within 10 m of an obstacle in {n10} of "
                   f"{sum(v['n'] for v in s.values())} optima (rows), within 50 m in "
                   f"{sum(v['optimal_within_50m'] for v in s.values())}.")
    return out


def histogram(gap_result: dict):
    """The histogram of effort / optimal effort per method (log x), a matplotlib ``Figure``
    (``ocp_gap_histogram.png`` of ``apogen report ocp --plots``)."""
    from matplotlib.ticker import LogFormatter, MaxNLocator

    from apogen.harness.sim.figures import new_figure

    rows = gap_result["rows"]
    methods = [m for m in METHODS if m != "optimal" and any(r["method"] == m for r in rows)]
    fig = new_figure((9, 2.2 * len(methods)))
    axes = fig.subplots(len(methods), 1, squeeze=False)[:, 0]
    allr = [r["ratio"] for r in rows if r["method"] in methods and r["ratio"] is not None and r["ratio"] > 0]
    lo, hi = (min(allr), max(allr)) if allr else (0.5, 2.0)
    lo, hi = min(lo, 0.9), max(hi, 1.1)
    bins = np.geomspace(lo, hi, 40)
    for ax, m in zip(axes, methods):
        v = [r["ratio"] for r in rows if r["method"] == m and r["ratio"] is not None and r["ratio"] > 0]
        uns = sum(1 for r in rows if r["method"] == m and not r["settled"])
        if v:
            ax.hist(v, bins=bins, color="tab:blue", edgecolor="black", linewidth=0.4, label="cases")
        else:
            ax.text(0.5, 0.5, "no ratio to show", transform=ax.transAxes, ha="center", va="center")
        ax.axvline(1.0, color="tab:red", linewidth=1.0, label="optimum (ratio 1)")
        ax.set_xscale("log")
        ax.set_xlim(bins[0], bins[-1])
        ax.xaxis.set_major_formatter(LogFormatter())  # plain numbers; minor ones over a few decades only
        ax.xaxis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(1.5, 0.5)))
        ax.set_ylabel("cases (count)")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        med = f"median {np.median(v):.3g}" if v else "no settled run"
        ax.set_title(f"{m}: {med}, n = {len(v)}" + (f", {uns} unsettled" if uns else ""), fontsize=9)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("effort / optimal effort over the same time, |f_i| <= 1 m/s^2 (ratio, log scale)")
    fig.tight_layout()
    return fig
