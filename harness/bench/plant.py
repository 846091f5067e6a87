"""``apogen bench --suite plant``: simulated seconds per wall-clock second of the plant's closed loop
(``apogen.harness.sim.runner``) per chapter 8.2 scenario over its first 100 s, with modelled and
with ideal actuators side by side, the integrator comparison (DOP853 against LSODA and Radau) on
the APF scenario, and a cProfile top-10 of one APF run.
"""
from __future__ import annotations

from apogen.harness.sim import runner
from apogen.harness.sim.scenarios import SCENARIOS, guidance_dir


def run(t_end: float = 100.0, names=None, profile: str | None = "apf") -> dict:
    """Simulated seconds per wall-clock second per scenario (its first t_end s), with modelled
    and with ideal actuators side by side, the integrator comparison on the APF scenario, and a
    cProfile top-10 of one run. Scenario guidance generations are made (cached) before timing."""
    import cProfile
    import io
    import pstats

    names = list(names or SCENARIOS)
    for nm in names:
        guidance_dir(SCENARIOS[nm], quiet=True)
    out = {}
    print(f"{'scenario':16s} {'modelled':>10s} {'ideal':>10s}  sim s / wall s   (rhs calls modelled / ideal)")
    for nm in names:
        te = min(t_end, SCENARIOS[nm].t_end)
        res = runner.run(nm, progress=False, t_end=te)
        res_i = runner.run(nm, progress=False, t_end=te, ideal=True)
        out[nm] = {"sim_per_wall": te / res.wall, "sim_per_wall_ideal": te / res_i.wall, "wall": res.wall,
                   "nfev": res.nfev, "nfev_ideal": res_i.nfev, "t_end": te}
        print(f"{nm:16s} {te / res.wall:10.2f} {te / res_i.wall:10.2f}  over {te:g} s   ({res.nfev} / {res_i.nfev})")
    for meth in ("LSODA", "Radau"):
        te = 20.0
        res = runner.run("apf", progress=False, t_end=te, method=meth)
        out[f"apf/{meth}"] = {"sim_per_wall": te / res.wall, "nfev": res.nfev, "t_end": te}
        print(f"apf with {meth:6s}  {te / res.wall:8.2f} sim s / wall s   ({res.nfev} rhs calls for {te:g} s)")
    if profile:
        pr = cProfile.Profile()
        pr.enable()
        runner.run(profile, progress=False, t_end=min(t_end, 50.0))
        pr.disable()
        s = io.StringIO()
        pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(10)
        txt = s.getvalue()
        print(txt)
        out["profile"] = txt
    return out


def main(args) -> int:
    run()
    return 0
