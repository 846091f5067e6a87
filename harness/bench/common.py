"""What the benchmark suites share: the timing settings (table size, repetitions, time budget,
compiler flags), their error type, and the gcc and C-literal helpers of the driver programs they write.
"""
from __future__ import annotations

import subprocess
from pathlib import Path

#: inputs in the table cycled by the timing loops (a power of two)
TABLE = 64
#: timed repetitions per function and variant (the minimum is reported)
REPEATS = 5
#: wall time allowed for one timed repetition; slower variants get fewer calls than requested
BUDGET_S = 0.08
CFLAGS = ["-O2", "-std=c99"]


class BenchError(RuntimeError):
    pass


def _c(v: float) -> str:
    return repr(float(v))


def _gcc(args: list[str], cwd: Path) -> None:
    cmd = ["gcc", *args]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if res.returncode != 0:
        raise BenchError(f"{' '.join(cmd)}\n{res.stderr[-4000:]}")
