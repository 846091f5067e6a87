"""Output safety (apogen.output): the user's files survive, stale files go, a kill at any instant
leaves the old set or the new one, modes follow the umask, bad folders are refused up front."""
import json
import os
import shutil
import stat
from pathlib import Path

import pytest

from apogen import output
from apogen.errors import OutputError


def tree(version: str, names=("apo_a.c", "apo_a.h")) -> dict[str, str]:
    """A small generated tree whose manifest lists its files, as apogen's does."""
    files = {n: f"/* {n} {version} */\n" for n in names}
    files["manifest.json"] = json.dumps({"generator": "apogen test", "version": version,
                                         "files": sorted([*files, "manifest.json"])}) + "\n"
    return files


def ours(out: Path, names) -> dict[str, str]:
    return {n: (out / n).read_text() for n in names if (out / n).is_file()}


def test_the_users_files_in_the_output_folder_survive(tmp_path):
    out = tmp_path / "fsw"
    (out / "src").mkdir(parents=True)
    (out / "notes.txt").write_text("mine\n")
    (out / "src" / "main.c").write_text("int main(void) { return 0; }\n")
    output.write_tree(tree("1"), out)
    output.write_tree(tree("2", names=("apo_a.c",)), out)
    assert (out / "notes.txt").read_text() == "mine\n"
    assert (out / "src" / "main.c").read_text().startswith("int main")
    assert not (out / "apo_a.h").exists()  # written by the first generation, not made by the second
    assert sorted(p.name for p in out.iterdir()) == ["apo_a.c", "manifest.json", "notes.txt", "src"]


def test_a_file_apogen_did_not_write_is_never_overwritten(tmp_path):
    out = tmp_path / "fsw"
    out.mkdir()
    (out / "apo_a.c").write_text("my own apo_a.c\n")
    with pytest.raises(OutputError, match="apo_a.c exists and was not written by apogen"):
        output.write_tree(tree("1"), out)
    assert [p.name for p in out.iterdir()] == ["apo_a.c"]
    assert (out / "apo_a.c").read_text() == "my own apo_a.c\n"


def test_a_foreign_manifest_does_not_make_its_files_ours(tmp_path):
    out = tmp_path / "fsw"
    out.mkdir()
    (out / "manifest.json").write_text(json.dumps({"files": ["notes.txt"]}))
    (out / "notes.txt").write_text("mine\n")
    with pytest.raises(OutputError, match="manifest.json exists and was not written by apogen"):
        output.write_tree(tree("1"), out)
    assert (out / "notes.txt").read_text() == "mine\n"


def test_unchanged_files_keep_their_modification_time(tmp_path):
    out = tmp_path / "gen"
    output.write_tree(tree("1"), out)
    os.utime(out / "apo_a.c", (1e9, 1e9))
    files = tree("1")
    files["apo_a.h"] = "/* changed */\n"
    res = output.write_tree(files, out)
    assert res["written"] == ["apo_a.h"] and "apo_a.c" in res["unchanged"]
    assert (out / "apo_a.c").stat().st_mtime == 1e9


def test_modes_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        out = tmp_path / "new" / "gen"
        output.write_tree(tree("1"), out)
        assert stat.S_IMODE(out.stat().st_mode) == 0o750
        assert stat.S_IMODE((out / "apo_a.c").stat().st_mode) == 0o640
        existing = tmp_path / "existing"
        existing.mkdir(mode=0o755)
        os.chmod(existing, 0o755)
        output.write_tree(tree("1"), existing)
        assert stat.S_IMODE(existing.stat().st_mode) == 0o755  # the folder keeps its own mode
    finally:
        os.umask(old)


class Killed(BaseException):
    pass


def _kill_after(monkeypatch, k: int) -> list[int]:
    """Make the k-th file-system operation of apogen.output raise (a kill at that instant)."""
    count = [0]

    def wrap(fn):
        def f(*a, **kw):
            count[0] += 1
            if count[0] == k:
                raise Killed()
            return fn(*a, **kw)
        return f

    monkeypatch.setattr(output.os, "replace", wrap(os.replace))
    monkeypatch.setattr(output.os, "fsync", wrap(os.fsync))
    monkeypatch.setattr(output.shutil, "rmtree", wrap(shutil.rmtree))
    monkeypatch.setattr(Path, "unlink", wrap(Path.unlink))
    monkeypatch.setattr(Path, "mkdir", wrap(Path.mkdir))
    monkeypatch.setattr(Path, "write_text", wrap(Path.write_text))
    return count


def test_a_kill_at_any_instant_leaves_the_old_set_or_the_new_one(tmp_path, monkeypatch):
    old, new = tree("1", names=("apo_a.c", "apo_a.h", "apo_b.c")), tree("2", names=("apo_a.c", "apo_c.c"))
    names = set(old) | set(new)
    total = None
    k = 1
    while total is None or k <= total:
        out = tmp_path / f"k{k}"
        output.write_tree(old, out)
        (out / "user.txt").write_text("mine\n")
        with monkeypatch.context() as m:
            count = _kill_after(m, k)
            try:
                output.write_tree(new, out)
                total = count[0]  # the number of operations of an uninterrupted write
            except Killed:
                pass
        seen = ours(out, names)
        assert seen in (old, new) or (out / output.STAGING / output.PLAN).is_file(), f"kill at operation {k}"
        if not (out / output.STAGING / output.PLAN).is_file():
            assert seen in (old, new), f"kill at operation {k}: a mixed set with no plan to complete it"
        output.recover(out)  # what the next run does first
        assert ours(out, names) in (old, new), f"kill at operation {k}"
        assert not (out / output.STAGING).exists()
        assert (out / "user.txt").read_text() == "mine\n"
        output.write_tree(new, out)
        assert ours(out, names) == new
        k += 1
    assert total >= 6


def test_check_names_only_apogens_files(tmp_path):
    out = tmp_path / "gen"
    output.write_tree(tree("1", names=("apo_a.c", "apo_b.c")), out)
    (out / "user.c").write_text("/* mine */\n")
    assert output.diff_tree(tree("1", names=("apo_a.c", "apo_b.c")), out) == []
    d = output.diff_tree(tree("2", names=("apo_a.c",)), out)
    assert any(x.startswith("differs: apo_a.c") for x in d)
    assert "not generated any more (stale file): apo_b.c" in d
    assert not any("user.c" in x for x in d)
    (out / "apo_a.c").unlink()
    assert "missing: apo_a.c" in output.diff_tree(tree("1", names=("apo_a.c", "apo_b.c")), out)


def test_bad_output_folders_are_refused_and_nothing_is_created(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("keep me\n")
    with pytest.raises(OutputError, match="is an existing file"):
        output.check_out(f)
    with pytest.raises(OutputError, match="which is a file"):
        output.check_out(f / "sub")
    with pytest.raises(OutputError, match="not writable"):
        output.check_out(Path("/proc/apogen-test-out"))  # no one, root included, creates files in /proc
    assert f.read_text() == "keep me\n" and sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]
    new = tmp_path / "x" / "y"
    assert output.check_out(new) == new and not (tmp_path / "x").exists()
