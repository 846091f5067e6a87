"""``python3 -m apogen.harness.flight [--gen DIR] ...``: the flight build of a generated tree, with
the stack and size table of its functions (Markdown), what the objects call and what the test
image pulls; ``--json FILE`` writes the whole measurement, ``--survey`` the libc calls per
optimisation level."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from apogen.harness.flight.toolchain import TARGETS, FlightError, classify, libc_survey, measure


def table(rep, sort: str = "name") -> str:
    """A Markdown table: one row per function, stack and code bytes per target."""
    ts = rep.targets
    head = "| function | " + " | ".join(f"{t} stack | {t} code" for t in ts) + " |"
    rule = "|---|" + "---:|---:|" * len(ts)
    names = list(rep.functions)
    if sort in ("stack", "code"):
        key = "stack_bytes" if sort == "stack" else "code_bytes"
        names.sort(key=lambda n: -rep.functions[n][ts[0]][key])
    rows = []
    for n in names:
        cells = []
        for t in ts:
            c = rep.functions[n][t]
            mark = "" if c["stack_kind"] == "static" else f" ({c['stack_kind']})"
            cells += [f"{c['stack_bytes']}{mark}", str(c["code_bytes"])]
        rows.append(f"| `{n}` | " + " | ".join(cells) + " |")
    return "\n".join([head, rule, *rows])


def summary(rep) -> str:
    lines = [f"tree: {rep.gen_dir} ({rep.precision}), {rep.opt}"]
    for t in rep.targets:
        lines.append(f"{t}: {rep.toolchains[t]}  [{TARGETS[t].doc}]")
        costs = [(n, per[t]) for n, per in rep.functions.items()]
        s = max(costs, key=lambda x: x[1]["stack_bytes"])
        c = max(costs, key=lambda x: x[1]["code_bytes"])
        total = sum(x[1]["code_bytes"] for x in costs)
        lines.append(f"  max stack {s[1]['stack_bytes']} B ({s[0]}), max code {c[1]['code_bytes']} B ({c[0]}), "
                     f"code of all functions {total} B")
        for f, syms in rep.undefined[t].items():
            kinds = {}
            for sym in syms:
                kinds.setdefault(classify(sym), []).append(sym)
            lines.append(f"  {f}: " + "; ".join(f"{k} {' '.join(v)}" for k, v in sorted(kinds.items())))
        if t in rep.images:
            im = rep.images[t]
            lines.append(f"  image: text {im['text_bytes']} B (baseline {im['baseline_text_bytes']} B); "
                         f"double helpers {im['double_helpers'] or 'none'}; double libm {im['double_libm'] or 'none'}; "
                         f"libc members {im['libc'] or 'none'}")
    return "\n".join(lines)


def measurements(rep) -> dict[str, dict]:
    """The resources part of the measurement record (apogen.measured): per function, the stack
    (the worst path through what it calls, from -fstack-usage and the call graph) and code bytes
    per target, with the compiler and its flags, and the function's code digest."""
    from apogen import measured

    manifest = json.loads((Path(rep.gen_dir) / "manifest.json").read_text(encoding="utf-8"))
    digests = measured.digests(manifest)
    flags = rep.manifest_entry()["flags"]
    return {name: {"code_sha256": digests[name], "command": "python3 -m apogen.harness.flight --record",
                   "targets": {t: {"stack_bytes": c["stack_bytes"], "stack_kind": c["stack_kind"],
                                   "code_bytes": c["code_bytes"], "compiler": rep.toolchains[t],
                                   "flags": " ".join(flags[t])} for t, c in per.items()}}
            for name, per in rep.functions.items() if name in digests}


def record(rep) -> Path:
    from apogen import measured

    return measured.update(Path(rep.gen_dir), "resources", measurements(rep))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python3 -m apogen.harness.flight", description=__doc__)
    p.add_argument("--gen", default="generated", help="the generated tree (default: generated)")
    p.add_argument("--targets", nargs="+", choices=sorted(TARGETS), help="default: by the tree's precision")
    p.add_argument("--opt", default="-O2")
    p.add_argument("--jobs", type=int, default=2)
    p.add_argument("--sort", choices=("name", "stack", "code"), default="name")
    p.add_argument("--json", metavar="FILE", help="write the measurement (Report.as_dict()) as JSON")
    p.add_argument("--survey", action="store_true", help="the libc calls at -O0 ... -Og instead")
    p.add_argument("--record", action="store_true", help="write each function's stack and code bytes into the "
                   "tree's measurement record (measured.json); `apogen generate` carries them into the manifest")
    args = p.parse_args(argv)
    if not (Path(args.gen) / "manifest.json").is_file():
        print(f"{args.gen}: no manifest.json", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        if args.survey:
            out = libc_survey(args.gen, args.targets, jobs=args.jobs)
            for opt, per in out.items():
                for t, files in per.items():
                    print(f"{opt} {t}: " + ("; ".join(f"{f} {' '.join(s)}" for f, s in files.items()) or "none"))
            if args.json:
                Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
        else:
            rep = measure(args.gen, args.targets, opt=args.opt, jobs=args.jobs)
            print(summary(rep))
            print()
            print(table(rep, args.sort))
            if args.json:
                Path(args.json).write_text(json.dumps(rep.as_dict(), indent=1) + "\n")
            if args.record:
                path = record(rep)
                print(f"\nrecorded the stack and code bytes of {len(rep.functions)} functions in {path}; "
                      "run `apogen generate` to carry them into the manifest")
    except FlightError as exc:
        print(exc, file=sys.stderr)
        return 1
    print(f"\n({time.perf_counter() - t0:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
