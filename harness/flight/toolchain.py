"""The generated C through the flight compilers: objects, what they call, stack and code size.

For a generated tree (a folder with ``manifest.json`` and ``apo_*.c``) every ``.c`` is compiled
on its own with the flight flags (warnings are errors) for each target:

* ``m4f``: Cortex-M4F, single-precision hard float (fpv4-sp-d16), for a float tree;
* ``m7``: Cortex-M7, double-precision hard float (fpv5-d16), for a double tree;
* ``host``: the machine's gcc (x86-64), for the stack use there.

The objects are then checked: what they leave undefined (``nm -u``) must be libm only, and in a
float tree only float libm (``sinf`` ...): no double libm (``sin`` ...), no double helper of the
run-time library (``__aeabi_dmul``, ``__aeabi_f2d`` ...), no libc (``memset`` ...). On a bare-metal
target a test image (newlib nano, ``--gc-sections``, every public function kept with ``-u``) is
linked as well, so what the *final* link pulls from libm and libgcc is checked too.

Per function: the stack (the worst path through the function and the file's private helpers it
calls, from GCC's ``-fstack-usage`` and ``-fcallgraph-info=su``; the libm functions it calls are
not counted) and the code size (its ``.text.<name>`` section, from ``-ffunction-sections``).

    from apogen.harness.flight import measure
    rep = measure("generated")          # targets chosen by the tree's precision
    rep.functions["apo_cwh_stm"]["m7"]  # {"stack_bytes": 72, "stack_kind": "static", "code_bytes": 536, ...}
    rep.toolchains                      # target -> compiler version string

Objects are cached (``$APOGEN_CACHE/flight``) by the source, the tree's headers, the command and
the compiler's version, so a second measurement of the same tree costs only the checks.
"""
from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

from apogen.paths import cache_dir

#: the flags of every flight build (the optimisation level is separate: ``opt``)
FLIGHT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wconversion", "-Wdouble-promotion",
                "-Wshadow", "-ffunction-sections", "-fstack-usage")
#: GCC's call graph with the stack use of each node (GCC >= 10): the worst path through private helpers
CALLGRAPH_FLAG = "-fcallgraph-info=su"


class FlightError(RuntimeError):
    """A compiler or a tool failed (the message has the command and its output)."""


@dataclass(frozen=True)
class Target:
    name: str
    cc: str
    arch: tuple[str, ...]
    #: prefix of the binutils (``arm-none-eabi-``); empty for the host
    prefix: str
    #: linker flags of the test image (None: no image is linked for this target)
    image: tuple[str, ...] | None
    doc: str

    def tool(self, name: str) -> str:
        return self.prefix + name

    def available(self) -> bool:
        return all(shutil.which(t) for t in (self.cc, self.tool("nm"), self.tool("size")))


_NANO = ("--specs=nano.specs", "--specs=nosys.specs")
TARGETS: dict[str, Target] = {
    "m4f": Target("m4f", "arm-none-eabi-gcc",
                  ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"),
                  "arm-none-eabi-", _NANO, "Cortex-M4F, single-precision hard float (fpv4-sp-d16)"),
    "m7": Target("m7", "arm-none-eabi-gcc",
                 ("-mcpu=cortex-m7", "-mthumb", "-mfpu=fpv5-d16", "-mfloat-abi=hard"),
                 "arm-none-eabi-", _NANO, "Cortex-M7, double-precision hard float (fpv5-d16)"),
    "host": Target("host", "gcc", (), "", None, "the host's gcc (x86-64)"),
}
#: the flight target of each precision
FLIGHT_TARGET = {"float": "m4f", "double": "m7"}


def targets_for(precision: str) -> tuple[str, ...]:
    """The targets a tree of this precision is measured on: its flight target and the host."""
    return (FLIGHT_TARGET[precision], "host")


def missing_tools(targets=("m4f", "m7", "host")) -> list[str]:
    """The programs the given targets need that are not installed."""
    out = []
    for t in targets:
        tg = TARGETS[t]
        out += [p for p in (tg.cc, tg.tool("nm"), tg.tool("size")) if not shutil.which(p) and p not in out]
    return out


def version(target: str) -> str:
    """The first line of the target compiler's ``--version``."""
    return _version(TARGETS[target].cc)


_VERSIONS: dict[str, str] = {}


def _version(cc: str) -> str:
    if cc not in _VERSIONS:
        res = subprocess.run([cc, "--version"], capture_output=True, text=True)
        _VERSIONS[cc] = res.stdout.splitlines()[0].strip() if res.returncode == 0 and res.stdout else "unknown"
    return _VERSIONS[cc]


# --------------------------------------------------------------------------------------------
# symbols


_LIBM_DOUBLE = frozenset("""
acos asin atan atan2 cos sin tan acosh asinh atanh cosh sinh tanh exp exp2 expm1 frexp ilogb ldexp log
log10 log1p log2 logb modf scalbn scalbln cbrt fabs hypot pow sqrt erf erfc lgamma tgamma ceil floor
nearbyint rint lrint llrint round lround llround trunc fmod remainder remquo copysign nan nextafter
nexttoward fdim fmax fmin fma sincos
""".split())
#: C99 <math.h> functions (and GNU sincos) by kind
LIBM = {"float": frozenset(n + "f" for n in _LIBM_DOUBLE), "double": _LIBM_DOUBLE,
        "long double": frozenset(n + "l" for n in _LIBM_DOUBLE)}
#: libc functions a compiler may call on its own (block moves and fills) and others one may meet
LIBC = frozenset("""
memset memcpy memmove memcmp strlen strcpy strcmp abort exit _exit __errno __assert_func assert
printf puts putchar malloc calloc realloc free __stack_chk_fail __stack_chk_guard raise signal
""".split())
# double-precision helpers of libgcc (generic names) and of the ARM run-time ABI
_DOUBLE_HELPER = re.compile(r"^(__aeabi_(d\w+|cd\w+|cdr\w+|\w+2d)|__\w*df\w*)$")


def classify(symbol: str) -> str:
    """One of ``libm-float``, ``libm-double``, ``libm-long-double``, ``double-helper``,
    ``helper`` (another run-time helper: ``__aeabi_*``, ``__*``), ``libc``, ``generated`` (a
    function of another file of the tree: the self-test calls them all) or ``other``."""
    if symbol.startswith("apo_"):
        return "generated"
    if symbol in LIBM["float"]:
        return "libm-float"
    if symbol in LIBM["double"]:
        return "libm-double"
    if symbol in LIBM["long double"]:
        return "libm-long-double"
    if _DOUBLE_HELPER.match(symbol):
        return "double-helper"
    if symbol in LIBC:
        return "libc"
    if symbol.startswith("__"):
        return "helper"
    return "other"


def allowed(symbol: str, precision: str) -> bool:
    """May a generated object of this precision leave ``symbol`` undefined? libm only; float
    libm only in a float tree."""
    kind = classify(symbol)
    if precision == "float":
        return kind == "libm-float"
    return kind in ("libm-double", "libm-float")


def _run(cmd, cwd=None) -> str:
    res = subprocess.run([str(c) for c in cmd], capture_output=True, text=True, cwd=cwd)
    if res.returncode != 0:
        raise FlightError(f"{' '.join(map(str, cmd))}\n{res.stdout}{res.stderr}")
    return res.stdout


def undefined_symbols(obj: Path, target: str) -> list[str]:
    """What the object leaves to the link (``nm -u``), sorted."""
    out = _run([TARGETS[target].tool("nm"), "-u", obj])
    return sorted({line.split()[-1] for line in out.splitlines() if line.strip()})


def section_sizes(obj: Path, target: str) -> dict[str, int]:
    """Section name -> size in bytes (``size -A``)."""
    out = _run([TARGETS[target].tool("size"), "-A", obj])
    sizes = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = int(parts[1])
    return sizes


# --------------------------------------------------------------------------------------------
# compilation


@dataclass
class Object:
    """One compiled source: the object and GCC's stack-use and call-graph files."""

    source: Path
    obj: Path
    su: Path
    ci: Path | None
    command: list[str]


def _tree_sources(gen_dir: Path) -> list[Path]:
    gen_dir = Path(gen_dir)
    if not (gen_dir / "manifest.json").is_file():
        raise FlightError(f"{gen_dir}: not a generated tree (no manifest.json)")
    srcs = sorted(gen_dir.glob("apo_*.c"))
    if not srcs:
        raise FlightError(f"{gen_dir}: no apo_*.c")
    return srcs


def _command(target: Target, src: Path, opt: str, extra) -> list[str]:
    return [target.cc, *target.arch, opt, *FLIGHT_FLAGS, CALLGRAPH_FLAG, *extra, "-c", str(src)]


def _compile_one(target: Target, src: Path, headers: bytes, opt: str, extra, cache: Path | None,
                 work: Path | None) -> Object:
    cmd = _command(target, src, opt, extra)
    key = hashlib.sha256()
    for part in (src.read_bytes(), headers, " ".join(cmd[:-1]).encode(), _version(target.cc).encode()):
        key.update(part)
        key.update(b"\0")
    digest = key.hexdigest()[:20]
    stem = src.stem
    where = (cache / digest) if cache else (work / f"{stem}-{digest}")
    files = {s: where / f"{stem}{s}" for s in (".o", ".su", ".ci")}
    if not files[".o"].is_file():
        where.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{stem}-", dir=where.parent))
        # -o in the temporary folder: GCC writes the .su and .ci beside the object
        res = subprocess.run([*cmd, "-o", str(tmp / f"{stem}.o")], capture_output=True, text=True, cwd=tmp)
        if res.returncode != 0 or res.stderr.strip():
            shutil.rmtree(tmp, ignore_errors=True)
            raise FlightError(f"{' '.join(cmd)}\n{res.stderr}")
        try:
            os.rename(tmp, where)
        except OSError:  # made meanwhile by another process
            shutil.rmtree(tmp, ignore_errors=True)
    return Object(src, files[".o"], files[".su"], files[".ci"] if files[".ci"].is_file() else None, cmd)


def compile_tree(gen_dir, target: str, *, opt: str = "-O2", jobs: int = 2, extra=(), cache: bool = True,
                 work_dir=None) -> dict[str, Object]:
    """Compile every ``apo_*.c`` of the tree for ``target``; file stem -> Object.

    ``jobs`` compilers run at a time (the largest sources first). A warning is an error. With
    ``cache`` the objects are kept in ``$APOGEN_CACHE/flight``, else in ``work_dir`` (a
    temporary folder when None)."""
    gen_dir = Path(gen_dir).resolve()
    tg = TARGETS[target]
    if not tg.available():
        raise FlightError(f"{target}: missing {', '.join(missing_tools([target]))}")
    srcs = sorted(_tree_sources(gen_dir), key=lambda p: -p.stat().st_size)
    headers = b"".join(p.name.encode() + b"\0" + p.read_bytes() for p in sorted(gen_dir.glob("*.h")))
    cdir = cache_dir("flight", "obj") if cache else None
    work = Path(work_dir) if work_dir else (None if cache else Path(tempfile.mkdtemp(prefix="apogen-flight-")))
    with ThreadPoolExecutor(max_workers=max(1, min(int(jobs), 2 * (os.cpu_count() or 1)))) as pool:
        objs = list(pool.map(lambda s: _compile_one(tg, s, headers, opt, tuple(extra), cdir, work), srcs))
    return {o.source.stem: o for o in sorted(objs, key=lambda o: o.source.name)}


# --------------------------------------------------------------------------------------------
# stack and size


@dataclass
class Node:
    """A function of one object file as GCC's stack-use / call-graph files describe it."""

    name: str  # the assembler name (a clone keeps its suffix: apo_all_finite.constprop.0)
    frame: int
    kind: str  # "static", "dynamic" or "dynamic,bounded"
    calls: set[str] = field(default_factory=set)  # node titles


_SU = re.compile(r"^(?P<where>.*):(?P<line>\d+):(?P<col>\d+):(?P<name>[^\t]+)\t(?P<bytes>\d+)\t(?P<kind>\S+)$")
_CI_NODE = re.compile(r'^node: \{ title: "(?P<title>[^"]*)" label: "(?P<label>[^"]*)"(?P<rest>.*)\}$')
_CI_EDGE = re.compile(r'^edge: \{ sourcename: "(?P<src>[^"]*)" targetname: "(?P<dst>[^"]*)"')
_CI_SU = re.compile(r"\\n(?P<bytes>\d+) bytes \((?P<kind>[^)]*)\)$")


def parse_su(path: Path) -> dict[str, tuple[int, str]]:
    """A ``.su`` file: function name -> (bytes, kind). GCC's ``.su`` drops a clone's number."""
    out = {}
    for line in Path(path).read_text().splitlines():
        m = _SU.match(line.strip())
        if m:
            out[m["name"]] = (int(m["bytes"]), m["kind"])
    return out


def parse_callgraph(path: Path) -> tuple[dict[str, Node], set[str]]:
    """A ``.ci`` file: (local functions by title, external callees). A local title is the
    assembler name, prefixed by the source path for a file-local function."""
    nodes: dict[str, Node] = {}
    external: set[str] = set()
    edges = []
    for line in Path(path).read_text().splitlines():
        line = line.strip()
        m = _CI_NODE.match(line)
        if m:
            su = _CI_SU.search(m["label"])
            if su and "shape : ellipse" not in m["rest"]:
                name = m["title"].rsplit(":", 1)[-1]
                nodes[m["title"]] = Node(name, int(su["bytes"]), su["kind"])
            else:
                external.add(m["title"])
            continue
        m = _CI_EDGE.match(line)
        if m:
            edges.append((m["src"], m["dst"]))
    for src, dst in edges:
        if src in nodes:
            nodes[src].calls.add(dst)
    return nodes, external


def _worse(a: str, b: str) -> str:
    rank = {"static": 0, "dynamic,bounded": 1, "dynamic": 2, "recursive": 3}
    return a if rank.get(a, 2) >= rank.get(b, 2) else b


def _worst(title, nodes, memo, active):
    """(bytes, kind, external callees) on the worst path from ``title`` through local nodes."""
    if title in memo:
        return memo[title]
    node = nodes[title]
    if title in active:
        return node.frame, "recursive", set()
    active.add(title)
    deepest, kind, ext = 0, node.kind, set()
    for callee in node.calls:
        if callee in nodes:
            b, k, e = _worst(callee, nodes, memo, active)
            deepest = max(deepest, b)
            kind = _worse(kind, k)
            ext |= e
        else:
            ext.add(callee)
    active.discard(title)
    memo[title] = (node.frame + deepest, kind, ext)
    return memo[title]


def _reachable(title, nodes, seen=None):
    seen = set() if seen is None else seen
    for c in nodes[title].calls:
        if c in nodes and c not in seen:
            seen.add(c)
            _reachable(c, nodes, seen)
    return seen


def function_costs(o: Object, target: str, names) -> dict[str, dict]:
    """Per public function of the object: its stack and code size on ``target``.

    ``stack_bytes``: the worst path through the function and the private helpers it calls (the
    libm functions it calls, ``calls``, are not counted); ``frame_bytes``: its own frame;
    ``stack_kind``: ``static``, ``dynamic,bounded``, ``dynamic`` or ``recursive``;
    ``code_bytes``: its ``.text.<name>`` section; ``code_bytes_with_helpers``: that plus the
    sections of the private helpers it reaches (shared helpers are counted for each caller)."""
    sizes = section_sizes(o.obj, target)
    su = parse_su(o.su)
    if o.ci is not None:
        nodes, _ = parse_callgraph(o.ci)
    else:  # no call graph: the frames alone
        nodes = {n: Node(n, b, k) for n, (b, k) in su.items()}
    by_name = {n.name: t for t, n in nodes.items()}
    out = {}
    memo: dict = {}
    for name in names:
        title = by_name.get(name)
        if title is None:
            raise FlightError(f"{o.obj}: no stack use for {name} (not defined in {o.source.name}?)")
        frame, kind = su.get(name, (nodes[title].frame, nodes[title].kind))
        stack, path_kind, ext = _worst(title, nodes, memo, set())
        code = sizes.get(f".text.{name}")
        if code is None:
            raise FlightError(f"{o.obj}: no section .text.{name} (is -ffunction-sections on?)")
        helpers = sum(sizes.get(f".text.{nodes[t].name}", 0) for t in _reachable(title, nodes))
        out[name] = {"stack_bytes": stack, "stack_kind": _worse(kind, path_kind), "frame_bytes": frame,
                     "code_bytes": code, "code_bytes_with_helpers": code + helpers, "calls": sorted(ext)}
    return out


# --------------------------------------------------------------------------------------------
# the test image


_MAIN = "int main(void);\nint main(void)\n{\n    return 0;\n}\n"


def _defined(elf: Path, target: str) -> set[str]:
    out = _run([TARGETS[target].tool("nm"), "--defined-only", elf])
    return {line.split()[-1] for line in out.splitlines() if len(line.split()) >= 3}


def parse_map_members(text: str) -> list[tuple[str, str, str]]:
    """The archive members a link map says were included: (member, by file, for symbol)."""
    out = []
    m = re.search(r"Archive member included to satisfy reference by file \(symbol\)\n\n(.*?)\n\n", text, re.S)
    if not m:
        return out
    lines = m.group(1).splitlines()
    i = 0
    while i < len(lines):
        member = lines[i].strip()
        by = lines[i + 1].strip() if i + 1 < len(lines) and lines[i + 1].startswith(" ") else ""
        i += 2 if by else 1
        if " " in member and not by:  # member and requester on one line (a short member name)
            member, by = member.split(None, 1)
        mm = re.match(r"^(.*) \(([^()]*)\)$", by)
        out.append((member, mm.group(1) if mm else by, mm.group(2) if mm else ""))
    return out


def _short(path: str) -> str:
    """libm.a(lib_a-sf_sin.o) for /usr/.../libm.a(lib_a-sf_sin.o); a file's name otherwise."""
    if "(" in path:
        archive, member = path.split("(", 1)
        return f"{Path(archive).name}({member}"
    return Path(path).name


def link_image(objects: dict[str, Object], target: str, functions, *, work_dir=None) -> dict:
    """Link the objects into a test image (newlib nano, ``--gc-sections``, each of
    ``functions`` kept with ``-u``, a ``main`` that returns 0) and a baseline image without them.

    Returns {"added": symbols the generated code adds to the image, "by_kind": those sorted by
    classify() (libm's internals are "helper" or "other"), "members": the archive members the
    link included to satisfy a reference of a generated object or of a member so included,
    (member, by, symbol), "double_helpers": added double-precision helpers (``__aeabi_dmul``,
    ``__muldf3`` ...), "double_libm": added double libm functions and their fdlibm internals,
    "libc": libc members so included, "text_bytes": size of the image's text,
    "baseline_text_bytes": the baseline's}."""
    if work_dir is None:
        with tempfile.TemporaryDirectory(prefix="apogen-image-") as tmp:
            return link_image(objects, target, functions, work_dir=tmp)
    tg = TARGETS[target]
    if tg.image is None:
        raise FlightError(f"{target}: no test image for this target")
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    (work / "main.c").write_text(_MAIN)
    _run([tg.cc, *tg.arch, "-O2", *FLIGHT_FLAGS[:-2], "-c", work / "main.c", "-o", work / "main.o"])
    base = [tg.cc, *tg.arch, *tg.image, "-Wl,--gc-sections"]
    _run([*base, f"-Wl,-Map={work / 'baseline.map'}", work / "main.o", "-lm", "-o", work / "baseline.elf"])
    keep = [f"-Wl,-u,{f}" for f in functions]
    _run([*base, f"-Wl,-Map={work / 'image.map'}", *keep, work / "main.o",
          *[o.obj for o in objects.values()], "-lm", "-o", work / "image.elf"])
    added = sorted(_defined(work / "image.elf", target) - _defined(work / "baseline.elf", target))
    missing = [f for f in functions if f not in added]
    if missing:
        raise FlightError(f"image: {', '.join(missing)} not kept")
    by_kind: dict[str, list[str]] = {}
    for s in added:
        if not s.startswith("apo_"):
            by_kind.setdefault(classify(s), []).append(s)
    members = parse_map_members((work / "image.map").read_text())
    ours = {str(o.obj) for o in objects.values()}
    pulled, frontier = [], set(ours)
    changed = True
    while changed:  # the members reached from the generated objects, through members
        changed = False
        for mem, by, sym in members:
            if by in frontier and mem not in frontier:
                frontier.add(mem)
                pulled.append((_short(mem), _short(by), sym))
                changed = True

    def text(elf):
        out = _run([tg.tool("size"), elf]).splitlines()[1].split()
        return int(out[0])

    double_libm = [s for s in added if s in LIBM["double"] or _double_internal(s)]
    return {"added": added, "by_kind": by_kind, "members": pulled,
            "double_helpers": [s for s in added if _DOUBLE_HELPER.match(s)],
            "double_libm": double_libm,
            "libc": sorted({m for m, _, _ in pulled if m.startswith("libc")}),
            "text_bytes": text(work / "image.elf"), "baseline_text_bytes": text(work / "baseline.elf")}


def _double_internal(symbol: str) -> bool:
    """An internal of a double libm function (fdlibm's __ieee754_sin, __kernel_cos ...)."""
    m = re.match(r"^__(ieee754|kernel)_(\w+)$", symbol)
    return bool(m) and (m.group(2) in LIBM["double"] or m.group(2) in ("rem_pio2", "sin", "cos", "tan"))


# --------------------------------------------------------------------------------------------
# the whole measurement


@dataclass
class Report:
    """What ``measure`` found for one tree."""

    gen_dir: Path
    precision: str
    targets: tuple[str, ...]
    opt: str
    #: function -> target -> {"stack_bytes", "stack_kind", "frame_bytes", "code_bytes", ...}
    functions: dict[str, dict[str, dict]]
    #: target -> compiler version string
    toolchains: dict[str, str]
    #: target -> file -> sorted undefined symbols
    undefined: dict[str, dict[str, list[str]]]
    #: target -> link_image() result (bare-metal targets only)
    images: dict[str, dict]
    #: target -> file -> its data sections (.rodata*, .data*, .bss*) in bytes
    data_bytes: dict[str, dict[str, int]]

    def violations(self, target: str | None = None) -> dict[str, dict[str, list[str]]]:
        """target -> file -> the undefined symbols that are not allowed (see ``allowed``)."""
        out = {}
        for t, files in self.undefined.items():
            if target and t != target:
                continue
            bad = {f: [s for s in syms if not allowed(s, self.precision)] for f, syms in files.items()}
            out[t] = {f: s for f, s in bad.items() if s}
        return out

    def symbols_of_kind(self, kind: str, target: str | None = None) -> dict[str, dict[str, list[str]]]:
        """target -> file -> undefined symbols of a classify() kind (e.g. "libc"), non-empty only."""
        out = {}
        for t, files in self.undefined.items():
            if target and t != target:
                continue
            out[t] = {f: [s for s in syms if classify(s) == kind] for f, syms in files.items()}
            out[t] = {f: s for f, s in out[t].items() if s}
        return out

    def manifest_entry(self) -> dict:
        """A plain dict for the manifest: {"toolchains": {...}, "flags": [...],
        "functions": {name: {target: {"stack_bytes": int, "code_bytes": int}}}}."""
        return {"toolchains": dict(self.toolchains), "opt": self.opt,
                "flags": {t: [*TARGETS[t].arch, self.opt, *FLIGHT_FLAGS] for t in self.targets},
                "functions": {f: {t: {"stack_bytes": c["stack_bytes"], "code_bytes": c["code_bytes"]}
                                  for t, c in per.items()} for f, per in self.functions.items()}}

    def as_dict(self) -> dict:
        return {"gen_dir": str(self.gen_dir), "precision": self.precision, "targets": list(self.targets),
                "opt": self.opt, "functions": self.functions, "toolchains": self.toolchains,
                "undefined": self.undefined, "images": self.images, "data_bytes": self.data_bytes}


def defined_functions(obj: Path, target: str) -> set[str]:
    """The global functions an object defines (``nm --defined-only``, type T)."""
    out = _run([TARGETS[target].tool("nm"), "--defined-only", obj])
    return {p[2] for p in (line.split() for line in out.splitlines()) if len(p) == 3 and p[1] == "T"}


def _defining_objects(objs: dict[str, Object], target: str, names) -> dict[str, list[str]]:
    """file stem -> the names (of ``names``) its object defines; every name must be defined once."""
    where: dict[str, list[str]] = {}
    for stem, o in objs.items():
        for n in defined_functions(o.obj, target):
            where.setdefault(n, []).append(stem)
    bad = {n: where.get(n, []) for n in names if len(where.get(n, [])) != 1}
    if bad:
        raise FlightError(f"functions of the manifest defined in no object or in several: {bad}")
    out: dict[str, list[str]] = {}
    for n in names:
        out.setdefault(where[n][0], []).append(n)
    return out


def measure(gen_dir, targets=None, *, opt: str = "-O2", jobs: int = 2, image: bool = True,
            cache: bool = True) -> Report:
    """Compile the tree for each target (default: ``targets_for(precision)``), collect what the
    objects leave undefined, the stack and size of every function of the manifest, and link
    a test image on the bare-metal targets (``image``)."""
    gen_dir = Path(gen_dir).resolve()
    manifest = json.loads((gen_dir / "manifest.json").read_text())
    precision = manifest.get("precision", "double")
    targets = tuple(targets or targets_for(precision))
    names = [f["name"] for f in manifest["functions"]]
    functions: dict[str, dict[str, dict]] = {n: {} for n in names}
    undefined, images, data = {}, {}, {}
    for t in targets:
        objs = compile_tree(gen_dir, t, opt=opt, jobs=jobs, cache=cache)
        by_file = _defining_objects(objs, t, names)
        undefined[t] = {o.source.name: undefined_symbols(o.obj, t) for o in objs.values()}
        data[t] = {}
        for stem, o in objs.items():
            for name, cost in function_costs(o, t, by_file.get(stem, [])).items():
                functions[name][t] = cost
            data[t][o.source.name] = sum(v for k, v in section_sizes(o.obj, t).items()
                                         if k.startswith((".rodata", ".data", ".bss")))
        if image and TARGETS[t].image is not None:
            images[t] = link_image(objs, t, list(functions))
    return Report(gen_dir, precision, targets, opt, functions, {t: version(t) for t in targets},
                  undefined, images, data)


def libc_survey(gen_dir, targets=None, opts=("-O0", "-O1", "-O2", "-O3", "-Os", "-Og"), *, jobs: int = 2,
                cache: bool = True) -> dict[str, dict[str, dict[str, list[str]]]]:
    """opt -> target -> file -> the libc symbols the objects call (non-empty only): where the
    compiler turns a loop into ``memset`` or ``memcpy``."""
    gen_dir = Path(gen_dir).resolve()
    precision = json.loads((gen_dir / "manifest.json").read_text()).get("precision", "double")
    targets = tuple(targets or targets_for(precision))
    out: dict = {}
    for opt in opts:
        out[opt] = {}
        for t in targets:
            objs = compile_tree(gen_dir, t, opt=opt, jobs=jobs, cache=cache)
            found = {o.source.name: [s for s in undefined_symbols(o.obj, t) if classify(s) == "libc"]
                     for o in objs.values()}
            out[opt][t] = {f: s for f, s in found.items() if s}
    return out
