"""apogen: symbolic-to-C generator for onboard proximity-operations guidance.

The public API (the command line and the harness use nothing else of the generator)::

    import apogen
    cfg = apogen.load_config("apogen.toml")        # or None: the built-in defaults
    kernels = apogen.derive_kernels(cfg)           # SymPy kernels (apogen.derive.ir.Kernel)
    files = apogen.render(cfg)                     # file name -> text, nothing written
    apogen.generate(cfg, "flight/src/guidance")   # write, keeping the folder's other files
"""
from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__", "load_config", "derive_kernels", "render", "generate", "cached_generation",
           "default_generated", "ApogenError", "ConfigError", "OutputError", "UsageError"]

from apogen.errors import ApogenError, ConfigError, OutputError, UsageError


def load_config(path=None):
    """The validated configuration (``apogen.config.Config``) of a TOML file; None gives the
    defaults. A bad file raises ConfigError naming the key. A top-level ``out`` key (the
    output folder of ``apogen generate``) is accepted and ignored here."""
    from apogen import config, project

    if path is None:
        return config.Config()
    return project.load(path).config


def derive_kernels(config, only=None):
    """The SymPy kernels of every registry entry (or of the entries ``only``), uncached."""
    from apogen import pipeline

    return pipeline.derive_kernels(config, only)


def render(config, only=None, *, progress=None, jobs=None):
    """File name -> content of the generated tree (derivations cached, in parallel)."""
    from apogen import pipeline

    return pipeline.render(config, only, progress=progress, jobs=jobs)


def generate(config, out, only=None, *, progress=None, jobs=None):
    """Render and write into the folder ``out`` (apogen.output: only apogen's own files are
    written or removed, atomically as a set), with the measurements of the folder's record
    (apogen.measured) in the manifest. Returns the names written, unchanged and removed."""
    from apogen import measured, output, pipeline

    out = output.check_tree(out)
    return output.write_tree(pipeline.render(config, only, progress=progress, jobs=jobs,
                                             record=measured.read(out)), out)


def cached_generation(config, only=None, *, progress=None):
    """A generation of ``config`` (or of its registry entries ``only``) in the user's cache,
    keyed on the whole configuration (``apogen.pipeline.tree_key``: its manifest records it) and
    made once: concurrent callers each build into a temporary folder and the first rename wins.
    Returns the folder."""
    import os
    import shutil
    from pathlib import Path

    from apogen import paths, pipeline

    key = pipeline.tree_key(config, only)
    out = paths.cache_dir("gen", f"{config.precision}-{key}")
    if not (out / "manifest.json").is_file():
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
        shutil.rmtree(tmp, ignore_errors=True)
        generate(config, tmp, only, progress=progress)
        try:
            os.rename(tmp, out)
        except OSError:  # made concurrently
            shutil.rmtree(tmp, ignore_errors=True)
    return Path(out)


def default_generated(precision: str = "double", progress=None):
    """A generated folder of the default configuration: the committed ``generated/`` of a
    source checkout, otherwise a generation in the user's cache, made on first use."""
    from apogen import config, paths

    root = paths.source_root()
    if root is not None and precision == "double" and (root / "generated" / "manifest.json").is_file():
        return root / "generated"
    return cached_generation(config.Config(precision=precision), progress=progress)
