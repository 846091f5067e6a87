"""Benchmark of the guidance steps (``apogen bench --suite guidance``); not a test.

Measured side by side in one run:

- ns per step of the generated C against the same step built by CasADi from the same IR
  (every Let converted to SX, CasADi's CSE, its C code generator), both at gcc -O2 on one
  table of states, with the outputs compared;
- the NumPy truth model of the harness (what a Python user would run) per step;
- campaign throughput: closed-loop samples per second with the C laws, on 1 process and on
  all local cores.
"""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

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


def driver(kernels: dict, tables: dict, calls: int) -> str:
    lines = ["#define _POSIX_C_SOURCE 199309L", "#include <stdio.h>", "#include <string.h>", "#include <time.h>",
             '#include "apo_guid_cwh.h"', '#include "apo_guid_saa.h"']
    lines += [f'#include "cas_{n}.h"' for n in tables]
    lines += ["static volatile double sink;",
              "static double now_ns(void) { struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts); "
              "return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec; }",
              "static casadi_real cw[200000]; static casadi_int ciw[10000];"]
    main = ["int main(void) {", "    int rep; long i;"]
    for n, rows in tables.items():
        k = kernels[n]
        members, ins, outs = list(k.state.members), list(k.inputs), list(k.outputs)
        args = members + ins
        for j, a in enumerate(args):
            lines.append(_carr(f"{n}_a{j}", [_flat_inputs(k, r)[j] for r in rows]))
        st = f"apo_{k.state.type_name}"
        lines.append(f"static {st} {n}_st[{len(rows)}];")
        # apogen timing
        call_args = ["&s"] + [f"{n}_a{len(members) + j}[i % {len(rows)}]" if a.shape else
                              f"{n}_a{len(members) + j}[i % {len(rows)}][0]" for j, a in enumerate(ins)]
        call_args += [f"o{j}" for j in range(len(outs))]
        lines.append(f"static double time_apo_{n}(long calls) {{")
        lines.append("    long i; double t0, acc = 0.0;")
        lines += [f"    double o{j}[{a.size}];" for j, a in enumerate(outs)]
        lines.append("    t0 = now_ns();")
        lines.append(f"    for (i = 0; i < calls; ++i) {{ {st} s = {n}_st[i % {len(rows)}]; "
                     f"acc += (double)apo_{n}({', '.join(call_args)}) + o0[0] + s.effort; }}")
        lines.append("    sink = acc; return now_ns() - t0; }")
        # casadi timing
        nres = len(outs) + len(k.state_results)
        lines.append(f"static double time_cas_{n}(long calls) {{")
        lines.append(f"    long i; double t0, acc = 0.0; const casadi_real *arg[{len(args) + 4}]; "
                     f"casadi_real *res[{nres + 4}]; static casadi_real r[{nres}][64];")
        lines.append("    t0 = now_ns();")
        sets = " ".join(f"arg[{j}] = {n}_a{j}[i % {len(rows)}];" for j in range(len(args)))
        sets += " " + " ".join(f"res[{j}] = r[{j}];" for j in range(nres))
        lines.append(f"    for (i = 0; i < calls; ++i) {{ {sets} cas_{n}(arg, res, ciw, cw, 0); acc += r[0][0]; }}")
        lines.append("    sink = acc; return now_ns() - t0; }")
        # setup of the state structs and the comparison
        setup = [f"    for (i = 0; i < {len(rows)}; ++i) {{"]
        for j, m in enumerate(members):
            if m.shape:
                setup.append(f"        memcpy({n}_st[i].{m.name}, {n}_a{j}[i], sizeof({n}_st[i].{m.name}));")
            else:
                setup.append(f"        {n}_st[i].{m.name} = {n}_a{j}[i][0];")
        setup.append("    }")
        main += setup
        main.append(f"    {{ double best_a = 1e300, best_c = 1e300, d = 0.0, o0[3], ref[3];"
                    f" const casadi_real *arg[{len(args) + 4}]; casadi_real *res[{nres + 4}];"
                    f" static casadi_real r[{nres}][64];")
        outs_decl = " ".join(f"double oo{j}[{a.size}];" for j, a in enumerate(outs))
        main.append(f"      for (i = 0; i < {len(rows)}; ++i) {{ {st} s = {n}_st[i]; {outs_decl} int q;")
        ca_args = ["&s"] + [f"{n}_a{len(members) + j}[i]" if a.shape else f"{n}_a{len(members) + j}[i][0]"
                            for j, a in enumerate(ins)] + [f"oo{j}" for j in range(len(outs))]
        main.append(f"        q = apo_{n}({', '.join(ca_args)}); (void)q;")
        main.append("        " + " ".join(f"arg[{j}] = {n}_a{j}[i];" for j in range(len(args)))
                    + " " + " ".join(f"res[{j}] = r[{j}];" for j in range(nres)) + f" cas_{n}(arg, res, ciw, cw, 0);")
        main.append("        { int c; double e = 0.0, m = 1e-300; for (c = 0; c < 3; ++c) { double a = oo0[c] - r[0][c]; "
                    "double b = oo0[c] < 0 ? -oo0[c] : oo0[c]; a = a < 0 ? -a : a; if (a > e) e = a; if (b > m) m = b; }"
                    " if (e / m > d) d = e / m; }")
        main.append("      }")
        main.append(f"      for (rep = 0; rep < 5; ++rep) {{ double a = time_apo_{n}({calls}) / {calls}.0, "
                    f"c = time_cas_{n}({calls}) / {calls}.0; if (a < best_a) best_a = a; if (c < best_c) best_c = c; }}")
        main.append(f'      printf("{n} %.6g %.6g %.3g\\n", best_a, best_c, d); (void)o0; (void)ref; }}')
    main += ["    return 0;", "}"]
    return "\n".join(lines + main) + "\n"


def c_timings(calls: int, gen_dir: Path | None = None) -> dict:
    gen_dir = generated_dir(gen_dir).resolve()
    kernels = _kernels()
    rng = np.random.default_rng(SEED)
    tables = {n: draw_table(n, rng) for n in STEPS}
    with tempfile.TemporaryDirectory(prefix="apogen-bench-guid-") as tmp:
        tmp = Path(tmp)
        ops = {}
        for n in STEPS:
            f = casadi_function(kernels[n])
            import casadi as ca

            skip = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST, ca.OP_PARAMETER}
            ops[n] = sum(1 for k in range(f.n_instructions()) if f.instruction_id(k) not in skip)
            cg = ca.CodeGenerator(f"cas_{n}.c", {"with_header": True})
            cg.add(f)
            cg.generate(str(tmp) + os.sep)
        (tmp / "drv.c").write_text(driver(kernels, tables, calls))
        srcs = [str(gen_dir / "apo_guid_cwh.c"), str(gen_dir / "apo_guid_saa.c")] + [f"cas_{n}.c" for n in STEPS]
        subprocess.run(["gcc", "-O2", "-std=c99", f"-I{gen_dir}", "-I.", "drv.c", *srcs, "-lm", "-o", "drv"],
                       cwd=tmp, check=True, capture_output=True)
        out = subprocess.run(["./drv"], cwd=tmp, check=True, capture_output=True, text=True).stdout
    res = {}
    for line in out.splitlines():
        n, a, c, d = line.split()
        res[n] = {"apogen_ns": float(a), "casadi_ns": float(c), "max_rel_diff": float(d), "casadi_ops": ops[n]}
    return res, tables


def numpy_timings(tables: dict, reps: int = 200) -> dict:
    """µs per step of the NumPy truth model on the same table."""
    from apogen.harness.build.laws import make_law

    out = {}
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
        t0 = time.perf_counter()
        for i in range(reps):
            law, inp = laws[i % len(laws)]
            law.step(inp["dt"], inp["x"], inp["xd"], inp["xf"], inp["xfd"], inp["obs"], inp["obs_v"],
                     inp["P"] if method == "apf" else None)
        out[n] = (time.perf_counter() - t0) / reps * 1e9
    return out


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


def main(args) -> int:
    calls = min(int(getattr(args, "calls", 20000) or 20000), 20000)
    gen_dir = generated_dir(getattr(args, "gen", None))
    man = json.loads((gen_dir / "manifest.json").read_text())
    ops = {f["name"].removeprefix("apo_"): f["ops"] for f in man["functions"]}
    c, tables = c_timings(calls, gen_dir)
    npy = numpy_timings(tables)
    print(f"Guidance steps, ns per step (gcc -O2, one program, {TABLE} states; CasADi built from the same IR, "
          "no checks; NumPy: the harness truth model)\n")
    print("| step | apogen | CasADi (cse) | NumPy | CasADi/apogen | NumPy/apogen | apogen ops add/mul/div/sqrt/other "
          "| CasADi ops | max normwise diff |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n in STEPS:
        r, o = c[n], ops[n]
        print(f"| {n} | {r['apogen_ns']:.0f} | {r['casadi_ns']:.0f} | {npy[n]:.3g} | {r['casadi_ns'] / r['apogen_ns']:.2f} "
              f"| {npy[n] / r['apogen_ns']:.0f} | {o['add']}/{o['mul']}/{o['div']}/{o['sqrt']}/{o['other']} "
              f"| {r['casadi_ops']} | {r['max_rel_diff']:.1e} |")
    rows, workers = throughput(int(getattr(args, "samples", 200) or 200))
    print("\nCampaign throughput (closed loop with the C laws, section 8.1 samples, to settling), samples/s\n")
    print(f"| campaign | samples | 1 process | {workers} processes | speed-up |")
    print("|---|---|---|---|---|")
    for r in rows:
        a, b = r["samples_per_s_1"], r[f"samples_per_s_{workers}"]
        print(f"| {r['campaign']} | {r['samples']} | {a:.1f} | {b:.1f} | {b / a:.2f} |")
    return 0
