"""Smoke test of `apogen bench`: the three variants build, run, agree; no assertion on speed."""
import math

from apogen.harness.bench import kernels as bench


def test_bench_variants_agree_and_run():
    result = bench.run(calls=2000, only=["cwh_stm", "saa_stm"])
    assert [r.name for r in result.rows] == ["cwh_stm", "saa_stm"]
    for row in result.rows:
        assert row.rejected == 0
        assert set(row.ns) == set(bench.VARIANTS)
        assert all(math.isfinite(t) and t > 0 for t in row.ns.values()), row.ns
        assert row.agree, (row.name, row.rel_first)
        assert row.rel_max <= bench.AGREE_RTOL, (row.name, row.rel_max)
        assert row.ops["apogen"] > 0 and row.ops["casadi"] > 0 and row.ops["sympy"] > 0
    table = bench.format_table(result)
    assert "cwh_stm" in table and "saa_stm" in table
