"""The errors a user can cause: the command line prints them as one line and exits 2."""
from __future__ import annotations


class ApogenError(Exception):
    """A user's mistake (bad configuration, bad path, bad option): one line, exit status 2."""

    prefix = ""


class ConfigError(ApogenError, ValueError):
    """A configuration value is missing, unknown or invalid; the message names the key."""

    prefix = "configuration error: "


class OutputError(ApogenError):
    """The output folder cannot be used; nothing was changed."""


class UsageError(ApogenError):
    """A bad argument or a missing input file."""
