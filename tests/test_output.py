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


def hashed_tree(version: str, names=("apo_a.c", "apo_a.h")) -> dict[str, str]:
    """A tree whose manifest records each file's SHA-256 and its own (that of its text with its
    own digest zeroed), as apogen's does; computed here with hashlib."""
    import hashlib

    files = {n: f"/* {n} {version} */\n" for n in names}
    digests = {n: hashlib.sha256(t.encode()).hexdigest() for n, t in sorted(files.items())}
    zero = "0" * 64
    text = json.dumps({"generator": "apogen test", "files": sorted([*files, "manifest.json"]),
                       "sha256": {**digests, "manifest.json": zero}}) + "\n"
    own = hashlib.sha256(text.encode()).hexdigest()
    files["manifest.json"] = text.replace(zero, own)
    return files


def _tamper_manifest(out: Path, name: str) -> None:
    m = json.loads((out / "manifest.json").read_text())
    m["files"].append(name)
    (out / "manifest.json").write_text(json.dumps(m) + "\n")


@pytest.mark.parametrize("name", ["../precious.txt", "ABS", "sub/apo_x.c", "..", ""])
def test_a_manifest_naming_anything_but_a_file_of_the_folder_is_refused(tmp_path, name):
    """The manifest is untrusted input: a name outside the folder stops the run, nothing changes."""
    precious = tmp_path / "precious.txt"
    precious.write_text("keep me\n")
    if name == "ABS":
        name = str(precious)
    out = tmp_path / "gen"
    output.write_tree(tree("1"), out)  # an old-style manifest, without digests
    m = json.loads((out / "manifest.json").read_text())
    m["files"].append(name)
    (out / "manifest.json").write_text(json.dumps(m) + "\n")
    before = ours(out, tree("1"))
    with pytest.raises(OutputError, match="not a file name inside"):
        output.write_tree(tree("2", names=("apo_b.c",)), out)
    assert precious.read_text() == "keep me\n"
    assert ours(out, tree("1")) == before and not (out / "apo_b.c").exists()


def test_a_file_the_user_edited_is_refused_and_nothing_changes(tmp_path):
    out = tmp_path / "gen"
    output.write_tree(hashed_tree("1"), out)
    (out / "apo_a.h").write_text("/* my fix */\n")
    for new in (hashed_tree("2"), hashed_tree("2", names=("apo_a.c",))):  # overwritten, or removed
        with pytest.raises(OutputError, match=r"apo_a.h was changed after apogen wrote it"):
            output.write_tree(new, out)
        assert (out / "apo_a.h").read_text() == "/* my fix */\n"
        assert (out / "apo_a.c").read_text() == "/* apo_a.c 1 */\n"
    (out / "apo_a.h").write_text("/* apo_a.h 1 */\n")  # restored: apogen's bytes again
    output.write_tree(hashed_tree("2"), out)
    assert (out / "apo_a.h").read_text() == "/* apo_a.h 2 */\n"


def test_a_hand_edited_manifest_makes_nothing_ours(tmp_path):
    """Listing the user's important.c in apogen's manifest does not let a later run remove it."""
    out = tmp_path / "gen"
    output.write_tree(hashed_tree("1"), out)
    (out / "important.c").write_text("int flight(void);\n")
    _tamper_manifest(out, "important.c")
    with pytest.raises(OutputError, match="manifest.json was changed after apogen wrote it"):
        output.write_tree(hashed_tree("2"), out)
    assert (out / "important.c").read_text() == "int flight(void);\n"
    assert (out / "apo_a.c").read_text() == "/* apo_a.c 1 */\n"


def test_a_symbolic_link_is_never_written_through_or_removed(tmp_path):
    outside = tmp_path / "outside.c"
    outside.write_text("mine\n")
    out = tmp_path / "gen"
    output.write_tree(tree("1"), out)
    (out / "apo_a.h").unlink()
    (out / "apo_a.h").symlink_to(outside)
    with pytest.raises(OutputError, match="symbolic link"):
        output.write_tree(tree("2", names=("apo_a.c",)), out)
    assert (out / "apo_a.h").is_symlink() and outside.read_text() == "mine\n"


def _write_version(job):
    out, version, delay = job
    import time

    time.sleep(delay)
    try:
        output.write_tree(hashed_tree(version, names=("apo_a.c", "apo_b.c", "apo_c.c")), Path(out))
        return 0
    except OutputError:
        return 2


def test_concurrent_writes_into_one_folder_each_leave_a_whole_set(tmp_path):
    """Twelve processes write two versions into one folder at once: every run succeeds (the
    lock serialises them) and the folder then holds one whole set, with no staging left."""
    import multiprocessing

    out = tmp_path / "gen"
    jobs = [(str(out), str(i % 2), 0.002 * (i % 3)) for i in range(12)]
    with multiprocessing.get_context("fork").Pool(6) as pool:
        codes = pool.map(_write_version, jobs)
    assert codes == [0] * 12
    names = ("apo_a.c", "apo_b.c", "apo_c.c")
    assert ours(out, hashed_tree("0", names)) in (hashed_tree("0", names), hashed_tree("1", names))
    assert not (out / output.STAGING).exists()
    version = (out / "apo_a.c").read_text().split()[2]
    assert output.diff_tree(hashed_tree(version, names), out) == []


def test_the_root_folder_is_refused(tmp_path):
    with pytest.raises(OutputError, match="root"):
        output.check_out(Path("/"))


def test_owned_folder_keeps_the_users_files_and_records_its_own(tmp_path):
    out = tmp_path / "camp"
    out.mkdir()
    (out / "histograms.png").write_bytes(b"my picture")
    (out / "summary.json").write_text("{\"mine\": 1}\n")
    with output.OwnedFolder(out) as f:
        for name in ("histograms.png", "summary.json"):
            with pytest.raises(OutputError, match=f"{name} exists and was not written by apogen"):
                f.claim(["samples.csv", name])
        f.claim(["samples.csv", "other.png"])
        f.write_text("samples.csv", "id\n")
        f.append_text("samples.csv", "0\n")
    assert (out / "histograms.png").read_bytes() == b"my picture"
    assert (out / "summary.json").read_text() == "{\"mine\": 1}\n"
    with output.OwnedFolder(out) as f:
        assert f.owned("samples.csv") and not f.owned("summary.json")
        f.write_text("samples.csv", "id\n1\n")  # apogen's own, unchanged: may be overwritten
    (out / "samples.csv").write_text("edited\n")
    with output.OwnedFolder(out) as f, pytest.raises(OutputError, match="changed after apogen wrote it"):
        f.claim(["samples.csv"])
    assert (out / "samples.csv").read_text() == "edited\n"


def test_owned_folder_a_refusal_leaves_nothing_and_modes_follow_the_umask(tmp_path):
    made = tmp_path / "a" / "b"
    with pytest.raises(OutputError):
        with output.OwnedFolder(made) as f:
            f.claim(["../x"])
    assert not (tmp_path / "a").exists()
    old = os.umask(0o022)
    try:
        with output.OwnedFolder(made) as f:
            f.write_text("summary.json", "{}\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE((made / "summary.json").stat().st_mode) == 0o644
    assert stat.S_IMODE(made.stat().st_mode) == 0o755


def test_owned_folder_a_second_command_on_the_folder_stops(tmp_path):
    out = tmp_path / "camp"
    with output.OwnedFolder(out, what="campaign"):
        with pytest.raises(OutputError, match="in use by another apogen run"):
            with output.OwnedFolder(out, what="campaign"):
                pass
    with output.OwnedFolder(out):  # free again
        pass


def test_a_file_target_is_checked_before_any_work(tmp_path):
    with pytest.raises(OutputError, match="is a folder"):
        output.check_file_target(tmp_path)
    with pytest.raises(OutputError, match="does not exist"):
        output.check_file_target(tmp_path / "missing" / "x.json")
    with pytest.raises(OutputError, match="cannot be written"):
        output.check_file_target("/proc/apogen-test.json")
    assert output.check_file_target(tmp_path / "x.json") == tmp_path / "x.json"
    assert not (tmp_path / "x.json").exists()
