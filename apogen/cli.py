"""The ``apogen`` command line: argument parsing and messages only; the work is in the API
(``apogen``, ``apogen.pipeline``, ``apogen.output``) and in the harness."""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from apogen import __version__
from apogen.errors import ApogenError, UsageError

SCENARIOS = ("apf", "aapf", "apf_obstacle", "aapf_obstacle", "apf_margin", "aapf_margin", "apf_obstacle_margin",
             "aapf_obstacle_margin", "planner", "planner_obstacle",
             "planner_obstacle_on_path", "final_approach", "all")
# the commands that build and fly the C, and the modules they need beyond the core install
HARNESS_COMMANDS = ("validate", "fuzz", "bench", "report", "simulate", "campaign")
HARNESS_MODULES = ("cffi", "scipy", "casadi", "brahe", "matplotlib", "threadpoolctl")


def _needs_extra(args) -> bool:
    """Whether the command builds or flies the C through the harness extra (fuzz and the
    generator bench need only a compiler)."""
    if args.command == "bench":
        return args.suite != "generator"
    return args.command in ("validate", "report", "simulate", "campaign")


def _find_spec(name: str):
    from importlib.util import find_spec

    return find_spec(name)


def _extra_message(command: str, module: str) -> str:
    return f"apogen: {command} needs the harness extra: pip install 'apogen[harness]' (missing module {module})"


class _Parser(argparse.ArgumentParser):
    """Usage errors: the usage line, then one ``apogen: ...`` line, exit 2."""

    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(2, f"apogen: {self.prog.removeprefix('apogen ')}: {message}\n"
                  if self.prog != "apogen" else f"apogen: {message}\n")


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text}")
    return v


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {v}")
    return v


def _progress(args):
    from apogen.progress import Progress

    return Progress(quiet=getattr(args, "quiet", False))


def _only(args) -> list[str] | None:
    if not getattr(args, "only", None):
        return None
    return [x.strip() for x in args.only.split(",") if x.strip()]


def _gen_dir(args) -> str:
    """The generated folder the harness commands read: --gen, else the project's output folder
    (apogen.toml here, or ./generated) when it holds a generation, else the default generation
    (the source checkout's, or one made once in the user's cache)."""
    from apogen import default_generated, project

    if getattr(args, "gen", None):
        g = Path(args.gen)
        if not (g / "manifest.json").is_file():
            raise UsageError(f"--gen {args.gen}: no generated tree there (no manifest.json); "
                             "run `apogen generate --out` first")
        return str(_whole_generation(g, f"--gen {args.gen}"))
    out = project.load(getattr(args, "config", None)).out
    if (out / "manifest.json").is_file():
        return str(_whole_generation(out, f"the project's output folder {out}"))
    return str(default_generated(progress=_progress(args)))


def _whole_generation(folder: Path, what: str) -> Path:
    """``folder`` if its manifest.json is apogen's and every file it lists is there (before any
    build: a missing source would otherwise stop the compiler halfway), else a UsageError."""
    again = f"run `apogen generate --out {folder}` again"
    try:
        m = json.loads((folder / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UsageError(f"{what}: manifest.json is not readable as JSON ({exc}); {again}") from None
    funcs = m.get("functions") if isinstance(m, dict) else None
    if not (isinstance(m, dict) and str(m.get("generator", "")).startswith("apogen")
            and m.get("precision") in ("double", "float") and isinstance(funcs, list)):
        raise UsageError(f"{what}: manifest.json is not the manifest of an apogen generation; {again}")
    names = m.get("files")
    if not isinstance(names, list):  # generations before the manifest listed its files
        names = ["apo_status.h"] + [f"apo_{f.get('family')}.{x}" for f in funcs if isinstance(f, dict)
                                    for x in ("c", "h")]
    missing = sorted({str(n) for n in names if not (folder / str(n)).is_file()})
    if missing:
        more = f" and {len(missing) - 3} more" if len(missing) > 3 else ""
        raise UsageError(f"{what}: the generation is incomplete: {', '.join(missing[:3])}{more} missing "
                         f"(listed in its manifest.json); {again}")
    return folder


# -- commands -------------------------------------------------------------------------------------

def cmd_init(args) -> int:
    from apogen import project

    path = project.init(Path(args.dir))
    print(f"wrote {path} (every default, commented); edit it, then run `apogen generate`")
    return 0


def cmd_generate(args) -> int:
    from apogen import measured, output, pipeline, project

    proj = project.load(args.config)
    cfg = proj.config.with_precision(args.precision)
    out = Path(args.out).absolute() if args.out else proj.out
    if args.check:
        if out.exists() and not out.is_dir():
            raise UsageError(f"output folder {out} is an existing file")
    else:
        output.check_tree(out)
    progress = _progress(args)
    t0 = time.perf_counter()
    with progress:
        files = pipeline.render(cfg, _only(args), progress=progress, jobs=args.jobs,
                                use_cache=not args.no_cache, record=measured.read(out))
        if args.check:
            diff = output.diff_tree(files, out)
            if diff:
                print(f"apogen: {out} is stale: it is not what `apogen generate` produces", file=sys.stderr)
                inputs = _other_inputs(out, files)
                if inputs:
                    print("  " + inputs, file=sys.stderr)
                for line in diff[:40]:
                    print("  " + line, file=sys.stderr)
                return 1
            print(f"{out}: up to date ({len(files)} files)")
            return 0
        res = output.write_tree(files, out, on_wait=lambda: progress.log(
            f"{out}: another apogen run is writing it; waiting for it to end"))
    if not args.quiet:
        parts = [f"{len(res['written'])} written", f"{len(res['unchanged'])} unchanged"]
        if res["removed"]:
            parts.append(f"{len(res['removed'])} removed ({', '.join(res['removed'])})")
        print(f"{out}: {', '.join(parts)} ({cfg.precision}, {time.perf_counter() - t0:.1f} s)")
    return 0


def _other_inputs(out: Path, files: dict) -> str | None:
    """When the versions of the derivation inputs (sympy, mpmath, numpy, jinja2) recorded in the
    folder's manifest are not those running: a line naming them and the pins that reproduce it."""
    def inputs(text):
        try:
            recorded = json.loads(text).get("derivation_inputs")
        except (ValueError, AttributeError):
            return {}
        return recorded if isinstance(recorded, dict) else {}

    try:
        made = inputs((out / "manifest.json").read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        return None
    this = inputs(files["manifest.json"])
    other = [n for n in made if this.get(n) != made[n]]
    if not other:
        return None
    was = ", ".join(f"{n} {made[n]}" for n in other)
    now = ", ".join(f"{n} {this.get(n, 'absent')}" for n in other)
    pins = " ".join(f"'{n}=={made[n]}'" for n in other)
    return (f"it was generated with {was}; this is {now} (to reproduce it: pip install {pins}; constraints.txt "
            "in a source checkout pins those of its committed generated/)")


def cmd_list(args) -> int:
    from apogen import pipeline, project

    cfg = project.load(args.config).config.with_precision(args.precision)
    progress = _progress(args)
    with progress:
        funcs = pipeline.lowered(cfg, _only(args), progress=progress)
    kinds = ("add", "mul", "div", "sqrt", "trig", "other")
    if args.json:
        json.dump([{"name": f.name, "family": f.family, "header": f.manifest["header"],
                    "signature": f.signature, "statuses": ["APO_" + s for s in f.statuses], "ops": f.ops,
                    "summary": f.summary} for f in funcs], sys.stdout, indent=1)
        print()
        return 0
    w = max(len(f.name) for f in funcs) + 2
    wf = max(len(f.family) for f in funcs) + 2
    print(f"{'function':<{w}}{'family':<{wf}}" + "".join(f"{k:>7}" for k in kinds))
    for f in funcs:
        print(f"{f.name:<{w}}{f.family:<{wf}}" + "".join(f"{f.ops[x]:>7}" for x in kinds))
    print(f"{len(funcs)} functions in {len(pipeline.check_entries(_only(args)))} registry entries")
    return 0


def cmd_validate(args) -> int:
    from apogen.harness.check import validate

    args.gen = _gen_dir(args)
    return validate.main(args)


def cmd_fuzz(args) -> int:
    import shutil

    from apogen.harness.check import fuzz

    if shutil.which(args.compiler) is None:
        raise UsageError(f"--compiler {args.compiler}: not found on PATH")
    if args.precision == "float" and not args.gen:
        args.gen = str(fuzz.float_tree(progress=_progress(args)))
    else:
        args.gen = _gen_dir(args)
    precision = json.loads((Path(args.gen) / "manifest.json").read_text())["precision"]
    if args.precision and precision != args.precision:
        raise UsageError(f"--gen {args.gen} is a {precision} generation, not {args.precision}")
    return fuzz.main(args)


def cmd_bench(args) -> int:
    if args.suite == "generator":
        from apogen.harness.bench import generator

        return generator.main(args)
    if args.suite == "plant":
        from apogen.harness.bench import plant as bench_plant

        return bench_plant.main(args)
    if args.suite == "planner":
        from apogen.harness.bench import planner as bench_planner

        return bench_planner.main(args)
    args.gen = _gen_dir(args)
    if args.suite == "guidance":
        from apogen.harness.bench import guidance

        return guidance.main(args)
    if args.suite == "lq":
        from apogen.harness.bench import lq

        return lq.main(args)
    from apogen.harness.bench import kernels

    return kernels.main(args)


def cmd_report(args) -> int:
    # the generated folder is found (or made) once the report has checked its outputs
    args.resolve_gen = lambda: _gen_dir(args)
    if args.what == "lq":
        from apogen.harness.report import lq

        return lq.main(args)
    if args.what == "ocp":
        from apogen.harness.report import ocp

        args.gap_samples = 100 if args.samples is None else args.samples
        return ocp.main(args)
    from apogen.harness.report import guidance

    if args.samples is None:
        args.samples = 1000

    return guidance.main(args)


def cmd_simulate(args) -> int:
    from apogen.harness.sim import plant

    return plant.main(args)


def cmd_campaign(args) -> int:
    from apogen.harness.campaign import plant_campaign

    return plant_campaign.main(args)


# -- the parser -----------------------------------------------------------------------------------

def _config_options(p, precision=True):
    p.add_argument("--config", metavar="FILE",
                   help="TOML configuration (default: apogen.toml in the working folder, else the built-in defaults)")
    if precision:
        p.add_argument("--precision", choices=("double", "float"), help="overrides the configuration's precision")


def _gen_option(p, planner: str = ""):
    p.add_argument("--gen", metavar="DIR",
                   help="generated folder to use (default: the project's output folder if it holds a "
                        f"generation, else the default generation){planner}")
    p.add_argument("--config", metavar="FILE", help="project configuration, to find its output folder "
                   "(default: apogen.toml in the working folder)")


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="apogen", description="Symbolic-to-C generator for proximity-operations guidance: "
                "derive the mathematics with SymPy, emit fixed-cost C99, prove it against independent numerics.")
    p.add_argument("--version", action="version", version=f"apogen {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)

    def cmd(name, help, description):
        return sub.add_parser(name, help=help, description=description)

    i = cmd("init", "write a commented apogen.toml with every default",
            "Write apogen.toml (every key at its default, each commented) into the folder; an existing file "
            "is never overwritten.")
    i.add_argument("dir", nargs="?", default=".", help="folder to write apogen.toml into (default: .)")
    i.set_defaults(func=cmd_init)

    g = cmd("generate", "derive and emit the C sources",
            "Derive every registered kernel, lower it to C and write the generated tree. Only apogen's own "
            "files in the output folder are written or removed; the set changes atomically. Derivations are "
            "cached in the user's cache folder and run in parallel when cold.")
    _config_options(g)
    g.add_argument("--out", metavar="DIR", help="output folder (default: generated/ beside the configuration file, "
                   "or the configuration's `out`; without a file ./generated)")
    g.add_argument("--check", action="store_true", help="write nothing; exit 1 with a diff summary if the output "
                   "folder is not what would be generated")
    g.add_argument("--only", metavar="ENTRIES", help="comma-separated registry entries (e.g. cwh,guid_cwh; default: all)")
    g.add_argument("--jobs", type=_count, metavar="N", help="processes for cold derivations (default: the cores available)")
    g.add_argument("--no-cache", action="store_true", help="derive everything again (the cache is still refreshed)")
    g.add_argument("--quiet", action="store_true", help="no progress and no summary line")
    g.set_defaults(func=cmd_generate)

    ls = cmd("list", "the registered functions with op counts",
             "List every generated function with its family and operation counts (from the derivation cache "
             "when warm).")
    _config_options(ls)
    ls.add_argument("--only", metavar="ENTRIES", help="comma-separated registry entries (e.g. cwh,guid_cwh; default: all)")
    ls.add_argument("--json", action="store_true", help="print JSON (name, family, header, signature, statuses, ops)")
    ls.add_argument("--quiet", action="store_true", help="no progress lines")
    ls.set_defaults(func=cmd_list)

    v = cmd("validate", "compare the generated C with independent numerics",
            "Draw cases over each function's envelope and compare the generated C (built with cffi) with "
            "independent numerics: DOP853 integration, matrix exponentials, shooting, NumPy truth models. "
            "By default the everyday check (the --gen tree's precision, every row, fewer cases: below a "
            "minute of CPU); --full checks both precisions with more cases. Exit 1 if any row misses its target.")
    _gen_option(v)
    v.add_argument("--precision", choices=("double", "float", "both"), default=None,
                   help="the --gen tree is validated at its own precision, the other on a generation made in a "
                   "temporary folder (default: the --gen tree's precision; --full: both)")
    v.add_argument("--cases", type=_count, default=None, help="random cases per kernel (default: 30; --full: 60)")
    v.add_argument("--full", action="store_true", help="the complete check, several minutes: both precisions (the "
                   "other one generated in a temporary folder, cold the first time) and 60 cases per kernel; "
                   "--precision and --cases still choose")
    v.add_argument("--seed", type=int, default=2011, help="random seed (default: 2011)")
    v.add_argument("--json", metavar="FILE", help="also write the rows as JSON to this file")
    v.add_argument("--record", action="store_true", help="write each function's largest error into the measurement "
                   "record (measured.json) of the validated tree; `apogen generate` then carries it into the manifest")
    v.add_argument("--quiet", action="store_true", help="no progress lines")
    v.set_defaults(func=cmd_validate)

    fz = cmd("fuzz", "call every generated function with random inputs under sanitizers",
             "Build one C program from the manifest, with AddressSanitizer and UBSan, that calls every "
             "generated function with random inputs (in range, edges, zeros, 1e300, 1e-300, negatives, NaN, "
             "+-inf, random bits) and checks the status contract on every call: a listed status; on failure "
             "all outputs zero and the state unchanged; on success finite outputs. Prints calls per function "
             "and status; exit 1 on any violation.")
    _gen_option(fz)
    fz.add_argument("--precision", choices=("double", "float"),
                    help="float fuzzes a float generation made once in the cache (unless --gen)")
    fz.add_argument("--calls", type=_count, default=100000, help="calls per function (default: 100000)")
    fz.add_argument("--seed", type=int, default=1, help="random seed (default: 1)")
    fz.add_argument("--compiler", choices=("gcc", "clang"), default="gcc", help="compiler (default: gcc)")
    fz.add_argument("--json", metavar="FILE", help="also write the counts as JSON to this file")
    fz.add_argument("--quiet", action="store_true", help="no progress lines")
    fz.set_defaults(func=cmd_fuzz)

    b = cmd("bench", "time the generated C against the alternatives",
            "Benchmarks, timed side by side in one program as interleaved short batches (minimum over rounds).")
    b.add_argument("--suite", choices=("kernels", "lq", "guidance", "plant", "planner", "generator"), default="kernels",
                   help="kernels: STM/TPBVP against CasADi and sympy.ccode; lq: Riccati kernels against DRE "
                   "integration; guidance: APF/AAPF steps (ns/step, op counts) and campaign throughput; "
                   "plant: simulated seconds per wall-clock second per scenario and a profile; planner: "
                   "apo_cwh_plan, bare and through the plant's law, against OSQP's and QOCOGEN's generated L1 MPC "
                   "on the optimality-gap cases at a fixed 100 s arrival, flown and timed (needs the mpc extra; the "
                   "solvers are generated once into the user's cache); generator: cold "
                   "and warm times of generate, generate --check and list")
    _gen_option(b, planner="; planner: a double generation with [planner] enabled = true, its [planner] table also "
                "generated in float in the user's cache (default: the generation `apogen simulate planner` flies, "
                "in the user's cache)")
    b.add_argument("--calls", type=_count, help="kernels, lq, guidance: at most this many calls per function and "
                   "variant over all rounds (default: no cap, --seconds decides)")
    b.add_argument("--seconds", type=_positive, metavar="S", help="kernels, lq, guidance: wall time of the interleaved "
                   "rounds per function, all its variants together (default: 0.5)")
    b.add_argument("--batch-us", type=_positive, metavar="US", help="kernels, lq, guidance: target duration of one "
                   "timed batch, in microseconds (default: 30)")
    b.add_argument("--icount", choices=("auto", "perf", "valgrind", "none"), default="auto",
                   help="kernels, lq, guidance: instruction counter (default: auto, perf_event_open, else callgrind)")
    b.add_argument("--json", metavar="FILE", help="kernels, lq, guidance, planner: also write the rows as JSON to "
                   "this file")
    b.add_argument("--only", metavar="NAMES", help="kernels, lq, guidance: comma-separated function names (without apo_)")
    b.add_argument("--samples", type=_count, help="guidance: samples per throughput measurement (default 200); "
                   "planner: gap cases flown, spread over the 103 (default 12; 12 of the flights are timed)")
    b.add_argument("--quiet", action="store_true", help="no progress lines")
    b.set_defaults(func=cmd_bench)

    r = cmd("report", "reproduce the dissertation's tables and figures",
            "Reproduce the dissertation's tables from the generated C and print them next to its values; "
            "optionally write JSON and PNG figures.")
    r.add_argument("what", choices=("lq", "guidance", "ocp"),
                   help="lq: chapter 7 (Tables 7-2 to 7-6 and 7-3); guidance: chapters 5, 6 and 8.1 "
                   "(Tables 5-1, 5-2, 6-1, 6-2, the Monte Carlo campaigns of Tables 8-1, 8-2); ocp: chapter 4's "
                   "optimal-control baselines, their chapter 8.2 flights in the plant and the optimality gap")
    _gen_option(r)
    r.add_argument("--json", metavar="FILE", help="write the tables as JSON to this file")
    r.add_argument("--plots", metavar="DIR", help="write PNG figures into this folder; apogen replaces only files it "
                   "wrote there, and a second run on the folder stops")
    r.add_argument("--samples", type=_count, default=None,
                   help="guidance: Monte Carlo samples per campaign (default 1000); ocp: initial conditions "
                   "of the gap table (default 100)")
    r.add_argument("--quick", action="store_true", help="ocp: coarse grids, short flights, few gap cases (tests)")
    r.add_argument("--workers", type=_count, default=None, help="guidance: worker processes (default: all cores)")
    r.add_argument("--seed", type=int, default=2011, help="guidance: campaign seed")
    r.add_argument("--quiet", action="store_true", help="no progress")
    r.set_defaults(func=cmd_report)

    s = cmd("simulate", "fly a chapter 8.2 scenario in the high-fidelity plant",
            "Fly a chapter 8.2 scenario in the high-fidelity plant (brahe gravity and ephemerides, drag, "
            "solar pressure, thrusters, reaction wheels) with the generated C of the project's configuration in "
            "the loop (its [guidance.cwh] keys win over the scenario's own values); write the time histories (NPZ) "
            "and figures (PNG) and print the results next to the dissertation's, with the configuration flown.")
    s.add_argument("scenario", choices=SCENARIOS, metavar="SCENARIO",
                   help="one of " + ", ".join(SCENARIOS))
    s.add_argument("--out", default="sim_out", metavar="DIR",
                   help="folder for the time histories (NPZ) and figures (PNG) (default: sim_out); apogen "
                        "replaces only files it wrote there, and a second run on the folder stops")
    s.add_argument("--config", metavar="FILE",
                   help="the project configuration whose [guidance.cwh] and [lq.final_approach] the scenarios "
                        "fly (default: apogen.toml in the working folder, else the built-in defaults)")
    s.add_argument("--ideal", action="store_true", help="ideal thrusters and wheels (for comparison)")
    s.add_argument("--undisturbed", action="store_true",
                   help="two-body gravity only: no J2-J6, drag, solar pressure, Sun or Moon (for comparison)")
    s.add_argument("--json", metavar="FILE", help="write each scenario's summary (final range, effort, ...) to this file")
    s.add_argument("--t-end", dest="t_end", type=_positive, default=None, metavar="S",
                   help="end time, s (default: the scenario's); at most 1,000,000 control periods")
    s.add_argument("--dt", type=_positive, default=None, metavar="S",
                   help="control period, s, at most the end time (default: the scenario's, 1 s; final approach "
                        "0.1 s); the APF/AAPF impulse bound follows as f_max dt unless the configuration sets "
                        "[guidance.cwh] bound")
    s.add_argument("--plant", choices=("fast", "reference"), default="fast",
                   help="fast: the plant in C (default); reference: the Python plant it is validated against")
    s.add_argument("--quiet", action="store_true", help="no progress")
    s.set_defaults(func=cmd_simulate)

    c = cmd("campaign", "a dispersed Monte Carlo campaign of a chapter 8.2 scenario in the plant",
            "Fly N dispersed samples of a chapter 8.2 scenario in the high-fidelity plant (dispersions and "
            "navigation errors from the [campaign.NAME] table of the configuration), on this machine or a "
            "Dask cluster. Each finished sample is appended to DIR/samples.csv at once; DIR/summary.json holds "
            "the success rate and percentiles; figures go to DIR. A killed campaign continues with --resume.")
    c.add_argument("scenario", metavar="SCENARIO", help="one of " + ", ".join(SCENARIOS[:-1]))
    c.add_argument("--samples", type=_count, required=True, metavar="N", help="number of samples (ids 0 .. N-1)")
    c.add_argument("--scheduler", metavar="local|ADDRESS", default=None,
                   help="Dask: local starts a LocalCluster of --workers processes; an address (tcp://host:8786) "
                        "uses an existing cluster (needs pip install 'apogen[cluster]'; default: no Dask, "
                        "--workers local processes)")
    c.add_argument("--workers", type=_count, default=1, metavar="K", help="worker processes (default: 1)")
    c.add_argument("--seed", type=int, default=2011, help="campaign seed (default: 2011); sample i depends only on "
                   "the seed and i")
    c.add_argument("--out", required=True, metavar="DIR", help="results folder; apogen writes only its own files "
                   "there, and a second campaign on the folder stops")
    c.add_argument("--resume", action="store_true", help="continue the campaign in --out, flying only the missing samples")
    c.add_argument("--config", metavar="FILE", help="the project configuration: its [campaign.NAME] table (no table: "
                   "no dispersion) and the [guidance.cwh] and [lq.final_approach] the samples fly (default: "
                   "apogen.toml in the working folder, else the built-in defaults)")
    c.add_argument("--name", metavar="NAME", help="the [campaign.NAME] table to use (default: the scenario's name)")
    c.add_argument("--plant", choices=("fast", "reference"), default="fast",
                   help="fast: the plant in C (default); reference: the Python plant it is validated against")
    c.add_argument("--quiet", action="store_true", help="no progress")
    c.set_defaults(func=cmd_campaign)
    return p


def _check_outputs(args) -> None:
    """Every file and folder a command will write is checked before it does any work."""
    from apogen import output

    if isinstance(getattr(args, "json", None), str):
        output.check_file_target(args.json, "--json")
    if getattr(args, "plots", None):
        output.check_out(Path(args.plots))


def _stdout_closed() -> int:
    """The reader of stdout went away (``apogen list --json | head -1``): stop quietly, as Unix
    tools do, with the status a shell gives a command ended by SIGPIPE (128 + 13). Python's idiom:
    stdout goes to /dev/null, so that the interpreter's last flush at exit finds no closed pipe."""
    import os

    try:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    except (OSError, ValueError):
        pass
    return 141


def main(argv=None) -> int:
    try:
        try:
            args = parser().parse_args(argv)
            missing = [m for m in HARNESS_MODULES if _needs_extra(args) and _find_spec(m) is None]
            if missing:  # before any work
                print(_extra_message(args.command, missing[0]), file=sys.stderr)
                return 2
            _check_outputs(args)
            return args.func(args)
        except ApogenError as exc:
            print(f"apogen: {exc.prefix}{exc}", file=sys.stderr)
            return 2
        except ModuleNotFoundError as exc:
            if args.command not in HARNESS_COMMANDS or (exc.name or "").partition(".")[0] not in HARNESS_MODULES:
                raise
            print(_extra_message(args.command, exc.name), file=sys.stderr)
            return 2
        except KeyboardInterrupt:
            print("apogen: interrupted", file=sys.stderr)
            return 130
        finally:
            sys.stdout.flush()  # a closed pipe on stdout shows here (--help too), not as an error at exit
    except BrokenPipeError:
        return _stdout_closed()


if __name__ == "__main__":
    sys.exit(main())
