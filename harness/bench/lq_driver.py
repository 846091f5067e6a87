"""The C program of ``apogen bench --suite lq`` and its runner: the generated LQ kernels and a
dense fixed-step RK4 of each system's DRE on the same input tables, compiled together, run for the
kernels' outputs, the RK4 calibration passes and the timings.
"""
from __future__ import annotations

import math
import subprocess
from pathlib import Path

import numpy as np

from apogen.harness.bench.common import (C_HEAD, CFLAGS, TABLE, TIMING_C, BenchError, Timing, _c, _gcc,
                                        parse_times, time_args)
from apogen.harness.bench.lq_systems import BLOCK, System


# -- the C driver --------------------------------------------------------------------------------

def _arr(name: str, x, kind: str = "static const double") -> str:
    x = np.asarray(x, float).ravel()
    return f"{kind} {name}[{x.size}] = {{" + ", ".join(_c(v) for v in x) + "};"


_HEAD = """\
/* apogen bench_lq driver: generated LQ kernels and fixed-step RK4 of the DRE on the same inputs.
 *   drv out                      status and S of every generated kernel on every table entry
 *   drv cal SYSTEM H             RK4 with step H on every table entry, in one pass over the horizon
 *   drv rk4 SYSTEM H N           RK4 with step H on the first N table entries, one call each
 *   drv time BATCH_NS WALL_NS MIN_ROUNDS MAX_ROUNDS MAX_CALLS GROUP...
 *        GROUP: LABEL|MIN_ROUNDS|JOB,JOB,...  JOB: a:KERNEL or r:SYSTEM:H, timed interleaved
 *        (harness/bench/common.py) for WALL_NS per kernel of the group
 *   drv icount GROUP...          instructions per call (perf_event_open)
 *   drv count GROUP...           one pass over the table per job (for callgrind)
 */
"""

_COMMON = """\
#define NT {nt}
#define BLOCK {block}

static void print_vec(const double *x, int n)
{{
    int i;
    for (i = 0; i < n; ++i) {{
        printf(" %.17g", x[i]);
    }}
}}
"""


def _system_c(sys_: System, x: np.ndarray) -> list[str]:
    """Table, matrices, DRE right-hand side, RK4, runners and calibration pass of one system."""
    nm, n = sys_.name, sys_.n
    nn, m = n * n, sys_.G.shape[0]
    order = np.argsort(np.array([sys_.time_to_go(float(v)) for v in x]), kind="stable")
    L = [f"/* ---- {nm}: {sys_.doc} ---- */",
         f"#define TF_{nm} {_c(sys_.tf)}",
         _arr(f"in_{nm}", x),
         f"static const int ord_{nm}[NT] = {{" + ", ".join(str(int(i)) for i in order) + "};",
         _arr(f"Q_{nm}", sys_.Q), _arr(f"M_{nm}", sys_.M), _arr(f"SF_{nm}", sys_.Sf), _arr(f"G_{nm}", sys_.G)]
    if sys_.arg == "tau":
        L.append(_arr(f"A_{nm}", sys_.A(0.0)))
    L += [
        f"/* dS/ds = Q + A' S + S A - S M S in the time to go s (dense {n}x{n} arithmetic) */",
        f"static void f_{nm}(double s, const double S[{nn}], double dS[{nn}])",
        "{",
        *[f"    {line}" for line in sys_.a_c],
        f"    double SM[{nn}];",
        "    int i, j, k;",
        "    (void)s;",
        f"    for (i = 0; i < {n}; ++i) {{",
        f"        for (j = 0; j < {n}; ++j) {{",
        "            double acc = 0.0;",
        f"            for (k = 0; k < {n}; ++k) {{",
        f"                acc += S[i * {n} + k] * M_{nm}[k * {n} + j];",
        "            }",
        f"            SM[i * {n} + j] = acc;",
        "        }",
        "    }",
        f"    for (i = 0; i < {n}; ++i) {{",
        f"        for (j = 0; j < {n}; ++j) {{",
        f"            double acc = Q_{nm}[i * {n} + j];",
        f"            for (k = 0; k < {n}; ++k) {{",
        f"                acc += A[k * {n} + i] * S[k * {n} + j] + S[i * {n} + k] * A[k * {n} + j]"
        f" - SM[i * {n} + k] * S[k * {n} + j];",
        "            }",
        f"            dS[i * {n} + j] = acc;",
        "        }",
        "    }",
        "}",
        "",
        "/* one classical RK4 step from s to s + h */",
        f"static void step_{nm}(double s, double h, double S[{nn}])",
        "{",
        f"    double k1[{nn}], k2[{nn}], k3[{nn}], k4[{nn}], y[{nn}];",
        "    int i;",
        f"    f_{nm}(s, S, k1);",
        f"    for (i = 0; i < {nn}; ++i) {{",
        "        y[i] = S[i] + 0.5 * h * k1[i];",
        "    }",
        f"    f_{nm}(s + 0.5 * h, y, k2);",
        f"    for (i = 0; i < {nn}; ++i) {{",
        "        y[i] = S[i] + 0.5 * h * k2[i];",
        "    }",
        f"    f_{nm}(s + 0.5 * h, y, k3);",
        f"    for (i = 0; i < {nn}; ++i) {{",
        "        y[i] = S[i] + h * k3[i];",
        "    }",
        f"    f_{nm}(s + h, y, k4);",
        f"    for (i = 0; i < {nn}; ++i) {{",
        "        S[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);",
        "    }",
        "}",
        "",
        f"static void gain_{nm}(const double S[{nn}], double K[{m * n}])",
        "{",
        "    int i, j, k;",
        f"    for (i = 0; i < {m}; ++i) {{",
        f"        for (j = 0; j < {n}; ++j) {{",
        "            double acc = 0.0;",
        f"            for (k = 0; k < {n}; ++k) {{",
        f"                acc += G_{nm}[i * {n} + k] * S[k * {n} + j];",
        "            }",
        f"            K[i * {n} + j] = acc;",
        "        }",
        "    }",
        "}",
        "",
        "/* S and K at the kernel's input x: from S_f at s = 0, floor(s/h) steps of h, then one",
        " * step of the remainder (s = the time to go of x) */",
        f"static void rk4_{nm}(double x, double h, double S[{nn}], double K[{m * n}])",
        "{",
        f"    const double s = {sys_.c_time_to_go('x')};",
        "    const long nfull = (long)(s / h);",
        "    const double rem = s - (double)nfull * h;",
        "    long j;",
        f"    memcpy(S, SF_{nm}, sizeof(double) * {nn});",
        "    for (j = 0; j < nfull; ++j) {",
        f"        step_{nm}((double)j * h, h, S);",
        "    }",
        "    if (rem > 0.0) {",
        f"        step_{nm}((double)nfull * h, rem, S);",
        "    }",
        f"    gain_{nm}(S, K);",
        "}",
        "",
        f"static double run_rk4_{nm}(long start, long calls, double h)",
        "{",
        f"    double S[{nn}], K[{m * n}];",
        "    double acc = 0.0;",
        "    long i;",
        "    const double t0 = now_ns();",
        "    double t1;",
        "    for (i = 0; i < calls; ++i) {",
        f"        rk4_{nm}(in_{nm}[(start + i) % NT], h, S, K);",
        f"        acc += S[0] + K[{m * n - 1}];",
        "    }",
        "    t1 = now_ns();",
        "    sink = acc;",
        "    return t1 - t0;",
        "}",
        "",
        "/* the same RK4 on every table entry in one pass: the entries in increasing time to go share",
        " * the full steps (the same operations as rk4_ per entry, so the same results) */",
        f"static void cal_{nm}(double h)",
        "{",
        f"    static double res[NT][{nn}];",
        f"    double S[{nn}], T[{nn}], K[{m * n}];",
        "    long j = 0;",
        "    int q, k;",
        "    double t0, t1;",
        "    t0 = now_ns();",
        f"    memcpy(S, SF_{nm}, sizeof S);",
        "    for (q = 0; q < NT; ++q) {",
        f"        const int e = ord_{nm}[q];",
        f"        const double x = in_{nm}[e];",
        f"        const double s = {sys_.c_time_to_go('x')};",
        "        const long nfull = (long)(s / h);",
        "        const double rem = s - (double)nfull * h;",
        "        while (j < nfull) {",
        f"            step_{nm}((double)j * h, h, S);",
        "            ++j;",
        "        }",
        "        memcpy(T, S, sizeof T);",
        "        if (rem > 0.0) {",
        f"            step_{nm}((double)nfull * h, rem, T);",
        "        }",
        f"        gain_{nm}(T, K);",
        "        memcpy(res[e], T, sizeof T);",
        "    }",
        "    t1 = now_ns();",
        '    printf("PASS %.6g %ld\\n", t1 - t0, j);',
        "    for (k = 0; k < NT; ++k) {",
        '        printf("CAL %d", k);',
        f"        print_vec(res[k], {nn});",
        '        printf("\\n");',
        "    }",
        "}",
    ]
    return L


def _kernel_c(sys_: System, name: str) -> list[str]:
    nm, n = sys_.name, sys_.n
    nn, m = n * n, sys_.G.shape[0]
    args = f"in_{nm}[k], TF_{nm}" if sys_.arg == "t_tf" else f"in_{nm}[k]"
    return [
        f"static double run_apo_{name}(long start, long calls, double h)",
        "{",
        f"    double S[{nn}], K[{m * n}];",
        "    double acc = 0.0;",
        "    long i;",
        "    const double t0 = now_ns();",
        "    double t1;",
        "    (void)h;",
        "    for (i = 0; i < calls; ++i) {",
        "        const int k = (int)((start + i) % NT);",
        f"        acc += (double)apo_{name}({args}, S, K);",
        f"        acc += S[0] + K[{m * n - 1}];",
        "    }",
        "    t1 = now_ns();",
        "    sink = acc;",
        "    return t1 - t0;",
        "}",
        "",
        f"static void out_{name}(void)",
        "{",
        f"    double S[{nn}], K[{m * n}];",
        "    int k;",
        "    for (k = 0; k < NT; ++k) {",
        f"        const int st = apo_{name}({args}, S, K);",
        f'        printf("OUT {name} %d %d", k, st);',
        f"        print_vec(S, {nn});",
        '        printf("\\n");',
        "    }",
        "}",
    ]


def _if_system(sys_: System, body: list[str], indent: int) -> list[str]:
    pad = " " * indent
    return [f'{pad}if (strcmp(argv[2], "{sys_.name}") == 0) {{', *[f"{pad}    {b}" for b in body], f"{pad}}}"]


def driver_source(systems: list[System], inputs: dict[str, np.ndarray]) -> str:
    """The C program over ``systems`` (their kernels) with their input tables ``inputs``."""
    L = [_HEAD, C_HEAD]
    for fam in sorted({"lq_two_dof" if s.arg == "t_tf" else "lq_cwh" for s in systems}):
        L.append(f'#include "apo_{fam}.h"')
    L.append(TIMING_C)
    L.append(_COMMON.format(nt=TABLE, block=BLOCK))
    for sys_ in systems:
        L += _system_c(sys_, inputs[sys_.name])
        for k in sys_.kernels:
            L += _kernel_c(sys_, k)
    kernels = [(k, s) for s in systems for k in s.kernels]
    L += [
        "struct entry { const char *name; bench_runner run; };",
        "static const struct entry kernels[] = {",
        *[f'    {{"{k}", run_apo_{k}}},' for k, _ in kernels],
        "    {0, 0}",
        "};",
        "static const struct entry rk4s[] = {",
        *[f'    {{"{s.name}", run_rk4_{s.name}}},' for s in systems],
        "    {0, 0}",
        "};",
        "",
        "static bench_runner find(const struct entry *t, const char *name)",
        "{",
        "    for (; t->name; ++t) {",
        "        if (strcmp(t->name, name) == 0) {",
        "            return t->run;",
        "        }",
        "    }",
        '    fprintf(stderr, "unknown: %s\\n", name);',
        "    exit(2);",
        "}",
        "",
        "/* the variants of a group LABEL|MIN_ROUNDS|JOB,JOB,... (vs has room for them); returns",
        " * how many, and the kernels among them in *nk */",
        "static int parse_group(char *spec, char **label, int *min_rounds, struct bench_variant *vs, int *nk)",
        "{",
        "    char *jobs, *job, *save = 0;",
        "    int nv = 0;",
        '    *label = strtok_r(spec, "|", &save);',
        '    *min_rounds = atoi(strtok_r(0, "|", &save));',
        '    jobs = strtok_r(0, "|", &save);',
        "    *nk = 0;",
        "    if (!*label || !jobs) {",
        '        fprintf(stderr, "bad group\\n");',
        "        exit(2);",
        "    }",
        '    for (job = strtok_r(jobs, ",", &save); job; job = strtok_r(0, ",", &save)) {',
        "        char buf[256], *name, *h, *s2 = 0;",
        "        strncpy(buf, job, sizeof buf - 1);",
        "        buf[sizeof buf - 1] = 0;",
        "        vs[nv].name = job;",
        '        (void)strtok_r(buf, ":", &s2);',
        '        name = strtok_r(0, ":", &s2);',
        '        h = strtok_r(0, ":", &s2);',
        "        if (!name) {",
        '            fprintf(stderr, "bad job %s\\n", job);',
        "            exit(2);",
        "        }",
        "        if (job[0] == 'a') {",
        "            vs[nv].run = find(kernels, name);",
        "            vs[nv].arg = 0.0;",
        "            ++*nk;",
        "        } else {",
        "            vs[nv].run = find(rk4s, name);",
        "            vs[nv].arg = h ? atof(h) : 0.0;",
        "        }",
        "        ++nv;",
        "    }",
        "    return nv;",
        "}",
        "",
        "int main(int argc, char **argv)",
        "{",
        '    if (argc >= 2 && strcmp(argv[1], "out") == 0) {',
        *[f"        out_{k}();" for k, _ in kernels],
        "        return 0;",
        "    }",
        '    if (argc == 4 && strcmp(argv[1], "cal") == 0) {',
        "        const double h = atof(argv[3]);",
        *[line for s in systems for line in _if_system(s, [f"cal_{s.name}(h);", "return 0;"], 8)],
        "        return 2;",
        "    }",
        '    if (argc == 5 && strcmp(argv[1], "rk4") == 0) {',
        "        const double h = atof(argv[3]);",
        "        const int m = atoi(argv[4]);",
        "        int k;",
        f"        double S[{max(s.n * s.n for s in systems)}], K[{max(s.G.size for s in systems)}];",
        "        for (k = 0; k < m && k < NT; ++k) {",
        *[line for s in systems for line in _if_system(
            s, [f"rk4_{s.name}(in_{s.name}[k], h, S, K);", 'printf("RK4 %d", k);', f"print_vec(S, {s.n * s.n});",
                'printf("\\n");'], 12)],
        "        }",
        "        return 0;",
        "    }",
        "    {",
        '        const int timing = argc >= 7 && strcmp(argv[1], "time") == 0;',
        '        const int icount = argc >= 2 && strcmp(argv[1], "icount") == 0;',
        '        const int count = argc >= 2 && strcmp(argv[1], "count") == 0;',
        "        int a;",
        "        if (timing || icount || count) {",
        "            struct bench_opts o;",
        "            struct bench_variant *vs = (struct bench_variant *)bench_alloc(sizeof(struct bench_variant) * 4096);",
        "            if (timing) {",
        "                o = bench_opts_of(argv + 2, NT, BLOCK);",
        "            }",
        "            for (a = timing ? 7 : 2; a < argc; ++a) {",
        "                char *label;",
        "                int min_rounds, nk;",
        "                const int nv = parse_group(argv[a], &label, &min_rounds, vs, &nk);",
        "                if (timing) {",
        "                    struct bench_opts g = o;",
        "                    g.wall_ns = o.wall_ns * (nk > 0 ? nk : 1);",
        "                    if (min_rounds > 0) {",
        "                        g.min_rounds = min_rounds;",
        "                    }",
        "                    bench_measure(label, nv, vs, &g);",
        "                } else if (icount) {",
        "                    bench_icount(label, nv, vs, NT);",
        "                } else {",
        "                    bench_count_pass(label, nv, vs, NT);",
        "                }",
        "            }",
        "            free(vs);",
        "            return 0;",
        "        }",
        "    }",
        '    fprintf(stderr, "usage: drv out | cal SYSTEM H | rk4 SYSTEM H N | time BATCH_NS WALL_NS MIN_ROUNDS '
        'MAX_ROUNDS MAX_CALLS GROUP... | icount GROUP... | count GROUP...\\n");',
        "    return 2;",
        "}",
    ]
    return "\n".join(L) + "\n"


class Driver:
    """The compiled driver: the generated LQ sources (flight flags) and the benchmark program."""

    def __init__(self, gen_dir: Path, work: Path):
        from apogen.harness.build.library import compile_strict

        self.gen, self.work = Path(gen_dir), Path(work)
        self.objs = [str(o) for o in compile_strict(self.gen, self.work / "apo", opt="-O2")]
        self.exe = self.work / "drv"

    def build(self, systems: list[System], inputs: dict[str, np.ndarray]) -> None:
        src = self.work / "driver.c"
        src.write_text(driver_source(systems, inputs), encoding="utf-8")
        obj = self.work / "driver.o"
        _gcc([*CFLAGS, "-Wall", "-I", str(self.gen), "-c", str(src), "-o", str(obj)], self.work)
        _gcc([*CFLAGS, "-o", str(self.exe), str(obj), *self.objs, "-lm"], self.work)

    def run(self, *args: str) -> str:
        res = subprocess.run([str(self.exe), *args], capture_output=True, text=True)
        if res.returncode != 0:
            raise BenchError(f"driver {' '.join(args[:3])} failed ({res.returncode}):\n{res.stderr[-2000:]}")
        return res.stdout

    def outputs(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """kernel -> (statuses[NT], S[NT, n*n]) of the generated functions on the tables."""
        rows: dict[str, dict[int, tuple[int, list[float]]]] = {}
        for line in self.run("out").splitlines():
            p = line.split()
            if p and p[0] == "OUT":
                rows.setdefault(p[1], {})[int(p[2])] = (int(p[3]), [float(v) for v in p[4:]])
        return {k: (np.array([v[i][0] for i in range(TABLE)]), np.array([v[i][1] for i in range(TABLE)]))
                for k, v in rows.items()}

    def calibrate(self, sys_: System, h: float) -> tuple[np.ndarray, float, int]:
        """RK4 S on every table entry for step h; the pass's ns and number of full steps."""
        S = np.full((TABLE, sys_.n * sys_.n), np.nan)
        ns, steps = math.nan, 0
        for line in self.run("cal", sys_.name, repr(h)).splitlines():
            p = line.split()
            if p[0] == "PASS":
                ns, steps = float(p[1]), int(p[2])
            elif p[0] == "CAL":
                S[int(p[1])] = [float(v) for v in p[2:]]
        return S.reshape(TABLE, sys_.n, sys_.n), ns, steps

    def rk4_direct(self, sys_: System, h: float, m: int) -> np.ndarray:
        """RK4 S on the first ``m`` table entries by the per-call function the timing loop calls."""
        S = np.full((m, sys_.n * sys_.n), np.nan)
        for line in self.run("rk4", sys_.name, repr(h), str(m)).splitlines():
            p = line.split()
            if p and p[0] == "RK4":
                S[int(p[1])] = [float(v) for v in p[2:]]
        return S.reshape(m, sys_.n, sys_.n)

    def time(self, groups: list[tuple[str, int, list[str]]], seconds: float, calls: int | None = None,
             batch_s: float | None = None) -> dict[str, Timing]:
        """Time every group (label, minimum rounds or 0 for the default, jobs ``a:KERNEL`` or
        ``r:SYSTEM:H``) in interleaved rounds, ``seconds`` per kernel of the group; job -> Timing."""
        extra = {} if batch_s is None else {"batch_s": batch_s}
        times = parse_times(self.run("time", *time_args(seconds, calls, **extra), *self.groups(groups)))
        out = {job: t for (_, job), t in times.items()}
        missing = [j for _, _, jobs in groups for j in jobs if j not in out]
        if missing:
            raise BenchError(f"no timing for {', '.join(missing)}")
        return out

    @staticmethod
    def groups(groups: list[tuple[str, int, list[str]]]) -> list[str]:
        return [f"{label}|{int(min_rounds)}|{','.join(jobs)}" for label, min_rounds, jobs in groups]
