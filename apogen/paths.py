"""Where apogen keeps things: the user's cache folder, the templates, the source checkout.

Nothing is ever written next to the installed package: caches go to ``$APOGEN_CACHE``, else
``$XDG_CACHE_HOME/apogen``, else ``~/.cache/apogen``.
"""
from __future__ import annotations

import os
from pathlib import Path


def cache_dir(*parts: str) -> Path:
    """A folder in the user's cache (not created here)."""
    base = os.environ.get("APOGEN_CACHE")
    if base:
        root = Path(base)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        root = (Path(xdg) if xdg else Path.home() / ".cache") / "apogen"
    return root.joinpath(*parts)


def templates_dir() -> Path:
    """The Jinja2 templates (package data ``apogen.templates``)."""
    import apogen.templates

    return Path(apogen.templates.__file__).resolve().parent


def package_sources() -> list[Path]:
    """Every source file a generation depends on: the derivations, the emitter and the
    templates (for cache keys). Ordered, so that a digest over them is stable."""
    import apogen
    import apogen.derive

    files = []
    for pkg, suffixes in ((Path(apogen.__file__).parent, (".py",)),
                          (Path(apogen.derive.__file__).parent, (".py",)),
                          (templates_dir(), (".j2",))):
        files += sorted(p for p in pkg.iterdir() if p.is_file() and p.suffix in suffixes)
    return files


def source_root() -> Path | None:
    """The root of the source checkout when apogen runs from one (an editable install), else
    None. It holds the committed ``generated/`` of the default configuration."""
    import apogen

    root = Path(apogen.__file__).resolve().parent.parent
    if (root / "pyproject.toml").is_file() and (root / "derive").is_dir() and (root / "harness").is_dir():
        return root
    return None
