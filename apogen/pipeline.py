"""The generation pipeline: configuration -> registry entries -> lowered C -> the generated tree.

Each registry entry is derived (SymPy) and lowered (CSE, printing) on its own, so the entries
run in parallel worker processes and are cached one by one. The cache holds the lowered
functions, with their self-test vectors, as JSON under ``cache_dir("derive")``, keyed by a
digest of the derivation sources (``derive/`` and the configuration, emitter, printer, pipeline
and goldens modules), the precision, the parts of the configuration the entry reads (declared in
``apogen.derive.registry.READS``; an entry that declares nothing is keyed on the whole
configuration), the SymPy version and the entry's name: an edit of ``[guidance.cwh]`` derives
``guid_cwh`` again and nothing else. A cache entry is only ever read back whole: it is written
to a temporary name and renamed.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
import sys
from pathlib import Path

from apogen.config import Config, ConfigError
from apogen.errors import UsageError
from apogen.paths import cache_dir, derivation_sources
from apogen.progress import Progress

#: start order of cold entries: saa first (cheap, and it is where a configuration without a
#: derivation is found), then the longest first (measured seconds, one core)
_COST = {"saa": 99.0, "guid_saa": 6.7, "ell": 6.0, "lq_two_dof": 5.5, "guid_cwh": 4.1, "lq_ell_final": 3.7,
         "lq_cwh": 1.0, "cwh": 0.8}


def registry() -> dict:
    """Registry entry name -> builder ``config -> list[Kernel]`` (apogen.derive.registry)."""
    from apogen.derive.registry import REGISTRY

    return REGISTRY


def check_entries(only: list[str] | None) -> list[str]:
    """The registry entries to generate, in registry order; unknown names are a UsageError."""
    names = list(registry())
    if only is None:
        return names
    unknown = [x for x in only if x not in names]
    if unknown:
        raise UsageError(f"unknown registry entr{'y' if len(unknown) == 1 else 'ies'} {', '.join(unknown)}; "
                         f"one of {', '.join(names)}")
    return [n for n in names if n in only]


def derive_kernels(config: Config, only: list[str] | None = None) -> list:
    """The SymPy kernels (``apogen.derive.ir.Kernel``) of every registry entry, or of ``only``,
    in registry order. Not cached: this is the derivation itself."""
    from apogen.derive.saa import DerivationError

    reg = registry()
    try:
        return [k for name in check_entries(only) for k in reg[name](config)]
    except DerivationError as exc:
        raise ConfigError(str(exc)) from None


def _lower_entry(config: Config, name: str) -> list[dict]:
    """Derive and lower one registry entry, with the self-test's golden vectors of each function
    (apogen.goldens: the IR evaluated in 40 digits); runs in a worker process."""
    from apogen import emit, goldens

    kernels = derive_kernels(config, [name])
    funcs = [emit.lower(k, config.precision) for k in kernels]
    vecs = goldens.entry_vectors(kernels, config.precision, {f.name[len(emit.PREFIX):]: f.statuses for f in funcs})
    for k, f in zip(kernels, funcs):
        f.goldens = vecs[k.name]
    return [f.to_json() for f in funcs]


def _worker_start() -> None:
    """A worker leaves Ctrl-C to the parent, which stops the pool (no traceback per worker)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _lower_named(job: tuple) -> tuple[str, list[dict]]:
    config, name = job
    return name, _lower_entry(config, name)


_SOURCES_DIGEST: str | None = None


def _sources_digest() -> str:
    global _SOURCES_DIGEST
    if _SOURCES_DIGEST is None:
        from apogen import goldens

        h = hashlib.sha256()
        for p in [*derivation_sources(), Path(goldens.__file__)]:
            h.update(p.name.encode() + b"\0" + p.read_bytes() + b"\0")
        _SOURCES_DIGEST = h.hexdigest()
    return _SOURCES_DIGEST


def reads(name: str) -> tuple[str, ...] | None:
    """The parts of the configuration registry entry ``name`` reads besides the precision
    (``Config`` fields, or dotted paths into them such as ``guidance.cwh``); None: not declared,
    so the whole configuration."""
    from apogen.derive.registry import READS

    return READS.get(name)


def _part(data: dict, path: str):
    for key in path.split("."):
        data = data[key]
    return data


def _digest(config: Config, name: str, parts: tuple[str, ...] | None) -> str:
    import sympy

    data = dataclasses.asdict(config)
    if parts is not None:
        data = {p: _part(data, p) for p in parts}
    cfg = json.dumps(data, sort_keys=True, default=repr)
    h = hashlib.sha256("\0".join([_sources_digest(), cfg, config.precision, sympy.__version__, name]).encode())
    return h.hexdigest()[:24]


def cache_key(config: Config, name: str) -> str:
    """The digest the cached registry entry ``name`` is stored under: the precision and the parts
    of the configuration the entry reads (``reads``)."""
    return _digest(config, name, reads(name))


def tree_key(config: Config, only: list[str] | None = None) -> str:
    """The digest a whole generation of ``config`` (or of its entries ``only``) is stored under
    (``apogen.cached_generation``): the whole configuration, which its manifest records."""
    return _digest(config, "tree:" + ("+".join(only) if only else "all"), None)


def _cache_path(config: Config, name: str) -> Path:
    return cache_dir("derive") / f"{name}-{cache_key(config, name)}.json"


def _read_cache(path: Path) -> list[dict] | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _write_cache(path: Path, funcs: list[dict]) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(funcs), encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:  # a read-only cache only costs time
        print(f"apogen: warning: derivation cache not written ({exc})", file=sys.stderr)


def _jobs(n_entries: int, jobs: int | None) -> int:
    if jobs is None:
        try:
            jobs = len(os.sched_getaffinity(0))
        except AttributeError:
            jobs = os.cpu_count() or 1
    return max(1, min(jobs, n_entries))


def lowered(config: Config, only: list[str] | None = None, *, progress: Progress | None = None,
            jobs: int | None = None, use_cache: bool = True) -> list:
    """The lowered functions (``apogen.emit.CFunction``) of the registry entries, in registry
    order: read from the derivation cache where present (unless ``use_cache`` is false),
    otherwise derived in parallel on ``jobs`` processes (default: the cores available); what
    was derived is written to the cache either way."""
    from apogen.emit import CFunction

    names = check_entries(only)
    progress = progress or Progress(quiet=True)
    done: dict[str, list[dict]] = {}
    if use_cache:
        for n in names:
            got = _read_cache(_cache_path(config, n))
            if got is not None:
                done[n] = got
    todo = sorted((n for n in names if n not in done), key=lambda n: -_COST.get(n, 1.0))
    if done:
        progress.log(f"derivation cache: {len(done)} of {len(names)} registry entries")
    if todo:
        work = _jobs(len(todo), jobs)
        progress.log(f"deriving {len(todo)} registry entr{'y' if len(todo) == 1 else 'ies'} "
                     f"on {work} process{'es' if work > 1 else ''}: {', '.join(todo)}")
        with progress.task("deriving", total=len(todo)) as task:
            if work == 1:
                for n in todo:
                    task.running(n)
                    done[n] = _lower_entry(config, n)
                    task.advance(n)
            else:
                ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods()
                                                  else None)
                # the pool's exit terminates its workers: on an error (a configuration with no
                # derivation, found by one entry) the others are not waited for. The workers take
                # the entries one at a time in this order, so those under way are the first
                # `work` of the ones not finished (the heartbeat names them).
                task.running(*todo[:work])
                with ctx.Pool(work, initializer=_worker_start) as pool:
                    for n, funcs in pool.imap_unordered(_lower_named, [(config, n) for n in todo]):
                        done[n] = funcs
                        task.running(*[x for x in todo if x not in done][:work])
                        task.advance(n)
        for n in todo:
            _write_cache(_cache_path(config, n), done[n])
    return [CFunction.from_json(d) for n in names for d in done[n]]


def render(config: Config, only: list[str] | None = None, *, progress: Progress | None = None,
           jobs: int | None = None, use_cache: bool = True, record: dict | None = None) -> dict[str, str]:
    """File name -> content of the generated tree for ``config`` (nothing written); ``record``:
    the output folder's measurement record (``apogen.measured.read``), carried into the manifest."""
    from apogen import emit

    return emit.render(config, lowered(config, only, progress=progress, jobs=jobs, use_cache=use_cache), record)
