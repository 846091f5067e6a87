"""apogen's build backend: setuptools, run on a copy of the source tree.

setuptools writes ``apogen.egg-info/`` and ``build/`` into the folder it builds from, so
``pip install /path/to/checkout`` would fail on a read-only checkout and leave files in a writable
one. The hooks of a regular build (requirements, metadata, wheel, sdist) therefore run in a
temporary copy of the tree, and the checkout is only read. An editable install (``pip install -e``)
points at the checkout itself and is setuptools' own.
"""
from __future__ import annotations

import contextlib
import os
import shutil
import tempfile

from setuptools import build_meta as _setuptools
from setuptools.build_meta import (  # noqa: F401 (the editable hooks, unchanged)
    build_editable,
    get_requires_for_build_editable,
    prepare_metadata_for_build_editable,
)


@contextlib.contextmanager
def _in_a_copy():
    here = os.getcwd()

    def not_sources(folder, names):  # version control, caches and earlier build output
        top = os.path.samefile(folder, here)
        return [n for n in names if n == "__pycache__" or top and (n in (".git", "build", "dist", ".pytest_cache")
                                                                    or n.endswith(".egg-info"))]

    with tempfile.TemporaryDirectory(prefix="apogen-build-") as tmp:
        copy = os.path.join(tmp, "src")
        shutil.copytree(here, copy, symlinks=True, ignore=not_sources)
        os.chdir(copy)
        try:
            yield
        finally:
            os.chdir(here)


def _abspath(directory):
    return None if directory is None else os.path.abspath(directory)


def get_requires_for_build_wheel(config_settings=None):
    with _in_a_copy():
        return _setuptools.get_requires_for_build_wheel(config_settings)


def get_requires_for_build_sdist(config_settings=None):
    with _in_a_copy():
        return _setuptools.get_requires_for_build_sdist(config_settings)


def prepare_metadata_for_build_wheel(metadata_directory, config_settings=None):
    metadata_directory = _abspath(metadata_directory)
    with _in_a_copy():
        return _setuptools.prepare_metadata_for_build_wheel(metadata_directory, config_settings)


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    wheel_directory, metadata_directory = _abspath(wheel_directory), _abspath(metadata_directory)
    with _in_a_copy():
        return _setuptools.build_wheel(wheel_directory, config_settings, metadata_directory)


def build_sdist(sdist_directory, config_settings=None):
    sdist_directory = _abspath(sdist_directory)
    with _in_a_copy():
        return _setuptools.build_sdist(sdist_directory, config_settings)
