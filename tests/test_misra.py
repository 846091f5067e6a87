"""MISRA C:2012 (cppcheck's misra addon) over what the generator emits: every file analysed within
the time limit, every rule still hit recorded in docs/misra-deviations.md, and no rule above the
count recorded there (a regression fails)."""
import pytest

from conftest import ROOT

from apogen.harness.check import misra

DOC = ROOT / "docs" / "misra-deviations.md"


def test_the_deviation_record_parses():
    dev = misra.read_deviations(DOC)
    assert dev, "no summary table in docs/misra-deviations.md"
    for rule, d in dev.items():
        assert d["category"] == misra.category(rule), rule
        assert f"### Rule {rule}" in DOC.read_text(), f"rule {rule}: no deviation record"


def _cppcheck():
    try:
        exe, _, version = misra.find_cppcheck()
    except misra.MisraError as exc:
        pytest.skip(str(exc))
    if not misra.bounded(exe):
        pytest.skip(f"cppcheck {version} has no option that bounds its value flow (the largest files take "
                    "minutes); a newer one does: pip install cppcheck-py, or set APOGEN_CPPCHECK")
    return version


@pytest.mark.slow
def test_misra_findings_are_recorded_deviations(fresh_tree):
    _cppcheck()
    rep = misra.check_tree(fresh_tree, timeout=misra.TIMEOUT, jobs=2)
    slow = [f"{f.name} ({f.status}: {f.message})" for f in rep.files if f.status != "ok"]
    assert not slow, "not analysed within the limit: " + ", ".join(slow)
    assert all(f.seconds <= misra.TIMEOUT for f in rep.files)
    dev = misra.read_deviations(DOC)
    counts = rep.by_rule()
    missing = sorted(set(counts) - set(dev), key=misra.rule_key)
    assert not missing, f"rules hit without a deviation record in docs/misra-deviations.md: {missing}\n" \
        + misra.table(rep)
    over = {r: (n, dev[r]["count"]) for r, n in counts.items() if n > dev[r]["count"]}
    assert not over, f"rules above their recorded count (found, recorded): {over}\n" + misra.table(rep)
