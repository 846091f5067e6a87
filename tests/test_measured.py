"""The measurement record (apogen.measured): what ``apogen validate --record`` and the flight
measurement (``python3 -m apogen.harness.flight --record``) found of each function, carried into
the manifest by ``apogen generate`` only while the function's C is the code that was measured.

The committed tree must carry a current measurement of every function: a change to the generated
C without measuring it again fails here. That the recorded numbers are what the harness measures
is checked where they are measured: the flight test compares the recorded stack and code bytes
with a fresh build (tests/test_flight.py), and the slow test below runs the validation again."""
import json

import pytest

from conftest import GENERATED
from apogen import measured
from apogen.cli import main
from apogen.config import Config
from apogen.errors import ConfigError
from apogen.pipeline import render

MANIFEST = json.loads((GENERATED / "manifest.json").read_text())


def _cwh(record=None) -> dict:
    return {f["name"]: f for f in json.loads(render(Config(), ["cwh"], record=record)["manifest.json"])["functions"]}


def test_a_measurement_of_the_same_code_is_carried_and_of_other_code_is_not():
    bare = _cwh()
    digest = bare["apo_cwh_stm"]["measured"]["code_sha256"]
    assert bare["apo_cwh_stm"]["measured"]["accuracy"] is None
    assert "apogen validate --record" in bare["apo_cwh_stm"]["measured"]["accuracy_note"]
    acc = {"code_sha256": digest, "max_error": 1.5e-12, "target": 1e-10}
    stale = {"code_sha256": "0" * 64, "targets": {"host": {"stack_bytes": 1, "code_bytes": 2}}}
    got = _cwh({"functions": {"apo_cwh_stm": {"accuracy": acc, "resources": stale}}})["apo_cwh_stm"]["measured"]
    assert got["accuracy"] == {"max_error": 1.5e-12, "target": 1e-10}
    assert got["resources"] is None and "other code" in got["resources_note"]
    # the digests differ between functions and follow the precision
    assert len({f["measured"]["code_sha256"] for f in bare.values()}) == len(bare)
    fl = json.loads(render(Config(precision="float"), ["cwh"])["manifest.json"])["functions"][0]
    assert fl["measured"]["code_sha256"] != digest


def test_update_keeps_the_other_part_and_generate_keeps_the_record(tmp_path):
    out = tmp_path / "gen"
    main(["generate", "--only", "cwh", "--out", str(out), "--quiet"])
    digest = json.loads((out / "manifest.json").read_text())["functions"][0]["measured"]["code_sha256"]
    measured.update(out, "accuracy", {"apo_cwh_stm": {"code_sha256": digest, "max_error": 2e-12}})
    measured.update(out, "resources", {"apo_cwh_stm": {"code_sha256": digest, "targets": {}}})
    rec = measured.read(out)["functions"]["apo_cwh_stm"]
    assert rec["accuracy"]["max_error"] == 2e-12 and rec["resources"]["targets"] == {}
    with pytest.raises(ValueError):
        measured.update(out, "accuracy", {"apo_cwh_stm": {"max_error": 1.0}})  # no digest
    assert main(["generate", "--only", "cwh", "--out", str(out), "--quiet"]) == 0
    assert (out / measured.RECORD).is_file()
    m = json.loads((out / "manifest.json").read_text())["functions"][0]["measured"]
    assert m["accuracy"] == {"max_error": 2e-12}
    assert main(["generate", "--only", "cwh", "--out", str(out), "--check"]) == 0
    assert "| `apo_cwh_stm` | 1e-10 | 2.0e-12 |" in (out / "README.md").read_text()


def test_a_broken_record_is_one_line_and_exit_2(tmp_path, capsys):
    out = tmp_path / "gen"
    out.mkdir()
    (out / measured.RECORD).write_text("{not json")
    with pytest.raises(ConfigError, match="not valid JSON"):
        measured.read(out)
    assert main(["generate", "--only", "cwh", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and measured.RECORD in err[0] and not (out / "manifest.json").exists()
    (out / measured.RECORD).write_text("[1, 2]")
    with pytest.raises(ConfigError, match="not a measurement record"):
        measured.read(out)


def test_the_committed_tree_carries_a_current_measurement_of_every_function():
    for f in MANIFEST["functions"]:
        m = f["measured"]
        assert m["accuracy"] is not None, (f["name"], m.get("accuracy_note"))
        assert m["resources"] is not None, (f["name"], m.get("resources_note"))
        a = m["accuracy"]
        assert a["within_target"] and a["max_error"] is not None, (f["name"], a)
        assert a["max_error"] <= f["accuracy"]["target"] == a["target"], (f["name"], a)
        assert a["comparisons"] > 0 and all(r["reference"] and r["cases"] > 0 for r in a["rows"]), f["name"]
        flight = {"double": "m7", "float": "m4f"}[MANIFEST["precision"]]
        assert set(m["resources"]["targets"]) == {flight, "host"}, f["name"]
        for t, c in m["resources"]["targets"].items():
            # a leaf function may need no frame at all (stack 0)
            assert c["stack_bytes"] >= 0 and c["code_bytes"] > 0 and c["stack_kind"] == "static", (f["name"], t)


@pytest.mark.slow
def test_the_recorded_errors_are_what_validate_measures():
    """validate again, with the recorded command's cases and seed: the same largest errors (within
    a factor 2 for a libm other than the recording machine's; the rows are deterministic)."""
    from apogen.harness.check import validate as V

    cmd = MANIFEST["functions"][0]["measured"]["accuracy"]["command"].split()
    cases, seed = int(cmd[cmd.index("--cases") + 1]), int(cmd[cmd.index("--seed") + 1])
    rows = V.run(("double",), cases, seed, GENERATED, extra_saa=False)
    fresh = V.measurements(rows, MANIFEST, "")
    for f in MANIFEST["functions"]:
        old, new = f["measured"]["accuracy"]["max_error"], fresh[f["name"]]["max_error"]
        assert new <= 2 * old + 1e-300 and old <= 2 * new + 1e-300, (f["name"], old, new)
