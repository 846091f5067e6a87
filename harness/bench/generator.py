"""``apogen bench --suite generator``: wall-clock times of the everyday commands, cold and warm.

Each command runs as a user runs it (``python -m apogen ...`` in a fresh process, in an empty
project folder, with its own empty cache folder), so start-up, imports and the cache are all
counted:

* cold ``generate``: nothing cached, the registry entries derived in parallel on the cores
  available, and the same with ``--jobs 1`` (one process, as a serial pipeline would);
* warm ``generate`` (nothing to write), ``generate --check`` and ``list``: the derivation cache
  filled by the cold run;
* ``--version``: the start-up alone.

Cold runs are made once each (they fill the cache they are measured without, so a second one
needs a new cache folder); warm runs are interleaved over ``rounds`` and the minimum is kept,
since this machine is shared and noisy. Goals on 2 cores: warm ``--check`` <= 5 s, cold
``generate`` <= 30 s.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

GOALS = {"generate (cold)": 30.0, "generate --check (warm)": 5.0}


def _run(args: list[str], cwd: Path, cache: Path) -> float:
    env = dict(os.environ, APOGEN_CACHE=str(cache))
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "apogen", *args], cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"apogen {' '.join(args)} failed ({res.returncode}):\n{res.stderr}")
    return wall


def run(rounds: int = 3, log=print) -> dict[str, float]:
    """Seconds of wall-clock time per command (cold: one run; warm: minimum over ``rounds``)."""
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="apogen-bench-gen-") as td:
        root = Path(td)
        proj = root / "project"
        proj.mkdir()
        log("cold generate, one process (--jobs 1)")
        out["generate (cold, --jobs 1)"] = _run(["generate", "--quiet", "--jobs", "1"], proj, root / "cache1")
        log(f"cold generate, {os.cpu_count()} cores")
        out["generate (cold)"] = _run(["generate", "--quiet"], proj, root / "cache")
        warm = {"generate (warm)": ["generate", "--quiet"],
                "generate --check (warm)": ["generate", "--check", "--quiet"],
                "list (warm)": ["list", "--quiet"],
                "--version": ["--version"]}
        best = {k: float("inf") for k in warm}
        for r in range(rounds):
            log(f"warm commands, round {r + 1} of {rounds}")
            for k, args in warm.items():
                best[k] = min(best[k], _run(args, proj, root / "cache"))
        out.update(best)
    return out


def table(times: dict[str, float]) -> str:
    w = max(len(k) for k in times) + 2
    lines = [f"{'command':<{w}}{'wall s':>8}  goal"]
    for k, v in times.items():
        goal = f"<= {GOALS[k]:g} s: {'met' if v <= GOALS[k] else 'MISSED'}" if k in GOALS else ""
        lines.append(f"{k:<{w}}{v:>8.2f}  {goal}")
    serial, par = times.get("generate (cold, --jobs 1)"), times.get("generate (cold)")
    if serial and par:
        lines.append(f"parallel cold generation: {serial / par:.2f}x faster than one process "
                     f"({os.cpu_count()} cores)")
    return "\n".join(lines)


def main(args) -> int:
    from apogen.progress import Progress

    p = Progress(quiet=getattr(args, "quiet", False))
    times = run(rounds=3, log=p.log)
    print(table(times))
    return 0
