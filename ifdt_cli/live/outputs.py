"""Where a stream's results go: its results file (Parquet or MCAP, chosen by the suffix of -o as
`ifdt decompose` chooses) and, with --foxglove, a live Foxglove server (foxglove_live.py).

A file takes result batches as the solver gives them, the readings as they came (MCAP only: its
pads' topics, as decompose writes a CSV log's) and a flush at least every second. An MCAP file
cuts the batches where decompose's chunks begin (every ``chunk`` samples) so that its messages
are decompose's: a transform at the first sample of every chunk, the arrows' scale chosen from
the first chunk's samples (docs/online.md, "MCAP and Foxglove"). Beside the file, the stream's
journal (journal.py) holds the rows flushed so far, for :func:`recover` after a kill.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import numpy as np
import pyarrow as pa

from ..foxglove_scene import require_foxglove
from ..io.mcap_results import McapResultSink, is_mcap_output, mcap_result_file
from ..errors import InputError, OutputError
from ..layout import Layout, parse_layout
from ..model import Stream
from ..results import Provenance, ResultSink, check_output, result_file
from .journal import Journal, check_no_journal, journal_for, read_journal


class StreamFile(Protocol):
    """A results file a stream writes as it goes."""

    def readings(self, block: Mapping[int, Stream]) -> None:
        """Raw readings by pad id [N, N m, the pads' frames], as they came."""

    def write(self, batch: pa.RecordBatch) -> None:
        """Rows of whole samples, in order (results.result_batch)."""

    def flush(self) -> None:
        """Everything so far into the file (a row group, a chunk)."""

    def close(self) -> None:
        """Finish the file (its footer, its summary)."""


class ParquetFile:
    """A Parquet results file (results.ResultSink); the readings are not part of it."""

    def __init__(self, sink: ResultSink):
        self.sink = sink

    def readings(self, block: Mapping[int, Stream]) -> None:
        pass

    def write(self, batch: pa.RecordBatch) -> None:
        self.sink.write(batch)

    def flush(self) -> None:
        self.sink.flush()

    def close(self) -> None:
        self.sink.close()


class McapFile:
    """An MCAP results file (io.mcap_results.McapResultSink), cut at chunks of ``chunk`` samples."""

    def __init__(self, sink: McapResultSink, chunk: int):
        self.sink = sink
        self.chunk = chunk

    def readings(self, block: Mapping[int, Stream]) -> None:
        self.sink.readings(block)

    def write(self, batch: pa.RecordBatch) -> None:
        for piece, first in chunk_pieces(batch, self.chunk):
            self.sink.write(piece, transform=first)

    def flush(self) -> None:
        self.sink.flush()

    def close(self) -> None:
        self.sink.close()


def chunk_pieces(batch: pa.RecordBatch, chunk: int) -> Iterator[tuple[pa.RecordBatch, bool]]:
    """A batch of result rows (sample-major) cut where a chunk of ``chunk`` samples begins:
    (piece, whether it begins a chunk)."""
    sample = batch.column("sample").to_numpy()
    if not sample.size:
        return
    begins = (sample % chunk == 0) if chunk else (sample == 0)     # chunk 0: one chunk, never cut
    begins &= np.r_[True, sample[1:] != sample[:-1]]
    cuts = np.unique(np.r_[0, np.flatnonzero(begins), sample.size])
    for start, end in zip(cuts[:-1].tolist(), cuts[1:].tolist()):
        yield batch.slice(start, end - start), bool(begins[start])


class JournaledFile:
    """A stream's results file and its journal, written together."""

    def __init__(self, file: StreamFile, journal: Journal):
        self.file = file
        self.journal = journal

    def readings(self, block: Mapping[int, Stream]) -> None:
        self.file.readings(block)

    def write(self, batch: pa.RecordBatch) -> None:
        self.file.write(batch)
        self.journal.write(batch)

    def flush(self) -> None:
        self.file.flush()
        self.journal.flush()

    def close(self) -> None:
        self.file.close()


def check_stream_output(path: Path) -> Path:
    """Before the source is opened: the output can be written, no killed stream's journal would be
    lost under it, and an MCAP one has its package (OutputError naming the extra otherwise)."""
    path = check_output(path)
    check_no_journal(path)
    if is_mcap_output(path):
        require_foxglove(str(path))
    return path


@contextmanager
def stream_file(path: Path, provenance: Provenance, layout: Layout, chunk: int) -> Iterator[StreamFile]:
    """The results file of a stream, written into a temporary file and renamed onto path when the
    block ends normally (results.result_file, io.mcap_results.mcap_result_file), and its journal,
    removed after the file (journal.journal_for)."""
    with journal_for(path, provenance, chunk) as journal, _results_file(path, provenance, layout, chunk) as file:
        yield JournaledFile(file, journal)


@contextmanager
def _results_file(path: Path, provenance: Provenance, layout: Layout, chunk: int) -> Iterator[StreamFile]:
    if is_mcap_output(path):
        with mcap_result_file(path, provenance, layout) as sink:
            yield McapFile(sink, chunk)
        return
    with result_file(path, provenance) as sink:
        yield ParquetFile(sink)


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover` wrote: the results file, its samples, and whether the journal's last
    batch was cut off (its samples are not in the file)."""

    output: Path
    samples: int
    cut: bool


def recover(journal: str | Path, output: str | Path | None = None) -> Recovery:
    """The results file a killed stream was writing, from its journal: every sample flushed
    before the kill, the damage recorded in the file's metadata; the journal is removed after.

    journal: ``<output>.journal.arrows``; output: default the file the stream was writing
    (.parquet, or .mcap with the results' topics only: a journal holds no readings).
    """
    journal = Path(journal)
    held = read_journal(journal)
    if not held.batches:
        raise InputError("holds no samples: the stream was killed before its first flush", source=str(journal),
                         fix="remove it: nothing of that stream was written.")
    target = check_output(Path(output) if output is not None else held.output)
    if target.exists() and target.samefile(journal):
        raise OutputError("would replace the journal it recovers", source=str(target), fix="choose another -o.")
    if is_mcap_output(target):
        require_foxglove(str(target))
    damage = (f"recovered from the journal of a stream that did not finish: {held.samples} samples up to "
              f"t_ns {held.last_t_ns}" + ("; a batch being written when it stopped was cut off" if held.cut else ""))
    provenance = replace(held.provenance, damage=damage)
    layout = parse_layout(provenance.layout_yaml, source=str(journal))
    with _results_file(target, provenance, layout, held.chunk) as file:
        for batch in held.batches:
            file.write(batch)
        file.close()
    os.unlink(journal)
    return Recovery(output=target, samples=held.samples, cut=held.cut)
