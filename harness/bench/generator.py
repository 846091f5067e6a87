"""``apogen bench --suite generator``: wall-clock times of the everyday commands, cold and warm.

Each command runs as a user runs it (``python -m apogen ...`` in a fresh process, in an empty
project folder, with its own empty cache folder), so start-up, imports and the cache are all
counted:

* cold ``generate``: nothing cached, the registry entries derived in parallel on the cores
  available, and the same with ``--jobs 1`` (one process, as a serial pipeline would);
* warm ``generate`` (nothing to write), ``generate --check`` and ``list``: the derivation cache
  filled by the cold run;
* ``generate`` after one edited key: ``[guidance.cwh] k`` changed in the project's
  ``apogen.toml``, so that one registry entry (``guid_cwh``) is derived again and the others come
  from the cache;
* ``--version``: the start-up alone.

Cold runs are made once each (they fill the cache they are measured without, so a second one
needs a new cache folder); warm runs are interleaved over ``rounds`` and the minimum is kept, and
each round of the edited key gives ``k`` a value not derived before. The machine is usually
shared: the table says what it was measured on (cores, load average before and after), and the
figures are measurements of this run, not goals.
"""
from __future__ import annotations

import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

EDITED = "generate (warm, [guidance.cwh] k edited)"


def _run(args: list[str], cwd: Path, cache: Path) -> float:
    env = dict(os.environ, APOGEN_CACHE=str(cache))
    t0 = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "apogen", *args], cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(f"apogen {' '.join(args)} failed ({res.returncode}):\n{res.stderr}")
    return wall


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def machine() -> dict:
    """What a measurement was made on: cores available and in all, the load averages (1, 5 and
    15 min), the processor and Python."""
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    return {"cores": cores(), "cpu_count": os.cpu_count(), "load": load,
            "processor": platform.processor() or platform.machine(), "python": platform.python_version()}


def run(rounds: int = 3, progress=None) -> dict:
    """Seconds of wall-clock time per command (cold: one run; warm and edited: minimum over
    ``rounds``), with the machine before and after: ``{"times": ..., "before": ..., "after": ...}``."""
    from apogen.progress import Progress

    progress = progress or Progress(quiet=True)
    before = machine()
    times: dict[str, float] = {}
    warm = {"generate (warm)": ["generate", "--quiet"],
            "generate --check (warm)": ["generate", "--check", "--quiet"],
            "list (warm)": ["list", "--quiet"],
            "--version": ["--version"]}
    with tempfile.TemporaryDirectory(prefix="apogen-bench-gen-") as td, \
            progress.task("bench generator", total=2 + rounds * (len(warm) + 1)) as task:
        root = Path(td)
        proj, edited = root / "project", root / "edited"  # the edited key: a project of its own
        proj.mkdir()
        edited.mkdir()

        def timed(label, args, cache, cwd=proj):
            task.running(label)
            t = _run(args, cwd, cache)
            task.advance(label)
            return t

        times["generate (cold, --jobs 1)"] = timed("generate (cold, --jobs 1)", ["generate", "--quiet", "--jobs", "1"],
                                                   root / "cache1")
        times["generate (cold)"] = timed(f"generate (cold, {cores()} cores)", ["generate", "--quiet"], root / "cache")
        best = {k: float("inf") for k in [*warm, EDITED]}
        k0 = 0.002  # the default [guidance.cwh] k
        for r in range(rounds):
            for k, args in warm.items():
                best[k] = min(best[k], timed(f"{k}, round {r + 1} of {rounds}", args, root / "cache"))
            (edited / "apogen.toml").write_text(f"[guidance.cwh]\nk = {k0 * (r + 2)!r}\n", encoding="utf-8")
            best[EDITED] = min(best[EDITED], timed(f"{EDITED}, round {r + 1} of {rounds}", ["generate", "--quiet"],
                                                   root / "cache", edited))
        times.update(best)
    return {"times": times, "before": before, "after": machine()}


def _load(m: dict) -> str:
    return "n/a" if m["load"] is None else ", ".join(f"{x:.2f}" for x in m["load"])


def table(result: dict) -> str:
    times, before, after = result["times"], result["before"], result["after"]
    w = max(len(k) for k in times) + 2
    lines = [f"measured on {before['cores']} cores available (of {before['cpu_count']}), {before['processor']}, "
             f"Python {before['python']}; load average (1, 5, 15 min) {_load(before)} before, {_load(after)} after",
             f"{'command':<{w}}{'wall s':>8}"]
    lines += [f"{k:<{w}}{v:>8.2f}" for k, v in times.items()]
    serial, par = times.get("generate (cold, --jobs 1)"), times.get("generate (cold)")
    if serial and par:
        lines.append(f"parallel cold generation: {serial / par:.2f}x the speed of one process "
                     f"({before['cores']} cores, at the load above)")
    return "\n".join(lines)


def main(args) -> int:
    from apogen.progress import Progress

    with Progress(quiet=getattr(args, "quiet", False)) as p:
        result = run(rounds=3, progress=p)
    print(table(result))
    return 0
