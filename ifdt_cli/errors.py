"""One error root for everything a user can cause.

The CLI catches :class:`IfdtError` only, prints its message and exits 2; any other exception is
a bug and is allowed to show. Warnings (:class:`IfdtWarning`) keep the run going.
"""

from __future__ import annotations

import warnings


def compose(message: str, source: str | None = None, fix: str | None = None) -> str:
    """The one shape of every error and warning: '<source>: <message>. Fix: <fix>'."""
    text = f"{source}: {message}" if source else message
    return f"{text.rstrip('.')}. Fix: {fix}" if fix else text


class IfdtError(Exception):
    """Root of every error caused by input, usage or environment (exit code 2)."""

    def __init__(self, message: str, *, source: str | None = None, fix: str | None = None):
        self.source = source
        self.fix = fix
        super().__init__(compose(message, source, fix))


class IfdtWarning(UserWarning):
    """Something the user should know that does not stop the run (the CLI prints one
    'warning: ...' line on stderr; library callers get a Python warning)."""


def warn(message: str, *, source: str | None = None, fix: str | None = None) -> None:
    """Issue an IfdtWarning (shown once per process and text, like any Python warning)."""
    warnings.warn(compose(message, source, fix), IfdtWarning, stacklevel=2)


class LayoutError(IfdtError):
    """A sensor layout that cannot be used (bad YAML, bad field, unknown preset)."""


class InputError(IfdtError):
    """A log file that cannot be read (missing, damaged, wrong columns or topics)."""


class MethodError(IfdtError):
    """A method asked for something it cannot do (unknown name, wrong contact count)."""


class OutputError(IfdtError):
    """A result that cannot be written."""
