"""The ``apogen`` command line."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from apogen import __version__
from apogen.config import ConfigError, load

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_OUT = ROOT / "generated"


def _derive(cfg, progress: bool = True, only: list[str] | None = None):
    from apogen.derive.registry import REGISTRY

    entries = REGISTRY if only is None else {n: REGISTRY[n] for n in only}
    progress = progress and sys.stderr.isatty()
    kernels = []
    try:
        for i, (name, build) in enumerate(entries.items()):
            if progress:
                bar = "#" * (i * 20 // len(entries))
                print(f"\r[{bar:<20}] {i}/{len(entries)} deriving {name:<12}", end="", file=sys.stderr, flush=True)
            kernels.extend(build(cfg))
    finally:
        if progress:
            print(f"\r{'':<60}\r", end="", file=sys.stderr, flush=True)
    return kernels


def render(cfg, progress: bool = True, only: list[str] | None = None) -> dict[str, str]:
    """Derive every registered kernel (or the registry entries ``only``) and render the
    generated tree (nothing is written)."""
    from apogen import emit
    from apogen.derive.saa import DerivationError

    try:
        kernels = _derive(cfg, progress, only)
    except DerivationError as exc:
        raise ConfigError(str(exc)) from None
    return emit.render(cfg, kernels)


def cmd_generate(args) -> int:
    from apogen import emit

    cfg = load(args.config).with_precision(args.precision)
    out = Path(args.out) if args.out else DEFAULT_OUT
    t0 = time.perf_counter()
    files = render(cfg, progress=not args.quiet)
    if args.check:
        diff = emit.diff_tree(files, out)
        if diff:
            print(f"apogen: {out} is stale: it is not what `apogen generate` produces", file=sys.stderr)
            for line in diff[:40]:
                print("  " + line, file=sys.stderr)
            return 1
        print(f"{out}: up to date ({len(files)} files)")
        return 0
    emit.write_tree(files, out)
    if not args.quiet:
        print(f"wrote {len(files)} files to {out} ({cfg.precision}, {time.perf_counter() - t0:.1f} s)")
    return 0


def cmd_list(args) -> int:
    from apogen.derive.registry import REGISTRY
    from apogen import emit

    cfg = load(args.config).with_precision(args.precision)
    only = None
    if getattr(args, "only", None):
        only = [x.strip() for x in args.only.split(",") if x.strip()]
        unknown = [x for x in only if x not in REGISTRY]
        if unknown:
            print(f"apogen: list --only: unknown registry entr{'y' if len(unknown) == 1 else 'ies'} "
                  f"{', '.join(unknown)}; one of {', '.join(REGISTRY)}", file=sys.stderr)
            return 2
    kernels = _derive(cfg, only=only)
    kinds = ("add", "mul", "div", "sqrt", "trig", "other")
    funcs = [emit.lower(k, cfg.precision) for k in kernels]
    w = max(len(f.name) for f in funcs) + 2
    wf = max(len(k.family) for k in kernels) + 2
    print(f"{'function':<{w}}{'family':<{wf}}" + "".join(f"{k:>7}" for k in kinds))
    for k, f in zip(kernels, funcs):
        print(f"{f.name:<{w}}{k.family:<{wf}}" + "".join(f"{f.ops[x]:>7}" for x in kinds))
    print(f"{len(kernels)} functions in {len(only or REGISTRY)} registry entries")
    return 0


def cmd_validate(args) -> int:
    from apogen.harness.check import validate

    return validate.main(args)


def cmd_bench(args) -> int:
    if args.suite == "plant":
        from apogen.harness.sim import plant as plant_sim

        plant_sim._bench()
        return 0
    if args.suite == "guidance":
        from apogen.harness.bench import guidance as bench_guidance

        return bench_guidance.main(args)
    if args.suite == "lq":
        from apogen.harness.bench import lq as bench_lq

        return bench_lq.main(args)
    from apogen.harness.bench import kernels as bench

    return bench.main(args)


def cmd_report(args) -> int:
    if args.what == "lq":
        from apogen.harness.report import lq as lq_report

        return lq_report.main(args)
    if args.what == "guidance":
        from apogen.harness.report import guidance as guidance_report

        return guidance_report.main(args)
    raise ConfigError(f"report: unknown report {args.what!r}")


def cmd_simulate(args) -> int:
    from apogen.harness.sim import plant as plant_sim

    return plant_sim.main(args)


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="apogen", description="Symbolic-to-C generator for proximity-operations guidance.")
    p.add_argument("--version", action="version", version=f"apogen {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    g = sub.add_parser("generate", help="derive and emit C sources into generated/")
    g.add_argument("--config", help="TOML configuration (default: built-in defaults)")
    g.add_argument("--out", help=f"output folder (default: {DEFAULT_OUT})")
    g.add_argument("--precision", choices=("double", "float"), help="overrides the configuration")
    g.add_argument("--check", action="store_true", help="exit 1 if the output folder is stale")
    g.add_argument("--quiet", action="store_true")
    g.set_defaults(func=cmd_generate)

    ls = sub.add_parser("list", help="the registered kernels with op counts")
    ls.add_argument("--config")
    ls.add_argument("--precision", choices=("double", "float"))
    ls.add_argument("--only", help="comma-separated registry entries (e.g. cwh,guid_cwh; default: all)")
    ls.set_defaults(func=cmd_list)

    v = sub.add_parser("validate", help="compare the generated C with independent numerics")
    v.add_argument("--gen", help="generated folder to validate (default: generated/)")
    v.add_argument("--precision", choices=("double", "float", "both"), default="both",
                   help="float: validates a float generation made in a temporary folder")
    v.add_argument("--cases", type=int, default=60, help="random cases per kernel")
    v.add_argument("--seed", type=int, default=2011)
    v.set_defaults(func=cmd_validate)

    b = sub.add_parser("bench", help="ns per call against CasADi-generated C and plain sympy.ccode")
    b.add_argument("--calls", type=int, default=200000, help="calls per function and variant")
    b.add_argument("--only", help="comma-separated function names (without apo_)")
    b.add_argument("--suite", choices=("kernels", "lq", "guidance", "plant"), default="kernels",
                   help="kernels: STM/TPBVP against CasADi and sympy.ccode; lq: Riccati kernels against DRE "
                   "integration; guidance: APF/AAPF steps (ns/step, op counts) and campaign throughput; "
                   "plant: simulated seconds per wall-clock second per scenario and a profile")
    b.add_argument("--samples", type=int, default=200, help="guidance: samples per throughput measurement")
    b.set_defaults(func=cmd_bench)
    r = sub.add_parser("report", help="reproduce the dissertation's tables from the generated C")
    r.add_argument("what", choices=("lq", "guidance"),
                   help="lq: chapter 7 (Tables 7-2 to 7-6 and 7-3); guidance: chapters 5, 6 and 8.1 "
                   "(Tables 5-1, 5-2, 6-1, 6-2, the Monte Carlo campaigns of Tables 8-1, 8-2)")
    r.add_argument("--gen", help="generated folder (default: generated/)")
    r.add_argument("--json", help="write the tables as JSON to this file")
    r.add_argument("--plots", help="write PNG figures into this folder")
    r.add_argument("--samples", type=int, default=1000, help="guidance: Monte Carlo samples per campaign")
    r.add_argument("--workers", type=int, default=None, help="guidance: worker processes (default: all cores)")
    r.add_argument("--seed", type=int, default=2011, help="guidance: campaign seed")
    r.add_argument("--quiet", action="store_true", help="guidance: no progress bars")
    r.set_defaults(func=cmd_report)

    s = sub.add_parser("simulate", help="fly a chapter 8.2 scenario in the high-fidelity plant with the generated C")
    s.add_argument("scenario", help="apf, aapf, apf_obstacle, aapf_obstacle, final_approach or all")
    s.add_argument("--out", default="sim_out", help="folder for the time histories (NPZ) and figures (PNG)")
    s.add_argument("--ideal", action="store_true", help="ideal thrusters and wheels (for comparison)")
    s.add_argument("--undisturbed", action="store_true",
                   help="two-body gravity only: no J2-J6, drag, solar pressure, Sun or Moon (for comparison)")
    s.add_argument("--json", help="write each scenario's summary (final range, effort, ...) to this file")
    s.add_argument("--t-end", dest="t_end", type=float, default=None, help="end time, s (default: the scenario's)")
    s.add_argument("--dt", type=float, default=None,
                   help="control period, s (default: the scenario's, 1 s; final approach 0.1 s); the APF/AAPF "
                        "impulse bound follows as f_max dt")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_simulate)
    return p


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"apogen: configuration error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
