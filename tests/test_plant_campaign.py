"""Dispersed campaigns in the plant (``apogen campaign``): the dispersions, the sample loop against
``apogen.harness.sim.runner.run``, the results file (resume, half-written lines), reproducibility
across engines, the bad-input lines; slow: a real Dask LocalCluster, a worker killed, SIGKILL and
resume of the command."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace

import numpy as np
import pytest

from apogen import cli
from apogen.config import CampaignConfig, ConfigError, campaigns_from_dict, from_dict
from apogen.harness.campaign import dispersions as D
from apogen.harness.campaign import plant_campaign as PC
from apogen.harness.campaign.runner import OBSTACLES_14
from apogen.harness.sim.actuators import L1, ThrusterConfig
from apogen.harness.sim.scenarios import SCENARIOS

FA = SCENARIOS["final_approach"]
#: short ideal-actuator samples with every dispersion on (the plant is slow; see the module doc)
QUICK = CampaignConfig(r0_std=(1.0, 1.0, 1.0), v0_std=(0.01, 0.01, 0.01), mass_std=5.0, inertia_std=0.05,
                       thruster_misalignment_std=0.01, thruster_scale_std=0.05, failed_jet="random",
                       wheel_friction_std=0.2, nav_pos_noise_std=(0.05,) * 3, nav_pos_bias_std=(0.1,) * 3,
                       nav_vel_noise_std=(1e-3,) * 3, nav_att_bias_std=(0.01,) * 3, t_end=1.0, ideal=True)
#: rows compared between engines: everything but where and how long
SAME = [c for c in PC.COLUMNS if c not in ("wall_s", "worker")]


def _toml(tmp_path, body: str):
    p = tmp_path / "c.toml"
    p.write_text(body)
    return p


# -- configuration -----------------------------------------------------------------------------------
def test_campaign_table_parses_and_rejects_unknown_keys():
    t = campaigns_from_dict({"campaign": {"fa": {"r0_std": [1, 2, 3], "failed_jet": 4, "dt": 0.2}}})
    assert t["fa"].r0_std == (1.0, 2.0, 3.0) and t["fa"].failed_jet == 4 and t["fa"].dt == 0.2
    with pytest.raises(ConfigError, match=r"campaign\.fa\.r0_sdt: unknown key"):
        from_dict({"campaign": {"fa": {"r0_sdt": 1.0}}})
    with pytest.raises(ConfigError, match=r"campaign\.fa\.failed_jet"):
        campaigns_from_dict({"campaign": {"fa": {"failed_jet": 7}}})
    with pytest.raises(ConfigError, match=r"campaign\.fa\.mass_std: must be >= 0"):
        campaigns_from_dict({"campaign": {"fa": {"mass_std": -1}}})


# -- dispersions --------------------------------------------------------------------------------------
def test_draws_have_the_stated_spreads_and_depend_only_on_seed_and_id():
    cc = CampaignConfig(r0_std=(1.0, 2.0, 3.0), mass_std=5.0, thruster_scale_std=0.1)
    ds = [D.draw(cc, 7, i) for i in range(3000)]
    r0 = np.array([d.dr0 for d in ds])
    # the sample std of 3000 normals is within 5 % of sigma with probability > 0.99
    np.testing.assert_allclose(r0.std(axis=0, ddof=1), [1.0, 2.0, 3.0], rtol=0.05)
    assert abs(np.std([d.mass for d in ds], ddof=1) - 5.0) < 0.25
    assert D.draw(cc, 7, 1234) == ds[1234]  # no dependence on what else was drawn
    assert D.draw(cc, 8, 5) != ds[5]
    # the section 8.1 reading: 250 <= |r0| <= 1000 m, 50 m clear of the 14 obstacles
    s81 = [D.draw(CampaignConfig(initial="section_8_1"), 1, i) for i in range(200)]
    rr = np.array([d.dr0 for d in s81])
    assert np.all((np.linalg.norm(rr, axis=1) >= 250) & (np.linalg.norm(rr, axis=1) <= 1000))
    assert np.min(np.linalg.norm(rr[:, None, :] - OBSTACLES_14[None], axis=2)) >= 50
    assert np.std(np.array([d.dv0 for d in s81])) == pytest.approx(1.0, rel=0.15)


def test_failed_and_tilted_jets_push_where_the_physics_says():
    # jet 1 (+x) failed off: a +x command gives nothing; -x still works through jet 2
    d = D.draw(CampaignConfig(failed_jet=1), 1, 0)
    bank = D.DispersedThrusterBank(ThrusterConfig(), D.jet_matrix(d), ideal=True)
    bank.command(0.0, [10.0, 0.0, 0.0])
    np.testing.assert_array_equal(bank.force(np.zeros(6), 0.0), np.zeros(3))
    bank.command(1.0, [-10.0, 0.0, 0.0])
    np.testing.assert_allclose(bank.force(np.zeros(6), 1.0), [-10.0, 0.0, 0.0], atol=1e-15)
    # a tilt of 0.1 rad about z of jet 1 turns its force by 0.1 rad in the x-y plane
    tilt = [[0.0, 0.0, 0.1]] + [[0.0, 0.0, 0.0]] * 5
    d2 = replace(d, jet_tilt=tuple(map(tuple, tilt)), jet_scale=(1.0,) * 6, failed_jet=0)
    M = D.jet_matrix(d2)
    np.testing.assert_allclose(M[:, 0], [math.cos(0.1), math.sin(0.1), 0.0], atol=1e-15)
    np.testing.assert_array_equal(M[:, 1:], L1[:, 1:])
    # modelled bank: the lag state maps through the true matrix
    b2 = D.DispersedThrusterBank(ThrusterConfig(), M)
    np.testing.assert_allclose(b2.force(np.array([2.0, 0, 0, 0, 0, 0])), 2.0 * M[:, 0])


def test_friction_wheels_scale_each_wheel():
    from apogen.harness.sim.actuators import ReactionWheels, WheelConfig

    w, w_ff = D.friction_wheels(WheelConfig(), (0.0, 1.0, 2.0), ideal=False)
    Om = np.array([100.0, 100.0, 100.0])
    ref = ReactionWheels(WheelConfig()).friction(Om)
    np.testing.assert_allclose(w.friction(Om), [0.0, ref[1], 2 * ref[2]])
    assert w_ff.config.gyro_feedforward is False


def test_inertia_dispersion_stays_a_rigid_body():
    """The second moments of mass M = tr(J)/2 I - J scale by 1 + e: every principal moment stays
    positive and at most the sum of the other two."""
    J = np.array(D.dispersed_inertia(FA.inertia, (-0.5, 0.3, 0.1)))
    m = np.linalg.eigvalsh(J)
    assert m[0] > 0 and m[2] <= m[0] + m[1]
    M, M0 = (0.5 * np.trace(X) * np.eye(3) - X for X in (J, np.array(FA.inertia)))
    np.testing.assert_allclose(np.diag(M), np.diag(M0) * [0.5, 1.3, 1.1])


# -- one sample ---------------------------------------------------------------------------------------
@pytest.mark.slow
def test_undispersed_sample_is_the_reference_run(lib):
    """With no dispersion the campaign's copy of the loop flies exactly what runner.run flies.
    (``lib``: the session's cffi build of generated/, which the plant runs load.)"""
    from apogen.harness.sim.runner import run

    for ideal, t_end in ((True, 2.0), (False, 0.5)):
        cc = CampaignConfig(t_end=t_end, ideal=ideal)
        out = PC.fly(FA, cc, D.draw(cc, 1, 0), D.streams(1, 0)[1])
        ref = run(FA, progress=False, ideal=ideal, t_end=t_end)
        assert out["status"] == "ok"
        assert out["final_range_m"] == ref.final_range
        assert out["effort_mps"] == ref.effort
        assert out["closest_approach_m"] == float(np.linalg.norm(ref.r, axis=1).min())


def test_navigation_bias_is_seen_by_the_guidance_only(lib):
    """A position bias b: the LQ command is -m K [r + b; v] (checked on the first command), while the
    recorded range is the truth's."""
    from apogen.harness.build.laws import library

    b = np.array([0.5, -0.3, 0.2])
    cc = CampaignConfig(t_end=0.1, ideal=True)
    d = replace(D.draw(cc, 1, 0), nav_pos_bias=tuple(b))
    seen = {}

    def plant_factory(sc, ideal, cfg):
        from apogen.harness.sim.plant_model import Plant

        p = Plant(sc, ideal=ideal, cfg=cfg)
        orig = p.command_force_lvlh

        def cmd(F):
            seen.setdefault("F", np.array(F))
            seen.setdefault("rv", np.concatenate(p.rel()))
            return orig(F)

        p.command_force_lvlh = cmd
        return p

    PC.fly(FA, cc, d, D.streams(1, 0)[1], plant=plant_factory)
    st, _, K = library().functions["lq_final_approach_gain"](FA.tf)
    expect = -FA.mass * (np.asarray(K) @ (seen["rv"] + np.r_[b, 0, 0, 0]))
    np.testing.assert_allclose(seen["F"], expect, rtol=1e-12)


def test_sample_over_its_wall_budget_is_recorded_not_hung(lib):
    cc = CampaignConfig(t_end=50.0, wall_budget=0.2)
    t0 = time.perf_counter()
    out = PC.fly(FA, cc, D.draw(cc, 1, 0), D.streams(1, 0)[1])
    assert out["status"] == "over budget" and "wall budget" in out["message"]
    assert time.perf_counter() - t0 < 1.5
    assert math.isnan(out["final_range_m"])


# -- the results file -----------------------------------------------------------------------------------
def test_results_file_drops_half_line_and_duplicates(tmp_path):
    from apogen.output import OwnedFolder

    with OwnedFolder(tmp_path / "c") as folder:
        rf = PC.ResultsFile(folder.path("samples.csv"), folder)
        row = {c: None for c in PC.COLUMNS}
        row.update(status="ok", success=True, final_range_m=1.5, failed_jet=0, message='a, "quoted" one')
        rf.start()
        for i in (0, 1, 1, 2):
            rf.append(dict(row, sample_id=i, final_range_m=1.5 + i))
    with open(rf.path, "a") as f:
        f.write("3,ok,1,2.")  # killed mid-line
    with OwnedFolder(tmp_path / "c") as folder:
        assert folder.owned("samples.csv")  # apogen's bytes, then a half-written line
        rows = PC.ResultsFile(rf.path, folder).read(repair=True)
    assert sorted(rows) == [0, 1, 2] and rows[1]["final_range_m"] == 2.5
    assert rows[0]["message"] == 'a, "quoted" one'
    assert rf.path.read_bytes().endswith(b"\n")  # the tail is cut before anything is appended


# -- campaigns ------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_campaign_is_reproducible_across_workers_and_resume(tmp_path, lib):
    s1 = PC.campaign("final_approach", 4, tmp_path / "a", seed=3, cc=QUICK, progress=False)
    PC.campaign("final_approach", 4, tmp_path / "b", seed=3, cc=QUICK, workers=2, progress=False,
                figures_too=False)
    a = PC.ResultsFile(tmp_path / "a" / "samples.csv").read()
    b = PC.ResultsFile(tmp_path / "b" / "samples.csv").read()
    assert sorted(a) == sorted(b) == [0, 1, 2, 3]
    for i in a:
        assert {c: a[i][c] for c in SAME} == {c: b[i][c] for c in SAME}
    assert len({a[i]["final_range_m"] for i in a}) == 4  # dispersed: four different runs
    # extending the campaign flies only the new ids, and they equal a fresh campaign's
    PC.campaign("final_approach", 6, tmp_path / "a", seed=3, cc=QUICK, resume=True, progress=False)
    c = PC.campaign("final_approach", 6, tmp_path / "c", seed=3, cc=QUICK, progress=False, figures_too=False)
    a6 = PC.ResultsFile(tmp_path / "a" / "samples.csv").read()
    c6 = PC.ResultsFile(tmp_path / "c" / "samples.csv").read()
    for i in range(6):
        assert {k: a6[i][k] for k in SAME} == {k: c6[i][k] for k in SAME}
    lines = (tmp_path / "a" / "samples.csv").read_text().splitlines()
    assert len(lines) == 1 + 6
    summ = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summ["completed"] == 6 and summ["sample_ids"] == list(range(6)) and c["completed"] == 6
    fr = sorted(a6[i]["final_range_m"] for i in range(6))
    assert summ["final_range_m"]["median"] == pytest.approx(float(np.median(fr)), rel=1e-12)
    assert summ["success_rate"] == sum(a6[i]["final_range_m"] <= FA.settle_radius for i in range(6)) / 6
    for name in ("histograms.png", "final_range_vs_dispersion.png", "closest_approach.png"):
        assert (tmp_path / "a" / name).stat().st_size > 10_000
    assert s1["completed"] == 4


def test_cli_bad_input_is_one_line(tmp_path, capsys, lib):
    def err(*argv):
        rc = cli.main(list(argv))
        e = capsys.readouterr().err.strip().splitlines()
        return rc, e

    rc, e = err("campaign", "nope", "--samples", "2", "--out", str(tmp_path / "x"))
    assert rc == 2 and e == ["apogen: unknown scenario 'nope'; one of apf, aapf, apf_obstacle, aapf_obstacle, "
                             "apf_margin, aapf_margin, apf_obstacle_margin, aapf_obstacle_margin, planner, "
                             "planner_obstacle, planner_obstacle_on_path, final_approach"]
    bad = _toml(tmp_path, "[campaign.final_approach]\nr0_sdt = 1.0\n")
    rc, e = err("campaign", "final_approach", "--samples", "2", "--out", str(tmp_path / "x"), "--config", str(bad))
    assert rc == 2 and len(e) == 1 and "campaign.final_approach.r0_sdt: unknown key" in e[0]
    rc, e = err("campaign", "final_approach", "--samples", "2", "--out", str(tmp_path / "x"),
                "--scheduler", "tcp://127.0.0.1:1")
    assert rc == 2 and len(e) == 1 and e[0].startswith("apogen: cannot reach the scheduler 'tcp://127.0.0.1:1'")
    assert not (tmp_path / "x").exists()  # nothing written
    # an existing campaign folder without --resume, and a resume with other dispersions
    good = _toml(tmp_path, "[campaign.final_approach]\nt_end = 0.2\nideal = true\n")
    assert cli.main(["campaign", "final_approach", "--samples", "1", "--out", str(tmp_path / "y"),
                     "--config", str(good), "--quiet"]) == 0
    capsys.readouterr()
    rc, e = err("campaign", "final_approach", "--samples", "1", "--out", str(tmp_path / "y"), "--config", str(good))
    assert rc == 2 and len(e) == 1 and "add --resume" in e[0]
    rc, e = err("campaign", "final_approach", "--samples", "1", "--out", str(tmp_path / "y"), "--resume")
    assert rc == 2 and len(e) == 1 and "holds another campaign" in e[0]


# -- slow: Dask and SIGKILL ------------------------------------------------------------------------------
@pytest.fixture
def local_cluster(lib):
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=40)
    client = distributed.Client(cluster)
    yield client
    client.close()
    cluster.close()


@pytest.mark.slow
def test_dask_local_cluster_campaign_matches_serial(tmp_path, local_cluster):
    PC.campaign("final_approach", 4, tmp_path / "s", seed=5, cc=QUICK, progress=False, figures_too=False)
    PC.campaign("final_approach", 4, tmp_path / "d", seed=5, cc=QUICK, progress=False, client=local_cluster,
                figures_too=False)
    s = PC.ResultsFile(tmp_path / "s" / "samples.csv").read()
    d = PC.ResultsFile(tmp_path / "d" / "samples.csv").read()
    assert sorted(d) == [0, 1, 2, 3]
    for i in s:
        assert {c: s[i][c] for c in SAME} == {c: d[i][c] for c in SAME}
    assert len({d[i]["worker"] for i in d}) == 2  # both workers flew samples
    assert os.getpid() not in {int(d[i]["worker"].rsplit(":", 1)[1]) for i in d}


@pytest.mark.slow
def test_dask_worker_killed_mid_campaign_loses_no_sample(tmp_path, local_cluster):
    cc = replace(QUICK, ideal=False, t_end=2.0)  # ~1 s a sample: the kill lands mid-task
    client = local_cluster
    pids = client.run(os.getpid)  # {worker address: pid}
    killed = []
    orig = PC.ResultsFile.append

    def append(results, row):
        orig(results, row)
        if not killed:  # after the first result: SIGKILL the other worker, busy with a sample
            addr = next(a for a, pid in pids.items() if not row["worker"].endswith(f":{pid}"))
            busy = client.processing()[addr]
            os.kill(pids[addr], signal.SIGKILL)
            killed.append(busy)

    PC.ResultsFile.append = append
    try:
        PC.campaign("final_approach", 6, tmp_path / "k", seed=9, cc=cc, progress=False, client=client,
                    figures_too=False)
    finally:
        PC.ResultsFile.append = orig
    assert killed and killed[0]  # the killed worker had samples in hand
    lines = (tmp_path / "k" / "samples.csv").read_text().splitlines()[1:]
    ids = [int(x.split(",", 1)[0]) for x in lines]
    assert sorted(ids) == list(range(6))  # every sample once
    rows = PC.ResultsFile(tmp_path / "k" / "samples.csv").read()
    ref = PC.SampleTask(replace(FA), cc, 9)(3)
    assert rows[3]["final_range_m"] == ref["final_range_m"]
    assert all(rows[i]["status"] == "ok" for i in rows)


@pytest.mark.slow
def test_sigkill_then_resume_gives_every_sample_once(tmp_path, lib):
    cfg = _toml(tmp_path, "[campaign.final_approach]\nt_end = 2.0\nr0_std = 0.5\nmass_std = 2.0\n")
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "apogen", "campaign", "final_approach", "--samples", "8", "--seed", "4",
            "--out", str(out), "--config", str(cfg)]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    csv_path = out / "samples.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 1 + 3:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = len(csv_path.read_text().splitlines()) - 1
    assert 3 <= before < 8
    with open(csv_path, "a") as f:
        f.write("7,ok,1,0.12")  # as if the kill had landed mid-line
    rc = subprocess.run(argv + ["--resume", "--quiet"], capture_output=True, text=True, timeout=300)
    assert rc.returncode == 0, rc.stderr
    lines = csv_path.read_text().splitlines()[1:]
    ids = [int(x.split(",", 1)[0]) for x in lines]
    assert sorted(ids) == list(range(8))
    summ = json.loads((out / "summary.json").read_text())
    assert summ["completed"] == 8 and summ["sample_ids"] == list(range(8))
    rows = PC.ResultsFile(csv_path).read()
    cc = PC.CampaignConfig(t_end=2.0, r0_std=(0.5,) * 3, mass_std=2.0)
    for i in (0, 7):  # one flown before the kill, one after the resume (the command flies the fast plant)
        assert rows[i]["final_range_m"] == PC.SampleTask(FA, cc, 4, plant="fast")(i)["final_range_m"]


@pytest.mark.slow
def test_dispersed_sample_flown_by_both_plants_agrees(lib):
    """Every actuator and body dispersion at once (mass, inertia, tilted and scaled jets, a failed
    jet, per-wheel friction, navigation noise and bias): the fast plant flies the same sample as the
    reference plant, whose actuator objects the campaign replaces. Over these 10 s the two agree to
    3e-9 m in final range; ignoring the per-wheel friction and the hold's nominal inertia alone moves
    the fast plant's by 2e-7 m, so the bound is 3e-8 m."""
    cc = replace(QUICK, failed_jet=3, t_end=10.0, ideal=False)
    d = D.draw(cc, 7, 2)
    assert d.failed_jet == 3 and any(s != 1.0 for s in d.friction_scale)
    ref = PC.fly(FA, cc, d, D.streams(7, 2)[1], plant="reference")
    fast = PC.fly(FA, cc, d, D.streams(7, 2)[1], plant="fast")
    assert ref["status"] == fast["status"] == "ok", (ref["message"], fast["message"])
    assert abs(fast["final_range_m"] - ref["final_range_m"]) <= 3e-8, (fast["final_range_m"], ref["final_range_m"])
    assert abs(fast["effort_mps"] - ref["effort_mps"]) <= 1e-5 * ref["effort_mps"]
