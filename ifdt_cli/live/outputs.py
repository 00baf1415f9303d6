"""Where a stream's results go: its results file (Parquet or MCAP, chosen by the suffix of -o as
`ifdt decompose` chooses) and, with --foxglove, a live Foxglove server (foxglove_live.py).

A file takes result batches as the solver gives them, the readings as they came (MCAP only: its
pads' topics, as decompose writes a CSV log's) and a flush at least every second. An MCAP file
cuts the batches where decompose's chunks begin (every ``chunk`` samples) so that its messages
are decompose's: a transform at the first sample of every chunk, the arrows' scale chosen from
the first chunk's samples (docs/online.md, "MCAP and Foxglove").
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Protocol

import numpy as np
import pyarrow as pa

from ..foxglove_scene import require_foxglove
from ..io.mcap_results import McapResultSink, is_mcap_output, mcap_result_file
from ..layout import Layout
from ..model import Stream
from ..results import Provenance, ResultSink, check_output, result_file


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


def check_stream_output(path: Path) -> Path:
    """Before the source is opened: the output can be written, and an MCAP one has its package
    (OutputError naming the extra otherwise)."""
    path = check_output(path)
    if is_mcap_output(path):
        require_foxglove(str(path))
    return path


@contextmanager
def stream_file(path: Path, provenance: Provenance, layout: Layout, chunk: int) -> Iterator[StreamFile]:
    """The results file of a stream, written into a temporary file and renamed onto path when the
    block ends normally (results.result_file, io.mcap_results.mcap_result_file)."""
    if is_mcap_output(path):
        with mcap_result_file(path, provenance, layout) as sink:
            yield McapFile(sink, chunk)
        return
    with result_file(path, provenance) as sink:
        yield ParquetFile(sink)
