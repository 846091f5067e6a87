"""The C program of ``apogen bench``: per function, a table of valid inputs, and the driver that
times the apogen, CasADi and sympy.ccode variants on it and prints their outputs on its first entries.
"""
from __future__ import annotations

import math

import numpy as np

from apogen.harness.bench.common import TABLE, _c
from apogen.harness.bench.converters import Unsupported

VARIANTS = ("apogen", "casadi", "sympy")
#: inputs whose outputs are compared across the variants (the first one decides "agree")
CHECKED = 8


# -- inputs ---------------------------------------------------------------------------------

def _uniform(rng, lo: float, hi: float, size: int | None = None):
    return rng.uniform(lo, hi, size)


def draw_inputs(entry: dict, rng) -> list[np.ndarray]:
    """One valid input per argument of ``entry`` (manifest), by family, role, name and units."""
    fam = entry["family"]
    vals = []
    prev_time = None
    for a in entry["arguments"]:
        if a["direction"] != "in":
            continue
        size = int(np.prod(a["shape"])) if a["shape"] else 1
        role, units, name = a["role"], a["units"], a["name"]
        if role == "parameter" and name == "n":
            v = _uniform(rng, 5e-4, 2e-3, size)
        elif role == "parameter" and name == "e":
            v = _uniform(rng, 0.0, 0.8, size)
        elif role == "time" and units == "s":
            span = {"cwh": (100.0, 3000.0), "saa": (1.0, 30.0)}.get(fam)
            if span is None:
                raise Unsupported(f"{entry['name']}: no time range for family {fam}")
            v = _uniform(rng, *span, size)
        elif role == "time" and units == "rad":
            # first anomaly anywhere on the orbit, the next one 0.3 to 3 rad later
            v = _uniform(rng, 0.0, 2 * math.pi, size) if prev_time is None else prev_time + _uniform(rng, 0.3, 3.0, size)
            prev_time = v
        elif role in ("state", "target"):
            # rates in m/rad (elliptic model, d/dtheta): +-1000 m/rad is about +-1 m/s at 1e-3 rad/s
            scale = {"m": 1000.0, "m/s": 1.0, "m/rad": 1000.0, "rad": 0.3, "rad/s": 0.05}.get(units)
            if scale is None:
                raise Unsupported(f"{entry['name']}: no input range for {name} [{units}]")
            v = _uniform(rng, -scale, scale, size)
        else:
            raise Unsupported(f"{entry['name']}: no input range for {name} ({role}, {units})")
        vals.append(np.asarray(v, dtype=np.float64).reshape(-1))
    return vals


def input_table(entry: dict, lib, rng, n: int = TABLE) -> list[list[np.ndarray]]:
    """``n`` input sets on which the apogen function returns APO_OK."""
    fn = lib.functions[entry["name"].removeprefix("apo_")]
    ins = [a for a in entry["arguments"] if a["direction"] == "in"]
    table = []
    for _ in range(200 * n):
        vals = draw_inputs(entry, rng)
        args = [v.reshape(a["shape"]) if a["shape"] else float(v[0]) for v, a in zip(vals, ins)]
        if fn(*args)[0] == lib.status["APO_OK"]:
            table.append(vals)
            if len(table) == n:
                return table
    raise Unsupported(f"{entry['name']}: could not draw {n} inputs the function accepts")


# -- the driver -----------------------------------------------------------------------------

_DRIVER_HEAD = """\
/* apogen bench driver: apogen vs CasADi vs plain sympy.ccode on the same inputs. */
#define _POSIX_C_SOURCE 199309L
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
"""

_DRIVER_COMMON = """\
#define NT {table}
#define NCHECK {checked}
#define MAXV {nvar}

/* every timing loop stores its accumulated outputs here: they stay live */
static volatile double sink;

static double now_ns(void)
{{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}}

static void fill_nan(double *x, int n)
{{
    int i;
    for (i = 0; i < n; ++i) {{
        x[i] = NAN;
    }}
}}

static void print_out(const char *fn, const char *variant, int k, const double *x, int n)
{{
    int i;
    printf("OUT %s %s %d", fn, variant, k);
    for (i = 0; i < n; ++i) {{
        printf(" %.17g", x[i]);
    }}
    printf("\\n");
}}

typedef double (*runner)(long);

/* Time each variant: a short probe (warm-up, and the estimate that caps the calls of slow
 * variants at budget_ns per repetition), then the repetitions interleaved; the minimum counts. */
static void measure(const char *fn, int nv, const char *const *names, const runner *r, long calls,
                    double budget_ns, int repeats)
{{
    long n[MAXV];
    double best[MAXV];
    int v, rep;
    for (v = 0; v < nv; ++v) {{
        const long probe = calls < 256 ? calls : 256;
        const double per = r[v](probe) / (double)probe;
        n[v] = calls;
        if (per * (double)calls > budget_ns) {{
            n[v] = (long)(budget_ns / per);
            if (n[v] < NT) {{
                n[v] = NT;
            }}
        }}
        best[v] = 1e300;
    }}
    for (rep = 0; rep < repeats; ++rep) {{
        for (v = 0; v < nv; ++v) {{
            const double t = r[v](n[v]) / (double)n[v];
            if (t < best[v]) {{
                best[v] = t;
            }}
        }}
    }}
    for (v = 0; v < nv; ++v) {{
        printf("TIME %s %s %.6g %ld\\n", fn, names[v], best[v], n[v]);
    }}
    fflush(stdout);
}}
"""


def _size(a: dict) -> int:
    return int(np.prod(a["shape"])) if a["shape"] else 1


def _driver_function(e: dict, table: list, variants: tuple[str, ...]) -> tuple[list[str], list[str]]:
    """Definitions for one function: tables, buffers, timing loops, setup; and main's lines."""
    name = e["name"].removeprefix("apo_")
    ins = [a for a in e["arguments"] if a["direction"] == "in"]
    outs = [a for a in e["arguments"] if a["direction"] == "out"]
    L: list[str] = [f"/* ---- {name} ---- */"]
    if "sympy" in variants:
        L.append(e["c_signature"].rstrip(";").replace("int apo_", "void sym_", 1) + ";")
    for j, a in enumerate(ins):
        rows = [table[k][j] for k in range(TABLE)]
        if a["shape"]:
            body = ",\n".join("    {" + ", ".join(_c(x) for x in r) + "}" for r in rows)
            L.append(f"static const double in_{name}_{a['name']}[NT][{_size(a)}] = {{\n{body}\n}};")
        else:
            L.append(f"static const double in_{name}_{a['name']}[NT] = {{" + ", ".join(_c(r[0]) for r in rows) + "};")
    for a in outs:
        L.append(f"static double out_{name}_{a['name']}[{_size(a)}];")
    if "casadi" in variants:
        L += [f"static const casadi_real *cas_{name}_arg[64];", f"static casadi_real *cas_{name}_res[64];",
              f"static casadi_int *cas_{name}_iw;", f"static casadi_real *cas_{name}_w;"]

    args = ", ".join(f"in_{name}_{a['name']}[k]" for a in ins) + ", " + ", ".join(f"out_{name}_{a['name']}" for a in outs)
    cas_set = [f"cas_{name}_arg[{j}] = {'' if a['shape'] else '&'}in_{name}_{a['name']}[k];" for j, a in enumerate(ins)]
    call = {
        "apogen": ([], f"(double)apo_{name}({args})"),
        "casadi": (cas_set, f"(double)cas_{name}(cas_{name}_arg, cas_{name}_res, cas_{name}_iw, cas_{name}_w, 0)"),
        "sympy": ([], None),
    }
    first, last = outs[0], outs[-1]
    keep = f"out_{name}_{first['name']}[0] + out_{name}_{last['name']}[{_size(last) - 1}]"
    for v in variants:
        pre, expr = call[v]
        body = [f"        {x}" for x in pre]
        body += [f"        sym_{name}({args});" if expr is None else f"        acc += {expr};",
                 f"        acc += {keep};"]
        L += [
            f"static double run_{v}_{name}(long calls)",
            "{",
            "    double acc = 0.0;",
            "    long i;",
            "    const double t0 = now_ns();",
            "    double t1;",
            "    for (i = 0; i < calls; ++i) {",
            "        const int k = (int)(i & (NT - 1));",
            *body,
            "    }",
            "    t1 = now_ns();",
            "    sink = acc;",
            "    return t1 - t0;",
            "}",
        ]
    L += [f"static void setup_{name}(void)", "{", "    int k, bad = 0;"]
    if "casadi" in variants:
        L += [
            "    casadi_int sz_arg, sz_res, sz_iw, sz_w;",
            f"    cas_{name}_work(&sz_arg, &sz_res, &sz_iw, &sz_w);",
            "    if (sz_arg > 64 || sz_res > 64) {",
            f'        fprintf(stderr, "cas_{name}: too many arguments\\n");',
            "        exit(2);",
            "    }",
            f"    cas_{name}_iw = (casadi_int *)malloc(sizeof(casadi_int) * (size_t)(sz_iw + 1));",
            f"    cas_{name}_w = (casadi_real *)malloc(sizeof(casadi_real) * (size_t)(sz_w + 1));",
            *[f"    cas_{name}_res[{j}] = out_{name}_{a['name']};" for j, a in enumerate(outs)],
        ]
    L += [
        "    for (k = 0; k < NT; ++k) {",
        f"        bad += apo_{name}({args}) != 0;",
        "    }",
        f'    printf("STATUS {name} %d\\n", bad);',
        "    for (k = 0; k < NCHECK; ++k) {",
    ]
    for v in variants:
        # outputs start as NaN: an element a variant does not write shows as a disagreement
        L += [f"        fill_nan(out_{name}_{a['name']}, {_size(a)});" for a in outs]
        pre, expr = call[v]
        L += [f"        {x}" for x in pre]
        L.append(f"        (void){expr};" if expr else f"        sym_{name}({args});")
        L += [f'        print_out("{name}", "{v}", k, out_{name}_{a["name"]}, {_size(a)});' for a in outs]
    L += ["    }", "}"]
    nv = len(variants)
    main = [
        "    {",
        f"        static const char *const names[{nv}] = {{" + ", ".join(f'"{v}"' for v in variants) + "};",
        f"        static const runner r[{nv}] = {{" + ", ".join(f"run_{v}_{name}" for v in variants) + "};",
        f'        measure("{name}", {nv}, names, r, calls, budget_ns, repeats);',
        "    }",
    ]
    return L, main


def driver_source(entries: list[dict], tables: dict[str, list], variants: dict[str, tuple[str, ...]]) -> str:
    """The C benchmark program over ``entries`` (manifest entries), with their input tables.

    ``variants[name]``: the variants built for that function (apogen first). Output lines:
    ``STATUS fn rejected``, ``OUT fn variant k values...``, ``TIME fn variant ns_per_call calls``.
    """
    L = [_DRIVER_HEAD]
    for fam in sorted({e["family"] for e in entries}):
        L.append(f'#include "apo_{fam}.h"')
    for e in entries:
        name = e["name"].removeprefix("apo_")
        if "casadi" in variants[name]:
            L.append(f'#include "cas_{name}.h"')
    L.append(_DRIVER_COMMON.format(table=TABLE, checked=CHECKED, nvar=len(VARIANTS)))
    mains = []
    for e in entries:
        name = e["name"].removeprefix("apo_")
        defs, main = _driver_function(e, tables[name], variants[name])
        L += defs
        mains += main
    L += [
        "int main(int argc, char **argv)",
        "{",
        "    long calls;",
        "    double budget_ns;",
        "    int repeats;",
        "    if (argc != 4) {",
        '        fprintf(stderr, "usage: bench CALLS BUDGET_NS REPEATS\\n");',
        "        return 2;",
        "    }",
        "    calls = atol(argv[1]);",
        "    budget_ns = atof(argv[2]);",
        "    repeats = atoi(argv[3]);",
    ]
    L += [f"    setup_{e['name'].removeprefix('apo_')}();" for e in entries]
    L += ["    fflush(stdout);", *mains, "    return 0;", "}"]
    return "\n".join(L) + "\n"
