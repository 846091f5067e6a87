"""``apogen simulate`` and ``apogen campaign`` as a user meets them: they fly the project's
configuration (apogen.toml or --config) and name it in their outputs; their output folders hold
the user's files safe (claimed before any work, recorded, hash-checked, umask modes, one run at a
time, nothing left by a refusal); settings they cannot fly are refused up front with the range;
a campaign without dispersion says so; ``apogen init`` writes the documented campaign tables."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import stat
import subprocess
import sys
import time

import numpy as np
import pytest

from apogen import cli, project
from apogen.config import DEFAULT_GUIDANCE, CampaignConfig, Config, campaign_config
from apogen.harness.campaign import plant_campaign as PC
from apogen.harness.sim import scenarios as S

#: the dispersion set of docs/campaigns.md ("What the first campaigns show"): 1 m and 1 cm/s on the
#: initial state, 5 kg, 5 % inertia, 10 mrad jet tilt, 3 % jet scale, 20 % wheel friction, 2 cm
#: navigation noise and 5 cm bias on position, 1 mm/s velocity noise, 5 mrad attitude bias
DOCUMENTED = CampaignConfig(r0_std=(1.0,) * 3, v0_std=(0.01,) * 3, mass_std=5.0, inertia_std=0.05,
                            thruster_misalignment_std=0.01, thruster_scale_std=0.03, wheel_friction_std=0.2,
                            nav_pos_noise_std=(0.02,) * 3, nav_pos_bias_std=(0.05,) * 3,
                            nav_vel_noise_std=(0.001,) * 3, nav_att_bias_std=(0.005,) * 3)
#: a campaign table whose samples are cheap (final_approach, 0.2 s, ideal actuators)
TINY = "[campaign.final_approach]\nt_end = 0.2\nideal = true\n"
#: the obstacle potential and k of Table 8-8, which apf_obstacle's own generation uses: a project
#: that sets them explicitly flies that same cached generation
T88 = "[guidance.cwh]\nk = 0.004\npsi = 2.5e6\nsigma = 2.5e3\n"


def _err(capsys, argv, cwd=None, monkeypatch=None):
    """(exit status, stderr lines, stdout) of the command line run in this process."""
    if cwd is not None:
        monkeypatch.chdir(cwd)
    rc = cli.main(list(argv))
    out, err = capsys.readouterr()
    return rc, err.strip().splitlines(), out


def _tree(folder):
    """{name: bytes} of every file under a folder."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# -- apogen init's campaign tables -------------------------------------------------------------------
def test_init_writes_a_commented_documented_campaign_table_per_scenario(tmp_path):
    path = project.init(tmp_path)
    text = path.read_text()
    assert project.load(path).config == Config() and campaign_config(path, "apf") == CampaignConfig()
    lines = text.splitlines()
    names = [ln[len("# [campaign."):-1] for ln in lines if ln.startswith("# [campaign.")]
    assert names == list(S.SCENARIOS)
    for name in names:
        i = lines.index(f"# [campaign.{name}]")
        j = next((k for k in range(i, len(lines)) if not lines[k].startswith("# ")), len(lines))
        opened = lines[:i] + [ln[2:] for ln in lines[i:j]] + lines[j:]
        p = tmp_path / f"{name}.toml"
        p.write_text("\n".join(opened) + "\n")
        project.load(p)  # the whole file still validates
        cc = campaign_config(p, name)
        assert cc == DOCUMENTED, name
        assert cc.dispersed
        from apogen.harness.campaign.dispersions import check_spreads

        check_spreads(cc, S.SCENARIOS[name].mass)
        assert all(campaign_config(p, other) == CampaignConfig() for other in names if other != name)


# -- the project's configuration is flown and named ----------------------------------------------------
def test_a_key_the_project_sets_wins_over_the_scenarios_table(tmp_path, monkeypatch):
    """apf_obstacle's own k is Table 8-8's 0.004; a project's k = 0.02 replaces it, and the
    generation the scenario flies is made with it (the other keys stay the scenario's), while a
    project that sets nothing flies the scenario's values."""
    (tmp_path / "apogen.toml").write_text("[guidance.cwh]\nk = 0.02\nsubsteps = 8\n")
    sc = S.with_project(S.SCENARIOS["apf_obstacle"], project.load(cwd=tmp_path))
    info = S.flown(sc)
    g = info["guidance"]
    assert info["path"] == str(tmp_path / "apogen.toml")
    assert info["sha256"] == hashlib.sha256((tmp_path / "apogen.toml").read_bytes()).hexdigest()
    assert g["parameters"]["k"] == 0.02 and g["parameters"]["substeps"] == 8
    assert g["parameters"]["psi"] == 2.5e6 and g["parameters"]["bound"] == S.BOUND_82
    assert g["from_configuration"] == ["k", "substeps"] and g["overridden"] == {"k": 0.004}
    assert "k = 0.02 (configuration, over the scenario's 0.004)" in S.describe(info)
    made = []

    def cached_generation(cfg, only, progress=None):
        made.append((cfg, only, progress))
        return tmp_path / "gen"

    import io

    import apogen
    from apogen.progress import Progress

    monkeypatch.setattr(apogen, "cached_generation", cached_generation)
    log = io.StringIO()
    pr = Progress(stream=log, tty=False)
    assert S.guidance_dir(sc, progress=pr) == str(tmp_path / "gen")
    ((cfg, only, passed),) = made
    assert only == ["guid_cwh"] and passed is pr  # the generation reports its progress there
    # one line says what is generated and why, before the generation starts
    assert "apf_obstacle: flies guid_cwh generated with [guidance.cwh] k = 0.02 (configuration" in log.getvalue()
    assert cfg.guidance["cwh"] == dataclasses.replace(DEFAULT_GUIDANCE["cwh"], k=0.02, substeps=8, psi=2.5e6,
                                                      sigma=2.5e3, bound=S.BOUND_82)
    plain = S.flown(S.with_project(S.SCENARIOS["apf_obstacle"], None))
    assert plain["path"] is None and plain["source"] == "built-in defaults"
    assert plain["guidance"]["parameters"]["k"] == 0.004 and plain["guidance"]["from_configuration"] == []


def test_simulate_reads_apogen_toml_and_a_config_that_cannot_fly_is_one_line(tmp_path, monkeypatch, capsys):
    """A project without [lq.final_approach] cannot fly the final approach; one without obstacle
    slots cannot fly the obstacle scenarios: refused before any work, naming the key."""
    (tmp_path / "apogen.toml").write_text(
        '[lq.other]\nn = 0.001\nq = [1, 1, 1, 1, 1, 1]\nr = [1, 1, 1]\nsf = [1, 1, 1, 1, 1, 1]\ntf = 10\n'
        "[guidance.cwh]\nn_obstacles = 0\n")
    rc, e, _ = _err(capsys, ["simulate", "final_approach", "--out", "o"], tmp_path, monkeypatch)
    assert rc == 2 and len(e) == 1 and e[0].startswith("apogen: configuration error: lq.final_approach: missing")
    rc, e, _ = _err(capsys, ["simulate", "apf_obstacle", "--out", "o"])
    assert rc == 2 and len(e) == 1 and "guidance.cwh.n_obstacles" in e[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["apogen.toml"]


@pytest.mark.slow  # the default tier's budget: a longer flight, report or build
@pytest.mark.xdist_group("gen-apf-obstacle")
def test_k_in_apogen_toml_changes_the_apf_flight(tmp_path, monkeypatch, capsys):
    """[guidance.cwh] k = 0.004 (with Table 8-8's potential) in apogen.toml: the first impulse of the
    apf run is the NumPy reference law's with k = 0.004 at the plant's initial state, not the one
    with the default k = 0.002; the JSON and the printed summary name the file, its digest and
    the values. The generation is apf_obstacle's (the same values), shared with
    test_plant_sim.py::test_scenario_guidance_is_generated_once_into_the_cache."""
    from apogen.harness.check.guidance_ref import NumpyLaw
    from apogen.harness.sim.runner import FAR

    toml = tmp_path / "apogen.toml"
    toml.write_text(T88)
    rc, e, out = _err(capsys, ["simulate", "apf", "--t-end", "2", "--ideal", "--undisturbed", "--out", "o",
                               "--json", "s.json", "--quiet"], tmp_path, monkeypatch)
    assert rc == 0, e
    data = np.load(tmp_path / "o" / "apf.npz")
    dv0 = data["thrust_cmd"][0] / S.SCENARIOS["apf"].mass
    r0, v0 = data["r"][0], data["v"][0]

    def reference(k):
        g = dataclasses.replace(DEFAULT_GUIDANCE["cwh"], k=k, psi=2.5e6, sigma=2.5e3, bound=S.BOUND_82)
        law = NumpyLaw("cwh", "apf", g)
        assert law.init() == 0
        obs = np.full((g.n_obstacles, 3), FAR)
        st, dv, _ = law.step(1.0, r0, v0, np.zeros(3), np.zeros(3), obs, np.zeros_like(obs), np.eye(3))
        assert st == 0
        return dv

    np.testing.assert_allclose(dv0, reference(0.004), rtol=1e-9, atol=1e-12)
    assert np.linalg.norm(dv0 - reference(0.002)) > 1e-2 * np.linalg.norm(dv0)  # k acted
    (summary,) = json.loads((tmp_path / "s.json").read_text())
    conf = summary["configuration"]
    assert conf["path"] == str(toml) and conf["sha256"] == hashlib.sha256(toml.read_bytes()).hexdigest()
    assert conf["guidance"]["parameters"]["k"] == 0.004 and conf["guidance"]["from_configuration"] == [
        "k", "psi", "sigma"]
    assert conf["generation"]  # a cached generation, not the committed one
    assert f"configuration: {toml} (sha256 {conf['sha256'][:16]}" in out and "k = 0.004 (configuration)" in out


def _dre_gain(n, q, r, sf, tau):
    """K(tau) = R^-1 B' S of the CWH LQ problem, S integrated backward over tau from S_f
    (scipy solve_ivp of the differential Riccati equation)."""
    from scipy.integrate import solve_ivp

    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    A[3, 0], A[5, 2], A[3, 4], A[4, 3] = 3 * n * n, -n * n, 2 * n, -2 * n
    B = np.vstack([np.zeros((3, 3)), np.eye(3)])
    Q, Ri, Sf = np.diag(q), np.diag(1.0 / np.asarray(r)), np.diag(sf)

    def rhs(s, y):  # s = time to go
        S_ = y.reshape(6, 6)
        return (A.T @ S_ + S_ @ A - S_ @ B @ Ri @ B.T @ S_ + Q).ravel()

    sol = solve_ivp(rhs, (0.0, tau), Sf.ravel(), method="DOP853", rtol=1e-12, atol=1e-14)
    return Ri @ B.T @ sol.y[:, -1].reshape(6, 6)


@pytest.mark.slow
def test_lq_final_approach_table_of_the_config_is_flown(tmp_path, monkeypatch, capsys):
    """--config with [lq.final_approach] r = 10 I and tf = 30 s: the first command of the final
    approach is -m K(30) x0 with the gain of those weights (an independent Riccati integration),
    and not the default gain."""
    n, q, sf = 0.0010842623, [0.1] * 6, [0.1] * 6
    cfg = tmp_path / "fa.toml"
    cfg.write_text(f"[lq.final_approach]\nn = {n}\nq = {q}\nr = [10.0, 10.0, 10.0]\nsf = {sf}\ntf = 30.0\n")
    rc, e, out = _err(capsys, ["simulate", "final_approach", "--t-end", "0.2", "--ideal", "--undisturbed",
                               "--config", str(cfg), "--out", "o", "--quiet"], tmp_path, monkeypatch)
    assert rc == 0, e
    data = np.load(tmp_path / "o" / "final_approach.npz")
    x0 = np.concatenate([data["r"][0], data["v"][0]])
    m = S.SCENARIOS["final_approach"].mass
    np.testing.assert_allclose(data["thrust_cmd"][0], -m * _dre_gain(n, q, [10.0] * 3, sf, 30.0) @ x0, rtol=1e-7)
    default = -m * _dre_gain(n, q, [100.0] * 3, sf, 50.0) @ x0
    assert np.linalg.norm(data["thrust_cmd"][0] - default) > 0.1 * np.linalg.norm(default)
    assert "[lq.final_approach] r = [10.0, 10.0, 10.0] (configuration), tf = 30 (configuration)" in out


# -- settings refused up front ---------------------------------------------------------------------------
@pytest.mark.parametrize("argv,words", [
    (["--dt", "1e6", "--t-end", "20"], ["--dt", "exceeds the end time 20 s", "at most 20 s"]),
    (["--t-end", "1e12"], ["--t-end", "1e+12 control periods", "at most 1,000,000"]),
    (["--dt", "1e-5"], ["--dt", "1e+08 control periods", "at most 1,000,000", "at most 10 s"]),
    (["--json", "."], ["--json .", "is a folder"]),
    (["--json", "nowhere/s.json"], ["--json nowhere/s.json", "does not exist"]),
    (["--out", "/proc/apogen-out"], ["/proc/apogen-out", "not writable"]),
])
def test_simulate_refuses_before_any_work(argv, words, tmp_path, monkeypatch, capsys):
    """No generation (apf needs one: its bound), no flight, no folder: one line and exit 2."""
    t0 = time.perf_counter()
    rc, e, out = _err(capsys, ["simulate", "apf", *argv], tmp_path, monkeypatch)
    assert rc == 2 and len(e) == 1 and e[0].startswith("apogen: "), e
    for w in words:
        assert w in e[0], e
    assert out == "" and list(tmp_path.iterdir()) == [] and time.perf_counter() - t0 < 5.0


def test_campaign_settings_and_folder_are_refused_before_any_work(tmp_path, monkeypatch, capsys):
    """A [campaign.NAME] period above its end time or too many periods, and a folder that cannot be
    written: one line before any sample, nothing left."""
    for body, out, words in (("dt = 5.0\nt_end = 2.0\n", "o", ["campaign.final_approach.dt", "at most 2 s"]),
                             ("t_end = 1e9\n", "o", ["campaign.final_approach.t_end", "at most 1,000,000"]),
                             ("t_end = 0.2\n", "/proc/apogen-out", ["/proc/apogen-out", "not writable"])):
        (tmp_path / "apogen.toml").write_text(f"[campaign.final_approach]\n{body}")
        rc, e, _ = _err(capsys, ["campaign", "final_approach", "--samples", "1", "--out", out], tmp_path,
                        monkeypatch)
        assert rc == 2 and len(e) == 1 and all(w in e[0] for w in words), e
        assert sorted(p.name for p in tmp_path.iterdir()) == ["apogen.toml"]


# -- the output folders -------------------------------------------------------------------------------------
def test_campaign_leaves_the_users_files_alone(tmp_path, monkeypatch, capsys):
    """The user's histograms.png and summary.json in --out: refused, one line, exit 2, before any
    sample; the folder is byte-identical after (no campaign.json, no samples.csv). A user's own
    samples.csv likewise."""
    out = tmp_path / "results"
    out.mkdir()
    (out / "histograms.png").write_bytes(b"my own figure\n")
    (out / "summary.json").write_text('{"mine": true}\n')
    (tmp_path / "apogen.toml").write_text(TINY)
    before = _tree(out)
    rc, e, _ = _err(capsys, ["campaign", "final_approach", "--samples", "1", "--out", str(out)], tmp_path,
                    monkeypatch)
    assert rc == 2 and len(e) == 1 and "was not written by apogen" in e[0], e
    assert _tree(out) == before
    (out / "samples.csv").write_text("id,value\n1,2\n")
    for p in ("histograms.png", "summary.json"):
        (out / p).unlink()
    before = _tree(out)
    rc, e, _ = _err(capsys, ["campaign", "final_approach", "--samples", "1", "--out", str(out)])
    assert rc == 2 and len(e) == 1 and "samples.csv exists and was not written by apogen" in e[0], e
    assert _tree(out) == before


def test_campaign_files_follow_the_umask_resume_only_over_its_own_files(tmp_path, monkeypatch, capsys, lib):
    (tmp_path / "apogen.toml").write_text(TINY)
    old = os.umask(0o022)
    try:
        rc, e, _ = _err(capsys, ["campaign", "final_approach", "--samples", "1", "--out", "a", "--quiet"],
                        tmp_path, monkeypatch)
    finally:
        os.umask(old)
    assert rc == 0, e
    files = [p for p in (tmp_path / "a").iterdir()]
    assert {p.name for p in files} >= {"campaign.json", "samples.csv", "summary.json", *PC.FIGURES}
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o644 for p in files), [
        (p.name, oct(p.stat().st_mode)) for p in files]
    # the same campaign.json and samples.csv copied by hand into another folder are not apogen's there
    (tmp_path / "b").mkdir()
    for name in ("campaign.json", "samples.csv"):
        (tmp_path / "b" / name).write_bytes((tmp_path / "a" / name).read_bytes())
    before = _tree(tmp_path / "b")
    rc, e, _ = _err(capsys, ["campaign", "final_approach", "--samples", "2", "--out", "b", "--resume"])
    assert rc == 2 and len(e) == 1 and "campaign.json exists and was not written by apogen" in e[0], e
    assert _tree(tmp_path / "b") == before
    # in its own folder the resume flies only the missing sample
    rc, e, _ = _err(capsys, ["campaign", "final_approach", "--samples", "2", "--out", "a", "--resume", "--quiet"])
    assert rc == 0, e
    assert sorted(PC.ResultsFile(tmp_path / "a" / "samples.csv").read()) == [0, 1]


def test_a_second_campaign_on_one_folder_stops_with_one_line(tmp_path):
    """While a campaign holds --out (its lock), a second command on it (another process) stops at
    once with one line, and the folder is unchanged."""
    from apogen.output import OwnedFolder

    (tmp_path / "apogen.toml").write_text(TINY)
    out = tmp_path / "out"
    with OwnedFolder(out, what="campaign"):
        before = _tree(out)
        res = subprocess.run([sys.executable, "-m", "apogen", "campaign", "final_approach", "--samples", "1",
                              "--out", str(out)], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    lines = [x for x in res.stderr.splitlines() if x.startswith("apogen:")]
    assert res.returncode == 2 and len(lines) == 1 and "in use by another apogen run" in lines[0], res.stderr
    assert "Traceback" not in res.stderr and _tree(out) == before


def test_simulate_leaves_the_users_files_alone_and_follows_the_umask(tmp_path, monkeypatch, capsys, lib):
    out = tmp_path / "o"
    out.mkdir()
    (out / "final_approach_states.png").write_bytes(b"mine\n")
    before = _tree(out)
    args = ["simulate", "final_approach", "--t-end", "0.2", "--ideal", "--undisturbed", "--out", "o", "--quiet"]
    rc, e, _ = _err(capsys, args, tmp_path, monkeypatch)
    assert rc == 2 and len(e) == 1 and "final_approach_states.png exists and was not written by apogen" in e[0]
    assert _tree(out) == before
    (out / "final_approach_states.png").unlink()
    old = os.umask(0o027)
    try:
        rc, e, _ = _err(capsys, args + ["--json", "s.json"])
    finally:
        os.umask(old)
    assert rc == 0, e
    assert all(stat.S_IMODE(p.stat().st_mode) == 0o640 for p in [*out.iterdir(), tmp_path / "s.json"])
    (summary,) = json.loads((tmp_path / "s.json").read_text())
    assert summary["configuration"]["path"] is None and summary["configuration"]["source"] == "built-in defaults"
    rc, e, _ = _err(capsys, args)  # a second run replaces its own files
    assert rc == 0, e


# -- a campaign without dispersion says so -------------------------------------------------------------------
def test_a_campaign_without_dispersion_says_so(tmp_path, monkeypatch, capsys, lib):
    (tmp_path / "apogen.toml").write_text(TINY)
    rc, e, out = _err(capsys, ["campaign", "final_approach", "--samples", "1", "--out", "a", "--quiet"], tmp_path,
                      monkeypatch)
    assert rc == 0
    assert len(e) == 1 and e[0].startswith("apogen: warning: this campaign has no dispersion"), e
    summ = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summ["dispersed"] is False and "no dispersion" in summ["dispersion_note"]
    assert summ["configuration"]["path"] == str(tmp_path / "apogen.toml") and "(no dispersion)" in out
    (tmp_path / "apogen.toml").write_text(TINY + "r0_std = 0.1\n")
    rc, e, _ = _err(capsys, ["campaign", "final_approach", "--samples", "1", "--out", "b", "--quiet"])
    assert rc == 0 and e == []
    assert json.loads((tmp_path / "b" / "summary.json").read_text())["dispersed"] is True
    assert not CampaignConfig().dispersed and CampaignConfig(failed_jet="random").dispersed
    assert CampaignConfig(initial="section_8_1").dispersed and CampaignConfig(nav_att_bias_std=(0, 0, 1e-3)).dispersed


def test_campaign_figures_note_no_dispersion_and_draw_no_empty_obstacle_panel():
    """The figures of a campaign without dispersion carry the note under their title; a scenario
    without an obstacle gets no obstacle panel."""
    row = {c: 0.0 for c in PC.COLUMNS}
    row.update(status="ok", success=False, failed_jet=0, mass=100.0, jet_tilt_max=0.0, settle_time_s=None)
    rows = {i: dict(row, sample_id=i, final_range_m=30.0, effort_mps=1.4, closest_approach_m=30.0) for i in range(3)}
    drawn = {}

    class Folder:
        def savefig(self, fig, name, **kw):
            fig.canvas.draw()
            drawn[name] = fig
            return name

    for obstacle in (False, True):
        drawn.clear()
        assert PC.figures(rows, Folder(), "t", obstacle=obstacle, note=PC.FIGURE_NOTE, settle_radius=1.0) == list(
            PC.FIGURES)
        for name, fig in drawn.items():
            assert PC.FIGURE_NOTE in fig._suptitle.get_text(), name
        labels = [ax.get_xlabel() for ax in drawn["closest_approach.png"].axes]
        assert labels == ["closest approach to the target (m)"] + (
            ["closest approach to the obstacle (m)"] if obstacle else [])
    drawn.clear()
    PC.figures(rows, Folder(), "t", obstacle=False)
    assert all("no dispersion" not in f._suptitle.get_text() for f in drawn.values())
