"""Benchmark of the guidance steps (``apogen bench --suite guidance``); not a test.

Measured side by side in one run:

- ns per step of the generated C against the same step built by CasADi from the same IR
  (every Let converted to SX, CasADi's CSE, its C code generator), both at gcc -O2 on one
  table of states, with the outputs compared, timed in interleaved short batches (the minimum over
  the rounds, :mod:`apogen.harness.bench.common`), and the instructions per step of both;
- the NumPy truth model of the harness (what a Python user would run) per step;
- campaign throughput: closed-loop samples per second with the C laws, on 1 process and on
  all local cores.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from apogen.harness.bench.common import (BATCH_S, C_HEAD, CFLAGS, TIMING_C, WALL_S, BenchError, Counts, dispatch_modes,
                                        count_instructions, counter_note, fmt_count, fmt_ratio, parse_times,
                                        scheme_note, time_args)
from apogen.harness.build.library import generated_dir

STEPS = ("cwh_apf_step", "cwh_aapf_step", "saa_apf_step", "saa_aapf_step")
TABLE = 64
SEED = 2011


def _config():
    from apogen.config import Config

    return Config()


def _kernels() -> dict:
    import apogen

    return {k.name: k for k in apogen.derive_kernels(_config(), ["guid_cwh", "guid_saa"])}


def casadi_function(kernel):
    """The step as a CasADi Function: state members and inputs in, outputs and new state out."""
    import casadi as ca

    from apogen.derive.ir import Let
    from apogen.harness.bench.converters import to_casadi

    syms, ins, names = {}, [], []
    for a in list(kernel.state.members) + list(kernel.inputs):
        x = ca.SX.sym(a.name, a.size)
        ins.append(x)
        names.append(a.name)
        for i, s in enumerate(a.symbols()):
            syms[s] = x[i]
    for st in kernel.steps:  # guards have no CasADi counterpart: the variant is unchecked
        if isinstance(st, Let):
            for s, e in zip(st.symbols, st.exprs):
                syms[s] = to_casadi([e], syms, ca)[0]
    outs = [ca.densify(ca.vertcat(*to_casadi(list(kernel.results[a.name]), syms, ca))) for a in kernel.outputs]
    outs += [ca.densify(ca.vertcat(*to_casadi(list(v), syms, ca))) for v in kernel.state_results.values()]
    return ca.Function(f"cas_{kernel.name}", ins, outs, names,
                       [a.name for a in kernel.outputs] + [f"next_{n}" for n in kernel.state_results],
                       {"cse": True})


def draw_table(name: str, rng, n: int = TABLE) -> list[dict]:
    """Close-range states of the examples' kind (every step succeeds on them): state members and inputs."""
    from apogen.harness.campaign.runner import OBSTACLES_14
    from apogen.harness.build.laws import CLaw

    cfg = _config()
    model, method = name.split("_")[:2]
    g = cfg.guidance[model]
    rows = []
    while len(rows) < n:
        law = CLaw(model, method)
        if model == "cwh":
            d = rng.normal(size=3)
            x = d / np.linalg.norm(d) * rng.uniform(100, 1000)
            xd = rng.normal(scale=0.5, size=3)
            kw = {"n": 0.0012}
        else:
            d = rng.normal(size=3)
            x = d / np.linalg.norm(d) * rng.uniform(0.02, 0.25)
            xd = rng.normal(scale=0.05, size=3)
            kw = {"omega_t": rng.normal(scale=0.1, size=3)}
        if method == "aapf":
            lo, hi = np.array(g.theta_min), np.array(g.theta_max)
            kw.update(T=1000.0 if model == "cwh" else 5.0, theta0=lo + (hi - lo) * rng.uniform(0.05, 0.5, 6))
        if model == "saa" or method == "aapf":
            if law.init(**kw) != 0:
                continue
        else:
            law.init()
        inputs = {"dt": 1.0 if model == "cwh" else 0.1, "x": x, "xd": xd, "xf": np.zeros(3), "xfd": np.zeros(3),
                  "obs": OBSTACLES_14 if model == "cwh" else None, "obs_v": np.zeros((14, 3)) if model == "cwh" else None,
                  "P": np.eye(3)}
        state = law.state
        status = law.step(inputs["dt"], x, xd, inputs["xf"], inputs["xfd"], inputs["obs"], inputs["obs_v"],
                          inputs["P"] if method == "apf" else None)[0]
        if status == 0:
            rows.append({"state": state, "inputs": inputs})
    return rows


def _flat_inputs(kernel, row) -> list[np.ndarray]:
    """Values of the kernel's state members and inputs, in its argument order."""
    names = {"dt": "dt", "P": "P", "obs": "obs", "obs_v": "obs_v"}
    q, v = ("r", "v") if kernel.family == "guid_cwh" else ("alpha", "rate")
    names.update({q: "x", v: "xd", f"{q}f": "xf", f"{v}f": "xfd"})
    vals = [np.ravel(np.asarray(row["state"][m.name], float)) for m in kernel.state.members]
    vals += [np.ravel(np.asarray(row["inputs"][names[a.name]], float)) for a in kernel.inputs]
    return vals


def _carr(name: str, rows: list[np.ndarray]) -> str:
    body = ",\n".join("{" + ", ".join(repr(float(x)) for x in r) + "}" for r in rows)
    return f"static const double {name}[{len(rows)}][{len(rows[0])}] = {{\n{body}\n}};"


def driver(kernels: dict, tables: dict) -> str:
    """The C program timing apogen's and CasADi's steps on the same tables (``common.TIMING_C``).

    Modes: ``time BATCH_NS WALL_NS MIN_ROUNDS MAX_ROUNDS MAX_CALLS`` prints ``DIFF step rel`` (the
    worst normwise difference of the first output over the table) then ``TIME`` lines;
    ``icount`` (perf_event_open) and ``count`` (one pass per variant, for callgrind).
    """
    lines = [C_HEAD, '#include "apo_guid_cwh.h"', '#include "apo_guid_saa.h"']
    lines += [f'#include "cas_{n}.h"' for n in tables]
    lines += [TIMING_C, "#define CW 200000", "#define CIW 10000",
              "static casadi_real cw[CW]; static casadi_int ciw[CIW];"]
    main = ["int main(int argc, char **argv) {", "    long i;"]
    calls_of: dict[str, list[str]] = {"measure": [], "icount": [], "count_pass": []}
    for n, rows in tables.items():
        k = kernels[n]
        nt = len(rows)
        members, ins, outs = list(k.state.members), list(k.inputs), list(k.outputs)
        args = members + ins
        for j, a in enumerate(args):
            lines.append(_carr(f"{n}_a{j}", [_flat_inputs(k, r)[j] for r in rows]))
        st = f"apo_{k.state.type_name}"
        lines.append(f"static {st} {n}_st[{nt}];")
        # apogen timing loop
        call_args = ["&s"] + [f"{n}_a{len(members) + j}[q]" if a.shape else
                              f"{n}_a{len(members) + j}[q][0]" for j, a in enumerate(ins)]
        call_args += [f"o{j}" for j in range(len(outs))]
        lines.append(f"static double run_apogen_{n}(long start, long calls, double arg) {{")
        lines.append("    long i; double t0, acc = 0.0;")
        lines += [f"    double o{j}[{a.size}];" for j, a in enumerate(outs)]
        lines.append("    (void)arg; t0 = now_ns();")
        lines.append(f"    for (i = 0; i < calls; ++i) {{ const long q = (start + i) % {nt}; {st} s = {n}_st[q]; "
                     f"acc += (double)apo_{n}({', '.join(call_args)}) + o0[0] + s.effort; }}")
        lines.append("    sink = acc; return now_ns() - t0; }")
        # casadi timing loop
        nres = len(outs) + len(k.state_results)
        lines.append(f"static casadi_real {n}_r[{nres}][64];")
        lines.append(f"static double run_casadi_{n}(long start, long calls, double arg) {{")
        lines.append(f"    long i; double t0, acc = 0.0; const casadi_real *arg_[{len(args) + 4}]; "
                     f"casadi_real *res[{nres + 4}];")
        lines.append("    (void)arg; t0 = now_ns();")
        sets = " ".join(f"arg_[{j}] = {n}_a{j}[q];" for j in range(len(args)))
        sets += " " + " ".join(f"res[{j}] = {n}_r[{j}];" for j in range(nres))
        lines.append(f"    for (i = 0; i < calls; ++i) {{ const long q = (start + i) % {nt}; {sets} "
                     f"cas_{n}(arg_, res, ciw, cw, 0); acc += {n}_r[0][0]; }}")
        lines.append("    sink = acc; return now_ns() - t0; }")
        lines.append(f"static const struct bench_variant var_{n}[2] = {{{{\"apogen\", run_apogen_{n}, 0.0}}, "
                     f"{{\"casadi\", run_casadi_{n}, 0.0}}}};")
        # state structs, CasADi's work sizes
        main.append("    {")
        main.append("        casadi_int sz_arg, sz_res, sz_iw, sz_w;")
        main.append(f"        cas_{n}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);")
        main.append(f"        if (sz_arg > {len(args) + 4} || sz_res > {nres + 4} || sz_iw > CIW || sz_w > CW) "
                    f"{{ fprintf(stderr, \"cas_{n}: work arrays too small\\n\"); return 2; }}")
        main.append("    }")
        main.append(f"    for (i = 0; i < {nt}; ++i) {{")
        for j, m in enumerate(members):
            if m.shape:
                main.append(f"        memcpy({n}_st[i].{m.name}, {n}_a{j}[i], sizeof({n}_st[i].{m.name}));")
            else:
                main.append(f"        {n}_st[i].{m.name} = {n}_a{j}[i][0];")
        main.append("    }")
        # the comparison of the first output (time mode)
        cmp = [f"    if (argc > 1 && strcmp(argv[1], \"time\") == 0) {{ double d = 0.0; const casadi_real *arg_[{len(args) + 4}]; "
               f"casadi_real *res[{nres + 4}];"]
        outs_decl = " ".join(f"double oo{j}[{a.size}];" for j, a in enumerate(outs))
        cmp.append(f"      for (i = 0; i < {nt}; ++i) {{ {st} s = {n}_st[i]; {outs_decl} int q;")
        ca_args = ["&s"] + [f"{n}_a{len(members) + j}[i]" if a.shape else f"{n}_a{len(members) + j}[i][0]"
                            for j, a in enumerate(ins)] + [f"oo{j}" for j in range(len(outs))]
        cmp.append(f"        q = apo_{n}({', '.join(ca_args)}); (void)q;")
        cmp.append("        " + " ".join(f"arg_[{j}] = {n}_a{j}[i];" for j in range(len(args)))
                   + " " + " ".join(f"res[{j}] = {n}_r[{j}];" for j in range(nres)) + f" cas_{n}(arg_, res, ciw, cw, 0);")
        cmp.append(f"        {{ int c; double e = 0.0, m = 1e-300; for (c = 0; c < {outs[0].size}; ++c) {{ "
                   f"double a = oo0[c] - {n}_r[0][c]; double b = oo0[c] < 0 ? -oo0[c] : oo0[c]; a = a < 0 ? -a : a; "
                   "if (a > e) e = a; if (b > m) m = b; } if (e / m > d) d = e / m; }")
        cmp.append("      }")
        cmp.append(f'      printf("DIFF {n} %.3g\\n", d); }}')
        main += cmp
        calls_of["measure"].append(f'        bench_measure("{n}", 2, var_{n}, &o);')
        calls_of["icount"].append(f'        bench_icount("{n}", 2, var_{n}, {nt});')
        calls_of["count_pass"].append(f'        bench_count_pass("{n}", 2, var_{n}, {nt});')
    nt = len(next(iter(tables.values())))
    main += dispatch_modes("drv", str(nt), calls_of["measure"], calls_of["icount"], calls_of["count_pass"])
    return "\n".join(lines + main) + "\n"


def c_timings(gen_dir: Path | None = None, seconds: float = WALL_S, calls: int | None = None,
              icount: str = "auto", batch_s: float = BATCH_S, steps=STEPS) -> tuple[dict, dict, Counts]:
    """ns per step of apogen and CasADi (interleaved short batches), their difference and
    instruction counts; the tables of states."""
    import casadi as ca

    gen_dir = generated_dir(gen_dir).resolve()
    kernels = _kernels()
    rng = np.random.default_rng(SEED)
    tables = {n: draw_table(n, rng) for n in STEPS}
    tables = {n: tables[n] for n in steps}
    with tempfile.TemporaryDirectory(prefix="apogen-bench-guid-") as tmp:
        tmp = Path(tmp)
        ops = {}
        for n in steps:
            f = casadi_function(kernels[n])
            skip = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER}
            ops[n] = sum(1 for k in range(f.n_instructions()) if f.instruction_id(k) not in skip)
            cg = ca.CodeGenerator(f"cas_{n}.c", {"with_header": True})
            cg.add(f)
            cg.generate(str(tmp) + os.sep)
        (tmp / "drv.c").write_text(driver(kernels, tables))
        srcs = [str(gen_dir / "apo_guid_cwh.c"), str(gen_dir / "apo_guid_saa.c")] + [f"cas_{n}.c" for n in steps]
        build = subprocess.run(["gcc", *CFLAGS, f"-I{gen_dir}", "-I.", "drv.c", *srcs, "-lm", "-o", "drv"],
                               cwd=tmp, capture_output=True, text=True)
        if build.returncode != 0:
            raise BenchError(f"the guidance driver does not build:\n{build.stderr[-4000:]}")
        res = subprocess.run(["./drv", "time", *time_args(seconds, calls, batch_s)], cwd=tmp, capture_output=True,
                             text=True)
        if res.returncode != 0:
            raise BenchError(f"the guidance driver failed ({res.returncode}):\n{res.stderr[-4000:]}")
        counts = count_instructions(tmp / "drv", ["icount"], ["count"],
                                    {(n, v): (f"{p}{n}", 1) for n in steps for v, p in
                                     (("apogen", "apo_"), ("casadi", "cas_"))}, icount, cwd=tmp)
    times = parse_times(res.stdout)
    out = {}
    for line in res.stdout.splitlines():
        p = line.split()
        if len(p) == 3 and p[0] == "DIFF":
            n = p[1]
            a, c = times[(n, "apogen")], times[(n, "casadi")]
            out[n] = {"apogen_ns": a.ns, "casadi_ns": c.ns, "apogen_median_ns": a.median, "casadi_median_ns": c.median,
                      "rounds": a.rounds, "batch_calls": {"apogen": a.batch, "casadi": c.batch},
                      "max_rel_diff": float(p[2]), "casadi_ops": ops[n],
                      "apogen_instr": counts.per_call.get((n, "apogen")),
                      "casadi_instr": counts.per_call.get((n, "casadi"))}
    return out, tables, counts


def numpy_timings(tables: dict, reps: int = 200, rounds: int = 10) -> dict:
    """ns per step of the NumPy truth model on the same table: the fastest of ``rounds`` rounds
    of ``reps / rounds`` steps (the steps interleaved round by round, as in the C driver)."""
    from apogen.harness.build.laws import make_law

    prepared = {}
    for n, rows in tables.items():
        model, method = n.split("_")[:2]
        laws = []
        for r in rows[:8]:
            law = make_law(model, method, backend="numpy")
            st = r["state"]
            if method == "aapf":
                law.init(**({"n": st["n"]} if model == "cwh" else {"omega_t": st["omega_t"]}),
                         T=1000.0 if model == "cwh" else 5.0, theta0=st["theta"])
            elif model == "saa":
                law.init(omega_t=st["omega_t"])
            else:
                law.init()
            laws.append((law, r["inputs"]))
        prepared[n] = (method, laws)
    per_round = max(1, reps // rounds)
    best = {n: math.inf for n in tables}
    for k in range(rounds):
        for n, (method, laws) in prepared.items():
            t0 = time.perf_counter()
            for i in range(k * per_round, (k + 1) * per_round):
                law, inp = laws[i % len(laws)]
                law.step(inp["dt"], inp["x"], inp["xd"], inp["xf"], inp["xfd"], inp["obs"], inp["obs_v"],
                         inp["P"] if method == "apf" else None)
            best[n] = min(best[n], (time.perf_counter() - t0) / per_round * 1e9)
    return best


def throughput(samples: int, workers: int | None = None) -> list[dict]:
    from apogen.harness.campaign.runner import McTask, local_executor, run_campaign
    from apogen.harness.build.laws import c_law

    workers = workers or os.cpu_count() or 1
    rows = []
    for model in ("cwh", "saa"):
        for method in ("apf", "aapf"):
            task = McTask(model, method, c_law, SEED)
            row = {"campaign": f"{model} {method}", "samples": samples}
            for w in sorted({1, workers}):
                t0 = time.perf_counter()
                if w == 1:
                    run_campaign(task, range(samples), None, progress=False)
                else:
                    with local_executor(w) as ex:
                        run_campaign(task, range(samples), ex, progress=False)
                row[f"samples_per_s_{w}"] = samples / (time.perf_counter() - t0)
            rows.append(row)
    return rows, workers


def format_steps(c: dict, npy: dict, ops: dict, counts: Counts, seconds: float, calls: int | None) -> str:
    """The markdown table of the steps and its notes."""
    L = [f"Guidance steps, ns per step (gcc -O2, one program, {TABLE} states; CasADi built from the same IR, "
         "no checks; NumPy: the harness truth model)", "",
         "| step | apogen ns | CasADi (cse) ns | CasADi/apogen | apogen instr | CasADi instr | NumPy ns | NumPy/apogen "
         "| apogen ops add/mul/div/sqrt/other | CasADi ops | max normwise diff |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for n, r in c.items():
        o = ops[n]
        L.append(f"| {n} | {r['apogen_ns']:.1f} | {r['casadi_ns']:.1f} | {fmt_ratio(r['casadi_ns'], r['apogen_ns'])} "
                 f"| {fmt_count(r['apogen_instr'])} | {fmt_count(r['casadi_instr'])} | {npy[n]:.3g} "
                 f"| {npy[n] / r['apogen_ns']:.0f} | {o['add']}/{o['mul']}/{o['div']}/{o['sqrt']}/{o['other']} "
                 f"| {r['casadi_ops']} | {r['max_rel_diff']:.1e} |")
    spread = [r[f"{v}_median_ns"] / r[f"{v}_ns"] for r in c.values() for v in ("apogen", "casadi")]
    slower = [f"{n} ({r['casadi_ns'] / r['apogen_ns']:.2f})" for n, r in c.items() if r["casadi_ns"] < r["apogen_ns"]]
    L += ["", "CasADi/apogen: >= 1.00 means apogen at least as fast; ! marks apogen slower.",
          scheme_note(seconds, calls) + (f" Median over the rounds / minimum: {min(spread):.2f} to {max(spread):.2f}; "
                                         f"rounds per step: {min(r['rounds'] for r in c.values())} to "
                                         f"{max(r['rounds'] for r in c.values())}." if spread else ""),
          counter_note(counts) + " NumPy: Python wall time per step, the fastest of 10 interleaved rounds of 20 "
          "steps.",
          "apogen slower than CasADi: " + (", ".join(slower) if slower else "none")]
    return "\n".join(L)


def main(args) -> int:
    from apogen.harness.bench.kernels import bench_options, write_json

    opts = bench_options(args)
    only = getattr(args, "only", None)
    steps = tuple(s.strip().removeprefix("apo_") for s in only.split(",") if s.strip()) if only else STEPS
    unknown = [s for s in steps if s not in STEPS]
    if unknown:
        print(f"apogen bench: unknown step(s) {', '.join(unknown)} (known: {', '.join(STEPS)})", file=sys.stderr)
        return 1
    gen_dir = generated_dir(getattr(args, "gen", None))
    man = json.loads((gen_dir / "manifest.json").read_text())
    ops = {f["name"].removeprefix("apo_"): f["ops"] for f in man["functions"]}
    try:
        c, tables, counts = c_timings(gen_dir, opts["seconds"], opts["calls"], opts["icount"], opts["batch_s"], steps)
    except BenchError as exc:
        print(f"apogen bench: {exc}", file=sys.stderr)
        return 1
    npy = numpy_timings(tables)
    print(format_steps(c, npy, ops, counts, opts["seconds"], opts["calls"]))
    rows, workers = throughput(int(getattr(args, "samples", 200) or 200))
    print("\nCampaign throughput (closed loop with the C laws, section 8.1 samples, to settling), samples/s\n")
    print(f"| campaign | samples | 1 process | {workers} processes | speed-up |")
    print("|---|---|---|---|---|")
    for r in rows:
        a, b = r["samples_per_s_1"], r[f"samples_per_s_{workers}"]
        print(f"| {r['campaign']} | {r['samples']} | {a:.1f} | {b:.1f} | {b / a:.2f} |")
    if getattr(args, "json", None):
        write_json(args.json, {"suite": "guidance", "instruction_counter": counts.counter or None,
                               "instruction_note": counts.note, "wall_s_per_function": opts["seconds"],
                               "max_calls": opts["calls"],
                               "steps": {n: dict(r, numpy_ns=npy[n], ratio_casadi_over_apogen=r["casadi_ns"] / r["apogen_ns"],
                                                 ops=ops[n]) for n, r in c.items()},
                               "throughput": rows, "workers": workers})
    return 0
