"""Generation: determinism (cold, in parallel, and from the cache), the committed tree, --check,
configuration errors, the derivation cache."""
import json
import shutil

import pytest

from apogen.derive.registry import REGISTRY
from conftest import GENERATED, run_cli


def test_a_generation_is_byte_identical_to_the_committed_tree(fresh_tree):
    # fresh_tree ran under PYTHONHASHSEED=987654; the committed tree came from another process
    # (another hash seed), so this also catches output that depends on set or dict order.
    names = sorted(x.name for x in fresh_tree.iterdir())
    assert names == sorted(x.name for x in GENERATED.iterdir())
    for name in names:
        assert (fresh_tree / name).read_bytes() == (GENERATED / name).read_bytes(), f"generated/{name} is stale"


def test_check_reports_a_stale_tree(tmp_path, fresh_tree):
    from apogen.output import diff_tree

    stale = tmp_path / "gen"
    shutil.copytree(GENERATED, stale)
    src = stale / "apo_cwh.c"
    src.write_text(src.read_text().replace("return status;", "return 0;", 1))
    (stale / "apo_saa.h").unlink()
    (stale / "extra.c").write_text("/* the user's, not apogen's */\n")
    res = run_cli("generate", "--check", "--quiet", "--out", str(stale))
    assert res.returncode == 1
    assert "differs: apo_cwh.c" in res.stderr and "missing: apo_saa.h" in res.stderr
    assert "extra.c" not in res.stderr
    # the comparison --check makes, on what a generation wrote and the committed tree
    files = {p.name: p.read_text(encoding="utf-8") for p in fresh_tree.iterdir()}
    assert diff_tree(files, GENERATED) == []
    assert diff_tree(files, stale)[0].startswith("differs: apo_cwh.c")


def test_a_warm_check_of_the_committed_tree_passes_from_the_cache(fresh_tree):
    # fresh_tree filled this run's derivation cache; the check renders from it
    res = run_cli("generate", "--check", "--out", str(GENERATED))
    assert res.returncode == 0, res.stderr
    n = len(REGISTRY)
    assert f"derivation cache: {n} of {n} registry entries" in res.stderr
    assert "deriving" not in res.stderr


@pytest.mark.parametrize("text,key", [
    ("precision = \"half\"\n", "precision"),
    ("[saa]\ninertia = [[1, 0, 0], [0, 1, 0]]\n", "saa.inertia"),
    ("[saa]\ninertia = [[1, 2, 0], [0, 1, 0], [0, 0, 1]]\n", "saa.inertia: must be symmetric"),
    ("[saa]\ninertia = [[1, 0, 0], [0, -1, 0], [0, 0, 1]]\n", "saa.inertia: must be positive definite"),
    ("[saa]\nomega_t = [0.1, \"x\", 0.1]\n", "saa.omega_t[1]"),
    ("[saa]\nomega_t = [0.0, 0.0, 0.0]\n", "repeated eigenvalues"),
    ("[tpbvp]\nsingular_tol = 2.0\n", "tpbvp.singular_tol"),
    ("[tpbvp]\ntolerance = 1e-3\n", "tpbvp.tolerance: unknown key"),
    ("colour = 1\n", "config.colour: unknown key"),
    ("precision = \n", "not valid TOML"),
    ("[lq.docking]\nn = 0.001\nq = [1, 1, 1, 1, 1, 1]\nr = [1, 1, 1]\nsf = [1, 1, 1, 1, 1, 1]\n", "lq.docking.tf: missing"),
    ("[lq.docking]\nn = -0.001\nq = [1, 1, 1, 1, 1, 1]\nr = [1, 1, 1]\nsf = [1, 1, 1, 1, 1, 1]\ntf = 5\n",
     "lq.docking.n: must be in [1e-06, 0.01] rad/s"),
    ("[lq_series]\npi_order = 20\n", "lq_series.pi_order"),
    ("[lq_series]\nhc2_h = 0.5\n", "lq_series.hc2_h"),
    ("[lq_elliptic]\ne = 1.2\n", "lq_elliptic.e"),
])
def test_bad_configuration_is_one_clear_line_and_leaves_the_tree_untouched(tmp_path, text, key):
    out = tmp_path / "gen"
    shutil.copytree(GENERATED, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    res = run_cli("generate", "--config", str(cfg), "--out", str(out))
    assert res.returncode == 2
    lines = [x for x in res.stderr.splitlines() if x.strip() and not x.startswith("[")]  # no progress lines
    assert len(lines) == 1 and key in lines[0], res.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_the_cache_key_covers_configuration_precision_and_entry():
    from apogen.config import Config, SaaConfig
    from apogen.pipeline import cache_key

    base = Config()
    keys = {cache_key(base, "saa"), cache_key(base, "cwh"), cache_key(Config(precision="float"), "saa"),
            cache_key(Config(saa=SaaConfig(omega_t=(0.1, 0.2, 0.3))), "saa")}
    assert len(keys) == 4
    assert cache_key(Config(), "saa") == cache_key(base, "saa")


def test_a_damaged_cache_entry_is_derived_again(tmp_path, monkeypatch):
    from apogen import pipeline
    from apogen.config import Config

    monkeypatch.setenv("APOGEN_CACHE", str(tmp_path))
    cfg = Config()
    first = pipeline.lowered(cfg, ["cwh"], jobs=1)
    path = pipeline._cache_path(cfg, "cwh")
    assert path.is_file()
    path.write_text("{ truncated")
    again = pipeline.lowered(cfg, ["cwh"], jobs=1)
    assert [f.body for f in again] == [f.body for f in first]
    assert json.loads(path.read_text())[0]["name"] == "apo_cwh_stm"


def test_config_file_changes_the_saa_kernels(tmp_path):
    """The [saa] table reaches the SAA derivation and leaves the other families alone (in process,
    on the registry entries involved: a whole generation is tested above)."""
    from apogen import emit
    from apogen import load_config as load
    from apogen.config import Config
    from apogen.derive.registry import REGISTRY

    cfg_file = tmp_path / "c.toml"
    cfg_file.write_text("[saa]\ninertia = [[300, 0, 0], [0, 100, 0], [0, 0, 200]]\nomega_t = [0.1, 0.1, 0.1]\n")
    cfg, base = load(str(cfg_file)), Config()
    saa = {emit.lower(k, cfg.precision).name: k for k in REGISTRY["saa"](cfg)}
    assert saa["apo_saa_stm"].generation_parameters["omega_t"] == [0.1, 0.1, 0.1]
    saa0 = {emit.lower(k, base.precision).name: k for k in REGISTRY["saa"](base)}
    assert saa0["apo_saa_stm"].generation_parameters["omega_t"] != [0.1, 0.1, 0.1]
    body = lambda c: [emit.lower(k, c.precision).body for k in REGISTRY["cwh"](c)]
    assert body(cfg) == body(base)


def test_list_prints_every_kernel_with_op_counts():
    # two registry entries (--only); that every kernel's counts equal the manifest's is the
    # byte-identical test above (manifest.json holds them)
    res = run_cli("list", "--only", "cwh,guid_cwh")
    assert res.returncode == 0, res.stderr
    man = json.loads((GENERATED / "manifest.json").read_text())
    funcs = [f for f in man["functions"] if f["header"] in ("apo_cwh.h", "apo_guid_cwh.h")]
    assert len(funcs) >= 9
    assert len([x for x in res.stdout.splitlines() if x.startswith("apo_")]) == len(funcs)
    for f in funcs:
        line = next(x for x in res.stdout.splitlines() if x.startswith(f["name"] + " "))
        assert [int(v) for v in line.split()[2:]] == [f["ops"][k] for k in ("add", "mul", "div", "sqrt", "trig", "other")]
