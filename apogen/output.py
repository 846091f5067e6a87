"""Writing into folders that may hold the user's own files.

Two kinds of folder, one rule: apogen writes, overwrites or removes only a file it wrote itself
and whose bytes are still the bytes it wrote. Anything else stops the command with one line
before anything changes.

**A generated tree** (``write_tree``: ``apogen generate``, ``apogen.generate``). The folder's
``manifest.json`` lists the files of the generation (``files``) and their SHA-256 (``sha256``;
its own entry is the digest of the manifest with that entry zeroed, so a hand-edited manifest is
seen too):

* a listed name must be one plain file name inside the folder: no separator, no ``..``, no
  absolute path, no symbolic link;
* a file of the same name that apogen did not write, or that was edited since, stops the
  generation before anything changes;
* files the previous generation wrote and this one does not make are removed;
* unchanged files are left alone (their modification times too, so builds do not redo them);
* new files get the modes the umask gives, and the folder keeps its own;
* one run at a time per folder: a run takes an exclusive lock on the folder (``flock``) and a
  second run waits for it (``--check`` takes a shared lock, so it never reads a half-moved set);
* a kill at any instant leaves the old set or the new one. The new files are first written
  into ``.apogen-staging/`` inside the folder; a plan file written last (by an atomic rename)
  is the commit point. Before it, the folder still holds the old set untouched, and the next
  run discards the staging folder. After it, the folder is moved to the new set by renames, and
  a run that finds a plan completes them first (``recover``).

**A results folder** (``OwnedFolder``: ``campaign --out``, ``simulate --out``, ``report
--plots``). The files apogen wrote are recorded with their SHA-256 in ``.apogen-record.json`` in
the folder; each file is written whole (a temporary file renamed), with the modes the umask
gives; a second command on the same folder stops with one line; a folder made by a command that
then refused is removed again.
"""
from __future__ import annotations

import contextlib
import difflib
import fcntl
import hashlib
import io
import json
import os
import shutil
from pathlib import Path

from apogen.errors import OutputError

STAGING = ".apogen-staging"
PLAN = ".plan.json"
MANIFEST = "manifest.json"
#: the record of an OwnedFolder: name -> SHA-256 of the files apogen wrote there
RECORD = ".apogen-record.json"
_ZERO = "0" * 64


def sha256(data: bytes | str) -> str:
    return hashlib.sha256(data.encode("utf-8") if isinstance(data, str) else data).hexdigest()


def manifest_digest(text: str, own: str) -> str:
    """The digest a manifest records for itself: that of its text with its own digest ``own``
    replaced by zeros (``emit.render`` writes it; ``write_tree`` checks it)."""
    return sha256(text.replace(f'"{MANIFEST}": "{own}"', f'"{MANIFEST}": "{_ZERO}"', 1))


def plain_name(name: object) -> bool:
    """Whether ``name`` is one plain file name: no separator, no ``..``, not absolute, not hidden
    by a NUL byte."""
    return (isinstance(name, str) and name not in ("", ".", "..") and "/" not in name and "\\" not in name
            and "\0" not in name and os.sep not in name and not (os.altsep and os.altsep in name))


def _is_root(path: Path) -> bool:
    return path == Path(path.anchor)


def check_out(out: Path) -> Path:
    """Refuse an output folder that is an existing file, the file system's root or cannot be
    written, before any work. Returns the absolute path. Nothing is created."""
    out = Path(os.path.abspath(out))
    if _is_root(out):
        raise OutputError(f"output folder {out} is the file system's root; give apogen a folder of its own")
    probe_dir = out
    while not probe_dir.exists():
        if probe_dir.parent == probe_dir:
            break
        probe_dir = probe_dir.parent
    if probe_dir.exists() and not probe_dir.is_dir():
        what = "is an existing file" if probe_dir == out else f"is inside {probe_dir}, which is a file"
        raise OutputError(f"output folder {out} {what}")
    try:
        _probe(probe_dir)
    except OSError as exc:
        where = "" if probe_dir == out else f" ({probe_dir} cannot be written)"
        raise OutputError(f"output folder {out} is not writable{where}: {exc.strerror or exc}") from None
    return out


def check_file_target(path, what: str = "--json") -> Path:
    """Refuse, before any work, a file to be written that is an existing folder, whose folder is
    missing or a file, or cannot be written there. Returns the absolute path; nothing is created."""
    p = Path(os.path.abspath(path))
    if p.is_dir():
        raise OutputError(f"{what} {path}: is a folder; give a file name")
    parent = p.parent
    if not parent.is_dir():
        why = "is a file" if parent.exists() else "does not exist"
        raise OutputError(f"{what} {path}: its folder {parent} {why}")
    try:
        _probe(parent)
    except OSError as exc:
        raise OutputError(f"{what} {path}: cannot be written there ({exc.strerror or exc})") from None
    return p


def _probe(folder: Path) -> None:
    """Create and remove a file in ``folder`` (an OSError if it cannot be written: permissions
    are not enough to tell, root ignores them and a read-only mount does not)."""
    probe = folder / f".apogen-probe-{os.getpid()}"
    os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
    os.unlink(probe)


def _write_new(path: Path, data: bytes) -> None:
    """Write ``data`` to the new file ``path`` (modes from the umask), synced."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    with os.fdopen(fd, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())


def _replace(path: Path, data: bytes) -> None:
    """Replace ``path`` by a file holding ``data``, whole: a temporary file beside it, renamed."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        tmp.unlink()
    except FileNotFoundError:
        pass
    try:
        _write_new(tmp, data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_file(path, text: str | bytes) -> Path:
    """Write a file the user named (``--json FILE``) whole, with the modes the umask gives."""
    p = Path(path)
    _replace(p, text.encode("utf-8") if isinstance(text, str) else text)
    return p


@contextlib.contextmanager
def _locked(folder: Path, shared: bool = False, wait: bool = True, what: str = "apogen", on_wait=None):
    """An ``flock`` on the folder itself for the duration; busy and not ``wait``: OutputError,
    else ``on_wait()`` is called once and the lock waited for."""
    fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    try:
        mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
        try:
            fcntl.flock(fd, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            if not wait:
                raise OutputError(f"{folder} is in use by another apogen run ({what}); wait for it to end "
                                  "or choose another folder") from None
            if on_wait is not None:
                on_wait()
            fcntl.flock(fd, mode)
        yield
    finally:
        os.close(fd)


# -- generated trees ------------------------------------------------------------------------------

def _read_manifest(out: Path) -> dict | None:
    try:
        m = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(m, dict) or not str(m.get("generator", "")).startswith("apogen"):
        return None
    return m


def _previous(out: Path) -> tuple[set[str], dict[str, str]]:
    """The names apogen wrote into ``out`` last time (from its manifest) and their recorded
    digests (empty for a generation that did not record them). A manifest that lists a name
    outside the folder is refused: nothing it names is touched."""
    m = _read_manifest(out)
    if m is None:
        return set(), {}
    if "files" in m:
        names = m["files"]
        if not isinstance(names, list):
            raise OutputError(f"{out / MANIFEST}: its `files` is not a list of names; restore or remove it")
    else:  # generations before the manifest listed its files
        fams = {f.get("family") for f in m.get("functions", []) if isinstance(f, dict)}
        names = (["apo_status.h", "apogen.mk", "apogen.cmake", MANIFEST, "README.md"]
                 + [f"apo_{x}.{ext}" for x in sorted(fams) if isinstance(x, str) for ext in ("c", "h")])
    for n in names:
        if not plain_name(n):
            raise OutputError(f"{out / MANIFEST} lists {n!r}, which is not a file name inside {out}; "
                              "nothing was changed (restore the manifest or remove it)")
    digests = m.get("sha256", {})
    if not isinstance(digests, dict):
        digests = {}
    digests = {k: v for k, v in digests.items() if k in names and isinstance(v, str)}
    if digests and _edited(out, MANIFEST, digests):
        raise OutputError(f"{out / MANIFEST} was changed after apogen wrote it (its SHA-256 is not the one it "
                          "records); restore it or remove it; nothing was changed")
    return set(names), digests


def _edited(out: Path, name: str, digests: dict[str, str]) -> bool:
    """Whether apogen's file ``name`` in ``out`` no longer holds the bytes recorded for it."""
    want = digests.get(name)
    if want is None:
        return bool(digests)  # a listed file with no digest, in a manifest that records them
    data = (out / name).read_bytes()
    if name == MANIFEST:
        return manifest_digest(data.decode("utf-8", "replace"), want) != want
    return sha256(data) != want


def _refuse_unsafe(out: Path, names) -> None:
    for n in sorted(names):
        p = out / n
        if p.is_symlink():
            raise OutputError(f"{p} is a symbolic link; apogen writes and removes only plain files, "
                              "nothing was changed")
        if p.exists() and not p.is_file():
            raise OutputError(f"{p} is not a plain file; nothing was changed")


def check_tree(out: Path) -> Path:
    """``check_out``, and for a folder that holds a generation: its manifest names only files of
    the folder, and none of apogen's files there was changed since it was written. Before any
    work (``write_tree`` checks again under the lock). Returns the absolute path."""
    out = check_out(out)
    if out.is_dir():
        ours, digests = _previous(out)
        _refuse_unsafe(out, ours)
        edited = sorted(n for n in ours if (out / n).is_file() and _edited(out, n, digests))
        if edited:
            raise OutputError(f"{out / edited[0]} was changed after apogen wrote it (its SHA-256 is not the one in "
                              f"{MANIFEST}); move it away or restore it; nothing was changed")
    return out


def recover(out: Path) -> str | None:
    """Finish or discard an interrupted write in ``out``; returns what was done, or None."""
    staging = Path(out) / STAGING
    if not staging.is_dir():
        return None
    plan_file = staging / PLAN
    try:
        plan = json.loads(plan_file.read_text(encoding="utf-8"))
        ok = (isinstance(plan, dict) and all(plain_name(n) for k in ("write", "remove")
                                               for n in plan.get(k, [])))
    except (OSError, ValueError):
        plan, ok = None, False
    if plan is None or not ok:
        shutil.rmtree(staging, ignore_errors=True)
        return "discarded an interrupted generation (the folder kept the previous one)"
    _apply(Path(out), staging, plan)
    return "completed an interrupted generation"


def _apply(out: Path, staging: Path, plan: dict) -> None:
    for name in plan["write"]:
        src = staging / name
        if src.exists():
            os.replace(src, out / name)
    for name in plan["remove"]:
        try:
            (out / name).unlink()
        except FileNotFoundError:
            pass
    (staging / PLAN).unlink()
    shutil.rmtree(staging, ignore_errors=True)


def write_tree(files: dict[str, str], out: Path, on_wait=None) -> dict[str, list[str]]:
    """Write ``files`` (name -> text) into ``out`` under the rules above. Returns the names
    written, unchanged and removed. Raises OutputError (nothing changed) on a name clash with
    a file apogen did not write or that was edited since. Another run holding the folder is
    waited for (``on_wait()`` is called first)."""
    out = check_out(out)
    bad = [n for n in files if not plain_name(n)]
    if bad:
        raise OutputError(f"cannot write {bad[0]!r}: not a file name inside {out}")
    out.mkdir(parents=True, exist_ok=True)
    with _locked(out, on_wait=on_wait):
        recover(out)
        ours, digests = _previous(out)
        _refuse_unsafe(out, set(files) | ours)
        foreign = sorted(n for n in files if (out / n).exists() and n not in ours)
        if foreign:
            raise OutputError(f"{out / foreign[0]} exists and was not written by apogen "
                              f"(not in {out / MANIFEST}); move it away or choose another output folder")
        write, same = [], []
        for name, text in files.items():
            try:
                unchanged = (out / name).read_text(encoding="utf-8") == text
            except (OSError, UnicodeDecodeError):
                unchanged = False
            (same if unchanged else write).append(name)
        remove = sorted(n for n in ours - set(files) if (out / n).is_file())
        edited = sorted(n for n in [*write, *remove] if (out / n).is_file() and _edited(out, n, digests))
        if edited:
            raise OutputError(f"{out / edited[0]} was changed after apogen wrote it (its SHA-256 is not the one in "
                              f"{MANIFEST}); move it away or restore it; nothing was changed")
        if write or remove:
            staging = out / STAGING
            staging.mkdir()
            # the manifest goes last, so that a half-moved set never shows the new one's manifest
            write.sort(key=lambda n: n == MANIFEST)
            for name in write:
                _write_new(staging / name, files[name].encode("utf-8"))
            plan = {"write": write, "remove": remove}
            tmp = staging / f"{PLAN}.tmp"
            tmp.write_text(json.dumps(plan), encoding="utf-8")
            os.replace(tmp, staging / PLAN)  # the commit point
            _apply(out, staging, plan)
    return {"written": sorted(write), "unchanged": sorted(same), "removed": remove}


def diff_tree(files: dict[str, str], out: Path, context: int = 1, max_lines: int = 20) -> list[str]:
    """A short summary of how the folder ``out`` differs from ``files`` ([] if equal). Only
    apogen's own files count: the user's other files in the folder are not looked at."""
    out = Path(out)
    lines: list[str] = []
    with (_locked(out, shared=True) if out.is_dir() else contextlib.nullcontext()):
        if (out / STAGING).is_dir():
            lines.append(f"interrupted generation pending in {out / STAGING} (run `apogen generate`)")
        previous, _ = _previous(out) if out.is_dir() else (set(), {})
        present = {n for n in set(files) | previous if (out / n).is_file()}
        for name in sorted(set(files) | present):
            if name not in present:
                lines.append(f"missing: {name}")
                continue
            if name not in files:
                lines.append(f"not generated any more (stale file): {name}")
                continue
            old = (out / name).read_text(encoding="utf-8", errors="replace")
            if old != files[name]:
                d = list(difflib.unified_diff(old.splitlines(), files[name].splitlines(), f"{out.name}/{name}",
                                              f"generated/{name}", n=context, lineterm=""))
                changed = sum(1 for x in d if x[:1] in "+-" and x[:3] not in ("+++", "---"))
                lines.append(f"differs: {name} ({changed} lines changed)")
                lines.extend("    " + x for x in d[2:2 + max_lines // 2])
    return lines


# -- results folders ------------------------------------------------------------------------------

class OwnedFolder:
    """A results folder apogen writes beside the user's own files::

        with OwnedFolder(out, what="campaign") as folder:
            folder.claim(["summary.json", "samples.csv"])   # before any work
            folder.write_text("summary.json", text)

    Entering makes the folder if missing and locks it (a second command: OutputError, or it
    waits with ``wait``). A name is claimed, written or removed only if it is a plain file name
    and the file is absent or is one apogen wrote here and nobody changed since (its SHA-256 is
    in the folder's record). A file apogen appends to (``append_text``: a log such as a campaign's
    samples) is apogen's while it begins with the bytes recorded: a run killed in the middle of an
    append leaves a longer file, which the next run may continue. If the folder was made on
    entering and nothing was written in it when an exception leaves, it is removed again."""

    def __init__(self, path, *, what: str = "apogen", wait: bool = False):
        self.root = check_out(Path(path))
        self.what, self.wait = what, wait
        self._made: list[Path] = []
        self._record: dict[str, str] = {}
        #: name -> the length the recorded digest covers, for the files appended to
        self._appended: dict[str, int] = {}
        self._lock = None

    # entering and leaving
    def __enter__(self) -> "OwnedFolder":
        p = self.root
        missing = []
        while not p.exists():
            missing.append(p)
            p = p.parent
        for d in reversed(missing):
            try:
                d.mkdir()
            except FileExistsError:
                continue
            self._made.append(d)
        try:
            self._lock = _locked(self.root, wait=self.wait, what=self.what)
            self._lock.__enter__()
            self._record, self._appended = self._read_record()
        except BaseException:
            self._unmake()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if self._lock is not None:
                self._lock.__exit__(None, None, None)
                self._lock = None
        finally:
            if exc_type is not None:
                self._unmake()

    def _unmake(self) -> None:
        """Remove the folders made on entering, if they are still empty."""
        for d in reversed(self._made):
            try:
                d.rmdir()
            except OSError:
                break
        self._made = []

    # the record
    def _read_record(self) -> tuple[dict[str, str], dict[str, int]]:
        try:
            doc = json.loads((self.root / RECORD).read_text(encoding="utf-8"))
        except FileNotFoundError:
            return {}, {}
        except (OSError, ValueError):
            raise OutputError(f"{self.root / RECORD} is not apogen's record of the folder (unreadable); "
                              "restore it or choose another folder") from None
        files = doc.get("files") if isinstance(doc, dict) else None
        if not isinstance(files, dict) or not all(plain_name(k) and isinstance(v, str) for k, v in files.items()):
            raise OutputError(f"{self.root / RECORD} is not apogen's record of the folder; "
                              "restore it or choose another folder")
        appended = doc.get("appended", {})
        if not isinstance(appended, dict):
            appended = {}
        return dict(files), {k: v for k, v in appended.items() if k in files and type(v) is int and v >= 0}

    def _save_record(self) -> None:
        doc = {"generator": "apogen", "note": "the files apogen wrote into this folder, with their SHA-256; "
               "apogen overwrites or removes only these, and only while unchanged",
               "files": dict(sorted(self._record.items()))}
        if self._appended:
            doc["appended"] = dict(sorted(self._appended.items()))
        _replace(self.root / RECORD, (json.dumps(doc, indent=1) + "\n").encode("utf-8"))
        self._made = []  # the folder now holds apogen's files: it stays

    # the rule
    def _check(self, name: str) -> Path:
        return self._verified(name)[0]

    def _verified(self, name: str) -> tuple[Path, bytes | None]:
        """The path of ``name`` and the bytes it holds (None: absent), once the rule allows it."""
        if not plain_name(name) or name == RECORD:
            raise OutputError(f"cannot write {name!r}: not a file name inside {self.root}")
        p = self.root / name
        if p.is_symlink() or (p.exists() and not p.is_file()):
            raise OutputError(f"{p} exists and is not a plain file apogen wrote; move it away or choose "
                              "another folder")
        if p.exists():
            if name not in self._record:
                raise OutputError(f"{p} exists and was not written by apogen; move it away or choose "
                                  "another folder")
            data = p.read_bytes()
            n = self._appended.get(name, len(data))
            if len(data) < n or sha256(data[:n]) != self._record[name]:
                raise OutputError(f"{p} was changed after apogen wrote it; move it away or restore it")
            return p, data
        return p, None

    def claim(self, names) -> None:
        """Check, before any work, that every name may be written; and that the folder can be."""
        for n in names:
            self._check(n)
        try:
            _probe(self.root)
        except OSError as exc:
            raise OutputError(f"{self.root} is not writable: {exc.strerror or exc}") from None

    def owned(self, name: str) -> bool:
        """Whether ``name`` exists and is apogen's unchanged file."""
        try:
            self._check(name)
        except OutputError:
            return False
        return (self.root / name).is_file()

    def path(self, name: str) -> Path:
        if not plain_name(name):
            raise OutputError(f"{name!r}: not a file name inside {self.root}")
        return self.root / name

    # writing
    def write_bytes(self, name: str, data: bytes) -> Path:
        p = self._check(name)
        _replace(p, data)
        self._record[name] = sha256(data)
        self._appended.pop(name, None)
        self._save_record()
        return p

    def write_text(self, name: str, text: str) -> Path:
        return self.write_bytes(name, text.encode("utf-8"))

    def append_text(self, name: str, text: str) -> Path:
        p, old = self._verified(name)
        data = text.encode("utf-8")
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o666)
        with os.fdopen(fd, "ab") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        whole = (old or b"") + data  # the folder is locked: no other apogen run appended meanwhile
        self._record[name] = sha256(whole)
        self._appended[name] = len(whole)
        self._save_record()
        return p

    def savefig(self, fig, name: str, **kw) -> Path:
        """A matplotlib figure as PNG (``savefig`` keywords: dpi, bbox_inches, ...)."""
        buf = io.BytesIO()
        fig.savefig(buf, format="png", **kw)
        return self.write_bytes(name, buf.getvalue())

    def remove(self, name: str) -> None:
        """Remove a file apogen wrote here (unchanged since); absent is no error."""
        p = self._check(name)
        try:
            p.unlink()
        except FileNotFoundError:
            pass
        self._appended.pop(name, None)
        if self._record.pop(name, None) is not None:
            self._save_record()
