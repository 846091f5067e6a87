"""The generated guidance steps against the NumPy truth model (apogen.harness.check.guidance_ref), per step.

Used by ``apogen validate`` (guidance rows) and by the tests. Cases are random close-range
states, goals, obstacle sets (near the chaser or far away), estimates inside the projection box,
P matrices and control periods around the examples'.
"""
from __future__ import annotations

import numpy as np

from apogen.config import Config

LAWS = (("cwh", "apf"), ("cwh", "aapf"), ("saa", "apf"), ("saa", "aapf"))
#: the firing-margin variants (CWH)
VARIANTS = (("cwh", "apf_margin"), ("cwh", "aapf_margin"))
#: a step whose estimates reach the projection box: the clip inside the RK4 steps amplifies
#: rounding differences between two implementations (seen up to 3e-11)
TARGET, TARGET_ON_BOX = 1e-12, 1e-9


def _unit(rng):
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


def random_case(model: str, method: str, rng, obstacles_near: bool = True, cfg: Config | None = None):
    """(init keyword arguments, step inputs) of one random case (a margin variant: its law's)."""
    g = (cfg or Config()).guidance[model]
    method = method.removesuffix("_margin")
    init: dict = {}
    if model == "cwh":
        x = _unit(rng) * rng.uniform(50, 1000)
        xd = rng.normal(scale=0.7, size=3)
        xf = rng.normal(scale=5.0, size=3)
        xfd = rng.normal(scale=0.01, size=3)
        obs = x + (rng.normal(scale=120.0, size=(14, 3)) if obstacles_near else 1e5 + rng.normal(size=(14, 3)))
        obs_v = rng.normal(scale=0.05, size=(14, 3))
        dt = rng.uniform(0.2, 2.0)
        if method == "aapf":
            init = {"n": rng.uniform(8e-4, 2e-3), "T": rng.uniform(500, 1500)}
    else:
        x = _unit(rng) * rng.uniform(0.02, 0.3)
        xd = rng.normal(scale=0.05, size=3)
        xf = rng.normal(scale=0.005, size=3)
        xfd = rng.normal(scale=0.001, size=3)
        obs = obs_v = None
        dt = rng.uniform(0.02, 0.2)
        init = {"omega_t": _unit(rng) * rng.uniform(0.02, 0.25)}
        if method == "aapf":
            init["T"] = rng.uniform(3.0, 8.0)
    if method == "aapf":
        lo, hi = np.array(g.theta_min), np.array(g.theta_max)
        init["theta0"] = lo + (hi - lo) * rng.uniform(0.0, 0.6, 6)
    A = rng.normal(size=(3, 3))
    P = A @ A.T + 0.5 * np.eye(3) if method == "apf" else None
    return init, dict(dt=dt, x=x, xd=xd, xf=xf, xfd=xfd, obs=obs, obs_v=obs_v, P=P)


def step(law, c):
    return law.step(c["dt"], c["x"], c["xd"], c["xf"], c["xfd"], c["obs"], c["obs_v"], c["P"])


def rel(a, b) -> float:
    """max|a - b| / max|b| (0 when both are zero)."""
    a, b = np.ravel(np.asarray(a, float)), np.ravel(np.asarray(b, float))
    d = np.abs(a - b).max()
    return 0.0 if d == 0 else d / max(np.abs(b).max(), 1e-300)


def compare(lib, model: str, method: str, rng, cases: int = 40, steps: int = 5) -> dict:
    """Worst errors of outputs and new state, C against NumPy, over ``cases`` x ``steps`` steps
    along a moving state. Before each step both laws start from the same estimates (the C's),
    so that each step is compared on its own; statuses must agree exactly. ``fired_by_margin``
    counts the steps of a margin variant that fired where the dissertation's test (phi_dot >= 0)
    would not have."""
    from apogen.harness.build.laws import CLaw, make_law

    cfg = Config()
    g = cfg.guidance[model]
    aapf = method.removesuffix("_margin") == "aapf"
    out = {"outputs": 0.0, "state": 0.0, "state_on_box": 0.0, "steps": 0, "fired": 0, "on_box": 0,
           "status_mismatch": 0, "init": 0.0, "inits": 0, "horizon": 0.0, "horizons": 0, "fired_by_margin": 0}
    done = 0
    while done < cases:
        init, c = random_case(model, method, rng, obstacles_near=bool(done % 2), cfg=cfg)
        cl, nl = CLaw(model, method, lib), make_law(model, method, backend="numpy")
        sc, sn = cl.init(**init), nl.init(**init)
        if sc != sn:
            out["status_mismatch"] += 1
            done += 1
            continue
        if sc != 0:
            continue
        done += 1
        out["inits"] += 1
        out["init"] = max(out["init"], *(rel(cl.state[name], nl.state[name]) for name in cl.state))
        for _ in range(steps):
            if aapf:
                init["theta0"] = cl.state["theta"]
                cl.init(**init)
                nl.init(**init)
            pd = nl.phi_dot(c["x"], c["xd"], c["xf"], c["xfd"], c["obs"], c["obs_v"], c["P"]) if nl.margin else 0.0
            (st_c, dv_c, tau_c), (st_n, dv_n, tau_n) = step(cl, c), step(nl, c)
            if st_c != st_n:
                out["status_mismatch"] += 1
                break
            if st_c != 0:
                break
            out["steps"] += 1
            out["fired"] += bool(np.any(dv_c != 0))
            out["fired_by_margin"] += bool(np.any(dv_c != 0)) and pd < 0
            errs = [rel(dv_c, dv_n)] + ([rel(tau_c, tau_n)] if model == "saa" else [])
            out["outputs"] = max(out["outputs"], *errs)
            th = cl.state["theta"] if aapf else None
            on_box = th is not None and bool(np.any((np.abs(th - g.theta_min) <= 1e-15) | (np.abs(th - g.theta_max) <= 1e-15)))
            out["on_box"] += on_box
            for name in cl.state:
                e = rel(cl.state[name], nl.state[name])
                key = "state_on_box" if (on_box and name == "theta") else "state"
                out[key] = max(out[key], e)
            c["xd"] = c["xd"] + dv_c
            c["x"] = c["x"] + c["xd"] * 0.01
        if aapf:
            # a new horizon from the current estimates: the C's _horizon against the truth
            # model's init at the new T from the same estimates (the gains)
            init["theta0"], init["T"] = cl.state["theta"], 0.75 * init["T"]
            sh, sn = cl.horizon(init["T"]), nl.init(**init)
            if sh != sn:
                out["status_mismatch"] += 1
            elif sh == 0:
                out["horizons"] += 1
                out["horizon"] = max(out["horizon"], *(rel(cl.state[name], nl.state[name]) for name in ("Kd", "Kf")))
    return out
