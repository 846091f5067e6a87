"""The C program of ``apogen bench``: per function, a table of valid inputs, and the driver that
times the apogen, CasADi and sympy.ccode variants on it and prints their outputs on its first entries.
"""
from __future__ import annotations

import math

import numpy as np

from apogen.harness.bench.common import C_HEAD, TABLE, TIMING_C, _c, dispatch_modes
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
            span = {"cwh": (100.0, 3000.0), "saa": (1.0, 30.0), "lq_cwh": (0.0, 50.0)}.get(fam)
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

_DRIVER_COMMON = """\
#define NT {table}
#define NCHECK {checked}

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
            f"static double run_{v}_{name}(long start, long calls, double arg)",
            "{",
            "    double acc = 0.0;",
            "    long i;",
            "    const double t0 = now_ns();",
            "    double t1;",
            "    (void)arg;",
            "    for (i = 0; i < calls; ++i) {",
            "        const int k = (int)((start + i) & (NT - 1));",
            *body,
            "    }",
            "    t1 = now_ns();",
            "    sink = acc;",
            "    return t1 - t0;",
            "}",
        ]
    L += [f"static void init_{name}(void)", "{"]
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
    L += ["}", f"static void check_{name}(void)", "{", "    int k, bad = 0;"]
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
    L += [f"static const struct bench_variant var_{name}[{nv}] = {{"
          + ", ".join(f'{{"{v}", run_{v}_{name}, 0.0}}' for v in variants) + "};"]
    return L, [f'        bench_{{mode}}("{name}", {nv}, var_{name}{{tail}});']


def driver_source(entries: list[dict], tables: dict[str, list], variants: dict[str, tuple[str, ...]]) -> str:
    """The C benchmark program over ``entries`` (manifest entries), with their input tables.

    ``variants[name]``: the variants built for that function (apogen first). Modes:
    ``time BATCH_NS WALL_NS MIN_ROUNDS MAX_ROUNDS MAX_CALLS``: ``STATUS fn rejected`` and
    ``OUT fn variant k values...`` (the check), then ``TIME fn variant min median batch rounds``;
    ``icount``: ``ICOUNT fn variant instructions`` by perf_event_open (or ``ICOUNT_NA why``);
    ``count``: one pass over the table per variant and function (for callgrind).
    """
    L = [C_HEAD]
    for fam in sorted({e["family"] for e in entries}):
        L.append(f'#include "apo_{fam}.h"')
    for e in entries:
        name = e["name"].removeprefix("apo_")
        if "casadi" in variants[name]:
            L.append(f'#include "cas_{name}.h"')
    L.append(TIMING_C)
    L.append(_DRIVER_COMMON.format(table=TABLE, checked=CHECKED))
    mains = []
    names = [e["name"].removeprefix("apo_") for e in entries]
    for e in entries:
        name = e["name"].removeprefix("apo_")
        defs, main = _driver_function(e, tables[name], variants[name])
        L += defs
        mains += main

    def calls(mode: str, tail: str) -> list[str]:
        return [m.replace("{mode}", mode).replace("{tail}", tail) for m in mains]

    L += [
        "int main(int argc, char **argv)",
        "{",
        *[f"    init_{n}();" for n in names],
        *dispatch_modes("bench", "NT", calls("measure", ", &o"), calls("icount", ", NT"), calls("count_pass", ", NT"),
                        before_measure=[f"        check_{n}();" for n in names]),
    ]
    return "\n".join(L) + "\n"
