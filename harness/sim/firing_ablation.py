"""The firing-margin ablation in the linear CWH loop: the chapter 8.2 ``apf`` and ``aapf`` runs
(the start of Tables 8-3 and 8-4, n of the target's osculating orbit, the impulse bound
f_max dt of the scenarios' generation, 14 obstacle slots far away) flown by ``closed_loop.simulate``
on the CWH model with the exact STM over the 1 s period, without the plant, by the dissertation's
laws and by their firing-margin variants (docs/departures.md B4a).

Every sample draws, from ``numpy.random.default_rng([seed, i])`` and in this order, the initial
dispersion and the navigation bias, then one navigation error per control period: the documented
dispersion set's ``r0_std``, ``v0_std``, ``nav_pos_bias_std``, ``nav_pos_noise_std`` and
``nav_vel_noise_std`` (``apogen.project.CAMPAIGN_DISPERSIONS``). The guidance sees the state plus
the errors; the loop flies the truth. Sample i is the same draw in every row.

    python3 -m apogen.harness.sim.firing_ablation [--samples 200] [--seed 2011] [--json FILE]

prints one Markdown row per configuration (``ROWS``): success (within 10 m by 1000 s), the final
range (median, p5 to p95, max), the samples whose first impulse comes after t0 and the latest one
(a start that waits shows there), the settling time and the effort (sum ||dv||_1).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace

import numpy as np

from apogen.harness.sim import closed_loop as CL
from apogen.harness.sim.scenarios import KM, SCENARIOS

#: (label, scenario, P override or None): the rows of the ablation
ROWS = (
    ("apf", "apf", None),
    ("apf, P = 2.5 I", "apf", SCENARIOS["apf_margin"].P),
    ("apf_margin, P = I", "apf_margin", SCENARIOS["apf"].P),
    ("apf_margin", "apf_margin", None),
    ("aapf", "aapf", None),
    ("aapf_margin", "aapf_margin", None),
)
#: the initial dispersions and navigation errors of the documented set flown here
ERRORS = ("r0_std", "v0_std", "nav_pos_bias_std", "nav_pos_noise_std", "nav_vel_noise_std")
RADIUS = 10.0  # m
T_END = 1000.0  # s


def dispersions() -> dict:
    """The ``ERRORS`` of the documented dispersion set (m, m/s per axis)."""
    from apogen.project import CAMPAIGN_DISPERSIONS

    d = {k: float(v) for k, v, _ in CAMPAIGN_DISPERSIONS}
    return {k: d[k] for k in ERRORS}


def start(sc) -> tuple[np.ndarray, np.ndarray, float]:
    """(r m, v m/s in the target's LVLH frame; n rad/s of the target's osculating orbit) at t0."""
    from apogen.harness.sim.environment import PlantConfig
    from apogen.harness.sim.relative import relative_lvlh
    from apogen.harness.sim.runner import mean_motion

    yt = np.array(sc.target_r + sc.target_v) * KM
    yc = np.array(sc.chaser_r + sc.chaser_v) * KM
    r, v = relative_lvlh(yt, yc)
    return r, v, mean_motion(yt[:3], yt[3:], PlantConfig().mu)


class NavLaw:
    """A law that sees the state with navigation errors: ``x + bias + N(0, pos_std)`` and
    ``xd + N(0, vel_std)`` per axis, drawn from ``rng`` at every step."""

    def __init__(self, law, rng, bias, pos_std: float, vel_std: float):
        self.law, self.rng, self.bias, self.pos_std, self.vel_std = law, rng, bias, pos_std, vel_std
        self.model, self.method = law.model, law.method

    def init(self, **kw) -> int:
        return self.law.init(**kw)

    def horizon(self, T) -> int:
        return self.law.horizon(T)

    @property
    def state(self):
        return self.law.state

    def step(self, dt, x, xd, xf, xfd, obs=None, obs_v=None, P=None):
        xn = x + self.bias + self.rng.normal(0.0, self.pos_std, 3)
        vn = xd + self.rng.normal(0.0, self.vel_std, 3)
        return self.law.step(dt, xn, vn, xf, xfd, obs, obs_v, P)


def fly(scenario: str, samples: int, seed: int = 2011, P=None, make=None) -> list[dict]:
    """The samples of one configuration: an APF/AAPF ``SCENARIOS`` entry without an obstacle (the
    loop has none; ``P`` overrides its attractive weight). Per sample ``final_range_m``, ``settle_time_s`` (None: not within 10 m by 1000 s),
    ``first_burn_s`` (None: no impulse), ``effort_m_s`` and ``impulses``. ``make(model, method)``:
    a fresh law of the scenario's law (default: the generated C of the scenario's generation,
    ``scenarios.guidance_dir``, its margin variant for a margin scenario)."""
    from apogen.harness.build.laws import make_law
    from apogen.harness.sim.runner import FAR
    from apogen.harness.sim.scenarios import guidance_dir

    sc = SCENARIOS[scenario] if P is None else replace(SCENARIOS[scenario], P=P)
    if sc.kind not in ("apf", "aapf") or sc.obstacle_r is not None:
        raise ValueError(f"{scenario}: the linear loop flies the APF/AAPF scenarios without an obstacle")
    if make is None:
        gen, variant = guidance_dir(sc, quiet=True), "_margin" if sc.margin else ""

        def make(model, method):
            return make_law(model, method + variant, gen_dir=gen)

    law = make("cwh", sc.kind)
    # the generated C's obstacle slots and gain k, or the truth model's
    n_obs = int(getattr(law, "n_obstacles", getattr(law, "N", 0)))
    k = float(law.k) if hasattr(law, "k") else float(law._step.entry["generation_parameters"]["k"])
    r0, v0, n = start(sc)
    phi, _ = CL.generated_stm("cwh", sc.dt, n=n)
    err = dispersions()
    out = []
    for i in range(samples):
        rng = np.random.default_rng([seed, i])
        dr, dv = rng.normal(0.0, err["r0_std"], 3), rng.normal(0.0, err["v0_std"], 3)
        bias = rng.normal(0.0, err["nav_pos_bias_std"], 3)
        kw = dict(model="cwh", method=sc.kind, x0=r0 + dr, xd0=v0 + dv, xf=np.asarray(sc.rf, float), dt=sc.dt,
                  t_max=T_END, settle_radius=RADIUS, n=n, P=np.asarray(sc.P, float),
                  obstacles=np.full((n_obs, 3), FAR) if n_obs else None)
        if sc.kind == "aapf":
            kw.update(T=sc.T, theta0=np.asarray(sc.theta0, float))

        def nav(model, method):
            return NavLaw(make(model, method), rng, bias, err["nav_pos_noise_std"], err["nav_vel_noise_std"])

        res = CL.simulate(nav, CL.Scenario(**kw), phi, k_gain=k)
        fired = np.flatnonzero(np.any(res.dv != 0.0, axis=1))
        out.append({"final_range_m": res.final_range, "settle_time_s": res.settle_time,
                    "first_burn_s": float(res.t[fired[0]]) if fired.size else None,
                    "effort_m_s": res.final_effort, "impulses": res.n_impulses})
    return out


def summary(samples: list[dict]) -> dict:
    """Success rate, and median / p5 / p95 / max of the samples (first burn: the latest, and how many
    come after t0 or never)."""
    fr = np.array([s["final_range_m"] for s in samples])
    st = [s["settle_time_s"] for s in samples if s["settle_time_s"] is not None]
    fb = [s["first_burn_s"] for s in samples if s["first_burn_s"] is not None]
    eff = np.array([s["effort_m_s"] for s in samples])
    return {"samples": len(samples), "success_rate": len(st) / len(samples),
            "final_range_m": {"median": float(np.median(fr)), "p5": float(np.percentile(fr, 5)),
                              "p95": float(np.percentile(fr, 95)), "max": float(fr.max())},
            "first_burn_s": {"max": max(fb) if fb else None, "after_t0": sum(1 for t in fb if t > 0.0),
                             "none": len(samples) - len(fb)},
            "settle_time_s": {"median": float(np.median(st)) if st else None, "max": max(st) if st else None},
            "effort_m_s": {"median": float(np.median(eff)), "max": float(eff.max())}}


def table(rows: dict) -> str:
    """A Markdown table of ``{label: summary}``."""
    def g(x, spec=".3g"):
        return "-" if x is None else f"{x:{spec}}"

    out = ["| run | success | final range: median (p5 to p95), max | first impulse after t0: samples, latest "
           "| settling: median, max | effort: median |", "|---|---|---|---|---|---|"]
    for label, s in rows.items():
        f, b, t = s["final_range_m"], s["first_burn_s"], s["settle_time_s"]
        out.append(f"| {label} | {100 * s['success_rate']:.1f} % | {g(f['median'])} m ({g(f['p5'])} to "
                   f"{g(f['p95'])}), {g(f['max'])} | {b['after_t0']}, {g(b['max'], 'g')} s "
                   f"| {g(t['median'], 'g')} s, {g(t['max'], 'g')} s | {g(s['effort_m_s']['median'])} m/s |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python3 -m apogen.harness.sim.firing_ablation",
                                 description="The firing-margin ablation in the linear CWH loop.")
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--seed", type=int, default=2011)
    ap.add_argument("--json", metavar="FILE")
    a = ap.parse_args(argv)
    if a.samples < 1:
        print(f"apogen: --samples must be at least 1, got {a.samples}", file=sys.stderr)
        return 2
    rows = {label: summary(fly(sc, a.samples, a.seed, P)) for label, sc, P in ROWS}
    print(table(rows))
    if a.json:
        with open(a.json, "w", encoding="utf-8") as fh:
            json.dump({"samples": a.samples, "seed": a.seed, "dispersions": dispersions(), "rows": rows}, fh,
                      indent=1)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
