"""The measurement record of a generated folder: what the harness measured of each function's C.

``apogen validate --record`` (the largest error over the envelope, with the reference used) and
``python3 -m apogen.harness.flight --record`` (stack and code bytes per target) write
``measured.json`` into the generated folder they measured. ``apogen generate`` reads it back and
copies each function's measurements into its ``manifest.json`` entry (``measured``) while the
function's C is the code that was measured: every measurement carries the ``code_sha256`` of the
function it was made on (its signature, body, the static helpers it calls and its state type, and
the precision), and a measurement of other code is reported as not measured.

So the generation stays a pure function of its inputs (the configuration and this record) and
reproducible byte for byte on a machine without the cross compilers, and a measurement never
outlives the code it describes. The record is the harness's file: ``apogen generate`` never writes
or removes it.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from apogen.errors import ConfigError

#: the record's file name in a generated folder
RECORD = "measured.json"
#: the parts of a function's record, and the command that writes each
PARTS = {"accuracy": "apogen validate --record", "resources": "python3 -m apogen.harness.flight --record"}
_NOTE = ("written by `apogen validate --record` (accuracy) and `python3 -m apogen.harness.flight --record` "
         "(resources); `apogen generate` copies a function's measurements into manifest.json while its "
         "code_sha256 matches the generated C")


def code_digest(f) -> str:
    """The SHA-256 of what a lowered function (``apogen.emit.CFunction``) compiles to: its
    signature, body, the static helpers it calls, its state type and the precision."""
    h = hashlib.sha256()
    parts = [f.manifest.get("precision", ""), f.signature, *f.body]
    for name in sorted(f.helpers):
        parts += [name, f.helpers[name]]
    if f.state is not None:
        parts.append(f.state["c_declaration"])
    for p in parts:
        h.update(p.encode("utf-8") + b"\0")
    return h.hexdigest()


def read(folder: Path) -> dict:
    """The record of ``folder`` ({} if it has none). A record that is not valid JSON of the
    expected shape is a ConfigError naming the file."""
    path = Path(folder) / RECORD
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read ({exc.strerror})") from None
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ConfigError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict) or not isinstance(data.get("functions", {}), dict):
        raise ConfigError(f"{path}: not a measurement record (expected an object with `functions`)")
    return data


def entry(record: dict, name: str, digest: str) -> dict:
    """The ``measured`` member of one function's manifest entry: each part of the record made on
    this code, or null with the reason and the command that measures it."""
    rec = record.get("functions", {}).get(name, {})
    out: dict = {"code_sha256": digest}
    for part, command in PARTS.items():
        got = rec.get(part)
        if got is None:
            out[part] = None
            out[f"{part}_note"] = f"not measured: run `{command}`, then `apogen generate`"
        elif got.get("code_sha256") != digest:
            out[part] = None
            out[f"{part}_note"] = (f"the recorded measurement is of other code: run `{command}` again, "
                                   "then `apogen generate`")
        else:
            out[part] = {k: v for k, v in got.items() if k != "code_sha256"}
    return out


def update(folder: Path, part: str, measurements: dict[str, dict]) -> Path:
    """Replace ``part`` (accuracy or resources) of the named functions in ``folder``'s record,
    keeping everything else; each measurement must carry its ``code_sha256``. Written to a
    temporary name and renamed: a reader never sees half a record."""
    if part not in PARTS:
        raise ValueError(part)
    folder = Path(folder)
    data = read(folder)
    funcs = dict(data.get("functions", {}))
    for name, m in measurements.items():
        if "code_sha256" not in m:
            raise ValueError(f"{name}: a measurement without code_sha256")
        funcs[name] = dict(funcs.get(name, {}), **{part: m})
    out = {"note": _NOTE, "functions": {k: funcs[k] for k in sorted(funcs)}}
    path = folder / RECORD
    tmp = path.with_name(f".{RECORD}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def digests(manifest: dict) -> dict[str, str]:
    """Function name -> code_sha256, from a generated folder's manifest."""
    return {f["name"]: f["measured"]["code_sha256"] for f in manifest["functions"] if "measured" in f}
