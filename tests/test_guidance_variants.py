"""The firing-margin variants of the CWH APF / AAPF steps (apo_cwh_apf_margin_step,
apo_cwh_aapf_margin_step) against the NumPy truth model and against the dissertation's steps, the
[guidance.cwh] fire_margin key, the chapter 8.2 start on the firing boundary in the linear loop, the
scenarios that fly the variants, and the two readings of the section 4.3.3 LQ weights."""
import re
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.linalg import expm

from apogen.config import DEFAULT_LTI_LQ, Config, ConfigError, from_dict
from apogen.harness.build.laws import CLaw
from apogen.harness.check import guidance as G
from apogen.harness.sim import closed_loop as CL
from apogen.harness.sim import firing_ablation as FA
from apogen.harness.sim.runner import FAR, Guidance
from apogen.harness.sim.scenarios import SCENARIOS

G_CWH = Config().guidance["cwh"]
FAR_OBS = np.full((G_CWH.n_obstacles, 3), FAR)


@pytest.mark.parametrize("model,method", [v if v[1] == "apf_margin" else pytest.param(*v, marks=pytest.mark.slow)
                                          for v in G.VARIANTS])
def test_margin_steps_match_the_numpy_truth_model(lib, model, method, rng):
    """Outputs and the new state within 1e-12 of the truth model, which evaluates phi_dot* anew at
    the commanded velocity (the C uses its closed form); the cases fire on both sides of the margin.
    (The AAPF truth model takes seconds: `apogen validate` compares it on 40 cases.)"""
    r = G.compare(lib, model, method, rng, cases=12)
    assert r["status_mismatch"] == 0
    assert r["outputs"] <= G.TARGET and r["state"] <= G.TARGET, r
    assert r["state_on_box"] <= G.TARGET_ON_BOX, r
    assert r["fired_by_margin"] >= 3 and r["steps"] - r["fired"] >= 3, r


@pytest.mark.parametrize("method", ["apf", "aapf"])
def test_the_variant_fires_whenever_the_dissertations_step_fires(lib, method, rng):
    """From the same state and estimates: where the dissertation's step fires, the variant fires the
    same impulse and writes the same state; it also fires where the dissertation's step coasts."""
    same = extra = 0
    for i in range(150):
        init, c = G.random_case("cwh", method, rng, obstacles_near=bool(i % 2))
        a, b = CLaw("cwh", method, lib), CLaw("cwh", f"{method}_margin", lib)
        if a.init(**init) != 0 or b.init(**init) != 0:
            continue
        (sa, da, _), (sb, db, _) = G.step(a, c), G.step(b, c)
        assert sa == sb
        if sa != 0:
            continue
        if np.any(da != 0):
            assert np.array_equal(da, db)
            assert all(np.array_equal(a.state[k], b.state[k]) for k in a.state)
            same += 1
        elif np.any(db != 0):
            extra += 1
    assert same >= 5 and extra >= 5, (same, extra)


def _fly(lib, law, r, v, n, P):
    sc = CL.Scenario(model="cwh", method="apf", x0=r, xd0=v, t_max=1000.0, n=n, P=P, obstacles=FAR_OBS)
    phi = expm(CL.coast_matrix("cwh", n=n))  # the 1 s STM, scipy
    res = CL.simulate(lambda model, meth: CLaw(model, law, lib), sc, phi)
    return res, res.t[np.flatnonzero(np.any(res.dv != 0, axis=1))]


def test_the_apf_start_on_the_firing_boundary(lib):
    """The chapter 8.2 start has r.v = 0: nudged to r.v = +-0.87 m^2/s, the dissertation's APF burns
    at t0 for + and waits over 800 s for -; the variant burns at t0 for both, the bounded change
    toward -k P r - v, and with P = 2.5 I it comes within 10 m before 1000 s."""
    r, v, n = FA.start(SCENARIOS["apf"])
    assert abs(r @ v) < 1e-9 * np.linalg.norm(r) * np.linalg.norm(v)
    P = np.asarray(SCENARIOS["apf_margin"].P)
    for s in (1.0, -1.0):
        vs = v + s * 1e-3 * r / np.linalg.norm(r)
        _, burns = _fly(lib, "apf", r, vs, n, np.eye(3))
        assert (burns[0] == 0.0) if s > 0 else (burns[0] > 800.0), (s, burns)
        law = CLaw("cwh", "apf_margin", lib)
        law.init()
        st, dv, _ = law.step(1.0, r, vs, np.zeros(3), np.zeros(3), FAR_OBS, None, P)
        D = -G_CWH.k * P @ r - vs
        assert st == 0 and np.allclose(dv, D * min(1.0, G_CWH.bound / np.linalg.norm(D)), rtol=1e-12, atol=0)
        res, burns = _fly(lib, "apf_margin", r, vs, n, P)
        assert burns[0] == 0.0 and res.settle_time is not None and res.settle_time < 1000.0, (s, res.settle_time)


def test_the_scenarios_fly_the_variant_steps():
    from conftest import GENERATED

    for name, step in (("apf_margin", "apo_cwh_apf_margin_step"), ("aapf_margin", "apo_cwh_aapf_margin_step")):
        sc = SCENARIOS[name]
        assert sc.margin and sc.kind == name.removesuffix("_margin")
        yt = np.array(sc.target_r + sc.target_v) * 1e3
        g = Guidance(replace(sc, gen_dir=str(GENERATED)), SimpleNamespace(y=yt, cfg=SimpleNamespace(mu=3.986004415e14)))
        assert g.law._step.entry["name"] == step
    assert not SCENARIOS["apf"].margin and not SCENARIOS["aapf"].margin


def test_fire_margin_is_a_checked_cwh_generation_parameter(lib):
    assert G_CWH.fire_margin == 0.5 and Config().guidance["saa"].fire_margin is None
    assert from_dict({"guidance": {"cwh": {"fire_margin": 0.0}}}).guidance["cwh"].fire_margin == 0.0
    for bad, said in ((1.5, "must be in [0, 1]"), (-0.1, "must be in [0, 1]"), ("x", "must be a number")):
        with pytest.raises(ConfigError, match=r"^guidance\.cwh\.fire_margin: " + re.escape(said)):
            from_dict({"guidance": {"cwh": {"fire_margin": bad}}})
    with pytest.raises(ConfigError, match=r"^guidance\.saa\.fire_margin: unknown key"):
        from_dict({"guidance": {"saa": {"fire_margin": 0.5}}})
    gp = {n: lib.functions[n].entry["generation_parameters"] for n in
          ("cwh_apf_step", "cwh_aapf_step", "cwh_apf_margin_step", "cwh_aapf_margin_step")}
    assert "fire_margin" not in gp["cwh_apf_step"] and "fire_margin" not in gp["cwh_aapf_step"]
    assert gp["cwh_apf_margin_step"]["fire_margin"] == gp["cwh_aapf_margin_step"]["fire_margin"] == 0.5


def _zoh(n, dt):
    """Phi and Gamma of the CWH model over dt by the augmented matrix exponential (scipy)."""
    M = np.zeros((9, 9))
    M[:6, :6] = CL.coast_matrix("cwh", n=n)
    M[3:6, 6:] = np.eye(3)
    E = expm(M * dt)
    return E[:6, :6], E[:6, 6:]


def test_the_default_lq_rendezvous_is_the_canonical_reading_and_flies_at_1_s(lib):
    """The default instance holds the 4.3.3 weights converted from canonical units (recomputed here
    from brahe's R_E and GM); its sampled loop at 1 s is stable, the SI reading's is not."""
    from apogen.harness.ocp import gap

    inst = {i.name: i for i in DEFAULT_LTI_LQ}
    can, si = inst["rendezvous"], inst["rendezvous_si"]
    assert (si.q, si.r, si.sf) == ((1e4,) * 3 + (1e2,) * 3, (0.1,) * 3, (1e4,) * 3 + (1e2,) * 3)
    for got, want in zip((can.q, can.r, can.sf), gap.canonical_weights(si)):
        assert np.allclose(got, want, rtol=1e-15, atol=0), (got, want)
    Phi, Gam = _zoh(can.n, 1.0)
    radius = {}
    for name in ("rendezvous", "rendezvous_si"):
        st, S, K = lib.functions[f"lq_{name}_gain"](inst[name].tf)
        assert st == 0
        radius[name] = np.abs(np.linalg.eigvals(Phi - Gam @ K)).max()
    assert 0.95 < radius["rendezvous"] < 1.0 and radius["rendezvous_si"] > 100.0, radius


@pytest.mark.slow
def test_the_linear_loop_ablation_removes_the_bimodality():
    """The apf campaign's start with the documented navigation errors, in the linear CWH loop and the
    scenarios' generation: the dissertation's APF splits into samples that burn at t0 and samples that
    wait hundreds of seconds, and none comes within 10 m by 1000 s; the margin variant burns at t0 in
    every sample and, with the apf_margin scenario's P = 2.5 I, every sample arrives."""
    apf = FA.fly("apf", 16)
    waits = [s["first_burn_s"] for s in apf]
    assert min(waits) == 0.0 and max(waits) > 500.0 and all(s["settle_time_s"] is None for s in apf), waits
    margin = FA.fly("apf_margin", 16)
    assert all(s["first_burn_s"] == 0.0 and s["settle_time_s"] is not None for s in margin), margin
