"""A stream's journal: the result rows flushed so far, in a file a killed stream leaves readable.

A results file is complete only when it is finished: a Parquet file's footer and an MCAP file's
summary are written last, and until then the file is a temporary one beside the target. A stream
killed where it cannot finish (SIGKILL, a crash, the power) would lose every sample. So beside
its results file a stream keeps ``<output>.journal.arrows``: an Arrow IPC stream of the same
result batches, appended at every flush (at least every second). A record batch of an IPC
stream is whole once written, so a journal cut anywhere holds every batch before the cut.

The journal goes when the stream ends in any way it can handle (end of input, --duration,
Ctrl-C, SIGTERM, an error); a journal that is left marks a stream that was killed.
:func:`recover` writes its rows into the results file the stream was writing (`ifdt recover`),
with the damage recorded in the file's metadata. A recovered MCAP file holds the results'
topics; the readings of a killed stream are not journaled.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import pyarrow as pa
import pyarrow.compute as pc

from ..errors import InputError, OutputError
from ..results import Provenance

SUFFIX = ".journal.arrows"
#: a journal's batches are compressed (about a quarter of the size uncompressed)
OPTIONS = pa.ipc.IpcWriteOptions(compression="zstd")
#: the journal's own metadata beside the results' (Provenance.metadata)
OUTPUT_KEY = b"ifdt.journal.output"
CHUNK_KEY = b"ifdt.journal.chunk"
FIX = "give the .journal.arrows file a stream left beside its -o."


def journal_path(output: str | Path) -> Path:
    """The journal of a stream writing ``output``."""
    output = Path(output)
    return output.with_name(output.name + SUFFIX)


def check_no_journal(output: Path) -> None:
    """OutputError before a stream starts if an earlier stream to ``output`` left its journal (it
    was killed, or still runs): its rows would be lost under the new one's."""
    journal = journal_path(output)
    if journal.exists():
        raise OutputError(f"{journal.name} holds the rows of a stream to this file that did not finish (killed, "
                          "or still running)", source=str(output),
                          fix=f"write them into {output.name} with `ifdt recover {journal}`, or remove the journal, "
                              "or choose another -o.")


class Journal:
    """The batches a stream wrote, appended to the journal at every :meth:`flush`."""

    def __init__(self, file: IO[bytes], provenance: Provenance, output: Path, chunk: int):
        self._file = file
        self._metadata = {**provenance.metadata(), OUTPUT_KEY: str(output).encode(), CHUNK_KEY: str(chunk).encode()}
        self._writer: pa.ipc.RecordBatchStreamWriter | None = None
        self._pending: list[pa.RecordBatch] = []

    def write(self, batch: pa.RecordBatch) -> None:
        """Rows of whole samples, in order (results.result_batch); in the journal at the next flush."""
        self._pending.append(batch)

    def flush(self) -> None:
        """The rows written so far into the journal, handed to the operating system (a killed
        process loses none of them; a lost power may)."""
        if not self._pending:
            return
        if self._writer is None:
            schema = self._pending[0].schema.with_metadata(self._metadata)
            self._writer = pa.ipc.new_stream(self._file, schema, options=OPTIONS)
        for batch in self._pending:
            self._writer.write_batch(batch)
        self._pending = []
        self._file.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()


@contextmanager
def journal_for(output: Path, provenance: Provenance, chunk: int) -> Iterator[Journal]:
    """The journal of a stream to ``output``, removed when the block ends, whichever way (only a
    process that is killed leaves it)."""
    path = journal_path(output)
    try:
        file = open(path, "xb")
    except FileExistsError:
        check_no_journal(output)
        raise
    except OSError as err:
        raise OutputError(f"cannot write the stream's journal {path.name} ({err.strerror or err})",
                          source=str(output), fix="choose a writable output location with -o.") from err
    journal = Journal(file, provenance, output, chunk)
    try:
        yield journal
    finally:
        try:
            journal.close()
        except (OSError, pa.ArrowException):    # a full disk: the journal goes anyway
            pass
        file.close()
        os.unlink(path)


@dataclass(frozen=True)
class Journaled:
    """What a journal holds: its result batches (the whole ones before any cut), the results file
    the stream was writing, its provenance and chunk, and whether a batch was cut off at its end."""

    batches: list[pa.RecordBatch]
    output: Path
    provenance: Provenance
    chunk: int
    cut: bool

    @property
    def samples(self) -> int:
        """Samples in the whole batches (each has a row per contact)."""
        return sum(len(pc.unique(b.column("sample"))) for b in self.batches)

    @property
    def last_t_ns(self) -> int | None:
        """The time of the last sample journaled [ns, the stream's clock]."""
        return int(self.batches[-1].column("t_ns")[-1].as_py()) if self.batches else None


def read_journal(path: str | Path) -> Journaled:
    """Every whole batch of a journal (InputError naming the file if it is not one)."""
    path = Path(path)
    if not path.exists():
        raise InputError("no such file", source=str(path), fix=FIX)
    if not path.is_file():
        raise InputError("is a folder, not a stream's journal", source=str(path), fix=FIX)
    if path.stat().st_size == 0:
        raise InputError("is empty: the stream was killed before its first flush", source=str(path),
                         fix="remove it: nothing of that stream was written.")
    try:
        file = pa.memory_map(str(path))
    except (OSError, pa.ArrowException) as err:
        raise InputError(f"cannot read the journal ({err})", source=str(path),
                         fix=FIX) from err
    with file:
        try:
            reader = pa.ipc.open_stream(file)
        except pa.ArrowException as err:
            raise InputError("is not a stream's journal (no Arrow IPC stream schema at its start)", source=str(path),
                             fix=FIX) from err
        meta = reader.schema.metadata or {}
        if OUTPUT_KEY not in meta:
            raise InputError("is an Arrow IPC stream, not a stream's journal (no ifdt.journal.output)",
                             source=str(path), fix=FIX)
        batches, cut = [], False
        while True:
            try:
                batches.append(reader.read_next_batch())
            except StopIteration:                   # the end (a killed writer wrote no end marker)
                break
            except (pa.ArrowException, OSError):     # a batch cut off by the kill
                cut = True
                break
    provenance = Provenance(layout_yaml=meta[b"ifdt.layout"].decode(),
                            settings=json.loads(meta[b"ifdt.settings"]),
                            source=Path(json.loads(meta[b"ifdt.source"]).get("name", "")))
    return Journaled(batches=[b.replace_schema_metadata(None) for b in batches],
                     output=Path(meta[OUTPUT_KEY].decode()), provenance=provenance,
                     chunk=int(meta.get(CHUNK_KEY, b"0")), cut=cut)
