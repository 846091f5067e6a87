"""A sanitizer fuzz driver, generated from a tree's manifest, that checks every function's status
contract on random inputs (``apogen fuzz``).

One C program calls every function of a generated tree ``calls`` times with inputs drawn by a
deterministic PRNG (xoshiro256**, one stream per function, so a function's calls do not depend on
the others'): per call a mode, *clean* (every element in its range, now and then an edge: 0, +-1,
the range's ends and their neighbours), *one bad* (clean, then one element replaced by NaN, +-inf,
+-1e300, +-1e-300, a subnormal, the largest finite, a negated value or random bits) or *wild*
(every element from the whole mix). Outputs are prefilled with NaN. After each call:

* the status is one of the function's listed statuses (manifest ``returns.statuses``);
* on a nonzero status every output is exactly zero and the state struct, if any, is byte for
  byte what it was before the call;
* on status 0 every output, and every state member the function writes, is finite;
* no input array was changed.

The first violations are printed with the exact inputs (and the state before the call) of the
call, as hex floats (``CALL`` lines among :attr:`Report.examples`), so a finding can be replayed.

A function with a state that it reads (``*_step``, ``*_horizon``) gets, per call: a state made by
the matching ``*_init`` on clean inputs (most calls), the state its previous call left (a
sequence), such a state with one member element made special, or a state of random doubles. An
``*_init`` is called on a state of random doubles, so that "left unchanged" means something.

The driver is built with ``-fsanitize=address,undefined -fno-sanitize-recover=all -g -O1``, so an
out-of-bounds access, a misaligned or null access or another undefined behaviour ends the run
with the sanitizer's report (:class:`FuzzError`). Each buffer is its own heap block of the exact
size the manifest gives, so one element past the end is caught.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
FLAGS = ["-std=c99", "-g", "-O1", "-w"]
#: the violations the driver counts, in its output order
VIOLATIONS = ("unlisted_status", "nonzero_output", "state_changed", "nonfinite_output", "nonfinite_state",
              "input_modified")
KINDS = {"uniform": 0, "positive": 1, "symmetric": 2, "span": 3}


class FuzzError(RuntimeError):
    """The driver could not be built, or a sanitizer (or a crash) stopped it."""


@dataclass
class FunctionResult:
    name: str
    listed: list[str]
    calls: int = 0
    statuses: dict[str, int] = field(default_factory=dict)
    violations: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def never(self) -> list[str]:
        """Listed statuses that no call returned."""
        return [s for s in self.listed if not self.statuses.get(s)]

    @property
    def n_violations(self) -> int:
        return sum(self.violations.values())


@dataclass
class Report:
    precision: str
    compiler: str
    calls: int
    seed: int
    functions: list[FunctionResult]
    examples: list[str]
    build_seconds: float
    run_seconds: float

    @property
    def n_violations(self) -> int:
        return sum(f.n_violations for f in self.functions)

    def never_produced(self) -> dict[str, list[str]]:
        return {f.name: f.never for f in self.functions if f.never}

    def to_json(self) -> dict:
        return {"precision": self.precision, "compiler": self.compiler, "calls": self.calls, "seed": self.seed,
                "build_seconds": round(self.build_seconds, 2), "run_seconds": round(self.run_seconds, 2),
                "functions": [{"name": f.name, "calls": f.calls, "statuses": f.statuses, "violations": f.violations,
                               "never": f.never, "seconds": round(f.seconds, 3)} for f in self.functions],
                "examples": self.examples}


# -- what to draw ---------------------------------------------------------------------------------

def _size(arg: dict) -> int:
    return math.prod(arg["shape"]) if arg["shape"] else 1


def _decades(units: str) -> tuple[float, float]:
    """log10 of a positive value's typical magnitude range, by its units."""
    return {"rad/s": (-4.0, -1.0), "s": (-1.0, 4.0), "1": (-3.0, 0.0)}.get(units, (-3.0, 3.0))


def _interval(lo: float, hi: float) -> tuple[int, float, float]:
    """How to draw in [lo, hi]: log-uniform when it is positive and spans decades, else half
    uniform, half magnitudes of 10^-12 to 1 of the larger end (kind 'span')."""
    lo, hi = float(lo), float(hi)
    if lo > 0 and hi / lo > 100:
        return KINDS["positive"], math.log10(lo), math.log10(hi)
    if hi - lo > 0 and max(abs(lo), abs(hi)) > 100 * min(abs(lo), abs(hi)) + 1e-300:
        return KINDS["span"], lo, hi
    return KINDS["uniform"], lo, hi


def element_ranges(fn: dict, arg: dict) -> list[tuple[int, float, float]]:
    """(kind, lo, hi) per element of an input: the box [theta_min, theta_max] for initial
    estimates, the envelope the manifest records for the input (``envelope.inputs``, or the
    older ``generation_parameters.envelope``), positive magnitudes for a documented "> 0", else
    magnitudes 10^lo..10^hi of either sign."""
    gp = fn.get("generation_parameters") or {}
    name, n = arg["name"], _size(arg)
    if name == "theta0" and "theta_min" in gp and len(gp["theta_min"]) == n:
        return [(KINDS["uniform"], float(a), float(b)) for a, b in zip(gp["theta_min"], gp["theta_max"])]
    box = ((fn.get("envelope") or {}).get("inputs") or {}).get(name)
    if isinstance(box, (list, tuple)) and len(box) == 2 and all(isinstance(v, (int, float)) for v in box):
        return [_interval(*box)] * n
    env = gp.get("envelope") or {}
    for key, (lo, hi) in env.items():
        if name == key or (name.startswith(key) and name[len(key):] in ("0", "f", "_0", "_f")):
            return [_interval(lo, hi)] * n
    lo, hi = _decades(arg.get("units", ""))
    if re.search(r">\s*0", arg.get("doc", "")):
        return [(KINDS["positive"], lo, hi)] * n
    return [(KINDS["symmetric"], lo, hi)] * n


def _positive_definite(arg: dict) -> bool:
    """A square matrix documented as positive definite (drawn as one, most clean calls)."""
    sh = arg["shape"]
    return len(sh) == 2 and sh[0] == sh[1] <= 8 and "positive definite" in arg.get("doc", "")


# -- the driver -----------------------------------------------------------------------------------

PRELUDE = r"""/* apogen fuzz driver, generated from the manifest; not part of the generated tree. */
#include <float.h>
#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
%(includes)s
typedef %(real)s real_t;
#define R_MAX %(rmax)s
#define R_MIN %(rmin)s
#define R_TRUE_MIN %(rtmin)s
#define R_EPS %(reps)s
#define R_HUGE %(rhuge)s
#define R_TINY %(rtiny)s
#define N_STATUS %(n_status)d
#define MAX_EXAMPLES 25

typedef struct { int kind; double lo, hi; } range_t;

/* xoshiro256**, seeded by splitmix64 */
static uint64_t rng_s[4];
static uint64_t splitmix(uint64_t *x)
{
    uint64_t z = (*x += 0x9E3779B97F4A7C15ULL);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
}
static void rng_seed(uint64_t seed, uint64_t stream)
{
    uint64_t x = seed * 0x100000001B3ULL + stream * 0x9E3779B97F4A7C15ULL + 1u;
    int i;
    for (i = 0; i < 4; ++i) {
        rng_s[i] = splitmix(&x);
    }
}
static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
static uint64_t rng_u64(void)
{
    uint64_t r = rotl(rng_s[1] * 5u, 7) * 9u;
    uint64_t t = rng_s[1] << 17;
    rng_s[2] ^= rng_s[0];
    rng_s[3] ^= rng_s[1];
    rng_s[1] ^= rng_s[2];
    rng_s[0] ^= rng_s[3];
    rng_s[2] ^= t;
    rng_s[3] = rotl(rng_s[3], 45);
    return r;
}
static double rng_unit(void) { return (double)(rng_u64() >> 11) * (1.0 / 9007199254740992.0); }
static int rng_below(int n) { return (int)(rng_unit() * n); }

static real_t random_bits(void)
{
    real_t v;
    uint64_t b = rng_u64();
    memcpy(&v, &b, sizeof v);
    return v;
}
static real_t in_range(const range_t *r)
{
    double m;
    if (r->kind == 0 || (r->kind == 3 && (rng_u64() & 1u))) {
        return (real_t)(r->lo + (r->hi - r->lo) * rng_unit());
    }
    if (r->kind == 3) {
        m = fmax(fabs(r->lo), fabs(r->hi)) * pow(10.0, -12.0 * rng_unit());
        m = (r->lo < 0.0 && (r->hi <= 0.0 || (rng_u64() & 1u))) ? -m : m;
        return (real_t)((m < r->lo || m > r->hi) ? r->lo + (r->hi - r->lo) * rng_unit() : m);
    }
    m = pow(10.0, r->lo + (r->hi - r->lo) * rng_unit());
    return (real_t)((r->kind == 2 && (rng_u64() & 1u)) ? -m : m);
}
/* 0, +-1, the range's ends and their neighbours */
static real_t mild_edge(const range_t *r)
{
    real_t a = (real_t)(r->kind == 0 || r->kind == 3 ? r->lo : pow(10.0, r->lo));
    real_t b = (real_t)(r->kind == 0 || r->kind == 3 ? r->hi : pow(10.0, r->hi));
    switch (rng_below(8)) {
    case 0: return (real_t)0.0;
    case 1: return (real_t)((rng_u64() & 1u) ? 1.0 : -1.0);
    case 2: return a;
    case 3: return b;
    case 4: return (real_t)nextafter(a, -INFINITY);
    case 5: return (real_t)nextafter(b, INFINITY);
    case 6: return (real_t)nextafter(a, INFINITY);
    default: return (real_t)-0.0;
    }
}
/* the values that break things */
static real_t special(const range_t *r)
{
    switch (rng_below(16)) {
    case 0: return (real_t)NAN;
    case 1: return (real_t)INFINITY;
    case 2: return (real_t)-INFINITY;
    case 3: return R_HUGE;
    case 4: return -R_HUGE;
    case 5: return R_TINY;
    case 6: return -R_TINY;
    case 7: return R_TRUE_MIN;
    case 8: return R_MAX;
    case 9: return -R_MAX;
    case 10: return R_MIN;
    case 11: return R_EPS;
    case 12: return -in_range(r);
    case 13: return (real_t)(1e30 * in_range(r));
    default: return random_bits();
    }
}
enum { CLEAN, ONE_BAD, WILD };
static real_t draw(const range_t *r, int mode)
{
    int c;
    if (mode != WILD) {
        return rng_below(10) == 0 ? mild_edge(r) : in_range(r);
    }
    c = rng_below(20);
    if (c < 6) return in_range(r);
    if (c < 9) return mild_edge(r);
    if (c < 10) return -in_range(r);
    return special(r);
}
static int pick_mode(void)
{
    int c = rng_below(20);
    return c < 9 ? CLEAN : c < 15 ? ONE_BAD : WILD;
}

typedef struct {
    const char *name;
    int n_in, n_out;
    const int *in_size, *out_size;
    const range_t *ranges;      /* every input element, in order */
    const int *spd;             /* per input: n for an n x n positive definite matrix, else 0 */
    int (*call)(real_t *const *in, real_t *const *out, void *state);
    int listed[N_STATUS];       /* listed[s] != 0: status s may be returned */
    size_t state_size;          /* 0: no state */
    int state_reads;
    int init;                   /* index of the init making this function's state, or -1 */
    int n_state;                /* number of real_t in the state */
    const unsigned char *writes; /* per real_t of the state: written by this function */
    long calls, status[N_STATUS + 1], viol[6];
    double seconds;
} fn_t;

static const char *VIOL[6] = {"unlisted_status", "nonzero_output", "state_changed", "nonfinite_output",
                              "nonfinite_state", "input_modified"};
static int n_examples = 0, n_dumps = 0;

static void example(const fn_t *f, long call, int status, int kind, const char *what, int index, real_t value)
{
    if (n_examples < MAX_EXAMPLES) {
        printf("EXAMPLE %%s call=%%ld status=%%d %%s %%s[%%d]=%%.17g\n", f->name, call, status, VIOL[kind], what,
               index, (double)value);
        ++n_examples;
    }
}
"""

MAIN = r"""
static real_t *alloc(int n)
{
    real_t *p = (real_t *)malloc(sizeof(real_t) * (size_t)n);
    if (p == NULL) {
        fprintf(stderr, "out of memory\n");
        exit(3);
    }
    return p;
}

/* B B' + 1e-3 I, B of clean draws: a positive definite matrix */
static void positive_definite(real_t *p, int n, const range_t *r)
{
    double b[64];
    int i, j, k;
    for (i = 0; i < n * n; ++i) b[i] = (double)in_range(r);
    for (i = 0; i < n; ++i) {
        for (j = 0; j < n; ++j) {
            double acc = i == j ? 1e-3 : 0.0;
            for (k = 0; k < n; ++k) acc += b[i * n + k] * b[j * n + k];
            p[i * n + j] = (real_t)acc;
        }
    }
}

/* the inputs (and the state before the call) of a violating call, exactly (hex floats) */
static void dump_call(const fn_t *f, long call, real_t *const *in, const unsigned char *before)
{
    int i, j;
    printf("CALL %s call=%ld", f->name, call);
    for (i = 0; i < f->n_in; ++i) {
        printf(" in%d=", i);
        for (j = 0; j < f->in_size[i]; ++j) printf("%s%a", j ? "," : "", (double)in[i][j]);
    }
    if (before) {
        const real_t *s = (const real_t *)before;
        printf(" state=");
        for (j = 0; j < f->n_state; ++j) printf("%s%a", j ? "," : "", (double)s[j]);
    }
    printf("\n");
}

static void fill_inputs(const fn_t *f, real_t **in, int mode)
{
    int i, j, k = 0;
    for (i = 0; i < f->n_in; ++i) {
        if (f->spd[i] > 0 && mode != WILD && rng_below(4) != 0) {
            positive_definite(in[i], f->spd[i], &f->ranges[k]);
            k += f->in_size[i];
            continue;
        }
        for (j = 0; j < f->in_size[i]; ++j, ++k) {
            in[i][j] = draw(&f->ranges[k], mode);
        }
    }
    if (mode == ONE_BAD && f->n_in > 0) {
        i = rng_below(f->n_in);
        k = 0;
        for (j = 0; j < i; ++j) {
            k += f->in_size[j];
        }
        j = rng_below(f->in_size[i]);
        in[i][j] = special(&f->ranges[k + j]);
    }
}

static void random_state(real_t *s, int n)
{
    static const range_t any = {2, -3.0, 3.0};
    int i;
    for (i = 0; i < n; ++i) {
        s[i] = draw(&any, WILD);
    }
}

/* a state made by the matching init on clean inputs (a few tries for APO_OK) */
static int init_state(const fn_t *init, void *state)
{
    real_t *in[16], *out[16];
    int i, tries, status = -1;
    for (i = 0; i < init->n_in; ++i) in[i] = alloc(init->in_size[i]);
    for (i = 0; i < init->n_out; ++i) out[i] = alloc(init->out_size[i]);
    for (tries = 0; tries < 10 && status != 0; ++tries) {
        fill_inputs(init, in, CLEAN);
        status = init->call(in, out, state);
    }
    for (i = 0; i < init->n_in; ++i) free(in[i]);
    for (i = 0; i < init->n_out; ++i) free(out[i]);
    return status;
}

static void fuzz(fn_t *fns, int index, long calls, uint64_t seed)
{
    fn_t *f = &fns[index];
    real_t *in[16], *out[16], *in_copy[16];
    unsigned char *state = NULL, *before = NULL;
    int i, j, have_prev = 0;
    long k;
    clock_t t0 = clock();
    rng_seed(seed, (uint64_t)index);
    for (i = 0; i < f->n_in; ++i) {
        in[i] = alloc(f->in_size[i]);
        in_copy[i] = alloc(f->in_size[i]);
    }
    for (i = 0; i < f->n_out; ++i) out[i] = alloc(f->out_size[i]);
    if (f->state_size) {
        state = (unsigned char *)alloc((int)(f->state_size / sizeof(real_t)));
        before = (unsigned char *)alloc((int)(f->state_size / sizeof(real_t)));
    }
    for (k = 0; k < calls; ++k) {
        int status, mode = pick_mode(), examples_before = n_examples;
        fill_inputs(f, in, mode);
        for (i = 0; i < f->n_in; ++i) memcpy(in_copy[i], in[i], sizeof(real_t) * (size_t)f->in_size[i]);
        for (i = 0; i < f->n_out; ++i) {
            for (j = 0; j < f->out_size[i]; ++j) out[i][j] = (real_t)NAN;
        }
        if (state) {
            int c = rng_below(20);
            real_t *s = (real_t *)state;
            if (!f->state_reads || f->init < 0 || c < 4) {
                random_state(s, f->n_state);           /* random doubles (an init's prefill) */
            } else if (c < 7 && have_prev) {
                ;                                        /* the state the previous call left */
            } else {
                init_state(&fns[f->init], state);       /* a fresh state from the init */
                if (c < 9) {
                    static const range_t any = {2, -3.0, 3.0};
                    s[rng_below(f->n_state)] = special(&any);
                }
            }
            memcpy(before, state, f->state_size);
        }
        status = f->call(in, out, state);
        f->calls++;
        f->status[(status >= 0 && status < N_STATUS) ? status : N_STATUS]++;
        if (status < 0 || status >= N_STATUS || !f->listed[status]) {
            f->viol[0]++;
            example(f, k, status, 0, "status", 0, (real_t)status);
        }
        if (status != 0) {
            int bad = 0;
            for (i = 0; i < f->n_out && !bad; ++i) {
                for (j = 0; j < f->out_size[i]; ++j) {
                    if (!(out[i][j] == 0)) {
                        example(f, k, status, 1, "out", i * 1000 + j, out[i][j]);
                        bad = 1;
                        break;
                    }
                }
            }
            f->viol[1] += bad;
            if (state && memcmp(before, state, f->state_size) != 0) {
                f->viol[2]++;
                example(f, k, status, 2, "state", 0, 0);
            }
        } else {
            int bad = 0;
            for (i = 0; i < f->n_out && !bad; ++i) {
                for (j = 0; j < f->out_size[i]; ++j) {
                    if (!isfinite(out[i][j])) {
                        example(f, k, status, 3, "out", i * 1000 + j, out[i][j]);
                        bad = 1;
                        break;
                    }
                }
            }
            f->viol[3] += bad;
            if (state) {
                real_t *s = (real_t *)state;
                for (i = 0; i < f->n_state; ++i) {
                    if (f->writes[i] && !isfinite(s[i])) {
                        f->viol[4]++;
                        example(f, k, status, 4, "state", i, s[i]);
                        break;
                    }
                }
            }
        }
        for (i = 0; i < f->n_in; ++i) {
            if (memcmp(in_copy[i], in[i], sizeof(real_t) * (size_t)f->in_size[i]) != 0) {
                f->viol[5]++;
                example(f, k, status, 5, "in", i, 0);
                break;
            }
        }
        if (n_examples > examples_before && n_dumps < 5) {
            dump_call(f, k, in_copy, state ? before : NULL);
            ++n_dumps;
        }
        have_prev = (status == 0);
    }
    for (i = 0; i < f->n_in; ++i) {
        free(in[i]);
        free(in_copy[i]);
    }
    for (i = 0; i < f->n_out; ++i) free(out[i]);
    free(state);
    free(before);
    f->seconds = (double)(clock() - t0) / CLOCKS_PER_SEC;
}

int main(int argc, char **argv)
{
    long calls = argc > 1 ? atol(argv[1]) : 1000;
    uint64_t seed = argc > 2 ? (uint64_t)strtoull(argv[2], NULL, 10) : 1u;
    int only = argc > 3 ? atoi(argv[3]) : -1;
    int i, s, total = 0;
    for (i = 0; i < N_FN; ++i) {
        if (only >= 0 && i != only) continue;
        fuzz(FNS, i, calls, seed);
        printf("RESULT %s %ld %.6f", FNS[i].name, FNS[i].calls, FNS[i].seconds);
        for (s = 0; s <= N_STATUS; ++s) printf(" %ld", FNS[i].status[s]);
        for (s = 0; s < 6; ++s) {
            printf(" %ld", FNS[i].viol[s]);
            total += FNS[i].viol[s] != 0;
        }
        printf("\n");
        fflush(stdout);
    }
    return total ? 1 : 0;
}
"""


def _base(c_type: str) -> str:
    return c_type.split("[", 1)[0].strip()


def driver_source(manifest: dict, headers: list[str] | None = None) -> str:
    """The C source of the driver for a manifest (its functions, in manifest order)."""
    real = manifest["precision"]
    if real not in ("double", "float"):
        raise ValueError(f"unknown precision {real!r}")
    statuses = manifest["statuses"]
    n_status = max(v["value"] for v in statuses.values()) + 1
    fns = manifest["functions"]
    headers = headers or sorted({f["header"] for f in fns})
    consts = {"double": ("DBL_MAX", "DBL_MIN", "4.9406564584124654e-324", "DBL_EPSILON", "1e300", "1e-300"),
              "float": ("FLT_MAX", "FLT_MIN", "1.40129846e-45f", "FLT_EPSILON", "1e38f", "1e-38f")}[real]
    out = [PRELUDE % {"includes": "".join(f'#include "{h}"\n' for h in headers), "real": real,
                      "rmax": consts[0], "rmin": consts[1], "rtmin": consts[2], "reps": consts[3],
                      "rhuge": consts[4], "rtiny": consts[5], "n_status": n_status}]
    inits = {f["state"]["c_type"]: i for i, f in enumerate(fns) if f.get("state") and not f["state"]["reads"]}
    table = []
    for i, f in enumerate(fns):
        args = f["arguments"]
        ins = [a for a in args if a["direction"] == "in"]
        outs = [a for a in args if a["direction"] == "out"]
        if len(ins) > 16 or len(outs) > 16:
            raise ValueError(f"{f['name']}: more than 16 inputs or outputs")
        for a in args:
            if _base(a["c_type"]) != real:
                raise ValueError(f"{f['name']}: argument {a['name']} is {a['c_type']}, not {real}")
        call, ni, no = [], 0, 0
        st = f.get("state")
        if st:
            call.append(f"({st['c_type']} *)state")
        for a in args:
            if a["direction"] == "in":
                call.append(f"in[{ni}]" + ("" if a["shape"] else "[0]"))
                ni += 1
            else:
                call.append(f"out[{no}]")
                no += 1
        out.append(f"static int call_{i}(real_t *const *in, real_t *const *out, void *state)\n{{\n"
                   f"    (void)in; (void)out; (void)state;\n    return {f['name']}({', '.join(call)});\n}}")
        ranges = [r for a in ins for r in element_ranges(f, a)]
        out.append(f"static const range_t ranges_{i}[] = {{"
                   + ", ".join(f"{{{k}, {lo!r}, {hi!r}}}" for k, lo, hi in ranges) + ("" if ranges else "{0, 0.0, 0.0}")
                   + "};")
        out.append(f"static const int in_size_{i}[] = {{{', '.join(str(_size(a)) for a in ins) or '0'}}};")
        spd = [a["shape"][0] if _positive_definite(a) else 0 for a in ins]
        out.append(f"static const int spd_{i}[] = {{{', '.join(map(str, spd)) or '0'}}};")
        out.append(f"static const int out_size_{i}[] = {{{', '.join(str(_size(a)) for a in outs) or '0'}}};")
        listed = [0] * n_status
        for s in f["returns"]["statuses"]:
            listed[statuses[s]["value"]] = 1
        state_size, n_state, writes, init = "0", 0, "NULL", -1
        if st:
            t = manifest["types"][st["c_type"]]
            flags = []
            for m in t["members"]:
                if _base(m["c_type"]) != real:
                    raise ValueError(f"{st['c_type']}.{m['name']} is {m['c_type']}, not {real}")
                flags += [1 if m["name"] in st["writes"] else 0] * (math.prod(m["shape"]) if m["shape"] else 1)
            n_state = len(flags)
            state_size = f"sizeof({st['c_type']})"
            out.append(f"static const unsigned char writes_{i}[] = {{{', '.join(map(str, flags))}}};")
            out.append(f"typedef char state_is_packed_{i}[sizeof({st['c_type']}) == {n_state} * sizeof(real_t) ? 1 : -1];")
            writes = f"writes_{i}"
            init = inits.get(st["c_type"], -1) if st["reads"] else -1
        table.append(f'    {{"{f["name"]}", {len(ins)}, {len(outs)}, in_size_{i}, out_size_{i}, ranges_{i}, spd_{i}, call_{i}, '
                     f'{{{", ".join(map(str, listed))}}}, {state_size}, {1 if st and st["reads"] else 0}, {init}, '
                     f'{n_state}, {writes}, 0, {{0}}, {{0}}, 0.0}}')
    out.append(f"#define N_FN {len(fns)}\nstatic fn_t FNS[N_FN] = {{\n" + ",\n".join(table) + "\n};")
    out.append(MAIN)
    return "\n".join(out)


# -- building and running -------------------------------------------------------------------------

def _cache_root() -> Path:
    from apogen.paths import cache_dir

    return cache_dir("fuzz")


def build(gen_dir: Path, compiler: str = "gcc", sanitize: bool = True, jobs: int = 2) -> Path:
    """Compile the driver against the tree's sources (cached by a digest of the sources, the
    driver and the flags); return the executable."""
    gen_dir = Path(gen_dir).resolve()
    if shutil.which(compiler) is None:
        raise FuzzError(f"compiler {compiler!r} not found")
    manifest = json.loads((gen_dir / "manifest.json").read_text())
    src = driver_source(manifest)
    flags = FLAGS + (SANITIZE if sanitize else [])
    sources = sorted(gen_dir.glob("*.c"))
    h = hashlib.sha256()
    for p in sources + sorted(gen_dir.glob("*.h")):
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    h.update(src.encode() + " ".join([compiler, *flags]).encode())
    h.update(subprocess.run([compiler, "--version"], capture_output=True, text=True).stdout.encode())
    digest = h.hexdigest()[:16]
    out = _cache_root() / f"fuzz-{digest}"
    exe = out / "fuzz"
    if exe.is_file():
        return exe
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    (tmp / "fuzz.c").write_text(src)

    def compile_one(c: Path) -> Path:
        obj = tmp / (c.stem + ".o")
        cmd = [compiler, *flags, "-I", str(gen_dir), "-c", str(c), "-o", str(obj)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise FuzzError(f"{' '.join(cmd)}\n{res.stderr[-4000:]}")
        return obj

    # the largest sources first, so the two compilers finish together
    todo = sorted(sources, key=lambda p: -p.stat().st_size) + [tmp / "fuzz.c"]
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        objs = list(pool.map(compile_one, todo))
    cmd = [compiler, *flags, *map(str, objs), "-o", str(tmp / "fuzz"), "-lm"]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise FuzzError(f"{' '.join(cmd)}\n{res.stderr[-4000:]}")
    try:
        os.rename(tmp, out)
    except OSError:  # built concurrently
        shutil.rmtree(tmp, ignore_errors=True)
    return exe


def _parse(stdout: str, manifest: dict) -> tuple[list[FunctionResult], list[str]]:
    names = {v["value"]: k for k, v in manifest["statuses"].items()}
    n_status = max(names) + 1
    listed = {f["name"]: f["returns"]["statuses"] for f in manifest["functions"]}
    results, examples = [], []
    for line in stdout.splitlines():
        if line.startswith("EXAMPLE "):
            examples.append(line[8:])
        elif line.startswith("CALL "):
            examples.append(line)
        elif line.startswith("RESULT "):
            parts = line.split()
            name, calls, secs = parts[1], int(parts[2]), float(parts[3])
            nums = [int(x) for x in parts[4:]]
            st = {names.get(s, f"status {s}"): nums[s] for s in range(n_status) if nums[s]}
            if nums[n_status]:
                st["other"] = nums[n_status]
            viol = {k: v for k, v in zip(VIOLATIONS, nums[n_status + 1:]) if v}
            results.append(FunctionResult(name, listed[name], calls, st, viol, secs))
    return results, examples


def run(gen_dir: Path, calls: int = 2000, seed: int = 1, compiler: str = "gcc", jobs: int = 2,
        sanitize: bool = True, timeout: float | None = None, progress=None) -> Report:
    """Build the driver for ``gen_dir`` and call every function ``calls`` times; the functions
    are shared out over ``jobs`` processes (each function's stream depends only on the seed).
    ``progress``: an ``apogen.progress.Progress`` (build, then one step per function)."""
    import contextlib

    gen_dir = Path(gen_dir)
    manifest = json.loads((gen_dir / "manifest.json").read_text())
    t0 = time.perf_counter()
    if progress is not None:
        progress.log(f"building the fuzz driver for {gen_dir} ({compiler}, sanitizers {'on' if sanitize else 'off'})")
    exe = build(gen_dir, compiler, sanitize, jobs)
    t1 = time.perf_counter()
    n = len(manifest["functions"])
    # the cost of a call is about its op count: deal the functions out, the dearest first
    cost = sorted(range(n), key=lambda i: -sum(manifest["functions"][i].get("ops", {}).values()))
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1")

    def one(i: int) -> str:
        res = subprocess.run([str(exe), str(calls), str(seed), str(i)], capture_output=True, text=True,
                             env=env, timeout=timeout)
        if res.returncode not in (0, 1) or "RESULT " not in res.stdout:
            name = manifest["functions"][i]["name"]
            raise FuzzError(f"{name}: the driver stopped (exit {res.returncode}):\n{res.stderr[-6000:]}")
        return res.stdout

    task = progress.task(f"fuzzing, {calls} calls per function", total=n) if progress is not None \
        else contextlib.nullcontext()
    with task as t, ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        def step(i: int) -> str:
            text = one(i)
            if t is not None:
                t.advance(manifest["functions"][i]["name"])
            return text

        outs = dict(zip(cost, pool.map(step, cost)))
    results, examples = [], []
    for i in range(n):
        r, e = _parse(outs[i], manifest)
        results += r
        examples += e
    return Report(manifest["precision"], compiler, calls, seed, results, examples, t1 - t0,
                  time.perf_counter() - t1)


def table(report: Report) -> str:
    """Function x status counts, then the violations and the never-returned listed statuses."""
    names = []
    for f in report.functions:
        for s in list(f.listed) + list(f.statuses):
            if s not in names:
                names.append(s)
    short = {s: s.removeprefix("APO_").removeprefix("ERR_") for s in names}
    w = max(len(f.name) for f in report.functions) + 2
    cw = max(9, *(len(v) + 1 for v in short.values()))
    lines = [f"{'function':<{w}}{'calls':>10}" + "".join(f"{short[s]:>{cw}}" for s in names) + "  violations"]
    for f in report.functions:
        cells = []
        for s in names:
            if s in f.statuses:
                cells.append(f"{f.statuses[s]:>{cw}}")
            elif s in f.listed:
                cells.append(f"{'never':>{cw}}")
            else:
                cells.append(f"{'-':>{cw}}")
        v = ", ".join(f"{k} {n}" for k, n in f.violations.items()) or "none"
        lines.append(f"{f.name:<{w}}{f.calls:>10}" + "".join(cells) + f"  {v}")
    lines.append(f"('-': not listed; 'never': listed, not returned in {report.calls} calls)")
    return "\n".join(lines)


def summary(report: Report) -> str:
    never: dict[str, list[str]] = {}
    for f in report.functions:
        for s in f.never:
            never.setdefault(s, []).append(f.name)
    lines = [f"{report.precision}, {report.compiler}, {report.calls} calls per function, seed {report.seed}: "
             f"{sum(f.calls for f in report.functions)} calls, {report.n_violations} violations "
             f"(build {report.build_seconds:.1f} s, run {report.run_seconds:.1f} s)"]
    for s, fns in never.items():
        lines.append(f"{s} listed but never returned by {len(fns)} functions: {', '.join(fns)}")
    for e in report.examples[:10]:
        lines.append(f"violation: {e}")
    return "\n".join(lines)


def float_tree(progress=None) -> Path:
    """A float-precision generation of the default configuration (made once, in the cache)."""
    import apogen
    from apogen.config import Config

    return apogen.cached_generation(Config(precision="float"), progress=progress)


def main(args) -> int:
    """``apogen fuzz``: args.gen (a generated folder), args.calls, args.seed, args.compiler,
    args.json (a file); exit 1 on any violation (or a sanitizer's report)."""
    import sys

    from apogen.progress import Progress

    progress = Progress(quiet=getattr(args, "quiet", False))
    try:
        with progress:
            rep = run(Path(args.gen), args.calls, args.seed, compiler=args.compiler, progress=progress)
    except FuzzError as exc:
        print(f"apogen: fuzz: {exc}", file=sys.stderr)
        return 1
    print(table(rep))
    print(summary(rep))
    if getattr(args, "json", None):
        Path(args.json).write_text(json.dumps(rep.to_json(), indent=1) + "\n")
    return 1 if rep.n_violations else 0


if __name__ == "__main__":  # python -m apogen.harness.check.fuzz DIR [CALLS]
    import sys

    r = run(Path(sys.argv[1]), int(sys.argv[2]) if len(sys.argv) > 2 else 2000)
    print(table(r))
    print(summary(r))
    sys.exit(1 if r.n_violations else 0)
