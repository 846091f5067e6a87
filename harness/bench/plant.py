"""``apogen bench --suite plant``: simulated seconds per CPU second of the closed loop in the plant
(``apogen.harness.sim.runner``), the fast plant (``FastPlant``, C) against the reference
(``Plant``, Python), modelled and ideal actuators, per chapter 8.2 scenario; campaign samples per
second with 1 and 2 workers (``apogen.harness.campaign.plant_campaign``), and what a
1000-sample final_approach campaign would take on 2 cores and on a 64-core cluster by the measured
scaling.

Timing: the variants run side by side in one process, in interleaved short batches (reference,
fast, reference, fast, ...), and each keeps the minimum over the rounds (a shared machine only
adds time). CPU seconds are ``time.process_time`` of this process (the plant runs in it). Each
reference batch flies ``t_ref`` simulated seconds, each fast batch ``t_fast`` (the reference is
~100 times slower, so equal batches would leave the fast one's timer at a few milliseconds). The
guidance generations and the fast plant's C are built before timing.
"""
from __future__ import annotations

import time

from apogen.harness.sim import runner
from apogen.harness.sim.scenarios import SCENARIOS, guidance_dir


def _cpu_per_sim(name, plant, ideal, t_end) -> float:
    t0 = time.process_time()
    runner.run(name, progress=False, t_end=t_end, ideal=ideal, plant=plant)
    return (time.process_time() - t0) / t_end


def plant_speed(names=None, t_ref: float = 10.0, t_fast: float = 100.0, rounds: int = 3, log=print) -> dict:
    """Per scenario and actuator model: simulated s per CPU s of each plant (best of ``rounds``
    interleaved batches) and their ratio."""
    names = list(names or SCENARIOS)
    for nm in names:
        guidance_dir(SCENARIOS[nm], quiet=True)
        runner.run(nm, progress=False, t_end=1.0, plant="fast")  # build and load everything once
    out = {}
    log(f"{'scenario':16s} {'actuators':9s} {'reference':>10s} {'fast':>10s} {'ratio':>7s}   sim s / CPU s, "
        f"best of {rounds} interleaved rounds ({t_ref:g} s / {t_fast:g} s batches)")
    for nm in names:
        for ideal in (False, True):
            tr = min(t_ref, SCENARIOS[nm].t_end)
            tf = min(t_fast, SCENARIOS[nm].t_end)
            best = {"reference": float("inf"), "fast": float("inf")}
            for _ in range(rounds):
                best["reference"] = min(best["reference"], _cpu_per_sim(nm, "reference", ideal, tr))
                best["fast"] = min(best["fast"], _cpu_per_sim(nm, "fast", ideal, tf))
            row = {"reference": 1.0 / best["reference"], "fast": 1.0 / best["fast"],
                   "ratio": best["reference"] / best["fast"], "t_ref": tr, "t_fast": tf}
            out[f"{nm}/{'ideal' if ideal else 'modelled'}"] = row
            log(f"{nm:16s} {'ideal' if ideal else 'modelled':9s} {row['reference']:10.1f} {row['fast']:10.1f} "
                f"{row['ratio']:7.1f}")
    return out


def campaign_speed(samples: int = 12, rounds: int = 2, log=print) -> dict:
    """final_approach samples per second (fast plant, modelled actuators, every disturbance, the
    nominal scenario) with 1 and 2 local worker processes, best of ``rounds``, and the 1000-sample
    projections: on 2 cores at the 2-worker rate, on 64 cores at 64 times the 1-worker rate
    times the measured 2-worker parallel efficiency (the samples are independent; the scheduler's
    per-task overhead is in the measured rates)."""
    import shutil
    import tempfile

    from apogen.harness.campaign.plant_campaign import campaign

    rate = {1: 0.0, 2: 0.0}
    for _ in range(rounds):
        for w in (1, 2):
            d = tempfile.mkdtemp(prefix="apogen-bench-campaign-")
            try:
                t0 = time.perf_counter()
                campaign("final_approach", samples, f"{d}/out", workers=w, plant="fast", progress=False,
                         figures_too=False)
                rate[w] = max(rate[w], samples / (time.perf_counter() - t0))
            finally:
                shutil.rmtree(d, ignore_errors=True)
    r1, r2 = rate[1], rate[2]
    eff = r2 / (2 * r1)
    out = {"samples_per_s": {"1": r1, "2": r2}, "efficiency_2": eff,
           "final_approach_1000_on_2_cores_s": 1000.0 / r2,
           "final_approach_1000_on_64_cores_s": 1000.0 / (64 * r1 * eff)}
    log(f"final_approach campaign (fast plant): {r1:.3g} samples/s with 1 worker, {r2:.3g} with 2 "
        f"(parallel efficiency {eff:.2f}); 1000 samples: {out['final_approach_1000_on_2_cores_s']:.0f} s on 2 "
        f"cores, {out['final_approach_1000_on_64_cores_s']:.0f} s on 64 cores at that efficiency")
    return out


def run(names=None, rounds: int = 3) -> dict:
    return {"plant": plant_speed(names, rounds=rounds), "campaign": campaign_speed()}


def main(args) -> int:
    import json
    from pathlib import Path

    res = run()
    if getattr(args, "json", None):
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0
