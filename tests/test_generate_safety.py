"""`apogen generate` as a flight repository would meet it: a manifest edited by hand or merged
from elsewhere never makes apogen touch a file outside its folder or one the user changed, and
concurrent runs into one folder leave a whole, current tree."""
import json
import subprocess
import sys

import pytest

from conftest import ROOT, run_cli


def _one_line_exit_2(res):
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("apogen: ") and "Traceback" not in res.stderr, res.stderr


def test_a_manifest_listing_a_file_outside_the_folder_removes_nothing(tmp_path):
    precious = tmp_path / "precious.txt"
    precious.write_text("flight notes\n")
    gen = tmp_path / "gen"
    assert run_cli("generate", "--quiet", "--only", "cwh", "--out", str(gen)).returncode == 0
    m = json.loads((gen / "manifest.json").read_text())
    assert set(m["sha256"]) == set(m["files"])  # every file's digest is recorded
    m["files"].append("../precious.txt")
    (gen / "manifest.json").write_text(json.dumps(m, indent=2) + "\n")
    before = {p.name: p.read_bytes() for p in gen.iterdir()}
    res = run_cli("generate", "--only", "lq_cwh", "--out", str(gen))  # would remove cwh's files
    _one_line_exit_2(res)
    assert precious.read_text() == "flight notes\n"
    assert {p.name: p.read_bytes() for p in gen.iterdir()} == before


def test_a_generated_file_the_user_edited_stops_generate(tmp_path):
    gen = tmp_path / "gen"
    assert run_cli("generate", "--quiet", "--only", "cwh", "--out", str(gen)).returncode == 0
    c = gen / "apo_cwh.c"
    c.write_text(c.read_text() + "/* a local patch */\n")
    res = run_cli("generate", "--only", "cwh", "--out", str(gen))
    _one_line_exit_2(res)
    assert "apo_cwh.c was changed after apogen wrote it" in res.stderr
    assert c.read_text().endswith("/* a local patch */\n")


def test_generate_refuses_the_root_folder():
    _one_line_exit_2(run_cli("generate", "--only", "cwh", "--out", "/"))


@pytest.mark.slow
def test_twenty_concurrent_generate_runs_into_one_folder(tmp_path):
    """Each run exits 0 (or 2 with one line); the folder then passes --check."""
    gen = tmp_path / "gen"
    assert run_cli("generate", "--quiet", "--only", "cwh", "--out", str(tmp_path / "warm")).returncode == 0
    procs = [subprocess.Popen([sys.executable, "-m", "apogen", "generate", "--only", "cwh", "--out", str(gen)],
                              cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for _ in range(20)]
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode in (0, 2), err
        assert "Traceback" not in err
        if p.returncode == 2:
            assert len(err.strip().splitlines()) == 1, err
    res = run_cli("generate", "--check", "--only", "cwh", "--out", str(gen))
    assert res.returncode == 0, res.stderr
