"""Monte Carlo infrastructure (apogen.harness.campaign.runner): sampling, executors, statistics, figures."""
from __future__ import annotations

import concurrent.futures as cf
import functools
import io
import time

import numpy as np
import pytest
from scipy.linalg import expm

from apogen.harness.campaign import runner as C
from apogen.harness.sim.closed_loop import OK, coast_matrix

SEED = 8101


# -- picklable top-level helpers for the executors ---------------------------------------------
def sample_row(seed, i):
    s = C.cwh_sample(seed, i)
    return (i, s["x0"].tolist(), s["xd0"].tolist())


def slow_square(i):
    time.sleep(0.002 * ((7 * i) % 5))   # completion order differs from submission order
    return i * i


def boom(i):
    if i == 13:
        raise ValueError("sample 13")
    return i


class ToyApf:
    """Obstacle-free APF (5-3), cwh form; the saa version treats dv as the rate change."""

    def __init__(self, model, method):
        self.model, self.method = model, method
        self.state = {"effort": 0.0}

    def init(self, **kw):
        if self.method == "aapf":
            self.state = {"effort": 0.0, "theta": np.asarray(kw["theta0"], float).copy()}
        return OK

    def step(self, dt, x, xd, xf, xfd, obs=None, obs_v=None, P=None):
        k = 0.002 if self.model == "cwh" else 2.0
        Pk = np.eye(3) if P is None else P
        grad = Pk @ (x - xf)
        tau = np.zeros(3) if self.model == "saa" else None
        if grad @ xd < 0:
            return OK, np.zeros(3), tau
        D = -k * grad - xd
        dv = D * min(1.0, 1.0 / max(np.linalg.norm(D), 1e-300))
        self.state = dict(self.state, effort=self.state["effort"] + float(np.abs(dv).sum()))
        return OK, dv, tau


class FakeFuture:
    def __init__(self, value):
        self._value = value

    def result(self):
        return self._value


class FakeClient:
    """Like a dask.distributed Client: submit(fn, *args) -> object with .result() only."""

    def __init__(self):
        self.submitted = 0

    def submit(self, fn, *args):
        self.submitted += 1
        return FakeFuture(fn(*args))


def _same(a, b) -> bool:
    """Equality with NaN == NaN (results carry NaN two-burn costs for unsettled runs)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return a == b


# -- sampling --------------------------------------------------------------------------------
def test_obstacles_14():
    O = C.OBSTACLES_14
    assert O.shape == (14, 3)
    assert len({tuple(r) for r in O}) == 14
    assert np.all(np.sort(np.linalg.norm(O, axis=1))[-6:] == 500.0)
    assert np.allclose(np.abs(O[6:]), 250.0)


def test_sample_seed_matches_spawn():
    kids = np.random.SeedSequence(SEED).spawn(10)
    for i in (0, 3, 9):
        a = np.random.default_rng(kids[i]).random(4)
        b = C.sample_rng(SEED, i).random(4)
        assert np.array_equal(a, b)


def test_cwh_constraints_2000():
    s = C.samples("cwh", SEED, 2000)
    r = np.linalg.norm(s["x0"], axis=1)
    assert np.all((r >= 250.0) & (r <= 1000.0))
    d = np.linalg.norm(s["x0"][:, None, :] - C.OBSTACLES_14[None], axis=2)
    assert d.min() >= 50.0
    assert s["xd0"].shape == (2000, 3)
    # v0 unconstrained N(0, I)
    assert np.allclose(s["xd0"].std(axis=0), 1.0, atol=0.06)
    # sample i of the batch is sample i on its own
    for i in (0, 777, 1999):
        one = C.cwh_sample(SEED, i)
        assert np.array_equal(one["x0"], s["x0"][i]) and np.array_equal(one["xd0"], s["xd0"][i])


def test_saa_constraints_2000():
    s = C.samples("saa", SEED, 2000)
    a, ad, w = (np.linalg.norm(s[k], axis=1) for k in ("x0", "xd0", "omega_t"))
    assert np.all((a >= 0.1) & (a <= 0.25))
    assert np.all(ad <= 0.25) and np.all(w <= 0.25)
    one = C.saa_sample(SEED, 1234)
    for k in ("x0", "xd0", "omega_t"):
        assert np.array_equal(one[k], s[k][1234])


def test_unconstrained_standard_deviations():
    rng = np.random.default_rng(1)
    draws = [C.cwh_draw(rng) for _ in range(20000)]
    r = np.array([d[0] for d in draws])
    v = np.array([d[1] for d in draws])
    assert np.allclose(r.std(axis=0), 500.0, rtol=0.03)       # sigma 500 m per axis (not variance)
    assert np.allclose(r.mean(axis=0), 0.0, atol=15.0)
    assert np.allclose(v.std(axis=0), 1.0, rtol=0.03)
    sd = [C.saa_draw(rng) for _ in range(20000)]
    for j, sig in enumerate((0.1, 0.1, 0.05)):
        assert np.allclose(np.array([x[j] for x in sd]).std(axis=0), sig, rtol=0.03)


def test_different_seeds_differ():
    assert not np.array_equal(C.cwh_sample(1, 0)["x0"], C.cwh_sample(2, 0)["x0"])
    assert not np.array_equal(C.cwh_sample(1, 0)["x0"], C.cwh_sample(1, 1)["x0"])


# -- execution -------------------------------------------------------------------------------
def test_chunking_does_not_change_samples():
    fn = functools.partial(sample_row, SEED)
    ref = [fn(i) for i in range(37)]
    for cs in (1, 5, 36, 100, None):
        assert C.run_campaign(fn, range(37), chunk_size=cs, progress=False) == ref


def test_executors_identical_to_serial():
    fn = functools.partial(sample_row, SEED)
    serial = C.run_campaign(fn, range(40), progress=False)
    with cf.ThreadPoolExecutor(3) as ex:
        assert C.run_campaign(fn, range(40), executor=ex, chunk_size=3, progress=False) == serial
        # out-of-order completion still returns input order
        assert C.run_campaign(slow_square, range(30), executor=ex, chunk_size=1, progress=False) == \
            [i * i for i in range(30)]
    with C.local_executor(2) as ex:
        assert isinstance(ex, cf.ProcessPoolExecutor)
        assert C.run_campaign(fn, range(40), executor=ex, chunk_size=7, progress=False) == serial
        assert C.run_campaign(slow_square, range(20), executor=ex, chunk_size=2, progress=False) == \
            [i * i for i in range(20)]
    client = FakeClient()
    assert C.run_campaign(fn, range(40), executor=client, chunk_size=8, progress=False) == serial
    assert client.submitted == 5


def test_exceptions_propagate():
    with pytest.raises(ValueError, match="sample 13"):
        C.run_campaign(boom, range(20), progress=False)
    with cf.ThreadPoolExecutor(2) as ex, pytest.raises(ValueError, match="sample 13"):
        C.run_campaign(boom, range(20), executor=ex, chunk_size=2, progress=False)


def test_empty_campaign():
    assert C.run_campaign(slow_square, [], progress=False) == []


@pytest.mark.slow  # about 10 s of worker processes: the slower tier
def test_mc_task_end_to_end_in_processes():
    task = C.McTask("cwh", "apf", ToyApf, SEED, dt=2.0, t_max=400.0)
    serial = C.run_campaign(task, range(6), progress=False)
    with C.local_executor(2) as ex:
        par = C.run_campaign(task, range(6), executor=ex, chunk_size=2, progress=False)
    assert _same(par, serial)
    for i, out in enumerate(serial):
        assert out["i"] == i and "error" not in out
        assert np.array_equal(out["x0"], C.cwh_sample(SEED, i)["x0"])
        assert out["min_obstacle_distance"] is not None
        assert set(out) >= {"settle_time", "cost_at_settle", "hit", "handover_time", "n_impulses", "two_burn_cost"}
    saa = C.McTask("saa", "aapf", ToyApf, SEED, dt=0.05, t_max=2.0)(3)
    assert np.array_equal(saa["omega_t"], C.saa_sample(SEED, 3)["omega_t"])
    assert saa["min_obstacle_distance"] is None


def test_table_scenarios():
    s = C.cwh_sample(SEED, 0)
    sc = C.table_scenario("cwh", "aapf", s)
    assert sc.n == 0.0012 and sc.T == 1000.0 and np.array_equal(sc.obstacles, C.OBSTACLES_14)
    assert np.allclose(sc.theta0, [0.002, 0, 0, 0.002, 0, 0.002]) and sc.settle_radius == 10.0
    sc = C.table_scenario("saa", "apf", C.saa_sample(SEED, 0))
    assert sc.settle_radius == 0.01 and sc.obstacles is None and sc.omega_t is not None


# -- progress --------------------------------------------------------------------------------
def test_progress_off_a_terminal_is_timestamped_lines_and_silent_when_off(capsys):
    C.run_campaign(slow_square, range(5), progress=True, desc="cwh apf")   # pytest's stderr is not a TTY
    err = capsys.readouterr().err.splitlines()
    assert len(err) >= 3 and all(line.startswith("[20") for line in err)
    assert "cwh apf: started (5)" in err[0] and "cwh apf: 5/5" in err[-2] and "cwh apf: done in" in err[-1]
    C.run_campaign(slow_square, range(5), progress=False)
    assert capsys.readouterr().err == ""


def test_progress_on_a_terminal_is_a_bar():
    from apogen.progress import Progress

    buf = io.StringIO()
    with Progress(tty=True, stream=buf) as p:
        with p.task("cwh apf", total=10) as t:
            for _ in range(10):
                t.advance()
        p.log("stage done")
    text = buf.getvalue()
    assert "cwh apf" in text and "10/10" in text and "stage done" in text


# -- statistics, figures, two-burn -----------------------------------------------------------
def test_summarize_against_numpy():
    rng = np.random.default_rng(3)
    a = rng.gamma(2.0, 3.0, 501)
    vals = list(a) + [None, None, float("nan")]
    s = C.summarize(vals)
    assert s["n"] == 501 and s["n_none"] == 2 and s["n_nan"] == 1 and s["n_total"] == 504
    assert s["mean"] == pytest.approx(a.mean()) and s["median"] == pytest.approx(np.median(a))
    assert s["std"] == pytest.approx(a.std(ddof=1))
    for q in (5, 25, 75, 95):
        assert s[f"p{q}"] == pytest.approx(np.percentile(a, q))
    assert s["min"] == a.min() and s["max"] == a.max()
    s = C.summarize([1.0, 2.0, 3.0, 4.0])
    assert s["mean"] == 2.5 and s["median"] == 2.5 and s["p25"] == 1.75 and s["std"] == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    e = C.summarize([None, float("nan")])
    assert e["n"] == 0 and np.isnan(e["mean"]) and e["n_none"] == 1 and e["n_nan"] == 1
    assert C.summarize(np.array([5.0]))["mean"] == 5.0


def test_histograms_png(tmp_path):
    rng = np.random.default_rng(4)
    data = {m: {"apf_cost": rng.gamma(3, 3, 200), "aapf_cost": list(rng.gamma(2, 2, 200)) + [None],
                "apf_settle": rng.normal(1300, 300, 200), "aapf_settle": np.append(rng.normal(1200, 100, 200), np.nan)}
            for m in ("cwh", "saa")}
    p = C.histograms(data, tmp_path / "fig8_2.png", title="test")
    raw = (tmp_path / "fig8_2.png").read_bytes()
    assert p.endswith("fig8_2.png") and len(raw) > 5000 and raw[:8] == b"\x89PNG\r\n\x1a\n"
    C.histograms(data["cwh"], tmp_path / "one.png")         # a single model, flat dict
    assert (tmp_path / "one.png").stat().st_size > 2000


def test_two_burn_cost():
    A = coast_matrix("cwh", n=0.0012)
    x0, xd0, xf, T = np.array([-750.0, 500, -750]), np.array([0.5, -2, 0]), np.array([1.0, 2, 3]), 1700.0
    dv_i, dv_f = C.two_burn(A, T, x0, xd0, xf)
    end = expm(A * T) @ np.concatenate([x0, xd0 + dv_i])
    assert np.allclose(end[:3], xf, atol=1e-8)
    assert np.allclose(end[3:] + dv_f, 0.0, atol=1e-11)
    assert C.two_burn_cost(A, T, x0, xd0, xf) == pytest.approx(np.abs(dv_i).sum() + np.abs(dv_f).sum())
    W = np.diag([1.0, 2.0, 3.0])
    assert C.two_burn_cost(A, T, x0, xd0, xf, weight=W) == pytest.approx(np.abs(W @ dv_i).sum() + np.abs(W @ dv_f).sum())
    assert np.isnan(C.two_burn_cost(A, None, x0, xd0, xf))
    assert np.isnan(C.two_burn_cost(A, 0.0, x0, xd0, xf))
    assert np.isnan(C.two_burn_cost(A, 2 * np.pi / 0.0012, x0, xd0, xf))   # n T = 2 pi: Phi12 singular
    # SAA: homogeneous coast (compensation applied), reaches the goal too
    As = coast_matrix("saa", omega_t=[0.1, -0.05, 0.02])
    a0, ad0 = np.array([0.1, -0.1, 0.05]), np.array([0.01, 0.0, -0.02])
    dv_i, dv_f = C.two_burn(As, 8.0, a0, ad0, np.zeros(3))
    end = expm(As * 8.0) @ np.concatenate([a0, ad0 + dv_i])
    assert np.allclose(end[:3], 0.0, atol=1e-12) and np.allclose(end[3:] + dv_f, 0.0, atol=1e-12)
