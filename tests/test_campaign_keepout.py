"""Keep-out distances along the whole flight in the plant campaigns: the least distance to the
obstacle and to the target inside the integrator's steps (both plants) against an independent
fine integration, a pass between two control instants, the keep-out margin and its counts in
samples.csv and summary.json, the keep-out settings and their one-line errors, the radius on the
figure; slow: the fast plant's Hermite minimum through the thrusters' lag transients."""
from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from apogen import cli
from apogen.config import CampaignConfig, ConfigError, campaigns_from_dict
from apogen.harness.campaign import dispersions as D
from apogen.harness.campaign import plant_campaign as PC
from apogen.harness.sim import scenarios as S
from apogen.harness.sim.environment import PlantConfig

_BASE = S.SCENARIOS["apf_obstacle"]
_RT, _VT = np.array(_BASE.target_r) * S.KM, np.array(_BASE.target_v) * S.KM
#: the chaser crosses 3.1 m from the obstacle (30 m radial of the target) at t = 5.49 s and passes
#: 33.1 m from the target at 5.40 s, between the control instants 4 s and 8 s (6.7 m and 33.6 m there)
CROSSING = S.relative_scenario(_RT, _VT, (33.0, -22.0, 0.0), (0.0, 4.0, 0.0), 8.0, dt=4.0, name="crossing",
                               obstacle=((30.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
#: stated tolerance on a least distance, m (the plants' atol on relative positions is 1e-7 m)
TOL_M = 1e-7


def _fine_minimum(f, t0, y0, t_guess, sep, half=5e-3):
    """Least |sep(y)| near t_guess of dy/dt = f(t, y) from (t0, y0): DOP853 at rtol 1e-12 to
    t_guess - half, then steps of at most 1 ms over [t_guess - half, t_guess + half]; the minimum
    of the parabola through |sep|^2 at the three integrator nodes around the least one."""
    a = solve_ivp(f, (t0, t_guess - half), y0, method="DOP853", rtol=1e-12, atol=1e-12)
    b = solve_ivp(f, (t_guess - half, t_guess + half), a.y[:, -1], method="DOP853", rtol=1e-12, atol=1e-12,
                  max_step=1e-3)
    g2 = np.array([float(sep(b.y[:, k]) @ sep(b.y[:, k])) for k in range(b.t.size)])
    m = int(np.argmin(g2))
    assert 0 < m < b.t.size - 1, "the minimum is not inside the fine window"
    c = np.polyfit(b.t[m - 1:m + 2] - b.t[m], g2[m - 1:m + 2], 2)
    return math.sqrt(np.polyval(c, -c[1] / (2 * c[0]))), b.t[m] - c[1] / (2 * c[0])


def _two_body_crossing(mu):
    """The crossing scenario under two-body gravity, integrated independently of the plant: the
    target's ECI state and the chaser's and obstacle's ECI differences from it."""
    yt = np.concatenate([_RT, _VT])
    yc = np.array(CROSSING.chaser_r + CROSSING.chaser_v) * S.KM - yt
    yo = np.array(CROSSING.obstacle_r + CROSSING.obstacle_v) * S.KM - yt

    def a(r):
        return -mu * r / np.linalg.norm(r) ** 3

    def f(t, y):
        at = a(y[0:3])
        return np.concatenate([y[3:6], at, y[9:12], a(y[0:3] + y[6:9]) - at, y[15:18], a(y[0:3] + y[12:15]) - at])

    return f, np.concatenate([yt, yc, yo])


@pytest.mark.parametrize("plant", ["reference", "fast"])
def test_pass_between_control_instants_is_measured(plant):
    """Two-body gravity, no thrust: the sample's least distances to the obstacle and the target
    equal an independent fine integration's within TOL_M, far below what the control instants see;
    the keep-out margin is the least of distance minus radius."""
    cc = CampaignConfig(undisturbed=True, ideal=True, target_keepout=35.0)
    out = PC.fly(CROSSING, cc, D.draw(cc, 1, 0), D.streams(1, 0)[1], plant=plant)
    assert out["status"] == "ok"
    f, y0 = _two_body_crossing(PlantConfig.undisturbed().mu)
    d_obs, t_obs = _fine_minimum(f, 0.0, y0, 5.49, lambda y: y[6:9] - y[12:15])
    d_tgt, t_tgt = _fine_minimum(f, 0.0, y0, 5.40, lambda y: y[6:9])
    assert 4.0 < t_obs < 8.0 and 4.0 < t_tgt < 8.0  # between two control instants
    assert abs(out["min_obstacle_distance_m"] - d_obs) < TOL_M
    assert abs(out["closest_approach_m"] - d_tgt) < TOL_M
    assert out["min_obstacle_distance_m"] < 3.2 and out["closest_approach_m"] < 33.2  # instants: 6.7 m, 33.6 m
    assert out["keepout_margin_m"] == pytest.approx(min(d_obs - PC.OBSTACLE_KEEPOUT_M, d_tgt - 35.0), abs=TOL_M)


def test_fast_plant_under_thrust_matches_a_fine_integration():
    """Ideal jets switching every 2 s: the fast plant's least obstacle distance (the quintic Hermite
    of its steps) and the reference plant's (solve_ivp's dense output) against a fine integration
    of the reference derivative around the closest point."""
    from apogen.harness.sim.fast_plant import FastPlant
    from apogen.harness.sim.plant_model import Plant

    sc = replace(CROSSING, dt=2.0)
    forces = [(-40.0, 0.0, -30.0), (-40.0, 0.0, 30.0), (-40.0, 0.0, -30.0), (-40.0, 0.0, 30.0)]
    got = {}
    for P in (Plant, FastPlant):
        p = P(sc, ideal=True)
        p.watch_distances([(p.i_c, p.i_o)])
        for k, F in enumerate(forces):
            p.command_force_lvlh(F)
            p.advance(2.0 * (k + 1))
        got[P.__name__] = float(p.min_distance[0]), float(p.min_distance_t[0])
    t_min = got["FastPlant"][1]
    assert 4.0 < t_min < 6.0
    ref = Plant(sc, ideal=True)
    for k, F in enumerate(forces[:3]):  # to t = 4 s with the third command issued
        if k:
            ref.advance(2.0 * k)
        ref.command_force_lvlh(F)
    d_fine, _ = _fine_minimum(ref.rhs, ref.t, ref.y, t_min, lambda y: y[ref.i_c:ref.i_c + 3] - y[ref.i_o:ref.i_o + 3])
    for name, (d, _) in got.items():
        assert abs(d - d_fine) < TOL_M, name


def test_summary_counts_samples_inside_a_keepout():
    """keepout_violations counts the negative margins of every status; min_keepout_margin_m is the
    least; without a keep-out there is no margin."""
    base = {c: None for c in PC.COLUMNS}
    margins = {0: ("ok", 2.0), 1: ("ok", -1.5), 2: ("error", -0.25), 3: ("over budget", 0.5), 4: ("ok", None)}
    rows = {i: dict(base, sample_id=i, status=st, success=False, failed_jet=0, keepout_margin_m=m)
            for i, (st, m) in margins.items()}
    s = PC.summary(rows, {})
    assert s["keepout_violations"] == 2 and s["min_keepout_margin_m"] == -1.5
    none = PC.summary({i: dict(r, keepout_margin_m=None) for i, r in rows.items()}, {})
    assert none["keepout_violations"] == 0 and none["min_keepout_margin_m"] is None


def test_campaign_writes_the_margin_and_its_counts(tmp_path, monkeypatch):
    """A campaign of the crossing with a 3.2 m obstacle keep-out (the setting acts in place of
    100 m) and the nominal passing at 3.13 m: every row's margin is its least obstacle distance
    minus 3.2 m, and summary.json counts the rows inside."""
    monkeypatch.setitem(S.SCENARIOS, "crossing", CROSSING)
    cc = CampaignConfig(undisturbed=True, ideal=True, obstacle_keepout=3.2, r0_std=(0.0, 0.0, 1.0))
    summ = PC.campaign("crossing", 4, tmp_path / "o", cc=cc, progress=False, figures_too=False)
    rows = PC.ResultsFile(tmp_path / "o" / "samples.csv").read()
    margins = [rows[i]["keepout_margin_m"] for i in range(4)]
    for i in range(4):
        assert margins[i] == pytest.approx(rows[i]["min_obstacle_distance_m"] - 3.2, abs=1e-12)
    on_file = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summ["keepout_radii_m"] == on_file["keepout_radii_m"] == {"obstacle": 3.2}
    assert on_file["keepout_violations"] == sum(m < 0 for m in margins)
    assert 0 < on_file["keepout_violations"] < 4  # the z offsets put some samples outside
    assert on_file["min_keepout_margin_m"] == min(margins)


def test_keepout_settings_are_range_checked_in_one_line(tmp_path, capsys):
    assert campaigns_from_dict({"campaign": {"x": {"obstacle_keepout": 50}}})["x"].obstacle_keepout == 50.0
    with pytest.raises(ConfigError, match=r"^campaign\.x\.target_keepout: must be >= 0, got -1$"):
        campaigns_from_dict({"campaign": {"x": {"target_keepout": -1}}})
    assert PC.keepouts(CROSSING, CampaignConfig()) == {"obstacle": 100.0}
    assert PC.keepouts(CROSSING, CampaignConfig(obstacle_keepout=0.0, target_keepout=5.0)) == {"target": 5.0}
    assert PC.keepouts(S.SCENARIOS["final_approach"], CampaignConfig()) == {}
    toml = tmp_path / "c.toml"
    toml.write_text("[campaign.final_approach]\nobstacle_keepout = 20.0\n")
    rc = cli.main(["campaign", "final_approach", "--samples", "1", "--out", str(tmp_path / "x"),
                   "--config", str(toml)])
    assert rc == 2 and capsys.readouterr().err.strip().splitlines() == [
        "apogen: configuration error: campaign.final_approach.obstacle_keepout: final_approach has no obstacle"]
    assert not (tmp_path / "x").exists()


def test_obstacle_histogram_marks_the_keepout():
    row = {c: 0.0 for c in PC.COLUMNS}
    row.update(status="ok", success=True, failed_jet=0, settle_time_s=None)
    rows = {i: dict(row, sample_id=i, min_obstacle_distance_m=95.0 + i, closest_approach_m=30.0 + i) for i in range(3)}
    drawn = {}

    class Folder:
        def savefig(self, fig, name, **kw):
            drawn[name] = fig
            return name

    PC.figures(rows, Folder(), "t", obstacle=True, keepouts={"obstacle": 100.0})
    target_ax, obstacle_ax = drawn["closest_approach.png"].axes
    lines = [ln for ln in obstacle_ax.get_lines() if ln.get_label() == "keep-out 100 m"]
    assert len(lines) == 1 and list(lines[0].get_xdata()) == [100.0, 100.0]
    assert not target_ax.get_lines()


@pytest.mark.slow
def test_fast_plant_minimum_through_the_lag_transients():
    """Modelled jets (1 ms delay, lag 100/(s + 100)) switching every 2 s with every disturbance:
    the fast plant's least obstacle distance against a fine integration of the reference
    derivative around the closest point."""
    from apogen.harness.sim.fast_plant import FastPlant
    from apogen.harness.sim.plant_model import Plant

    sc = replace(CROSSING, dt=2.0)
    forces = [(-40.0, 0.0, -30.0), (-40.0, 0.0, 30.0), (-40.0, 0.0, -30.0)]
    p = FastPlant(sc)
    p.watch_distances([(p.i_c, p.i_o)])
    ref = Plant(sc)
    for k, F in enumerate(forces):
        for q in (p, ref):
            q.command_force_lvlh(F)
            q.advance(2.0 * (k + 1) if k < 2 else 4.001)  # the last command's switch is at 4.001 s
    p.advance(6.0)
    d, t_min = float(p.min_distance[0]), float(p.min_distance_t[0])
    assert 4.1 < t_min < 5.9
    d_fine, _ = _fine_minimum(ref.rhs, ref.t, ref.y, t_min, lambda y: y[ref.i_c:ref.i_c + 3] - y[ref.i_o:ref.i_o + 3])
    assert abs(d - d_fine) < TOL_M
