"""One error root for everything a user can cause.

The CLI catches :class:`IfdtError` only, prints its message and exits 2; any other exception is
a bug and is allowed to show.
"""

from __future__ import annotations


class IfdtError(Exception):
    """Root of every error caused by input, usage or environment (exit code 2)."""

    def __init__(self, message: str, *, source: str | None = None, fix: str | None = None):
        self.source = source
        self.fix = fix
        text = f"{source}: {message}" if source else message
        if fix:
            text = f"{text.rstrip('.')}. Fix: {fix}"
        super().__init__(text)


class LayoutError(IfdtError):
    """A sensor layout that cannot be used (bad YAML, bad field, unknown preset)."""


class InputError(IfdtError):
    """A log file that cannot be read (missing, damaged, wrong columns or topics)."""


class MethodError(IfdtError):
    """A method asked for something it cannot do (unknown name, wrong contact count)."""


class OutputError(IfdtError):
    """A result that cannot be written."""
