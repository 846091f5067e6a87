"""Writing a generated tree into a folder that may hold the user's own files.

The rules:

* a file is written or removed only if apogen wrote it: the names listed in the folder's
  previous ``manifest.json`` (its ``files``). A file of the same name that apogen did not write
  stops the generation before anything changes;
* files the previous generation wrote and this one does not make are removed;
* unchanged files are left alone (their modification times too, so builds do not redo them);
* new files get the modes the umask gives, and the folder keeps its own;
* a kill at any instant leaves the old set or the new one. The new files are first written
  into ``.apogen-staging/`` inside the folder; a plan file written last (by an atomic rename)
  is the commit point. Before it, the folder still holds the old set untouched, and the next
  run discards the staging folder. After it, the folder is moved to the new set by renames, and
  a run that finds a plan completes them first (``recover``).
"""
from __future__ import annotations

import difflib
import json
import os
import shutil
from pathlib import Path

from apogen.errors import OutputError

STAGING = ".apogen-staging"
PLAN = ".plan.json"


def check_out(out: Path) -> Path:
    """Refuse an output folder that is an existing file or cannot be written, before any work.
    Returns the absolute path. Nothing is created."""
    out = Path(out).absolute()
    probe_dir = out
    while not probe_dir.exists():
        if probe_dir.parent == probe_dir:
            break
        probe_dir = probe_dir.parent
    if probe_dir.exists() and not probe_dir.is_dir():
        what = "is an existing file" if probe_dir == out else f"is inside {probe_dir}, which is a file"
        raise OutputError(f"output folder {out} {what}")
    probe = probe_dir / f".apogen-probe-{os.getpid()}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as exc:
        where = "" if probe_dir == out else f" ({probe_dir} cannot be written)"
        raise OutputError(f"output folder {out} is not writable{where}: {exc.strerror or exc}") from None
    return out


def _previous_files(out: Path) -> set[str]:
    """Names apogen wrote into ``out`` last time (from its manifest), or an empty set."""
    try:
        m = json.loads((out / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return set()
    if not isinstance(m, dict) or not str(m.get("generator", "")).startswith("apogen"):
        return set()
    if "files" in m:
        return set(m["files"])
    # generations before the manifest listed its files
    fams = {f.get("family") for f in m.get("functions", [])}
    return ({"apo_status.h", "apogen.mk", "apogen.cmake", "manifest.json", "README.md"}
            | {f"apo_{x}.{ext}" for x in fams if x for ext in ("c", "h")})


def recover(out: Path) -> str | None:
    """Finish or discard an interrupted write in ``out``; returns what was done, or None."""
    staging = Path(out) / STAGING
    if not staging.is_dir():
        return None
    plan_file = staging / PLAN
    try:
        plan = json.loads(plan_file.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        shutil.rmtree(staging, ignore_errors=True)
        return "discarded an interrupted generation (the folder kept the previous one)"
    _apply(Path(out), staging, plan)
    return "completed an interrupted generation"


def _apply(out: Path, staging: Path, plan: dict) -> None:
    for name in plan["write"]:
        src = staging / name
        if src.exists():
            os.replace(src, out / name)
    for name in plan["remove"]:
        try:
            (out / name).unlink()
        except FileNotFoundError:
            pass
    (staging / PLAN).unlink()
    shutil.rmtree(staging, ignore_errors=True)


def write_tree(files: dict[str, str], out: Path) -> dict[str, list[str]]:
    """Write ``files`` (name -> text) into ``out`` under the rules above. Returns the names
    written, unchanged and removed. Raises OutputError (nothing changed) on a name clash with
    a file apogen did not write."""
    out = check_out(out)
    out.mkdir(parents=True, exist_ok=True)
    recover(out)
    ours = _previous_files(out)
    foreign = sorted(n for n in files if (out / n).exists() and n not in ours)
    if foreign:
        raise OutputError(f"{out / foreign[0]} exists and was not written by apogen "
                          f"(not in {out / 'manifest.json'}); move it away or choose another output folder")
    write, same = [], []
    for name, text in files.items():
        try:
            unchanged = (out / name).read_text(encoding="utf-8") == text
        except (OSError, UnicodeDecodeError):
            unchanged = False
        (same if unchanged else write).append(name)
    remove = sorted(n for n in ours - set(files) if (out / n).is_file())
    if write or remove:
        staging = out / STAGING
        staging.mkdir()
        # the manifest goes last, so that a half-moved set never shows the new one's manifest
        write.sort(key=lambda n: n == "manifest.json")
        for name in write:
            with open(staging / name, "w", encoding="utf-8", newline="") as fh:
                fh.write(files[name])
                fh.flush()
                os.fsync(fh.fileno())
        plan = {"write": write, "remove": remove}
        tmp = staging / f"{PLAN}.tmp"
        tmp.write_text(json.dumps(plan), encoding="utf-8")
        os.replace(tmp, staging / PLAN)  # the commit point
        _apply(out, staging, plan)
    return {"written": sorted(write), "unchanged": sorted(same), "removed": remove}


def diff_tree(files: dict[str, str], out: Path, context: int = 1, max_lines: int = 20) -> list[str]:
    """A short summary of how the folder ``out`` differs from ``files`` ([] if equal). Only
    apogen's own files count: the user's other files in the folder are not looked at."""
    out = Path(out)
    lines: list[str] = []
    if (out / STAGING).is_dir():
        lines.append(f"interrupted generation pending in {out / STAGING} (run `apogen generate`)")
    present = {n for n in set(files) | _previous_files(out) if (out / n).is_file()}
    for name in sorted(set(files) | present):
        if name not in present:
            lines.append(f"missing: {name}")
            continue
        if name not in files:
            lines.append(f"not generated any more (stale file): {name}")
            continue
        old = (out / name).read_text(encoding="utf-8")
        if old != files[name]:
            d = list(difflib.unified_diff(old.splitlines(), files[name].splitlines(), f"{out.name}/{name}",
                                          f"generated/{name}", n=context, lineterm=""))
            changed = sum(1 for x in d if x[:1] in "+-" and x[:3] not in ("+++", "---"))
            lines.append(f"differs: {name} ({changed} lines changed)")
            lines.extend("    " + x for x in d[2:2 + max_lines // 2])
    return lines
