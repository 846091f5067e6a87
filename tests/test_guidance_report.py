"""``apogen report guidance`` (apogen.harness.report.guidance): structure and invariants on a small campaign.

No expected numbers: the report is checked for completeness, internal consistency (the campaigns
run on the seeded samples of apogen.harness.campaign.runner, the same for every method), a strict JSON
round trip and the figures written by ``main``.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import math
import re

import numpy as np
import pytest

from apogen.harness.campaign import runner as C
from apogen.harness.report import guidance as G
from figure_audit import Audit

SAMPLES = 24
SEED = 2011


@pytest.fixture(scope="module")
def report(lib):
    return G.build(SAMPLES, 2, SEED, False)


def test_examples_complete(report):
    rows = report["examples"]
    assert len(rows) == len(G.MODELS) * len(G.READINGS)
    seen = {(r["model"], r["method"], r["horizon"]) for r in rows}
    assert seen == {(m, meth, hz) for m in G.MODELS for meth, hz in G.READINGS}
    for r in rows:
        assert r["error"] is None, r
        assert r["dissertation_settle_time"] > 0
        if r["settle_time"] is not None:
            assert r["settle_time"] > 0
            assert r["effort"] >= 0
            assert 0 <= r["impulses_to_settle"] <= r["impulses_total"]
        if r["model"] == "cwh":
            assert r["min_obstacle_distance"] > 0
        else:
            assert r["min_obstacle_distance"] is None
        if r["method"] == "apf":
            assert r["handover_time"] is None
        else:
            assert 0.0 <= r["theta_at_bound_fraction"] <= 1.0


def test_period_sweep_complete(report):
    sw = report["period_sweep"]
    assert len(sw) == sum(len(v) for v in G.SWEEP_DT.values()) * len(G.READINGS)
    for m in G.MODELS:
        for dt in G.SWEEP_DT[m]:
            keys = {s["key"] for s in sw if s["model"] == m and s["dt"] == dt}
            assert keys == set(G.KEY.values())
    for s in sw:
        assert s["error"] is None, s
        assert s["settle_time"] is None or s["settle_time"] > 0
        assert (s["settle_time"] is None) == (s["effort"] is None)


def test_campaign_statistics(report):
    camp = report["campaigns"]
    for m in G.MODELS:
        assert camp[m]["same_samples"] is True
        for rd in G.READINGS:
            st = camp[m][G.KEY[rd]]
            assert st["n_samples"] == SAMPLES
            assert st["effort"]["n"] + st["not_settled"] + st["n_errors"] == SAMPLES
            assert st["effort"]["n"] == st["settle_time"]["n"]
            assert st["settle_time"]["n"] > 0
            assert st["settle_time"]["min"] > 0
            for k in ("mean", "median", "p5", "p95"):
                assert math.isfinite(st["effort"][k]) and math.isfinite(st["settle_time"][k])
            assert st["effort"]["p5"] <= st["effort"]["median"] <= st["effort"]["p95"]
            assert len(st["per_sample"]["settle_time"]) == SAMPLES - st["n_errors"]
            if m == "cwh":
                assert st["hits"] is not None and st["min_obstacle_distance"] > 0
            else:
                assert st["hits"] is None
            if rd[0] == "apf":
                assert st["handovers"] == 0
            else:
                assert st["unsettled_diagnosis"]["n_rerun"] == min(st["not_settled"], G.MAX_DIAG)
            assert st["ratio_effort_two_burn"]["n"] > 0
        assert set(camp[m]["aapf_below_apf"]) == {"aapf_fixed", "aapf_ttg"}


def test_campaigns_ran_on_the_seeded_samples(report):
    for m in G.MODELS:
        drawn = report["samples_drawn"][m]
        ref = C.samples(m, SEED, SAMPLES)
        for k, v in ref.items():
            assert np.array_equal(np.asarray(drawn[k]), v), (m, k)


def test_json_round_trip(report):
    text = G.to_json(report)
    doc = json.loads(text)
    assert doc == G.jsonable(report)
    assert "_raw" not in doc
    assert doc["seed"] == SEED and doc["samples"] == SAMPLES
    assert {"examples", "period_sweep", "campaigns", "notes", "configuration", "wall_times_s"} <= set(doc)
    assert all(isinstance(n, str) and n for n in doc["notes"])
    assert doc["wall_times_s"]["total"] > 0
    assert "NaN" not in text and "Infinity" not in text


def test_tables_print(report):
    text = G.format_report(report)
    for needle in ("Table 5-1", "Table 6-2", "Control-period effect", "Monte Carlo CWH", "Monte Carlo SAA", "Notes"):
        assert needle in text
    # the dissertation's values are named so; "seed" is only the campaign's random seed
    assert re.findall(r"\bseed\b", re.sub(r"SeedSequence\(seed|seed \d+", "", text)) == []
    assert "dissertation" in text.splitlines()[1]


@pytest.mark.slow  # the default tier's budget: a longer flight, report or build
def test_main_writes_json_and_plots(report, tmp_path, monkeypatch, capsys):
    """main writes the JSON and the figures (through the folder's record); each figure passes
    the checks of figure_audit (no empty panel, nothing clipped, ...)."""
    calls = []

    def fake_build(samples, workers, seed, progress, **kw):
        calls.append((samples, workers, seed, progress, kw.get("gen")))
        return report

    monkeypatch.setattr(G, "build", fake_build)
    args = argparse.Namespace(gen=None, json=str(tmp_path / "g.json"), plots=str(tmp_path / "plots"),
                              samples=SAMPLES, workers=2, seed=SEED, quiet=True)
    with Audit() as audit:
        assert G.main(args) == 0
    assert calls == [(SAMPLES, 2, SEED, False, None)]
    assert not audit.problems, audit.report()
    assert "Table 5-1" in capsys.readouterr().out
    assert json.loads((tmp_path / "g.json").read_text())["samples"] == SAMPLES
    names = ["fig5_2_cwh_apf.png", "fig5_3_cwh_apf_cost.png", "fig5_4_saa_apf.png", "fig6_3_cwh_aapf.png",
             "fig6_4_cwh_aapf_cost.png", "fig6_5_cwh_aapf_theta.png", "fig6_6_saa_aapf.png",
             "fig6_7_saa_aapf_theta.png", "fig8_1_initial_conditions.png", "fig8_2_histograms.png",
             "fig_period_effect.png"]
    assert sorted(audit.names) == sorted(names)
    record = json.loads((tmp_path / "plots" / ".apogen-record.json").read_text())["files"]
    for n in names:
        p = tmp_path / "plots" / n
        assert p.is_file() and p.stat().st_size > 10000, n
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert record[n] == hashlib.sha256(p.read_bytes()).hexdigest(), n
