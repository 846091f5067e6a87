"""The derivation cache keys each registry entry on the configuration it reads: an edit of one
table derives only the entries that read it again, and what each builder declares
(``apogen.derive.registry.READS``) covers what it really reads."""
import dataclasses

import pytest

from apogen import pipeline
from apogen.config import (DEFAULT_GUIDANCE, Config, EllipticLQConfig, LtiLQConfig, PlannerConfig, SeriesConfig,
                           TpbvpConfig)
from apogen.derive.registry import READS, REGISTRY


def _guidance(cfg, model, **change):
    g = dataclasses.replace(cfg.guidance[model], **change)
    return dataclasses.replace(cfg, guidance={**cfg.guidance, model: g})


#: one valid change of every part of the configuration (besides the precision), each one that the
#: entries reading it turn into different kernels
CHANGES = {
    "saa.inertia": lambda c: dataclasses.replace(c, saa=dataclasses.replace(
        c.saa, inertia=((120.0, -8.0, 5.0), (-8.0, 90.0, 3.0), (5.0, 3.0, 60.0)))),
    "saa.omega_t": lambda c: dataclasses.replace(c, saa=dataclasses.replace(c.saa, omega_t=(-0.05, 0.12, 0.2))),
    "tpbvp": lambda c: dataclasses.replace(c, tpbvp=TpbvpConfig(singular_tol=1e-5)),
    "lq": lambda c: dataclasses.replace(c, lq=(LtiLQConfig("docking", 0.0011, (2.0,) * 6, (3.0,) * 3, (5.0,) * 6,
                                                           100.0),)),
    "series": lambda c: dataclasses.replace(c, series=SeriesConfig(pi_order=5, hc1_h=-0.1)),
    "lq_elliptic": lambda c: dataclasses.replace(c, lq_elliptic=EllipticLQConfig(e=0.1, h=-0.2)),
    **{f"guidance.{m}": (lambda c, m=m: _guidance(c, m, k=3 * c.guidance[m].k, bound=2 * c.guidance[m].bound))
       for m in DEFAULT_GUIDANCE},
    "planner": lambda c: dataclasses.replace(c, planner=PlannerConfig(enabled=True, nodes=32)),
}


def _covered(part: str, declared) -> bool:
    return any(part == d or part.startswith(d + ".") for d in declared)


def test_the_changes_cover_every_part_of_the_configuration():
    tops = {f.name for f in dataclasses.fields(Config)} - {"precision"}
    assert {p.split(".")[0] for p in CHANGES} == tops
    assert {p for p in CHANGES if p.startswith("saa.")} == {f"saa.{f.name}" for f in dataclasses.fields(Config().saa)}
    assert set(READS) == set(REGISTRY)
    data = dataclasses.asdict(Config())
    for name, parts in READS.items():
        for p in parts:
            pipeline._part(data, p)  # every declared part exists


@pytest.fixture
def derived(tmp_path, monkeypatch):
    """The entries a call of ``pipeline.lowered`` derives (a stand-in derivation: the cache and
    its keys are real)."""
    monkeypatch.setenv("APOGEN_CACHE", str(tmp_path))
    seen: list[str] = []
    monkeypatch.setattr(pipeline, "_lower_entry", lambda config, name: seen.append(name) or [])

    def run(cfg):
        seen.clear()
        pipeline.lowered(cfg, jobs=1)
        return sorted(seen)

    return run


def test_an_edit_of_one_table_derives_only_the_entries_that_read_it(derived):
    base = Config()
    assert derived(base) == sorted(REGISTRY)
    assert derived(base) == []
    assert derived(_guidance(base, "cwh", k=0.02)) == ["guid_cwh"]
    assert derived(CHANGES["saa.omega_t"](base)) == ["saa"]
    assert derived(CHANGES["saa.inertia"](base)) == ["guid_saa", "saa"]
    assert derived(CHANGES["tpbvp"](base)) == ["cwh", "ell", "guid_cwh", "guid_saa", "saa"]
    assert derived(CHANGES["lq"](base)) == ["lq_cwh"]
    assert derived(dataclasses.replace(base, precision="float")) == sorted(REGISTRY)  # the precision keys all


def test_an_entry_that_declares_nothing_is_keyed_on_the_whole_configuration(derived, monkeypatch):
    base = Config()
    derived(base)
    monkeypatch.delitem(READS, "cwh")
    assert derived(base) == ["cwh"]  # its key changed: from the declared parts to everything
    assert derived(_guidance(base, "cwh", k=0.02)) == ["cwh", "guid_cwh"]


def test_a_cached_generation_is_keyed_on_the_whole_configuration():
    # its manifest records the whole configuration, so even an edit its entries do not read counts
    base = Config()
    assert pipeline.tree_key(base, ["guid_cwh"]) != pipeline.tree_key(CHANGES["lq"](base), ["guid_cwh"])
    assert pipeline.cache_key(base, "guid_cwh") == pipeline.cache_key(CHANGES["lq"](base), "guid_cwh")
    assert pipeline.tree_key(base, ["guid_cwh"]) != pipeline.cache_key(base, "guid_cwh")


def _reads_only_what_it_declares(name: str, changed_declared: str) -> None:
    """The entry's kernels do not change when every part it does not declare changes (all at
    once), and do change with one part it declares (so the changes bite)."""
    base = Config()
    other = base
    for part, change in CHANGES.items():
        if not _covered(part, READS[name]):
            other = change(other)
    assert REGISTRY[name](other) == REGISTRY[name](base), f"{name} reads a part it does not declare"
    assert REGISTRY[name](CHANGES[changed_declared](base)) != REGISTRY[name](base)


@pytest.mark.parametrize("name,declared", [("cwh", "tpbvp"), ("saa", "saa.omega_t")])
def test_a_builder_reads_only_what_it_declares(name, declared):
    _reads_only_what_it_declares(name, declared)


@pytest.mark.slow
@pytest.mark.parametrize("name,declared", [("ell", "tpbvp"), ("lq_cwh", "lq"), ("lq_two_dof", "series"),
                                           ("lq_ell_final", "lq_elliptic"), ("guid_cwh", "guidance.cwh"),
                                           ("guid_saa", "saa.inertia")])
def test_a_slower_builder_reads_only_what_it_declares(name, declared):
    _reads_only_what_it_declares(name, declared)
