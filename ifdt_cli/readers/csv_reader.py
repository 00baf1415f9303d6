"""CSV logs, wide or long (docs/design.md, section 4); the header tells which.

Wide: a time column ``t`` [s] or ``t_ns`` [ns], then each pad's ``columns``; a row whose cells
for one pad are all empty has no reading of that pad (pads on different clocks can share one
file that way). Rows must be in strictly increasing time. Long: ``t`` or ``t_ns``, ``pad``,
``fx``, ``fy`` and optionally ``fz`` (z = 0 without it), one reading per row.
Blank lines and lines starting with ``#`` are skipped; line numbers in errors count every line.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..layout import Layout
from .streams import LogInfo, LogStreams, Stream, StreamInfo, sidecar_layout_path

TIME_COLUMNS = ("t_ns", "t")
LONG_VALUE_COLUMNS = ("fx", "fy", "fz")


@dataclass(frozen=True)
class _Table:
    """The text cells of a CSV file. lines: (rows,) the line number of each row in the file."""

    path: Path
    header: list[str]
    rows: list[list[str]]
    lines: np.ndarray
    damage: str | None

    def column(self, name: str) -> np.ndarray:
        j = self.header.index(name)
        return np.array([row[j] for row in self.rows], dtype=object)

    def fail(self, message: str, fix: str) -> InputError:
        return InputError(message, source=str(self.path), fix=fix)

    def header_text(self) -> str:
        return ", ".join(self.header)


def _load(path: Path) -> _Table:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(f"not a UTF-8 text file (byte {err.start} cannot be decoded)",
                         source=str(path), fix="save the CSV as UTF-8 text.") from err
    except OSError as err:
        raise InputError(f"cannot read the log ({err.strerror})", source=str(path),
                         fix="check the path and the file permissions.") from err
    reader = csv.reader(io.StringIO(text))
    header: list[str] | None = None
    rows, lines = [], []
    try:
        for row in reader:
            if not row or not any(cell.strip() for cell in row) or row[0].lstrip().startswith("#"):
                continue
            cells = [cell.strip() for cell in row]
            if header is None:
                header = cells
            else:
                rows.append(cells)
                lines.append(reader.line_num)
    except csv.Error as err:
        raise InputError(f"line {reader.line_num} is not valid CSV ({err})", source=str(path),
                         fix="quote cells that contain commas or line breaks.") from err
    if header is None:
        raise InputError("the CSV file is empty", source=str(path),
                         fix="give a CSV with a header line (t or t_ns, then the force columns) "
                         "and one line per reading.")
    damage = None
    # a last line cut short with no line end is a file whose writer was interrupted: keep the rest
    if rows and len(rows[-1]) < len(header) and not text.endswith(("\n", "\r")):
        damage = (f"truncated CSV: line {lines[-1]} is incomplete ({len(rows[-1])} of "
                  f"{len(header)} fields, no line end); read {len(rows) - 1} data rows before it")
        rows.pop()
        lines.pop()
    for row, line in zip(rows, lines):
        if len(row) != len(header):
            raise InputError(f"line {line} has {len(row)} fields but the header has {len(header)} "
                             f"({', '.join(header)})", source=str(path),
                             fix="give every line one value per header column (empty cells are "
                             "allowed in a wide CSV).")
    if not rows:
        raise InputError("the CSV file has a header but no data rows", source=str(path),
                         fix="add one line per reading below the header.")
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise InputError(f"the header names column {dup[0]!r} more than once", source=str(path),
                         fix="give every column its own name.")
    return _Table(path, header, rows, np.array(lines, dtype=np.int64), damage)


def _time_column(table: _Table) -> str:
    for name in TIME_COLUMNS:
        if name in table.header:
            return name
    raise table.fail(f"no time column: the header ({table.header_text()}) has neither 't' nor 't_ns'",
                     fix="name the time column 't' (seconds) or 't_ns' (integer nanoseconds).")


def _times_ns(table: _Table, name: str, cells: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """Time cells to int64 [ns]: 't_ns' must hold integers, 't' seconds (converted exactly)."""
    scale = 0 if name == "t_ns" else 9
    out = np.empty(cells.shape[0], dtype=np.int64)
    for k, cell in enumerate(cells):
        try:
            value = Decimal(cell).scaleb(scale)
            ok = (value.is_finite() and abs(value) < 2**63
                  and (scale > 0 or value == value.to_integral_value()))
        except ArithmeticError:  # InvalidOperation, or Overflow for an exponent like 1e999999999
            ok = False
        if not ok:
            what = "an integer number of nanoseconds" if scale == 0 else "a number of seconds"
            raise table.fail(f"line {lines[k]}, column {name}: {cell!r} is not {what}",
                             fix=f"write column {name} as {what}.")
        out[k] = int(value.to_integral_value())
    return out


def _numbers(table: _Table, name: str, cells: np.ndarray, lines: np.ndarray) -> np.ndarray:
    """Number cells to float64 [N]; the first cell that is not a number is named with its line."""
    try:
        return np.array(cells, dtype=np.float64) if cells.size else np.empty(0)
    except ValueError:
        for k, cell in enumerate(cells):
            try:
                float(cell)
            except ValueError:
                raise table.fail(f"line {lines[k]}, column {name}: {cell!r} is not a number",
                                 fix="write forces as plain numbers in newtons (a wide CSV may "
                                 "leave all cells of a pad empty where it has no reading).") from None
        raise table.fail(f"column {name} holds values that are not numbers",
                         fix="write forces as plain numbers in newtons.") from None


def read_csv(path: Path, layout: Layout) -> LogStreams:
    """Read one stream per layout pad from a wide or long CSV (see the module docstring)."""
    table = _load(path)
    read = _read_long if "pad" in table.header else _read_wide
    return LogStreams(source=path, streams=read(table, layout), damage=table.damage)


def _read_wide(table: _Table, layout: Layout) -> dict[int, Stream]:
    time_name = _time_column(table)
    missing = [c for p in layout.pads for c in p.columns if c not in table.header]
    if missing:
        raise table.fail(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
                         f"the header is: {table.header_text()}",
                         fix="set each pad's `columns` in the layout to the names in the header, "
                         "or give the layout that belongs to this log.")
    t_ns = _times_ns(table, time_name, table.column(time_name), table.lines)
    bad = np.flatnonzero(np.diff(t_ns) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        word = "repeats" if t_ns[k] == t_ns[k - 1] else "goes back from"
        raise table.fail(f"line {table.lines[k]}: the time {word} the previous row's "
                         f"(line {table.lines[k - 1]}); {time_name} must increase from row to row",
                         fix="sort the rows by time and merge rows that share a timestamp, or "
                         "write each pad's readings as a long CSV (t_ns, pad, fx, fy, fz).")
    streams = {}
    for pad in layout.pads:
        cells = np.stack([table.column(c) for c in pad.columns], axis=1)
        empty = cells == ""
        partial = np.flatnonzero(np.any(empty, axis=1) & ~np.all(empty, axis=1))
        if partial.size:
            k = int(partial[0])
            col = pad.columns[int(np.argmax(empty[k]))]
            raise table.fail(f"line {table.lines[k]}, column {col}: empty, while the other columns "
                             f"of pad {pad.id} have values",
                             fix="fill the cell, or leave all of the pad's cells empty where it "
                             "has no reading.")
        have = ~np.all(empty, axis=1)
        if not have.any():
            raise table.fail(f"pad {pad.id} has no readings: columns {', '.join(pad.columns)} "
                             "are empty on every line",
                             fix="check that this pad's sensor was recording, or remove the pad "
                             "from the layout.")
        values = np.zeros((int(have.sum()), 3))
        for j, name in enumerate(pad.columns):
            values[:, j] = _numbers(table, name, cells[have, j], table.lines[have])
        streams[pad.id] = Stream(t_ns=t_ns[have], values=values)
    return streams


def _read_long(table: _Table, layout: Layout) -> dict[int, Stream]:
    time_name = _time_column(table)
    needed = ["pad", "fx", "fy", "fz"]  # fz is the normal (squeeze) in the pad frame
    missing = [c for c in needed if c not in table.header]
    if missing:
        raise table.fail(f"missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                         f"of a long CSV; the header is: {table.header_text()}",
                         fix="a long CSV has columns t or t_ns, pad, fx, fy, fz (fz optional).")
    t_ns = _times_ns(table, time_name, table.column(time_name), table.lines)
    pad_cells = table.column("pad")
    pads = np.empty(pad_cells.shape[0], dtype=np.int64)
    for k, cell in enumerate(pad_cells):
        try:
            pads[k] = int(cell)
        except (ValueError, OverflowError):
            raise table.fail(f"line {table.lines[k]}, column pad: {cell!r} is not a pad id",
                             fix="write the pad id as an integer, as in the layout.") from None
    known = set(layout.pad_ids)
    alien = np.flatnonzero(~np.isin(pads, list(known)))
    if alien.size:
        k = int(alien[0])
        raise table.fail(f"line {table.lines[k]}: pad {pads[k]} is not in the layout "
                         f"{layout.name} (its pads: {', '.join(map(str, layout.pad_ids))})",
                         fix="give the layout that belongs to this log, or remove that pad's rows.")
    absent = [p for p in layout.pad_ids if p not in set(pads.tolist())]
    if absent:
        raise table.fail(f"no rows for pad{'s' if len(absent) > 1 else ''} "
                         f"{', '.join(map(str, absent))} of the layout {layout.name}",
                         fix="check that every pad's sensor was recording, or remove the pad "
                         "from the layout.")
    values = np.zeros((len(table.rows), 3))
    for j, name in enumerate(LONG_VALUE_COLUMNS):
        if name in table.header:
            values[:, j] = _numbers(table, name, table.column(name), table.lines)
    return {p: Stream(t_ns=t_ns[pads == p], values=values[pads == p]) for p in layout.pad_ids}


def describe_csv(path: Path) -> LogInfo:
    """Per pad (long) or column group (wide): columns, reading count, first/last time, rate."""
    table = _load(path)
    time_name = _time_column(table)
    t_ns = _times_ns(table, time_name, table.column(time_name), table.lines)
    infos = []
    if "pad" in table.header:
        pads = table.column("pad")
        for pad in sorted(set(pads.tolist()), key=lambda p: (len(p), p)):
            t = t_ns[pads == pad]
            infos.append(StreamInfo(name=f"pad {pad}", kind="long: " + ", ".join(
                c for c in LONG_VALUE_COLUMNS if c in table.header), count=t.size,
                first_ns=int(t.min()), last_ns=int(t.max())))
        form = f"CSV long ({time_name})"
    else:
        for name, columns in _column_groups([c for c in table.header if c != time_name]).items():
            cells = np.stack([table.column(c) for c in columns], axis=1)
            t = t_ns[np.any(cells != "", axis=1)]
            infos.append(StreamInfo(name=name, kind="wide: " + ", ".join(columns), count=t.size,
                                    first_ns=int(t.min()) if t.size else None,
                                    last_ns=int(t.max()) if t.size else None, columns=tuple(columns)))
        form = f"CSV wide ({time_name})"
    notes = [f"{len(table.rows)} data rows"]
    sidecar = sidecar_layout_path(path)
    if sidecar.exists():
        notes.append(f"sidecar layout: {sidecar.name}")
    return LogInfo(source=path, format=form, streams=tuple(infos), notes=tuple(notes),
                   damage=table.damage)


def _column_groups(columns: list[str]) -> dict[str, list[str]]:
    """Group wide-CSV columns by their name before the last '_' (pad1_fx, pad1_fy -> pad1)."""
    groups: dict[str, list[str]] = {}
    for c in columns:
        groups.setdefault(c.rsplit("_", 1)[0] if "_" in c else c, []).append(c)
    return groups
