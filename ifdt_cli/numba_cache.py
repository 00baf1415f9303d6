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

import os
import sys
from pathlib import Path

from .cache_dirs import private_temp_dir, writable
from .errors import warn

#: the folder whose __pycache__ numba tries first: the compiled kernels' own package
KERNEL_PACKAGE = Path(__file__).resolve().parent / "solvers"


def ensure_cache_dir() -> Path | None:
    """Make sure numba can cache; returns the temporary folder chosen, or None when numba's own
    places work (or the user set NUMBA_CACHE_DIR). Raises IfdtError when no folder at all is
    writable (numba could not compile the kernels either)."""
    if os.environ.get("NUMBA_CACHE_DIR") or writable(KERNEL_PACKAGE / "__pycache__") \
            or writable(_user_cache_dir()):
        return None
    folder, new = private_temp_dir("numba", "the compiled kernels' cache", "NUMBA_CACHE_DIR")
    os.environ["NUMBA_CACHE_DIR"] = str(folder)   # inherited by worker processes
    if "numba" in sys.modules:   # imported before us: numba reads its settings at import
        sys.modules["numba"].config.CACHE_DIR = str(folder)
    if new:
        warn(f"the install folder and {_user_cache_dir()} are not writable: the compiled kernels are "
             f"cached in {folder} (set NUMBA_CACHE_DIR to choose another folder)")
    return folder


def _user_cache_dir() -> Path:
    """numba's user-wide cache folder (numba.misc.appdirs, without importing numba)."""
    if sys.platform == "win32":
        return Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local")) / "numba" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "numba"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "numba"
