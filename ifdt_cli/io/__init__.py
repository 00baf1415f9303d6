"""Log formats: one module per format, each owning its reading, its writing and its constants.

- :mod:`.mcap`: MCAP files, JSON or ROS 2 CDR messages, one topic per pad;
- :mod:`.csv`: wide or long CSV files with a sidecar layout;
- :mod:`.rosbag2`: ROS 2 bags (a folder with metadata.yaml, MCAP or sqlite3 storage, or a .db3).

:func:`open_log` picks the format from the path, so callers never branch on it; every problem
with the log itself is an :class:`~ifdt_cli.errors.InputError` naming the file, what is wrong
(topic, line, column) and how to fix it.
"""

from __future__ import annotations

import errno
import os
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..atomic import file_kind
from ..errors import InputError, LayoutError, OutputError
from ..layout import Layout, load_layout, parse_layout, preset_names
from ..model import Stream
from ..limits import MAX_CHUNK_BYTES
from .base import (
    BLOCK_READINGS,
    LogInfo,
    LogReader,
    LogStreams,
    StreamInfo,
    sidecar_layout_path,
)
from .csv import CsvLog
from .csv_writer import write_csv
from .mcap import McapLog, write_mcap
from .rosbag2 import Rosbag2Log, is_bag_folder, write_rosbag2

__all__ = [
    "BLOCK_READINGS",
    "SUFFIXES",
    "LogInfo",
    "LogReader",
    "LogStreams",
    "StreamInfo",
    "describe_log",
    "embedded_layout_text",
    "is_log",
    "open_log",
    "read_streams",
    "resolve_layout",
    "sidecar_layout_path",
    "write_log",
]

READERS: dict[str, type[LogReader]] = {".mcap": McapLog, ".csv": CsvLog, ".db3": Rosbag2Log}
SUFFIXES = tuple(READERS)
KINDS = "an MCAP (.mcap) or CSV (.csv) log, a ROS 2 bag folder or a .db3 bag"


def is_log(path: Path) -> bool:
    """A file with a log suffix, or a bag folder."""
    return (path.is_file() and path.suffix.lower() in READERS) or is_bag_folder(path)


def open_log(path: str | Path, max_chunk_bytes: int = MAX_CHUNK_BYTES) -> LogReader:
    """The reader for a log file or bag folder; max_chunk_bytes: the largest MCAP chunk it
    decompresses [bytes, uncompressed]."""
    path = Path(path)
    if is_bag_folder(path):
        return Rosbag2Log(path, max_chunk_bytes)
    _check_regular_file(path)
    reader = READERS.get(path.suffix.lower())
    if reader is None:
        raise InputError(f"unknown log format {path.suffix or '(no suffix)'!r}", source=str(path),
                         fix=f"give {KINDS}.")
    return reader(path, max_chunk_bytes)


def _check_regular_file(path: Path) -> None:
    """InputError saying what the path is, unless it is a regular file: reading a FIFO or a
    device would block or never end, and a log is read more than once."""
    try:
        mode = path.stat().st_mode
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise InputError("is a symbolic link that leads back to itself (a loop of links)", source=str(path),
                             fix=f"point the link at {KINDS}.") from err
        if path.is_symlink():
            raise InputError(f"is a symbolic link to {os.readlink(path)}, which does not exist", source=str(path),
                             fix=f"point the link at {KINDS}.") from err
        raise InputError("no such file", source=str(path), fix="check the path of the log.") from err
    if stat.S_ISDIR(mode):
        raise InputError("is a folder, not a log file", source=str(path), fix=f"give the path of {KINDS}.")
    if not stat.S_ISREG(mode):
        raise InputError(f"is {file_kind(mode) or 'a special file'}, not a regular file", source=str(path),
                         fix="save the log to a file and give its path (a log is read more than once).")


def read_streams(path: str | Path, layout: Layout) -> LogStreams:
    """One stream of raw readings per layout pad, on the log's own clock [ns], all at once."""
    return open_log(path).read(layout)


def embedded_layout_text(path: str | Path) -> str | None:
    """The YAML text of the layout a log carries (MCAP metadata record ``ifdt.layout``, key
    ``yaml``; a bag's custom data ``ifdt.layout``), None for a CSV or a log without one.

    A file that is not what its suffix says raises InputError: saying "no layout" would mislead.
    """
    path = Path(path)
    if not is_bag_folder(path) and path.suffix.lower() not in (".mcap", ".db3"):
        return None
    return open_log(path).layout_text()


def resolve_layout(log: str | Path, layout: str | Path | Layout | None = None,
                   reader: LogReader | None = None) -> tuple[Layout, str]:
    """The layout to use for a log and where it came from, in the order of docs/design.md,
    section 3: the given one, the log's embedded layout, its sidecar. reader: the log opened."""
    log = Path(log)
    if isinstance(layout, Layout):
        return layout, "given"
    if layout is not None:
        return load_layout(layout), f"--layout {layout}"
    text = reader.layout_text() if reader is not None else embedded_layout_text(log)
    if text is not None:
        return parse_layout(text, source=f"{log} (metadata ifdt.layout)"), "embedded in the log"
    sidecar = sidecar_layout_path(log)
    if sidecar.exists():
        return load_layout(sidecar), f"sidecar {sidecar.name}"
    raise LayoutError(
        "no sensor layout: the log carries no 'ifdt.layout' metadata and there is no sidecar "
        f"{sidecar.name}", source=str(log),
        fix=f"pass --layout with a YAML file or a preset ({', '.join(preset_names())}).")


def describe_log(path: str | Path) -> LogInfo:
    """Streams, counts, time span and rates of a log, for `ifdt info`."""
    return open_log(path).describe()


def write_log(path: str | Path, streams: Any, layout: Layout, *, encoding: str | None = None,
              time_column: str = "t_ns", decimals: int | None = None,
              settings: Mapping[str, Any] | None = None) -> Path:
    """Write readings as a log; the suffix of ``path`` picks the format. Returns the path.

    streams: one Stream per layout pad by pad id, or anything holding them as ``.streams``
    (LogStreams, a simulated trial; its ``.settings`` are recorded unless settings is given).
    ``.mcap``: encoding ``json`` (default), ``json-nested``, ``ros2``, ``ros2-vector3``.
    ``.csv``: encoding ``wide`` (default) or ``long``; time_column ``t_ns`` [ns] or ``t`` [s];
    decimals for forces [N] (None: each float exactly). No suffix: a ROS 2 bag folder, encoding
    ``mcap`` (default) or ``sqlite3`` for its storage.
    """
    path = Path(path)
    readings: Mapping[int, Stream] = getattr(streams, "streams", streams)
    if settings is None:
        settings = getattr(streams, "settings", None)
    absent = [p.id for p in layout.pads if p.id not in readings]
    if absent:
        raise OutputError(f"no readings for pad {', '.join(map(str, absent))} of the layout",
                          source=str(path), fix="give one stream per layout pad.")
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        return write_mcap(path, readings, layout, encoding or "json", dict(settings) if settings else None)
    if suffix == ".csv":
        return write_csv(path, readings, layout, encoding or "wide", time_column, decimals)
    if suffix == "":
        return write_rosbag2(path, readings, layout, storage=encoding or "mcap")
    raise OutputError(f"cannot write a log with suffix {path.suffix!r}", source=str(path),
                      fix="name the output .mcap or .csv, or give a folder name (no suffix) for a ROS 2 bag.")
