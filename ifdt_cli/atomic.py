"""Files that appear whole or not at all: written beside the target, then renamed onto it.

The temporary file is ``.<name>.<pid>-<machine>.<random>.part`` beside the target ``<name>``
(``<name>`` is replaced by a digest of it where the whole would pass the folder's limit on
name length). A run killed by SIGKILL leaves it behind; the next write of the same target
removes it once its owner is gone: same machine (host and process namespace), and no process
of that pid alive. A concurrent run's file, or one of another machine sharing the folder, is
left alone. Older versions named the file ``.<name>.<random>.part``: one of those is removed
once it has been left untouched for a day (LEGACY_AGE).

Every writer of a file goes through :func:`replaced_atomically` (after :func:`probe_writable`
before its work): an OSError while the file is written -- a full disk, a failing one -- becomes
one OutputError (:func:`write_error`), the temporary file is removed and an earlier file under
the target's name is left as it was.
"""

from __future__ import annotations

import errno
import hashlib
import os
import re
import socket
import stat
import tempfile
import time
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import Iterator

from .errors import OutputError

FIX = "choose a writable output location with -o."
SUFFIX = ".part"
#: the longest file name when the folder's file system does not say [bytes]
NAME_MAX = 255
#: bytes a temporary name adds to the target's: two dots, pid (at most 7 digits on Linux),
#: "-", machine, ".", mkstemp's 8 random characters, the suffix
ADDED = 2 + 7 + 1 + 8 + 1 + 8 + len(SUFFIX)
#: how long a temporary file of an older version, whose name does not say its owner, must have
#: been left untouched to count as left over [s]: a day, longer than any run takes between writes
LEGACY_AGE = 24 * 3600
#: faults of the disk rather than of the path, by errno: what they are called and what to do
DISK_FAULTS = {
    errno.ENOSPC: ("no space left on device", "free space on that disk, or choose another location with -o."),
    errno.EDQUOT: ("disk quota exceeded", "free space within your quota, or choose another location with -o."),
    errno.EFBIG: ("file too large for the file system or the process's limit (ulimit -f)",
                  "raise the limit, or choose another location with -o."),
    errno.EIO: ("input/output error (the disk or its connection failed)",
                "check the disk (or the network file system), or choose another location with -o."),
}
#: "[errno 28]" in the text of an OSError that carries no errno (some of pyarrow's)
_ERRNO_IN_TEXT = re.compile(r"\[errno (\d+)\]", re.IGNORECASE)


@cache
def _machine() -> str:
    """8 hex digits that tell this machine from others sharing a folder: its host name and,
    on Linux, its process namespace (containers on one host each count their own pids)."""
    try:
        namespace = os.stat("/proc/self/ns/pid").st_ino
    except OSError:
        namespace = 0
    return hashlib.sha256(f"{socket.gethostname()}/{namespace}".encode()).hexdigest()[:8]


def _errno(err: OSError) -> int | None:
    if err.errno is not None:
        return err.errno
    found = _ERRNO_IN_TEXT.search(str(err))
    return int(found.group(1)) if found else None


def write_error(err: OSError, path: str | Path, what: str, fix: str = FIX) -> OutputError:
    """The one error for an OSError while writing ``what`` (e.g. "result") at ``path``: a fault of
    the disk (full, over quota, failing) by its name, e.g. "no space left on device while writing
    the result", anything else "cannot write the result (<the system's words>)"."""
    fault = DISK_FAULTS.get(_errno(err))
    if fault is not None:
        return OutputError(f"{fault[0]} while writing the {what}", source=str(path),
                           fix=f"{fault[1][:-1]}; an earlier file of that name is left as it was.")
    return OutputError(f"cannot write the {what} ({err.strerror or err})", source=str(path), fix=fix)


def _base(path: Path, folder: Path) -> str:
    """What a temporary name starts with: the target's name, or where that would make the
    name too long (a legal 248-byte name, say) a digest of it."""
    try:
        limit = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):   # not said, or no pathconf (Windows)
        limit = NAME_MAX
    if len(os.fsencode(path.name)) + ADDED <= limit:
        return path.name
    return "ifdt-" + hashlib.sha256(os.fsencode(path.name)).hexdigest()[:16]


def _owner_gone(pid: int, machine: str) -> bool:
    """Whether the process that made a temporary file has ended (never sure for another
    machine's, or where pids cannot be probed)."""
    if machine != _machine() or os.name != "posix":   # os.kill would end a process on Windows
        return False
    try:
        os.kill(pid, 0)      # signal 0: only asks whether the process exists
    except ProcessLookupError:
        return True
    except OSError:          # it does, under another user
        pass
    return False


def _legacy_gone(path: Path) -> bool:
    """Whether a temporary file of an older version (no owner in its name) is left over: untouched
    for LEGACY_AGE (a run at work writes to its file)."""
    try:
        return time.time() - os.stat(path).st_mtime > LEGACY_AGE
    except OSError:
        return False


def _remove_stale(folder: Path, base: str, name: str) -> None:
    """Remove the temporary files of the same target left by killed runs: those whose owner is
    gone, and an older version's (``.<name>.<eight random characters>.part``) by their age."""
    ours = re.compile(re.escape(f".{base}.") + r"(\d+)-([0-9a-f]{8})\.[a-z0-9_]{8}" + re.escape(SUFFIX))
    legacy = re.compile(re.escape(f".{name}.") + r"[a-z0-9_]{8}" + re.escape(SUFFIX))
    try:
        names = [entry.name for entry in os.scandir(folder)
                 if entry.name.startswith((f".{base}.", f".{name}.")) and entry.name.endswith(SUFFIX)]
    except OSError:
        return
    for found in names:
        match = ours.fullmatch(found)
        if (match and _owner_gone(int(match.group(1)), match.group(2))) or \
                (legacy.fullmatch(found) and _legacy_gone(folder / found)):
            try:
                os.unlink(folder / found)
            except OSError:      # gone already (another run cleaned it), or not ours to remove
                pass


def file_kind(mode: int) -> str | None:
    """What a file of this st_mode is when it is not a regular file or a folder ("a FIFO (named
    pipe)", "a socket", "a device"); None for those two."""
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    return None


def refuse_special(path: Path, what: str) -> None:
    """An existing target that is not a regular file (a FIFO, a socket, a device, or a link to
    one: /dev/stdout) is refused: the rename at the end would replace it with a regular file."""
    try:
        mode = os.stat(path).st_mode        # through links: what the name leads to
    except (OSError, ValueError):           # none yet (or a dangling link, which is replaced)
        return
    kind = file_kind(mode)
    if kind is not None:
        what_it_is = f"a link to {os.path.realpath(path)}, {kind}" if os.path.islink(path) else kind
        raise OutputError(f"is {what_it_is}, not a regular file; the {what} would replace it", source=str(path),
                          fix="give -o the name of a regular file, or a new one.")


def _new_temporary(path: Path, fix: str, what: str) -> str:
    """A new empty hidden file beside path (same file system, so a rename onto path is atomic),
    with the user's usual permissions rather than mkstemp's 0600; stale ones of path removed.
    A target that is not a regular file is refused first (:func:`refuse_special`)."""
    refuse_special(path, what)
    folder = path.parent if str(path.parent) else Path(".")
    base = _base(path, folder)
    _remove_stale(folder, base, path.name)
    try:
        handle, temp = tempfile.mkstemp(prefix=f".{base}.{os.getpid()}-{_machine()}.", suffix=SUFFIX, dir=folder)
    except OSError as err:
        if _errno(err) in DISK_FAULTS:      # no room even for an empty file (no inodes left)
            raise write_error(err, path, what, fix) from err
        raise OutputError(f"cannot write here ({err.strerror or err})", source=str(path), fix=fix) from err
    os.close(handle)
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(temp, 0o666 & ~mask)
    return temp


def check_folder(path: Path) -> Path:
    """The folder a file at path would be written into; OutputError before any work if that is
    not an existing folder."""
    folder = path.parent if str(path.parent) else Path(".")
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"{folder} is a file, not a folder", source=str(path),
                          fix="choose an output path inside a folder with -o.")
    if not folder.is_dir():
        raise OutputError("the output folder does not exist", source=str(path),
                          fix=f"create {folder} first or choose another -o.")
    return folder


def probe_writable(path: Path, fix: str = FIX, what: str = "result") -> None:
    """Fail now, before any work, if a file could not be written at path."""
    os.unlink(_new_temporary(path, fix, what))


@contextmanager
def replaced_atomically(path: Path, what: str, fix: str = FIX) -> Iterator[str]:
    """Yield the name of a temporary file beside `path`; rename it onto `path` when the block ends
    normally, remove it in every other case (an error, Ctrl-C, a kill). `what` names the file in
    errors: an OSError in the block (the writer's own, a full disk) is :func:`write_error`'s."""
    temp = _new_temporary(path, fix, what)
    try:
        yield temp
        os.replace(temp, path)
    except OSError as err:
        raise write_error(err, path, what, fix) from err
    finally:
        if os.path.exists(temp):
            os.unlink(temp)
