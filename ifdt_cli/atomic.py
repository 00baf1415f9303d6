"""Files that appear whole or not at all: written beside the target, then renamed onto it."""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from .errors import OutputError

FIX = "choose a writable output location with -o."


def _new_temporary(path: Path, fix: str) -> str:
    """A new empty hidden file beside path (same file system, so a rename onto path is atomic),
    with the user's usual permissions rather than mkstemp's 0600."""
    folder = path.parent if str(path.parent) else Path(".")
    try:
        handle, temp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=folder)
    except OSError as err:
        raise OutputError(f"cannot write here ({err.strerror or err})", source=str(path), fix=fix) from err
    os.close(handle)
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(temp, 0o666 & ~mask)
    return temp


def probe_writable(path: Path, fix: str = FIX) -> None:
    """Fail now, before any work, if a file could not be written at path."""
    os.unlink(_new_temporary(path, fix))


@contextmanager
def replaced_atomically(path: Path, what: str, fix: str = FIX) -> Iterator[str]:
    """Yield the name of a temporary file beside `path`; rename it onto `path` when the block ends
    normally, remove it in every other case (an error, Ctrl-C). `what` names the file in errors."""
    temp = _new_temporary(path, fix)
    try:
        yield temp
        os.replace(temp, path)
    except OSError as err:
        raise OutputError(f"cannot write the {what} ({err.strerror or err})", source=str(path), fix=fix) from err
    finally:
        if os.path.exists(temp):
            os.unlink(temp)
