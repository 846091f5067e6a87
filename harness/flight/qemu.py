"""Build a C program and run it: on the host, or cross-compiled for 32-bit ARM Linux (hard float,
static) and run under qemu-arm's user-mode emulation.

    from apogen.harness.flight import build_and_run
    res = build_and_run(["main.c", "generated/apo_cwh.c"], include_dirs=["generated"],
                        extra_flags=["-O2"], target="qemu-arm")
    res.returncode, res.stdout

Generic on purpose: sources, include folders and flags in; exit code and output out. A failed
build raises FlightError; a program that fails is not an error (its exit code is returned).
"""
from __future__ import annotations

import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from apogen.harness.flight.toolchain import FlightError


@dataclass(frozen=True)
class RunTarget:
    name: str
    cc: str
    flags: tuple[str, ...]
    #: the command that runs the program (empty: run it directly)
    runner: tuple[str, ...]


RUN_TARGETS = {
    # the Debian armhf compiler's default is ARMv7-A with VFPv3-D16, hard-float ABI
    "qemu-arm": RunTarget("qemu-arm", "arm-linux-gnueabihf-gcc", ("-static", "-mfloat-abi=hard"), ("qemu-arm",)),
    "host": RunTarget("host", "gcc", (), ()),
}
#: the flags used unless the caller gives its own ``flags``
DEFAULT_FLAGS = ("-std=c99", "-O2")


@dataclass
class RunResult:
    returncode: int
    stdout: str
    stderr: str
    #: the build command and the run command
    build_command: list[str]
    run_command: list[str]


def missing_run_tools(target: str = "qemu-arm") -> list[str]:
    """The programs ``build_and_run(target=...)`` needs that are not installed."""
    t = RUN_TARGETS[target]
    return [p for p in (t.cc, *t.runner[:1]) if not shutil.which(p)]


def build_and_run(sources, include_dirs=(), extra_flags=(), *, target: str = "qemu-arm", flags=DEFAULT_FLAGS,
                  libs=("-lm",), args=(), stdin: str | None = None, timeout: float = 120,
                  work_dir=None) -> RunResult:
    """Compile ``sources`` into one program for ``target`` ("qemu-arm" or "host") with
    ``flags`` + ``extra_flags`` and ``-I`` for each of ``include_dirs``, link ``libs``, run it
    with ``args`` (and ``stdin``), and return its exit code and output."""
    t = RUN_TARGETS[target]
    missing = missing_run_tools(target)
    if missing:
        raise FlightError(f"{target}: missing {', '.join(missing)}")
    work = Path(work_dir) if work_dir else Path(tempfile.mkdtemp(prefix=f"apogen-{target}-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        exe = work / "prog"
        cmd = [t.cc, *t.flags, *flags, *extra_flags, *[f"-I{d}" for d in include_dirs],
               *[str(s) for s in sources], "-o", str(exe), *libs]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise FlightError(f"{' '.join(cmd)}\n{res.stderr}")
        run = [*t.runner, str(exe), *map(str, args)]
        try:
            out = subprocess.run(run, capture_output=True, text=True, input=stdin, timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            raise FlightError(f"{' '.join(run)}: no exit after {timeout} s") from exc
    finally:
        if work_dir is None:
            shutil.rmtree(work, ignore_errors=True)
    return RunResult(out.returncode, out.stdout, out.stderr, cmd, run)
