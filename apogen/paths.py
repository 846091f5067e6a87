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


def derivation_sources() -> list[Path]:
    """The sources a lowered kernel depends on, for the derivation cache key: the derivations
    and the configuration, IR lowering and C printer. Ordered, so a digest over them is stable."""
    import apogen
    import apogen.derive

    core = Path(apogen.__file__).parent
    files = sorted(p for p in Path(apogen.derive.__file__).parent.iterdir() if p.suffix == ".py")
    return files + [core / n for n in ("config.py", "emit.py", "plan_c.py", "printer.py", "pipeline.py", "errors.py")]


def source_root() -> Path | None:
    """The root of the source checkout when apogen runs from one (an editable install), else
    None. It holds the committed ``generated/`` of the default configuration."""
    import apogen

    root = Path(apogen.__file__).resolve().parent.parent
    if (root / "pyproject.toml").is_file() and (root / "derive").is_dir() and (root / "harness").is_dir():
        return root
    return None
