"""Writable folders for the on-disk caches of the libraries ifdt runs on, where an install's own
places and the home folder cannot be written (a container user, a service, an HPC node): a
private folder in the temporary directory, the same one on every run so the cache is kept.

numba's compiled kernels: :mod:`ifdt_cli.numba_cache`. matplotlib's configuration and font cache:
:func:`matplotlib_environment`, before matplotlib is imported (it picks its folder then, and
otherwise makes a new temporary one on every run, saying so in two lines of warnings).
"""

from __future__ import annotations

import getpass
import os
import stat
import sys
import tempfile
from pathlib import Path

from .errors import IfdtError


def writable(folder: Path) -> bool:
    """Whether a cache can live there: the folder exists or can be made, and takes a file."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def private_temp_dir(name: str, what: str, variable: str) -> tuple[Path, bool]:
    """``ifdt-<name>-<user>`` in the temporary directory, and whether it was made now: the same
    one on every run when it is ours and closed to others, else a new one -- the libraries load
    code (numba: pickled) or settings from their caches, so a folder another user can write is
    never used. what, variable: the cache and the variable that places it, for the error when
    no folder at all is writable."""
    try:
        base = Path(tempfile.gettempdir())
    except FileNotFoundError as err:   # no writable temporary directory anywhere
        raise IfdtError(f"no writable folder for {what} (the install folder, the user's cache folder and "
                        "the temporary directories are read-only)",
                        fix=f"set {variable} (or TMPDIR) to a writable folder.") from err
    user = os.getuid() if hasattr(os, "getuid") else getpass.getuser()
    folder = base / f"ifdt-{name}-{user}"
    try:
        new = not folder.exists()
        folder.mkdir(mode=0o700, exist_ok=True)
        info = folder.lstat()
        ours = stat.S_ISDIR(info.st_mode) and not info.st_mode & 0o022 \
            and (not hasattr(os, "getuid") or info.st_uid == os.getuid())
        if ours and writable(folder):
            return folder, new
    except OSError:
        pass
    return Path(tempfile.mkdtemp(prefix=f"ifdt-{name}-")), True


def _matplotlib_dirs() -> list[Path]:
    """matplotlib's own configuration and cache folders (its _get_config_or_cache_dir, without
    importing it); none without a home folder."""
    try:
        home = Path.home()
    except RuntimeError:
        return []
    if sys.platform.startswith(("linux", "freebsd")):
        return [Path(os.environ.get("XDG_CONFIG_HOME") or home / ".config") / "matplotlib",
                Path(os.environ.get("XDG_CACHE_HOME") or home / ".cache") / "matplotlib"]
    return [home / ".matplotlib"]


def matplotlib_environment() -> dict[str, str]:
    """``{"MPLCONFIGDIR": a private temporary folder}`` where matplotlib's own folders cannot be
    written, else nothing (as when the user set MPLCONFIGDIR, or matplotlib is imported already)."""
    if os.environ.get("MPLCONFIGDIR") or "matplotlib" in sys.modules:
        return {}
    places = _matplotlib_dirs()
    if places and all(writable(folder) for folder in places):
        return {}
    return {"MPLCONFIGDIR": str(private_temp_dir("matplotlib", "matplotlib's font cache", "MPLCONFIGDIR")[0])}
