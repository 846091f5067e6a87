"""Build the generated C into a Python extension with cffi (API mode).

The generated sources are compiled on their own with the flight flags (warnings are errors),
then linked into the cffi module, whose own wrapper code is compiled with ordinary flags.
Builds are cached by a hash of the sources, the flags and the compiler.
"""
from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import cffi
import numpy as np

from apogen.paths import cache_dir

#: compiled extensions, one folder per digest of the sources, flags and compiler
CACHE = Path(os.environ["APOGEN_BUILD_DIR"]) if os.environ.get("APOGEN_BUILD_DIR") else cache_dir("build")
STRICT_FLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion",
                "-Wdouble-promotion", "-Wshadow"]


class BuildError(RuntimeError):
    pass


def compilers() -> list[str]:
    """gcc always; clang where installed."""
    return [c for c in ("gcc", "clang") if shutil.which(c)]


def compile_strict(gen_dir: Path, out_dir: Path, compiler: str = "gcc", opt: str = "-O2",
                   extra: list[str] | None = None) -> list[Path]:
    """Compile every generated .c with the flight flags; return the object files."""
    out_dir.mkdir(parents=True, exist_ok=True)
    objs = []
    for src in sorted(Path(gen_dir).glob("*.c")):
        obj = out_dir / (src.stem + ".o")
        cmd = [compiler, *STRICT_FLAGS, opt, "-fPIC", *(extra or []), "-c", str(src), "-o", str(obj)]
        res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0 or res.stderr.strip():
            raise BuildError(f"{' '.join(cmd)}\n{res.stderr}")
        objs.append(obj)
    return objs


def _digest(gen_dir: Path, opt: str) -> str:
    h = hashlib.sha256()
    for p in sorted(Path(gen_dir).iterdir()):
        if p.suffix in (".c", ".h") or p.name == "manifest.json":
            h.update(p.name.encode())
            h.update(p.read_bytes())
    h.update(" ".join(STRICT_FLAGS + [opt, cffi.__version__, sys.version]).encode())
    return h.hexdigest()[:16]


def _cdef(manifest: dict) -> str:
    lines = [f"#define {name} {info['value']}" for name, info in manifest["statuses"].items()]
    lines += [t["c_declaration"] for t in manifest.get("types", {}).values()]
    lines += [f["c_signature"] for f in manifest["functions"]]
    return "\n".join(lines)


def generated_dir(gen_dir=None) -> Path:
    """``gen_dir``, or the default generation (``apogen.default_generated``)."""
    if gen_dir:
        return Path(gen_dir)
    from apogen import default_generated

    return default_generated()


def cached_extension(name: str, root: Path, make):
    """The cffi extension module ``name``, imported from ``root/name`` and built there first when
    absent: ``make(ffi, tmp)`` declares it and sets its source (it may compile objects into the
    scratch folder ``tmp``). The build runs in a scratch folder and the module is moved into place
    by one rename, so concurrent builders and a kill at any instant leave no half-built module."""
    bdir = root / name
    so = next(bdir.glob(f"{name}*.so"), None) if bdir.is_dir() else None
    if so is None:
        tmp = root / f".{name}.tmp-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        ffi = cffi.FFI()
        make(ffi, tmp)
        ffi.compile(tmpdir=str(tmp), verbose=False)
        so_tmp = next(tmp.glob(f"{name}*.so"))
        bdir_tmp = root / f".{name}.dir-{os.getpid()}"
        bdir_tmp.mkdir(parents=True, exist_ok=True)
        shutil.copy2(so_tmp, bdir_tmp / so_tmp.name)
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            os.rename(bdir_tmp, bdir)
        except OSError:  # built concurrently by another process
            shutil.rmtree(bdir_tmp, ignore_errors=True)
        so = next(bdir.glob(f"{name}*.so"))
    spec = importlib.util.spec_from_file_location(name, so)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def build_module(gen_dir: Path | None = None, opt: str = "-O2"):
    """Compile (or reuse) the extension for ``gen_dir``; return the imported module."""
    gen_dir = generated_dir(gen_dir).resolve()
    manifest = json.loads((gen_dir / "manifest.json").read_text())
    digest = _digest(gen_dir, opt)
    name = f"_apogen_{digest}"

    def make(ffi, tmp):
        objs = compile_strict(gen_dir, tmp / "obj", opt=opt)
        ffi.cdef(_cdef(manifest))
        headers = "".join(f'#include "apo_{fam}.h"\n' for fam in sorted({f["family"] for f in manifest["functions"]}))
        ffi.set_source(name, headers, include_dirs=[str(gen_dir)], extra_objects=[str(o) for o in objs],
                       libraries=["m"], extra_compile_args=["-O2"])

    mod = cached_extension(name, CACHE, make)
    return mod, manifest


@dataclass
class Function:
    """A generated function callable with NumPy arrays: returns (status, outputs...)."""

    lib: object
    ffi: object
    entry: dict
    dtype: type

    def new_state(self):
        """A zeroed state struct for a function with state (pass it as the first input)."""
        return self.ffi.new(self.entry["state"]["c_type"] + " *")

    def __call__(self, *inputs):
        ins = [a for a in self.entry["arguments"] if a["direction"] == "in"]
        outs = [a for a in self.entry["arguments"] if a["direction"] == "out"]
        cargs, keep = [], []
        if "state" in self.entry:
            if not inputs or not isinstance(inputs[0], self.ffi.CData):
                raise TypeError(f"{self.entry['name']}: the first argument is the state (see new_state())")
            cargs.append(inputs[0])
            inputs = inputs[1:]
        if len(inputs) != len(ins):
            raise TypeError(f"{self.entry['name']} takes {len(ins)} inputs, got {len(inputs)}")
        ctype = "double" if self.dtype is np.float64 else "float"
        for a, v in zip(ins, inputs):
            if a["shape"]:
                arr = np.ascontiguousarray(np.asarray(v, dtype=self.dtype).reshape(-1))
                if arr.size != int(np.prod(a["shape"])):
                    raise ValueError(f"{a['name']}: expected shape {a['shape']}")
                keep.append(arr)
                cargs.append(self.ffi.cast(f"{ctype} *", self.ffi.from_buffer(arr)))
            else:
                cargs.append(float(v))
        results = []
        for a in outs:
            arr = np.full(int(np.prod(a["shape"])), np.nan, dtype=self.dtype)
            results.append(arr)
            cargs.append(self.ffi.cast(f"{ctype} *", self.ffi.from_buffer(arr)))
        status = getattr(self.lib, self.entry["name"])(*cargs)
        shaped = [r.reshape(a["shape"]) for r, a in zip(results, outs)]
        return (status, *shaped)


class Library:
    """All generated functions of one ``generated/`` tree, by name without the prefix."""

    def __init__(self, gen_dir: Path | None = None, opt: str = "-O2"):
        mod, self.manifest = build_module(gen_dir, opt)
        self.lib, self.ffi = mod.lib, mod.ffi
        self.precision = self.manifest["precision"]
        dtype = np.float64 if self.precision == "double" else np.float32
        self.functions = {f["name"].removeprefix("apo_"): Function(self.lib, self.ffi, f, dtype)
                          for f in self.manifest["functions"]}
        self.status = {k: v["value"] for k, v in self.manifest["statuses"].items()}

    def __getattr__(self, name):
        try:
            return self.__dict__["functions"][name]
        except KeyError:
            raise AttributeError(name) from None
