"""What the benchmark suites share: the one timing scheme of every driver program (its C routine,
its settings and the parser of what it prints), the instruction counter (perf_event_open in the
driver, else callgrind), their error type, and the gcc and C-literal helpers.

The timing scheme (``TIMING_C``, used by the kernels, lq and guidance drivers):

1. calibration, per variant: batches of 1, 2, 4, ... units of calls (the warm-up) until one
   takes half the batch target, then the cost per call as the fastest of five batches of that
   size; from it the calls per batch, about ``batch_ns`` of work (``BATCH_S``, 30 microseconds:
   far below a scheduler time slice, so most batches run uninterrupted even on a loaded machine),
   a multiple of the input table when at least a table, and always of ``unit`` calls;
2. rounds: one batch of every variant per round, A B C, B C A, C A B, ... (the first variant
   rotates), each batch starting where the variant's previous one stopped in the input table,
   until ``wall_ns`` (``WALL_S`` per function) has passed and at least ``MIN_ROUNDS`` rounds
   were run, or a cap on the calls per variant is reached;
3. the result per variant: the minimum over the rounds of the batch's time per call (noise only
   ever adds time), with the median, the calls per batch and the rounds.

Each driver prints ``TIME label variant min_ns median_ns calls_per_batch rounds`` per variant.

Instruction counts (``count_instructions``): the user-space instructions retired per call of a
function, inclusive of what it calls (libm), averaged over one pass over the input table. First
``perf_event_open`` (PERF_COUNT_HW_INSTRUCTIONS, exclude_kernel) in the driver's ``icount``
mode, which counts one pass of a variant's timing loop less an empty one (so the loop's few
instructions per call are included); where the kernel refuses it (containers, virtual machines
without a PMU), callgrind on the driver's ``count`` mode (one pass per variant, lazy binding off)
and the inclusive Ir of the function over its calls, read from callgrind's output file.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

#: inputs in the table cycled by the timing loops (a power of two)
TABLE = 64
#: target duration of one timed batch of calls
BATCH_S = 30e-6
#: wall time of the interleaved rounds of one function (all its variants together)
WALL_S = 0.5
#: rounds run at least, whatever the wall time
MIN_ROUNDS = 5
#: rounds run at most (the driver keeps every round's time to report the median)
MAX_ROUNDS = 1 << 16
CFLAGS = ["-O2", "-std=c99"]
#: instruction counters, in the order ``auto`` tries them
COUNTERS = ("perf", "valgrind")


class BenchError(RuntimeError):
    pass


def _c(v: float) -> str:
    return repr(float(v))


def _gcc(args: list[str], cwd: Path) -> None:
    cmd = ["gcc", *args]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    if res.returncode != 0:
        raise BenchError(f"{' '.join(cmd)}\n{res.stderr[-4000:]}")


# -- the C timing routine ---------------------------------------------------------------------

#: first lines of every driver program: _GNU_SOURCE for syscall() (perf_event_open)
C_HEAD = """\
#define _GNU_SOURCE
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#ifdef __linux__
#include <linux/perf_event.h>
#include <sys/ioctl.h>
#include <sys/syscall.h>
#include <unistd.h>
#endif
"""

#: the timing and counting routines (after C_HEAD); from harness/bench/common.py
TIMING_C = r"""
/* ---- timing: interleaved short batches, the minimum over rounds (harness/bench/common.py) ---- */

#if defined(__GNUC__)
#define BENCH_FN static __attribute__((unused))
#else
#define BENCH_FN static
#endif

/* every timing loop stores its accumulated outputs here: they stay live */
static volatile double sink;

BENCH_FN double now_ns(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec * 1e9 + (double)ts.tv_nsec;
}

/* a timed loop: calls calls of one variant, its inputs from table entry start on (cyclically);
 * returns the loop's nanoseconds; arg is the variant's parameter (the RK4 step, or unused) */
typedef double (*bench_runner)(long start, long calls, double arg);

struct bench_variant {
    const char *name;
    bench_runner run;
    double arg;
};

struct bench_opts {
    double batch_ns;  /* target duration of one batch */
    double wall_ns;   /* rounds go on until this much time has passed ... */
    int min_rounds;   /* ... and at least this many rounds were run */
    int max_rounds;
    long max_calls;   /* calls per variant over all rounds, 0: no cap (min_rounds still run) */
    long table;       /* entries of the input table */
    long unit;        /* calls per batch are a multiple of this (table is a multiple of it) */
};

BENCH_FN int bench_cmp(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return x < y ? -1 : x > y;
}

/* calls per batch: about batch_ns of work, a multiple of the table when at least one table,
 * always a multiple of unit (at least one unit) */
BENCH_FN long bench_batch_calls(const struct bench_variant *v, const struct bench_opts *o)
{
    long n = o->unit, calls;
    double t = v->run(0, n, v->arg), per;
    int k;
    while (t < o->batch_ns / 2.0 && n < (1L << 30)) {
        n *= 2;
        t = v->run(0, n, v->arg);
    }
    if (n == o->unit && t >= o->batch_ns) {
        return o->unit;  /* one unit is already a batch */
    }
    for (k = 0; k < 4; ++k) {
        const double u = v->run(0, n, v->arg);
        if (u < t) {
            t = u;
        }
    }
    per = t / (double)n;
    calls = per > 0.0 ? (long)(o->batch_ns / per) : n;
    if (calls >= o->table) {
        calls = calls / o->table * o->table;
    }
    calls = calls / o->unit * o->unit;
    return calls < o->unit ? o->unit : calls;
}

BENCH_FN void *bench_alloc(size_t bytes)
{
    void *p = malloc(bytes ? bytes : 1);
    if (!p) {
        fprintf(stderr, "out of memory\n");
        exit(3);
    }
    return p;
}

/* time nv variants of one function in interleaved rounds (see harness/bench/common.py);
 * prints TIME label variant min median calls_per_batch rounds */
BENCH_FN void bench_measure(const char *label, int nv, const struct bench_variant *v, const struct bench_opts *o)
{
    long *n = (long *)bench_alloc(sizeof(long) * (size_t)nv);
    long *off = (long *)bench_alloc(sizeof(long) * (size_t)nv);
    long *total = (long *)bench_alloc(sizeof(long) * (size_t)nv);
    double *t = (double *)bench_alloc(sizeof(double) * (size_t)nv * (size_t)o->max_rounds);
    int i, r = 0;
    double t0;
    for (i = 0; i < nv; ++i) {
        n[i] = bench_batch_calls(&v[i], o);
        off[i] = 0;
        total[i] = 0;
    }
    t0 = now_ns();
    for (;;) {
        int j, capped = o->max_calls > 0;
        for (j = 0; j < nv; ++j) {
            const int q = (j + r) % nv;
            t[(size_t)q * (size_t)o->max_rounds + (size_t)r] = v[q].run(off[q], n[q], v[q].arg) / (double)n[q];
            off[q] = (off[q] + n[q]) % o->table;
            total[q] += n[q];
            if (total[q] < o->max_calls) {
                capped = 0;
            }
        }
        ++r;
        if (r >= o->max_rounds || (r >= o->min_rounds && (capped || now_ns() - t0 >= o->wall_ns))) {
            break;
        }
    }
    for (i = 0; i < nv; ++i) {
        double *x = t + (size_t)i * (size_t)o->max_rounds;
        qsort(x, (size_t)r, sizeof(double), bench_cmp);
        printf("TIME %s %s %.6g %.6g %ld %d\n", label, v[i].name, x[0],
               r % 2 ? x[r / 2] : 0.5 * (x[r / 2 - 1] + x[r / 2]), n[i], r);
    }
    fflush(stdout);
    free(n);
    free(off);
    free(total);
    free(t);
}

/* options from the command line: BATCH_NS WALL_NS MIN_ROUNDS MAX_ROUNDS MAX_CALLS */
BENCH_FN struct bench_opts bench_opts_of(char **argv, long table, long unit)
{
    struct bench_opts o;
    o.batch_ns = atof(argv[0]);
    o.wall_ns = atof(argv[1]);
    o.min_rounds = atoi(argv[2]);
    o.max_rounds = atoi(argv[3]);
    o.max_calls = atol(argv[4]);
    o.table = table;
    o.unit = unit;
    if (o.min_rounds < 1) {
        o.min_rounds = 1;
    }
    if (o.max_rounds < o.min_rounds) {
        o.max_rounds = o.min_rounds;
    }
    return o;
}

/* ---- instruction counts: perf_event_open, user space only ---- */

static int bench_perf_fd = -2;

/* the counter's descriptor, or -1 (the reason printed once as ICOUNT_NA) */
BENCH_FN int bench_perf_open(void)
{
#ifdef __linux__
    if (bench_perf_fd == -2) {
        struct perf_event_attr a;
        memset(&a, 0, sizeof a);
        a.type = PERF_TYPE_HARDWARE;
        a.size = sizeof a;
        a.config = PERF_COUNT_HW_INSTRUCTIONS;
        a.disabled = 1;
        a.exclude_kernel = 1;
        a.exclude_hv = 1;
        bench_perf_fd = (int)syscall(SYS_perf_event_open, &a, 0, -1, -1, 0);
        if (bench_perf_fd < 0) {
            bench_perf_fd = -1;
            printf("ICOUNT_NA perf_event_open: %s\n", strerror(errno));
        }
    }
    return bench_perf_fd;
#else
    if (bench_perf_fd == -2) {
        bench_perf_fd = -1;
        printf("ICOUNT_NA perf_event_open: not Linux\n");
    }
    return -1;
#endif
}

#ifdef __linux__
BENCH_FN double bench_perf_loop(const struct bench_variant *v, long calls)
{
    long long c = 0;
    ioctl(bench_perf_fd, PERF_EVENT_IOC_RESET, 0);
    ioctl(bench_perf_fd, PERF_EVENT_IOC_ENABLE, 0);
    (void)v->run(0, calls, v->arg);
    ioctl(bench_perf_fd, PERF_EVENT_IOC_DISABLE, 0);
    if (read(bench_perf_fd, &c, sizeof c) != (ssize_t)sizeof c) {
        return -1.0;
    }
    return (double)c;
}
#endif

/* instructions per call of each variant over one pass over the table (less an empty pass);
 * prints ICOUNT label variant count, or nothing after ICOUNT_NA */
BENCH_FN void bench_icount(const char *label, int nv, const struct bench_variant *v, long table)
{
#ifdef __linux__
    int i, k;
    if (bench_perf_open() < 0) {
        return;
    }
    for (i = 0; i < nv; ++i) {
        double best = 1e300;
        (void)v[i].run(0, table, v[i].arg);  /* warm-up: lazy binding, caches */
        for (k = 0; k < 3; ++k) {
            const double full = bench_perf_loop(&v[i], table), empty = bench_perf_loop(&v[i], 0);
            if (full >= 0.0 && empty >= 0.0 && full - empty < best) {
                best = full - empty;
            }
        }
        printf("ICOUNT %s %s %.1f\n", label, v[i].name, best / (double)table);
    }
    fflush(stdout);
#else
    (void)label;
    (void)nv;
    (void)v;
    (void)table;
    (void)bench_perf_open();
#endif
}

/* the driver's count mode (run under callgrind): one pass over the table per variant */
BENCH_FN void bench_count_pass(const char *label, int nv, const struct bench_variant *v, long table)
{
    int i;
    (void)label;
    for (i = 0; i < nv; ++i) {
        (void)v[i].run(0, table, v[i].arg);
    }
}
"""

#: how the drivers' main() reads the timing options (after the mode word): see ``time_args``
TIME_USAGE = "time BATCH_NS WALL_NS MIN_ROUNDS MAX_ROUNDS MAX_CALLS"


def dispatch_modes(prog: str, nt: str, measure: list[str], icount: list[str], count: list[str],
                   before_measure: list[str] = ()) -> list[str]:
    """The mode dispatch of a driver's main (its lines after the opening brace): ``time`` (the
    interleaved batches), ``icount`` (instruction counts) and ``count`` (one pass for a counter)."""
    return [
        '    if (argc == 7 && strcmp(argv[1], "time") == 0) {',
        f"        const struct bench_opts o = bench_opts_of(argv + 2, {nt}, 1);",
        *before_measure,
        "        fflush(stdout);",
        *measure,
        "        return 0;",
        "    }",
        '    if (argc == 2 && strcmp(argv[1], "icount") == 0) {',
        *icount,
        "        return 0;",
        "    }",
        '    if (argc == 2 && strcmp(argv[1], "count") == 0) {',
        *count,
        "        return 0;",
        "    }",
        f'    fprintf(stderr, "usage: {prog} {TIME_USAGE} | icount | count\\n");',
        "    return 2;",
        "}",
    ]


@dataclass(frozen=True)
class Timing:
    """One variant's timing: the minimum and the median over the rounds of ns per call."""
    ns: float
    median: float
    batch: int  # calls per batch
    rounds: int


def time_args(wall_s: float = WALL_S, max_calls: int | None = None, batch_s: float = BATCH_S,
              min_rounds: int = MIN_ROUNDS, max_rounds: int = MAX_ROUNDS) -> list[str]:
    """The driver's arguments after ``time``: BATCH_NS WALL_NS MIN_ROUNDS MAX_ROUNDS MAX_CALLS."""
    if not (wall_s >= 0 and batch_s > 0):
        raise BenchError("the wall time must be >= 0 and the batch time > 0")
    return [repr(batch_s * 1e9), repr(wall_s * 1e9), str(int(min_rounds)), str(int(max_rounds)),
            str(int(max_calls or 0))]


def parse_times(stdout: str) -> dict[tuple[str, str], Timing]:
    """``TIME label variant min median batch rounds`` lines -> {(label, variant): Timing}."""
    out = {}
    for line in stdout.splitlines():
        p = line.split()
        if len(p) == 7 and p[0] == "TIME":
            out[(p[1], p[2])] = Timing(float(p[3]), float(p[4]), int(p[5]), int(p[6]))
    return out


def scheme_note(wall_s: float, max_calls: int | None, batch_s: float = BATCH_S) -> str:
    """One sentence saying how the ns/call columns were measured."""
    cap = f", at most {max_calls} calls per variant" if max_calls else ""
    return (f"ns/call: the minimum over interleaved rounds (one batch of each variant per round, the order rotating) "
            f"of batches of about {batch_s * 1e6:g} us (calibrated per variant), for {wall_s:g} s per function"
            f" and at least {MIN_ROUNDS} rounds{cap}; the inputs cycled from a table of {TABLE} valid inputs, each "
            f"batch going on where the previous one stopped.")


# -- instruction counts ---------------------------------------------------------------------------

@dataclass
class Counts:
    """Instructions per call by (label, variant), and the counter that gave them ("" if none)."""
    per_call: dict[tuple[str, str], float]
    counter: str
    note: str = ""


def parse_callgrind(text: str) -> dict[str, tuple[int, float]]:
    """Calls and inclusive Ir of every called function in a callgrind output file
    (written with ``--compress-strings=no --compress-pos=no``): {function: (calls, Ir)}.

    The inclusive cost of a call is the cost line that follows its ``calls=`` line; a function's
    is the sum over every call site.
    """
    out: dict[str, list] = {}
    cfn = None
    pending = None
    for line in text.splitlines():
        if pending is not None:
            parts = line.split()
            if len(parts) >= 2:
                acc = out.setdefault(pending[0], [0, 0.0])
                acc[0] += pending[1]
                acc[1] += float(parts[1])
            pending = None
            continue
        if line.startswith("cfn="):
            cfn = line[4:].strip()
            # a compressed name "(id) name" or "(id)": keep the name
            m = re.match(r"^\((\d+)\)\s*(.*)$", cfn)
            if m:
                cfn = m.group(2) or cfn
        elif line.startswith("calls=") and cfn is not None:
            pending = (cfn, int(line[6:].split()[0]))
        elif line.startswith("fn="):
            cfn = None
    return {k: (int(v[0]), float(v[1])) for k, v in out.items()}


def callgrind_available() -> bool:
    return shutil.which("valgrind") is not None


def _perf(exe: Path, args: list[str], cwd: Path) -> tuple[dict[tuple[str, str], float], str]:
    res = subprocess.run([str(exe), *args], capture_output=True, text=True, cwd=cwd)
    if res.returncode != 0:
        return {}, f"perf mode failed ({res.returncode}): {res.stderr.strip()[-300:]}"
    counts, why = {}, ""
    for line in res.stdout.splitlines():
        p = line.split()
        if p and p[0] == "ICOUNT_NA":
            why = line.split(None, 1)[1] if len(p) > 1 else "unavailable"
        elif len(p) == 4 and p[0] == "ICOUNT":
            counts[(p[1], p[2])] = float(p[3])
    return counts, why


def _callgrind(exe: Path, args: list[str], cwd: Path, targets: dict[tuple[str, str], tuple[str, int]],
               timeout: float) -> tuple[dict[tuple[str, str], float], str]:
    if not callgrind_available():
        return {}, "valgrind not found"
    with tempfile.TemporaryDirectory(prefix="apogen-cg-") as td:
        out = Path(td) / "callgrind.out"
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", "--compress-strings=no",
               "--compress-pos=no", str(exe), *args]
        env = dict(os.environ, LD_BIND_NOW="1")  # no lazy binding cost in the first call
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd, env=env, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {}, f"callgrind took over {timeout:g} s"
        if res.returncode != 0 or not out.exists():
            return {}, f"callgrind failed ({res.returncode}): {res.stderr.strip()[-300:]}"
        fns = parse_callgrind(out.read_text(encoding="utf-8", errors="replace"))
    counts = {}
    for key, (symbol, per) in targets.items():
        if symbol in fns and fns[symbol][0] > 0:
            calls, ir = fns[symbol]
            counts[key] = ir / (calls * per)
    missing = [f"{k[0]}/{k[1]}" for k in targets if k not in counts]
    return counts, (f"callgrind saw no call of {', '.join(missing)}" if missing else "")


def count_instructions(exe: Path, perf_args: list[str], count_args: list[str],
                       targets: dict[tuple[str, str], tuple[str, int]], counter: str = "auto",
                       cwd: Path | None = None, timeout: float = 600.0) -> Counts:
    """Instructions per call of the driver's variants.

    ``perf_args``: the driver's arguments of its perf mode (prints ``ICOUNT label variant n``);
    ``count_args``: those of its count mode (one pass over the table per variant), run under
    callgrind; ``targets``: (label, variant) -> (the function's symbol, calls of it per recorded
    call: 1 for the function itself, the table size for a timing loop). ``counter``: auto (perf,
    else valgrind), perf, valgrind or none.
    """
    if counter not in ("auto", "none", *COUNTERS):
        raise BenchError(f"unknown instruction counter {counter!r}")
    exe = Path(exe).resolve()
    cwd = cwd or exe.parent
    notes = []
    if counter in ("auto", "perf"):
        counts, why = _perf(exe, perf_args, cwd)
        if counts:
            return Counts(counts, "perf_event_open", "")
        notes.append(f"perf: {why or 'no count'}")
    if counter in ("auto", "valgrind"):
        counts, why = _callgrind(exe, count_args, cwd, targets, timeout)
        if counts:
            return Counts(counts, "callgrind", "; ".join(notes + ([why] if why else [])))
        notes.append(f"callgrind: {why or 'no count'}")
    return Counts({}, "", "; ".join(notes) if notes else "not counted (--icount none)")


def counter_note(c: Counts) -> str:
    if c.counter == "perf_event_open":
        return ("instr: user-space instructions retired per call (perf_event_open, PERF_COUNT_HW_INSTRUCTIONS), one "
                "pass of the timing loop over the table less an empty pass: the call with its libm calls and the "
                "loop's few instructions.")
    if c.counter == "callgrind":
        return ("instr: instructions per call of the function itself, inclusive of what it calls (libm), over one pass "
                "over the table (valgrind --tool=callgrind, lazy binding off)" + (f"; {c.note}" if c.note else "") + ".")
    return f"instr: n/a ({c.note})."


def fmt_count(v: float | None) -> str:
    if v is None or not math.isfinite(v):
        return "n/a"
    return f"{v:.0f}"


def fmt_ratio(other_ns: float, apo_ns: float) -> str:
    """other / apogen with two decimals, '!' when below 1.0 (apogen slower)."""
    if not (apo_ns > 0 and math.isfinite(other_ns)):
        return "-"
    r = other_ns / apo_ns
    return f"{r:.2f}" + ("!" if r < 1.0 else "")
