"""Every configuration number acts or is refused up front: a file that is not text, the ranges of
the guidance parameters and of the campaign spreads (with the clipping a draw still records), the
LQ horizon tf as the certified upper end of the time to go, and the inertia of a rigid body (each
principal moment at most the sum of the other two) in the configuration, the plant's body and the
dispersed campaign samples. The principal moments are computed here with numpy's eigvalsh."""
import math

import numpy as np
import pytest

from apogen.config import CampaignConfig, Config, ConfigError, campaigns_from_dict, from_dict, read_toml
from apogen.harness.campaign import dispersions as D

from conftest import run_cli

#: Table 8-3 (= Table 5-2, Table 4-2) as printed, kg m^2
PRINTED = ((300.0, 20.0, 10.0), (20.0, 100.0, 0.0), (10.0, 0.0, 200.0))
LQ = {"n": 0.0011, "q": [1.0] * 6, "r": [1.0] * 3, "sf": [1.0] * 6}


def _moments(J) -> np.ndarray:
    return np.linalg.eigvalsh(np.asarray(J, float))


def _rigid(J, margin: float = 0.0) -> bool:
    m = _moments(J)
    return m[0] > 0 and m[2] <= (m[0] + m[1]) * (1 - margin)


# -- a file that is not text ----------------------------------------------------------------------
def test_a_binary_configuration_is_one_line(tmp_path):
    p = tmp_path / "apogen.toml"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    with pytest.raises(ConfigError, match="not a TOML text file"):
        read_toml(p)
    res = run_cli("generate", "--out", str(tmp_path / "gen"), cwd=tmp_path)
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert res.returncode == 2 and len(lines) == 1 and "not a TOML text file" in lines[0], res.stderr
    assert "Traceback" not in res.stderr and not (tmp_path / "gen").exists()


# -- ranges, refused before any derivation --------------------------------------------------------
@pytest.mark.parametrize("table,key,value,says", [
    ("cwh", "bound", 1e308, "guidance.cwh.bound: must be in [1e-09, 1000] m/s"),
    ("cwh", "bound", 0.0, "guidance.cwh.bound: must be in"),
    ("cwh", "k", 1e300, "guidance.cwh.k: must be in [1e-06, 1000] 1/s"),
    ("cwh", "psi", -1.0, "guidance.cwh.psi: must be in [0, 1e+10]"),
    ("cwh", "sigma", 1e300, "guidance.cwh.sigma: must be in [1e-06, 1e+14] m^2"),
    ("cwh", "handover_radius", 1e200, "guidance.cwh.handover_radius: must be in [1e-09, 1e+07] m"),
    ("cwh", "substeps", 0, "guidance.cwh.substeps: must be an integer in [1, 64]"),
    ("cwh", "theta_max", [1e9, 0.05, 0.05, 0.1, 0.05, 0.1], "guidance.cwh.theta_max[0]: must be in [-1000, 1000]"),
    ("cwh", "shape", [[1e9, 0, 0], [0, 1, 0], [0, 0, 1]], "eigenvalues in [1e-06, 1e+06]"),
    ("cwh", "rank_tol", 1.0, "guidance.cwh.rank_tol: must be in (0, 1)"),
    ("saa", "bound", 1e5, "guidance.saa.bound: must be in [1e-09, 10000] N m"),
    ("saa", "handover_radius", 4.0, "guidance.saa.handover_radius: must be in [1e-09, 3.14159] rad"),
    ("saa", "sigma", 100.0, "guidance.saa.sigma: must be in [1e-08, 10] rad^2"),
])
def test_guidance_numbers_outside_their_range_are_refused(table, key, value, says):
    with pytest.raises(ConfigError) as exc:
        from_dict({"guidance": {table: {key: value}}})
    assert says in str(exc.value) and "\n" not in str(exc.value)


def test_the_chapter_8_guidance_values_are_inside_the_ranges():
    """The defaults and the chapter 8.2 scenarios' tables (Tables 8-8, 8-9, the Table 8-4 bound
    at the control periods flown) pass."""
    for over in ({"k": 0.004, "psi": 2.5e6, "sigma": 2.5e3, "bound": 2 * math.sqrt(3)},
                 {"k": 0.001, "psi": 2.5e6, "sigma": 2.5e3, "bound": 0.1 * math.sqrt(3)}):
        assert from_dict({"guidance": {"cwh": over}}).guidance["cwh"].bound == over["bound"]


def test_a_huge_bound_starts_no_derivation(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[guidance.cwh]\nbound = 1e308\n")
    res = run_cli("generate", "--config", str(cfg), "--out", str(tmp_path / "gen"))
    lines = [x for x in res.stderr.splitlines() if x.strip()]
    assert res.returncode == 2 and len(lines) == 1 and "guidance.cwh.bound: must be in" in lines[0], res.stderr
    assert not (tmp_path / "gen").exists()


@pytest.mark.parametrize("key,value", [("inertia_std", 0.5), ("thruster_scale_std", 0.3),
                                       ("wheel_friction_std", 1.0)])
def test_relative_spreads_that_go_non_physical_are_refused(key, value):
    with pytest.raises(ConfigError, match=rf"campaign.x.{key}: must be in \[0, 0.2\]"):
        from_dict({"campaign": {"x": {key: value}}})
    assert getattr(campaigns_from_dict({"campaign": {"x": {key: 0.2}}})["x"], key) == 0.2


def test_a_mass_spread_beyond_a_fifth_of_the_nominal_mass_is_refused_before_the_campaign(tmp_path):
    from apogen.harness.campaign import plant_campaign as PC

    with pytest.raises(ConfigError, match=r"mass_std: must be in \[0, 20\] kg"):
        D.check_spreads(CampaignConfig(mass_std=1e9), 100.0)
    D.check_spreads(CampaignConfig(mass_std=20.0), 100.0)
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match="mass_std"):
        PC.campaign("final_approach", 1, out, cc=CampaignConfig(mass_std=1e9), progress=False)
    assert not out.exists()


def test_a_clipped_draw_says_so():
    """A spread past the checks (built in Python) still clips its values to their floors, and every
    sample counts what it clipped: mass at a tenth of the nominal, jet and friction factors at 0."""
    cc = CampaignConfig(mass_std=1e9, thruster_scale_std=10.0, wheel_friction_std=10.0)
    n_clip = 0
    for i in range(40):
        d = D.draw(cc, 5, i)
        expect = (d.mass == 10.0) + sum(s == 0.0 for s in d.jet_scale) + sum(f == 0.0 for f in d.friction_scale)
        assert d.mass >= 10.0 and min(d.jet_scale) >= 0.0 and min(d.friction_scale) >= 0.0
        assert d.clipped == expect and d.inputs()["clipped"] == expect
        n_clip += d.clipped
    assert n_clip > 40  # about half of the 400 values
    assert all(D.draw(CampaignConfig(mass_std=20.0, thruster_scale_std=0.2), 5, i).clipped == 0 for i in range(40))


# -- the LQ horizon -------------------------------------------------------------------------------
@pytest.mark.parametrize("tf", [-5.0, 0.0, 1e-4, 1e31])
def test_an_lq_horizon_outside_its_range_is_refused(tf):
    with pytest.raises(ConfigError, match=r"lq.docking.tf: must be in \[0.001, 1e\+30\] s"):
        from_dict({"lq": {"docking": dict(LQ, tf=tf)}})


def test_the_committed_lq_gains_take_tau_up_to_their_horizon(lib):
    """The [lq.NAME] tf of the defaults (500 s, 50 s) is the envelope of tau: at tf the gain
    answers, just above it it returns APO_ERR_DOMAIN."""
    for inst in Config().lq:
        fn = lib.functions[f"lq_{inst.name}_gain"]
        assert fn.entry["envelope"]["inputs"]["tau"] == [0.0, inst.tf]
        assert fn.entry["generation_parameters"]["tf"] == inst.tf
        assert fn(inst.tf)[0] == 0
        assert fn(float(np.nextafter(inst.tf, math.inf)))[0] == lib.status["APO_ERR_DOMAIN"]


@pytest.mark.slow
def test_the_lq_horizon_changes_the_generated_gain(tmp_path):
    """Two instances that differ only in tf (a temporary generation of lq_cwh): different C,
    different envelopes, the same S where both answer, DOMAIN above the shorter horizon."""
    import apogen
    from apogen.harness.build.library import Library

    cfg = from_dict({"lq": {"long": dict(LQ, tf=500.0), "short": dict(LQ, tf=50.0)}})
    out = tmp_path / "gen"
    apogen.generate(cfg, out, ["lq_cwh"])
    lib = Library(str(out))
    long_, short = lib.functions["lq_long_gain"], lib.functions["lq_short_gain"]
    assert long_.entry["envelope"]["inputs"]["tau"] == [0.0, 500.0]
    assert short.entry["envelope"]["inputs"]["tau"] == [0.0, 50.0]
    src = (out / "apo_lq_cwh.c").read_text()
    body = lambda name: src[src.index(f"int apo_lq_{name}_gain("):].split("\n}\n")[0]  # noqa: E731
    assert body("long").replace("long", "X") != body("short").replace("short", "X")
    for tau in (0.0, 7.5, 50.0):
        (s1, S1, _), (s2, S2, _) = long_(tau), short(tau)
        assert s1 == s2 == 0 and np.allclose(S1, S2, rtol=1e-13, atol=0)
    assert short(60.0)[0] == lib.status["APO_ERR_DOMAIN"] and long_(60.0)[0] == 0


# -- the inertia of a rigid body ------------------------------------------------------------------
def test_the_printed_tensor_is_no_rigid_body_and_the_configuration_refuses_it():
    m = _moments(PRINTED)
    assert m[2] > m[0] + m[1]  # 302.9 > 98.0 + 199.0
    with pytest.raises(ConfigError) as exc:
        from_dict({"saa": {"inertia": [list(r) for r in PRINTED]}})
    msg = str(exc.value)
    assert msg.startswith("saa.inertia: no rigid body has principal moments") and "\n" not in msg
    for x in m:
        assert f"{x:.6g}" in msg


def test_the_default_inertia_is_a_rigid_body_with_a_margin():
    """I_yy = 110 for the printed 100: principal moments 107.9, 199.05, 303.04 kg m^2, the largest
    1.3 % below the sum of the other two; the plant and the scenarios fly the same tensor."""
    from apogen.harness.sim.environment import Body
    from apogen.harness.sim.scenarios import SCENARIOS

    J = np.array(Config().saa.inertia)
    assert np.array_equal(J, np.array(PRINTED) + np.diag([0.0, 10.0, 0.0]))
    assert _rigid(J, margin=0.01)
    np.testing.assert_allclose(_moments(J), [107.91, 199.05, 303.04], atol=0.01)
    assert np.array_equal(Body().J, J)
    assert all(np.array_equal(np.array(sc.inertia), J) for sc in SCENARIOS.values())


def test_the_plant_body_refuses_an_impossible_inertia():
    from apogen.harness.sim.environment import Body

    with pytest.raises(ValueError, match="no rigid body has principal moments"):
        Body(inertia=PRINTED)
    flat = np.diag([100.0, 200.0, 300.0])  # a flat plate: the largest equals the sum
    assert np.array_equal(Body(inertia=flat).J, flat)


def test_a_dispersed_inertia_is_the_nominal_body_stretched():
    """Point masses with the nominal inertia (six masses on the principal axes of the second moment
    M0 = tr(J0)/2 I - J0), stretched by sqrt(1 + e) along the body axes: their inertia, summed
    directly, is the dispersed one; and it is a rigid body's for any e in (-1, 1]."""
    J0 = np.array(Config().saa.inertia)
    mu, V = np.linalg.eigh(0.5 * np.trace(J0) * np.eye(3) - J0)
    m = 100.0
    pts = [s * math.sqrt(3 * mu[k] / m) * V[:, k] for k in range(3) for s in (1, -1)]
    rng = np.random.default_rng(11)
    for e in [np.zeros(3), np.array([-0.9, 0.9, 0.0]), *rng.uniform(-0.95, 1.0, (40, 3))]:
        S = np.diag(np.sqrt(1 + e))
        Jp = sum(m / 6 * (np.dot(S @ p, S @ p) * np.eye(3) - np.outer(S @ p, S @ p)) for p in pts)
        Jd = np.array(D.dispersed_inertia(J0, e))
        np.testing.assert_allclose(Jd, Jp, rtol=1e-12, atol=1e-9)
        assert _rigid(Jd)
    np.testing.assert_allclose(D.dispersed_inertia(J0, (0.0, 0.0, 0.0)), J0, rtol=1e-14)
    with pytest.raises(ValueError, match="no rigid body"):
        D.dispersed_inertia(PRINTED, (0.0, 0.0, 0.0))


def test_every_dispersed_campaign_sample_flies_a_rigid_body():
    """At the widest inertia spread allowed (0.2) every sample's inertia is a rigid body's and the
    plant's body takes it (an independent draw of the diagonal entries, J = S J0 S, would not be:
    about 4 in 10 of them break the inequality at a spread of 0.05)."""
    from apogen.harness.campaign.plant_campaign import dispersed_scenario
    from apogen.harness.sim.environment import Body
    from apogen.harness.sim.scenarios import SCENARIOS

    sc = SCENARIOS["final_approach"]
    cc = CampaignConfig(inertia_std=0.2)
    for i in range(30):
        d = D.draw(cc, 2011, i)
        J = dispersed_scenario(sc, d).inertia
        assert _rigid(J) and np.array_equal(Body(inertia=J).J, np.array(J))
    J0, e = np.array(sc.inertia), np.random.default_rng(1).normal(0.0, 0.05, (2000, 3))
    entrywise = [np.sqrt(np.diag(1 + x)) @ J0 @ np.sqrt(np.diag(1 + x)) for x in e]
    assert 0.3 < np.mean([not _rigid(J) for J in entrywise]) < 0.5
