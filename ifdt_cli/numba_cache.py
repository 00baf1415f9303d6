"""A writable place for numba's on-disk cache of the compiled solver kernels.

The kernels are compiled with ``@njit(cache=True)``. numba caches beside the source (the
package's ``__pycache__``) or else in the user's cache folder (``~/.cache/numba``); when neither
is writable -- a read-only install run by a service or container user, an HPC node with a
read-only home -- decorating a kernel fails with "cannot cache function ...: no locator
available". :func:`ensure_cache_dir` runs before numba is imported (``ifdt_cli.solvers`` calls
it first) and, in that case only, points ``NUMBA_CACHE_DIR`` at a private folder in the temporary
directory, saying so in one line when it makes that folder (later runs reuse it silently).
"""

from __future__ import annotations

import getpass
import os
import stat
import sys
import tempfile
from pathlib import Path

from .errors import IfdtError, warn

#: the folder whose __pycache__ numba tries first: the compiled kernels' own package
KERNEL_PACKAGE = Path(__file__).resolve().parent / "solvers"


def ensure_cache_dir() -> Path | None:
    """Make sure numba can cache; returns the temporary folder chosen, or None when numba's own
    places work (or the user set NUMBA_CACHE_DIR). Raises IfdtError when no folder at all is
    writable (numba could not compile the kernels either)."""
    if os.environ.get("NUMBA_CACHE_DIR") or _writable(KERNEL_PACKAGE / "__pycache__") \
            or _writable(_user_cache_dir()):
        return None
    folder, new = _private_temp_dir()
    os.environ["NUMBA_CACHE_DIR"] = str(folder)   # inherited by worker processes
    if "numba" in sys.modules:   # imported before us: numba reads its settings at import
        sys.modules["numba"].config.CACHE_DIR = str(folder)
    if new:
        warn(f"the install folder and {_user_cache_dir()} are not writable: the compiled kernels are "
             f"cached in {folder} (set NUMBA_CACHE_DIR to choose another folder)")
    return folder


def _writable(folder: Path) -> bool:
    """Whether numba could cache there: the folder exists or can be made, and takes a file."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def _user_cache_dir() -> Path:
    """numba's user-wide cache folder (numba.misc.appdirs, without importing numba)."""
    if sys.platform == "win32":
        return Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local")) / "numba" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "numba"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "numba"


def _private_temp_dir() -> tuple[Path, bool]:
    """A folder in the temporary directory that only this user can write, and whether it was
    made now: the same one on every run (so the cache is kept) when it is ours and closed to
    others, else a new one -- numba loads pickled code from its cache, so a folder another user
    can write is never used."""
    try:
        base = Path(tempfile.gettempdir())
    except FileNotFoundError as err:   # no writable temporary directory anywhere
        raise IfdtError("no writable folder for the compiled kernels' cache (the install folder, "
                        "the user's cache folder and the temporary directories are read-only)",
                        fix="set NUMBA_CACHE_DIR (or TMPDIR) to a writable folder.") from err
    user = os.getuid() if hasattr(os, "getuid") else getpass.getuser()
    folder = base / f"ifdt-numba-{user}"
    try:
        new = not folder.exists()
        folder.mkdir(mode=0o700, exist_ok=True)
        info = folder.lstat()
        ours = stat.S_ISDIR(info.st_mode) and not info.st_mode & 0o022 \
            and (not hasattr(os, "getuid") or info.st_uid == os.getuid())
        if ours and _writable(folder):
            return folder, new
    except OSError:
        pass
    return Path(tempfile.mkdtemp(prefix="ifdt-numba-")), True
