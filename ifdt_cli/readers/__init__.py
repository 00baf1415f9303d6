"""Input readers: MCAP and CSV logs to per-pad force streams (docs/design.md, section 4).

``read_streams`` picks the reader from the file suffix, so callers never branch on the format;
every problem with the file itself is an :class:`~ifdt_cli.errors.InputError` naming the file,
what is wrong (topic, line, column) and how to fix it.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..layout import Layout
from .csv_reader import describe_csv, read_csv
from .mcap_reader import describe_mcap, embedded_mcap_layout, read_mcap
from .streams import LogInfo, LogStreams, Stream, StreamInfo, sidecar_layout_path

__all__ = ["LogInfo", "LogStreams", "Stream", "StreamInfo", "describe_log", "embedded_layout_text",
           "read_streams", "sidecar_layout_path", "SUFFIXES"]

SUFFIXES = (".mcap", ".csv")


def read_streams(path: str | Path, layout: Layout) -> LogStreams:
    """One stream of raw readings per layout pad, on the log's own clock [ns]."""
    path = _existing(path)
    return read_mcap(path, layout) if _suffix(path) == ".mcap" else read_csv(path, layout)


def embedded_layout_text(path: str | Path) -> str | None:
    """The YAML text of the MCAP metadata record ``ifdt.layout`` (key ``yaml``).

    None when the file is not an .mcap (e.g. a CSV) or holds no such record. An .mcap file
    that is not MCAP at all raises InputError: saying "no layout" there would mislead.
    """
    path = Path(path)
    if path.suffix.lower() != ".mcap":
        return None
    return embedded_mcap_layout(_existing(path))


def describe_log(path: str | Path) -> LogInfo:
    """Streams, counts, time span and rates of a log, for `ifdt info`."""
    path = _existing(path)
    return describe_mcap(path) if _suffix(path) == ".mcap" else describe_csv(path)


def _existing(path: str | Path) -> Path:
    path = Path(path)
    if not path.is_file():
        what = "is a folder, not a log file" if path.is_dir() else "no such file"
        raise InputError(what, source=str(path), fix="give the path of an .mcap or .csv log.")
    return path


def _suffix(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise InputError(f"unknown log format {suffix or '(no suffix)'!r}", source=str(path),
                         fix="give an MCAP (.mcap) or CSV (.csv) log.")
    return suffix
