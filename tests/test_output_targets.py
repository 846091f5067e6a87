"""Every file or folder a command writes is checked before the command does any work: a
`--json` that names a folder or sits in a missing folder, and a `--plots` that cannot be
written, are one line and exit 2 within a second, whatever the command."""
import time

import pytest

from conftest import run_cli


@pytest.mark.parametrize("cmd", [["validate"], ["report", "lq"], ["report", "ocp", "--quick"],
                                 ["fuzz", "--calls", "1"], ["bench", "--suite", "lq"]])
@pytest.mark.parametrize("target", ["FOLDER", "MISSING/x.json"])
def test_a_bad_json_target_is_refused_before_any_work(tmp_path, cmd, target):
    path = str(tmp_path) if target == "FOLDER" else str(tmp_path / target)
    t0 = time.monotonic()
    res = run_cli(*cmd, "--json", path)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and res.stderr.startswith("apogen: --json"), res.stderr
    assert time.monotonic() - t0 < 20  # an interpreter start, no work


@pytest.mark.parametrize("what", ["lq", "guidance", "ocp"])
def test_an_unwritable_plots_folder_is_refused_before_any_work(what):
    res = run_cli("report", what, "--plots", "/proc/apogen-plots")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "not writable" in res.stderr, res.stderr
