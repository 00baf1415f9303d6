"""The tidy results table and its Parquet file (docs/design.md, section 7).

One row per (sample, method, contact). Forces in newtons, torques in newton-metres (about the
contact point) and positions in metres, object frame; z columns of forces and positions, and x, y
columns of torques, are 0 for a planar (dims: 2) layout; torques are 0 at point contacts. Every results file, of any method or of a
comparison, has the same Arrow schema (:data:`SCHEMA`): the same columns with the same types,
a column a method does not fill is null, units in each field's metadata, zstd compression; so
the files of many logs read as one dataset (pyarrow, pandas, polars, duckdb).
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager, suppress
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from .version import VERSION
from .atomic import check_folder, probe_writable, replaced_atomically
from .columns import SAMPLE_COLUMNS, TABLE_COLUMNS, TORQUE_VECTORS, VECTORS, Column
from .errors import MethodError, OutputError
from .methods import BUILT_IN, METHODS
from .model import STATUSES, Decomposition

if TYPE_CHECKING:   # pandas only where a table is handed to or from pandas: decomposing needs none
    import pandas as pd

#: strings from a small set: stored dictionary-encoded
CATEGORY = pa.dictionary(pa.int32(), pa.string())
#: the Arrow type of each column kind (ifdt_cli.columns.KINDS)
ARROW_TYPES = {"int64": pa.int64(), "float64": pa.float64(), "bool": pa.bool_(), "string": CATEGORY}


def arrow_field(column: Column) -> pa.Field:
    """A declared column as an Arrow field, its unit in the field metadata."""
    return pa.field(column.name, ARROW_TYPES[column.kind], metadata={"unit": column.unit} if column.unit else None)


def method_columns(methods: Iterable[str]) -> tuple[Column, ...]:
    """The columns the methods declare, in order; MethodError if two declare the same name."""
    columns: dict[str, Column] = {c.name: c for c in TABLE_COLUMNS}
    for name in methods:
        for column in METHODS[name].columns:
            if column.name in columns:
                raise MethodError(f"method '{name}' declares the column {column.name}, which the table has already",
                                  fix="give the method's columns names of their own (e.g. with its name first).")
            columns[column.name] = column
    return tuple(columns.values())[len(TABLE_COLUMNS):]


#: the names of the columns every results file has (docs/design.md, section 7)
BASE_COLUMNS = [c.name for c in TABLE_COLUMNS]
#: the columns a results file must have: files written before torques lack the torque columns
REQUIRED_COLUMNS = tuple(c for c in BASE_COLUMNS if c not in {t.name for v in TORQUE_VECTORS for t in v.columns})
#: the schema of every results file: the table's columns, then each built-in method's
SCHEMA = pa.schema([arrow_field(c) for c in (*TABLE_COLUMNS, *method_columns(BUILT_IN))])
#: rows per Parquet row group (a few ten MB in memory while writing)
ROW_GROUP_ROWS = 1 << 17
#: how the columns are stored: zstd; dictionary pages only for the columns of few values (for
#: the forces, noisy floats, they cost time and make the file larger)
WRITE_OPTIONS = {"compression": "zstd",
                 "use_dictionary": [f.name for f in SCHEMA if pa.types.is_dictionary(f.type)]
                 + ["contact", "iterations", "r_x", "r_y", "r_z"]}


def _pad3(values: np.ndarray) -> np.ndarray:
    """(..., d) -> (..., 3) with zeros for the missing z of a planar problem."""
    if values.shape[-1] == 3:
        return values
    return np.concatenate([values, np.zeros(values.shape[:-1] + (3 - values.shape[-1],))], axis=-1)


def _categories(values: np.ndarray, repeat: int = 1, categories: list[str] | None = None) -> pa.DictionaryArray:
    """Strings (None for null), each repeated ``repeat`` times, as a dictionary array; fixed
    ``categories`` keep the codes the same in every file. Coded before repeating: per sample,
    not per row."""
    if categories is None:
        seen: dict[str, int] = {}
        codes = np.array([-1 if v is None else seen.setdefault(str(v), len(seen)) for v in values], dtype=np.int64)
        uniques = list(seen)
    else:
        codes = np.full(len(values), -1, dtype=np.int64)
        for k, name in enumerate(categories):
            codes[values == name] = k
        uniques = categories
    codes = np.repeat(np.asarray(codes, dtype=np.int32), repeat)
    return pa.DictionaryArray.from_arrays(_column(codes, valid=codes >= 0), _strings(list(uniques)))


def _column(values: np.ndarray, kind: pa.DataType | None = None, valid: np.ndarray | None = None) -> pa.Array:
    """A 1-d numpy column as an Arrow array of kind (default: of its dtype), null where not valid.

    Built from its buffers: pa.array would import pandas to look for pandas types (about 0.25 s
    at the start of every process), and writing results needs none."""
    kind = kind or pa.from_numpy_dtype(values.dtype)
    if pa.types.is_boolean(kind):
        data = np.packbits(np.asarray(values, dtype=bool), bitorder="little")
    else:
        data = np.ascontiguousarray(values, dtype=kind.to_pandas_dtype())
    if valid is None or valid.all():
        return pa.Array.from_buffers(kind, len(values), [None, pa.py_buffer(data)], null_count=0)
    mask = pa.py_buffer(np.packbits(valid, bitorder="little"))
    return pa.Array.from_buffers(kind, len(values), [mask, pa.py_buffer(data)], null_count=int(np.sum(~valid)))


def _strings(values: list[str]) -> pa.Array:
    """Python strings as an Arrow string array, from its buffers (see _column)."""
    encoded = [v.encode() for v in values]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(e) for e in encoded], out=offsets[1:])
    return pa.Array.from_buffers(pa.string(), len(values), [None, pa.py_buffer(offsets), pa.py_buffer(b"".join(encoded))],
                                 null_count=0)


def _seconds_since(t_ns: np.ndarray, origin: int) -> np.ndarray:
    """t_ns - origin [s] for times at or after origin. The difference is taken in unsigned
    integers: exact like the signed one, which overflows for times more than 2^63 ns apart."""
    return (t_ns.view(np.uint64) - np.uint64(origin % 2**64)) / 1e9


def result_batch(decomposition: Decomposition, t_ns: np.ndarray, pad_ids: list[int],
                 contact_positions: np.ndarray, first_sample: int = 0,
                 first_ns: int | None = None) -> pa.RecordBatch:
    """The rows of one method's decomposition of S samples (S * N rows, sample-major).

    t_ns: (S,) the samples' times [ns, log clock]; first_sample: index of the first of them in
    the log; first_ns: time of the log's first sample [ns] (t is counted from it), default t_ns[0].
    """
    d = decomposition
    s, n, _ = d.forces.shape
    t_ns = np.asarray(t_ns, dtype=np.int64)
    origin = first_ns if first_ns is not None else (int(t_ns[0]) if s else 0)
    columns: dict[str, pa.Array] = {
        "sample": _column(np.repeat(np.arange(first_sample, first_sample + s, dtype=np.int64), n)),
        "t": _column(np.repeat(_seconds_since(t_ns, origin), n)),
        "t_ns": _column(np.repeat(t_ns, n)),
        "method": pa.DictionaryArray.from_arrays(_column(np.zeros(s * n, np.int32)), _strings([d.method])),
        "contact": _column(np.tile(np.asarray(pad_ids, dtype=np.int64), s)),
    }
    positions = np.asarray(contact_positions, float)
    # contacts that transmit no torques (point contacts): see _torques
    torques = dict(zip((v.field for v in TORQUE_VECTORS), _torques(d)))
    for vector in VECTORS:
        values = np.broadcast_to(positions, (s, n, positions.shape[-1])) if vector.field == "contact_positions" \
            else torques.get(vector.field, getattr(d, vector.field))
        flat = _pad3(values).reshape(s * n, 3)
        for k, column in enumerate(vector.columns):
            columns[column.name] = _column(flat[:, k], pa.float64())
    for column in SAMPLE_COLUMNS:
        values = getattr(d, column.name)
        columns[column.name] = _categories(np.asarray(values, dtype=object), n, list(STATUSES)) \
            if column.name == "status" else _column(np.repeat(values, n), ARROW_TYPES[column.kind])
    schema = SCHEMA
    # a method registered by a user: its columns after the built-in ones
    for column in method_columns([d.method]) if d.method in METHODS else ():
        if column.name not in SCHEMA.names:
            schema = schema.append(arrow_field(column))
    for name, kind in zip(schema.names[len(TABLE_COLUMNS):], schema.types[len(TABLE_COLUMNS):]):
        if name not in d.diagnostics:
            columns[name] = pa.nulls(s * n, kind)
        elif kind == CATEGORY:
            columns[name] = _categories(d.diagnostics[name], n)
        else:
            columns[name] = _column(np.repeat(np.asarray(d.diagnostics[name]), n), kind)
    return pa.RecordBatch.from_arrays([columns[f.name] for f in schema], schema=schema)


def _torques(d: Decomposition) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured, compensating and manipulating torques (S, N, 3) [N m]; for point contacts 0,
    and NaN where the forces' parts are (samples not decomposed)."""
    if d.torques is not None:
        return d.torques, d.compensating_torques, d.manipulating_torques
    zero = np.zeros(d.forces.shape[:2] + (3,))
    parts = np.where(np.isnan(d.compensating[..., :1]), np.nan, zero)
    return zero, parts, parts


def to_frame(decomposition: Decomposition, t_ns: np.ndarray, pad_ids: list[int],
             contact_positions: np.ndarray) -> pd.DataFrame:
    """The tidy table of one method's decomposition of S samples, as pandas."""
    return frame_of(pa.Table.from_batches([result_batch(decomposition, t_ns, pad_ids, contact_positions)]))


def frame_of(table: pa.Table) -> pd.DataFrame:
    """A results table in pandas: strings as str, bool columns nullable (pd.BooleanDtype)."""
    import pandas as pd

    plain = pa.schema([f.with_type(pa.string()) if pa.types.is_dictionary(f.type) else f for f in table.schema])
    return table.cast(plain).to_pandas(types_mapper={pa.bool_(): pd.BooleanDtype()}.get)


def file_digest(path: Path) -> str:
    """sha256 of a file, hex; of a folder (a ROS 2 bag), of its files' names and bytes in order."""
    digest = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for file in files:
        if path.is_dir():
            digest.update(str(file.relative_to(path)).encode() + b"\0")
        with open(file, "rb") as handle:
            for block in iter(lambda: handle.read(1 << 20), b""):
                digest.update(block)
    return digest.hexdigest()


@dataclass(frozen=True)
class Provenance:
    """What the file metadata records: the layout YAML, settings, the input file and damage."""

    layout_yaml: str
    settings: dict
    source: Path
    damage: str | None = None

    def metadata(self, digest: str | None = None) -> dict[bytes, bytes]:
        """The file metadata; digest: the source's sha256 if already known."""
        if self.source.exists():
            source = {"name": self.source.name, "sha256": digest or file_digest(self.source)}
        else:
            source = {"name": str(self.source)}
        meta = {
            "ifdt.layout": self.layout_yaml,
            "ifdt.settings": json.dumps(self.settings, sort_keys=True, default=str),
            "ifdt.version": VERSION,
            "ifdt.source": json.dumps(source),
        }
        if self.damage:
            meta["ifdt.damage"] = self.damage
        return {k.encode(): v.encode() for k, v in meta.items()}


def check_output(path: str | Path) -> Path:
    """Fail now, before any work is done, if a result cannot be written at path.

    Tries what write_results will do: create a temporary file beside the target (and removes it).
    """
    path = Path(path)
    check_folder(path)
    if path.is_dir():
        raise OutputError("is a folder, not a file", source=str(path),
                          fix="give a file name ending in .parquet, or a folder for several logs.")
    probe_writable(path)
    return path


class ResultSink:
    """Row groups of a results file as they come (see :func:`result_file`).

    A row group is encoded and compressed on a background thread (pyarrow lets go of the GIL
    there) while the next one is read and decomposed; at most one is in flight.
    """

    def __init__(self, temp: str, provenance: Provenance):
        self.provenance = provenance
        self._temp = temp
        self._schema = SCHEMA
        self._writer: pq.ParquetWriter | None = None
        self._pending: list[pa.RecordBatch] = []
        self._rows = 0
        self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ifdt-parquet")
        # the source's sha256 (hashlib, like pyarrow, lets go of the GIL) while the log is read
        self._digest_job = self._thread.submit(file_digest, provenance.source) if provenance.source.exists() else None
        self._in_flight: Future | None = None
        self.closed = False

    @property
    def _digest(self) -> str | None:
        return self._digest_job.result() if self._digest_job is not None else None

    def write(self, batch: pa.RecordBatch) -> None:
        """Add rows; they reach the file a row group of ROW_GROUP_ROWS at a time."""
        self._pending.append(batch)
        self._rows += batch.num_rows
        if self._rows >= ROW_GROUP_ROWS:
            self._flush()

    def flush(self) -> None:
        """Write the rows added so far as a row group now, not at ROW_GROUP_ROWS (a live stream
        does so every second)."""
        if self._pending:
            self._flush()

    def _flush(self) -> None:
        if self._writer is None:
            schema = self._pending[0].schema if self._pending else self._schema
            self._schema = schema.with_metadata(self.provenance.metadata(self._digest))
            self._writer = pq.ParquetWriter(self._temp, self._schema, **WRITE_OPTIONS)
        if self._pending:
            table = pa.Table.from_batches(self._pending).replace_schema_metadata(self._schema.metadata)
            self._wait()
            self._in_flight = self._thread.submit(self._writer.write_table, table,
                                                  row_group_size=max(table.num_rows, 1))
        self._pending, self._rows = [], 0

    def _wait(self) -> None:
        """The row group in flight written (its error, e.g. a full disk, raised here)."""
        if self._in_flight is not None:
            future, self._in_flight = self._in_flight, None
            future.result()

    def close(self, damage: str | None = None) -> None:
        """Write what is pending and the footer. damage: where reading the log stopped, found
        after the first row group was written (the metadata is then written again)."""
        self.provenance = replace(self.provenance, damage=damage or self.provenance.damage)
        written = self._writer is not None
        try:
            self._flush()
            self._wait()
        finally:
            self._thread.shutdown()
            self.closed = True
        if self._writer is not None:    # None where the file could not be opened (a full disk)
            self._writer.close()
        final = self.provenance.metadata(self._digest)
        if written and self._schema.metadata != final:
            _rewrite_metadata(self._temp, final)

    def abort(self) -> None:
        """Stop writing a file that is thrown away (after an error, which is the one to report)."""
        try:
            if self._in_flight is not None:
                self._in_flight.exception()     # let it finish: the file is closed after it
            self._thread.shutdown()
        finally:
            self.closed = True
            if self._writer is not None:
                with suppress(OSError):         # the file's own error was raised already, or a full disk
                    self._writer.close()


def _rewrite_metadata(temp: str, metadata: dict[bytes, bytes]) -> None:
    """Copy a Parquet file row group by row group with new file metadata (rare: a damaged log)."""
    source = pq.ParquetFile(temp)
    copy = temp + ".meta"
    schema = source.schema_arrow.with_metadata(metadata)
    try:
        with pq.ParquetWriter(copy, schema, **WRITE_OPTIONS) as writer:
            for k in range(source.num_row_groups):
                writer.write_table(source.read_row_group(k).replace_schema_metadata(metadata))
        source.close()
        Path(copy).replace(temp)
    finally:
        Path(copy).unlink(missing_ok=True)


@contextmanager
def result_file(path: str | Path, provenance: Provenance) -> Iterator[ResultSink]:
    """A results file written as it comes: a temporary file beside the target, renamed onto it
    when the block ends normally (close the sink first to record late damage), removed after an
    error or an interruption (Ctrl-C); the target is either the complete new file or untouched."""
    path = check_output(path)
    with replaced_atomically(path, "result") as temp:
        sink = ResultSink(temp, provenance)
        try:
            yield sink
        except BaseException:
            sink.abort()
            raise
        if not sink.closed:
            sink.close()


def write_results(path: str | Path, table: pa.Table | pd.DataFrame, provenance: Provenance) -> Path:
    """Write a whole results table atomically (see :func:`result_file`)."""
    if not isinstance(table, pa.Table):
        table = _conform(table)
    with result_file(path, provenance) as sink:
        for batch in table.to_batches():
            sink.write(batch)
        sink.close()
    return Path(path)


def _conform(frame: pd.DataFrame) -> pa.Table:
    """A pandas results table in :data:`SCHEMA` (missing diagnostic columns null)."""
    arrays = []
    for f in SCHEMA:
        if f.name not in frame:
            arrays.append(pa.nulls(len(frame), f.type))
        elif pa.types.is_dictionary(f.type):
            arrays.append(_categories(frame[f.name].to_numpy(dtype=object)))
        else:
            arrays.append(pa.array(frame[f.name], f.type, from_pandas=True))
    return pa.Table.from_arrays(arrays, schema=SCHEMA)


def read_results(path: str | Path) -> tuple[pd.DataFrame, dict[str, str]]:
    """A results file's table (pandas, see :func:`frame_of`) and its ifdt.* metadata."""
    path = Path(path)
    if not path.exists():
        raise OutputError("no such results file", source=str(path),
                          fix="give a .parquet file written by `ifdt decompose` or `ifdt compare`.")
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as err:
        raise OutputError("not a Parquet results file", source=str(path),
                          fix="give a .parquet file written by `ifdt decompose` or `ifdt compare`.") from err
    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items() if k.startswith(b"ifdt.")}
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise OutputError(f"not an ifdt results table (no column {missing[0]})", source=str(path),
                          fix="give a .parquet file written by `ifdt decompose` or `ifdt compare`.")
    return frame_of(table), meta
