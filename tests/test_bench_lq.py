"""Smoke test of `apogen bench --suite lq`: every variant runs and reaches the matched accuracy;
no assertion on speed."""
import math

import numpy as np
import pytest

from apogen.harness.bench import lq as bench_lq
from apogen.harness.bench.common import MIN_ROUNDS

KERNELS = ["lq_two_dof_hc2_k3", "lq_final_approach_gain"]


@pytest.mark.slow  # derives and times three LQ systems: the slow tier
def test_bench_lq_variants_run_and_match():
    result = bench_lq.run(calls=500, only=KERNELS, seconds=0.05)
    assert [r.name for r in result.rows] == KERNELS
    for r in result.rows:
        assert r.rejected == 0
        for t in (r.ns_apo, r.ns_scipy, r.ns_rk4):
            assert math.isfinite(t) and t > 0, (r.name, r.ns_apo, r.ns_scipy, r.ns_rk4)
        assert r.ops > 0 and r.calls_apo > 0 and r.calls_rk4 > 0
        # whole blocks per batch (every block covers the horizon evenly), at least the minimum rounds
        assert r.calls_apo % bench_lq.BLOCK == 0 and r.calls_rk4 % bench_lq.BLOCK == 0
        assert r.rounds >= MIN_ROUNDS and r.median_apo >= r.ns_apo
        if result.counts.counter:
            assert r.instr_apo > 0, r.name
        # the generated S against the reference, and the target the alternatives were chosen for
        assert math.isfinite(r.err_apo) and r.target == max(r.err_apo, bench_lq.MATCH_FLOOR)
        assert r.scipy_matched and r.scipy.err <= r.target, (r.name, r.scipy)
        assert r.rk4_matched and r.rk4.err <= r.target, (r.name, r.rk4)
        # scipy and RK4 agree with the generated S within the matched tolerance (both within the
        # target of the reference, the generated S within err_apo of it)
        bound = (r.target + r.err_apo) * np.abs(r.S_ref).max() * (1 + 1e-12)
        assert np.abs(r.scipy.S - r.S_apo).max() <= bound, r.name
        assert np.abs(r.rk4.S - r.S_apo).max() <= bound, r.name
        # the timed per-call RK4 gives exactly what the calibration pass computed
        assert r.rk4_direct_diff == 0.0, r.name
        # generator times
        assert result.gen.derive_s[r.name] > 0 and result.gen.lower_s[r.name] > 0
    assert result.gen.system_s["two_dof"] > 0 and result.gen.system_s["final_approach"] > 0
    table = bench_lq.format_table(result)
    assert all(k in table for k in KERNELS)
