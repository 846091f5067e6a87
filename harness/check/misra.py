"""MISRA C:2012 findings of a generated tree, by cppcheck's misra addon, one file at a time.

Each ``.c`` file of the tree is analysed in its own process (``cppcheck --dump``, then the addon
on the dump), in a temporary copy of the tree (cppcheck writes its dump beside the source), with a
time limit per file and at most ``jobs`` files at once. A finding in a header is counted once,
however many sources include it. Findings: by rule, by file, and the time of each file (cppcheck
and the addon apart) next to its size.

The cost is cppcheck's value-flow analysis, which grows faster than the length of a function
(isAliasOf / isSameExpression over the symbolic values of every ``const`` temporary): the options
below are those measured to change it (docs/misra-deviations.md, "Analysis time").
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

#: per file, seconds (cppcheck and the addon together)
TIMEOUT = 60.0
#: options for every version: one configuration (the headers' only #ifdef is __cplusplus), C99
#: on a 64-bit Unix. None of cppcheck 2.10's options bounds its value flow (--valueflow-max-
#: iterations and --performance-valueflow-max-time only cut passes after the first, which is the
#: cost), so with 2.10 the largest files take minutes
BASE_OPTIONS = ["--dump", "-q", "--language=c", "--std=c99", "--max-configs=1", "--platform=unix64",
                "-U__cplusplus"]
#: newer cppcheck: the least value-flow analysis it offers, and no extended value-flow pass at
#: all (a limit of 0 s: deterministic, unlike a positive limit, which a pass of the largest
#: files overruns by minutes): the largest file in ~10 s instead of many minutes
REDUCED = ["--check-level=reduced", "--performance-valueflow-max-time=0"]

#: MISRA C:2012 categories; a rule not listed here is required
MANDATORY = {"9.1", "12.5", "13.6", "17.3", "17.4", "17.6", "19.1", "21.13", "21.17", "21.18", "21.19",
             "21.20", "22.2", "22.4", "22.5", "22.6"}
ADVISORY = {"1.2", "2.3", "2.4", "2.5", "2.6", "2.7", "4.2", "5.9", "8.7", "8.9", "8.11", "8.13", "10.5",
            "11.4", "11.5", "12.1", "12.3", "12.4", "13.3", "13.4", "15.1", "15.4", "15.5", "17.5", "17.8",
            "18.4", "18.5", "19.2", "20.1", "20.5", "20.10", "21.12"}


def category(rule: str) -> str:
    return "mandatory" if rule in MANDATORY else "advisory" if rule in ADVISORY else "required"


def rule_key(rule: str) -> tuple[int, ...]:
    return tuple(int(x) for x in rule.split("."))


class MisraError(RuntimeError):
    """cppcheck or its misra addon is missing, or failed on a file."""


@dataclass(frozen=True)
class Finding:
    file: str
    line: int
    column: int
    rule: str


@dataclass
class FileResult:
    name: str
    size: int
    lines: int
    status: str = "ok"  # ok, timeout, error
    cppcheck_seconds: float = 0.0
    addon_seconds: float = 0.0
    findings: list[Finding] = field(default_factory=list)
    message: str = ""

    @property
    def seconds(self) -> float:
        return self.cppcheck_seconds + self.addon_seconds


@dataclass
class Report:
    gen_dir: str
    cppcheck: str
    version: str
    options: list[str]
    timeout: float
    files: list[FileResult]

    def findings(self) -> list[Finding]:
        """Every finding once (a header's, however many sources include it)."""
        seen: dict[Finding, None] = {}
        for f in self.files:
            for x in f.findings:
                seen.setdefault(x, None)
        return list(seen)

    def by_rule(self) -> Counter:
        return Counter(x.rule for x in self.findings())

    def by_file(self) -> dict[str, Counter]:
        out: dict[str, Counter] = {}
        for x in self.findings():
            out.setdefault(x.file, Counter())[x.rule] += 1
        return dict(sorted(out.items()))

    def where(self, rule: str) -> Counter:
        return Counter(x.file for x in self.findings() if x.rule == rule)

    def to_json(self) -> dict:
        return {"gen_dir": self.gen_dir, "cppcheck": self.cppcheck, "version": self.version,
                "options": self.options, "timeout": self.timeout,
                "by_rule": dict(sorted(self.by_rule().items(), key=lambda kv: rule_key(kv[0]))),
                "by_file": {k: dict(v) for k, v in self.by_file().items()},
                "files": [{"name": f.name, "size": f.size, "lines": f.lines, "status": f.status,
                           "cppcheck_seconds": round(f.cppcheck_seconds, 2), "addon_seconds": round(f.addon_seconds, 2),
                           "findings": len(f.findings), "message": f.message} for f in self.files]}


# -- the tool -------------------------------------------------------------------------------------

def _wheel_cppcheck() -> str | None:
    """The executable of the PyPI package cppcheck-py (module ``cppcheck``), if installed."""
    try:
        import cppcheck  # type: ignore[import-not-found]

        return str(cppcheck.get_executable("cppcheck"))
    except Exception:  # not installed, or another module of that name
        return None


def find_cppcheck() -> tuple[str, Path, str]:
    """(executable, addons folder, version): ``$APOGEN_CPPCHECK`` if set, else the cppcheck of the
    cppcheck-py package if installed, else ``cppcheck`` on the PATH. Raises MisraError when there
    is none, or no misra addon beside it."""
    exe = os.environ.get("APOGEN_CPPCHECK") or _wheel_cppcheck() or shutil.which("cppcheck")
    if not exe:
        raise MisraError("cppcheck not found (install it, or set APOGEN_CPPCHECK)")
    exe = str(Path(exe).resolve())
    res = subprocess.run([exe, "--version"], capture_output=True, text=True)
    m = re.search(r"(\d+\.\d+(?:\.\d+)?)", res.stdout)
    if res.returncode != 0 or not m:
        raise MisraError(f"{exe} --version: {res.stdout.strip()} {res.stderr.strip()}")
    here = Path(exe).parent
    candidates = [here / "addons", here.parent / "share" / "cppcheck" / "addons",
                  *Path("/usr/lib").glob("*/cppcheck/addons"), Path("/usr/share/cppcheck/addons"),
                  Path("/usr/local/share/Cppcheck/addons"), Path("/usr/local/share/cppcheck/addons")]
    for c in candidates:
        if (c / "misra.py").is_file():
            return exe, c, m.group(1)
    raise MisraError(f"no misra addon (misra.py) found for {exe}")


def bounded(exe: str) -> bool:
    """Whether this cppcheck offers ``--check-level=reduced`` (2.22 does, 2.10 does not), with which the options
    REDUCED bound its analysis time."""
    res = subprocess.run([exe, "--help"], capture_output=True, text=True)
    return "--check-level" in res.stdout and "reduced" in res.stdout


def options_for(exe: str) -> list[str]:
    return BASE_OPTIONS + (REDUCED if bounded(exe) else [])


# -- one file -------------------------------------------------------------------------------------

def _kill(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, 9)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait()


def _run(cmd: list[str], cwd: Path, timeout: float) -> tuple[int | None, str, str]:
    """Run in its own process group; on the time limit the group is killed: (None, out, err)."""
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=max(timeout, 0.1))
        return proc.returncode, out, err
    except subprocess.TimeoutExpired:
        _kill(proc)
        return None, "", ""


def check_file(gen_dir: Path, name: str, exe: str, addons: Path, options: list[str],
               timeout: float = TIMEOUT) -> FileResult:
    """One source of the tree through cppcheck and the misra addon, in a temporary copy."""
    src = Path(gen_dir) / name
    text = src.read_text(errors="replace")
    res = FileResult(name, src.stat().st_size, text.count("\n"))
    with tempfile.TemporaryDirectory(prefix="apogen-misra-") as td:
        work = Path(td)
        for p in Path(gen_dir).iterdir():
            if p.suffix == ".h" or p.name == name:
                shutil.copy2(p, work / p.name)
        t0 = time.perf_counter()
        rc, out, err = _run([exe, *options, name], work, timeout)
        res.cppcheck_seconds = time.perf_counter() - t0
        if rc is None:
            res.status, res.message = "timeout", f"cppcheck did not finish in {timeout:.0f} s"
            return res
        dump = work / f"{name}.dump"
        if rc != 0 or not dump.is_file():
            res.status, res.message = "error", f"cppcheck exit {rc}: {err.strip()[-500:]}"
            return res
        t1 = time.perf_counter()
        rc, out, err = _run([sys.executable, str(addons / "misra.py"), "--cli", "--no-summary", dump.name],
                            work, timeout - res.cppcheck_seconds)
        res.addon_seconds = time.perf_counter() - t1
        if rc is None:
            res.status, res.message = "timeout", f"cppcheck and the addon did not finish in {timeout:.0f} s"
            return res
        for line in out.splitlines():
            line = line.strip()
            if not line.startswith("{"):
                continue
            msg = json.loads(line)
            rule = str(msg.get("errorId", "")).removeprefix("c2012-")
            if not re.fullmatch(r"\d+\.\d+", rule):
                continue
            res.findings.append(Finding(Path(msg["file"]).name, int(msg["linenr"]), int(msg.get("column") or 0), rule))
        if rc not in (0, 1) and not res.findings:
            res.status, res.message = "error", f"misra addon exit {rc}: {err.strip()[-500:]}"
    return res


def check_tree(gen_dir: Path, timeout: float = TIMEOUT, jobs: int = 2, files: list[str] | None = None,
               log=None) -> Report:
    """Every ``.c`` of the tree (or ``files``), at most ``jobs`` at once, the largest first."""
    exe, addons, version = find_cppcheck()
    opts = options_for(exe)
    gen_dir = Path(gen_dir)
    names = files or sorted(p.name for p in gen_dir.glob("*.c"))
    order = sorted(names, key=lambda n: -(gen_dir / n).stat().st_size)

    def one(n: str) -> FileResult:
        r = check_file(gen_dir, n, exe, addons, opts, timeout)
        if log:
            log(f"misra {n}: {r.status}, {r.seconds:.1f} s, {len(r.findings)} findings")
        return r

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        done = dict(zip(order, pool.map(one, order)))
    return Report(str(gen_dir), exe, version, opts, timeout, [done[n] for n in names])


# -- the deviation record -------------------------------------------------------------------------

def read_deviations(path: Path) -> dict[str, dict]:
    """The summary table of docs/misra-deviations.md: rule -> {category, count}. Its rows are
    ``| 12.1 | advisory | 12 | ... |``."""
    out = {}
    for line in Path(path).read_text().splitlines():
        m = re.match(r"\|\s*(?:Rule\s+)?(\d+\.\d+)\s*\|\s*(mandatory|required|advisory)\s*\|\s*(\d+)\s*\|",
                     line, re.IGNORECASE)
        if m:
            out[m.group(1)] = {"category": m.group(2).lower(), "count": int(m.group(3))}
    return out


def table(rep: Report) -> str:
    lines = [f"cppcheck {rep.version} ({rep.cppcheck}) {' '.join(rep.options)}; limit {rep.timeout:.0f} s per file",
             f"{'file':<22}{'bytes':>9}{'lines':>7}{'cppcheck s':>12}{'addon s':>9}  {'status':<8}{'findings':>9}"]
    for f in rep.files:
        lines.append(f"{f.name:<22}{f.size:>9}{f.lines:>7}{f.cppcheck_seconds:>12.1f}{f.addon_seconds:>9.1f}  "
                     f"{f.status:<8}{len(f.findings):>9}" + (f"  {f.message}" if f.message else ""))
    lines.append("")
    lines.append(f"{'rule':<8}{'category':<11}{'count':>7}  where")
    for rule, n in sorted(rep.by_rule().items(), key=lambda kv: rule_key(kv[0])):
        where = ", ".join(f"{k} {v}" for k, v in sorted(rep.where(rule).items()))
        lines.append(f"{rule:<8}{category(rule):<11}{n:>7}  {where}")
    lines.append(f"{sum(rep.by_rule().values())} findings")
    return "\n".join(lines)


def main(argv=None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m apogen.harness.check.misra",
                                description="MISRA C:2012 findings of a generated tree (cppcheck's misra addon)")
    p.add_argument("gen", help="generated folder")
    p.add_argument("--timeout", type=float, default=TIMEOUT, help=f"seconds per file (default: {TIMEOUT:.0f})")
    p.add_argument("--jobs", type=int, default=2, help="files analysed at once (default: 2)")
    p.add_argument("--only", help="comma-separated file names")
    p.add_argument("--json", metavar="FILE", help="also write the report as JSON")
    a = p.parse_args(argv)
    rep = check_tree(Path(a.gen), a.timeout, a.jobs, a.only.split(",") if a.only else None,
                     log=lambda m: print(m, file=sys.stderr, flush=True))
    print(table(rep))
    if a.json:
        Path(a.json).write_text(json.dumps(rep.to_json(), indent=1) + "\n")
    return 0 if all(f.status == "ok" for f in rep.files) else 1


if __name__ == "__main__":
    sys.exit(main())
