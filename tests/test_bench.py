"""`apogen bench`: the timing scheme shared by the suites (on fake runners: interleaving, batch
sizes, minimum and median, the caps), the instruction counter, the table; and a smoke test of the
kernels suite (the variants build, run, agree). No assertion on speed."""
import math
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from apogen.harness.bench import common
from apogen.harness.bench import kernels as bench

ROOT = Path(__file__).resolve().parent.parent

# Fake runners: they take no time but return a scripted one (ns = calls * cost, every third call
# of A and every other call of B a hundred times slower: the noise), and log every call.
_FAKE = common.C_HEAD + common.TIMING_C + r"""
static long ncall = 0, logv[100000], logs[100000], logn[100000];
static int logging = 0;
static double fake(int v, long start, long calls, double cost, int every)
{
    static long seen[3];
    const long k = seen[v]++;
    if (logging && ncall < 100000) {
        logv[ncall] = v; logs[ncall] = start; logn[ncall] = calls; ++ncall;
    }
    return (double)calls * cost * (k % every == every - 1 ? 100.0 : 1.0);
}
static double run_a(long start, long calls, double arg) { return fake(0, start, calls, arg, 3); }
static double run_b(long start, long calls, double arg) { return fake(1, start, calls, arg, 2); }
static double run_c(long start, long calls, double arg) { return fake(2, start, calls, arg, 1000000); }

int main(int argc, char **argv)
{
    static const struct bench_variant v[3] = {{"a", run_a, 10.0}, {"b", run_b, 20.0}, {"slow", run_c, 1e5}};
    struct bench_opts o = bench_opts_of(argv + 1, 64, atoi(argv[6]));
    long i;
    (void)argc;
    logging = 1;
    bench_measure("fn", atoi(argv[7]), v, &o);
    for (i = 0; i < ncall; ++i) {
        printf("LOG %ld %ld %ld\n", logv[i], logs[i], logn[i]);
    }
    return 0;
}
"""


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    d = tmp_path_factory.mktemp("fake")
    (d / "fake.c").write_text(_FAKE)
    common._gcc([*common.CFLAGS, "-Wall", "-Wextra", "-Werror", "fake.c", "-o", "fake", "-lm"], d)

    def run(wall_s, min_rounds, max_calls=0, unit=1, nv=2, batch_s=30e-6):
        args = common.time_args(wall_s, max_calls, batch_s, min_rounds)
        out = subprocess.run([str(d / "fake"), *args, str(unit), str(nv)], capture_output=True, text=True,
                             check=True).stdout
        log = [tuple(int(x) for x in line.split()[1:]) for line in out.splitlines() if line.startswith("LOG")]
        return common.parse_times(out), log

    return run


def test_scheme_minimum_median_and_batches(fake):
    times, _ = fake(wall_s=0.0, min_rounds=20)
    a, b = times[("fn", "a")], times[("fn", "b")]
    # the noise (x100 on a third of A's batches, half of B's) never reaches the minimum
    assert (a.ns, b.ns) == (10.0, 20.0)
    assert a.median == 10.0 and b.median == pytest.approx(0.5 * (20.0 + 2000.0))
    assert a.rounds == b.rounds == 20
    # calls per batch: 30 us of work at the calibrated cost, whole tables (64) when at least one
    assert a.batch == 30000 // 10 // 64 * 64 and b.batch == 30000 // 20 // 64 * 64


def test_scheme_interleaves_rotates_and_walks_the_table(fake):
    times, log = fake(wall_s=0.0, min_rounds=12, batch_s=3e-6)
    a, b = times[("fn", "a")], times[("fn", "b")]
    assert (a.batch, b.batch) == (256, 128)  # 300 and 150 calls, rounded down to whole tables
    timed = log[-2 * 12:]  # the rounds, after the calibration
    order = [v for v, _, _ in timed]
    # one batch of each per round, the first variant alternating: A B, B A, A B, ...
    assert order == [0, 1, 1, 0] * 6
    for v, n in ((0, a.batch), (1, b.batch)):
        starts = [s for w, s, _ in timed if w == v]
        assert starts == [(k * n) % 64 for k in range(12)]

    # batches smaller than the table go on where the previous one stopped, in whole units
    times, log = fake(wall_s=0.0, min_rounds=6, unit=8, nv=3, batch_s=0.3e-6)
    assert times[("fn", "a")].batch == 24 and times[("fn", "b")].batch == 8  # 30 and 15 calls, units of 8
    assert times[("fn", "slow")].batch == 8  # one unit is already longer than the batch
    starts = [s for v, s, n in log if v == 0 and n == 24][-6:]
    assert starts == [(24 * k) % 64 for k in range(6)]


def test_scheme_stops_at_the_call_cap_or_the_wall_time(fake):
    # a cap on the calls per variant: rounds go on until every variant has reached it
    times, _ = fake(wall_s=60.0, min_rounds=5, max_calls=30000)
    a, b = times[("fn", "a")], times[("fn", "b")]
    assert b.rounds == math.ceil(30000 / b.batch) and a.rounds == b.rounds
    # min_rounds always run; the wall time ends the rounds (fake runners are instant: many)
    times, _ = fake(wall_s=0.0, min_rounds=3, max_calls=1)
    assert times[("fn", "a")].rounds == 3
    times, _ = fake(wall_s=0.02, min_rounds=1)
    assert times[("fn", "a")].rounds > 100


def test_parse_callgrind_sums_the_call_sites():
    text = "\n".join([
        "events: Ir", "fn=run_apogen_f", "0 13", "cfn=apo_f", "calls=1 0 ", "0 239", "0 5", "cfn=apo_f",
        "calls=63 0 ", "0 15119", "cfn=(12) cas_f", "calls=64 0", "0 6400", "", "fn=apo_f", "0 100",
        "cfn=__sin_fma", "calls=64 201", "0 5480",
    ])
    got = common.parse_callgrind(text)
    assert got["apo_f"] == (64, 15358.0)
    assert got["cas_f"] == (64, 6400.0)
    assert got["__sin_fma"] == (64, 5480.0)


_COUNT = common.C_HEAD + '#include "apo_cwh.h"\n' + common.TIMING_C + r"""
static double phi[36];
static double run_stm(long start, long calls, double arg)
{
    long i;
    double acc = 0.0, t0 = now_ns();
    (void)arg;
    for (i = 0; i < calls; ++i) {
        const long k = (start + i) % 64;
        acc += apo_cwh_stm(1e-3 + 1e-5 * (double)k, 100.0 + (double)k, phi) + phi[35];
    }
    sink = acc;
    return now_ns() - t0;
}
int main(int argc, char **argv)
{
    static const struct bench_variant v[1] = {{"apogen", run_stm, 0.0}};
    if (argc == 2 && strcmp(argv[1], "icount") == 0) {
        bench_icount("cwh_stm", 1, v, 64);
    } else {
        bench_count_pass("cwh_stm", 1, v, 64);
    }
    return 0;
}
"""


@pytest.mark.skipif(not (common.callgrind_available() or shutil.which("perf")), reason="no instruction counter")
def test_instruction_count_of_a_small_kernel(tmp_path):
    (tmp_path / "drv.c").write_text(_COUNT)
    common._gcc([*common.CFLAGS, "-Wall", "-I", str(ROOT / "generated"), "drv.c", str(ROOT / "generated" / "apo_cwh.c"),
                 "-o", "drv", "-lm"], tmp_path)
    targets = {("cwh_stm", "apogen"): ("apo_cwh_stm", 1)}
    c = common.count_instructions(tmp_path / "drv", ["icount"], ["count"], targets)
    if not c.counter:
        pytest.skip(f"no instruction counter works here: {c.note}")
    n = c.per_call[("cwh_stm", "apogen")]
    # 36 entries from a sin/cos pair and a few dozen operations: tens to a few thousand
    assert 50 < n < 5000, n
    if c.counter == "callgrind":  # deterministic
        again = common.count_instructions(tmp_path / "drv", ["icount"], ["count"], targets, counter="valgrind")
        assert again.per_call == c.per_call
    assert common.fmt_count(n) == str(round(n))
    assert "instr:" in common.counter_note(c)


def _row(name, apo, cas, sym=None):
    r = bench.Row(name, ns={"apogen": apo, "casadi": cas, **({"sympy": sym} if sym else {})},
                  calls={"apogen": 64, "casadi": 64}, median={"apogen": apo * 1.1, "casadi": cas * 1.2}, rounds=900,
                  instr={"apogen": 240.0, "casadi": 233.4}, ops={"apogen": 34, "casadi": 30, "sympy": 62},
                  size={"apogen": 2000, "casadi": 2000, "sympy": 800})
    r.rel_first = r.rel_max = 1e-16
    return r


def test_table_columns_ratio_and_marker():
    res = bench.Result([_row("fast_fn", 20.0, 30.0, 25.0), _row("slow_fn", 40.0, 32.0)], None, "{'cse': True}", 12.0,
                       200000, [("lq_a_k0", "timed by --suite lq"), ("lq_a_k1", "timed by --suite lq")],
                       counts=common.Counts({}, "callgrind"))
    lines = bench.format_table(res).splitlines()
    head = lines[0].split()
    assert head[:7] == ["function", "apogen", "casadi", "cas/apo", "instr", "apo", "instr"]
    assert re.search(r"sympy\s+sym/apo\s+instr sym", lines[0])
    fast = next(x for x in lines if x.startswith("fast_fn")).split()
    slow = next(x for x in lines if x.startswith("slow_fn")).split()
    assert fast[1:6] == ["20.0", "30.0", "1.50", "240", "233"]
    assert slow[1:6] == ["40.0", "32.0", "0.80!", "240", "233"]  # marked: apogen slower
    assert slow[6:9] == ["-", "-", "-"]  # no sympy variant
    assert "apogen slower than CasADi: slow_fn (0.80)" in lines
    assert any(x.startswith("not benchmarked: lq_a_k0..1: timed by --suite lq") for x in lines)
    data = bench.to_json(res)
    assert [r["ratio_casadi_over_apogen"] for r in data["rows"]] == [1.5, 0.8]
    assert data["rows"][0]["instructions"]["casadi"] == 233.4
    assert data["settings"]["instruction_counter"] == "callgrind"


def test_bench_variants_agree_and_run():
    result = bench.run(calls=2000, only=["cwh_stm"], seconds=0.05)
    assert [r.name for r in result.rows] == ["cwh_stm"]
    for row in result.rows:
        assert row.rejected == 0
        assert set(row.ns) == set(bench.VARIANTS)
        assert all(math.isfinite(t) and t > 0 for t in row.ns.values()), row.ns
        assert all(row.median[v] >= row.ns[v] for v in row.ns)
        assert row.rounds >= common.MIN_ROUNDS
        assert row.agree, (row.name, row.rel_first)
        assert row.rel_max <= bench.AGREE_RTOL, (row.name, row.rel_max)
        assert row.ops["apogen"] > 0 and row.ops["casadi"] > 0 and row.ops["sympy"] > 0
        if result.counts.counter:
            assert all(row.instr[v] > 0 for v in bench.VARIANTS), row.instr
    table = bench.format_table(result)
    assert "cwh_stm" in table


def test_guidance_table_marks_the_slower_steps():
    from apogen.harness.bench import guidance

    row = {"apogen_ns": 40.0, "casadi_ns": 30.0, "apogen_median_ns": 41.0, "casadi_median_ns": 30.5, "rounds": 5000,
           "max_rel_diff": 1e-16, "casadi_ops": 169, "apogen_instr": 508.5, "casadi_instr": 384.1}
    ops = {"add": 1, "mul": 2, "div": 3, "sqrt": 4, "other": 5}
    c = {"saa_apf_step": row, "cwh_apf_step": dict(row, casadi_ns=50.0)}
    text = guidance.format_steps(c, {n: 1e5 for n in c}, {n: ops for n in c}, common.Counts({}, "", "none here"),
                                 0.5, None)
    lines = text.splitlines()
    assert lines[2].startswith("| step | apogen ns | CasADi (cse) ns | CasADi/apogen | apogen instr | CasADi instr |")
    assert "| saa_apf_step | 40.0 | 30.0 | 0.75! | 508 | 384 |" in text
    assert "| cwh_apf_step | 40.0 | 50.0 | 1.25 | 508 | 384 |" in text
    assert "apogen slower than CasADi: saa_apf_step (0.75)" in lines
    assert "instr: n/a (none here)." in text


def test_generator_suite_times_an_edited_key_and_states_the_machine(monkeypatch):
    """``--suite generator`` on a stand-in runner: every round of the edited key gives
    ``[guidance.cwh] k`` a new value in a project of its own (so ``guid_cwh`` alone is derived
    again); the table gives measurements with the cores and the load, and no verdicts."""
    import tomllib

    from apogen.harness.bench import generator

    calls = []

    def fake(args, cwd, cache):
        toml = cwd / "apogen.toml"
        calls.append((args, cwd.name, cache.name, tomllib.loads(toml.read_text()) if toml.is_file() else None))
        return 100.0 + len(calls)  # slower than any goal the documents once set

    monkeypatch.setattr(generator, "_run", fake)
    result = generator.run(rounds=3)
    edited = [c for c in calls if c[3] is not None]
    assert len(edited) == 3 and all(c[0] == ["generate", "--quiet"] and c[2] == "cache" for c in edited)
    ks = [c[3]["guidance"]["cwh"]["k"] for c in edited]
    assert len(set(ks)) == 3 and 0.002 not in ks and all(c[3].keys() == {"guidance"} for c in edited)
    assert {c[1] for c in calls if c[3] is None} == {"project"} and {c[1] for c in edited} == {"edited"}
    times = result["times"]
    assert times[generator.EDITED] == min(100.0 + i + 1 for i, c in enumerate(calls) if c[3] is not None)
    text = generator.table(result)
    assert not re.search(r"MISSED|\bgoal|\bmet\b", text)
    assert re.search(r"measured on \d+ cores available \(of \d+\).*load average \(1, 5, 15 min\) [\d.]+, [\d.]+, "
                     r"[\d.]+ before", text.splitlines()[0])
    assert re.search(r"generate \(warm, \[guidance.cwh\] k edited\)\s+\d+\.\d\d$", text, re.M)
